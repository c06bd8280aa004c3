//! The command line. Doc comments are the help text.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use twinlayer_orchestrator::{ChaosSpec, FaultPolicy};

/// twinlayer — the double-layer DMFAC scheme (a digital twin layer above the
/// cyber-physical layer) for leader-following consensus under DoS and
/// actuation attacks, from a scenario file.
///
/// With no command, runs the paper's example as separate processes
/// (`twinlayer run paper`).
#[derive(Debug, Parser)]
#[command(name = "twinlayer", version, propagate_version = true, after_help = EXAMPLES)]
pub struct Cli {
    /// More log output (-v, -vv). TWINLAYER_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Only errors on stderr; no summary table.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: Option<Command>,
}

const EXAMPLES: &str = "\
Examples:
  twinlayer                                  the paper's example, one process per role
  twinlayer run paper --rate 50              the same, slowly enough to watch
  twinlayer sim                              the paper's example, in one process
  twinlayer sim paper-as-printed             the example as printed (breaks Assumption 4)
  twinlayer sim my.toml --out runs/mine      your scenario into runs/mine
  twinlayer sim paper --set twin_layer=false the single-layer baseline
  twinlayer check paper                      the theorem conditions
  twinlayer ctl status                       the running system (from another terminal)
  twinlayer ctl dos start --for 40           DoS on every twin-layer link for 40 steps
  twinlayer ctl kill agent 2                 kill a process and watch it come back
  twinlayer ctl add follower --id 5 --plant 'abs(y)*u/(1+abs(y)^2) + 0.6*u' \
      --twin 'abs(y)*u/(1+abs(y)^2) + u' --hears 2,4
                                             a fifth follower joins the running system
  twinlayer scenarios show paper > my.toml   start your own from the paper's";

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a scenario as separate processes (leader, twins, agents, attacker)
    /// over iceoryx2 shared memory in lockstep, and write its run folder.
    Run(RunArgs),
    /// Simulate a scenario in one process and write its run folder.
    Sim(SimArgs),
    /// Validate a scenario and evaluate the paper's theorem conditions.
    Check(CheckArgs),
    /// List the embedded scenarios, or print one.
    Scenarios(ScenariosArgs),
    /// Control a running system: status, pause, step, rate, kill a member,
    /// start or stop attacks. Each command takes effect at a step boundary
    /// and goes into the run's events.jsonl.
    Ctl(CtlArgs),
    /// Re-run a run folder's scenario in process with its recorded live
    /// changes applied at the same steps, into a new folder.
    Replay(ReplayArgs),
    /// Draw a run folder's figures again from its trajectory.csv and
    /// events.jsonl, for a window of steps or some followers.
    Plot(PlotArgs),
    /// Watch a running system in the terminal: members, step, attacks, both
    /// layers' tracking errors live, the last events; keys pause, resume and
    /// start or stop a DoS.
    Monitor(MonitorArgs),
    /// Measure whole-system steps/s (N = 4, 16, 64), in process and as
    /// processes, beside the wake-up cost measured here and now.
    Bench(BenchArgs),
    /// The other end of `bench`'s wake-up ping-pong (started by `bench`).
    #[command(hide = true)]
    BenchPong(PongArgs),
    /// Advanced: run the leader role of a running system (the orchestrator starts it).
    #[command(next_help_heading = "Advanced")]
    Leader(RoleArgs),
    /// Advanced: run twin i of a running system.
    Twin(RoleArgs),
    /// Advanced: run agent i (controller and plant) of a running system.
    Agent(RoleArgs),
    /// Advanced: run the attacker of a running system.
    Attacker(RoleArgs),
}

/// `twinlayer run`.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// The scenario and the run folder, as for `sim`.
    #[command(flatten)]
    pub sim: SimArgs,
    /// Steps per second of wall time, so a person can watch (default: as fast as possible).
    #[arg(long, value_name = "HZ", value_parser = parse_rate)]
    pub rate: Option<f64>,
    /// Windowed grants: the clock lets members run up to W steps ahead of the
    /// record, driven by their data (1: strict lockstep). Results are the same
    /// for every W.
    #[arg(long, value_name = "W", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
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
}

impl Default for RunArgs {
    fn default() -> Self {
        Self {
            sim: SimArgs::default(),
            rate: None,
            step_deadline: 2000,
            window: 1,
            on_fault: OnFault::Respawn,
            chaos: None,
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

fn parse_chaos(s: &str) -> Result<ChaosSpec, String> {
    let (every, seed) = match s.split_once(':') {
        Some((e, seed)) => {
            (e, Some(seed.parse::<u64>().map_err(|_| format!("`{seed}` is not a seed (a whole number)"))?))
        }
        None => (s, None),
    };
    match every.parse::<u64>() {
        Ok(every) if every >= 1 => Ok(ChaosSpec { every, seed }),
        _ => Err(format!("`{every}` is not a number of steps ≥ 1 (write EVERY or EVERY:SEED)")),
    }
}

fn parse_rate(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.001..=1e9).contains(&v) => Ok(v),
        _ => Err(format!("`{s}` is not a number of steps per second from 0.001 to 1e9")),
    }
}

/// `twinlayer ctl`.
#[derive(Debug, Clone, Args)]
pub struct CtlArgs {
    /// The run: its id, its folder's name or its folder's path (default: the
    /// only one running; `ctl ls` lists them).
    #[arg(long, global = true)]
    pub run: Option<String>,
    /// Seconds to wait for the orchestrator's reply.
    #[arg(long, global = true, default_value_t = 5.0, value_parser = parse_timeout)]
    pub timeout: f64,
    /// The command.
    #[command(subcommand)]
    pub action: CtlAction,
}

fn parse_timeout(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 3600.0 => Ok(v),
        _ => Err(format!("`{s}` is not a number of seconds in (0, 3600]")),
    }
}

/// What `twinlayer ctl` asks.
#[derive(Debug, Clone, Subcommand)]
pub enum CtlAction {
    /// List this user's running systems.
    Ls,
    /// The members (role, id, pid, incarnation, last step), step, rate,
    /// attacks in force and the last events.
    Status {
        /// Print it as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Stop granting steps at the next boundary.
    Pause,
    /// Go on after `pause`.
    Resume,
    /// Compute N steps, then pause.
    Step {
        /// How many steps.
        #[arg(value_parser = clap::value_parser!(u64).range(1..))]
        n: u64,
    },
    /// Pace the run: HZ steps per second, or `max` for as fast as it goes.
    Rate {
        /// Steps per second, or `max`.
        #[arg(value_parser = parse_live_rate)]
        hz: LiveRate,
    },
    /// End the run at the next boundary; the record so far is written (exit 0).
    Stop,
    /// Kill a member's process with SIGKILL; the fault policy (`--on-fault`)
    /// then respawns it, or ends the run.
    Kill {
        /// leader, attacker, twin or agent.
        #[arg(value_parser = ["leader", "attacker", "twin", "agent"])]
        role: String,
        /// The follower id (twin and agent).
        id: Option<u32>,
    },
    /// DoS on the twin layer's links, from the next step not yet granted.
    Dos {
        /// Start or stop.
        #[command(subcommand)]
        action: DosAction,
    },
    /// Actuation attacks χ_i, from the next step not yet granted.
    Aa {
        /// Set or clear.
        #[command(subcommand)]
        action: AaAction,
    },
    /// Add a member to the running system, from the next step not yet granted.
    Add {
        /// What to add.
        #[command(subcommand)]
        what: AddWhat,
    },
}

/// `ctl add`.
#[derive(Debug, Clone, Subcommand)]
pub enum AddWhat {
    /// A follower: its twin and agent processes are started, it hears the
    /// followers given (and the leader with --pinned), and its rows appear in
    /// trajectory.csv from its first step.
    Follower(AddFollowerArgs),
}

/// `ctl add follower`.
#[derive(Debug, Clone, Args)]
pub struct AddFollowerArgs {
    /// Its id (not in the run).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub id: u32,
    /// Its plant y(k+1) = f(y, u, k).
    #[arg(long)]
    pub plant: String,
    /// Its twin's model ỹ(k+1) = f̃(y, u, k) (needed with the twin layer).
    #[arg(long)]
    pub twin: Option<String>,
    /// The followers it hears, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub hears: Vec<u32>,
    /// It hears the leader.
    #[arg(long)]
    pub pinned: bool,
    /// y when it joins.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub y0: f64,
    /// ỹ when it joins.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub twin_y0: f64,
}

/// A pace: so many steps per second, or as fast as the system goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveRate(pub Option<f64>);

fn parse_live_rate(s: &str) -> Result<LiveRate, String> {
    if s == "max" {
        return Ok(LiveRate(None));
    }
    parse_rate(s).map(|hz| LiveRate(Some(hz)))
}

/// `ctl dos`.
#[derive(Debug, Clone, Subcommand)]
pub enum DosAction {
    /// Start DoS: on every link (the paper's), or on the links given. With an
    /// energy bound in the scenario it lasts at most what Assumption 5 allows.
    Start {
        /// Only these links, as J->I (follower I hears J; 0 is the leader), comma-separated.
        #[arg(long, value_delimiter = ',', value_parser = parse_link)]
        links: Vec<twinlayer_core::attacker::Link>,
        /// For N steps (default: to the end of the run).
        #[arg(long = "for", value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
    },
    /// Stop every DoS on at the next step (scheduled ones later stay).
    Stop,
}

fn parse_link(s: &str) -> Result<twinlayer_core::attacker::Link, String> {
    s.parse()
}

/// `ctl aa`.
#[derive(Debug, Clone, Subcommand)]
pub enum AaAction {
    /// From the next step on, χ_ID = EXPR, in `k` (the step) and `t` (steps
    /// since this command took effect), e.g. '0.05*t' or '0.2*sin(t/10)'.
    Set {
        /// The follower.
        id: u32,
        /// The signal.
        expr: String,
    },
    /// From the next step on, no actuation attack on follower ID.
    Clear {
        /// The follower.
        id: u32,
    },
}

/// `twinlayer monitor`.
#[derive(Debug, Clone, Args)]
pub struct MonitorArgs {
    /// The run, as for `ctl --run` (default: the only one running).
    #[arg(long)]
    pub run: Option<String>,
    /// Milliseconds between looks at the run.
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(20..=10_000))]
    pub interval: u64,
}

/// `twinlayer plot`.
#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    /// The run folder.
    pub run_dir: PathBuf,
    /// First step shown.
    #[arg(long)]
    pub from: Option<u64>,
    /// Last step shown.
    #[arg(long)]
    pub to: Option<u64>,
    /// Only these followers, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub followers: Vec<u32>,
    /// Where the figures go (default: the run folder itself).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Which files: `svg`, `png` or `both`.
    #[arg(long, default_value = "both", value_parser = ["svg", "png", "both"])]
    pub format: String,
}

/// `twinlayer replay`.
#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// The run folder to replay (its scenario.toml and events.jsonl).
    pub run_dir: PathBuf,
    /// The new run folder (default: `<run_dir>-replay`, or with a number when taken).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write into --out even if it is not empty.
    #[arg(long)]
    pub force: bool,
}

/// `twinlayer bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Follower counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "4,16,64")]
    pub sizes: Vec<u32>,
    /// Steps per run (default: 2000 for N ≤ 8, 1000 up to 32, 500 above).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps: Option<u64>,
    /// Round trips of the wake-up ping-pong.
    #[arg(long, default_value_t = 2000)]
    pub round_trips: u32,
    /// The grant window of the windowed runs measured beside strict lockstep.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(2..=64))]
    pub window: u64,
    /// Also print the numbers as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `twinlayer bench-pong`.
#[derive(Debug, Clone, Args)]
pub struct PongArgs {
    /// The ping-pong's run id.
    #[arg(long)]
    pub run: String,
}

/// A role process (started by the orchestrator, or by hand with --join).
#[derive(Debug, Clone, Args)]
pub struct RoleArgs {
    /// The run id (the orchestrator passes it); with --join, also the run
    /// folder's name or path, as for `ctl --run`.
    #[arg(long)]
    pub run: String,
    /// The run's resolved scenario file (not with --join: the run gives it).
    #[arg(long, required_unless_present = "join")]
    pub scenario: Option<PathBuf>,
    /// Join a running system as a new follower's twin or agent: admitted at
    /// the next step boundary once both are there (the agent alone without
    /// the twin layer).
    #[arg(long, conflicts_with = "scenario")]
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
    /// The follower id (twins and agents).
    #[arg(long)]
    pub id: Option<u32>,
    /// This process's incarnation (bumped at each respawn).
    #[arg(long, default_value_t = 0)]
    pub incarnation: u32,
    /// The run's grant window W (1: strict lockstep).
    #[arg(long, default_value_t = 1)]
    pub window: u64,
    /// The model's epoch the scenario file is of (0: the run's start).
    #[arg(long, default_value_t = 0)]
    pub epoch: u64,
}

/// The scenario run when none is named.
pub const DEFAULT_SCENARIO: &str = "paper";

/// Which scenario, and what to change in it.
#[derive(Debug, Clone, Args)]
pub struct ScenarioArgs {
    /// A scenario file, or the name of an embedded one (`twinlayer scenarios`).
    #[arg(default_value = DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Replace the number of steps.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps: Option<u64>,
    /// Replace the seed (random DoS).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Set a field, as `path=value` with a TOML value (repeatable), e.g.
    /// `--set agent_control.compensator=false`.
    #[arg(long = "set", value_name = "PATH=VALUE", value_parser = parse_set)]
    pub set: Vec<(String, String)>,
}

impl Default for ScenarioArgs {
    fn default() -> Self {
        Self { scenario: DEFAULT_SCENARIO.to_owned(), steps: None, seed: None, set: Vec::new() }
    }
}

fn parse_set(s: &str) -> Result<(String, String), String> {
    let (k, v) = s.split_once('=').ok_or_else(|| format!("`{s}` is not PATH=VALUE"))?;
    let k = k.trim();
    if k.is_empty() {
        return Err(format!("`{s}` has no PATH before `=`"));
    }
    Ok((k.to_owned(), v.trim().to_owned()))
}

/// `twinlayer sim`.
#[derive(Debug, Clone, Default, Args)]
pub struct SimArgs {
    /// The scenario.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// The run folder (default: runs/<name>-<UTC time>-<4 random chars>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write into --out even if it is not empty.
    #[arg(long)]
    pub force: bool,
}

/// `twinlayer check`.
#[derive(Debug, Clone, Args)]
pub struct CheckArgs {
    /// The scenario.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `twinlayer scenarios`.
#[derive(Debug, Clone, Args)]
pub struct ScenariosArgs {
    /// List (the default) or show one.
    #[command(subcommand)]
    pub action: Option<ScenariosAction>,
}

/// What `twinlayer scenarios` does.
#[derive(Debug, Clone, Subcommand)]
pub enum ScenariosAction {
    /// List the embedded scenarios with their descriptions.
    List,
    /// Print an embedded scenario's TOML, to start a file of your own from.
    Show {
        /// Its name.
        name: String,
    },
}
