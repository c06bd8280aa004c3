//! What the clock needs of whatever runs the members: start one with its
//! scenario, kill it, tell when one has ended (DESIGN.md §2, §4). Two
//! implementations: OS processes over iceoryx2 ([`crate::process`]) and
//! threads over the in-memory bus ([`crate::threads`]). The clock itself never
//! knows which.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use twinlayer_core::scenario::Scenario;
use twinlayer_wire::msg::Member;
use twinlayer_wire::transport::Endpoint;

use crate::EngineError;

/// How the transport of a run is sized: for its members, plus room for
/// respawned and joining ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sizing {
    /// Senders an inbox accepts at once.
    pub senders: usize,
    /// Nodes (processes) that may hold a service at once.
    pub nodes: usize,
    /// Longest payload, in f64 values.
    pub max_len: usize,
    /// Messages buffered per sender and receiver.
    pub buffer: usize,
}

/// How a member is started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Start {
    /// Its incarnation: 0 at first, one more per respawn.
    pub incarnation: u32,
    /// The epoch whose scenario it loads ([`Supervisor::publish`]).
    pub epoch: u64,
    /// The grant window W of the run.
    pub window: u64,
}

/// A member that ended without being asked to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exited {
    /// Who.
    pub member: Member,
    /// Its process id (a thread's number in [`crate::threads`]).
    pub pid: u32,
    /// How it ended, in words (`signal: 9 (SIGKILL)`, `returned an error: …`).
    pub status: String,
    /// When its end was seen, if earlier than now: a process's life word
    /// tells of its end before the kernel has torn it down and reports its
    /// status (see `twinlayer_ipc::doorbell`).
    pub seen: Option<std::time::Instant>,
}

/// A host given up on: its members run elsewhere from now on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostLoss {
    /// The host.
    pub host: String,
    /// How it was noticed.
    pub why: String,
    /// Its members that were running on it.
    pub members: Vec<Member>,
}

/// Runs the members of one system.
pub trait Supervisor {
    /// The transport the members and the clock talk over.
    type Endpoint: Endpoint;

    /// Creates the run's transport for `members` (the orchestrator among
    /// them), sized by `sizing`, and returns the orchestrator's endpoint.
    fn open(&mut self, members: &[Member], sizing: Sizing) -> Result<Self::Endpoint, EngineError>;

    /// Makes the transport ready for members that join later.
    fn prepare(&mut self, members: &[Member]) -> Result<(), EngineError>;

    /// Keeps `scenario` where members started for (or reloading into)
    /// `epoch` find it. Epoch 0 is the run's own scenario.
    fn publish(&mut self, epoch: u64, scenario: &Scenario) -> Result<(), EngineError>;

    /// Starts `member` (its incarnation `how.incarnation`).
    fn start(&mut self, member: Member, how: Start) -> Result<(), EngineError>;

    /// The other host `member` runs on (`None`: this one).
    fn host(&self, _member: Member) -> Option<String> {
        None
    }

    /// Runs `member` on host `host` when it starts; an unknown host is refused.
    fn place(&mut self, _member: Member, host: &str) -> Result<(), String> {
        Err(format!("no host {host}: this run has no other hosts (run --hosts)"))
    }

    /// The hosts lost since last asked (each reported once); a supervisor
    /// of one host loses none.
    fn lost_hosts(&mut self) -> Vec<HostLoss> {
        Vec::new()
    }

    /// Kills `member` at once, as SIGKILL does: it computes and sends nothing more.
    fn kill(&mut self, member: Member) -> Result<(), String>;

    /// A member that has ended since it was started, if one has; each end is
    /// reported once.
    fn exited(&mut self) -> Option<Exited>;

    /// Waits up to `grace` for `members` (already told to stop) to end, kills
    /// the rest, and forgets them.
    fn reap(&mut self, members: &[Member], grace: Duration);

    /// The process id (or thread number) of `member`, for `ctl status`.
    fn pid(&self, member: Member) -> Option<u32>;

    /// A flag raised when a member ends, so that a wait notices at once.
    fn alarm(&self) -> Option<Arc<AtomicBool>> {
        None
    }

    /// Frees what ended members (or killed clients) left in the transport.
    fn clean(&mut self) {}

    /// Voluntary context switches (wake-ups) of every member and the
    /// orchestrator so far, where the platform counts them.
    fn wakeups(&self) -> u64 {
        0
    }

    /// How many placements of its processes on the CPUs the supervisor
    /// would have the clock try (`run --cpus auto`): 1 (the default) for
    /// none to try. The first is in force at the start.
    fn cpu_placements(&self) -> usize {
        1
    }

    /// Moves the processes to placement `i` (of [`Supervisor::cpu_placements`]).
    fn use_cpus(&mut self, i: usize) {
        let _ = i;
    }

    /// The clock tried every placement for as many steps and keeps `i`;
    /// `rates` are the steps/s each made.
    fn kept_cpus(&mut self, i: usize, rates: &[f64]) {
        let _ = (i, rates);
    }

    /// Takes over `member`, started by hand as process `pid`, to watch it.
    fn adopt(&mut self, member: Member, pid: u32) -> Result<(), String> {
        let _ = (member, pid);
        Err("this engine runs no hand-started processes".into())
    }

    /// Whether `member` runs in a process started by hand.
    fn is_external(&self, member: Member) -> bool {
        let _ = member;
        false
    }

    /// Whether `pid` is a hand-started `twinlayer ROLE --join` process of this
    /// user that is still alive.
    fn joiner_alive(&self, member: Member, pid: u32) -> Result<(), String> {
        let _ = (member, pid);
        Err("this engine runs no hand-started processes".into())
    }
}
