//! VISCA over IP between real processes: the PyPI client visca-over-ip drives the simulated
//! head's endpoint; a pipeline drives it through our driver; the head's watchdog stops it
//! when its controller is killed.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pitchcam_ptz::visca::{Datagram, Inquiry, Message, PayloadType, Reply, from_nibbles};
use pitchcam_tests::{Isolation, bin, exclusive, json, python, sim_config, stderr, stdout};

/// A UDP port free on every address (the client binds its inquiry socket to the camera's port
/// on all of them).
fn free_port() -> u16 {
    UdpSocket::bind("0.0.0.0:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn session_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("python/visca_session.py")
}

/// The simulated head's endpoint as its own process, with its VISCA exchange logged.
struct Head {
    child: Child,
    addr: SocketAddr,
    stats: PathBuf,
    log: PathBuf,
}

impl Head {
    fn start(iso: &Isolation, camera: &str) -> Self {
        let port = free_port();
        let addr: SocketAddr = format!("127.0.0.2:{port}").parse().unwrap();
        let config = iso.config(
            &format!("{camera}.toml"),
            &sim_config(camera, 320, 180, 25.0, 100),
        );
        let (stats, log) = (
            iso.path(&format!("{camera}.stats.json")),
            iso.path(&format!("{camera}.log")),
        );
        let mut child = iso
            .command(&bin("pitchcam-camera"))
            .arg("--config")
            .arg(&config)
            .arg("--visca-listen")
            .arg(addr.to_string())
            .arg("--stats")
            .arg(&stats)
            .arg("--announce-ready")
            .env("PITCHCAM_LOG", "pitchcam_ptz=debug,info")
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert_eq!(
            line.trim(),
            "ready",
            "{}",
            std::fs::read_to_string(&log).unwrap()
        );
        Self {
            child,
            addr,
            stats,
            log,
        }
    }

    /// The pan and tilt position, read with a raw inquiry.
    fn position(&self) -> (i16, i16) {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.set_read_timeout(Some(Duration::from_millis(500)))
            .unwrap();
        let inquiry = Message::Inquiry(Inquiry::PanTiltPosition).encode();
        s.send_to(
            &Datagram::encode(PayloadType::Inquiry, 1, &inquiry),
            self.addr,
        )
        .unwrap();
        let mut b = [0u8; 64];
        let n = s.recv(&mut b).expect("the endpoint answers an inquiry");
        let reply = Datagram::parse(&b[..n]).unwrap();
        let Ok(Reply::Completion { data, .. }) = Reply::parse(reply.payload) else {
            panic!("not a completion: {:02X?}", &b[..n]);
        };
        let unit = |n: &[u8]| from_nibbles(n).unwrap() as i16;
        (unit(&data[..4]), unit(&data[4..]))
    }

    /// Stops the endpoint (SIGINT), returns its stats and its log.
    fn stop(mut self) -> (serde_json::Value, String) {
        kill(Pid::from_raw(self.child.id() as i32), Signal::SIGINT).unwrap();
        let status = self.child.wait().unwrap();
        let log = std::fs::read_to_string(&self.log).unwrap();
        assert!(status.success(), "{status}: {log}");
        (json(&self.stats), log)
    }
}

#[test]
fn the_real_client_visca_over_ip_drives_the_simulated_head() {
    let _one = exclusive();
    let iso = Isolation::new("viscapy");
    let head = Head::start(&iso, "viscapy");
    let out = Command::new(python())
        .arg(session_script())
        .arg("127.0.0.2")
        .arg(head.addr.port().to_string())
        .output()
        .unwrap();
    let (stats, log) = head.stop();
    assert!(out.status.success(), "{}\n{log}", stderr(&out));
    let r: serde_json::Value = serde_json::from_str(stdout(&out).trim()).unwrap();
    let pt = |k: &str| (r[k][0].as_i64().unwrap(), r[k][1].as_i64().unwrap());
    let z = |k: &str| r[k].as_i64().unwrap();
    // The simulated head starts at pan 0, tilt -12 deg (16 units a degree), 30 deg of view.
    assert_eq!(pt("start"), (0, -192));
    assert_eq!(
        z("start_zoom"),
        3837,
        "the sim profile's zoom position of 30 deg"
    );
    // Speed 8 right (20 deg/s) for 0.2 s: 2 to 4.5 deg right (the motors' lag and ramp
    // take some), tilt untouched.
    let (pan, tilt) = pt("after_right");
    assert!((32..=72).contains(&pan) && tilt == -192, "{r}");
    // Speed 6 down (9 deg/s) for 0.2 s: tilt down by 0.8 to 2 deg, pan untouched (but for
    // the last of its motors' run-down, a unit).
    let (pan2, tilt2) = pt("after_down");
    assert!(
        (pan2 - pan).abs() <= 1 && (-192 - 32..=-192 - 13).contains(&tilt2),
        "{r}"
    );
    // What was set is read back, to the unit.
    assert_eq!(pt("absolute"), (800, -160));
    assert!(
        z("after_zoom_in") > 3837 + 500,
        "zoom in moves towards tele: {r}"
    );
    assert_eq!(z("zoom_to_half"), 8192);
    assert_eq!(pt("home"), (0, 0));
    assert_eq!(z("home_zoom"), 0);
    assert_eq!(pt("preset"), (800, -160));
    assert_eq!(z("preset_zoom"), 8192);
    assert_eq!(r["focus"], "auto");
    // Its one missed response is the RESET's: it waits for a reply of 3 bytes or more, and
    // RESET's is 1.
    assert_eq!(r["missed"], 1, "{r}");
    // The exchange began as the client's source says: RESET, then interface clear.
    let first: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("VISCA in") || l.contains("VISCA out"))
        .take(4)
        .collect();
    assert!(
        first[0].ends_with("02 00 00 01 00 00 00 01 01"),
        "{first:?}"
    );
    assert!(
        first[1].ends_with("02 01 00 01 00 00 00 01 01"),
        "{first:?}"
    );
    assert!(first[2].ends_with("81 01 00 01 FF"), "{first:?}");
    assert!(first[3].ends_with("90 50 FF"), "{first:?}");
    let e = &stats["extra"];
    assert_eq!(e["visca_errors"], 0.0, "{stats}");
    assert_eq!(e["visca_refused"], 0.0, "{stats}");
    // Its 13 commands (the interface clear among them) and 12 inquiries.
    assert_eq!(e["visca_commands"], 13.0, "{stats}");
    assert_eq!(e["visca_inquiries"], 12.0, "{stats}");
    // Every drive was stopped by the client, none by the watchdog.
    assert_eq!(e["watchdog_stops"], 0.0, "{stats}");
}

#[test]
fn the_heads_watchdog_stops_it_when_the_controller_is_killed() {
    let _one = exclusive();
    let iso = Isolation::new("viscawd");
    let head = Head::start(&iso, "viscawd");
    let mut client = Command::new(python())
        .arg(session_script())
        .arg("127.0.0.2")
        .arg(head.addr.port().to_string())
        .arg("drive-and-hang")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(client.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert_eq!(line.trim(), "driving");
    let killed = Instant::now();
    client.kill().unwrap();
    client.wait().unwrap();
    std::thread::sleep(Duration::from_millis(600));
    let a = head.position();
    std::thread::sleep(Duration::from_millis(400));
    let b = head.position();
    let (stats, log) = head.stop();
    assert_eq!(
        a,
        b,
        "the head is still {:?} after the kill",
        killed.elapsed()
    );
    // 20 deg/s for the watchdog's 250 ms (and the motors' run-down): 3 to 8 deg, where a
    // head left moving would be past 20.
    assert!((48..=128).contains(&a.0), "{a:?}");
    assert_eq!(stats["extra"]["watchdog_stops"], 1.0, "{stats}");
    assert!(log.contains("the watchdog stopped it"), "{log}");
}

#[test]
fn a_pipeline_drives_the_simulated_head_through_the_visca_driver() {
    let _one = exclusive();
    let iso = Isolation::new("viscapipe");
    let head = Head::start(&iso, "viscahead");
    let config = iso.config(
        "pipeline.toml",
        &format!(
            "{}[camera_head.visca]\naddr = \"{}\"\n",
            sim_config("viscapipe", 320, 180, 25.0, 150)
                .replace("[camera_head]\n", "[camera_head]\nbackend = \"visca\"\n"),
            head.addr
        ),
    );
    let (mut command, report, _csv) = iso.pipeline(&config);
    let out = command.output().unwrap();
    let (head_stats, log) = head.stop();
    assert!(out.status.success(), "{}\n{log}", stderr(&out));
    let report = json(&report);
    assert_eq!(report["outcome"], "ok", "{report}");
    let e = &report["head_backend"];
    // Every command reached the driver, and every one is accounted for.
    let received = e["visca_drives_received"].as_f64().unwrap();
    assert_eq!(received, 150.0, "{report}");
    let sent = e["visca_drives_sent"].as_f64().unwrap();
    let parts = sent
        + e["visca_drives_unchanged"].as_f64().unwrap()
        + e["visca_drives_coalesced"].as_f64().unwrap();
    assert_eq!(parts, received, "{report}");
    assert_eq!(e["visca_timeouts"], 0.0, "{report}");
    assert_eq!(e["visca_error_replies"], 0.0, "{report}");
    let latency = &report["latency_us"]["capture_to_datagram"];
    assert_eq!(latency["count"].as_f64().unwrap(), sent, "{latency}");
    // The driver's pose, read back once the head had stopped, is where the head ended, to a
    // position unit (1/16 deg).
    let head_pan = head_stats["extra"]["pan_deg"].as_f64().unwrap();
    let read_pan = report["final_head"]["pan_deg"].as_f64().unwrap();
    assert!((head_pan - read_pan).abs() <= 0.07, "{head_pan} {read_pan}");
    assert_eq!(head_stats["extra"]["visca_errors"], 0.0, "{head_stats}");
    eprintln!(
        "capture to datagram: {latency}; drives sent {sent} of {received}; head pan {head_pan:.3} deg"
    );
}

#[test]
fn a_second_client_grafton_visca_drives_the_simulated_head() {
    use grafton_visca::camera::Connect;
    use grafton_visca::profiles::SonyBRCH900;
    use grafton_visca::types::{SpeedLevel, ZoomPosition};
    use grafton_visca::units::Degrees;

    let _one = exclusive();
    let iso = Isolation::new("viscagv");
    let head = Head::start(&iso, "viscagv");
    let result = (|| -> Result<_, grafton_visca::Error> {
        let cam = Connect::open_udp_blocking::<SonyBRCH900>(head.addr.to_string())?;
        let on = cam.power().state()?;
        let start = cam.pan_tilt().position()?;
        // It converts degrees to units with its own BRC-H900 profile; our head takes the units
        // in its own (16 a degree) and reads back those same units.
        cam.pan_tilt()
            .absolute(Degrees(25.0), Degrees(-10.0), SpeedLevel::Fastest)?;
        std::thread::sleep(Duration::from_millis(1500));
        let moved = cam.pan_tilt().position()?;
        cam.zoom().set_position(ZoomPosition::new(0x2000)?)?;
        std::thread::sleep(Duration::from_millis(1500));
        let zoom = cam.zoom().position()?.value();
        cam.presets().set(2)?;
        cam.pan_tilt().home()?;
        std::thread::sleep(Duration::from_millis(1500));
        let home = cam.pan_tilt().position()?;
        cam.presets().recall(2)?;
        std::thread::sleep(Duration::from_millis(1500));
        let recalled = cam.pan_tilt().position()?;
        cam.close()?;
        Ok((on, start, moved, zoom, home, recalled))
    })();
    let (stats, log) = head.stop();
    let (on, start, moved, zoom, home, recalled) =
        result.unwrap_or_else(|e| panic!("grafton-visca: {e}\n{log}"));
    assert!(on);
    assert_eq!((start.pan, start.tilt), (0, -192));
    // The units its absolute command carried, from the endpoint's log.
    let line = log
        .lines()
        .find(|l| l.contains("VISCA in") && l.contains("81 01 06 02"))
        .expect("an absolute position command");
    let bytes: Vec<u8> = line
        .rsplit("81 01 06 02")
        .next()
        .unwrap()
        .split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect();
    let unit = |n: &[u8]| from_nibbles(n).unwrap() as i16;
    let (pan, tilt) = (unit(&bytes[2..6]), unit(&bytes[6..10]));
    // 25 deg right and 10 down, in its units: positive and negative, not the raw degrees.
    assert!(pan > 250 && tilt < -100, "{line}");
    assert_eq!((moved.pan, moved.tilt), (pan, tilt), "{log}");
    assert_eq!(zoom, 0x2000);
    assert_eq!((home.pan, home.tilt), (0, 0));
    assert_eq!((recalled.pan, recalled.tilt), (pan, tilt));
    assert_eq!(stats["extra"]["visca_errors"], 0.0, "{stats}");
}
