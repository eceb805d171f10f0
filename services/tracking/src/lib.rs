//! Player tracking (issue 10): a particle filter per player, which keeps several hypotheses
//! through occlusions. This first part is the filter itself, on detections and the camera's
//! motion; the worker process, its tracks message and the evaluation come next.

pub mod filter;

pub use filter::{CameraMotion, Detection, Track, Tracker, TrackerConfig};
