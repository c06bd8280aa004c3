//! A host's gateway between its iceoryx2 shared memory and Zenoh (DESIGN.md
//! §9): the members of a host talk over iceoryx2 only, to each other and to
//! every other member; the gateway carries what is for members on other hosts.
//!
//! On its host the gateway stands in for every member that runs elsewhere: it
//! subscribes to that member's inbox and listens on its bell (a *proxy*), and
//! forwards what it gets, header and values as they are, to the member's Zenoh
//! inbox `twinlayer/<run>/inbox/<member>/<incarnation>`. For each member of its
//! own host it subscribes to that key and publishes what arrives into the
//! member's inbox, ringing its bell, through a publisher per original sender,
//! so that each sender's messages keep their order and their own buffer.
//!
//! *Out*, a thread owning its iceoryx2 ports, waits on the proxies' bells
//! (an iceoryx2 WaitSet) and forwards. What arrives is published from the
//! Zenoh subscription's callback itself, through thread-safe ports (the same
//! shared memory; one wake-up less per message than handing it to a thread
//! of ours). *In*, a thread, applies the handle's changes of the routes. A
//! change returns once both threads apply it, so a member started after it
//! is reached at once. The transport is the same iceoryx2 every member uses on
//! one host: a run's members do not know on which host their peers are.

use std::collections::{BTreeMap, HashMap};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{CallbackProgression, ServiceName, WaitSetBuilder, ipc, ipc_threadsafe};
use iceoryx2::waitset::WaitSetGuard;
use zenoh::Wait as _;
use zenoh::qos::CongestionControl;

use crate::zenoh::{ZenohBus, ZenohConfig};
use twinlayer_ipc::{Own, Peer, RunBus, RunNode};
use twinlayer_wire::bytes::{decode_raw, encode};
use twinlayer_wire::msg::Member;
use twinlayer_wire::protocol::Protocol;
use twinlayer_wire::transport::{Cause, OpenError, cause};

/// How long a change of the routes may take before it is an error.
const APPLY: Duration = Duration::from_secs(5);

/// How long the inbox of a member started on another host may take to be
/// known here ([`Gateway::reach`]): under the 5 s the orchestrator gives a
/// host to answer.
pub const REACH: Duration = Duration::from_secs(3);

/// The gateway's own bell, rung when the routes change or it is to stop.
const BELL: &str = "twinlayer/gateway/bell";

/// Where the session of a gateway comes from.
pub enum Session {
    /// Opened by the gateway for run `key` (a host daemon's, a client of the
    /// orchestrator's router).
    Open {
        /// The run's key.
        key: String,
        /// The session's configuration.
        config: ZenohConfig,
    },
    /// An open one (the orchestrator's router).
    Use(ZenohBus),
}

/// Why the gateway could not apply a change of its routes.
///
/// Each message carries its cause's text, as the gateway's messages always
/// did: the orchestrator and the host daemon hand them on as text (a
/// daemon's reply crosses hosts), so no cause is left for a chain to print.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    /// The *out* thread gave up, so no change is applied any more: the
    /// gateway must be started again.
    #[error("forwarding stopped: {0}")]
    Stopped(Arc<Cause>),
    /// A member's services do not exist on this host, so the gateway cannot
    /// stand in for it: its services are made here first (a host daemon's
    /// `Open` or `Prepare`).
    #[error("cannot stand in for {member}: {cause}")]
    NoProxy {
        /// The member elsewhere.
        member: Member,
        /// Why its ports could not be opened.
        cause: OpenError,
    },
    /// Zenoh refused the subscription to a member's inbox on this host.
    #[error("cannot subscribe to {member}'s inbox: {cause}")]
    Subscribe {
        /// The member here.
        member: Member,
        /// What Zenoh said.
        cause: zenoh::Error,
    },
    /// The gateway's own bell could not be rung, so its *out* thread does
    /// not learn of the change.
    #[error("cannot ring the gateway's bell: {0}")]
    Bell(iceoryx2::port::notifier::NotifierNotifyError),
    /// The *out* thread did not apply the change in time (it is stuck on a
    /// member's port or a Zenoh publisher).
    #[error("the gateway did not apply a change within {0:?}")]
    Timeout(Duration),
    /// The Zenoh inbox of a member started on another host is not known
    /// here in time: what is sent to it from here would be lost.
    #[error("{member}'s inbox (incarnation {incarnation}) is not known here after {after:?}")]
    Unreached {
        /// The member elsewhere.
        member: Member,
        /// Its incarnation.
        incarnation: u32,
        /// How long it was waited for.
        after: Duration,
    },
    /// The gateway's *in* thread is gone or did not reply in time, and no
    /// thread said why.
    #[error("the gateway does not answer")]
    Gone,
}

/// The routes as both threads see them.
#[derive(Default)]
struct Routes {
    /// The members that run on other hosts, and their incarnations.
    remote: BTreeMap<Member, u32>,
    /// The version asked for, and the one each thread applied.
    wanted: u64,
    applied_out: u64,
    /// Why the last change could not be applied whole (a member's services
    /// do not exist on this host): told to whoever asked for it.
    refused: Option<GatewayError>,
    stop: bool,
    /// Why the *out* thread gave up: told to everyone who asks from then on.
    failed: Option<Arc<Cause>>,
}

struct Shared {
    routes: Mutex<Routes>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, Routes> {
        self.routes.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Waits until the *out* thread applied version `version` of the routes;
    /// why not, when it did not (it failed, refused a member, or is stuck).
    fn await_out(&self, version: u64) -> Result<(), GatewayError> {
        let r = self.lock();
        let (mut r, _) = self
            .changed
            .wait_timeout_while(r, APPLY, |r| r.applied_out < version && r.failed.is_none())
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        match (r.failed.clone(), r.refused.take()) {
            (Some(why), _) => Err(GatewayError::Stopped(why)),
            (None, Some(refused)) => Err(refused),
            (None, None) if r.applied_out >= version => Ok(()),
            (None, None) => Err(GatewayError::Timeout(APPLY)),
        }
    }

    /// The *out* thread gave up, for `why`.
    fn fail(&self, why: Cause) {
        let why = Arc::new(why);
        tracing::error!("gateway: {}", GatewayError::Stopped(Arc::clone(&why)));
        self.lock().failed.get_or_insert(why);
        self.changed.notify_all();
    }
}

/// What the *in* thread is handed.
enum In {
    /// `member` runs as `incarnation`, on this host or elsewhere.
    Route {
        member: Member,
        incarnation: u32,
        here: bool,
        done: mpsc::Sender<Result<(), GatewayError>>,
    },
    /// Whether the inbox of `member`'s `incarnation` is known here, waiting
    /// up to `timeout` for it.
    Reaches {
        member: Member,
        incarnation: u32,
        timeout: Duration,
        done: mpsc::Sender<bool>,
    },
    /// Members that joined the run: elsewhere, incarnation 0, until told.
    Add {
        members: Vec<Member>,
        done: mpsc::Sender<Result<(), GatewayError>>,
    },
    Stop,
}

/// The ports into this host's members' inboxes, used from Zenoh's callbacks:
/// a publisher per original sender and receiver (`None`: senders whose
/// header names no member, forwarded for the receiver to count).
struct Deliveries {
    /// Gone once the gateway stops: a late callback then delivers nothing.
    node: Option<iceoryx2::node::Node<ipc_threadsafe::Service>>,
    ports: HashMap<(Option<Member>, Member), Peer<ipc_threadsafe::Service>>,
    max_len: usize,
    malformed: u64,
}

impl Deliveries {
    /// Publishes the message in `bytes` into `to`'s inbox and rings its bell.
    fn deliver(&mut self, to: Member, bytes: &[u8]) {
        let Some(node) = &self.node else { return };
        let Ok((header, payload)) = decode_raw(bytes) else {
            self.malformed += 1;
            tracing::warn!(member = %to, malformed = self.malformed, "gateway: skipped {} bytes that are no message", bytes.len());
            return;
        };
        let from = header.message(&[]).ok().map(|m| m.from);
        let room = Protocol::room(from, to, self.max_len);
        if payload.len() > room {
            tracing::warn!(member = %to, len = payload.len(), "gateway: skipped a message longer than the run's");
            return;
        }
        let port = match self.ports.entry((from, to)) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => match Peer::open(node, to, room) {
                Ok(p) => e.insert(p),
                Err(err) => {
                    tracing::warn!(member = %to, "gateway: cannot reach: {err}");
                    return;
                }
            },
        };
        if let Err(e) = port.publish(header, &payload, twinlayer_ipc::Ring::Now) {
            tracing::warn!(member = %to, "gateway: cannot deliver: {e}");
        }
    }
}

/// A host's gateway for one run.
///
/// Its Zenoh session lives on its threads only (a session closes when the
/// last reference goes, and Zenoh's blocking close must not run on a tokio
/// thread, such as the host daemon's).
pub struct Gateway {
    shared: Arc<Shared>,
    to_in: mpsc::Sender<In>,
    threads: Vec<JoinHandle<()>>,
}

impl Gateway {
    /// Starts the gateway of the run `bus` on this host, whose members are
    /// `members`, all of them elsewhere until [`Gateway::here`] says
    /// otherwise; payloads are up to `max_len` values long.
    pub fn start(bus: &RunBus, session: Session, members: &[Member], max_len: usize) -> Result<Self, OpenError> {
        let shared = Arc::new(Shared { routes: Mutex::new(Routes::default()), changed: Condvar::new() });
        shared.lock().remote = members.iter().map(|&m| (m, 0)).collect();
        let (to_in, from_handle) = mpsc::channel();
        let (ready_tx, ready) = mpsc::channel::<Result<ZenohBus, OpenError>>();
        let spawn = |name: &str, f: Box<dyn FnOnce() + Send>| {
            std::thread::Builder::new()
                .name(name.to_owned())
                .spawn(f)
                .map_err(|e| OpenError::Namespace { key: bus.key().to_owned(), source: cause(e) })
        };
        let mut threads = Vec::new();
        {
            let (bus, shared) = (bus.clone(), Arc::clone(&shared));
            threads.push(spawn(
                "gateway-in",
                Box::new(move || inbound(&bus, session, max_len, &shared, &from_handle, &ready_tx)),
            )?);
        }
        let net = ready.recv().unwrap_or_else(|_| {
            Err(OpenError::Namespace { key: bus.key().to_owned(), source: "the gateway's thread ended".into() })
        })?;
        {
            let (bus, shared, net) = (bus.clone(), Arc::clone(&shared), net.clone());
            threads.push(spawn("gateway-out", Box::new(move || outbound(&bus, &net, &shared)))?);
        }
        let gateway = Self { shared, to_in, threads };
        gateway
            .shared
            .await_out(0)
            .map_err(|why| OpenError::Namespace { key: bus.key().to_owned(), source: cause(why) })?;
        Ok(gateway)
    }

    /// Waits up to `timeout` until this host's session knows the Zenoh inbox
    /// of incarnation `incarnation` of `member` (the gateway of its host
    /// subscribed, and the subscription reached here).
    ///
    /// What is published before then is dropped, not kept for the inbox:
    /// Zenoh routes a sample to the subscribers known when it passes, and a
    /// subscription travels on its own (over QUIC, on a stream of its own,
    /// so it may come after messages sent later). Whoever starts a member
    /// on one host therefore waits for this on every other before anything
    /// is sent to it.
    pub fn reach(&self, member: Member, incarnation: u32, timeout: Duration) -> Result<(), GatewayError> {
        let (done, reply) = mpsc::channel();
        self.to_in.send(In::Reaches { member, incarnation, timeout, done }).map_err(|_| self.why_gone())?;
        match reply.recv_timeout(timeout + APPLY) {
            Ok(true) => Ok(()),
            Ok(false) => Err(GatewayError::Unreached { member, incarnation, after: timeout }),
            Err(_) => Err(self.why_gone()),
        }
    }

    /// `member` runs on this host now, as incarnation `incarnation`.
    pub fn here(&self, member: Member, incarnation: u32) -> Result<(), GatewayError> {
        self.ask(|done| In::Route { member, incarnation, here: true, done })
    }

    /// `member` runs on another host now, as incarnation `incarnation`.
    pub fn elsewhere(&self, member: Member, incarnation: u32) -> Result<(), GatewayError> {
        self.ask(|done| In::Route { member, incarnation, here: false, done })
    }

    /// Members that joined: on other hosts, as incarnation 0, until told.
    pub fn add(&self, members: &[Member]) -> Result<(), GatewayError> {
        let members = members.to_vec();
        self.ask(|done| In::Add { members, done })
    }

    fn ask(&self, request: impl FnOnce(mpsc::Sender<Result<(), GatewayError>>) -> In) -> Result<(), GatewayError> {
        let (done, reply) = mpsc::channel();
        self.to_in.send(request(done)).map_err(|_| self.why_gone())?;
        reply.recv_timeout(APPLY).map_err(|_| self.why_gone())?
    }

    fn why_gone(&self) -> GatewayError {
        self.shared.lock().failed.clone().map_or(GatewayError::Gone, GatewayError::Stopped)
    }
}

impl Drop for Gateway {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        let _ = self.to_in.send(In::Stop);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// The *in* thread: opens the session (handing it back), then applies the
/// handle's changes: this host's members' Zenoh inboxes, whose callbacks
/// deliver into their iceoryx2 inboxes, and the proxies *out* keeps.
fn inbound(
    bus: &RunBus,
    session: Session,
    max_len: usize,
    shared: &Shared,
    requests: &mpsc::Receiver<In>,
    ready: &mpsc::Sender<Result<ZenohBus, OpenError>>,
) {
    let mut inbound = match Inbound::open(bus, session, max_len) {
        Ok(i) => i,
        Err(e) => {
            let _ = ready.send(Err(e));
            return;
        }
    };
    let _ = ready.send(Ok(inbound.net.clone()));
    while let Ok(request) = requests.recv() {
        match request {
            In::Stop => break,
            In::Route { member, incarnation, here, done } => {
                let _ = done.send(inbound.route(shared, member, incarnation, here));
            }
            In::Reaches { member, incarnation, timeout, done } => {
                let _ = done.send(await_subscriber(&inbound.net, member, incarnation, timeout));
            }
            In::Add { members, done } => {
                let _ = done.send(inbound.add(shared, &members));
            }
        }
    }
    inbound.close();
}

/// What the *in* thread holds. Its fields drop in this order: the
/// subscriptions first, the session last.
struct Inbound {
    /// This host's members' Zenoh inboxes, by member: incarnation and subscription.
    inboxes: HashMap<Member, (u32, zenoh::pubsub::Subscriber<()>)>,
    deliveries: Arc<Mutex<Deliveries>>,
    _bell: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    /// Rings the gateway's bell: the *out* thread applies the routes.
    notifier: Notifier<ipc::Service>,
    _node: RunNode,
    net: ZenohBus,
}

impl Inbound {
    /// Opens the session, the gateway's bell and the ports deliveries go through.
    fn open(bus: &RunBus, session: Session, max_len: usize) -> Result<Self, OpenError> {
        let net = match session {
            Session::Open { key, config } => ZenohBus::open(&key, &[], &config)?,
            Session::Use(net) => net,
        };
        let node = bus.named_node("gateway-in")?;
        let fail = |source| OpenError::Service { what: "gateway bell", member: Member::ORCHESTRATOR, source };
        let name = ServiceName::new(BELL).map_err(|e| fail(cause(e)))?;
        let bell = node.service_builder(&name).event().open_or_create().map_err(|e| fail(cause(e)))?;
        let notifier = bell.notifier_builder().create().map_err(|e| fail(cause(e)))?;
        let deliveries = Deliveries {
            node: Some(bus.threadsafe_node("gateway-deliver")?),
            ports: HashMap::new(),
            max_len,
            malformed: 0,
        };
        Ok(Self {
            inboxes: HashMap::new(),
            deliveries: Arc::new(Mutex::new(deliveries)),
            _bell: bell,
            notifier,
            _node: node,
            net,
        })
    }

    /// `member` runs as `incarnation` here (its Zenoh inbox delivered into
    /// its iceoryx2 one) or elsewhere (a proxy of *out*'s).
    fn route(&mut self, shared: &Shared, member: Member, incarnation: u32, here: bool) -> Result<(), GatewayError> {
        if here {
            if self.inboxes.get(&member).is_none_or(|(i, _)| *i != incarnation) {
                let deliveries = Arc::clone(&self.deliveries);
                let sub = self
                    .net
                    .session()
                    .declare_subscriber(self.net.inbox(member, incarnation))
                    .callback(move |s| {
                        let mut d = deliveries.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                        d.deliver(member, &s.payload().to_bytes());
                    })
                    .wait()
                    .map_err(|cause| GatewayError::Subscribe { member, cause })?;
                self.inboxes.insert(member, (incarnation, sub));
            }
            // No longer a proxy here.
            shared.lock().remote.remove(&member);
        } else {
            self.inboxes.remove(&member);
            shared.lock().remote.insert(member, incarnation);
        }
        let version = self.ring_out(shared)?;
        shared.await_out(version)
    }

    /// Members that joined: proxies, as incarnation 0, until told.
    fn add(&self, shared: &Shared, members: &[Member]) -> Result<(), GatewayError> {
        {
            let mut r = shared.lock();
            for &m in members {
                r.remote.entry(m).or_insert(0);
            }
        }
        let version = self.ring_out(shared)?;
        shared.await_out(version)
    }

    /// Asks for a new version of the routes and rings *out*'s bell; the version.
    fn ring_out(&self, shared: &Shared) -> Result<u64, GatewayError> {
        let version = {
            let mut r = shared.lock();
            r.wanted += 1;
            r.wanted
        };
        self.notifier.notify().map_err(GatewayError::Bell)?;
        Ok(version)
    }

    /// Drops the subscriptions, empties the ports a late callback would use,
    /// and rings *out*'s bell (it is to stop).
    fn close(mut self) {
        self.inboxes.clear();
        // A callback still under way (or late) finds no ports.
        {
            let mut d = self.deliveries.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            d.ports.clear();
            d.node = None;
        }
        let _ = self.notifier.notify();
    }
}

/// Whether a subscriber of the Zenoh inbox of `member`'s `incarnation` is
/// known here within `timeout`: told by a matching listener, no polling.
fn await_subscriber(net: &ZenohBus, member: Member, incarnation: u32, timeout: Duration) -> bool {
    let looked = || -> zenoh::Result<bool> {
        let probe = net.session().declare_publisher(net.inbox(member, incarnation)).wait()?;
        // The listener first, then the status: a change between the two is not missed.
        let changes = probe.matching_listener().wait()?;
        if probe.matching_status().wait()?.matching() {
            return Ok(true);
        }
        let until = std::time::Instant::now() + timeout;
        loop {
            let left = until.saturating_duration_since(std::time::Instant::now());
            match changes.recv_timeout(left) {
                Ok(Some(status)) if status.matching() => return Ok(true),
                Ok(Some(_)) => {}
                Ok(None) | Err(_) => return Ok(false),
            }
        }
    };
    looked().unwrap_or_else(|e| {
        tracing::debug!(member = %member, incarnation, "gateway: cannot look for its inbox: {e}");
        false
    })
}

/// A proxy: the ports of a member of another host, on this one.
struct Proxy {
    own: Own,
    /// The incarnation forwarded to, and its publisher.
    to: Option<(u32, zenoh::pubsub::Publisher<'static>)>,
}

/// The *out* thread: forwards what this host's members send to members of
/// other hosts, woken by their bells.
fn outbound(bus: &RunBus, net: &ZenohBus, shared: &Shared) {
    if let Err(e) = forward(bus, net, shared) {
        shared.fail(e);
    }
}

fn forward(bus: &RunBus, net: &ZenohBus, shared: &Shared) -> Result<(), Cause> {
    let node = bus.named_node("gateway-out")?;
    let name = ServiceName::new(BELL).map_err(cause)?;
    let bell = node.service_builder(&name).event().open_or_create().map_err(cause)?;
    let bell = bell.listener_builder().create().map_err(cause)?;
    let mut proxies: BTreeMap<Member, Proxy> = BTreeMap::new();
    let mut bytes = Vec::new();
    loop {
        let (remote, version) = {
            let r = shared.lock();
            if r.stop {
                return Ok(());
            }
            (r.remote.clone(), r.wanted)
        };
        let refused = apply(&node, net, &remote, &mut proxies)?;
        {
            let mut r = shared.lock();
            r.applied_out = version;
            if refused.is_some() {
                r.refused = refused;
            }
        }
        shared.changed.notify_all();
        forward_until_changed(&bell, &proxies, shared, version, &mut bytes)?;
    }
}

/// Applies the routes `remote`: a proxy for each member elsewhere, and no
/// other. Why a member could not be stood in for, if one could not (the
/// others are).
fn apply(
    node: &RunNode,
    net: &ZenohBus,
    remote: &BTreeMap<Member, u32>,
    proxies: &mut BTreeMap<Member, Proxy>,
) -> Result<Option<GatewayError>, Cause> {
    proxies.retain(|m, _| remote.contains_key(m));
    let mut refused = None;
    for (&m, &incarnation) in remote {
        let proxy = match proxies.entry(m) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => match Own::open(node, m) {
                Ok(own) => e.insert(Proxy { own, to: None }),
                Err(cause) => {
                    refused = Some(GatewayError::NoProxy { member: m, cause });
                    continue;
                }
            },
        };
        if proxy.to.as_ref().is_none_or(|(i, _)| *i != incarnation) {
            let publisher = net
                .session()
                .declare_publisher(net.inbox(m, incarnation))
                .congestion_control(CongestionControl::Block)
                .express(true)
                .wait()?;
            proxy.to = Some((incarnation, publisher));
        }
    }
    Ok(refused)
}

/// Forwards what the proxies receive, as their bells ring, until the
/// gateway's own bell says that the routes changed from `version` (or that
/// it is to stop).
fn forward_until_changed(
    bell: &Listener<ipc::Service>,
    proxies: &BTreeMap<Member, Proxy>,
    shared: &Shared,
    version: u64,
    bytes: &mut Vec<u8>,
) -> Result<(), Cause> {
    // Signals are the daemon's and the orchestrator's to handle, not iceoryx2's.
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(iceoryx2::prelude::SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(cause)?;
    let bell_guard = waitset.attach_notification(bell).map_err(cause)?;
    let guards: Vec<(Member, WaitSetGuard<'_, '_, ipc::Service>)> = proxies
        .iter()
        .map(|(&m, p)| waitset.attach_notification(&p.own.listener).map(|g| (m, g)))
        .collect::<Result<_, _>>()
        .map_err(cause)?;
    loop {
        let (mut woken, mut rung) = (Vec::new(), false);
        waitset
            .wait_and_process_once(|id| {
                if id.has_event_from(&bell_guard) {
                    rung = true;
                }
                woken.extend(guards.iter().filter(|(_, g)| id.has_event_from(g)).map(|(m, _)| *m));
                CallbackProgression::Continue
            })
            .map_err(cause)?;
        for m in woken {
            let proxy = &proxies[&m];
            let _ = proxy.own.listener.try_wait(|_| {});
            let Some((_, publisher)) = &proxy.to else { continue };
            while let Some(sample) = proxy.own.subscriber.receive().map_err(cause)? {
                encode(&(*sample.user_header()).into(), sample.payload(), bytes);
                if let Err(e) = publisher.put(bytes.clone()).wait() {
                    tracing::warn!(member = %m, "gateway: cannot forward: {e}");
                }
            }
        }
        if rung {
            let _ = bell.try_wait(|_| {});
            let r = shared.lock();
            if r.stop || r.wanted != version {
                return Ok(());
            }
        }
    }
}
