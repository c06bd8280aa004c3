//! Members as OS processes over iceoryx2 (DESIGN.md §2, §4, §8): the
//! supervisor of `twinlayer run`. It creates the run's services up front,
//! starts every member as a child process of the twinlayer executable
//! (`twinlayer ROLE --run ID --scenario FILE …`), notices a child's end as
//! soon as its exit begins (a watcher of its life word alerts the clock's
//! doorbell; SIGCHLD rings it too, after the kernel's teardown), watches
//! processes started by hand by their pid, and removes the run's shared
//! memory at the end.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::cpus::CpuPlan;
use tracing::{info, warn};
use twinlayer_control::ControlServer;
use twinlayer_core::scenario::Scenario;
use twinlayer_ipc::doorbell::{Doorbell, Life};
use twinlayer_ipc::registry::{self, RunInfo, alive};
use twinlayer_ipc::{IpcEndpoint, Limits, Placement, Ring, RunBus, RunNode, Services, create_services};
use twinlayer_net::gateway::{Gateway, Session};
use twinlayer_net::host::{HostAnswer, HostExit, HostRequest, alive_key, exits_key, orchestrator_key};
use twinlayer_net::zenoh::{Members, Mode, Security, ZenohBus, ZenohConfig, ZenohEndpoint, unix_endpoint};
use twinlayer_wire::control::codec::decode;
use twinlayer_wire::msg::{Kind, Member, Message};
use twinlayer_wire::transport::OpenError;
use twinlayer_wire::transport::{Endpoint, RecvError, SendError};
use zenoh::Wait as _;

use crate::EngineError;
use crate::control::IpcControl;
use crate::host::{self, HostSpec};
use crate::launch::{Flags, Via};
use crate::supervisor::{Exited, HostLoss, Sizing, Start, Supervisor};

/// Environment variable naming the executable to start roles with (tests set
/// it to the built binary: in a test, the current executable is the harness).
pub const ROLE_EXE_ENV: &str = "TWINLAYER_ROLE_EXE";

/// The executable that runs roles: `$TWINLAYER_ROLE_EXE`, else this one.
pub fn role_exe() -> Result<PathBuf, EngineError> {
    match std::env::var_os(ROLE_EXE_ENV) {
        Some(p) => Ok(PathBuf::from(p)),
        None => std::env::current_exe().map_err(EngineError::Executable),
    }
}

/// A member's OS process: a child, or a process a person started by hand
/// that joined the run. Only children can be waited for; a hand-started
/// process is watched by its pid (a zombie or a missing `/proc/<pid>` is an exit).
enum Process {
    /// Started by the orchestrator, and watched through its life word when
    /// it has one.
    Child(Child, Option<Watch>),
    /// Started by hand, admitted by pid.
    External(u32),
}

impl Process {
    fn id(&self) -> u32 {
        match self {
            Self::Child(c, _) => c.id(),
            Self::External(pid) => *pid,
        }
    }

    /// How it ended, if it has, and when that was seen if before now.
    fn exited(&mut self) -> Option<(String, Option<Instant>)> {
        match self {
            Self::Child(c, watch) => match c.try_wait() {
                Ok(Some(status)) => Some((status.to_string(), watch.as_ref().and_then(Watch::ended))),
                // Its life word says it ended: the kernel is tearing it down,
                // and its status follows within a few milliseconds.
                Ok(None) => {
                    let ended = watch.as_ref().and_then(Watch::ended)?;
                    if !exits_within(c.id(), Watch::TEARDOWN) {
                        warn!(pid = c.id(), "its life word says it ended, yet it runs on: SIGCHLD will tell");
                        *watch = None;
                        return None;
                    }
                    c.wait().ok().map(|status| (status.to_string(), Some(ended)))
                }
                Err(_) => None,
            },
            Self::External(pid) => (!alive(*pid)).then(|| ("status unknown: it was started by hand".into(), None)),
        }
    }

    fn kill(&mut self) -> std::io::Result<()> {
        match self {
            Self::Child(c, _) => c.kill(),
            Self::External(pid) => {
                let pid = rustix::process::Pid::from_raw(*pid as i32).ok_or(std::io::ErrorKind::InvalidInput)?;
                rustix::process::kill_process(pid, rustix::process::Signal::KILL).map_err(std::io::Error::from)
            }
        }
    }

    /// Waits until it has exited (a hand-started one for at most a second).
    fn wait(&mut self) {
        match self {
            Self::Child(c, _) => {
                let _ = c.wait();
            }
            Self::External(pid) => {
                let until = Instant::now() + Duration::from_secs(1);
                while alive(*pid) && Instant::now() < until {
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
        }
    }
}

/// Whether process `pid` (a child) has exited, or does so within `timeout`:
/// its pidfd becomes readable then. False where pidfds are not supported.
fn exits_within(pid: u32, timeout: Duration) -> bool {
    let Some(pid) = rustix::process::Pid::from_raw(pid as i32) else { return false };
    let Ok(fd) = rustix::process::pidfd_open(pid, rustix::process::PidfdFlags::empty()) else { return false };
    let until = Instant::now() + timeout;
    loop {
        let left = until.saturating_duration_since(Instant::now());
        let ts = rustix::event::Timespec::try_from(left).unwrap_or(rustix::event::Timespec { tv_sec: 0, tv_nsec: 0 });
        let mut fds = [rustix::event::PollFd::new(&fd, rustix::event::PollFlags::IN)];
        match rustix::event::poll(&mut fds, Some(&ts)) {
            Ok(n) => return n > 0,
            // Other children's SIGCHLDs interrupt it (poll is not restarted).
            Err(rustix::io::Errno::INTR) if !left.is_zero() => {}
            Err(_) => return false,
        }
    }
}

/// A thread watching a child's life word (`twinlayer_ipc::doorbell`): when
/// the kernel marks the child ended, it notes when, raises the alarm, and
/// alerts the clock's doorbell, so the clock's wait ends before the kernel
/// has torn the child down (which is when SIGCHLD comes). Stops when dropped.
struct Watch {
    ended: Arc<std::sync::OnceLock<Instant>>,
    stop: Arc<AtomicBool>,
    bell: Doorbell,
}

impl Watch {
    /// How long a watcher sleeps before it looks whether it is to stop, if
    /// its wake-up at the stop was missed. A watch is dropped only once its
    /// process is gone, so the kernel's mark has woken it already unless
    /// the process died before it held the word.
    const PATROL: Duration = Duration::from_secs(10);
    /// How long a process whose life word says it ended may take to become
    /// a zombie (1–2 ms measured here) before the word is distrusted.
    const TEARDOWN: Duration = Duration::from_millis(500);

    fn start(member: Member, bell: Doorbell, alarm: Arc<AtomicBool>, clock: Doorbell) -> std::io::Result<Self> {
        let (ended, stop) = (Arc::new(std::sync::OnceLock::new()), Arc::new(AtomicBool::new(false)));
        let (e, s, b) = (Arc::clone(&ended), Arc::clone(&stop), bell.clone());
        std::thread::Builder::new().name(format!("watch {member}")).stack_size(64 * 1024).spawn(move || {
            while !s.load(Ordering::SeqCst) {
                if b.watch_life(Self::PATROL) == Life::Ended {
                    let _ = e.set(Instant::now());
                    alarm.store(true, Ordering::SeqCst);
                    clock.alert();
                    return;
                }
            }
        })?;
        Ok(Self { ended, stop, bell })
    }

    fn ended(&self) -> Option<Instant> {
        self.ended.get().copied()
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        self.bell.wake_life_watcher();
    }
}

/// The clock's endpoint among member processes: over iceoryx2 (one host),
/// or over Zenoh (every message over TCP, as between hosts).
pub enum ProcessEndpoint {
    /// iceoryx2 shared memory (boxed: its ports are large).
    Ipc(Box<IpcEndpoint>),
    /// Zenoh (boxed likewise).
    Zenoh(Box<ZenohEndpoint>),
}

impl Endpoint for ProcessEndpoint {
    fn me(&self) -> Member {
        match self {
            Self::Ipc(e) => e.me(),
            Self::Zenoh(e) => e.me(),
        }
    }

    fn send_as(&mut self, ring: Ring, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        match self {
            Self::Ipc(e) => e.send_as(ring, to, kind, k, payload),
            Self::Zenoh(e) => e.send_as(ring, to, kind, k, payload),
        }
    }

    fn expect(&mut self, n: usize) {
        match self {
            Self::Ipc(e) => e.expect(n),
            Self::Zenoh(e) => e.expect(n),
        }
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, RecvError> {
        match self {
            Self::Ipc(e) => e.recv(timeout),
            Self::Zenoh(e) => e.recv(timeout),
        }
    }

    fn malformed(&self) -> u64 {
        match self {
            Self::Ipc(e) => e.malformed(),
            Self::Zenoh(e) => e.malformed(),
        }
    }

    fn fence(&mut self, member: Member, incarnation: u32) {
        match self {
            Self::Ipc(e) => e.fence(member, incarnation),
            Self::Zenoh(e) => e.fence(member, incarnation),
        }
    }

    fn set_epoch(&mut self, epoch: u64) {
        match self {
            Self::Ipc(e) => e.set_epoch(epoch),
            Self::Zenoh(e) => e.set_epoch(epoch),
        }
    }
}

/// Members over Zenoh: the router the orchestrator runs, and where it listens.
struct ZenohNet {
    router: ZenohBus,
    /// Where this host's members reach it over Zenoh (`run --transport
    /// zenoh`): a Unix socket in the run's owner-only folder. (Empty with
    /// gateways: members then talk iceoryx2.)
    endpoint: String,
    members: Members,
    /// Members on other hosts, and what is known of them.
    remote: Remote,
    /// With other hosts: every member talks iceoryx2, and this host's
    /// gateway (on the router's session) carries what crosses; without, every
    /// member talks Zenoh itself (`run --transport zenoh`). Set once the
    /// run's services exist.
    gateway: Option<HereGateway>,
    /// Whether members talk through gateways (else all over Zenoh).
    gateways: bool,
}

/// This host's gateway, and the members that run elsewhere (whose sends
/// the clock rings: see [`Placement`]).
struct HereGateway {
    gateway: Gateway,
    elsewhere: Arc<std::sync::RwLock<std::collections::BTreeSet<Member>>>,
}

/// Members placed on other hosts (their daemons start them).
#[derive(Default)]
struct Remote {
    hosts: Vec<HostSpec>,
    /// The link to each host's daemon.
    links: HashMap<String, HostLink>,
    /// Each placed member's host.
    /// (`None`: this host, for good: its host was lost.)
    placement: HashMap<Member, Option<String>>,
    /// Each remote member running now: its host's name, incarnation and pid.
    running: HashMap<Member, (String, u32, u32)>,
    /// Members of lost hosts not yet reported ended.
    orphans: Vec<Exited>,
    /// Hosts lost, not yet reported.
    lost: Vec<HostLoss>,
}

/// The orchestrator's link to one host's daemon: a client session of the
/// daemon's router, for requests, the reports of ends and liveliness. The
/// host's gateway connects straight to the orchestrator's router, so no
/// two routers ever connect: Zenoh 1.10's routers, linked through a third
/// that then leaves, were seen to lose each other's declarations for
/// minutes (a second run found its second host unreachable).
struct HostLink {
    net: ZenohBus,
    /// The daemon's reports of members that ended.
    exits: Reports,
    /// The daemon's liveliness: its token going is the host lost.
    alive: Reports,
    /// Held while the run lives: the daemon stops the run's members when it goes.
    _token: zenoh::liveliness::LivelinessToken,
    /// The orchestrator's router as that host reaches it.
    router: String,
}

impl HostLink {
    fn open(h: &HostSpec, run_key: &str, security: &Security, router: String) -> Result<Self, EngineError> {
        let unreachable = |why: String| EngineError::HostUnreachable {
            host: h.name.clone(),
            endpoint: h.endpoint.clone(),
            why: format!(
                "{why} (is its daemon running and reachable, with keys of the same authority, and its certificate issued for the address it is dialled by?)"
            ),
        };
        let config = ZenohConfig {
            mode: Mode::Client,
            listen: vec![],
            connect: vec![h.endpoint.clone()],
            security: security.clone(),
        };
        let net = ZenohBus::open("host", &[], &config).map_err(|e| {
            // Zenoh says what failed in the error's source.
            unreachable(std::error::Error::source(&e).map_or_else(|| e.to_string(), ToString::to_string))
        })?;
        host::await_host(&net, &h.name, HOST_TIMEOUT).map_err(unreachable)?;
        let fail = |what| {
            move |source| EngineError::Bus(OpenError::Service { what, member: Member::ORCHESTRATOR, source }.into())
        };
        let session = net.session();
        let exits = session.declare_subscriber(exits_key(&h.name)).wait().map_err(fail("host exits"))?;
        let alive = session.liveliness().declare_subscriber(alive_key(&h.name)).wait().map_err(fail("liveliness"))?;
        let token = session.liveliness().declare_token(orchestrator_key(run_key)).wait().map_err(fail("liveliness"))?;
        Ok(Self { net, exits, alive, _token: token, router })
    }
}

/// The address this machine sends from to reach `endpoint` (`quic/ADDR:PORT`
/// or `tcp/ADDR:PORT`): where that host reaches this one. (A UDP socket's
/// connect sends nothing.)
fn source_ip(endpoint: &str) -> Result<std::net::IpAddr, String> {
    use std::net::ToSocketAddrs as _;
    let addr = ["quic/", "tcp/"]
        .iter()
        .find_map(|p| endpoint.strip_prefix(p))
        .ok_or_else(|| format!("`{endpoint}` is not a quic/ADDR:PORT endpoint"))?;
    let addr = addr.split(['#', '?']).next().unwrap_or(addr);
    let to = addr
        .to_socket_addrs()
        .map_err(|e| format!("`{addr}`: {e}"))?
        .next()
        .ok_or_else(|| format!("`{addr}` names no address"))?;
    let any: std::net::SocketAddr = if to.is_ipv4() { ([0, 0, 0, 0], 0).into() } else { ([0u16; 8], 0).into() };
    let socket = std::net::UdpSocket::bind(any).map_err(|e| e.to_string())?;
    socket.connect(to).map_err(|e| format!("no route to {to}: {e}"))?;
    Ok(socket.local_addr().map_err(|e| e.to_string())?.ip())
}

type Reports = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// How long a host daemon has to answer a request.
const HOST_TIMEOUT: Duration = Duration::from_secs(5);

/// The members of one run as OS processes.
pub struct ProcessSupervisor {
    /// With other hosts, or with every member on Zenoh: the Zenoh side.
    zenoh: Option<ZenohNet>,
    bus: RunBus,
    exe: PathBuf,
    /// Where each epoch's scenario is, for members started or reloading.
    scenarios: HashMap<u64, PathBuf>,
    procs: Vec<(Member, Process)>,
    child_exited: Arc<AtomicBool>,
    limits: Option<Limits>,
    /// Members whose services exist (they outlive a member that leaves, so
    /// an id that comes back reuses them).
    prepared: Vec<Member>,
    /// Holds the services (created on it) for the run's lifetime; dropped
    /// after them.
    services: Vec<Services>,
    node: Option<RunNode>,
    /// Where its processes run on this host's CPUs, and the placements to
    /// time (the first in force at the start).
    cpus: CpuPlan,
    candidates: Vec<CpuPlan>,
    /// The clock thread's CPUs before the run pinned it, given back at the end.
    clock_cpus: Option<rustix::thread::CpuSet>,
    /// The clock's own doorbell (over iceoryx2), which the watchers of the
    /// children's life words alert.
    clock_bell: Option<Doorbell>,
}

fn voluntary_switches_of(status: &str) -> u64 {
    status
        .lines()
        .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0)
}

impl ProcessSupervisor {
    /// Makes run `run_id` ready: removes what killed runs left, refuses a run
    /// id in use, raises the open-file limit for `members` processes, and
    /// creates the orchestrator's node. `scenario_path` is the run's own
    /// scenario (epoch 0) as members load it.
    pub fn new(run_id: &str, scenario_path: &Path, members: usize) -> Result<Self, EngineError> {
        twinlayer_ipc::secure_root()?;
        let cleaned = RunBus::clean_stale_runs();
        if !cleaned.is_empty() {
            info!(runs = cleaned.len(), "removed shared memory left by killed runs");
        }
        // About 5 descriptors per peer in the clock and in the attacker (DESIGN.md §8).
        let want = (members as u64) * 8 + 256;
        if let Ok(got) = rlimit::increase_nofile_limit(want)
            && got < want
        {
            warn!(limit = got, wanted = want, "the open-file limit is low for this many processes");
        }
        // A child's exit interrupts the orchestrator's blocking waits (a socket
        // receive with a timeout returns EINTR on any handled signal), so a
        // dead member is noticed at once rather than at the next poll, whose
        // timeout the kernel rounds up to its tick (4–8 ms measured here). The
        // flag closes the race of an exit just before a wait blocks.
        let child_exited = Arc::new(AtomicBool::new(false));
        signal_hook::flag::register(signal_hook::consts::SIGCHLD, Arc::clone(&child_exited))
            .map_err(|e| EngineError::Signal("SIGCHLD", e))?;
        let bus = RunBus::new(run_id)?;
        if bus.in_use() {
            return Err(EngineError::InUse(run_id.to_owned()));
        }
        // Whatever an earlier run of this id left (no process of it is alive).
        bus.clean_dead_nodes();
        bus.remove_files();
        let node = bus.node(Member::ORCHESTRATOR)?;
        bus.restrict();
        Ok(Self {
            zenoh: None,
            bus,
            exe: role_exe()?,
            scenarios: HashMap::from([(0, scenario_path.to_path_buf())]),
            procs: Vec::new(),
            child_exited,
            limits: None,
            prepared: Vec::new(),
            services: Vec::new(),
            node: Some(node),
            cpus: CpuPlan::os("where the operating system puts them"),
            candidates: Vec::new(),
            clock_cpus: None,
            clock_bell: None,
        })
    }

    /// Places the run's processes on this host's CPUs as the first of
    /// `plans` says: each member as it is started (and started again), the
    /// clock (the calling thread) from when the run opens until the
    /// supervisor is dropped. With more than one, the clock times each and
    /// the fastest is kept ([`Supervisor::cpu_placements`]).
    pub fn on_cpus(mut self, mut plans: Vec<CpuPlan>) -> Self {
        if let Some(first) = plans.first() {
            self.cpus = first.clone();
        }
        if plans.len() < 2 {
            plans.clear();
        }
        self.candidates = plans;
        self
    }

    /// Where the processes ran on the CPUs, and why.
    pub fn cpu_plan(&self) -> &CpuPlan {
        &self.cpus
    }

    /// Puts the clock thread and every member process started here where `self.cpus` says.
    fn repin(&mut self) {
        if let Some(cpu) = self.cpus.cpu_of(Member::ORCHESTRATOR)
            && let Err(e) = crate::cpus::pin(None, cpu)
        {
            warn!(cpu, "cannot place the clock on its CPU: {e}");
        }
        for (m, p) in &self.procs {
            if let (Some(cpu), Process::Child(c, _)) = (self.cpus.cpu_of(*m), p)
                && let Err(e) = crate::cpus::pin(Some(c.id()), cpu)
            {
                warn!(member = %m, cpu, "cannot place it on its CPU: {e}");
            }
        }
    }

    /// Members talk over Zenoh, through a router this process runs on a
    /// Unix socket in the run's owner-only folder (no other user may enter
    /// it, so none reaches the router), instead of iceoryx2: the transport
    /// between hosts, on one host. `ctl` still reaches the run over iceoryx2.
    pub fn over_zenoh(self) -> Result<Self, EngineError> {
        let socket = self.bus.root().join("zenoh.sock");
        let path_len = socket.as_os_str().len();
        if path_len > twinlayer_net::zenoh::UNIX_PATH_MAX {
            return Err(EngineError::Bus(
                OpenError::Namespace {
                    key: self.bus.key().to_owned(),
                    source: format!(
                        "the router's socket {} is {path_len} bytes long, more than a Unix socket's {}: set {} to a shorter folder",
                        socket.display(),
                        twinlayer_net::zenoh::UNIX_PATH_MAX,
                        registry::ROOT_ENV
                    )
                    .into(),
                }
                .into(),
            ));
        }
        let endpoint = unix_endpoint(&socket);
        self.zenoh_net(vec![endpoint.clone()], endpoint, Vec::new(), Vec::new(), Security::Local, false)
    }

    /// The members of `placement` start on other hosts, by their daemons
    /// (`twinlayer host`), whose endpoints `hosts` gives: the orchestrator
    /// connects to each as `security` says (mutual TLS with this host's
    /// keys over QUIC, unless `--insecure`), and each must answer before anything
    /// runs. Members talk iceoryx2 on every host; each host's gateway
    /// carries what crosses, as a client of this orchestrator's Zenoh router
    /// on port `port`, dialled at the address by which this host reaches the
    /// gateway's (so the router listens only there, with the same security).
    pub fn on_hosts(
        self,
        port: u16,
        hosts: Vec<HostSpec>,
        placement: Vec<(Member, String)>,
        security: Security,
    ) -> Result<Self, EngineError> {
        let Some(scheme) = security.scheme() else {
            return Err(EngineError::HostUnreachable {
                host: hosts.first().map_or_else(String::new, |h| h.name.clone()),
                endpoint: hosts.first().map_or_else(String::new, |h| h.endpoint.clone()),
                why: "hosts are reached over TLS (--keys DIR) or, in a closed lab, plain TCP (--insecure)".to_owned(),
            });
        };
        let mut listen = Vec::new();
        let mut reached = Vec::new();
        for h in hosts {
            let unusable =
                |why: String| EngineError::HostUnreachable { host: h.name.clone(), endpoint: h.endpoint.clone(), why };
            security.check(&h.endpoint).map_err(|e| unusable(e.to_string()))?;
            let ip = source_ip(&h.endpoint).map_err(unusable)?;
            let at = format!("{scheme}/{}", std::net::SocketAddr::new(ip, port));
            if let Some(o) = &h.orchestrator {
                security.check(o).map_err(|e| unusable(format!("its `orchestrator`: {e}")))?;
            }
            if !listen.contains(&at) {
                listen.push(at.clone());
            }
            // Its gateway dials the router where this host reaches that one,
            // unless the hosts file says how that host reaches the router.
            let router = h.orchestrator.clone().unwrap_or(at);
            reached.push((h, router));
        }
        self.zenoh_net(listen, String::new(), reached, placement, security, true)
    }

    fn zenoh_net(
        mut self,
        listen: Vec<String>,
        endpoint: String,
        hosts: Vec<(HostSpec, String)>,
        placement: Vec<(Member, String)>,
        security: Security,
        gateways: bool,
    ) -> Result<Self, EngineError> {
        let members = Members::default();
        let config = ZenohConfig { mode: Mode::Router, listen, connect: vec![], security: security.clone() };
        let key = self.bus.key().to_owned();
        let router = ZenohBus::open_shared(&key, std::sync::Arc::clone(&members), &config)?;
        let mut links = HashMap::new();
        for (h, router) in &hosts {
            let link = HostLink::open(h, &key, &security, router.clone())?;
            info!(host = %h.name, endpoint = %h.endpoint, gateway_connects_to = %link.router, "host daemon answers");
            links.insert(h.name.clone(), link);
        }
        let hosts = hosts.into_iter().map(|(h, _)| h).collect();
        let placement = placement.into_iter().map(|(m, h)| (m, Some(h))).collect();
        let remote = Remote { hosts, links, placement, ..Remote::default() };
        self.zenoh = Some(ZenohNet { router, endpoint, members, remote, gateway: None, gateways });
        Ok(self)
    }

    /// The host `m` is to run on, when it is not this one: where it was
    /// placed, else the first host whose globs claim it (a follower that
    /// joins goes where the hosts file puts its name).
    fn host_of(&self, m: Member) -> Option<String> {
        let remote = &self.zenoh.as_ref()?.remote;
        if let Some(h) = remote.placement.get(&m) {
            return h.clone();
        }
        host::placement(&remote.hosts, &[m]).ok()?.pop().map(|(_, h)| h)
    }

    /// Asks host `host` to do `request`.
    fn ask(&self, host: &str, what: &str, request: &HostRequest) -> Result<HostAnswer, EngineError> {
        let refused = |why| EngineError::HostRefused { host: host.to_owned(), what: what.to_owned(), why };
        let link = self.zenoh.as_ref().and_then(|z| z.remote.links.get(host));
        let link = link.ok_or_else(|| refused("not a host of this run (or lost)".to_owned()))?;
        host::ask(&link.net, host, request, HOST_TIMEOUT).map_err(refused)
    }

    /// Host `host` is gone (`why`): its members are ended (reported one by
    /// one), and members placed on it start on this host from now on.
    fn lose_host(&mut self, host: &str, why: &str) {
        let Some(z) = self.zenoh.as_mut() else { return };
        if !z.remote.hosts.iter().any(|h| h.name == host) {
            return;
        }
        warn!(host, "host lost ({why}): its members start on this host from now on");
        // Nothing is asked of it any more (a scenario to keep, the run's stop).
        z.remote.hosts.retain(|h| h.name != host);
        // Closing a session whose peer fell silent waits on its link (seconds,
        // seen here): it closes beside the run, not in the clock's way.
        if let Some(link) = z.remote.links.remove(host) {
            std::thread::spawn(move || drop(link));
        }
        // Its members stay here, even where another host's globs claim them.
        for h in z.remote.placement.values_mut().filter(|h| h.as_deref() == Some(host)) {
            *h = None;
        }
        let gone: Vec<Member> = z.remote.running.iter().filter(|(_, (h, _, _))| h == host).map(|(m, _)| *m).collect();
        for &m in &gone {
            let (_, _, pid) = z.remote.running.remove(&m).expect("listed");
            z.remote.orphans.push(Exited { member: m, pid, status: format!("host {host} lost"), seen: None });
        }
        z.remote.lost.push(HostLoss { host: host.to_owned(), why: why.to_owned(), members: gone });
    }

    /// A report of a remote member's end, for its incarnation running now.
    fn remote_exit(&mut self) -> Option<Exited> {
        let mut lost = Vec::new();
        for (name, link) in self.zenoh.as_ref().map(|z| &z.remote.links).into_iter().flatten() {
            // A client whose router (the daemon's) is gone is told at once
            // when the connection closes, after the lease when it falls silent.
            if link.net.session().info().routers_zid().wait().next().is_none() {
                lost.push((name.clone(), "the connection to its daemon ended"));
                continue;
            }
            while let Ok(Some(s)) = link.alive.try_recv() {
                if s.kind() == zenoh::sample::SampleKind::Delete {
                    lost.push((name.clone(), "its daemon's liveliness ended"));
                }
            }
        }
        for (host, why) in lost {
            self.lose_host(&host, why);
        }
        let z = self.zenoh.as_mut()?;
        if let Some(orphan) = z.remote.orphans.pop() {
            return Some(orphan);
        }
        let run = self.bus.run_id();
        for link in z.remote.links.values() {
            while let Ok(Some(sample)) = link.exits.try_recv() {
                let Ok(exit) = decode::<HostExit>(&sample.payload().to_bytes()) else { continue };
                tracing::debug!(run = %exit.run, member = %exit.member, incarnation = exit.incarnation, "a host reports an exit");
                let Ok(member) = exit.member.parse::<Member>() else { continue };
                let current = z.remote.running.get(&member).is_some_and(|(_, inc, _)| *inc == exit.incarnation);
                if exit.run == run && current {
                    let (host, _, pid) = z.remote.running.remove(&member).expect("just found");
                    return Some(Exited { member, pid, status: format!("{} on host {host}", exit.status), seen: None });
                }
            }
        }
        None
    }

    /// Starts this host's gateway for the run's `members` (all elsewhere
    /// until started here), and opens the run on every other host: its
    /// services there and that host's gateway. Returns the members that run
    /// elsewhere, kept up to date as they start.
    fn open_gateways(
        &mut self,
        members: &[Member],
        limits: Limits,
    ) -> Result<Arc<std::sync::RwLock<std::collections::BTreeSet<Member>>>, EngineError> {
        let z = self.zenoh.as_mut().expect("called with Zenoh");
        let gateway = Gateway::start(&self.bus, Session::Use(z.router.clone()), members, limits.max_len)?;
        gateway.here(Member::ORCHESTRATOR, 0).map_err(|why| EngineError::HostRefused {
            host: "this one".to_owned(),
            what: "start its gateway".to_owned(),
            why: why.to_string(),
        })?;
        let elsewhere = Arc::new(std::sync::RwLock::new(
            z.remote.placement.iter().filter(|(_, h)| h.is_some()).map(|(m, _)| *m).collect(),
        ));
        z.gateway = Some(HereGateway { gateway, elsewhere: Arc::clone(&elsewhere) });
        let names: Vec<String> = members.iter().map(ToString::to_string).collect();
        for host in self.host_names() {
            let router = self.zenoh.as_ref().and_then(|z| z.remote.links.get(&host)).map(|l| l.router.clone());
            let request = HostRequest::Open {
                run: self.bus.run_id().to_owned(),
                router: router.unwrap_or_default(),
                members: names.clone(),
                senders: limits.senders,
                nodes: limits.nodes,
                max_len: limits.max_len,
                buffer: limits.buffer,
            };
            self.ask(&host, "open the run", &request)?;
        }
        Ok(elsewhere)
    }

    /// The names of the other hosts (not lost).
    fn host_names(&self) -> Vec<String> {
        self.zenoh.as_ref().map(|z| z.remote.hosts.iter().map(|h| h.name.clone()).collect()).unwrap_or_default()
    }

    fn gateway_failed(&self, why: String) -> EngineError {
        EngineError::HostRefused { host: "this one".to_owned(), what: "route through its gateway".to_owned(), why }
    }

    /// Tells every gateway that `member` runs as `incarnation` on `host`
    /// (`None`: this one), before it starts: this host's at once, the
    /// others' when it is an incarnation they do not expect (a respawn).
    /// A host that does not answer is lost.
    fn route(&mut self, member: Member, incarnation: u32, host: Option<&str>) -> Result<(), EngineError> {
        let Some(g) = self.zenoh.as_ref().and_then(|z| z.gateway.as_ref()) else { return Ok(()) };
        let routed = match host {
            None => g.gateway.here(member, incarnation),
            Some(_) => g.gateway.elsewhere(member, incarnation),
        };
        routed.map_err(|why| self.gateway_failed(why.to_string()))?;
        if let Ok(mut e) = g.elsewhere.write() {
            if host.is_some() {
                e.insert(member);
            } else {
                e.remove(&member);
            }
        }
        if incarnation == 0 {
            return Ok(());
        }
        let request = HostRequest::Route { run: self.bus.run_id().to_owned(), member: member.to_string(), incarnation };
        for other in self.host_names().into_iter().filter(|h| Some(h.as_str()) != host) {
            if let Err(e) = self.ask(&other, &format!("route to {member}"), &request) {
                self.lose_host(&other, &e.to_string());
            }
        }
        Ok(())
    }

    /// Starts `member` on `host`: routes first, then the daemon's start.
    fn start_on(&mut self, host: &str, member: Member, how: Start) -> Result<u32, EngineError> {
        self.route(member, how.incarnation, Some(host))?;
        let request = HostRequest::Start {
            run: self.bus.run_id().to_owned(),
            member: member.to_string(),
            incarnation: how.incarnation,
            epoch: how.epoch,
            window: how.window,
        };
        match self.ask(host, &format!("start {member}"), &request)? {
            HostAnswer::Pid(pid) => Ok(pid),
            _ => Ok(0),
        }
    }

    /// The run's iceoryx2 namespace.
    pub fn bus(&self) -> &RunBus {
        &self.bus
    }

    /// Creates the run's control service and registers the run for `ctl`.
    pub fn control(&self, info: &RunInfo) -> Result<IpcControl, EngineError> {
        let server = ControlServer::create(self.node())?;
        registry::register(&self.bus, info).map_err(|source| EngineError::Write {
            what: "the run's registration",
            path: self.bus.root().join(registry::RUN_INFO),
            source,
        })?;
        Ok(IpcControl::new(server))
    }

    fn node(&self) -> &RunNode {
        self.node.as_ref().expect("the node lives as long as the supervisor")
    }

    fn spawn(&self, member: Member, how: Start) -> Result<Child, EngineError> {
        let via = match &self.zenoh {
            None => Via::Ipc,
            // On the orchestrator's host quiet sends stay quiet (see Placement).
            Some(z) if z.gateways => Via::Ipc,
            Some(z) => Via::Zenoh { router: &z.endpoint },
        };
        let mut cmd = Flags::new(self.bus.run_id(), &self.scenarios[&how.epoch], member, how, via)
            .command(&self.exe, member.role);
        let child = cmd.spawn().map_err(|source| EngineError::Start { member, source })?;
        if let Some(cpu) = self.cpus.cpu_of(member)
            && let Err(e) = crate::cpus::pin(Some(child.id()), cpu)
        {
            warn!(member = %member, cpu, "cannot place it on its CPU: {e}");
        }
        Ok(child)
    }

    fn reap_procs(procs: &mut Vec<(Member, Process)>, grace: Duration) {
        let until = Instant::now() + grace;
        loop {
            let running = procs.iter_mut().map(|(_, p)| p.exited()).filter(Option::is_none).count();
            if running == 0 || Instant::now() >= until {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        for (m, p) in procs.iter_mut() {
            if p.exited().is_none() {
                warn!(member = %m, pid = p.id(), "did not exit after stop; killed");
                let _ = p.kill();
            }
            p.wait();
        }
        procs.clear();
    }
}

impl Supervisor for ProcessSupervisor {
    type Endpoint = ProcessEndpoint;

    fn open(&mut self, members: &[Member], sizing: Sizing) -> Result<ProcessEndpoint, EngineError> {
        if let Some(z) = self.zenoh.as_ref().filter(|z| !z.gateways) {
            z.router.register(members);
            let config =
                ZenohConfig { mode: Mode::Client, connect: vec![z.endpoint.clone()], ..ZenohConfig::default() };
            let bus = ZenohBus::open_shared(self.bus.key(), std::sync::Arc::clone(&z.members), &config)?;
            return Ok(ProcessEndpoint::Zenoh(Box::new(bus.endpoint(Member::ORCHESTRATOR, 0)?)));
        }
        let limits =
            Limits { senders: sizing.senders, nodes: sizing.nodes, max_len: sizing.max_len, buffer: sizing.buffer };
        self.limits = Some(limits);
        if let Some(cpu) = self.cpus.cpu_of(Member::ORCHESTRATOR) {
            self.clock_cpus = self.clock_cpus.take().or_else(crate::cpus::current);
            if let Err(e) = crate::cpus::pin(None, cpu) {
                warn!(cpu, "cannot place the clock on its CPU: {e}");
            }
        }
        self.services.push(create_services(self.node(), members, limits)?);
        self.prepared = members.to_vec();
        let mut ep = IpcEndpoint::open(self.bus.node(Member::ORCHESTRATOR)?, Member::ORCHESTRATOR, 0, limits.max_len)?;
        // A child's death ends the clock's wait at once (a futex wait is
        // restarted after a signal handler, so the handler rings).
        ep.ring_on_signal(signal_hook::consts::SIGCHLD).map_err(|e| EngineError::Signal("SIGCHLD", e))?;
        // Sooner still: the watchers of the children's life words alert it.
        self.clock_bell = Some(ep.doorbell().clone());
        for &m in members.iter().filter(|&&m| m != Member::ORCHESTRATOR) {
            ep.connect(m)?;
        }
        if self.zenoh.is_some() {
            let elsewhere = self.open_gateways(members, limits)?;
            ep = ep.placed(Placement::Clock(elsewhere));
        }
        Ok(ProcessEndpoint::Ipc(Box::new(ep)))
    }

    fn prepare(&mut self, members: &[Member]) -> Result<(), EngineError> {
        if let Some(z) = self.zenoh.as_ref().filter(|z| !z.gateways) {
            z.router.register(members);
            return Ok(());
        }
        let new: Vec<Member> = members.iter().copied().filter(|m| !self.prepared.contains(m)).collect();
        if new.is_empty() {
            return Ok(());
        }
        let limits = self.limits.expect("the run's services are open before members join");
        self.services.push(create_services(self.node(), &new, limits)?);
        self.prepared.extend(new.iter().copied());
        if let Some(g) = self.zenoh.as_ref().and_then(|z| z.gateway.as_ref()) {
            g.gateway.add(&new).map_err(|why| self.gateway_failed(why.to_string()))?;
            let names: Vec<String> = new.iter().map(ToString::to_string).collect();
            for host in self.host_names() {
                let request = HostRequest::Prepare { run: self.bus.run_id().to_owned(), members: names.clone() };
                // A host that does not answer is lost, as when it cannot start a member.
                if let Err(e) = self.ask(&host, "prepare joining members", &request) {
                    self.lose_host(&host, &e.to_string());
                }
            }
        }
        Ok(())
    }

    fn publish(&mut self, epoch: u64, scenario: &Scenario) -> Result<(), EngineError> {
        let hosts = self.host_names();
        for host in hosts {
            let request =
                HostRequest::Publish { run: self.bus.run_id().to_owned(), epoch, scenario: scenario.resolved_toml() };
            // Before the run starts, a host that refuses is an error; later
            // (a change of epoch) it is lost, as when it cannot start a member:
            // over QUIC a killed host is silent until its lease ends, after
            // the step deadline that made this epoch.
            match self.ask(&host, "keep the scenario", &request) {
                Err(e) if epoch > 0 => self.lose_host(&host, &e.to_string()),
                r => {
                    r?;
                }
            }
        }
        if epoch == 0 {
            return Ok(()); // the run folder's scenario.toml
        }
        let path = registry::epoch_scenario_path(&self.bus, epoch);
        std::fs::write(&path, scenario.resolved_toml()).map_err(|source| EngineError::Write {
            what: "the changed scenario",
            path: path.clone(),
            source,
        })?;
        self.scenarios.insert(epoch, path);
        Ok(())
    }

    fn start(&mut self, member: Member, how: Start) -> Result<(), EngineError> {
        // Starting it answers for an end of its that a lost host left unreported.
        if let Some(z) = self.zenoh.as_mut() {
            z.remote.orphans.retain(|o| o.member != member);
        }
        if let Some(host) = self.host_of(member) {
            match self.start_on(&host, member, how) {
                Ok(pid) => {
                    let z = self.zenoh.as_mut().expect("placed members run over Zenoh");
                    z.remote.running.insert(member, (host, how.incarnation, pid));
                    return Ok(());
                }
                // Its host is gone (or refuses): it starts here instead.
                Err(e) => {
                    warn!(member = %member, "{e}");
                    self.lose_host(&host, &e.to_string());
                    let z = self.zenoh.as_mut().expect("placed members run over Zenoh");
                    z.remote.orphans.retain(|o| o.member != member);
                }
            }
        }
        self.route(member, how.incarnation, None)?;
        if let Some(i) = self.procs.iter().position(|(m, _)| *m == member) {
            let (_, mut old) = self.procs.remove(i);
            let _ = old.kill();
            old.wait();
            // The dead incarnation's ports hold slots of its services until
            // cleaned: free them before the next one opens its own.
            self.bus.clean_dead_nodes();
        }
        // Its life word, unheld until the new process holds it: an end
        // seen there is this process's.
        let bell = self.clock_bell.as_ref().and_then(|_| self.bus.doorbell(member).ok());
        if let Some(b) = &bell {
            b.reset_life();
        }
        let child = self.spawn(member, how)?;
        let watch = match (bell, &self.clock_bell) {
            (Some(b), Some(clock)) => Watch::start(member, b, Arc::clone(&self.child_exited), clock.clone())
                .map_err(|e| warn!(member = %member, "cannot watch its life word (its end is seen by SIGCHLD): {e}"))
                .ok(),
            _ => None,
        };
        self.procs.push((member, Process::Child(child, watch)));
        Ok(())
    }

    fn host(&self, member: Member) -> Option<String> {
        self.zenoh.as_ref()?.remote.running.get(&member).map(|(h, _, _)| h.clone())
    }

    fn place(&mut self, member: Member, host: &str) -> Result<(), String> {
        let Some(z) = self.zenoh.as_mut() else {
            return Err(format!("no host {host}: this run has no other hosts (run --hosts)"));
        };
        if !z.remote.hosts.iter().any(|h| h.name == host) {
            let names: Vec<&str> = z.remote.hosts.iter().map(|h| h.name.as_str()).collect();
            return Err(format!("no host {host} among this run's: {}", names.join(", ")));
        }
        z.remote.placement.insert(member, Some(host.to_owned()));
        Ok(())
    }

    fn lost_hosts(&mut self) -> Vec<HostLoss> {
        self.zenoh.as_mut().map(|z| std::mem::take(&mut z.remote.lost)).unwrap_or_default()
    }

    fn kill(&mut self, member: Member) -> Result<(), String> {
        if let Some(host) = self.host_of(member) {
            let request = HostRequest::Kill { run: self.bus.run_id().to_owned(), member: member.to_string() };
            return self.ask(&host, &format!("kill {member}"), &request).map(|_| ()).map_err(|e| e.to_string());
        }
        let (_, p) =
            self.procs.iter_mut().find(|(m, _)| *m == member).ok_or_else(|| format!("{member} has no process"))?;
        p.kill().map_err(|e| format!("cannot kill {member} (pid {}): {e}", p.id()))
    }

    fn exited(&mut self) -> Option<Exited> {
        let local = self
            .procs
            .iter_mut()
            .find_map(|(m, p)| p.exited().map(|(status, seen)| Exited { member: *m, pid: p.id(), status, seen }));
        local.or_else(|| self.remote_exit())
    }

    fn reap(&mut self, members: &[Member], grace: Duration) {
        // Members of a lost host that leave: their ends concern no one.
        if let Some(z) = self.zenoh.as_mut() {
            z.remote.orphans.retain(|o| !members.contains(&o.member));
        }
        // Remote members were told to stop over the bus: waited for, then killed.
        let until = Instant::now() + grace;
        while members.iter().any(|m| self.zenoh.as_ref().is_some_and(|z| z.remote.running.contains_key(m)))
            && Instant::now() < until
        {
            if self.remote_exit().is_none() {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        for &m in members {
            if let Some((host, _, _)) = self.zenoh.as_mut().and_then(|z| z.remote.running.remove(&m)) {
                let request = HostRequest::Kill { run: self.bus.run_id().to_owned(), member: m.to_string() };
                let _ = self.ask(&host, &format!("kill {m}"), &request);
            }
        }
        let (mut gone, kept): (Vec<_>, Vec<_>) =
            std::mem::take(&mut self.procs).into_iter().partition(|(m, _)| members.contains(m));
        self.procs = kept;
        Self::reap_procs(&mut gone, grace);
    }

    fn pid(&self, member: Member) -> Option<u32> {
        if let Some((_, _, pid)) = self.zenoh.as_ref().and_then(|z| z.remote.running.get(&member)) {
            return Some(*pid);
        }
        self.procs.iter().find(|(m, _)| *m == member).map(|(_, p)| p.id())
    }

    fn alarm(&self) -> Option<Arc<AtomicBool>> {
        Some(Arc::clone(&self.child_exited))
    }

    fn clean(&mut self) {
        self.bus.clean_dead_nodes();
    }

    fn wakeups(&self) -> u64 {
        let own = std::fs::read_to_string("/proc/self/status").map_or(0, |s| voluntary_switches_of(&s));
        own + self
            .procs
            .iter()
            .map(|(_, p)| {
                std::fs::read_to_string(format!("/proc/{}/status", p.id())).map_or(0, |s| voluntary_switches_of(&s))
            })
            .sum::<u64>()
    }

    fn cpu_placements(&self) -> usize {
        self.candidates.len().max(1)
    }

    fn use_cpus(&mut self, i: usize) {
        if let Some(plan) = self.candidates.get(i) {
            self.cpus = plan.clone();
            self.repin();
        }
    }

    fn kept_cpus(&mut self, i: usize, rates: &[f64]) {
        if let Some(plan) = self.candidates.get(i) {
            self.cpus = plan.clone();
            self.cpus.why = crate::cpus::timed(&self.candidates, i, rates, crate::clock::TRIAL_STEPS);
            info!("processes: {}", self.cpus.why);
        }
    }

    fn adopt(&mut self, member: Member, pid: u32) -> Result<(), String> {
        self.joiner_alive(member, pid)?;
        self.procs.push((member, Process::External(pid)));
        Ok(())
    }

    fn is_external(&self, member: Member) -> bool {
        self.procs.iter().any(|(m, p)| *m == member && matches!(p, Process::External(_)))
    }

    fn joiner_alive(&self, member: Member, pid: u32) -> Result<(), String> {
        // The pid will be watched and may be killed: it must be the joiner's.
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
        if !alive(pid) || !args.contains(&&b"--join"[..]) || !args.contains(&member.role.name().as_bytes()) {
            return Err(format!("pid {pid} is not a `twinlayer {} --join` process", member.role.name()));
        }
        Ok(())
    }
}

impl Drop for ProcessSupervisor {
    fn drop(&mut self) {
        let hosts = self.host_names();
        for host in hosts {
            let _ = self.ask(&host, "stop the run", &HostRequest::StopRun { run: self.bus.run_id().to_owned() });
        }
        Self::reap_procs(&mut self.procs, Duration::ZERO);
        // The gateway's ports before the services they are of.
        if let Some(z) = self.zenoh.as_mut() {
            z.gateway = None;
        }
        self.services.clear();
        self.node = None;
        self.bus.remove_files();
        if let Some(set) = self.clock_cpus.take() {
            crate::cpus::restore(&set);
        }
        let leftover = self.bus.shm_files();
        if !leftover.is_empty() {
            warn!(files = leftover.len(), "shared memory of the run is still present after clean-up");
        }
    }
}
