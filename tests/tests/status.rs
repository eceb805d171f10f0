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

/// Several cameras in one run: a status line per camera, each naming it; a camera whose
/// pipeline could not start shows none (its error is in the table).
#[test]
fn several_cameras_show_a_status_line_each() {
    let _one = exclusive();
    let iso = Isolation::new("statusmany");
    // 6.4 s: one round of lines (every 5 s) before the table.
    let a = iso.config("a.toml", &sim_config("statusa", 320, 180, 25.0, 160));
    let b = iso.config(
        "b.toml",
        &sim_config("statusb", 320, 180, 25.0, 160).replace("seed = 7", "seed = 8"),
    );
    let out = iso
        .command(&bin("pitchcam"))
        .arg("run")
        .args(["--config".as_ref(), a.as_os_str()])
        .args(["--config".as_ref(), b.as_os_str()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    for camera in ["statusa", "statusb"] {
        let prefix = format!("pitchcam run: camera {camera}: ");
        let line = text
            .lines()
            .find(|l| l.starts_with(&prefix))
            .unwrap_or_else(|| panic!("no status line of {camera}: {text}"));
        assert!(is_status(&line[prefix.len()..]), "{line}");
    }
    assert!(!text.contains('\u{1b}'), "{text:?}");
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

/// `pitchcam run | head -1`: the reader goes after the first line, and the run still ends
/// as it would have, its report written (the table is printed after it, into the closed
/// pipe, and that is no panic).
#[test]
fn a_closed_stdout_loses_no_report() {
    use std::io::BufRead as _;
    let _one = exclusive();
    let iso = Isolation::new("closedout");
    // 6.4 s: a status line after 5 s, then the table.
    let config = iso.config("c.toml", &sim_config("closedout", 320, 180, 25.0, 160));
    let (mut command, report, _) = iso.pipeline(&config);
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    // The reading end is gone now, as `head -1` would leave it.
    let out = child.wait_with_output().unwrap();
    assert!(is_status(&first), "{first}");
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let r = pitchcam_tests::json(&report);
    assert_eq!(r["frames"]["published"], 160, "{r}");
    assert_eq!(r["outcome"], "ok", "{r}");
}

/// Standard error not read for 10 s while every worker logs each frame (at TRACE): no frame
/// waits for the log. Lines that do not fit the queues (4096 a process) would be dropped and
/// counted; at this volume they all fit.
#[test]
fn an_unread_stderr_delays_no_frame() {
    use std::io::Read as _;
    let _one = exclusive();
    let iso = Isolation::new("unreadstderr");
    let config = iso.config("u.toml", &sim_config("unreadstderr", 320, 180, 25.0, 375));
    let (mut command, report, _) = iso.pipeline(&config);
    let mut child = command
        .env("PITCHCAM_LOG", "trace")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = child.stderr.take().unwrap();
    std::thread::sleep(std::time::Duration::from_secs(10));
    let mut text = String::new();
    let _ = err.read_to_string(&mut text);
    let status = child.wait().unwrap();
    assert!(status.success(), "{status}");
    let r = pitchcam_tests::json(&report);
    let f = &r["frames"];
    assert_eq!(f["commands_received"], 375, "{r}");
    // A frame held up by a full pipe would leave a gap of seconds between commands.
    let gap = r["faults"]["longest_command_gap_ms"].as_f64().unwrap();
    assert!(gap < 400.0, "a {gap} ms gap between commands: {r}");
    assert!(f["within_budget_share"].as_f64().unwrap() > 0.9, "{r}");
    // Every line came once the reader was back (at this volume, some 25 kB/s, nothing had
    // to be dropped yet): the last frame's command is in the log.
    assert!(
        text.lines()
            .any(|l| l.contains("command applied") && l.contains("374")),
        "{}",
        &text[text.len().saturating_sub(2000)..]
    );
}
