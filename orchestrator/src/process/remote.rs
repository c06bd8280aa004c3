//! Members on other hosts (`run --hosts`, DESIGN.md §9), started by those
//! hosts' daemons (`twinlayer host`, [`crate::host`]). The orchestrator holds
//! a client session of each daemon's router ([`HostLink`]): requests go
//! there, and the daemon's reports of its members' ends and its liveliness
//! come back. A host whose link ends, whose liveliness goes, or that does
//! not answer a request is lost: its members are reported ended (each
//! once), and those placed on it start on this host from then on.

use std::collections::{BTreeSet, HashMap};
use std::time::{Duration, Instant};

use tracing::{info, warn};
use twinlayer_core::scenario::Scenario;
use twinlayer_ipc::Limits;
use twinlayer_net::host::{HostAnswer, HostExit, HostRequest, alive_key, exits_key, orchestrator_key};
use twinlayer_net::zenoh::{Mode, Security, ZenohBus, ZenohConfig};
use twinlayer_wire::control::codec::decode;
use twinlayer_wire::msg::Member;
use twinlayer_wire::transport::OpenError;
use zenoh::Wait as _;

use super::ProcessSupervisor;
use crate::host::{self, HostSpec};
use crate::supervisor::{Exited, HostLoss, Hosts, KillError, PlaceError, Start};
use crate::{EngineError, chain};

/// How long a host daemon has to answer a request.
const HOST_TIMEOUT: Duration = Duration::from_secs(5);

/// Members placed on other hosts (their daemons start them). Empty when the
/// run has no other hosts.
#[derive(Default)]
pub(super) struct Remote {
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

impl Remote {
    /// The pid of `m` on its host, if it runs on another one.
    pub(super) fn pid(&self, m: Member) -> Option<u32> {
        self.running.get(&m).map(|(_, _, pid)| *pid)
    }

    /// The members placed on other hosts.
    pub(super) fn placed_elsewhere(&self) -> BTreeSet<Member> {
        self.placement.iter().filter(|(_, h)| h.is_some()).map(|(m, _)| *m).collect()
    }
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

type Reports = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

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
        host::await_host(&net, &h.name, HOST_TIMEOUT).map_err(|e| unreachable(e.to_string()))?;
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

/// Why the address by which another host reaches this one was not found.
#[derive(Debug, thiserror::Error)]
enum SourceIpError {
    /// The endpoint is not `quic/ADDR:PORT` (nor `tcp/ADDR:PORT`).
    #[error("`{0}` is not a quic/ADDR:PORT endpoint")]
    NotAnEndpoint(String),
    /// Its address could not be resolved.
    #[error("`{addr}` cannot be resolved")]
    Resolve {
        /// The address, as the endpoint gives it.
        addr: String,
        /// What the resolver said.
        #[source]
        source: std::io::Error,
    },
    /// Its address resolves to nothing.
    #[error("`{0}` names no address")]
    NoAddress(String),
    /// No UDP socket could be opened to ask the kernel for the route.
    #[error("cannot open a UDP socket to find the route to it")]
    Socket(#[source] std::io::Error),
    /// The kernel knows no route to it.
    #[error("no route to {to}")]
    NoRoute {
        /// Its address.
        to: std::net::SocketAddr,
        /// What the kernel said.
        #[source]
        source: std::io::Error,
    },
    /// The socket routed to it has no local address.
    #[error("the socket routed to it has no local address")]
    LocalAddress(#[source] std::io::Error),
}

/// The address this machine sends from to reach `endpoint` (`quic/ADDR:PORT`
/// or `tcp/ADDR:PORT`): where that host reaches this one. (A UDP socket's
/// connect sends nothing.)
fn source_ip(endpoint: &str) -> Result<std::net::IpAddr, SourceIpError> {
    use std::net::ToSocketAddrs as _;
    let addr = ["quic/", "tcp/"]
        .iter()
        .find_map(|p| endpoint.strip_prefix(p))
        .ok_or_else(|| SourceIpError::NotAnEndpoint(endpoint.to_owned()))?;
    let addr = addr.split(['#', '?']).next().unwrap_or(addr);
    let to = addr
        .to_socket_addrs()
        .map_err(|source| SourceIpError::Resolve { addr: addr.to_owned(), source })?
        .next()
        .ok_or_else(|| SourceIpError::NoAddress(addr.to_owned()))?;
    let any: std::net::SocketAddr = if to.is_ipv4() { ([0, 0, 0, 0], 0).into() } else { ([0u16; 8], 0).into() };
    let socket = std::net::UdpSocket::bind(any).map_err(SourceIpError::Socket)?;
    socket.connect(to).map_err(|source| SourceIpError::NoRoute { to, source })?;
    Ok(socket.local_addr().map_err(SourceIpError::LocalAddress)?.ip())
}

impl ProcessSupervisor {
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
            let ip = source_ip(&h.endpoint).map_err(|e| unusable(chain(&e)))?;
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
        self.with_router(listen, String::new(), &security, true)?.link_hosts(reached, placement, &security)
    }

    /// Opens the link to each of `hosts` (with the orchestrator's router as
    /// that host reaches it); the members of `placement` start there.
    fn link_hosts(
        mut self,
        hosts: Vec<(HostSpec, String)>,
        placement: Vec<(Member, String)>,
        security: &Security,
    ) -> Result<Self, EngineError> {
        let mut links = HashMap::new();
        for (h, router) in &hosts {
            let link = HostLink::open(h, self.bus.key(), security, router.clone())?;
            info!(host = %h.name, endpoint = %h.endpoint, gateway_connects_to = %link.router, "host daemon answers");
            links.insert(h.name.clone(), link);
        }
        let hosts = hosts.into_iter().map(|(h, _)| h).collect();
        let placement = placement.into_iter().map(|(m, h)| (m, Some(h))).collect();
        self.remote = Remote { hosts, links, placement, ..Remote::default() };
        Ok(self)
    }

    /// The host `m` is to run on, when it is not this one: where it was
    /// placed, else the first host whose globs claim it (a follower that
    /// joins goes where the hosts file puts its name).
    pub(super) fn host_of(&self, m: Member) -> Option<String> {
        if let Some(h) = self.remote.placement.get(&m) {
            return h.clone();
        }
        host::placement(&self.remote.hosts, &[m]).ok()?.pop().map(|(_, h)| h)
    }

    /// The names of the other hosts (not lost).
    fn host_names(&self) -> Vec<String> {
        self.remote.hosts.iter().map(|h| h.name.clone()).collect()
    }

    /// Asks host `host` to do `request`.
    fn ask(&self, host: &str, what: &str, request: &HostRequest) -> Result<HostAnswer, EngineError> {
        let refused = |why| EngineError::HostRefused { host: host.to_owned(), what: what.to_owned(), why };
        let link = self.remote.links.get(host).ok_or_else(|| refused("not a host of this run (or lost)".to_owned()))?;
        host::ask(&link.net, host, request, HOST_TIMEOUT).map_err(|e| refused(e.to_string()))
    }

    /// Host `host` is gone (`why`): its members are ended (reported one by
    /// one), and members placed on it start on this host from now on.
    fn lose_host(&mut self, host: &str, why: &str) {
        let remote = &mut self.remote;
        if !remote.hosts.iter().any(|h| h.name == host) {
            return;
        }
        warn!(host, "host lost ({why}): its members start on this host from now on");
        // Nothing is asked of it any more (a scenario to keep, the run's stop).
        remote.hosts.retain(|h| h.name != host);
        // Closing a session whose peer fell silent waits on its link (seconds,
        // seen here): it closes beside the run, not in the clock's way.
        if let Some(link) = remote.links.remove(host) {
            std::thread::spawn(move || drop(link));
        }
        // Its members stay here, even where another host's globs claim them.
        for h in remote.placement.values_mut().filter(|h| h.as_deref() == Some(host)) {
            *h = None;
        }
        let gone: Vec<Member> = remote.running.iter().filter(|(_, (h, _, _))| h == host).map(|(m, _)| *m).collect();
        for &m in &gone {
            let (_, _, pid) = remote.running.remove(&m).expect("listed");
            remote.orphans.push(Exited {
                member: m,
                pid,
                status: format!("host {host} lost"),
                seen: None,
                host_lost: true,
            });
        }
        remote.lost.push(HostLoss { host: host.to_owned(), why: why.to_owned(), members: gone });
    }

    /// A report of a remote member's end, for its incarnation running now.
    pub(super) fn remote_exit(&mut self) -> Option<Exited> {
        let mut lost = Vec::new();
        for (name, link) in &self.remote.links {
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
        if let Some(orphan) = self.remote.orphans.pop() {
            return Some(orphan);
        }
        let run = self.bus.run_id();
        let remote = &mut self.remote;
        for link in remote.links.values() {
            while let Ok(Some(sample)) = link.exits.try_recv() {
                let Ok(exit) = decode::<HostExit>(&sample.payload().to_bytes()) else { continue };
                tracing::debug!(run = %exit.run, member = %exit.member, incarnation = exit.incarnation, "a host reports an exit");
                let Ok(member) = exit.member.parse::<Member>() else { continue };
                let current = remote.running.get(&member).is_some_and(|(_, inc, _)| *inc == exit.incarnation);
                if exit.run == run && current {
                    let (host, _, pid) = remote.running.remove(&member).expect("just found");
                    return Some(Exited {
                        member,
                        pid,
                        status: format!("{} on host {host}", exit.status),
                        seen: None,
                        host_lost: false,
                    });
                }
            }
        }
        None
    }

    /// Opens the run on every other host: its services there for `members`,
    /// sized by `limits`, and that host's gateway.
    pub(super) fn open_on_hosts(&mut self, members: &[Member], limits: Limits) -> Result<(), EngineError> {
        let names: Vec<String> = members.iter().map(ToString::to_string).collect();
        for host in self.host_names() {
            let router = self.remote.links.get(&host).map(|l| l.router.clone());
            let request = HostRequest::Open {
                run: self.bus.run_id().to_owned(),
                router: router.unwrap_or_default(),
                members: names.clone(),
                senders: limits.senders,
                few_senders: limits.few_senders,
                nodes: limits.nodes,
                max_len: limits.max_len,
                buffer: limits.buffer,
            };
            self.ask(&host, "open the run", &request)?;
        }
        Ok(())
    }

    /// Every other host makes its services and gateway ready for `new`
    /// members, which join; a host that does not answer is lost.
    pub(super) fn prepare_on_hosts(&mut self, new: &[Member]) {
        let names: Vec<String> = new.iter().map(ToString::to_string).collect();
        for host in self.host_names() {
            let request = HostRequest::Prepare { run: self.bus.run_id().to_owned(), members: names.clone() };
            // A host that does not answer is lost, as when it cannot start a member.
            if let Err(e) = self.ask(&host, "prepare joining members", &request) {
                self.lose_host(&host, &e.to_string());
            }
        }
    }

    /// Every other host's gateway but `host`'s learns that `member` runs
    /// now as `incarnation`, and answers once it knows its inbox; a host
    /// that does not answer is lost.
    pub(super) fn route_on_hosts(&mut self, member: Member, incarnation: u32, host: Option<&str>) {
        let request = HostRequest::Route { run: self.bus.run_id().to_owned(), member: member.to_string(), incarnation };
        for other in self.host_names().into_iter().filter(|h| Some(h.as_str()) != host) {
            if let Err(e) = self.ask(&other, &format!("route to {member}"), &request) {
                self.lose_host(&other, &e.to_string());
            }
        }
    }

    /// Every other host keeps `scenario` for `epoch`.
    pub(super) fn publish_on_hosts(&mut self, epoch: u64, scenario: &Scenario) -> Result<(), EngineError> {
        for host in self.host_names() {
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
        Ok(())
    }

    /// Starts `member` on the other host it is placed on, if it is; whether
    /// it started there. A host that cannot start it is lost, and it is to
    /// start here instead.
    pub(super) fn start_on_its_host(&mut self, member: Member, how: Start) -> bool {
        // Starting it answers for an end of its that a lost host left unreported.
        self.remote.orphans.retain(|o| o.member != member);
        let Some(host) = self.host_of(member) else { return false };
        match self.start_on(&host, member, how) {
            Ok(pid) => {
                self.remote.running.insert(member, (host, how.incarnation, pid));
                true
            }
            // Its host is gone (or refuses): it starts here instead.
            Err(e) => {
                warn!(member = %member, "{e}");
                self.lose_host(&host, &e.to_string());
                self.remote.orphans.retain(|o| o.member != member);
                false
            }
        }
    }

    /// Starts `member` on `host`: this host's route first, then the
    /// daemon's start, then every host knows its inbox.
    fn start_on(&mut self, host: &str, member: Member, how: Start) -> Result<u32, EngineError> {
        self.route(member, how.incarnation, Some(host))?;
        let request = HostRequest::Start {
            run: self.bus.run_id().to_owned(),
            member: member.to_string(),
            incarnation: how.incarnation,
            epoch: how.epoch,
            window: how.window,
        };
        let pid = match self.ask(host, &format!("start {member}"), &request)? {
            HostAnswer::Pid(pid) => pid,
            _ => 0,
        };
        if let Err(e) = self.reached(member, how.incarnation, Some(host)) {
            // Unreachable, it is started again elsewhere as the same
            // incarnation: this process must not send as well.
            let _ = self.kill_on(host, member);
            return Err(e);
        }
        Ok(pid)
    }

    /// Has `host`'s daemon kill `member`.
    pub(super) fn kill_on(&self, host: &str, member: Member) -> Result<(), KillError> {
        let request = HostRequest::Kill { run: self.bus.run_id().to_owned(), member: member.to_string() };
        self.ask(host, &format!("kill {member}"), &request).map(|_| ()).map_err(|e| KillError::Host(Box::new(e)))
    }

    /// Waits up to `grace` for the remote ones of `members` (told to stop
    /// over the bus) to end, and has their daemons kill the rest.
    pub(super) fn reap_elsewhere(&mut self, members: &[Member], grace: Duration) {
        // Members of a lost host that leave: their ends concern no one.
        self.remote.orphans.retain(|o| !members.contains(&o.member));
        let until = Instant::now() + grace;
        while members.iter().any(|m| self.remote.running.contains_key(m)) && Instant::now() < until {
            if self.remote_exit().is_none() {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        for &m in members {
            if let Some((host, _, _)) = self.remote.running.remove(&m) {
                let request = HostRequest::Kill { run: self.bus.run_id().to_owned(), member: m.to_string() };
                let _ = self.ask(&host, &format!("kill {m}"), &request);
            }
        }
    }

    /// Every other host stops the run (its members, its gateway, its files).
    pub(super) fn stop_on_hosts(&self) {
        for host in self.host_names() {
            let _ = self.ask(&host, "stop the run", &HostRequest::StopRun { run: self.bus.run_id().to_owned() });
        }
    }
}

impl Hosts for ProcessSupervisor {
    fn host(&self, member: Member) -> Option<String> {
        self.remote.running.get(&member).map(|(h, _, _)| h.clone())
    }

    fn place(&mut self, member: Member, host: &str) -> Result<(), PlaceError> {
        if !self.remote.hosts.iter().any(|h| h.name == host) {
            let hosts = self.host_names();
            return Err(PlaceError::Unknown { host: host.to_owned(), hosts });
        }
        self.remote.placement.insert(member, Some(host.to_owned()));
        Ok(())
    }

    fn lost_hosts(&mut self) -> Vec<HostLoss> {
        std::mem::take(&mut self.remote.lost)
    }
}
