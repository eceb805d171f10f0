//! The director live (`pitchcam-director`): it reads the master view's tracks for the game
//! and every camera's features and pose to know which pipelines are up, steps the learnt
//! director on each tracks message (and on its own clock when none come), and publishes the
//! programme on `pitchcam/programme`. Each cut goes to the programme log as it happens. It
//! opens a pipeline's topics as that pipeline made them, once it has, and never makes them
//! itself: a camera whose topics are not there yet is down.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use pitchcam_messages::clock::monotonic_ns;
use pitchcam_messages::{
    CameraId, Features, FrameStamp, HeadPose, Programme, Topic, TopicError, TopicSubscriber,
    Tracks, ball_flags, ball_state, open_made_features_topic, open_made_pose_topic,
    open_made_tracks_topic, programme_flags, programme_topic,
};
use pitchcam_runtime::worker::{Ended, Flow, WaitError, on_any_wakeup};
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, DirectorConfig};
use crate::model::MIN_SHOT_S;
use crate::programme::{Director, Why};

#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Node(#[from] pitchcam_runtime::ipc::NodeSetupError),
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error(transparent)]
    Wait(#[from] WaitError),
    #[error("the programme log {path}: {source}")]
    Log {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the director's statistics {path}: {source}")]
    Stats {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the model has no {0:?} profile")]
    Profile(String),
}

/// What the director did, written when it stops.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DirectorStats {
    pub steps: u64,
    pub tracks_received: u64,
    /// Steps whose ball zone came from the master view's tracks.
    pub steps_with_ball: u64,
    pub published: u64,
    pub cuts: u64,
    /// Cuts made because the camera on air went down.
    pub cuts_for_a_camera_down: u64,
    /// Shots that ended in a cut (the one on air at the end is not counted), and the
    /// shortest of those whose camera stayed up, seconds.
    pub shots: u64,
    pub shortest_shot_s: Option<f64>,
    /// Of those, shots under a second (the director never cuts one so).
    pub shots_under_1s: u64,
    /// Seconds each camera was on air, and with none up.
    pub on_air_secs: BTreeMap<String, f64>,
    pub none_on_air_secs: f64,
    /// Steps that left a camera on air while it was down (never, by design: counted to
    /// show it).
    pub on_air_while_down: u64,
    /// Times a camera went from up to down.
    pub went_down: BTreeMap<String, u64>,
    /// "terminated" (SIGINT or SIGTERM), or "every camera ended".
    pub ended: String,
}

/// A camera's features and pose subscribers (and their topics, which they need open).
struct Ports {
    features: TopicSubscriber<Features, ()>,
    pose: TopicSubscriber<HeadPose, ()>,
    _topics: (Topic<Features, ()>, Topic<HeadPose, ()>),
}

impl Ports {
    /// A camera's ports, once its pipeline has made both topics. The director never makes a
    /// pipeline's topics: it does not know the pipeline's frame rate, which sizes their
    /// buffers, and a pipeline faster than what it would make them for could not open them.
    fn open(node: &Node<ipc::Service>, camera: &CameraId) -> Result<Option<Self>, TopicError> {
        let Some(features) = open_made_features_topic(node, camera)? else {
            return Ok(None);
        };
        let Some(pose) = open_made_pose_topic(node, camera)? else {
            return Ok(None);
        };
        Ok(Some(Self {
            features: features.subscriber()?,
            pose: pose.subscriber()?,
            _topics: (features, pose),
        }))
    }
}

/// The master view's tracks subscriber, and its topic.
struct TracksPort {
    tracks: TopicSubscriber<Tracks, ()>,
    _topic: Topic<Tracks, ()>,
}

impl TracksPort {
    fn open(node: &Node<ipc::Service>, camera: &CameraId) -> Result<Option<Self>, TopicError> {
        let Some(topic) = open_made_tracks_topic(node, camera)? else {
            return Ok(None);
        };
        Ok(Some(Self {
            tracks: topic.subscriber()?,
            _topic: topic,
        }))
    }
}

/// What the director knows of a camera: when its features and pose last came.
impl DirectorStats {
    /// Adds what a later incarnation of the director (a restarted process) did.
    pub fn merge(&mut self, later: &Self) {
        self.steps += later.steps;
        self.tracks_received += later.tracks_received;
        self.steps_with_ball += later.steps_with_ball;
        self.published += later.published;
        self.cuts += later.cuts;
        self.cuts_for_a_camera_down += later.cuts_for_a_camera_down;
        self.shots += later.shots;
        self.shortest_shot_s = match (self.shortest_shot_s, later.shortest_shot_s) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        self.shots_under_1s += later.shots_under_1s;
        for (camera, secs) in &later.on_air_secs {
            *self.on_air_secs.entry(camera.clone()).or_default() += secs;
        }
        self.none_on_air_secs += later.none_on_air_secs;
        self.on_air_while_down += later.on_air_while_down;
        for (camera, n) in &later.went_down {
            *self.went_down.entry(camera.clone()).or_default() += n;
        }
        self.ended.clone_from(&later.ended);
    }
}

struct Watched {
    id: CameraId,
    state: usize,
    features_ns: Option<u64>,
    pose_ns: Option<u64>,
    ended: bool,
    was_up: bool,
}

impl Watched {
    /// Reads what came on `ports`.
    fn drain(&mut self, ports: &Ports, now_ns: u64) -> Result<(), TopicError> {
        while let Some(f) = ports.features.receive_value()? {
            self.features_ns = Some(now_ns);
            if f.is_end_of_stream() {
                self.ended = true;
            }
        }
        while ports.pose.receive_value()?.is_some() {
            self.pose_ns = Some(now_ns);
        }
        Ok(())
    }

    fn up(&self, now_ns: u64, timeout_ns: u64) -> bool {
        let fresh = |t: Option<u64>| t.is_some_and(|t| now_ns.saturating_sub(t) <= timeout_ns);
        !self.ended && fresh(self.features_ns) && fresh(self.pose_ns)
    }
}

/// The programme log: one line per cut, written as it happens.
struct Log {
    path: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl Log {
    /// Opens the log at `path`, carrying on after what a director before this one (a
    /// restarted process) wrote.
    fn open(path: &Path) -> Result<Self, LiveError> {
        let error = |source| LiveError::Log {
            path: path.to_owned(),
            source,
        };
        let fresh = std::fs::metadata(path).map_or(true, |m| m.len() == 0);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(error)?;
        let mut file = std::io::BufWriter::new(file);
        if fresh {
            writeln!(
                file,
                "monotonic_ns,sequence,camera,state,probability,zone,up_mask,why"
            )
            .map_err(error)?;
            file.flush().map_err(error)?;
        }
        Ok(Self {
            path: path.to_owned(),
            file,
        })
    }

    fn cut(&mut self, p: &Programme, state: &str, why: &str) -> Result<(), LiveError> {
        let zone = if p.zone == u32::MAX {
            String::new()
        } else {
            p.zone.to_string()
        };
        writeln!(
            self.file,
            "{},{},{},{},{:.4},{},{},{}",
            p.published_ns, p.stamp.sequence, p.on_air, state, p.probability, zone, p.up_mask, why
        )
        .and_then(|()| self.file.flush())
        .map_err(|source| LiveError::Log {
            path: self.path.clone(),
            source,
        })
    }
}

/// Runs the director until SIGINT or SIGTERM, or until every camera's stream has ended.
pub fn run(config_path: &Path, log: Option<&Path>) -> Result<DirectorStats, LiveError> {
    let (config, model) = DirectorConfig::load(config_path)?;
    run_with(&config, model, log)
}

fn run_with(
    config: &DirectorConfig,
    model: crate::DirectorModel,
    log: Option<&Path>,
) -> Result<DirectorStats, LiveError> {
    let node = pitchcam_runtime::ipc::node("pitchcam-director")?;
    let ids: Vec<CameraId> = config
        .cameras
        .iter()
        .map(|c| CameraId::new(&c.id))
        .collect::<Result<_, _>>()
        .map_err(|e| {
            LiveError::Config(ConfigError::Invalid {
                path: PathBuf::new(),
                key: "camera".into(),
                reason: e.to_string(),
            })
        })?;
    let mut watched = Vec::new();
    let mut ports = Vec::new();
    for (entry, id) in config.cameras.iter().zip(&ids) {
        ports.push(Ports::open(&node, id)?);
        watched.push(Watched {
            id: *id,
            state: model.state(&entry.state).unwrap_or(model.main),
            features_ns: None,
            pose_ns: None,
            ended: false,
            was_up: false,
        });
    }
    let master = config
        .cameras
        .iter()
        .position(|c| c.id == config.master)
        .unwrap_or(0);
    let mut tracks = TracksPort::open(&node, &ids[master])?;
    let programme_topic = programme_topic(&node)?;
    let publisher = programme_topic.publisher()?;
    let mut log = log.map(Log::open).transpose()?;
    let states = model.states.clone();
    let n_states = states.len();
    let start_ns = monotonic_ns();
    let mut director = Director::new(model, &config.profile, config.seed, start_ns as f64 / 1e9)
        .ok_or_else(|| LiveError::Profile(config.profile.clone()))?;
    let timeout_ns = (config.up_timeout_secs * 1e9) as u64;
    let mut stats = DirectorStats::default();
    let mut stamp = FrameStamp::default();
    let mut ball = None;
    let mut ball_fresh = false;
    let mut on_air: Option<usize> = None;
    let mut last_step_ns = start_ns;
    let mut shot_started_ns = start_ns;

    // A topic not made yet when the director starts (its pipeline is not up) is looked for
    // at each step; once one is open, the wait starts again with its listener too.
    let clock_step_ns = config.clock_step_ms * 1_000_000;
    let ended = loop {
        let mut listeners = Vec::new();
        if let Some(t) = &tracks {
            listeners.push(t.tracks.listener());
        }
        for p in ports.iter().flatten() {
            listeners.push(p.features.listener());
            listeners.push(p.pose.listener());
        }
        let mut made = (Vec::new(), None);
        let mut last_look_ns = 0;
        let ended = on_any_wakeup::<LiveError>(
            &listeners,
            Some(Duration::from_millis(config.clock_step_ms)),
            |_| {
                let missing = tracks.is_none() || ports.iter().any(Option::is_none);
                let looked_ns = monotonic_ns();
                if missing && looked_ns.saturating_sub(last_look_ns) >= clock_step_ns {
                    last_look_ns = looked_ns;
                    for (i, p) in ports.iter().enumerate() {
                        if p.is_none()
                            && let Some(opened) = Ports::open(&node, &ids[i])?
                        {
                            made.0.push((i, opened));
                        }
                    }
                    if tracks.is_none() {
                        made.1 = TracksPort::open(&node, &ids[master])?;
                    }
                    if !made.0.is_empty() || made.1.is_some() {
                        return Ok(Flow::Stop);
                    }
                }
                let now_ns = monotonic_ns();
                while let Some(t) = tracks
                    .as_ref()
                    .map(|t| t.tracks.receive_value())
                    .transpose()?
                    .flatten()
                {
                    stats.tracks_received += 1;
                    stamp = t.stamp;
                    let b = &t.ball;
                    let seen =
                        b.state != ball_state::LOST && b.flags & ball_flags::PITCH_VALID != 0;
                    ball = seen.then(|| [f64::from(b.pitch_x_m), f64::from(b.pitch_y_m)]);
                    ball_fresh = seen;
                }
                for (w, p) in watched.iter_mut().zip(&ports) {
                    if let Some(p) = p {
                        w.drain(p, now_ns)?;
                    }
                }
                // Which states are up: a state is filmed by one camera at most.
                let mut up_state = vec![false; n_states];
                let mut up_mask = 0u32;
                for (i, w) in watched.iter_mut().enumerate() {
                    let up = w.up(now_ns, timeout_ns);
                    if up {
                        up_state[w.state] = true;
                        up_mask |= 1 << i;
                    } else if w.was_up {
                        *stats.went_down.entry(w.id.to_string()).or_default() += 1;
                    }
                    w.was_up = up;
                }
                // Time on air since the last step.
                let dt = now_ns.saturating_sub(last_step_ns) as f64 / 1e9;
                match on_air {
                    Some(i) => {
                        *stats
                            .on_air_secs
                            .entry(watched[i].id.to_string())
                            .or_default() += dt
                    }
                    None => stats.none_on_air_secs += dt,
                }
                last_step_ns = now_ns;
                let was_down = on_air.is_some_and(|i| up_mask & (1 << i) == 0);
                let step = director.step(now_ns as f64 / 1e9, ball, &up_state);
                stats.steps += 1;
                if ball_fresh {
                    stats.steps_with_ball += 1;
                }
                let camera = step
                    .camera
                    .and_then(|s| watched.iter().position(|w| w.state == s));
                if camera != on_air {
                    if on_air.is_some() {
                        let length_s = now_ns.saturating_sub(shot_started_ns) as f64 / 1e9;
                        stats.shots += 1;
                        if was_down {
                            stats.cuts_for_a_camera_down += 1;
                        } else {
                            stats.shortest_shot_s =
                                Some(stats.shortest_shot_s.map_or(length_s, |s| s.min(length_s)));
                            if length_s < MIN_SHOT_S {
                                stats.shots_under_1s += 1;
                            }
                        }
                    }
                    stats.cuts += 1;
                    shot_started_ns = now_ns;
                    on_air = camera;
                }
                if on_air.is_some_and(|i| up_mask & (1 << i) == 0) {
                    stats.on_air_while_down += 1;
                }
                let mut flags = 0;
                if step.cut {
                    flags |= programme_flags::CUT;
                }
                if ball_fresh {
                    flags |= programme_flags::BALL_SEEN;
                }
                if step.cut && matches!(step.why, Why::PlayEntered(_)) {
                    flags |= programme_flags::PLAY_ENTERED_AREA;
                }
                let message = Programme {
                    stamp,
                    published_ns: monotonic_ns(),
                    since_ns: shot_started_ns,
                    cuts_total: stats.cuts,
                    on_air: on_air.map(|i| watched[i].id).unwrap_or_default(),
                    camera_index: on_air.map_or(u32::MAX, |i| i as u32),
                    probability: step.probability as f32,
                    zone: step.zone.map_or(u32::MAX, |z| z as u32),
                    flags,
                    up_mask,
                    reserved: 0,
                };
                publisher.send_value(message)?;
                stats.published += 1;
                if step.cut
                    && let Some(log) = &mut log
                {
                    let state = step.camera.map_or("", |s| states[s].as_str());
                    log.cut(&message, state, step.why.name())?;
                }
                if step.cut {
                    tracing::info!(
                        on_air = %message.on_air,
                        probability = step.probability,
                        zone = ?step.zone,
                        why = step.why.name(),
                        "cut"
                    );
                }
                ball_fresh = false;
                if watched.iter().all(|w| w.ended) {
                    return Ok(Flow::Stop);
                }
                Ok(Flow::Continue)
            },
        )?;
        let (cameras, master_tracks) = made;
        if cameras.is_empty() && master_tracks.is_none() {
            break ended;
        }
        for (i, opened) in cameras {
            tracing::info!(camera = %ids[i], "the camera's pipeline is up: its topics are open");
            ports[i] = Some(opened);
        }
        if master_tracks.is_some() {
            tracing::info!(camera = %ids[master], "the master view's tracks are open");
            tracks = master_tracks;
        }
    };
    stats.ended = match ended {
        Ended::Terminated => "terminated".into(),
        Ended::Stopped => "every camera ended".into(),
    };
    Ok(stats)
}

/// Writes `stats` atomically to `path`.
pub fn write_stats(path: &Path, stats: &DirectorStats) -> Result<(), LiveError> {
    let error = |source| LiveError::Stats {
        path: path.to_owned(),
        source,
    };
    let json = serde_json::to_vec_pretty(stats).map_err(|e| error(std::io::Error::other(e)))?;
    pitchcam_runtime::files::write_atomically(path, &json).map_err(error)
}
