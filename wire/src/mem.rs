//! An in-memory bus: every inbox a channel. For tests that run a whole system
//! in threads, and for the transport conformance suite.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::msg::{Header, Kind, Member, Message};
use crate::protocol::Ring;
use crate::transport::{Endpoint, OpenError, RecvError, SendError};

/// Every member's inbox: `None` while no endpoint receives it (not started
/// yet, or its thread gone) — what is sent then is lost, as a message to a
/// process that is not there is.
type Inboxes = Arc<Mutex<HashMap<Member, Option<Sender<(Header, Vec<f64>)>>>>>;

/// A bus in memory; [`MemBus::endpoint`] adds a member.
#[derive(Clone, Default)]
pub struct MemBus {
    inboxes: Inboxes,
}

/// One member's end of a [`MemBus`].
pub struct MemEndpoint {
    me: Member,
    incarnation: u32,
    inboxes: Inboxes,
    inbox: Receiver<(Header, Vec<f64>)>,
    malformed: u64,
    epoch: u64,
    killed: Option<Arc<AtomicBool>>,
}

impl MemBus {
    /// A new, empty bus.
    pub fn new() -> Self {
        Self::default()
    }

    /// Makes inboxes for `members` that have none, as the orchestrator creates
    /// a run's services: a member may send to them before they start.
    pub fn register(&self, members: &[Member]) {
        let mut inboxes = self.inboxes.lock().expect("bus lock");
        for &m in members {
            inboxes.entry(m).or_insert(None);
        }
    }

    /// Adds (or replaces) `me`'s inbox and returns its endpoint.
    pub fn endpoint(&self, me: Member, incarnation: u32) -> MemEndpoint {
        let (tx, rx) = mpsc::channel();
        self.inboxes.lock().expect("bus lock").insert(me, Some(tx));
        MemEndpoint { me, incarnation, inboxes: self.inboxes.clone(), inbox: rx, malformed: 0, epoch: 0, killed: None }
    }

    /// Puts a raw header and payload into `to`'s inbox, as a misbehaving
    /// sender could (tests of malformed input).
    pub fn inject(&self, to: Member, header: Header, payload: Vec<f64>) {
        if let Some(Some(tx)) = self.inboxes.lock().expect("bus lock").get(&to) {
            let _ = tx.send((header, payload));
        }
    }
}

impl MemEndpoint {
    /// Makes the endpoint dead once `killed` is raised, as a process is after
    /// SIGKILL: from then on it sends and receives nothing (every call fails).
    /// The thread supervisor kills members this way.
    pub fn killed_by(mut self, killed: Arc<AtomicBool>) -> Self {
        self.killed = Some(killed);
        self
    }

    fn is_killed(&self) -> bool {
        self.killed.as_ref().is_some_and(|k| k.load(Ordering::Acquire))
    }
}

impl Endpoint for MemEndpoint {
    fn me(&self) -> Member {
        self.me
    }

    fn send_as(&mut self, _ring: Ring, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        if self.is_killed() {
            return Err(SendError::Killed { kind, to });
        }
        let tx = self.inboxes.lock().expect("bus lock").get(&to).cloned().ok_or(OpenError::NoSuchMember(to))?;
        let header = Header::new(kind, self.me, self.incarnation, k, self.epoch);
        // Nobody receiving (not started, or gone): lost, as over iceoryx2.
        if let Some(tx) = tx {
            let _ = tx.send((header, payload.to_vec()));
        }
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, RecvError> {
        loop {
            if self.is_killed() {
                return Err(RecvError::Killed);
            }
            match self.inbox.recv_timeout(timeout) {
                Ok((h, p)) => match h.message(&p) {
                    Ok(m) => return Ok(Some(m)),
                    Err(e) => {
                        self.malformed += 1;
                        tracing::warn!(member = %self.me, "skipped: {e}");
                    }
                },
                Err(RecvTimeoutError::Timeout) => return Ok(None),
                Err(RecvTimeoutError::Disconnected) => return Err(RecvError::Closed),
            }
        }
    }

    fn malformed(&self) -> u64 {
        self.malformed
    }

    fn set_epoch(&mut self, epoch: u64) {
        self.epoch = epoch;
    }
}
