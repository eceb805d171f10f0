//! Our VISCA driver against our endpoint over loopback UDP, and the endpoint against raw
//! datagrams: the simulated head ends where the commands say, the watchdogs stop it, bad
//! input gets its error reply.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::sync::{Arc, Mutex};
use std::thread::sleep;
use std::time::{Duration, Instant};

use pitchcam_ptz::driver::{Drive, Driver, DriverConfig, DriverError};
use pitchcam_ptz::endpoint::{Endpoint, SharedHead};
use pitchcam_ptz::sim_head::ViscaHead;
use pitchcam_ptz::{CameraProfile, MotorLimits, PtzHead, PtzState};

const LOOPBACK: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);

fn profile() -> CameraProfile {
    CameraProfile::load("pitchcam-sim").expect("built in")
}

fn endpoint(allow: Vec<IpAddr>) -> (Endpoint, SharedHead) {
    let start = PtzState {
        pan_deg: 0.0,
        tilt_deg: 0.0,
        fov_deg: 30.0,
    };
    let head = Arc::new(Mutex::new(ViscaHead::new(
        PtzHead::new(&MotorLimits::default(), start),
        profile(),
        Duration::from_millis(250),
        Instant::now(),
    )));
    let e = Endpoint::start((LOOPBACK, 0).into(), allow, head.clone()).expect("endpoint");
    (e, head)
}

fn config(addr: SocketAddr) -> DriverConfig {
    DriverConfig {
        addr,
        profile: profile(),
        reply_timeout: Duration::from_millis(100),
        retries: 2,
        poll: Duration::from_millis(50),
        watchdog: Duration::from_millis(250),
        max_dps: [60.0, 30.0, 20.0],
    }
}

fn state(head: &SharedHead) -> PtzState {
    head.lock().expect("head").state(Instant::now())
}

/// Sends the same drive at 50 Hz for `secs`.
fn drive_for(driver: &mut Driver, pan: f64, tilt: f64, fov: f64, secs: f64) {
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < secs {
        driver.drive(Drive {
            pan_dps: pan,
            tilt_dps: tilt,
            fov_dps: fov,
            capture_ns: pitchcam_ptz::driver::monotonic_ns(),
        });
        sleep(Duration::from_millis(20));
    }
}

#[test]
fn the_driver_moves_the_simulated_head_where_its_commands_say() {
    let (e, head) = endpoint(vec![LOOPBACK]);
    let mut driver = Driver::connect(config(e.local_addr())).expect("driver");
    // 10 deg/s right (pan code 4) and 3 deg/s down (tilt code 2), exactly in the profile's
    // tables, for about 1 s; then stopped.
    let moving = Instant::now();
    drive_for(&mut driver, 10.0, -3.0, 0.0, 1.0);
    let secs = moving.elapsed().as_secs_f64();
    drive_for(&mut driver, 0.0, 0.0, 0.0, 0.3);
    let s = state(&head);
    // The motor model run for as long as the drive lasted (a loaded machine stretches the
    // loop) is where the head must be, but for loopback's latency: a speed 10 % off would be
    // a degree away in pan, 0.3 deg in tilt.
    let mut model = PtzHead::new(
        &MotorLimits::default(),
        PtzState {
            pan_deg: 0.0,
            tilt_deg: 0.0,
            fov_deg: 30.0,
        },
    );
    let steps = (secs / 0.005).round() as usize;
    for _ in 0..steps {
        model.step(10.0, -3.0, 0.0, secs / steps as f64);
    }
    for _ in 0..60 {
        model.step(0.0, 0.0, 0.0, 0.005);
    }
    let m = model.state();
    assert!(
        (s.pan_deg - m.pan_deg).abs() < 0.3,
        "{s:?} {m:?} after {secs} s"
    );
    assert!(
        (s.tilt_deg - m.tilt_deg).abs() < 0.1,
        "{s:?} {m:?} after {secs} s"
    );
    assert_eq!(s.fov_deg, 30.0);
    // The driver reads the position back: its pose is the head's, to a position unit
    // (1/16 deg) and the zoom table's rounding.
    sleep(Duration::from_millis(200));
    let pose = driver.pose().expect("a pose read back");
    assert!((pose.pan_deg - s.pan_deg).abs() <= 0.07, "{pose:?} {s:?}");
    assert!((pose.tilt_deg - s.tilt_deg).abs() <= 0.07, "{pose:?} {s:?}");
    assert!((pose.fov_deg - 30.0).abs() < 0.01, "{pose:?}");
    // Zooming in: the field of view narrows.
    drive_for(&mut driver, 0.0, 0.0, -6.0, 1.0);
    drive_for(&mut driver, 0.0, 0.0, 0.0, 0.3);
    let z = state(&head).fov_deg;
    assert!(z < 27.0 && z > 20.0, "{z}");
    let (report, _) = driver.finish();
    assert_eq!(report.timeouts, 0, "{report:?}");
    assert_eq!(report.watchdog_stops, 0, "{report:?}");
    assert!(report.position_reads > 10, "{report:?}");
    // Every drive is accounted for: sent, or changing nothing, or superseded.
    assert_eq!(
        report.drives_received,
        report.drives_sent + report.drives_unchanged + report.drives_coalesced,
        "{report:?}"
    );
    assert_eq!(head.lock().expect("head").watchdog_stops, 0);
    e.stop();
}

#[test]
fn speeds_are_clamped_to_the_configured_limits() {
    let (e, head) = endpoint(vec![LOOPBACK]);
    let mut c = config(e.local_addr());
    // The profile and the head go to 60 deg/s; the configuration allows 30.
    c.max_dps = [30.0, 30.0, 20.0];
    let mut driver = Driver::connect(c).expect("driver");
    drive_for(&mut driver, 500.0, 0.0, 0.0, 0.8);
    let a = (Instant::now(), state(&head).pan_deg);
    drive_for(&mut driver, 500.0, 0.0, 0.0, 0.4);
    let b = (Instant::now(), state(&head).pan_deg);
    let speed = (b.1 - a.1) / (b.0 - a.0).as_secs_f64();
    assert!((speed - 30.0).abs() < 2.0, "{speed} deg/s");
    driver.finish();
    e.stop();
}

#[test]
fn the_drivers_watchdog_stops_the_camera_when_commands_stop() {
    let (e, head) = endpoint(vec![LOOPBACK]);
    let mut driver = Driver::connect(config(e.local_addr())).expect("driver");
    drive_for(&mut driver, 20.0, 0.0, 0.0, 0.5);
    // The pipeline goes quiet; the driver is still there.
    let quiet = Instant::now();
    let at_quiet = state(&head).pan_deg;
    sleep(Duration::from_millis(700));
    let a = state(&head).pan_deg;
    sleep(Duration::from_millis(300));
    let b = state(&head).pan_deg;
    assert!((a - b).abs() < 0.01, "the head is still: {a} {b}");
    // It ran on for the watchdog's 250 ms and the motors' run-down, no more: under 0.35 s at
    // 20 deg/s.
    assert!(
        b - at_quiet < 7.0,
        "ran {} deg after {:?}",
        b - at_quiet,
        quiet.elapsed()
    );
    let (report, _) = driver.finish();
    assert_eq!(report.watchdog_stops, 1, "{report:?}");
    // The stop came from the driver, before the head's own watchdog.
    assert_eq!(head.lock().expect("head").watchdog_stops, 0);
    e.stop();
}

#[test]
fn the_driver_stops_the_camera_when_it_shuts_down() {
    let (e, head) = endpoint(vec![LOOPBACK]);
    let mut driver = Driver::connect(config(e.local_addr())).expect("driver");
    drive_for(&mut driver, 20.0, 10.0, 0.0, 0.5);
    let at_finish = state(&head).pan_deg;
    driver.finish();
    // The motors' lag (50 ms) has run down by then.
    sleep(Duration::from_millis(400));
    let a = state(&head).pan_deg;
    sleep(Duration::from_millis(300));
    let b = state(&head).pan_deg;
    assert!((a - b).abs() < 0.01, "the head is still: {a} {b}");
    // The motors' run-down only (50 ms lag, 120 deg/s^2).
    assert!(b - at_finish < 2.0, "{at_finish} {b}");
    assert_eq!(head.lock().expect("head").watchdog_stops, 0);
    e.stop();
}

#[test]
fn the_heads_own_watchdog_stops_it_when_the_controller_goes_silent() {
    let (e, head) = endpoint(vec![LOOPBACK]);
    let s = UdpSocket::bind((LOOPBACK, 0)).expect("socket");
    // A controller sends one drive and dies.
    s.send_to(
        &hex("01 00 00 09 00 00 00 01 81 01 06 01 08 01 02 03 FF"),
        e.local_addr(),
    )
    .expect("send");
    sleep(Duration::from_millis(600));
    let a = state(&head).pan_deg;
    sleep(Duration::from_millis(300));
    let b = state(&head).pan_deg;
    assert!((a - b).abs() < 0.01, "the head is still: {a} {b}");
    assert!(a > 2.0 && a < 6.0, "{a}");
    assert_eq!(head.lock().expect("head").watchdog_stops, 1);
    e.stop();
}

#[test]
fn a_controller_not_allowed_gets_no_answer() {
    let (e, head) = endpoint(vec![IpAddr::V4(Ipv4Addr::new(127, 0, 0, 2))]);
    let mut c = config(e.local_addr());
    c.retries = 1;
    c.reply_timeout = Duration::from_millis(50);
    match Driver::connect(c) {
        Err(DriverError::NoReply { tries: 2, .. }) => {}
        other => panic!("{other:?}"),
    }
    assert!(
        e.counters
            .refused
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 2
    );
    assert_eq!(state(&head).pan_deg, 0.0);
    e.stop();
}

fn hex(text: &str) -> Vec<u8> {
    text.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).expect("hex"))
        .collect()
}

fn show(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

#[test]
fn malformed_datagrams_get_their_error_replies_and_break_nothing() {
    let (e, _head) = endpoint(vec![LOOPBACK]);
    let s = UdpSocket::bind((LOOPBACK, 0)).expect("socket");
    s.set_read_timeout(Some(Duration::from_millis(300)))
        .expect("timeout");
    let mut buffer = [0u8; 64];
    let mut ask = |request: &str| -> Vec<String> {
        s.send_to(&hex(request), e.local_addr()).expect("send");
        let mut replies = Vec::new();
        while let Ok(n) = s.recv(&mut buffer) {
            replies.push(show(&buffer[..n]));
        }
        replies
    };
    for (request, expected) in [
        // Too short for a header: dropped.
        ("01 00 00", vec![]),
        // The length field says 6, 5 bytes follow: message length error, sequence echoed.
        (
            "01 00 00 06 00 00 00 07 81 01 06 04 FF",
            vec!["01 11 00 04 00 00 00 07 90 60 01 FF"],
        ),
        // No FF terminator: syntax error.
        (
            "01 00 00 05 00 00 00 08 81 01 06 04 FE",
            vec!["01 11 00 04 00 00 00 08 90 60 02 FF"],
        ),
        // An unknown command.
        (
            "01 00 00 05 00 00 00 09 81 01 7F 7F FF",
            vec!["01 11 00 04 00 00 00 09 90 60 02 FF"],
        ),
        // An unknown payload type: the control error for a message type.
        (
            "07 00 00 01 00 00 00 0A 01",
            vec!["02 01 00 02 00 00 00 0A 0F 02"],
        ),
        // A sequence number from the past: the control error for a sequence number.
        (
            "01 00 00 05 00 00 00 03 81 01 06 04 FF",
            vec!["02 01 00 02 00 00 00 03 0F 01"],
        ),
        // A RESET, then the same number is fine again; home gets ACK and completion.
        (
            "02 00 00 01 00 00 00 00 01",
            vec!["02 01 00 01 00 00 00 00 01"],
        ),
        (
            "01 00 00 05 00 00 00 03 81 01 06 04 FF",
            vec![
                "01 11 00 03 00 00 00 03 90 41 FF",
                "01 11 00 03 00 00 00 03 90 51 FF",
            ],
        ),
        // An inquiry, sent as a command as visca-over-ip does: its completion alone.
        (
            "01 00 00 05 00 00 00 04 81 09 04 00 FF",
            vec!["01 11 00 04 00 00 00 04 90 50 02 FF"],
        ),
    ] {
        assert_eq!(ask(request), expected, "{request}");
    }
    let refused = e
        .counters
        .refused
        .load(std::sync::atomic::Ordering::Relaxed);
    assert_eq!(refused, 0);
    e.stop();
}
