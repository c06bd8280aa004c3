//! Several hosts (DESIGN.md §9): the host daemon (`twinlayer host`) that
//! starts members on an orchestrator's request and reports their ends, and
//! what an orchestrator needs to place members on hosts.
//!
//! The daemon is a Zenoh router listening where it is told. Its members are
//! processes of the twinlayer executable that talk over Zenoh as clients of
//! that router; the orchestrator's own router connects to it, so messages
//! between hosts travel router to router. The daemon answers requests
//! ([`twinlayer_bus::host::HostRequest`]) as Zenoh queries, publishes every
//! member's end, and holds a liveliness token while it runs. When a run's
//! orchestrator goes (its liveliness token withdrawn: it ended, died, or was
//! cut off) the run's members here are killed and its files removed; so are
//! all when the daemon stops (SIGTERM, SIGINT). Its members exit by
//! themselves when it is gone (their parent changed).

use std::path::PathBuf;
use std::time::Duration;

use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::{mpsc, oneshot};

use tracing::{info, warn};
use twinlayer_bus::control::codec::{decode, encode};
use twinlayer_bus::host::{
    HostAnswer, HostExit, HostReply, HostRequest, alive_key, exits_key, orchestrator_key, request_key,
};
use twinlayer_bus::ipc::RunBus;
use twinlayer_bus::msg::Member;
use twinlayer_bus::registry;
use twinlayer_bus::transport::OpenError;
use twinlayer_bus::zenoh::{Auth, Mode, ZenohBus, ZenohConfig};
use zenoh::Wait as _;

use crate::EngineError;
use crate::process::member_command;
use crate::supervisor::Start;

/// Where a host is and which members it takes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostSpec {
    /// Its name.
    pub name: String,
    /// Its daemon's Zenoh endpoint (`tcp/10.0.0.2:7447`).
    pub endpoint: String,
    /// Globs over member names (`agent-*`, `twin-3`, `leader`).
    pub members: Vec<String>,
    /// The orchestrator's router as that host's members reach it, when it
    /// is not the address this host sends from at the router's port (a NAT
    /// or a forwarded port between them): dialled as given.
    pub orchestrator: Option<String>,
}

/// The host of each member that some host claims (the first whose globs
/// match its name); members no host claims are not in the map.
pub fn placement(hosts: &[HostSpec], members: &[Member]) -> Result<Vec<(Member, String)>, String> {
    let mut placed = Vec::new();
    let patterns: Vec<(String, Vec<glob::Pattern>)> = hosts
        .iter()
        .map(|h| {
            let p = h.members.iter().map(|g| glob::Pattern::new(g).map_err(|e| format!("host {}: `{g}`: {e}", h.name)));
            Ok((h.name.clone(), p.collect::<Result<Vec<_>, String>>()?))
        })
        .collect::<Result<_, String>>()?;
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
    /// The executable its members run.
    pub exe: PathBuf,
    /// A file whose first line is `user:password`: when given, only a
    /// session presenting it may connect (orchestrators, its own members).
    pub secret: Option<PathBuf>,
}

/// A member the daemon started, while it runs.
struct Running {
    run: String,
    /// The run's namespace key (its orchestrator's liveliness names it).
    key: String,
    member: Member,
    incarnation: u32,
    /// Tells the task that waits for the process to kill it.
    kill: Option<oneshot::Sender<()>>,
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
    let auth = opts.secret.clone().map(|file| Auth { file });
    let config = ZenohConfig { mode: Mode::Router, listen: vec![opts.listen.clone()], connect: vec![], auth };
    // Opened before the runtime: Zenoh's blocking calls must not run inside it.
    let net = ZenohBus::open("host", &[], &config)?;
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
    info!(host = %opts.name, listen = %opts.listen, authenticated = opts.secret.is_some(), "host daemon up");
    if opts.secret.is_none() {
        warn!(host = %opts.name, "no --secret: anyone who reaches {} can start members here", opts.listen);
    }
    let (ended_tx, mut ended) = mpsc::unbounded_channel();
    let mut host = Host { opts, running: Vec::new(), ended_tx };
    loop {
        tokio::select! {
            _ = sigint.recv() => break,
            _ = sigterm.recv() => break,
            query = requests.recv_async() => {
                let Ok(query) = query else { break };
                let reply = match query.payload().map(|p| decode::<HostRequest>(&p.to_bytes())) {
                    Some(Ok(request)) => host.handle(request, &mut ended, &exits).await,
                    Some(Err(e)) => Err(format!("not a request: {e}")),
                    None => Err("an empty request".to_owned()),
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
                        host.running.iter().filter(|r| r.key == key).map(|r| r.run.clone()).collect();
                    if let Some(run) = runs.first() {
                        warn!(%run, members = runs.len(), "the run's orchestrator is gone: its members are stopped");
                        host.stop_run(run, &mut ended, &exits).await;
                    }
                }
            }
        }
    }
    info!(host = %opts.name, members = host.running.len(), "host daemon stopping");
    let runs: Vec<String> = host.running.iter().map(|r| r.run.clone()).collect();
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
    ended_tx: mpsc::UnboundedSender<Ended>,
}

impl Host<'_> {
    async fn handle(&mut self, request: HostRequest, ended: &mut Receiver, exits: &Exits<'_>) -> HostReply {
        match request {
            HostRequest::Ping => Ok(HostAnswer::Name(self.opts.name.clone())),
            HostRequest::Publish { run, epoch, scenario } => {
                let bus = RunBus::new(&run).map_err(|e| e.to_string())?;
                let path = registry::epoch_scenario_path(&bus, epoch);
                std::fs::create_dir_all(bus.root())
                    .map_err(|e| format!("cannot create {}: {e}", bus.root().display()))?;
                std::fs::write(&path, scenario).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
                Ok(HostAnswer::Done)
            }
            HostRequest::Start { run, router, member, incarnation, epoch, window } => {
                let m: Member = member.parse()?;
                // What is left of its earlier incarnation is killed; its end is
                // reported as that incarnation's.
                if let Some(i) = self.running.iter().position(|r| r.run == run && r.member == m) {
                    let mut old = self.running.remove(i);
                    if let Some(kill) = old.kill.take() {
                        let _ = kill.send(());
                    }
                }
                let pid = self.spawn(&run, &router, m, Start { incarnation, epoch, window })?;
                info!(%run, member = %m, incarnation, pid, "started");
                Ok(HostAnswer::Pid(pid))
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

    /// Starts member `m` of `run`; a task waits for its end.
    fn spawn(&mut self, run: &str, router: &str, m: Member, how: Start) -> Result<u32, String> {
        let bus = RunBus::new(run).map_err(|e| e.to_string())?;
        let scenario = registry::epoch_scenario_path(&bus, how.epoch);
        let exe = &self.opts.exe;
        let cmd = member_command(exe, run, &scenario, m, how, Some((router, self.opts.secret.as_deref())));
        let mut child = tokio::process::Command::from(cmd)
            .spawn()
            .map_err(|e| format!("cannot start {m} with {}: {e}", exe.display()))?;
        let pid = child.id().unwrap_or(0);
        let (kill, killed) = oneshot::channel::<()>();
        let ended = self.ended_tx.clone();
        let (run, incarnation) = (run.to_owned(), how.incarnation);
        self.running.push(Running {
            run: run.clone(),
            key: bus.key().to_owned(),
            member: m,
            incarnation,
            kill: Some(kill),
        });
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
        if let Ok(bus) = RunBus::new(run) {
            bus.remove_files();
        }
    }
}

type Receiver = mpsc::UnboundedReceiver<Ended>;

/// Waits up to `timeout` until the daemon of `host` answers a ping over
/// `net`. A session just connected learns the daemon's declarations a moment
/// after its link is up, and a query sent before that reaches no one and
/// ends at once: it is sent again.
pub fn await_host(net: &ZenohBus, host: &str, timeout: Duration) -> Result<(), String> {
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
pub fn ask(net: &ZenohBus, host: &str, request: &HostRequest, timeout: Duration) -> Result<HostAnswer, String> {
    let started = std::time::Instant::now();
    let replies = net
        .session()
        .get(request_key(host))
        .payload(encode(request))
        .timeout(timeout)
        .wait()
        .map_err(|e| e.to_string())?;
    match replies.recv() {
        Ok(reply) => match reply.into_result() {
            Ok(sample) => decode::<HostReply>(&sample.payload().to_bytes()).map_err(|e| e.to_string())?,
            Err(e) => Err(format!("error reply: {:?}", e.payload().to_bytes())),
        },
        Err(_) if started.elapsed() < timeout => Err(format!("no daemon named {host} answers (not connected)")),
        Err(_) => Err(format!("no answer within {timeout:?}")),
    }
}
