//! The run's Zenoh side on this host: the router this process runs, and
//! what talks through it. Either every member talks Zenoh itself, each a
//! client of the router on a Unix socket in the run's owner-only folder
//! (`run --transport zenoh`: the transport between hosts, on one host); or,
//! with other hosts, every member talks iceoryx2 and this host's gateway,
//! on the router's session, carries what crosses to the members elsewhere
//! (the other hosts' gateways are the router's clients, see `remote`).

use std::collections::BTreeSet;
use std::sync::{Arc, RwLock};

use twinlayer_ipc::registry;
use twinlayer_net::gateway::{Gateway, REACH, Session};
use twinlayer_net::zenoh::{Members, Mode, Security, ZenohBus, ZenohConfig, unix_endpoint};
use twinlayer_wire::msg::Member;
use twinlayer_wire::transport::OpenError;

use super::{ProcessEndpoint, ProcessSupervisor};
use crate::EngineError;
use crate::launch::Via;

/// Members over Zenoh: the router the orchestrator runs, and where it listens.
pub(super) struct ZenohNet {
    router: ZenohBus,
    /// Where this host's members reach it over Zenoh (`run --transport
    /// zenoh`): a Unix socket in the run's owner-only folder. (Empty with
    /// gateways: members then talk iceoryx2.)
    endpoint: String,
    members: Members,
    /// With other hosts: every member talks iceoryx2, and this host's
    /// gateway (on the router's session) carries what crosses; without, every
    /// member talks Zenoh itself (`run --transport zenoh`). Set once the
    /// run's services exist.
    gateway: Option<HereGateway>,
    /// Whether members talk through gateways (else all over Zenoh).
    gateways: bool,
}

/// The set of members that run on other hosts, shared with the clock's endpoint.
pub(super) type Elsewhere = Arc<RwLock<BTreeSet<Member>>>;

/// This host's gateway, and the members that run elsewhere (whose sends
/// the clock rings: see [`twinlayer_ipc::Placement`]).
struct HereGateway {
    gateway: Gateway,
    elsewhere: Elsewhere,
}

impl ZenohNet {
    /// The clock's endpoint when every member talks Zenoh: a client session
    /// of the router, which is made ready for `members` first.
    pub(super) fn open_clock(&self, run_key: &str, members: &[Member]) -> Result<ProcessEndpoint, EngineError> {
        self.router.register(members);
        let config = ZenohConfig { mode: Mode::Client, connect: vec![self.endpoint.clone()], ..ZenohConfig::default() };
        let bus = ZenohBus::open_shared(run_key, Arc::clone(&self.members), &config)?;
        Ok(ProcessEndpoint::Zenoh(Box::new(bus.endpoint(Member::ORCHESTRATOR, 0)?)))
    }

    /// Makes the router ready for `members` (they join).
    pub(super) fn register(&self, members: &[Member]) {
        self.router.register(members);
    }
}

impl ProcessSupervisor {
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
        self.with_router(vec![endpoint.clone()], endpoint, &Security::Local, false)
    }

    /// Runs the run's Zenoh router, listening on `listen` as `security`
    /// says; this host's members reach it at `endpoint` unless they talk
    /// through `gateways`.
    pub(super) fn with_router(
        mut self,
        listen: Vec<String>,
        endpoint: String,
        security: &Security,
        gateways: bool,
    ) -> Result<Self, EngineError> {
        let members = Members::default();
        let config = ZenohConfig { mode: Mode::Router, listen, connect: vec![], security: security.clone() };
        let router = ZenohBus::open_shared(self.bus.key(), Arc::clone(&members), &config)?;
        self.zenoh = Some(ZenohNet { router, endpoint, members, gateway: None, gateways });
        Ok(self)
    }

    /// The Zenoh side when every member talks Zenoh itself (`run
    /// --transport zenoh`), not iceoryx2 through gateways.
    pub(super) fn all_over_zenoh(&self) -> Option<&ZenohNet> {
        self.zenoh.as_ref().filter(|z| !z.gateways)
    }

    /// Whether the run has other hosts (`run --hosts`), whose members its
    /// gateways reach.
    pub(super) fn has_hosts(&self) -> bool {
        self.zenoh.as_ref().is_some_and(|z| z.gateways)
    }

    /// How a member started on this host reaches the others.
    pub(super) fn via(&self) -> Via<'_> {
        match &self.zenoh {
            None => Via::Ipc,
            // On the orchestrator's host quiet sends stay quiet (see Placement).
            Some(z) if z.gateways => Via::Ipc,
            Some(z) => Via::Zenoh { router: &z.endpoint },
        }
    }

    /// Starts this host's gateway for the run's `members` (all elsewhere
    /// until started here), on the router's session. Returns the members
    /// that run elsewhere, kept up to date as they start.
    pub(super) fn open_gateway(&mut self, members: &[Member], max_len: usize) -> Result<Elsewhere, EngineError> {
        let z = self.zenoh.as_mut().expect("called with Zenoh");
        let gateway = Gateway::start(&self.bus, Session::Use(z.router.clone()), members, max_len)?;
        gateway.here(Member::ORCHESTRATOR, 0).map_err(|why| EngineError::HostRefused {
            host: "this one".to_owned(),
            what: "start its gateway".to_owned(),
            why: why.to_string(),
        })?;
        let elsewhere = Arc::new(RwLock::new(self.remote.placed_elsewhere()));
        z.gateway = Some(HereGateway { gateway, elsewhere: Arc::clone(&elsewhere) });
        Ok(elsewhere)
    }

    /// Every gateway learns of `new` members, which join: this host's, then
    /// each other host's (a host that does not answer is lost).
    pub(super) fn prepare_gateways(&mut self, new: &[Member]) -> Result<(), EngineError> {
        let Some(g) = self.zenoh.as_ref().and_then(|z| z.gateway.as_ref()) else { return Ok(()) };
        g.gateway.add(new).map_err(|why| self.gateway_failed(why.to_string()))?;
        self.prepare_on_hosts(new);
        Ok(())
    }

    fn gateway_failed(&self, why: String) -> EngineError {
        EngineError::HostRefused { host: "this one".to_owned(), what: "route through its gateway".to_owned(), why }
    }

    /// Tells this host's gateway that `member` runs as `incarnation` on
    /// `host` (`None`: this one), before it starts; a member started here
    /// is then made known to every other host ([`Self::reached`]).
    pub(super) fn route(&mut self, member: Member, incarnation: u32, host: Option<&str>) -> Result<(), EngineError> {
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
        if host.is_none() {
            self.reached(member, incarnation, None)?;
        }
        Ok(())
    }

    /// Waits until `member`'s inbox as `incarnation`, subscribed to on
    /// `host` (`None`: this one), is known on every other host, routing
    /// their gateways to it: what is sent to it before would be lost
    /// ([`Gateway::reach`]). This host's gateway must know it; another host
    /// that does not answer is lost.
    pub(super) fn reached(&mut self, member: Member, incarnation: u32, host: Option<&str>) -> Result<(), EngineError> {
        let Some(g) = self.zenoh.as_ref().and_then(|z| z.gateway.as_ref()) else { return Ok(()) };
        if let Some(host) = host {
            g.gateway.reach(member, incarnation, REACH).map_err(|why| EngineError::HostRefused {
                host: host.to_owned(),
                what: format!("start {member}"),
                why: why.to_string(),
            })?;
        }
        self.route_on_hosts(member, incarnation, host);
        Ok(())
    }

    /// Stops this host's gateway (its ports go before the services they are of).
    pub(super) fn stop_gateway(&mut self) {
        if let Some(z) = self.zenoh.as_mut() {
            z.gateway = None;
        }
    }
}
