//! The Zenoh session a bridge opens: its mode, its endpoints, no multicast scouting unless
//! asked, and user/password authentication from files.

use std::path::Path;

use pitchcam_runtime::config::{BridgeConfig, BridgeMode};

use crate::BridgeError;

fn set(config: &mut zenoh::Config, key: &str, value: serde_json::Value) -> Result<(), BridgeError> {
    config
        .insert_json5(key, &value.to_string())
        .map_err(|e| BridgeError::Zenoh {
            what: format!("setting {key}"),
            message: e.to_string(),
        })
}

fn read_secret(path: &Path, what: &str) -> Result<String, BridgeError> {
    let text = std::fs::read_to_string(path).map_err(|source| BridgeError::Secret {
        path: path.to_owned(),
        what: what.to_owned(),
        source,
    })?;
    let line = text.lines().next().unwrap_or("").trim().to_owned();
    if line.is_empty() {
        return Err(BridgeError::Secret {
            path: path.to_owned(),
            what: what.to_owned(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidData, "the file is empty"),
        });
    }
    Ok(line)
}

/// The session's configuration, from `[bridge]`.
pub fn zenoh_config(b: &BridgeConfig) -> Result<zenoh::Config, BridgeError> {
    let mut c = zenoh::Config::default();
    let mode = match b.mode {
        BridgeMode::Peer => "peer",
        BridgeMode::Client => "client",
    };
    set(&mut c, "mode", mode.into())?;
    set(&mut c, "listen/endpoints", b.listen.clone().into())?;
    set(&mut c, "connect/endpoints", b.connect.clone().into())?;
    // A bridge may start before the one it connects to, or outlive it: it keeps trying,
    // soon (a lost link costs the time to the next try).
    set(&mut c, "connect/exit_on_failure", false.into())?;
    set(
        &mut c,
        "connect/retry",
        serde_json::json!({"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2.0}),
    )?;
    set(&mut c, "listen/exit_on_failure", true.into())?;
    set(
        &mut c,
        "scouting/multicast/enabled",
        b.multicast_scouting.into(),
    )?;
    // Nor do peers learn of others from the ones they reach: the endpoints are the links.
    set(
        &mut c,
        "scouting/gossip/enabled",
        b.multicast_scouting.into(),
    )?;
    // Nothing is stored or replayed: a bridge that comes back carries what is new.
    set(&mut c, "timestamping/enabled", false.into())?;
    if let (Some(user), Some(password_file)) = (&b.user, &b.password_file) {
        let password = read_secret(password_file, "bridge.password_file")?;
        set(&mut c, "transport/auth/usrpwd/user", user.clone().into())?;
        set(&mut c, "transport/auth/usrpwd/password", password.into())?;
    }
    if let Some(file) = &b.credentials_file {
        // Read here so that a missing or empty file is an error naming it.
        read_secret(file, "bridge.credentials_file")?;
        set(
            &mut c,
            "transport/auth/usrpwd/dictionary_file",
            file.display().to_string().into(),
        )?;
    }
    Ok(c)
}
