//! The director through the real `pitchcam` binary: learnt from the simulator's director's
//! cut and SkillCorner's real first half (the same seeds, the same file byte for byte), and
//! scored on matches it never saw and on SkillCorner's second half, beside the baselines. A
//! file of another version, or a corrupt one, is refused by name.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::path::{Path, PathBuf};
use std::process::Output;

use pitchcam_tests::{bin, stderr};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/kloppy")
}

fn pitchcam(args: &[&str]) -> Output {
    std::process::Command::new(bin("pitchcam"))
        .args(args)
        .arg("--data")
        .arg(data_dir())
        .output()
        .unwrap()
}

fn learn(path: &Path, seed: u64, matches: u64) {
    let out = pitchcam(&[
        "learn-director",
        "--model",
        path.to_str().unwrap(),
        "--seed",
        &seed.to_string(),
        "--matches",
        &matches.to_string(),
        "--secs",
        "600",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
}

fn eval(model: &Path, seed: u64, report: &Path) -> Output {
    pitchcam(&[
        "director",
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--seed",
        &seed.to_string(),
        "--matches",
        "4",
        "--secs",
        "600",
        "--report",
        report.to_str().unwrap(),
    ])
}

#[test]
fn a_learnt_director_cuts_shots_of_the_lengths_it_saw_on_matches_it_never_saw() {
    let dir = tempfile::tempdir().unwrap();
    let (model, again, other) = (
        dir.path().join("director.model"),
        dir.path().join("again.model"),
        dir.path().join("other.model"),
    );
    learn(&model, 1, 4);
    learn(&again, 1, 4);
    learn(&other, 2, 4);
    let read = |p: &Path| std::fs::read(p).unwrap();
    assert_eq!(read(&model), read(&again));
    assert_ne!(read(&model), read(&other));

    let report = dir.path().join("eval.json");
    let out = eval(&model, 1001, &report);
    assert!(out.status.success(), "{}", stderr(&out));
    let r: serde_json::Value = serde_json::from_slice(&read(&report)).unwrap();
    // What was printed is what was written.
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(printed, r);
    for figures in [
        &r["learnt"],
        &r["baselines"]["always_main"],
        &r["baselines"]["fixed_rotation"],
    ] {
        for key in [
            "agreement",
            "cut_timing_within_1s",
            "ks_simulator",
            "ks_skillcorner",
        ] {
            assert!(figures.get(key).is_some(), "{key} missing: {figures}");
        }
    }
    let learnt = &r["learnt"];
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    // The shots it cuts are as long as the simulator's director's: about 200 shots each,
    // whose KS distance two samples of one distribution pass 0.14 in 5 % of draws; the
    // rotation's, each its camera's mean, are 0.3 away.
    let ks = f(&learnt["ks_simulator"]);
    assert!(ks < 0.15, "{r}");
    assert!(
        ks + 0.1 < f(&r["baselines"]["fixed_rotation"]["ks_simulator"]),
        "{r}"
    );
    // With the broadcast's lengths, its main-camera runs are the real ones' (first half
    // against second: the halves themselves are 0.21 apart).
    assert!(f(&learnt["ks_skillcorner"]) < 0.3, "{r}");
    assert!(f(&learnt["ks_skillcorner"]) < f(&learnt["simulator"]["ks_skillcorner"]) + 0.1);
    for profile in ["simulator", "broadcast"] {
        assert!(f(&learnt[profile]["shortest_shot_s"]) >= 1.0, "{r}");
    }
    // The simulator's director draws its cuts' times at random: an independent programme
    // agrees with it as often as chance does, and always the main camera agrees as often as
    // it is on air.
    assert!(
        (f(&learnt["agreement"]) - f(&r["chance_agreement"])).abs() < 0.06,
        "{r}"
    );
    assert!(
        (f(&r["baselines"]["always_main"]["agreement"]) - f(&r["reference"]["main_share"])).abs()
            < 1e-9,
        "{r}"
    );
    assert_eq!(r["skillcorner"]["period"], 2);
    assert!(r["skillcorner"]["main_runs"].as_u64().unwrap() > 100, "{r}");

    // A match it learnt from is not held out.
    let out = eval(&model, 3, &dir.path().join("no.json"));
    assert!(!out.status.success());
    assert!(stderr(&out).contains("learnt from"), "{}", stderr(&out));
}

#[test]
fn a_director_file_of_another_version_or_corrupt_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("director.model");
    learn(&model, 1, 1);
    let text = std::fs::read_to_string(&model).unwrap();
    let cases = [
        (
            "version.model",
            text.replacen("\"version\":1", "\"version\":7", 1),
            "format version 7",
        ),
        ("cut.model", text[..text.len() / 2].to_owned(), "corrupt"),
        (
            "other.model",
            text.replacen("pitchcam-director", "pitchcam-framing-policy", 1),
            "not a pitchcam director",
        ),
    ];
    for (name, body, says) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, body).unwrap();
        let out = eval(&path, 1001, &dir.path().join("r.json"));
        assert!(!out.status.success(), "{name}");
        let err = stderr(&out);
        assert!(err.contains(says), "{name}: {err}");
        assert!(err.contains(path.to_str().unwrap()), "{name}: {err}");
    }
    for bad in ["0", "-1", "18446744073709551615"] {
        let out = pitchcam(&[
            "learn-director",
            "--model",
            dir.path().join("x").to_str().unwrap(),
            "--matches",
            bad,
        ]);
        assert!(!out.status.success(), "--matches {bad}");
        assert!(stderr(&out).contains("--matches"), "{}", stderr(&out));
    }
    for bad in ["0", "-1", "NaN", "inf"] {
        let out = pitchcam(&[
            "learn-director",
            "--model",
            dir.path().join("x").to_str().unwrap(),
            "--secs",
            bad,
        ]);
        assert!(!out.status.success(), "--secs {bad}");
        assert!(stderr(&out).contains("--secs"), "{}", stderr(&out));
    }
    assert!(!dir.path().join("x").exists());
}
