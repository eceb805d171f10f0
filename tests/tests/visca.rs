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

/// A second endpoint on an address another process listens on is refused by name (both used
/// to say "listening": SO_REUSEADDR let them), and exits as bad configuration.
#[test]
fn a_visca_address_has_one_owner() {
    let _one = exclusive();
    let iso = Isolation::new("viscaowner");
    let head = Head::start(&iso, "viscaowner");
    let config = iso.config(
        "second.toml",
        &sim_config("viscaowner2", 320, 180, 25.0, 10),
    );
    let out = iso
        .command(&bin("pitchcam-camera"))
        .arg("--config")
        .arg(&config)
        .arg("--visca-listen")
        .arg(head.addr.to_string())
        .output()
        .unwrap();
    let addr = head.addr;
    let (_, log) = head.stop();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("cannot listen for VISCA on {addr}"))
            && err.contains("another process listens there already"),
        "{err}\n{log}"
    );
}

/// A camera process on `config`, alone, once it is ready for commands.
fn start_camera(iso: &Isolation, config: &Path, stats: &Path) -> Child {
    let mut process = iso
        .command(&bin("pitchcam-camera"))
        .arg("--config")
        .arg(config)
        .arg("--stats")
        .arg(stats)
        .arg("--announce-ready")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(process.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    if line.trim() != "ready" {
        let out = process.wait_with_output().unwrap();
        panic!("{} did not start: {}", config.display(), stderr(&out));
    }
    process
}

/// A controller in this test: commands published straight to a camera process's topic.
struct Commands {
    publisher: pitchcam_messages::TopicPublisher<pitchcam_messages::PtzCommand, ()>,
    sequence: u64,
}

impl Commands {
    fn open(iso: &Isolation, camera: &str) -> Self {
        // SAFETY: this test reads the environment for iceoryx2 alone, before any node exists.
        unsafe { std::env::set_var("PITCHCAM_IPC_PREFIX", &iso.prefix) };
        let node = pitchcam_runtime::ipc::node("test-controller").unwrap();
        let camera: pitchcam_messages::CameraId = camera.parse().unwrap();
        let publisher = pitchcam_messages::commands_topic(&node, &camera)
            .unwrap()
            .publisher()
            .unwrap();
        // The node must outlive the publisher: leaked for the test's life.
        std::mem::forget(node);
        Self {
            publisher,
            sequence: 0,
        }
    }

    /// Sends pan `pan_dps` at 25 Hz for `secs`, in real time.
    fn pan(&mut self, pan_dps: f32, secs: f64) {
        let frames = (secs * 25.0).round() as u64;
        for _ in 0..frames {
            let now = pitchcam_runtime::monotonic_ns();
            self.publisher
                .send_value(pitchcam_messages::PtzCommand {
                    stamp: pitchcam_messages::FrameStamp {
                        sequence: self.sequence,
                        capture_ns: now,
                    },
                    fps_millihertz: 25_000,
                    features_ns: now,
                    command_ns: now,
                    frame_published_ns: now,
                    vision_received_ns: now,
                    pan_dps,
                    ..Default::default()
                })
                .unwrap();
            self.sequence += 1;
            std::thread::sleep(Duration::from_millis(40));
        }
    }

    fn end(&mut self) {
        self.publisher
            .send_value(pitchcam_messages::PtzCommand {
                stamp: pitchcam_messages::FrameStamp {
                    sequence: self.sequence,
                    capture_ns: pitchcam_runtime::monotonic_ns(),
                },
                flags: pitchcam_messages::flags::END_OF_STREAM,
                ..Default::default()
            })
            .unwrap();
    }
}

/// The pan speeds of the drive datagrams the endpoint's log shows, signed (right positive),
/// in VISCA speed codes.
fn logged_pan_drives(log: &str) -> Vec<i32> {
    log.lines()
        .filter(|l| l.contains("VISCA in"))
        .map(plain)
        .filter_map(|l| l.split("bytes=").nth(1).map(str::to_owned))
        .filter_map(|hex| {
            let b: Vec<u8> = hex
                .split_whitespace()
                .filter_map(|h| u8::from_str_radix(h.trim_matches('"'), 16).ok())
                .collect();
            // 8-byte header, then 81 01 06 01 VV WW XX YY FF.
            let m = b.get(8..)?;
            (m.len() == 9 && m[..4] == [0x81, 0x01, 0x06, 0x01]).then(|| match m[6] {
                0x01 => -i32::from(m[4]),
                0x02 => i32::from(m[4]),
                _ => 0,
            })
        })
        .collect()
}

/// The camera process checks every command against the head's limits, whatever the
/// backend: a real protocol's head, with a pan range of +-5 deg configured, stops at its end
/// (within 0.5 deg) however long it is driven past it; and a sign flip goes out as a ramp of
/// speeds, not as one full-speed reversal.
#[test]
fn a_real_protocol_head_is_kept_inside_its_range_and_its_reversals_slewed() {
    let _one = exclusive();
    let iso = Isolation::new("viscalimits");
    let head = Head::start(&iso, "viscalimithead");
    let config = iso.config(
        "driver.toml",
        &format!(
            "{}[camera_head.visca]\naddr = \"{}\"\n",
            sim_config("viscalimits", 320, 180, 25.0, 10).replace(
                "[camera_head]\n",
                "[camera_head]\nbackend = \"visca\"\npan_range_deg = [-5.0, 5.0]\n"
            ),
            head.addr
        ),
    );
    let stats = iso.path("driver.stats.json");
    let driver = start_camera(&iso, &config, &stats);
    let mut commands = Commands::open(&iso, "viscalimits");
    // A reversal inside the range: right at 20 deg/s, then left at 20 deg/s.
    commands.pan(20.0, 0.4);
    let flip_at = logged_pan_drives(&std::fs::read_to_string(&head.log).unwrap()).len();
    commands.pan(-20.0, 0.4);
    // Then right at 30 deg/s for 3 s: 90 deg wanted, 5 allowed.
    commands.pan(30.0, 3.0);
    std::thread::sleep(Duration::from_millis(500));
    let (pan_units, _) = head.position();
    commands.end();
    let out = driver.wait_with_output().unwrap();
    let (_, log) = head.stop();
    assert!(out.status.success(), "{}", stderr(&out));
    let pan_deg = f64::from(pan_units) / 16.0;
    assert!(
        (4.5..=5.5).contains(&pan_deg),
        "the head ended at pan {pan_deg} deg, the range ends at 5"
    );
    let drives = logged_pan_drives(&log);
    let after_flip = &drives[flip_at.min(drives.len())..];
    // Right, then left, then right again, every change of speed a few codes at most: the
    // reversals are ramps (the first drive, from rest, may jump the acceleration times the
    // watchdog's time). One full-speed reversal would be a step of 16 codes.
    assert!(
        after_flip.iter().any(|v| *v < 0) && after_flip.iter().any(|v| *v > 0),
        "{drives:?}"
    );
    assert!(
        drives.windows(2).skip(1).all(|w| (w[1] - w[0]).abs() <= 4),
        "drives: {drives:?} (the flip at {flip_at})"
    );
    let s = json(&stats);
    assert!(s["limited"].as_u64().unwrap() > 0, "{s}");
}

/// A camera process killed while it drives a real protocol's head: the supervisor tells the
/// head to stop within 100 ms, before the camera process is started again.
#[test]
fn a_killed_camera_process_leaves_its_head_stopped() {
    let _one = exclusive();
    let iso = Isolation::new("viscakill");
    let head = Head::start(&iso, "viscakillhead");
    let config = iso.config(
        "pipeline.toml",
        &format!(
            "{}[camera_head.visca]\naddr = \"{}\"\n",
            sim_config("viscakill", 320, 180, 25.0, 250)
                .replace("[camera_head]\n", "[camera_head]\nbackend = \"visca\"\n"),
            head.addr
        ),
    );
    let (run, report, csv) = iso.spawn_pipeline(&config);
    pitchcam_tests::wait_for_commands(&csv, 50);
    // The pipeline's camera process, not the head's.
    let camera = iso
        .processes()
        .into_iter()
        .find(|(pid, p)| p.ends_with("/pitchcam-camera") && *pid != head.child.id() as i32)
        .map(|(pid, _)| pid)
        .expect("no camera process");
    let before = std::fs::read_to_string(&head.log).unwrap().lines().count();
    let killed = std::time::SystemTime::now();
    kill(Pid::from_raw(camera), Signal::SIGKILL).unwrap();
    let out = run.wait_with_output().unwrap();
    let (_, log) = head.stop();
    let r = json(&report);
    // The first RESET after the kill is the supervisor's, then its pan-tilt and zoom stops.
    let lines: Vec<&str> = log.lines().skip(before).collect();
    let reset = lines
        .iter()
        .position(|l| l.contains("VISCA in") && l.contains("02 00 00 01 00 00 00 00 01"))
        .unwrap_or_else(|| panic!("no stop after the kill:\n{}", lines.join("\n")));
    let stop = &lines[reset + 1..];
    assert!(
        stop.iter()
            .take(6)
            .any(|l| l.contains("81 01 06 01 01 01 03 03 FF")),
        "no pan-tilt stop after the reset: {stop:?}"
    );
    let at = log_time(lines[reset]);
    let waited = at.duration_since(killed).unwrap_or_default();
    eprintln!("stop at the head {waited:?} after the kill");
    assert!(
        waited < Duration::from_millis(100),
        "the stop took {waited:?}"
    );
    assert!(
        r["faults"]["restarts"]["pitchcam-camera"].as_u64().unwrap() >= 1,
        "{r}\n{}",
        stderr(&out)
    );
}

/// A log line without its colours (ESC [ ... m).
fn plain(line: &str) -> String {
    let mut plain = String::new();
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c == 'm' {
                    break;
                }
            }
        } else {
            plain.push(c);
        }
    }
    plain
}

/// The time a tracing line was written (its RFC 3339 UTC stamp).
fn log_time(line: &str) -> std::time::SystemTime {
    let stamp = plain(line)
        .split_whitespace()
        .next()
        .unwrap_or_default()
        .trim_end_matches('Z')
        .to_owned();
    let (date, time) = stamp.split_once('T').unwrap();
    let d: Vec<i64> = date.split('-').map(|x| x.parse().unwrap()).collect();
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let t: Vec<i64> = hms.split(':').map(|x| x.parse().unwrap()).collect();
    // Days since the epoch of the civil date (Howard Hinnant's days_from_civil).
    let (y, m) = if d[1] <= 2 {
        (d[0] - 1, d[1] + 9)
    } else {
        (d[0], d[1] - 3)
    };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * m + 2) / 5 + d[2] - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    let secs = days * 86_400 + t[0] * 3600 + t[1] * 60 + t[2];
    let nanos: u64 = format!("{frac:0<9}")[..9].parse().unwrap();
    std::time::UNIX_EPOCH + Duration::from_secs(secs as u64) + Duration::from_nanos(nanos)
}

/// Commands that are not finite (NaN, infinities) are refused and counted at the camera
/// process's boundary, and the head's pose stays finite, for the simulated head in stream
/// time and for a real protocol's head alike.
#[test]
fn commands_that_are_not_finite_are_refused_and_the_pose_stays_finite() {
    let _one = exclusive();
    let iso = Isolation::new("viscanan");
    let head = Head::start(&iso, "viscananhead");
    for (camera, backend) in [
        ("nansim", String::new()),
        (
            "nanvisca",
            format!("[camera_head.visca]\naddr = \"{}\"\n", head.addr),
        ),
    ] {
        let text = sim_config(camera, 320, 180, 25.0, 10) + &backend;
        let text = if backend.is_empty() {
            text
        } else {
            text.replace("[camera_head]\n", "[camera_head]\nbackend = \"visca\"\n")
        };
        let config = iso.config(&format!("{camera}.toml"), &text);
        let stats = iso.path(&format!("{camera}.stats.json"));
        let process = start_camera(&iso, &config, &stats);
        let mut commands = Commands::open(&iso, camera);
        commands.pan(10.0, 0.2);
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            commands.pan(bad, 0.2);
            commands.pan(10.0, 0.2);
        }
        commands.end();
        let out = process.wait_with_output().unwrap();
        assert!(out.status.success(), "{camera}: {}", stderr(&out));
        let s = json(&stats);
        // 5 commands of each bad value.
        assert_eq!(s["refused"], 15, "{camera}: {s}");
        for axis in ["pan_deg", "tilt_deg", "fov_deg"] {
            let v = s["extra"][axis].as_f64().unwrap_or(f64::NAN);
            assert!(v.is_finite(), "{camera}: {axis} = {v}: {s}");
        }
        let pan = s["extra"]["pan_deg"].as_f64().unwrap();
        // It moved right (10 deg/s for 0.8 s, stopped while the bad commands came).
        assert!(pan > 1.0, "{camera}: pan {pan}: {s}");
        assert!(stderr(&out).contains("not finite was refused"), "{camera}");
    }
    head.stop();
}

#[test]
fn the_visca_links_health_is_on_the_metrics_page_while_the_run_goes_on() {
    use pitchcam_tests::metrics::scrape;
    let _one = exclusive();
    let iso = Isolation::new("viscalink");
    let head = Head::start(&iso, "linkhead");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("http://127.0.0.1:{port}/metrics");
    let config = iso.config(
        "pipeline.toml",
        &format!(
            "{}[camera_head.visca]\naddr = \"{}\"\n",
            sim_config("viscalink", 320, 180, 25.0, 300)
                .replace("[camera_head]\n", "[camera_head]\nbackend = \"visca\"\n"),
            head.addr
        ),
    );
    let (mut command, report, _csv) = iso.pipeline(&config);
    let mut run = command
        .arg("--metrics")
        .arg(format!("127.0.0.1:{port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::sync_channel(4);
    let log = BufReader::new(run.stderr.take().unwrap());
    std::thread::spawn(move || {
        for line in log.lines().map_while(Result::ok) {
            if line.contains("pipeline running") {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(30)).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let counter = |page: &pitchcam_tests::metrics::Page, name: &str| {
        page.get(&format!("pitchcam_visca_{name}_total"), "")
    };
    let age = |page: &pitchcam_tests::metrics::Page| {
        page.get("pitchcam_visca_last_reply_age_seconds", "")
    };
    let answering = scrape(&url);
    // The camera answers every poll (100 ms) and every drive.
    assert!(age(&answering) < 0.5, "{}", age(&answering));
    assert_eq!(counter(&answering, "timeouts"), 0.0);

    // The head's process stopped: nothing answers.
    let head_pid = Pid::from_raw(head.child.id() as i32);
    kill(head_pid, Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let silent = scrape(&url);
    kill(head_pid, Signal::SIGCONT).unwrap();
    assert!(age(&silent) >= 1.0, "{}", age(&silent));
    assert!(
        counter(&silent, "retries") > counter(&answering, "retries"),
        "retries {} then {}",
        counter(&answering, "retries"),
        counter(&silent, "retries")
    );
    // 100 ms per try, 4 tries: a message is given up every 0.4 s.
    assert!(
        counter(&silent, "timeouts") >= 2.0,
        "{}",
        counter(&silent, "timeouts")
    );

    std::thread::sleep(Duration::from_millis(1500));
    let again = scrape(&url);
    assert!(age(&again) < 0.5, "{}", age(&again));
    assert!(run.wait().unwrap().success());
    let (_, log) = head.stop();
    let r = json(&report);
    let link = &r["visca_link"];
    assert!(
        link["timeouts"].as_f64().unwrap() >= counter(&again, "timeouts"),
        "{r}\n{log}"
    );
    eprintln!(
        "answering: age {:.3} s; silent 1.5 s: age {:.3} s, retries {} -> {}, timeouts {}; again: age {:.3} s",
        age(&answering),
        age(&silent),
        counter(&answering, "retries"),
        counter(&silent, "retries"),
        counter(&silent, "timeouts"),
        age(&again)
    );
}

/// A camera process driving the simulated head over VISCA, a programme publisher beside it
/// (the director's part), and what the head saw.
struct TallyRig {
    iso: Isolation,
    head: Head,
    driver: Child,
    stats: PathBuf,
    commands: Commands,
    programme: pitchcam_messages::TopicPublisher<pitchcam_messages::Programme, ()>,
    node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
}

impl TallyRig {
    fn start(camera: &str, head: &str) -> Self {
        let iso = Isolation::new(camera);
        let head = Head::start(&iso, head);
        let config = iso.config(
            "driver.toml",
            &format!(
                "{}[camera_head.visca]\naddr = \"{}\"\n",
                sim_config(camera, 320, 180, 25.0, 100)
                    .replace("[camera_head]\n", "[camera_head]\nbackend = \"visca\"\n"),
                head.addr
            ),
        );
        let stats = iso.path("driver.stats.json");
        let driver = start_camera(&iso, &config, &stats);
        let commands = Commands::open(&iso, camera);
        let node = pitchcam_runtime::ipc::node("test-director").unwrap();
        let programme = pitchcam_messages::programme_topic(&node)
            .unwrap()
            .publisher()
            .unwrap();
        Self {
            iso,
            head,
            driver,
            stats,
            commands,
            programme,
            node,
        }
    }

    fn on_air(&self, camera: &str) {
        self.programme
            .send_value(pitchcam_messages::Programme {
                on_air: camera.parse().unwrap(),
                published_ns: pitchcam_runtime::monotonic_ns(),
                ..Default::default()
            })
            .unwrap();
    }

    /// Waits for the camera process, stops the head: the camera's statistics, the head's,
    /// and the head's log of what came over the wire.
    fn finish(self) -> (serde_json::Value, serde_json::Value, String) {
        let Self {
            iso,
            head,
            driver,
            stats,
            commands,
            programme,
            node,
        } = self;
        let out = driver.wait_with_output().unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
        let (head_stats, log) = head.stop();
        let d = json(&stats);
        drop(programme);
        std::mem::forget(node);
        drop(commands);
        drop(iso);
        (d, head_stats, log)
    }
}

/// The head's lamp was lit once and put out once: two tally commands sent, both on the
/// wire in that order, the lamp out at the end.
fn lit_then_put_out(camera: &serde_json::Value, head: &serde_json::Value, log: &str) {
    assert_eq!(camera["extra"]["visca_tallies_sent"], 2.0, "{camera}");
    assert_eq!(head["extra"]["tally_changes"], 2.0, "{head}\n{log}");
    assert_eq!(head["extra"]["tally"], 0.0, "{head}");
    let on = log.find("81 01 7E 01 0A 00 02 FF").expect("no tally on");
    let off = log.find("81 01 7E 01 0A 00 03 FF").expect("no tally off");
    assert!(on < off, "{log}");
}

/// The director's programme reaches the head's tally lamp: a camera process driving the
/// simulated head over VISCA lights it when the programme puts its camera on air and puts it
/// out when the programme cuts away, one tally command each.
#[test]
fn the_programme_lights_and_puts_out_the_heads_tally_over_visca() {
    let _one = exclusive();
    let mut rig = TallyRig::start("viscatally", "viscatallyhead");
    rig.commands.pan(5.0, 0.4);
    rig.on_air("viscatally");
    rig.commands.pan(5.0, 0.4);
    // The same programme again changes nothing.
    rig.on_air("viscatally");
    rig.commands.pan(5.0, 0.4);
    rig.on_air("othercamera");
    rig.commands.pan(5.0, 0.4);
    rig.commands.end();
    let (d, head_stats, log) = rig.finish();
    assert_eq!(d["extra"]["tally_changes"], 2.0, "{d}");
    lit_then_put_out(&d, &head_stats, &log);
}

/// A camera process that stops while its camera is on air puts the head's lamp out: its
/// head no longer films for the programme. Stopped by SIGTERM (as the supervisor stops it),
/// not by the end of the stream, so the lamp is put out on the way out, not by a programme.
#[test]
fn a_camera_stopped_on_air_puts_its_tally_out() {
    let _one = exclusive();
    let mut rig = TallyRig::start("visctallstop", "visctallstophead");
    rig.commands.pan(5.0, 0.4);
    rig.on_air("visctallstop");
    rig.commands.pan(5.0, 0.4);
    kill(Pid::from_raw(rig.driver.id() as i32), Signal::SIGTERM).unwrap();
    let (d, head_stats, log) = rig.finish();
    assert_eq!(d["extra"]["tally_off_at_stop"], 1.0, "{d}");
    lit_then_put_out(&d, &head_stats, &log);
}
