//! Message layouts and service names shared by every pitchcam process.
//!
//! Every type that crosses a process boundary is a fixed-size `#[repr(C)]` struct with an
//! explicit, versioned iceoryx2 type name: a peer built with another layout is refused when it
//! opens the service. Every service name and every service's settings are defined here once.

mod camera_id;
pub mod clock;
mod frames;
pub mod live;
pub mod pitch;
mod topic;

pub use camera_id::{CameraId, CameraIdError};
pub use frames::{
    DEFAULT_FRAME_READERS, FrameHeader, FrameLayoutError, PixelFormat, bt601, frame_readers,
    frames_in_shared_memory, frames_service_name, frames_topic, set_frame_readers,
};
#[cfg(feature = "opencv")]
pub use frames::{FrameView, WrittenFrame, from_bgr, mat_type, to_bgr};
pub use live::{LiveBoard, LiveCounters, LiveError, LiveWriter, live_service_name};
pub use topic::{
    MAX_MESSAGE_BUFFER, MIN_MESSAGE_BUFFER, PROGRAMME_SERVICE_NAME, Topic, TopicError,
    TopicPublisher, TopicSubscriber, commands_service_name, commands_topic, features_service_name,
    features_topic, message_buffer, open_made_features_topic, open_made_pose_topic,
    open_made_tracks_topic, pose_service_name, pose_topic, programme_topic, set_message_buffer,
    tracks_service_name, tracks_topic,
};

use iceoryx2::prelude::ZeroCopySend;

/// Which frame a message was derived from: every message carries it so that any process can
/// measure latency from capture.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("pitchcam::FrameStamp/v1")]
pub struct FrameStamp {
    /// Frame sequence number, starting at 0 for the first frame a grabber publishes.
    pub sequence: u64,
    /// When the frame was captured, in CLOCK_MONOTONIC nanoseconds.
    pub capture_ns: u64,
}

/// Bit flags common to every message.
pub mod flags {
    /// The stream has ended: this message carries no data, and the receiver should pass the
    /// flag on and stop.
    pub const END_OF_STREAM: u32 = 1 << 0;
    /// Features: the optical-flow estimate is valid (enough points were tracked).
    pub const FLOW_VALID: u32 = 1 << 1;
    /// Features: the similarity transform (`motion_*`) is valid.
    pub const MOTION_VALID: u32 = 1 << 2;
    /// Features: a cut to another camera happened at this frame (no flow crosses it).
    pub const CUT: u32 = 1 << 3;
    /// Features: the ball was found in the frame (`ball_*_px`); with
    /// [`BALL_ON_PITCH`], placed on the pitch too (`ball_*_m`).
    pub const BALL_SEEN: u32 = 1 << 4;
    pub const BALL_ON_PITCH: u32 = 1 << 5;
    /// Features: the ball's shadow was found below it (`ball_shadow_*_px`).
    pub const BALL_SHADOW: u32 = 1 << 6;
}

/// Most player boxes a [`Features`] message carries.
pub const MAX_PLAYERS: usize = 32;
/// Most corners of the pitch region's outline a [`Features`] message carries.
pub const MAX_HULL_POINTS: usize = 16;

/// How a frame was registered to the pitch, the wire values of
/// [`Features::registration`].
pub mod registration {
    /// Registration is off (no mount configured), or vision has not tried.
    pub const OFF: u32 = 0;
    /// Fitted to the frame's line markings.
    pub const REGISTERED: u32 = 1;
    /// Not fitted: the previous pose carried forward (few markings in view).
    pub const PREDICTED: u32 = 2;
    /// No pose.
    pub const LOST: u32 = 3;
}

/// Shot types, the wire values of [`Features::shot`].
pub mod shot {
    /// Play from afar: 25 m of ground and more across the image centre.
    pub const WIDE: u32 = 0;
    /// A group of players: 12 to 25 m.
    pub const MEDIUM: u32 = 1;
    /// One or two players: under 12 m.
    pub const CLOSE_UP: u32 = 2;
    /// The crowd, the bench, the sky: the image centre is not on the pitch.
    pub const OUT_OF_FIELD: u32 = 3;
}

/// A player region in full-resolution pixels; the feet are at the bottom centre.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pitchcam::PlayerBox/v1")]
pub struct PlayerBox {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
}

/// What vision extracted from one frame: the pitch, the camera's motion, skin, the shot, and
/// the players. Version 2 adds the similarity transform (zoom), skin, cuts, shot types,
/// player boxes, the pitch outline, and vision's own timing.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pitchcam::Features/v6")]
pub struct Features {
    pub stamp: FrameStamp,
    /// When vision received the frame (CLOCK_MONOTONIC ns).
    pub received_ns: u64,
    /// When vision published this message (CLOCK_MONOTONIC ns).
    pub features_ns: u64,
    /// When the grabber published the frame (CLOCK_MONOTONIC ns), from the frame header.
    pub frame_published_ns: u64,
    /// Frames this vision worker saw go by without a features message since it started:
    /// skipped for a newer one, or refused as malformed. A consumer that sees a sequence
    /// gap larger than what this grew by lost the difference itself.
    pub skipped_total: u64,
    /// Fraction of the image inside the pitch region (the convex hull), 0..1.
    pub pitch_fraction: f32,
    /// Mean image motion of tracked pitch points since the previous processed frame, in
    /// full-resolution pixels per frame (x right, y down): the paper's flow vector.
    pub flow_dx_px: f32,
    pub flow_dy_px: f32,
    /// Pitch points that contributed to the flow estimate.
    pub flow_points: u32,
    /// Frames between the previous processed frame and this one (1 when none was skipped):
    /// the flow spans this many frame intervals.
    pub flow_span_frames: u32,
    /// The camera's motion as a similarity about the image centre:
    /// `x' = scale R(rotation) (x - c) + c + (centre_dx, centre_dy)`, full-resolution pixels.
    /// Valid with [`flags::MOTION_VALID`]. A scale above 1 is a zoom in.
    pub motion_scale: f32,
    pub motion_rotation_rad: f32,
    pub motion_centre_dx_px: f32,
    pub motion_centre_dy_px: f32,
    pub motion_inliers: u32,
    /// Fraction of the image of skin colour, 0..1 (close-ups).
    pub skin_fraction: f32,
    /// A [`shot`] value.
    pub shot: u32,
    /// Ground width across the image centre estimated from the players' size, metres
    /// (0: unknown).
    pub framed_width_m: f32,
    pub image_width: u32,
    pub image_height: u32,
    /// Frame rate the source is paced at, in millihertz (0: not paced), from the frame header.
    pub fps_millihertz: u32,
    /// [`flags`] bits.
    pub flags: u32,
    /// Player regions found, which may exceed the `MAX_PLAYERS` carried in `players`.
    pub players_found: u32,
    pub player_count: u32,
    pub players: [PlayerBox; MAX_PLAYERS],
    pub hull_count: u32,
    /// The pitch region's outline, `[x, y]` full-resolution pixels, `hull_count` of them.
    pub hull: [[f32; 2]; MAX_HULL_POINTS],
    /// How long the source took to make the frame (decode or render), us, from its header.
    pub frame_produce_us: u32,
    /// How long the frame waited in the source's queue before the grabber read it, us, from
    /// its header. Version 3 adds it, and the next fields.
    pub frame_queue_us: u32,
    /// The process id of the vision worker that published this: `skipped_total` counts from
    /// that process's start, so a consumer starts over when it changes.
    pub publisher_pid: u32,
    /// Version 4: the frame registered to the pitch from its line markings. A
    /// [`registration`] value; the rest is valid when it is `REGISTERED` or `PREDICTED`.
    pub registration: u32,
    /// The camera's pose: pan and tilt, degrees, and horizontal field of view, degrees.
    pub pan_deg: f32,
    pub tilt_deg: f32,
    pub fov_deg: f32,
    /// Full-resolution pixels (homogeneous) from pitch metres (x, y, 1), row-major.
    pub image_from_pitch: [f32; 9],
    /// The fit's RMS distance of its inlying model points to the markings, pixels, and the
    /// share of the model points in view that lie on a marking.
    pub registration_rms_px: f32,
    pub registration_inlier_share: f32,
    /// The ball, with [`flags::BALL_SEEN`]: its centre and radius, full-resolution pixels;
    /// with [`flags::BALL_ON_PITCH`], where it is on the pitch taking it to be on the
    /// ground, metres.
    pub ball_x_px: f32,
    pub ball_y_px: f32,
    pub ball_radius_px: f32,
    pub ball_x_m: f32,
    pub ball_y_m: f32,
    /// Version 5: the ball's shadow, with [`flags::BALL_SHADOW`], full-resolution pixels.
    pub ball_shadow_x_px: f32,
    pub ball_shadow_y_px: f32,
    /// Version 6: which mount the registration's pose is from: 0 the camera's own
    /// (`vision.mount_m`), `i` the `i`th of `vision.other_mounts_m` (a broadcast feed's other
    /// cameras).
    pub registration_mount: u32,
}

impl Default for Features {
    fn default() -> Self {
        Self {
            stamp: FrameStamp::default(),
            received_ns: 0,
            features_ns: 0,
            frame_published_ns: 0,
            skipped_total: 0,
            pitch_fraction: 0.0,
            flow_dx_px: 0.0,
            flow_dy_px: 0.0,
            flow_points: 0,
            flow_span_frames: 0,
            motion_scale: 1.0,
            motion_rotation_rad: 0.0,
            motion_centre_dx_px: 0.0,
            motion_centre_dy_px: 0.0,
            motion_inliers: 0,
            skin_fraction: 0.0,
            shot: shot::WIDE,
            framed_width_m: 0.0,
            image_width: 0,
            image_height: 0,
            fps_millihertz: 0,
            flags: 0,
            players_found: 0,
            player_count: 0,
            players: [PlayerBox::default(); MAX_PLAYERS],
            hull_count: 0,
            hull: [[0.0; 2]; MAX_HULL_POINTS],
            frame_produce_us: 0,
            frame_queue_us: 0,
            publisher_pid: 0,
            registration: registration::OFF,
            pan_deg: 0.0,
            tilt_deg: 0.0,
            fov_deg: 0.0,
            image_from_pitch: [0.0; 9],
            registration_rms_px: 0.0,
            registration_inlier_share: 0.0,
            ball_x_px: 0.0,
            ball_y_px: 0.0,
            ball_radius_px: 0.0,
            ball_x_m: 0.0,
            ball_y_m: 0.0,
            ball_shadow_x_px: 0.0,
            ball_shadow_y_px: 0.0,
            registration_mount: 0,
        }
    }
}

impl Features {
    /// The players carried, `player_count` of them.
    pub fn players(&self) -> &[PlayerBox] {
        &self.players[..(self.player_count as usize).min(MAX_PLAYERS)]
    }
}

/// Most tracks a [`Tracks`] message carries.
pub const MAX_TRACKS: usize = 32;

/// Bits of [`TrackState::flags`].
pub mod track_flags {
    /// The track has had enough detections to be believed; a tentative one may be noise.
    pub const CONFIRMED: u32 = 1 << 0;
    /// `pitch_x_m` and `pitch_y_m` hold the player's position on the pitch (the camera's
    /// ground homography was known).
    pub const PITCH_VALID: u32 = 1 << 1;
    /// The player was not detected in this frame: the box is the filter's prediction.
    pub const PREDICTED: u32 = 1 << 2;
    /// Confirmed, and detected within the last few frames: the tracks `pitchcam tracking
    /// eval` scores. A track without it is tentative, or has gone undetected for longer and
    /// is kept only to take its player back.
    pub const REPORTED: u32 = 1 << 3;
}

/// One player's track in one frame.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pitchcam::TrackState/v1")]
pub struct TrackState {
    /// Stable while the track lives; a new track (after a cut, or a player back in view)
    /// gets a new one.
    pub id: u32,
    /// 0: not told apart (an official, a goalkeeper, too few players seen yet); 1 or 2: one
    /// of the two teams, by shirt colour (which team is 1 is the tracker's choice).
    pub team: u32,
    /// The image box, full-resolution pixels; the feet are at the bottom centre.
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
    /// Position on the pitch, metres from the centre spot (valid with
    /// [`track_flags::PITCH_VALID`]).
    pub pitch_x_m: f32,
    pub pitch_y_m: f32,
    /// The foot point's velocity in the image, pixels per frame, the camera's own motion
    /// taken out.
    pub velocity_x_px: f32,
    pub velocity_y_px: f32,
    /// How sure the filter is, 0..1, from its particles' spread.
    pub confidence: f32,
    /// [`track_flags`] bits.
    pub flags: u32,
}

/// [`BallTrack::state`] values.
pub mod ball_state {
    /// No ball tracked: never seen, or unseen for too long.
    pub const LOST: u32 = 0;
    /// Found in this frame.
    pub const SEEN: u32 = 1;
    /// Not found in this frame: where its motion since it was last seen takes it.
    pub const PREDICTED: u32 = 2;
    /// Not found in this frame, and taken to be at the feet of the player who had it
    /// (`holder_id`), as when he hides it.
    pub const HELD: u32 = 3;
}

/// Bits of [`BallTrack::flags`].
pub mod ball_flags {
    /// `pitch_*_m` hold the ball's position over the pitch (the frame was registered).
    pub const PITCH_VALID: u32 = 1 << 0;
    /// `height_m` was measured (from the ball's shadow), not assumed.
    pub const HEIGHT_MEASURED: u32 = 1 << 1;
    /// The ball is in the air (its height above a bounce).
    pub const IN_FLIGHT: u32 = 1 << 2;
    /// `x_px` and `y_px` hold where the ball is in the image.
    pub const IN_IMAGE: u32 = 1 << 3;
}

/// The ball tracked in one frame.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pitchcam::BallTrack/v1")]
pub struct BallTrack {
    /// A [`ball_state`] value.
    pub state: u32,
    /// [`ball_flags`] bits.
    pub flags: u32,
    /// In the image, full-resolution pixels (with [`ball_flags::IN_IMAGE`]).
    pub x_px: f32,
    pub y_px: f32,
    /// Over the pitch, metres from the centre spot, and the height of its centre above the
    /// grass (0.11 m on the ground), with [`ball_flags::PITCH_VALID`].
    pub pitch_x_m: f32,
    pub pitch_y_m: f32,
    pub height_m: f32,
    /// Its velocity, metres per second.
    pub velocity_x_mps: f32,
    pub velocity_y_mps: f32,
    pub velocity_z_mps: f32,
    /// With [`ball_state::HELD`], the id of the player track that has it.
    pub holder_id: u32,
    /// Frames since it was last found (0 when [`ball_state::SEEN`]).
    pub frames_unseen: u32,
}

/// The players tracked in one frame, on `pitchcam/<camera>/tracks`: the tracks in view
/// (confirmed ones first, then tentative ones), and the ball. Players a pitch-plane tracker
/// keeps while they are out of the view are not carried.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pitchcam::Tracks/v2")]
pub struct Tracks {
    pub stamp: FrameStamp,
    /// When vision published the features these tracks come from (CLOCK_MONOTONIC ns).
    pub features_ns: u64,
    /// When tracking published this message.
    pub tracks_ns: u64,
    /// [`flags`] bits: [`flags::END_OF_STREAM`], and [`flags::CUT`] when the tracks were
    /// started again at a cut.
    pub flags: u32,
    /// Tracks in view, which may exceed the `MAX_TRACKS` carried (confirmed ones first).
    pub tracks_in_view: u32,
    pub track_count: u32,
    /// The players' colours were read from the frame (0: the frame had been overwritten
    /// by a newer one, and the tracks were updated by position alone).
    pub colours_read: u32,
    pub tracks: [TrackState; MAX_TRACKS],
    /// Version 2: the ball.
    pub ball: BallTrack,
}

impl Default for Tracks {
    fn default() -> Self {
        Self {
            stamp: FrameStamp::default(),
            features_ns: 0,
            tracks_ns: 0,
            flags: 0,
            tracks_in_view: 0,
            track_count: 0,
            colours_read: 0,
            tracks: [TrackState::default(); MAX_TRACKS],
            ball: BallTrack::default(),
        }
    }
}

impl Tracks {
    /// The tracks carried, `track_count` of them.
    pub fn tracks(&self) -> &[TrackState] {
        &self.tracks[..(self.track_count as usize).min(MAX_TRACKS)]
    }

    pub fn is_end_of_stream(&self) -> bool {
        self.flags & flags::END_OF_STREAM != 0
    }
}

/// A velocity command for a PTZ head.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pitchcam::PtzCommand/v4")]
pub struct PtzCommand {
    pub stamp: FrameStamp,
    /// When the grabber published the frame, and when vision received it (CLOCK_MONOTONIC
    /// ns): with `features_ns` and `command_ns`, each stage's share of the latency.
    pub frame_published_ns: u64,
    pub vision_received_ns: u64,
    /// How long the source took to make the frame (decode or render), us.
    pub frame_produce_us: u32,
    /// The source's frame rate, millihertz (0: not paced): a simulated head moves in stream
    /// time, `1 / rate` per frame, as the world it films does. Version 3 adds it.
    pub fps_millihertz: u32,
    /// When the features this command came from were published.
    pub features_ns: u64,
    /// When control published this command.
    pub command_ns: u64,
    /// Pan velocity, degrees per second, positive to the right.
    pub pan_dps: f32,
    /// Tilt velocity, degrees per second, positive up.
    pub tilt_dps: f32,
    /// Rate of change of the horizontal field of view, degrees per second (negative zooms in).
    pub fov_dps: f32,
    /// [`flags`] bits.
    pub flags: u32,
    /// How long the frame waited in the source's queue before the grabber read it, us.
    /// Version 4 adds it, and the next fields.
    pub frame_queue_us: u32,
    /// The process ids of the vision worker and the control process this command came
    /// through: `upstream_skipped_total` counts from their starts.
    pub vision_pid: u32,
    /// Frames the stages before the camera have accounted for so far without a command:
    /// vision's skips (`Features::skipped_total`) and the features control's buffer lost to
    /// overflow. A gap in the camera's sequences beyond what this grew by is its own
    /// buffer's overflow.
    pub upstream_skipped_total: u64,
    pub control_pid: u32,
    pub reserved: u32,
}

/// Where a PTZ head is, as it reports itself after applying the command of a frame: the
/// robot's proprioception. The camera process publishes one per command applied, on
/// `pitchcam/<camera>/pose`.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pitchcam::HeadPose/v1")]
pub struct HeadPose {
    /// The frame whose command moved the head here.
    pub stamp: FrameStamp,
    pub pan_deg: f32,
    pub tilt_deg: f32,
    /// Horizontal field of view.
    pub fov_deg: f32,
    /// [`flags`] bits.
    pub flags: u32,
}

/// Most cameras a director chooses between.
pub const MAX_PROGRAMME_CAMERAS: usize = 16;

/// The programme: which camera the director has on air, since when, and why. The director
/// publishes one per step on `pitchcam/programme`.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("pitchcam::Programme/v1")]
pub struct Programme {
    /// The master view's frame whose tracks this step read (zeros when the step came from
    /// the director's own clock, no tracks having come).
    pub stamp: FrameStamp,
    /// When the director published this message, and when the camera on air went on air
    /// (CLOCK_MONOTONIC ns).
    pub published_ns: u64,
    pub since_ns: u64,
    /// Cuts since the director started.
    pub cuts_total: u64,
    /// The camera on air: empty when no camera is up.
    pub on_air: CameraId,
    /// Its place in the director's camera list (`u32::MAX`: none).
    pub camera_index: u32,
    /// Why: the chance the director's model gave the cut to it, given the ball's zone
    /// (`zone`, 0 at the left goal line; `u32::MAX`: the ball not seen) or play entering a
    /// penalty area ([`programme_flags::PLAY_ENTERED_AREA`]).
    pub probability: f32,
    pub zone: u32,
    /// [`programme_flags`] bits.
    pub flags: u32,
    /// Bit `i`: camera `i` of the director's list is up (its features and pose arriving).
    pub up_mask: u32,
    pub reserved: u32,
}

/// [`Programme::flags`] bits.
pub mod programme_flags {
    /// This step cut to the camera on air.
    pub const CUT: u32 = 1 << 0;
    /// The ball's zone came from the master view's tracks of this step.
    pub const BALL_SEEN: u32 = 1 << 1;
    /// This step's cut was made as play entered a penalty area.
    pub const PLAY_ENTERED_AREA: u32 = 1 << 2;
}

impl Features {
    pub fn is_end_of_stream(&self) -> bool {
        self.flags & flags::END_OF_STREAM != 0
    }
}

impl PtzCommand {
    pub fn is_end_of_stream(&self) -> bool {
        self.flags & flags::END_OF_STREAM != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    // The layouts are a wire format: a change must come with a new type name, so pin them.
    #[test]
    fn message_layouts_are_pinned() {
        assert_eq!(size_of::<FrameStamp>(), 16);
        assert_eq!(size_of::<CameraId>(), 16);
        assert_eq!(size_of::<FrameHeader>(), 16 + 6 * 4 + 16 + 8 + 4 + 4);
        assert_eq!(offset_of!(FrameHeader, queue_us), 68);
        assert_eq!(offset_of!(FrameHeader, published_ns), 56);
        assert_eq!(offset_of!(FrameHeader, width), 16);
        assert_eq!(offset_of!(FrameHeader, camera), 40);
        assert_eq!(align_of::<FrameHeader>(), 8);
        assert_eq!(size_of::<PlayerBox>(), 16);
        assert_eq!(
            size_of::<Features>(),
            16 + 4 * 8
                + 4 * 19
                + MAX_PLAYERS * 16
                + 4
                + MAX_HULL_POINTS * 8
                + 8
                + 8
                + 4 * 19
                + 4 * 3
        );
        assert_eq!(offset_of!(Features, registration), 780);
        assert_eq!(offset_of!(Features, image_from_pitch), 796);
        assert_eq!(offset_of!(Features, pitch_fraction), 48);
        assert_eq!(offset_of!(Features, players), 48 + 4 * 19);
        assert_eq!(
            size_of::<PtzCommand>(),
            16 + 8 + 8 + 4 + 4 + 8 + 8 + 4 * 4 + 8 + 8 + 8
        );
        assert_eq!(offset_of!(PtzCommand, control_pid), 88);
        assert_eq!(offset_of!(PtzCommand, upstream_skipped_total), 80);
        assert_eq!(offset_of!(PtzCommand, pan_dps), 56);
        assert_eq!(size_of::<HeadPose>(), 16 + 4 * 4);
        assert_eq!(size_of::<Programme>(), 16 + 3 * 8 + 16 + 6 * 4);
        assert_eq!(offset_of!(Programme, on_air), 40);
        assert_eq!(offset_of!(Programme, up_mask), 72);
        assert_eq!(size_of::<TrackState>(), 4 * 12);
        assert_eq!(size_of::<BallTrack>(), 4 * 12);
        assert_eq!(size_of::<Tracks>(), 16 + 16 + 16 + MAX_TRACKS * 48 + 48);
        assert_eq!(offset_of!(Tracks, ball), 48 + MAX_TRACKS * 48);
        assert_eq!(offset_of!(Tracks, tracks), 48);
    }

    #[test]
    fn type_names_carry_a_version() {
        use iceoryx2::prelude::ZeroCopySend as _;
        for name in unsafe {
            [
                FrameHeader::type_name(),
                Features::type_name(),
                PlayerBox::type_name(),
                PtzCommand::type_name(),
                HeadPose::type_name(),
                FrameStamp::type_name(),
                Tracks::type_name(),
                TrackState::type_name(),
                BallTrack::type_name(),
            ]
        } {
            assert!(name.starts_with("pitchcam::"), "{name}");
            assert!(
                name.rsplit_once("/v")
                    .is_some_and(|(_, v)| v.parse::<u32>().is_ok()),
                "{name}"
            );
        }
    }

    fn header(width: u32, height: u32, stride_bytes: u32) -> FrameHeader {
        FrameHeader {
            width,
            height,
            stride_bytes,
            pixel_format: PixelFormat::Bgr8 as u32,
            ..FrameHeader::default()
        }
    }

    #[test]
    fn frame_header_accepts_a_payload_of_exactly_its_size() {
        assert_eq!(
            header(640, 360, 1920).validate(1920 * 360),
            Ok(PixelFormat::Bgr8)
        );
        assert_eq!(
            header(640, 360, 2048).validate(2048 * 360),
            Ok(PixelFormat::Bgr8)
        );
    }

    #[test]
    fn frame_header_rejects_wrong_sizes_and_formats() {
        assert!(matches!(
            header(640, 360, 1920).validate(1920 * 359),
            Err(FrameLayoutError::WrongPayloadSize {
                expected: 691200,
                actual: 689280,
                ..
            })
        ));
        assert!(matches!(
            header(640, 360, 1000).validate(1000 * 360),
            Err(FrameLayoutError::StrideTooShort { .. })
        ));
        assert!(matches!(
            header(0, 360, 0).validate(0),
            Err(FrameLayoutError::Empty { .. })
        ));
        let mut unknown = header(640, 360, 1920);
        unknown.pixel_format = 99;
        assert!(matches!(
            unknown.validate(1920 * 360),
            Err(FrameLayoutError::UnknownPixelFormat { value: 99, .. })
        ));
    }

    #[test]
    fn nv12_and_uyvy_frames_hold_their_planes_and_want_even_sides() {
        let mut nv12 = header(640, 360, 640);
        nv12.pixel_format = PixelFormat::Nv12 as u32;
        assert_eq!(nv12.validate(640 * 540), Ok(PixelFormat::Nv12));
        assert!(matches!(
            nv12.validate(640 * 360),
            Err(FrameLayoutError::WrongPayloadSize {
                expected: 345_600,
                ..
            })
        ));
        let mut uyvy = header(640, 360, 1280);
        uyvy.pixel_format = PixelFormat::Uyvy as u32;
        assert_eq!(uyvy.validate(1280 * 360), Ok(PixelFormat::Uyvy));
        uyvy.stride_bytes = 1279;
        assert!(matches!(
            uyvy.validate(1279 * 360),
            Err(FrameLayoutError::StrideTooShort {
                row_bytes: 1280,
                ..
            })
        ));
        for (format, w, h) in [
            (PixelFormat::Nv12, 641, 360),
            (PixelFormat::Nv12, 640, 361),
            (PixelFormat::Uyvy, 641, 360),
        ] {
            let odd = FrameHeader {
                pixel_format: format as u32,
                ..header(w, h, format.row_bytes(w as usize) as u32)
            };
            let bytes = format.row_bytes(w as usize) * format.rows(h as usize);
            assert!(
                matches!(odd.validate(bytes), Err(FrameLayoutError::OddSize { .. })),
                "{format:?} {w}x{h}"
            );
        }
        // UYVY takes an odd height; every format round-trips its wire value.
        assert!(PixelFormat::Uyvy.fits(640, 361));
        for format in PixelFormat::ALL {
            assert_eq!(PixelFormat::from_wire(format as u32), Some(format));
        }
    }

    #[test]
    fn end_of_stream_is_a_flag() {
        let mut h = header(1, 1, 3);
        assert!(!h.is_end_of_stream());
        h.flags |= flags::END_OF_STREAM;
        assert!(h.is_end_of_stream());
    }
}
