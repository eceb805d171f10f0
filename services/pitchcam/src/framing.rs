//! The framing policy offline: learn it (`learn-framing`), run it on positions (`frame`), and
//! score it against real framings and the calibrated simulated cameraman (`framing eval`).

use std::io::BufRead as _;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use pitchcam_control::framing::geometry::{self, Mount, View};
use pitchcam_control::framing::real::{self, REAL_FOV_DEG, REAL_MOUNT, RealFrame};
use pitchcam_control::framing::{
    FeatureState, Framing, Moment, PolicyFile, PolicyKind, Provenance, Sample,
};
use pitchcam_runtime::config::FramingStyle;
use pitchcam_sim::{CameraRole, Cameraman, FeedKind, Side, SimConfig, SimFeed, role_of_style};
use serde::Serialize;

/// The simulator's step, seconds, and the policy's sampling of it (10 Hz, the real data's).
const SIM_DT_S: f64 = 0.04;
const SAMPLE_EVERY: u64 = 4;
/// A gap longer than this in the real frames starts a new run.
const RUN_GAP_S: f64 = 1.0;

#[derive(Debug, clap::Args)]
pub struct LearnFramingArgs {
    /// Where to write the policy file (versioned JSON, written atomically).
    #[arg(long)]
    pub model: PathBuf,
    /// What the policy frames: "wide" (play, as the calibrated main cameraman and the real
    /// match's main camera frame it) or "tight" (the player on the ball, as the simulator's
    /// tight operator frames him, about 7 m across; learnt from the simulator alone, the real
    /// match's camera being a main one).
    #[arg(long, default_value = "wide")]
    pub style: FramingStyle,
    /// Seed of the simulated matches and cameramen learnt from.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seconds of the simulated cameraman to learn from.
    #[arg(long, default_value_t = 1200.0)]
    pub sim_secs: f64,
    /// The folder holding SkillCorner's Bayern-Dortmund sample
    /// (skillcorner_structured_data.json and skillcorner_match_data.json; scripts/fetch-data
    /// puts them in data/kloppy). Its first half is learnt from (not by a tight policy, which
    /// reads none of it).
    #[arg(long, default_value = "data/kloppy")]
    pub data: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct FrameArgs {
    /// The policy file (`pitchcam learn-framing`).
    #[arg(long)]
    pub policy: PathBuf,
    /// "autoregressive" or "knn".
    #[arg(long, default_value = "autoregressive")]
    pub kind: PolicyKind,
    /// One moment per line: {"t_s": 12.3, "ball": [x, y] | null, "players": [[x, y, team],
    /// ...]}, metres, origin at the centre spot, x along the pitch, the camera on the y < 0
    /// side; in time order, at any rate.
    #[arg(long)]
    pub positions: PathBuf,
    /// Where the camera stands, X,Y,Z metres.
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    pub camera_at: [f64; 3],
    /// One line per moment: {"t_s", "pan_deg", "tilt_deg", "fov_deg", "footprint": [[x, y],
    /// ...]} (the view's outline on the ground, clipped to the pitch). Written whole or not
    /// at all.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct FramingEvalArgs {
    /// The policy file.
    #[arg(long)]
    pub policy: PathBuf,
    /// The folder holding SkillCorner's sample; its second half is scored (not for a tight
    /// policy: the real match's camera is a main one, and nothing of it is read).
    #[arg(long, default_value = "data/kloppy")]
    pub data: PathBuf,
    /// Seed of the simulated match scored (not one learnt from).
    #[arg(long, default_value_t = 1001)]
    pub seed: u64,
    /// Seconds of it.
    #[arg(long, default_value_t = 300.0)]
    pub sim_secs: f64,
    /// Write the report here as well as to stdout.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Write the simulated run's pan and field of view (cameraman, policies, ball) here, CSV.
    #[arg(long)]
    pub series: Option<PathBuf>,
    /// Plot the simulated run's pan and field of view (cameraman, autoregressive policy, and
    /// the ball's bearing) here, PNG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

fn parse_point(text: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{text:?}: expected X,Y,Z in metres ({e})"))?;
    let [x, y, z] = v.as_slice() else {
        return Err(format!("{text:?}: expected X,Y,Z in metres"));
    };
    if !(x.is_finite() && y.is_finite() && z.is_finite()) {
        return Err(format!("{text:?}: every coordinate must be finite"));
    }
    if !(0.5..=500.0).contains(z) || x.abs() > 500.0 || y.abs() > 500.0 {
        return Err(format!(
            "{text:?}: the camera must stand within 500 m of the centre spot, 0.5 to 500 m up"
        ));
    }
    Ok([*x, *y, *z])
}

/// One simulated moment: what the policy reads, and the style's cameraman's view.
struct SimMoment {
    moment: Moment,
    view: View,
}

/// The simulator a pipeline's source runs, with the calibrated cameraman on its main camera:
/// the same match, cameraman and frames as `pitchcam run` plays.
fn sim_feed(seed: u64, fps: f64) -> anyhow::Result<SimFeed> {
    let mut config = SimConfig::new(64, 36, fps, seed);
    config.feed = FeedKind::Master;
    config.cameraman = Cameraman::Broadcast;
    Ok(SimFeed::new(&config)?)
}

/// A camera's mount in the simulator.
fn mount_of(feed: &SimFeed, role: CameraRole) -> Mount {
    let p = feed.camera(role).position_m;
    Mount([p.x, p.y, p.z])
}

/// `secs` of a seeded synthetic match filmed by the style's cameraman (frames at 25 fps),
/// at 10 Hz, and where his camera stands.
fn sim_run(seed: u64, secs: f64, style: FramingStyle) -> anyhow::Result<(Mount, Vec<SimMoment>)> {
    let mut feed = sim_feed(seed, 1.0 / SIM_DT_S)?;
    let role = role_of_style(style);
    let mount = mount_of(&feed, role);
    let steps = (secs / SIM_DT_S).round() as u64;
    let mut out = Vec::with_capacity((steps / SAMPLE_EVERY) as usize + 1);
    for step in (0..steps).step_by(SAMPLE_EVERY as usize) {
        let t = step as f64 * SIM_DT_S;
        feed.advance_to(step)?;
        let ptz = feed.camera(role).ptz;
        let state = feed.state();
        {
            let players = state
                .players()
                .map(|(_, p)| {
                    let team = if p.side == Side::Home { 1.0 } else { 2.0 };
                    [p.position_m[0], p.position_m[1], team]
                })
                .collect();
            out.push(SimMoment {
                moment: Moment {
                    t_s: t,
                    ball: Some([state.ball_m[0], state.ball_m[1]]),
                    players,
                },
                view: View {
                    pan_deg: ptz.pan_deg,
                    tilt_deg: ptz.tilt_deg,
                    fov_deg: ptz.fov_deg,
                },
            });
        }
    }
    Ok((mount, out))
}

/// A framing as the target a policy learns: aim point and width.
fn target_of(mount: &Mount, view: View) -> Option<[f64; 3]> {
    let aim = mount.aim_point(view)?;
    Some([aim[0], aim[1], mount.framed_width_m(view)?])
}

/// Samples of the style's simulated cameraman: with the ball and the players, from the ball
/// alone, and from the players alone.
fn sim_samples(
    seed: u64,
    secs: f64,
    style: FramingStyle,
    first_run: u32,
) -> anyhow::Result<Vec<Sample>> {
    let (mount, run) = sim_run(seed, secs, style)?;
    let mut out = Vec::new();
    // With the ball and the players; from the ball alone; from the players alone (a master
    // view's ball is often too small to find).
    for (k, with_ball, with_players) in [(0u32, true, true), (1, true, false), (2, false, true)] {
        let mut state = FeatureState::new();
        for m in &run {
            let moment = Moment {
                t_s: m.moment.t_s,
                ball: if with_ball { m.moment.ball } else { None },
                players: if with_players {
                    m.moment.players.clone()
                } else {
                    Vec::new()
                },
            };
            let features = state.update(&moment);
            if let Some(target) = target_of(&mount, m.view) {
                out.push(Sample {
                    run: first_run + k,
                    t_s: m.moment.t_s,
                    features,
                    target,
                });
            }
        }
    }
    Ok(out)
}

/// SkillCorner's frames, seen from the camera's side, with each one's fitted real view.
struct RealData {
    frames: Vec<RealFrame>,
    views: Vec<real::RealView>,
    mirrored: bool,
}

fn real_data(dir: &Path) -> anyhow::Result<RealData> {
    let structured = dir.join("skillcorner_structured_data.json");
    let meta = dir.join("skillcorner_match_data.json");
    if !structured.exists() {
        bail!(
            "{} is missing: scripts/fetch-data puts SkillCorner's Bayern-Dortmund sample (from the kloppy wheel) in data/kloppy",
            structured.display()
        );
    }
    let frames = real::load_skillcorner(&structured, &meta)?;
    let (mirrored, frames) = real::camera_side(&frames);
    let views = frames
        .iter()
        .map(|f| real::fit_view(&REAL_MOUNT, &f.players))
        .collect();
    Ok(RealData {
        frames,
        views,
        mirrored,
    })
}

/// The real frames of `period` as moments from the ball alone, in runs (a gap over a second
/// starts a new one), each with its index into the data.
fn real_moments(data: &RealData, period: u8) -> Vec<Vec<(usize, Moment)>> {
    let mut runs: Vec<Vec<(usize, Moment)>> = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for (i, f) in data.frames.iter().enumerate() {
        if f.period != period || f.players.is_empty() {
            continue;
        }
        if f.t_s - last_t > RUN_GAP_S || runs.is_empty() {
            runs.push(Vec::new());
        }
        last_t = f.t_s;
        if let Some(run) = runs.last_mut() {
            run.push((
                i,
                Moment {
                    t_s: f.t_s,
                    ball: f.ball.map(|b| [b[0], b[1]]),
                    players: Vec::new(),
                },
            ));
        }
    }
    runs
}

/// Frames either side of each whose fitted pan and tilt are averaged into its target: a
/// frame's fit jitters by the pan that one player more or less in view makes; the camera
/// itself moves smoothly.
const REAL_SMOOTHING_FRAMES: usize = 5;

/// The fitted views of a run's frames, each averaged with its [`REAL_SMOOTHING_FRAMES`]
/// neighbours either side.
fn smoothed_views(data: &RealData, run: &[(usize, Moment)]) -> Vec<View> {
    (0..run.len())
        .map(|j| {
            let lo = j.saturating_sub(REAL_SMOOTHING_FRAMES);
            let hi = (j + REAL_SMOOTHING_FRAMES + 1).min(run.len());
            let n = (hi - lo) as f64;
            let views = run[lo..hi].iter().map(|(i, _)| data.views[*i].view);
            let (pan, tilt) = views.fold((0.0, 0.0), |(p, t), v| (p + v.pan_deg, t + v.tilt_deg));
            View {
                pan_deg: pan / n,
                tilt_deg: tilt / n,
                fov_deg: REAL_FOV_DEG,
            }
        })
        .collect()
}

fn real_samples(data: &RealData, first_run: u32) -> Vec<Sample> {
    let mut out = Vec::new();
    for (r, run) in real_moments(data, 1).into_iter().enumerate() {
        let mut state = FeatureState::new();
        let mut seen_ball = false;
        let smoothed = smoothed_views(data, &run);
        for (j, (i, m)) in run.into_iter().enumerate() {
            let features = state.update(&m);
            seen_ball |= m.ball.is_some();
            if !seen_ball || data.views[i].share_inside < 0.5 {
                continue;
            }
            if let Some(target) = target_of(&REAL_MOUNT, smoothed[j]) {
                out.push(Sample {
                    run: first_run + r as u32,
                    t_s: m.t_s,
                    features,
                    target,
                });
            }
        }
    }
    out
}

/// What `learn-framing` did.
#[derive(Debug, Serialize)]
pub struct LearnFramingReport {
    pub model: PathBuf,
    pub style: FramingStyle,
    pub sim_samples: u64,
    pub real_samples: u64,
    /// Whether the real match was mirrored to the camera's side (none read for a tight
    /// policy).
    pub real_side_mirrored: Option<bool>,
    /// The autoregressive policy's learnt time constants (aim along, aim across, width).
    pub tau_s: [f64; 3],
    pub secs: f64,
}

pub fn learn(args: &LearnFramingArgs) -> anyhow::Result<LearnFramingReport> {
    if !(args.sim_secs.is_finite() && (10.0..=36_000.0).contains(&args.sim_secs)) {
        bail!("--sim-secs {} must be within 10..=36000", args.sim_secs);
    }
    let started = std::time::Instant::now();
    // The real match's camera is a main one: only the wide style learns from it.
    let data = match args.style {
        FramingStyle::Wide => Some(real_data(&args.data)?),
        FramingStyle::Tight => None,
    };
    let mut samples = sim_samples(args.seed, args.sim_secs, args.style, 0)?;
    let sim_n = samples.len() as u64;
    let real = data
        .as_ref()
        .map(|d| real_samples(d, 3))
        .unwrap_or_default();
    let real_n = real.len() as u64;
    samples.extend(real);
    let file = PolicyFile::learn(
        Provenance {
            style: args.style,
            seed: args.seed,
            sim_secs: args.sim_secs,
            sim_samples: sim_n,
            real_file: match args.style {
                FramingStyle::Wide => "skillcorner_structured_data.json (first half)".into(),
                FramingStyle::Tight => "none (the real match's camera is a main one)".into(),
            },
            real_samples: real_n,
        },
        samples,
    );
    file.save(&args.model)?;
    Ok(LearnFramingReport {
        model: args.model.clone(),
        style: args.style,
        sim_samples: sim_n,
        real_samples: real_n,
        real_side_mirrored: data.map(|d| d.mirrored),
        tau_s: file.tau_s,
        secs: started.elapsed().as_secs_f64(),
    })
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct InMoment {
    t_s: f64,
    ball: Option<[f64; 2]>,
    #[serde(default)]
    players: Vec<[f64; 3]>,
}

#[derive(Serialize)]
struct OutMoment {
    t_s: f64,
    pan_deg: f64,
    tilt_deg: f64,
    fov_deg: f64,
    footprint: Vec<[f64; 2]>,
}

/// The lens's range the offline interface frames within, degrees.
const FOV_RANGE_DEG: [f64; 2] = [2.0, 90.0];

/// `pitchcam frame`: returns the moments written.
pub fn frame(args: &FrameArgs) -> anyhow::Result<u64> {
    let file = PolicyFile::load(&args.policy)?;
    let mut policy = file.policy(args.kind);
    let mount = Mount(args.camera_at);
    let input = std::fs::File::open(&args.positions)
        .with_context(|| format!("cannot read {}", args.positions.display()))?;
    let mut out = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for (n, line) in std::io::BufReader::new(input).lines().enumerate() {
        let number = n + 1;
        let line = line.with_context(|| format!("{}: line {number}", args.positions.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let m: InMoment = serde_json::from_str(&line).with_context(|| {
            format!(
                "{}: line {number} is not a moment {{\"t_s\", \"ball\", \"players\"}}",
                args.positions.display()
            )
        })?;
        let finite = m.t_s.is_finite()
            && m.ball.is_none_or(|b| b.iter().all(|v| v.is_finite()))
            && m.players.iter().all(|p| p.iter().all(|v| v.is_finite()));
        if !finite {
            bail!(
                "{}: line {number}: every number must be finite",
                args.positions.display()
            );
        }
        if m.t_s < last_t {
            bail!(
                "{}: line {number}: t_s {} is before the line above's {last_t}: moments must come in time order",
                args.positions.display(),
                m.t_s
            );
        }
        last_t = m.t_s;
        let framing = policy.step(&Moment {
            t_s: m.t_s,
            ball: m.ball,
            players: m.players,
        });
        let mut view = mount.view_framing(framing.aim, framing.width_m);
        view.fov_deg = view.fov_deg.clamp(FOV_RANGE_DEG[0], FOV_RANGE_DEG[1]);
        out.push(OutMoment {
            t_s: m.t_s,
            pan_deg: view.pan_deg,
            tilt_deg: view.tilt_deg,
            fov_deg: view.fov_deg,
            footprint: mount.footprint(view),
        });
    }
    let mut text = Vec::new();
    for o in &out {
        serde_json::to_writer(&mut text, o)?;
        text.push(b'\n');
    }
    pitchcam_runtime::files::write_atomically(&args.out, &text)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    Ok(out.len() as u64)
}

/// How smooth a pan is.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Smoothness {
    /// Mean |third derivative| of the pan, degrees per second cubed.
    pub pan_jerk_dps3: f64,
    /// Reversals of the pan (its velocity, over 0.5 deg/s, changing sign) within 0.5 s of
    /// the one before, per minute.
    pub quick_reversals_per_min: f64,
}

/// The smoothness of runs of pans sampled at `dt` seconds, each weighed by its length (runs
/// of fewer than 20 left out).
fn smoothness_of_runs(runs: &[Vec<f64>], dt: f64) -> Smoothness {
    let (mut sum, mut total) = (Smoothness::default(), 0.0);
    for pans in runs.iter().filter(|p| p.len() >= 20) {
        let s = smoothness(pans, dt);
        let w = pans.len() as f64;
        sum.pan_jerk_dps3 += s.pan_jerk_dps3 * w;
        sum.quick_reversals_per_min += s.quick_reversals_per_min * w;
        total += w;
    }
    if total > 0.0 {
        sum.pan_jerk_dps3 /= total;
        sum.quick_reversals_per_min /= total;
    }
    sum
}

/// Pans sampled at `dt` seconds.
fn smoothness(pans: &[f64], dt: f64) -> Smoothness {
    if pans.len() < 4 {
        return Smoothness::default();
    }
    let jerk = pans
        .windows(4)
        .map(|w| (w[3] - 3.0 * w[2] + 3.0 * w[1] - w[0]).abs() / dt.powi(3))
        .sum::<f64>()
        / (pans.len() - 3) as f64;
    let (mut reversals, mut last_sign, mut last_change) = (0u64, 0.0f64, f64::NEG_INFINITY);
    for (i, w) in pans.windows(2).enumerate() {
        let v = (w[1] - w[0]) / dt;
        if v.abs() < 0.5 {
            continue;
        }
        let t = i as f64 * dt;
        if last_sign != 0.0 && v.signum() != last_sign {
            if t - last_change < 0.5 {
                reversals += 1;
            }
            last_change = t;
        }
        last_sign = v.signum();
    }
    let minutes = pans.len() as f64 * dt / 60.0;
    Smoothness {
        pan_jerk_dps3: jerk,
        quick_reversals_per_min: reversals as f64 / minutes,
    }
}

/// One row of a comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub name: String,
    /// Real: the mean share of the visible players inside the view. Simulator: the mean
    /// footprint IoU against the cameraman's.
    pub score: f64,
    /// The share of moments scoring at least 0.9 (real) or 0.85 (simulator).
    pub share_at_target: f64,
    /// Simulator: the share of moments with the ball inside the view's footprint (none for
    /// the real match).
    pub ball_in_view: Option<f64>,
    pub smoothness: Smoothness,
}

/// Quantiles, p5/p50/p95.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Spread {
    pub p5: f64,
    pub p50: f64,
    pub p95: f64,
}

fn spread(v: &[f64]) -> Spread {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        if v.is_empty() {
            f64::NAN
        } else {
            v[((v.len() - 1) as f64 * q).round() as usize]
        }
    };
    Spread {
        p5: at(0.05),
        p50: at(0.5),
        p95: at(0.95),
    }
}

/// The calibrated cameraman's framing, as the real main camera's facts are told.
#[derive(Debug, Clone, Serialize)]
pub struct CameramanStats {
    pub fov_deg: Spread,
    /// Degrees down.
    pub tilt_down_deg: Spread,
    /// Correlation of his pan with the ball's bearing from the camera.
    pub pan_ball_r: f64,
    /// His view's centre along the touchline from the ball, metres, positive ahead of the
    /// ball's motion along it.
    pub centre_ahead_of_ball_m: Spread,
    pub footprint_m2: Spread,
    pub reaches_far_touchline_share: f64,
}

#[derive(Debug, Serialize)]
pub struct FramingEvalReport {
    /// The policy's style, and so the cameraman it is scored against.
    pub style: FramingStyle,
    pub real_frames_scored: u64,
    pub real_side_mirrored: Option<bool>,
    /// SkillCorner's second half, from the ball alone, at the real median field of view
    /// (none for a tight policy: the real match's camera is a main one).
    pub real_held_out: Vec<Row>,
    /// The simulator (seed `sim_seed`, not learnt from): footprint IoU against the style's
    /// cameraman's (the calibrated main one, or the tight operator).
    pub sim_seed: u64,
    pub sim: Vec<Row>,
    pub cameraman: CameramanStats,
    /// The policies' step, microseconds (p50, p99), on the simulated run.
    pub step_us: Vec<(String, f64, f64)>,
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()) as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    sab / (saa * sbb).sqrt()
}

fn cameraman_stats(mount: &Mount, run: &[SimMoment]) -> CameramanStats {
    let fov: Vec<f64> = run.iter().map(|m| m.view.fov_deg).collect();
    let tilt: Vec<f64> = run.iter().map(|m| -m.view.tilt_deg).collect();
    let pans: Vec<f64> = run.iter().map(|m| m.view.pan_deg).collect();
    let bearings: Vec<f64> = run
        .iter()
        .map(|m| m.moment.ball.map_or(0.0, |b| mount.aim_at(b).0))
        .collect();
    let mut ahead = Vec::new();
    for w in run.windows(11) {
        let (a, b) = (&w[0], &w[10]);
        let (Some(b0), Some(b1)) = (a.moment.ball, b.moment.ball) else {
            continue;
        };
        let vx = b1[0] - b0[0];
        if vx.abs() < 1.0 {
            continue;
        }
        if let Some(aim) = mount.aim_point(b.view) {
            ahead.push((aim[0] - b1[0]) * vx.signum());
        }
    }
    let prints: Vec<Vec<[f64; 2]>> = run.iter().map(|m| mount.footprint(m.view)).collect();
    let areas: Vec<f64> = prints.iter().map(|f| geometry::area(f)).collect();
    let far = prints
        .iter()
        .filter(|f| f.iter().any(|p| p[1] >= geometry::PITCH_M[1] / 2.0 - 0.01))
        .count() as f64
        / prints.len().max(1) as f64;
    CameramanStats {
        fov_deg: spread(&fov),
        tilt_down_deg: spread(&tilt),
        pan_ball_r: correlation(&pans, &bearings),
        centre_ahead_of_ball_m: spread(&ahead),
        footprint_m2: spread(&areas),
        reaches_far_touchline_share: far,
    }
}

/// The policy scored on SkillCorner's second half (from the ball alone, at the real median
/// field of view) beside the baselines, and the real camera's own smoothness; and the frames
/// scored.
fn score_real(file: &PolicyFile, data: &RealData) -> (Vec<Row>, u64) {
    let kinds = [PolicyKind::Knn, PolicyKind::Autoregressive];
    let name = |k: PolicyKind| k.name();
    let runs = real_moments(data, 2);
    let mut real_rows = Vec::new();
    let mut scored = 0u64;
    let real_view = |framing: Framing| {
        let mut v = REAL_MOUNT.view_framing(framing.aim, framing.width_m);
        v.fov_deg = REAL_FOV_DEG;
        v
    };
    type Chooser<'a> = Box<dyn FnMut(usize, &Moment, usize) -> Option<View> + 'a>;
    let mut choosers: Vec<(String, Chooser)> = Vec::new();
    for k in kinds {
        let mut policy = file.policy(k);
        choosers.push((
            name(k).into(),
            Box::new(move |_, m: &Moment, step: usize| {
                if step == 0 {
                    policy.reset();
                }
                Some(real_view(policy.step(m)))
            }),
        ));
    }
    let mut last_ball: Option<[f64; 2]> = None;
    choosers.push((
        "ball-aimed (pan and tilt at the ball)".into(),
        Box::new(move |_, m: &Moment, step: usize| {
            if step == 0 {
                last_ball = None;
            }
            last_ball = m.ball.or(last_ball);
            last_ball.map(|b| {
                let (pan_deg, tilt_deg, _) = REAL_MOUNT.aim_at(b);
                View {
                    pan_deg,
                    tilt_deg,
                    fov_deg: REAL_FOV_DEG,
                }
            })
        }),
    ));
    let views = &data.views;
    choosers.push((
        "persistence (the real view 0.1 s before)".into(),
        Box::new(move |i, _, step: usize| (step > 0).then(|| views[i - 1].view)),
    ));
    for (label, mut choose) in choosers {
        let (mut sum, mut at_target, mut n) = (0.0, 0u64, 0u64);
        let mut run_pans = Vec::new();
        for run in &runs {
            let mut pans = Vec::new();
            for (step, (i, m)) in run.iter().enumerate() {
                let Some(view) = choose(*i, m, step) else {
                    continue;
                };
                pans.push(view.pan_deg);
                let s = real::share_inside(&REAL_MOUNT, view, &data.frames[*i].players);
                sum += s;
                at_target += u64::from(s >= 0.9);
                n += 1;
            }
            run_pans.push(pans);
        }
        let smooth = smoothness_of_runs(&run_pans, 0.1);
        scored = scored.max(n);
        real_rows.push(Row {
            name: label,
            score: sum / n.max(1) as f64,
            share_at_target: at_target as f64 / n.max(1) as f64,
            ball_in_view: None,
            smoothness: smooth,
        });
    }
    // The real camera's own smoothness, as fitted (and averaged, as the targets learnt from
    // are: a frame's fit alone jitters by a player more or less in view).
    {
        let run_pans: Vec<Vec<f64>> = runs
            .iter()
            .map(|run| {
                smoothed_views(data, run)
                    .iter()
                    .map(|v| v.pan_deg)
                    .collect()
            })
            .collect();
        let smooth = smoothness_of_runs(&run_pans, 0.1);
        real_rows.push(Row {
            name: "the real camera (fitted, averaged over 1 s)".into(),
            score: f64::NAN,
            share_at_target: f64::NAN,
            ball_in_view: None,
            smoothness: smooth,
        });
    }
    (real_rows, scored)
}

pub fn eval(args: &FramingEvalArgs) -> anyhow::Result<FramingEvalReport> {
    if !(args.sim_secs.is_finite() && (10.0..=36_000.0).contains(&args.sim_secs)) {
        bail!("--sim-secs {} must be within 10..=36000", args.sim_secs);
    }
    let file = PolicyFile::load(&args.policy)?;
    let style = file.provenance.style;
    // The real match's camera is a main one: a tight policy is scored in the simulator alone.
    let data = match style {
        FramingStyle::Wide => Some(real_data(&args.data)?),
        FramingStyle::Tight => None,
    };
    let (real_rows, scored) = data
        .as_ref()
        .map(|d| score_real(&file, d))
        .unwrap_or_default();
    let kinds = [PolicyKind::Knn, PolicyKind::Autoregressive];
    let name = |k: PolicyKind| k.name();

    // The simulator: against the style's cameraman.
    let (mount, run) = sim_run(args.seed, args.sim_secs, style)?;
    let cameraman = match style {
        FramingStyle::Wide => "the calibrated cameraman",
        FramingStyle::Tight => "the tight operator",
    };
    let truth: Vec<Vec<[f64; 2]>> = run.iter().map(|m| mount.footprint(m.view)).collect();
    let mut sim_rows = Vec::new();
    let mut step_us = Vec::new();
    let mut series: Vec<Vec<f64>> = vec![
        run.iter().map(|m| m.moment.t_s).collect(),
        run.iter()
            .map(|m| m.moment.ball.map_or(f64::NAN, |b| mount.aim_at(b).0))
            .collect(),
        run.iter().map(|m| m.view.pan_deg).collect(),
        run.iter().map(|m| m.view.fov_deg).collect(),
    ];
    let mut series_names = vec![
        "t_s".to_owned(),
        "ball_bearing_deg".into(),
        "cameraman_pan_deg".into(),
        "cameraman_fov_deg".into(),
    ];
    let score_views = |label: String, views: &[Option<View>]| {
        let (mut sum, mut at, mut n, mut ball_in) = (0.0, 0u64, 0u64, 0u64);
        let mut pans = Vec::new();
        for ((v, t), m) in views.iter().zip(&truth).zip(&run) {
            let Some(v) = v else { continue };
            let footprint = mount.footprint(*v);
            let iou = geometry::iou(&footprint, t);
            sum += iou;
            at += u64::from(iou >= 0.85);
            n += 1;
            ball_in += u64::from(
                m.moment
                    .ball
                    .is_some_and(|b| geometry::contains(&footprint, b)),
            );
            pans.push(v.pan_deg);
        }
        Row {
            name: label,
            score: sum / n.max(1) as f64,
            share_at_target: at as f64 / n.max(1) as f64,
            ball_in_view: Some(ball_in as f64 / n.max(1) as f64),
            smoothness: smoothness(&pans, SIM_DT_S * SAMPLE_EVERY as f64),
        }
    };
    for k in kinds {
        for (given, with_ball, with_players) in [
            ("ball and players", true, true),
            ("ball alone", true, false),
            ("players alone", false, true),
        ] {
            let mut policy = file.policy(k);
            let mut times = Vec::with_capacity(run.len());
            let views: Vec<Option<View>> = run
                .iter()
                .map(|m| {
                    let moment = Moment {
                        t_s: m.moment.t_s,
                        ball: if with_ball { m.moment.ball } else { None },
                        players: if with_players {
                            m.moment.players.clone()
                        } else {
                            Vec::new()
                        },
                    };
                    let started = std::time::Instant::now();
                    let f = policy.step(&moment);
                    times.push(started.elapsed().as_secs_f64() * 1e6);
                    Some(mount.view_framing(f.aim, f.width_m))
                })
                .collect();
            let label = format!("{} ({given})", name(k));
            if with_ball && with_players {
                let sp = spread(&times);
                let mut sorted = times.clone();
                sorted.sort_by(f64::total_cmp);
                let p99 = sorted[((sorted.len() - 1) as f64 * 0.99).round() as usize];
                step_us.push((name(k).to_owned(), sp.p50, p99));
                series_names.push(format!("{}_pan_deg", name(k)));
                series.push(
                    views
                        .iter()
                        .map(|v| v.map_or(f64::NAN, |v| v.pan_deg))
                        .collect(),
                );
                series_names.push(format!("{}_fov_deg", name(k)));
                series.push(
                    views
                        .iter()
                        .map(|v| v.map_or(f64::NAN, |v| v.fov_deg))
                        .collect(),
                );
            }
            sim_rows.push(score_views(label, &views));
        }
    }
    let median_fov = spread(&run.iter().map(|m| m.view.fov_deg).collect::<Vec<_>>()).p50;
    let median_tilt = spread(&run.iter().map(|m| m.view.tilt_deg).collect::<Vec<_>>()).p50;
    let ball_views: Vec<Option<View>> = run
        .iter()
        .map(|m| {
            m.moment.ball.map(|b| View {
                pan_deg: mount.aim_at(b).0,
                tilt_deg: median_tilt,
                fov_deg: median_fov,
            })
        })
        .collect();
    sim_rows.push(score_views(
        "ball-aimed (the cameraman's median tilt and field of view)".into(),
        &ball_views,
    ));
    let held: Vec<Option<View>> = std::iter::once(None)
        .chain(run.iter().map(|m| Some(m.view)))
        .take(run.len())
        .collect();
    sim_rows.push(score_views(
        "persistence (the cameraman's view 0.1 s before)".into(),
        &held,
    ));
    let mut cameraman_row = score_views(
        cameraman.into(),
        &run.iter().map(|m| Some(m.view)).collect::<Vec<_>>(),
    );
    cameraman_row.score = 1.0;
    sim_rows.push(cameraman_row);
    if let Some(path) = &args.series {
        let mut text = series_names.join(",");
        text.push('\n');
        for i in 0..run.len() {
            let row: Vec<String> = series.iter().map(|s| format!("{:.4}", s[i])).collect();
            text.push_str(&row.join(","));
            text.push('\n');
        }
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(path) = &args.plot {
        use plotters::style::RGBColor;
        let column = |name: &str| series_names.iter().position(|n| n == name);
        let points = |c: Option<usize>| -> Vec<(f64, f64)> {
            c.map(|c| {
                series[0]
                    .iter()
                    .copied()
                    .zip(series[c].iter().copied())
                    .collect()
            })
            .unwrap_or_default()
        };
        let lines = [
            crate::plot::Line {
                label: cameraman.into(),
                colour: RGBColor(0, 0, 0),
                panels: [
                    points(column("cameraman_pan_deg")),
                    points(column("cameraman_fov_deg")),
                ],
            },
            crate::plot::Line {
                label: "autoregressive policy (ball and players)".into(),
                colour: RGBColor(214, 39, 40),
                panels: [
                    points(column("autoregressive_pan_deg")),
                    points(column("autoregressive_fov_deg")),
                ],
            },
            crate::plot::Line {
                label: "the ball's bearing".into(),
                colour: RGBColor(44, 160, 44),
                panels: [points(column("ball_bearing_deg")), Vec::new()],
            },
        ];
        crate::plot::framing(path, &lines)?;
    }
    Ok(FramingEvalReport {
        style,
        real_frames_scored: scored,
        real_side_mirrored: data.map(|d| d.mirrored),
        real_held_out: real_rows,
        sim_seed: args.seed,
        sim: sim_rows,
        cameraman: cameraman_stats(&mount, &run),
        step_us,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_camera_position_is_checked() {
        assert!(parse_point("0,-101,16").is_ok());
        for bad in [
            "0,-101",
            "0,-101,nan",
            "0,-101,0",
            "0,-101,inf",
            "1e9,0,10",
            "a,b,c",
        ] {
            assert!(parse_point(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn smoothness_counts_quick_reversals_and_not_slow_ones() {
        // A pan that swings every 0.3 s, and one every 2 s.
        let quick: Vec<f64> = (0..600)
            .map(|i| ((i as f64 * 0.1) / 0.3 * std::f64::consts::PI).sin() * 2.0)
            .collect();
        let slow: Vec<f64> = (0..600)
            .map(|i| ((i as f64 * 0.1) / 2.0 * std::f64::consts::PI).sin() * 10.0)
            .collect();
        let (q, s) = (smoothness(&quick, 0.1), smoothness(&slow, 0.1));
        assert!(q.quick_reversals_per_min > 50.0, "{q:?}");
        assert_eq!(s.quick_reversals_per_min, 0.0, "{s:?}");
        assert!(q.pan_jerk_dps3 > s.pan_jerk_dps3);
    }
}

#[derive(Debug, clap::Args)]
pub struct FramingScoreArgs {
    /// The run's configuration: its simulated [source] (seed, frame rate), control.robot_mount_m
    /// and control.policy_path (the cameraman scored against is the policy's style's: the
    /// calibrated main one, or the tight operator).
    #[arg(long)]
    pub config: PathBuf,
    /// The camera's latency log of the run (`pitchcam run --latency-csv`): the head's pose
    /// after each frame's command.
    #[arg(long)]
    pub latency_csv: PathBuf,
    /// Write the report here as well as to stdout.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// How the robot framed a run, against the cameraman of its policy's style (the calibrated
/// main one, or the tight operator) on the same frames.
#[derive(Debug, Serialize)]
pub struct FramingScoreReport {
    pub frames: u64,
    /// Footprint IoU, per frame, against the cameraman's.
    pub iou_mean: f64,
    pub iou: Spread,
    pub share_at_least_085: f64,
    /// Degrees, the robot's pose less the cameraman's.
    pub pan_error_deg: Spread,
    pub fov_error_deg: Spread,
    /// The share of frames with the ball inside the view's footprint: the robot's, and the
    /// cameraman's.
    pub ball_in_view: f64,
    pub cameraman_ball_in_view: f64,
    pub robot: Smoothness,
    pub cameraman: Smoothness,
}

/// `pitchcam framing score`.
pub fn score(args: &FramingScoreArgs) -> anyhow::Result<FramingScoreReport> {
    let config = pitchcam_runtime::PipelineConfig::load(&args.config)?;
    let source = &config.source;
    if source.uri != "sim" {
        bail!(
            "{}: the run's source is {:?}: only a simulated run has a cameraman to score against",
            args.config.display(),
            source.uri
        );
    }
    let fps = source.fps.unwrap_or(25.0);
    let rows = head_poses(&args.latency_csv)?;
    let style = config.control.policy_style;
    let role = role_of_style(style);
    let robot_mount = Mount(config.control.robot_mount_m);
    let mut feed = sim_feed(source.seed, fps)?;
    let cameraman_mount = mount_of(&feed, role);
    let (mut ious, mut pan_err, mut fov_err) = (Vec::new(), Vec::new(), Vec::new());
    let (mut robot_pans, mut their_pans) = (Vec::new(), Vec::new());
    let (mut ball_in, mut their_ball_in) = (0u64, 0u64);
    for (sequence, robot) in &rows {
        feed.advance_to(*sequence)?;
        let ball = feed.state().ball_m;
        let ptz = feed.camera(role).ptz;
        let theirs = View {
            pan_deg: ptz.pan_deg,
            tilt_deg: ptz.tilt_deg,
            fov_deg: ptz.fov_deg,
        };
        let (ours, their_print) = (
            robot_mount.footprint(*robot),
            cameraman_mount.footprint(theirs),
        );
        ball_in += u64::from(geometry::contains(&ours, [ball[0], ball[1]]));
        their_ball_in += u64::from(geometry::contains(&their_print, [ball[0], ball[1]]));
        ious.push(geometry::iou(&ours, &their_print));
        pan_err.push(robot.pan_deg - theirs.pan_deg);
        fov_err.push(robot.fov_deg - theirs.fov_deg);
        robot_pans.push(robot.pan_deg);
        their_pans.push(theirs.pan_deg);
    }
    let n = ious.len() as f64;
    Ok(FramingScoreReport {
        frames: ious.len() as u64,
        iou_mean: ious.iter().sum::<f64>() / n,
        iou: spread(&ious),
        share_at_least_085: ious.iter().filter(|i| **i >= 0.85).count() as f64 / n,
        pan_error_deg: spread(&pan_err),
        fov_error_deg: spread(&fov_err),
        ball_in_view: ball_in as f64 / n,
        cameraman_ball_in_view: their_ball_in as f64 / n,
        robot: smoothness(&robot_pans, 1.0 / fps),
        cameraman: smoothness(&their_pans, 1.0 / fps),
    })
}

/// The head's pose per frame from a camera's latency log, by sequence (each frame once).
fn head_poses(path: &Path) -> anyhow::Result<Vec<(u64, View)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{}: no column {name:?}", path.display()))
    };
    let (cs, cp, ct, cf) = (
        column("sequence")?,
        column("pan_deg")?,
        column("tilt_deg")?,
        column("fov_deg")?,
    );
    let mut rows: Vec<(u64, View)> = Vec::new();
    for (n, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        let get = |c: usize| cells.get(c).copied().unwrap_or("");
        let bad = || anyhow::anyhow!("{}: line {}: not a latency row", path.display(), n + 2);
        let sequence: u64 = get(cs).parse().map_err(|_| bad())?;
        let v: Vec<f64> = [cp, ct, cf]
            .iter()
            .map(|c| get(*c).parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| bad())?;
        if v.iter().all(|x| x.is_finite()) && v[2] > 0.0 {
            rows.push((
                sequence,
                View {
                    pan_deg: v[0],
                    tilt_deg: v[1],
                    fov_deg: v[2],
                },
            ));
        }
    }
    rows.sort_by_key(|r| r.0);
    rows.dedup_by_key(|r| r.0);
    if rows.is_empty() {
        bail!("{}: no pose to score", path.display());
    }
    Ok(rows)
}

#[derive(Debug, clap::Args)]
pub struct FramingClipArgs {
    /// The run's configuration (its simulated [source] and control.robot_mount_m).
    #[arg(long)]
    pub config: PathBuf,
    /// The camera's latency log of the run (`pitchcam run --latency-csv`).
    #[arg(long)]
    pub latency_csv: PathBuf,
    /// Each picture's size, WIDTHxHEIGHT (the clip is twice as wide).
    #[arg(long, default_value = "640x360", value_parser = crate::parse_size)]
    pub size: (u32, u32),
    /// The clip (H.264 MP4): the cameraman's picture left (the calibrated main one's, or the
    /// tight operator's for a tight policy), the robot's right.
    #[arg(long)]
    pub out: PathBuf,
}

/// `pitchcam framing clip`: returns the frames written.
pub fn clip(args: &FramingClipArgs) -> anyhow::Result<u64> {
    use opencv::core::{CV_8UC3, Mat, Scalar, Size, Vector};
    use opencv::prelude::{VideoWriterTrait, VideoWriterTraitConst};
    let config = pitchcam_runtime::PipelineConfig::load(&args.config)?;
    let rows = head_poses(&args.latency_csv)?;
    let (w, h) = args.size;
    let fps = config.source.fps.unwrap_or(25.0);
    let mut sim = SimConfig::new(w, h, fps, config.source.seed);
    sim.cameraman = Cameraman::Broadcast;
    // The cameraman of the policy's style films the left picture.
    sim.feed = match config.control.policy_style {
        FramingStyle::Wide => FeedKind::Main,
        FramingStyle::Tight => FeedKind::Camera(CameraRole::Tight),
    };
    sim.look = pitchcam_sim::SceneLook::from_config(&config.source.look, 0.0)?;
    let mut feed = SimFeed::new(&sim)?;
    let mut robot_view = pitchcam_sim::SceneView::new(&sim)?;
    let m = config.control.robot_mount_m;
    let mut robot = Cameraman::Broadcast.camera(w, h);
    (robot.position_m.x, robot.position_m.y, robot.position_m.z) = (m[0], m[1], m[2]);
    let out = args.out.to_string_lossy().into_owned();
    let mut writer = opencv::videoio::VideoWriter::new(
        &out,
        opencv::videoio::VideoWriter::fourcc('a', 'v', 'c', '1')?,
        fps,
        Size::new(2 * w as i32, h as i32),
        true,
    )?;
    if !writer.is_opened()? {
        bail!("cannot write {out}: OpenCV's FFmpeg backend has no H.264 encoder for it");
    }
    let blank = || Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC3, Scalar::all(0.0));
    let (mut left, mut right, mut both) = (blank()?, blank()?, Mat::default());
    for (sequence, pose) in &rows {
        feed.render(*sequence, &mut left)?;
        robot.ptz = pitchcam_sim::PtzState {
            pan_deg: pose.pan_deg,
            tilt_deg: pose.tilt_deg,
            fov_deg: pose.fov_deg,
        };
        robot_view.render(*sequence, &robot, &mut right)?;
        let pair: Vector<Mat> = Vector::from_iter([left.clone(), right.clone()]);
        opencv::core::hconcat(&pair, &mut both)?;
        writer.write(&both)?;
    }
    writer.release()?;
    Ok(rows.len() as u64)
}
