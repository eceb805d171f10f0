//! Helpers for the multi-process tests: find the built binaries, isolate each test's iceoryx2
//! files under its own prefix, write configurations, and check nothing is left behind.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A built binary of the workspace, beside the test executable's `deps/` folder (Cargo only
/// sets `CARGO_BIN_EXE_*` inside the package that owns a binary).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let path = profile_dir.join(name);
    assert!(
        path.is_file(),
        "{} is not built: run `cargo build --release` first",
        path.display()
    );
    path
}

/// Pipelines of one test binary run one at a time: "no frame lost" holds only when nothing
/// is slow, and two pipelines on a 2-core machine make each other slow.
pub fn exclusive() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A child process killed (and reaped) when the guard is dropped: a test that fails midway
/// leaves no worker running, holding its pipes open.
#[derive(Debug)]
pub struct ChildGuard(pub Option<std::process::Child>);

impl ChildGuard {
    /// Waits for the child to end by itself, and takes it out of the guard.
    pub fn wait(&mut self) -> std::io::Result<std::process::ExitStatus> {
        match self.0.take() {
            Some(mut child) => child.wait(),
            None => Err(std::io::Error::other("the child was already waited for")),
        }
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// One test's isolation: its own iceoryx2 prefix and a scratch directory. Nothing of the
/// prefix outlives it once no node lives under it: a test that failed midway leaves no
/// segment behind, and none leaves iceoryx2's node counter (one 16-byte file a prefix, kept
/// by iceoryx2 on purpose and never reused by a unique prefix: some forty a run of the
/// tests piled up in `/dev/shm`).
#[derive(Debug)]
pub struct Isolation {
    pub prefix: String,
    pub dir: tempfile::TempDir,
    _leftovers: pitchcam_runtime::ipc::LeftoversRemoved,
}

impl Isolation {
    pub fn new(test: &str) -> Self {
        let prefix = format!("pct_{}_{}_", std::process::id(), test);
        let dir = tempfile::Builder::new()
            .prefix(&format!("pitchcam-{test}-"))
            .tempdir()
            .unwrap_or_else(|e| panic!("tempdir: {e}"));
        let _leftovers = pitchcam_runtime::ipc::LeftoversRemoved::on_drop(&prefix);
        Self {
            prefix,
            dir,
            _leftovers,
        }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// A command with this test's prefix in its environment.
    pub fn command(&self, program: &Path) -> Command {
        let mut c = Command::new(program);
        c.env("PITCHCAM_IPC_PREFIX", &self.prefix)
            .env("PITCHCAM_LOG", "info");
        c
    }

    /// `pitchcam run` on a configuration, writing its report and latency CSV into this test's
    /// directory; returns the command and those two paths.
    pub fn pipeline(&self, config: &Path) -> (Command, PathBuf, PathBuf) {
        let (report, csv) = (self.path("report.json"), self.path("latency.csv"));
        let mut command = self.command(&bin("pitchcam"));
        command
            .arg("run")
            .arg("--config")
            .arg(config)
            .arg("--report")
            .arg(&report)
            .arg("--latency-csv")
            .arg(&csv);
        (command, report, csv)
    }

    /// Starts `binary` on `config` with `--announce-ready` and `args` (its log at warn, its
    /// stderr this test's), and waits for its "ready" line.
    pub fn start_ready(&self, binary: &str, config: &Path, args: &[&str]) -> ChildGuard {
        use std::io::BufRead as _;
        let mut child = self
            .command(&bin(binary))
            .arg("--config")
            .arg(config)
            .args(args)
            .arg("--announce-ready")
            .env("PITCHCAM_LOG", "warn")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("start {binary}: {e}"));
        let mut ready = String::new();
        if let Some(out) = child.stdout.take() {
            std::io::BufReader::new(out)
                .read_line(&mut ready)
                .unwrap_or_else(|e| panic!("{binary}: {e}"));
        }
        let guard = ChildGuard(Some(child));
        assert_eq!(ready.trim(), "ready", "{binary}");
        guard
    }

    /// Writes a pipeline configuration and returns its path.
    pub fn config(&self, name: &str, text: &str) -> PathBuf {
        let path = self.path(name);
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("write {}: {e}", path.display()));
        path
    }

    /// Running processes (zombies left out) whose environment carries this test's prefix:
    /// its pipeline's supervisor and workers, as (pid, program path).
    pub fn processes(&self) -> Vec<(i32, String)> {
        let tag = format!("PITCHCAM_IPC_PREFIX={}", self.prefix);
        let mut found = Vec::new();
        let Ok(entries) = std::fs::read_dir("/proc") else {
            return found;
        };
        for entry in entries.flatten() {
            let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
                continue;
            };
            let stat = std::fs::read_to_string(entry.path().join("stat")).unwrap_or_default();
            if stat
                .rsplit(')')
                .next()
                .is_some_and(|rest| rest.trim_start().starts_with('Z'))
            {
                continue;
            }
            let environ = std::fs::read(entry.path().join("environ")).unwrap_or_default();
            if !environ.split(|b| *b == 0).any(|kv| kv == tag.as_bytes()) {
                continue;
            }
            let cmdline = std::fs::read(entry.path().join("cmdline")).unwrap_or_default();
            let program = cmdline.split(|b| *b == 0).next().unwrap_or_default();
            found.push((pid, String::from_utf8_lossy(program).into_owned()));
        }
        found
    }

    /// The pid of this test's running process whose program path ends with `binary` and
    /// whose arguments start with `first_arg` (e.g. `--config`, which tells the main vision
    /// worker from the robot's, `--camera robot ...`), waiting up to `within` for it.
    pub fn find_process(
        &self,
        binary: &str,
        first_arg: Option<&str>,
        within: std::time::Duration,
    ) -> Option<i32> {
        let deadline = std::time::Instant::now() + within;
        loop {
            for (pid, program) in self.processes() {
                if !program.ends_with(&format!("/{binary}")) {
                    continue;
                }
                let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
                let arg = cmdline
                    .split(|b| *b == 0)
                    .nth(1)
                    .map(|a| String::from_utf8_lossy(a).into_owned());
                if first_arg.is_none_or(|want| arg.as_deref() == Some(want)) {
                    return Some(pid);
                }
            }
            if std::time::Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }

    /// iceoryx2 files of this prefix still present but its 16-byte node counter
    /// (`*.global_mgmt`), which iceoryx2 keeps on purpose: what processes run without a
    /// supervisor must not leave.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        let mut found = self.all_leftovers();
        found.retain(|p| !p.to_string_lossy().ends_with(".global_mgmt"));
        found
    }

    /// Every iceoryx2 file of this prefix still present, the node counter among them: what a
    /// supervised run must leave none of (its supervisor removes every file of its prefix once
    /// no process lives under it).
    pub fn all_leftovers(&self) -> Vec<PathBuf> {
        let mut found = Vec::new();
        for root in ["/dev/shm", "/tmp/iceoryx2"] {
            collect(Path::new(root), &self.prefix, &mut found);
        }
        found
    }
}

fn collect(dir: &Path, prefix: &str, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            collect(&path, prefix, found);
        } else if entry.file_name().to_string_lossy().starts_with(prefix) {
            found.push(path);
        }
    }
}

/// A simulator pipeline configuration at a small size.
pub fn sim_config(camera: &str, width: u32, height: u32, fps: f64, frames: u64) -> String {
    format!(
        "camera = \"{camera}\"\nbudget_us = 20000\n[source]\nuri = \"sim\"\nwidth = {width}\nheight = {height}\nfps = {fps}\nframes = {frames}\nseed = 7\n[camera_head]\nreport_interval_secs = 0.0\n"
    )
}

pub fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

pub fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// Reads a JSON file.
pub fn json(path: &Path) -> serde_json::Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parse {}: {e}", path.display()))
}

/// Waits until a running pipeline's latency CSV holds `lines` lines (header included): its
/// commands reach the camera. Panics after 20 s.
pub fn wait_for_commands(csv: &Path, lines: usize) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    while std::fs::read_to_string(csv).map_or(0, |t| t.lines().count()) < lines {
        assert!(
            std::time::Instant::now() < deadline,
            "the pipeline does not run: {} has fewer than {lines} lines",
            csv.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// The sequence numbers in a camera latency CSV, in file order.
pub fn csv_sequences(path: &Path) -> Vec<u64> {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    text.lines()
        .skip(1)
        .filter_map(|l| l.split(',').next()?.parse().ok())
        .collect()
}

/// Column `column` (0 first) of each line after the header of the CSV at `path`; a value that
/// does not parse fails the test.
pub fn csv_column<T: std::str::FromStr>(path: &Path, column: usize) -> Vec<T> {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    text.lines()
        .skip(1)
        .map(|l| {
            let value = l.split(',').nth(column);
            match value.map(str::parse) {
                Some(Ok(v)) => v,
                _ => panic!("{}: column {column} of {l:?}", path.display()),
            }
        })
        .collect()
}

/// The Python of the project's virtual environment (made by `scripts/python-env`, with the
/// peers the tests drive: visca-over-ip, trackeval...).
pub fn python() -> PathBuf {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/python-env");
    let out = Command::new(script)
        .output()
        .unwrap_or_else(|e| panic!("scripts/python-env: {e}"));
    assert!(out.status.success(), "python-env: {}", stderr(&out));
    PathBuf::from(stdout(&out).trim())
}

/// An H.264 test stream (`lavfi`, e.g. `testsrc=size=320x180:rate=25`) sent in real time as
/// MPEG-TS over UDP to `url` for `secs`, encoded with `x264_args` (GOP, preset, tune).
pub fn send_udp_stream(
    lavfi: &str,
    secs: u32,
    x264_args: &[&str],
    url: &str,
) -> std::process::Child {
    Command::new("ffmpeg")
        .args(["-loglevel", "error", "-re", "-f", "lavfi", "-i", lavfi])
        .args([
            "-t",
            &secs.to_string(),
            "-pix_fmt",
            "yuv420p",
            "-c:v",
            "libx264",
        ])
        .args(x264_args)
        .args(["-f", "mpegts", url])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("ffmpeg: {e}"))
}

impl Isolation {
    /// [`Isolation::pipeline`] started, its stdout dropped and its stderr kept for the test;
    /// returns the process and the report and latency CSV paths.
    pub fn spawn_pipeline(&self, config: &Path) -> (std::process::Child, PathBuf, PathBuf) {
        let (mut command, report, csv) = self.pipeline(config);
        let child = command
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("pitchcam run: {e}"));
        (child, report, csv)
    }
}

/// Prometheus metrics scraped by the Python Prometheus client's OpenMetrics parser.
#[allow(clippy::unwrap_used, clippy::expect_used)] // a scrape that cannot be read should fail the test loudly
pub mod metrics {
    use std::collections::BTreeMap;
    use std::path::Path;
    use std::process::Command;

    use serde_json::Value;

    use super::{python, stderr, stdout};

    /// One scrape: sample name and labels (sorted, `k=v,...`) to value, and the family types.
    #[derive(Debug)]
    pub struct Page {
        pub samples: BTreeMap<(String, String), f64>,
        pub families: BTreeMap<String, String>,
    }

    impl Page {
        pub fn get(&self, name: &str, labels: &str) -> f64 {
            *self
                .samples
                .get(&(name.to_owned(), labels.to_owned()))
                .unwrap_or_else(|| panic!("no sample {name}{{{labels}}}"))
        }
    }

    pub fn scrape(url: &str) -> Page {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/scrape.py");
        let out = Command::new(python())
            .arg(script)
            .arg(url)
            .output()
            .unwrap();
        assert!(out.status.success(), "scrape: {}", stderr(&out));
        let v: Value = serde_json::from_str(&stdout(&out)).unwrap();
        assert!(
            v["content_type"]
                .as_str()
                .unwrap()
                .starts_with("application/openmetrics-text"),
            "{}",
            v["content_type"]
        );
        let mut samples = BTreeMap::new();
        for s in v["samples"].as_array().unwrap() {
            let labels: BTreeMap<String, String> = s[1]
                .as_object()
                .unwrap()
                .iter()
                .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_owned()))
                .collect();
            let labels = labels
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join(",");
            samples.insert(
                (s[0].as_str().unwrap().to_owned(), labels),
                s[2].as_f64().unwrap(),
            );
        }
        let families = v["families"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, t)| (k.clone(), t.as_str().unwrap().to_owned()))
            .collect();
        Page { samples, families }
    }
}

/// Watches a child's log (its stderr, taken): sends each of `patterns` on the channel when a
/// line holding it comes.
pub fn watch_log(
    stderr: std::process::ChildStderr,
    patterns: &'static [&'static str],
) -> std::sync::mpsc::Receiver<&'static str> {
    use std::io::BufRead;
    let (tx, rx) = std::sync::mpsc::sync_channel(64);
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            for p in patterns {
                if line.contains(p) {
                    let _ = tx.send(*p);
                }
            }
        }
    });
    rx
}
