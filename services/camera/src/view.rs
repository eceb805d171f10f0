//! The robot camera's own picture: the simulated world as the simulated head sees it,
//! rendered straight into a loaned frame sample and published like any grabber's frames, with
//! the stamp of the command that moved the head there.
//!
//! Rendering takes milliseconds, so it runs on a thread of its own ([`ViewThread`]), off the
//! command path: every command still reaches the head at once, and the view renders the
//! newest pose it was handed, counting the ones a newer pose superseded.

use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;

use crossbeam::channel::{self, Receiver, Sender, TrySendError};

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
        let frame_bytes = PixelFormat::Bgr8.frame_bytes(width as usize, height as usize);
        let frames = pitchcam_messages::frames_in_shared_memory();
        pitchcam_runtime::ipc::check_shm_room(
            pitchcam_runtime::ipc::SHM_DIR,
            (frames * frame_bytes) as u64,
            &format!("the robot's view ({frames} frames of {width}x{height})"),
        )?;
        let publisher = frames_topic(node, &camera_id)?.publisher(frame_bytes)?;
        Ok(Self {
            scene,
            camera: robot_camera(config, &sim),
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

/// The robot's camera, where its head stands: filming on its own (policy mode), at
/// `control.robot_mount_m`, as control frames for; imitating, beside the main camera's
/// operator, whose camera it imitates.
fn robot_camera(config: &PipelineConfig, sim: &SimConfig) -> PtzCamera {
    let mut camera = sim.cameraman.camera(sim.width, sim.height);
    if config.control.mode == pitchcam_runtime::config::ImitationMode::Policy {
        let [x, y, z] = config.control.robot_mount_m;
        (
            camera.position_m.x,
            camera.position_m.y,
            camera.position_m.z,
        ) = (x, y, z);
    }
    camera
}

/// A pose to render, for the frame whose command put the head there.
type Pending = (FrameStamp, PtzState);

/// The robot's view on its own thread, with its own iceoryx2 node.
#[derive(Debug)]
pub struct ViewThread {
    /// The newest pose not yet rendered; a newer one replaces it.
    newest: Arc<Mutex<Option<Pending>>>,
    /// Wakes the thread (one token at most: the pose itself is in `newest`).
    wake: Option<Sender<()>>,
    handle: Option<JoinHandle<Result<Rendered, CameraError>>>,
    superseded: u64,
}

/// What the view thread did.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Rendered {
    /// View frames published.
    pub published: u64,
    /// Poses replaced by a newer one before the thread got to them (the command still
    /// reached the head; only its picture was not rendered).
    pub superseded: u64,
}

impl ViewThread {
    /// Starts the thread and waits until its publisher is open, so that a configuration it
    /// cannot run with (no room in shared memory, a bad camera id) fails the start.
    pub fn spawn(config: &PipelineConfig) -> Result<Self, CameraError> {
        let newest: Arc<Mutex<Option<Pending>>> = Arc::default();
        let (wake, woken) = channel::bounded::<()>(1);
        let (opened, started) = channel::bounded::<Result<(), CameraError>>(1);
        let config = config.clone();
        let shared = Arc::clone(&newest);
        let handle = std::thread::Builder::new()
            .name("robot-view".into())
            .spawn(move || {
                // The robot's view can wait for the command path.
                crate::wait_behind_the_command_path("robot-view", &config);
                render_loop(&config, &shared, &woken, &opened)
            })
            .map_err(CameraError::ViewThread)?;
        match started.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = handle.join();
                return Err(e);
            }
            Err(_) => {
                return Err(match handle.join() {
                    Ok(Err(e)) => e,
                    _ => CameraError::ViewPanicked,
                });
            }
        }
        Ok(Self {
            newest,
            wake: Some(wake),
            handle: Some(handle),
            superseded: 0,
        })
    }

    /// Hands the thread the head's pose after `stamp`'s command. Never waits for a render.
    /// Fails only when the thread has stopped (its error comes back from [`Self::finish`]).
    pub fn hand(&mut self, stamp: FrameStamp, ptz: PtzState) -> Result<(), CameraError> {
        let replaced = self
            .newest
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .replace((stamp, ptz));
        if replaced.is_some() {
            self.superseded += 1;
        }
        match self.wake.as_ref().map(|w| w.try_send(())) {
            Some(Ok(()) | Err(TrySendError::Full(()))) => Ok(()),
            _ => Err(self.stop_with_error()),
        }
    }

    fn stop_with_error(&mut self) -> CameraError {
        drop(self.wake.take());
        match self.handle.take().map(JoinHandle::join) {
            Some(Ok(Err(e))) => e,
            Some(Err(_)) => CameraError::ViewPanicked,
            _ => CameraError::ViewStopped,
        }
    }

    /// Renders what is pending, tells the robot's vision that no more frames come, and
    /// stops the thread.
    pub fn finish(mut self) -> Result<Rendered, CameraError> {
        drop(self.wake.take());
        let mut rendered = match self.handle.take().map(JoinHandle::join) {
            Some(Ok(result)) => result?,
            Some(Err(_)) => return Err(CameraError::ViewPanicked),
            None => return Err(CameraError::ViewStopped),
        };
        rendered.superseded = self.superseded;
        Ok(rendered)
    }
}

fn render_loop(
    config: &PipelineConfig,
    newest: &Mutex<Option<Pending>>,
    woken: &Receiver<()>,
    opened: &Sender<Result<(), CameraError>>,
) -> Result<Rendered, CameraError> {
    let started = pitchcam_runtime::ipc::node("pitchcam-camera-view")
        .map_err(CameraError::from)
        .and_then(|node| RobotView::new(&node, config).map(|view| (node, view)));
    let (_node, mut view) = match started {
        Ok(started) => {
            let _ = opened.send(Ok(()));
            started
        }
        Err(e) => {
            let _ = opened.send(Err(e));
            return Ok(Rendered::default());
        }
    };
    let mut rendered = Rendered::default();
    // A closed channel is the end: the pose handed last is still rendered.
    loop {
        let more = woken.recv().is_ok();
        let pending = newest.lock().unwrap_or_else(PoisonError::into_inner).take();
        if let Some((stamp, ptz)) = pending
            && view.publish(stamp, ptz)?
        {
            rendered.published += 1;
        }
        if !more {
            break;
        }
    }
    view.send_end_of_stream()?;
    Ok(rendered)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use opencv::core::{CV_8UC3, Mat, MatTraitConstManual, Scalar};
    use pitchcam_sim::SimFeed;

    const CONFIG: &str = "camera = \"viewtest\"\n[source]\nuri = \"sim\"\nwidth = 320\nheight = 180\nfps = 25\nseed = 9\n[camera_head]\nrender_view = true\nview_camera = \"viewtest-robot\"\n";

    type ViewSubscriber = pitchcam_messages::TopicSubscriber<[u8], FrameHeader>;

    /// A node of its own (under a prefix of `name`, removed at the end) and a subscriber to
    /// the view's frames.
    fn view_topic(
        name: &str,
    ) -> (
        pitchcam_runtime::ipc::LeftoversRemoved,
        iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
        ViewSubscriber,
    ) {
        let prefix = format!("{name}_{}_", std::process::id());
        let leftovers = pitchcam_runtime::ipc::LeftoversRemoved::on_drop(&prefix);
        let node = pitchcam_runtime::ipc::node_with_prefix("view-test", &prefix).unwrap();
        let subscriber = frames_topic(&node, &CameraId::new("viewtest-robot").unwrap())
            .unwrap()
            .subscriber()
            .unwrap();
        (leftovers, node, subscriber)
    }

    #[test]
    fn the_robot_sees_the_demonstrators_world_from_where_its_head_points() {
        let config = PipelineConfig::parse(CONFIG, std::path::Path::new("test.toml")).unwrap();
        let (_leftovers, node, subscriber) = view_topic("pct_view");
        let camera_id = CameraId::new("viewtest-robot").unwrap();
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

    #[test]
    fn a_robot_filming_on_its_own_sees_from_its_own_mount() {
        // The tight robot stands where the simulator's tight camera does: posed as that
        // camera's operator poses it, it sees that camera's picture, byte for byte.
        let text = format!(
            "{}[control]\nmode = \"policy\"\npolicy_path = \"none.policy\"\nrobot_mount_m = [-6.0, -58.0, 9.0]\n",
            CONFIG.replace("seed = 9\n", "seed = 9\nfeed = \"tight\"\n")
        );
        let config = PipelineConfig::parse(&text, std::path::Path::new("test.toml")).unwrap();
        let (_leftovers, node, subscriber) = view_topic("pct_view_mount");
        let mut view = RobotView::new(&node, &config).unwrap();
        let sim = SimConfig::from_source(&config.source).unwrap();
        let mut feed = SimFeed::new(&sim).unwrap();
        let mut tight =
            Mat::new_rows_cols_with_default(180, 320, CV_8UC3, Scalar::all(0.0)).unwrap();
        // Frame 0: the operator not moving yet, so no motion blur in his picture.
        let truth = feed.render(0, &mut tight).unwrap();
        assert_eq!(truth.camera, "tight");
        let pose = PtzState {
            pan_deg: truth.pan_deg,
            tilt_deg: truth.tilt_deg,
            fov_deg: truth.fov_deg,
        };
        let stamp = FrameStamp {
            sequence: 0,
            capture_ns: 42,
        };
        assert!(view.publish(stamp, pose).unwrap());
        let sample = subscriber.receive_newest().unwrap().expect("a view frame");
        assert!(
            sample.payload() == tight.data_bytes().unwrap(),
            "the tight camera's picture from its mount"
        );
        drop(sample);

        // Imitating, the same pose is seen from beside the main camera's operator instead.
        let mut view = RobotView::new(
            &node,
            &PipelineConfig::parse(
                &CONFIG.replace("seed = 9\n", "seed = 9\nfeed = \"tight\"\n"),
                std::path::Path::new("test.toml"),
            )
            .unwrap(),
        )
        .unwrap();
        assert!(view.publish(stamp, pose).unwrap());
        let sample = subscriber.receive_newest().unwrap().expect("a view frame");
        assert!(sample.payload() != tight.data_bytes().unwrap());
    }
}
