//! The interface every role talks through, so the same role code runs over
//! iceoryx2 between processes and over memory between threads in tests.

use std::time::Duration;

use crate::msg::{Kind, Member, Message};

/// What can go wrong on the wire.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// A service of the run could not be created or opened.
    #[error("cannot open {what} of {member}: {detail}")]
    Open {
        /// Which service.
        what: &'static str,
        /// Whose.
        member: Member,
        /// The transport's own error.
        detail: String,
    },
    /// Sending failed.
    #[error("cannot send {kind:?} to {to}: {detail}")]
    Send {
        /// What.
        kind: Kind,
        /// To whom.
        to: Member,
        /// The transport's own error.
        detail: String,
    },
    /// Receiving or waiting failed.
    #[error("cannot receive: {0}")]
    Receive(String),
    /// The peer is not part of this run (no such inbox).
    #[error("{0} has no inbox in this run")]
    NoSuchMember(Member),
    /// A node that is not a member's could not be created.
    #[error("cannot create node {name}: {detail}")]
    Node {
        /// The node's name.
        name: String,
        /// The transport's own error.
        detail: String,
    },
    /// The control service, or a port of it, could not be created, opened
    /// or used.
    #[error("control {what}: {detail}")]
    Control {
        /// What failed.
        what: &'static str,
        /// The transport's own error.
        detail: String,
    },
    /// Nobody serves the run's control service: the run is not running (or
    /// its orchestrator has gone).
    #[error("the run is not running (no control server)")]
    NotRunning,
    /// The control server did not reply in time.
    #[error("no reply from the control server within {0:?}")]
    Timeout(Duration),
    /// A control request is longer than the transport carries.
    #[error("control request of {len} bytes exceeds the maximum of {max}")]
    TooLarge {
        /// The request's length, in bytes.
        len: usize,
        /// The longest request, in bytes.
        max: usize,
    },
}

/// One process's end of the run's bus.
pub trait Endpoint {
    /// Who this endpoint is.
    fn me(&self) -> Member;

    /// Sends a message of `kind` for step `k` to `to`'s inbox and rings its bell.
    fn send(&mut self, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), BusError>;

    /// Sends without ringing: for a message that is causally before another
    /// one that rings the same receiver (or whose receiver is woken by it), so
    /// that the receiver finds it when it wakes for the other. Saves a
    /// wake-up, the dominant cost of a step (DESIGN.md §8).
    fn send_quiet(&mut self, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), BusError> {
        self.send(to, kind, k, payload)
    }

    /// The next message in the inbox, waiting up to `timeout` for one.
    /// Malformed messages are logged, counted and skipped.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, BusError>;

    /// Messages skipped as malformed so far.
    fn malformed(&self) -> u64;

    /// Stamps messages sent from now on with `epoch`.
    fn set_epoch(&mut self, epoch: u64);
}
