//! The framing policy: the robot films on its own, framing the game the way a broadcast
//! cameraman does, from the ball and the players on the pitch (no demonstrator).
//!
//! - [`features`]: what a policy reads of a moment of play.
//! - [`policy`]: the policies (KNN, autoregressive) and what they answer.
//! - [`geometry`]: a camera's aim and footprint on the pitch (`pitchcam_ptz::ground`).
//! - [`file`]: the versioned policy file.
//! - [`real`]: the real broadcast framings fitted from a tracking file of what the camera saw.

pub mod features;
pub use pitchcam_ptz::ground as geometry;
pub mod file;
pub mod policy;
pub mod real;

pub use features::{FeatureState, Moment};
pub use file::{PolicyFile, PolicyFileError, Provenance};
pub use geometry::{Mount, View};
pub use policy::{Framing, Policy, PolicyKind, Sample};
