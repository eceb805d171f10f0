//! What one message looks like on the wire: an envelope naming the message's layout (its
//! versioned iceoryx2 type name), the exporter's clocks when it sent it, and the message's
//! own bytes, unchanged. A receiver with another layout of that type refuses it by name.

use core::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;

/// The envelope's first bytes: "pitchcam bridge, envelope 1".
pub const MAGIC: [u8; 4] = *b"PCB1";

/// What the exporter says about a message besides its bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sent {
    /// When the exporter read it from iceoryx2 (its CLOCK_MONOTONIC ns).
    pub received_mono_ns: u64,
    /// When it sent it, by its CLOCK_MONOTONIC and by its CLOCK_REALTIME: a receiver whose
    /// wall clock agrees (NTP, PTP) maps the sender's monotonic times onto its own.
    pub sent_mono_ns: u64,
    pub sent_unix_ns: u64,
}

/// Why an envelope was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    #[error("not a pitchcam bridge envelope ({len} bytes, starting {start:02x?})")]
    NotAnEnvelope { len: usize, start: Vec<u8> },
    #[error("layout {got:?} where this build has {want:?}: a peer built from another version")]
    Layout { got: String, want: &'static str },
    #[error("layout {name} is {want} bytes, the envelope carries {got}")]
    Size {
        name: &'static str,
        got: usize,
        want: usize,
    },
}

/// The layout name of `T`, as iceoryx2 knows it (`pitchcam::PtzCommand/v4`).
pub fn layout_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` only reads the name the derive gave the type.
    unsafe { <T as ZeroCopySend>::type_name() }
}

const FIXED: usize = 4 + 1 + 4 + 8 * 3;

/// Writes `value` in an envelope into `out` (cleared first).
pub fn encode<T: ZeroCopySend + Copy + Debug>(value: &T, sent: Sent, out: &mut Vec<u8>) {
    let name = layout_name::<T>().as_bytes();
    let size = size_of::<T>();
    out.clear();
    out.reserve(FIXED + name.len() + size);
    out.extend_from_slice(&MAGIC);
    out.push(name.len() as u8);
    out.extend_from_slice(name);
    out.extend_from_slice(&(size as u32).to_le_bytes());
    for v in [sent.received_mono_ns, sent.sent_mono_ns, sent.sent_unix_ns] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    // SAFETY: every bridged message is a `#[repr(C)]` struct of integers, floats and byte
    // arrays whose layout tests (pitchcam-messages) pin its size to the sum of its fields: no
    // padding, so every byte is initialised.
    let bytes = unsafe { core::slice::from_raw_parts((value as *const T).cast::<u8>(), size) };
    out.extend_from_slice(bytes);
}

/// Reads an envelope of a `T`: the message and what the exporter said of it.
pub fn decode<T: ZeroCopySend + Copy + Debug>(bytes: &[u8]) -> Result<(T, Sent), Refused> {
    let not = || Refused::NotAnEnvelope {
        len: bytes.len(),
        start: bytes[..bytes.len().min(8)].to_vec(),
    };
    if bytes.len() < FIXED || bytes[..4] != MAGIC {
        return Err(not());
    }
    let name_len = usize::from(bytes[4]);
    let name_end = 5 + name_len;
    if bytes.len() < name_end + FIXED - 5 {
        return Err(not());
    }
    let want = layout_name::<T>();
    let got = &bytes[5..name_end];
    if got != want.as_bytes() {
        return Err(Refused::Layout {
            got: String::from_utf8_lossy(got).into_owned(),
            want,
        });
    }
    let u32_at = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap_or([0; 4]));
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap_or([0; 8]));
    let size = u32_at(name_end) as usize;
    let payload_at = name_end + 4 + 24;
    if size != size_of::<T>() || bytes.len() != payload_at + size {
        return Err(Refused::Size {
            name: want,
            got: bytes.len().saturating_sub(payload_at),
            want: size_of::<T>(),
        });
    }
    let sent = Sent {
        received_mono_ns: u64_at(name_end + 4),
        sent_mono_ns: u64_at(name_end + 12),
        sent_unix_ns: u64_at(name_end + 20),
    };
    // SAFETY: the length is checked above, the read is unaligned, and every bit pattern is a
    // valid value of a message of integers, floats and byte arrays.
    let value = unsafe { core::ptr::read_unaligned(bytes[payload_at..].as_ptr().cast::<T>()) };
    Ok((value, sent))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use pitchcam_messages::{FrameStamp, HeadPose, PtzCommand};

    use super::*;

    fn sent() -> Sent {
        Sent {
            received_mono_ns: 1,
            sent_mono_ns: 2,
            sent_unix_ns: 3,
        }
    }

    #[test]
    fn a_message_comes_back_as_it_went() {
        let command = PtzCommand {
            stamp: FrameStamp {
                sequence: 7,
                capture_ns: 123_456,
            },
            pan_dps: -3.5,
            fov_dps: f32::NAN,
            control_pid: 42,
            ..PtzCommand::default()
        };
        let mut out = Vec::new();
        encode(&command, sent(), &mut out);
        let (back, s): (PtzCommand, Sent) = decode(&out).unwrap();
        assert_eq!(s, sent());
        assert_eq!(back.stamp, command.stamp);
        assert_eq!(back.pan_dps, -3.5);
        assert!(back.fov_dps.is_nan());
        assert_eq!(back.control_pid, 42);
    }

    #[test]
    fn another_layout_is_refused_by_name() {
        let mut out = Vec::new();
        encode(&HeadPose::default(), sent(), &mut out);
        let e = decode::<PtzCommand>(&out).unwrap_err();
        assert_eq!(
            e,
            Refused::Layout {
                got: "pitchcam::HeadPose/v1".into(),
                want: "pitchcam::PtzCommand/v4"
            }
        );
        // The same type, another version.
        encode(&PtzCommand::default(), sent(), &mut out);
        let at = out.windows(2).position(|w| w == b"v4").unwrap();
        out[at + 1] = b'3';
        let e = decode::<PtzCommand>(&out).unwrap_err();
        assert!(e.to_string().contains("pitchcam::PtzCommand/v3"), "{e}");
    }

    #[test]
    fn truncated_and_foreign_bytes_are_refused() {
        let mut out = Vec::new();
        encode(&PtzCommand::default(), sent(), &mut out);
        for cut in [0, 3, 10, out.len() - 1] {
            assert!(decode::<PtzCommand>(&out[..cut]).is_err(), "{cut}");
        }
        out.push(0);
        assert!(matches!(
            decode::<PtzCommand>(&out),
            Err(Refused::Size { .. })
        ));
        assert!(matches!(
            decode::<PtzCommand>(b"GET / HTTP/1.1\r\n\r\n0123456789abcdef"),
            Err(Refused::NotAnEnvelope { .. })
        ));
    }
}
