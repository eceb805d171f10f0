//! `[camera_head]`: the camera process, its PTZ backend and the head's limits.

use std::path::PathBuf;

use pitchcam_messages::CameraId;
use serde::{Deserialize, Serialize};

use super::ConfigError;
use super::check::{check_count, check_range, invalid};

/// The camera (controller) process and its PTZ backend.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraHeadConfig {
    /// `sim`: the simulated PTZ head; `visca`: a camera driven over VISCA over IP at
    /// `visca.addr`.
    pub backend: String,
    /// The camera's profile: its VISCA units, speed tables and zoom curve. A built-in name
    /// (`pitchcam-sim`, `ptzoptics-pt20x-ndi`) or a profile file.
    pub profile: String,
    /// Stop the camera when no command has come for this long, seconds. The simulated head's
    /// VISCA endpoint stops itself after this long without a datagram.
    pub watchdog_secs: f64,
    pub visca: ViscaConfig,
    pub max_pan_dps: f64,
    pub max_tilt_dps: f64,
    pub max_fov_dps: f64,
    /// Acceleration limits, degrees per second squared.
    pub max_pan_dps2: f64,
    pub max_tilt_dps2: f64,
    pub pan_range_deg: [f64; 2],
    pub tilt_range_deg: [f64; 2],
    pub fov_range_deg: [f64; 2],
    /// Time constant of the motors' response to a command, seconds.
    pub lag_secs: f64,
    /// Where the head starts.
    pub start_pan_deg: f64,
    pub start_tilt_deg: f64,
    pub start_fov_deg: f64,
    /// Write one CSV line per command received (sequence and latencies) to this file.
    pub latency_csv: Option<PathBuf>,
    /// Log a latency line at INFO this often (0: never).
    pub report_interval_secs: f64,
    /// Render what the simulated head sees, in the simulator's world (the match of
    /// `source.seed` and `source.match`, seen from the main camera's position), and publish it
    /// as frames of camera `view_camera`, one per command.
    pub render_view: bool,
    /// The camera id the robot's view is published under (`pitchcam/<view_camera>/frames`).
    pub view_camera: String,
}

impl Default for CameraHeadConfig {
    fn default() -> Self {
        Self {
            backend: "sim".into(),
            profile: "pitchcam-sim".into(),
            watchdog_secs: 0.25,
            visca: ViscaConfig::default(),
            max_pan_dps: 60.0,
            max_tilt_dps: 30.0,
            max_fov_dps: 20.0,
            max_pan_dps2: 120.0,
            max_tilt_dps2: 60.0,
            pan_range_deg: [-170.0, 170.0],
            tilt_range_deg: [-40.0, 30.0],
            fov_range_deg: [3.0, 60.0],
            lag_secs: 0.05,
            start_pan_deg: 0.0,
            start_tilt_deg: -12.0,
            start_fov_deg: 30.0,
            latency_csv: None,
            report_interval_secs: 5.0,
            render_view: false,
            view_camera: "robot".into(),
        }
    }
}

/// VISCA over IP: the driver's camera, and the simulated head's endpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViscaConfig {
    /// The camera the `visca` backend drives, `HOST:PORT` (port 52381 for most cameras).
    pub addr: Option<String>,
    /// With the `sim` backend: answer VISCA controllers on this `HOST:PORT`.
    pub listen: Option<String>,
    /// The source addresses that may drive the endpoint.
    pub allow: Vec<String>,
    /// How long the driver waits for a reply before it sends again, milliseconds.
    pub reply_timeout_ms: u64,
    /// How many times the driver sends a message again before it gives it up.
    pub retries: u32,
    /// How often the driver reads the camera's position back, milliseconds.
    pub poll_ms: u64,
}

impl Default for ViscaConfig {
    fn default() -> Self {
        Self {
            addr: None,
            listen: None,
            allow: vec!["127.0.0.1".into()],
            reply_timeout_ms: 100,
            retries: 3,
            poll_ms: 100,
        }
    }
}

impl CameraHeadConfig {
    /// Checks the section's values (`camera_head.*`, `camera_head.visca.*`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let h = self;
        match h.backend.as_str() {
            "sim" => {}
            "visca" => {
                if h.visca.addr.is_none() {
                    return Err(invalid(
                        "camera_head.visca.addr",
                        "(none)",
                        "the visca backend needs the camera's HOST:PORT",
                    ));
                }
                if h.render_view {
                    return Err(invalid(
                        "camera_head.render_view",
                        true,
                        "the robot's view is rendered from the simulated head: not with the visca backend",
                    ));
                }
            }
            other => {
                return Err(invalid(
                    "camera_head.backend",
                    format!("{other:?}"),
                    "unknown backend: expected \"sim\" or \"visca\"",
                ));
            }
        }
        if h.profile.trim().is_empty() {
            return Err(invalid(
                "camera_head.profile",
                "\"\"",
                "a profile name or file",
            ));
        }
        check_range("camera_head.watchdog_secs", h.watchdog_secs, 0.01..=60.0)?;
        let v = &h.visca;
        for (key, addr) in [
            ("camera_head.visca.addr", &v.addr),
            ("camera_head.visca.listen", &v.listen),
        ] {
            if let Some(a) = addr
                && a.parse::<std::net::SocketAddr>().is_err()
            {
                return Err(invalid(
                    key,
                    format!("{a:?}"),
                    "not an IP address and port, such as 192.168.0.50:52381",
                ));
            }
        }
        for a in &v.allow {
            if a.parse::<std::net::IpAddr>().is_err() {
                return Err(invalid(
                    "camera_head.visca.allow",
                    format!("{a:?}"),
                    "not an IP address",
                ));
            }
        }
        check_count(
            "camera_head.visca.reply_timeout_ms",
            v.reply_timeout_ms,
            1..=10_000,
        )?;
        check_count("camera_head.visca.retries", v.retries, 0..=20)?;
        check_count("camera_head.visca.poll_ms", v.poll_ms, 10..=60_000)?;
        for (key, [lo, hi]) in [
            ("camera_head.pan_range_deg", h.pan_range_deg),
            ("camera_head.tilt_range_deg", h.tilt_range_deg),
            ("camera_head.fov_range_deg", h.fov_range_deg),
        ] {
            if !(lo.is_finite() && hi.is_finite()) || lo >= hi {
                return Err(invalid(
                    key,
                    format!("[{lo}, {hi}]"),
                    "both ends must be finite and the low end below the high end",
                ));
            }
        }
        check_range("camera_head.start_pan_deg", h.start_pan_deg, -360.0..=360.0)?;
        check_range("camera_head.start_tilt_deg", h.start_tilt_deg, -90.0..=90.0)?;
        check_range("camera_head.start_fov_deg", h.start_fov_deg, 0.1..=179.0)?;
        check_range(
            "camera_head.report_interval_secs",
            h.report_interval_secs,
            0.0..=3600.0,
        )?;
        if h.render_view {
            CameraId::new(&h.view_camera).map_err(|e| {
                invalid(
                    "camera_head.view_camera",
                    format!("{:?}", h.view_camera),
                    &e.to_string(),
                )
            })?;
        }
        check_range("camera_head.lag_secs", h.lag_secs, 0.0..=2.0)?;
        for (key, value) in [
            ("camera_head.max_pan_dps", h.max_pan_dps),
            ("camera_head.max_tilt_dps", h.max_tilt_dps),
            ("camera_head.max_fov_dps", h.max_fov_dps),
            ("camera_head.max_pan_dps2", h.max_pan_dps2),
            ("camera_head.max_tilt_dps2", h.max_tilt_dps2),
        ] {
            check_range(key, value, 1e-3..=1e5)?;
        }
        Ok(())
    }
}
