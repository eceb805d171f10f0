//! Who may touch the frames and commands: a pipeline's shared-memory files (under `/dev/shm`)
//! and iceoryx2's service, node and event files (under `/tmp/iceoryx2`) are its user's alone.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::os::unix::fs::PermissionsExt;
use std::process::Stdio;

use pitchcam_tests::{Isolation, sim_config, stderr};

#[test]
fn a_running_pipelines_shared_memory_is_its_users_alone() {
    let _one = pitchcam_tests::exclusive();
    let iso = Isolation::new("access");
    let config = iso.config(
        "access.toml",
        &sim_config("accesstest", 320, 180, 25.0, 100),
    );
    let (mut command, _, csv) = iso.pipeline(&config);
    let run = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Running: commands reach the camera, so every service and port exists.
    pitchcam_tests::wait_for_commands(&csv, 10);
    let files = iso.leftovers();
    let output = run.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    // Frames, features, commands, poses and live boards: data segments and their
    // management files, and the event sockets.
    let data = files
        .iter()
        .filter(|p| p.starts_with("/dev/shm") && p.extension().is_some_and(|e| e == "data"))
        .count();
    assert!(data >= 4, "too few shared-memory segments found: {files:?}");
    let open: Vec<String> = files
        .iter()
        .filter_map(|p| {
            let mode = std::fs::metadata(p).ok()?.permissions().mode() & 0o777;
            (mode & 0o077 != 0).then(|| format!("{} {mode:o}", p.display()))
        })
        .collect();
    assert!(
        open.is_empty(),
        "files open to the group or others: {open:?}"
    );
}
