//! One conformance suite for every transport (STYLE.md habit 4): the same
//! checks run over memory, over iceoryx2 and over Zenoh.

use std::time::Duration;

use crate::keys::Ephemeral;
use crate::zenoh::{Mode, Security, ZenohBus, ZenohConfig};
use twinlayer_ipc::{IpcEndpoint, Limits, RunBus, create_services};
use twinlayer_wire::mailbox::{Mailbox, WaitError};
use twinlayer_wire::mem::MemBus;
use twinlayer_wire::msg::{Header, Kind, Member};
use twinlayer_wire::protocol::Ring;
use twinlayer_wire::transport::{Endpoint, OpenError, SendError};

const SHORT: Duration = Duration::from_millis(50);

/// A way to make a set of connected endpoints.
trait Fabric {
    type E: Endpoint;
    fn endpoints(&mut self, members: &[Member]) -> Vec<Self::E>;
    /// Puts a raw, unchecked message from `from` into `to`'s inbox.
    fn inject(&mut self, from: &mut Self::E, to: Member, header: Header, payload: &[f64]);
}

struct Mem(MemBus);

impl Fabric for Mem {
    type E = twinlayer_wire::mem::MemEndpoint;
    fn endpoints(&mut self, members: &[Member]) -> Vec<Self::E> {
        members.iter().map(|&m| self.0.endpoint(m, 0)).collect()
    }

    fn inject(&mut self, _from: &mut Self::E, to: Member, header: Header, payload: &[f64]) {
        self.0.inject(to, header, payload.to_vec());
    }
}

/// An iceoryx2 run of its own per test; its files are removed on drop.
struct Ipc {
    bus: RunBus,
    _services: Option<twinlayer_ipc::Services>,
    _creator: Option<iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>>,
}

impl Ipc {
    fn new(test: &str) -> Self {
        let id = format!("conformance-{test}-{}", std::process::id());
        Self { bus: RunBus::new(&id).unwrap(), _services: None, _creator: None }
    }
}

impl Drop for Ipc {
    fn drop(&mut self) {
        self._services = None;
        self._creator = None;
        self.bus.remove_files();
    }
}

impl Fabric for Ipc {
    type E = IpcEndpoint;
    fn endpoints(&mut self, members: &[Member]) -> Vec<Self::E> {
        let creator = self.bus.node(Member::ORCHESTRATOR).unwrap();
        let limits = Limits { senders: 8, few_senders: 8, nodes: 16, max_len: 64, buffer: 8 };
        self._services = Some(create_services(&creator, members, limits).unwrap());
        self._creator = Some(creator);
        members.iter().map(|&m| IpcEndpoint::open(self.bus.node(m).unwrap(), m, 0, 64).unwrap()).collect()
    }

    fn inject(&mut self, from: &mut Self::E, to: Member, header: Header, payload: &[f64]) {
        from.send_raw(to, header, payload).unwrap();
    }
}

/// A QUIC endpoint (TLS 1.3) on a free port of loopback, and keys of its own for it
/// (mutual TLS, as between hosts; removed when dropped).
fn loopback_quic() -> (String, Ephemeral) {
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    (format!("quic/127.0.0.1:{port}"), Ephemeral::new(&std::env::temp_dir()).unwrap())
}

/// A Zenoh network of its own per test, on loopback only: a router on a
/// free port of 127.0.0.1 and one client session per endpoint, so every
/// message crosses a real QUIC connection with mutual TLS (as between hosts) and the router.
struct Zenoh {
    router: Option<crate::zenoh::ZenohBus>,
    endpoint: String,
    keys: Ephemeral,
}

impl Zenoh {
    fn new() -> Self {
        let (endpoint, keys) = loopback_quic();
        let config = ZenohConfig {
            mode: Mode::Router,
            listen: vec![endpoint.clone()],
            connect: vec![],
            security: Security::Tls(keys.keys().clone()),
        };
        Self { router: Some(ZenohBus::open("conformance", &[], &config).unwrap()), endpoint, keys }
    }
}

impl Fabric for Zenoh {
    type E = crate::zenoh::ZenohEndpoint;
    fn endpoints(&mut self, members: &[Member]) -> Vec<Self::E> {
        let config = ZenohConfig {
            mode: Mode::Client,
            listen: vec![],
            connect: vec![self.endpoint.clone()],
            security: Security::Tls(self.keys.keys().clone()),
        };
        let mut eps: Vec<Self::E> = members
            .iter()
            .map(|&m| ZenohBus::open("conformance", members, &config).unwrap().endpoint(m, 0).unwrap())
            .collect();
        // Every inbox known to every sender before anything is sent.
        for ep in &mut eps {
            for &to in members {
                assert!(ep.connect(to, Duration::from_secs(10)).unwrap(), "{to}'s inbox is not known");
            }
        }
        eps
    }

    fn inject(&mut self, from: &mut Self::E, to: Member, header: Header, payload: &[f64]) {
        let mut bytes = Vec::new();
        twinlayer_wire::bytes::encode(&header, payload, &mut bytes);
        from.send_bytes(to, &bytes).unwrap();
    }
}

impl Drop for Zenoh {
    fn drop(&mut self) {
        self.router = None;
    }
}

/// Two hosts, each an iceoryx2 namespace of its own with its gateway, joined
/// by Zenoh through a router on loopback (in the first host's gateway, as
/// the orchestrator's): members alternate between the hosts, so most
/// messages go member → iceoryx2 → gateway → Zenoh → gateway → iceoryx2 →
/// member, and some stay on one host. Every send rings, as for members
/// beside a gateway.
struct Gateways {
    hosts: Vec<(RunBus, Option<twinlayer_ipc::Services>, Option<crate::gateway::Gateway>)>,
    endpoint: String,
    keys: Ephemeral,
    key: String,
    creators: Vec<iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>>,
}

impl Gateways {
    fn new(test: &str) -> Self {
        let (endpoint, keys) = loopback_quic();
        let hosts = ["a", "b"]
            .iter()
            .map(|h| (RunBus::new(&format!("gateways-{test}-{}-{h}", std::process::id())).unwrap(), None, None))
            .collect();
        Self { hosts, endpoint, keys, key: format!("gw{}", std::process::id()), creators: vec![] }
    }
}

impl Drop for Gateways {
    fn drop(&mut self) {
        // The client host's first: a Zenoh router closed while a client is
        // still connected waits out its close timeout (10 s) for that face.
        for (bus, services, gateway) in self.hosts.iter_mut().rev() {
            *gateway = None;
            *services = None;
            let _ = bus;
        }
        self.creators.clear();
        for (bus, _, _) in &self.hosts {
            bus.remove_files();
        }
    }
}

impl Fabric for Gateways {
    type E = IpcEndpoint;
    fn endpoints(&mut self, members: &[Member]) -> Vec<Self::E> {
        use crate::gateway::{Gateway, Session};
        let host_of = |i: usize| i % 2;
        let limits = Limits { senders: 8, few_senders: 8, nodes: 16, max_len: 64, buffer: 8 };
        for (h, (bus, services, gateway)) in self.hosts.iter_mut().enumerate() {
            let creator = bus.node(Member::ORCHESTRATOR).unwrap();
            *services = Some(create_services(&creator, members, limits).unwrap());
            self.creators.push(creator);
            let session = if h == 0 {
                let config = ZenohConfig {
                    mode: Mode::Router,
                    listen: vec![self.endpoint.clone()],
                    connect: vec![],
                    security: Security::Tls(self.keys.keys().clone()),
                };
                Session::Use(ZenohBus::open(&self.key, &[], &config).unwrap())
            } else {
                let config = ZenohConfig {
                    mode: Mode::Client,
                    listen: vec![],
                    connect: vec![self.endpoint.clone()],
                    security: Security::Tls(self.keys.keys().clone()),
                };
                Session::Open { key: self.key.clone(), config }
            };
            let g = Gateway::start(bus, session, members, 64).unwrap();
            for (i, &m) in members.iter().enumerate() {
                if host_of(i) == h {
                    g.here(m, 0).unwrap();
                }
            }
            *gateway = Some(g);
        }
        // Every inbox known on the other host before anything is sent.
        for (i, &m) in members.iter().enumerate() {
            let other = self.hosts[1 - host_of(i)].2.as_ref().unwrap();
            other.reach(m, 0, Duration::from_secs(10)).unwrap();
        }
        members
            .iter()
            .enumerate()
            .map(|(i, &m)| {
                let bus = &self.hosts[host_of(i)].0;
                IpcEndpoint::open(bus.node(m).unwrap(), m, 0, 64).unwrap().placed(twinlayer_ipc::Placement::Alone)
            })
            .collect()
    }

    fn inject(&mut self, from: &mut Self::E, to: Member, header: Header, payload: &[f64]) {
        from.send_raw(to, header, payload).unwrap();
    }
}

fn exact_delivery_and_order<F: Fabric>(f: &mut F) {
    let [a, b] = [Member::twin(1), Member::ATTACKER];
    let mut eps = f.endpoints(&[a, b]);
    let (mut ea, mut eb) = (eps.remove(0), eps.remove(0));
    let values = [0.1, -0.0, f64::MIN_POSITIVE / 4.0, 1e308, f64::NAN];
    ea.send(b, Kind::TwinOutput, 7, &values).unwrap();
    ea.send(b, Kind::Done, 8, &[]).unwrap();
    let m = eb.recv(Duration::from_secs(2)).unwrap().expect("delivered");
    assert_eq!((m.kind, m.from, m.k, m.incarnation), (Kind::TwinOutput, a, 7, 0));
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&m.payload), bits(&values), "payload bits, NaN and -0 included");
    let m = eb.recv(Duration::from_secs(2)).unwrap().expect("second");
    assert_eq!((m.kind, m.k, m.payload.len()), (Kind::Done, 8, 0), "in order from one sender");
    assert!(eb.recv(SHORT).unwrap().is_none(), "nothing more: the wait times out");
}

fn many_senders_one_inbox<F: Fabric>(f: &mut F) {
    let members: Vec<Member> = (1..=5).map(Member::agent).chain([Member::ATTACKER]).collect();
    let mut eps = f.endpoints(&members);
    let mut inbox = eps.pop().unwrap();
    for (i, e) in eps.iter_mut().enumerate() {
        e.send(Member::ATTACKER, Kind::Command, 1, &[i as f64]).unwrap();
    }
    let mut got: Vec<u32> = (0..5).map(|_| inbox.recv(Duration::from_secs(2)).unwrap().unwrap().from.id).collect();
    got.sort_unstable();
    assert_eq!(got, vec![1, 2, 3, 4, 5]);
}

fn unknown_member_is_an_error<F: Fabric>(f: &mut F) {
    let mut eps = f.endpoints(&[Member::LEADER]);
    let err = eps[0].send(Member::twin(9), Kind::Tick, 1, &[]).unwrap_err();
    assert!(matches!(err, SendError::Connect(OpenError::NoSuchMember(m)) if m == Member::twin(9)), "{err}");
}

fn mailbox_keeps_early_drops_stale<F: Fabric>(f: &mut F) {
    let [o, t] = [Member::ORCHESTRATOR, Member::twin(2)];
    let mut eps = f.endpoints(&[o, t]);
    let (mut eo, et) = (eps.remove(0), eps.remove(0));
    let mut mb = Mailbox::new(et, SHORT);
    eo.send(t, Kind::Tick, 3, &[]).unwrap(); // early
    eo.send(t, Kind::Tick, 1, &[]).unwrap(); // stale by the time it is read
    eo.send(t, Kind::Tick, 2, &[]).unwrap(); // wanted
    eo.send(t, Kind::Tick, 3, &[]).unwrap(); // duplicate of the early one
    let m = mb.wait(Kind::Tick, Some(o), 2, &mut || true).unwrap();
    assert_eq!(m.k, 2);
    let m = mb.wait(Kind::Tick, Some(o), 3, &mut || true).unwrap();
    assert_eq!(m.k, 3, "kept from before");
    assert!(mb.stale() >= 1, "the message for step 1 was dropped");
    eo.send(t, Kind::Stop, 0, &[]).unwrap();
    assert!(matches!(mb.wait(Kind::Tick, None, 4, &mut || true), Err(WaitError::Stopped)));
    let mut polls = 0;
    let r = mb.wait(Kind::Tick, None, 4, &mut || {
        polls += 1;
        polls < 3
    });
    assert!(matches!(r, Err(WaitError::Orphaned)), "a wait asks go_on() at every poll");
}

fn malformed_messages_are_skipped<F: Fabric>(f: &mut F) {
    let [a, b] = [Member::LEADER, Member::ATTACKER];
    let mut eps = f.endpoints(&[a, b]);
    let (mut ea, mut eb) = (eps.remove(0), eps.remove(0));
    let good = Header::new(Kind::LeaderOutput, a, 0, 1, 0);
    f.inject(&mut ea, b, Header { kind: 999, ..good }, &[1.0]);
    f.inject(&mut ea, b, Header { role: 42, ..good }, &[1.0]);
    ea.send(b, Kind::LeaderOutput, 1, &[0.5]).unwrap();
    let m = eb.recv(Duration::from_secs(2)).unwrap().expect("the good message after the bad ones");
    assert_eq!((m.kind, m.payload.as_slice()), (Kind::LeaderOutput, &[0.5][..]));
    assert_eq!(eb.malformed(), 2, "both malformed messages were counted, none was delivered");
}

fn resend_replays_the_history<F: Fabric>(f: &mut F) {
    let [o, a, b] = [Member::ORCHESTRATOR, Member::ATTACKER, Member::twin(1)];
    let mut eps = f.endpoints(&[o, a, b]);
    let (mut eo, ea, mut eb) = (eps.remove(0), eps.remove(0), eps.remove(0));
    let mut ma = Mailbox::new(ea, SHORT);
    ma.send(b, Kind::Delivery, 1, &[1.0]).unwrap();
    ma.send_as(Ring::Quiet, b, Kind::Delivery, 2, &[2.0]).unwrap();
    for _ in 0..2 {
        eb.recv(Duration::from_secs(2)).unwrap().expect("original");
    }
    // twin-1 was respawned for step 2: the attacker resends what it sent for k ≥ 2.
    let mut resend = Vec::new();
    // (Its incarnation stays 0 here: the endpoints are all incarnation 0's.)
    twinlayer_wire::payload::Payload::encode(
        &twinlayer_wire::payload::Resend { member: b, incarnation: 0 },
        &mut resend,
    );
    eo.send(a, Kind::Resend, 2, &resend).unwrap();
    eo.send(a, Kind::Tick, 3, &[]).unwrap();
    ma.wait(Kind::Tick, Some(o), 3, &mut || true).unwrap();
    let m = eb.recv(Duration::from_secs(2)).unwrap().expect("resent");
    assert_eq!((m.kind, m.k, m.payload.as_slice()), (Kind::Delivery, 2, &[2.0][..]));
    assert!(eb.recv(SHORT).unwrap().is_none(), "only steps ≥ 2 are resent");
}

fn epochs_separate_models<F: Fabric>(f: &mut F) {
    let [o, a, b] = [Member::ORCHESTRATOR, Member::ATTACKER, Member::twin(1)];
    let mut eps = f.endpoints(&[o, a, b]);
    let (mut eo, mut ea, eb) = (eps.remove(0), eps.remove(0), eps.remove(0));
    let mut mb = Mailbox::new(eb, SHORT);
    // A delivery of the next epoch arrives before the member got there: kept, not used.
    ea.set_epoch(1);
    ea.send(b, Kind::Delivery, 5, &[1.5]).unwrap();
    ea.set_epoch(0);
    ea.send(b, Kind::Delivery, 5, &[0.5]).unwrap();
    let m = mb.wait(Kind::Delivery, Some(a), 5, &mut || true).unwrap();
    assert_eq!((m.epoch, m.payload.as_slice()), (0, &[0.5][..]), "epoch 0 counts in epoch 0");
    // The orchestrator's Reload ends any wait and moves the member on.
    eo.set_epoch(1);
    eo.send(b, Kind::Reload, 5, &[1.0]).unwrap();
    match mb.wait(Kind::Actuation, Some(a), 5, &mut || true) {
        Err(WaitError::Reload { epoch: 1, from: 5 }) => {}
        other => panic!("expected a reload, got {other:?}"),
    }
    assert_eq!(mb.epoch(), 1);
    // In epoch 1: the kept epoch-1 delivery counts; a late epoch-0 one is stale.
    ea.send(b, Kind::Delivery, 6, &[0.6]).unwrap();
    let stale = mb.stale();
    let m = mb.wait(Kind::Delivery, Some(a), 5, &mut || true).unwrap();
    assert_eq!((m.epoch, m.payload.as_slice()), (1, &[1.5][..]));
    assert!(
        mb.wait(Kind::Delivery, Some(a), 6, &mut {
            let mut n = 0;
            move || {
                n += 1;
                n < 3
            }
        })
        .is_err()
    );
    assert_eq!(mb.stale(), stale + 1, "the epoch-0 message was dropped as stale");
    // Messages sent now carry epoch 1.
    mb.send(a, Kind::Reference, 6, &[2.0]).unwrap();
    let m = ea.recv(Duration::from_secs(2)).unwrap().expect("sent");
    assert_eq!(m.epoch, 1);
}

fn earlier_incarnations_are_fenced<F: Fabric>(f: &mut F) {
    let [o, a, b] = [Member::ORCHESTRATOR, Member::ATTACKER, Member::twin(1)];
    let mut eps = f.endpoints(&[o, a, b]);
    let (mut eo, mut ea, eb) = (eps.remove(0), eps.remove(0), eps.remove(0));
    let mut mb = Mailbox::new(eb, SHORT);
    // The attacker's incarnation 0 sent for step 7 before it was replaced: kept early.
    f.inject(&mut ea, b, Header::new(Kind::Delivery, a, 0, 7, 0), &[0.7]);
    f.inject(&mut ea, b, Header::new(Kind::Delivery, a, 0, 5, 0), &[0.5]);
    assert_eq!(mb.wait(Kind::Delivery, Some(a), 5, &mut || true).unwrap().payload[..], [0.5]);
    // The orchestrator says the attacker is now its incarnation 1, from step 6;
    // its new process's step-8 message came before the word (and after the
    // old one's, kept): the new one stays, the fence takes the old.
    let stale = mb.stale();
    f.inject(&mut ea, b, Header::new(Kind::Delivery, a, 0, 8, 0), &[0.8]);
    f.inject(&mut ea, b, Header::new(Kind::Delivery, a, 1, 8, 0), &[1.8]);
    let mut resend = Vec::new();
    twinlayer_wire::payload::Payload::encode(
        &twinlayer_wire::payload::Resend { member: a, incarnation: 1 },
        &mut resend,
    );
    eo.send(b, Kind::Resend, 6, &resend).unwrap();
    eo.send(b, Kind::Tick, 6, &[]).unwrap();
    mb.wait(Kind::Tick, Some(o), 6, &mut || true).unwrap();
    // The old process goes on sending (cut off, then back): nothing of it counts.
    f.inject(&mut ea, b, Header::new(Kind::Delivery, a, 0, 6, 0), &[0.6]);
    f.inject(&mut ea, b, Header::new(Kind::Delivery, a, 1, 6, 0), &[1.6]);
    f.inject(&mut ea, b, Header::new(Kind::Delivery, a, 1, 7, 0), &[1.7]);
    assert_eq!(mb.wait(Kind::Delivery, Some(a), 6, &mut || true).unwrap().payload[..], [1.6]);
    assert_eq!(
        mb.wait(Kind::Delivery, Some(a), 7, &mut || true).unwrap().payload[..],
        [1.7],
        "the kept 0.7 was fenced"
    );
    let mut polls = 0;
    let mut patience = move || {
        polls += 1;
        polls < 40
    };
    let kept = mb.wait(Kind::Delivery, Some(a), 8, &mut patience).expect("the new process's step-8 message was kept");
    assert_eq!(kept.payload[..], [1.8]);
    assert_eq!(mb.stale(), stale + 3, "the old incarnation's kept and late messages were counted as dropped");
}

macro_rules! conformance {
    ($name:ident, $check:ident) => {
        mod $name {
            use super::*;

            /// Over memory.
            #[test]
            fn mem() {
                $check(&mut Mem(MemBus::new()));
            }

            /// Over iceoryx2, with the run's files removed afterwards.
            #[test]
            fn ipc() {
                let mut f = Ipc::new(stringify!($name));
                $check(&mut f);
                drop(f);
            }

            /// Over Zenoh, through a router on loopback, over mutual TLS.
            #[test]
            fn zenoh() {
                $check(&mut Zenoh::new());
            }

            /// Over iceoryx2 on two hosts joined by their gateways.
            #[test]
            fn gateways() {
                $check(&mut Gateways::new(stringify!($name)));
            }
        }
    };
}

conformance!(exact_delivery, exact_delivery_and_order);
conformance!(many_senders, many_senders_one_inbox);
conformance!(unknown_member, unknown_member_is_an_error);
conformance!(mailbox, mailbox_keeps_early_drops_stale);
conformance!(malformed, malformed_messages_are_skipped);
conformance!(resend, resend_replays_the_history);
conformance!(epochs, epochs_separate_models);
conformance!(fencing, earlier_incarnations_are_fenced);

/// Guards shared-memory hygiene: once every port and node of a run is gone and
/// its files are removed, nothing of it is left in /dev/shm or under its root.
#[test]
fn ipc_run_leaves_nothing_behind() {
    let mut f = Ipc::new("hygiene");
    let bus = f.bus.clone();
    {
        let mut eps = f.endpoints(&[Member::LEADER, Member::ATTACKER]);
        eps[0].send(Member::ATTACKER, Kind::LeaderOutput, 1, &[0.5]).unwrap();
        assert!(!bus.shm_files().is_empty(), "the run uses shared memory under its own prefix");
    }
    drop(f);
    assert_eq!(bus.shm_files(), Vec::<std::path::PathBuf>::new());
    assert!(!bus.root().exists());
}

/// Guards the doorbell's protocol under load (DESIGN.md §8): three senders,
/// threads of their own with nodes of their own, answer each of 2000 rounds'
/// ringing tick with a counted done; the receiver awaits each round's three
/// with `expect`, so it sleeps until the last of them. No wake-up is lost:
/// a lost one would leave a wait to its timeout (10 s) and return nothing,
/// which fails here. Ticks and dones race the receiver's sleep every round.
#[test]
fn counted_messages_wake_their_receiver_and_none_is_lost() {
    let mut f = Ipc::new("counted");
    let senders = [Member::LEADER, Member::ATTACKER, Member::twin(1)];
    let all = [&[Member::ORCHESTRATOR][..], &senders[..]].concat();
    let mut eps = f.endpoints(&all);
    let mut clock = eps.remove(0);
    drop(eps);
    const ROUNDS: u64 = 2000;
    const LONG: Duration = Duration::from_secs(10);
    let bus = f.bus.clone();
    let threads: Vec<_> = senders
        .iter()
        .map(|&m| {
            let bus = bus.clone();
            std::thread::spawn(move || {
                let mut ep = IpcEndpoint::open(bus.node(m).unwrap(), m, 0, 64).unwrap();
                // Subscribed: ticks sent from now on reach it.
                ep.send(Member::ORCHESTRATOR, Kind::Hello, 0, &[]).unwrap();
                loop {
                    let t = ep.recv(LONG).unwrap().expect("a tick, not a lost wake-up");
                    if t.kind == Kind::Stop {
                        return;
                    }
                    ep.send_as(Ring::Counted, Member::ORCHESTRATOR, Kind::Done, t.k, &[t.k as f64]).unwrap();
                }
            })
        })
        .collect();
    for _ in &senders {
        assert_eq!(clock.recv(LONG).unwrap().expect("a hello").kind, Kind::Hello);
    }
    for k in 0..ROUNDS {
        for &m in &senders {
            clock.send(m, Kind::Tick, k, &[]).unwrap();
        }
        let mut missing = senders.len();
        while missing > 0 {
            clock.expect(missing);
            let m = clock.recv(LONG).unwrap().expect("a done, not a lost wake-up");
            assert_eq!((m.kind, m.k, m.payload.as_slice()), (Kind::Done, k, &[k as f64][..]));
            missing -= 1;
        }
    }
    for &m in &senders {
        clock.send(m, Kind::Stop, 0, &[]).unwrap();
    }
    for t in threads {
        t.join().unwrap();
    }
}

/// Guards the Zenoh wire format: bytes that are not a header and whole f64
/// values (too short, a ragged length) are counted and skipped, and the next
/// good message still arrives.
#[test]
fn zenoh_skips_bytes_that_are_no_message() {
    let mut f = Zenoh::new();
    let [a, b] = [Member::LEADER, Member::ATTACKER];
    let mut eps = f.endpoints(&[a, b]);
    let (mut ea, mut eb) = (eps.remove(0), eps.remove(0));
    ea.send_bytes(b, &[1, 2, 3]).unwrap();
    let mut ragged = Vec::new();
    twinlayer_wire::bytes::encode(&Header::new(Kind::Tick, a, 0, 1, 0), &[1.0], &mut ragged);
    ragged.push(0);
    ea.send_bytes(b, &ragged).unwrap();
    ea.send(b, Kind::LeaderOutput, 2, &[0.25]).unwrap();
    let m = eb.recv(Duration::from_secs(5)).unwrap().expect("the good message");
    assert_eq!((m.kind, m.k, m.payload.as_slice()), (Kind::LeaderOutput, 2, &[0.25][..]));
    assert_eq!(eb.malformed(), 2);
}

/// Guards the gateways' routes: a member started again on the other host
/// (its host lost) is reached there at its new incarnation, from both hosts,
/// at once; its old process, still alive on the first host, gets nothing
/// more from the other; a member's inbox is reached from another host only
/// once subscribed there; a joiner whose services do not exist yet is refused with the
/// reason, and is reached once they do; and once the gateways and ports are gone nothing is left in
/// /dev/shm.
#[test]
fn gateways_follow_a_member_to_another_host() {
    let mut f = Gateways::new("moved");
    let [o, x, y] = [Member::ORCHESTRATOR, Member::agent(1), Member::twin(1)];
    // o and y on host a, x on host b.
    let mut eps = f.endpoints(&[o, x, y]);
    let (mut eo, mut old_x, mut ey) = (eps.remove(0), eps.remove(0), eps.remove(0));
    eo.send(x, Kind::Tick, 1, &[]).unwrap();
    assert_eq!(old_x.recv(Duration::from_secs(5)).unwrap().expect("across").k, 1);
    // x is now incarnation 1, on host a.
    f.hosts[0].2.as_ref().unwrap().here(x, 1).unwrap();
    f.hosts[1].2.as_ref().unwrap().elsewhere(x, 1).unwrap();
    let bus_a = f.hosts[0].0.clone();
    let mut new_x = IpcEndpoint::open(bus_a.node(x).unwrap(), x, 1, 64).unwrap();
    eo.send(x, Kind::Tick, 2, &[]).unwrap();
    ey.send(x, Kind::Reference, 2, &[0.5]).unwrap();
    let mut got: Vec<(Kind, u64)> =
        (0..2).map(|_| new_x.recv(Duration::from_secs(5)).unwrap().map(|m| (m.kind, m.k)).expect("here")).collect();
    got.sort_by_key(|(kind, _)| *kind as u32);
    assert_eq!(got, [(Kind::Tick, 2), (Kind::Reference, 2)]);
    // From host b, to x's new incarnation on host a.
    let bus_b = f.hosts[1].0.clone();
    let z = Member::agent(2);
    // A member that joins: its services first, on every host, then the routes.
    let err = f.hosts[0].2.as_ref().unwrap().add(&[z]).unwrap_err();
    assert!(matches!(err, crate::gateway::GatewayError::NoProxy { member, .. } if member == z), "{err}");
    assert!(err.to_string().contains("agent-2 has no inbox"), "{err}");
    let creator = bus_b.node(Member::ORCHESTRATOR).unwrap();
    let limits = Limits { senders: 8, few_senders: 8, nodes: 16, max_len: 64, buffer: 8 };
    let services = create_services(&creator, &[z], limits).unwrap();
    let creator_a = bus_a.node(Member::ORCHESTRATOR).unwrap();
    let services_a = create_services(&creator_a, &[z], limits).unwrap();
    f.hosts[0].2.as_ref().unwrap().add(&[z]).unwrap();
    f.hosts[1].2.as_ref().unwrap().add(&[z]).unwrap();
    // Nobody subscribes to its inbox yet: a start would wait, not send into nothing.
    let unreached = f.hosts[0].2.as_ref().unwrap().reach(z, 0, Duration::from_millis(200)).unwrap_err();
    assert!(matches!(unreached, crate::gateway::GatewayError::Unreached { member, .. } if member == z), "{unreached}");
    f.hosts[1].2.as_ref().unwrap().here(z, 0).unwrap();
    f.hosts[0].2.as_ref().unwrap().reach(z, 0, Duration::from_secs(10)).unwrap();
    let mut ez = IpcEndpoint::open(bus_b.node(z).unwrap(), z, 0, 64).unwrap().placed(twinlayer_ipc::Placement::Alone);
    f.hosts[1].2.as_ref().unwrap().reach(x, 1, Duration::from_secs(10)).unwrap();
    ez.send(x, Kind::Command, 3, &[3.0]).unwrap();
    let m = new_x.recv(Duration::from_secs(5)).unwrap().expect("from host b");
    assert_eq!((m.kind, m.from, m.payload.as_slice()), (Kind::Command, z, &[3.0][..]));
    // The old process hears its own host's members (z beside it), nothing of host a's.
    while let Some(m) = old_x.recv(SHORT).unwrap() {
        assert_eq!(m.from, z, "the old process got {:?} from {} after the move", m.kind, m.from);
    }
    drop((eo, old_x, ey, new_x, ez, services, services_a, creator, creator_a));
    let buses = [bus_a, bus_b];
    drop(f);
    for bus in buses {
        assert_eq!(bus.shm_files(), Vec::<std::path::PathBuf>::new(), "{} left shared memory", bus.key());
    }
}

/// Runs `n` processes of this test binary's `test`, one after the other,
/// each with `f`'s run id in the environment variable `child` (what makes
/// the test play the child), and checks that each succeeded.
fn run_children(n: usize, test: &str, child: &str, f: &Ipc) {
    for _ in 0..n {
        let status = std::process::Command::new(std::env::current_exe().unwrap())
            .args(["--exact", &format!("conformance::{test}"), "--nocapture"])
            .env(child, f.bus.run_id())
            .stdout(std::process::Stdio::null())
            .status()
            .unwrap();
        assert!(status.success());
    }
}

/// Guards a member started again after several quick kills (finding: three
/// kill-all rounds in one second ended a run with iceoryx2's
/// `ExceedsMaxSupportedSubscribers`): with every receiving port of an inbox
/// held by dead processes of that member, opening it says so by name, and
/// [`RunBus::endpoint`] cleans the dead ones and opens it.
#[test]
fn an_inbox_held_by_dead_processes_is_cleaned_and_opened() {
    const CHILD: &str = "TWINLAYER_TEST_DEAD_RECEIVER";
    let x = Member::twin(1);
    if let Ok(run) = std::env::var(CHILD) {
        // The child: takes a receiving port and dies without giving it back.
        let bus = RunBus::new(&run).unwrap();
        let ep = IpcEndpoint::open(bus.node(x).unwrap(), x, 0, 64).unwrap();
        std::mem::forget(ep);
        std::process::exit(0);
    }
    let mut f = Ipc::new("dead-receivers");
    let _ = f.endpoints(&[Member::LEADER]);
    let creator = f.bus.node(Member::ORCHESTRATOR).unwrap();
    let limits = Limits { senders: 8, few_senders: 8, nodes: 16, max_len: 64, buffer: 8 };
    let services = create_services(&creator, &[x], limits).unwrap();
    run_children(twinlayer_ipc::SUBSCRIBERS, "an_inbox_held_by_dead_processes_is_cleaned_and_opened", CHILD, &f);
    let full = IpcEndpoint::open(f.bus.node(x).unwrap(), x, 1, 64).map(|_| ()).unwrap_err();
    assert!(matches!(full, OpenError::Taken { what: "subscriber", .. }), "{full}");
    assert!(full.to_string().contains("processes that ended and are still registered"), "{full}");
    let mut ep = f.bus.endpoint(x, 1, 64).expect("opened once the dead are cleaned");
    let mut leader = IpcEndpoint::open(f.bus.node(Member::LEADER).unwrap(), Member::LEADER, 0, 64).unwrap();
    leader.send(x, Kind::LeaderOutput, 1, &[0.5]).unwrap();
    assert_eq!(ep.recv(Duration::from_secs(5)).unwrap().expect("delivered").k, 1);
    drop((ep, leader, services, creator));
}

/// Guards the few sending ports a follower's inbox takes
/// ([`Limits::few_senders`], sized by `Protocol::senders_to`, so that a
/// follower's receive scans a few publisher slots, not one per member of
/// the run): with every one of them held by dead senders, opening one more
/// says so by name, and a live sender's first send to it cleans the dead
/// ones and gets through.
#[test]
fn an_inbox_whose_senders_died_is_cleaned_and_sent_to() {
    const CHILD: &str = "TWINLAYER_TEST_DEAD_SENDER";
    const FEW: usize = 2;
    let x = Member::twin(1);
    if let Ok(run) = std::env::var(CHILD) {
        // The child: takes a sending port to x and dies without giving it back.
        let bus = RunBus::new(&run).unwrap();
        let node = bus.node(Member::LEADER).unwrap();
        let peer = twinlayer_ipc::Peer::open(&node, x, 64).unwrap();
        std::mem::forget((peer, node));
        std::process::exit(0);
    }
    let f = Ipc::new("dead-senders");
    let creator = f.bus.node(Member::ORCHESTRATOR).unwrap();
    let limits = Limits { senders: 8, few_senders: FEW, nodes: 16, max_len: 64, buffer: 8 };
    assert_eq!((limits.senders_to(x), limits.senders_to(Member::ATTACKER)), (FEW, 8));
    let services = create_services(&creator, &[x, Member::ATTACKER], limits).unwrap();
    run_children(FEW, "an_inbox_whose_senders_died_is_cleaned_and_sent_to", CHILD, &f);
    let node = f.bus.node(Member::ATTACKER).unwrap();
    let full = twinlayer_ipc::Peer::open(&node, x, 64).map(|_| ()).unwrap_err();
    assert!(matches!(full, OpenError::Taken { what: "publisher", limit: FEW, .. }), "{full}");
    assert!(full.to_string().contains("twin-1's inbox are all taken (2)"), "{full}");
    drop(node);
    let mut ep = f.bus.endpoint(x, 1, 64).unwrap();
    let mut sender = IpcEndpoint::open(f.bus.node(Member::ATTACKER).unwrap(), Member::ATTACKER, 0, 64).unwrap();
    sender.send(x, Kind::Delivery, 1, &[0.5]).expect("sent once the dead are cleaned");
    assert_eq!(ep.recv(Duration::from_secs(5)).unwrap().expect("delivered").k, 1);
    drop((ep, sender, services, creator));
}
