//! An in-memory bus: every inbox a channel. For tests that run a whole system
//! in threads, and for the transport conformance suite.

use std::collections::HashMap;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::msg::{Header, Kind, Member, Message};
use crate::transport::{BusError, Endpoint};

type Inboxes = Arc<Mutex<HashMap<Member, Sender<(Header, Vec<f64>)>>>>;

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
}

impl MemBus {
    /// A new, empty bus.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds (or replaces) `me`'s inbox and returns its endpoint.
    pub fn endpoint(&self, me: Member, incarnation: u32) -> MemEndpoint {
        let (tx, rx) = mpsc::channel();
        self.inboxes.lock().expect("bus lock").insert(me, tx);
        MemEndpoint { me, incarnation, inboxes: self.inboxes.clone(), inbox: rx, malformed: 0, epoch: 0 }
    }

    /// Puts a raw header and payload into `to`'s inbox, as a misbehaving
    /// sender could (tests of malformed input).
    pub fn inject(&self, to: Member, header: Header, payload: Vec<f64>) {
        if let Some(tx) = self.inboxes.lock().expect("bus lock").get(&to) {
            let _ = tx.send((header, payload));
        }
    }
}

impl Endpoint for MemEndpoint {
    fn me(&self) -> Member {
        self.me
    }

    fn send(&mut self, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), BusError> {
        let tx = self.inboxes.lock().expect("bus lock").get(&to).cloned().ok_or(BusError::NoSuchMember(to))?;
        let header = Header::new(kind, self.me, self.incarnation, k, self.epoch);
        tx.send((header, payload.to_vec())).map_err(|_| BusError::Send { kind, to, detail: "inbox closed".into() })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, BusError> {
        loop {
            match self.inbox.recv_timeout(timeout) {
                Ok((h, p)) => match h.message(&p) {
                    Ok(m) => return Ok(Some(m)),
                    Err(e) => {
                        self.malformed += 1;
                        tracing::warn!(member = %self.me, "skipped: {e}");
                    }
                },
                Err(RecvTimeoutError::Timeout) => return Ok(None),
                Err(RecvTimeoutError::Disconnected) => return Err(BusError::Receive("bus dropped".into())),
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
