//! Children die with the supervisor: `kill -9` of `pitchcam run` leaves no worker running
//! (they used to be re-parented to init and run on, forever on an endless source).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Stdio;
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pitchcam_tests::{Isolation, sim_config};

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
    let mut run = command
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let supervisor = run.id() as i32;
    let deadline = Instant::now() + Duration::from_secs(15);
    while ours(&iso).len() < 5 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(
        ours(&iso).len(),
        5,
        "the supervisor and its four workers run"
    );
    std::thread::sleep(Duration::from_secs(1));
    kill(Pid::from_raw(supervisor), Signal::SIGKILL).unwrap();
    run.wait().unwrap();
    let killed = Instant::now();
    while !ours(&iso).is_empty() && killed.elapsed() < Duration::from_secs(1) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left = ours(&iso);
    assert!(
        left.is_empty(),
        "workers left running 1 s after the supervisor died: {left:?}"
    );
}
