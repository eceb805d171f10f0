//! The configuration's checks, each tried through the code that uses it.

use super::*;

const DEMO: &str = r#"
camera = "main"
budget_us = 10000
[source]
uri = "sim"
width = 1280
height = 720
fps = 50
"#;

fn parse(text: &str) -> Result<PipelineConfig, ConfigError> {
    PipelineConfig::parse(text, Path::new("test.toml"))
}

#[test]
fn demo_config_parses_with_defaults() {
    let c = parse(DEMO).unwrap();
    assert_eq!(c.source.kind().unwrap(), SourceKind::Sim);
    assert_eq!(c.source.pace(), Pace::Timer);
    assert_eq!(c.vision, VisionConfig::default());
    assert_eq!(c.budget_us, 10_000);
}

#[test]
fn the_shipped_demo_config_is_valid() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/demo.toml");
    let c = PipelineConfig::load(&path).unwrap();
    assert_eq!(c.control.mode, ImitationMode::Anchored);
    assert_eq!(c.control.inverse_model, InverseModelKind::Rbf);
    assert_eq!(c.control.fallback, Fallback::Hand);
    assert!(c.camera_head.render_view);
}

#[test]
fn the_shipped_live_config_drives_a_visca_camera_from_a_live_source() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/live.toml");
    let c = PipelineConfig::load(&path).unwrap();
    assert!(c.source.is_live());
    assert_eq!(c.source.pace(), Pace::Source);
    assert_eq!(c.camera_head.backend, "visca");
    assert!(!c.camera_head.render_view);
    assert_eq!(c.control.mode, ImitationMode::Flow);
    // What --print-config prints reads back as the same configuration.
    assert_eq!(parse(&c.to_toml()).unwrap(), c);
}

#[test]
fn the_autonomous_example_films_from_the_master_view_through_the_policy() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/autonomous.toml");
    let c = PipelineConfig::load(&path).unwrap();
    assert_eq!(c.control.mode, ImitationMode::Policy);
    assert_eq!(c.source.feed, "master");
    assert_eq!(c.source.cameraman, "broadcast");
    assert!(c.vision.fixed_camera && c.tracking.enabled && c.camera_head.render_view);
    assert_eq!(parse(&c.to_toml()).unwrap(), c);
}

#[test]
fn the_director_examples_are_a_tight_robot_and_the_simulators_behind_goal_camera() {
    let load = |file: &str| {
        PipelineConfig::load(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../config")
                .join(file),
        )
        .unwrap()
    };
    // The tight robot films on its own from the master pipeline's tracks, in a tight style,
    // from the tight camera's mount; its picture on the programme is its rendered view.
    let tight = load("director-tight.toml");
    assert_eq!(tight.camera.to_string(), "tight");
    assert_eq!(tight.control.mode, ImitationMode::Policy);
    assert_eq!(tight.control.policy_style, FramingStyle::Tight);
    assert_eq!(
        tight.control.policy_tracks_camera.as_deref(),
        Some("master")
    );
    assert!(!tight.tracking.enabled);
    assert_eq!(
        tight.picture_camera_id().unwrap().to_string(),
        "tight-robot"
    );
    let behind = load("director-behind.toml");
    assert_eq!(behind.source.feed, "behind-goal");
    assert_eq!(behind.picture_camera_id().unwrap().to_string(), "behind");
    let master = load("autonomous.toml");
    assert_eq!(master.picture_camera_id().unwrap().to_string(), "robot");
    for c in [&tight, &behind, &master] {
        assert_eq!(c.source.extra_frame_readers, 1, "{}", c.camera);
    }
    // A robot that imitates shows its own camera's picture, though it renders its view.
    let mut imitating = tight.clone();
    imitating.control.mode = ImitationMode::Anchored;
    assert_eq!(imitating.picture_camera_id().unwrap().to_string(), "tight");
    // A policy style other than the two is refused by name.
    let e = parse("camera = \"c\"\n[source]\nuri = \"sim\"\nwidth = 64\nheight = 36\nfps = 25\n[control]\npolicy_style = \"close\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("`close`") && e.contains("`tight`"), "{e}");
    // Every simulator feed is taken; another is refused by name.
    for feed in SIM_FEEDS {
        parse(&format!("camera = \"c\"\n[source]\nuri = \"sim\"\nwidth = 64\nheight = 36\nfps = 25\npace = \"timer\"\nfeed = \"{feed}\"\n"))
            .unwrap_or_else(|e| panic!("{feed}: {e}"));
    }
    let e = parse("camera = \"c\"\n[source]\nuri = \"sim\"\nwidth = 64\nheight = 36\nfps = 25\npace = \"timer\"\nfeed = \"behind\"\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("source.feed") && e.contains("behind-goal"),
        "{e}"
    );
}

#[test]
fn control_values_are_range_checked_and_combinations_checked() {
    for (key, value) in [
        ("anchor_gain_per_sec", "-1.0"),
        ("anchor_gain_per_sec", "nan"),
        ("anchor_smoothing_secs", "inf"),
        ("anchor_max_dps", "-0.5"),
        ("command_smoothing_secs", "-0.1"),
        ("max_fov_dps", "0.0"),
        ("max_pan_dps", "nan"),
        ("demonstrator_fov_deg", "0.0"),
        ("policy_settle_secs", "0.0"),
        ("policy_settle_secs", "inf"),
        ("robot_mount_m", "[0.0, -101.0, nan]"),
        ("robot_mount_m", "[0.0, -101.0, 0.0]"),
        ("robot_mount_m", "[1e9, -101.0, 16.0]"),
    ] {
        let err = parse(&format!("{DEMO}[control]\n{key} = {value}\n")).unwrap_err();
        assert!(
            err.to_string().contains(&format!("control.{key}")),
            "{key}: {err}"
        );
    }
    let err = parse(&format!("{DEMO}[control]\nmode = \"policy\"\n")).unwrap_err();
    assert!(err.to_string().contains("control.policy_path"), "{err}");
    let err = parse(&format!(
        "{DEMO}[control]\nmode = \"policy\"\npolicy_path = \"p\"\npolicy_kind = \"lstm\"\n"
    ))
    .unwrap_err();
    assert!(err.to_string().contains("policy_kind"), "{err}");
    let err = parse(&DEMO.replace("[source]\n", "[source]\ncameraman = \"drunk\"\n")).unwrap_err();
    assert!(err.to_string().contains("source.cameraman"), "{err}");
    let err = parse(&format!("{DEMO}[control]\ninverse_model = \"rbf\"\n")).unwrap_err();
    assert!(err.to_string().contains("control.model_path"), "{err}");
    let err = parse(&format!("{DEMO}[control]\nmode = \"anchored\"\n")).unwrap_err();
    assert!(err.to_string().contains("render_view"), "{err}");
    let ok = parse(&format!(
        "{DEMO}[control]\nmode = \"anchored\"\n[camera_head]\nrender_view = true\n"
    ));
    assert!(ok.is_ok(), "{ok:?}");
    let err = parse(&format!("{DEMO}[control]\nmode = \"drifting\"\n")).unwrap_err();
    assert!(err.to_string().contains("mode"), "{err}");
}

/// Every numeric key, fed a negative number, zero, NaN and both infinities: NaN and the
/// infinities are refused naming the key, and a refused value names its key; nothing
/// panics.
#[test]
fn every_numeric_key_refuses_nan_and_infinity_by_name() {
    let base: toml::Value = toml::from_str(&parse(DEMO).unwrap().to_toml()).unwrap();
    let mut keys = Vec::new();
    fn walk(v: &toml::Value, path: String, keys: &mut Vec<String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    walk(v, p, keys);
                }
            }
            toml::Value::Float(_) | toml::Value::Integer(_) => keys.push(path),
            toml::Value::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    if matches!(v, toml::Value::Float(_) | toml::Value::Integer(_)) {
                        keys.push(format!("{path}[{i}]"));
                    }
                }
            }
            _ => {}
        }
    }
    walk(&base, String::new(), &mut keys);
    assert!(keys.len() > 40, "{keys:?}");
    let mut failures = Vec::new();
    for key in &keys {
        let (path, index) = match key.split_once('[') {
            Some((p, i)) => (p, i.trim_end_matches(']').parse::<usize>().ok()),
            None => (key.as_str(), None),
        };
        let integer = {
            let mut v = &base;
            for part in path.split('.') {
                v = &v[part];
            }
            let v = index.map_or(v, |i| &v[i]);
            v.is_integer()
        };
        let bad: &[f64] = if integer {
            &[-1.0, 0.0, i64::MAX as f64]
        } else {
            &[-1.0, 0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY]
        };
        for &value in bad {
            let mut doc = base.clone();
            let mut v = &mut doc;
            for part in path.split('.') {
                v = &mut v[part];
            }
            if let Some(i) = index {
                v = &mut v[i];
            }
            *v = if integer {
                toml::Value::Integer(value as i64)
            } else {
                toml::Value::Float(value)
            };
            let text = toml::to_string(&doc).unwrap();
            let result = std::panic::catch_unwind(|| parse(&text));
            let name = path.to_string();
            match result {
                Err(_) => failures.push(format!("{key} = {value}: panicked")),
                Ok(Err(e)) => {
                    // A value of the wrong type (a negative count) is refused by the
                    // TOML parser, which shows the line: the leaf name is in it.
                    let leaf = name.rsplit('.').next().unwrap_or(&name);
                    if !e.to_string().contains(leaf) {
                        failures.push(format!("{key} = {value}: error does not name it: {e}"));
                    }
                }
                Ok(Ok(_)) if !value.is_finite() => {
                    failures.push(format!("{key} = {value}: accepted"));
                }
                Ok(Ok(_)) => {}
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn config_round_trips_through_toml() {
    let c = parse(DEMO).unwrap();
    assert_eq!(parse(&c.to_toml()).unwrap(), c);
}

#[test]
fn unknown_key_is_an_error_naming_it() {
    let err = parse(&format!("{DEMO}\nframe_rate = 3\n"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("frame_rate"), "{err}");
}

#[test]
fn wrong_type_is_an_error_naming_the_key() {
    let err = parse(&DEMO.replace("fps = 50", "fps = \"fifty\""))
        .unwrap_err()
        .to_string();
    assert!(err.contains("fps"), "{err}");
}

#[test]
fn unknown_source_is_an_error() {
    let err = parse(&DEMO.replace("\"sim\"", "\"webcam\""))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("source.uri") && err.contains("webcam"),
        "{err}"
    );
}

#[test]
fn source_kinds_are_recognised() {
    let kind = |uri: &str| {
        SourceConfig {
            uri: uri.into(),
            ..parse(DEMO).unwrap().source
        }
        .kind()
    };
    assert_eq!(
        kind("file:/a/b.mp4").unwrap(),
        SourceKind::File("/a/b.mp4".into())
    );
    assert_eq!(
        kind("rtsp://cam/stream").unwrap(),
        SourceKind::Url("rtsp://cam/stream".into())
    );
    assert_eq!(
        kind("gst: videotestsrc ! videoconvert ").unwrap(),
        SourceKind::Gst("videotestsrc ! videoconvert".into())
    );
    assert_eq!(
        kind("v4l2:/dev/video2").unwrap(),
        SourceKind::Gst("v4l2src device=/dev/video2".into())
    );
    assert!(kind("/a/b.mp4").is_err());
    for bad in ["gst:", "gst:   ", "v4l2:video0", "v4l2:/dev/video0 ! x"] {
        let err = kind(bad).unwrap_err().to_string();
        assert!(err.contains("source.uri"), "{bad}: {err}");
    }
}

#[test]
fn visca_values_are_checked_by_name() {
    for (fragment, key) in [
        (
            "[camera_head]\nbackend = \"visca\"\n",
            "camera_head.visca.addr",
        ),
        (
            "[camera_head]\nbackend = \"pelco\"\n",
            "camera_head.backend",
        ),
        (
            "[camera_head]\nwatchdog_secs = 0.0\n",
            "camera_head.watchdog_secs",
        ),
        ("[camera_head]\nprofile = \" \"\n", "camera_head.profile"),
        (
            "[camera_head.visca]\naddr = \"camera.local\"\n",
            "camera_head.visca.addr",
        ),
        (
            "[camera_head.visca]\nlisten = \"127.0.0.2\"\n",
            "camera_head.visca.listen",
        ),
        (
            "[camera_head.visca]\nallow = [\"localhost\"]\n",
            "camera_head.visca.allow",
        ),
        (
            "[camera_head.visca]\nreply_timeout_ms = 0\n",
            "camera_head.visca.reply_timeout_ms",
        ),
        (
            "[camera_head.visca]\nretries = 21\n",
            "camera_head.visca.retries",
        ),
        (
            "[camera_head.visca]\npoll_ms = 5\n",
            "camera_head.visca.poll_ms",
        ),
        (
            "[camera_head]\nbackend = \"visca\"\nrender_view = true\n[camera_head.visca]\naddr = \"127.0.0.1:52381\"\n",
            "camera_head.render_view",
        ),
    ] {
        let err = parse(&format!("{DEMO}{fragment}")).unwrap_err().to_string();
        assert!(err.contains(key), "{fragment}: {err}");
    }
    let fine = "[camera_head]\nbackend = \"visca\"\n[camera_head.visca]\naddr = \"192.168.0.50:52381\"\nallow = [\"10.0.0.7\", \"::1\"]\n";
    let c = parse(&format!("{DEMO}{fine}")).unwrap();
    assert_eq!(
        c.camera_head.visca.addr.as_deref(),
        Some("192.168.0.50:52381")
    );
}

#[test]
fn monitor_values_are_checked_by_name() {
    for (fragment, key) in [
        ("listen = \"localhost:8090\"", "monitor.listen"),
        ("fps = 0.0", "monitor.fps"),
        ("fps = inf", "monitor.fps"),
        ("fps = -3.0", "monitor.fps"),
        ("jpeg_quality = 0", "monitor.jpeg_quality"),
        ("jpeg_quality = 101", "monitor.jpeg_quality"),
    ] {
        let err = parse(&format!("{DEMO}\n[monitor]\n{fragment}\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{fragment}: {err}");
    }
    let c = parse(&format!("{DEMO}\n[monitor]\nlisten = \"127.0.0.1:8090\"\n")).unwrap();
    assert!(c.monitor.enabled());
    assert!(!parse(DEMO).unwrap().monitor.enabled());
}

#[test]
fn metrics_values_are_checked_by_name() {
    for (fragment, key) in [
        ("listen = \"localhost:9464\"", "metrics.listen"),
        ("listen = \"127.0.0.1\"", "metrics.listen"),
        ("linger_secs = -1.0", "metrics.linger_secs"),
        ("linger_secs = nan", "metrics.linger_secs"),
    ] {
        let err = parse(&format!("{DEMO}\n[metrics]\n{fragment}\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{fragment}: {err}");
    }
    let c = parse(&format!("{DEMO}\n[metrics]\nlisten = \"127.0.0.1:9464\"\n")).unwrap();
    assert_eq!(
        c.metrics.addr().unwrap(),
        Some("127.0.0.1:9464".parse().unwrap())
    );
    assert_eq!(parse(DEMO).unwrap().metrics.addr().unwrap(), None);
}

#[test]
fn tracking_values_are_checked_by_name() {
    for (fragment, key) in [
        ("particles = 0", "tracking.particles"),
        ("confirm_hits = 0", "tracking.confirm_hits"),
        ("max_misses = 20000", "tracking.max_misses"),
        ("position_noise_px = -1.0", "tracking.position_noise_px"),
        ("velocity_noise_px = inf", "tracking.velocity_noise_px"),
        ("position_noise_m = -0.1", "tracking.position_noise_m"),
        ("velocity_noise_m = nan", "tracking.velocity_noise_m"),
        ("max_unseen_frames = 2000000", "tracking.max_unseen_frames"),
        (
            "position_sigma_heights = 0.0",
            "tracking.position_sigma_heights",
        ),
        (
            "position_sigma_heights = nan",
            "tracking.position_sigma_heights",
        ),
        ("appearance_power = -0.5", "tracking.appearance_power"),
        ("speed = 1", "unknown field"),
    ] {
        let err = parse(&format!("{DEMO}\n[tracking]\n{fragment}\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{fragment}: {err}");
    }
    let c = parse(&format!(
        "{DEMO}\n[tracking]\nenabled = false\nparticles = 50\n"
    ))
    .unwrap();
    assert!(!c.tracking.enabled);
    assert_eq!(c.tracking.particles, 50);
}

#[test]
fn vision_values_are_checked_by_name() {
    for (fragment, key) in [
        ("fixed_camera = true", "vision.fixed_camera"),
        ("head_pose = true", "vision.head_pose"),
        (
            "head_pose = true\nfixed_camera = true\nmount_m = [0.0, -90.0, 35.0]",
            "vision.head_pose",
        ),
        ("mount_m = [0.0, -74.0, 0.0]", "vision.mount_m[2]"),
        ("mount_m = [nan, -74.0, 15.0]", "vision.mount_m[0]"),
        ("fov_range_deg = [30.0, 20.0]", "vision.fov_range_deg"),
        ("fov_range_deg = [0.0, 60.0]", "vision.fov_range_deg"),
        (
            "other_mounts_m = [[-64.0, 0.0, 6.0]]",
            "vision.other_mounts_m",
        ),
        (
            "mount_m = [0.0, -74.0, 15.0]\nother_mounts_m = [[-64.0, 0.0, 6.0], [inf, 0.0, 6.0]]",
            "vision.other_mounts_m[_][0]",
        ),
        (
            "mount_m = [0.0, -74.0, 15.0]\nother_mounts_m = [[-64.0, 0.0, -1.0]]",
            "vision.other_mounts_m[_][2]",
        ),
        (
            "mount_m = [0.0, -74.0, 15.0]\nfixed_camera = true\nother_mounts_m = [[-64.0, 0.0, 6.0]]",
            "vision.other_mounts_m",
        ),
    ] {
        let err = parse(&format!("{DEMO}\n[vision]\n{fragment}\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{fragment}: {err}");
    }
    let c = parse(&format!(
        "{DEMO}\n[vision]\nfixed_camera = true\nmount_m = [0.0, -90.0, 35.0]\n"
    ))
    .unwrap();
    assert!(c.vision.fixed_camera);
    let err = parse(&format!(
        "{DEMO}\n[vision]\nmount_m = [0.0, -74.0, 15.0]\nother_mounts_m = [[-64.0, 0.0, 6.0], [inf, 0.0, 6.0]]\n"
    ))
    .unwrap_err()
    .to_string();
    assert!(err.contains("mount 1"), "{err}");
    let too_many = ["[-64.0, 0.0, 6.0]"; 9].join(", ");
    let err = parse(&format!(
        "{DEMO}\n[vision]\nmount_m = [0.0, -74.0, 15.0]\nother_mounts_m = [{too_many}]\n"
    ))
    .unwrap_err()
    .to_string();
    assert!(err.contains("at most 8"), "{err}");
}

/// Integer keys and timeouts at 0, at the type's maximum and past it: refused by name,
/// never a panic or an overflow further on.
#[test]
fn integer_keys_and_timeouts_are_range_checked_at_zero_and_the_maximum() {
    for (section, key, bad) in [
        ("supervisor", "ready_timeout_ms", "0"),
        ("supervisor", "ready_timeout_ms", "9223372036854775807"),
        ("supervisor", "drain_timeout_ms", "0"),
        ("supervisor", "stop_timeout_ms", "9223372036854775807"),
        ("supervisor", "max_restarts", "4294967295"),
        ("vision", "max_points", "0"),
        ("vision", "max_points", "4294967295"),
        ("vision", "min_flow_points", "0"),
        ("vision", "min_flow_points", "100000"),
    ] {
        let err = parse(&format!("{DEMO}[{section}]\n{key} = {bad}\n")).unwrap_err();
        assert!(
            err.to_string().contains(&format!("{section}.{key}")),
            "{key} = {bad}: {err}"
        );
    }
    for bad in ["0", "9223372036854775807"] {
        let err =
            parse(&DEMO.replace("budget_us = 10000", &format!("budget_us = {bad}"))).unwrap_err();
        assert!(err.to_string().contains("budget_us"), "{bad}: {err}");
    }
}

#[test]
fn anchored_imitation_of_a_live_source_is_refused() {
    let text = DEMO.replace("uri = \"sim\"", "uri = \"udp://127.0.0.1:5000\"")
        + "[control]\nmode = \"anchored\"\n[camera_head]\nrender_view = true\n";
    let err = parse(&text).unwrap_err().to_string();
    assert!(
        err.contains("control.mode") && err.contains("live source"),
        "{err}"
    );
}

#[test]
fn a_pace_of_its_own_is_refused_for_the_simulator() {
    let err = parse(&DEMO.replace("fps = 50", "fps = 50\npace = \"source\""))
        .unwrap_err()
        .to_string();
    assert!(err.contains("source.pace"), "{err}");
    let c = parse(&DEMO.replace("fps = 50", "fps = 50\npace = \"realtime\"")).unwrap();
    assert_eq!(c.source.pace(), Pace::Timer);
    let live = DEMO.replace("uri = \"sim\"", "uri = \"udp://127.0.0.1:5000\"");
    assert_eq!(parse(&live).unwrap().source.pace(), Pace::Source);
}

#[test]
fn values_that_cannot_work_are_refused() {
    for (from, to, key) in [
        ("width = 1280", "width = 1281", "source.width"),
        ("fps = 50", "fps = -1", "source.fps"),
        ("camera = \"main\"", "camera = \"Main Camera\"", "camera"),
        ("budget_us = 10000", "budget_us = 0", "budget_us"),
    ] {
        let err = parse(&DEMO.replace(from, to)).unwrap_err().to_string();
        assert!(err.contains(key), "{to}: {err}");
    }
}

#[test]
fn priority_values_are_checked_by_name() {
    for (fragment, key) in [
        ("command_path_nice = -21", "priority.command_path_nice"),
        ("command_path_nice = 20", "priority.command_path_nice"),
        (
            "command_path_nice = 2147483647",
            "priority.command_path_nice",
        ),
        ("background_nice = 20", "priority.background_nice"),
        (
            "command_path_nice = 5\nbackground_nice = 4",
            "priority.background_nice",
        ),
        ("command_path_fifo = 100", "priority.command_path_fifo"),
        (
            "command_path_fifo = 4294967295",
            "priority.command_path_fifo",
        ),
        ("command_path_fifo = -1", "command_path_fifo"),
        ("command_path_cpus = [4096]", "priority.command_path_cpus"),
        ("command_path_cpus = [0, 0]", "priority.command_path_cpus"),
        ("command_path_cpus = [-1]", "command_path_cpus"),
        (
            "cpu_dma_latency_us = 1000001",
            "priority.cpu_dma_latency_us",
        ),
        (
            "cpu_dma_latency_us = 4294967295",
            "priority.cpu_dma_latency_us",
        ),
        ("cpu_dma_latency_us = -1", "cpu_dma_latency_us"),
        ("cpu_dma_latency_us = nan", "cpu_dma_latency_us"),
        ("cpu_dma_latency_us = inf", "cpu_dma_latency_us"),
    ] {
        let err = parse(&format!("{DEMO}\n[priority]\n{fragment}\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains(key), "{fragment}: {err}");
    }
    let c = parse(&format!(
        "{DEMO}\n[priority]\ncommand_path_nice = -5\ncommand_path_fifo = 10\ncommand_path_cpus = [0]\n"
    ))
    .unwrap();
    assert_eq!(c.priority.command_path_fifo, 10);
    let c = parse(&format!("{DEMO}\n[priority]\ncpu_dma_latency_us = 0\n")).unwrap();
    assert_eq!(c.priority.cpu_dma_latency_us, Some(0));
    let d = parse(DEMO).unwrap().priority;
    assert_eq!(d.cpu_dma_latency_us, None);
    assert_eq!(
        (d.command_path_nice, d.background_nice, d.monitor_idle),
        (0, 10, true)
    );
}

#[test]
fn the_source_pixel_format_is_published_by_raw_sources_only() {
    // Through the whole configuration's parse, as a file gives it.
    let with = |uri: &str, pixels: &str| {
        let text = DEMO.replace(
            "uri = \"sim\"\n",
            &format!("uri = \"{uri}\"\npixel_format = \"{pixels}\"\n"),
        );
        parse(&text).map(|c| c.source.pixel_format)
    };
    assert_eq!(with("raw:a.nv12", "source").unwrap(), FramePixels::Source);
    assert_eq!(with("raw:a.nv12", "bgr").unwrap(), FramePixels::Bgr);
    for uri in ["sim", "file:a.mp4", "rtsp://cam/s", "gst:videotestsrc"] {
        let err = with(uri, "source").unwrap_err().to_string();
        assert!(err.contains("direct"), "{uri}: {err}");
        assert!(
            err.contains("source.pixel_format") && err.contains("raw:"),
            "{uri}: {err}"
        );
    }
    let err = with("raw:a.nv12", "yuv").unwrap_err().to_string();
    assert!(err.contains("pixel_format") || err.contains("yuv"), "{err}");
    // A file decoded directly publishes its 4:2:0 as NV12.
    let direct = DEMO.replace(
        "uri = \"sim\"\n",
        "uri = \"file:a.mp4\"\ndecoder = \"direct\"\npixel_format = \"source\"\n",
    );
    assert_eq!(
        parse(&direct).unwrap().source.pixel_format,
        FramePixels::Source
    );
}

#[test]
fn only_a_file_is_decoded_directly() {
    // Through the whole configuration's parse, as a file gives it.
    let with = |uri: &str, decoder: &str| {
        let text = DEMO.replace(
            "uri = \"sim\"\n",
            &format!("uri = \"{uri}\"\ndecoder = \"{decoder}\"\n"),
        );
        parse(&text).map(|c| c.source.decoder)
    };
    assert_eq!(with("file:a.mp4", "direct").unwrap(), Decoder::Direct);
    assert_eq!(with("file:a.mp4", "opencv").unwrap(), Decoder::Opencv);
    assert_eq!(parse(DEMO).unwrap().source.decoder, Decoder::Opencv);
    for uri in [
        "sim",
        "raw:a.nv12",
        "rtsp://cam/s",
        "udp://0.0.0.0:5000",
        "gst:videotestsrc",
    ] {
        assert_eq!(with(uri, "opencv").unwrap(), Decoder::Opencv, "{uri}");
        let err = with(uri, "direct").unwrap_err().to_string();
        assert!(
            err.contains("source.decoder") && err.contains("file:"),
            "{uri}: {err}"
        );
    }
    let err = with("file:a.mp4", "ffmpeg").unwrap_err().to_string();
    assert!(err.contains("decoder") || err.contains("ffmpeg"), "{err}");
}

#[test]
fn the_frame_phase_is_checked_against_the_frame_interval_and_the_pace() {
    // Through the whole configuration's parse; the simulator here runs at 50 fps (20 ms).
    let with = |fragment: &str| {
        parse(&DEMO.replace("uri = \"sim\"\n", &format!("uri = \"sim\"\n{fragment}\n")))
    };
    assert_eq!(
        with("frame_phase_us = 0").unwrap().source.frame_phase_us,
        Some(0)
    );
    assert_eq!(
        with("frame_phase_us = 19999")
            .unwrap()
            .source
            .frame_phase_us,
        Some(19_999)
    );
    assert_eq!(parse(DEMO).unwrap().source.frame_phase_us, None);
    for fragment in [
        "frame_phase_us = 20000",
        "frame_phase_us = 9223372036854775807",
        "frame_phase_us = 100\npace = \"unpaced\"",
    ] {
        let err = with(fragment).unwrap_err().to_string();
        assert!(err.contains("source.frame_phase_us"), "{fragment}: {err}");
    }
    // Beyond TOML's integers, or not a count of microseconds.
    for fragment in [
        "frame_phase_us = 18446744073709551615",
        "frame_phase_us = -1",
        "frame_phase_us = nan",
        "frame_phase_us = inf",
        "frame_phase_us = 1.5",
    ] {
        let err = with(fragment).unwrap_err().to_string();
        assert!(err.contains("frame_phase_us"), "{fragment}: {err}");
    }
    // A live source keeps its own pace: it has no phase of the grabber's.
    let live = DEMO.replace(
        "uri = \"sim\"\n",
        "uri = \"rtsp://cam/s\"\nframe_phase_us = 0\n",
    );
    let err = parse(&live).unwrap_err().to_string();
    assert!(
        err.contains("source.frame_phase_us") && err.contains("\"source\""),
        "{err}"
    );
    // The check the grabber makes with a file's own rate.
    assert!(super::frame_phase(19_999, 50.0).is_ok());
    let err = super::frame_phase(20_000, 50.0).unwrap_err().to_string();
    assert!(err.contains("20000 us at 50 fps"), "{err}");
}
