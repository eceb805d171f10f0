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
