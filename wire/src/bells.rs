//! An in-memory transport that wakes as the doorbells do, and counts: the
//! step protocol's proving ground ([`crate::protocol`]).
//!
//! Unlike [`crate::mem`], whose channels wake a receiver for every message,
//! a [`Ring::Quiet`] message here wakes nobody, and a [`Ring::Counted`] one
//! only the receiver it completes (its [`Endpoint::expect`]); each inbox
//! holds `buffer` messages per sender and overflows as iceoryx2's does
//! safely, dropping that sender's oldest ([`Counts::overflowed`]).
//!
//! A *patient* bus ([`BellBus::patient`]) also finds lost wake-ups: its
//! waits end only when rung, whatever timeout the caller gave (so the
//! polls a real wait would also end by are gone), up to [`PATIENCE`]. A
//! wait that outlasts it with a message in its inbox was left asleep by
//! the protocol ([`Counts::lost`]); the bus is then impatient for the rest
//! of the run, so that a broken protocol fails its test quickly. A patient
//! bus notices no dead member between rings: it is for runs without faults.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crate::msg::{Header, Kind, Member, Message};
use crate::protocol::Ring;
use crate::transport::{Endpoint, OpenError, RecvError, SendError};

/// How long a patient run's wait sleeps with nothing ringing before what is
/// in its inbox counts as lost: far beyond any step's time, so that only a
/// protocol that forgot a ring reaches it.
pub const PATIENCE: Duration = Duration::from_secs(10);

/// What a [`BellBus`] counted, over every inbox.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counts {
    /// Messages sent, by kind and how they were to ring.
    pub sent: HashMap<(Kind, Ring), u64>,
    /// Rings: the bell of an inbox rung (a rung message, or the last
    /// counted one its receiver awaited).
    pub rings: u64,
    /// Waits that blocked and were ended by a ring.
    pub wakeups: u64,
    /// Waits of a patient bus that slept for [`PATIENCE`] with a message in
    /// the inbox: a message nothing rang for (a lost wake-up).
    pub lost: u64,
    /// The lost wake-ups by receiver and the kind of the message that waited.
    pub lost_by: HashMap<(Member, Kind), u64>,
    /// Messages dropped because their sender's share of an inbox was full.
    pub overflowed: u64,
}

impl Counts {
    /// Messages of `kind` sent, however they rang.
    pub fn of(&self, kind: Kind) -> u64 {
        self.sent.iter().filter(|((k, _), _)| *k == kind).map(|(_, n)| n).sum()
    }

    /// Messages sent to ring as `ring`.
    pub fn ringing(&self, ring: Ring) -> u64 {
        self.sent.iter().filter(|((_, r), _)| *r == ring).map(|(_, n)| n).sum()
    }
}

/// One inbox: its messages in arrival order, and its bell.
#[derive(Default)]
struct Inbox {
    queue: VecDeque<(Member, Header, Vec<f64>)>,
    /// Bumped by every ring.
    seq: u64,
    /// Counted messages so far, and the count that rings.
    count: u64,
    target: u64,
    /// Waits blocked on it now.
    sleepers: usize,
    /// Whether an endpoint receives it (else what is sent is lost, as a
    /// message to a process that is not there is).
    open: bool,
}

struct Shared {
    inboxes: Mutex<(HashMap<Member, Inbox>, Counts)>,
    rung: Condvar,
    buffer: std::sync::atomic::AtomicUsize,
    patient: AtomicBool,
    patience: Duration,
}

/// A bus in memory with doorbell wake-ups; [`BellBus::endpoint`] adds a member.
#[derive(Clone)]
pub struct BellBus {
    shared: Arc<Shared>,
}

impl BellBus {
    /// A bus whose inboxes hold `buffer` messages per sender, whose waits
    /// end by a ring or their caller's timeout.
    pub fn new(buffer: usize) -> Self {
        Self::with(buffer, false, PATIENCE)
    }

    /// A bus whose waits end only by a ring, or after `patience` (see the
    /// module's docs; [`PATIENCE`] for a run).
    pub fn patient(buffer: usize, patience: Duration) -> Self {
        Self::with(buffer, true, patience)
    }

    fn with(buffer: usize, patient: bool, patience: Duration) -> Self {
        let shared = Shared {
            inboxes: Mutex::default(),
            rung: Condvar::new(),
            buffer: buffer.max(1).into(),
            patient: AtomicBool::new(patient),
            patience,
        };
        Self { shared: Arc::new(shared) }
    }

    fn lock(&self) -> MutexGuard<'_, (HashMap<Member, Inbox>, Counts)> {
        // A member thread that panicked holding the lock leaves counts that are still counts.
        self.shared.inboxes.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Makes every inbox hold `buffer` messages per sender from now on (the
    /// run's sizing, as the orchestrator sizes iceoryx2's).
    pub fn set_buffer(&self, buffer: usize) {
        self.shared.buffer.store(buffer.max(1), Ordering::Relaxed);
    }

    /// Makes inboxes for `members` that have none.
    pub fn register(&self, members: &[Member]) {
        let mut g = self.lock();
        for &m in members {
            g.0.entry(m).or_default();
        }
    }

    /// Opens `me`'s inbox (emptied) and returns its endpoint.
    pub fn endpoint(&self, me: Member, incarnation: u32) -> BellEndpoint {
        let mut g = self.lock();
        let inbox = g.0.entry(me).or_default();
        inbox.queue.clear();
        inbox.open = true;
        BellEndpoint { bus: self.clone(), me, incarnation, epoch: 0, expected: 0, malformed: 0, killed: None }
    }

    /// Whether a wait of `m`'s is blocked now.
    pub fn asleep(&self, m: Member) -> bool {
        self.lock().0.get(&m).is_some_and(|i| i.sleepers > 0)
    }

    /// What was counted so far.
    pub fn counts(&self) -> Counts {
        self.lock().1.clone()
    }
}

/// One member's end of a [`BellBus`].
pub struct BellEndpoint {
    bus: BellBus,
    me: Member,
    incarnation: u32,
    epoch: u64,
    expected: u64,
    malformed: u64,
    killed: Option<Arc<AtomicBool>>,
}

impl BellEndpoint {
    /// Makes the endpoint dead once `killed` is raised, as a process is after SIGKILL.
    pub fn killed_by(mut self, killed: Arc<AtomicBool>) -> Self {
        self.killed = Some(killed);
        self
    }

    fn is_killed(&self) -> bool {
        self.killed.as_ref().is_some_and(|k| k.load(Ordering::Acquire))
    }

    /// Takes the next well-formed message of `inbox`.
    fn take(&mut self, inbox: &mut Inbox) -> Option<Message> {
        while let Some((_, h, p)) = inbox.queue.pop_front() {
            match h.message(&p) {
                Ok(m) => return Some(m),
                Err(e) => {
                    self.malformed += 1;
                    tracing::warn!(member = %self.me, "skipped: {e}");
                }
            }
        }
        None
    }
}

impl Endpoint for BellEndpoint {
    fn me(&self) -> Member {
        self.me
    }

    fn send_as(&mut self, ring: Ring, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        if self.is_killed() {
            return Err(SendError::Killed { kind, to });
        }
        let header = Header::new(kind, self.me, self.incarnation, k, self.epoch);
        let buffer = self.bus.shared.buffer.load(Ordering::Relaxed);
        let mut g = self.bus.lock();
        let (inboxes, counts) = &mut *g;
        let inbox = inboxes.get_mut(&to).ok_or(OpenError::NoSuchMember(to))?;
        *counts.sent.entry((kind, ring)).or_insert(0) += 1;
        if !inbox.open {
            return Ok(());
        }
        if inbox.queue.iter().filter(|(from, ..)| *from == self.me).count() >= buffer {
            let oldest = inbox.queue.iter().position(|(from, ..)| *from == self.me);
            inbox.queue.remove(oldest.unwrap_or(0));
            counts.overflowed += 1;
        }
        inbox.queue.push_back((self.me, header, payload.to_vec()));
        let rings = match ring {
            Ring::Quiet => false,
            Ring::Now => true,
            Ring::Counted => {
                inbox.count += 1;
                inbox.count >= inbox.target
            }
        };
        if rings {
            inbox.seq += 1;
            counts.rings += 1;
            self.bus.shared.rung.notify_all();
        }
        Ok(())
    }

    fn expect(&mut self, n: usize) {
        self.expected = n as u64;
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, RecvError> {
        let patient = self.bus.shared.patient.load(Ordering::Relaxed);
        let deadline = Instant::now() + if patient { self.bus.shared.patience } else { timeout };
        let bus = self.bus.clone();
        let mut g = bus.lock();
        loop {
            if self.is_killed() {
                return Err(RecvError::Killed);
            }
            let me = self.me;
            let inbox = g.0.get_mut(&me).ok_or(RecvError::Closed)?;
            if let Some(m) = self.take(inbox) {
                return Ok(Some(m));
            }
            // As the doorbell: the sequence, the target, then sleep.
            let seen = inbox.seq;
            inbox.target = inbox.count + self.expected;
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            inbox.sleepers += 1;
            let (woken, waited) = bus
                .shared
                .rung
                .wait_timeout_while(g, deadline - now, |(inboxes, _)| {
                    inboxes.get(&me).is_some_and(|i| i.seq == seen) && !self.is_killed()
                })
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            g = woken;
            let inbox = g.0.get_mut(&me).ok_or(RecvError::Closed)?;
            inbox.sleepers -= 1;
            let waiting = inbox.queue.front().and_then(|(_, h, _)| Kind::from_u32(h.kind));
            if !waited.timed_out() {
                g.1.wakeups += 1;
            } else if let (true, Some(kind)) = (patient, waiting) {
                g.1.lost += 1;
                *g.1.lost_by.entry((me, kind)).or_insert(0) += 1;
                bus.shared.patient.store(false, Ordering::Relaxed);
                tracing::warn!(member = %me, ?kind, "a message waited in the inbox with nothing to ring for it");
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

#[cfg(test)]
mod tests {
    use super::*;

    const T: Duration = Duration::from_millis(50);

    /// Guards the model itself: a quiet message wakes nobody (a patient
    /// wait outlasts its patience with it in the inbox: a lost wake-up).
    #[test]
    fn a_quiet_message_alone_is_a_lost_wake_up() {
        let bus = BellBus::patient(4, Duration::from_millis(200));
        let (a, b) = (Member::LEADER, Member::ATTACKER);
        bus.register(&[a, b]);
        let (mut ea, mut eb) = (bus.endpoint(a, 0), bus.endpoint(b, 0));
        let waiter = std::thread::spawn(move || eb.recv(Duration::ZERO).map(|m| m.map(|m| m.k)));
        while !bus.asleep(b) {
            std::thread::yield_now();
        }
        ea.send_as(Ring::Quiet, b, Kind::LeaderOutput, 1, &[1.0]).unwrap();
        assert_eq!(waiter.join().unwrap().unwrap(), Some(1));
        assert_eq!(bus.counts().lost, 1);
    }

    /// Guards the counting: only the message that completes what the
    /// receiver awaits rings.
    #[test]
    fn only_the_last_counted_message_rings() {
        let bus = BellBus::new(8);
        let o = Member::ORCHESTRATOR;
        let senders = [Member::LEADER, Member::ATTACKER, Member::twin(1)];
        bus.register(&[o]);
        bus.register(&senders);
        let mut eo = bus.endpoint(o, 0);
        eo.expect(3);
        assert_eq!(eo.recv(Duration::ZERO).unwrap(), None);
        for s in senders {
            bus.endpoint(s, 0).send_as(Ring::Counted, o, Kind::Done, 1, &[]).unwrap();
        }
        assert_eq!(bus.counts().rings, 1);
    }

    /// Guards the overflow: a sender's share of an inbox is `buffer`; the
    /// oldest goes first, and is counted.
    #[test]
    fn a_full_inbox_drops_its_senders_oldest() {
        let bus = BellBus::new(2);
        let (a, b) = (Member::LEADER, Member::ATTACKER);
        bus.register(&[a, b]);
        let (mut ea, mut eb) = (bus.endpoint(a, 0), bus.endpoint(b, 0));
        for k in 1..=3 {
            ea.send_as(Ring::Now, b, Kind::Tick, k, &[]).unwrap();
        }
        assert_eq!(bus.counts().overflowed, 1);
        assert_eq!(eb.recv(T).unwrap().map(|m| m.k), Some(2));
    }
}
