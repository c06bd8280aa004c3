//! The interface every role talks through, so the same role code runs over
//! iceoryx2 between processes and over memory between threads in tests.

use std::time::Duration;

use crate::msg::{Kind, Member, Message};
use crate::protocol::Ring;

/// The transport's own error, kept as the source of ours.
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Boxes a transport's error as a [`Cause`].
pub fn cause(e: impl std::error::Error + Send + Sync + 'static) -> Cause {
    Box::new(e)
}

/// Opening a run's namespace, a node, or a member's services failed.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The peer is not part of this run (no such inbox).
    #[error("{0} has no inbox in this run")]
    NoSuchMember(Member),
    /// A service or port of a member could not be created or opened.
    #[error("cannot open the {what} of {member}")]
    Service {
        /// Which service or port (`inbox`, `bell`, `subscriber`, …).
        what: &'static str,
        /// Whose.
        member: Member,
        /// The transport's error.
        #[source]
        source: Cause,
    },
    /// Every port of one kind of a member's inbox or bell is taken: by
    /// processes that ended and are still registered (dead, not cleaned
    /// yet), or by more senders than the run was sized for.
    #[error(
        "the {what}s of {member}'s inbox are all taken ({limit}): by processes that ended and are still registered, or by more senders than the run was sized for"
    )]
    Taken {
        /// `subscriber` or `listener` (the member's own), `publisher` or
        /// `notifier` (a sender's).
        what: &'static str,
        /// Whose.
        member: Member,
        /// How many the service takes.
        limit: usize,
    },
    /// A node could not be created.
    #[error("cannot create node {name}")]
    Node {
        /// The node's name.
        name: String,
        /// The transport's error.
        #[source]
        source: Cause,
    },
    /// The run's namespace (prefix, root folder) could not be set up.
    #[error("cannot set up the namespace {key}")]
    Namespace {
        /// The namespace's key.
        key: String,
        /// The transport's error.
        #[source]
        source: Cause,
    },
}

/// Sending a message failed.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    /// The ports to the receiver could not be opened.
    #[error(transparent)]
    Connect(#[from] OpenError),
    /// The transport refused the message.
    #[error("cannot send {kind:?} to {to}")]
    Failed {
        /// What.
        kind: Kind,
        /// To whom.
        to: Member,
        /// The transport's error.
        #[source]
        source: Cause,
    },
    /// The sender was killed (threads: its endpoint is dead).
    #[error("cannot send {kind:?} to {to}: the sender was killed")]
    Killed {
        /// What.
        kind: Kind,
        /// To whom.
        to: Member,
    },
}

/// Receiving or waiting failed.
#[derive(Debug, thiserror::Error)]
pub enum RecvError {
    /// The transport failed.
    #[error("cannot receive")]
    Failed(#[source] Cause),
    /// The bus is gone (the in-memory bus was dropped).
    #[error("cannot receive: the bus is gone")]
    Closed,
    /// The receiver was killed (threads: its endpoint is dead).
    #[error("cannot receive: the receiver was killed")]
    Killed,
}

/// A control call (or serving one) failed.
#[derive(Debug, thiserror::Error)]
pub enum CallError {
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
    /// The control service has as many clients as it takes.
    #[error("{0} clients are attached already (killed ones count until the orchestrator cleans dead nodes)")]
    TooManyClients(usize),
    /// The run's control service is served already.
    #[error(
        "the control service exists already: another orchestrator serves this run, or a ctl process still holds \
         the service of an earlier one"
    )]
    AlreadyServed,
    /// The control service, or a port of it, could not be created, opened or used.
    #[error("control {what} failed")]
    Service {
        /// What failed.
        what: &'static str,
        /// The transport's error.
        #[source]
        source: Cause,
    },
}

/// What can go wrong on the wire: one of the operations' errors.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// Opening failed.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// Sending failed.
    #[error(transparent)]
    Send(#[from] SendError),
    /// Receiving failed.
    #[error(transparent)]
    Receive(#[from] RecvError),
    /// A control call failed.
    #[error(transparent)]
    Control(#[from] CallError),
}

/// What [`Endpoint::expect`] is given for no counted message awaited: more
/// than a wait ever sees (the counts wrap at 2³², compared as signed), so
/// that none of them rings until the next `expect`.
pub const NONE_AWAITED: usize = i32::MAX as usize;

/// One process's end of the run's bus.
pub trait Endpoint {
    /// Who this endpoint is.
    fn me(&self) -> Member;

    /// Sends a message of `kind` for step `k` to `to`'s inbox, ringing
    /// its receiver as `ring` says ([`crate::protocol`] decides which).
    /// [`Ring::Quiet`] saves a wake-up, the dominant cost of a step
    /// (DESIGN.md §8); a transport without quiet or counted sends rings
    /// every one.
    fn send_as(&mut self, ring: Ring, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError>;

    /// Sends a message that rings its receiver at once.
    fn send(&mut self, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        self.send_as(Ring::Now, to, kind, k, payload)
    }

    /// This endpoint awaits `n` more counted messages ([`Ring::Counted`]):
    /// its waits may sleep until the last of them (or any message that
    /// rings) arrives. 0, the default, wakes it for each;
    /// [`NONE_AWAITED`], for none.
    fn expect(&mut self, n: usize) {
        let _ = n;
    }

    /// The next message in the inbox, waiting up to `timeout` for one.
    /// Malformed messages are logged, counted and skipped.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, RecvError>;

    /// Messages skipped as malformed so far.
    fn malformed(&self) -> u64;

    /// Stamps messages sent from now on with `epoch`.
    fn set_epoch(&mut self, epoch: u64);

    /// `member` is now its incarnation `incarnation`: messages to it go to
    /// that incarnation from now on. (A transport whose inbox is per member,
    /// not per incarnation, does nothing: the receiver fences.)
    fn fence(&mut self, member: Member, incarnation: u32) {
        let _ = (member, incarnation);
    }
}
