//! The engine of twinlayer (DESIGN.md §2–4): the lockstep clock and
//! windowed grants, supervision of the members, membership and live changes,
//! and the control server — generic over the transport the members talk over
//! and the [`Supervisor`] that runs them.
//!
//! The clock, per step k: it grants k to every member; every member answers
//! `Done{k, state}`; the clock assembles the system's state after k, records
//! it with the same [`Recorder`](twinlayer_core::sim::Recorder) as the
//! in-process sim, and grants k+1. The data path between members never
//! passes through here. A run's ending is a value, [`Ending`].
//!
//! # Layout
//!
//! - [`run`]: one run, from start-up to the members stopped.
//! - [`supervisor`]: what the clock needs of whatever runs the members.
//! - [`process`]: members as OS processes over iceoryx2 (`twinlayer run`).
//! - [`threads`]: members as threads over the in-memory bus (tests, and
//!   anyone who wants a whole system in one process).
//! - [`member`]: one member's life: its role's loop, reloads at new epochs.
//! - [`launch`]: the flags a member process is started with, written and read by one struct.
//! - [`control`]: where control requests come from (iceoryx2 or a channel).
//! - [`host`]: the host daemon, and placing members on hosts.
//! - `clock` and `live` (private): the stepping loop, faults and respawns;
//!   step boundaries, control commands and changes of the model.
//!
//! Nothing here parses a command line, draws or prints: the `twinlayer`
//! binary does that around [`run`].
//!
//! # Example
//!
//! The paper's example as a whole system in threads — the real clock and
//! the real role crates over the in-memory bus — gives the in-process sim's
//! record to the bit:
//!
//! ```
//! use std::sync::atomic::AtomicBool;
//! use twinlayer_ipc::registry::RunInfo;
//! use twinlayer_core::{record, scenario, sim};
//! use twinlayer_orchestrator::{Ending, RunOptions, threads::ThreadSupervisor};
//!
//! let paper = scenario::embedded("paper").unwrap();
//! let s = scenario::load("paper", paper.text, &Default::default()).unwrap();
//! let info = RunInfo { run: "doc".into(), folder: String::new(), scenario: s.name.clone(), pid: 0, window: 1, hosts: vec![] };
//! let never = AtomicBool::new(false);
//! let mut members = ThreadSupervisor::new();
//! let got = twinlayer_orchestrator::run(&s, &mut members, None, info, &RunOptions::default(), &never, &mut |_| {})
//!     .unwrap();
//! assert_eq!(got.ending, Ending::Completed);
//! assert_eq!(record::csv(&got.out.rows), record::csv(&sim::simulate(&s).rows));
//! ```

mod clock;
pub mod control;
pub mod cpus;
pub mod host;
pub mod launch;
mod live;
pub mod member;
pub mod process;
pub mod supervisor;
pub mod threads;

use std::time::Duration;

use twinlayer_core::breakdown::Breakdown;
use twinlayer_core::scenario::Scenario;
use twinlayer_core::sim::SimOutput;
use twinlayer_wire::msg::Member;
use twinlayer_wire::protocol::Protocol;
use twinlayer_wire::transport::BusError;

pub use clock::run;
pub use control::ControlPort;
pub use supervisor::{CpuPlacement, Exited, Hosts, Joiners, Sizing, Start, Supervisor};

/// How a run is driven.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Steps per second of wall time (`None`: as fast as possible).
    pub rate: Option<f64>,
    /// The longest a step may take before its late members are handled.
    pub step_deadline: Duration,
    /// The longest start-up (every member's hello) may take.
    pub startup_timeout: Duration,
    /// Grant window W: members may run up to W steps ahead of the record (1: strict lockstep).
    pub window: u64,
    /// What to do when a member dies or misses the step deadline.
    pub on_fault: FaultPolicy,
    /// Kill a member drawn from a seed every so many steps.
    pub chaos: Option<ChaosSpec>,
    /// Start with the clock paused before step 1 (members up, nothing
    /// computed) until a control request resumes or steps it.
    pub paused: bool,
    /// Where the record streams while the run goes (the run folder's files);
    /// one that cannot be written ends the run at once.
    pub journal: Option<twinlayer_core::sim::JournalHandle>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            rate: None,
            step_deadline: Duration::from_millis(2000),
            startup_timeout: Duration::from_secs(60),
            window: 1,
            on_fault: FaultPolicy::Respawn,
            chaos: None,
            paused: false,
            journal: None,
        }
    }
}

/// What the orchestrator does when a member dies or misses a deadline (DESIGN.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultPolicy {
    /// Start it again with a new incarnation from its state after the last
    /// recorded step; it redoes the step, and the trajectory is unchanged.
    Respawn,
    /// End the run ([`Ending::Fault`]), keeping the steps before.
    Stop,
    /// Drop the follower (its twin and agent) at the step: the topology
    /// shrinks (a new epoch, recorded, so `replay` drops it too) and the run
    /// goes on; the leader and the adversary are respawned instead.
    Drop,
}

/// `--chaos EVERY[:SEED]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChaosSpec {
    /// Kill a member every this many steps.
    pub every: u64,
    /// Which member is drawn from this seed (default: the scenario's).
    pub seed: Option<u64>,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    /// Every step was computed.
    Completed,
    /// A step broke down (the report is also in the record).
    Breakdown(Breakdown),
    /// A member could not be kept (`--on-fault stop`, a member that keeps
    /// dying at one step, a start-up that failed): why, in words.
    Fault(String),
    /// The process was told to stop (SIGINT, SIGTERM, or the caller's flag).
    Interrupted,
    /// `ctl stop`: why, in words.
    StoppedByCtl(String),
}

impl Ending {
    /// Why the run stopped before its last step, for people, when it did.
    pub fn reason(&self) -> Option<String> {
        match self {
            Self::Completed => None,
            Self::Breakdown(b) => Some(b.to_string()),
            Self::Fault(why) | Self::StoppedByCtl(why) => Some(why.clone()),
            Self::Interrupted => Some("interrupted".into()),
        }
    }
}

/// Wall-clock latencies of faults the orchestrator caused itself (`ctl kill`,
/// chaos), where the moment of death is known.
#[derive(Debug, Clone, Default)]
pub struct FaultTimes {
    /// From the kill to its detection.
    pub detection: Vec<Duration>,
    /// From the detection to the member restored and granted again.
    pub respawn: Vec<Duration>,
}

/// What a run produced.
pub struct Outcome {
    /// The record, exactly as the sim would have made it.
    pub out: SimOutput,
    /// How it ended.
    pub ending: Ending,
    /// Members that took part, the orchestrator and joiners included.
    pub members: usize,
    /// Wall time from the first member started to every member's hello.
    pub startup: Duration,
    /// Wall time of the stepping loop alone (what steps/s is measured on).
    pub stepping: Duration,
    /// Voluntary context switches (wake-ups after a blocking wait) of every
    /// member and the orchestrator during the stepping loop, where counted.
    pub wakeups: u64,
    /// Latencies of the faults the orchestrator caused (`ctl kill`, chaos).
    pub fault_times: FaultTimes,
}

/// What can stop the engine itself (as opposed to a run's [`Ending`]).
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// The transport failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// A member could not be started.
    #[error("cannot start {member}")]
    Start {
        /// Whom.
        member: Member,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// A file of the run could not be written.
    #[error("cannot write {what} to {}", path.display())]
    Write {
        /// What.
        what: &'static str,
        /// Where.
        path: std::path::PathBuf,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// Another live run uses this run id.
    #[error("run {0} is in use by live processes: choose another --out")]
    InUse(String),
    /// The grant window is not one the protocol runs.
    #[error(transparent)]
    Window(#[from] twinlayer_wire::protocol::BadWindow),
    /// A member reported a state that is not one.
    #[error("{member} sent a malformed state for step {k}: {why}")]
    MalformedState {
        /// Who.
        member: Member,
        /// For which step.
        k: u64,
        /// What is wrong with it.
        why: String,
    },
    /// A signal handler could not be installed.
    #[error("cannot install the {0} handler")]
    Signal(&'static str, #[source] std::io::Error),
    /// The host daemon's event loop could not be made.
    #[error("cannot start the host daemon's event loop")]
    Runtime(#[source] std::io::Error),
    /// The executable to start members with cannot be found.
    #[error("cannot find the twinlayer executable to start members with")]
    Executable(#[source] std::io::Error),
    /// A change of membership made the state impossible (should not happen: changes are validated).
    #[error("the state cannot follow the change of followers: {0}")]
    Rebase(Breakdown),
    /// A host named in the placement does not answer.
    #[error("host {host} ({endpoint}) cannot be reached: {why}")]
    HostUnreachable {
        /// Its name.
        host: String,
        /// Where it was looked for.
        endpoint: String,
        /// What happened.
        why: String,
    },
    /// A host daemon refused a request.
    #[error("host {host} refused to {what}: {why}")]
    HostRefused {
        /// Its name.
        host: String,
        /// What was asked.
        what: String,
        /// Why.
        why: String,
    },
    /// A wait of the orchestrator's ended in a way only members' waits do.
    #[error(transparent)]
    Wait(twinlayer_wire::mailbox::WaitError),
}

/// The bus's operation errors, each as [`EngineError::Bus`].
macro_rules! from_bus {
    ($($e:ident),+) => {$(
        impl From<twinlayer_wire::transport::$e> for EngineError {
            fn from(e: twinlayer_wire::transport::$e) -> Self {
                Self::Bus(e.into())
            }
        }
    )+};
}
from_bus!(OpenError, SendError, RecvError, CallError);

/// An error and its causes in one line (`what failed: why: …`), where an
/// error becomes text: a refusal, a daemon's reply, a member's status.
pub(crate) fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut source = e.source();
    while let Some(c) = source {
        s.push_str(": ");
        s.push_str(&c.to_string());
        source = c.source();
    }
    s
}

/// Every member of a run of `s`, the orchestrator first.
pub fn members(s: &Scenario) -> Vec<Member> {
    let mut m = vec![Member::ORCHESTRATOR, Member::LEADER, Member::ATTACKER];
    if s.twin_layer {
        m.extend(s.topology.ids().iter().map(|&id| Member::twin(id)));
    }
    m.extend(s.topology.ids().iter().map(|&id| Member::agent(id)));
    m
}

/// How many followers may join a running system beyond its scenario's.
pub const JOIN_ROOM: usize = 8;

/// The longest payload any member of `s` sends, in f64 values, with room
/// for followers that join.
pub fn max_payload(s: &Scenario) -> usize {
    let links = s.topology.max_in_degree() + 1 + JOIN_ROOM;
    payload(links, s.len() + JOIN_ROOM).max(watched_state(s, links)).max(16)
}

/// The longest payload `s` needs as it is.
pub fn payload_needed(s: &Scenario) -> usize {
    let links = s.topology.max_in_degree() + 1;
    payload(links, s.len()).max(watched_state(s, links))
}

/// The longest twin or agent state with its detector's memory (none when
/// the detectors are off), for receivers of up to `links` links.
fn watched_state(s: &Scenario, links: usize) -> usize {
    let (tl, cpl) = s.tests();
    let cpl_channels = if s.twin_layer { 1 } else { links };
    let fixed = 12;
    fixed + tl.map_or(0, |t| links * t.stride()).max(cpl.map_or(0, |t| cpl_channels * t.stride()))
}

/// A delivery holds a value and a flag per link (the leader's included); the
/// attacker's state k, dos, n and χ per follower, and its tape, which
/// [`twinlayer_wire::protocol::Protocol::room`] adds to the ports it travels.
fn payload(links: usize, followers: usize) -> usize {
    (2 * links).max(3 + followers)
}

/// The most members that send to one member other than the hubs.
fn few_senders() -> usize {
    use twinlayer_wire::msg::Role;
    [Role::Leader, Role::Twin, Role::Agent].into_iter().filter_map(Protocol::senders_to).max().unwrap_or(0)
}

/// How the transport of a run of `s` under `protocol` is sized.
pub fn sizing(s: &Scenario, protocol: &Protocol) -> Sizing {
    let members = members(s).len();
    Sizing {
        // Room for respawned and joining members: a dead incarnation holds
        // its slots until it is cleaned up.
        senders: members + 32,
        // Each of the few senders to another inbox (Protocol::senders_to)
        // as a live process, a dead one not cleaned yet, and this host's
        // gateway standing in for it on another host; and room for others
        // (a monitor's probe, a conformance test's).
        few_senders: 3 * few_senders() + 8,
        nodes: members + 64,
        max_len: max_payload(s),
        // What 12 → 17 MB of /dev/shm at N = 64 buys: see the protocol.
        buffer: protocol.inbox_buffer(members),
    }
}
