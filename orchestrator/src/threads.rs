//! Members as threads over the in-memory bus: the whole system in one
//! process, running the same role crates and the same clock as `twinlayer
//! run`, so the protocol (lockstep, windows, respawn, drop, joins, live
//! changes) is tested in seconds and without shared memory.
//!
//! A thread cannot be killed from outside; a member is "killed" by making
//! its endpoint dead ([`MemEndpoint::killed_by`]): from that moment it sends
//! and receives nothing, which is all a peer can see of a SIGKILL. Its thread
//! then ends at its next send or wait, and the member is reported exited.
//!
//! [`ThreadSupervisor::with_roles`] puts a caller's code between a member and
//! its endpoint: the tests use it for members that crash, hang or lie.
//!
//! The threads talk over a [`ThreadTransport`]: the in-memory bus (the
//! default), the bell bus (which wakes as the doorbells do, and counts: the
//! protocol's tests), or Zenoh ([`ZenohThreads`]: every member a session of its own,
//! every message over TCP through a router on loopback), which runs the whole
//! protocol over the transport between hosts.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use twinlayer_core::scenario::Scenario;
use twinlayer_net::zenoh::{Members, Mode, Security, ZenohBus, ZenohConfig, ZenohEndpoint};
use twinlayer_wire::bells::{BellBus, BellEndpoint};
use twinlayer_wire::mailbox::Mailbox;
use twinlayer_wire::mem::{MemBus, MemEndpoint};
use twinlayer_wire::msg::Member;
use twinlayer_wire::transport::Endpoint;

use crate::member::{self, MemberError};
use crate::supervisor::{Exited, KillError, Sizing, Start, Supervisor};
use crate::{EngineError, chain};

/// The scenarios of a run by epoch, shared with its member threads.
#[derive(Clone, Default)]
pub struct Scenarios {
    by_epoch: Arc<Mutex<HashMap<u64, Scenario>>>,
}

/// Why a member thread cannot have the scenario of an epoch.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ScenariosError {
    /// A thread panicked while it held the scenarios.
    #[error("the scenarios' lock is poisoned")]
    Poisoned,
    /// The epoch's scenario was never published ([`Supervisor::publish`]).
    #[error("no scenario was published for epoch {0}")]
    Unpublished(u64),
}

impl Scenarios {
    /// The scenario of `epoch`.
    pub fn load(&self, epoch: u64) -> Result<Scenario, ScenariosError> {
        let map = self.by_epoch.lock().map_err(|_| ScenariosError::Poisoned)?;
        map.get(&epoch).cloned().ok_or(ScenariosError::Unpublished(epoch))
    }

    fn insert(&self, epoch: u64, s: &Scenario) {
        if let Ok(mut map) = self.by_epoch.lock() {
            map.insert(epoch, s.clone());
        }
    }
}

/// What member threads talk over: it makes each member's endpoint, dead
/// once the member's `killed` flag is raised.
pub trait ThreadTransport: Send + Sync + 'static {
    /// A member's endpoint.
    type Endpoint: Endpoint + Send + 'static;
    /// Makes the transport ready for `members` (a member may send to them
    /// before they start).
    fn register(&self, members: &[Member]);
    /// Sizes the transport as the run asks (a transport without limits
    /// ignores it).
    fn size(&self, sizing: Sizing) {
        let _ = sizing;
    }
    /// `member`'s endpoint for its incarnation `incarnation`.
    fn endpoint(
        &self,
        member: Member,
        incarnation: u32,
        killed: Arc<AtomicBool>,
    ) -> Result<Self::Endpoint, EngineError>;
}

impl ThreadTransport for MemBus {
    type Endpoint = MemEndpoint;

    fn register(&self, members: &[Member]) {
        MemBus::register(self, members);
    }

    fn endpoint(&self, member: Member, incarnation: u32, killed: Arc<AtomicBool>) -> Result<MemEndpoint, EngineError> {
        Ok(MemBus::endpoint(self, member, incarnation).killed_by(killed))
    }
}

impl ThreadTransport for BellBus {
    type Endpoint = BellEndpoint;

    fn register(&self, members: &[Member]) {
        BellBus::register(self, members);
    }

    fn size(&self, sizing: Sizing) {
        self.set_buffer(sizing.buffer);
    }

    fn endpoint(&self, member: Member, incarnation: u32, killed: Arc<AtomicBool>) -> Result<BellEndpoint, EngineError> {
        Ok(BellBus::endpoint(self, member, incarnation).killed_by(killed))
    }
}

/// Member threads over Zenoh: a router, and every member (the orchestrator
/// too) a client session of its own, so that every message crosses a link
/// and the router.
pub struct ZenohThreads {
    router: ZenohBus,
    endpoint: String,
    security: Security,
    run: String,
    members: Members,
}

impl ZenohThreads {
    /// A router listening on `endpoint` (a Unix socket in a folder of this
    /// user's, or TLS on loopback with `security`'s keys) for run key `run`.
    pub fn new(run: &str, endpoint: String, security: Security) -> Result<Self, EngineError> {
        let members = Members::default();
        let config = ZenohConfig {
            mode: Mode::Router,
            listen: vec![endpoint.clone()],
            connect: vec![],
            security: security.clone(),
        };
        let router = ZenohBus::open_shared(run, Arc::clone(&members), &config)?;
        Ok(Self { router, endpoint, security, run: run.to_owned(), members })
    }
}

impl ThreadTransport for ZenohThreads {
    type Endpoint = ZenohEndpoint;

    fn register(&self, members: &[Member]) {
        self.router.register(members);
    }

    fn endpoint(
        &self,
        member: Member,
        incarnation: u32,
        killed: Arc<AtomicBool>,
    ) -> Result<ZenohEndpoint, EngineError> {
        let config = ZenohConfig {
            mode: Mode::Client,
            listen: vec![],
            connect: vec![self.endpoint.clone()],
            security: self.security.clone(),
        };
        let bus = ZenohBus::open_shared(&self.run, Arc::clone(&self.members), &config)?;
        Ok(bus.endpoint(member, incarnation)?.killed_by(killed))
    }
}

/// Everything a member thread is started with.
pub struct Launch<E = MemEndpoint> {
    /// Who it is.
    pub member: Member,
    /// Its incarnation, epoch and the run's window.
    pub start: Start,
    /// Its end of the bus (dead once the member is killed).
    pub endpoint: E,
    /// The run's scenarios.
    pub scenarios: Scenarios,
    /// Raised when the member is killed or the run ends.
    pub killed: Arc<AtomicBool>,
}

/// How long a member's wait blocks before it asks whether to go on.
const POLL: Duration = Duration::from_millis(20);

impl<E: Endpoint> Launch<E> {
    /// Runs the member's real role until it is stopped or killed.
    pub fn run(self) -> Result<(), MemberError> {
        self.run_over(|ep| ep)
    }

    /// Runs the real role over the endpoint `wrap` makes of the member's
    /// own (a test's misbehaving endpoint, say).
    pub fn run_over<W: Endpoint>(self, wrap: impl FnOnce(E) -> W) -> Result<(), MemberError> {
        let Launch { member, start, endpoint, scenarios, killed } = self;
        let scenario =
            scenarios.load(start.epoch).map_err(|e| MemberError::Load { epoch: start.epoch, source: e.into() })?;
        let mut mb = Mailbox::new(wrap(endpoint), POLL);
        mb.set_epoch(start.epoch);
        let mut go_on = || !killed.load(Ordering::Acquire);
        let mut load = |epoch| scenarios.load(epoch).map_err(Into::into);
        member::serve(member, scenario, start.window, &mut mb, &mut load, &mut go_on)
    }
}

type Roles<E> = Arc<dyn Fn(Launch<E>) -> Result<(), MemberError> + Send + Sync>;

struct Running {
    handle: Option<JoinHandle<Result<(), MemberError>>>,
    killed: Arc<AtomicBool>,
    tid: u32,
    reported: bool,
}

/// The members of one run as threads of this process.
pub struct ThreadSupervisor<T: ThreadTransport = MemBus> {
    bus: T,
    scenarios: Scenarios,
    roles: Roles<T::Endpoint>,
    threads: HashMap<Member, Running>,
    alarm: Arc<AtomicBool>,
    next_tid: u32,
}

impl Default for ThreadSupervisor {
    fn default() -> Self {
        Self::new()
    }
}

impl ThreadSupervisor {
    /// Members running their real roles over the in-memory bus.
    pub fn new() -> Self {
        Self::with_roles(Launch::run)
    }

    /// Members over the in-memory bus running what `roles` makes of their
    /// launch (usually [`Launch::run`], for some a misbehaving variant).
    pub fn with_roles(roles: impl Fn(Launch) -> Result<(), MemberError> + Send + Sync + 'static) -> Self {
        Self::over(MemBus::new(), roles)
    }
}

impl<T: ThreadTransport> ThreadSupervisor<T> {
    /// Members over `bus`, running what `roles` makes of their launch.
    pub fn over(
        bus: T,
        roles: impl Fn(Launch<T::Endpoint>) -> Result<(), MemberError> + Send + Sync + 'static,
    ) -> Self {
        Self {
            bus,
            scenarios: Scenarios::default(),
            roles: Arc::new(roles),
            threads: HashMap::new(),
            alarm: Arc::new(AtomicBool::new(false)),
            next_tid: 1,
        }
    }

    /// The bus, for a test that puts messages on it as a hostile sender would.
    pub fn bus(&self) -> &T {
        &self.bus
    }
}

impl<T: ThreadTransport> Supervisor for ThreadSupervisor<T> {
    type Endpoint = T::Endpoint;

    fn open(&mut self, members: &[Member], sizing: Sizing) -> Result<T::Endpoint, EngineError> {
        self.bus.size(sizing);
        self.bus.register(members);
        self.bus.endpoint(Member::ORCHESTRATOR, 0, Arc::new(AtomicBool::new(false)))
    }

    fn prepare(&mut self, members: &[Member]) -> Result<(), EngineError> {
        self.bus.register(members);
        Ok(())
    }

    fn publish(&mut self, epoch: u64, scenario: &Scenario) -> Result<(), EngineError> {
        self.scenarios.insert(epoch, scenario);
        Ok(())
    }

    fn start(&mut self, member: Member, how: Start) -> Result<(), EngineError> {
        if let Some(old) = self.threads.get(&member) {
            old.killed.store(true, Ordering::Release);
        }
        let killed = Arc::new(AtomicBool::new(false));
        let launch = Launch {
            member,
            start: how,
            endpoint: self.bus.endpoint(member, how.incarnation, Arc::clone(&killed))?,
            scenarios: self.scenarios.clone(),
            killed: Arc::clone(&killed),
        };
        let (roles, alarm) = (Arc::clone(&self.roles), Arc::clone(&self.alarm));
        let handle = std::thread::Builder::new()
            .name(format!("{member}#{}", how.incarnation))
            .spawn(move || {
                let result = roles(launch);
                alarm.store(true, Ordering::Release);
                result
            })
            .map_err(|source| EngineError::Start { member, source })?;
        let tid = self.next_tid;
        self.next_tid += 1;
        // An old incarnation's thread ends by itself (its endpoint is dead).
        self.threads.insert(member, Running { handle: Some(handle), killed, tid, reported: false });
        Ok(())
    }

    fn kill(&mut self, member: Member) -> Result<(), KillError> {
        let t = self.threads.get(&member).ok_or(KillError::NoThread(member))?;
        t.killed.store(true, Ordering::Release);
        Ok(())
    }

    fn exited(&mut self) -> Option<Exited> {
        for (&member, t) in &mut self.threads {
            let done = t.handle.as_ref().is_some_and(JoinHandle::is_finished);
            if t.reported || !done {
                continue;
            }
            t.reported = true;
            let status = match t.handle.take().map(JoinHandle::join) {
                Some(Ok(Ok(()))) => "returned".to_owned(),
                Some(Ok(Err(e))) if t.killed.load(Ordering::Acquire) => format!("killed ({})", chain(&e)),
                Some(Ok(Err(e))) => format!("failed: {}", chain(&e)),
                Some(Err(_)) => "panicked".to_owned(),
                None => "gone".to_owned(),
            };
            return Some(Exited { member, pid: t.tid, status, seen: None, host_lost: false });
        }
        None
    }

    fn reap(&mut self, members: &[Member], grace: Duration) {
        let until = Instant::now() + grace;
        for m in members {
            let Some(mut t) = self.threads.remove(m) else { continue };
            let Some(handle) = t.handle.take() else { continue };
            while !handle.is_finished() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(1));
            }
            // Past the grace: dead, and it ends at its next send or wait.
            t.killed.store(true, Ordering::Release);
            let _ = handle.join();
        }
    }

    fn pid(&self, member: Member) -> Option<u32> {
        self.threads.get(&member).map(|t| t.tid)
    }

    fn alarm(&self) -> Option<Arc<AtomicBool>> {
        Some(Arc::clone(&self.alarm))
    }
}

impl<T: ThreadTransport> Drop for ThreadSupervisor<T> {
    fn drop(&mut self) {
        let all: Vec<Member> = self.threads.keys().copied().collect();
        self.reap(&all, Duration::ZERO);
    }
}
