//! Faults, as an operator meets them: each process of a running pipeline is killed with
//! `kill -9`, or paused with `kill -STOP` for 2 s and continued. The report must account for
//! every frame (published = commanded + skipped + rejected + lost, with nothing unaccounted),
//! its lost count must be the gap in the camera's latency log, the killed process must be
//! restarted and carry on, and the exit code must say what happened.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeSet;
use std::process::Stdio;
use std::time::Duration;

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pitchcam_tests::{Isolation, csv_sequences, json, sim_config, stderr};
use serde_json::Value;

const FRAMES: u64 = 200; // 8 s at 25 fps
const FPS: f64 = 25.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Fault {
    Kill,
    /// SIGTERM from outside the pipeline: a clean exit, but before the end of the stream.
    Term,
    Pause,
    /// Stopped for 3 s: longer than its buffer holds (64 messages, 2.56 s at 25 fps).
    LongPause,
}

struct Outcome {
    /// The fault was a `kill -9`.
    killed: bool,
    code: Option<i32>,
    report: Value,
    sequences: Vec<u64>,
    csv: String,
    log: String,
}

/// Runs a 200-frame pipeline, sends the fault to `binary` about 3 s in, and returns what came
/// of it.
fn run_with_fault(test: &str, binary: &str, fault: Fault) -> Outcome {
    run_source_with_fault(test, binary, fault, None)
}

/// [`run_with_fault`] on a video file of `seconds` instead of the simulator, read by
/// `decoder` (`source.decoder`).
fn run_source_with_fault(
    test: &str,
    binary: &str,
    fault: Fault,
    video: Option<(u32, &str)>,
) -> Outcome {
    let _one = pitchcam_tests::exclusive();
    let iso = Isolation::new(test);
    let mut text =
        sim_config(test, 320, 180, FPS, FRAMES).replace("budget_us = 20000", "budget_us = 40000");
    if let Some((seconds, decoder)) = video {
        // An ffmpeg clip of exactly FRAMES frames, and no frame limit: the run ends with the
        // file, so a grabber that started the file again instead of seeking would publish
        // more than FRAMES.
        let clip = iso.path("clip.mp4");
        let status = std::process::Command::new("ffmpeg")
            .args(["-loglevel", "error", "-f", "lavfi", "-i"])
            .arg("testsrc2=size=320x180:rate=25")
            .args([
                "-t",
                &seconds.to_string(),
                "-c:v",
                "libx264",
                "-pix_fmt",
                "yuv420p",
            ])
            .arg("-y")
            .arg(&clip)
            .status()
            .unwrap();
        assert!(status.success(), "ffmpeg failed");
        text = text
            .replace(
                "uri = \"sim\"",
                &format!("uri = \"file:{}\"\ndecoder = \"{decoder}\"", clip.display()),
            )
            .replace(&format!("frames = {FRAMES}\n"), "");
    }
    let config = iso.config("fault.toml", &text);
    let (mut command, report_path, csv) = iso.pipeline(&config);
    let run = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The grabber starts last: once it runs, every process does.
    iso.find_process("pitchcam-grabber", None, Duration::from_secs(20))
        .expect("the pipeline starts");
    let target = iso
        .find_process(binary, Some("--config"), Duration::from_secs(5))
        .unwrap_or_else(|| panic!("{binary} runs"));
    std::thread::sleep(Duration::from_secs(3));
    match fault {
        Fault::Kill => kill(Pid::from_raw(target), Signal::SIGKILL).unwrap(),
        Fault::Term => kill(Pid::from_raw(target), Signal::SIGTERM).unwrap(),
        Fault::Pause | Fault::LongPause => {
            kill(Pid::from_raw(target), Signal::SIGSTOP).unwrap();
            let secs = if fault == Fault::Pause { 2 } else { 3 };
            std::thread::sleep(Duration::from_secs(secs));
            kill(Pid::from_raw(target), Signal::SIGCONT).unwrap();
        }
    }
    let output = run.wait_with_output().unwrap();
    let log = stderr(&output);
    assert!(
        report_path.is_file(),
        "{binary}: no report; the run said:\n{log}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let outcome = Outcome {
        killed: fault == Fault::Kill,
        code: output.status.code(),
        report: json(&report_path),
        sequences: csv_sequences(&csv),
        csv: text,
        log,
    };
    assert!(iso.processes().is_empty(), "processes left running");
    outcome
}

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

/// What every fault must leave true: every frame accounted for, the log and the report
/// agreeing, and the exit code matching the losses.
fn check_accounts(binary: &str, o: &Outcome) {
    let r = &o.report;
    let f = &r["frames"];
    assert_eq!(u(&f["published"]), FRAMES, "{binary}: {r}");
    assert_eq!(f["unaccounted"], 0, "{binary}: {r}");
    let unique: BTreeSet<u64> = o.sequences.iter().copied().collect();
    assert_eq!(
        unique.len(),
        o.sequences.len(),
        "{binary}: a frame was commanded twice"
    );
    // The log is written by the camera's recorder thread, a moment after the command is
    // counted: a camera killed in that moment leaves the report one command ahead of its log
    // (the report's count, from the live board, is the exact one).
    let slack = u64::from(binary == "pitchcam-camera" && o.killed);
    let logged = unique.len() as u64;
    let received = u(&f["commands_received"]);
    assert!(
        logged <= received && logged + slack >= received,
        "{binary}: the log has {logged} commands, the report {received}: {r}"
    );
    assert_eq!(FRAMES - received, u(&f["never_commanded"]), "{binary}: {r}");
    // Every frame without a command is in one column: skipped, rejected, overflowed or lost.
    assert_eq!(
        FRAMES - received,
        u(&f["skipped"]) + u(&f["rejected"]) + u(&f["overflowed"]) + u(&f["lost"]),
        "{binary}: {r}"
    );
    let missing = FRAMES - logged;
    // The command path's stages; tracking is a branch beside control, its losses its own.
    let stages = r["stages"].as_array().unwrap();
    let stage_lost: u64 = stages
        .iter()
        .filter(|s| s["stage"] != "tracking")
        .map(|s| u(&s["lost"]))
        .sum();
    assert_eq!(stage_lost, u(&f["lost"]), "{binary}: {r}");
    let tracking = stages
        .iter()
        .find(|s| s["stage"] == "tracking")
        .unwrap_or_else(|| panic!("{binary}: no tracking stage: {r}"));
    assert_eq!(tracking["input"], f["features"], "{binary}: {r}");
    assert_eq!(
        u(&tracking["input"]),
        u(&tracking["processed"]) + u(&tracking["overflowed"]) + u(&tracking["lost"]),
        "{binary}: {r}"
    );
    assert_eq!(tracking["processed"], f["tracks"], "{binary}: {r}");
    let expected_code = if u(&f["lost"]) + u(&tracking["lost"]) > 0 {
        3
    } else {
        0
    };
    assert_eq!(o.code, Some(expected_code), "{binary}: {r}\n{}", o.log);
    assert_eq!(r["exit_code"], expected_code, "{binary}: {r}");
    // Frames never commanded count as over budget (a command counted but not yet logged
    // when its camera was killed, the slack above, was received, and in time).
    assert!(
        u(&f["over_budget"]) >= FRAMES - received && u(&f["over_budget"]) + slack >= missing,
        "{binary}: frames that never got a command must count as over budget: {r}"
    );
    let within = f["within_budget_share"].as_f64().unwrap();
    let expected = (u(&f["commands_received"]) - u(&f["late_commands"])) as f64 / FRAMES as f64;
    assert!((within - expected).abs() < 1e-3, "{binary}: {r}");
}

fn check_killed(binary: &str, o: &Outcome) {
    check_restarted(binary, o, "killed by signal 9");
}

fn check_restarted(binary: &str, o: &Outcome, exit: &str) {
    check_accounts(binary, o);
    let r = &o.report;
    assert_eq!(r["faults"]["restarts"][binary], 1, "{binary}: {r}");
    let exits: Vec<&str> = r["processes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["name"] == binary)
        .map(|p| p["exit"].as_str().unwrap())
        .collect();
    assert_eq!(
        exits.len(),
        2,
        "{binary}: killed once, started again: {exits:?}"
    );
    assert!(exits.iter().any(|e| e.contains(exit)), "{exits:?}");
    // The restart was measured: from the exit to the new process's first output.
    let restart = r["faults"]["restart_ms"][0][1].as_f64();
    assert!(
        restart.is_some_and(|ms| ms > 0.0),
        "{binary}: restart not measured: {r}"
    );
    // The run went on after the restart: the last frames got their commands.
    assert!(
        o.sequences.iter().any(|&s| s >= FRAMES - 5),
        "{binary}: nothing commanded after the restart"
    );
}

fn check_paused(binary: &str, o: &Outcome) {
    check_accounts(binary, o);
    let r = &o.report;
    // Nothing exited early, nothing was restarted.
    let processes = r["processes"].as_array().unwrap();
    assert_eq!(processes.len(), 5, "{binary}: {r}");
    assert!(processes.iter().all(|p| p["exit"] == "ok"), "{binary}: {r}");
    assert_eq!(u(&r["frames"]["lost"]), 0, "{binary}: {r}");
    assert_eq!(o.code, Some(0), "{binary}: {r}");
    // The pipeline sat 2 s without commands.
    let gap = r["faults"]["longest_command_gap_ms"].as_f64().unwrap();
    assert!(
        (1800.0..=2600.0).contains(&gap),
        "{binary}: gap {gap} ms: {r}"
    );
}

#[test]
fn a_killed_grabber_carries_on_with_the_next_frame() {
    let o = run_with_fault("kgrab", "pitchcam-grabber", Fault::Kill);
    check_killed("pitchcam-grabber", &o);
    // The simulator resumed its match at the next frame: no frame number was published
    // twice or left out.
    assert_eq!(o.report["frames"]["lost"], 0, "{}", o.report);
    assert_eq!(o.report["exit_code"], 0, "{}", o.report);
}

#[test]
fn a_killed_grabber_on_a_file_seeks_to_the_next_frame() {
    killed_grabber_on_a_file("opencv");
}

#[test]
fn a_killed_grabber_on_a_file_decoded_directly_seeks_to_the_next_frame() {
    killed_grabber_on_a_file("direct");
}

fn killed_grabber_on_a_file(decoder: &str) {
    let test = format!("kfile{decoder}");
    let o = run_source_with_fault(&test, "pitchcam-grabber", Fault::Kill, Some((8, decoder)));
    check_killed("pitchcam-grabber", &o);
    assert_eq!(o.report["frames"]["lost"], 0, "{}", o.report);
    assert!(
        o.report["source"].as_str().unwrap().starts_with("file:"),
        "{}",
        o.report
    );
}

#[test]
fn a_killed_vision_worker_is_restarted_and_its_lost_frames_counted() {
    let o = run_with_fault("kvision", "pitchcam-vision", Fault::Kill);
    check_killed("pitchcam-vision", &o);
}

#[test]
fn a_killed_tracking_worker_is_restarted_and_no_command_is_lost() {
    let o = run_with_fault("ktracking", "pitchcam-tracking", Fault::Kill);
    check_killed("pitchcam-tracking", &o);
    let r = &o.report;
    let f = &r["frames"];
    // Tracking is beside the command path: every frame vision processed got its command.
    assert_eq!(f["lost"], 0, "{r}");
    assert_eq!(f["commands_received"], f["features"], "{r}");
    // What tracking lost is no more than the features of its outage: a second at most.
    let tracking = r["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == "tracking")
        .unwrap();
    assert!(u(&tracking["lost"]) <= 25, "{r}");
    assert!(u(&tracking["processed"]) >= FRAMES - 25, "{r}");
}

#[test]
fn a_controller_stopped_from_outside_is_restarted_and_the_exit_told() {
    let o = run_with_fault("tcontrol", "pitchcam-control", Fault::Term);
    check_restarted(
        "pitchcam-control",
        &o,
        "exit code 0 before the end of the stream",
    );
}

#[test]
fn a_killed_controller_is_restarted_and_its_lost_frames_counted() {
    let o = run_with_fault("kcontrol", "pitchcam-control", Fault::Kill);
    check_killed("pitchcam-control", &o);
}

#[test]
fn a_killed_camera_process_carries_on_its_log_and_its_head() {
    let o = run_with_fault("kcamera", "pitchcam-camera", Fault::Kill);
    check_killed("pitchcam-camera", &o);
    // One log: the header once, the rows of both processes.
    assert_eq!(
        o.csv.matches("sequence,capture_ns").count(),
        1,
        "the restarted camera must append"
    );
    assert!(o.sequences.first() == Some(&0), "the first rows were lost");
    // The latency covers both camera processes: their histograms are merged (the killed
    // one's as it last saved them, once a second: short of at most a second of rows, which
    // the report counts).
    let counted = u(&o.report["latency_us"]["capture_to_command"]["count"]);
    let received = u(&o.report["frames"]["commands_received"]);
    let without = u(&o.report["latency_us"]["commands_without_latency"]);
    assert!(
        counted <= received && counted + 30 >= received,
        "latency of {counted} commands of {received}: {}",
        o.report
    );
    assert_eq!(counted + without, received, "{}", o.report);
    // The head was where the dead process left it: across the gap in the log, it moved no
    // more than its top speed allows, where a head back at the start pose would jump.
    let rows: Vec<Vec<f64>> = o
        .csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    let (i, _) = rows
        .windows(2)
        .enumerate()
        .max_by_key(|(_, w)| (w[1][0] - w[0][0]) as u64)
        .unwrap();
    let (before, after) = (&rows[i], &rows[i + 1]);
    let gap_frames = after[0] - before[0];
    // The fastest the head moved, per frame, anywhere else in the log, on each of pan, tilt
    // and fov (columns 4, 5, 6).
    let start = [0.0, -12.0, 30.0];
    let mut told = false;
    for (k, col) in [4usize, 5, 6].into_iter().enumerate() {
        let fastest = rows
            .windows(2)
            .filter(|w| w[1][0] - w[0][0] == 1.0)
            .map(|w| (w[1][col] - w[0][col]).abs())
            .fold(0.0, f64::max);
        let allowed = fastest * gap_frames * 1.5 + 0.01;
        let moved = (after[col] - before[col]).abs();
        assert!(
            moved <= allowed,
            "column {col} jumped from {} to {} over {gap_frames} frames (at most {allowed} expected)",
            before[col],
            after[col]
        );
        told |= (before[col] - start[k]).abs() > 2.0 * allowed;
    }
    // The check can tell a head carried on from one back at its start pose only if the head
    // had left it.
    assert!(
        told,
        "the head had not moved from its start pose by the crash: {before:?}"
    );
}

#[test]
fn a_paused_grabber_publishes_nothing_meanwhile_and_nothing_is_skipped() {
    let o = run_with_fault("pgrab", "pitchcam-grabber", Fault::Pause);
    check_paused("pitchcam-grabber", &o);
    assert_eq!(o.report["frames"]["skipped"], 0, "{}", o.report);
}

#[test]
fn a_paused_vision_worker_counts_as_skipped_what_the_grabber_published_meanwhile() {
    let o = run_with_fault("pvision", "pitchcam-vision", Fault::Pause);
    check_paused("pitchcam-vision", &o);
    // 2 s at 25 fps: about 50 frames came while vision was stopped; it then took the newest.
    let skipped = u(&o.report["frames"]["skipped"]);
    assert!(
        (42..=55).contains(&skipped),
        "skipped {skipped}: {}",
        o.report
    );
}

#[test]
fn a_paused_controller_catches_up_without_skipping() {
    let o = run_with_fault("pcontrol", "pitchcam-control", Fault::Pause);
    check_paused("pitchcam-control", &o);
    // Features queue (64 deep) while control is stopped: every one is used.
    assert_eq!(o.report["frames"]["skipped"], 0, "{}", o.report);
    assert_eq!(o.sequences.len() as u64, FRAMES);
}

/// Control stopped for 3 s, longer than its buffer of features holds: what overflowed is
/// counted as overflowed, by sequence, not as lost; nothing is unaccounted for, and it is
/// no crash (no restart, exit 0).
#[test]
fn a_controller_paused_past_its_buffer_counts_the_overflow_apart() {
    let o = run_with_fault("lpcontrol", "pitchcam-control", Fault::LongPause);
    check_accounts("pitchcam-control", &o);
    let r = &o.report;
    let f = &r["frames"];
    // 75 frames came in the 3 s; the buffer held 64 of them. The burst of commands control
    // then sends may overflow the camera's buffer too (once, on a loaded machine): each
    // stage's count is its own, and they add up to the run's.
    let overflowed = u(&f["overflowed"]);
    let stages = r["stages"].as_array().unwrap();
    let stage = |name: &str| stages.iter().find(|s| s["stage"] == name).unwrap();
    let control = u(&stage("control")["overflowed"]);
    assert!((5..=20).contains(&control), "{r}");
    let by_stage: u64 = stages.iter().map(|s| u(&s["overflowed"])).sum();
    assert_eq!(by_stage, overflowed, "{r}");
    assert_eq!(u(&f["lost"]), 0, "{r}");
    assert_eq!(f["unaccounted"], 0, "{r}");
    assert_eq!(
        u(&f["skipped"]) + overflowed,
        FRAMES - u(&f["commands_received"]),
        "{r}"
    );
    let processes = r["processes"].as_array().unwrap();
    assert!(processes.iter().all(|p| p["exit"] == "ok"), "{r}");
    assert_eq!(o.code, Some(0), "{r}\n{}", o.log);
}

#[test]
fn a_paused_camera_process_catches_up_without_skipping() {
    let o = run_with_fault("pcamera", "pitchcam-camera", Fault::Pause);
    check_paused("pitchcam-camera", &o);
    assert_eq!(o.report["frames"]["skipped"], 0, "{}", o.report);
    assert_eq!(o.sequences.len() as u64, FRAMES);
}

/// Kills vision twice, 2 s apart, under `max_restarts = 1` and the given restart window;
/// returns the exit code, the report, the logged sequences and the run's log.
fn kill_vision_twice(test: &str, window_secs: f64) -> (Option<i32>, Value, Vec<u64>, String) {
    let _one = pitchcam_tests::exclusive();
    let iso = Isolation::new(test);
    let text = sim_config(test, 320, 180, FPS, FRAMES)
        .replace("budget_us = 20000", "budget_us = 40000")
        + &format!(
            "[supervisor]\nmax_restarts = 1\nrestart_window_secs = {window_secs:?}\ndrain_timeout_ms = 1000\n"
        );
    let config = iso.config("twice.toml", &text);
    let (mut command, report_path, csv) = iso.pipeline(&config);
    let run = command
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    iso.find_process("pitchcam-grabber", None, Duration::from_secs(20))
        .expect("the pipeline starts");
    for _ in 0..2 {
        std::thread::sleep(Duration::from_secs(2));
        let vision = iso
            .find_process("pitchcam-vision", Some("--config"), Duration::from_secs(5))
            .expect("vision runs");
        kill(Pid::from_raw(vision), Signal::SIGKILL).unwrap();
    }
    let output = run.wait_with_output().unwrap();
    (
        output.status.code(),
        json(&report_path),
        csv_sequences(&csv),
        stderr(&output),
    )
}

/// A process that keeps crashing is given up: with `max_restarts = 1`, the second kill of
/// vision within the window ends it for good. The others go on and end; every frame from its
/// death on is lost, and counted; the run exits 4, failed.
#[test]
fn a_process_killed_past_its_restart_limit_fails_for_good_and_the_run_says_so() {
    let (code, r, sequences, log) = kill_vision_twice("giveup", 600.0);
    assert_eq!(code, Some(4), "{log}");
    assert_eq!(r["outcome"], "failed", "{r}");
    assert_eq!(r["faults"]["restarts"]["pitchcam-vision"], 1, "{r}");
    assert!(log.contains("process failed for good"), "{log}");
    let f = &r["frames"];
    assert_eq!(u(&f["published"]), FRAMES, "{r}");
    assert_eq!(f["unaccounted"], 0, "{r}");
    // Nothing was commanded after vision's second death, about 4 s in: a third of the frames
    // or more were lost, and the log agrees.
    let missing = FRAMES - sequences.len() as u64;
    assert_eq!(
        missing,
        u(&f["skipped"]) + u(&f["rejected"]) + u(&f["lost"]),
        "{r}"
    );
    assert!(u(&f["lost"]) >= FRAMES / 3, "{r}");
    assert!(
        sequences.iter().all(|&s| s < FRAMES * 3 / 4),
        "commands after vision was given up"
    );
}

/// The limit counts within its window: two kills 2 s apart, with a 1 s window, are two
/// restarts, and the run recovers.
#[test]
fn restarts_outside_the_window_do_not_count_against_the_limit() {
    let (code, r, _, log) = kill_vision_twice("window", 1.0);
    assert_eq!(r["faults"]["restarts"]["pitchcam-vision"], 2, "{r}");
    // A kill between two frames loses none: then the run is simply ok.
    if r["frames"]["lost"] == 0 {
        assert_eq!(r["outcome"], "ok", "{r}");
        assert_eq!(code, Some(0), "{log}");
    } else {
        assert_eq!(r["outcome"], "recovered", "{r}");
        assert_eq!(code, Some(3), "{log}");
    }
    assert_eq!(r["frames"]["unaccounted"], 0, "{r}");
}
