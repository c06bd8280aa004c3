//! `twinlayer leader|twin|agent|attacker`: one role of a running system, as
//! the orchestrator starts it (advanced usage: a person can start one by hand
//! the same way, with `--join`).

use std::sync::{Arc, OnceLock};

use anyhow::Context as _;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use clap::Args;
use twinlayer_core::expr::Expr;
use twinlayer_core::scenario::{self, Overrides, Scenario, ScenarioError};
use twinlayer_ipc::registry::{self, RunInfo};
use twinlayer_ipc::{IpcEndpoint, Placement, RunBus};
use twinlayer_net::zenoh::{Mode, ZenohBus, ZenohConfig};
use twinlayer_orchestrator::launch::Flags;
use twinlayer_orchestrator::member::{self, MemberError};
use twinlayer_wire::control::{Answer, Command, Join, JoinPart};
use twinlayer_wire::mailbox::{Mailbox, WaitError};
use twinlayer_wire::msg::{Member, Role};
use twinlayer_wire::protocol::Protocol;

use crate::Exit;

/// A role process (started by the orchestrator, or by hand with --join).
#[derive(Debug, Clone, Args)]
pub struct RoleArgs {
    /// How the orchestrator (or a host daemon) started this process.
    #[command(flatten)]
    pub launch: Flags,
    /// Join a running system as a new follower's twin or agent: admitted at
    /// the next step boundary once both are there (the agent alone without
    /// the twin layer).
    #[arg(long, conflicts_with_all = ["scenario", "zenoh", "host"])]
    pub join: bool,
    /// With --join, a twin's model f̃(y, u, k).
    #[arg(long, requires = "join")]
    pub model: Option<String>,
    /// With --join, an agent's plant f(y, u, k).
    #[arg(long, requires = "join")]
    pub plant: Option<String>,
    /// With --join, the followers the new follower hears (its twin says so;
    /// its agent without the twin layer), comma-separated.
    #[arg(long, value_delimiter = ',', requires = "join")]
    pub hears: Vec<u32>,
    /// With --join, the new follower hears the leader.
    #[arg(long, requires = "join")]
    pub pinned: bool,
    /// With --join, the twin's ỹ or the agent's y when it joins.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, requires = "join")]
    pub y0: f64,
    /// An agent whose plant is the Python function FUNCTION (default
    /// `plant`) of FILE, f(y, u, k) → float, in place of the scenario's
    /// plant: only the Python package's twinlayer (`python3 -m twinlayer
    /// agent …`) runs it; `run --python-plant` starts such agents.
    #[arg(long, value_name = "FILE[:FUNCTION]")]
    pub python_plant: Option<String>,
}

/// What makes a plant of a `--python-plant` spec: set by the Python
/// package's native module, absent in the `twinlayer` executable.
pub type PythonPlants = dyn Fn(&str) -> anyhow::Result<Expr> + Send + Sync;

static PYTHON_PLANTS: OnceLock<Box<PythonPlants>> = OnceLock::new();

/// This process's Python plant, once `--python-plant` made it: its
/// follower, and the function as an expression ([`load`] puts it in place
/// of the scenario's plant at every load, epochs included).
static PYTHON_PLANT: OnceLock<(u32, Expr)> = OnceLock::new();

/// Lets this process run `--python-plant` agents, with `make` turning a
/// spec into a plant (the Python package calls it once, at import).
pub fn set_python_plants(make: Box<PythonPlants>) {
    let _ = PYTHON_PLANTS.set(make);
}

/// How often a member's wait asks whether its orchestrator is still there.
const POLL: Duration = Duration::from_millis(100);

/// Why a member cannot load the scenario it was started with.
#[derive(Debug, thiserror::Error)]
enum LoadError {
    /// The file could not be read.
    #[error("cannot read scenario {}: {io}", path.display())]
    Read {
        /// The file.
        path: std::path::PathBuf,
        /// What the system said.
        io: std::io::Error,
    },
    /// The file is no valid scenario.
    #[error(transparent)]
    Invalid(#[from] ScenarioError),
}

fn load(path: &std::path::Path) -> Result<Scenario, LoadError> {
    let text = std::fs::read_to_string(path).map_err(|io| LoadError::Read { path: path.to_owned(), io })?;
    let mut s = scenario::load(&path.display().to_string(), &text, &Overrides::default())?;
    if let Some((id, plant)) = PYTHON_PLANT.get()
        && let Some(f) = s.followers.iter_mut().find(|f| f.id == *id)
    {
        f.plant = plant.clone();
    }
    Ok(s)
}

/// `FILE[:FUNCTION]` as (FILE, FUNCTION): the part after the last `:` is
/// the function when it is a name (a path may hold `:` too).
pub fn split_spec(spec: &str) -> (&str, Option<&str>) {
    match spec.rsplit_once(':') {
        Some((file, f)) if twinlayer_core::expr::is_name(f) => (file, Some(f)),
        _ => (spec, None),
    }
}

/// `FILE[:FUNCTION]` with FILE absolute: a member starts wherever its
/// orchestrator is, not in this working folder.
pub(crate) fn absolute_spec(spec: &str) -> std::io::Result<String> {
    let (file, function) = split_spec(spec);
    let file = std::path::Path::new(file).canonicalize()?.display().to_string();
    Ok(match function {
        Some(f) => format!("{file}:{f}"),
        None => file,
    })
}

/// Makes this agent's plant the Python function `spec` names, for every
/// scenario it loads from now on.
fn use_python_plant(role: Role, id: Option<u32>, spec: &str) -> anyhow::Result<()> {
    let (Role::Agent, Some(id)) = (role, id) else {
        return Err(crate::Invalid("--python-plant is an agent's (with --id)".into()).into());
    };
    let make = PYTHON_PLANTS.get().ok_or_else(|| {
        crate::Invalid(
            "--python-plant runs in the Python package's twinlayer (`pip install ./python`, then \
             `python3 -m twinlayer agent …`), not in this executable"
                .into(),
        )
    })?;
    let plant = make(spec).with_context(|| format!("--python-plant {spec}"))?;
    tracing::info!(follower = id, plant = plant.source(), "the plant is a Python function");
    let _ = PYTHON_PLANT.set((id, plant));
    Ok(())
}

/// The scenario of `epoch`, as [`member::serve`] loads it (its reason as text).
/// Runs one role until the orchestrator stops it, or exits when the
/// orchestrator is gone (its parent changed) or on SIGTERM.
pub fn run(role: Role, args: &RoleArgs) -> anyhow::Result<Exit> {
    let foreign = match role {
        Role::Twin => args.plant.is_some().then_some("--plant (an agent's)"),
        Role::Agent => args.model.is_some().then_some("--model (a twin's)"),
        _ => (args.join
            || args.launch.id.is_some()
            || args.model.is_some()
            || args.plant.is_some()
            || !args.hears.is_empty()
            || args.pinned)
            .then_some("flags of twins and agents (--join, --id, --model, --plant, --hears, --pinned)"),
    };
    if let Some(flag) = foreign {
        return Err(crate::Invalid(format!("`twinlayer {}` takes no {flag}", role.name())).into());
    }
    if let Some(spec) = &args.python_plant {
        use_python_plant(role, args.launch.id, spec)?;
    }
    let me = match role {
        Role::Twin | Role::Agent => {
            let id = args.launch.id.ok_or_else(|| crate::Invalid(format!("`twinlayer {}` needs --id", role.name())))?;
            Member { role, id }
        }
        _ => Member { role, id: 0 },
    };
    let terminate = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&terminate))?;
    let served = match &args.launch.zenoh {
        Some(router) if !args.join => serve_over_zenoh(me, args, router, &terminate),
        _ => {
            let Attached { bus, mut mb, scenario: s, window, mut go_on } =
                if args.join { join(me, args, &terminate)? } else { attach(me, args, &terminate)? };
            let mut load_epoch = |epoch| load(&registry::epoch_scenario_path(&bus, epoch)).map_err(Into::into);
            member::serve(me, s, window, &mut mb, &mut load_epoch, &mut go_on).map_err(anyhow::Error::from)
        }
    };
    match served.map_err(|e| e.downcast::<MemberError>()) {
        // SIGTERM: stopped as asked.
        Err(_) if terminate.load(Ordering::Relaxed) => Ok(Exit::Ok),
        Err(Ok(MemberError::NotInScenario(id))) => {
            Err(crate::Invalid(format!("follower {id} is not in the scenario")).into())
        }
        Err(Ok(e)) => Err(anyhow::Error::from(e).context(format!("{me} stopped"))),
        Err(Err(e)) => Err(e.context(format!("{me} stopped"))),
        Ok(()) => Ok(Exit::Ok),
    }
}

/// Started by the orchestrator to talk over Zenoh, through the router at
/// `router`: every message through Zenoh, as between hosts.
fn serve_over_zenoh(me: Member, args: &RoleArgs, router: &str, terminate: &Arc<AtomicBool>) -> anyhow::Result<()> {
    let path = args
        .launch
        .scenario
        .as_deref()
        .ok_or_else(|| crate::Invalid("`--scenario` is required without `--join`".into()))?;
    let scenario = load(path).map_err(|e| crate::Invalid(e.to_string()))?;
    let bus = RunBus::new(&args.launch.run)?;
    // A local session: only a Unix socket is accepted (a run's router on one
    // host listens on nothing else).
    let config = ZenohConfig { mode: Mode::Client, connect: vec![router.to_owned()], ..ZenohConfig::default() };
    let net = ZenohBus::open(bus.key(), &twinlayer_orchestrator::members(&scenario), &config)?;
    let mut mb = Mailbox::new(net.endpoint(me, args.launch.incarnation)?, POLL);
    mb.set_epoch(args.launch.epoch);
    let parent = std::os::unix::process::parent_id();
    let terminate = Arc::clone(terminate);
    let mut go_on = move || !terminate.load(Ordering::Relaxed) && std::os::unix::process::parent_id() == parent;
    // A changed scenario may name members that joined: they can be sent to from then on.
    let mut load_epoch = |epoch| -> Result<Scenario, member::LoadError> {
        let s = load(&registry::epoch_scenario_path(&bus, epoch))?;
        net.register(&twinlayer_orchestrator::members(&s));
        Ok(s)
    };
    Ok(member::serve(me, scenario, args.launch.window, &mut mb, &mut load_epoch, &mut go_on)?)
}

/// A member on its run's bus, ready to serve.
struct Attached {
    bus: RunBus,
    mb: Mailbox<IpcEndpoint>,
    scenario: Scenario,
    window: u64,
    go_on: Box<dyn FnMut() -> bool>,
}

/// Started by the orchestrator: its child, on the run's bus.
fn attach(me: Member, args: &RoleArgs, terminate: &Arc<AtomicBool>) -> anyhow::Result<Attached> {
    let path = args
        .launch
        .scenario
        .as_deref()
        .ok_or_else(|| crate::Invalid("`--scenario` is required without `--join`".into()))?;
    let scenario = load(path).map_err(|e| crate::Invalid(e.to_string()))?;
    let bus = match &args.launch.host {
        Some(host) => RunBus::on_host(&args.launch.run, host)?,
        None => RunBus::new(&args.launch.run)?,
    };
    let ep = bus.endpoint(me, args.launch.incarnation, twinlayer_orchestrator::max_payload(&scenario))?;
    let mut ep = if args.launch.host.is_some() { ep.placed(Placement::Alone) } else { ep };
    // Its ports to whom it sends, now: start-up is not held against a step's
    // deadline, and 131 processes connecting at step 1 made it miss one.
    let protocol = Protocol::of(args.launch.window, &scenario)?;
    for to in protocol.receivers(me, scenario.topology.ids()) {
        ep.connect(to)?;
    }
    // SIGTERM ends a wait at once (a futex wait is restarted after a handler).
    ep.ring_on_signal(signal_hook::consts::SIGTERM)?;
    // The orchestrator sees this process end as soon as its exit begins.
    ep.hold_life()?;
    let mut mb = Mailbox::new(ep, POLL);
    mb.set_epoch(args.launch.epoch);
    let parent = std::os::unix::process::parent_id();
    let terminate = Arc::clone(terminate);
    let go_on = Box::new(move || !terminate.load(Ordering::Relaxed) && std::os::unix::process::parent_id() == parent);
    Ok(Attached { bus, mb, scenario, window: args.launch.window, go_on })
}

/// Started by hand: announces itself, then waits to be admitted. The
/// orchestrator is not its parent, so it watches the orchestrator's pid.
fn join(me: Member, args: &RoleArgs, terminate: &Arc<AtomicBool>) -> anyhow::Result<Attached> {
    let run = crate::cmd::ctl::find(Some(&args.launch.run))?;
    let bus = RunBus::new(&run.run)?;
    announce(&run, me, args)?;
    let mut ep = bus.endpoint(me, 0, JOINER_MAX_PAYLOAD)?;
    ep.ring_on_signal(signal_hook::consts::SIGTERM)?;
    let mut mb = Mailbox::new(ep, POLL);
    let (terminate, pid) = (Arc::clone(terminate), run.pid);
    let mut go_on: Box<dyn FnMut() -> bool> =
        Box::new(move || !terminate.load(Ordering::Relaxed) && registry::alive(pid));
    eprintln!("{me}: announced to run {}; waiting to be admitted at a step boundary", run.folder);
    let epoch = match mb.wait_match(None, &|_| false, &mut *go_on) {
        Err(WaitError::Reload { epoch, .. }) => epoch,
        Err(WaitError::Stopped) => {
            return Err(crate::Invalid(format!("{me} was not admitted (the orchestrator refused its follower)")).into());
        }
        Err(WaitError::Orphaned) => anyhow::bail!("{me}: the run ended before admitting it"),
        Err(e) => return Err(e.into()),
        Ok(_) => unreachable!("nothing is wanted"),
    };
    let scenario = load(&registry::epoch_scenario_path(&bus, epoch))?;
    eprintln!("{me}: admitted (epoch {epoch})");
    Ok(Attached { bus, mb, scenario, window: run.window, go_on })
}

/// The longest payload a joiner sends (its state, one output): small, fixed.
const JOINER_MAX_PAYLOAD: usize = 64;

/// Tells the run's orchestrator that `me` was started by hand to join it.
fn announce(run: &RunInfo, me: Member, args: &RoleArgs) -> anyhow::Result<()> {
    let need = |what: &str, v: &Option<String>| {
        v.clone().ok_or_else(|| crate::Invalid(format!("`twinlayer {} --join` needs --{what}", me.role.name())))
    };
    let part = match me.role {
        Role::Twin => JoinPart::Twin {
            model: need("model", &args.model)?,
            hears: args.hears.clone(),
            pinned: args.pinned,
            y0: args.y0,
        },
        Role::Agent => JoinPart::Agent {
            plant: need("plant", &args.plant)?,
            y0: args.y0,
            hears: args.hears.clone(),
            pinned: args.pinned,
            // One that cannot be resolved goes as given: loading it here said why already.
            python_plant: args.python_plant.as_deref().map(|s| absolute_spec(s).unwrap_or_else(|_| s.to_owned())),
        },
        _ => {
            return Err(crate::Invalid(format!(
                "only twins and agents join a running system, not the {}",
                me.role.name()
            ))
            .into());
        }
    };
    let session = crate::cmd::ctl::Session::open(run.clone(), &format!("join-{me}"))?;
    let join = Command::Join(Join { member: me.to_string(), pid: std::process::id(), part });
    match session.request(&join, Duration::from_secs(10))? {
        Ok(Answer::Accepted { effect, .. }) => {
            eprintln!("{me}: {effect}");
            Ok(())
        }
        Ok(other) => anyhow::bail!("unexpected reply to a join: {other:?}"),
        Err(why) => Err(crate::Invalid(format!("{me} cannot join: {why}")).into()),
    }
}
