//! The clock lives with the messages (every message is stamped with it); re-exported here.

pub use pitchcam_messages::clock::monotonic_ns;
