//! A member's OS process on this host: a child of the orchestrator (or a
//! process started by hand that joined, see `joiners`). A child is spawned
//! from the run's launch flags, placed on its CPU, and watched through its
//! life word: a thread per child wakes when the kernel marks the word at the
//! child's exit, and alerts the clock's doorbell before the kernel has torn
//! the child down (which is when SIGCHLD comes, and rings it too). Its status
//! is then had from the kernel within milliseconds (its pidfd says when).

use std::process::Child;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tracing::warn;
use twinlayer_ipc::IpcEndpoint;
use twinlayer_ipc::doorbell::{Doorbell, Life};
use twinlayer_ipc::registry::alive;
use twinlayer_wire::msg::{Member, Role};

use super::ProcessSupervisor;
use crate::EngineError;
use crate::launch::{Flags, Program};
use crate::supervisor::{Exited, KillError, Start};

/// A member's OS process: a child, or a process a person started by hand
/// that joined the run. Only children can be waited for; a hand-started
/// process is watched by its pid (a zombie or a missing `/proc/<pid>` is an exit).
pub(super) enum Process {
    /// Started by the orchestrator, and watched through its life word when
    /// it has one.
    Child(Child, Option<Watch>),
    /// Started by hand, admitted by pid.
    External(u32),
}

impl Process {
    pub(super) fn id(&self) -> u32 {
        match self {
            Self::Child(c, _) => c.id(),
            Self::External(pid) => *pid,
        }
    }

    /// How it ended, if it has, and when that was seen if before now.
    fn exited(&mut self) -> Option<(String, Option<Instant>)> {
        match self {
            Self::Child(c, watch) => match c.try_wait() {
                Ok(Some(status)) => Some((status.to_string(), watch.as_ref().and_then(Watch::ended))),
                // Its life word says it ended: the kernel is tearing it down,
                // and its status follows within a few milliseconds.
                Ok(None) => {
                    let ended = watch.as_ref().and_then(Watch::ended)?;
                    if !exits_within(c.id(), Watch::TEARDOWN) {
                        warn!(pid = c.id(), "its life word says it ended, yet it runs on: SIGCHLD will tell");
                        *watch = None;
                        return None;
                    }
                    c.wait().ok().map(|status| (status.to_string(), Some(ended)))
                }
                Err(_) => None,
            },
            Self::External(pid) => (!alive(*pid)).then(|| ("status unknown: it was started by hand".into(), None)),
        }
    }

    fn kill(&mut self) -> std::io::Result<()> {
        match self {
            Self::Child(c, _) => c.kill(),
            Self::External(pid) => {
                let pid = rustix::process::Pid::from_raw(*pid as i32).ok_or(std::io::ErrorKind::InvalidInput)?;
                rustix::process::kill_process(pid, rustix::process::Signal::KILL).map_err(std::io::Error::from)
            }
        }
    }

    /// Waits until it has exited (a hand-started one for at most a second).
    fn wait(&mut self) {
        match self {
            Self::Child(c, _) => {
                let _ = c.wait();
            }
            Self::External(pid) => {
                let until = Instant::now() + Duration::from_secs(1);
                while alive(*pid) && Instant::now() < until {
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
        }
    }
}

/// Whether process `pid` (a child) has exited, or does so within `timeout`:
/// its pidfd becomes readable then. False where pidfds are not supported.
fn exits_within(pid: u32, timeout: Duration) -> bool {
    let Some(pid) = rustix::process::Pid::from_raw(pid as i32) else { return false };
    let Ok(fd) = rustix::process::pidfd_open(pid, rustix::process::PidfdFlags::empty()) else { return false };
    let until = Instant::now() + timeout;
    loop {
        let left = until.saturating_duration_since(Instant::now());
        let ts = rustix::event::Timespec::try_from(left).unwrap_or(rustix::event::Timespec { tv_sec: 0, tv_nsec: 0 });
        let mut fds = [rustix::event::PollFd::new(&fd, rustix::event::PollFlags::IN)];
        match rustix::event::poll(&mut fds, Some(&ts)) {
            Ok(n) => return n > 0,
            // Other children's SIGCHLDs interrupt it (poll is not restarted).
            Err(rustix::io::Errno::INTR) if !left.is_zero() => {}
            Err(_) => return false,
        }
    }
}

/// A thread watching a child's life word (`twinlayer_ipc::doorbell`): when
/// the kernel marks the child ended, it notes when, raises the alarm, and
/// alerts the clock's doorbell, so the clock's wait ends before the kernel
/// has torn the child down (which is when SIGCHLD comes). Stops when dropped.
pub(super) struct Watch {
    ended: Arc<std::sync::OnceLock<Instant>>,
    stop: Arc<AtomicBool>,
    bell: Doorbell,
}

impl Watch {
    /// How long a watcher sleeps before it looks whether it is to stop, if
    /// its wake-up at the stop was missed. A watch is dropped only once its
    /// process is gone, so the kernel's mark has woken it already unless
    /// the process died before it held the word.
    const PATROL: Duration = Duration::from_secs(10);
    /// How long a process whose life word says it ended may take to become
    /// a zombie (1–2 ms measured here) before the word is distrusted.
    const TEARDOWN: Duration = Duration::from_millis(500);

    /// Watches `member`'s life word; at its end, raises `alarms` and rings `clock`.
    fn start(member: Member, bell: Doorbell, alarms: [Arc<AtomicBool>; 2], clock: Doorbell) -> std::io::Result<Self> {
        let (ended, stop) = (Arc::new(std::sync::OnceLock::new()), Arc::new(AtomicBool::new(false)));
        let (e, s, b) = (Arc::clone(&ended), Arc::clone(&stop), bell.clone());
        std::thread::Builder::new().name(format!("watch {member}")).stack_size(64 * 1024).spawn(move || {
            while !s.load(Ordering::SeqCst) {
                if b.watch_life(Self::PATROL) == Life::Ended {
                    let _ = e.set(Instant::now());
                    for alarm in &alarms {
                        alarm.store(true, Ordering::SeqCst);
                    }
                    clock.alert();
                    return;
                }
            }
        })?;
        Ok(Self { ended, stop, bell })
    }

    fn ended(&self) -> Option<Instant> {
        self.ended.get().copied()
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.bell.wake_life_watcher();
    }
}

/// Waits up to `grace` for `procs` (told to stop) to exit, kills the rest,
/// waits for them, and forgets them all.
pub(super) fn reap(procs: &mut Vec<(Member, Process)>, grace: Duration) {
    let until = Instant::now() + grace;
    loop {
        let running = procs.iter_mut().map(|(_, p)| p.exited()).filter(Option::is_none).count();
        if running == 0 || Instant::now() >= until {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    for (m, p) in procs.iter_mut() {
        if p.exited().is_none() {
            warn!(member = %m, pid = p.id(), "did not exit after stop; killed");
            let _ = p.kill();
        }
        p.wait();
    }
    procs.clear();
}

impl ProcessSupervisor {
    /// Has the clock's endpoint `ep` hear of the children's ends.
    pub(super) fn hear_children(&mut self, ep: &mut IpcEndpoint) -> Result<(), EngineError> {
        // A child's death ends the clock's wait at once (a futex wait is
        // restarted after a signal handler, so the handler rings).
        ep.ring_on_signal(signal_hook::consts::SIGCHLD).map_err(|e| EngineError::Signal("SIGCHLD", e))?;
        // Sooner still: the watchers of the children's life words alert it.
        self.clock_bell = Some(ep.doorbell().clone());
        Ok(())
    }

    /// Starts `member` as a child of this process, after what is left of its
    /// earlier process (killed, waited for, its ports freed).
    pub(super) fn start_child(&mut self, member: Member, how: Start) -> Result<(), EngineError> {
        if let Some(i) = self.procs.iter().position(|(m, _)| *m == member) {
            let (_, mut old) = self.procs.remove(i);
            let _ = old.kill();
            old.wait();
            // The dead incarnation's ports hold slots of its services until
            // cleaned: free them before the next one opens its own.
            self.bus.clean_dead_nodes();
        }
        // Its life word, unheld until the new process holds it: an end
        // seen there is this process's.
        let bell = self.clock_bell.as_ref().and_then(|_| self.bus.doorbell(member).ok());
        if let Some(b) = &bell {
            b.reset_life();
        }
        let child = self.spawn(member, how)?;
        let watch = match (bell, &self.clock_bell) {
            (Some(b), Some(clock)) => {
                Watch::start(member, b, [Arc::clone(&self.child_exited), Arc::clone(&self.reap_due)], clock.clone())
                    .map_err(
                        |e| warn!(member = %member, "cannot watch its life word (its end is seen by SIGCHLD): {e}"),
                    )
                    .ok()
            }
            _ => None,
        };
        self.procs.push((member, Process::Child(child, watch)));
        Ok(())
    }

    /// Spawns `member`'s process and places it on its CPU.
    fn spawn(&self, member: Member, how: Start) -> Result<Child, EngineError> {
        let program = match self.python_plants.get(&member.id) {
            Some(spec) if member.role == Role::Agent => Program::python_plant(spec),
            _ => self.exe.clone(),
        };
        let mut cmd = Flags::new(self.bus.run_id(), &self.scenarios[&how.epoch], member, how, self.via())
            .command(&program, member.role);
        let child = cmd.spawn().map_err(|source| EngineError::Start { member, source })?;
        self.pin_member(member, child.id());
        Ok(child)
    }

    /// Kills `member`'s process on this host.
    pub(super) fn kill_here(&mut self, member: Member) -> Result<(), KillError> {
        let (_, p) = self.procs.iter_mut().find(|(m, _)| *m == member).ok_or(KillError::NoProcess(member))?;
        p.kill().map_err(|source| KillError::Signal { member, pid: p.id(), source })
    }

    /// A process on this host that has ended, if one has. The clock asks at
    /// every poll of a wait (2 ms), and a waitpid(2) walks the kernel's list
    /// of all this process's children: a look at every child would cost the
    /// square of their number (515 at 256 followers). So the children are
    /// looked at only after a SIGCHLD or a life word's end since the last
    /// look (and again after one is found: others may have ended too); the
    /// members started by hand, of which no signal tells, at every call.
    pub(super) fn exited_here(&mut self) -> Option<Exited> {
        let due = self.reap_due.swap(false, Ordering::SeqCst);
        let found =
            self.procs.iter_mut().filter(|(_, p)| due || matches!(p, Process::External(_))).find_map(|(m, p)| {
                p.exited().map(|(status, seen)| Exited { member: *m, pid: p.id(), status, seen, host_lost: false })
            });
        if found.is_some() {
            self.reap_due.store(true, Ordering::SeqCst);
        }
        found
    }

    /// Waits up to `grace` for the processes of `members` on this host, kills
    /// the rest, and forgets them.
    pub(super) fn reap_here(&mut self, members: &[Member], grace: Duration) {
        let (mut gone, kept): (Vec<_>, Vec<_>) =
            std::mem::take(&mut self.procs).into_iter().partition(|(m, _)| members.contains(m));
        self.procs = kept;
        reap(&mut gone, grace);
    }
}
