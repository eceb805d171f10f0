//! The command path first (`[priority]`): each process of a real pipeline is scheduled as
//! configured, as the kernel reports it (read back from `/proc` into the report), and what
//! needs a privilege this machine does not grant falls back with a warning.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use pitchcam_tests::*;

fn run(iso: &Isolation, name: &str, priority: &str) -> (serde_json::Value, String) {
    let text = format!(
        "{}\n[priority]\n{priority}\n",
        sim_config(name, 320, 180, 25.0, 50)
    );
    let config = iso.config(&format!("{name}.toml"), &text);
    let (mut command, report, _) = iso.pipeline(&config);
    let out = command
        .env(
            "PITCHCAM_LOG",
            "info,pitchcam::priority=debug,pitchcam_runtime::worker=debug",
        )
        .arg("--record")
        .arg(iso.path(&format!("{name}.mp4")))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    (json(&report), stderr(&out))
}

fn scheduling(report: &serde_json::Value) -> std::collections::BTreeMap<String, String> {
    report["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["name"].as_str().unwrap().to_owned(),
                p["scheduling"].as_str().unwrap().to_owned(),
            )
        })
        .collect()
}

#[test]
fn the_command_path_runs_ahead_of_the_work_that_can_wait_and_the_monitor_runs_idle() {
    let _one = exclusive();
    let iso = Isolation::new("priority");
    // Raising a nice level needs no privilege.
    let (report, _) = run(
        &iso,
        "prionice",
        "command_path_nice = 2\nbackground_nice = 12\n",
    );
    let s = scheduling(&report);
    for p in [
        "pitchcam-grabber",
        "pitchcam-vision",
        "pitchcam-control",
        "pitchcam-camera",
    ] {
        assert_eq!(s[p], "nice 2", "{p}: {s:?}");
    }
    assert_eq!(s["pitchcam-tracking"], "nice 12", "{s:?}");
    assert_eq!(s["pitchcam-monitor"], "idle", "{s:?}");

    // SCHED_FIFO on one CPU: granted to a privileged user; otherwise the process runs as
    // the kernel allowed, and the warning names what it needs.
    let (report, err) = run(
        &iso,
        "priofifo",
        "command_path_fifo = 5\ncommand_path_cpus = [0]\n",
    );
    let s = scheduling(&report);
    if s["pitchcam-vision"].starts_with("fifo") {
        assert_eq!(s["pitchcam-vision"], "fifo 5 on cpus 0", "{s:?}");
        assert_eq!(s["pitchcam-tracking"], "nice 10", "{s:?}");
        // Each started at its nice level and was given SCHED_FIFO once ready: its start-up
        // took no core from a pipeline already running.
        let promoted = err
            .lines()
            .filter(|l| l.contains("ready: promoted") && l.contains("fifo 5"))
            .count();
        assert_eq!(promoted, 4, "{err}");
        // And each left it when its loop ended: its teardown took no core from a pipeline
        // still running.
        let left = err
            .lines()
            .filter(|l| l.contains("the loop ended: SCHED_OTHER from here"))
            .count();
        assert!(left >= 4, "{left} left SCHED_FIFO at the end: {err}");
    } else {
        assert!(err.contains("SCHED_FIFO needs CAP_SYS_NICE"), "{err}");
    }
}

/// The kernel's limit on the cores' idle states, microseconds (`None`: not readable, not root).
fn wake_limit() -> Option<i32> {
    use std::io::Read;
    let mut now = [0u8; 4];
    std::fs::File::open("/dev/cpu_dma_latency")
        .and_then(|mut f| f.read_exact(&mut now))
        .ok()?;
    Some(i32::from_ne_bytes(now))
}

/// `priority.cpu_dma_latency_us`: the supervisor holds the request for the run (the report
/// says what the kernel held the cores to) and lets it go at the end. Without root it is
/// refused with the reason, and the run goes on.
#[test]
fn the_cores_are_kept_awake_for_the_run_and_let_go_after() {
    let _one = exclusive();
    let iso = Isolation::new("wake");
    let before = wake_limit();
    let text = format!(
        "{}\n[priority]\ncpu_dma_latency_us = 0\n",
        sim_config("wake", 320, 180, 25.0, 100)
    );
    let config = iso.config("wake.toml", &text);
    let (mut command, report, _) = iso.pipeline(&config);
    let mut child = command
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let said = watch_log(
        child.stderr.take().unwrap(),
        &[
            "cores kept out of idle states",
            "not granted",
            "pipeline running",
        ],
    );
    let mut log = String::new();
    while !log.contains("pipeline running") {
        log.push_str(
            said.recv_timeout(std::time::Duration::from_secs(30))
                .unwrap(),
        );
    }
    // While the run goes (100 frames at 25 fps: 4 s), its request holds.
    let during = wake_limit();
    assert!(child.wait().unwrap().success());
    let report = json(&report);
    let asked = &report["cpu_dma_latency"];
    assert_eq!(asked["asked_us"], 0, "{report}");
    match before {
        Some(before) => {
            assert_eq!(asked["effective_us"], 0, "{asked}");
            assert!(log.contains("cores kept out of idle states"), "{log}");
            assert_eq!(during, Some(0), "not held while the run went");
            assert_eq!(wake_limit(), Some(before), "the request outlived the run");
        }
        None => {
            assert!(asked["effective_us"].is_null(), "{asked}");
            assert!(
                asked["error"]
                    .as_str()
                    .unwrap()
                    .contains("/dev/cpu_dma_latency")
            );
            assert!(log.contains("not granted"), "{log}");
        }
    }
    // A run without it leaves the cores alone, and says nothing of them.
    let (report, _) = run(&iso, "nowake", "");
    assert!(report.get("cpu_dma_latency").is_none(), "{report}");
}
