//! The iceoryx2 transport.
//!
//! Each run gets its own iceoryx2 file prefix and root folder, derived from
//! the run id, so two runs (and parallel tests) never see each other and a
//! run's shared memory can be found and removed as a whole. The orchestrator
//! creates every service up front, sized for the run (DESIGN.md §8: the
//! creator fixes the limits); members only open them.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::node::{Node, NodeBuilder, NodeState};
use iceoryx2::port::listener::{Listener, ListenerCreateError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::prelude::{
    CallbackProgression, Config, FileName, NodeName, Path, SemanticString, ServiceName, SignalHandlingMode, ipc,
    ipc_threadsafe,
};
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::doorbell::{Doorbell, Woken};
use twinlayer_wire::msg::{Header, Kind, Member, Message};
use twinlayer_wire::protocol::Protocol;
pub use twinlayer_wire::protocol::{Placement, Ring};
use twinlayer_wire::transport::{Endpoint, OpenError, RecvError, SendError, cause};

/// The folder under which every run of this user keeps its iceoryx2 files
/// other than shared memory: the folder named by [`crate::registry::ROOT_ENV`]
/// (the tests give each test its own), else `$XDG_RUNTIME_DIR/twinlayer`
/// (the user's own, made by the system), else `/dev/shm/twinlayer-<uid>`
/// where `/dev/shm` is a folder, else `/tmp/twinlayer-<uid>`, so that users
/// never share (or block) one another's folder. [`secure_root`] makes sure
/// it is this user's.
///
/// A run makes thousands of small files there (iceoryx2's nodes and
/// services) and removes them at its end: in memory, as `/dev/shm` and
/// `$XDG_RUNTIME_DIR` are, rather than on a disk's file system. On ext4,
/// `run ring64 --steps 50` took 3.0 s against 1.2–1.4 s in memory, most of
/// the difference in creating files.
pub fn root_base() -> PathBuf {
    use std::os::unix::fs::MetadataExt as _;
    if let Some(dir) = std::env::var_os(crate::registry::ROOT_ENV).filter(|d| !d.is_empty()) {
        return PathBuf::from(dir);
    }
    if let Some(dir) = std::env::var_os("XDG_RUNTIME_DIR").filter(|d| !d.is_empty()) {
        return PathBuf::from(dir).join("twinlayer");
    }
    let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    let shm = std::path::Path::new("/dev/shm");
    let parent = if shm.is_dir() { shm } else { std::path::Path::new("/tmp") };
    parent.join(format!("twinlayer-{uid}"))
}

/// Makes [`root_base`] this user's own folder, or says why it is not: made
/// (mode 0700) when missing; refused when it is a symbolic link or another
/// user's (someone who made it first could otherwise read, move or remove
/// this user's runs, or have a run write where the link points); made
/// owner-only when it is this user's.
pub fn secure_root() -> Result<PathBuf, OpenError> {
    use std::os::unix::fs::{DirBuilderExt as _, MetadataExt as _, PermissionsExt as _};
    let base = root_base();
    let refuse = |why: String| OpenError::Namespace {
        key: base.display().to_string(),
        source: format!("{why}: remove it, or set {} to a folder of yours", crate::registry::ROOT_ENV).into(),
    };
    if let Some(parent) = base.parent() {
        let _ = std::fs::create_dir_all(parent);
    }
    match std::fs::DirBuilder::new().mode(0o700).create(&base) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(refuse(format!("it cannot be made ({e})"))),
    }
    let meta = std::fs::symlink_metadata(&base).map_err(|e| refuse(format!("it cannot be read ({e})")))?;
    if meta.file_type().is_symlink() {
        return Err(refuse("the runs' folder is a symbolic link".to_owned()));
    }
    if !meta.is_dir() {
        return Err(refuse("the runs' folder is not a folder".to_owned()));
    }
    let me = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    if meta.uid() != me {
        return Err(refuse(format!("the runs' folder belongs to uid {}, not to this user (uid {me})", meta.uid())));
    }
    if meta.mode() & 0o077 != 0 {
        std::fs::set_permissions(&base, std::fs::Permissions::from_mode(0o700))
            .map_err(|e| refuse(format!("it cannot be made owner-only ({e})")))?;
    }
    Ok(base)
}
/// The id from which the iceoryx2 namespace of run `run_id` on host `host`
/// is derived ([`RunBus::on_host`]).
pub fn host_run_id(run_id: &str, host: &str) -> String {
    format!("{run_id}@{host}")
}

/// The header of a message as iceoryx2 carries it, zero-copy: the fields
/// of [`Header`] (which knows no transport), in its order.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("twinlayer::Header")]
#[repr(C)]
pub struct ShmHeader {
    kind: u32,
    role: u32,
    id: u32,
    incarnation: u32,
    k: u64,
    epoch: u64,
}

impl From<Header> for ShmHeader {
    fn from(h: Header) -> Self {
        let Header { kind, role, id, incarnation, k, epoch } = h;
        Self { kind, role, id, incarnation, k, epoch }
    }
}

impl From<ShmHeader> for Header {
    fn from(h: ShmHeader) -> Self {
        let ShmHeader { kind, role, id, incarnation, k, epoch } = h;
        Self { kind, role, id, incarnation, k, epoch }
    }
}

/// Where shared memory files appear.
pub const SHM: &str = "/dev/shm";

/// A process's node in a run (its iceoryx2 handle).
pub type RunNode = Node<ipc::Service>;

type Inbox<S = ipc::Service> = publish_subscribe::PortFactory<S, [f64], ShmHeader>;
type Bell<S = ipc::Service> = event::PortFactory<S>;

/// How much of iceoryx2's own log reaches tracing: errors only by default
/// (its one routine warning, "No config file was loaded", is about running
/// without a config file, which twinlayer does on purpose), warnings with
/// `verbose = 1`, everything from 2.
pub fn set_log_verbosity(verbose: u8) {
    use iceoryx2::prelude::{LogLevel, set_log_level};
    set_log_level(match verbose {
        0 => LogLevel::Error,
        1 => LogLevel::Warn,
        _ => LogLevel::Debug,
    });
}

/// iceoryx2 cleans the resources of dead nodes whenever a node is created or
/// dropped and a service opened. That cleanup blocks forever on a shared
/// memory segment of size 0 (a process killed between creating and sizing it:
/// `posix_shared_memory` retries `MappingSizeIsZero` without a timeout), and
/// random `kill -9`s create exactly those. So it is off; the orchestrator
/// cleans instead ([`RunBus::clean_dead_nodes`]), removing such segments first.
fn no_automatic_cleanup(config: &mut Config) {
    config.global.node.cleanup_dead_nodes_on_creation = false;
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    config.global.service.cleanup_dead_nodes_on_open = false;
}

/// One run's iceoryx2 namespace.
#[derive(Debug, Clone)]
pub struct RunBus {
    run_id: String,
    key: String,
    base: PathBuf,
    config: Config,
}

/// 64-bit FNV-1a, for short, stable names derived from run ids.
fn fnv1a(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

impl RunBus {
    /// The namespace of run `run_id`.
    pub fn new(run_id: &str) -> Result<Self, OpenError> {
        Self::in_root(run_id, &root_base())
    }

    /// The namespace of run `run_id` under the runs' root `base` (a test
    /// that gave its runs a root of their own looks at them with this).
    pub fn in_root(run_id: &str, base: &std::path::Path) -> Result<Self, OpenError> {
        let key = format!("tl{:012x}", fnv1a(run_id) & 0xffff_ffff_ffff);
        let mut bus = Self::from_key(&key, base)?;
        bus.run_id = run_id.to_owned();
        Ok(bus)
    }

    /// The namespace of run `run_id` on host `host`, a host daemon's and its
    /// members': a key of its own, so that hosts that share a machine (and
    /// its /dev/shm) never share a service. The run id stays `run_id`.
    pub fn on_host(run_id: &str, host: &str) -> Result<Self, OpenError> {
        let mut bus = Self::in_root(&host_run_id(run_id, host), &root_base())?;
        bus.run_id = run_id.to_owned();
        Ok(bus)
    }

    /// The run's key (`tl` and 12 hex digits): its iceoryx2 prefix, and a
    /// name safe anywhere (Zenoh key expressions, file names).
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The run id.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The iceoryx2 configuration of the run.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The run's root folder for iceoryx2's own files.
    pub fn root(&self) -> PathBuf {
        self.base.join(&self.key)
    }

    /// The shared-memory files of this run that exist now.
    pub fn shm_files(&self) -> Vec<PathBuf> {
        let prefix = format!("{}_", self.key);
        std::fs::read_dir(SHM)
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .map(|e| e.path())
            .collect()
    }

    /// A node of this run for `member` (iceoryx2's signal handling off: the
    /// roles handle signals themselves).
    pub fn node(&self, member: Member) -> Result<Node<ipc::Service>, OpenError> {
        self.named_node(&member.to_string())
    }

    /// Member `m`'s doorbell (made with its services), for watching its
    /// life word.
    pub fn doorbell(&self, m: Member) -> Result<Doorbell, OpenError> {
        open_doorbell(&self.config, m)
    }

    /// `me`'s endpoint on a node of its own ([`IpcEndpoint::open`]). When
    /// its inbox's receiving ports are all taken by dead processes of
    /// `me` not cleaned yet (several killed in quick succession), they are
    /// cleaned and the endpoint opened once more.
    pub fn endpoint(&self, me: Member, incarnation: u32, max_len: usize) -> Result<IpcEndpoint, OpenError> {
        match IpcEndpoint::open(self.node(me)?, me, incarnation, max_len) {
            Err(OpenError::Taken { .. }) => {
                self.clean_dead_nodes();
                IpcEndpoint::open(self.node(me)?, me, incarnation, max_len)
            }
            opened => opened,
        }
    }

    /// A node of this run named `name`, for a process that is not a member
    /// (such as `twinlayer ctl`); signal handling off, as for [`RunBus::node`].
    pub fn named_node(&self, name: &str) -> Result<Node<ipc::Service>, OpenError> {
        self.node_of(name)
    }

    /// A node whose ports may be shared between threads (the same shared
    /// memory as [`RunBus::node`]'s; only the process-local handles differ):
    /// a gateway's, whose Zenoh callbacks publish into members' inboxes.
    pub fn threadsafe_node(&self, name: &str) -> Result<Node<ipc_threadsafe::Service>, OpenError> {
        self.node_of(name)
    }

    fn node_of<S: iceoryx2::service::Service>(&self, name: &str) -> Result<Node<S>, OpenError> {
        let fail = |source| OpenError::Node { name: name.to_owned(), source };
        let node_name = NodeName::new(name).map_err(|e| fail(cause(e)))?;
        NodeBuilder::new()
            .config(&self.config)
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| fail(cause(e)))
    }

    /// Makes the run's iceoryx2 files that iceoryx2 0.10 creates for every
    /// user (its node counter, `…global_mgmt`, mode 0666) this user's only:
    /// another user who wrote into it stopped every node of the run from
    /// being made. Called right after the run's first node.
    pub fn restrict(&self) {
        use std::os::unix::fs::PermissionsExt as _;
        for f in self.shm_files() {
            let open = std::fs::metadata(&f).is_ok_and(|m| m.permissions().mode() & 0o077 != 0);
            if open && let Err(e) = std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600)) {
                tracing::warn!(file = %f.display(), "cannot make it owner-only: {e}");
            }
        }
    }

    /// Removes what dead processes of this run left behind; returns how many
    /// dead nodes were cleaned.
    pub fn clean_dead_nodes(&self) -> usize {
        // Segments of size 0 that are not brand new were left half-created by a
        // killed process; iceoryx2 would wait for them forever.
        for f in self.shm_files() {
            let stale = std::fs::metadata(&f).is_ok_and(|m| {
                m.len() == 0
                    && m.modified().ok().and_then(|t| t.elapsed().ok()).is_some_and(|a| a > Duration::from_millis(500))
            });
            if stale {
                let _ = std::fs::remove_file(f);
            }
        }
        remove_dead_nodes(&self.config)
    }

    /// Removes the run's files after every port and node of it is gone.
    pub fn remove_files(&self) {
        for f in self.shm_files() {
            let _ = std::fs::remove_file(f);
        }
        let _ = std::fs::remove_dir_all(self.root());
    }

    /// Whether a process of this run is alive. Nodes that are dead, or whose
    /// details cannot be read (a process killed while creating its node) do
    /// not count.
    pub fn in_use(&self) -> bool {
        let mut alive = false;
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if matches!(state, NodeState::Alive(_)) {
                alive = true;
            }
            CallbackProgression::Continue
        });
        alive
    }

    /// Runs that left files under [`root_base`] and whose nodes are all dead: a
    /// killed orchestrator's leftovers. A run folder with no node at all is
    /// removed only once its oldest file is 250 ms old (a run that is creating its first node has only files a few ms old). Removes
    /// them; returns their keys.
    pub fn clean_stale_runs() -> Vec<String> {
        let mut cleaned = Vec::new();
        let base = root_base();
        for entry in std::fs::read_dir(&base).into_iter().flatten().flatten() {
            let key = entry.file_name().to_string_lossy().into_owned();
            if !key.starts_with("tl") {
                continue;
            }
            let Ok(bus) = Self::from_key(&key, &base) else { continue };
            // Dead nodes, and nodes whose details cannot be read (a process
            // killed while creating its node), are leftovers; an alive one is not.
            let (mut dead, mut other) = (0, 0);
            let listed = Node::<ipc::Service>::list(&bus.config, |state| {
                match state {
                    NodeState::Alive(_) => other += 1,
                    _ => dead += 1,
                }
                CallbackProgression::Continue
            });
            // The age of the run's oldest file: a run that is just creating its
            // first node has only young files.
            let age = |p: &std::path::Path| {
                std::fs::metadata(p).and_then(|m| m.modified()).ok().and_then(|t| t.elapsed().ok())
            };
            let oldest = bus.shm_files().iter().chain([entry.path()].iter()).filter_map(|p| age(p)).max();
            let old = oldest.is_some_and(|a| a > Duration::from_millis(250));
            if listed.is_ok() && other == 0 && (dead > 0 || old) {
                bus.clean_dead_nodes();
                bus.remove_files();
                cleaned.push(key);
            }
        }
        cleaned
    }

    /// The namespace whose files carry `key`: prefix `<key>_`, root `<root_base>/<key>/`.
    fn from_key(key: &str, base: &std::path::Path) -> Result<Self, OpenError> {
        let bad = |source| OpenError::Namespace { key: key.to_owned(), source };
        let mut config = Config::default();
        config.global.prefix = FileName::new(format!("{key}_").as_bytes()).map_err(|e| bad(cause(e)))?;
        let root = format!("{}/{key}/", base.display());
        config.global.set_root_path(&Path::new(root.as_bytes()).map_err(|e| bad(cause(e)))?);
        no_automatic_cleanup(&mut config);
        Ok(Self { run_id: String::new(), key: key.to_owned(), base: base.to_path_buf(), config })
    }
}

/// How the orchestrator sizes the services of a run.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Senders the clock's and the adversary's inboxes accept at once
    /// (publishers and notifiers): every member of the run may send there.
    pub senders: usize,
    /// Senders any other member's inbox accepts at once: the few members
    /// that send to it ([`twinlayer_wire::protocol::Protocol::senders_to`]).
    /// Every iceoryx2 receive scans every publisher slot of its inbox, so
    /// this is what a follower's receive costs.
    pub few_senders: usize,
    /// Nodes that may open a service at once.
    pub nodes: usize,
    /// Longest payload, in f64 values.
    pub max_len: usize,
    /// Messages buffered per sender and receiver.
    pub buffer: usize,
}

impl Limits {
    /// Senders `m`'s inbox accepts at once.
    pub fn senders_to(&self, m: Member) -> usize {
        use twinlayer_wire::msg::Role;
        match m.role {
            Role::Orchestrator | Role::Attacker => self.senders,
            Role::Leader | Role::Twin | Role::Agent => self.few_senders,
        }
    }
}

/// Removes the nodes of dead processes under `config`, and their ports;
/// returns how many there were.
fn remove_dead_nodes(config: &Config) -> usize {
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(d) = state {
            dead.push(d);
        }
        CallbackProgression::Continue
    });
    let n = dead.len();
    for d in dead {
        let _ = d.try_remove_stale_resources();
    }
    n
}

/// The file of the runs' folder that holds its secret ([`tag`]).
pub const SALT: &str = "salt";

/// The secret of the runs' folder `base`: 16 random bytes in hex, in the
/// file [`SALT`] there (mode 0600, made once, published whole by a link),
/// read once per process and folder.
fn salt(base: &std::path::Path) -> Result<String, std::io::Error> {
    use std::io::Read as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    static SALTS: std::sync::Mutex<Vec<(PathBuf, String)>> = std::sync::Mutex::new(Vec::new());
    let mut salts = SALTS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some((_, s)) = salts.iter().find(|(b, _)| b == base) {
        return Ok(s.clone());
    }
    let path = base.join(SALT);
    let read = |path: &std::path::Path| -> Result<String, std::io::Error> {
        let mut text = String::new();
        std::fs::OpenOptions::new().read(true).custom_flags(libc::O_NOFOLLOW).open(path)?.read_to_string(&mut text)?;
        let text = text.trim().to_owned();
        if text.len() != 32 || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(std::io::Error::other(format!("{} is not a runs' folder's secret", path.display())));
        }
        Ok(text)
    };
    let s = match read(&path) {
        Ok(s) => s,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let mut bytes = [0u8; 16];
            std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
            let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
            let tmp = base.join(format!(".{SALT}.{}.tmp", std::process::id()));
            crate::private::write_private(&tmp, &hex)?;
            // Published whole, and only if no other process was first.
            let linked = std::fs::hard_link(&tmp, &path);
            let _ = std::fs::remove_file(&tmp);
            match linked {
                Ok(()) => hex,
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => read(&path)?,
                Err(e) => return Err(e),
            }
        }
        Err(e) => return Err(e),
    };
    salts.push((base.to_path_buf(), s.clone()));
    Ok(s)
}

/// The part of member `m`'s names in a run that no one but this user can
/// know: 16 hex digits of SHA-256 over the runs' folder's secret and `m`.
/// Another local user sees the names of a run's files in `/dev/shm`, and
/// from them the run's key and which members exist; without this, the name
/// of a joiner's doorbell and services followed, and a file made first
/// under it made the join fail (a red-team finding). Every process of the
/// user's runs on this host reads the same secret ([`salt`]), so each
/// finds the others' names.
fn tag(config: &Config, m: Member) -> Result<String, OpenError> {
    use sha2::Digest as _;
    let root = PathBuf::from(String::from_utf8_lossy(config.global.root_path().as_bytes()).into_owned());
    let base = root.parent().unwrap_or(&root);
    let key = String::from_utf8_lossy(config.global.prefix.as_bytes()).trim_end_matches('_').to_owned();
    let secret = salt(base).map_err(|e| OpenError::Namespace {
        key: key.clone(),
        source: format!("the runs' folder's secret ({}): {e}", base.join(SALT).display()).into(),
    })?;
    let digest = sha2::Sha256::new().chain_update(secret).chain_update(m.to_string()).finalize();
    Ok(digest[..8].iter().map(|b| format!("{b:02x}")).collect())
}

fn inbox_name(config: &Config, m: Member) -> Result<String, OpenError> {
    Ok(format!("twinlayer/inbox/{m}/{}", tag(config, m)?))
}

fn bell_name(config: &Config, m: Member) -> Result<String, OpenError> {
    Ok(format!("twinlayer/bell/{m}/{}", tag(config, m)?))
}

/// Where member `m`'s doorbell lies: beside the run's iceoryx2 files, with
/// their prefix (so that [`RunBus::shm_files`] finds it and every clean-up
/// removes it), named with its [`tag`].
pub(crate) fn doorbell_path(config: &Config, m: Member) -> Result<PathBuf, OpenError> {
    let prefix = String::from_utf8_lossy(config.global.prefix.as_bytes()).into_owned();
    Ok(PathBuf::from(SHM).join(format!("{prefix}bell_{m}_{}", tag(config, m)?)))
}

fn open_doorbell(config: &Config, m: Member) -> Result<Doorbell, OpenError> {
    Doorbell::open(&doorbell_path(config, m)?).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => OpenError::NoSuchMember(m),
        _ => OpenError::Service { what: "doorbell", member: m, source: cause(e) },
    })
}

fn service_name(member: Member, what: &'static str, name: &str) -> Result<ServiceName, OpenError> {
    ServiceName::new(name).map_err(|e| OpenError::Service { what, member, source: cause(e) })
}

/// Receivers an inbox (and bell) takes: its member's, and room for dead
/// incarnations whose ports are not cleaned yet while a new one opens.
pub const SUBSCRIBERS: usize = 4;

/// The services of a run, held by the orchestrator for the run's lifetime.
pub struct Services {
    _inboxes: Vec<Inbox>,
    _bells: Vec<Bell>,
    _doorbells: Vec<Doorbell>,
}

/// Creates the inbox, the doorbell and the bell of every member. The
/// doorbell ([`crate::doorbell`]) is what wakes the member; the bell, an
/// iceoryx2 event, wakes a gateway that stands in for a member of another
/// host (`twinlayer_net::gateway`).
pub fn create_services(node: &Node<ipc::Service>, members: &[Member], limits: Limits) -> Result<Services, OpenError> {
    let mut inboxes = Vec::with_capacity(members.len());
    let mut bells = Vec::with_capacity(members.len());
    let mut doorbells = Vec::with_capacity(members.len());
    for &m in members {
        let err = |what, source| OpenError::Service { what, member: m, source };
        let config = node.config();
        doorbells.push(Doorbell::create(&doorbell_path(config, m)?).map_err(|e| err("doorbell", cause(e)))?);
        inboxes.push(
            node.service_builder(&service_name(m, "inbox", &inbox_name(config, m)?)?)
                .publish_subscribe::<[f64]>()
                .user_header::<ShmHeader>()
                .max_publishers(limits.senders_to(m))
                .max_subscribers(SUBSCRIBERS)
                .max_nodes(limits.nodes)
                .history_size(0)
                .subscriber_max_buffer_size(limits.buffer)
                .enable_safe_overflow(true)
                .create()
                .map_err(|e| err("inbox", cause(e)))?,
        );
        bells.push(
            node.service_builder(&service_name(m, "bell", &bell_name(config, m)?)?)
                .event()
                .max_notifiers(limits.senders_to(m))
                .max_listeners(SUBSCRIBERS)
                .max_nodes(limits.nodes)
                .create()
                .map_err(|e| err("bell", cause(e)))?,
        );
    }
    Ok(Services { _inboxes: inboxes, _bells: bells, _doorbells: doorbells })
}

/// The ports to one member's inbox, doorbell and bell.
pub struct Peer<S: iceoryx2::service::Service = ipc::Service> {
    publisher: Publisher<S, [f64], ShmHeader>,
    doorbell: Doorbell,
    notifier: Notifier<S>,
    _services: (Inbox<S>, Bell<S>),
}

impl<S: iceoryx2::service::Service> Peer<S> {
    /// Opens a publisher (for payloads of up to `max_len` values) and a
    /// notifier to `to` on `node`.
    pub fn open(node: &Node<S>, to: Member, max_len: usize) -> Result<Self, OpenError> {
        let services = open_services(node, to)?;
        let err = |what, source| OpenError::Service { what, member: to, source };
        let taken = |what| OpenError::Taken { what, member: to, limit: services.0.static_config().max_publishers() };
        let publisher =
            services.0.publisher_builder().initial_max_slice_len(max_len).create().map_err(|e| match e {
                PublisherCreateError::ExceedsMaxSupportedPublishers => taken("publisher"),
                e => err("publisher", cause(e)),
            })?;
        let notifier = services.1.notifier_builder().create().map_err(|e| match e {
            NotifierCreateError::ExceedsMaxSupportedNotifiers => taken("notifier"),
            e => err("notifier", cause(e)),
        })?;
        let doorbell = open_doorbell(node.config(), to)?;
        Ok(Self { publisher, doorbell, notifier, _services: services })
    }

    /// Publishes `header` and `payload` as they are, then rings as `ring`
    /// says: the doorbell, which wakes the member, and the bell if a
    /// gateway stands in for it (it is on another host; the doorbell says so).
    pub fn publish(&self, header: Header, payload: &[f64], ring: Ring) -> Result<(), twinlayer_wire::transport::Cause> {
        let mut sample = self.publisher.loan_slice_uninit(payload.len()).map_err(cause)?;
        *sample.user_header_mut() = header.into();
        sample.write_from_slice(payload).send().map_err(cause)?;
        match ring {
            Ring::Quiet => return Ok(()),
            Ring::Counted => self.doorbell.ring_counted(),
            Ring::Now => self.doorbell.ring(),
        }
        if self.doorbell.proxied() {
            self.notifier.notify().map_err(cause)?;
        }
        Ok(())
    }
}

/// The receiving ports of one member's inbox and bell: a gateway's, standing
/// in for a member of another host.
pub struct Own {
    /// What is published to the member.
    pub subscriber: Subscriber<ipc::Service, [f64], ShmHeader>,
    /// Its bell, rung for what is published to it while it is elsewhere.
    pub listener: Listener<ipc::Service>,
    _services: (Inbox, Bell),
    _stand_in: crate::doorbell::StandIn,
}

/// The receiving side of one member's own endpoint: its inbox and doorbell.
struct Inboxed {
    subscriber: Subscriber<ipc::Service, [f64], ShmHeader>,
    doorbell: Doorbell,
    _inbox: Inbox,
}

impl Inboxed {
    fn open(node: &Node<ipc::Service>, m: Member) -> Result<Self, OpenError> {
        let (inbox, _bell) = open_services(node, m)?;
        let subscriber = inbox.subscriber_builder().create().map_err(|e| match e {
            SubscriberCreateError::ExceedsMaxSupportedSubscribers => {
                OpenError::Taken { what: "subscriber", member: m, limit: SUBSCRIBERS }
            }
            e => OpenError::Service { what: "subscriber", member: m, source: cause(e) },
        })?;
        let doorbell = open_doorbell(node.config(), m)?;
        Ok(Self { subscriber, doorbell, _inbox: inbox })
    }
}

impl Own {
    /// Opens a subscriber to `m`'s inbox and a listener to its bell on `node`.
    pub fn open(node: &Node<ipc::Service>, m: Member) -> Result<Self, OpenError> {
        let services = open_services(node, m)?;
        // Before subscribing: what is published from then on rings the bell too.
        let stand_in = open_doorbell(node.config(), m)?.stand_in();
        let err = |what, source| OpenError::Service { what, member: m, source };
        let taken = |what| OpenError::Taken { what, member: m, limit: SUBSCRIBERS };
        let subscriber = services.0.subscriber_builder().create().map_err(|e| match e {
            SubscriberCreateError::ExceedsMaxSupportedSubscribers => taken("subscriber"),
            e => err("subscriber", cause(e)),
        })?;
        let listener = services.1.listener_builder().create().map_err(|e| match e {
            ListenerCreateError::ExceedsMaxSupportedListeners => taken("listener"),
            e => err("listener", cause(e)),
        })?;
        Ok(Self { subscriber, listener, _services: services, _stand_in: stand_in })
    }
}

/// The ports to an endpoint's peers, found by member without hashing:
/// the orchestrator, the leader, the adversary, then each follower's twin
/// and agent by id, in a vector (ids beyond [`Peers::DENSE`] in a list).
#[derive(Default)]
struct Peers {
    dense: Vec<Option<Peer>>,
    other: Vec<(Member, Peer)>,
}

impl Peers {
    /// Follower ids kept in the vector.
    const DENSE: u32 = 4096;

    fn slot(m: Member) -> Option<usize> {
        use twinlayer_wire::msg::Role;
        let follower = |offset: usize| (1..=Self::DENSE).contains(&m.id).then(|| 3 + 2 * (m.id as usize - 1) + offset);
        match m.role {
            Role::Orchestrator => Some(0),
            Role::Leader => Some(1),
            Role::Attacker => Some(2),
            Role::Twin => follower(0),
            Role::Agent => follower(1),
        }
    }

    fn get(&self, m: Member) -> Option<&Peer> {
        match Self::slot(m) {
            Some(i) => self.dense.get(i).and_then(Option::as_ref),
            None => self.other.iter().find(|(p, _)| *p == m).map(|(_, peer)| peer),
        }
    }

    fn insert(&mut self, m: Member, peer: Peer) {
        match Self::slot(m) {
            Some(i) => {
                if self.dense.len() <= i {
                    self.dense.resize_with(i + 1, || None);
                }
                self.dense[i] = Some(peer);
            }
            None => self.other.push((m, peer)),
        }
    }
}

/// The next well-formed message in `subscriber`'s inbox (malformed ones are
/// counted in `malformed`, logged as `me`'s, and skipped).
fn take(
    subscriber: &Subscriber<ipc::Service, [f64], ShmHeader>,
    malformed: &mut u64,
    me: Member,
) -> Result<Option<Message>, RecvError> {
    loop {
        let Some(sample) = subscriber.receive().map_err(|e| RecvError::Failed(cause(e)))? else {
            return Ok(None);
        };
        match Header::from(*sample.user_header()).message(sample.payload()) {
            Ok(m) => return Ok(Some(m)),
            Err(e) => {
                *malformed += 1;
                tracing::warn!(member = %me, "skipped: {e}");
            }
        }
    }
}

/// A member's endpoint over iceoryx2.
pub struct IpcEndpoint {
    me: Member,
    incarnation: u32,
    max_len: usize,
    peers: Peers,
    own: Inboxed,
    placement: Placement,
    malformed: u64,
    epoch: u64,
    /// Counted messages this endpoint awaits ([`Endpoint::expect`]).
    expected: u32,
    /// Signal handlers that ring the doorbell ([`IpcEndpoint::ring_on_signal`]).
    ringers: Vec<crate::doorbell::Ringer>,
    // Dropped last: the ports above belong to it.
    node: Node<ipc::Service>,
}

/// Opens the inbox and bell services of `m` on `node` (the orchestrator made them).
pub fn open_services<S: iceoryx2::service::Service>(
    node: &Node<S>,
    m: Member,
) -> Result<(Inbox<S>, Bell<S>), OpenError> {
    let err = |what, source| OpenError::Service { what, member: m, source };
    let inbox = node
        .service_builder(&service_name(m, "inbox", &inbox_name(node.config(), m)?)?)
        .publish_subscribe::<[f64]>()
        .user_header::<ShmHeader>()
        .open()
        .map_err(|e| match e {
            PublishSubscribeOpenError::DoesNotExist => OpenError::NoSuchMember(m),
            e => err("inbox", cause(e)),
        })?;
    let bell = node
        .service_builder(&service_name(m, "bell", &bell_name(node.config(), m)?)?)
        .event()
        .open()
        .map_err(|e| err("bell", cause(e)))?;
    Ok((inbox, bell))
}

impl IpcEndpoint {
    /// Opens `me`'s inbox and bell (created by the orchestrator) on `node`.
    /// `max_len` bounds the payloads this endpoint sends.
    pub fn open(node: Node<ipc::Service>, me: Member, incarnation: u32, max_len: usize) -> Result<Self, OpenError> {
        let own = Inboxed::open(&node, me)?;
        Ok(Self {
            me,
            incarnation,
            max_len,
            peers: Peers::default(),
            own,
            placement: Placement::Here,
            malformed: 0,
            epoch: 0,
            expected: 0,
            ringers: Vec::new(),
            node,
        })
    }

    /// Rings this endpoint's own doorbell whenever the process gets
    /// `signal`, so that a wait ends at once (SIGCHLD for the orchestrator:
    /// a child's death; SIGTERM for a role), as long as the endpoint lives.
    pub fn ring_on_signal(&mut self, signal: i32) -> std::io::Result<()> {
        self.ringers.push(self.own.doorbell.ring_on_signal(signal)?);
        Ok(())
    }

    /// Holds this process's life word in its doorbell until the process
    /// ends, so that the orchestrator sees the end at once
    /// ([`Doorbell::hold_life`]). A role process calls it once.
    pub fn hold_life(&self) -> std::io::Result<()> {
        self.own.doorbell.hold_life()
    }

    /// This endpoint's own doorbell.
    pub fn doorbell(&self) -> &Doorbell {
        &self.own.doorbell
    }

    /// Says where this endpoint's process runs, which makes some of its
    /// quiet or counted sends ring ([`Placement`]).
    pub fn placed(mut self, placement: Placement) -> Self {
        self.placement = placement;
        self
    }

    /// The node, for listing peers.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Opens the ports to `to` now rather than at the first send.
    pub fn connect(&mut self, to: Member) -> Result<(), OpenError> {
        self.peer(to).map(|_| ())
    }

    /// The ports to `to`, opened at the first call.
    fn peer(&mut self, to: Member) -> Result<&Peer, OpenError> {
        if self.peers.get(to).is_none() {
            let room = Protocol::room(Some(self.me), to, self.max_len);
            let peer = match Peer::open(&self.node, to, room) {
                // Ports of a dead incarnation hold slots until their node is removed.
                Err(OpenError::Taken { .. }) if remove_dead_nodes(self.node.config()) > 0 => {
                    Peer::open(&self.node, to, room)?
                }
                opened => opened?,
            };
            self.peers.insert(to, peer);
        }
        Ok(self.peers.get(to).expect("just opened"))
    }

    fn take(&mut self) -> Result<Option<Message>, RecvError> {
        take(&self.own.subscriber, &mut self.malformed, self.me)
    }
}

impl Endpoint for IpcEndpoint {
    fn me(&self) -> Member {
        self.me
    }

    fn send_as(&mut self, ring: Ring, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        self.publish(to, kind, k, payload, ring)
    }

    fn expect(&mut self, n: usize) {
        self.expected = u32::try_from(n).unwrap_or(u32::MAX);
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, RecvError> {
        // Most calls find a message at once: no clock read for them.
        if let Some(m) = self.take()? {
            return Ok(Some(m));
        }
        let deadline = Instant::now() + timeout;
        let (own, malformed, me) = (&self.own, &mut self.malformed, self.me);
        let bell = &own.doorbell;
        loop {
            // The order is the doorbell's protocol: the sequence, the target,
            // then the inbox; sleep only if it was empty.
            let seen = bell.seq();
            bell.expect(self.expected);
            if let Some(m) = take(&own.subscriber, malformed, me)? {
                return Ok(Some(m));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            match bell.wait(seen, deadline - now) {
                Woken::Rung | Woken::TimedOut if !bell.take_signal() => {}
                // A signal ended the wait: hand control back, so the caller can
                // look at why (its go_on check sees the signal's flag).
                _ => return Ok(None),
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

impl IpcEndpoint {
    /// Publishes `header` and `payload` as they are, unchecked: what a broken
    /// or hostile sender could put into an inbox (other crates' conformance
    /// tests; no program calls it). Compiled in every build, so that the
    /// test build and the release build share this crate's artifacts.
    #[doc(hidden)]
    pub fn send_raw(&mut self, to: Member, header: Header, payload: &[f64]) -> Result<(), SendError> {
        let peer = self.peer(to)?;
        peer.publish(header, payload, Ring::Now).map_err(|source| SendError::Failed { kind: Kind::Tick, to, source })
    }

    fn publish(&mut self, to: Member, kind: Kind, k: u64, payload: &[f64], ring: Ring) -> Result<(), SendError> {
        let header = Header::new(kind, self.me, self.incarnation, k, self.epoch);
        let ring = self.placement.ring(ring, to);
        let peer = self.peer(to)?;
        peer.publish(header, payload, ring).map_err(|source| SendError::Failed { kind, to, source })
    }
}
