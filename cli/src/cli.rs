//! The command line. Doc comments are the help text.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

pub use crate::cmd::bench::{BenchArgs, PongArgs};
pub use crate::cmd::check::CheckArgs;
pub use crate::cmd::ctl::{AaAction, AddFollowerArgs, AddWhat, CtlAction, CtlArgs, DosAction, LiveRate};
pub use crate::cmd::host::HostArgs;
pub use crate::cmd::monitor::MonitorArgs;
pub use crate::cmd::plot::PlotArgs;
pub use crate::cmd::replay::ReplayArgs;
pub use crate::cmd::role::RoleArgs;
pub use crate::cmd::run::{OnFault, RunArgs};
pub use crate::cmd::scenarios::{ScenariosAction, ScenariosArgs};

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
    /// Only errors on stderr, and no summary table after `sim`, `run` and
    /// `replay` (what a command is asked to print, such as `check`'s report
    /// or `ctl status`, is printed still).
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
    /// Simulate a scenario over a grid of field values (and seeds), in
    /// process and in parallel: sweep.csv, sweep.md and figures.
    Sweep(crate::cmd::sweep::SweepArgs),
    /// Compare run folders: their bounds side by side and their errors
    /// overlaid (or, with --ablation, the scheme's ablations of a scenario).
    Compare(crate::cmd::compare::CompareArgs),
    /// Re-run a run folder's scenario (and recorded changes) in process and
    /// say whether every byte of its trajectory.csv agrees.
    Verify(crate::cmd::verify::VerifyArgs),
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
    /// Run a host daemon: it starts members of runs placed on this host by
    /// `twinlayer run --hosts FILE`, and stops them when their run ends or on
    /// Ctrl-C. Example: `twinlayer host --listen quic/10.0.0.2:7447 --name
    /// edge --keys ca/edge`.
    Host(HostArgs),
    /// Make a deployment's certificate authority and its hosts' keys, for
    /// mutual TLS between hosts (`host`, `run --hosts` and `bench --hosts`
    /// take `--keys DIR`).
    Keys(crate::cmd::keys::KeysArgs),
    /// Advanced: run the leader role of a running system (the orchestrator starts it).
    #[command(next_help_heading = "Advanced")]
    #[command(mut_args(|a| hide_unless(a, &[])))]
    Leader(RoleArgs),
    /// Advanced: run twin i of a running system (the orchestrator starts it;
    /// or by hand, with --join). Example: `twinlayer twin --run RUN --join
    /// --id 5 --model 'abs(y)*u/(1+abs(y)^2) + u' --hears 2,4`.
    #[command(mut_args(|a| hide_unless(a, &["twin"])))]
    Twin(RoleArgs),
    /// Advanced: run agent i (controller and plant) of a running system (the
    /// orchestrator starts it; or by hand, with --join). Example: `twinlayer
    /// agent --run RUN --join --id 5 --plant 'abs(y)*u/(1+abs(y)^2) + 0.6*u'`.
    #[command(mut_args(|a| hide_unless(a, &["agent"])))]
    Agent(RoleArgs),
    /// Advanced: run the attacker of a running system (the orchestrator starts it).
    #[command(mut_args(|a| hide_unless(a, &[])))]
    Attacker(RoleArgs),
}

/// Hides a role flag from the help of the roles it is not for: those for
/// twins and agents (`--id`, joining), one for twins only (`--model`) or
/// agents only (`--plant`). `for_roles` names the role whose help this is,
/// if it is a follower's.
fn hide_unless(arg: clap::Arg, for_roles: &[&str]) -> clap::Arg {
    let followers = ["id", "join", "hears", "pinned", "y0"];
    let hidden = match arg.get_id().as_str() {
        "model" => !for_roles.contains(&"twin"),
        "plant" => !for_roles.contains(&"agent"),
        id => followers.contains(&id) && for_roles.is_empty(),
    };
    arg.hide(hidden)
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
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=twinlayer_core::scenario::MAX_STEPS))]
    pub steps: Option<u64>,
    /// Replace the seed (random DoS).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Set a field, as `path=value` with a TOML value (repeatable): a key
    /// path, list elements by index from 0 or by a field, e.g. `--set
    /// agent_control.compensator=false`, `--set 'follower[2].y0=0.5'`,
    /// `--set 'follower[id=3].plant="0.5*u"'`, `--set
    /// 'attack.actuation[follower=2].signal=0.05*k'`.
    #[arg(long = "set", value_name = "PATH=VALUE", value_parser = parse_set)]
    pub set: Vec<(String, String)>,
}

impl Default for ScenarioArgs {
    fn default() -> Self {
        Self { scenario: DEFAULT_SCENARIO.to_owned(), steps: None, seed: None, set: Vec::new() }
    }
}

/// Why a value on the command line is refused as its option is read (clap
/// prints it after the option's name). Each holds the text given.
#[derive(Debug, thiserror::Error)]
pub enum BadValue {
    /// `--python-plant`: not ID=FILE[:FUNCTION].
    #[error("`{0}` is not ID=FILE[:FUNCTION] (e.g. `2=plant.py` or `2=models.py:valve`)")]
    PythonPlant(String),
    /// `--set`: no `=` outside brackets and quotes.
    #[error("`{0}` is not PATH=VALUE")]
    NotAssignment(String),
    /// `--set`: nothing before the `=`.
    #[error("`{0}` has no PATH before `=`")]
    NoPath(String),
    /// `--set`: a PATH that is not written as a scenario's key paths are
    /// (the scenario's parser says how).
    #[error("{0}")]
    Path(Box<dyn std::error::Error + Send + Sync>),
    /// `ctl --timeout`.
    #[error("`{0}` is not a number of seconds in (0, 3600]")]
    Timeout(String),
    /// `ctl attack replay --record`.
    #[error("`{0}` is not a recording FROM:UNTIL of steps (1 ≤ FROM < UNTIL), e.g. 100:200")]
    Record(String),
    /// `ctl attack loss --p`.
    #[error("`{0}` is not a probability in [0, 1]")]
    Probability(String),
    /// `run --rate`, `ctl rate`.
    #[error("`{0}` is not a number of steps per second from 0.001 to 1e9")]
    Rate(String),
    /// `run --chaos`: the part after `:`.
    #[error("`{0}` is not a seed (a whole number)")]
    Seed(String),
    /// `run --chaos`: the part before `:`.
    #[error("`{0}` is not a number of steps ≥ 1 (write EVERY or EVERY:SEED)")]
    Every(String),
    /// `--size`.
    #[error("`{0}` is not WIDTH,HEIGHT in inches (each 1 to 40), e.g. 3.5,2.4")]
    Size(String),
    /// `--font-size`.
    #[error("`{0}` is not a font size in points from 4 to 72")]
    Font(String),
    /// `--dpi`.
    #[error("`{0}` is not a resolution in pixels per inch from 36 to 1200")]
    Dpi(String),
    /// `--line-width`.
    #[error("`{0}` is not a line width in points from 0.1 to 10")]
    LineWidth(String),
    /// `--legend`.
    #[error("{0}")]
    Legend(String),
}

pub(crate) fn parse_set(s: &str) -> Result<(String, String), BadValue> {
    let (k, v) = twinlayer_core::scenario::split_assignment(s).ok_or_else(|| BadValue::NotAssignment(s.to_owned()))?;
    let k = k.trim();
    if k.is_empty() {
        return Err(BadValue::NoPath(s.to_owned()));
    }
    twinlayer_core::scenario::check_path(k).map_err(|why| BadValue::Path(why.into()))?;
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
    /// Draw no figures (the record and summary only; `twinlayer plot` draws them later).
    #[arg(long)]
    pub no_figures: bool,
    /// How the figures look.
    #[command(flatten)]
    pub figures: FigureArgs,
}

/// How figures look on the page (sim, run, replay, plot, sweep, compare).
#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "Figures")]
pub struct FigureArgs {
    /// Each figure's size in inches, WIDTH,HEIGHT (default 7,3.8; the
    /// estimates 7,5.6; a sweep's heat map 7,5), e.g. 3.5,2.4 for one
    /// column of a paper. A size too small for a figure's text is refused
    /// with the smallest that fits.
    #[arg(long, value_name = "W,H", value_parser = parse_size)]
    pub size: Option<(f64, f64)>,
    /// The PNGs' resolution in pixels per inch (default 150): 3.5 in at 300
    /// dpi is 1050 pixels.
    #[arg(long, value_name = "DPI", value_parser = parse_dpi)]
    pub dpi: Option<f64>,
    /// The text's size in points at that size (default 10): axis labels,
    /// ticks and legends; titles 10 % larger, event labels 15 % smaller.
    #[arg(long, value_name = "PT", value_parser = parse_font)]
    pub font_size: Option<f64>,
    /// A follower's line width in points (default 1; the leader's 1.5
    /// times it, grid and markers half).
    #[arg(long, value_name = "PT", value_parser = parse_line_width)]
    pub line_width: Option<f64>,
    /// Where legends go: `auto` (inside the axes where they cover no data,
    /// else below them), `inside` (where they cover the least), `outside`
    /// (below the axes) or `off`.
    #[arg(long, value_name = "WHERE", default_value = "auto", value_parser = ["auto", "inside", "outside", "off"])]
    pub legend: String,
}

impl Default for FigureArgs {
    fn default() -> Self {
        Self { size: None, dpi: None, font_size: None, line_width: None, legend: "auto".into() }
    }
}

impl FigureArgs {
    /// The style these options ask for, each value checked against the
    /// command line's limits (for callers that give numbers, not text: the
    /// Python package).
    pub fn checked_style(&self) -> Result<twinlayer_report::page::Style, BadValue> {
        let within = |v: Option<f64>, range: std::ops::RangeInclusive<f64>, bad: fn(String) -> BadValue| match v {
            Some(x) if !range.contains(&x) => Err(bad(x.to_string())),
            _ => Ok(()),
        };
        if let Some((w, h)) = self.size
            && !((1.0..=40.0).contains(&w) && (1.0..=40.0).contains(&h))
        {
            return Err(BadValue::Size(format!("{w},{h}")));
        }
        within(self.font_size, 4.0..=72.0, BadValue::Font)?;
        within(self.dpi, 36.0..=1200.0, BadValue::Dpi)?;
        within(self.line_width, 0.1..=10.0, BadValue::LineWidth)?;
        self.legend.parse::<twinlayer_report::page::LegendAt>().map_err(BadValue::Legend)?;
        Ok(self.style())
    }

    /// The style these options ask for.
    pub fn style(&self) -> twinlayer_report::page::Style {
        use twinlayer_report::page::{DEFAULT_DPI, DEFAULT_FONT_PT, DEFAULT_LINE_PT, Style};
        Style {
            size: self.size,
            dpi: self.dpi.unwrap_or(DEFAULT_DPI),
            font_size: self.font_size.unwrap_or(DEFAULT_FONT_PT),
            line_width: self.line_width.unwrap_or(DEFAULT_LINE_PT),
            // clap has checked the value.
            legend: self.legend.parse().unwrap_or_default(),
        }
    }
}

/// `W,H` in inches, each from 1 to 40.
fn parse_size(text: &str) -> Result<(f64, f64), BadValue> {
    let bad = || BadValue::Size(text.to_owned());
    let (w, h) = text.split_once(',').ok_or_else(bad)?;
    let (w, h): (f64, f64) = (w.trim().parse().map_err(|_| bad())?, h.trim().parse().map_err(|_| bad())?);
    if (1.0..=40.0).contains(&w) && (1.0..=40.0).contains(&h) { Ok((w, h)) } else { Err(bad()) }
}

/// A number within `range`, else `bad`.
fn parse_within(
    text: &str,
    range: std::ops::RangeInclusive<f64>,
    bad: fn(String) -> BadValue,
) -> Result<f64, BadValue> {
    match text.trim().parse::<f64>() {
        Ok(x) if range.contains(&x) => Ok(x),
        _ => Err(bad(text.to_owned())),
    }
}

/// A font size in points, from 4 to 72.
fn parse_font(text: &str) -> Result<f64, BadValue> {
    parse_within(text, 4.0..=72.0, BadValue::Font)
}

/// Pixels per inch, from 36 to 1200.
fn parse_dpi(text: &str) -> Result<f64, BadValue> {
    parse_within(text, 36.0..=1200.0, BadValue::Dpi)
}

/// A line width in points, from 0.1 to 10.
fn parse_line_width(text: &str) -> Result<f64, BadValue> {
    parse_within(text, 0.1..=10.0, BadValue::LineWidth)
}
