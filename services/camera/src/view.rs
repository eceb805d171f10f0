//! The robot camera's own picture: the simulated world as the simulated head sees it,
//! rendered straight into a loaned frame sample and published like any grabber's frames, with
//! the stamp of the command that moved the head there.

use pitchcam_messages::{
    CameraId, FrameHeader, FrameStamp, PixelFormat, TopicPublisher, frames_topic,
};
use pitchcam_runtime::PipelineConfig;
use pitchcam_sim::{PtzCamera, PtzState, SceneView, SimConfig};

use crate::CameraError;

/// Renders and publishes the head's view.
#[derive(Debug)]
pub struct RobotView {
    scene: SceneView,
    camera: PtzCamera,
    camera_id: CameraId,
    publisher: TopicPublisher<[u8], FrameHeader>,
    fps_millihertz: u32,
    /// Frames go forward: a command for an older frame than the last is not rendered.
    last_sequence: Option<u64>,
}

impl RobotView {
    pub fn new(
        node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
        config: &PipelineConfig,
    ) -> Result<Self, CameraError> {
        let sim = SimConfig::from_source(&config.source)?;
        let (width, height, fps) = (sim.width, sim.height, sim.fps);
        let scene = SceneView::new(&sim)?;
        let camera_id: CameraId = config.camera_head.view_camera.parse()?;
        let frame_bytes = width as usize * height as usize * PixelFormat::Bgr8.bytes_per_pixel();
        let frames = pitchcam_messages::frames_in_shared_memory();
        pitchcam_runtime::ipc::check_shm_room(
            pitchcam_runtime::ipc::SHM_DIR,
            (frames * frame_bytes) as u64,
            &format!("the robot's view ({frames} frames of {width}x{height})"),
        )?;
        let publisher = frames_topic(node, &camera_id)?.publisher(frame_bytes)?;
        Ok(Self {
            scene,
            camera: PtzCamera::main_broadcast(width, height),
            camera_id,
            publisher,
            fps_millihertz: (fps * 1000.0).round() as u32,
            last_sequence: None,
        })
    }

    /// Tells the robot's vision that no more frames come.
    pub fn send_end_of_stream(&self) -> Result<(), CameraError> {
        let stamp = FrameStamp {
            sequence: self.last_sequence.map_or(0, |s| s + 1),
            capture_ns: pitchcam_runtime::monotonic_ns(),
        };
        self.publisher.send_end_of_stream(stamp, self.camera_id)?;
        Ok(())
    }

    /// Renders the world at `stamp`'s frame as the head at `ptz` sees it, and publishes it.
    pub fn publish(&mut self, stamp: FrameStamp, ptz: PtzState) -> Result<bool, CameraError> {
        if self
            .last_sequence
            .is_some_and(|last| stamp.sequence <= last)
        {
            return Ok(false);
        }
        self.last_sequence = Some(stamp.sequence);
        self.camera.ptz = ptz;
        let (camera, scene, camera_id, fps_millihertz) = (
            &self.camera,
            &mut self.scene,
            self.camera_id,
            self.fps_millihertz,
        );
        self.publisher.publish_bgr(
            camera.width,
            camera.height,
            |image| -> Result<bool, CameraError> {
                scene.render(stamp.sequence, camera, image)?;
                Ok(true)
            },
            || FrameHeader {
                stamp,
                fps_millihertz,
                camera: camera_id,
                ..FrameHeader::default()
            },
        )?;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use opencv::core::{CV_8UC3, Mat, MatTraitConstManual, Scalar};
    use pitchcam_sim::SimFeed;

    const CONFIG: &str = "camera = \"viewtest\"\n[source]\nuri = \"sim\"\nwidth = 320\nheight = 180\nfps = 25\nseed = 9\n[camera_head]\nrender_view = true\nview_camera = \"viewtest-robot\"\n";

    #[test]
    fn the_robot_sees_the_demonstrators_world_from_where_its_head_points() {
        let config = PipelineConfig::parse(CONFIG, std::path::Path::new("test.toml")).unwrap();
        let prefix = format!("pct_view_{}_", std::process::id());
        let node = pitchcam_runtime::ipc::node_with_prefix("view-test", &prefix).unwrap();
        let camera_id = CameraId::new("viewtest-robot").unwrap();
        let subscriber = frames_topic(&node, &camera_id)
            .unwrap()
            .subscriber()
            .unwrap();
        let mut view = RobotView::new(&node, &config).unwrap();

        // The head starts where the cameraman starts: frame 0 must be the demonstrator's frame 0.
        let start = PtzState {
            pan_deg: 0.0,
            tilt_deg: -12.0,
            fov_deg: 30.0,
        };
        let stamp = FrameStamp {
            sequence: 0,
            capture_ns: 42,
        };
        assert!(view.publish(stamp, start).unwrap());
        let sample = subscriber.receive_newest().unwrap().expect("a view frame");
        assert_eq!(sample.user_header().stamp, stamp);
        assert_eq!(sample.user_header().camera, camera_id);
        let mut sim = SimConfig::new(320, 180, 25.0, 9);
        sim.match_spec = "synthetic".into();
        let mut feed = SimFeed::new(&sim).unwrap();
        let mut demonstrator =
            Mat::new_rows_cols_with_default(180, 320, CV_8UC3, Scalar::all(0.0)).unwrap();
        let truth = feed.render(0, &mut demonstrator).unwrap();
        assert_eq!(
            (truth.pan_deg, truth.tilt_deg, truth.fov_deg),
            (0.0, -12.0, 30.0)
        );
        assert!(
            sample.payload() == demonstrator.data_bytes().unwrap(),
            "same world, same view"
        );
        drop(sample);

        // Turned 5 degrees, it sees something else; an older frame is not rendered again.
        let turned = PtzState {
            pan_deg: 5.0,
            ..start
        };
        assert!(
            view.publish(
                FrameStamp {
                    sequence: 1,
                    capture_ns: 43
                },
                turned
            )
            .unwrap()
        );
        let sample = subscriber.receive_newest().unwrap().expect("a view frame");
        assert!(sample.payload() != demonstrator.data_bytes().unwrap());
        assert!(
            !view
                .publish(
                    FrameStamp {
                        sequence: 1,
                        capture_ns: 44
                    },
                    turned
                )
                .unwrap()
        );
    }
}
