//! `[bridge]`: which small messages `pitchcam-bridge` carries between this host's iceoryx2
//! topics and Zenoh, and how it reaches the other hosts. Frames never cross.

use std::path::PathBuf;

use pitchcam_messages::CameraId;
use serde::{Deserialize, Serialize};

use super::ConfigError;
use super::check::{check_count, invalid};

/// The topics a bridge may carry: every small message, never frames.
pub const BRIDGED_TOPICS: [&str; 5] = ["features", "tracks", "commands", "pose", "programme"];

/// How the bridge's Zenoh session meets the others.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BridgeMode {
    /// Talks to the other bridges directly (listening, connecting, or both).
    #[default]
    Peer,
    /// Goes through a Zenoh router at `connect`.
    Client,
}

/// One topic carried out of this host (`export`) or into it (`import`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeRoute {
    /// `features`, `tracks`, `commands`, `pose` or `programme`.
    pub topic: String,
    /// The camera whose topic it is (default: the pipeline's `camera`); not used by
    /// `programme`, the production's one.
    #[serde(default)]
    pub camera: Option<String>,
    /// Import: the site that exports it (key `pitchcam/<site>/<camera>/<topic>`). Export:
    /// unused, the key carries `bridge.site`.
    #[serde(default)]
    pub site: Option<String>,
}

/// `pitchcam-bridge`: runs with the pipeline when `export` or `import` lists a topic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// This host's name in the keys it publishes: `pitchcam/<site>/<camera>/<topic>`.
    pub site: String,
    pub mode: BridgeMode,
    /// Zenoh endpoints to listen on, e.g. `tcp/0.0.0.0:7447`.
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to (the other bridge, or a router in client mode).
    pub connect: Vec<String>,
    /// Multicast scouting finds peers on the LAN by itself; off, only the endpoints above
    /// are used.
    pub multicast_scouting: bool,
    /// A command older than this since capture when it arrives is dropped and counted:
    /// moving a head on it would be moving it on the past.
    pub max_command_age_ms: u64,
    /// User/password authentication: this bridge's user name, and the file holding its
    /// password (one line).
    pub user: Option<String>,
    pub password_file: Option<PathBuf>,
    /// The users this bridge accepts: a file of `user:password` lines. A peer that does not
    /// present one of them is refused.
    pub credentials_file: Option<PathBuf>,
    pub export: Vec<BridgeRoute>,
    pub import: Vec<BridgeRoute>,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            site: "local".into(),
            mode: BridgeMode::Peer,
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            max_command_age_ms: 100,
            user: None,
            password_file: None,
            credentials_file: None,
            export: Vec::new(),
            import: Vec::new(),
        }
    }
}

impl BridgeConfig {
    /// Whether the pipeline runs a bridge.
    pub fn enabled(&self) -> bool {
        !self.export.is_empty() || !self.import.is_empty()
    }

    /// Checks the section's values (`bridge.*`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if CameraId::new(&self.site).is_err() {
            return Err(invalid(
                "bridge.site",
                format!("{:?}", self.site),
                "expected 1 to 16 characters of a-z, 0-9, _ and -",
            ));
        }
        check_count(
            "bridge.max_command_age_ms",
            self.max_command_age_ms,
            1..=60_000,
        )?;
        for (key, endpoints) in [
            ("bridge.listen", &self.listen),
            ("bridge.connect", &self.connect),
        ] {
            for e in endpoints {
                let Some((proto, addr)) = e.split_once('/') else {
                    return Err(invalid(key, format!("{e:?}"), "expected tcp/HOST:PORT"));
                };
                if proto != "tcp"
                    || addr
                        .rsplit_once(':')
                        .is_none_or(|(_, p)| p.parse::<u16>().is_err())
                {
                    return Err(invalid(
                        key,
                        format!("{e:?}"),
                        "expected tcp/HOST:PORT (this build of the bridge speaks TCP only)",
                    ));
                }
            }
        }
        if self.user.is_some() != self.password_file.is_some() {
            return Err(invalid(
                "bridge.user",
                format!("{:?}", self.user),
                "user and password_file go together",
            ));
        }
        for (key, routes) in [
            ("bridge.export", &self.export),
            ("bridge.import", &self.import),
        ] {
            for r in routes {
                if !BRIDGED_TOPICS.contains(&r.topic.as_str()) {
                    return Err(invalid(
                        key,
                        format!("topic {:?}", r.topic),
                        "expected features, tracks, commands, pose or programme (frames never cross)",
                    ));
                }
                if let Some(c) = &r.camera
                    && CameraId::new(c).is_err()
                {
                    return Err(invalid(key, format!("camera {c:?}"), "not a camera id"));
                }
            }
        }
        for r in &self.import {
            match &r.site {
                Some(s) if CameraId::new(s).is_ok() => {}
                other => {
                    return Err(invalid(
                        "bridge.import",
                        format!("site {other:?}"),
                        "an import names the site that exports it (1 to 16 characters of a-z, 0-9, _ and -)",
                    ));
                }
            }
        }
        if self.enabled()
            && self.listen.is_empty()
            && self.connect.is_empty()
            && !self.multicast_scouting
        {
            return Err(invalid(
                "bridge.connect",
                "[]",
                "a bridge with topics needs an endpoint to listen on or connect to (or multicast_scouting = true)",
            ));
        }
        if self.mode == BridgeMode::Client && self.connect.is_empty() {
            return Err(invalid(
                "bridge.connect",
                "[]",
                "client mode needs a router to connect to",
            ));
        }
        Ok(())
    }
}
