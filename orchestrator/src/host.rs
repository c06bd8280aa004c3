//! Several hosts (DESIGN.md §9): the host daemon (`twinlayer host`) that
//! starts members on an orchestrator's request and reports their ends, and
//! what an orchestrator needs to place members on hosts.
//!
//! The daemon is a Zenoh router listening where it is told, for the
//! orchestrators that connect to it as clients. It answers requests
//! ([`twinlayer_net::host::HostRequest`]) as Zenoh queries, publishes every
//! member's end, and holds a liveliness token while it runs. For each run it
//! creates the run's iceoryx2 services on this host and runs the host's
//! gateway ([`twinlayer_net::gateway`]), a client of the orchestrator's
//! router: its members are processes of the twinlayer executable on
//! iceoryx2, as on the orchestrator's host, and the gateway carries what is
//! for other hosts. When a run's orchestrator goes (its liveliness token
//! withdrawn: it ended, died, or was cut off) the run's members here are
//! killed, its gateway stopped and its files removed; so are all when the
//! daemon stops (SIGTERM, SIGINT). Its members exit by themselves when it is
//! gone (their parent changed).

use std::path::PathBuf;
use std::time::Duration;

use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::{mpsc, oneshot};

use tracing::{info, warn};
use twinlayer_ipc::registry;
use twinlayer_ipc::{Limits, RunBus, RunNode, Services, create_services};
use twinlayer_net::gateway::{Gateway, REACH, Session};
use twinlayer_net::host::{
    HostAnswer, HostExit, HostReply, HostRequest, alive_key, exits_key, orchestrator_key, request_key,
};
use twinlayer_net::zenoh::{Mode, Security, ZenohBus, ZenohConfig};
use twinlayer_wire::control::codec::{DecodeError, decode, encode};
use twinlayer_wire::msg::Member;
use twinlayer_wire::transport::OpenError;
use zenoh::Wait as _;

use crate::launch::{Flags, Program, Via};
use crate::supervisor::Start;
use crate::{EngineError, chain};

/// Where a host is and which members it takes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostSpec {
    /// Its name.
    pub name: String,
    /// Its daemon's Zenoh endpoint (`quic/10.0.0.2:7447`).
    pub endpoint: String,
    /// Globs over member names (`agent-*`, `twin-3`, `leader`).
    pub members: Vec<String>,
    /// The orchestrator's router as that host's gateway reaches it, when it
    /// is not the address this host sends from at the router's port (a NAT
    /// or a forwarded port between them): dialled as given.
    pub orchestrator: Option<String>,
}

/// A host's member glob that is not a glob.
#[derive(Debug, thiserror::Error)]
#[error("host {host}: `{glob}` is not a glob of member names")]
pub struct PlacementError {
    /// The host whose globs it is among.
    pub host: String,
    /// The glob, as given.
    pub glob: String,
    /// What is wrong with it.
    #[source]
    pub source: glob::PatternError,
}

/// The host of each member that some host claims (the first whose globs
/// match its name); members no host claims are not in the map.
pub fn placement(hosts: &[HostSpec], members: &[Member]) -> Result<Vec<(Member, String)>, PlacementError> {
    let mut placed = Vec::new();
    let patterns: Vec<(String, Vec<glob::Pattern>)> = hosts
        .iter()
        .map(|h| {
            let bad = |g: &String, source| PlacementError { host: h.name.clone(), glob: g.clone(), source };
            let p = h.members.iter().map(|g| glob::Pattern::new(g).map_err(|e| bad(g, e)));
            Ok((h.name.clone(), p.collect::<Result<Vec<_>, _>>()?))
        })
        .collect::<Result<_, PlacementError>>()?;
    for &m in members.iter().filter(|&&m| m != Member::ORCHESTRATOR) {
        let name = m.to_string();
        if let Some((host, _)) = patterns.iter().find(|(_, ps)| ps.iter().any(|p| p.matches(&name))) {
            placed.push((m, host.clone()));
        }
    }
    Ok(placed)
}

/// How the daemon runs.
#[derive(Debug, Clone)]
pub struct HostOptions {
    /// Its name, as orchestrators' hosts files call it.
    pub name: String,
    /// The Zenoh endpoint it listens on.
    pub listen: String,
    /// The program its members run.
    pub exe: Program,
    /// How its links are secured: mutual TLS with this host's keys (only
    /// orchestrators with a certificate of the same authority connect, and
    /// its gateways dial only routers that prove their address), or plain
    /// TCP when asked for.
    pub security: Security,
}

/// A member the daemon started, while it runs.
struct Running {
    run: String,
    member: Member,
    incarnation: u32,
    /// Tells the task that waits for the process to kill it.
    kill: Option<oneshot::Sender<()>>,
}

/// A run made ready here ([`HostRequest::Open`]). Dropped in this order: the
/// gateway's ports, the services, the node that made them.
struct HereRun {
    /// The run's key across hosts (its Zenoh keys and its orchestrator's
    /// liveliness token carry it), not this host's iceoryx2 key.
    key: String,
    gateway: Gateway,
    services: Vec<Services>,
    node: RunNode,
    bus: RunBus,
    limits: Limits,
}

/// A member's process ended (sent by the task that waited for it).
struct Ended {
    run: String,
    member: Member,
    incarnation: u32,
    pid: u32,
    status: String,
}

/// Runs the daemon until SIGINT or SIGTERM. Its supervision is one tokio
/// task on one thread: the requests, the members' ends (a task waits for
/// each child), the orchestrators' liveliness and the signals are events,
/// with no polling.
pub fn serve(opts: &HostOptions) -> Result<(), EngineError> {
    let config = ZenohConfig {
        mode: Mode::Router,
        listen: vec![opts.listen.clone()],
        connect: vec![],
        security: opts.security.clone(),
    };
    // A connection holds a descriptor until its TLS handshake ends or times
    // out: a flood of silent ones from an address must not exhaust them
    // before it exhausts itself (`transport/unicast/accept_pending` counts
    // only sessions past the handshake, which needs this authority's keys).
    if let Err(e) = rlimit::increase_nofile_limit(u64::MAX) {
        warn!("the limit of open files stays as it is: {e}");
    }
    // Opened before the runtime: Zenoh's blocking calls must not run inside it.
    twinlayer_ipc::secure_root()?;
    let net = ZenohBus::open("host", &[], &config)?;
    let cleaned = RunBus::clean_stale_runs();
    if !cleaned.is_empty() {
        info!(runs = cleaned.len(), "removed shared memory left by killed runs");
    }
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().map_err(EngineError::Runtime)?;
    rt.block_on(daemon(opts, &net))
}

async fn daemon(opts: &HostOptions, net: &ZenohBus) -> Result<(), EngineError> {
    let session = net.session();
    let zfail = |what: &'static str| {
        move |source| EngineError::Bus(OpenError::Service { what, member: Member::ORCHESTRATOR, source }.into())
    };
    let requests = session.declare_queryable(request_key(&opts.name)).await.map_err(zfail("host requests"))?;
    // Unbatched and never dropped: a member's end is news the clock waits for.
    let exits = session
        .declare_publisher(exits_key(&opts.name))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .await
        .map_err(zfail("host exits"))?;
    let _alive = session.liveliness().declare_token(alive_key(&opts.name)).await.map_err(zfail("liveliness"))?;
    let orchestrators =
        session.liveliness().declare_subscriber(orchestrator_key("*")).await.map_err(zfail("liveliness"))?;
    let signal = |kind, name| signal(kind).map_err(|e| EngineError::Signal(name, e));
    let mut sigint = signal(SignalKind::interrupt(), "SIGINT")?;
    let mut sigterm = signal(SignalKind::terminate(), "SIGTERM")?;
    let tls = matches!(opts.security, Security::Tls(_));
    info!(host = %opts.name, listen = %opts.listen, tls, "host daemon up");
    if opts.security == Security::Insecure {
        warn!(
            host = %opts.name,
            "INSECURE: plain TCP: anyone who reaches {} can start members here and read or forge every message of its runs",
            opts.listen
        );
    }
    let (ended_tx, mut ended) = mpsc::unbounded_channel();
    let mut host = Host { opts, running: Vec::new(), runs: std::collections::HashMap::new(), ended_tx };
    loop {
        tokio::select! {
            _ = sigint.recv() => break,
            _ = sigterm.recv() => break,
            query = requests.recv_async() => {
                let Ok(query) = query else { break };
                let reply = match query.payload().map(|p| decode::<HostRequest>(&p.to_bytes())) {
                    Some(Ok(request)) => host.handle(request, &mut ended, &exits).await,
                    Some(Err(e)) => Err(format!("not a request: {e}").into()),
                    None => Err("an empty request".to_owned().into()),
                };
                if let Err(e) = query.reply(query.key_expr().clone(), encode(&reply)).await {
                    warn!("a reply was not sent: {e}");
                }
            }
            Some(end) = ended.recv() => host.report(end, &exits).await,
            token = orchestrators.recv_async() => {
                let Ok(token) = token else { break };
                if token.kind() == zenoh::sample::SampleKind::Delete
                    && let Some(key) = token.key_expr().as_str().split('/').nth(2)
                {
                    let runs: Vec<String> =
                        host.runs.iter().filter(|(_, r)| r.key == key).map(|(run, _)| run.clone()).collect();
                    for run in runs {
                        let members = host.running.iter().filter(|r| r.run == run).count();
                        warn!(%run, members, "the run's orchestrator is gone: its members are stopped");
                        host.stop_run(&run, &mut ended, &exits).await;
                    }
                }
            }
        }
    }
    info!(host = %opts.name, members = host.running.len(), "host daemon stopping");
    let runs: Vec<String> = host.runs.keys().cloned().collect();
    for run in runs {
        host.stop_run(&run, &mut ended, &exits).await;
    }
    Ok(())
}

type Exits<'a> = zenoh::pubsub::Publisher<'a>;

/// What the daemon keeps.
struct Host<'a> {
    opts: &'a HostOptions,
    running: Vec<Running>,
    /// The runs made ready here, by run id.
    runs: std::collections::HashMap<String, HereRun>,
    ended_tx: mpsc::UnboundedSender<Ended>,
}

impl Host<'_> {
    /// Does what `request` asks; the reply is text for the orchestrator.
    async fn handle(&mut self, request: HostRequest, ended: &mut Receiver, exits: &Exits<'_>) -> HostReply {
        match request {
            HostRequest::Ping => Ok(HostAnswer::Name(self.opts.name.clone())),
            HostRequest::Publish { run, epoch, scenario } => {
                let bus = self.bus(&run).map_err(|e| e.to_string())?;
                let path = registry::epoch_scenario_path(&bus, epoch);
                std::fs::create_dir_all(bus.root())
                    .map_err(|e| format!("cannot create {}: {e}", bus.root().display()))?;
                std::fs::write(&path, scenario).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
                Ok(HostAnswer::Done)
            }
            HostRequest::Open { run, router, members, senders, few_senders, nodes, max_len, buffer } => {
                self.open(run, router, &members, Limits { senders, few_senders, nodes, max_len, buffer })
            }
            HostRequest::Prepare { run, members } => {
                let members: Vec<Member> = members.iter().map(|n| n.parse()).collect::<Result<_, _>>()?;
                let here = self.runs.get_mut(&run).ok_or_else(|| format!("run {run} is not open here"))?;
                let limits = here.limits;
                here.services.push(create_services(&here.node, &members, limits).map_err(|e| chain(&e))?);
                here.gateway.add(&members)?;
                Ok(HostAnswer::Done)
            }
            HostRequest::Route { run, member, incarnation } => {
                let m: Member = member.parse()?;
                let here = self.runs.get(&run).ok_or_else(|| format!("run {run} is not open here"))?;
                here.gateway.elsewhere(m, incarnation)?;
                here.gateway.reach(m, incarnation, REACH)?;
                Ok(HostAnswer::Done)
            }
            HostRequest::Start { run, member, incarnation, epoch, window } => {
                let m: Member = member.parse()?;
                self.start(&run, m, Start { incarnation, epoch, window }, ended, exits).await
            }
            HostRequest::Kill { run, member } => {
                let m: Member = member.parse()?;
                let r =
                    self.running.iter_mut().find(|r| r.run == run && r.member == m).ok_or(format!("no {m} here"))?;
                if let Some(kill) = r.kill.take() {
                    let _ = kill.send(());
                }
                Ok(HostAnswer::Done)
            }
            HostRequest::StopRun { run } => {
                self.stop_run(&run, ended, exits).await;
                Ok(HostAnswer::Done)
            }
        }
    }

    /// Makes `run` ready here for `members`: its services, sized by
    /// `limits`, and this host's gateway, a client of the orchestrator's
    /// router at `router`.
    fn open(&mut self, run: String, router: String, members: &[String], limits: Limits) -> HostReply {
        if self.runs.contains_key(&run) {
            return Err(format!("run {run} is open here already").into());
        }
        let members: Vec<Member> = members.iter().map(|n| n.parse()).collect::<Result<_, _>>()?;
        let bus = self.bus(&run).map_err(|e| e.to_string())?;
        let key = RunBus::new(&run).map_err(|e| e.to_string())?.key().to_owned();
        bus.clean_dead_nodes();
        let node = bus.named_node("host").map_err(|e| e.to_string())?;
        bus.restrict();
        let services = create_services(&node, &members, limits).map_err(|e| chain(&e))?;
        let config = ZenohConfig {
            mode: Mode::Client,
            listen: vec![],
            connect: vec![router.clone()],
            security: self.opts.security.clone(),
        };
        let session = Session::Open { key: key.clone(), config };
        let gateway = Gateway::start(&bus, session, &members, limits.max_len).map_err(|e| chain(&e))?;
        info!(%run, %router, members = members.len(), "run open: services and gateway up");
        self.runs.insert(run, HereRun { key, gateway, services: vec![services], node, bus, limits });
        Ok(HostAnswer::Done)
    }

    /// Starts member `m` of `run` as `how` says, once what is left of its
    /// earlier incarnation here has ended; the reply is its pid.
    async fn start(&mut self, run: &str, m: Member, how: Start, ended: &mut Receiver, exits: &Exits<'_>) -> HostReply {
        // What is left of its earlier incarnation is killed and waited
        // for (its end reported as that incarnation's), as on the
        // orchestrator's host: a process still dying could leave half
        // made what the new one opens.
        if let Some(old) = self.running.iter_mut().find(|r| r.run == run && r.member == m) {
            let gone = old.incarnation;
            if let Some(kill) = old.kill.take() {
                let _ = kill.send(());
            }
            let waited = tokio::time::timeout(Duration::from_secs(2), async {
                while let Some(end) = ended.recv().await {
                    let it = end.run == run && end.member == m && end.incarnation == gone;
                    self.report(end, exits).await;
                    if it {
                        break;
                    }
                }
            });
            if waited.await.is_err() {
                warn!(%run, member = %m, "its earlier process did not end within 2 s of SIGKILL");
            }
        }
        let here = self.runs.get(run).ok_or_else(|| format!("run {run} is not open here"))?;
        // The ports of dead incarnations hold slots of the services
        // until cleaned: freed before the new one opens its own.
        if how.incarnation > 0 {
            here.bus.clean_dead_nodes();
        }
        here.gateway.here(m, how.incarnation)?;
        let pid = self.spawn(run, m, how).map_err(|e| chain(&e))?;
        info!(%run, member = %m, incarnation = how.incarnation, pid, "started");
        Ok(HostAnswer::Pid(pid))
    }

    /// The iceoryx2 namespace of `run` on this host.
    fn bus(&self, run: &str) -> Result<RunBus, OpenError> {
        RunBus::on_host(run, &self.opts.name)
    }

    /// Starts member `m` of `run`; a task waits for its end.
    fn spawn(&mut self, run: &str, m: Member, how: Start) -> Result<u32, SpawnError> {
        let bus = self.bus(run)?;
        let scenario = registry::epoch_scenario_path(&bus, how.epoch);
        let exe = &self.opts.exe;
        let cmd = Flags::new(run, &scenario, m, how, Via::Host(&self.opts.name)).command(exe, m.role);
        let mut child = tokio::process::Command::from(cmd).spawn().map_err(|source| SpawnError::Exec {
            member: m,
            exe: exe.exe.clone(),
            source,
        })?;
        let pid = child.id().unwrap_or(0);
        let (kill, killed) = oneshot::channel::<()>();
        let ended = self.ended_tx.clone();
        let (run, incarnation) = (run.to_owned(), how.incarnation);
        self.running.push(Running { run: run.clone(), member: m, incarnation, kill: Some(kill) });
        tokio::spawn(async move {
            let status = tokio::select! {
                status = child.wait() => status,
                _ = killed => {
                    let _ = child.start_kill();
                    child.wait().await
                }
            };
            let status = status.map_or_else(|e| format!("not known: {e}"), |s| s.to_string());
            let _ = ended.send(Ended { run, member: m, incarnation, pid, status });
        });
        Ok(pid)
    }

    /// Publishes a member's end (the orchestrator counts it only for the
    /// incarnation running now).
    async fn report(&mut self, end: Ended, exits: &Exits<'_>) {
        self.running.retain(|r| !(r.run == end.run && r.member == end.member && r.incarnation == end.incarnation));
        let exit = HostExit {
            run: end.run,
            member: end.member.to_string(),
            incarnation: end.incarnation,
            pid: end.pid,
            status: end.status,
        };
        tracing::debug!(run = %exit.run, member = %exit.member, status = %exit.status, "exited");
        if let Err(e) = exits.put(encode(&exit)).await {
            warn!("an exit was not reported: {e}");
        }
    }

    /// Kills every member of `run`, waits for their ends (reporting them),
    /// and removes the run's files.
    async fn stop_run(&mut self, run: &str, ended: &mut Receiver, exits: &Exits<'_>) {
        for r in self.running.iter_mut().filter(|r| r.run == run) {
            if let Some(kill) = r.kill.take() {
                let _ = kill.send(());
            }
        }
        while self.running.iter().any(|r| r.run == run) {
            let Some(end) = ended.recv().await else { break };
            self.report(end, exits).await;
        }
        // The gateway's ports, then the services and the node, then the files.
        match self.runs.remove(run) {
            Some(here) => {
                let bus = here.bus.clone();
                drop(here);
                bus.clean_dead_nodes();
                bus.remove_files();
            }
            None => {
                if let Ok(bus) = self.bus(run) {
                    bus.remove_files();
                }
            }
        }
    }
}

type Receiver = mpsc::UnboundedReceiver<Ended>;

/// Why the daemon could not start a member.
#[derive(Debug, thiserror::Error)]
enum SpawnError {
    /// The run's iceoryx2 namespace on this host cannot be had.
    #[error(transparent)]
    Bus(#[from] OpenError),
    /// The executable did not start.
    #[error("cannot start {member} with {}", exe.display())]
    Exec {
        /// Whom.
        member: Member,
        /// The executable.
        exe: PathBuf,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
}

/// Why a host's daemon gave no answer to a request, or refused it.
#[derive(Debug, thiserror::Error)]
pub enum AskError {
    /// The request could not be sent over the link (Zenoh says why).
    #[error("the request could not be sent: {0}")]
    Send(zenoh::Error),
    /// The daemon's reply is not one of the host protocol's.
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// The daemon refused the request, saying why.
    #[error("{0}")]
    Refused(String),
    /// The daemon's router answered with an error rather than the daemon's reply.
    #[error("error reply: {0:?}")]
    ErrorReply(Vec<u8>),
    /// No daemon of that name is connected (the query ended at once, unanswered).
    #[error("no daemon named {0} answers (not connected)")]
    NotConnected(String),
    /// No reply came in time.
    #[error("no answer within {0:?}")]
    Timeout(Duration),
}

/// Waits up to `timeout` until the daemon of `host` answers a ping over
/// `net`. A session just connected learns the daemon's declarations a moment
/// after its link is up, and a query sent before that reaches no one and
/// ends at once: it is sent again.
pub fn await_host(net: &ZenohBus, host: &str, timeout: Duration) -> Result<(), AskError> {
    let until = std::time::Instant::now() + timeout;
    loop {
        let left = until.saturating_duration_since(std::time::Instant::now());
        match ask(net, host, &HostRequest::Ping, left) {
            Ok(_) => return Ok(()),
            Err(why) if std::time::Instant::now() >= until => return Err(why),
            Err(why) => {
                tracing::debug!(host, "not yet: {why}");
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

/// Asks the daemon of `host` over `net`, waiting up to `timeout` for its reply.
pub fn ask(net: &ZenohBus, host: &str, request: &HostRequest, timeout: Duration) -> Result<HostAnswer, AskError> {
    let started = std::time::Instant::now();
    let replies = net
        .session()
        .get(request_key(host))
        .payload(encode(request))
        .timeout(timeout)
        .wait()
        .map_err(AskError::Send)?;
    match replies.recv() {
        Ok(reply) => match reply.into_result() {
            Ok(sample) => decode::<HostReply>(&sample.payload().to_bytes())?.map_err(|r| AskError::Refused(r.0)),
            Err(e) => Err(AskError::ErrorReply(e.payload().to_bytes().into_owned())),
        },
        Err(_) if started.elapsed() < timeout => Err(AskError::NotConnected(host.to_owned())),
        Err(_) => Err(AskError::Timeout(timeout)),
    }
}
