//! How a process is scheduled (`[priority]`): what the supervisor asks for each process it
//! starts (set in the child between fork and exec, so every thread the process then makes
//! inherits it; a real-time policy only once the process is ready, [`at_start`]), what a
//! thread that can wait sets for itself, and what the kernel says a process actually got
//! (from `/proc`), which the report shows.

use crate::config::PriorityConfig;

/// A process's or thread's scheduling.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheduling {
    /// SCHED_OTHER at this nice level.
    Nice(i32),
    /// SCHED_FIFO at this priority (1..=99).
    Fifo(u32),
    /// SCHED_IDLE: only when nothing else wants the CPU.
    Idle,
}

impl std::fmt::Display for Scheduling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Nice(n) => write!(f, "nice {n}"),
            Self::Fifo(p) => write!(f, "fifo {p}"),
            Self::Idle => f.write_str("idle"),
        }
    }
}

/// What a process runs as: its scheduling and the CPUs it may run on (none: any).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Placement {
    pub scheduling: Scheduling,
    pub cpus: Vec<usize>,
}

impl std::fmt::Display for Placement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.scheduling)?;
        if !self.cpus.is_empty() {
            let cpus: Vec<String> = self.cpus.iter().map(usize::to_string).collect();
            write!(f, " on cpus {}", cpus.join(","))?;
        }
        Ok(())
    }
}

/// Which share of the machine a process gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// A frame's command goes through it.
    CommandPath,
    /// Its work can wait.
    Background,
    /// The monitor.
    Monitor,
}

impl PriorityConfig {
    /// Where a process of `role` runs.
    pub fn placement(&self, role: Role) -> Placement {
        match role {
            Role::CommandPath => Placement {
                scheduling: if self.command_path_fifo > 0 {
                    Scheduling::Fifo(self.command_path_fifo)
                } else {
                    Scheduling::Nice(self.command_path_nice)
                },
                cpus: self.command_path_cpus.clone(),
            },
            Role::Background => Placement {
                scheduling: Scheduling::Nice(self.background_nice),
                cpus: Vec::new(),
            },
            Role::Monitor => Placement {
                scheduling: if self.monitor_idle {
                    Scheduling::Idle
                } else {
                    Scheduling::Nice(self.background_nice)
                },
                cpus: Vec::new(),
            },
        }
    }
}

/// Sets `scheduling` for the calling thread (`tid` 0), or the thread `tid`. Only system
/// calls, nothing allocated: safe between fork and exec.
fn set(tid: libc::pid_t, scheduling: Scheduling) -> std::io::Result<()> {
    let (policy, priority, nice) = match scheduling {
        Scheduling::Nice(n) => (libc::SCHED_OTHER, 0, Some(n)),
        Scheduling::Fifo(p) => (libc::SCHED_FIFO, p as libc::c_int, None),
        Scheduling::Idle => (libc::SCHED_IDLE, 0, None),
    };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: a plain system call on a valid sched_param.
    if unsafe { libc::sched_setscheduler(tid, policy, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    if let Some(n) = nice {
        // SAFETY: a plain system call. On Linux the nice level is per thread: `tid` (0: the
        // caller) is the thread's id.
        if unsafe { libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, n) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Applies `placement` to the calling process's thread, each part on its own: what the
/// kernel refuses (for want of privilege) is left as it was. Only system calls, nothing
/// allocated: for a child between fork and exec, whose every later thread inherits it. The
/// caller learns what was applied by reading it back ([`observe`]).
pub fn apply_to_self(placement: &Placement) {
    let _ = set(0, placement.scheduling);
    if !placement.cpus.is_empty() {
        let mut set = nix::sched::CpuSet::new();
        let mut any = false;
        for &cpu in &placement.cpus {
            any |= set.set(cpu).is_ok();
        }
        if any {
            let _ = nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set);
        }
    }
}

/// Puts the calling thread among the work that can wait: SCHED_OTHER at `nice` (giving up a
/// real-time policy or a lower nice level needs no privilege).
pub fn demote_this_thread(nice: i32) -> std::io::Result<()> {
    // SAFETY: gettid has no preconditions.
    let tid = unsafe { libc::gettid() };
    set(tid, Scheduling::Nice(nice))
}

/// Gives up a real-time policy (SCHED_FIFO, SCHED_RR) for SCHED_OTHER, for the calling
/// thread: its nice level is the one it had before (the kernel keeps it under a real-time
/// policy). Nothing for a thread under no real-time policy. Returns whether it was under one;
/// needs no privilege.
pub fn leave_real_time() -> std::io::Result<bool> {
    // SAFETY: gettid has no preconditions.
    let tid = unsafe { libc::gettid() };
    // SAFETY: a plain system call.
    let policy = unsafe { libc::sched_getscheduler(tid) };
    if policy < 0 {
        return Err(std::io::Error::last_os_error());
    }
    let policy = policy & !libc::SCHED_RESET_ON_FORK;
    if policy != libc::SCHED_FIFO && policy != libc::SCHED_RR {
        return Ok(false);
    }
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: a plain system call on a valid sched_param.
    if unsafe { libc::sched_setscheduler(tid, libc::SCHED_OTHER, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(true)
}

/// How a process of `placement` starts, until it is ready: a real-time policy waits for its
/// steady loop ([`promote`]), at `nice` meanwhile. Its start-up (libraries loaded, the source
/// opened, first allocations) under SCHED_FIFO took the cores from pipelines already running,
/// whose grabbers then missed their cards' frames (stalls of 160-180 ms, measured with four
/// pipelines).
pub fn at_start(placement: &Placement, nice: i32) -> Placement {
    match placement.scheduling {
        Scheduling::Fifo(_) => Placement {
            scheduling: Scheduling::Nice(nice),
            cpus: placement.cpus.clone(),
        },
        _ => placement.clone(),
    }
}

/// Gives every thread of process `pid` still scheduled `from` the scheduling `to`; a thread
/// that put itself among the work that can wait ([`demote_this_thread`]) is left. Returns the
/// threads changed; the first refusal is returned (the rest left as they were).
pub fn promote(pid: u32, from: Scheduling, to: Scheduling) -> std::io::Result<usize> {
    let mut changed = 0;
    for task in std::fs::read_dir(format!("/proc/{pid}/task"))? {
        let Some(tid) = task?
            .file_name()
            .to_str()
            .and_then(|t| t.parse::<libc::pid_t>().ok())
        else {
            continue;
        };
        // A thread gone meanwhile is no matter.
        match scheduling_in(&format!("/proc/{pid}/task/{tid}/stat")) {
            Ok(now) if now == from => {
                set(tid, to)?;
                changed += 1;
            }
            _ => {}
        }
    }
    Ok(changed)
}

/// The scheduling a `/proc/.../stat` file tells.
fn scheduling_in(path: &str) -> std::io::Result<Scheduling> {
    let stat = std::fs::read_to_string(path)?;
    // The command name (field 2) is in parentheses and may hold spaces: count from after it.
    let after = stat
        .rsplit_once(')')
        .map(|(_, rest)| rest)
        .ok_or_else(|| std::io::Error::other(format!("{path}: no command name")))?;
    // Fields 3.. follow; nice is field 19, rt_priority 40, policy 41.
    let fields: Vec<&str> = after.split_whitespace().collect();
    let field = |n: usize| -> std::io::Result<i64> {
        fields
            .get(n - 3)
            .and_then(|f| f.parse().ok())
            .ok_or_else(|| std::io::Error::other(format!("{path}: no field {n}")))
    };
    let (nice, rt_priority, policy) = (field(19)?, field(40)?, field(41)?);
    Ok(match policy as libc::c_int {
        libc::SCHED_FIFO | libc::SCHED_RR => Scheduling::Fifo(rt_priority as u32),
        libc::SCHED_IDLE => Scheduling::Idle,
        _ => Scheduling::Nice(nice as i32),
    })
}

/// What the kernel says a process (its main thread) runs as.
pub fn observe(pid: u32) -> std::io::Result<Placement> {
    let scheduling = scheduling_in(&format!("/proc/{pid}/stat"))?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let online = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cpus = status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .map(|list| parse_cpu_list(list.trim()))
        .unwrap_or_default();
    // All of them is the same as none named.
    let cpus = if cpus.len() >= online {
        Vec::new()
    } else {
        cpus
    };
    Ok(Placement { scheduling, cpus })
}

/// `0-2,5` as `[0, 1, 2, 5]`.
fn parse_cpu_list(list: &str) -> Vec<usize> {
    let mut out = Vec::new();
    for part in list.split(',').filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => {
                if let (Ok(a), Ok(b)) = (a.parse::<usize>(), b.parse::<usize>()) {
                    out.extend(a..=b);
                }
            }
            None => out.extend(part.parse::<usize>().ok()),
        }
    }
    out
}

/// Why a placement asked for may not be granted: what the kernel needs for it.
pub fn what_it_needs(asked: &Placement) -> &'static str {
    match asked.scheduling {
        Scheduling::Fifo(_) => "SCHED_FIFO needs CAP_SYS_NICE or an RLIMIT_RTPRIO that allows it",
        Scheduling::Nice(n) if n < 0 => {
            "a nice level below 0 needs CAP_SYS_NICE or an RLIMIT_NICE that allows it"
        }
        _ => "the kernel refused it",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_read_as_the_kernel_writes_them() {
        assert_eq!(parse_cpu_list("0-2,5"), vec![0, 1, 2, 5]);
        assert_eq!(parse_cpu_list("1"), vec![1]);
        assert_eq!(parse_cpu_list(""), Vec::<usize>::new());
    }

    /// A process started at its nice level gets the scheduling asked for once ready, and
    /// only its threads still as they started; a real-time policy waits for it.
    #[test]
    fn promotion_moves_the_threads_still_as_they_started() {
        let fifo = Placement {
            scheduling: Scheduling::Fifo(5),
            cpus: vec![0],
        };
        assert_eq!(
            at_start(&fifo, 3),
            Placement {
                scheduling: Scheduling::Nice(3),
                cpus: vec![0]
            }
        );
        let nice = Placement {
            scheduling: Scheduling::Nice(2),
            cpus: Vec::new(),
        };
        assert_eq!(at_start(&nice, 3), nice);
        // A child at this process's nice level, one thread; raising a nice level needs no
        // privilege (a real-time policy might not be granted here).
        let own = match observe(std::process::id()).unwrap().scheduling {
            Scheduling::Nice(n) => n,
            other => panic!("the test runs as {other}"),
        };
        let mut child = std::process::Command::new("sleep")
            .arg("5")
            .spawn()
            .unwrap();
        let pid = child.id();
        // Not as it started: left.
        assert_eq!(
            promote(pid, Scheduling::Nice(own + 1), Scheduling::Nice(own + 4)).unwrap(),
            0
        );
        assert_eq!(observe(pid).unwrap().scheduling, Scheduling::Nice(own));
        assert_eq!(
            promote(pid, Scheduling::Nice(own), Scheduling::Nice(own + 4)).unwrap(),
            1
        );
        assert_eq!(observe(pid).unwrap().scheduling, Scheduling::Nice(own + 4));
        child.kill().unwrap();
        child.wait().unwrap();
        assert!(promote(pid, Scheduling::Nice(own), Scheduling::Nice(own + 4)).is_err());
    }

    /// A thread under SCHED_FIFO leaves it for SCHED_OTHER at the nice level it had; one
    /// under no real-time policy is left as it is.
    #[test]
    fn a_thread_leaves_its_real_time_policy_for_its_nice_level() {
        let seen = std::thread::spawn(|| {
            set(0, Scheduling::Nice(4)).unwrap();
            assert!(!leave_real_time().unwrap(), "not under a real-time policy");
            if set(0, Scheduling::Fifo(1)).is_err() {
                // No privilege for SCHED_FIFO here: nothing to leave.
                return None;
            }
            assert!(leave_real_time().unwrap());
            // SAFETY: gettid has no preconditions.
            let tid = unsafe { libc::gettid() };
            // SAFETY: plain system calls.
            let (policy, nice) = unsafe {
                (
                    libc::sched_getscheduler(tid),
                    libc::getpriority(libc::PRIO_PROCESS, tid as libc::id_t),
                )
            };
            Some((policy, nice))
        })
        .join()
        .unwrap();
        if let Some((policy, nice)) = seen {
            assert_eq!(policy, libc::SCHED_OTHER);
            assert_eq!(nice, 4);
        }
    }

    #[test]
    fn a_thread_that_can_wait_is_seen_so_by_the_kernel() {
        // A new thread of this test process lowers its own priority; the process's main
        // thread keeps its own.
        let before = observe(std::process::id()).unwrap();
        let seen = std::thread::spawn(|| {
            demote_this_thread(7).unwrap();
            // SAFETY: gettid has no preconditions.
            let tid = unsafe { libc::gettid() };
            let stat = std::fs::read_to_string(format!("/proc/self/task/{tid}/stat")).unwrap();
            let after = stat.rsplit_once(')').unwrap().1.to_owned();
            after
                .split_whitespace()
                .nth(19 - 3)
                .unwrap()
                .parse::<i32>()
                .unwrap()
        })
        .join()
        .unwrap();
        assert_eq!(seen, 7);
        assert_eq!(observe(std::process::id()).unwrap(), before);
    }
}
