//! The `twinlayer` program: the command line around the engine
//! ([`twinlayer_orchestrator`]) and the run folder ([`twinlayer_report`]).
//!
//! # Layout
//!
//! - [`cli`]: the command line (clap derive; doc comments are the help).
//! - [`cmd`]: one module per subcommand.
//! - [`source`]: finding a scenario by path or embedded name.
//! - [`report`]: the end of every run: warnings, record, summary, table.
//! - [`logging`]: the one tracing subscriber and the level policy.

/// `println!` that ignores a closed stdout (`twinlayer … | head` must not panic).
#[macro_export]
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($t)*);
    }};
}

/// `print!` that ignores a closed stdout.
#[macro_export]
macro_rules! say_raw {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout().lock(), $($t)*);
    }};
}

pub mod cli;
pub mod cmd;
pub mod logging;
pub mod report;
pub mod source;

use std::process::ExitCode;

use cli::{Cli, Command};
use twinlayer_wire::msg::Role;

/// Exit codes (documented in the README).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Exit {
    /// Success.
    Ok = 0,
    /// An error the user did not cause directly (IO, an internal failure).
    Failure = 1,
    /// Bad usage or an invalid scenario: nothing was run.
    Invalid = 2,
    /// The simulation broke down (non-finite or diverging values, a vanishing
    /// denominator); the steps before it are written.
    Breakdown = 3,
    /// A multi-process run could not go on (a member died or missed its step
    /// deadline, or the run was interrupted); the steps before it are written.
    Fault = 4,
}

impl From<Exit> for ExitCode {
    fn from(e: Exit) -> Self {
        ExitCode::from(e as u8)
    }
}

/// An error that says which exit code it deserves.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Invalid(pub String);

/// The exit code for an error that ended a command.
pub fn exit_code_of(err: &anyhow::Error) -> Exit {
    let usage = |e: &(dyn std::error::Error + 'static)| {
        e.is::<twinlayer_core::scenario::ScenarioError>()
            || e.is::<twinlayer_core::sweep::AxesError>()
            || e.is::<Invalid>()
            || e.is::<twinlayer_orchestrator::cpus::CpusError>()
            || e.is::<twinlayer_orchestrator::host::PlacementError>()
            || e.downcast_ref::<twinlayer_report::ReportError>().is_some_and(|r| r.is_usage())
            || e.downcast_ref::<twinlayer_ipc::registry::FindError>().is_some_and(|f| f.is_usage())
    };
    if err.chain().any(usage) { Exit::Invalid } else { Exit::Failure }
}

/// Runs the command `cli` names (the paper scenario in the simulator when none).
pub fn run(cli: Cli) -> anyhow::Result<Exit> {
    twinlayer_report::summary::mark_started();
    match cli.command {
        None => cmd::run::run(&cli::RunArgs::default()),
        Some(Command::Run(args)) => cmd::run::run(&args),
        Some(Command::Sim(args)) => cmd::sim::run(&args),
        Some(Command::Sweep(args)) => cmd::sweep::run(&args),
        Some(Command::Compare(args)) => cmd::compare::run(&args),
        Some(Command::Verify(args)) => cmd::verify::run(&args),
        Some(Command::Leader(args)) => cmd::role::run(Role::Leader, &args),
        Some(Command::Twin(args)) => cmd::role::run(Role::Twin, &args),
        Some(Command::Agent(args)) => cmd::role::run(Role::Agent, &args),
        Some(Command::Attacker(args)) => cmd::role::run(Role::Attacker, &args),
        Some(Command::Check(args)) => cmd::check::run(&args),
        Some(Command::Scenarios(args)) => cmd::scenarios::run(&args),
        Some(Command::Ctl(args)) => cmd::ctl::run(&args),
        Some(Command::Replay(args)) => cmd::replay::run(&args),
        Some(Command::Plot(args)) => cmd::plot::run(&args),
        Some(Command::Monitor(args)) => cmd::monitor::run(&args),
        Some(Command::Bench(args)) => cmd::bench::run(&args),
        Some(Command::BenchPong(args)) => cmd::bench::pong(&args),
        Some(Command::Host(args)) => cmd::host::run(&args),
        Some(Command::Keys(args)) => cmd::keys::run(&args),
    }
}
