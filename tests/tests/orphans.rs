//! Children die with the supervisor: `kill -9` of `pitchcam run` leaves no worker running
//! (they used to be re-parented to init and run on, forever on an endless source), and a new
//! run with the same prefix starts clean and counts right (it used to merge with orphans).
//! A second pipeline on a live one's camera is refused, naming the live one's pid.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Stdio;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pitchcam_tests::{Isolation, csv_sequences, json, sim_config, stderr};

/// Kills the supervisor when the test ends early (a failed assertion before its own kill),
/// so that its endless pipeline is not left running: its workers follow it.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The pids of this test's running processes.
fn ours(iso: &Isolation) -> Vec<i32> {
    iso.processes().into_iter().map(|(pid, _)| pid).collect()
}

#[test]
fn killing_the_supervisor_takes_every_worker_with_it() {
    let _one = pitchcam_tests::exclusive();
    let iso = Isolation::new("orphans");
    // An endless simulator source: nothing ends on its own.
    let config = iso.config(
        "endless.toml",
        &sim_config("orphantest", 320, 180, 25.0, 1).replace("frames = 1\n", ""),
    );
    let (mut command, _, _) = iso.pipeline(&config);
    let mut run = KillOnDrop(
        command
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let supervisor = run.0.id() as i32;
    let deadline = Instant::now() + Duration::from_secs(15);
    while ours(&iso).len() < 6 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(
        ours(&iso).len(),
        6,
        "the supervisor and its five workers run"
    );
    std::thread::sleep(Duration::from_secs(1));
    kill(Pid::from_raw(supervisor), Signal::SIGKILL).unwrap();
    run.0.wait().unwrap();
    let killed = Instant::now();
    while !ours(&iso).is_empty() && killed.elapsed() < Duration::from_secs(1) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left = ours(&iso);
    assert!(
        left.is_empty(),
        "workers left running 1 s after the supervisor died: {left:?}"
    );
    let dead_run_dir = run_dir_of(supervisor);
    assert!(
        dead_run_dir.is_some(),
        "the killed supervisor's run folder should be there to clean"
    );

    // A new run with the same prefix and camera: it starts, counts its own frames only, and
    // removes the dead run's folder.
    let config = iso.config("again.toml", &sim_config("orphantest", 320, 180, 25.0, 50));
    let (mut command, report_path, csv) = iso.pipeline(&config);
    let output = command.output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let report = json(&report_path);
    let f = &report["frames"];
    assert_eq!(f["published"], 50, "{report}");
    assert_eq!(f["unaccounted"], 0, "{report}");
    assert_eq!(f["lost"], 0, "{report}");
    let sequences = csv_sequences(&csv);
    assert_eq!(
        f["commands_received"].as_u64().unwrap(),
        sequences.len() as u64
    );
    let mut sorted = sequences.clone();
    sorted.dedup();
    assert_eq!(
        sorted.len(),
        sequences.len(),
        "duplicate commands: merged with a dead run?"
    );
    assert!(sequences.iter().all(|&s| s < 50), "{sequences:?}");
    assert!(
        dead_run_dir.is_some_and(|d| !d.exists()),
        "the dead run's folder was not cleaned"
    );
}

/// The run folder whose pid file names `pid`.
fn run_dir_of(pid: i32) -> Option<std::path::PathBuf> {
    std::fs::read_dir(std::env::temp_dir())
        .ok()?
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("pitchcam-run-"))
                && std::fs::read_to_string(p.join("supervisor.pid"))
                    .is_ok_and(|t| t.trim() == pid.to_string())
        })
}

#[test]
fn a_second_pipeline_on_a_live_ones_camera_is_refused_with_its_pid() {
    let _one = pitchcam_tests::exclusive();
    let iso = Isolation::new("twice");
    let config = iso.config(
        "endless.toml",
        &sim_config("twicetest", 320, 180, 25.0, 1).replace("frames = 1\n", ""),
    );
    let (mut command, _, csv) = iso.pipeline(&config);
    let mut first = command
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Running: commands reach the camera.
    pitchcam_tests::wait_for_commands(&csv, 3);
    let mut again = iso.command(&pitchcam_tests::bin("pitchcam"));
    again.arg("run").arg("--config").arg(&config);
    let started = Instant::now();
    let second = again.output().unwrap();
    let took = started.elapsed();
    let err = stderr(&second);
    kill(Pid::from_raw(first.id() as i32), Signal::SIGINT).unwrap();
    let first_status = first.wait().unwrap();
    assert_eq!(second.status.code(), Some(4), "{err}");
    assert!(
        err.contains("another pipeline is running on camera twicetest")
            && err.contains(&format!("pid {}", first.id())),
        "{err}"
    );
    assert!(took < Duration::from_secs(5), "refused only after {took:?}");
    // The first pipeline was not disturbed.
    assert!(first_status.success(), "{first_status:?}");
}
