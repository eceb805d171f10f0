//! The football simulator: a match (synthetic or replayed), a stadium, broadcast cameras
//! driven by camera operators through a motor model, a director who cuts between them, and
//! ground truth for every frame. Frames are rendered straight into a destination image (in
//! the pipeline, a frame's shared-memory sample).

pub mod camera;
pub mod cameraman;
pub mod director;
pub mod football;
pub mod judge;
pub mod pitch;
pub mod render;
pub mod replay;

use std::path::PathBuf;
use std::str::FromStr;

pub use camera::{PtzCamera, PtzState, focal_px};
pub use cameraman::{Operator, Style, Subject};
pub use director::{CameraRole, Director};
pub use football::{MatchState, Person, Side, SyntheticMatch};
pub use judge::{FramingJudge, Judged, role_of_style};
pub use pitch::{PitchLook, PitchTexture};
pub use pitchcam_ptz::{AxisLimits, MotorLimits, PtzHead};
pub use render::{
    BALL_RADIUS_M, ImageBox, Kit, PERSON_HEIGHT_M, RenderError, RenderedScene, Renderer, SceneLook,
    bgr_to_hsv, hsv_to_bgr,
};
pub use replay::{Replay, ReplayError};

use nalgebra::{Point2, Point3};
use opencv::core::Mat;
use serde::Serialize;

/// Why the simulator cannot run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error(transparent)]
    Replay(#[from] ReplayError),
    #[error("unknown match {0:?}: expected \"synthetic\" or \"hawkeye:PATH\" (a .centroids file)")]
    UnknownMatch(String),
    #[error(
        "unknown feed {0:?}: expected \"main\", \"broadcast\", \"master\", \"tight\", \"behind-goal\" or \"crowd\""
    )]
    UnknownFeed(String),
    #[error("unknown cameraman {0:?}: expected \"classic\" or \"broadcast\"")]
    UnknownCameraman(String),
    #[error("frame {asked} was asked after frame {current}: the simulation only goes forward")]
    Backwards { asked: u64, current: u64 },
    #[error(transparent)]
    Config(#[from] pitchcam_runtime::ConfigError),
}

/// Where the players come from.
#[derive(Debug, Clone)]
pub enum MatchSource {
    Synthetic(Box<SyntheticMatch>),
    Replay(Box<Replay>),
}

impl MatchSource {
    /// `synthetic` (seeded) or `hawkeye:PATH` (a Hawk-Eye `.centroids` file, with its `.ball`).
    pub fn open(spec: &str, seed: u64) -> Result<Self, SimError> {
        if spec == "synthetic" {
            Ok(Self::Synthetic(Box::new(SyntheticMatch::new(seed))))
        } else if let Some(path) = spec.strip_prefix("hawkeye:") {
            Ok(Self::Replay(Box::new(Replay::hawkeye(&PathBuf::from(
                path,
            ))?)))
        } else {
            Err(SimError::UnknownMatch(spec.to_owned()))
        }
    }

    pub fn advance_to(&mut self, t_secs: f64) -> &MatchState {
        match self {
            Self::Synthetic(m) => m.advance_to(t_secs),
            Self::Replay(r) => r.advance_to(t_secs),
        }
    }
}

/// Which picture the feed shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeedKind {
    /// The main camera only: the cameraman's picture, no cuts.
    Main,
    /// The director's cut between all cameras.
    Broadcast,
    /// The master view: one fixed wide camera that sees the whole pitch
    /// ([`PtzCamera::master`]).
    Master,
    /// One other broadcast camera only (tight, behind-goal or crowd), as its operator films:
    /// its picture, no cuts.
    Camera(CameraRole),
}

impl FromStr for FeedKind {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        match s {
            "main" => Ok(Self::Main),
            "broadcast" => Ok(Self::Broadcast),
            "master" => Ok(Self::Master),
            "tight" => Ok(Self::Camera(CameraRole::Tight)),
            "behind-goal" => Ok(Self::Camera(CameraRole::BehindGoal)),
            "crowd" => Ok(Self::Camera(CameraRole::Crowd)),
            _ => Err(SimError::UnknownFeed(s.to_owned())),
        }
    }
}

/// The main camera's operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Cameraman {
    /// 40 m behind the near touchline, 15 m up, framing wide ([`Style::WIDE`]).
    #[default]
    Classic,
    /// Calibrated to a real match's main camera ([`Style::BROADCAST`]).
    Broadcast,
}

impl FromStr for Cameraman {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        match s {
            "classic" => Ok(Self::Classic),
            "broadcast" => Ok(Self::Broadcast),
            _ => Err(SimError::UnknownCameraman(s.to_owned())),
        }
    }
}

impl Cameraman {
    pub fn name(self) -> &'static str {
        match self {
            Self::Classic => "classic",
            Self::Broadcast => "broadcast",
        }
    }

    /// The main camera he drives, at its starting pose.
    pub fn camera(self, width: u32, height: u32) -> PtzCamera {
        match self {
            Self::Classic => PtzCamera::main_broadcast(width, height),
            Self::Broadcast => PtzCamera::main_calibrated(width, height),
        }
    }

    pub fn style(self) -> Style {
        match self {
            Self::Classic => Style::WIDE,
            Self::Broadcast => Style::BROADCAST,
        }
    }
}

/// A simulated feed's settings.
#[derive(Debug, Clone)]
pub struct SimConfig {
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub seed: u64,
    pub feed: FeedKind,
    /// `synthetic` or `hawkeye:PATH`.
    pub match_spec: String,
    pub look: SceneLook,
    /// Drive the main camera at this constant pan, tilt and zoom velocity (degrees per second)
    /// instead of by its operator; `None`: the operator films the play.
    pub main_motion: Option<[f64; 3]>,
    /// The main camera's operator.
    pub cameraman: Cameraman,
}

impl SimConfig {
    /// The simulator a pipeline's `[source]` describes: the one place the source configuration
    /// becomes a simulation, for the grabber's feed and the robot camera's view alike. A
    /// lighting drift spreads over `source.frames` (no drift without a frame count).
    pub fn from_source(source: &pitchcam_runtime::config::SourceConfig) -> Result<Self, SimError> {
        // PipelineConfig::validate() requires size and rate for the sim source; these
        // defaults serve only callers that skipped it.
        let (width, height) = (source.width.unwrap_or(1280), source.height.unwrap_or(720));
        let fps = source.fps.unwrap_or(25.0);
        let clip_secs = source.frames.map_or(0.0, |n| n as f64 / fps);
        Ok(Self {
            width,
            height,
            fps,
            seed: source.seed,
            feed: source.feed.parse()?,
            match_spec: source.match_spec.clone(),
            look: SceneLook::from_config(&source.look, clip_secs)?,
            main_motion: None,
            cameraman: source.cameraman.parse()?,
        })
    }

    pub fn new(width: u32, height: u32, fps: f64, seed: u64) -> Self {
        Self {
            width,
            height,
            fps,
            seed,
            feed: FeedKind::Main,
            match_spec: "synthetic".into(),
            look: SceneLook::default(),
            main_motion: None,
            cameraman: Cameraman::Classic,
        }
    }
}

/// How a shot frames the game.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShotType {
    Wide,
    Medium,
    CloseUp,
    OutOfField,
}

/// Ground truth of one person in one frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PersonTruth {
    pub id: u32,
    pub team: Side,
    pub number: u32,
    pub x_m: f64,
    pub y_m: f64,
    /// `[x0, y0, x1, y1]` in pixels, clipped to the image.
    pub bbox: ImageBox,
    pub visible: bool,
    /// Fraction of the box hidden behind people nearer the camera, 0..1.
    pub occluded: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BallTruth {
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub bbox: ImageBox,
    /// In the image and at most half hidden behind people nearer the camera.
    pub visible: bool,
    /// Fraction of the box hidden behind people nearer the camera, 0..1.
    pub occluded: f64,
}

/// Ground truth of one frame, one JSON line in a `.truth.jsonl` file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameTruth {
    pub frame: u64,
    pub time: f64,
    pub camera: &'static str,
    pub pan_deg: f64,
    pub tilt_deg: f64,
    pub fov_deg: f64,
    /// The director cut to this camera at this frame.
    pub cut: bool,
    pub shot: ShotType,
    /// Width of ground the frame spans at the image centre, metres (0 when the centre ray
    /// does not meet the ground): the shot's framing.
    pub framed_width_m: f64,
    /// The ground-plane homography of this frame: pixels (homogeneous) from pitch metres.
    pub image_from_pitch: [[f64; 3]; 3],
    pub players: Vec<PersonTruth>,
    pub ball: BallTruth,
}

impl FrameTruth {
    pub fn ptz(&self) -> PtzState {
        PtzState {
            pan_deg: self.pan_deg,
            tilt_deg: self.tilt_deg,
            fov_deg: self.fov_deg,
        }
    }
}

fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

/// The simulated world seen through any camera: the match and the renderer. The broadcast
/// feed looks at it through its operators' cameras, the robot camera through its own head.
#[derive(Debug)]
pub struct SceneView {
    renderer: Renderer,
    game: MatchSource,
    fps: f64,
}

impl SceneView {
    pub fn new(config: &SimConfig) -> Result<Self, SimError> {
        Ok(Self {
            renderer: Renderer::new(&config.look, config.seed)?,
            game: MatchSource::open(&config.match_spec, config.seed)?,
            fps: config.fps,
        })
    }

    /// The match at frame `frame` (frames go forward).
    pub fn state_at(&mut self, frame: u64) -> &MatchState {
        self.game.advance_to(frame as f64 / self.fps)
    }

    /// Renders frame `frame` of the match as `camera` sees it into `dst`.
    pub fn render(
        &mut self,
        frame: u64,
        camera: &PtzCamera,
        dst: &mut Mat,
    ) -> Result<(MatchState, RenderedScene), SimError> {
        let state = self.state_at(frame).clone();
        let rendered = self.renderer.render(camera, Some(&state), dst)?;
        self.renderer.apply_light(frame as f64 / self.fps, dst)?;
        Ok((state, rendered))
    }
}

/// The simulated broadcast: match, operators, director and renderer.
#[derive(Debug)]
pub struct SimFeed {
    config: SimConfig,
    view: SceneView,
    operators: Vec<(CameraRole, Operator)>,
    director: Director,
    /// The frame the operators and director have reached.
    frame: u64,
    cut: bool,
}

/// The broadcast camera of `role` as it starts, at `width` x `height`: its mount and first
/// pose.
pub fn broadcast_camera(
    role: CameraRole,
    width: u32,
    height: u32,
    cameraman: Cameraman,
) -> Option<PtzCamera> {
    broadcast_cameras(width, height, 0, cameraman)
        .into_iter()
        .find(|(r, _)| *r == role)
        .map(|(_, op)| op.camera)
}

/// Where each of the broadcast feed's cameras stands, metres: the stadium's mounts, as an
/// installer measures them.
pub fn broadcast_mounts() -> Vec<(CameraRole, Point3<f64>)> {
    broadcast_cameras(16, 9, 0, Cameraman::Classic)
        .into_iter()
        .map(|(role, op)| (role, op.camera.position_m))
        .collect()
}

fn broadcast_cameras(
    width: u32,
    height: u32,
    seed: u64,
    cameraman: Cameraman,
) -> Vec<(CameraRole, Operator)> {
    let limits = MotorLimits::default();
    let at = |x: f64, y: f64, z: f64, pan_deg: f64, tilt_deg: f64, fov_deg: f64| PtzCamera {
        position_m: Point3::new(x, y, z),
        ptz: PtzState {
            pan_deg,
            tilt_deg,
            fov_deg,
        },
        width,
        height,
    };
    let behind_goal_style = Style {
        fov_range_deg: [22.0, 55.0],
        reframe_every_secs: 0.0,
        ..Style::WIDE
    };
    vec![
        (
            CameraRole::Main,
            Operator::new(
                cameraman.camera(width, height),
                &limits,
                cameraman.style(),
                Subject::Play,
                seed,
            ),
        ),
        (
            CameraRole::Tight,
            Operator::new(
                at(-6.0, -58.0, 9.0, 0.0, -10.0, 6.0),
                &limits,
                Style::TIGHT,
                Subject::Carrier,
                seed + 1,
            ),
        ),
        (
            CameraRole::BehindGoal,
            Operator::new(
                at(-64.0, 0.0, 6.0, 90.0, -8.0, 40.0),
                &limits,
                behind_goal_style,
                Subject::Play,
                seed + 2,
            ),
        ),
        (
            CameraRole::Crowd,
            Operator::new(
                at(30.0, -37.0, 1.5, 0.0, 5.0, 10.0),
                &limits,
                Style::WIDE,
                Subject::Fixed(PtzState {
                    pan_deg: 0.0,
                    tilt_deg: 5.0,
                    fov_deg: 10.0,
                }),
                seed + 3,
            ),
        ),
    ]
}

impl SimFeed {
    pub fn new(config: &SimConfig) -> Result<Self, SimError> {
        let mut operators =
            broadcast_cameras(config.width, config.height, config.seed, config.cameraman);
        if let Some(velocity) = config.main_motion {
            let (role, main) = &mut operators[0];
            debug_assert_eq!(*role, CameraRole::Main);
            *main = Operator::new(
                main.camera.clone(),
                &MotorLimits::default(),
                Style::WIDE,
                Subject::Constant(velocity),
                config.seed,
            );
        }
        let mut feed = Self {
            view: SceneView::new(config)?,
            operators,
            director: Director::new(config.seed),
            config: config.clone(),
            frame: 0,
            cut: false,
        };
        let state = feed.view.state_at(0).clone();
        for (_, op) in &mut feed.operators {
            op.step(&state, 0.0, 0.0);
        }
        Ok(feed)
    }

    fn operator(&self, role: CameraRole) -> &Operator {
        let i = CameraRole::ALL.iter().position(|r| *r == role).unwrap_or(0);
        &self.operators[i].1
    }

    /// The camera of `role`.
    pub fn camera(&self, role: CameraRole) -> &PtzCamera {
        &self.operator(role).camera
    }

    /// Runs the match, the operators and the director forward to `frame`, without rendering.
    pub fn advance_to(&mut self, frame: u64) -> Result<(), SimError> {
        if frame < self.frame {
            return Err(SimError::Backwards {
                asked: frame,
                current: self.frame,
            });
        }
        let dt = 1.0 / self.config.fps;
        while self.frame < frame {
            self.frame += 1;
            let t = self.frame as f64 * dt;
            let state = self.view.state_at(self.frame);
            for (_, op) in &mut self.operators {
                op.step(state, t, dt);
            }
            self.cut = match self.config.feed {
                FeedKind::Main | FeedKind::Master | FeedKind::Camera(_) => false,
                FeedKind::Broadcast => self.director.step(state, t).1,
            };
        }
        Ok(())
    }

    /// The match at the frame reached ([`Self::advance_to`]).
    pub fn state(&mut self) -> &MatchState {
        self.view.state_at(self.frame)
    }

    /// The camera on air at the frame reached: the director's choice on a broadcast feed, the
    /// feed's own camera on one camera's feed, the main camera otherwise.
    pub fn on_air(&self) -> CameraRole {
        match self.config.feed {
            FeedKind::Main | FeedKind::Master => CameraRole::Main,
            FeedKind::Camera(role) => role,
            FeedKind::Broadcast => self.director.on_air(),
        }
    }

    /// Renders frame `frame` (frames go forward) into `dst` and returns its ground truth.
    pub fn render(&mut self, frame: u64, dst: &mut Mat) -> Result<FrameTruth, SimError> {
        self.advance_to(frame)?;
        let t = frame as f64 / self.config.fps;
        if self.config.feed == FeedKind::Master {
            // A fixed camera: nothing moves it, nothing blurs.
            let camera = PtzCamera::master(self.config.width, self.config.height);
            let (state, rendered) = self.view.render(frame, &camera, dst)?;
            return Ok(self.truth(
                frame,
                t,
                ("master", ShotType::Wide),
                &camera,
                &state,
                &rendered,
            ));
        }
        let role = self.on_air();
        let camera = self.camera(role).clone();
        let (state, rendered) = self.view.render(frame, &camera, dst)?;
        if self.config.look.exposure_secs > 0.0 {
            let (pan_dps, tilt_dps, _) = self.operator(role).velocity_dps();
            self.view
                .renderer
                .blur_motion(&camera, pan_dps, tilt_dps, dst)?;
        }
        Ok(self.truth(
            frame,
            t,
            (role.name(), shot_type(role, &camera)),
            &camera,
            &state,
            &rendered,
        ))
    }

    fn truth(
        &self,
        frame: u64,
        t: f64,
        (name, shot): (&'static str, ShotType),
        camera: &PtzCamera,
        state: &MatchState,
        rendered: &RenderedScene,
    ) -> FrameTruth {
        let occluded = occlusion(camera, state, &rendered.people);
        let players = state
            .people
            .iter()
            .zip(&rendered.people)
            .zip(occluded)
            .map(|((p, bbox), occluded)| PersonTruth {
                id: p.id,
                team: p.side,
                number: p.number,
                x_m: round(p.position_m[0], 3),
                y_m: round(p.position_m[1], 3),
                bbox: bbox.map(|b| b.map(|v| round(v, 2))),
                visible: bbox.is_some(),
                occluded: round(occluded, 3),
            })
            .collect();
        let [bx, by, bz] = state.ball_m;
        let ball_occluded = ball_occlusion(camera, state, &rendered.people, rendered.ball);
        let ptz = camera.ptz;
        FrameTruth {
            frame,
            time: round(t, 6),
            camera: name,
            pan_deg: round(ptz.pan_deg, 4),
            tilt_deg: round(ptz.tilt_deg, 4),
            fov_deg: round(ptz.fov_deg, 4),
            cut: self.cut && frame == self.frame,
            shot,
            framed_width_m: round(framed_width_m(camera).unwrap_or(0.0), 3),
            image_from_pitch: {
                let h = camera.image_from_pitch();
                [0, 1, 2].map(|r| [0, 1, 2].map(|c| round(h[(r, c)], 6)))
            },
            players,
            ball: BallTruth {
                x_m: round(bx, 3),
                y_m: round(by, 3),
                z_m: round(bz, 3),
                bbox: rendered.ball.map(|b| b.map(|v| round(v, 2))),
                visible: rendered.ball.is_some() && ball_occluded <= 0.5,
                occluded: round(ball_occluded, 3),
            },
        }
    }
}

/// Width of ground the image spans at its centre, metres: the distance to the ground point
/// the centre ray meets, times the width of the view at unit distance. `None` when the centre
/// ray does not meet the ground.
pub fn framed_width_m(camera: &PtzCamera) -> Option<f64> {
    let centre = Point2::new(camera.width as f64 / 2.0, camera.height as f64 / 2.0);
    let ground = camera.back_project_to_ground(&centre)?;
    let distance = (Point3::new(ground.x, ground.y, 0.0) - camera.position_m).norm();
    Some(distance * camera.width as f64 / camera.focal_px())
}

/// Framing thresholds of the shot types, metres of ground across the image centre: a wide
/// shot shows play (25 m and more), a medium shot a group of players, a close-up one or two.
pub const WIDE_SHOT_MIN_WIDTH_M: f64 = 25.0;
pub const MEDIUM_SHOT_MIN_WIDTH_M: f64 = 12.0;

/// The shot type: out of field when the camera is the crowd camera or the image centre does
/// not look at the pitch, otherwise by the framing (the width of ground across the image
/// centre), as a broadcaster names shots by how large people appear in them.
pub fn shot_type(role: CameraRole, camera: &PtzCamera) -> ShotType {
    let centre = Point2::new(camera.width as f64 / 2.0, camera.height as f64 / 2.0);
    let on_pitch = camera.back_project_to_ground(&centre).is_some_and(|g| {
        g.x.abs() <= pitch::LENGTH_M / 2.0 + 2.0 && g.y.abs() <= pitch::WIDTH_M / 2.0 + 2.0
    });
    match framed_width_m(camera) {
        _ if role == CameraRole::Crowd || !on_pitch => ShotType::OutOfField,
        Some(w) if w >= WIDE_SHOT_MIN_WIDTH_M => ShotType::Wide,
        Some(w) if w >= MEDIUM_SHOT_MIN_WIDTH_M => ShotType::Medium,
        _ => ShotType::CloseUp,
    }
}

/// For each person, the fraction of its image box covered by the boxes of people nearer the
/// camera.
fn occlusion(camera: &PtzCamera, state: &MatchState, boxes: &[ImageBox]) -> Vec<f64> {
    let distance = |i: usize| {
        let [x, y] = state.people[i].position_m;
        (Point3::new(x, y, 0.0) - camera.position_m).norm()
    };
    (0..boxes.len())
        .map(|i| match boxes[i] {
            Some(b) => covered_share(
                b,
                (0..boxes.len())
                    .filter(|&j| j != i && distance(j) < distance(i))
                    .filter_map(|j| boxes[j]),
            ),
            None => 0.0,
        })
        .collect()
}

/// The fraction of the ball's image box covered by the boxes of people nearer the camera
/// than the ball (the renderer draws them over it).
fn ball_occlusion(
    camera: &PtzCamera,
    state: &MatchState,
    people: &[ImageBox],
    ball: ImageBox,
) -> f64 {
    let Some(b) = ball else { return 0.0 };
    let [bx, by, bz] = state.ball_m;
    let ball_distance = (Point3::new(bx, by, bz.max(BALL_RADIUS_M)) - camera.position_m).norm();
    covered_share(
        b,
        state
            .people
            .iter()
            .zip(people)
            .filter(|(p, _)| {
                let [x, y] = p.position_m;
                (Point3::new(x, y, 0.0) - camera.position_m).norm() < ball_distance
            })
            .filter_map(|(_, b)| *b),
    )
}

/// The share of box `b` covered by any of `over` (sampled on an 8 x 8 grid inside `b`).
fn covered_share(b: [f64; 4], over: impl Iterator<Item = [f64; 4]>) -> f64 {
    let over: Vec<[f64; 4]> = over
        .filter(|o| o[0] < b[2] && o[2] > b[0] && o[1] < b[3] && o[3] > b[1])
        .collect();
    if over.is_empty() {
        return 0.0;
    }
    let mut covered = 0;
    for gy in 0..8 {
        for gx in 0..8 {
            let x = b[0] + (gx as f64 + 0.5) / 8.0 * (b[2] - b[0]);
            let y = b[1] + (gy as f64 + 0.5) / 8.0 * (b[3] - b[1]);
            if over
                .iter()
                .any(|o| x >= o[0] && x < o[2] && y >= o[1] && y < o[3])
            {
                covered += 1;
            }
        }
    }
    f64::from(covered) / 64.0
}
