//! `twinlayer run`: the multi-process system, one OS process per role.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::Context as _;
use clap::Args;
use tracing::info;
use twinlayer_core::scenario::Scenario;
use twinlayer_ipc::registry::RunInfo;
use twinlayer_net::zenoh::Security;
use twinlayer_orchestrator::cpus::{self, CpuPlan, Cpus};
use twinlayer_orchestrator::host::HostSpec;
use twinlayer_orchestrator::process::ProcessSupervisor;
use twinlayer_orchestrator::{ChaosSpec, ControlPort, Ending, FaultPolicy, Outcome, RunOptions};
use twinlayer_report::run_dir::files;
use twinlayer_report::summary::FaultLatencies;
use twinlayer_wire::msg::Member;

use crate::Exit;
use crate::cli::{BadValue, SimArgs};
use crate::cmd::keys::SecurityArgs;
use crate::report::{self, Engine};
use crate::source;

/// `twinlayer run`.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// The scenario and the run folder, as for `sim`.
    #[command(flatten)]
    pub sim: SimArgs,
    /// Steps per second of wall time, so a person can watch (default: as fast as possible).
    #[arg(long, value_name = "HZ", value_parser = parse_rate)]
    pub rate: Option<f64>,
    /// Start paused before step 1, with every member up: set up attacks,
    /// kills or joins with `twinlayer ctl` first, then `ctl resume` or
    /// `ctl step N`.
    #[arg(long)]
    pub paused: bool,
    /// Windowed grants: the clock lets members run up to W steps ahead of the
    /// record, driven by their data (1: strict lockstep). Results are the same
    /// for every W.
    #[arg(long, value_name = "W", default_value_t = 1, value_parser = twinlayer_orchestrator::launch::parse_window)]
    pub window: u64,
    /// A step that takes longer than this (start-up excluded) is a fault of
    /// the members that still owe it.
    #[arg(long, value_name = "MS", default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..=86_400_000))]
    pub step_deadline: u64,
    /// When a member dies or misses the step deadline: `respawn` it from its
    /// state after the last recorded step (the trajectory is unchanged),
    /// `drop` its follower (twin and agent) from that step on (the run goes on
    /// with one follower fewer; the leader and adversary are respawned), or
    /// `stop` the run (exit 4).
    #[arg(long, value_enum, default_value_t = OnFault::Respawn)]
    pub on_fault: OnFault,
    /// Chaos mode: kill (SIGKILL) a member drawn at random every EVERY steps,
    /// mid-step; SEED picks the victims (default: the scenario's seed). With
    /// `--on-fault respawn` the trajectory is the same as without.
    #[arg(long, value_name = "EVERY[:SEED]", value_parser = parse_chaos)]
    pub chaos: Option<ChaosSpec>,
    /// What the members talk over: `ipc` (iceoryx2 shared memory, the
    /// default) or `zenoh` (every message through a Zenoh router, as between
    /// hosts, on a Unix socket in the run's owner-only folder; the same
    /// results, slower).
    #[arg(long, value_enum, default_value_t = Transport::Ipc)]
    pub transport: Transport,
    /// Place members on other hosts: a TOML file of `[[host]]` tables with
    /// `name`, `endpoint` (a `twinlayer host` daemon's) and `members` (globs
    /// over `leader`, `attacker`, `twin-I`, `agent-I`). Members no host
    /// claims run here. Implies `--transport zenoh`. Endpoints are
    /// `quic/ADDR:PORT`, reached with `--keys` (`tcp/…` only with `--insecure`).
    #[arg(long, value_name = "FILE")]
    pub hosts: Option<std::path::PathBuf>,
    /// With --hosts, how the other hosts are reached: `--keys DIR`, this
    /// host's keys (`twinlayer keys`), or `--insecure`.
    #[command(flatten)]
    pub security: SecurityArgs,
    /// With --hosts, the TCP port of the orchestrator's Zenoh router, which
    /// the other hosts' gateways connect to (open it in their firewalls);
    /// default: any free port.
    #[arg(long, value_name = "PORT", requires = "hosts", value_parser = clap::value_parser!(u16).range(1..))]
    pub router_port: Option<u16>,
    /// Where the processes run on this host's CPUs: `auto` measures the
    /// wake-up on one CPU and across two at start and takes the faster
    /// placement (a small system on one CPU, a large one spread with each
    /// twin beside its agent); a LIST (`1`, `0,1`, `0-3`) places them over
    /// those CPUs the same way; `os` leaves it to the operating system.
    /// Results are the same for every placement.
    #[arg(long, value_name = "auto|os|LIST", default_value = "auto", value_parser = clap::value_parser!(Cpus))]
    pub cpus: Cpus,
    /// Run follower ID's agent with a plant written in Python: the function
    /// FUNCTION (default `plant`) of FILE, f(y, u, k) → float, in place of
    /// the scenario's. The agent is a process of the Python package
    /// (`$TWINLAYER_PYTHON -m twinlayer`, default `python3`), started and
    /// respawned like any member; the run folder's `python-plants.toml`
    /// says which. Repeatable. E.g. `--python-plant 2=plant.py`.
    #[arg(long, value_name = "ID=FILE[:FUNCTION]", value_parser = parse_python_plant)]
    pub python_plant: Vec<(u32, String)>,
}

/// `ID=FILE[:FUNCTION]` of `--python-plant`.
fn parse_python_plant(s: &str) -> Result<(u32, String), BadValue> {
    let bad = || BadValue::PythonPlant(s.to_owned());
    let (id, spec) = s.split_once('=').ok_or_else(bad)?;
    let id: u32 = id.trim().parse().map_err(|_| bad())?;
    if spec.is_empty() {
        return Err(bad());
    }
    Ok((id, spec.to_owned()))
}

/// The agents of `--python-plant`, checked against the scenario and the
/// placement: follower id → `FILE[:FUNCTION]` with FILE made absolute (a
/// member starts wherever its host daemon or orchestrator is).
fn python_plants(args: &RunArgs, scenario: &Scenario, placement: &Placement) -> anyhow::Result<BTreeMap<u32, String>> {
    let mut plants = BTreeMap::new();
    for (id, spec) in &args.python_plant {
        if !scenario.followers.iter().any(|f| f.id == *id) {
            return Err(crate::Invalid(format!("--python-plant {id}=…: the scenario has no follower {id}")).into());
        }
        if let Some(host) = placement.host_of(Member::agent(*id)) {
            return Err(crate::Invalid(format!(
                "--python-plant {id}=…: agent-{id} is placed on host {host}; Python plants run on this host"
            ))
            .into());
        }
        let spec = crate::cmd::role::absolute_spec(spec).map_err(|e| {
            let file = crate::cmd::role::split_spec(spec).0;
            crate::Invalid(format!("--python-plant {id}={spec}: cannot read {file}: {e}"))
        })?;
        if plants.insert(*id, spec).is_some() {
            return Err(crate::Invalid(format!("--python-plant {id}=… is given twice")).into());
        }
    }
    Ok(plants)
}

/// A hosts file.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct HostsFile {
    host: Vec<HostEntry>,
}

/// One `[[host]]` of a hosts file.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct HostEntry {
    name: String,
    endpoint: String,
    #[serde(default)]
    members: Vec<String>,
    orchestrator: Option<String>,
}

/// Most bytes a hosts file may have (one `[[host]]` is a few lines).
const MAX_HOSTS_BYTES: u64 = 1 << 20;

/// The hosts of `path`.
fn read_hosts(path: &Path) -> anyhow::Result<Vec<HostSpec>> {
    let bytes = crate::source::read_limited(path, MAX_HOSTS_BYTES, "hosts file")?;
    let text = String::from_utf8(bytes).map_err(|_| crate::Invalid(format!("{}: not UTF-8 text", path.display())))?;
    let file: HostsFile = toml::from_str(&text).map_err(|e| crate::Invalid(format!("{}: {e}", path.display())))?;
    let hosts = file.host.into_iter();
    Ok(hosts
        .map(|h| HostSpec { name: h.name, endpoint: h.endpoint, members: h.members, orchestrator: h.orchestrator })
        .collect())
}

/// How the links to `hosts` are secured, as `flags` ask (none without
/// hosts), and every host's endpoint allowed by it.
fn host_security(hosts: &[HostSpec], flags: &SecurityArgs) -> anyhow::Result<Security> {
    if hosts.is_empty() {
        if flags.given() {
            return Err(crate::Invalid("--keys and --insecure are for --hosts".to_owned()).into());
        }
        return Ok(Security::Local);
    }
    let security = flags.security()?;
    for h in hosts {
        for endpoint in std::iter::once(&h.endpoint).chain(&h.orchestrator) {
            security.check(endpoint).map_err(|e| crate::Invalid(format!("host {}: {e}", h.name)))?;
        }
    }
    Ok(security)
}

/// Which members run on which other hosts.
#[derive(Debug, Clone, Default)]
pub struct Placement {
    /// The hosts.
    pub hosts: Vec<HostSpec>,
    /// Each placed member's host.
    pub placed: Vec<(Member, String)>,
    /// How the hosts are reached (TLS with this host's keys, or plain TCP).
    pub security: Security,
    /// The port of the orchestrator's router (None: any free one).
    pub port: Option<u16>,
    /// Where this host's processes run on its CPUs.
    pub cpus: Cpus,
    /// Agents whose plant is a Python function (`--python-plant`).
    pub python_plants: BTreeMap<u32, String>,
}

impl Placement {
    /// The placement of `scenario`'s members by the hosts file `hosts` (none:
    /// every member here), reached as `security` says (checked against
    /// every host's endpoint).
    pub fn read(hosts: Option<&Path>, security: &SecurityArgs, scenario: &Scenario) -> anyhow::Result<Self> {
        let hosts = hosts.map(read_hosts).transpose()?.unwrap_or_default();
        let security = host_security(&hosts, security)?;
        let placed = twinlayer_orchestrator::host::placement(&hosts, &twinlayer_orchestrator::members(scenario))?;
        Ok(Self { hosts, placed, security, port: None, cpus: Cpus::Auto, python_plants: BTreeMap::new() })
    }

    /// The host `m` runs on, when it is not the orchestrator's.
    pub fn host_of(&self, m: Member) -> Option<&str> {
        self.placed.iter().find(|(p, _)| *p == m).map(|(_, h)| h.as_str())
    }
}

/// `--transport`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// iceoryx2 shared memory.
    Ipc,
    /// Zenoh over TCP on loopback.
    Zenoh,
}

impl Default for RunArgs {
    fn default() -> Self {
        Self {
            sim: SimArgs::default(),
            rate: None,
            paused: false,
            step_deadline: 2000,
            window: 1,
            on_fault: OnFault::Respawn,
            chaos: None,
            transport: Transport::Ipc,
            hosts: None,
            security: SecurityArgs::default(),
            router_port: None,
            cpus: Cpus::Auto,
            python_plant: Vec::new(),
        }
    }
}

/// `--on-fault`: the engine's [`FaultPolicy`] as the command line names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnFault {
    /// Start the member again from its state after the last recorded step.
    Respawn,
    /// End the run (exit 4), keeping the steps before.
    Stop,
    /// Drop the follower (its twin and agent) from that step on.
    Drop,
}

impl From<OnFault> for FaultPolicy {
    fn from(o: OnFault) -> Self {
        match o {
            OnFault::Respawn => Self::Respawn,
            OnFault::Stop => Self::Stop,
            OnFault::Drop => Self::Drop,
        }
    }
}

fn parse_chaos(s: &str) -> Result<ChaosSpec, BadValue> {
    let (every, seed) = match s.split_once(':') {
        Some((e, seed)) => (e, Some(seed.parse::<u64>().map_err(|_| BadValue::Seed(seed.to_owned()))?)),
        None => (s, None),
    };
    match every.parse::<u64>() {
        Ok(every) if every >= 1 => Ok(ChaosSpec { every, seed }),
        _ => Err(BadValue::Every(every.to_owned())),
    }
}

pub(crate) fn parse_rate(s: &str) -> Result<f64, BadValue> {
    match s.parse::<f64>() {
        Ok(v) if (0.001..=1e9).contains(&v) => Ok(v),
        _ => Err(BadValue::Rate(s.to_owned())),
    }
}

/// Runs the scenario as separate processes and writes the run folder.
pub fn run(args: &RunArgs) -> anyhow::Result<Exit> {
    let scenario = source::load(&args.sim.scenario)?;
    let style = crate::report::figure_style(args.sim.no_figures, &args.sim.figures, &scenario)?;
    args.cpus.check()?;
    let mut placement = Placement::read(args.hosts.as_deref(), &args.security, &scenario)?;
    placement.port = args.router_port;
    placement.cpus = args.cpus.clone();
    placement.python_plants = python_plants(args, &scenario, &placement)?;
    // The runs' folder is checked before the run folder is made.
    twinlayer_ipc::secure_root()?;
    let dir = crate::report::output_folder(args.sim.out.as_deref(), "runs", &scenario.name, args.sim.force)?;
    info!(folder = %dir.path().display(), "run folder");
    let resolved = scenario.resolved_toml();
    dir.write(files::SCENARIO, resolved.as_bytes())?;
    let scenario_path = dir.path().join(files::SCENARIO).canonicalize().context("cannot resolve the run folder")?;

    let interrupted = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&interrupted)).context("cannot install the signal handlers")?;
    }
    let opts = RunOptions {
        rate: args.rate,
        step_deadline: Duration::from_millis(args.step_deadline),
        startup_timeout: Duration::from_secs(60),
        window: args.window,
        on_fault: args.on_fault.into(),
        chaos: args.chaos,
        paused: args.paused,
        journal: Some(dir.journal()),
    };
    let progress = !crate::logging::is_quiet() && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let run_id = dir.run_id();
    if !placement.hosts.is_empty() {
        let lines: Vec<String> = placement.placed.iter().map(|(m, h)| format!("\"{m}\" = \"{h}\"")).collect();
        dir.write(
            files::PLACEMENT,
            format!("# member = host; the rest ran on the orchestrator's host\n{}\n", lines.join("\n")).as_bytes(),
        )?;
    }
    if !placement.python_plants.is_empty() {
        let lines: Vec<String> =
            placement.python_plants.iter().map(|(id, p)| format!("{id} = {}", toml::Value::from(p.as_str()))).collect();
        dir.write(
            files::PYTHON_PLANTS,
            format!(
                "# follower = its agent's plant: a Python function (FILE[:FUNCTION]) in place of the scenario's\n{}\n",
                lines.join("\n")
            )
            .as_bytes(),
        )?;
    }
    let transport = if placement.hosts.is_empty() { args.transport } else { Transport::Zenoh };
    let started =
        as_processes(&scenario, &run_id, &scenario_path, &opts, transport, &placement, true, progress, &interrupted);
    // Refused before it started (a host not reached): a retry finds the folder as it was.
    let (outcome, cpus) = started.inspect_err(|_| dir.discard_unstarted())?;
    let engine = Engine::Processes {
        run_id,
        processes: outcome.members,
        stopped: match &outcome.ending {
            Ending::Fault(why) => Some(why.clone()),
            Ending::Interrupted => Some("interrupted".into()),
            _ => None,
        },
        startup_seconds: outcome.startup.as_secs_f64(),
        stopped_by_user: match &outcome.ending {
            Ending::StoppedByCtl(why) => Some(why.clone()),
            _ => None,
        },
        faults: FaultLatencies::of(&outcome.fault_times.detection, &outcome.fault_times.respawn),
        cpus: cpus.why,
    };
    report::finish(&scenario, &dir, &resolved, &outcome.out, &engine, outcome.stepping.as_secs_f64(), style.as_ref())
}

/// Runs `scenario` (saved at `scenario_path`) as one OS process per member
/// under run id `run_id`, talking over `transport`; with `control`,
/// `twinlayer ctl` reaches it; with `progress`, a progress bar on stderr.
/// Returns the outcome and where the processes ran on the CPUs.
#[allow(clippy::too_many_arguments)] // each is a separate choice of the caller's
pub fn as_processes(
    scenario: &Scenario,
    run_id: &str,
    scenario_path: &Path,
    opts: &RunOptions,
    transport: Transport,
    placement: &Placement,
    control: bool,
    progress: bool,
    interrupted: &AtomicBool,
) -> anyhow::Result<(Outcome, CpuPlan)> {
    let members = twinlayer_orchestrator::members(scenario).len();
    // Members over Zenoh pay for the network, not for where they wake:
    // they go where the operating system puts them unless told otherwise.
    let plans = match (&placement.cpus, transport) {
        (Cpus::Auto, Transport::Zenoh) => vec![CpuPlan::os("where the operating system puts them (over Zenoh)")],
        (cpus, _) => cpus::candidates(scenario, cpus)?,
    };
    info!("processes: {}", plans[0].why);
    let mut sup = ProcessSupervisor::new(run_id, scenario_path, members)?
        .on_cpus(plans)
        .with_python_plants(placement.python_plants.clone().into_iter().collect());
    if transport == Transport::Zenoh {
        sup = if placement.hosts.is_empty() {
            sup.over_zenoh()?
        } else {
            let port = match placement.port {
                Some(port) => port,
                None => free_port()?,
            };
            sup.on_hosts(port, placement.hosts.clone(), placement.placed.clone(), placement.security.clone())?
        };
    }
    let info = RunInfo {
        run: run_id.to_owned(),
        folder: scenario_path.parent().unwrap_or(scenario_path).display().to_string(),
        scenario: scenario.name.clone(),
        pid: std::process::id(),
        window: opts.window,
        hosts: placement.hosts.iter().map(|h| h.name.clone()).collect(),
    };
    let port: Option<Box<dyn ControlPort>> = if control { Some(Box::new(sup.control(&info)?)) } else { None };
    let bar = progress.then(|| {
        let bar = indicatif::ProgressBar::new(scenario.steps);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {per_sec}  eta {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    let mut on_step = |k: u64| {
        if let Some(bar) = &bar {
            bar.set_position(k);
        }
    };
    let outcome = twinlayer_orchestrator::run(scenario, &mut sup, port, info, opts, interrupted, &mut on_step);
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    Ok((outcome?, sup.cpu_plan().clone()))
}

/// A port free for UDP and for TCP now, for the router: it listens on QUIC
/// (UDP), or TCP with `--insecure`. One free for TCP alone was once a port
/// another process's UDP socket held, and the router could not listen.
fn free_port() -> std::io::Result<u16> {
    for _ in 0..64 {
        let port = std::net::UdpSocket::bind("0.0.0.0:0")?.local_addr()?.port();
        if std::net::TcpListener::bind(("0.0.0.0", port)).is_ok() {
            return Ok(port);
        }
    }
    Err(std::io::Error::new(std::io::ErrorKind::AddrInUse, "no port is free for both UDP and TCP"))
}
