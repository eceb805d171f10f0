//! Shared memory sized to use: a 1080p pipeline reserves only the frames its readers can
//! hold, every file is owner-only, none outlives the run, and a `/dev/shm` too small for the
//! pipeline is refused at start with the size it needs (a tmpfs of 16 MB mounted over
//! /dev/shm in the test's own mount namespace).

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::os::unix::fs::PermissionsExt as _;
use std::process::{Command, Stdio};

use pitchcam_tests::{Isolation, bin, exclusive, json, sim_config, stderr, wait_for_commands};

/// The files under /dev/shm of this test's prefix: (name, apparent size, mode).
fn shm_files(prefix: &str) -> Vec<(String, u64, u32)> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .filter_map(|e| {
            let m = e.metadata().ok()?;
            Some((
                e.file_name().to_string_lossy().into_owned(),
                m.len(),
                m.permissions().mode() & 0o777,
            ))
        })
        .collect()
}

#[test]
fn a_1080p_pipeline_reserves_at_most_40_mb_owner_only_and_leaves_nothing() {
    let _one = exclusive();
    let iso = Isolation::new("shm1080");
    let config = iso.config("hd.toml", &sim_config("shm1080", 1920, 1080, 25.0, 125));
    let (run, report, csv) = iso.spawn_pipeline(&config);
    wait_for_commands(&csv, 20);
    let files = shm_files(&iso.prefix);
    let output = run.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let total: u64 = files.iter().map(|f| f.1).sum();
    eprintln!(
        "1080p pipeline (vision and tracking read its frames): {} files, {:.1} MB in /dev/shm",
        files.len(),
        total as f64 / 1e6
    );
    assert!(total <= 40_000_000, "{total} bytes: {files:?}");
    let open: Vec<_> = files.iter().filter(|f| f.2 & 0o077 != 0).collect();
    assert!(open.is_empty(), "files others can read or write: {open:?}");
    assert_eq!(json(&report)["frames"]["published"], 125);
    let left = shm_files(&iso.prefix);
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn a_dev_shm_too_small_is_refused_with_the_size_needed() {
    let _one = exclusive();
    let iso = Isolation::new("shmsmall");
    let config = iso.config("hd.toml", &sim_config("shmsmall", 1920, 1080, 25.0, 25));
    let output = Command::new("unshare")
        .args(["--mount", "sh", "-c"])
        .arg("mount -t tmpfs -o size=16m tmpfs /dev/shm && exec \"$@\"")
        .arg("sh")
        .arg(bin("pitchcam"))
        .args(["run", "--config"])
        .arg(&config)
        .env("PITCHCAM_IPC_PREFIX", &iso.prefix)
        .env("PITCHCAM_LOG", "warn")
        .stdout(Stdio::null())
        .output()
        .unwrap();
    let err = stderr(&output);
    // Five frames of 1920x1080 BGR (two readers, two frames each, and one being written).
    assert!(
        err.contains("shared memory: the frames of camera shmsmall (5 frames of 1920x1080 for 2 readers) needs 31.1 MB in /dev/shm"),
        "{err}"
    );
    assert_eq!(output.status.code(), Some(4), "{err}");
}
