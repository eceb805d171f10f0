//! The messages a bridge carries, and what it does to each on the way: its topic, its frame
//! stamp, and the CLOCK_MONOTONIC times in it, moved onto the receiving host's clock.

use core::fmt::Debug;

use iceoryx2::node::Node;
use iceoryx2::prelude::{ZeroCopySend, ipc};
use pitchcam_messages::{
    CameraId, Features, FrameStamp, HeadPose, Programme, PtzCommand, Topic, TopicError, Tracks,
    commands_topic, features_topic, flags, pose_topic, programme_topic, tracks_topic,
};

/// A message a bridge carries.
pub trait Bridged: ZeroCopySend + Copy + Debug + 'static {
    /// Its topic's name in keys and configuration (`commands`).
    const TOPIC: &'static str;
    fn open(node: &Node<ipc::Service>, camera: &CameraId) -> Result<Topic<Self, ()>, TopicError>;
    fn stamp(&self) -> FrameStamp;
    /// Whether it is the end of its stream.
    fn is_end(&self) -> bool;
    /// Moves every CLOCK_MONOTONIC time it carries by `offset_ns` (0 stays 0: "none").
    fn shift_clock(&mut self, offset_ns: i64);
}

fn shift(t: &mut u64, offset_ns: i64) {
    if *t != 0 {
        *t = t.saturating_add_signed(offset_ns);
    }
}

impl Bridged for PtzCommand {
    const TOPIC: &'static str = "commands";
    fn open(node: &Node<ipc::Service>, camera: &CameraId) -> Result<Topic<Self, ()>, TopicError> {
        commands_topic(node, camera)
    }
    fn stamp(&self) -> FrameStamp {
        self.stamp
    }
    fn is_end(&self) -> bool {
        self.is_end_of_stream()
    }
    fn shift_clock(&mut self, offset_ns: i64) {
        for t in [
            &mut self.stamp.capture_ns,
            &mut self.frame_published_ns,
            &mut self.vision_received_ns,
            &mut self.features_ns,
            &mut self.command_ns,
        ] {
            shift(t, offset_ns);
        }
    }
}

impl Bridged for Features {
    const TOPIC: &'static str = "features";
    fn open(node: &Node<ipc::Service>, camera: &CameraId) -> Result<Topic<Self, ()>, TopicError> {
        features_topic(node, camera)
    }
    fn stamp(&self) -> FrameStamp {
        self.stamp
    }
    fn is_end(&self) -> bool {
        self.is_end_of_stream()
    }
    fn shift_clock(&mut self, offset_ns: i64) {
        for t in [
            &mut self.stamp.capture_ns,
            &mut self.received_ns,
            &mut self.features_ns,
            &mut self.frame_published_ns,
        ] {
            shift(t, offset_ns);
        }
    }
}

impl Bridged for Tracks {
    const TOPIC: &'static str = "tracks";
    fn open(node: &Node<ipc::Service>, camera: &CameraId) -> Result<Topic<Self, ()>, TopicError> {
        tracks_topic(node, camera)
    }
    fn stamp(&self) -> FrameStamp {
        self.stamp
    }
    fn is_end(&self) -> bool {
        self.flags & flags::END_OF_STREAM != 0
    }
    fn shift_clock(&mut self, offset_ns: i64) {
        for t in [
            &mut self.stamp.capture_ns,
            &mut self.features_ns,
            &mut self.tracks_ns,
        ] {
            shift(t, offset_ns);
        }
    }
}

impl Bridged for HeadPose {
    const TOPIC: &'static str = "pose";
    fn open(node: &Node<ipc::Service>, camera: &CameraId) -> Result<Topic<Self, ()>, TopicError> {
        pose_topic(node, camera)
    }
    fn stamp(&self) -> FrameStamp {
        self.stamp
    }
    fn is_end(&self) -> bool {
        self.flags & flags::END_OF_STREAM != 0
    }
    fn shift_clock(&mut self, offset_ns: i64) {
        shift(&mut self.stamp.capture_ns, offset_ns);
    }
}

impl Bridged for Programme {
    const TOPIC: &'static str = "programme";
    fn open(node: &Node<ipc::Service>, _camera: &CameraId) -> Result<Topic<Self, ()>, TopicError> {
        programme_topic(node)
    }
    fn stamp(&self) -> FrameStamp {
        self.stamp
    }
    fn is_end(&self) -> bool {
        false
    }
    fn shift_clock(&mut self, offset_ns: i64) {
        for t in [
            &mut self.stamp.capture_ns,
            &mut self.published_ns,
            &mut self.since_ns,
        ] {
            shift(t, offset_ns);
        }
    }
}

/// The key a topic crosses on: `pitchcam/<site>/<camera>/<topic>`; the programme, one for
/// the production, on `pitchcam/<site>/production/programme`.
pub fn key(site: &str, camera: &CameraId, topic: &str) -> String {
    if topic == Programme::TOPIC {
        format!("pitchcam/{site}/production/{topic}")
    } else {
        format!("pitchcam/{site}/{camera}/{topic}")
    }
}
