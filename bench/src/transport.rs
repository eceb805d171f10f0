//! Transport benchmark: frames from one process to another through iceoryx2 (loaned sample,
//! event wake-up, the receiver reads the frame where it lies) and through a Unix stream
//! socket (written in, read out into the receiver's buffer), paced identically, in one run.
//! Latency is from just before the send to the moment the receiver holds the whole frame.
//! Both receivers must get every frame: the socket cannot drop one, and a frame the iceoryx2
//! receiver never got (its buffer holds only the newest) counts against iceoryx2, as a frame
//! that never arrived (recorded at the histogram's ceiling) and in `dropped`.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, bail};
use opencv::core::{MatTrait, Scalar};
use pitchcam_messages::{CameraId, FrameHeader, FrameStamp, flags, frames_topic};
use pitchcam_runtime::worker::{self, Flow, on_wakeups};
use pitchcam_runtime::{LatencyHistogram, LatencySummary, monotonic_ns};
use serde::{Deserialize, Serialize};

/// Frames sent before measuring, so that page faults and first wake-ups do not count.
const WARMUP_FRAMES: u64 = 50;

#[derive(Debug, Clone, clap::Args)]
pub struct TransportArgs {
    #[arg(long, default_value_t = 1920)]
    pub width: u32,
    #[arg(long, default_value_t = 1080)]
    pub height: u32,
    /// Frames measured per transport (after 50 warm-up frames).
    #[arg(long, default_value_t = 2000)]
    pub frames: u64,
    /// Send rate, frames per second.
    #[arg(long, default_value_t = 100.0)]
    pub fps: f64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PeerMode {
    Iceoryx2,
    UnixSocket,
}

#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    #[arg(long, value_enum)]
    pub mode: PeerMode,
    #[arg(long)]
    pub width: u32,
    #[arg(long)]
    pub height: u32,
    #[arg(long)]
    pub frames: u64,
    /// iceoryx2 prefix (iceoryx2 mode).
    #[arg(long, default_value = "")]
    pub prefix: String,
    /// Socket path (unix-socket mode).
    #[arg(long)]
    pub socket: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TransportResult {
    pub width: u32,
    pub height: u32,
    pub frame_bytes: usize,
    pub frames: u64,
    pub fps: f64,
    pub iceoryx2: LatencySummary,
    pub unix_socket: LatencySummary,
    /// Measured frames each receiver got, and those it never got.
    pub iceoryx2_received: u64,
    pub iceoryx2_dropped: u64,
    pub unix_socket_received: u64,
    pub unix_socket_dropped: u64,
    /// Unix socket latency divided by iceoryx2 latency, per percentile.
    pub ratio_unix_socket_over_iceoryx2: Ratios,
}

/// What a receiving peer reports.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeerReport {
    pub latency: LatencySummary,
    pub received: u64,
    pub dropped: u64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Ratios {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

const CAMERA: &str = "bench";

pub fn run(args: &TransportArgs) -> anyhow::Result<()> {
    if args.width == 0
        || args.height == 0
        || args.frames == 0
        || args.fps.is_nan()
        || args.fps <= 0.0
    {
        bail!("width, height, frames and fps must be positive");
    }
    let frame_bytes = args.width as usize * args.height as usize * 3;
    let total = WARMUP_FRAMES + args.frames;
    let interval = Duration::from_secs_f64(1.0 / args.fps);

    let iceoryx2 = run_iceoryx2(args, frame_bytes, total, interval)?;
    let unix_socket = run_unix_socket(args, frame_bytes, total, interval)?;
    let ratio = |a: f64, b: f64| {
        if b > 0.0 {
            (a / b * 100.0).round() / 100.0
        } else {
            0.0
        }
    };
    let result = TransportResult {
        width: args.width,
        height: args.height,
        frame_bytes,
        frames: args.frames,
        fps: args.fps,
        ratio_unix_socket_over_iceoryx2: Ratios {
            p50: ratio(unix_socket.latency.p50, iceoryx2.latency.p50),
            p99: ratio(unix_socket.latency.p99, iceoryx2.latency.p99),
            p999: ratio(unix_socket.latency.p999, iceoryx2.latency.p999),
            max: ratio(unix_socket.latency.max, iceoryx2.latency.max),
        },
        iceoryx2_received: iceoryx2.received,
        iceoryx2_dropped: iceoryx2.dropped,
        unix_socket_received: unix_socket.received,
        unix_socket_dropped: unix_socket.dropped,
        iceoryx2: iceoryx2.latency,
        unix_socket: unix_socket.latency,
    };
    let text = serde_json::to_string_pretty(&result)?;
    crate::write_then_print(args.json.as_deref(), &text)?;
    Ok(())
}

fn spawn_peer(
    args: &TransportArgs,
    mode: &str,
    extra: &[&str],
) -> anyhow::Result<(Child, BufReader<std::process::ChildStdout>)> {
    let exe = std::env::current_exe().context("cannot find this executable")?;
    let mut child = Command::new(exe)
        .args(["bench", "transport-peer", "--mode", mode])
        .args([
            "--width",
            &args.width.to_string(),
            "--height",
            &args.height.to_string(),
        ])
        .args(["--frames", &(WARMUP_FRAMES + args.frames).to_string()])
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .context("cannot start the benchmark peer")?;
    let stdout = child.stdout.take().context("peer has no stdout")?;
    Ok((child, BufReader::new(stdout)))
}

fn read_line(reader: &mut BufReader<std::process::ChildStdout>) -> anyhow::Result<String> {
    let mut line = String::new();
    if reader.read_line(&mut line)? == 0 {
        bail!("benchmark peer ended without answering");
    }
    Ok(line.trim().to_owned())
}

/// Paces `total` sends with an iceoryx2 interval: the same event-driven timer for both.
fn paced(
    total: u64,
    interval: Duration,
    mut send: impl FnMut(u64) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut sent = 0;
    worker::paced(interval, || -> anyhow::Result<Flow> {
        send(sent)?;
        sent += 1;
        Ok(if sent == total {
            Flow::Stop
        } else {
            Flow::Continue
        })
    })?;
    if sent < total {
        bail!("interrupted after {sent} frames");
    }
    Ok(())
}

fn finish_peer(
    mut child: Child,
    mut reader: BufReader<std::process::ChildStdout>,
) -> anyhow::Result<PeerReport> {
    let line = read_line(&mut reader)?;
    let status = child.wait()?;
    if !status.success() {
        bail!("benchmark peer failed: {status}");
    }
    serde_json::from_str(&line).with_context(|| format!("peer answered {line:?}"))
}

fn run_iceoryx2(
    args: &TransportArgs,
    frame_bytes: usize,
    total: u64,
    interval: Duration,
) -> anyhow::Result<PeerReport> {
    let prefix = format!("pcbench_{}_", std::process::id());
    let camera = CameraId::new(CAMERA)?;
    let node = pitchcam_runtime::ipc::node_with_prefix("pitchcam-bench", &prefix)?;
    let publisher = frames_topic(&node, &camera)?.publisher(frame_bytes)?;
    let (child, mut reader) = spawn_peer(args, "iceoryx2", &["--prefix", &prefix])?;
    if read_line(&mut reader)? != "ready" {
        bail!("benchmark peer did not become ready");
    }
    // The grabber's own path: loan, write in place through a Mat, stamp, send, wake. The end
    // of stream goes one interval after the last frame, as a source's would: sent at once, it
    // would take the last frame's place in the receiver's one-sample buffer.
    paced(total + 1, interval, |sequence| {
        if sequence == total {
            publisher.send_end_of_stream(
                FrameStamp {
                    sequence: total,
                    capture_ns: monotonic_ns(),
                },
                camera,
            )?;
            return Ok(());
        }
        publisher.publish_bgr(
            args.width,
            args.height,
            |image| -> anyhow::Result<bool> {
                image.set_to_def(&Scalar::all((sequence % 256) as f64))?;
                Ok(true)
            },
            || FrameHeader {
                stamp: FrameStamp {
                    sequence,
                    capture_ns: monotonic_ns(),
                },
                camera,
                ..FrameHeader::default()
            },
        )?;
        Ok(())
    })?;
    finish_peer(child, reader)
}

fn run_unix_socket(
    args: &TransportArgs,
    frame_bytes: usize,
    total: u64,
    interval: Duration,
) -> anyhow::Result<PeerReport> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("frames.sock");
    let listener = UnixListener::bind(&path)?;
    let socket = path.to_string_lossy().into_owned();
    let (child, reader) = spawn_peer(args, "unix-socket", &["--socket", &socket])?;
    let (mut stream, _) = listener.accept()?;
    let mut frame = vec![0u8; frame_bytes];
    paced(total, interval, |sequence| {
        frame.fill(sequence as u8);
        let mut head = [0u8; 16];
        head[..8].copy_from_slice(&sequence.to_le_bytes());
        head[8..].copy_from_slice(&monotonic_ns().to_le_bytes());
        stream.write_all(&head)?;
        stream.write_all(&frame)?;
        Ok(())
    })?;
    drop(stream);
    finish_peer(child, reader)
}

/// The receiving process: records latency per frame and prints the summary as JSON.
pub fn run_peer(args: &PeerArgs) -> anyhow::Result<()> {
    let frame_bytes = args.width as usize * args.height as usize * 3;
    let mut histogram = LatencyHistogram::new();
    let mut checksum = 0u64;
    let (mut received, mut dropped) = (0u64, 0u64);
    // The next measured frame expected; a frame that never came counts as never arriving.
    let mut next = WARMUP_FRAMES;
    let never_arrived = |histogram: &mut LatencyHistogram, n: u64| {
        for _ in 0..n {
            histogram.record_ns(u64::MAX);
        }
    };
    match args.mode {
        PeerMode::Iceoryx2 => {
            let node =
                pitchcam_runtime::ipc::node_with_prefix("pitchcam-bench-peer", &args.prefix)?;
            let frames = frames_topic(&node, &CameraId::new(CAMERA)?)?.subscriber()?;
            println!("ready");
            std::io::stdout().flush()?;
            on_wakeups(frames.listener(), None, |_| -> anyhow::Result<Flow> {
                let Some(sample) = frames.receive_newest()? else {
                    return Ok(Flow::Continue);
                };
                let now = monotonic_ns();
                let header = sample.user_header();
                if header.flags & flags::END_OF_STREAM != 0 {
                    let missed = header.stamp.sequence.saturating_sub(next);
                    dropped += missed;
                    never_arrived(&mut histogram, missed);
                    return Ok(Flow::Stop);
                }
                // Touch the frame so that the receiver holds it, as a worker would.
                let payload = sample.payload();
                checksum =
                    checksum.wrapping_add(payload[0] as u64 + payload[payload.len() - 1] as u64);
                if header.stamp.sequence >= WARMUP_FRAMES {
                    let missed = header.stamp.sequence.saturating_sub(next);
                    dropped += missed;
                    never_arrived(&mut histogram, missed);
                    next = header.stamp.sequence + 1;
                    received += 1;
                    histogram.record_between(header.stamp.capture_ns, now);
                }
                Ok(Flow::Continue)
            })?;
        }
        PeerMode::UnixSocket => {
            let path = args.socket.as_ref().context("--socket is required")?;
            let mut stream = UnixStream::connect(path)?;
            let mut frame = vec![0u8; frame_bytes];
            let mut head = [0u8; 16];
            for _ in 0..args.frames {
                stream.read_exact(&mut head)?;
                stream.read_exact(&mut frame)?;
                let now = monotonic_ns();
                let sequence = u64::from_le_bytes(head[..8].try_into()?);
                let capture_ns = u64::from_le_bytes(head[8..].try_into()?);
                checksum = checksum.wrapping_add(frame[0] as u64 + frame[frame_bytes - 1] as u64);
                if sequence >= WARMUP_FRAMES {
                    received += 1;
                    histogram.record_between(capture_ns, now);
                }
            }
        }
    }
    tracing::debug!(checksum, next, "peer done");
    let report = PeerReport {
        latency: histogram.summary(),
        received,
        dropped,
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}
