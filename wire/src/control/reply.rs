//! Orchestrator → client: the answer to a request, or why it was refused.

use serde::{Deserialize, Serialize};

/// A command's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Answer {
    /// For [`Command::Status`](super::Command::Status) (boxed: it is most
    /// of the size of every reply otherwise).
    Status(Box<Status>),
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
pub type Reply = Result<Answer, Refusal>;

/// Why a command was refused. Nothing changed; the text says what to do.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
pub enum Refusal {
    /// The request's bytes are not a message of this protocol.
    #[error("{0}")]
    Malformed(String),
    /// The command names no member of the run.
    #[error("no member {member} in this run (members: {members})")]
    NoSuchMember {
        /// What was named.
        member: String,
        /// The run's members.
        members: String,
    },
    /// Not a member's name at all.
    #[error("{0}")]
    BadMember(String),
    /// The member could not be killed.
    #[error("cannot kill {member} (pid {pid}): {why}")]
    CannotKill {
        /// Whom.
        member: String,
        /// Its process.
        pid: u32,
        /// What the system said.
        why: String,
    },
    /// A number out of its range (`step 0`, a rate that is none).
    #[error("{0}")]
    OutOfRange(String),
    /// The change does not apply to the scenario in force (validated like a file).
    #[error("{0}")]
    Change(String),
    /// Beyond what the run's services were sized for.
    #[error("{0}")]
    NoRoom(String),
    /// A hand-started process that cannot join.
    #[error("{0}")]
    Join(String),
    /// No such host among the run's.
    #[error("{0}")]
    NoHost(String),
    /// This engine cannot do it (a member it did not start, say).
    #[error("{0}")]
    Unsupported(String),
    /// The run is stopping (`ctl stop` came first): nothing more takes effect.
    #[error("{0}")]
    Stopping(String),
}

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
    /// The detectors' alarms up (raised and not cleared), oldest first, in
    /// words with their step: `chi2 on 0->1 (TL) since 400`. Absent from
    /// the JSON of a build before detectors: none.
    #[serde(default)]
    pub alarms: Vec<String>,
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
    /// The other host it runs on (`None`: the orchestrator's).
    pub host: Option<String>,
}
