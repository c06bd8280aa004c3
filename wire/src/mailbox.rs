//! Step-aware receiving (DESIGN.md §3): a role waits for one message of a
//! given kind, sender and step; messages for later steps are kept for later,
//! messages for steps already done are dropped and counted, and `Stop` ends
//! every wait.
//!
//! Epochs (DESIGN.md §3–4): every message carries the sender's epoch, the
//! version of the model it computed under. A member counts only messages of
//! its own epoch (the orchestrator's are always authoritative): one of an
//! earlier epoch is stale and dropped, one of a later epoch waits until the
//! member gets there. The orchestrator's `Reload` ends every wait and moves
//! the member to the new epoch.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::msg::{Kind, Member, Message};
use crate::payload::{Payload, Reload, Resend};
use crate::protocol::Ring;
use crate::transport::{BusError, Endpoint, RecvError, SendError};

/// Why a wait ended without its message.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    /// The orchestrator said stop.
    #[error("stopped by the orchestrator")]
    Stopped,
    /// The caller's `go_on()` said stop waiting (its orchestrator is gone, a
    /// deadline passed, a signal came: the caller knows which).
    #[error("the wait was abandoned: the orchestrator is gone or the process was told to stop")]
    Orphaned,
    /// The orchestrator changed the model from step `from` on: the member is
    /// now in `epoch`, and is to load its scenario and say hello again.
    #[error("the model changed (epoch {epoch}, from step {from})")]
    Reload {
        /// The new epoch.
        epoch: u64,
        /// The first step under it.
        from: u64,
    },
    /// The transport failed.
    #[error(transparent)]
    Bus(#[from] BusError),
}

impl From<RecvError> for WaitError {
    fn from(e: RecvError) -> Self {
        Self::Bus(e.into())
    }
}

impl From<SendError> for WaitError {
    fn from(e: SendError) -> Self {
        Self::Bus(e.into())
    }
}

/// An endpoint with a buffer of early messages.
pub struct Mailbox<E> {
    ep: E,
    pending: Vec<Message>,
    stale: u64,
    poll: Duration,
    /// What was sent in the last `depth` steps, per message, for resending to
    /// a respawned peer.
    history: VecDeque<Sent>,
    depth: u64,
    newest: u64,
    alarm: Option<Arc<AtomicBool>>,
    epoch: u64,
    /// Where typed payloads are encoded before they are sent.
    scratch: Vec<f64>,
    /// Per sender, the oldest incarnation still counted (messages of
    /// earlier ones are fenced off).
    fences: Vec<(Member, u32)>,
}

/// A message as sent, kept for a respawned receiver.
struct Sent {
    to: Member,
    kind: Kind,
    k: u64,
    payload: Vec<f64>,
}

impl<E: Endpoint> Mailbox<E> {
    /// Wraps `ep`; `poll` is how often a wait checks that it should go on.
    pub fn new(ep: E, poll: Duration) -> Self {
        Self {
            ep,
            pending: Vec::new(),
            stale: 0,
            poll,
            history: VecDeque::new(),
            depth: crate::protocol::SLACK_STEPS,
            newest: 0,
            alarm: None,
            epoch: 0,
            scratch: Vec::new(),
            fences: Vec::new(),
        }
    }

    /// Counts nothing more from `member`'s incarnations before
    /// `incarnation`: it was started again, and its earlier process may
    /// still be alive (hung, or on a host cut off from the run) and send.
    /// What is kept of them is dropped.
    pub fn fence(&mut self, member: Member, incarnation: u32) {
        self.ep.fence(member, incarnation);
        match self.fences.iter_mut().find(|(m, _)| *m == member) {
            Some((_, f)) => *f = (*f).max(incarnation),
            None => self.fences.push((member, incarnation)),
        }
        let before = self.pending.len();
        self.pending.retain(|m| !(m.from == member && m.incarnation < incarnation));
        self.stale += (before - self.pending.len()) as u64;
    }

    /// Whether `m` comes from an incarnation fenced off.
    fn fenced(&self, m: &Message) -> bool {
        self.fences.iter().any(|&(member, oldest)| m.from == member && m.incarnation < oldest)
    }

    /// The epoch this member computes under.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// Moves to `epoch`: messages from now on carry it, kept messages of
    /// earlier epochs are dropped, and nothing sent before is resent.
    pub fn set_epoch(&mut self, epoch: u64) {
        self.epoch = epoch;
        self.ep.set_epoch(epoch);
        let before = self.pending.len();
        self.pending.retain(|m| m.epoch >= epoch || m.from == Member::ORCHESTRATOR);
        self.stale += (before - self.pending.len()) as u64;
        self.history.clear();
    }

    /// Whether `m` counts in this member's epoch now.
    fn current(&self, m: &Message) -> bool {
        m.epoch == self.epoch || m.from == Member::ORCHESTRATOR
    }

    /// A flag that, once raised (by a signal handler, say), makes the next
    /// wait ask `go_on` before it blocks again, and lowers it.
    pub fn set_alarm(&mut self, alarm: Arc<AtomicBool>) {
        self.alarm = Some(alarm);
    }

    /// Keeps what was sent for `steps` steps back, for resending to a
    /// respawned peer ([`crate::protocol::Protocol::history_depth`] says how
    /// many; [`crate::protocol::SLACK_STEPS`] until told). 0 keeps nothing.
    pub fn keep_history(&mut self, steps: u64) {
        self.depth = steps;
    }

    fn remember(&mut self, to: Member, kind: Kind, k: u64, payload: &[f64]) {
        if self.depth == 0 || matches!(kind, Kind::Hello | Kind::Stop | Kind::Resend) {
            return;
        }
        self.newest = self.newest.max(k);
        let oldest = self.newest.saturating_sub(self.depth);
        // What falls out of the history lends its buffer to what comes in:
        // no allocation per message once the history is full.
        let mut spare = None;
        while self.history.front().is_some_and(|s| s.k < oldest) {
            spare = self.history.pop_front().map(|s| s.payload);
        }
        let mut kept = spare.unwrap_or_default();
        kept.clear();
        kept.extend_from_slice(payload);
        self.history.push_back(Sent { to, kind, k, payload: kept });
    }

    /// Resends to `to` everything kept for steps ≥ `from_k` (ringing).
    fn resend(&mut self, to: Member, from_k: u64) -> Result<(), SendError> {
        let again: Vec<(Kind, u64, Vec<f64>)> = self
            .history
            .iter()
            .filter(|s| s.to == to && s.k >= from_k)
            .map(|s| (s.kind, s.k, s.payload.clone()))
            .collect();
        tracing::debug!(member = %self.ep.me(), peer = %to, from = from_k, messages = again.len(), "resending to a respawned peer");
        for (kind, k, payload) in again {
            self.ep.send(to, kind, k, &payload)?;
        }
        Ok(())
    }

    /// The endpoint, for sending.
    pub fn endpoint(&mut self) -> &mut E {
        &mut self.ep
    }

    /// Messages dropped because their step was already done.
    pub fn stale(&self) -> u64 {
        self.stale
    }

    /// Sends through the endpoint, ringing the receiver at once.
    pub fn send(&mut self, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        self.send_as(Ring::Now, to, kind, k, payload)
    }

    /// Sends through the endpoint, ringing as `ring` says.
    pub fn send_as(&mut self, ring: Ring, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        self.remember(to, kind, k, payload);
        self.ep.send_as(ring, to, kind, k, payload)
    }

    /// Sends `payload` for step `k` to `to`, ringing as `ring` says.
    pub fn post<P: Payload>(&mut self, ring: Ring, to: Member, k: u64, payload: &P) -> Result<(), SendError> {
        let mut buf = std::mem::take(&mut self.scratch);
        buf.clear();
        payload.encode(&mut buf);
        let sent = self.send_as(ring, to, P::KIND, k, &buf);
        self.scratch = buf;
        sent
    }

    /// Awaits `n` more counted messages (see [`Endpoint::expect`]).
    pub fn expect(&mut self, n: usize) {
        self.ep.expect(n);
    }

    /// Awaits no counted message: none wakes this member until its next
    /// [`Mailbox::expect`]. For a wait on a message that rings while counted
    /// ones for a later wait may come ([`crate::protocol::Protocol::pipelined`]).
    pub fn expect_none(&mut self) {
        self.ep.expect(crate::transport::NONE_AWAITED);
    }

    /// Waits for a `kind` message for step `k` from `from` (any sender when
    /// `None`). Between polls, `go_on()` decides whether to keep waiting.
    pub fn wait(
        &mut self,
        kind: Kind,
        from: Option<Member>,
        k: u64,
        go_on: &mut dyn FnMut() -> bool,
    ) -> Result<Message, WaitError> {
        self.wait_since(kind, from, k, k, go_on)
    }

    /// Like [`Mailbox::wait`], keeping what comes for steps from `since` on
    /// (at most `k`) rather than from `k` on: a step still open on another
    /// layer (the pipelined adversary's, [`crate::protocol::Protocol::pipelined`]).
    pub fn wait_since(
        &mut self,
        kind: Kind,
        from: Option<Member>,
        k: u64,
        since: u64,
        go_on: &mut dyn FnMut() -> bool,
    ) -> Result<Message, WaitError> {
        self.wait_for(kind, from, Some((k, since.min(k))), go_on)
    }

    /// Like [`Mailbox::wait`], for a message of any step (`Restore`).
    pub fn wait_any_step(
        &mut self,
        kind: Kind,
        from: Option<Member>,
        go_on: &mut dyn FnMut() -> bool,
    ) -> Result<Message, WaitError> {
        self.wait_for(kind, from, None, go_on)
    }

    /// Waits for a `kind` message from `from` of step `k`, keeping what
    /// comes for steps from `since` on (`step`: `(k, since)`), or of any step.
    fn wait_for(
        &mut self,
        kind: Kind,
        from: Option<Member>,
        step: Option<(u64, u64)>,
        go_on: &mut dyn FnMut() -> bool,
    ) -> Result<Message, WaitError> {
        let wanted =
            |m: &Message| m.kind == kind && step.is_none_or(|(k, _)| m.k == k) && from.is_none_or(|f| f == m.from);
        self.wait_match(step.map(|(_, since)| since), &wanted, go_on)
    }

    /// Handles the orchestrator's `Reload` and `Resend`, which come to any
    /// wait: a reload to a newer epoch ends it (the error to return).
    fn control(&mut self, m: &Message) -> Result<Option<WaitError>, SendError> {
        if m.kind == Kind::Resend {
            // A peer was respawned: it redoes step m.k and needs again what it
            // was sent for that step and later.
            match Resend::decode(&m.payload) {
                Ok(Resend { member, incarnation }) => {
                    self.fence(member, incarnation);
                    self.resend(member, m.k)?;
                }
                Err(e) => tracing::warn!(member = %self.ep.me(), "ignored a resend request: {e}"),
            }
            return Ok(None);
        }
        match Reload::decode(&m.payload) {
            // A repeat of the reload already done (it is sent again to a
            // joiner until it answers) is nothing new.
            Ok(Reload { epoch }) if epoch > self.epoch => {
                self.set_epoch(epoch);
                Ok(Some(WaitError::Reload { epoch, from: m.k }))
            }
            Ok(_) => Ok(None),
            Err(e) => {
                tracing::warn!(member = %self.ep.me(), "ignored a reload: {e}");
                Ok(None)
            }
        }
    }

    /// Keeps `m` for a later wait: one message per kind, step and sender. A
    /// later incarnation's replaces an earlier one's (which a fence is about
    /// to drop), anything else is a repeat.
    fn keep(&mut self, m: Message) {
        match self.pending.iter().position(|p| p.kind == m.kind && p.k == m.k && p.from == m.from) {
            Some(i) if self.pending[i].incarnation < m.incarnation => {
                self.pending[i] = m;
                self.stale += 1;
            }
            Some(_) => self.stale += 1,
            None => self.pending.push(m),
        }
    }

    /// Waits for the first message `wanted` accepts. With `step`, messages
    /// for earlier steps are dropped as stale; `Stop` always ends the wait.
    pub fn wait_match(
        &mut self,
        step: Option<u64>,
        wanted: &dyn Fn(&Message) -> bool,
        go_on: &mut dyn FnMut() -> bool,
    ) -> Result<Message, WaitError> {
        if let Some(k) = step {
            // Whatever is kept for finished steps can no longer be wanted.
            let before = self.pending.len();
            self.pending.retain(|m| m.k >= k || m.kind == Kind::Restore);
            self.stale += (before - self.pending.len()) as u64;
        }
        if let Some(i) = self.pending.iter().position(|m| wanted(m) && self.current(m)) {
            let m = self.pending.swap_remove(i);
            return Ok(m);
        }
        // go_on() is asked at every quiet poll, and at least once a poll
        // period even while unwanted messages keep arriving (timed from the
        // first of them: a wait that gets its message at once reads no clock).
        let mut asked: Option<Instant> = None;
        loop {
            if asked.is_some_and(|at| at.elapsed() >= self.poll) {
                if !go_on() {
                    return Err(WaitError::Orphaned);
                }
                asked = Some(Instant::now());
            }
            if self.alarm.as_ref().is_some_and(|a| a.swap(false, Ordering::Relaxed)) {
                if !go_on() {
                    return Err(WaitError::Orphaned);
                }
                asked = Some(Instant::now());
            }
            match self.ep.recv(self.poll)? {
                Some(m) if self.fenced(&m) => {
                    self.stale += 1;
                    tracing::debug!(member = %self.ep.me(), kind = ?m.kind, from = %m.from, incarnation = m.incarnation, "fenced off a message of an earlier incarnation");
                }
                Some(m) if m.epoch < self.epoch && m.from != Member::ORCHESTRATOR => {
                    self.stale += 1;
                    tracing::debug!(member = %self.ep.me(), kind = ?m.kind, from = %m.from, epoch = m.epoch, "dropped a message of an earlier epoch");
                }
                Some(m) if wanted(&m) && self.current(&m) => return Ok(m),
                Some(m) if m.kind == Kind::Stop && m.from == Member::ORCHESTRATOR => return Err(WaitError::Stopped),
                Some(m) if m.from == Member::ORCHESTRATOR && matches!(m.kind, Kind::Reload | Kind::Resend) => {
                    if let Some(reload) = self.control(&m)? {
                        return Err(reload);
                    }
                }
                Some(m) if step.is_some_and(|k| m.k < k) && m.kind != Kind::Restore => {
                    self.stale += 1;
                    tracing::debug!(member = %self.ep.me(), kind = ?m.kind, from = %m.from, late = m.k, "dropped a message for a finished step");
                }
                Some(m) => self.keep(m),
                None => {
                    if !go_on() {
                        return Err(WaitError::Orphaned);
                    }
                    asked = Some(Instant::now());
                }
            }
            // Something unwanted came: the poll period runs from now.
            if asked.is_none() {
                asked = Some(Instant::now());
            }
        }
    }
}
