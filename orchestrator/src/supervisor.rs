//! What the clock needs of whatever runs the members: start one with its
//! scenario, kill it, tell when one has ended (DESIGN.md §2, §4). Two
//! implementations: OS processes over iceoryx2 ([`crate::process`]) and
//! threads over the in-memory bus ([`crate::threads`]). The clock itself never
//! knows which.
//!
//! [`Supervisor`] is what every supervisor does. What only some can do is a
//! capability of its own, which a supervisor offers through an accessor
//! (`None` by default): members on other hosts ([`Hosts`]), its processes
//! placed on this host's CPUs ([`CpuPlacement`]), processes started by hand
//! that join ([`Joiners`]). The clock asks for the capability where it
//! needs it, and does without when there is none.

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
    /// Senders the clock's and the adversary's inboxes accept at once.
    pub senders: usize,
    /// Senders any other member's inbox accepts at once.
    pub few_senders: usize,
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
    /// It ended with its host, which was lost ([`Hosts::lost_hosts`]): its
    /// end was not seen but presumed.
    pub host_lost: bool,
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

    /// Kills `member` at once, as SIGKILL does: it computes and sends nothing more.
    fn kill(&mut self, member: Member) -> Result<(), KillError>;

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

    /// Its members on other hosts, if it places members on hosts.
    fn hosts(&mut self) -> Option<&mut dyn Hosts> {
        None
    }

    /// Its processes on this host's CPUs, if it places them there.
    fn cpus(&mut self) -> Option<&mut dyn CpuPlacement> {
        None
    }

    /// Processes started by hand that join, if it can watch them.
    fn joiners(&mut self) -> Option<&mut dyn Joiners> {
        None
    }
}

/// A supervisor that runs members on other hosts (`run --hosts`).
pub trait Hosts {
    /// The other host `member` runs on (`None`: this one).
    fn host(&self, member: Member) -> Option<String>;

    /// Runs `member` on host `host` when it starts; an unknown host is refused.
    fn place(&mut self, member: Member, host: &str) -> Result<(), PlaceError>;

    /// The hosts lost since last asked (each reported once).
    fn lost_hosts(&mut self) -> Vec<HostLoss>;
}

/// A supervisor whose processes are placed on this host's CPUs, with
/// placements for the clock to time (`run --cpus auto`).
pub trait CpuPlacement {
    /// How many placements of its processes on the CPUs the clock is to
    /// try: 1 for none to try. The first is in force at the start.
    fn placements(&self) -> usize;

    /// Moves the processes to placement `i` (of [`CpuPlacement::placements`]).
    fn use_placement(&mut self, i: usize);

    /// The clock tried every placement for as many steps and keeps `i`;
    /// `rates` are the steps/s each made.
    fn keep_placement(&mut self, i: usize, rates: &[f64]);

    /// Voluntary context switches (wake-ups) of every member and the
    /// orchestrator so far, where the platform counts them.
    fn wakeups(&self) -> u64;
}

/// A supervisor that watches processes started by hand (`twinlayer ROLE
/// --join`) once they are admitted.
pub trait Joiners {
    /// Takes over `member`, started by hand as process `pid`, to watch it.
    fn adopt(&mut self, member: Member, pid: u32) -> Result<(), JoinerError>;

    /// Whether `member` runs in a process started by hand.
    fn is_external(&self, member: Member) -> bool;

    /// Whether `pid` is a hand-started `twinlayer ROLE --join` process of this
    /// user that is still alive.
    fn joiner_alive(&self, member: Member, pid: u32) -> Result<(), JoinerError>;

    /// Follower `id`'s agent, joined with its plant in Python (`spec`), is
    /// started that way when it is started again.
    fn python_plant(&mut self, id: u32, spec: String);
}

/// Why a member could not be killed.
#[derive(Debug, thiserror::Error)]
pub enum KillError {
    /// No process of the member's runs here (it was never started, or reaped).
    #[error("{0} has no process")]
    NoProcess(Member),
    /// No thread of the member's runs (it was never started, or reaped).
    #[error("{0} has no thread")]
    NoThread(Member),
    /// The system refused the signal.
    #[error("cannot kill {member} (pid {pid})")]
    Signal {
        /// Whom.
        member: Member,
        /// Its process.
        pid: u32,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// The daemon of the host it runs on did not kill it.
    #[error(transparent)]
    Host(Box<EngineError>),
}

/// Why a member cannot be placed on a host.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlaceError {
    /// The run has no hosts but the orchestrator's.
    #[error("no host {host}: this run has no other hosts (run --hosts)")]
    NoHosts {
        /// The host asked for.
        host: String,
    },
    /// The host is not one of the run's (or it was lost).
    #[error("no host {host} among this run's: {}", hosts.join(", "))]
    Unknown {
        /// The host asked for.
        host: String,
        /// The run's hosts, not lost.
        hosts: Vec<String>,
    },
}

/// Why a hand-started process cannot join, or be watched.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum JoinerError {
    /// The supervisor runs no processes started by hand (threads, say).
    #[error("this engine runs no hand-started processes")]
    Unsupported,
    /// The pid is not (or no longer) a live `twinlayer ROLE --join` process of this role.
    #[error("pid {pid} is not a `twinlayer {role} --join` process")]
    NotAJoiner {
        /// The pid it announced.
        pid: u32,
        /// The role it announced itself as (`twin`, `agent`).
        role: &'static str,
    },
}
