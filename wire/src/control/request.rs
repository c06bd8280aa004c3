//! Client → orchestrator: what `twinlayer ctl` (or a joining process) asks.

use serde::{Deserialize, Serialize};
use twinlayer_core::live::Change;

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
    /// Run follower `follower`'s twin and agent on host `host` when they
    /// start (`ctl add follower --host`, sent before the change).
    Place {
        /// The follower id.
        follower: u32,
        /// A host of the run's hosts file.
        host: String,
    },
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
        /// Its plant is this Python function (`FILE[:FUNCTION]`, the file's
        /// path absolute) in place of `plant`, which the record keeps: a
        /// respawn starts it as the Python package's member again.
        #[serde(default)]
        python_plant: Option<String>,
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
            Self::Place { follower, host } => write!(f, "place follower {follower} on host {host}"),
        }
    }
}
