//! Control: features in, PTZ commands out. The first inverse model is written by hand from
//! the pinhole camera (the paper notes one can be); it maps the demonstrator's image motion to
//! the pan and tilt velocities that would reproduce it. Every features message is used, in
//! order: a skipped one would be camera motion lost.

mod inverse;

use pitchcam_messages::{Features, PtzCommand, TopicError, commands_topic, features_topic, flags};
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::service::ServiceContext;
use pitchcam_runtime::worker::{Flow, WaitError, on_wakeups};
use pitchcam_runtime::{ServiceStats, monotonic_ns};

pub use inverse::HandInverseModel;

/// What can stop control.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error(transparent)]
    Wait(#[from] WaitError),
}

/// Runs control until the end of the stream or SIGINT/SIGTERM.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, ControlError> {
    let node = pitchcam_runtime::ipc::node(ctx.name)?;
    let features = features_topic(&node, &ctx.camera)?.subscriber()?;
    let commands = commands_topic(&node, &ctx.camera)?.publisher()?;
    let mut controller = Controller::new(HandInverseModel::new(&ctx.config.control));
    let mut stats = ServiceStats::new(ctx.name);
    ctx.announce_ready();
    on_wakeups(
        features.listener(),
        None,
        |_| -> Result<Flow, ControlError> {
            while let Some(message) = features.receive_value()? {
                let command = controller.command(&message);
                commands.send_value(command)?;
                if message.is_end_of_stream() {
                    return Ok(Flow::Stop);
                }
                stats.received += 1;
                stats.published += 1;
                stats.note_sequence(message.stamp.sequence);
                tracing::trace!(
                    sequence = message.stamp.sequence,
                    pan_dps = command.pan_dps,
                    tilt_dps = command.tilt_dps,
                    "command"
                );
            }
            Ok(Flow::Continue)
        },
    )?;
    Ok(stats)
}

/// Turns each features message into a command, remembering the previous capture time for
/// unpaced sources.
#[derive(Debug)]
pub struct Controller {
    model: HandInverseModel,
    previous_capture_ns: Option<u64>,
}

impl Controller {
    pub fn new(model: HandInverseModel) -> Self {
        Self {
            model,
            previous_capture_ns: None,
        }
    }

    pub fn command(&mut self, features: &Features) -> PtzCommand {
        let mut command = PtzCommand {
            stamp: features.stamp,
            frame_published_ns: features.frame_published_ns,
            vision_received_ns: features.received_ns,
            frame_produce_us: features.frame_produce_us,
            features_ns: features.features_ns,
            ..PtzCommand::default()
        };
        if features.is_end_of_stream() {
            command.flags = flags::END_OF_STREAM;
            command.command_ns = monotonic_ns();
            return command;
        }
        let span = features.flow_span_frames.max(1) as f64;
        let interval_secs = if features.fps_millihertz > 0 {
            1000.0 / features.fps_millihertz as f64
        } else {
            // Unpaced source: the capture clock tells the frame interval.
            self.previous_capture_ns
                .map(|p| features.stamp.capture_ns.saturating_sub(p) as f64 / 1e9 / span)
                .filter(|s| *s > 0.0)
                .unwrap_or(0.02)
        };
        self.previous_capture_ns = Some(features.stamp.capture_ns);
        if features.flags & flags::FLOW_VALID != 0 {
            let (pan_dps, tilt_dps) = self.model.velocity_for_flow(
                features.flow_dx_px as f64 / span,
                features.flow_dy_px as f64 / span,
                features.image_width,
                interval_secs,
            );
            command.pan_dps = pan_dps as f32;
            command.tilt_dps = tilt_dps as f32;
        }
        command.command_ns = monotonic_ns();
        command
    }
}
