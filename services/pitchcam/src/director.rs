//! The director offline: learn it (`learn-director`) and score it (`director eval`) against
//! the simulator's director on held-out matches and a real broadcast's held-out half.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use pitchcam_director::broadcast::{self, BroadcastRuns};
use pitchcam_director::score::{
    agreement, complete_lengths, cuts, cuts_matched, ks_distance, unmatched,
};
use pitchcam_director::{
    AREA_CUT_WINDOW_S, AreaWatch, Director, DirectorModel, LEFT_AREA, Labelled, Provenance, zone_of,
};
use pitchcam_sim::{CameraRole, FeedKind, PtzCamera, SceneView, SimConfig, SimFeed};
use serde::Serialize;

/// The simulated broadcasts' frame rate.
const FPS: f64 = 25.0;
/// SkillCorner's structured data in the data folder.
const SKILLCORNER: &str = "skillcorner_structured_data.json";
/// SkillCorner's match data beside it: the ball's object.
const SKILLCORNER_MATCH: &str = "skillcorner_match_data.json";
/// How late vision's ball may show play entering a penalty area, seconds: in the master
/// view at 640x360 (seeds 1-2 x 300 s, 12 entries), 0 to 3 frames after the truth's, once 9;
/// in the broadcast's own pictures later still, the ball seldom found behind the goal.
const VIDEO_ENTRY_LAG_S: f64 = 0.2;
/// What makes a learnt director's seed differ from the match's.
const DIRECTOR_SEED: u64 = 0x5eed_d1ec;

#[derive(Debug, clap::Args)]
pub struct LearnDirectorArgs {
    /// Where to write the director (versioned JSON, written atomically).
    #[arg(long)]
    pub model: PathBuf,
    /// The first simulated match whose director's cut is learnt from.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
    /// How many matches (seeds SEED, SEED+1, ...).
    #[arg(long, default_value_t = 8, allow_negative_numbers = true)]
    pub matches: u64,
    /// Seconds of each.
    #[arg(long, default_value_t = 600.0, allow_negative_numbers = true)]
    pub secs: f64,
    /// The folder holding SkillCorner's Bayern-Dortmund sample (scripts/fetch-data puts it
    /// in data/kloppy); the main camera's runs of its first half are learnt from.
    #[arg(long, default_value = "data/kloppy")]
    pub data: PathBuf,
    /// What tells which camera was on air: `truth`, the simulator's director's choice as its
    /// ground truth says, or `video`, the pictures alone (the broadcast feed rendered at
    /// --video-size and analysed by vision: its cuts, shot types and the registration's
    /// mount; the ball where vision places it on the pitch, in the view --ball-from names).
    #[arg(long, value_enum, default_value_t = LabelsFrom::Truth)]
    pub labels: LabelsFrom,
    /// The broadcast feed's size when --labels video, WIDTHxHEIGHT (the master view's too).
    #[arg(long, default_value = "640x360", value_parser = crate::parse_size)]
    pub video_size: (u32, u32),
    /// Where the ball's zone comes from when --labels video: `master`, the master view (the
    /// fixed wide camera that sees the whole pitch, rendered beside the broadcast and
    /// analysed by vision), or `broadcast`, the broadcast's own pictures (whose camera
    /// changes at each cut, and may not show the ball at all).
    #[arg(long, value_enum, default_value_t = BallFrom::Master)]
    pub ball_from: BallFrom,
}

/// Which pictures the ball is placed on the pitch from, learning from video.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BallFrom {
    /// The master view: one fixed wide camera on the whole pitch.
    Master,
    /// The broadcast feed itself.
    Broadcast,
}

/// Where the learnt cuts and cameras come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LabelsFrom {
    /// The simulator's director's choice, from its ground truth.
    Truth,
    /// The broadcast feed's pictures, through vision.
    Video,
}

#[derive(Debug, clap::Args)]
pub struct DirectorEvalArgs {
    /// The director file (`pitchcam learn-director`).
    #[arg(long, default_value = "models/director.model")]
    pub model: PathBuf,
    /// The first held-out simulated match (none learnt from).
    #[arg(long, default_value_t = 1001, allow_negative_numbers = true)]
    pub seed: u64,
    /// How many held-out matches.
    #[arg(long, default_value_t = 4, allow_negative_numbers = true)]
    pub matches: u64,
    /// Seconds of each.
    #[arg(long, default_value_t = 600.0, allow_negative_numbers = true)]
    pub secs: f64,
    /// The folder holding SkillCorner's sample; the main camera's runs of its second half
    /// are scored against.
    #[arg(long, default_value = "data/kloppy")]
    pub data: PathBuf,
    /// Write the report here as well as to stdout.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Write the first held-out match's programmes (the simulator's director's, the learnt
    /// director's, each baseline's) here, CSV: t_s and the camera on air of each.
    #[arg(long)]
    pub timeline: Option<PathBuf>,
    /// Plot the first held-out match's first five minutes here, PNG: the camera on air of
    /// the simulator's director and of the learnt director (both profiles).
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

fn check_matches(seed: u64, matches: u64, secs: f64) -> anyhow::Result<()> {
    if !(1..=256).contains(&matches) {
        bail!("--matches {matches}: give 1 to 256 matches");
    }
    if seed.checked_add(matches).is_none() {
        bail!("--seed {seed} with --matches {matches}: the seeds would pass u64's maximum");
    }
    if !(secs.is_finite() && (30.0..=7200.0).contains(&secs)) {
        bail!("--secs {secs}: give 30 to 7200 seconds a match");
    }
    Ok(())
}

fn state_of(role: CameraRole) -> usize {
    CameraRole::ALL.iter().position(|r| *r == role).unwrap_or(0)
}

/// The ball on the pitch, `[x, y]` metres.
fn ball_of(state: &pitchcam_sim::MatchState) -> [f64; 2] {
    [state.ball_m[0], state.ball_m[1]]
}

/// A simulated broadcast: the camera its director put on air, and the ball on the pitch, at
/// each frame (the match run without rendering).
fn director_cut(seed: u64, secs: f64) -> anyhow::Result<Labelled> {
    let mut config = SimConfig::new(64, 36, FPS, seed);
    config.feed = FeedKind::Broadcast;
    let mut feed = SimFeed::new(&config).context("the simulator")?;
    let frames = (secs * FPS).round() as u64;
    let (mut on_air, mut ball) = (Vec::new(), Vec::new());
    for frame in 0..frames {
        feed.advance_to(frame).context("the simulator")?;
        on_air.push(state_of(feed.on_air()));
        ball.push(Some(ball_of(feed.state())));
    }
    Ok(Labelled {
        fps: FPS,
        on_air,
        ball,
        // The truth's ball: play is seen entering the frame it enters.
        entry_lag_s: 0.0,
    })
}

/// One shot's frames, as vision saw them.
#[derive(Debug, Default, Clone, Copy)]
struct ShotVotes {
    frames: u32,
    wide: u32,
    out_of_field: u32,
    /// Frames registered from the main camera's mount, and from another (behind the goal).
    on_main_mount: u32,
    on_other_mount: u32,
}

impl ShotVotes {
    fn add(&mut self, a: &pitchcam_vision::FrameAnalysis) {
        use pitchcam_vision::Shot;
        use pitchcam_vision::field::RegistrationState;
        self.frames += 1;
        match a.shot {
            Shot::Wide => self.wide += 1,
            Shot::OutOfField => self.out_of_field += 1,
            Shot::Medium | Shot::CloseUp => {}
        }
        if let Some(r) = &a.registration
            && r.state == RegistrationState::Registered
        {
            if r.mount == 0 {
                self.on_main_mount += 1;
            } else {
                self.on_other_mount += 1;
            }
        }
    }

    /// The camera of a shot after one by `previous`: a director never cuts to the camera on
    /// air, so a shot that looks like the last one's camera (a tight camera zoomed out
    /// looks like the main one) is put down to the other camera it most looks like.
    fn camera_after(&self, previous: Option<CameraRole>) -> CameraRole {
        let first = self.camera();
        if Some(first) != previous {
            return first;
        }
        match first {
            CameraRole::Main => CameraRole::Tight,
            CameraRole::Tight | CameraRole::BehindGoal => CameraRole::Main,
            CameraRole::Crowd if 2 * self.wide >= self.frames => CameraRole::Main,
            CameraRole::Crowd => CameraRole::Tight,
        }
    }

    /// The camera these frames were most likely filmed by: the crowd camera's pictures are
    /// off the pitch; the behind-goal camera's register from its mount; the main camera's
    /// are wide; the tight camera's are not.
    fn camera(&self) -> CameraRole {
        if 2 * self.out_of_field > self.frames {
            CameraRole::Crowd
        } else if self.on_other_mount > self.on_main_mount {
            CameraRole::BehindGoal
        } else if 2 * self.wide >= self.frames {
            CameraRole::Main
        } else {
            CameraRole::Tight
        }
    }
}

/// What vision made of one simulated broadcast, beside its truth.
struct SeenCut {
    seen: Labelled,
    truth: Vec<usize>,
    truth_zone: Vec<Option<usize>>,
    cuts_seen: u64,
}

/// The vision settings of the simulated broadcast: the main camera's mount, and the
/// behind-goal camera's searched after each cut (as `sim render --feed broadcast` writes
/// them: an installer knows where the cameras stand).
fn broadcast_vision(w: u32, h: u32) -> pitchcam_runtime::config::VisionConfig {
    let mut v = mounted_vision(&pitchcam_sim::Cameraman::Classic.camera(w, h));
    v.other_mounts_m = pitchcam_sim::broadcast_mounts()
        .into_iter()
        .filter(|(role, _)| matches!(role, CameraRole::BehindGoal))
        .map(|(_, p)| [p.x, p.y, p.z])
        .collect();
    v
}

/// Vision's settings for `camera`'s pictures: its mount known, its field of view within the
/// range searched, the ball found.
fn mounted_vision(camera: &PtzCamera) -> pitchcam_runtime::config::VisionConfig {
    let mut v = pitchcam_runtime::config::VisionConfig::default();
    let p = camera.position_m;
    v.mount_m = Some([p.x, p.y, p.z]);
    let [lo, hi] = v.fov_range_deg;
    v.fov_range_deg = [lo.min(camera.ptz.fov_deg), hi.max(camera.ptz.fov_deg * 1.1)];
    v.find_ball = true;
    v
}

/// The master view of a simulated match: the fixed wide camera on the whole pitch
/// ([`PtzCamera::master`]), rendered from the same match as the broadcast and analysed by
/// vision as the master pipeline's is (its mount known, a fixed camera, the ball found).
struct MasterView {
    scene: SceneView,
    camera: PtzCamera,
    vision: pitchcam_vision::Vision,
    img: opencv::core::Mat,
}

impl MasterView {
    fn new(config: &SimConfig) -> anyhow::Result<Self> {
        use opencv::core::{CV_8UC3, Mat, Scalar};
        let (w, h) = (config.width, config.height);
        let camera = PtzCamera::master(w, h);
        let mut v = mounted_vision(&camera);
        v.fixed_camera = true;
        Ok(Self {
            scene: SceneView::new(config).context("the simulator's master view")?,
            vision: pitchcam_vision::Vision::new(&v)?,
            img: Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0))?,
            camera,
        })
    }

    /// Where vision places the ball on the pitch in frame `frame`'s master view, if it
    /// finds it.
    fn ball_at(&mut self, frame: u64) -> anyhow::Result<Option<[f64; 2]>> {
        self.scene
            .render(frame, &self.camera, &mut self.img)
            .context("the simulator's master view")?;
        let a = self.vision.process(&self.img)?;
        Ok(a.ball.as_ref().and_then(|b| b.ground_m))
    }
}

/// A simulated broadcast seen as video: each frame rendered and analysed by vision, the
/// frames between two of vision's cuts one shot, each shot put down to the camera its
/// pictures point to ([`ShotVotes::camera`]). The simulator's choice is kept beside, to say
/// how often the pictures told it.
fn director_cut_from_video(
    seed: u64,
    secs: f64,
    (w, h): (u32, u32),
    ball_from: BallFrom,
) -> anyhow::Result<SeenCut> {
    use opencv::core::{CV_8UC3, Mat, Scalar};
    let mut config = SimConfig::new(w, h, FPS, seed);
    config.feed = FeedKind::Broadcast;
    let mut feed = SimFeed::new(&config).context("the simulator")?;
    let mut vision = pitchcam_vision::Vision::new(&broadcast_vision(w, h))?;
    let mut img = Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0))?;
    let mut master = match ball_from {
        BallFrom::Master => Some(MasterView::new(&config)?),
        BallFrom::Broadcast => None,
    };
    let frames = (secs * FPS).round() as usize;
    let (mut truth, mut truth_zone) = (Vec::with_capacity(frames), Vec::with_capacity(frames));
    // The ball where vision places it on the pitch, held while it is not seen.
    let (mut ball, mut last_ball) = (Vec::with_capacity(frames), None);
    // Each shot's first frame and votes.
    let mut shots: Vec<(usize, ShotVotes)> = vec![(0, ShotVotes::default())];
    for frame in 0..frames {
        feed.render(frame as u64, &mut img)
            .context("the simulator")?;
        truth.push(state_of(feed.on_air()));
        truth_zone.push(zone_of(Some(feed.state().ball_m[0])));
        let a = vision.process(&img)?;
        let seen_at = match &mut master {
            Some(m) => m.ball_at(frame as u64)?,
            None => a.ball.as_ref().and_then(|b| b.ground_m),
        };
        if let Some(at) = seen_at {
            last_ball = Some(at);
        }
        ball.push(last_ball);
        if a.cut && frame > 0 {
            shots.push((frame, ShotVotes::default()));
        }
        if let Some((_, votes)) = shots.last_mut() {
            votes.add(&a);
        }
    }
    let mut on_air = vec![state_of(CameraRole::Main); frames];
    let mut previous = None;
    for (i, (start, votes)) in shots.iter().enumerate() {
        let end = shots.get(i + 1).map_or(frames, |(next, _)| *next);
        let camera = votes.camera_after(previous);
        on_air[*start..end].fill(state_of(camera));
        previous = Some(camera);
    }
    Ok(SeenCut {
        seen: Labelled {
            fps: FPS,
            on_air,
            ball,
            entry_lag_s: VIDEO_ENTRY_LAG_S,
        },
        truth,
        truth_zone,
        cuts_seen: shots.len() as u64 - 1,
    })
}

/// How well the pictures told the camera on air.
#[derive(Debug, Serialize)]
pub struct VideoLabels {
    pub size: String,
    /// Which pictures the ball was placed from.
    pub ball_from: BallFrom,
    pub frames: u64,
    /// Of the frames, the share whose camera the pictures told right.
    pub agreement_with_truth: f64,
    pub cuts_seen: u64,
    pub cuts_true: u64,
    /// Of the frames, the share with a zone (the ball placed on the pitch once at least),
    /// and the share whose zone is the truth's.
    pub zone_known: f64,
    pub zone_agreement_with_truth: f64,
    /// Per camera: its frames on air (truth), and the share of them told right.
    pub cameras: Vec<CameraTold>,
}

#[derive(Debug, Serialize)]
pub struct CameraTold {
    pub camera: String,
    pub frames: u64,
    pub recall: Option<f64>,
}

fn video_labels(size: (u32, u32), ball_from: BallFrom, seen: &[SeenCut]) -> VideoLabels {
    let (mut right, mut total) = (0u64, 0u64);
    let mut per = vec![(0u64, 0u64); CameraRole::ALL.len()];
    let mut cuts_true = 0u64;
    let (mut zone_known, mut zone_right) = (0u64, 0u64);
    for s in seen {
        for (ours, theirs) in s.seen.zones().zip(&s.truth_zone) {
            zone_known += u64::from(ours.is_some());
            zone_right += u64::from(ours.is_some() && ours == *theirs);
        }
        for (ours, theirs) in s.seen.on_air.iter().zip(&s.truth) {
            total += 1;
            per[*theirs].0 += 1;
            if ours == theirs {
                right += 1;
                per[*theirs].1 += 1;
            }
        }
        cuts_true += cuts(&s.truth).len() as u64;
    }
    let share = |a: u64, b: u64| (b > 0).then(|| (a as f64 / b as f64 * 1000.0).round() / 1000.0);
    VideoLabels {
        size: format!("{}x{}", size.0, size.1),
        ball_from,
        frames: total,
        agreement_with_truth: share(right, total).unwrap_or(0.0),
        cuts_seen: seen.iter().map(|s| s.cuts_seen).sum(),
        cuts_true,
        zone_known: share(zone_known, total).unwrap_or(0.0),
        zone_agreement_with_truth: share(zone_right, total).unwrap_or(0.0),
        cameras: CameraRole::ALL
            .iter()
            .zip(per)
            .map(|(role, (frames, told))| CameraTold {
                camera: role.name().to_owned(),
                frames,
                recall: share(told, frames),
            })
            .collect(),
    }
}

fn skillcorner_runs(data: &Path, period: u8) -> anyhow::Result<(PathBuf, BroadcastRuns)> {
    let path = data.join(SKILLCORNER);
    if !path.exists() {
        bail!(
            "{} is missing: scripts/fetch-data puts SkillCorner's Bayern-Dortmund sample (from the kloppy wheel) in {}",
            path.display(),
            data.display()
        );
    }
    let runs = broadcast::main_camera_runs(&path, period, Some(skillcorner_ball(data)?))?;
    Ok((path, runs))
}

/// The ball's trackable object in SkillCorner's match data beside the tracking file.
fn skillcorner_ball(data: &Path) -> anyhow::Result<u64> {
    #[derive(serde::Deserialize)]
    struct Ball {
        trackable_object: u64,
    }
    #[derive(serde::Deserialize)]
    struct MatchData {
        ball: Ball,
    }
    let path = data.join(SKILLCORNER_MATCH);
    let bytes = std::fs::read(&path).with_context(|| {
        format!(
            "{}: cannot read SkillCorner's match data (scripts/fetch-data puts it there)",
            path.display()
        )
    })?;
    let m: MatchData = serde_json::from_slice(&bytes).with_context(|| {
        format!(
            "{}: not SkillCorner match data with the ball's object",
            path.display()
        )
    })?;
    Ok(m.ball.trackable_object)
}

#[derive(Debug, Serialize)]
pub struct LearnReport {
    pub model: PathBuf,
    pub seeds: Vec<u64>,
    pub secs_per_match: f64,
    pub sim_shots: u64,
    pub broadcast_runs_on: u64,
    pub broadcast_runs_off: u64,
    pub labels: LabelsFrom,
    /// With --labels video: how well the pictures told the camera on air.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub video: Option<VideoLabels>,
    /// Per camera: the mean shot length of each profile, seconds.
    pub mean_shot_s: Vec<MeanShot>,
}

#[derive(Debug, Serialize)]
pub struct MeanShot {
    pub camera: String,
    pub simulator: Option<f64>,
    pub broadcast: Option<f64>,
}

/// `pitchcam learn-director`.
pub fn learn(args: &LearnDirectorArgs) -> anyhow::Result<LearnReport> {
    check_matches(args.seed, args.matches, args.secs)?;
    let (path, runs) = skillcorner_runs(&args.data, 1)?;
    let seeds: Vec<u64> = (args.seed..args.seed + args.matches).collect();
    let (recordings, video) = match args.labels {
        LabelsFrom::Truth => (
            seeds
                .iter()
                .map(|s| director_cut(*s, args.secs))
                .collect::<anyhow::Result<Vec<_>>>()?,
            None,
        ),
        LabelsFrom::Video => {
            let (w, h) = args.video_size;
            if !(160..=3840).contains(&w) || !(90..=2160).contains(&h) {
                bail!("--video-size {w}x{h}: give 160x90 to 3840x2160");
            }
            let seen = seeds
                .iter()
                .map(|s| director_cut_from_video(*s, args.secs, args.video_size, args.ball_from))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let told = video_labels(args.video_size, args.ball_from, &seen);
            (seen.into_iter().map(|s| s.seen).collect(), Some(told))
        }
    };
    let states = CameraRole::ALL
        .iter()
        .map(|r| r.name().to_owned())
        .collect();
    let provenance = Provenance {
        seeds: seeds.clone(),
        secs_per_match: args.secs,
        sim_shots: 0,
        broadcast_file: path.display().to_string(),
        broadcast_runs_on: runs.on_s.len() as u64,
        broadcast_runs_off: runs.off_s.len() as u64,
        labels: match args.labels {
            LabelsFrom::Truth => "truth".into(),
            LabelsFrom::Video => format!(
                "video {}x{}, the ball from the {} view",
                args.video_size.0,
                args.video_size.1,
                match args.ball_from {
                    BallFrom::Master => "master",
                    BallFrom::Broadcast => "broadcast",
                }
            ),
        },
    };
    let model = DirectorModel::learn(
        states,
        state_of(CameraRole::Main),
        &recordings,
        &runs,
        provenance,
    )?;
    model.save(&args.model)?;
    let mean = |profile: &str, s: usize| model.profile(profile).and_then(|p| p.mean_s(s));
    Ok(LearnReport {
        model: args.model.clone(),
        seeds,
        secs_per_match: args.secs,
        sim_shots: model.provenance.sim_shots,
        broadcast_runs_on: model.provenance.broadcast_runs_on,
        broadcast_runs_off: model.provenance.broadcast_runs_off,
        labels: args.labels,
        video,
        mean_shot_s: model
            .states
            .iter()
            .enumerate()
            .map(|(s, name)| MeanShot {
                camera: name.clone(),
                simulator: mean("simulator", s),
                broadcast: mean("broadcast", s),
            })
            .collect(),
    })
}

/// How one programme compares with the simulator's director's and the real broadcast's.
#[derive(Debug, Clone, Serialize)]
pub struct Figures {
    /// The share of frames with the same camera on air as the simulator's director.
    pub agreement: f64,
    /// Of the simulator's director's cuts, the share this programme cuts within 1 s of.
    pub cut_timing_within_1s: Option<f64>,
    /// KS distance between this programme's shot lengths (every camera) and the simulator's
    /// director's.
    pub ks_simulator: Option<f64>,
    /// KS distance between this programme's main-camera runs and the real broadcast's
    /// held-out half.
    pub ks_skillcorner: Option<f64>,
    /// Of the simulator's director's cuts to the camera behind the goal, the share this
    /// programme cuts there within 1 s of.
    pub behind_goal_cuts_within_1s: Option<f64>,
    /// Of those cuts, the ones the simulator's director made as play entered the left
    /// penalty area (within [`AREA_CUT_WINDOW_S`] of it): how many, and the share this
    /// programme cuts behind the goal within 1 s of.
    pub area_cuts: u64,
    pub area_cuts_within_1s: Option<f64>,
    /// Those this programme missed, by what it had on air as play entered the area: the
    /// main camera (it did not cut from it), or another (the simulator's director cuts
    /// behind the goal only from a wide shot).
    pub area_cuts_missed_on_main: u64,
    pub area_cuts_missed_elsewhere: u64,
    /// Of those missed elsewhere, the ones with the behind-goal camera on air already: the
    /// camera the simulator's director cut to was on air all the same.
    pub area_cuts_missed_behind_goal_on_air: u64,
    /// This programme's cuts behind the goal as play entered the area (within
    /// [`AREA_CUT_WINDOW_S`]), and of them the share the simulator's director made within
    /// 1 s of.
    pub own_area_cuts: u64,
    pub own_area_cuts_matched: Option<f64>,
    /// Its shortest complete shot, seconds.
    pub shortest_shot_s: Option<f64>,
    /// Its main-camera runs: how many, and p10/p50/p90, seconds.
    pub main_runs: u64,
    pub main_runs_p10_p50_p90_s: Option<[f64; 3]>,
    /// The share of frames on the main camera.
    pub main_share: f64,
}

#[derive(Debug, Serialize)]
pub struct Learnt {
    /// Each figure from the profile made for its comparison: agreement, cut timing,
    /// `ks_simulator` and the cuts as play entered the area from the simulator profile,
    /// `ks_skillcorner` from the broadcast one.
    pub agreement: f64,
    pub cut_timing_within_1s: Option<f64>,
    pub ks_simulator: Option<f64>,
    pub ks_skillcorner: Option<f64>,
    pub area_cuts_within_1s: Option<f64>,
    /// Every figure of each profile.
    pub simulator: Figures,
    pub broadcast: Figures,
}

#[derive(Debug, Serialize)]
pub struct Baselines {
    /// The main camera throughout.
    pub always_main: Figures,
    /// Main, then each other camera in turn, back to main between, each held for its mean
    /// shot length (the simulator profile's); of the orders, the one that agreed best on the
    /// first match learnt from.
    pub fixed_rotation: Figures,
    pub fixed_rotation_order: Vec<String>,
}

#[derive(Debug, Serialize)]
pub struct EvalReport {
    pub model: PathBuf,
    pub held_out_seeds: Vec<u64>,
    pub secs_per_match: f64,
    /// The simulator's director on the held-out matches.
    pub reference: Figures,
    /// An independent programme with the learnt director's shares of each camera would agree
    /// with the simulator's director this often (the sum over cameras of the two shares'
    /// product): what agreement chance alone gives.
    pub chance_agreement: f64,
    pub skillcorner: SkillcornerHalf,
    pub learnt: Learnt,
    pub baselines: Baselines,
}

#[derive(Debug, Serialize)]
pub struct SkillcornerHalf {
    pub file: String,
    pub period: u8,
    pub main_runs: u64,
    pub main_runs_p10_p50_p90_s: Option<[f64; 3]>,
    pub cut_aways: u64,
}

fn quantiles(v: &[f64]) -> Option<[f64; 3]> {
    if v.is_empty() {
        return None;
    }
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    Some([q(0.1), q(0.5), q(0.9)])
}

/// The learnt director's programme over a recorded match's play, every camera up.
fn programme(model: &DirectorModel, profile: &str, seed: u64, rec: &Labelled) -> Vec<usize> {
    let mut director = match Director::new(model.clone(), profile, seed ^ DIRECTOR_SEED, 0.0) {
        Some(d) => d,
        None => return vec![model.main; rec.on_air.len()],
    };
    let up = vec![true; model.states.len()];
    rec.ball
        .iter()
        .enumerate()
        .map(|(frame, ball)| {
            director
                .step(frame as f64 / rec.fps, *ball, &up)
                .camera
                .unwrap_or(model.main)
        })
        .collect()
}

/// A fixed rotation: main, then `order[0]`, main, `order[1]`, ..., each for `mean_s[state]`.
fn rotation(order: &[usize], main: usize, mean_s: &[f64], frames: usize) -> Vec<usize> {
    let mut cycle = Vec::new();
    for &c in order {
        cycle.push(main);
        cycle.push(c);
    }
    let mut out = Vec::with_capacity(frames);
    let mut k = 0usize;
    while out.len() < frames {
        let state = cycle[k % cycle.len()];
        let n = ((mean_s[state] * FPS).round() as usize).max(1);
        out.extend(std::iter::repeat_n(state, n));
        k += 1;
    }
    out.truncate(frames);
    out
}

fn figures(
    ours: &[Vec<usize>],
    refs: &[Labelled],
    main: usize,
    behind_goal: usize,
    real_on_s: &[f64],
) -> Figures {
    let window = FPS.round() as usize;
    let (mut same, mut frames, mut main_frames) = (0usize, 0usize, 0usize);
    let (mut matched, mut ref_cuts, mut bg_matched, mut bg_cuts) = (0.0, 0usize, 0.0, 0usize);
    let (mut area_matched, mut area_cuts) = (0.0, 0usize);
    let (mut own_matched, mut own_area_cuts) = (0.0, 0usize);
    let (mut missed_on_main, mut missed_elsewhere, mut missed_there) = (0u64, 0u64, 0u64);
    let area_window = (AREA_CUT_WINDOW_S * FPS).round() as usize;
    let (mut lengths, mut ref_lengths, mut main_runs) = (Vec::new(), Vec::new(), Vec::new());
    for (prog, rec) in ours.iter().zip(refs) {
        let n = prog.len().min(rec.on_air.len());
        same += (agreement(prog, &rec.on_air) * n as f64).round() as usize;
        frames += n;
        main_frames += prog.iter().filter(|s| **s == main).count();
        let (rc, oc) = (cuts(&rec.on_air), cuts(prog));
        if let Some(share) = cuts_matched(&rc, &oc, window) {
            matched += share * rc.len() as f64;
            ref_cuts += rc.len();
        }
        let to_bg = |p: &[usize], c: &[usize]| -> Vec<usize> {
            c.iter().copied().filter(|&f| p[f] == behind_goal).collect()
        };
        let (rb, ob) = (to_bg(&rec.on_air, &rc), to_bg(prog, &oc));
        if let Some(share) = cuts_matched(&rb, &ob, window) {
            bg_matched += share * rb.len() as f64;
            bg_cuts += rb.len();
        }
        let entries = left_area_entries(rec);
        let at_entry = |c: &[usize]| -> Vec<usize> {
            c.iter()
                .copied()
                .filter(|&f| entries.iter().any(|&e| f >= e && f <= e + area_window))
                .collect()
        };
        let (ra, oa) = (at_entry(&rb), at_entry(&ob));
        if let Some(share) = cuts_matched(&ra, &ob, window) {
            area_matched += share * ra.len() as f64;
            area_cuts += ra.len();
        }
        for f in unmatched(&ra, &ob, window) {
            let entry = entries.iter().rev().find(|&&e| e <= f).copied();
            match entry.and_then(|e| prog.get(e)) {
                Some(&on_air) if on_air == main => missed_on_main += 1,
                Some(&on_air) => {
                    missed_elsewhere += 1;
                    missed_there += u64::from(on_air == behind_goal);
                }
                None => missed_elsewhere += 1,
            }
        }
        if let Some(share) = cuts_matched(&oa, &rb, window) {
            own_matched += share * oa.len() as f64;
            own_area_cuts += oa.len();
        }
        lengths.extend(complete_lengths(prog, FPS, None));
        ref_lengths.extend(complete_lengths(&rec.on_air, FPS, None));
        main_runs.extend(complete_lengths(prog, FPS, Some(main)));
    }
    let share = |k: f64, n: usize| (n > 0).then(|| k / n as f64);
    Figures {
        agreement: if frames > 0 {
            same as f64 / frames as f64
        } else {
            0.0
        },
        cut_timing_within_1s: share(matched, ref_cuts),
        ks_simulator: ks_distance(&lengths, &ref_lengths),
        ks_skillcorner: ks_distance(&main_runs, real_on_s),
        behind_goal_cuts_within_1s: share(bg_matched, bg_cuts),
        area_cuts: area_cuts as u64,
        area_cuts_within_1s: share(area_matched, area_cuts),
        area_cuts_missed_on_main: missed_on_main,
        area_cuts_missed_elsewhere: missed_elsewhere,
        area_cuts_missed_behind_goal_on_air: missed_there,
        own_area_cuts: own_area_cuts as u64,
        own_area_cuts_matched: share(own_matched, own_area_cuts),
        shortest_shot_s: lengths.iter().copied().reduce(f64::min),
        main_runs: main_runs.len() as u64,
        main_runs_p10_p50_p90_s: quantiles(&main_runs),
        main_share: if frames > 0 {
            main_frames as f64 / frames as f64
        } else {
            0.0
        },
    }
}

/// The frames at which play enters the left penalty area (the one in front of the
/// behind-goal camera) in `rec`.
fn left_area_entries(rec: &Labelled) -> Vec<usize> {
    let mut watch = AreaWatch::default();
    rec.ball
        .iter()
        .enumerate()
        .filter(|(_, b)| watch.step(**b) == Some(LEFT_AREA))
        .map(|(f, _)| f)
        .collect()
}

/// Every order of `items`.
fn orders(items: &[usize]) -> Vec<Vec<usize>> {
    if items.len() <= 1 {
        return vec![items.to_vec()];
    }
    let mut out = Vec::new();
    for (i, &first) in items.iter().enumerate() {
        let rest: Vec<usize> = items
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, x)| *x)
            .collect();
        for mut tail in orders(&rest) {
            tail.insert(0, first);
            out.push(tail);
        }
    }
    out
}

/// `pitchcam director eval`.
pub fn eval(args: &DirectorEvalArgs) -> anyhow::Result<EvalReport> {
    check_matches(args.seed, args.matches, args.secs)?;
    let model = DirectorModel::load(&args.model)?;
    if model.provenance.seeds.contains(&args.seed) {
        bail!(
            "--seed {}: the director was learnt from that match; score it on one it has not seen",
            args.seed
        );
    }
    let (path, real) = skillcorner_runs(&args.data, 2)?;
    let seeds: Vec<u64> = (args.seed..args.seed + args.matches).collect();
    if let Some(s) = seeds.iter().find(|s| model.provenance.seeds.contains(s)) {
        bail!(
            "held-out seed {s} was learnt from: choose --seed and --matches outside the learnt seeds"
        );
    }
    let refs = seeds
        .iter()
        .map(|s| director_cut(*s, args.secs))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let main = model.main;
    let behind_goal = model
        .state(CameraRole::BehindGoal.name())
        .context("the director has no behind-goal camera")?;
    let score = |progs: &[Vec<usize>]| figures(progs, &refs, main, behind_goal, &real.on_s);
    let run = |profile: &str| -> Vec<Vec<usize>> {
        seeds
            .iter()
            .zip(&refs)
            .map(|(s, rec)| programme(&model, profile, *s, rec))
            .collect()
    };
    let (sim_progs, broadcast_progs) = (run("simulator"), run("broadcast"));
    let (sim, broadcast) = (score(&sim_progs), score(&broadcast_progs));

    let always: Vec<Vec<usize>> = refs.iter().map(|r| vec![main; r.on_air.len()]).collect();
    let simulator_profile = model
        .profile("simulator")
        .context("the director has no simulator profile")?;
    let mean_s: Vec<f64> = (0..model.states.len())
        .map(|s| simulator_profile.mean_s(s).unwrap_or(0.0))
        .collect();
    let others: Vec<usize> = (0..model.states.len())
        .filter(|s| *s != main && mean_s[*s] > 0.0)
        .collect();
    // The order is chosen on a match learnt from, not on the held-out ones.
    let first_learnt = model.provenance.seeds.first().copied().unwrap_or(1);
    let tuning = director_cut(first_learnt, args.secs)?;
    let best_order = orders(&others)
        .into_iter()
        .max_by(|a, b| {
            let score = |o: &[usize]| {
                agreement(
                    &rotation(o, main, &mean_s, tuning.on_air.len()),
                    &tuning.on_air,
                )
            };
            score(a).total_cmp(&score(b))
        })
        .unwrap_or_default();
    let rotations: Vec<Vec<usize>> = refs
        .iter()
        .map(|r| rotation(&best_order, main, &mean_s, r.on_air.len()))
        .collect();

    let reference = score(&refs.iter().map(|r| r.on_air.clone()).collect::<Vec<_>>());
    let share_of = |progs: &[Vec<usize>], state: usize| {
        let n: usize = progs.iter().map(Vec::len).sum();
        let k: usize = progs
            .iter()
            .map(|p| p.iter().filter(|s| **s == state).count())
            .sum();
        k as f64 / n.max(1) as f64
    };
    let ref_progs: Vec<Vec<usize>> = refs.iter().map(|r| r.on_air.clone()).collect();
    let chance_agreement = (0..model.states.len())
        .map(|s| share_of(&ref_progs, s) * share_of(&sim_progs, s))
        .sum();
    if let Some(path) = &args.timeline {
        write_timeline(
            path,
            &model.states,
            &[
                ("simulator_director", &ref_progs[0]),
                ("learnt", &sim_progs[0]),
                ("learnt_broadcast", &broadcast_progs[0]),
                ("fixed_rotation", &rotations[0]),
            ],
        )?;
    }
    if let Some(path) = &args.plot {
        use plotters::style::RGBColor;
        crate::plot::timeline(
            path,
            &model.states,
            &[
                crate::plot::Programme {
                    label: "simulator's director".into(),
                    colour: RGBColor(0, 0, 0),
                    on_air: &ref_progs[0],
                },
                crate::plot::Programme {
                    label: "learnt (simulator profile)".into(),
                    colour: RGBColor(214, 39, 40),
                    on_air: &sim_progs[0],
                },
                crate::plot::Programme {
                    label: "learnt (broadcast profile)".into(),
                    colour: RGBColor(31, 119, 180),
                    on_air: &broadcast_progs[0],
                },
            ],
            FPS,
            args.secs.min(300.0),
        )?;
    }
    Ok(EvalReport {
        model: args.model.clone(),
        held_out_seeds: seeds,
        secs_per_match: args.secs,
        reference,
        chance_agreement,
        skillcorner: SkillcornerHalf {
            file: path.display().to_string(),
            period: 2,
            main_runs: real.on_s.len() as u64,
            main_runs_p10_p50_p90_s: quantiles(&real.on_s),
            cut_aways: real.off_s.len() as u64,
        },
        learnt: Learnt {
            agreement: sim.agreement,
            cut_timing_within_1s: sim.cut_timing_within_1s,
            ks_simulator: sim.ks_simulator,
            ks_skillcorner: broadcast.ks_skillcorner,
            area_cuts_within_1s: sim.area_cuts_within_1s,
            simulator: sim,
            broadcast,
        },
        baselines: Baselines {
            always_main: score(&always),
            fixed_rotation: score(&rotations),
            fixed_rotation_order: best_order
                .iter()
                .map(|s| model.states[*s].clone())
                .collect(),
        },
    })
}

/// The programmes as CSV, written whole or not at all.
fn write_timeline(
    path: &Path,
    states: &[String],
    programmes: &[(&str, &Vec<usize>)],
) -> anyhow::Result<()> {
    let mut text = String::from("t_s");
    for (name, _) in programmes {
        text.push(',');
        text.push_str(name);
    }
    text.push('\n');
    let frames = programmes.iter().map(|(_, p)| p.len()).min().unwrap_or(0);
    for frame in 0..frames {
        text.push_str(&format!("{:.2}", frame as f64 / FPS));
        for (_, p) in programmes {
            text.push(',');
            text.push_str(&states[p[frame]]);
        }
        text.push('\n');
    }
    pitchcam_runtime::files::write_atomically(path, text.as_bytes())
        .with_context(|| format!("cannot write the timeline {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The master view places the ball where the match has it: on 10 s of seed 1 at
    /// 640x360, found on most frames, within a metre and a half at the median.
    #[test]
    fn the_master_view_places_the_ball_on_the_pitch() {
        let config = SimConfig::new(640, 360, FPS, 1);
        let mut master = MasterView::new(&config).unwrap();
        let mut truth = SceneView::new(&config).unwrap();
        let (mut found, mut errors) = (0, Vec::new());
        let frames = 250;
        for frame in 0..frames {
            let Some([x, y]) = master.ball_at(frame).unwrap() else {
                continue;
            };
            found += 1;
            let b = truth.state_at(frame).ball_m;
            errors.push((x - b[0]).hypot(y - b[1]));
        }
        errors.sort_by(f64::total_cmp);
        assert!(found >= frames * 8 / 10, "found on {found} of {frames}");
        let median = errors[errors.len() / 2];
        assert!(median < 1.5, "median error {median} m");
    }

    #[test]
    fn a_rotation_holds_each_camera_for_its_mean() {
        let r = rotation(&[1, 2], 0, &[2.0, 1.0, 0.4], 200);
        let runs = pitchcam_director::score::runs(&r, FPS);
        let lengths: Vec<(usize, f64)> = runs.iter().map(|r| (r.state, r.length_s)).collect();
        assert_eq!(&lengths[..4], &[(0, 2.0), (1, 1.0), (0, 2.0), (2, 0.4)]);
        assert_eq!(r.len(), 200);
    }

    #[test]
    fn every_order_is_tried() {
        assert_eq!(orders(&[1, 2, 3]).len(), 6);
        assert_eq!(orders(&[4]), vec![vec![4]]);
    }

    #[test]
    fn bad_match_counts_and_lengths_are_refused() {
        assert!(check_matches(1, 0, 600.0).is_err());
        assert!(check_matches(1, 257, 600.0).is_err());
        assert!(check_matches(u64::MAX, 1, 600.0).is_err());
        for secs in [0.0, -1.0, f64::NAN, f64::INFINITY, f64::MAX, 29.0] {
            assert!(check_matches(1, 4, secs).is_err(), "{secs}");
        }
        assert!(check_matches(1, 4, 600.0).is_ok());
    }
}

#[derive(Debug, clap::Args)]
pub struct DirectorClipArgs {
    /// The director file (`pitchcam learn-director`).
    #[arg(long, default_value = "models/director.model")]
    pub model: PathBuf,
    /// Whose shot lengths and cuts at play entering a penalty area: "broadcast" or
    /// "simulator".
    #[arg(long, default_value = "broadcast")]
    pub profile: String,
    /// The simulated match (not one learnt from).
    #[arg(long, default_value_t = 1001, allow_negative_numbers = true)]
    pub seed: u64,
    /// Seconds of it.
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true)]
    pub secs: f64,
    /// The picture's size, WIDTHxHEIGHT.
    #[arg(long, default_value = "640x360", value_parser = crate::parse_size)]
    pub size: (u32, u32),
    /// The clip (H.264 MP4): the programme the learnt director cuts between the simulator's
    /// cameras, each frame labelled with its camera and the simulator's director's choice.
    #[arg(long)]
    pub out: PathBuf,
}

/// `pitchcam director clip`: the learnt director's programme of a simulated match, rendered
/// from the camera it puts on air at each frame; returns the frames written.
pub fn clip(args: &DirectorClipArgs) -> anyhow::Result<u64> {
    use opencv::core::{CV_8UC3, Mat, Point, Scalar, Size};
    use opencv::prelude::{VideoWriterTrait, VideoWriterTraitConst};
    if !(args.secs.is_finite() && (1.0..=3600.0).contains(&args.secs)) {
        bail!("--secs {}: give 1 to 3600 seconds", args.secs);
    }
    let model = DirectorModel::load(&args.model)?;
    if model.provenance.seeds.contains(&args.seed) {
        bail!(
            "--seed {}: the director was learnt from that match; film one it has not seen",
            args.seed
        );
    }
    let up = vec![true; model.states.len()];
    let mut director = Director::new(model, &args.profile, args.seed ^ DIRECTOR_SEED, 0.0)
        .with_context(|| {
            format!(
                "--profile {:?}: the director has no such profile",
                args.profile
            )
        })?;
    let (w, h) = args.size;
    let mut sim = SimConfig::new(w, h, FPS, args.seed);
    sim.feed = FeedKind::Broadcast;
    let mut feed = SimFeed::new(&sim)?;
    let mut view = pitchcam_sim::SceneView::new(&sim)?;
    let out = args.out.to_string_lossy().into_owned();
    let mut writer = opencv::videoio::VideoWriter::new(
        &out,
        opencv::videoio::VideoWriter::fourcc('a', 'v', 'c', '1')?,
        FPS,
        Size::new(w as i32, h as i32),
        true,
    )?;
    if !writer.is_opened()? {
        bail!("cannot write {out}: OpenCV's FFmpeg backend has no H.264 encoder for it");
    }
    let mut img = Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0))?;
    let frames = (args.secs * FPS).round() as u64;
    let scale = (f64::from(w) / 1280.0).max(0.4);
    for frame in 0..frames {
        feed.advance_to(frame)?;
        let ball = ball_of(feed.state());
        let on = director.step(frame as f64 / FPS, Some(ball), &up);
        let role = on
            .camera
            .and_then(|s| CameraRole::ALL.get(s).copied())
            .unwrap_or(CameraRole::Main);
        let camera = feed.camera(role).clone();
        view.render(frame, &camera, &mut img)?;
        let label = format!(
            "learnt director: {}   (simulator's director: {})",
            role.name(),
            feed.on_air().name()
        );
        for (colour, thick) in [(0.0, 4), (255.0, 1)] {
            opencv::imgproc::put_text(
                &mut img,
                &label,
                Point::new(12, (32.0 * scale) as i32),
                opencv::imgproc::FONT_HERSHEY_SIMPLEX,
                0.8 * scale.max(0.6),
                Scalar::all(colour),
                thick,
                opencv::imgproc::LINE_AA,
                false,
            )?;
        }
        writer.write(&img)?;
    }
    writer.release()?;
    Ok(frames)
}
