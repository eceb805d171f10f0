//! Bridge benchmark: what `pitchcam-bridge` adds to a command's latency over loopback. A
//! command published in one iceoryx2 prefix (host B) crosses B's bridge, Zenoh over TCP on
//! loopback, and A's bridge, to a subscriber in another prefix (host A); beside it, in the
//! same run, the same publisher and subscriber in one prefix (iceoryx2 alone). Both time
//! from the command's `command_ns` to its receipt, waiting event-driven.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, bail, ensure};
use pitchcam_messages::clock::monotonic_ns;
use pitchcam_messages::{CameraId, FrameStamp, PtzCommand, commands_topic};
use pitchcam_runtime::LatencyHistogram;
use pitchcam_runtime::LatencySummary;
use pitchcam_runtime::worker::{Flow, WaitError, Wake, on_wakeups, paced};
use serde::Serialize;

#[derive(Debug, Clone, clap::Args)]
pub struct BridgeArgs {
    /// Commands timed each way (after 50 of warm-up).
    #[arg(long, default_value_t = 2000)]
    pub commands: u64,
    /// Commands a second (a pipeline sends one a frame).
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// The p99 the bridge may add, microseconds.
    #[arg(long, default_value_t = 300.0)]
    pub target_us: f64,
    /// Write the results as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
pub struct BridgeResult {
    pub commands: u64,
    pub rate_hz: f64,
    pub target_p99_added_us: f64,
    /// Publisher to subscriber in one prefix: iceoryx2 alone.
    pub direct_us: LatencySummary,
    /// Publisher in prefix B to subscriber in prefix A, through both bridges.
    pub bridged_us: LatencySummary,
    /// What the bridges added: bridged minus direct, at each percentile.
    pub added_p50_us: f64,
    pub added_p99_us: f64,
    pub added_p99_over_target: f64,
    /// Commands that did not arrive (lost on the way), each way.
    pub direct_lost: u64,
    pub bridged_lost: u64,
    /// CPU time (user and system) of the two bridges over the bridged run, per 1000
    /// commands carried, ms: what sets how many messages a second one core could carry.
    pub bridges_cpu_ms_per_1000: f64,
}

/// A process's CPU time so far, s (`/proc/<pid>/stat`, user and system, at 100 ticks a
/// second).
fn cpu_secs(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .map_or(Vec::new(), |(_, rest)| rest.split_whitespace().collect());
    // After the command name: state is field 3, utime 14 and stime 15.
    let tick = |i: usize| {
        fields
            .get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    (tick(11) + tick(12)) / 100.0
}

const WARMUP: u64 = 50;
const CAMERA: &str = "bench";

fn bridge_config(dir: &Path, name: &str, bridge: &str) -> anyhow::Result<PathBuf> {
    let path = dir.join(name);
    std::fs::write(
        &path,
        format!(
            "camera = \"{CAMERA}\"\n[source]\nuri = \"sim\"\nwidth = 320\nheight = 180\nfps = 25\n[bridge]\n{bridge}"
        ),
    )?;
    Ok(path)
}

fn start_bridge(config: &Path, prefix: &str) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().context("cannot find this executable")?;
    let bin = exe.with_file_name("pitchcam-bridge");
    ensure!(
        bin.exists(),
        "{} not found (cargo build --release)",
        bin.display()
    );
    let mut child = Command::new(&bin)
        .arg("--config")
        .arg(config)
        .arg("--announce-ready")
        .env("PITCHCAM_IPC_PREFIX", prefix)
        .env("PITCHCAM_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {}", bin.display()))?;
    let mut line = String::new();
    BufReader::new(child.stdout.take().context("no stdout")?).read_line(&mut line)?;
    if line.trim() != "ready" {
        let _ = child.kill();
        bail!("pitchcam-bridge did not start");
    }
    Ok(child)
}

/// Publishes `WARMUP + n` commands in `from` at `rate` and times them on arrival in `to`.
fn time_commands(
    from: &str,
    to: &str,
    n: u64,
    rate: f64,
) -> anyhow::Result<(LatencyHistogram, u64)> {
    let camera = CameraId::new(CAMERA)?;
    let total = WARMUP + n;
    let to_prefix = to.to_owned();
    let (ready_tx, ready) = std::sync::mpsc::sync_channel(1);
    let receiver = std::thread::spawn(move || -> anyhow::Result<(LatencyHistogram, u64)> {
        let node = pitchcam_runtime::ipc::node_with_prefix("bench-bridge-sub", &to_prefix)?;
        let subscriber = commands_topic(&node, &camera)?.subscriber()?;
        let _ = ready_tx.send(());
        let mut histogram = LatencyHistogram::new();
        let mut received = 0u64;
        let mut last = 0u64;
        let mut last_ns = 0u64;
        on_wakeups(
            subscriber.listener(),
            Some(Duration::from_millis(500)),
            |wake| -> Result<Flow, anyhow::Error> {
                if wake == Wake::Interval
                    && received > 0
                    && monotonic_ns().saturating_sub(last_ns) > 2_000_000_000
                {
                    // Two seconds without a command: the rest is lost.
                    return Ok(Flow::Stop);
                }
                while let Some(c) = subscriber.receive_value()? {
                    let now = monotonic_ns();
                    received += 1;
                    last = c.stamp.sequence;
                    last_ns = now;
                    if c.stamp.sequence >= WARMUP {
                        histogram.record_between(c.command_ns, now);
                    }
                }
                Ok(if last + 1 >= total {
                    Flow::Stop
                } else {
                    Flow::Continue
                })
            },
        )
        .map_err(|e: anyhow::Error| e)?;
        Ok((histogram, total.saturating_sub(received)))
    });
    ready.recv().context("the subscriber did not start")?;
    let node = pitchcam_runtime::ipc::node_with_prefix("bench-bridge-pub", from)?;
    let publisher = commands_topic(&node, &camera)?.publisher()?;
    // The bridges see each other, and the subscriber's interest has crossed.
    std::thread::sleep(Duration::from_millis(1500));
    let mut sequence = 0u64;
    paced(
        Duration::from_secs_f64(1.0 / rate),
        || -> Result<Flow, WaitError> {
            let now = monotonic_ns();
            let _ = publisher.send_value(PtzCommand {
                stamp: FrameStamp {
                    sequence,
                    capture_ns: now,
                },
                command_ns: now,
                pan_dps: 1.0,
                ..PtzCommand::default()
            });
            sequence += 1;
            Ok(if sequence >= total {
                Flow::Stop
            } else {
                Flow::Continue
            })
        },
    )?;
    receiver
        .join()
        .map_err(|_| anyhow::anyhow!("the subscriber panicked"))?
}

pub fn run(args: &BridgeArgs) -> anyhow::Result<()> {
    ensure!(
        (1..=1_000_000).contains(&args.commands),
        "--commands {}: give 1 to 1000000",
        args.commands
    );
    ensure!(
        args.rate.is_finite() && (1.0..=10_000.0).contains(&args.rate),
        "--rate must be 1 to 10000 commands a second"
    );
    ensure!(
        args.target_us.is_finite() && args.target_us > 0.0,
        "--target-us must be a positive number"
    );
    let dir = tempfile::tempdir()?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let (a, b) = (
        format!("pcbench_{}_a_", std::process::id()),
        format!("pcbench_{}_b_", std::process::id()),
    );
    let config_a = bridge_config(
        dir.path(),
        "a.toml",
        &format!(
            "site = \"a\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\n[[bridge.import]]\ntopic = \"commands\"\nsite = \"b\"\n"
        ),
    )?;
    let config_b = bridge_config(
        dir.path(),
        "b.toml",
        &format!(
            "site = \"b\"\nconnect = [\"tcp/127.0.0.1:{port}\"]\nmax_command_age_ms = 1000\n[[bridge.export]]\ntopic = \"commands\"\n"
        ),
    )?;
    let direct = time_commands(&a, &a, args.commands, args.rate);
    let mut bridge_a = start_bridge(&config_a, &a)?;
    let cpu_before = cpu_secs(bridge_a.id());
    let mut cpu = 0.0;
    let bridged = start_bridge(&config_b, &b).and_then(|mut bridge_b| {
        let r = time_commands(&b, &a, args.commands, args.rate);
        cpu = cpu_secs(bridge_a.id()) - cpu_before + cpu_secs(bridge_b.id());
        let _ = bridge_b.kill();
        let _ = bridge_b.wait();
        r
    });
    let _ = bridge_a.kill();
    let _ = bridge_a.wait();
    // Killed, the bridges leave what they held under each prefix (their ports' segments and
    // event files, a node each): removed now that no node lives under either.
    for prefix in [&a, &b] {
        let removed = pitchcam_runtime::ipc::remove_leftovers_if_unused(prefix);
        tracing::debug!(prefix = %prefix, files = removed, "removed the bridges' leftovers");
    }
    let ((direct, direct_lost), (bridged, bridged_lost)) = (direct?, bridged?);
    let (d, br) = (direct.summary(), bridged.summary());
    let added_p99 = br.p99 - d.p99;
    let result = BridgeResult {
        commands: args.commands,
        rate_hz: args.rate,
        target_p99_added_us: args.target_us,
        direct_us: d,
        bridged_us: br,
        added_p50_us: br.p50 - d.p50,
        added_p99_us: added_p99,
        added_p99_over_target: added_p99 / args.target_us,
        direct_lost,
        bridged_lost,
        bridges_cpu_ms_per_1000: cpu * 1e6 / (WARMUP + args.commands) as f64,
    };
    let text = serde_json::to_string_pretty(&result)?;
    crate::write_then_print(args.json.as_deref(), &text)?;
    Ok(())
}
