//! The command path first (`[priority]`): which processes of a pipeline a frame's command
//! goes through, how each is scheduled (set in the child before it runs its program; a
//! real-time policy once it is ready), and what the kernel granted, read back and reported.

use std::process::Command;

use pitchcam_runtime::PipelineConfig;
use pitchcam_runtime::config::ImitationMode;
use pitchcam_runtime::sched::{self, Placement, Role};

use crate::supervise::{MONITOR, ROBOT_VISION, TRACKING};

/// The share of the machine the service reported as `label` gets.
pub fn role_of(label: &str, config: &PipelineConfig) -> Role {
    match label {
        MONITOR => Role::Monitor,
        ROBOT_VISION => Role::Background,
        // Tracking is on the command path when control films from its tracks.
        TRACKING if config.control.mode == ImitationMode::Policy => Role::CommandPath,
        TRACKING => Role::Background,
        _ => Role::CommandPath,
    }
}

/// Makes the child start its program placed as `placement` starts ([`sched::at_start`]: a
/// real-time policy at `nice` until [`once_ready`]; each part the kernel refuses is left as it
/// was; [`granted`] tells).
pub fn place(command: &mut Command, placement: &Placement, nice: i32) {
    use std::os::unix::process::CommandExt;
    let placement = sched::at_start(placement, nice);
    // SAFETY: the closure runs in the forked child before exec; `apply_to_self` only makes
    // system calls and allocates nothing (the placement was cloned before the fork).
    unsafe {
        command.pre_exec(move || {
            sched::apply_to_self(&placement);
            Ok(())
        });
    }
}

/// Process `pid` (`name`), started by [`place`], is ready: its threads still as they started
/// get the real-time policy asked for (a thread that demoted itself is left). Returns what it
/// then runs as ([`granted`]).
pub fn once_ready(name: &str, pid: u32, asked: &Placement, nice: i32) -> String {
    let start = sched::at_start(asked, nice);
    if start.scheduling != asked.scheduling {
        match sched::promote(pid, start.scheduling, asked.scheduling) {
            Ok(threads) => {
                tracing::debug!(process = name, pid, threads, to = %asked.scheduling, "ready: promoted")
            }
            // Refused (no privilege) or gone: `granted` tells which.
            Err(e) => tracing::debug!(process = name, pid, error = %e, "ready: not promoted"),
        }
    }
    granted(name, pid, asked)
}

/// What process `pid` (`name`) runs as, as the kernel says; a warning when it is not what was
/// asked, naming what it needs.
pub fn granted(name: &str, pid: u32, asked: &Placement) -> String {
    match sched::observe(pid) {
        Ok(seen) if seen == *asked => seen.to_string(),
        Ok(seen) => {
            tracing::warn!(
                process = name,
                pid,
                asked = %asked,
                runs_as = %seen,
                needs = sched::what_it_needs(asked),
                "not scheduled as configured ([priority]): it runs as the kernel allowed"
            );
            seen.to_string()
        }
        // Gone already (its exit is reported on its own).
        Err(e) => {
            tracing::debug!(process = name, pid, error = %e, "cannot read its scheduling");
            String::new()
        }
    }
}

/// The kernel's PM QoS device: while a process holds it open with a value written, no core
/// enters an idle state slower to leave than that many microseconds (the lowest request on
/// the machine wins).
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// A run's request against deep idle states (`priority.cpu_dma_latency_us`), held open for
/// as long as the supervisor keeps it; dropping it lets the request go.
#[derive(Debug)]
pub struct WakeLatency {
    _device: std::fs::File,
}

/// What a run asked of the cores' idle states, and what the kernel then held them to.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WakeLatencyRecord {
    pub asked_us: u32,
    /// The machine's limit once the request was in (the lowest of every process's
    /// requests), as the kernel reads it back; none when the request was refused.
    pub effective_us: Option<i64>,
    /// Why it was refused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Asks, through `device`, that no core sleeps deeper than `us` microseconds, and reads the
/// machine's limit back. Refused (the device is root's, or missing): a warning naming what it
/// needs, and the run goes on with the cores as they were.
pub fn hold_wake_latency(
    device: &std::path::Path,
    us: u32,
) -> (Option<WakeLatency>, WakeLatencyRecord) {
    use std::io::{Read, Write};
    let held = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(device)
        .and_then(|mut file| {
            // The kernel takes a native s32; the configuration keeps `us` far below its max.
            let value = i32::try_from(us).map_err(std::io::Error::other)?;
            file.write_all(&value.to_ne_bytes())?;
            let mut now = [0u8; 4];
            file.read_exact(&mut now)?;
            Ok((file, i32::from_ne_bytes(now)))
        });
    match held {
        Ok((file, effective)) => {
            tracing::info!(
                asked_us = us,
                effective_us = effective,
                "cores kept out of idle states slower to wake from (until the run ends)"
            );
            (
                Some(WakeLatency { _device: file }),
                WakeLatencyRecord {
                    asked_us: us,
                    effective_us: Some(i64::from(effective)),
                    error: None,
                },
            )
        }
        Err(e) => {
            let error = format!(
                "cannot hold {}: {e} (it needs root, or write access to the device)",
                device.display()
            );
            tracing::warn!(
                asked_us = us,
                "priority.cpu_dma_latency_us not granted: {error}; the cores sleep as they did"
            );
            (
                None,
                WakeLatencyRecord {
                    asked_us: us,
                    effective_us: None,
                    error: Some(error),
                },
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_device_is_named_and_the_request_refused() {
        let (held, record) = hold_wake_latency(std::path::Path::new("/nonexistent/qos"), 0);
        assert!(held.is_none());
        assert_eq!((record.asked_us, record.effective_us), (0, None));
        let error = record.error.unwrap();
        assert!(
            error.contains("/nonexistent/qos") && error.contains("root"),
            "{error}"
        );
    }

    /// As root, the request holds the machine's limit while it lives, and lets it go when
    /// dropped (another process's request, or the kernel's default, comes back).
    #[test]
    fn the_request_holds_the_cores_while_it_lives() {
        let device = std::path::Path::new(CPU_DMA_LATENCY);
        let read = || -> Option<i32> {
            use std::io::Read;
            let mut now = [0u8; 4];
            std::fs::File::open(device)
                .and_then(|mut f| f.read_exact(&mut now))
                .ok()?;
            Some(i32::from_ne_bytes(now))
        };
        let Some(before) = read() else {
            eprintln!("{CPU_DMA_LATENCY} cannot be read here (not root): skipped");
            return;
        };
        let (held, record) = hold_wake_latency(device, 0);
        assert!(held.is_some(), "{record:?}");
        assert_eq!(record.effective_us, Some(0));
        assert_eq!(read(), Some(0));
        drop(held);
        assert_eq!(read(), Some(before), "the request is let go");
    }
}
