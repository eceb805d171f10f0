//! Prometheus metrics of a running pipeline, scraped over HTTP and parsed by the Python
//! Prometheus client's OpenMetrics parser (PyPI `prometheus-client`), a real client: twice
//! while the run goes on, then its last page; the counters never decrease, and the last page
//! agrees with the run's report.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::net::TcpListener;
use std::process::Stdio;
use std::time::Duration;

use pitchcam_tests::metrics::{Page, scrape};
use pitchcam_tests::{Isolation, json, sim_config, watch_log};

const STAGES: [&str; 4] = ["vision", "control", "camera", "tracking"];

#[test]
fn metrics_scraped_during_a_run_only_grow_and_end_as_the_report() {
    let iso = Isolation::new("metrics");
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("http://127.0.0.1:{port}/metrics");
    const FRAMES: u64 = 200;
    let text = format!(
        "{}[metrics]\nlinger_secs = 5.0\n",
        sim_config("metrics", 320, 180, 25.0, FRAMES)
    );
    let (mut command, report, _) = iso.pipeline(&iso.config("metrics.toml", &text));
    let mut run = command
        .arg("--metrics")
        .arg(format!("127.0.0.1:{port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The supervisor's log says when the pipeline runs and when the run is over.
    let rx = watch_log(
        run.stderr.take().unwrap(),
        &["pipeline running", "serving the run's last metrics"],
    );
    assert_eq!(
        rx.recv_timeout(Duration::from_secs(30)).unwrap(),
        "pipeline running"
    );
    std::thread::sleep(Duration::from_secs(2));
    let first = scrape(&url);
    std::thread::sleep(Duration::from_secs(2));
    let second = scrape(&url);
    assert_eq!(
        rx.recv_timeout(Duration::from_secs(30)).unwrap(),
        "serving the run's last metrics"
    );
    let last = scrape(&url);
    assert!(run.wait().unwrap().success());
    let r = json(&report);

    // Types as declared.
    for (family, kind) in [
        ("pitchcam_frames_published", "counter"),
        ("pitchcam_stage_processed", "counter"),
        ("pitchcam_stage_lost", "gauge"),
        ("pitchcam_restarts", "counter"),
        ("pitchcam_latency_seconds", "histogram"),
        ("pitchcam_head_pose_degrees", "gauge"),
    ] {
        assert_eq!(
            first.families.get(family).map(String::as_str),
            Some(kind),
            "{family}"
        );
    }
    // Mid-run: frames flowing, and no counter ever going down.
    let published = |p: &Page| p.get("pitchcam_frames_published_total", "");
    assert!(published(&first) > 0.0 && published(&first) < FRAMES as f64);
    for (name, labels) in first.samples.keys() {
        let counter =
            name.ends_with("_total") || name.ends_with("_bucket") || name.ends_with("_count");
        if !counter {
            continue;
        }
        let (a, b, c) = (
            first.get(name, labels),
            second.get(name, labels),
            last.get(name, labels),
        );
        assert!(
            a <= b && b <= c,
            "{name}{{{labels}}}: {a} then {b} then {c}"
        );
    }
    assert!(published(&second) > published(&first));

    // The last page is the report.
    let f = &r["frames"];
    assert_eq!(published(&last), f["published"].as_f64().unwrap());
    assert_eq!(
        last.get("pitchcam_commands_received_total", ""),
        f["commands_received"].as_f64().unwrap()
    );
    assert_eq!(
        last.get("pitchcam_late_commands_total", ""),
        f["late_commands"].as_f64().unwrap()
    );
    assert_eq!(
        last.get("pitchcam_frames_over_budget", ""),
        f["over_budget"].as_f64().unwrap()
    );
    for stage in r["stages"].as_array().unwrap() {
        let label = format!("stage={}", stage["stage"].as_str().unwrap());
        for key in ["input", "processed", "skipped", "rejected"] {
            assert_eq!(
                last.get(&format!("pitchcam_stage_{key}_total"), &label),
                stage[key].as_f64().unwrap(),
                "{key} {label}"
            );
        }
        assert_eq!(
            last.get("pitchcam_stage_lost", &label),
            stage["lost"].as_f64().unwrap()
        );
    }
    assert_eq!(
        r["stages"].as_array().unwrap().len(),
        STAGES.len(),
        "every stage is scraped"
    );
    for (process, n) in r["faults"]["restarts"].as_object().unwrap() {
        assert_eq!(
            last.get("pitchcam_restarts_total", &format!("process={process}")),
            n.as_f64().unwrap()
        );
    }
    // The latency histogram: as many frames as the report's, buckets cumulative, one at
    // the budget (20 ms here).
    let stage = "stage=capture_to_command";
    let count = last.get("pitchcam_latency_seconds_count", stage);
    assert_eq!(
        count,
        r["latency_us"]["capture_to_command"]["count"]
            .as_f64()
            .unwrap()
    );
    let mut buckets: Vec<(f64, f64)> = last
        .samples
        .iter()
        .filter(|((name, labels), _)| {
            name == "pitchcam_latency_seconds_bucket" && labels.ends_with(stage)
        })
        .map(|((_, labels), v)| {
            let le = labels.split(',').next().unwrap().trim_start_matches("le=");
            (le.parse::<f64>().unwrap_or(f64::INFINITY), *v)
        })
        .collect();
    buckets.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert!(buckets.windows(2).all(|w| w[0].1 <= w[1].1), "{buckets:?}");
    assert_eq!(buckets.last().unwrap(), &(f64::INFINITY, count));
    let at_budget = buckets
        .iter()
        .find(|(le, _)| (*le - 0.02).abs() < 1e-9)
        .unwrap()
        .1;
    assert_eq!(
        count - at_budget,
        f["late_commands"].as_f64().unwrap(),
        "{buckets:?}"
    );
    // The head's pose.
    let pan = last.get("pitchcam_head_pose_degrees", "axis=pan");
    assert!((pan - r["final_head"]["pan_deg"].as_f64().unwrap()).abs() < 1e-6);
}
