//! Members as OS processes over iceoryx2 (DESIGN.md §2, §4, §8): the
//! supervisor of `twinlayer run`. It creates the run's services up front,
//! starts every member as a child process of the twinlayer executable
//! (`twinlayer ROLE --run ID --scenario FILE …`), notices a child's end as
//! soon as its exit begins (a watcher of its life word alerts the clock's
//! doorbell; SIGCHLD rings it too, after the kernel's teardown), watches
//! processes started by hand by their pid, and removes the run's shared
//! memory at the end.
//!
//! # Layout
//!
//! - this file: what a [`ProcessSupervisor`] holds, how it is made, and the
//!   [`Supervisor`] it is, each step handed to the concern it is of;
//! - `children`: a member's OS process on this host — spawned, watched
//!   through its life word, killed and reaped;
//! - `joiners`: processes started by hand, adopted by their pid ([`Joiners`]);
//! - `cpus`: the processes on this host's CPUs ([`CpuPlacement`], over
//!   [`crate::cpus`]);
//! - `zenoh`: the Zenoh router this process runs, this host's gateway, and
//!   members all over Zenoh (`run --transport zenoh`);
//! - `remote`: members on other hosts — the links to their daemons,
//!   placement, lost hosts and the ends they leave unreported ([`Hosts`]);
//! - `endpoint`: the clock's endpoint, over iceoryx2 or Zenoh.

mod children;
mod cpus;
mod endpoint;
mod joiners;
mod remote;
mod zenoh;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use tracing::{info, warn};
use twinlayer_control::ControlServer;
use twinlayer_core::scenario::Scenario;
use twinlayer_ipc::doorbell::Doorbell;
use twinlayer_ipc::registry::{self, RunInfo};
use twinlayer_ipc::{IpcEndpoint, Limits, Placement, RunBus, RunNode, Services, create_services};
use twinlayer_wire::msg::Member;

use crate::EngineError;
use crate::control::IpcControl;
use crate::cpus::CpuPlan;
use crate::launch::Program;
use crate::supervisor::{CpuPlacement, Exited, Hosts, Joiners, KillError, Sizing, Start, Supervisor};

use self::children::Process;
pub use self::endpoint::ProcessEndpoint;
use self::remote::Remote;
use self::zenoh::ZenohNet;

pub use crate::launch::ROLE_EXE_ENV;

/// The program that runs roles ([`Program::roles`]).
pub fn role_exe() -> Result<Program, EngineError> {
    Program::roles().map_err(EngineError::Executable)
}

/// The members of one run as OS processes.
pub struct ProcessSupervisor {
    /// With other hosts, or with every member on Zenoh: the Zenoh side.
    zenoh: Option<ZenohNet>,
    /// Members on other hosts, and what is known of them (nothing without
    /// other hosts). Dropped after the router, as when it was part of it.
    remote: Remote,
    bus: RunBus,
    exe: Program,
    /// Agents whose plant is a Python function: follower id → `FILE[:FUNCTION]`.
    python_plants: HashMap<u32, String>,
    /// Where each epoch's scenario is, for members started or reloading.
    scenarios: HashMap<u64, PathBuf>,
    procs: Vec<(Member, Process)>,
    child_exited: Arc<AtomicBool>,
    /// Whether a child may have ended since the children were last looked
    /// at (a SIGCHLD, or a life word's end): see `exited_here`.
    reap_due: Arc<AtomicBool>,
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

impl ProcessSupervisor {
    /// Starts the agents of `plants` (follower id → `FILE[:FUNCTION]`) as
    /// the Python package's members, whose plant is that Python function
    /// ([`Program::python_plant`]); a respawn starts them the same way.
    pub fn with_python_plants(mut self, plants: HashMap<u32, String>) -> Self {
        self.python_plants = plants;
        self
    }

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
        let reap_due = Arc::new(AtomicBool::new(true));
        for flag in [&child_exited, &reap_due] {
            signal_hook::flag::register(signal_hook::consts::SIGCHLD, Arc::clone(flag))
                .map_err(|e| EngineError::Signal("SIGCHLD", e))?;
        }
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
            remote: Remote::default(),
            bus,
            exe: role_exe()?,
            python_plants: HashMap::new(),
            scenarios: HashMap::from([(0, scenario_path.to_path_buf())]),
            procs: Vec::new(),
            child_exited,
            reap_due,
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
}

impl Supervisor for ProcessSupervisor {
    type Endpoint = ProcessEndpoint;

    fn open(&mut self, members: &[Member], sizing: Sizing) -> Result<ProcessEndpoint, EngineError> {
        if let Some(z) = self.all_over_zenoh() {
            return z.open_clock(self.bus.key(), members);
        }
        let limits = Limits {
            senders: sizing.senders,
            few_senders: sizing.few_senders,
            nodes: sizing.nodes,
            max_len: sizing.max_len,
            buffer: sizing.buffer,
        };
        self.limits = Some(limits);
        self.pin_clock();
        self.services.push(create_services(self.node(), members, limits)?);
        self.prepared = members.to_vec();
        let mut ep = IpcEndpoint::open(self.bus.node(Member::ORCHESTRATOR)?, Member::ORCHESTRATOR, 0, limits.max_len)?;
        self.hear_children(&mut ep)?;
        for &m in members.iter().filter(|&&m| m != Member::ORCHESTRATOR) {
            ep.connect(m)?;
        }
        if self.zenoh.is_some() {
            let elsewhere = self.open_gateway(members, limits.max_len)?;
            self.open_on_hosts(members, limits)?;
            ep = ep.placed(Placement::Clock(elsewhere));
        }
        Ok(ProcessEndpoint::Ipc(Box::new(ep)))
    }

    fn prepare(&mut self, members: &[Member]) -> Result<(), EngineError> {
        if let Some(z) = self.all_over_zenoh() {
            z.register(members);
            return Ok(());
        }
        let new: Vec<Member> = members.iter().copied().filter(|m| !self.prepared.contains(m)).collect();
        if new.is_empty() {
            return Ok(());
        }
        let limits = self.limits.expect("the run's services are open before members join");
        self.services.push(create_services(self.node(), &new, limits)?);
        self.prepared.extend(new.iter().copied());
        self.prepare_gateways(&new)
    }

    fn publish(&mut self, epoch: u64, scenario: &Scenario) -> Result<(), EngineError> {
        self.publish_on_hosts(epoch, scenario)?;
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
        if self.start_on_its_host(member, how) {
            return Ok(());
        }
        self.route(member, how.incarnation, None)?;
        self.start_child(member, how)
    }

    fn kill(&mut self, member: Member) -> Result<(), KillError> {
        match self.host_of(member) {
            Some(host) => self.kill_on(&host, member),
            None => self.kill_here(member),
        }
    }

    fn exited(&mut self) -> Option<Exited> {
        self.exited_here().or_else(|| self.remote_exit())
    }

    fn reap(&mut self, members: &[Member], grace: Duration) {
        self.reap_elsewhere(members, grace);
        self.reap_here(members, grace);
    }

    fn pid(&self, member: Member) -> Option<u32> {
        self.remote.pid(member).or_else(|| self.procs.iter().find(|(m, _)| *m == member).map(|(_, p)| p.id()))
    }

    fn alarm(&self) -> Option<Arc<AtomicBool>> {
        Some(Arc::clone(&self.child_exited))
    }

    fn clean(&mut self) {
        self.bus.clean_dead_nodes();
    }

    fn hosts(&mut self) -> Option<&mut dyn Hosts> {
        // Members all over Zenoh on this host alone are placed nowhere else.
        if self.has_hosts() { Some(self) } else { None }
    }

    fn cpus(&mut self) -> Option<&mut dyn CpuPlacement> {
        Some(self)
    }

    fn joiners(&mut self) -> Option<&mut dyn Joiners> {
        Some(self)
    }
}

impl Drop for ProcessSupervisor {
    fn drop(&mut self) {
        self.stop_on_hosts();
        children::reap(&mut self.procs, Duration::ZERO);
        // The gateway's ports before the services they are of.
        self.stop_gateway();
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
