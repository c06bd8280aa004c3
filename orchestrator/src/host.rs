//! Several hosts (DESIGN.md §9): the host daemon (`twinlayer host`) that
//! starts members on an orchestrator's request and reports their ends, and
//! what an orchestrator needs to place members on hosts.
//!
//! The daemon is a Zenoh router listening where it is told. Its members are
//! processes of the twinlayer executable that talk over Zenoh as clients of
//! that router; the orchestrator's own router connects to it, so messages
//! between hosts travel router to router. The daemon answers requests
//! ([`twinlayer_bus::host::HostRequest`]) as Zenoh queries, publishes every
//! member's end, and holds a liveliness token while it runs. When it stops
//! (SIGTERM, SIGINT, or its caller's flag) its members are killed and their
//! files removed; its members exit by themselves when it is gone (their
//! parent changed).

use std::path::PathBuf;
use std::process::Child;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tracing::{info, warn};
use twinlayer_bus::control::codec::{decode, encode};
use twinlayer_bus::host::{HostAnswer, HostExit, HostReply, HostRequest, alive_key, exits_key, request_key};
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

/// A member the daemon started.
struct Running {
    run: String,
    member: Member,
    incarnation: u32,
    child: Child,
}

/// The endpoint this host's members connect to: the daemon's own, with an
/// unspecified address made loopback.
fn local_endpoint(listen: &str) -> String {
    listen.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")
}

/// Runs the daemon until `stop` is raised.
pub fn serve(opts: &HostOptions, stop: &AtomicBool) -> Result<(), EngineError> {
    let auth = opts.secret.clone().map(|file| Auth { file });
    let config = ZenohConfig { mode: Mode::Router, listen: vec![opts.listen.clone()], connect: vec![], auth };
    let net = ZenohBus::open("host", &[], &config)?;
    let session = net.session();
    let zfail = |what: &'static str| {
        move |source| EngineError::Bus(OpenError::Service { what, member: Member::ORCHESTRATOR, source }.into())
    };
    let requests = session.declare_queryable(request_key(&opts.name)).wait().map_err(zfail("host requests"))?;
    // Unbatched and never dropped: a member's end is news the clock waits for.
    let exits = session
        .declare_publisher(exits_key(&opts.name))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(zfail("host exits"))?;
    let _alive = session.liveliness().declare_token(alive_key(&opts.name)).wait().map_err(zfail("liveliness"))?;
    info!(host = %opts.name, listen = %opts.listen, authenticated = opts.secret.is_some(), "host daemon up");
    if opts.secret.is_none() {
        warn!(host = %opts.name, "no --secret: anyone who reaches {} can start members here", opts.listen);
    }
    let mut running: Vec<Running> = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        if let Ok(Some(query)) = requests.recv_timeout(Duration::from_millis(5)) {
            let reply = match query.payload().map(|p| decode::<HostRequest>(&p.to_bytes())) {
                Some(Ok(request)) => handle(opts, request, &mut running),
                Some(Err(e)) => Err(format!("not a request: {e}")),
                None => Err("an empty request".to_owned()),
            };
            if let Err(e) = query.reply(query.key_expr().clone(), encode(&reply)).wait() {
                warn!("a reply was not sent: {e}");
            }
        }
        running.retain_mut(|r| match r.child.try_wait() {
            Ok(Some(status)) => {
                let exit = HostExit {
                    run: r.run.clone(),
                    member: r.member.to_string(),
                    incarnation: r.incarnation,
                    pid: r.child.id(),
                    status: status.to_string(),
                };
                tracing::debug!(run = %exit.run, member = %exit.member, status = %exit.status, "exited");
                if let Err(e) = exits.put(encode(&exit)).wait() {
                    warn!("an exit was not reported: {e}");
                }
                false
            }
            _ => true,
        });
    }
    info!(host = %opts.name, members = running.len(), "host daemon stopping");
    let runs: Vec<String> = running.iter().map(|r| r.run.clone()).collect();
    for r in &mut running {
        let _ = r.child.kill();
        let _ = r.child.wait();
    }
    for run in runs {
        if let Ok(bus) = RunBus::new(&run) {
            bus.remove_files();
        }
    }
    Ok(())
}

fn handle(opts: &HostOptions, request: HostRequest, running: &mut Vec<Running>) -> HostReply {
    match request {
        HostRequest::Ping => Ok(HostAnswer::Name(opts.name.clone())),
        HostRequest::Publish { run, epoch, scenario } => {
            let bus = RunBus::new(&run).map_err(|e| e.to_string())?;
            let path = registry::epoch_scenario_path(&bus, epoch);
            std::fs::create_dir_all(bus.root()).map_err(|e| format!("cannot create {}: {e}", bus.root().display()))?;
            std::fs::write(&path, scenario).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
            Ok(HostAnswer::Done)
        }
        HostRequest::Start { run, member, incarnation, epoch, window } => {
            let m: Member = member.parse()?;
            if let Some(i) = running.iter().position(|r| r.run == run && r.member == m) {
                let mut old = running.remove(i);
                let _ = old.child.kill();
                let _ = old.child.wait();
            }
            let child = spawn(opts, &run, m, incarnation, epoch, window)?;
            let pid = child.id();
            info!(%run, member = %m, incarnation, pid, "started");
            running.push(Running { run, member: m, incarnation, child });
            Ok(HostAnswer::Pid(pid))
        }
        HostRequest::Kill { run, member } => {
            let m: Member = member.parse()?;
            let r = running.iter_mut().find(|r| r.run == run && r.member == m).ok_or(format!("no {m} here"))?;
            r.child.kill().map_err(|e| format!("cannot kill {m}: {e}"))?;
            Ok(HostAnswer::Done)
        }
        HostRequest::StopRun { run } => {
            for r in running.iter_mut().filter(|r| r.run == run) {
                let _ = r.child.kill();
                let _ = r.child.wait();
            }
            running.retain(|r| r.run != run);
            if let Ok(bus) = RunBus::new(&run) {
                bus.remove_files();
            }
            Ok(HostAnswer::Done)
        }
    }
}

fn spawn(opts: &HostOptions, run: &str, m: Member, incarnation: u32, epoch: u64, window: u64) -> Result<Child, String> {
    let bus = RunBus::new(run).map_err(|e| e.to_string())?;
    let scenario = registry::epoch_scenario_path(&bus, epoch);
    let router = local_endpoint(&opts.listen);
    let how = Start { incarnation, epoch, window };
    let mut cmd = member_command(&opts.exe, run, &scenario, m, how, Some((&router, opts.secret.as_deref())));
    cmd.spawn().map_err(|e| format!("cannot start {m} with {}: {e}", opts.exe.display()))
}

/// Asks the daemon of `host` over `net`, waiting up to `timeout` for its reply.
pub fn ask(net: &ZenohBus, host: &str, request: &HostRequest, timeout: Duration) -> Result<HostAnswer, String> {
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
        Err(_) => Err(format!("no answer within {timeout:?}")),
    }
}
