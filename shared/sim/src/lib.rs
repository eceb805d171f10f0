//! The football simulator: the pitch and its markings, PTZ cameras, and rendering straight
//! into a destination image (in the pipeline, a frame's shared-memory sample).

pub mod camera;
pub mod football;
pub mod motor;
pub mod pitch;
pub mod render;
pub mod replay;
pub mod trajectory;

pub use camera::{PtzCamera, PtzState, focal_px};
pub use motor::{AxisLimits, MotorLimits, PtzHead};
pub use pitch::{PitchLook, PitchTexture};
pub use render::{RenderError, Renderer};
pub use trajectory::SweepTrajectory;

use opencv::core::Mat;

/// Ground truth of one simulated frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTruth {
    pub frame: u64,
    pub time_secs: f64,
    pub ptz: PtzState,
}

/// The simulated broadcast feed: a camera following the demonstrator trajectory.
#[derive(Debug)]
pub struct SimFeed {
    renderer: Renderer,
    camera: PtzCamera,
    trajectory: SweepTrajectory,
    fps: f64,
}

impl SimFeed {
    pub fn new(width: u32, height: u32, fps: f64, seed: u64) -> Result<Self, RenderError> {
        Ok(Self {
            renderer: Renderer::new(&PitchLook::default(), seed)?,
            camera: PtzCamera::main_broadcast(width, height),
            trajectory: SweepTrajectory::new(seed),
            fps,
        })
    }

    pub fn camera(&self) -> &PtzCamera {
        &self.camera
    }

    /// Renders frame `frame` into `dst` and returns its ground truth.
    pub fn render(&mut self, frame: u64, dst: &mut Mat) -> Result<FrameTruth, RenderError> {
        let time_secs = frame as f64 / self.fps;
        self.camera.ptz = self.trajectory.at(time_secs);
        self.renderer.render(&self.camera, dst)?;
        Ok(FrameTruth {
            frame,
            time_secs,
            ptz: self.camera.ptz,
        })
    }
}
