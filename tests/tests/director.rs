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
    // The simulator's director cuts behind the goal as play enters the left area, more
    // often than not; so does the learnt director on the simulator's profile, from the main
    // camera (on air about 80 % of the time); the rotation and the main camera throughout
    // do so by chance or never. The real broadcast seldom cut away at an entry (2 of 12
    // in its first half): its profile seldom does.
    assert!(r["reference"]["area_cuts"].as_u64().unwrap() >= 4, "{r}");
    let area = f(&learnt["area_cuts_within_1s"]);
    assert!(area >= 0.5, "{r}");
    assert!(
        area > f(&r["baselines"]["fixed_rotation"]["area_cuts_within_1s"]) + 0.3,
        "{r}"
    );
    assert_eq!(
        f(&r["baselines"]["always_main"]["area_cuts_within_1s"]),
        0.0
    );
    // Each miss put down to what the programme had on air at the entry: the main camera
    // throughout misses every one on main; the learnt director's misses and matches add up.
    let always = &r["baselines"]["always_main"];
    assert_eq!(
        always["area_cuts_missed_on_main"], always["area_cuts"],
        "{r}"
    );
    assert_eq!(always["area_cuts_missed_elsewhere"], 0, "{r}");
    assert_eq!(always["area_cuts_missed_behind_goal_on_air"], 0, "{r}");
    let sim = &learnt["simulator"];
    let n = sim["area_cuts"].as_u64().unwrap();
    let elsewhere = sim["area_cuts_missed_elsewhere"].as_u64().unwrap();
    assert!(
        sim["area_cuts_missed_behind_goal_on_air"].as_u64().unwrap() <= elsewhere,
        "{r}"
    );
    let missed = sim["area_cuts_missed_on_main"].as_u64().unwrap() + elsewhere;
    assert_eq!(
        missed,
        n - (f(&sim["area_cuts_within_1s"]) * n as f64).round() as u64,
        "{r}"
    );
    assert!(
        learnt["broadcast"]["own_area_cuts"].as_u64().unwrap()
            < learnt["simulator"]["own_area_cuts"].as_u64().unwrap(),
        "{r}"
    );
    assert_eq!(r["skillcorner"]["period"], 2);
    assert!(r["skillcorner"]["main_runs"].as_u64().unwrap() > 100, "{r}");

    // The step's benchmark runs on it and says what it measured.
    let bench = dir.path().join("bench.json");
    let out = std::process::Command::new(bin("pitchcam"))
        .args(["bench", "director", "--steps", "2000", "--model"])
        .arg(&model)
        .arg("--json")
        .arg(&bench)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let b: serde_json::Value = serde_json::from_slice(&read(&bench)).unwrap();
    assert_eq!(b["steps"], 2000, "{b}");
    assert!(b["cuts"].as_u64().unwrap() > 0, "{b}");
    for key in ["learnt_step", "rule_based_step"] {
        assert!(b[key]["p99_us"].as_f64().unwrap() > 0.0, "{b}");
    }

    // Its programme, rendered: every frame from the camera it put on air.
    let clip = dir.path().join("programme.mp4");
    let out = std::process::Command::new(bin("pitchcam"))
        .args([
            "director", "clip", "--secs", "2", "--size", "320x180", "--model",
        ])
        .arg(&model)
        .arg("--out")
        .arg(&clip)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let probe = std::process::Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-count_frames",
            "-show_entries",
            "stream=nb_read_frames,width",
        ])
        .args(["-of", "csv=p=0"])
        .arg(&clip)
        .output()
        .unwrap();
    assert_eq!(
        pitchcam_tests::stdout(&probe).trim(),
        "320,50",
        "{}",
        stderr(&probe)
    );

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
            text.replacen("\"version\":2", "\"version\":7", 1),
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

    // Recording the programme needs room among each camera's frame readers: refused at
    // start, naming the camera, when a pipeline leaves none.
    let pipeline = |name: &str, extra: u32| {
        let path = dir.path().join(format!("{name}.toml"));
        let text = pitchcam_tests::sim_config(name, 320, 180, 25.0, 10).replace(
            "seed = 7",
            &format!("seed = 7\nextra_frame_readers = {extra}"),
        );
        std::fs::write(&path, text).unwrap();
        path
    };
    let (a, b) = (pipeline("reca", 1), pipeline("recb", 0));
    let director = dir.path().join("director.toml");
    std::fs::write(
        &director,
        format!(
            "model = \"{}\"\nmaster = \"reca\"\n[[camera]]\nid = \"reca\"\nstate = \"main\"\n[[camera]]\nid = \"recb\"\nstate = \"tight\"\n",
            model.display()
        ),
    )
    .unwrap();
    let recording = dir.path().join("programme.mkv");
    let out = std::process::Command::new(bin("pitchcam"))
        .arg("run")
        .args(["--config".as_ref(), a.as_os_str()])
        .args(["--config".as_ref(), b.as_os_str()])
        .args(["--director".as_ref(), director.as_os_str()])
        .args(["--record-programme".as_ref(), recording.as_os_str()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("\"recb\"") && err.contains("source.extra_frame_readers = 1"),
        "{err}"
    );
    assert!(!recording.exists());
}

/// A director learnt from the pictures alone: vision's cuts, shot types and the
/// registration's mount in the broadcast feed tell which camera was on air, and its ball on
/// the pitch in the master view the zone, each scored against the simulator's truth; the
/// file says so, and it is scored like any other.
#[test]
fn a_director_learns_which_camera_was_on_air_from_the_pictures() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("video.model");
    let out = pitchcam(&[
        "learn-director",
        "--model",
        model.to_str().unwrap(),
        "--labels",
        "video",
        "--matches",
        "1",
        "--secs",
        "60",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let video = &report["video"];
    assert_eq!(video["frames"], 1500, "{report}");
    let agreement = video["agreement_with_truth"].as_f64().unwrap();
    assert!(agreement >= 0.9, "{report}");
    let (seen, true_cuts) = (
        video["cuts_seen"].as_u64().unwrap(),
        video["cuts_true"].as_u64().unwrap(),
    );
    assert!(true_cuts >= 3 && seen.abs_diff(true_cuts) <= 1, "{report}");
    // The ball's zone, where vision placed the ball on the pitch in the master view (the
    // fixed wide camera beside the broadcast), held while unseen.
    assert_eq!(video["ball_from"], "master", "{report}");
    assert!(video["zone_known"].as_f64().unwrap() >= 0.9, "{report}");
    assert!(
        video["zone_agreement_with_truth"].as_f64().unwrap() >= 0.9,
        "{report}"
    );
    // Every camera that was on air was told on most of its frames.
    for camera in video["cameras"].as_array().unwrap() {
        if camera["frames"].as_u64().unwrap() > 0 {
            assert!(camera["recall"].as_f64().unwrap() >= 0.75, "{camera}");
        }
    }
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(
        file["provenance"]["labels"], "video 640x360, the ball from the master view",
        "{file}"
    );
    let scored = pitchcam(&[
        "director",
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--matches",
        "1",
        "--secs",
        "60",
        "--report",
        dir.path().join("r.json").to_str().unwrap(),
    ]);
    assert!(scored.status.success(), "{}", stderr(&scored));
    for bad in ["10x10", "5000x5000"] {
        let out = pitchcam(&[
            "learn-director",
            "--model",
            dir.path().join("x").to_str().unwrap(),
            "--labels",
            "video",
            "--video-size",
            bad,
        ]);
        assert!(!out.status.success(), "--video-size {bad}");
        assert!(stderr(&out).contains("--video-size"), "{}", stderr(&out));
    }
    assert!(!dir.path().join("x").exists());
}

/// The director live, beside three pipelines under one `pitchcam run`: the main camera
/// (whose tracks tell the game), a tight one at 50 fps whose stream ends after 25 s, and a
/// behind-goal one whose file is missing. It is killed once and started again. No camera is
/// on air while its pipeline is down, no shot is under a second, and each cut is logged once.
#[test]
fn the_director_live_never_puts_a_camera_that_is_down_on_air() {
    let _one = pitchcam_tests::exclusive();
    let iso = pitchcam_tests::Isolation::new("director");
    let model = iso.path("director.model");
    learn(&model, 1, 2);
    const FPS: u64 = 25;
    const TIGHT_SECS: u64 = 25;
    // The master view: a fixed wide camera, registered to the pitch, the ball found.
    let main = iso.config(
        "main.toml",
        &pitchcam_tests::sim_config("dmain", 640, 360, 25.0, 40 * FPS)
            .replace(
                "seed = 7\n",
                "seed = 7\nfeed = \"master\"\nextra_frame_readers = 1\n",
            )
            .replace(
                "[camera_head]",
                &format!(
                    "[vision]\nmount_m = [0.0, -90.0, 35.0]\nfov_range_deg = [40.0, 95.0]\nfixed_camera = true\nfind_ball = true\n[monitor]\nrecord = \"{}\"\n[camera_head]",
                    iso.path("main-monitor.mp4").display()
                ),
            ),
    );
    let tight = iso.config(
        "tight.toml",
        &pitchcam_tests::sim_config("dtight", 320, 180, 50.0, TIGHT_SECS * 50)
            .replace("seed = 7", "seed = 8\nextra_frame_readers = 1")
            .replace(
                "[camera_head]",
                "[tracking]\nenabled = false\n[camera_head]",
            ),
    );
    let behind = iso.config(
        "behind.toml",
        &format!(
            "camera = \"dbehind\"\n[source]\nuri = \"file:{}\"\nextra_frame_readers = 1\n",
            iso.path("no-such-clip.mp4").display()
        ),
    );
    // The simulator profile's cut-aways last 2-5 s, its main shots 6-14 s: in 40 s, cuts.
    let director = iso.config(
        "director.toml",
        &format!(
            "model = \"{}\"\nprofile = \"simulator\"\nmaster = \"dmain\"\nseed = 3\nup_timeout_secs = 0.5\n\
             [[camera]]\nid = \"dmain\"\nstate = \"main\"\n\
             [[camera]]\nid = \"dtight\"\nstate = \"tight\"\n\
             [[camera]]\nid = \"dbehind\"\nstate = \"behind-goal\"\n",
            model.display()
        ),
    );
    let (report, log) = (iso.path("report.json"), iso.path("programme.csv"));
    let recording = iso.path("programme.mkv");
    let mut run = iso
        .command(&bin("pitchcam"))
        .arg("run")
        .args(["--config".as_ref(), main.as_os_str()])
        .args(["--config".as_ref(), tight.as_os_str()])
        .args(["--config".as_ref(), behind.as_os_str()])
        .args(["--director".as_ref(), director.as_os_str()])
        .args(["--programme-log".as_ref(), log.as_os_str()])
        .args(["--record-programme".as_ref(), recording.as_os_str()])
        .arg("--report")
        .arg(&report)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stderr_pipe = run.stderr.take().unwrap();
    let rx = pitchcam_tests::watch_log(stderr_pipe, &["director started"]);
    rx.recv_timeout(std::time::Duration::from_secs(30)).unwrap();
    let director_pid = iso
        .find_process(
            "pitchcam-director",
            None,
            std::time::Duration::from_secs(10),
        )
        .expect("no director process");
    std::thread::sleep(std::time::Duration::from_secs(10));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(director_pid),
        nix::sys::signal::Signal::SIGKILL,
    )
    .unwrap();
    let status = run.wait().unwrap();
    let r = pitchcam_tests::json(&report);
    // The missing file fails its own camera (exit 4), not the run's others.
    assert_eq!(status.code(), Some(4), "{r}");
    let d = &r["director"];
    assert_eq!(d["restarts"], 1, "{d}");
    assert!(d["error"].is_null(), "{d}");
    let s = &d["stats"];
    // The restarted director ran to the end of the run (the killed one wrote no statistics).
    assert_eq!(s["on_air_while_down"], 0, "{d}");
    assert_eq!(s["shots_under_1s"], 0, "{d}");
    assert!(s["on_air_secs"].get("dbehind").is_none(), "{d}");
    assert!(s["published"].as_u64().unwrap() > 100, "{d}");
    // Its cuts, every incarnation's, each logged once under one header.
    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("monotonic_ns,"), "{text}");
    let cuts: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(cuts.iter().all(|c| c.len() == 8), "{text}");
    assert!(!text[1..].contains("monotonic_ns"), "{text}");
    assert!(cuts.iter().all(|c| c[2] != "dbehind"), "{text}");
    assert!(cuts.len() >= 3, "{text}\n{d}");
    let times: Vec<u64> = cuts.iter().map(|c| c[0].parse().unwrap()).collect();
    assert!(times.windows(2).all(|w| w[0] < w[1]), "{text}");
    // The tight camera is never cut to after its stream ended: 25 s after its first frame,
    // which came before the first step the director had it up (`up_mask` bit 1), with the
    // director's `up_timeout_secs` (0.5 s) and as much again to spare. (The first line is no
    // bound: it is the director's start, which on a slow machine came 1.4 s before the
    // cameras' first frames.)
    let tight_up_ns = cuts
        .iter()
        .zip(&times)
        .find(|(c, _)| c[6].parse::<u64>().unwrap() & 2 != 0)
        .map(|(_, t)| *t)
        .unwrap_or_else(|| panic!("dtight never up: {text}"));
    let tight_end_ns = tight_up_ns + (TIGHT_SECS + 1) * 1_000_000_000;
    for (c, t) in cuts.iter().zip(&times) {
        if c[2] == "dtight" {
            assert!(*t < tight_end_ns, "cut to dtight after its end: {text}");
        }
    }
    let went_down = s["went_down"]["dtight"].as_u64().unwrap_or(0);
    assert!(went_down >= 1, "{d}\n{text}\n{}", r["cameras"][1]);
    // The main camera's monitor showed the programme, its tally lit while it was on air,
    // and recorded it.
    let main_frames = &r["cameras"][0]["report"]["frames"];
    assert_eq!(r["cameras"][0]["camera"], "dmain", "{r}");
    let (with, lit) = (
        main_frames["monitor_with_programme"].as_u64().unwrap(),
        main_frames["monitor_on_air"].as_u64().unwrap(),
    );
    assert!(with > 0 && lit > 0 && lit <= with, "{main_frames}");
    assert!(
        lit < main_frames["monitor_drawn"].as_u64().unwrap(),
        "{main_frames}"
    );
    assert!(
        std::fs::metadata(iso.path("main-monitor.mp4"))
            .unwrap()
            .len()
            > 10_000
    );
    // The game came from the master view's tracks: the ball's zone, on most steps.
    let with_ball = s["steps_with_ball"].as_u64().unwrap();
    assert!(
        with_ball * 2 > s["tracks_received"].as_u64().unwrap(),
        "{d}"
    );
    // The programme was recorded: the main camera's pictures and the tight camera's, cut
    // from one to the other, never the missing camera's; every frame counted is in the file.
    let rec = &r["programme_recording"];
    assert!(rec["error"].is_null(), "{rec}");
    let recorded = &rec["recorded"];
    let written = recorded["frames_written"].as_u64().unwrap();
    let by = recorded["frames_by_camera"].as_object().unwrap();
    assert!(by["dmain"].as_u64().unwrap() > 0, "{rec}");
    assert!(by["dtight"].as_u64().unwrap() > 0, "{rec}");
    assert!(by.get("dbehind").is_none(), "{rec}");
    assert!(recorded["cuts_followed"].as_u64().unwrap() >= 1, "{rec}");
    // The file keeps the cameras' clock at the first camera's 25 fps: the tight camera's
    // 50 fps give one frame in two while it is on air, and the file lasts the capture
    // time it spans (within a frame either way).
    assert!(recorded["frames_dropped"].as_u64().unwrap() > 0, "{rec}");
    let span = recorded["span_s"].as_f64().unwrap();
    assert!(
        (written as f64 - (span * 25.0 + 1.0)).abs() <= 1.0,
        "{written} frames for {span} s: {rec}"
    );
    let probe = std::process::Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-show_entries"])
        .args(["stream=nb_read_frames,width", "-of", "csv=p=0"])
        .arg(&recording)
        .output()
        .unwrap();
    assert_eq!(
        pitchcam_tests::stdout(&probe).trim(),
        format!("640,{written}"),
        "{}",
        stderr(&probe)
    );
}

/// Play entering the left penalty area, live: `pitchcam-director` on its simulator profile
/// (learnt to cut behind the goal there), fed over real iceoryx2 by this test as two
/// pipelines would feed it (the master view's tracks, each camera's features and pose). Once
/// the main camera has been on air for longer than the shortest time a cut at an entry was
/// learnt after, the ball is moved into the area: the director cuts behind the goal at the
/// next tracks message, says why in its programme and its log, and the flag is set.
#[test]
fn the_director_live_cuts_behind_the_goal_as_play_enters_the_area() {
    use pitchcam_messages::{
        CameraId, Features, HeadPose, Tracks, ball_flags, ball_state, programme_flags,
    };
    let _one = pitchcam_tests::exclusive();
    let iso = pitchcam_tests::Isolation::new("dirarea");
    let model = iso.path("director.model");
    learn(&model, 1, 4);
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    let sim = m["profiles"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "simulator")
        .unwrap();
    let after_s = sim["area_cuts"][0]["after_s"][0].as_f64().unwrap();
    let shortest_main_s = sim["shot_lengths_s"][0][0].as_f64().unwrap();
    // Entering 0.5 s after `after_s` is well inside the main camera's shortest shot.
    assert!(
        after_s + 1.5 < shortest_main_s,
        "{after_s} {shortest_main_s}"
    );
    let config = iso.config(
        "director.toml",
        &format!(
            "model = \"{}\"\nprofile = \"simulator\"\nmaster = \"amain\"\nseed = 3\nup_timeout_secs = 0.5\nclock_step_ms = 100\n[[camera]]\nid = \"amain\"\nstate = \"main\"\n[[camera]]\nid = \"abehind\"\nstate = \"behind-goal\"\n",
            model.display()
        ),
    );
    let node = pitchcam_runtime::ipc::node_with_prefix("test-pipelines", &iso.prefix).unwrap();
    let cameras: Vec<CameraId> = ["amain", "abehind"].map(|c| c.parse().unwrap()).into();
    let features: Vec<_> = cameras
        .iter()
        .map(|c| {
            pitchcam_messages::features_topic(&node, c)
                .unwrap()
                .publisher()
                .unwrap()
        })
        .collect();
    let poses: Vec<_> = cameras
        .iter()
        .map(|c| {
            pitchcam_messages::pose_topic(&node, c)
                .unwrap()
                .publisher()
                .unwrap()
        })
        .collect();
    let tracks = pitchcam_messages::tracks_topic(&node, &cameras[0])
        .unwrap()
        .publisher()
        .unwrap();
    let programme = pitchcam_messages::programme_topic(&node)
        .unwrap()
        .subscriber()
        .unwrap();
    let (log, stats) = (iso.path("programme.csv"), iso.path("director.stats.json"));
    let director = iso
        .command(&bin("pitchcam-director"))
        .args(["--config", config.to_str().unwrap()])
        .args(["--programme-log", log.to_str().unwrap()])
        .args(["--stats", stats.to_str().unwrap()])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let ball_at = |x: f32| {
        let mut t = Tracks::default();
        t.ball.state = ball_state::SEEN;
        t.ball.flags = ball_flags::PITCH_VALID;
        t.ball.pitch_x_m = x;
        t.ball.pitch_y_m = 3.0;
        t
    };
    let (mut sequence, mut entered_ns, mut cut) = (0u64, None, None);
    let mut last = pitchcam_messages::Programme::default();
    let started = std::time::Instant::now();
    while cut.is_none() && started.elapsed().as_secs() < 40 {
        std::thread::sleep(std::time::Duration::from_millis(40));
        sequence += 1;
        let now = pitchcam_runtime::monotonic_ns();
        let stamp = pitchcam_messages::FrameStamp {
            sequence,
            capture_ns: now,
        };
        for (f, p) in features.iter().zip(&poses) {
            f.send_value(Features {
                stamp,
                ..Features::default()
            })
            .unwrap();
            p.send_value(HeadPose {
                stamp,
                ..HeadPose::default()
            })
            .unwrap();
        }
        while let Some(p) = programme.receive_value().unwrap() {
            if entered_ns.is_some() && p.flags & programme_flags::CUT != 0 {
                cut = Some(p);
            }
            last = p;
        }
        let main_for_s = now.saturating_sub(last.since_ns) as f64 / 1e9;
        let on_main = last.on_air.to_string() == "amain";
        if entered_ns.is_none() && on_main && main_for_s > after_s + 0.5 {
            entered_ns = Some(now);
        }
        let mut t = ball_at(if entered_ns.is_some() { -45.0 } else { -30.0 });
        t.stamp = stamp;
        tracks.send_value(t).unwrap();
    }
    // The streams end: the director stops on its own and writes its statistics.
    for f in &features {
        f.send_value(Features {
            flags: pitchcam_messages::flags::END_OF_STREAM,
            ..Features::default()
        })
        .unwrap();
    }
    let out = director.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let cut = cut.unwrap_or_else(|| panic!("no cut after play entered the area: {last:?}"));
    let entered_ns = entered_ns.unwrap();
    assert_eq!(cut.on_air.to_string(), "abehind", "{cut:?}");
    assert_ne!(cut.flags & programme_flags::PLAY_ENTERED_AREA, 0, "{cut:?}");
    // At the first tracks message with the ball in the area (sent 40 ms apart).
    let after_ms = cut.published_ns.saturating_sub(entered_ns) as f64 / 1e6;
    assert!(after_ms < 100.0, "{after_ms} ms");
    assert!(cut.probability >= 0.5, "{cut:?}");
    let text = std::fs::read_to_string(&log).unwrap();
    let line = text
        .lines()
        .find(|l| l.ends_with(",play entered the left area"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(line.contains(",abehind,behind-goal,"), "{line}");
    let s = pitchcam_tests::json(&stats);
    assert_eq!(s["on_air_while_down"], 0, "{s}");
    drop((features, poses, tracks, programme));
    std::mem::forget(node);
}
