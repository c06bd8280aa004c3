//! The Zenoh transport, for messages between hosts (DESIGN.md §9).
//!
//! A process opens one Zenoh session ([`ZenohBus`]) and an endpoint per
//! member on it ([`ZenohEndpoint`]). Every member's inbox is the key
//! `twinlayer/<run>/inbox/<member>`; a message is its [`Header`] and its f64
//! values in little-endian bytes, sent reliably and in order per sender
//! (TCP, congestion control *block*: nothing is dropped), unbatched
//! ("express": latency over throughput).
//!
//! Sessions connect only to the endpoints they are given: multicast and
//! gossip scouting are off, so a session never learns (or connects to) an
//! address nobody named. Which endpoints a session may use is its
//! [`Security`]'s decision: between hosts mutual TLS with the deployment's
//! keys ([`crate::keys`]), on one host a Unix socket in the owner-only runs'
//! folder, plain TCP only when asked for (`--insecure`).

use std::collections::{BTreeSet, HashMap};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use zenoh::Wait as _;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

use crate::keys::Keys;
use twinlayer_wire::bytes::{decode, encode};
use twinlayer_wire::msg::{Header, Kind, Member, Message};
use twinlayer_wire::protocol::Ring;
use twinlayer_wire::transport::{Cause, Endpoint, OpenError, RecvError, SendError};

/// How long a silent link lives, in milliseconds (keep-alives go every
/// quarter of it): the time to notice a host cut off, against false alarms
/// on a machine too loaded to send a keep-alive in time.
pub const LEASE_MS: u64 = 3000;

/// How long a send may wait on a full link queue before the link is closed,
/// in milliseconds (the clock's default step deadline is 2 s).
pub const BLOCK_BEFORE_CLOSE_MS: u64 = 100;

/// Where a session listens and whom it connects to, in Zenoh's endpoint
/// syntax (`quic/10.0.0.2:7447`, `unixsock-stream//run/user/1000/x.sock`),
/// and how its links are secured.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ZenohConfig {
    /// `router` (routes for the clients connected to it) or `client` (all
    /// its traffic through the router it connects to); `peer` otherwise.
    pub mode: Mode,
    /// Endpoints to listen on (none: listen nowhere).
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Which endpoints it may use, and the keys of its TLS links.
    pub security: Security,
}

/// How a session's links are secured; it decides which endpoints a session
/// may use at all ([`Security::check`]).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Security {
    /// Unix sockets only (`unixsock-stream/PATH`), in a folder only this user
    /// may enter (the runs' folder): on one host, for this user's processes.
    #[default]
    Local,
    /// Mutual TLS 1.3 over QUIC (`quic/ADDR:PORT`) with this host's keys: every byte
    /// encrypted, every peer proving itself with a certificate of the
    /// deployment's authority, and dialled peers proving the name or address
    /// they were dialled by. Unix sockets too.
    Tls(Keys),
    /// Plain TCP (`tcp/ADDR:PORT`), asked for by `--insecure`: nothing
    /// encrypted, anyone who reaches the port admitted. Unix sockets too.
    Insecure,
}

/// Why a session may not use an endpoint.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EndpointError {
    /// A TCP endpoint without `--insecure`.
    #[error(
        "`{0}` is plain TCP (everything in clear, anyone who reaches it admitted): name it `quic/…` and give --keys DIR, or add --insecure in a closed lab"
    )]
    Cleartext(String),
    /// A QUIC (TLS) endpoint without keys.
    #[error(
        "`{0}` is TLS, which needs this host's keys: give --keys DIR (make them with `twinlayer keys init CA_DIR` and `twinlayer keys issue NAME --dir CA_DIR --address ADDR`)"
    )]
    NoKeys(String),
    /// A QUIC (TLS) endpoint with `--insecure`.
    #[error("`{0}` is TLS but --insecure asks for plain TCP: name it `tcp/…`, or give --keys DIR instead")]
    Mixed(String),
    /// Neither TCP, TLS nor a Unix socket.
    #[error("`{0}` is not an endpoint twinlayer uses: `quic/ADDR:PORT` (or `tcp/ADDR:PORT` with --insecure)")]
    Unknown(String),
    /// Zenoh's TLS over TCP, which stalls.
    #[error(
        "`{0}` is Zenoh's TLS over TCP, whose links stall messages for seconds under a run's traffic (zenoh 1.10: measured 44 steps/s with 77 members respawned for missed deadlines, against 1 000 over QUIC): name it `quic/…` (mutual TLS 1.3 as well)"
    )]
    TlsOverTcp(String),
}

impl Security {
    /// Whether a session secured so may use `endpoint`.
    pub fn check(&self, endpoint: &str) -> Result<(), EndpointError> {
        let scheme = endpoint.split_once('/').map_or("", |(s, _)| s);
        let owned = || endpoint.to_owned();
        match (scheme, self) {
            ("unixsock-stream", _) | ("quic", Self::Tls(_)) | ("tcp", Self::Insecure) => Ok(()),
            ("tls", _) => Err(EndpointError::TlsOverTcp(owned())),
            ("tcp", _) => Err(EndpointError::Cleartext(owned())),
            ("quic", Self::Insecure) => Err(EndpointError::Mixed(owned())),
            ("quic", Self::Local) => Err(EndpointError::NoKeys(owned())),
            _ => Err(EndpointError::Unknown(owned())),
        }
    }

    /// The scheme of the network endpoints of a session secured so (`tls`,
    /// or `tcp` when insecure; none for a local one).
    pub fn scheme(&self) -> Option<&'static str> {
        match self {
            Self::Local => None,
            Self::Tls(_) => Some("quic"),
            Self::Insecure => Some("tcp"),
        }
    }
}

/// The endpoint of a Unix socket at `path`.
pub fn unix_endpoint(path: &std::path::Path) -> String {
    format!("unixsock-stream/{}", path.display())
}

/// A Unix socket's path is at most this long (`sun_path`, less its NUL).
pub const UNIX_PATH_MAX: usize = 107;

/// A Zenoh session's role in the network.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Mode {
    /// Routes between the sessions connected to it.
    Router,
    /// Talks to the sessions it connects to, and those that connect to it.
    #[default]
    Peer,
    /// All its traffic goes through the router it connects to.
    Client,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Self::Router => "router",
            Self::Peer => "peer",
            Self::Client => "client",
        }
    }
}

fn zenoh_config(c: &ZenohConfig) -> Result<zenoh::Config, Cause> {
    for endpoint in c.listen.iter().chain(&c.connect) {
        c.security.check(endpoint)?;
    }
    let quoted = |v: &str| serde_json::to_string(v).expect("strings serialise");
    let list = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", &format!("\"{}\"", c.mode.name()))?;
    config.insert_json5("scouting/multicast/enabled", "false")?;
    config.insert_json5("scouting/gossip/enabled", "false")?;
    config.insert_json5("listen/endpoints", &list(&c.listen))?;
    config.insert_json5("connect/endpoints", &list(&c.connect))?;
    // A link silent for LEASE_MS is declared dead: a host cut off is noticed
    // (and its liveliness tokens withdrawn) in about that time, not Zenoh's 10 s.
    config.insert_json5("transport/link/tx/lease", &LEASE_MS.to_string())?;
    // Messages are never dropped (congestion control *block*); a link whose
    // queue stays full that long — a session cut off, its buffers full — is
    // closed, rather than holding up every message through this session (a
    // router forwards for all) for Zenoh's default 5 s, past the clock's deadline.
    config.insert_json5(
        "transport/link/tx/queue/congestion_control/block/wait_before_close",
        &(BLOCK_BEFORE_CLOSE_MS * 1000).to_string(),
    )?;
    // Fail at once when a named endpoint cannot be reached, rather than retry forever.
    config.insert_json5("connect/timeout_ms", "5000")?;
    config.insert_json5("connect/exit_on_failure", "true")?;
    if let Security::Tls(keys) = &c.security {
        let path = |p: std::path::PathBuf| quoted(&p.display().to_string());
        let tls = "transport/link/tls";
        // Whom to trust, and who this is, whether it listens or dials.
        config.insert_json5(&format!("{tls}/root_ca_certificate"), &path(keys.ca()))?;
        for side in ["listen", "connect"] {
            config.insert_json5(&format!("{tls}/{side}_private_key"), &path(keys.key()))?;
            config.insert_json5(&format!("{tls}/{side}_certificate"), &path(keys.cert()))?;
        }
        // Both ends prove themselves, and a dialled peer the name it was dialled by.
        config.insert_json5(&format!("{tls}/enable_mtls"), "true")?;
        config.insert_json5(&format!("{tls}/verify_name_on_connect"), "true")?;
    }
    Ok(config)
}

/// The members of a run, shared by the sessions that send to them (a
/// member that joins is added once for all).
pub type Members = Arc<RwLock<BTreeSet<Member>>>;

/// One process's Zenoh session for a run.
#[derive(Clone)]
pub struct ZenohBus {
    session: zenoh::Session,
    run: Arc<str>,
    members: Members,
}

impl ZenohBus {
    /// Opens a session for run `run` (a key: letters, digits, `-`, `_`)
    /// whose members are `members`.
    pub fn open(run: &str, members: &[Member], config: &ZenohConfig) -> Result<Self, OpenError> {
        Self::open_shared(run, Arc::new(RwLock::new(members.iter().copied().collect())), config)
    }

    /// Like [`ZenohBus::open`], with a member list shared with other sessions.
    pub fn open_shared(run: &str, members: Members, config: &ZenohConfig) -> Result<Self, OpenError> {
        let fail = |source| OpenError::Namespace { key: run.to_owned(), source };
        let config = zenoh_config(config).map_err(fail)?;
        let session = zenoh::open(config).wait().map_err(fail)?;
        Ok(Self { session, run: run.into(), members })
    }

    /// Adds `members` to the run's (they join).
    pub fn register(&self, members: &[Member]) {
        if let Ok(mut m) = self.members.write() {
            m.extend(members.iter().copied());
        }
    }

    /// The inbox of incarnation `incarnation` of `m`: an incarnation's own,
    /// so that nothing sent to a member started again reaches (or waits on)
    /// an earlier process of it that is still alive somewhere.
    pub(crate) fn inbox(&self, m: Member, incarnation: u32) -> String {
        format!("twinlayer/{}/inbox/{m}/{incarnation}", self.run)
    }

    /// `me`'s endpoint, its inbox subscribed.
    pub fn endpoint(&self, me: Member, incarnation: u32) -> Result<ZenohEndpoint, OpenError> {
        let fail = |source| OpenError::Service { what: "zenoh inbox", member: me, source };
        let inbox = self.session.declare_subscriber(self.inbox(me, incarnation)).wait().map_err(fail)?;
        Ok(ZenohEndpoint {
            bus: self.clone(),
            me,
            incarnation,
            epoch: 0,
            inbox,
            peers: HashMap::new(),
            incarnations: HashMap::new(),
            malformed: 0,
            killed: None,
        })
    }

    /// The Zenoh session, for what the endpoints do not do (queries,
    /// liveliness, the host daemon's requests).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }
}

/// A member's endpoint over Zenoh.
pub struct ZenohEndpoint {
    bus: ZenohBus,
    me: Member,
    incarnation: u32,
    epoch: u64,
    inbox: Subscriber<FifoChannelHandler<Sample>>,
    peers: HashMap<Member, Publisher<'static>>,
    /// The incarnation of each peer started again (the others: 0).
    incarnations: HashMap<Member, u32>,
    malformed: u64,
    killed: Option<Arc<AtomicBool>>,
}

impl ZenohEndpoint {
    /// Makes the endpoint dead once `killed` is raised, as a process is after
    /// SIGKILL: from then on it sends and receives nothing.
    pub fn killed_by(mut self, killed: Arc<AtomicBool>) -> Self {
        self.killed = Some(killed);
        self
    }

    fn is_killed(&self) -> bool {
        self.killed.as_ref().is_some_and(|k| k.load(Ordering::Acquire))
    }

    fn publisher(&mut self, to: Member) -> Result<&Publisher<'static>, SendError> {
        if !self.peers.contains_key(&to) {
            if !self.bus.members.read().is_ok_and(|m| m.contains(&to)) {
                return Err(OpenError::NoSuchMember(to).into());
            }
            let incarnation = self.incarnations.get(&to).copied().unwrap_or(0);
            let publisher = self
                .bus
                .session
                .declare_publisher(self.bus.inbox(to, incarnation))
                .congestion_control(CongestionControl::Block)
                .express(true)
                .wait()
                .map_err(|source| OpenError::Service { what: "zenoh publisher", member: to, source })?;
            self.peers.insert(to, publisher);
        }
        Ok(&self.peers[&to])
    }

    /// Opens the way to `to` now rather than at the first send, and waits up
    /// to `timeout` until `to`'s inbox is known to the network (its
    /// subscription reached the session): until then a message to it would
    /// go nowhere. Whether it is known.
    pub fn connect(&mut self, to: Member, timeout: Duration) -> Result<bool, SendError> {
        let publisher = self.publisher(to)?;
        let until = std::time::Instant::now() + timeout;
        loop {
            let matched = publisher.matching_status().wait().map(|s| s.matching()).unwrap_or(false);
            if matched || std::time::Instant::now() >= until {
                return Ok(matched);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Puts `bytes` into `to`'s inbox as they are, unchecked: what a broken
    /// or hostile sender could send (the conformance tests).
    pub fn send_bytes(&mut self, to: Member, bytes: &[u8]) -> Result<(), SendError> {
        let publisher = self.publisher(to)?;
        publisher.put(bytes.to_vec()).wait().map_err(|source| SendError::Failed { kind: Kind::Tick, to, source })
    }
}

impl Endpoint for ZenohEndpoint {
    fn me(&self) -> Member {
        self.me
    }

    // Zenoh carries no rings: every message wakes its receiver's subscriber.
    fn send_as(&mut self, _: Ring, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        if self.is_killed() {
            return Err(SendError::Killed { kind, to });
        }
        let header = Header::new(kind, self.me, self.incarnation, k, self.epoch);
        // Zenoh takes the bytes: encoded straight into the vector it keeps.
        let mut bytes = Vec::with_capacity(twinlayer_wire::bytes::HEADER_BYTES + 8 * payload.len());
        encode(&header, payload, &mut bytes);
        self.publisher(to)?.put(bytes).wait().map_err(|source| SendError::Failed { kind, to, source })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, RecvError> {
        loop {
            if self.is_killed() {
                return Err(RecvError::Killed);
            }
            let Some(sample) = self.inbox.recv_timeout(timeout).map_err(RecvError::Failed)? else {
                return Ok(None);
            };
            match decode(&sample.payload().to_bytes()) {
                Ok(m) => return Ok(Some(m)),
                Err(e) => {
                    self.malformed += 1;
                    tracing::warn!(member = %self.me, "skipped: {e}");
                }
            }
        }
    }

    fn malformed(&self) -> u64 {
        self.malformed
    }

    fn fence(&mut self, member: Member, incarnation: u32) {
        let known = self.incarnations.entry(member).or_insert(0);
        if incarnation > *known {
            *known = incarnation;
            // The next send declares a publisher on the new incarnation's inbox.
            self.peers.remove(&member);
        }
    }

    fn set_epoch(&mut self, epoch: u64) {
        self.epoch = epoch;
    }
}
