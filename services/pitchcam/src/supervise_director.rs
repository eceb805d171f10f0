//! The director's process in a run of several cameras: started with the pipelines, started
//! again if it dies (its cut log carried on, its statistics added up), stopped with SIGTERM
//! once every pipeline has ended, and reported; and beside it, when asked, the programme's
//! recorder.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use crossbeam::channel::{Receiver, bounded, select};
use pitchcam_director::live::DirectorStats;
use serde::Serialize;

/// Times the director is started again before the run goes on without it.
const RESTARTS: u32 = 3;

/// What the run's director did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DirectorRun {
    pub config: PathBuf,
    /// Its statistics, every incarnation's added up; `None` when none wrote any.
    pub stats: Option<DirectorStats>,
    pub restarts: u32,
    /// Why it stopped for good before the end, if it did.
    pub error: Option<String>,
    /// Where each cut was logged.
    pub programme_log: Option<PathBuf>,
}

impl DirectorRun {
    pub fn table(&self) -> String {
        let mut out = format!("director ({}):", self.config.display());
        match &self.stats {
            Some(s) => {
                let on_air: Vec<String> = s
                    .on_air_secs
                    .iter()
                    .map(|(c, secs)| format!("{c} {secs:.1} s"))
                    .collect();
                out.push_str(&format!(
                    " {} cuts ({} for a camera down), on air: {}; none up {:.1} s; shortest shot {}; {} restarts",
                    s.cuts,
                    s.cuts_for_a_camera_down,
                    on_air.join(", "),
                    s.none_on_air_secs,
                    s.shortest_shot_s
                        .map_or_else(|| "-".into(), |v| format!("{v:.2} s")),
                    self.restarts
                ));
            }
            None => out.push_str(" no statistics"),
        }
        if let Some(e) = &self.error {
            out.push_str(&format!("; error: {e}"));
        }
        out.push('\n');
        out
    }
}

/// Runs the director from `config` until `stop` says the pipelines have ended (or until it
/// ends by itself, every camera's stream over), started again up to [`RESTARTS`] times.
pub fn run(
    bin_dir: &Path,
    config: &Path,
    programme_log: Option<&Path>,
    stop: &Receiver<()>,
) -> DirectorRun {
    let mut run = DirectorRun {
        config: config.to_owned(),
        programme_log: programme_log.map(Path::to_owned),
        ..DirectorRun::default()
    };
    let dir = match tempfile::tempdir() {
        Ok(d) => d,
        Err(e) => {
            run.error = Some(format!("cannot make a folder for its statistics: {e}"));
            return run;
        }
    };
    for generation in 0.. {
        let stats_path = dir.path().join(format!("director-{generation}.json"));
        let mut command = Command::new(bin_dir.join("pitchcam-director"));
        command
            .arg("--config")
            .arg(config)
            .arg("--stats")
            .arg(&stats_path)
            .stdin(Stdio::null())
            .stdout(Stdio::null());
        if let Some(log) = programme_log {
            command.arg("--programme-log").arg(log);
        }
        crate::supervise::die_with_parent(&mut command);
        let child = match command.spawn() {
            Ok(c) => c,
            Err(e) => {
                run.error = Some(format!("cannot start pitchcam-director: {e}"));
                return run;
            }
        };
        tracing::info!(pid = child.id(), generation, "director started");
        let (status, stopping) = wait_or_stop(child, stop);
        if let Some(stats) = read_stats(&stats_path) {
            match &mut run.stats {
                Some(all) => all.merge(&stats),
                None => run.stats = Some(stats),
            }
        }
        let ok = matches!(&status, Some(Ok(s)) if s.success());
        if stopping || ok {
            if !ok {
                run.error = Some(format!("pitchcam-director stopped with {status:?}"));
            }
            return run;
        }
        if run.restarts >= RESTARTS {
            run.error = Some(format!(
                "pitchcam-director exited ({status:?}) {} times; the run went on without it",
                run.restarts + 1
            ));
            tracing::error!("the director failed for good; no programme from here on");
            // Wait for the end all the same: the report is made then.
            let _ = stop.recv();
            return run;
        }
        run.restarts += 1;
        tracing::warn!(
            ?status,
            restarts = run.restarts,
            "the director exited; starting it again"
        );
    }
    run
}

/// Waits for `child` to exit, or for `stop`, then stops it with SIGTERM and waits for that:
/// its exit status, and whether it was stopped.
fn wait_or_stop(
    mut child: std::process::Child,
    stop: &Receiver<()>,
) -> (Option<std::io::Result<std::process::ExitStatus>>, bool) {
    let pid = child.id();
    let (exited_tx, exited) = bounded(1);
    let waiter = std::thread::spawn(move || {
        let _ = exited_tx.send(child.wait());
    });
    let outcome = select! {
        recv(exited) -> status => (status.ok(), false),
        recv(stop) -> _ => {
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(pid as i32),
                nix::sys::signal::Signal::SIGTERM,
            );
            (exited.recv().ok(), true)
        }
    };
    let _ = waiter.join();
    outcome
}

fn read_stats(path: &Path) -> Option<DirectorStats> {
    let bytes = std::fs::read(path).ok()?;
    serde_json::from_slice(&bytes).ok()
}

/// What the run's programme recorder did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RecordingRun {
    pub out: PathBuf,
    /// What it recorded; `None` when it wrote no statistics.
    pub recorded: Option<pitchcam_programme::Recorded>,
    /// Why it stopped before the end, if it did.
    pub error: Option<String>,
}

impl RecordingRun {
    pub fn table(&self) -> String {
        let mut out = format!("programme recording ({}):", self.out.display());
        match &self.recorded {
            Some(r) => {
                let by: Vec<String> = r
                    .frames_by_camera
                    .iter()
                    .map(|(c, n)| format!("{c} {n}"))
                    .collect();
                out.push_str(&format!(
                    " {} frames ({}; {} holding the picture before, {} dropped), {} cuts followed",
                    r.frames_written,
                    by.join(", "),
                    r.frames_repeated,
                    r.frames_dropped,
                    r.cuts_followed
                ));
            }
            None => out.push_str(" no statistics"),
        }
        if let Some(e) = &self.error {
            out.push_str(&format!("; error: {e}"));
        }
        out.push('\n');
        out
    }
}

/// Records the programme of `configs`' cameras to `out` with `pitchcam-programme`, from the
/// start until `stop` says the pipelines have ended (SIGTERM: the file is finished). It is
/// not started again if it dies: a second recorder would overwrite the first's file.
pub fn record_programme(
    bin_dir: &Path,
    configs: &[pitchcam_runtime::PipelineConfig],
    out: &Path,
    stop: &Receiver<()>,
) -> RecordingRun {
    let mut run = RecordingRun {
        out: out.to_owned(),
        ..RecordingRun::default()
    };
    let dir = match tempfile::tempdir() {
        Ok(d) => d,
        Err(e) => {
            run.error = Some(format!("cannot make a folder for its files: {e}"));
            return run;
        }
    };
    let stats_path = dir.path().join("programme.json");
    let mut command = Command::new(bin_dir.join("pitchcam-programme"));
    for (i, config) in configs.iter().enumerate() {
        let path = dir.path().join(format!("camera-{i}.toml"));
        if let Err(e) = std::fs::write(&path, config.to_toml()) {
            run.error = Some(format!("cannot write {}: {e}", path.display()));
            return run;
        }
        command.arg("--config").arg(path);
    }
    // The first camera's picture size and rate.
    let first = configs.first();
    let (w, h) = first
        .and_then(|c| c.source.width.zip(c.source.height))
        .unwrap_or((1280, 720));
    let fps = first.and_then(|c| c.source.fps).unwrap_or(25.0);
    command
        .arg("--out")
        .arg(out)
        .arg("--size")
        .arg(format!("{w}x{h}"))
        .arg("--fps")
        .arg(fps.to_string())
        .arg("--stats")
        .arg(&stats_path)
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    crate::supervise::die_with_parent(&mut command);
    let child = match command.spawn() {
        Ok(c) => c,
        Err(e) => {
            run.error = Some(format!("cannot start pitchcam-programme: {e}"));
            return run;
        }
    };
    tracing::info!(pid = child.id(), out = %out.display(), "programme recorder started");
    let (status, _) = wait_or_stop(child, stop);
    run.recorded = std::fs::read(&stats_path)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    if !matches!(&status, Some(Ok(s)) if s.success()) {
        run.error = Some(format!("pitchcam-programme stopped with {status:?}"));
    }
    run
}
