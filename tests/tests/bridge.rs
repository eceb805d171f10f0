//! Across hosts: two iceoryx2 prefixes on this machine stand in for two hosts, their bridges
//! talking Zenoh over loopback. Control in domain B (`pitchcam run` with `[bridge]`) drives
//! the camera in domain A (a VISCA camera, the simulated head's endpoint); what crosses is
//! counted by a TCP relay between the two; the bridge of B is killed 20 times and the head
//! must be stopped by its watchdog within 250 ms each time; a peer without credentials and
//! an envelope of another layout version are refused.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test that cannot set up should fail loudly

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::path::Path;
use std::process::{Child, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use pitchcam_messages::{CameraId, FrameStamp, PtzCommand, commands_topic};
use pitchcam_tests::{ChildGuard, Isolation, bin, exclusive, json, sim_config};

fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("0.0.0.0:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A TCP relay from `listen` to `to`, counting the bytes each way: what crosses "the
/// network" between the two hosts.
struct Relay {
    port: u16,
    bytes: Arc<AtomicU64>,
    connections: Arc<AtomicU64>,
}

impl Relay {
    fn start(to: u16) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let bytes = Arc::new(AtomicU64::new(0));
        let connections = Arc::new(AtomicU64::new(0));
        let (b, c) = (Arc::clone(&bytes), Arc::clone(&connections));
        std::thread::spawn(move || {
            for inbound in listener.incoming().map_while(Result::ok) {
                let Ok(outbound) = TcpStream::connect(("127.0.0.1", to)) else {
                    continue;
                };
                c.fetch_add(1, Ordering::Relaxed);
                for (mut from, mut into) in [
                    (inbound.try_clone().unwrap(), outbound.try_clone().unwrap()),
                    (outbound, inbound),
                ] {
                    let b = Arc::clone(&b);
                    std::thread::spawn(move || {
                        let _ = from.set_nodelay(true);
                        let mut buf = [0u8; 65536];
                        while let Ok(n) = from.read(&mut buf) {
                            if n == 0 || into.write_all(&buf[..n]).is_err() {
                                break;
                            }
                            b.fetch_add(n as u64, Ordering::Relaxed);
                        }
                        let _ = into.shutdown(std::net::Shutdown::Both);
                    });
                }
            }
        });
        Self {
            port,
            bytes,
            connections,
        }
    }
}

/// The simulated head's VISCA endpoint, its exchange logged at debug with timestamps.
struct Head {
    child: Child,
    addr: SocketAddr,
    log: std::path::PathBuf,
}

impl Head {
    fn start(iso: &Isolation) -> Self {
        let addr: SocketAddr = format!("127.0.0.1:{}", free_udp_port()).parse().unwrap();
        let config = iso.config("head.toml", &sim_config("bhead", 320, 180, 25.0, 100));
        let log = iso.path("head.log");
        let mut child = iso
            .command(&bin("pitchcam-camera"))
            .arg("--config")
            .arg(&config)
            .arg("--visca-listen")
            .arg(addr.to_string())
            .arg("--announce-ready")
            .env("PITCHCAM_LOG", "pitchcam_ptz=debug,info")
            .env("NO_COLOR", "1")
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert_eq!(line.trim(), "ready");
        Self { child, addr, log }
    }

    fn stop(mut self) -> String {
        let _ = kill(Pid::from_raw(self.child.id() as i32), Signal::SIGINT);
        let _ = self.child.wait();
        std::fs::read_to_string(&self.log).unwrap()
    }
}

fn unix_secs() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// Seconds since the Unix epoch of a log line's RFC 3339 UTC timestamp
/// (`2026-12-21T18:22:14.603216Z ...`), ANSI colours stripped.
fn line_time(line: &str) -> Option<f64> {
    let mut clean = String::with_capacity(line.len());
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d == 'm' {
                    break;
                }
            }
        } else {
            clean.push(c);
        }
    }
    let stamp = clean.split_whitespace().next()?;
    let (date, time) = stamp.strip_suffix('Z')?.split_once('T')?;
    let mut d = date.split('-').map(|p| p.parse::<i64>());
    let (y, m, day) = (d.next()?.ok()?, d.next()?.ok()?, d.next()?.ok()?);
    let mut t = time.split(':');
    let (h, min, s) = (
        t.next()?.parse::<f64>().ok()?,
        t.next()?.parse::<f64>().ok()?,
        t.next()?.parse::<f64>().ok()?,
    );
    // Days from the civil date (Howard Hinnant's algorithm).
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (m + if m > 2 { -3 } else { 9 }) + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some(days as f64 * 86_400.0 + h * 3600.0 + min * 60.0 + s)
}

/// One VISCA datagram the head received: when, and whether it set pan-tilt or zoom moving
/// (`Some(true)`), stopped it (`Some(false)`), or neither.
struct Datagram {
    at: f64,
    pan_tilt: Option<bool>,
    zoom: Option<bool>,
}

fn datagrams(log: &str) -> Vec<Datagram> {
    log.lines()
        .filter(|l| l.contains("VISCA in"))
        .filter_map(|l| {
            let at = line_time(l)?;
            let hex: String = l
                .split("bytes=")
                .nth(1)?
                .chars()
                .filter(|c| c.is_ascii_hexdigit())
                .collect();
            // The VISCA message after the 8-byte VISCA-over-IP header.
            let m = hex.get(16..)?;
            let pan_tilt = m
                .starts_with("81010601")
                .then(|| m.get(12..16) != Some("0303"));
            let zoom = m
                .starts_with("81010407")
                .then(|| m.get(8..10) != Some("00"));
            Some(Datagram { at, pan_tilt, zoom })
        })
        .collect()
}

/// How long after `kill` the head was stopped: every axis moving at the kill told to stop.
/// `None` when an axis was never stopped.
fn stopped_after(datagrams: &[Datagram], kill: f64) -> Option<f64> {
    let mut last_pt = false;
    let mut last_zoom = false;
    for d in datagrams.iter().filter(|d| d.at <= kill) {
        last_pt = d.pan_tilt.unwrap_or(last_pt);
        last_zoom = d.zoom.unwrap_or(last_zoom);
    }
    let after = |pick: fn(&Datagram) -> Option<bool>| {
        datagrams
            .iter()
            .filter(|d| d.at > kill)
            .find(|d| pick(d) == Some(false))
            .map(|d| d.at - kill)
    };
    let pt = if last_pt { after(|d| d.pan_tilt)? } else { 0.0 };
    let zoom = if last_zoom { after(|d| d.zoom)? } else { 0.0 };
    Some(pt.max(zoom))
}

fn bridge_section(
    site: &str,
    listen: &[String],
    connect: &[String],
    extra: &str,
    routes: &str,
) -> String {
    format!(
        "[bridge]\nsite = \"{site}\"\nlisten = {listen:?}\nconnect = {connect:?}\nmax_command_age_ms = 100\n{extra}\n{routes}"
    )
}

#[test]
fn control_in_one_domain_drives_the_camera_in_another_and_survives_twenty_link_losses() {
    const FRAMES: u64 = 2000;
    const KILLS: usize = 20;
    let _one = exclusive();
    let iso_a = Isolation::new("bra");
    let iso_b = Isolation::new("brb");
    let head = Head::start(&iso_a);
    let port_a = free_tcp_port();
    let relay = Relay::start(port_a);

    // Domain A: the camera host: a VISCA camera and a bridge importing the commands.
    let camera_a = format!(
        "{}[camera_head]\nbackend = \"visca\"\nwatchdog_secs = 0.2\nreport_interval_secs = 0.0\n[camera_head.visca]\naddr = \"{}\"\n{}",
        sim_config("far", 320, 180, 25.0, FRAMES)
            .replace("[camera_head]\nreport_interval_secs = 0.0\n", ""),
        head.addr,
        bridge_section(
            "camera",
            &[format!("tcp/127.0.0.1:{port_a}")],
            &[],
            "",
            "[[bridge.import]]\ntopic = \"commands\"\nsite = \"control\"\n"
        )
    );
    let config_a = iso_a.config("a.toml", &camera_a);
    let start_bridge_a = |n: usize| {
        let stats = iso_a.path(&format!("bridge-a-{n}.json"));
        let guard = iso_a.start_ready(
            "pitchcam-bridge",
            &config_a,
            &["--stats", stats.to_str().unwrap()],
        );
        (guard, stats)
    };
    let (mut bridge_a, bridge_a_stats) = start_bridge_a(0);
    let mut bridge_a_all = vec![bridge_a_stats];
    let camera_a_stats = iso_a.path("camera-a.json");
    let camera_a_log = iso_a.path("camera-a.log");
    let mut camera = ChildGuard(Some(
        iso_a
            .command(&bin("pitchcam-camera"))
            .arg("--config")
            .arg(&config_a)
            .arg("--stats")
            .arg(&camera_a_stats)
            .env("PITCHCAM_LOG", "info")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&camera_a_log).unwrap())
            .spawn()
            .unwrap(),
    ));

    // Domain B: the control host's pipeline, its commands exported through the relay.
    let control_b = format!(
        "{}[supervisor]\nmax_restarts = 40\n{}",
        sim_config("far", 320, 180, 25.0, FRAMES),
        bridge_section(
            "control",
            &[],
            &[format!("tcp/127.0.0.1:{}", relay.port)],
            "",
            "[[bridge.export]]\ntopic = \"commands\"\n"
        )
    );
    let config_b = iso_b.config("b.toml", &control_b);
    let (mut run, report_path, _csv) = iso_b.pipeline(&config_b);
    let mut run = ChildGuard(Some(
        run.stdout(Stdio::null())
            .stderr(std::fs::File::create(iso_b.path("run.log")).unwrap())
            .spawn()
            .unwrap(),
    ));

    // The head moves on B's commands. Then the link is lost, 20 times: A's bridge is
    // killed, and started again a second later (longer than the watchdog's time, so that
    // the watchdog has to act); B's bridge finds it again and the commands resume. Then B's
    // bridge is killed, twice, and `pitchcam run` starts it again.
    let camera_log = || std::fs::read_to_string(&camera_a_log).unwrap_or_default();
    let head_log = || std::fs::read_to_string(&head.log).unwrap_or_default();
    let moving_after = |t: f64| {
        datagrams(&head_log())
            .iter()
            .any(|d| d.at > t && (d.pan_tilt == Some(true) || d.zoom == Some(true)))
    };
    let wait_moving = |t: f64, what: &str| {
        let deadline = Instant::now() + Duration::from_secs(10);
        while !moving_after(t) {
            assert!(
                Instant::now() < deadline,
                "the head did not move again {what}: {}",
                camera_log()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        unix_secs() - t
    };
    wait_moving(0.0, "at the start");
    let mut kills = Vec::new();
    let mut resumed = Vec::new();
    for n in 1..=KILLS {
        std::thread::sleep(Duration::from_millis(300));
        let pid = bridge_a.0.as_ref().unwrap().id() as i32;
        kill(Pid::from_raw(pid), Signal::SIGKILL).unwrap();
        kills.push(unix_secs());
        let _ = bridge_a.wait();
        std::thread::sleep(Duration::from_millis(1000));
        let restarted = unix_secs();
        let (guard, stats) = start_bridge_a(n);
        bridge_a = guard;
        bridge_a_all.push(stats);
        resumed.push(wait_moving(restarted, "after A's bridge came back"));
    }
    for _ in 0..2 {
        let pid = iso_b
            .find_process("pitchcam-bridge", None, Duration::from_secs(10))
            .unwrap_or_else(|| {
                panic!(
                    "B's bridge does not run: {}",
                    std::fs::read_to_string(iso_b.path("run.log")).unwrap_or_default()
                )
            });
        kill(Pid::from_raw(pid), Signal::SIGKILL).unwrap();
        let killed = unix_secs();
        std::thread::sleep(Duration::from_millis(100));
        resumed.push(wait_moving(
            killed + 0.1,
            "after B's bridge was started again",
        ));
    }
    resumed.iter_mut().for_each(|r| *r = (*r * 1000.0).round());
    eprintln!("the link back and the head moving again, ms after the restart: {resumed:?}");
    let status = run.wait().unwrap();
    let report_text = std::fs::read_to_string(&report_path).unwrap_or_default();
    assert!(
        status.code() == Some(0) || status.code() == Some(3),
        "{status}: {report_text}\n{}",
        std::fs::read_to_string(iso_b.path("run.log")).unwrap_or_default()
    );
    // The camera ends on the stream's end, carried over; A's bridge is stopped by hand.
    let camera_status = camera.wait().unwrap();
    assert!(camera_status.success(), "{camera_status}: {}", camera_log());
    stop_bridge(&mut bridge_a);
    let head_log = head.stop();

    // Every link loss: the head stopped by its watchdog within 250 ms.
    let seen = datagrams(&head_log);
    let stops: Vec<f64> = kills
        .iter()
        .map(|k| {
            stopped_after(&seen, *k)
                .unwrap_or_else(|| panic!("the head was never stopped after the kill at {k}"))
        })
        .collect();
    let worst = stops.iter().copied().fold(0.0, f64::max);
    let mut sorted = stops.clone();
    sorted.sort_by(f64::total_cmp);
    eprintln!(
        "link loss to head stopped, {} tries: median {:.0} ms, worst {:.0} ms; all: {:?}",
        stops.len(),
        sorted[sorted.len() / 2] * 1000.0,
        worst * 1000.0,
        stops
            .iter()
            .map(|s| (s * 1000.0).round())
            .collect::<Vec<_>>()
    );
    assert!(
        worst <= 0.25,
        "the head ran on {worst:.3} s after a link loss: {stops:?}"
    );
    // Not every stop was "already stopped": the watchdog had work to do.
    assert!(sorted[sorted.len() / 2] > 0.05, "{stops:?}");

    let report = json(&report_path);
    let bridge = &report["bridge"];
    assert_eq!(bridge["restarts"], 2, "{bridge}");
    assert_eq!(bridge["refused"], 0, "{bridge}");
    let camera_stats = json(&camera_a_stats);
    // The last incarnation of A's bridge stopped cleanly; the killed ones left no stats.
    let bridge_a = json(bridge_a_all.last().unwrap());
    assert!(bridge_a_all[..KILLS].iter().all(|p| !p.exists()));
    // What A's bridges published, A's camera received, and not a command more than B's
    // control sent (B's camera is told every one of them). The killed bridges' counts died
    // with them: the camera's count is the exact one.
    let imported = bridge_a["extra"]["imported"].as_f64().unwrap() as u64;
    let received = camera_stats["received"].as_u64().unwrap();
    let commanded = report["frames"]["commands_received"].as_u64().unwrap();
    let brief = format!("{} {}", bridge_a["extra"], bridge_a["latency_us"]);
    assert!(
        imported >= 2 && imported <= received + 1,
        "{imported} {received}: {brief}"
    );
    assert!(received <= commanded, "{received} {commanded}");
    // Commands lost to 20 losses of 1 to 2.5 s each (the bridge down, then B's next try to
    // connect): at least a quarter of the run's commands crossed.
    assert!(
        received * 4 >= commanded,
        "{received} of {commanded}: {brief}"
    );
    // Nothing stale was applied: every command reached A's camera within the bridge's
    // maximum age of 100 ms since capture (and the camera's own moment after).
    let max_us = camera_stats["latency_us"]["capture_to_command"]["max"]
        .as_f64()
        .unwrap();
    assert!(
        max_us < 110_000.0,
        "a command {max_us} us old was applied: {camera_stats}"
    );

    // What crossed: the small messages only. A frame is 320 x 180 x 3 bytes; what crossed
    // is under a kilobyte per command carried, handshakes and keep-alives included.
    let crossed = relay.bytes.load(Ordering::Relaxed);
    let frame_bytes = 320 * 180 * 3;
    eprintln!(
        "crossed: {crossed} bytes over {} connections for {received} commands ({:.0} B each); one frame is {frame_bytes} B",
        relay.connections.load(Ordering::Relaxed),
        crossed as f64 / received as f64
    );
    assert!(
        crossed < imported * 1024,
        "{crossed} bytes for {imported} commands"
    );
    // The frames published would have been FRAMES x frame_bytes: less than 1 % of that
    // crossed.
    assert!(
        crossed * 100 < FRAMES * frame_bytes,
        "{crossed} bytes crossed: frames did"
    );
    let transit = &bridge_a["latency_us"]["bridge_transit"];
    eprintln!("bridge transit, loopback with the pipeline running: {transit}");
    assert!(iso_a.leftovers().is_empty(), "{:?}", iso_a.leftovers());
    assert!(iso_b.leftovers().is_empty(), "{:?}", iso_b.leftovers());
}

/// Publishes commands in a domain, as control would, until `stop` is set.
fn publish_commands(
    prefix: String,
    camera: &str,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<u64> {
    let camera = CameraId::new(camera).unwrap();
    std::thread::spawn(move || {
        let node = pitchcam_runtime::ipc::node_with_prefix("bridge-test-pub", &prefix).unwrap();
        let publisher = commands_topic(&node, &camera).unwrap().publisher().unwrap();
        let mut sequence = 0;
        while !stop.load(Ordering::Relaxed) {
            let capture_ns = pitchcam_messages::clock::monotonic_ns();
            publisher
                .send_value(PtzCommand {
                    stamp: FrameStamp {
                        sequence,
                        capture_ns,
                    },
                    command_ns: capture_ns,
                    pan_dps: 1.0,
                    ..PtzCommand::default()
                })
                .unwrap();
            sequence += 1;
            std::thread::sleep(Duration::from_millis(20));
        }
        sequence
    })
}

/// Counts the commands that arrive in a domain within `secs`.
fn count_commands(prefix: &str, camera: &str, secs: f64) -> u64 {
    let node = pitchcam_runtime::ipc::node_with_prefix("bridge-test-sub", prefix).unwrap();
    let subscriber = commands_topic(&node, &CameraId::new(camera).unwrap())
        .unwrap()
        .subscriber()
        .unwrap();
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let mut n = 0;
    while Instant::now() < end {
        while let Some(_c) = subscriber.receive_value().unwrap() {
            n += 1;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    n
}

/// Stops a bridge with SIGTERM; it must exit cleanly.
fn stop_bridge(bridge: &mut ChildGuard) {
    let pid = bridge.0.as_ref().unwrap().id() as i32;
    kill(Pid::from_raw(pid), Signal::SIGTERM).unwrap();
    assert!(bridge.wait().unwrap().success());
}

fn write(path: &Path, text: &str) {
    std::fs::write(path, text).unwrap();
}

#[test]
fn a_peer_without_credentials_is_refused_and_another_layout_version_is_refused_by_name() {
    let _one = exclusive();
    let iso_a = Isolation::new("bca");
    let iso_b = Isolation::new("bcb");
    let port = free_tcp_port();
    let credentials = iso_a.path("bridge.credentials");
    write(
        &credentials,
        "control:s3cret-control\ncamera:s3cret-camera\n",
    );
    let password_a = iso_a.path("camera.password");
    write(&password_a, "s3cret-camera\n");
    let config_a = iso_a.config(
        "a.toml",
        &format!(
            "{}{}",
            sim_config("sec", 320, 180, 25.0, 100),
            bridge_section(
                "camera",
                &[format!("tcp/127.0.0.1:{port}")],
                &[],
                &format!(
                    "user = \"camera\"\npassword_file = \"{}\"\ncredentials_file = \"{}\"\n",
                    password_a.display(),
                    credentials.display()
                ),
                "[[bridge.import]]\ntopic = \"commands\"\nsite = \"control\"\n"
            )
        ),
    );
    let stats_a = iso_a.path("bridge-a.json");
    let mut bridge_a = iso_a.start_ready(
        "pitchcam-bridge",
        &config_a,
        &["--stats", stats_a.to_str().unwrap()],
    );

    let b_config = |name: &str, auth: &str| {
        iso_b.config(
            name,
            &format!(
                "{}{}",
                sim_config("sec", 320, 180, 25.0, 100),
                bridge_section(
                    "control",
                    &[],
                    &[format!("tcp/127.0.0.1:{port}")],
                    auth,
                    "[[bridge.export]]\ntopic = \"commands\"\n"
                )
            ),
        )
    };
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = publish_commands(iso_b.prefix.clone(), "sec", Arc::clone(&stop));

    // B's bridge on `config`, for `secs`: the commands that reached A meanwhile.
    let crossing = |config: &Path, stats: &Path, secs: f64| {
        let mut bridge_b = iso_b.start_ready(
            "pitchcam-bridge",
            config,
            &["--stats", stats.to_str().unwrap()],
        );
        let n = count_commands(&iso_a.prefix, "sec", secs);
        stop_bridge(&mut bridge_b);
        n
    };
    let auth = |password: &Path| {
        format!(
            "user = \"control\"\npassword_file = \"{}\"\n",
            password.display()
        )
    };

    // Without credentials: refused; nothing arrives.
    let stats_b = iso_b.path("bridge-b.json");
    let without = crossing(&b_config("nocreds.toml", ""), &stats_b, 3.0);
    let b = json(&stats_b);
    assert_eq!(without, 0, "commands crossed without credentials");
    assert_eq!(b["extra"]["link_up"], 0.0, "{b}");
    assert!(b["extra"]["exported"].as_f64().unwrap() > 50.0, "{b}");

    // With a wrong password: refused too.
    let wrong = iso_b.path("wrong.password");
    write(&wrong, "guess\n");
    let wrong_password = crossing(&b_config("wrong.toml", &auth(&wrong)), &stats_b, 2.0);
    assert_eq!(wrong_password, 0, "commands crossed with a wrong password");

    // With them: the commands cross.
    let password_b = iso_b.path("control.password");
    write(&password_b, "s3cret-control\n");
    let with = crossing(&b_config("creds.toml", &auth(&password_b)), &stats_b, 3.0);
    stop.store(true, Ordering::Relaxed);
    let sent = publisher.join().unwrap();
    assert!(
        with > 50,
        "{with} of {sent} commands crossed with credentials"
    );

    // A peer built with another layout of PtzCommand: its envelope is refused by name.
    let mut envelope = Vec::new();
    pitchcam_bridge::wire::encode(
        &PtzCommand::default(),
        pitchcam_bridge::wire::Sent {
            received_mono_ns: 1,
            sent_mono_ns: 1,
            sent_unix_ns: 1,
        },
        &mut envelope,
    );
    let at = envelope.windows(3).position(|w| w == b"/v4").unwrap();
    envelope[at + 2] = b'3';
    {
        use zenoh::Wait as _;
        let mut config = zenoh::Config::default();
        for (k, v) in [
            ("mode", "\"peer\"".to_owned()),
            ("connect/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]")),
            ("scouting/multicast/enabled", "false".into()),
            ("transport/auth/usrpwd/user", "\"control\"".into()),
            (
                "transport/auth/usrpwd/password",
                "\"s3cret-control\"".into(),
            ),
        ] {
            config.insert_json5(k, &v).unwrap();
        }
        let session = zenoh::open(config).wait().unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        while session.info().peers_zid().wait().count() == 0 {
            assert!(Instant::now() < deadline, "cannot reach A's bridge");
            std::thread::sleep(Duration::from_millis(50));
        }
        std::thread::sleep(Duration::from_millis(300));
        for _ in 0..3 {
            session
                .put("pitchcam/control/sec/commands", envelope.clone())
                .wait()
                .unwrap();
        }
        std::thread::sleep(Duration::from_millis(500));
        session.close().wait().unwrap();
    }
    stop_bridge(&mut bridge_a);
    let a = json(&stats_a);
    assert_eq!(a["rejected"], 3, "{a}");
    // What the counting saw, and the few that came before B's bridge was stopped.
    let imported = a["extra"]["imported"].as_f64().unwrap() as u64;
    assert!((with..=with + 5).contains(&imported), "{with}: {a}");
}

#[test]
fn a_bridge_configuration_that_cannot_work_is_refused_by_name() {
    let iso = Isolation::new("bcfg");
    let base = sim_config("cfg", 320, 180, 25.0, 10);
    for (section, named) in [
        (
            "max_command_age_ms = 0\nconnect = [\"tcp/127.0.0.1:1\"]\n[[bridge.export]]\ntopic = \"commands\"\n",
            "bridge.max_command_age_ms",
        ),
        ("max_command_age_ms = -1\n", "max_command_age_ms"),
        (
            "max_command_age_ms = 18446744073709551615\n",
            "max_command_age_ms",
        ),
        ("connect = [\"udp/127.0.0.1:7447\"]\n", "bridge.connect"),
        ("connect = [\"tcp/127.0.0.1\"]\n", "bridge.connect"),
        ("[[bridge.export]]\ntopic = \"frames\"\n", "bridge.export"),
        (
            "[[bridge.export]]\ntopic = \"commands\"\n",
            "bridge.connect",
        ),
        (
            "connect = [\"tcp/127.0.0.1:1\"]\n[[bridge.import]]\ntopic = \"commands\"\n",
            "bridge.import",
        ),
        ("site = \"Not A Site\"\n", "bridge.site"),
        ("user = \"x\"\n", "bridge.user"),
        ("mode = \"client\"\n", "bridge.connect"),
    ] {
        let config = iso.config("bad.toml", &format!("{base}[bridge]\n{section}"));
        let out = iso
            .command(&bin("pitchcam-bridge"))
            .arg("--config")
            .arg(&config)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{section}: {err}");
        assert!(err.contains(named), "{section}: {err}");
    }
    // A password file that is not there is named.
    let config = iso.config(
        "nofile.toml",
        &format!(
            "{base}[bridge]\nconnect = [\"tcp/127.0.0.1:1\"]\nuser = \"u\"\npassword_file = \"/nonexistent/pw\"\n[[bridge.export]]\ntopic = \"commands\"\n"
        ),
    );
    let out = iso
        .command(&bin("pitchcam-bridge"))
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("bridge.password_file /nonexistent/pw"),
        "{err}"
    );
}

#[test]
fn the_bridge_benchmark_times_commands_both_ways_and_loses_none() {
    let _one = exclusive();
    let iso = Isolation::new("bbench");
    let json_path = iso.path("bridge.json");
    let bench = iso
        .command(&bin("pitchcam"))
        .args([
            "bench",
            "bridge",
            "--commands",
            "200",
            "--rate",
            "200",
            "--json",
        ])
        .arg(&json_path)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The benchmark's two sites live under prefixes named after its pid.
    let prefix = format!("pcbench_{}_", bench.id());
    let out = bench.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Nothing of either site is left in shared memory (the bridges are killed at the end).
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|name| name.starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    let r = json(&json_path);
    for way in ["direct_us", "bridged_us"] {
        assert_eq!(r[way]["count"], 200, "{r}");
        assert!(r[way]["p50"].as_f64().unwrap() > 0.0, "{r}");
    }
    assert_eq!(r["direct_lost"], 0, "{r}");
    assert_eq!(r["bridged_lost"], 0, "{r}");
    // Two bridges and Zenoh cannot be faster than iceoryx2 alone.
    assert!(r["added_p50_us"].as_f64().unwrap() > 0.0, "{r}");
    assert!(r["bridges_cpu_ms_per_1000"].as_f64().unwrap() > 0.0, "{r}");
    // Refused by name: a rate that is no rate.
    let out = iso
        .command(&bin("pitchcam"))
        .args(["bench", "bridge", "--rate", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rate"));
}
