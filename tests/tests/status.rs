//! The live status line of `pitchcam run`: plain lines on stdout when it is not a terminal,
//! one line kept refreshed in place when it is (a pseudo-terminal from `script`).

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::path::Path;
use std::process::Stdio;

use pitchcam_tests::{Isolation, bin, exclusive, sim_config, stderr, stdout};

/// Whether `line` is a status line: "N frames, N commanded, p99 X ms, N skipped, ...".
fn is_status(line: &str) -> bool {
    // From the count before " frames,": terminal codes and the spinner come first.
    let Some(at) = line.find(" frames,") else {
        return false;
    };
    let start = line[..at]
        .rfind(|c: char| !c.is_ascii_digit())
        .map_or(0, |p| p + 1);
    let body = &line[start..];
    let words: Vec<&str> = body.split_whitespace().collect();
    words.len() >= 12
        && words[0].parse::<u64>().is_ok()
        && words[1] == "frames,"
        && words[3] == "commanded,"
        && words[4] == "p99"
        && body.contains("skipped")
        && body.contains("restarts")
}

#[test]
fn without_a_terminal_the_status_comes_as_plain_lines() {
    let _one = exclusive();
    let iso = Isolation::new("statusplain");
    // 6.4 s: one status line (every 5 s) before the table.
    let config = iso.config("s.toml", &sim_config("statusplain", 320, 180, 25.0, 160));
    let (mut command, _, _) = iso.pipeline(&config);
    let out = command.stderr(Stdio::piped()).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let first = text.lines().next().unwrap_or_default();
    assert!(
        first.starts_with("pitchcam run: ") && is_status(first),
        "{text}"
    );
    assert!(
        !text.contains('\u{1b}'),
        "no terminal codes without a terminal: {text:?}"
    );
    assert!(
        text.contains("capture -> command"),
        "the table follows: {text}"
    );
}

#[test]
fn on_a_terminal_one_status_line_is_kept_refreshed() {
    let _one = exclusive();
    let iso = Isolation::new("statustty");
    let config = iso.config("t.toml", &sim_config("statustty", 320, 180, 25.0, 75));
    let line = format!(
        "{} run --config {} 2>/dev/null",
        bin("pitchcam").display(),
        config.display()
    );
    // `script` runs the command on a pseudo-terminal and copies what it drew.
    let out = iso
        .command(Path::new("script"))
        .args(["-qec", &line, "/dev/null"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    // Redrawn in place: erase-line codes between the updates, several updates.
    let updates: Vec<&str> = text
        .split(['\r', '\n'])
        .filter(|l| l.contains(" frames, ") && l.contains(" commanded, "))
        .collect();
    assert!(updates.len() >= 3, "{text:?}");
    assert!(text.contains("\u{1b}[2K"), "{text:?}");
    assert!(updates.iter().all(|l| is_status(l)), "{updates:?}");
    assert!(
        text.contains("capture -> command"),
        "the table follows: {text:?}"
    );
}
