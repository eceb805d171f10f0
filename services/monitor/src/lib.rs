//! The monitor: what the robot sees and decides, drawn over its frames.
//!
//! It never slows the pipeline. It wakes at `monitor.fps` (an iceoryx2 WaitSet interval) and
//! takes the newest frame only (what it did not draw is counted as skipped, never waited
//! for). It holds that frame (the one sample its subscriber may borrow) until the frame's own
//! features and tracks have arrived, a few milliseconds, so that the overlay is of that
//! frame; then copies it out of shared memory into its own image and draws on that: the
//! pitch outline, the player boxes, the tracks, the flow vector, the shot type and cut flag,
//! the robot's commanded motion and field of view, and the latency. Features and tracks are
//! small messages it keeps the last few of; commands, the latest. The drawing is served as an MJPEG stream and a
//! small HTML page over HTTP (`monitor.listen`), and written to a file (`monitor.record`).

use std::collections::VecDeque;
use std::io::Read;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use opencv::core::{Mat, Point, Rect, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::videoio::VideoWriter;
use pitchcam_messages::{
    CameraId, Features, FrameView, HeadPose, Programme, PtzCommand, TopicError, Tracks,
    commands_topic, features_topic, flags, frames_topic, pose_topic, programme_topic, shot,
    track_flags, tracks_topic,
};
use pitchcam_runtime::ipc::NodeSetupError;
use pitchcam_runtime::service::{ExitKind, ServiceContext};
use pitchcam_runtime::stats::{FramingCounts, GOOD_FRAMING_IOU};
use pitchcam_runtime::worker::{Flow, WaitError, Wake, on_any_wakeup};
use pitchcam_runtime::{ServiceStats, monotonic_ns};
use pitchcam_sim::{FramingJudge, PtzState};

/// The pitch outline's colour (BGR): magenta, which nothing on a pitch is.
pub const HULL_BGR: [f64; 3] = [255.0, 0.0, 255.0];
/// Player boxes from vision: yellow. Tracks: their team's colour (cyan, orange, white).
pub const PLAYER_BGR: [f64; 3] = [0.0, 255.0, 255.0];
/// The registered pitch model's markings (pink) and the ball's ring (red): colours no team
/// and no other drawing has.
pub const PITCH_MODEL_BGR: [f64; 3] = [160.0, 60.0, 255.0];
pub const BALL_BGR: [f64; 3] = [0.0, 0.0, 255.0];

/// What can stop the monitor.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    #[error(transparent)]
    Node(#[from] NodeSetupError),
    #[error(transparent)]
    Topic(#[from] TopicError),
    #[error(transparent)]
    Wait(#[from] WaitError),
    #[error("OpenCV error: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("cannot serve the monitor on {addr}: {reason}")]
    Serve { addr: String, reason: String },
    #[error("cannot record to {path}: OpenCV's video writer refused it")]
    Record { path: String },
    #[error("the framing judge's simulator: {0}")]
    Sim(#[from] pitchcam_sim::SimError),
}

impl ExitKind for MonitorError {}

/// The latest JPEG and its number, which HTTP clients wait on.
#[derive(Debug, Default)]
pub struct Latest {
    state: Mutex<(u64, Arc<Vec<u8>>, bool)>,
    fresh: Condvar,
}

impl Latest {
    fn publish(&self, jpeg: Vec<u8>) {
        if let Ok(mut s) = self.state.lock() {
            s.0 += 1;
            s.1 = Arc::new(jpeg);
        }
        self.fresh.notify_all();
    }

    fn close(&self) {
        if let Ok(mut s) = self.state.lock() {
            s.2 = true;
        }
        self.fresh.notify_all();
    }

    /// The newest JPEG after number `after`, waiting for it; `None` once closed.
    fn next(&self, after: u64) -> Option<(u64, Arc<Vec<u8>>)> {
        let mut s = self.state.lock().ok()?;
        loop {
            if s.2 {
                return None;
            }
            if s.0 > after && !s.1.is_empty() {
                return Some((s.0, s.1.clone()));
            }
            s = self.fresh.wait_timeout(s, Duration::from_secs(1)).ok()?.0;
        }
    }
}

/// An endless multipart body: one JPEG part per new drawing.
struct Mjpeg {
    latest: Arc<Latest>,
    seen: u64,
    buf: Vec<u8>,
    pos: usize,
}

impl Read for Mjpeg {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        if self.pos >= self.buf.len() {
            let Some((n, jpeg)) = self.latest.next(self.seen) else {
                return Ok(0);
            };
            self.seen = n;
            self.buf.clear();
            self.buf.extend_from_slice(
                format!(
                    "--frame\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n\r\n",
                    jpeg.len()
                )
                .as_bytes(),
            );
            self.buf.extend_from_slice(&jpeg);
            self.buf.extend_from_slice(b"\r\n");
            self.pos = 0;
        }
        let n = out.len().min(self.buf.len() - self.pos);
        out[..n].copy_from_slice(&self.buf[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}

const PAGE: &str = r#"<!doctype html>
<html><head><meta charset="utf-8"><title>pitchcam monitor</title>
<style>body{margin:0;background:#111;color:#ddd;font:14px sans-serif}img{display:block;width:100%;height:auto}</style>
</head><body><img id="view" src="/stream.mjpg" alt="pitchcam monitor"></body></html>
"#;

fn header(name: &str, value: &str) -> Option<tiny_http::Header> {
    tiny_http::Header::from_bytes(name.as_bytes(), value.as_bytes()).ok()
}

/// Serves `/` (the page), `/stream.mjpg` (the drawing as it comes) and `/frame.jpg` (the
/// latest drawing), each stream on its own thread.
fn serve(server: Arc<tiny_http::Server>, latest: Arc<Latest>) {
    for request in server.incoming_requests() {
        let latest = latest.clone();
        std::thread::spawn(move || {
            let url = request.url().to_owned();
            let result = match url.as_str() {
                "/" | "/index.html" => {
                    let mut r = tiny_http::Response::from_string(PAGE);
                    if let Some(h) = header("Content-Type", "text/html; charset=utf-8") {
                        r.add_header(h);
                    }
                    request.respond(r)
                }
                "/frame.jpg" => match latest.next(0) {
                    Some((_, jpeg)) => {
                        let mut r = tiny_http::Response::from_data(jpeg.as_slice().to_vec());
                        if let Some(h) = header("Content-Type", "image/jpeg") {
                            r.add_header(h);
                        }
                        request.respond(r)
                    }
                    None => request.respond(
                        tiny_http::Response::from_string("the run is over\n").with_status_code(503),
                    ),
                },
                "/stream.mjpg" => {
                    let body = Mjpeg {
                        latest,
                        seen: 0,
                        buf: Vec::new(),
                        pos: 0,
                    };
                    let headers: Vec<_> = [
                        header("Content-Type", "multipart/x-mixed-replace; boundary=frame"),
                        header("Cache-Control", "no-cache"),
                    ]
                    .into_iter()
                    .flatten()
                    .collect();
                    request.respond(tiny_http::Response::new(
                        tiny_http::StatusCode(200),
                        headers,
                        body,
                        None,
                        None,
                    ))
                }
                _ => request
                    .respond(tiny_http::Response::from_string("not found\n").with_status_code(404)),
            };
            if let Err(e) = result {
                tracing::debug!(url, error = %e, "monitor: a client went away");
            }
        });
    }
}

/// What the monitor knows besides the frame: the latest of each small message.
#[derive(Debug, Default)]
struct Seen {
    /// The latest features and tracks, a few frames' worth, to draw a frame with its own.
    features: VecDeque<Features>,
    tracks: VecDeque<Tracks>,
    command: Option<PtzCommand>,
    /// Capture to command (at control's publication), the last 250, microseconds.
    latency_us: VecDeque<f64>,
    cuts_seen: u64,
    /// The head's latest reported pose, and the framing judged so far (a robot filming a
    /// simulated match on its own, against the cameraman).
    pose: Option<HeadPose>,
    framing: FramingCounts,
    /// The director's latest programme, and when it came (CLOCK_MONOTONIC ns).
    programme: Option<(Programme, u64)>,
}

/// A programme older than this is not shown: the director is gone.
const PROGRAMME_FRESH_NS: u64 = 1_000_000_000;

/// The tally's colour (BGR): red, as a camera's on-air lamp.
const TALLY_BGR: [f64; 3] = [0.0, 0.0, 230.0];

impl Seen {
    /// The programme as of `now_ns`, when the director still speaks.
    fn programme(&self, now_ns: u64) -> Option<&Programme> {
        self.programme
            .as_ref()
            .filter(|(_, at)| now_ns.saturating_sub(*at) <= PROGRAMME_FRESH_NS)
            .map(|(p, _)| p)
    }
}

/// Messages kept per kind: more than vision runs ahead of a frame.
const KEEP: usize = 16;

fn keep<T>(ring: &mut VecDeque<T>, value: T) {
    if ring.len() == KEEP {
        ring.pop_front();
    }
    ring.push_back(value);
}

/// The message of frame `sequence`, else the newest before it, else the newest.
fn of_frame<T>(ring: &VecDeque<T>, sequence: u64, stamp: impl Fn(&T) -> u64) -> Option<&T> {
    ring.iter()
        .rev()
        .find(|m| stamp(m) <= sequence)
        .or_else(|| ring.back())
}

impl Seen {
    /// Judges the head's latest pose, when it is newer than the last judged.
    fn judge(&mut self, judge: &mut FramingJudge) {
        let Some(p) = self.pose else {
            return;
        };
        let state = PtzState {
            pan_deg: f64::from(p.pan_deg),
            tilt_deg: f64::from(p.tilt_deg),
            fov_deg: f64::from(p.fov_deg),
        };
        if let Some(j) = judge.judge(p.stamp.sequence, state) {
            self.framing.add(j.iou, j.pan_error_deg);
        }
    }

    fn p99_us(&self) -> Option<f64> {
        if self.latency_us.is_empty() {
            return None;
        }
        let mut v: Vec<f64> = self.latency_us.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        Some(v[((v.len() as f64 * 0.99).ceil() as usize).clamp(1, v.len()) - 1])
    }
}

fn scalar([b, g, r]: [f64; 3]) -> Scalar {
    Scalar::new(b, g, r, 0.0)
}

fn text(img: &mut Mat, s: &str, at: Point, scale: f64) -> opencv::Result<()> {
    // Dark outline, then the text: readable on grass and on crowd alike.
    for (colour, thick) in [([0.0, 0.0, 0.0], 4), ([255.0, 255.0, 255.0], 1)] {
        imgproc::put_text(
            img,
            s,
            at,
            imgproc::FONT_HERSHEY_SIMPLEX,
            scale,
            scalar(colour),
            thick,
            imgproc::LINE_AA,
            false,
        )?;
    }
    Ok(())
}

/// The programme on `img`: a red border and "ON AIR" when `camera` is on air, else which
/// camera is.
fn draw_programme(img: &mut Mat, programme: &Programme, camera: &CameraId) -> opencv::Result<()> {
    let (w, h) = (img.cols(), img.rows());
    let scale = (f64::from(w) / 1280.0).max(0.4);
    let since_s = monotonic_ns().saturating_sub(programme.since_ns) as f64 / 1e9;
    if programme.on_air == *camera {
        let thick = ((8.0 * scale).round() as i32).max(3);
        imgproc::rectangle(
            img,
            Rect::new(0, 0, w, h),
            scalar(TALLY_BGR),
            thick,
            imgproc::LINE_8,
            0,
        )?;
        text(
            img,
            &format!("ON AIR  {since_s:.1} s  p {:.2}", programme.probability),
            Point::new(w - (330.0 * scale.max(0.6)) as i32, (40.0 * scale) as i32),
            0.8 * scale.max(0.6),
        )?;
    } else {
        let on_air = if programme.on_air.as_str().is_empty() {
            "no camera"
        } else {
            programme.on_air.as_str()
        };
        text(
            img,
            &format!("programme: {on_air}  {since_s:.1} s"),
            Point::new(w - (330.0 * scale.max(0.6)) as i32, (40.0 * scale) as i32),
            0.6 * scale.max(0.6),
        )?;
    }
    Ok(())
}

/// Draws the overlay of frame `sequence` on `img` (the monitor's own copy of it).
/// The registered pitch's markings, drawn where the frame's homography puts them.
fn draw_pitch_model(img: &mut Mat, image_from_pitch: &[f32; 9], radius: i32) -> opencv::Result<()> {
    let h = image_from_pitch.map(f64::from);
    let (w, rows) = (f64::from(img.cols()), f64::from(img.rows()));
    for p in pitchcam_vision::field::pitch_model(1.0) {
        let z = h[6] * p[0] + h[7] * p[1] + h[8];
        if z <= 1e-9 {
            continue;
        }
        let x = (h[0] * p[0] + h[1] * p[1] + h[2]) / z;
        let y = (h[3] * p[0] + h[4] * p[1] + h[5]) / z;
        if (0.0..w).contains(&x) && (0.0..rows).contains(&y) {
            imgproc::circle(
                img,
                Point::new(x.round() as i32, y.round() as i32),
                radius.max(1),
                scalar(PITCH_MODEL_BGR),
                -1,
                imgproc::LINE_8,
                0,
            )?;
        }
    }
    Ok(())
}

fn draw(img: &mut Mat, seen: &Seen, sequence: u64) -> opencv::Result<()> {
    let (w, h) = (img.cols(), img.rows());
    let scale = (f64::from(w) / 1280.0).max(0.4);
    let thick = ((3.0 * scale).round() as i32).max(2);
    if let Some(f) = of_frame(&seen.features, sequence, |f| f.stamp.sequence) {
        let hull: Vector<Point> = f.hull[..(f.hull_count as usize).min(f.hull.len())]
            .iter()
            .map(|p| Point::new(p[0].round() as i32, p[1].round() as i32))
            .collect();
        if hull.len() >= 3 {
            let polys: Vector<Vector<Point>> = std::iter::once(hull).collect();
            imgproc::polylines(
                img,
                &polys,
                true,
                scalar(HULL_BGR),
                thick,
                imgproc::LINE_8,
                0,
            )?;
        }
        if matches!(
            f.registration,
            pitchcam_messages::registration::REGISTERED
                | pitchcam_messages::registration::PREDICTED
        ) {
            draw_pitch_model(img, &f.image_from_pitch, thick.max(2) / 2)?;
        }
        if f.flags & flags::BALL_SEEN != 0 {
            imgproc::circle(
                img,
                Point::new(f.ball_x_px.round() as i32, f.ball_y_px.round() as i32),
                (f.ball_radius_px.round() as i32 + 4).max(5),
                scalar(BALL_BGR),
                thick,
                imgproc::LINE_AA,
                0,
            )?;
        }
        for b in f.players() {
            let r = Rect::new(
                b.x0 as i32,
                b.y0 as i32,
                (b.x1 - b.x0).max(1.0) as i32,
                (b.y1 - b.y0).max(1.0) as i32,
            );
            imgproc::rectangle(img, r, scalar(PLAYER_BGR), 1, imgproc::LINE_8, 0)?;
        }
        if f.flags & flags::FLOW_VALID != 0 {
            // The camera's motion, 10 frames' worth, from the image centre.
            let c = Point::new(w / 2, h / 2);
            let span = f.flow_span_frames.max(1) as f32;
            let to = Point::new(
                c.x + (10.0 * f.flow_dx_px / span).round() as i32,
                c.y + (10.0 * f.flow_dy_px / span).round() as i32,
            );
            imgproc::arrowed_line(
                img,
                c,
                to,
                scalar([0.0, 128.0, 255.0]),
                thick,
                imgproc::LINE_AA,
                0,
                0.2,
            )?;
        }
        let shot = match f.shot {
            shot::WIDE => "wide",
            shot::MEDIUM => "medium",
            shot::CLOSE_UP => "close-up",
            shot::OUT_OF_FIELD => "out of field",
            _ => "?",
        };
        let cut = if f.flags & flags::CUT != 0 {
            "  CUT"
        } else {
            ""
        };
        text(
            img,
            &format!(
                "frame {}  {shot}{cut}  pitch {:.0} %",
                f.stamp.sequence,
                100.0 * f.pitch_fraction
            ),
            Point::new(10, (28.0 * scale).max(18.0) as i32),
            0.8 * scale.max(0.6),
        )?;
    }
    if let Some(t) = of_frame(&seen.tracks, sequence, |t| t.stamp.sequence) {
        for s in t
            .tracks()
            .iter()
            .filter(|s| s.flags & track_flags::REPORTED != 0)
        {
            let colour = match s.team {
                1 => [255.0, 255.0, 0.0],
                2 => [0.0, 140.0, 255.0],
                _ => [255.0, 255.0, 255.0],
            };
            let r = Rect::new(
                s.x0 as i32 - 2,
                s.y0 as i32 - 2,
                (s.x1 - s.x0) as i32 + 4,
                (s.y1 - s.y0) as i32 + 4,
            );
            imgproc::rectangle(img, r, scalar(colour), 2, imgproc::LINE_8, 0)?;
            text(
                img,
                &s.id.to_string(),
                Point::new(r.x, r.y - 3),
                0.45 * scale.max(0.8),
            )?;
        }
    }
    if let Some(c) = &seen.command {
        // The robot's command: its pan and tilt rate as an arrow from the centre, and its
        // field of view's change.
        let centre = Point::new(w / 2, h / 2);
        let to = Point::new(
            centre.x + (4.0 * c.pan_dps * scale as f32).round() as i32,
            centre.y - (4.0 * c.tilt_dps * scale as f32).round() as i32,
        );
        imgproc::arrowed_line(
            img,
            centre,
            to,
            scalar([0.0, 0.0, 255.0]),
            thick,
            imgproc::LINE_AA,
            0,
            0.2,
        )?;
        if let (Some(last), Some(mean), Some(good)) = (
            seen.framing.last_iou,
            seen.framing.iou_mean(),
            seen.framing.good_share(),
        ) {
            text(
                img,
                &format!(
                    "framing IoU vs cameraman {last:.2}   mean {mean:.3} over {} frames, {:.0} % at {GOOD_FRAMING_IOU} or better",
                    seen.framing.frames,
                    good * 100.0
                ),
                Point::new(10, h - 12 - (28.0 * scale.max(0.6)).round() as i32),
                0.6 * scale.max(0.6),
            )?;
        }
        let latency = c.command_ns.saturating_sub(c.stamp.capture_ns) as f64 / 1000.0;
        let p99 = seen
            .p99_us()
            .map_or(String::new(), |p| format!(", p99 {:.1} ms", p / 1000.0));
        text(
            img,
            &format!(
                "command pan {:+.1} tilt {:+.1} deg/s, fov {:+.2} deg/s   capture->command {:.1} ms{p99}",
                c.pan_dps,
                c.tilt_dps,
                c.fov_dps,
                latency / 1000.0
            ),
            Point::new(10, h - 12),
            0.6 * scale.max(0.6),
        )?;
    }
    Ok(())
}

/// Runs the monitor until the end of the stream or SIGINT/SIGTERM.
pub fn run(ctx: &ServiceContext) -> Result<ServiceStats, MonitorError> {
    let config = &ctx.config.monitor;
    let node = &ctx.node;
    let frames = frames_topic(node, &ctx.camera)?.subscriber()?;
    let features = features_topic(node, &ctx.camera)?.subscriber()?;
    let tracks = tracks_topic(node, &ctx.camera)?.subscriber()?;
    let commands = commands_topic(node, &ctx.camera)?.subscriber()?;
    // A robot filming a simulated match on its own: its head's poses, judged against the
    // cameraman's as they are drawn.
    let mut judge = FramingJudge::of_pipeline(&ctx.config)?;
    let poses = match judge {
        Some(_) => Some(pose_topic(node, &ctx.camera)?.subscriber()?),
        None => None,
    };
    // The director's programme, when a director runs: this camera's tally.
    let programme = programme_topic(node)?.subscriber()?;
    let latest = Arc::new(Latest::default());
    let server = match &config.listen {
        Some(addr) => {
            let s = Arc::new(tiny_http::Server::http(addr.as_str()).map_err(|e| {
                MonitorError::Serve {
                    addr: addr.clone(),
                    reason: e.to_string(),
                }
            })?);
            let (s2, l2) = (s.clone(), latest.clone());
            std::thread::spawn(move || serve(s2, l2));
            tracing::info!(url = %format!("http://{addr}/"), "monitor serving");
            Some(s)
        }
        None => None,
    };
    let mut recorder: Option<VideoWriter> = None;
    let interval = Duration::from_secs_f64(1.0 / config.fps);
    let quality = Vector::<i32>::from_slice(&[
        opencv::imgcodecs::IMWRITE_JPEG_QUALITY,
        config.jpeg_quality as i32,
    ]);
    let mut stats = ServiceStats::new(ctx.name);
    let mut seen = Seen::default();
    let mut canvas = Mat::default();
    let mut jpeg = Vector::<u8>::new();
    ctx.announce_ready();
    let listeners = [features.listener(), tracks.listener(), commands.listener()];
    let (mut with_programme, mut on_air) = (0u64, 0u64);
    let mut ended = false;
    let tracking = ctx.config.tracking.enabled;
    // The frame taken at the last tick, held (the frame subscriber may borrow one) until its
    // features arrive.
    let mut pending = None;
    // Drawings made with the frame's own features.
    let mut matched = 0u64;
    on_any_wakeup(
        &listeners,
        Some(interval),
        |wake| -> Result<Flow, MonitorError> {
            while let Some(f) = features.receive_value()? {
                if f.is_end_of_stream() {
                    ended = true;
                } else {
                    seen.cuts_seen += u64::from(f.flags & flags::CUT != 0);
                    keep(&mut seen.features, f);
                }
            }
            while let Some(t) = tracks.receive_value()? {
                if !t.is_end_of_stream() {
                    keep(&mut seen.tracks, t);
                }
            }
            while let Some(c) = commands.receive_value()? {
                if !c.is_end_of_stream() {
                    if seen.latency_us.len() == 250 {
                        seen.latency_us.pop_front();
                    }
                    seen.latency_us
                        .push_back(c.command_ns.saturating_sub(c.stamp.capture_ns) as f64 / 1000.0);
                    seen.command = Some(c);
                }
            }
            if let Some(poses) = &poses {
                while let Some(p) = poses.receive_value()? {
                    seen.pose = Some(p);
                }
            }
            while let Some(p) = programme.receive_value()? {
                seen.programme = Some((p, monotonic_ns()));
            }
            // At each tick, the newest frame (when the last one taken is drawn).
            if wake == Wake::Interval
                && pending.is_none()
                && let Some(sample) = frames.receive_newest()?
            {
                let header = *sample.user_header();
                if header.is_end_of_stream() {
                    stats.note_end(header.stamp.sequence);
                    return Ok(Flow::Stop);
                }
                pending = Some(sample);
            }
            let Some(sample) = &pending else {
                return Ok(Flow::Continue);
            };
            // It is drawn once its own features (and tracks) are in, so that the overlay is
            // of that frame; or once they are past it (vision skipped it), or late.
            let header = *sample.user_header();
            let sequence = header.stamp.sequence;
            let arrived = |newest: Option<u64>| newest.is_some_and(|n| n >= sequence);
            let late = monotonic_ns().saturating_sub(header.stamp.capture_ns) > 500_000_000;
            let ready = ended
                || late
                || (arrived(seen.features.back().map(|f| f.stamp.sequence))
                    && (!tracking || arrived(seen.tracks.back().map(|t| t.stamp.sequence))));
            if !ready {
                return Ok(Flow::Continue);
            }
            // Copied out of shared memory at once: the sample goes back before any drawing.
            let copied = match FrameView::new(sample)? {
                Ok(view) => {
                    view.to_bgr(&mut canvas)?;
                    true
                }
                Err(e) => {
                    tracing::debug!(error = %e, "monitor: frame refused");
                    false
                }
            };
            pending = None;
            if !copied {
                stats.rejected += 1;
                return Ok(Flow::Continue);
            }
            stats.received += 1;
            tracing::trace!(
                sequence,
                features = ?seen.features.back().map(|f| f.stamp.sequence),
                kept = seen.features.len(),
                "monitor: drawing"
            );
            if seen.features.iter().any(|f| f.stamp.sequence == sequence) {
                matched += 1;
            }
            stats.note_sequence(sequence);
            stats.last_capture_ns = header.stamp.capture_ns;
            if let Some(judge) = &mut judge {
                seen.judge(judge);
            }
            draw(&mut canvas, &seen, sequence)?;
            if let Some(p) = seen.programme(monotonic_ns()) {
                with_programme += 1;
                on_air += u64::from(p.on_air == ctx.camera);
                draw_programme(&mut canvas, p, &ctx.camera)?;
            }
            if server.is_some() {
                opencv::imgcodecs::imencode(".jpg", &canvas, &mut jpeg, &quality)?;
                latest.publish(jpeg.to_vec());
            }
            if let Some(path) = &config.record {
                if recorder.is_none() {
                    let fourcc = VideoWriter::fourcc('m', 'p', '4', 'v')?;
                    let size = Size::new(canvas.cols(), canvas.rows());
                    let w = VideoWriter::new(path, fourcc, config.fps, size, true)?;
                    if !w.is_opened()? {
                        return Err(MonitorError::Record {
                            path: path.display().to_string(),
                        });
                    }
                    recorder = Some(w);
                }
                if let Some(w) = &mut recorder {
                    w.write(&canvas)?;
                }
            }
            stats.published += 1;
            stats.note_output(monotonic_ns());
            ctx.publish_live(&stats);
            Ok(Flow::Continue)
        },
    )?;
    if let Some(mut w) = recorder {
        w.release()?;
    }
    stats.ended = true;
    latest.close();
    if let Some(s) = server {
        s.unblock();
    }
    stats
        .extra
        .insert("cuts_seen".into(), seen.cuts_seen as f64);
    stats.extra.insert("matched".into(), matched as f64);
    stats
        .extra
        .insert("with_programme".into(), with_programme as f64);
    stats.extra.insert("on_air".into(), on_air as f64);
    if let Some(mean) = seen.framing.iou_mean() {
        stats.extra.insert("framing_iou_mean".into(), mean);
        stats
            .extra
            .insert("framing_frames".into(), seen.framing.frames as f64);
    }
    Ok(stats)
}
