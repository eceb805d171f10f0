//! scripts/compare-cuts against the real PySceneDetect (from PyPI, in the venv the scripts
//! make), on a clip the simulator renders with its ground truth.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use pitchcam_tests::{Isolation, bin, stderr, stdout};

#[test]
fn compare_cuts_scores_ours_beside_pyscenedetects_two_detectors() {
    let iso = Isolation::new("comparecuts");
    let clip = iso.path("cuts.mp4");
    let render = iso
        .command(&bin("pitchcam"))
        .args([
            "sim",
            "render",
            "--seconds",
            "40",
            "--size",
            "480x270",
            "--fps",
            "25",
        ])
        .args(["--seed", "2", "--feed", "broadcast", "--out"])
        .arg(&clip)
        .output()
        .unwrap();
    assert!(render.status.success(), "{}", stderr(&render));
    let truth = std::fs::read_to_string(iso.path("cuts.truth.jsonl")).unwrap();
    let cuts = truth.lines().filter(|l| l.contains("\"cut\":true")).count();
    assert!(cuts >= 2, "the clip should hold cuts to compare: {cuts}");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/compare-cuts");
    let json = iso.path("cuts.json");
    let out = iso
        .command(&script)
        .arg("--json")
        .arg(&json)
        .arg(&clip)
        .env("PITCHCAM_BIN", bin("pitchcam"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}\n{}", stdout(&out), stderr(&out));
    let rows: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let methods: Vec<&str> = rows
        .iter()
        .filter(|r| r["clip"] == "all")
        .map(|r| r["method"].as_str().unwrap())
        .collect();
    assert_eq!(methods, ["pitchcam", "ContentDetector", "AdaptiveDetector"]);
    for r in &rows {
        assert_eq!(r["cuts"], cuts as u64, "{r}");
        assert!(r["hits"].as_u64().unwrap() <= cuts as u64, "{r}");
        let f1 = r["f1"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&f1), "{r}");
    }
    // Ours finds every cut of the clip and nothing else.
    let ours = rows
        .iter()
        .find(|r| r["clip"] == "all" && r["method"] == "pitchcam")
        .unwrap();
    assert_eq!(ours["f1"].as_f64().unwrap(), 1.0, "{ours}");
    assert!(
        stdout(&out).contains("AdaptiveDetector"),
        "{}",
        stdout(&out)
    );
}
