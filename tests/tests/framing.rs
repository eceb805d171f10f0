//! The framing policy through the real `pitchcam` binary and pipeline: learnt from the
//! calibrated simulated cameraman and SkillCorner's real first half (the same seed, the same
//! file byte for byte), run offline on positions at any rate (`pitchcam frame`: a malformed
//! line names its number, and nothing is written), and live: a pipeline in policy mode films
//! a simulated match it never learnt from, from the master view's own tracks, and its head's
//! footprint is scored against the calibrated cameraman's of the same frames.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use pitchcam_tests::{Isolation, bin, exclusive, json, stderr};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/kloppy")
}

/// One policy file for the tests of this binary (learnt once: a few seconds).
fn policy() -> &'static Path {
    static POLICY: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &POLICY
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("framing.policy");
            learn(&path, 1, 300.0);
            (dir, path)
        })
        .1
}

fn learn(path: &Path, seed: u64, sim_secs: f64) {
    let out = std::process::Command::new(bin("pitchcam"))
        .args(["learn-framing", "--model"])
        .arg(path)
        .args([
            "--seed",
            &seed.to_string(),
            "--sim-secs",
            &sim_secs.to_string(),
        ])
        .arg("--data")
        .arg(data_dir())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn the_same_seed_learns_the_same_policy_byte_for_byte_and_another_seed_another() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    learn(&a, 5, 60.0);
    learn(&b, 5, 60.0);
    learn(&c, 6, 60.0);
    let read = |p: &Path| std::fs::read(p).unwrap();
    assert_eq!(read(&a), read(&b));
    assert_ne!(read(&a), read(&c));
    // Nothing but the files: each was written to a temporary file and renamed.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 3);
}

#[test]
fn positions_at_any_rate_are_framed_and_a_malformed_line_is_named_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let positions = dir.path().join("in.jsonl");
    // Tracking at 10 fps, then events seconds apart; the ball lost once; no players at all.
    let mut lines = Vec::new();
    for i in 0..50 {
        let t = f64::from(i) * 0.1;
        lines.push(format!(
            r#"{{"t_s": {t}, "ball": [{:.2}, 4.0], "players": [[{:.2}, 2.0, 1], [{:.2}, -6.0, 2]]}}"#,
            -20.0 + 2.0 * t,
            -18.0 + 2.0 * t,
            -25.0 + 2.0 * t
        ));
    }
    lines.push(r#"{"t_s": 5.0, "ball": null, "players": []}"#.into());
    for t in [7.5, 11.0, 19.25] {
        lines.push(format!(
            r#"{{"t_s": {t}, "ball": [30.0, -10.0], "players": []}}"#
        ));
    }
    std::fs::write(&positions, lines.join("\n") + "\n").unwrap();
    let out_path = dir.path().join("out.jsonl");
    let frame = |input: &Path, out: &Path| {
        std::process::Command::new(bin("pitchcam"))
            .args(["frame", "--policy"])
            .arg(policy())
            .arg("--positions")
            .arg(input)
            .args(["--camera-at", "0,-101,16", "--out"])
            .arg(out)
            .output()
            .unwrap()
    };
    let out = frame(&positions, &out_path);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&out_path).unwrap();
    let rows: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), lines.len());
    for (row, line) in rows.iter().zip(&lines) {
        let t: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(row["t_s"].as_f64(), t["t_s"].as_f64());
        for key in ["pan_deg", "tilt_deg", "fov_deg"] {
            assert!(row[key].as_f64().unwrap().is_finite(), "{row}");
        }
        let footprint = row["footprint"].as_array().unwrap();
        assert!(footprint.len() >= 3, "{row}");
        for p in footprint {
            let (x, y) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
            assert!(x.abs() <= 52.5 + 1e-6 && y.abs() <= 34.0 + 1e-6, "{row}");
        }
    }
    // Aimed at the ball's side of the pitch: it rolls from x = -20 to -10 over the first 5 s
    // and is at x = 30 at the end.
    let pan = |i: usize| rows[i]["pan_deg"].as_f64().unwrap();
    assert!(pan(40) < -3.0, "{}", rows[40]);
    assert!(pan(rows.len() - 1) > 8.0, "{}", rows[rows.len() - 1]);

    // A malformed third line: named, and no output written.
    let bad = dir.path().join("bad.jsonl");
    let mut broken = lines.clone();
    broken[2] = r#"{"t_s": 0.2, "ball": [1.0]}"#.into();
    std::fs::write(&bad, broken.join("\n")).unwrap();
    let bad_out = dir.path().join("bad-out.jsonl");
    let out = frame(&bad, &bad_out);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("line 3"), "{}", stderr(&out));
    assert!(!bad_out.exists());
    // Time going backwards: named too.
    broken[2] = r#"{"t_s": 0.05, "ball": [1.0, 2.0], "players": []}"#.into();
    std::fs::write(&bad, broken.join("\n")).unwrap();
    let out = frame(&bad, &bad_out);
    assert!(stderr(&out).contains("line 3"), "{}", stderr(&out));
    assert!(!bad_out.exists());
}

#[test]
fn the_robot_films_a_new_match_on_its_own_from_the_master_views_tracks() {
    let _one = exclusive();
    let iso = Isolation::new("autonomous");
    let base = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/autonomous.toml"),
    )
    .unwrap();
    let text = base
        .replace("camera = \"master\"", "camera = \"autonomous\"")
        .replace(
            "policy_path = \"models/framing.policy\"",
            &format!("policy_path = {:?}", policy().display().to_string()),
        )
        // The hand-written inverse model: no babbling in the test.
        .replace("inverse_model = \"rbf\"", "inverse_model = \"hand\"")
        .replace(
            "view_camera = \"robot\"",
            "view_camera = \"autonomousrobot\"",
        )
        .replace("report_interval_secs = 5.0", "report_interval_secs = 0.0");
    assert!(text.contains("mode = \"policy\""));
    let config = iso.config("autonomous.toml", &text);
    let (mut command, report, csv) = iso.pipeline(&config);
    // With the monitor on (recording its drawing), which judges the framing it draws too.
    let out = command
        .args(["--frames", "375", "--record"])
        .arg(iso.path("monitor.mp4"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let r = json(&report);
    assert_eq!(r["frames"]["unaccounted"], 0, "{r}");
    let score_path = iso.path("score.json");
    let out = iso
        .command(&bin("pitchcam"))
        .args(["framing", "score", "--config"])
        .arg(&config)
        .arg("--latency-csv")
        .arg(&csv)
        .arg("--report")
        .arg(&score_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let s = json(&score_path);
    eprintln!("{s:#}");
    assert!(s["frames"].as_u64().unwrap() >= 350, "{s}");
    // Footprint IoU against the calibrated cameraman: 0.84 measured here (15 s, the
    // hand-written inverse model, a policy learnt from 300 s), 0.85-0.89 over 30 s with the
    // shipped configuration; a robot frozen at its start pose scores 0.67 on these 15 s.
    assert!(s["iou_mean"].as_f64().unwrap() > 0.78, "{s}");
    // The framing error as the run's report gives it live (the camera judged each pose as
    // it came): the same frames, the same figures as the offline score of its log.
    let live = &r["framing"];
    assert_eq!(live["frames"], s["frames"], "{live}");
    for (l, o) in [
        ("iou_mean", "iou_mean"),
        ("good_share", "share_at_least_085"),
    ] {
        let (l, o) = (live[l].as_f64().unwrap(), s[o].as_f64().unwrap());
        assert!(
            (l - o).abs() < 0.001,
            "live {l} against offline {o}: {live}"
        );
    }
    // The monitor draws at its own rate (10 fps, under SCHED_IDLE: fewer on a busy machine,
    // 79 of 375 frames on a loaded CI machine), judged alike: its mean over those within 5 %.
    assert!(live["monitor_frames"].as_u64().unwrap() >= 30, "{live}");
    let monitor = live["monitor_iou_mean"].as_f64().unwrap();
    let offline = s["iou_mean"].as_f64().unwrap();
    assert!((monitor - offline).abs() < 0.04, "{live}");
    // Quick pan reversals (within 0.5 s of the one before): the target is none the
    // cameraman does not make; 0 in 30 s runs here, 1 in this test's 15 s on a loaded CI
    // machine. More than one fails.
    let minutes = s["frames"].as_f64().unwrap() / 25.0 / 60.0;
    let reversals = s["robot"]["quick_reversals_per_min"].as_f64().unwrap() * minutes;
    assert!(reversals < 1.5, "{reversals} quick reversals: {s}");
}
