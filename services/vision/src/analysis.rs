//! The per-frame feature extractor of section 2 of the paper, in one call per frame:
//! 1. the frame is read in place at a reduced working resolution (nearest-neighbour
//!    decimation reads only the pixels it keeps);
//! 2. the pitch: a hue-saturation histogram learnt from the lower image at start, back-
//!    projected and thresholded; the convex hull of the largest regions is the pitch region;
//!    the histogram is updated from the pitch region without the players;
//! 3. players: regions inside the pitch region that are not pitch colour ([`players`]);
//! 4. skin: the same back-projection with a skin-colour prior;
//! 5. camera motion: KLT on pitch corners off the players ([`motion`]);
//! 6. shots: cuts from sudden changes of the visible pitch and of the colour histogram, and
//!    the shot type. A cut resets the motion estimate: no flow is reported across it.
//!
//! Buffers are allocated on the first frame and reused (OpenCV's own functions may still
//! allocate inside).

use opencv::core::{
    self, Mat, MatTrait, MatTraitConst, MatTraitConstManual, MatTraitManual, Point, Rect, Scalar,
    Size, Vector,
};
use opencv::imgproc;
use pitchcam_messages::PixelFormat;
use pitchcam_runtime::config::VisionConfig;

use crate::ball::{BallDetection, BallFinder};
use crate::borders::Borders;
use crate::colour::ColourModel;
use crate::field::{FieldRegistration, FixedCamera, HeadMount, Pose, Registration};
use crate::hist;
use crate::hs::{self, ColourCounts, HsBins, Likelihoods, Verdicts};
use crate::hsv;
use crate::masks;
use crate::motion::{MotionSettings, MotionTracker};
use crate::players::{Blob, PlayerFinder};
use crate::polygon;
use crate::reduce::{self, AreaMean};
use crate::yuv::YuvPicker;

/// Most player boxes one frame reports.
pub const MAX_PLAYERS: usize = pitchcam_messages::MAX_PLAYERS;
/// Most corners of the pitch hull one frame reports.
pub const MAX_HULL_POINTS: usize = pitchcam_messages::MAX_HULL_POINTS;

/// The field registration of a camera on a head that moves, of a fixed one, or of the
/// robot's own head (from the pose it reads back).
#[derive(Debug)]
enum Field {
    Moving(FieldRegistration),
    Fixed(FixedCamera),
    /// With the head's last read-back pose.
    Head(Box<HeadMount>, Option<Pose>),
}

/// How a shot frames the game, as vision sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Shot {
    #[default]
    Wide,
    Medium,
    CloseUp,
    OutOfField,
}

impl Shot {
    pub const ALL: [Shot; 4] = [Shot::Wide, Shot::Medium, Shot::CloseUp, Shot::OutOfField];

    /// The wire value of the features message.
    pub fn code(self) -> u32 {
        match self {
            Shot::Wide => pitchcam_messages::shot::WIDE,
            Shot::Medium => pitchcam_messages::shot::MEDIUM,
            Shot::CloseUp => pitchcam_messages::shot::CLOSE_UP,
            Shot::OutOfField => pitchcam_messages::shot::OUT_OF_FIELD,
        }
    }

    /// The name the simulator's ground truth uses.
    pub fn name(self) -> &'static str {
        match self {
            Shot::Wide => "wide",
            Shot::Medium => "medium",
            Shot::CloseUp => "close-up",
            Shot::OutOfField => "out-of-field",
        }
    }
}

/// The similarity transform of the camera's motion, in full-resolution pixels:
/// `x' = scale R(rotation) (x - c) + c + (centre_dx, centre_dy)` about the image centre `c`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CameraMotion {
    pub scale: f32,
    pub rotation_rad: f32,
    pub centre_dx_px: f32,
    pub centre_dy_px: f32,
    pub inliers: u32,
}

/// What one frame yields, in full-resolution pixels.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameAnalysis {
    /// Fraction of the image inside the pitch region (the hull).
    pub pitch_fraction: f32,
    /// Fraction of the image that is pitch colour.
    pub pitch_colour_fraction: f32,
    /// Mean motion of the tracked pitch points since the previous frame (the paper's flow).
    pub flow_dx_px: f32,
    pub flow_dy_px: f32,
    pub flow_points: u32,
    pub flow_valid: bool,
    pub motion: Option<CameraMotion>,
    /// Fraction of the image that is skin colour (off the pitch colour).
    pub skin_fraction: f32,
    /// A cut to another camera happened at this frame.
    pub cut: bool,
    pub shot: Shot,
    /// Width of ground across the image centre, metres, estimated from the players' size
    /// (`None` without players).
    pub framed_width_m: Option<f32>,
    /// The cut cues: the colour-histogram (Bhattacharyya) distance to the previous frame, and
    /// the share of tracked points that agreed on one motion (`None` without tracking).
    pub histogram_distance: f32,
    pub inlier_ratio: Option<f32>,
    /// The frame registered to the pitch, when registration is on (`vision.mount_m`).
    pub registration: Option<Registration>,
    /// The ball, when found (`vision.find_ball`).
    pub ball: Option<BallDetection>,
    /// Player boxes `[x0, y0, x1, y1]`, at most [`MAX_PLAYERS`] (nearest the camera first
    /// when there are more).
    pub players: Vec<[f32; 4]>,
    /// Player regions found before the cap.
    pub players_found: u32,
    /// Corners of the pitch region's hull, at most [`MAX_HULL_POINTS`].
    pub hull: Vec<[f32; 2]>,
}

/// The vision stage's state between frames.
#[derive(Debug)]
pub struct Vision {
    config: VisionConfig,
    small: Mat,
    hsv: Mat,
    /// The hue-saturation bins of the colour passes and of the pitch model, and the last
    /// pass's counts.
    bins: HsBins,
    verdicts: Verdicts,
    colour_counts: ColourCounts,
    likelihood: Mat,
    pitch_mask: Mat,
    region: Mat,
    track_mask: Mat,
    skin_mask: Mat,
    white_mask: Mat,
    gray: Mat,
    area_mean: AreaMean,
    gray_full: Mat,
    /// Picks the working size's pixels of a frame in NV12 or UYVY.
    yuv: YuvPicker,
    /// The whole frame in BGR, for the registration and the ball finder, when it came in
    /// another format.
    full_bgr: Mat,
    flow_mask: Mat,
    /// The track mask's columns the flow's mask takes.
    flow_columns: Vec<usize>,
    /// The pitch colour's outer regions' borders.
    borders: Borders,
    learn_mask: Mat,
    frame_hist: Mat,
    prev_hist: Mat,
    pitch: ColourModel,
    /// The skin-colour prior's likelihood per bin.
    skin: Likelihoods,
    players: PlayerFinder,
    motion: MotionTracker,
    blobs: Vec<Blob>,
    edge_points: Vec<Point>,
    hull_points: Vec<Point>,
    hull_poly: Vec<Point>,
    hull: polygon::Hull,
    simplify: polygon::Simplify,
    prev_pitch_fraction: Option<f32>,
    /// The field registration, when the camera's mount is configured (`vision.mount_m`).
    field: Option<Field>,
    /// The ball finder (`vision.find_ball`).
    ball: Option<BallFinder>,
    /// The players' boxes, full resolution (kept between frames): the registration leaves
    /// the markings under them out.
    people: Vec<[f32; 4]>,
    /// The pitch colour was learnt inside the registered pitch.
    pitch_learnt_on_registration: bool,
    /// Nanoseconds each step took on the last frame, in [`STEPS`] order.
    step_ns: [u64; STEPS.len()],
    /// The last frame's analysis ([`Self::analyse`]).
    last: FrameAnalysis,
}

/// The steps of [`Vision::process`], for the timing breakdown.
pub const STEPS: [&str; 8] = [
    "decimate+convert",
    "pitch",
    "players",
    "skin",
    "motion",
    "shots",
    "update",
    "registration+ball",
];

/// Across a cut the tracked points agree on no motion: on four 4-minute clips of four looks,
/// the share of them fitting one similarity was 0.00-0.05 at every real cut, and down to 0.40
/// in the steady shots of a dark, noisy one.
const MAX_CUT_INLIER_RATIO: f32 = 0.2;
/// Back-projection likelihood (of 255) above which a pixel is pitch colour.
const PITCH_THRESHOLD: f64 = 40.0;
const SKIN_THRESHOLD: f64 = 120.0;
/// Line markings are white: saturation below this (of 255), or of the grass's hue within
/// this (OpenCV hue units, degrees / 2) where they blend into it.
const WHITE_MAX_SATURATION: f64 = 40.0;
const LINE_HUE_SPREAD: f64 = 10.0;
/// Grey line markings are at least this much brighter (value, of 255) than the grass.
const LINE_BRIGHTER: f64 = 20.0;
/// The pitch colour learnt at start must be at least this saturated (0..1) and cover this
/// much of the lower image.
const MIN_GRASS_SATURATION: f64 = 0.2;
const MIN_GRASS_COVER: f64 = 0.5;
const MAX_GRASS_SPREAD: f64 = 0.1;
/// A region of pitch colour this large (fraction of the image) belongs to the pitch.
const PITCH_REGION_MIN: f64 = 0.01;

impl Vision {
    pub fn new(config: &VisionConfig) -> opencv::Result<Self> {
        Ok(Self {
            config: config.clone(),
            small: Mat::default(),
            hsv: Mat::default(),
            bins: HsBins::default(),
            verdicts: Verdicts::default(),
            colour_counts: ColourCounts::default(),
            likelihood: Mat::default(),
            pitch_mask: Mat::default(),
            region: Mat::default(),
            track_mask: Mat::default(),
            skin_mask: Mat::default(),
            white_mask: Mat::default(),
            gray: Mat::default(),
            area_mean: AreaMean::default(),
            gray_full: Mat::default(),
            yuv: YuvPicker::default(),
            full_bgr: Mat::default(),
            flow_mask: Mat::default(),
            flow_columns: Vec::new(),
            borders: Borders::default(),
            learn_mask: Mat::default(),
            frame_hist: Mat::default(),
            prev_hist: Mat::default(),
            pitch: ColourModel::new(),
            skin: ColourModel::skin_prior()?.likelihoods()?,
            players: PlayerFinder::new(config.min_player_height_px as f32)?,
            motion: MotionTracker::new(MotionSettings {
                max_points: config.max_points,
                min_points: config.min_points,
                seed_bands: config.seed_bands,
                inlier_px: 0.75,
            }),
            blobs: Vec::with_capacity(64),
            edge_points: Vec::new(),
            hull_points: Vec::new(),
            hull_poly: Vec::new(),
            hull: polygon::Hull::default(),
            simplify: polygon::Simplify::default(),
            prev_pitch_fraction: None,
            field: config
                .mount_m
                .map(|mount| -> opencv::Result<Field> {
                    Ok(if config.fixed_camera {
                        Field::Fixed(FixedCamera::new(mount, config.fov_range_deg)?)
                    } else {
                        Field::Moving(
                            FieldRegistration::new(mount, config.fov_range_deg)?
                                .with_other_mounts(&config.other_mounts_m),
                        )
                    })
                })
                .transpose()?,
            ball: config.find_ball.then(BallFinder::new),
            people: Vec::new(),
            pitch_learnt_on_registration: false,
            step_ns: [0; STEPS.len()],
            last: FrameAnalysis::default(),
        })
    }

    /// The pitch-colour mask from the back-projected likelihood.
    fn threshold_pitch(&mut self) -> opencv::Result<()> {
        imgproc::threshold(
            &self.likelihood,
            &mut self.pitch_mask,
            PITCH_THRESHOLD,
            255.0,
            imgproc::THRESH_BINARY,
        )?;
        Ok(())
    }

    /// How long each of [`STEPS`] took on the last frame, nanoseconds.
    pub fn step_ns(&self) -> &[u64; STEPS.len()] {
        &self.step_ns
    }

    /// The last frame's pitch region (the filled hull) at the working size.
    pub fn pitch_region(&self) -> &Mat {
        &self.region
    }

    /// The working size for a frame of `full` size: `work_width` wide at most, same aspect.
    fn work_size(&self, full: Size) -> Size {
        let w = (self.config.work_width as i32).min(full.width).max(16);
        let h = ((full.height as f64 * w as f64 / full.width as f64).round() as i32).max(1);
        Size::new(w, h)
    }

    /// Step one for a BGR frame: decimated to the working size and made HSV; gray for the
    /// flow.
    fn take_bgr(&mut self, frame: &Mat, work: Size, flow_factor: i32) -> opencv::Result<()> {
        // A frame whose working size divides it by 2, 3 or 4 (720p, 1080p): the decimated
        // image and the area-reduced gray in one pass (below, the same images in three), where
        // the processor's AVX2 makes the one pass the faster.
        if AreaMean::reduce_bgr_is_vectorised()
            && (2..=4).contains(&flow_factor)
            && work.width * flow_factor == frame.cols()
            && work.height * flow_factor == frame.rows()
            && frame.is_continuous()
        {
            self.area_mean
                .reduce_bgr(frame, flow_factor, &mut self.gray, &mut self.small)?;
            return hsv::bgr_to_hsv(&self.small, &mut self.hsv);
        }
        // A frame already at the working size is read where it lies.
        let small = if work == frame.size()? {
            frame
        } else {
            imgproc::resize(
                frame,
                &mut self.small,
                work,
                0.0,
                0.0,
                imgproc::INTER_NEAREST,
            )?;
            &self.small
        };
        hsv::bgr_to_hsv(small, &mut self.hsv)?;
        // Optical flow wants averaged pixels: a decimated pixel keeps the full compression
        // and sensor noise of the one it was taken from, which moved the estimate by 0.15 px
        // on a still camera. The gray image is area-reduced by a whole factor instead, to
        // the working width or above (OpenCV's vectorised halving; [`AreaMean`] for others).
        if flow_factor == 1 {
            imgproc::cvt_color(frame, &mut self.gray, imgproc::COLOR_BGR2GRAY, 0)?;
        } else {
            imgproc::cvt_color(frame, &mut self.gray_full, imgproc::COLOR_BGR2GRAY, 0)?;
            reduce_luma(
                &self.gray_full,
                flow_factor,
                &mut self.area_mean,
                &mut self.gray,
            )?;
        }
        Ok(())
    }

    /// Step one for an NV12 or UYVY frame: the working size's pixels picked and made BGR one
    /// by one ([`YuvPicker`]: the very image the BGR path gets from the frame converted whole,
    /// without converting the whole), then HSV; the flow's gray is the luma, area-reduced
    /// where it lies (NV12's plane; UYVY's every second byte).
    fn take_yuv(
        &mut self,
        frame: &Mat,
        format: PixelFormat,
        full: Size,
        work: Size,
        flow_factor: i32,
    ) -> opencv::Result<()> {
        self.yuv
            .pick_hsv(frame, format, full, work, &mut self.small, &mut self.hsv)?;
        match format {
            // The luma plane read where it lies, above the chroma: by the area mean without a
            // view of it (a `Mat` header, allocated) for factors over 2.
            PixelFormat::Nv12 if flow_factor > 2 => {
                self.area_mean
                    .reduce_top(frame, full.height, 0, flow_factor, &mut self.gray)?
            }
            PixelFormat::Nv12 => {
                let luma = Mat::roi(frame, Rect::new(0, 0, full.width, full.height))?;
                if flow_factor == 1 {
                    luma.copy_to(&mut self.gray)?;
                } else {
                    reduce_luma(&luma, flow_factor, &mut self.area_mean, &mut self.gray)?;
                }
            }
            _ => self
                .area_mean
                .reduce_channel(frame, 1, flow_factor, &mut self.gray)?,
        }
        Ok(())
    }

    /// Runs the field registration's full searches (a fixed camera's calibrations) on a thread
    /// of their own, off the frame path (the live worker; offline evaluation keeps them
    /// inline, where its results do not depend on timing).
    pub fn search_in_background(&mut self) -> std::io::Result<()> {
        self.field = match self.field.take() {
            Some(Field::Moving(field)) => Some(Field::Moving(field.search_in_background()?)),
            Some(Field::Fixed(field)) => Some(Field::Fixed(field.calibrate_in_background()?)),
            Some(Field::Head(head, pose)) => {
                Some(Field::Head(Box::new(head.search_in_background()?), pose))
            }
            None => None,
        };
        Ok(())
    }

    /// Registers the frames from the pose the robot's head reads back ([`Self::note_head_pose`]),
    /// calibrated against the markings: the robot's own view (`vision.head_pose`). Without a
    /// mount (`vision.mount_m`) or with a fixed camera, nothing changes.
    pub fn use_head_pose(&mut self) -> opencv::Result<()> {
        if let (Some(Field::Moving(_)), Some(mount)) = (&self.field, self.config.mount_m) {
            self.field = Some(Field::Head(
                Box::new(HeadMount::new(mount, self.config.fov_range_deg)?),
                None,
            ));
        }
        Ok(())
    }

    /// The robot head's latest read-back pose (pan, tilt, field of view, degrees), for the
    /// next frames. A non-finite one is refused.
    pub fn note_head_pose(&mut self, pose: Pose) {
        if let Some(Field::Head(_, last)) = &mut self.field
            && pose.pan_deg.is_finite()
            && pose.tilt_deg.is_finite()
            && pose.fov_deg.is_finite()
            && pose.fov_deg > 0.0
        {
            *last = Some(pose);
        }
    }

    /// Analyses one full-resolution BGR frame.
    pub fn process(&mut self, frame: &Mat) -> opencv::Result<FrameAnalysis> {
        self.process_frame(frame, PixelFormat::Bgr8)
    }

    /// Analyses one full-resolution frame in `format`, laid out as [`PixelFormat`] says (the
    /// `Mat` a frame view shows). NV12 and UYVY are read as they lie: luma for the flow, and
    /// only the working size's pixels made colour (the same pixels, the same colours, as the
    /// frame converted whole would give). The field
    /// registration and the ball finder read the full frame in BGR: with either on, a frame
    /// in another format is converted to BGR whole for them.
    pub fn process_frame(
        &mut self,
        frame: &Mat,
        format: PixelFormat,
    ) -> opencv::Result<FrameAnalysis> {
        let mut out = FrameAnalysis::default();
        self.analyse_into(frame, format, &mut out)?;
        Ok(out)
    }

    /// As [`Self::process_frame`], into the analysis this vision keeps: its lists of players
    /// and hull points keep their room from frame to frame (the worker's frame path, which
    /// allocates nothing of its own).
    pub fn analyse(&mut self, frame: &Mat, format: PixelFormat) -> opencv::Result<&FrameAnalysis> {
        let mut out = std::mem::take(&mut self.last);
        let result = self.analyse_into(frame, format, &mut out);
        self.last = out;
        result.map(|()| &self.last)
    }

    /// Analyses `frame` into `out`, whose lists are cleared and filled again.
    fn analyse_into(
        &mut self,
        frame: &Mat,
        format: PixelFormat,
        out: &mut FrameAnalysis,
    ) -> opencv::Result<()> {
        let (mut players, mut hull) = (
            std::mem::take(&mut out.players),
            std::mem::take(&mut out.hull),
        );
        players.clear();
        hull.clear();
        *out = FrameAnalysis {
            players,
            hull,
            ..FrameAnalysis::default()
        };
        let mut clock = StepClock::start();
        self.step_ns = [0; STEPS.len()];
        let full = Size::new(frame.cols(), format.height_of_rows(frame.rows()));
        let work = self.work_size(full);
        let scale = full.width as f32 / work.width as f32;
        let flow_factor = flow_factor(full, work);
        let flow_size = Size::new(full.width / flow_factor, full.height / flow_factor);
        match format {
            PixelFormat::Bgr8 => self.take_bgr(frame, work, flow_factor)?,
            PixelFormat::Nv12 | PixelFormat::Uyvy => {
                self.take_yuv(frame, format, full, work, flow_factor)?
            }
        }
        let pixels = (work.width * work.height) as f32;
        clock.mark(&mut self.step_ns, 0);

        // The pitch colour is learnt from the lower half of the picture, and once the field is
        // registered from its markings, again where the registration puts the pitch (below).
        if !self.pitch.is_learnt() {
            self.learn_pitch(work)?;
        }
        // The pitch and skin colours, and the counts of the cut and line tests, in one pass.
        let pitch = if self.pitch.is_learnt() {
            self.pitch.likelihoods()?
        } else {
            // No pitch colour known yet: nothing is pitch.
            Likelihoods::NONE
        };
        self.verdicts.fill(
            &self.bins,
            &pitch,
            PITCH_THRESHOLD,
            &self.skin,
            SKIN_THRESHOLD,
        );
        self.colour_counts = self.bins.pitch_and_skin(
            &self.hsv,
            &self.verdicts,
            &mut self.pitch_mask,
            &mut self.skin_mask,
        )?;
        out.pitch_colour_fraction = self.colour_counts.pitch_pixels as f32 / pixels;
        self.find_pitch_region(work)?;
        out.pitch_fraction = masks::count_set(&self.region)? as f32 / pixels;
        clock.mark(&mut self.step_ns, 1);

        // Players, and the track mask: the pitch region without them.
        let mut blobs = std::mem::take(&mut self.blobs);
        // Line-marking colour, relative to the grass: of the grass's hue (a thin line blends
        // into the grass around it: not pitch, yet grass-hued), or grey and brighter than the
        // grass. Players always show colours far from the grass's hue: shirt, skin, kit.
        hs::line_colour_mask(
            &self.hsv,
            self.colour_counts.pitch_mean(),
            LINE_HUE_SPREAD,
            WHITE_MAX_SATURATION,
            LINE_BRIGHTER,
            &mut self.white_mask,
        )?;
        self.players
            .find(&self.region, &self.pitch_mask, &self.white_mask, &mut blobs)?;
        masks::copy(&self.region, &mut self.track_mask)?;
        let (cols, rows) = (self.track_mask.cols(), self.track_mask.rows());
        let track_mask = self.track_mask.data_bytes_mut()?;
        for b in &blobs {
            clear_rect(
                track_mask,
                cols,
                rows,
                Rect::new(
                    b.x0 as i32 - 2,
                    b.y0 as i32 - 2,
                    b.width() as i32 + 4,
                    b.height() as i32 + 4,
                ),
            );
        }

        clock.mark(&mut self.step_ns, 2);
        // Skin (masked in the colour pass above), off the pitch colour.
        // Inside the pitch region (the crowd's faces are not a close-up), off the grass: the
        // player finder's candidates.
        masks::and(
            &self.skin_mask,
            self.players.candidates(),
            &mut self.likelihood,
        )?;
        out.skin_fraction = masks::count_set(&self.likelihood)? as f32 / pixels;

        clock.mark(&mut self.step_ns, 3);
        // Motion.
        let motion = if flow_size == work {
            self.motion.step(&self.gray, &self.track_mask)?
        } else {
            masks::resize_nearest(
                &self.track_mask,
                flow_size,
                &mut self.flow_columns,
                &mut self.flow_mask,
            )?;
            self.motion.step(&self.gray, &self.flow_mask)?
        };
        let flow_scale = flow_factor as f32;

        clock.mark(&mut self.step_ns, 4);
        // Cuts: the colour histogram and the visible pitch change at once, and the tracked
        // points stop agreeing on a motion (with half the colour change).
        let hist_distance = self.frame_histogram_distance()?;
        let pitch_jump = self
            .prev_pitch_fraction
            .map_or(0.0, |p| (out.pitch_fraction - p).abs());
        let inliers_lost =
            motion.is_some_and(|m| m.points < 8 || m.inlier_ratio < MAX_CUT_INLIER_RATIO);
        out.histogram_distance = hist_distance as f32;
        out.inlier_ratio = motion.map(|m| m.inlier_ratio);
        out.cut = self.prev_pitch_fraction.is_some()
            && (hist_distance > self.config.cut_histogram_distance
                || (pitch_jump as f64 > self.config.cut_pitch_jump && hist_distance > 0.1)
                || (inliers_lost && hist_distance > 0.5 * self.config.cut_histogram_distance));
        self.prev_pitch_fraction = Some(out.pitch_fraction);
        if out.cut {
            self.motion.reset();
            self.players.reset();
        } else {
            if let Some(m) = motion {
                out.flow_dx_px = m.mean_dx * flow_scale;
                out.flow_dy_px = m.mean_dy * flow_scale;
                out.flow_points = m.points;
                out.flow_valid = m.points >= self.config.min_flow_points;
                out.motion = m.similarity.map(|s| CameraMotion {
                    scale: s.scale,
                    rotation_rad: s.rotation_rad,
                    centre_dx_px: s.centre_dx * flow_scale,
                    centre_dy_px: s.centre_dy * flow_scale,
                    inliers: s.inliers,
                });
            }
            clock.mark(&mut self.step_ns, 5);
            // The pitch model follows the light: the pitch region without the players.
            if out.pitch_fraction > 0.15 {
                self.pitch.update(
                    &self.bins,
                    &self.hsv,
                    &self.track_mask,
                    self.config.pitch_update_rate,
                )?;
            }
        }

        clock.mark(&mut self.step_ns, 6);
        // Shot type.
        out.framed_width_m = self.framed_width_m(&blobs, work);
        out.shot = self.classify(out, work)?;
        clock.mark(&mut self.step_ns, 6);
        // The registration and the ball finder read the whole frame in BGR: a frame in another
        // format is converted once for both.
        if format != PixelFormat::Bgr8 && (self.field.is_some() || self.ball.is_some()) {
            pitchcam_messages::to_bgr(frame, format, &mut self.full_bgr)?;
        }
        if let Some(field) = &mut self.field {
            // After a cut the previous pose says nothing of this one: searched afresh.
            if out.cut {
                match field {
                    Field::Moving(field) => field.reset(),
                    Field::Head(head, _) => head.reset(),
                    Field::Fixed(_) => {}
                }
            }
            self.people.clear();
            self.people.extend(
                blobs
                    .iter()
                    .map(|b| [b.x0 * scale, b.y0 * scale, b.x1 * scale, b.y1 * scale]),
            );
            let frame = bgr_frame(frame, format, &self.full_bgr);
            let registration = match field {
                Field::Moving(field) => field.register(frame, &self.people)?,
                Field::Fixed(field) => field.register(frame, &self.people)?,
                Field::Head(head, pose) => head.register(frame, &self.people, *pose)?,
            };
            out.registration = Some(registration);
            if !self.pitch_learnt_on_registration
                && registration.state == crate::field::RegistrationState::Registered
                && let Some(h) = registration.image_from_pitch
            {
                // Learnt afresh; the old model is kept when the registered pitch teaches
                // nothing (a frame of players over most of it).
                let before = std::mem::take(&mut self.pitch);
                self.pitch_learnt_on_registration = self.learn_pitch_on(&h, scale, work)?;
                if !self.pitch_learnt_on_registration {
                    self.pitch = before;
                }
            }
        }
        if let Some(ball) = &mut self.ball {
            if out.cut {
                ball.reset();
            }
            let h = out
                .registration
                .filter(|r| r.state == crate::field::RegistrationState::Registered)
                .and_then(|r| r.image_from_pitch);
            out.ball = ball.find(bgr_frame(frame, format, &self.full_bgr), h.as_ref())?;
        }
        clock.mark(&mut self.step_ns, 7);

        out.players_found = blobs.len() as u32;
        // Nearest first (lowest feet) when there are more than the message holds.
        blobs.sort_by(|a, b| b.y1.total_cmp(&a.y1));
        out.players.extend(
            blobs
                .iter()
                .take(MAX_PLAYERS)
                .map(|b| [b.x0 * scale, b.y0 * scale, b.x1 * scale, b.y1 * scale]),
        );
        self.blobs = blobs;
        out.hull.extend(
            self.hull_poly
                .iter()
                .take(MAX_HULL_POINTS)
                .map(|p| [p.x as f32 * scale, p.y as f32 * scale]),
        );
        Ok(())
    }

    /// Learns the pitch colour from the lower half of the image: its dominant hue and
    /// saturation.
    fn learn_pitch(&mut self, work: Size) -> opencv::Result<()> {
        self.clear_learn_mask(work)?;
        let lower = Rect::new(
            0,
            work.height / 2,
            work.width,
            work.height - work.height / 2,
        );
        Mat::roi_mut(&mut self.learn_mask, lower)?.set_to_def(&Scalar::all(255.0))?;
        if !self.learn_pitch_from_mask()? {
            self.pitch.forget();
        }
        Ok(())
    }

    /// Learns the pitch colour inside the pitch's outline as a registration (`h`, full
    /// resolution; `scale` full pixels per working pixel) puts it: a wide fixed view shows the
    /// pitch as a band, with more of the duller ground round it than of grass in the lower
    /// half of the picture.
    fn learn_pitch_on(
        &mut self,
        h: &nalgebra::Matrix3<f64>,
        scale: f32,
        work: Size,
    ) -> opencv::Result<bool> {
        use crate::field::{LENGTH_M, WIDTH_M};
        let (hl, hw) = (LENGTH_M / 2.0, WIDTH_M / 2.0);
        let mut outline = Vector::<Point>::new();
        let steps = 32;
        for k in 0..4 * steps {
            let f = f64::from(k % steps) / f64::from(steps);
            let (x, y) = match k / steps {
                0 => (-hl + 2.0 * hl * f, -hw),
                1 => (hl, -hw + 2.0 * hw * f),
                2 => (hl - 2.0 * hl * f, hw),
                _ => (-hl, hw - 2.0 * hw * f),
            };
            let v = h * nalgebra::Vector3::new(x, y, 1.0);
            // A point behind the camera has no image; the outline goes round it.
            if v.z.abs() > 1e-12 && v.z * h[(2, 2)] > 0.0 {
                let clamp = |c: f64| (c / f64::from(scale)).clamp(-1e4, 1e4).round() as i32;
                outline.push(Point::new(clamp(v.x / v.z), clamp(v.y / v.z)));
            }
        }
        if outline.len() < 3 {
            return Ok(false);
        }
        self.clear_learn_mask(work)?;
        imgproc::fill_poly_def(
            &mut self.learn_mask,
            &Vector::<Vector<Point>>::from_iter([outline]),
            Scalar::all(255.0),
        )?;
        if core::count_non_zero(&self.learn_mask)? == 0 {
            return Ok(false);
        }
        self.learn_pitch_from_mask()
    }

    /// `self.learn_mask` empty, at the working size.
    fn clear_learn_mask(&mut self, work: Size) -> opencv::Result<()> {
        self.learn_mask = Mat::new_rows_cols_with_default(
            work.height,
            work.width,
            core::CV_8UC1,
            Scalar::all(0.0),
        )?;
        Ok(())
    }

    /// Learns the pitch colour from the pixels of `self.learn_mask`; `false` (and nothing
    /// learnt) when their dominant colour is not grass.
    fn learn_pitch_from_mask(&mut self) -> opencv::Result<bool> {
        if !self.pitch.learn(&self.bins, &self.hsv, &self.learn_mask)? {
            return Ok(false);
        }
        // Grass is a saturated colour covering most of the region. A picture whose dominant
        // colour is not (a crowd shot, a studio) teaches nothing: the next frame is tried.
        self.pitch
            .back_project(&self.bins, &self.hsv, &mut self.likelihood)?;
        self.threshold_pitch()?;
        let region = core::count_non_zero(&self.learn_mask)? as f64;
        let mut inside = Mat::default();
        core::bitwise_and_def(&self.pitch_mask, &self.learn_mask, &mut inside)?;
        let covered = core::count_non_zero(&inside)? as f64 / region.max(1.0);
        let spread = self.pitch.spread()?;
        let saturation = self.pitch.mean_saturation()?;
        if saturation < MIN_GRASS_SATURATION
            || covered < MIN_GRASS_COVER
            || spread > MAX_GRASS_SPREAD
        {
            tracing::debug!(covered, "no pitch colour in this region; learning again");
            self.pitch.forget();
            return Ok(false);
        }
        Ok(true)
    }

    /// The convex hull of the large pitch-colour regions, filled into `self.region`.
    fn find_pitch_region(&mut self, work: Size) -> opencv::Result<()> {
        if self.region.size()? != work {
            self.region = Mat::new_rows_cols_with_default(
                work.height,
                work.width,
                core::CV_8UC1,
                Scalar::all(0.0),
            )?;
        } else {
            self.region.data_bytes_mut()?.fill(0);
        }
        self.hull_poly.clear();
        self.borders.find(
            self.pitch_mask.data_bytes()?,
            self.pitch_mask.cols() as usize,
        );
        let min_area = PITCH_REGION_MIN * (work.width * work.height) as f64;
        self.edge_points.clear();
        for i in 0..self.borders.len() {
            let points = self.borders.border(i);
            if contour_area(points) >= min_area {
                self.edge_points.extend_from_slice(points);
            }
        }
        if self.edge_points.len() < 3 {
            return Ok(());
        }
        self.hull.of(&self.edge_points, &mut self.hull_points);
        polygon::fill_convex(
            self.region.data_bytes_mut()?,
            work.width as usize,
            work.height as usize,
            &self.hull_points,
        );
        // A simpler outline for the message: within a pixel or two of the hull.
        let mut eps = 1.5;
        self.simplify
            .closed(&self.hull_points, eps, &mut self.hull_poly);
        while self.hull_poly.len() > MAX_HULL_POINTS {
            eps *= 1.5;
            self.simplify
                .closed(&self.hull_points, eps, &mut self.hull_poly);
        }
        Ok(())
    }

    /// Bhattacharyya distance between this frame's and the previous frame's coarse
    /// hue-saturation histograms (0 the same, 1 disjoint).
    fn frame_histogram_distance(&mut self) -> opencv::Result<f64> {
        self.colour_counts.coarse_into(&mut self.frame_hist)?;
        let distance = if self.prev_hist.empty() {
            0.0
        } else {
            hist::bhattacharyya(
                self.frame_hist.data_typed::<f32>()?,
                self.prev_hist.data_typed::<f32>()?,
            )
        };
        std::mem::swap(&mut self.frame_hist, &mut self.prev_hist);
        Ok(distance)
    }

    /// Ground width across the image centre from the players' size: a player is 1.8 m tall.
    fn framed_width_m(&self, blobs: &[Blob], work: Size) -> Option<f32> {
        let height_px = match self.players.scale {
            Some(s) if blobs.len() >= 3 => s.height_at(work.height as f32 / 2.0),
            _ => {
                // Few players (a close-up): the tallest one.
                blobs
                    .iter()
                    .map(|b| b.height())
                    .fold(None, |m: Option<f32>, h| Some(m.map_or(h, |m| m.max(h))))?
            }
        };
        (height_px > 1.0).then(|| 1.8 * work.width as f32 / height_px)
    }

    fn classify(&self, out: &FrameAnalysis, work: Size) -> opencv::Result<Shot> {
        let centre = [work.width as f32 / 2.0, work.height as f32 / 2.0];
        let centre_on_pitch = polygon::contains(&self.hull_poly, centre);
        Ok(if out.pitch_fraction < 0.2 || !centre_on_pitch {
            Shot::OutOfField
        } else if out.skin_fraction as f64 > self.config.close_up_skin_fraction {
            Shot::CloseUp
        } else {
            match out.framed_width_m {
                Some(w) if w < 12.0 => Shot::CloseUp,
                Some(w) if w < 25.0 => Shot::Medium,
                _ => Shot::Wide,
            }
        })
    }
}

/// Times consecutive steps: each mark adds the time since the previous mark to a step.
struct StepClock(std::time::Instant);

impl StepClock {
    fn start() -> Self {
        Self(std::time::Instant::now())
    }

    fn mark(&mut self, steps: &mut [u64], step: usize) {
        let now = std::time::Instant::now();
        steps[step] += (now - self.0).as_nanos() as u64;
        self.0 = now;
    }
}

/// A one-channel image at full size area-reduced by `factor` (2 or more) into `out`:
/// OpenCV's vectorised halving, or [`AreaMean`] for other factors.
fn reduce_luma(
    luma: &(impl MatTraitConst + core::ToInputArray),
    factor: i32,
    area_mean: &mut AreaMean,
    out: &mut Mat,
) -> opencv::Result<()> {
    if factor == 2 {
        let half = Size::new(luma.cols() / 2, luma.rows() / 2);
        imgproc::resize(luma, out, half, 0.0, 0.0, imgproc::INTER_AREA)
    } else {
        area_mean.reduce(luma, factor, out)
    }
}

/// The frame itself when it is BGR, else its conversion `full_bgr`.
fn bgr_frame<'a>(frame: &'a Mat, format: PixelFormat, full_bgr: &'a Mat) -> &'a Mat {
    if format == PixelFormat::Bgr8 {
        frame
    } else {
        full_bgr
    }
}

/// The whole factor by which the frame is area-reduced for optical flow: the largest that
/// divides both sides (OpenCV's fast path, each flow pixel the mean of a whole block) and
/// keeps the flow image at least as wide as the working width. A 1280x720 frame is halved
/// (640x360); a 1920x1080 one is divided by three, to the same 640x360.
fn flow_factor(full: Size, work: Size) -> i32 {
    (1..=reduce::MAX_FACTOR.min(full.width.max(1)))
        .take_while(|f| full.width / f >= work.width && full.height / f >= 16)
        .filter(|f| full.width % f == 0 && full.height % f == 0)
        .last()
        .unwrap_or(1)
}

/// Clears the pixels of `rect` in a continuous one-byte image of `cols` x `rows`, clipped to
/// it: what `imgproc::rectangle` fills (thickness -1) for a box of positive sides.
fn clear_rect(image: &mut [u8], cols: i32, rows: i32, rect: Rect) {
    let (x0, x1) = (rect.x.max(0), (rect.x + rect.width).min(cols));
    let (y0, y1) = (rect.y.max(0), (rect.y + rect.height).min(rows));
    if x0 >= x1 {
        return;
    }
    for y in y0..y1 {
        let at = (y * cols) as usize;
        image[at + x0 as usize..at + x1 as usize].fill(0);
    }
}

/// The area inside a closed contour, as `imgproc::contour_area` (not oriented) computes it:
/// the shoelace sum in the same order, in `f64`.
fn contour_area(points: &[Point]) -> f64 {
    let Some(&last) = points.last() else {
        return 0.0;
    };
    if points.len() < 3 {
        return 0.0;
    }
    let mut prev = last;
    let mut area = 0.0;
    for &p in points {
        area += f64::from(prev.x as f32) * f64::from(p.y as f32)
            - f64::from(prev.y as f32) * f64::from(p.x as f32);
        prev = p;
    }
    (area * 0.5).abs()
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::MatTraitConstManual;

    #[test]
    fn a_cleared_box_is_what_opencvs_filled_rectangle_clears() {
        let (cols, rows) = (29, 21);
        let mut state = 7u32;
        let mut draw = |n: i32| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 16) as i32 % n
        };
        for _ in 0..400 {
            // Boxes inside, across and beyond every edge.
            let rect = Rect::new(draw(45) - 8, draw(37) - 8, 1 + draw(20), 1 + draw(20));
            let mut want =
                Mat::new_rows_cols_with_default(rows, cols, core::CV_8UC1, Scalar::all(255.0))
                    .unwrap();
            let mut got = want.clone();
            imgproc::rectangle(&mut want, rect, Scalar::all(0.0), -1, imgproc::LINE_8, 0).unwrap();
            clear_rect(got.data_bytes_mut().unwrap(), cols, rows, rect);
            assert_eq!(
                got.data_bytes().unwrap(),
                want.data_bytes().unwrap(),
                "{rect:?}"
            );
        }
    }

    #[test]
    fn a_contours_area_is_opencvs() {
        let mut image =
            Mat::new_rows_cols_with_default(90, 120, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let mut state = 11u32;
        for b in image.data_bytes_mut().unwrap() {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            *b = if (state >> 24) < 150 { 255 } else { 0 };
        }
        let mut contours = Vector::<Vector<Point>>::new();
        imgproc::find_contours(
            &image,
            &mut contours,
            imgproc::RETR_LIST,
            imgproc::CHAIN_APPROX_SIMPLE,
            Point::new(0, 0),
        )
        .unwrap();
        assert!(contours.len() > 20, "{} contours", contours.len());
        for contour in &contours {
            let want = imgproc::contour_area(&contour, false).unwrap();
            assert_eq!(contour_area(contour.as_slice()).to_bits(), want.to_bits());
        }
        assert_eq!(contour_area(&[]), 0.0);
        assert_eq!(contour_area(&[Point::new(3, 4), Point::new(9, 1)]), 0.0);
    }

    #[test]
    fn flow_factor_divides_both_sides_down_to_the_working_width() {
        let work = Size::new(640, 360);
        let cases = [
            ((1280, 720), 2),
            ((1920, 1080), 3),
            ((3840, 2160), 6),
            ((640, 360), 1),
            ((1000, 563), 1),
            ((1440, 1080), 2),
        ];
        for ((w, h), want) in cases {
            let got = flow_factor(Size::new(w, h), work);
            assert_eq!(got, want, "{w}x{h}");
        }
        // Never below the working width, whatever the factors.
        assert_eq!(flow_factor(Size::new(1290, 720), work), 2);
        assert_eq!(flow_factor(Size::new(1279, 720), work), 1);
    }
}
