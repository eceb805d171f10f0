//! Bad input exits non-zero with a message naming the problem.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot read its own output should fail loudly

use pitchcam_tests::{Isolation, bin, sim_config, stderr};

fn run_with(iso: &Isolation, config_text: &str, extra: &[&str]) -> (Option<i32>, String) {
    let config = iso.config("bad.toml", config_text);
    let output = iso
        .command(&bin("pitchcam"))
        .args(["run", "--config"])
        .arg(&config)
        .args(extra)
        .output()
        .unwrap();
    (output.status.code(), stderr(&output))
}

#[test]
fn a_missing_video_file_is_named() {
    let iso = Isolation::new("missing");
    let missing = iso.path("no-such-clip.mp4");
    let source = format!("file:{}", missing.display());
    let (code, err) = run_with(
        &iso,
        &sim_config("missing", 640, 360, 25.0, 10),
        &["--source", &source],
    );
    assert_ne!(code, Some(0));
    assert!(
        err.contains("not found") && err.contains("no-such-clip.mp4"),
        "{err}"
    );
    assert!(iso.leftovers().is_empty(), "{:?}", iso.leftovers());
}

#[test]
fn a_corrupt_video_file_is_named() {
    let iso = Isolation::new("corrupt");
    let corrupt = iso.path("corrupt.mp4");
    let noise: Vec<u8> = (0..200_000u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    std::fs::write(&corrupt, noise).unwrap();
    let source = format!("file:{}", corrupt.display());
    let (code, err) = run_with(
        &iso,
        &sim_config("corrupt", 640, 360, 25.0, 10),
        &["--source", &source],
    );
    assert_ne!(code, Some(0));
    assert!(err.contains("corrupt.mp4"), "{err}");
    assert!(iso.leftovers().is_empty(), "{:?}", iso.leftovers());
}

#[test]
fn an_unknown_source_is_refused() {
    let iso = Isolation::new("unknown");
    let (code, err) = run_with(
        &iso,
        &sim_config("unknown", 640, 360, 25.0, 10),
        &["--source", "webcam0"],
    );
    assert_eq!(code, Some(2));
    assert!(
        err.contains("unknown source") && err.contains("webcam0"),
        "{err}"
    );
}

#[test]
fn a_config_value_of_the_wrong_type_is_named() {
    let iso = Isolation::new("wrongtype");
    let text = sim_config("wrongtype", 640, 360, 25.0, 10).replace("fps = 25", "fps = \"fast\"");
    let (code, err) = run_with(&iso, &text, &[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("fps") && err.contains("invalid type"), "{err}");
}

#[test]
fn an_unknown_config_key_is_named() {
    let iso = Isolation::new("unknownkey");
    let text = sim_config("unknownkey", 640, 360, 25.0, 10)
        .replace("[source]", "[source]\nframe_rate = 25");
    let (code, err) = run_with(&iso, &text, &[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("frame_rate"), "{err}");
}

#[test]
fn a_missing_config_file_is_named() {
    let iso = Isolation::new("noconfig");
    let output = iso
        .command(&bin("pitchcam"))
        .args(["run", "--config", "/no/such/pitchcam.toml"])
        .output()
        .unwrap();
    assert_eq!(output.status.code(), Some(2));
    assert!(
        stderr(&output).contains("/no/such/pitchcam.toml"),
        "{}",
        stderr(&output)
    );
}
