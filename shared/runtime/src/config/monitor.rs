//! `[monitor]` and `[metrics]`: what watches a running pipeline.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::ConfigError;
use super::check::{check_count, check_range};

/// The monitor (`pitchcam-monitor`): the pipeline's view drawn over its frames. It runs
/// when `listen` or `record` is set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MonitorConfig {
    /// Serve the drawing here (IP:PORT): an HTML page at `/`, MJPEG at `/stream.mjpg`, the
    /// latest drawing at `/frame.jpg`.
    pub listen: Option<String>,
    /// Write the drawing to this video file (MPEG-4), at `fps`.
    pub record: Option<PathBuf>,
    /// Drawings a second; the frames between are not drawn (counted as skipped).
    pub fps: f64,
    /// JPEG quality of the served drawing, 1-100.
    pub jpeg_quality: u32,
}

impl Default for MonitorConfig {
    fn default() -> Self {
        Self {
            listen: None,
            record: None,
            fps: 10.0,
            jpeg_quality: 80,
        }
    }
}

impl MonitorConfig {
    /// Whether the monitor runs.
    pub fn enabled(&self) -> bool {
        self.listen.is_some() || self.record.is_some()
    }

    /// Checks the section's values (`monitor.*`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if let Some(a) = &self.listen
            && a.parse::<std::net::SocketAddr>().is_err()
        {
            return Err(ConfigError::Invalid {
                key: "monitor.listen",
                value: format!("{a:?}"),
                reason: "expected IP:PORT, e.g. \"127.0.0.1:8090\"".into(),
            });
        }
        check_range("monitor.fps", self.fps, 0.1..=60.0)?;
        check_count("monitor.jpeg_quality", self.jpeg_quality, 1..=100)?;
        Ok(())
    }
}

/// Prometheus metrics of `pitchcam run`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsConfig {
    /// Serve `/metrics` here (HOST:PORT, e.g. "127.0.0.1:9464"); off when unset.
    pub listen: Option<String>,
    /// After the run, go on serving its last figures this long (seconds), so that a
    /// scraper sees the end; 0 stops at once.
    pub linger_secs: f64,
}

impl MetricsConfig {
    /// The address to serve on, when metrics are on.
    pub fn addr(&self) -> Result<Option<std::net::SocketAddr>, ConfigError> {
        self.listen
            .as_deref()
            .map(|a| {
                a.parse().map_err(|_| ConfigError::Invalid {
                    key: "metrics.listen",
                    value: format!("{a:?}"),
                    reason: "expected IP:PORT, e.g. \"127.0.0.1:9464\"".into(),
                })
            })
            .transpose()
    }

    /// Checks the section's values (`metrics.*`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.addr()?;
        check_range("metrics.linger_secs", self.linger_secs, 0.0..=3600.0)?;
        Ok(())
    }
}
