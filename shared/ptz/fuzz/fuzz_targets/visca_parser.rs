//! The VISCA over IP parsers on arbitrary bytes: each answers with a value or an error,
//! never a panic, and what parses encodes back to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pitchcam_ptz::visca::{Datagram, Message, Reply};

fuzz_target!(|data: &[u8]| {
    if let Ok(d) = Datagram::parse(data) {
        assert_eq!(Datagram::encode(d.payload_type, d.sequence, d.payload), data);
        if let Ok(m) = Message::parse(d.payload) {
            // The broadcast interface clear is the one message with two spellings.
            if d.payload != [0x88, 0x01, 0x00, 0x01, 0xFF] {
                assert_eq!(Message::parse(&m.encode()), Ok(m));
            }
        }
        let _ = Reply::parse(d.payload);
    }
    let _ = Message::parse(data);
    let _ = Reply::parse(data);
});
