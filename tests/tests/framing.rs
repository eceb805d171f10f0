//! The framing policy through the real `pitchcam` binary and pipeline: learnt from the
//! calibrated simulated cameraman and SkillCorner's real first half (the same seed, the same
//! file byte for byte), run offline on positions at any rate (`pitchcam frame`: a malformed
//! line names its number, and nothing is written), and live: a pipeline in policy mode films
//! a simulated match it never learnt from, from the master view's own tracks, and its head's
//! footprint is scored against the calibrated cameraman's of the same frames. A tight policy
//! is learnt from the simulator's tight operator and scored against him, offline and live (a
//! second robot beside the main one, framing from the master pipeline's tracks).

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

/// `pitchcam framing score` of a run's latency log: its report.
fn framing_score(iso: &Isolation, config: &Path, csv: &Path) -> serde_json::Value {
    let score_path = iso.path("score.json");
    let out = iso
        .command(&bin("pitchcam"))
        .args(["framing", "score", "--config"])
        .arg(config)
        .arg("--latency-csv")
        .arg(csv)
        .arg("--report")
        .arg(&score_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let s = json(&score_path);
    eprintln!("{s:#}");
    s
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
    let s = framing_score(&iso, &config, &csv);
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

/// Learns a tight policy (the simulator's tight operator alone: no real data is read).
fn learn_tight(path: &Path, sim_secs: f64) -> serde_json::Value {
    let out = std::process::Command::new(bin("pitchcam"))
        .args(["learn-framing", "--style", "tight", "--model"])
        .arg(path)
        .args(["--sim-secs", &sim_secs.to_string()])
        .args(["--data", "/nonexistent"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_tight_policy_learns_the_tight_operators_framing_and_is_scored_against_him() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tight.policy");
    let learnt = learn_tight(&path, 300.0);
    assert_eq!(learnt["style"], "tight", "{learnt}");
    assert_eq!(learnt["real_samples"], 0, "{learnt}");
    let report = dir.path().join("eval.json");
    let out = std::process::Command::new(bin("pitchcam"))
        .args(["framing", "eval", "--policy"])
        .arg(&path)
        .args(["--sim-secs", "120", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let r = json(&report);
    assert_eq!(r["style"], "tight", "{r}");
    // The real match's camera is a main one: nothing of it is scored.
    assert_eq!(r["real_frames_scored"], 0, "{r}");
    let row = |name: &str| {
        r["sim"]
            .as_array()
            .unwrap()
            .iter()
            .find(|row| row["name"].as_str().unwrap().starts_with(name))
            .unwrap_or_else(|| panic!("no row {name}: {r}"))
            .clone()
    };
    let policy = row("autoregressive (ball and players)");
    let aimed = row("ball-aimed");
    let operator = row("the tight operator");
    // Measured (learnt from 300 s of seed 1, scored on 120 s of seed 1001): footprint IoU
    // against the tight operator 0.656, the ball in view 0.821 (the operator's own 0.784:
    // he frames the carrier, not the ball); pan and tilt at the ball with his median
    // field of view 0.315.
    let iou = policy["score"].as_f64().unwrap();
    assert!(iou > 0.55, "{policy}");
    assert!(
        iou > aimed["score"].as_f64().unwrap() + 0.2,
        "{policy} {aimed}"
    );
    assert!(policy["ball_in_view"].as_f64().unwrap() > 0.7, "{policy}");
    assert!(
        operator["ball_in_view"].as_f64().unwrap() > 0.7,
        "{operator}"
    );
    // The cameraman's figures are the tight operator's: a tight field of view.
    assert!(
        r["cameraman"]["fov_deg"]["p95"].as_f64().unwrap() < 9.5,
        "{r}"
    );

    let out = std::process::Command::new(bin("pitchcam"))
        .args(["learn-framing", "--style", "close", "--model"])
        .arg(dir.path().join("close.policy"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("\"close\" is not a framing style"),
        "{}",
        stderr(&out)
    );
}

/// A second robot, tight, beside the main one: it frames the player on the ball from the
/// master pipeline's tracks (one tracker for both), through a tight policy, from where the
/// simulator's tight camera stands; judged live and offline against the tight operator.
/// Its frames are all accounted for, though its commands come of another pipeline's tracks.
#[test]
fn a_tight_robot_frames_the_player_on_the_ball_from_the_master_pipelines_tracks() {
    let _one = exclusive();
    let iso = Isolation::new("tightrobot");
    let tight_policy = iso.path("tight.policy");
    learn_tight(&tight_policy, 300.0);
    let read = |name: &str| {
        std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../config")
                .join(name),
        )
        .unwrap()
    };
    let master = read("autonomous.toml")
        .replace("camera = \"master\"", "camera = \"tmaster\"")
        .replace(
            "policy_path = \"models/framing.policy\"",
            &format!("policy_path = {:?}", policy().display().to_string()),
        )
        .replace("inverse_model = \"rbf\"", "inverse_model = \"hand\"")
        .replace("view_camera = \"robot\"", "view_camera = \"tmasterrobot\"");
    let csv = iso.path("tight.csv");
    let tight = read("director-tight.toml")
        .replace("camera = \"tight\"", "camera = \"ttight\"")
        .replace(
            "policy_path = \"models/framing-tight.policy\"",
            &format!("policy_path = {:?}", tight_policy.display().to_string()),
        )
        .replace(
            "policy_tracks_camera = \"master\"",
            "policy_tracks_camera = \"tmaster\"",
        )
        .replace(
            "view_camera = \"tight-robot\"",
            &format!(
                "view_camera = \"ttightrobot\"\nlatency_csv = {:?}",
                csv.display().to_string()
            ),
        );
    assert!(tight.contains("policy_style = \"tight\"") && tight.contains("ttightrobot"));
    let (master, tight) = (
        iso.config("master.toml", &master),
        iso.config("tight.toml", &tight),
    );
    let report = iso.path("report.json");
    let out = iso
        .command(&bin("pitchcam"))
        .arg("run")
        .args(["--config".as_ref(), master.as_os_str()])
        .args(["--config".as_ref(), tight.as_os_str()])
        .args(["--frames", "500", "--report"])
        .arg(&report)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let r = json(&report);
    let camera = |id: &str| {
        r["cameras"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["camera"] == id)
            .unwrap_or_else(|| panic!("no camera {id}: {r}"))["report"]
            .clone()
    };
    let (m, t) = (camera("tmaster"), camera("ttight"));
    for c in [&m, &t] {
        assert_eq!(c["frames"]["unaccounted"], 0, "{c}");
    }
    // The frames the master pipeline skipped are the tight one's skipped at control (by
    // their sequences), not lost.
    let control = t["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == "control")
        .unwrap()
        .clone();
    eprintln!("the tight pipeline's control: {control}");
    assert_eq!(control["lost"], 0, "{t}");
    assert_eq!(
        control["processed"].as_u64().unwrap() + control["skipped"].as_u64().unwrap(),
        control["input"].as_u64().unwrap(),
        "{t}"
    );

    let s = framing_score(&iso, &tight, &csv);
    assert!(s["frames"].as_u64().unwrap() >= 450, "{s}");
    // Against the tight operator, over these 20 s (the first second the robot catches up
    // from its start pose): footprint IoU 0.53-0.54 and the ball in view on 0.57-0.58 of the
    // frames measured here (a policy learnt from 300 s; the operator's own 0.79); the shipped
    // configuration's (learnt from 1,200 s) 0.62-0.64 and 0.52-0.61 on these 20 s, 0.65 and
    // 0.76 over 40 s (the operator's 0.77). The head frozen at its start pose scores 0.05
    // and 0.09.
    assert!(s["iou_mean"].as_f64().unwrap() > 0.45, "{s}");
    assert!(s["ball_in_view"].as_f64().unwrap() > 0.4, "{s}");
    // The robot's field of view is a tight one.
    assert!(
        s["fov_error_deg"]["p50"].as_f64().unwrap().abs() < 2.0,
        "{s}"
    );
    // The live judge scored the same frames against the same operator.
    let live = &t["framing"];
    assert_eq!(live["frames"], s["frames"], "{live}");
    let (l, o) = (
        live["iou_mean"].as_f64().unwrap(),
        s["iou_mean"].as_f64().unwrap(),
    );
    assert!(
        (l - o).abs() < 0.001,
        "live {l} against offline {o}: {live}"
    );
}

/// A robot framing from another pipeline's tracks, started without that pipeline, says so
/// (its head holds its pose; its frames are never commanded, and counted so).
#[test]
fn a_robot_without_the_tracks_it_frames_from_says_so() {
    let _one = exclusive();
    let iso = Isolation::new("notracks");
    let tight_policy = iso.path("tight.policy");
    learn_tight(&tight_policy, 60.0);
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/director-tight.toml"),
    )
    .unwrap()
    .replace("camera = \"tight\"", "camera = \"lonetight\"")
    .replace(
        "policy_path = \"models/framing-tight.policy\"",
        &format!("policy_path = {:?}", tight_policy.display().to_string()),
    )
    .replace(
        "policy_tracks_camera = \"master\"",
        "policy_tracks_camera = \"nomaster\"",
    )
    .replace(
        "view_camera = \"tight-robot\"",
        "view_camera = \"lonetightrobot\"",
    );
    let config = iso.config("tight.toml", &text);
    let (mut command, report, _) = iso.pipeline(&config);
    let out = command.args(["--frames", "100"]).output().unwrap();
    let err = stderr(&out);
    assert!(
        err.contains("no tracks from camera nomaster for 2 s"),
        "{err}"
    );
    let r = json(&report);
    assert_eq!(r["frames"]["published"], 100, "{r}");
    assert_eq!(r["frames"]["never_commanded"], 100, "{r}");
    assert_eq!(r["frames"]["unaccounted"], 0, "{r}");
}
