//! The control plane (DESIGN.md §4): the commands `twinlayer ctl` sends a
//! running orchestrator and the replies it gets, over iceoryx2
//! request-response ([`twinlayer_bus::control`]). Every command takes effect
//! at a step boundary and its reply names that step.
//!
//! The messages are versioned: a request or reply starts with the protocol
//! version, and either end refuses one it does not speak, with both versions
//! in the message. [`codec`] is the only module that knows the encoding.

pub mod codec;

use serde::{Deserialize, Serialize};
use twinlayer_core::live::Change;

/// The protocol version this build speaks.
pub const VERSION: u16 = 1;

/// What `ctl` asks of a running orchestrator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Command {
    /// The run's members, step, rate and attacks.
    Status,
    /// Stop granting steps at the next boundary.
    Pause,
    /// Go on after `Pause`.
    Resume,
    /// Compute this many steps, then pause.
    Step {
        /// How many.
        steps: u64,
    },
    /// Pace the run at this many steps per second (`None`: as fast as it goes).
    Rate {
        /// Steps per second.
        hz: Option<f64>,
    },
    /// End the run at the next boundary; the record so far is written.
    Stop,
    /// Kill a member's process (SIGKILL); the fault policy then handles it.
    Kill {
        /// `leader`, `attacker`, `twin-3`, `agent-3`.
        member: String,
    },
    /// Change the model from the next step not yet granted on.
    Change(Change),
    /// A process started by hand asks to join (`twinlayer twin|agent --join`).
    Join(Join),
}

/// A hand-started twin or agent announcing itself. A follower is admitted,
/// at the next boundary, once its twin and its agent have both announced
/// themselves (its agent alone without the twin layer).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Join {
    /// `twin-5` or `agent-5`.
    pub member: String,
    /// Its process id, by which the orchestrator watches it.
    pub pid: u32,
    /// What it brings.
    pub part: JoinPart,
}

/// What a joining process knows of its follower.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum JoinPart {
    /// The twin: its model, whom it hears, its ỹ when it joins.
    Twin {
        /// f̃(y, u, k).
        model: String,
        /// The followers it hears.
        hears: Vec<u32>,
        /// Whether it hears the leader.
        pinned: bool,
        /// ỹ when it joins.
        y0: f64,
    },
    /// The agent: its plant and its y when it joins (and, without the twin
    /// layer, whom it hears).
    Agent {
        /// f(y, u, k).
        plant: String,
        /// y when it joins.
        y0: f64,
        /// The followers it hears (single-layer runs).
        hears: Vec<u32>,
        /// Whether it hears the leader (single-layer runs).
        pinned: bool,
    },
}

impl std::fmt::Display for Command {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Status => write!(f, "status"),
            Self::Pause => write!(f, "pause"),
            Self::Resume => write!(f, "resume"),
            Self::Step { steps } => write!(f, "step {steps}"),
            Self::Rate { hz: Some(hz) } => write!(f, "rate {hz}"),
            Self::Rate { hz: None } => write!(f, "rate max"),
            Self::Stop => write!(f, "stop"),
            Self::Kill { member } => write!(f, "kill {member}"),
            Self::Change(c) => write!(f, "{c}"),
            Self::Join(j) => write!(f, "join {} (pid {})", j.member, j.pid),
        }
    }
}

/// A command's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Answer {
    /// For [`Command::Status`].
    Status(Status),
    /// Any other command: accepted, and takes effect at `step`.
    Accepted {
        /// The step boundary it takes (or took) effect at: before step `step` is computed.
        step: u64,
        /// What it does, in words.
        effect: String,
        /// What it breaks of the paper's assumptions.
        warnings: Vec<String>,
    },
}

/// A reply: the answer, or why the command was refused (nothing changed).
pub type Reply = Result<Answer, String>;

/// A running system as `ctl status` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// The run id.
    pub run: String,
    /// The run folder.
    pub folder: String,
    /// The scenario's name.
    pub scenario: String,
    /// The orchestrator's process id.
    pub pid: u32,
    /// The last step recorded.
    pub step: u64,
    /// The scenario's last step.
    pub steps: u64,
    /// Whether the clock is paused.
    pub paused: bool,
    /// The pace in steps per second (`None`: as fast as it goes).
    pub rate: Option<f64>,
    /// Steps per second over the last second of wall time.
    pub measured_rate: f64,
    /// The grant window W.
    pub window: u64,
    /// The model's version: 0 at start, one more per change.
    pub epoch: u64,
    /// Every member.
    pub members: Vec<MemberStatus>,
    /// The attacks in force at the next step, in words.
    pub attacks: Vec<String>,
    /// Changes accepted that take effect later, in words with their step.
    pub pending: Vec<String>,
    /// The last events, as `step: text`.
    pub events: Vec<String>,
    /// The last steps' tracking errors: (k, max over followers of |ẽ|, of |e|).
    pub errors: Vec<(u64, f64, f64)>,
}

/// One member of a running system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MemberStatus {
    /// `leader`, `twin-3`, ….
    pub member: String,
    /// Its process id.
    pub pid: u32,
    /// Its incarnation (respawns so far).
    pub incarnation: u32,
    /// The last step it reported done.
    pub last_step: u64,
}
