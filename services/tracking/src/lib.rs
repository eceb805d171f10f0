//! Player and ball tracking: a particle filter per player, which keeps several hypotheses
//! through occlusions ([`filter`]), with the players' colours read from the frame
//! ([`appearance`]); the ball over the pitch, in three dimensions ([`ball`]). The worker
//! process subscribes to a camera's frames and features and publishes the tracks of every
//! frame.

pub mod appearance;
pub mod ball;
pub mod baseline;
pub mod filter;
pub mod ground;

pub use appearance::{Appearance, FrameImage, GrassColour};
pub use ball::{BallConfig, BallEstimate, BallSighting, BallStatus, BallTracker, BallView};
pub use filter::{CameraMotion, Detection, Ground, Track, Tracker, TrackerConfig, team};
pub use ground::Homography;
pub mod worker;

pub use worker::{TrackingError, TrackingStage, tracker_config};
