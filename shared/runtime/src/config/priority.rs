//! `[priority]`: the command path first. On a machine whose cores are shared, the processes a
//! frame's command goes through (the grabber, vision, control and the camera, and tracking
//! when control films from the tracks) run ahead of the work that can wait (tracking
//! otherwise, the robot view's vision, the camera's robot-view render and latency recorder),
//! and the monitor runs only when nothing else wants a core (SCHED_IDLE).

use serde::{Deserialize, Serialize};

use super::ConfigError;
use super::check::{check_count, invalid};

/// How the supervisor schedules a pipeline's processes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorityConfig {
    /// The command path's nice level, -20..=19 (below 0 needs CAP_SYS_NICE, or an
    /// RLIMIT_NICE that allows it: without, it stays at 0, with a warning).
    pub command_path_nice: i32,
    /// The work that can wait: its nice level, -20..=19 (at or above the command path's).
    pub background_nice: i32,
    /// The monitor under SCHED_IDLE (it draws only with a core to spare); `false`: at
    /// `background_nice`.
    pub monitor_idle: bool,
    /// The command path under SCHED_FIFO at this priority, 1..=99; 0: off (needs
    /// CAP_SYS_NICE or RLIMIT_RTPRIO: without, it stays SCHED_OTHER, with a warning). Its
    /// threads that can wait (the robot-view render, the latency recorder) go back to
    /// SCHED_OTHER at `background_nice`.
    pub command_path_fifo: u32,
    /// The CPUs the command path runs on (none: any). Each must exist on this machine.
    pub command_path_cpus: Vec<usize>,
    /// While the run lasts, no core sleeps in an idle state slower to wake from than this,
    /// microseconds, 0..=1000000 (0: idle cores poll): the supervisor holds the kernel's PM
    /// QoS request (`/dev/cpu_dma_latency`, root's: without, a warning) and lets it go at
    /// the end. Unset: as the machine is. A core that sleeps between one camera's frames
    /// wakes slower to the next.
    pub cpu_dma_latency_us: Option<u32>,
}

/// The longest `priority.cpu_dma_latency_us` taken, microseconds (the kernel's own default
/// is 2000 s: no limit).
pub const MAX_CPU_DMA_LATENCY_US: u32 = 1_000_000;

impl Default for PriorityConfig {
    fn default() -> Self {
        Self {
            command_path_nice: 0,
            background_nice: 10,
            monitor_idle: true,
            command_path_fifo: 0,
            command_path_cpus: Vec::new(),
            cpu_dma_latency_us: None,
        }
    }
}

/// The CPUs this machine has online, as the kernel numbers them (0..n).
fn cpus_online() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

impl PriorityConfig {
    /// Checks the section's values (`priority.*`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_count(
            "priority.command_path_nice",
            self.command_path_nice,
            -20..=19,
        )?;
        check_count("priority.background_nice", self.background_nice, -20..=19)?;
        if self.background_nice < self.command_path_nice {
            return Err(invalid(
                "priority.background_nice",
                self.background_nice,
                &format!(
                    "must not be below priority.command_path_nice ({}): the work that can wait would come first",
                    self.command_path_nice
                ),
            ));
        }
        if self.command_path_fifo != 0 {
            check_count("priority.command_path_fifo", self.command_path_fifo, 1..=99)?;
        }
        if let Some(us) = self.cpu_dma_latency_us {
            check_count(
                "priority.cpu_dma_latency_us",
                us,
                0..=MAX_CPU_DMA_LATENCY_US,
            )?;
        }
        let online = cpus_online();
        for &cpu in &self.command_path_cpus {
            if cpu >= online {
                return Err(invalid(
                    "priority.command_path_cpus",
                    cpu,
                    &format!("this machine has CPUs 0..={}", online - 1),
                ));
            }
        }
        let mut sorted = self.command_path_cpus.clone();
        sorted.sort_unstable();
        sorted.dedup();
        if sorted.len() != self.command_path_cpus.len() {
            return Err(invalid(
                "priority.command_path_cpus",
                format!("{:?}", self.command_path_cpus),
                "names a CPU twice",
            ));
        }
        Ok(())
    }
}
