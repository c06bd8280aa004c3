//! A member's OS process as the orchestrator sees it: a child it started, or
//! a process a person started by hand that joined the run (DESIGN.md §4).
//! Only children can be waited for; a hand-started process is watched by its
//! pid (a zombie or a missing `/proc/<pid>` is an exit).

use std::process::Child;
use std::time::{Duration, Instant};

/// A member's process.
pub(super) enum Process {
    /// Started by the orchestrator.
    Child(Child),
    /// Started by hand, admitted by pid.
    External {
        /// Its pid.
        pid: u32,
    },
}

/// Whether process `pid` is alive: it exists and is not a zombie.
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state is the field after the command name in parentheses.
        Ok(stat) => !stat.rsplit(')').next().is_some_and(|rest| rest.trim_start().starts_with(['Z', 'X'])),
        Err(_) => false,
    }
}

impl Process {
    /// Its pid.
    pub(super) fn id(&self) -> u32 {
        match self {
            Self::Child(c) => c.id(),
            Self::External { pid } => *pid,
        }
    }

    /// How it ended, if it has.
    pub(super) fn exited(&mut self) -> Option<String> {
        match self {
            Self::Child(c) => match c.try_wait() {
                Ok(Some(status)) => Some(status.to_string()),
                _ => None,
            },
            Self::External { pid } => (!alive(*pid)).then(|| "status unknown: it was started by hand".into()),
        }
    }

    /// Sends it SIGKILL.
    pub(super) fn kill(&mut self) -> std::io::Result<()> {
        match self {
            Self::Child(c) => c.kill(),
            Self::External { pid } => {
                let pid = rustix::process::Pid::from_raw(*pid as i32).ok_or(std::io::ErrorKind::InvalidInput)?;
                rustix::process::kill_process(pid, rustix::process::Signal::KILL).map_err(std::io::Error::from)
            }
        }
    }

    /// Waits until it has exited (a hand-started one for at most a second).
    pub(super) fn wait(&mut self) {
        match self {
            Self::Child(c) => {
                let _ = c.wait();
            }
            Self::External { pid } => {
                let until = Instant::now() + Duration::from_secs(1);
                while alive(*pid) && Instant::now() < until {
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
        }
    }
}
