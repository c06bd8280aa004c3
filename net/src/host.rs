//! The host daemon's protocol (DESIGN.md §9): what an orchestrator asks of
//! `twinlayer host` over Zenoh, and what the daemon tells it. Requests are
//! Zenoh queries on [`request_key`]; a member's end is published on
//! [`exits_key`]; the daemon holds a liveliness token on [`alive_key`] while
//! it runs, and the orchestrator one on [`orchestrator_key`]. Encoded by [`twinlayer_wire::control::codec`], versioned like `ctl`'s.

use serde::{Deserialize, Serialize};

/// The key the daemon of host `host` answers requests on.
pub fn request_key(host: &str) -> String {
    format!("twinlayer/host/{host}/request")
}

/// The key the daemon of host `host` publishes its members' ends on.
pub fn exits_key(host: &str) -> String {
    format!("twinlayer/host/{host}/exited")
}

/// The liveliness token of the daemon of host `host`.
pub fn alive_key(host: &str) -> String {
    format!("twinlayer/host/{host}/alive")
}

/// The liveliness token an orchestrator placing members on hosts holds for
/// run `key` (its namespace key, [`twinlayer_ipc::RunBus::key`]): when it goes
/// (the orchestrator ended, died, or was cut off), daemons stop the run's
/// members.
pub fn orchestrator_key(key: &str) -> String {
    format!("twinlayer/run/{key}/orchestrator")
}

/// What an orchestrator asks of a host daemon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum HostRequest {
    /// Are you there? (Answered with the daemon's name.)
    Ping,
    /// Keep the scenario of `epoch` where members of `run` load it.
    Publish {
        /// The run id.
        run: String,
        /// The epoch.
        epoch: u64,
        /// The resolved scenario.
        scenario: String,
    },
    /// Make run `run` ready here: create the iceoryx2 services of its
    /// members (sized as given) and start the host's gateway, a client of
    /// the orchestrator's router at `router`. Every member runs elsewhere
    /// until started here.
    Open {
        /// The run id.
        run: String,
        /// The orchestrator's router, as this host reaches it.
        router: String,
        /// The run's members.
        members: Vec<String>,
        /// Senders the clock's and the adversary's inboxes accept at once.
        senders: usize,
        /// Senders any other inbox accepts at once.
        few_senders: usize,
        /// Nodes that may open a service at once.
        nodes: usize,
        /// Longest payload, in f64 values.
        max_len: usize,
        /// Messages buffered per sender and receiver.
        buffer: usize,
    },
    /// Members that join run `run` (on whichever host): their services here,
    /// and the gateway's way to them.
    Prepare {
        /// The run id.
        run: String,
        /// Who.
        members: Vec<String>,
    },
    /// `member` of `run` runs on another host now, as `incarnation`;
    /// answered once its inbox there is known here (what is sent to it
    /// before would be lost).
    Route {
        /// The run id.
        run: String,
        /// Who.
        member: String,
        /// Its incarnation.
        incarnation: u32,
    },
    /// Start a member (its scenario published before).
    Start {
        /// The run id.
        run: String,
        /// `twin-3`, `leader`, ….
        member: String,
        /// Its incarnation.
        incarnation: u32,
        /// The epoch it starts in.
        epoch: u64,
        /// The run's grant window.
        window: u64,
    },
    /// Kill a member (SIGKILL).
    Kill {
        /// The run id.
        run: String,
        /// Whom.
        member: String,
    },
    /// Stop every member of `run` and free what they left.
    StopRun {
        /// The run id.
        run: String,
    },
}

/// The daemon's answer: a value (a pid for `Start`, the daemon's name for
/// `Ping`), or why it could not.
pub type HostReply = Result<HostAnswer, HostRefusal>;

/// Why a daemon could not do what it was asked, in its own words: the reason
/// is made on the daemon's host and crosses to the orchestrator's as text
/// (encoded as a string, as it always was), where it is told, not matched.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
#[error("{0}")]
pub struct HostRefusal(pub String);

impl From<String> for HostRefusal {
    fn from(why: String) -> Self {
        Self(why)
    }
}

impl From<crate::gateway::GatewayError> for HostRefusal {
    fn from(e: crate::gateway::GatewayError) -> Self {
        Self(e.to_string())
    }
}

impl From<twinlayer_wire::msg::ParseMemberError> for HostRefusal {
    fn from(e: twinlayer_wire::msg::ParseMemberError) -> Self {
        Self(e.to_string())
    }
}

/// What a request got.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum HostAnswer {
    /// Done.
    Done,
    /// The daemon's name (`Ping`).
    Name(String),
    /// The started member's pid (`Start`).
    Pid(u32),
}

/// A member of a run that ended on the daemon's host.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostExit {
    /// The run id.
    pub run: String,
    /// Who.
    pub member: String,
    /// Its incarnation.
    pub incarnation: u32,
    /// Its pid.
    pub pid: u32,
    /// How it ended.
    pub status: String,
}

#[cfg(test)]
mod tests {
    use super::*;
    use twinlayer_wire::control::codec::{decode, encode};

    /// Guards the daemon's replies against a change of their bytes: a refusal
    /// is encoded as the string it was before it had a type, so a daemon and
    /// an orchestrator of either side of that change understand each other.
    #[test]
    fn a_refusal_is_encoded_as_its_text() {
        let refused: HostReply = Err(HostRefusal("run r is not open here".to_owned()));
        let text: Result<HostAnswer, String> = Err("run r is not open here".to_owned());
        assert_eq!(encode(&refused), encode(&text));
        assert_eq!(decode::<HostReply>(&encode(&text)).unwrap(), refused);
    }
}
