//! The command line. Doc comments are the help text.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::runtime::FaultPolicy;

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
    #[arg(long, value_name = "HZ", value_parser = parse_rate, conflicts_with = "window")]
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
    /// state after the last recorded step (the trajectory is unchanged), or
    /// `stop` the run (exit 4).
    #[arg(long, value_enum, default_value_t = FaultPolicy::Respawn)]
    pub on_fault: FaultPolicy,
}

impl Default for RunArgs {
    fn default() -> Self {
        Self { sim: SimArgs::default(), rate: None, step_deadline: 2000, window: 1, on_fault: FaultPolicy::Respawn }
    }
}

fn parse_rate(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.001..=1e9).contains(&v) => Ok(v),
        _ => Err(format!("`{s}` is not a number of steps per second from 0.001 to 1e9")),
    }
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

/// A role process (started by the orchestrator).
#[derive(Debug, Clone, Args)]
pub struct RoleArgs {
    /// The run id (the orchestrator passes it).
    #[arg(long)]
    pub run: String,
    /// The run's resolved scenario file.
    #[arg(long)]
    pub scenario: PathBuf,
    /// The follower id (twins and agents).
    #[arg(long)]
    pub id: Option<u32>,
    /// This process's incarnation (bumped at each respawn).
    #[arg(long, default_value_t = 0)]
    pub incarnation: u32,
    /// The run's grant window W (1: strict lockstep).
    #[arg(long, default_value_t = 1)]
    pub window: u64,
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
