//! `twinlayer run`: the multi-process system, one OS process per role.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::Context as _;
use tracing::info;

use crate::Exit;
use crate::cli::RunArgs;
use crate::report::{self, Engine};
use crate::run_dir::{RunDir, files};
use crate::runtime::{self, RunOptions};
use crate::source;

/// Runs the scenario as separate processes and writes the run folder.
pub fn run(args: &RunArgs) -> anyhow::Result<Exit> {
    let scenario = source::load(&args.sim.scenario)?;
    let dir = RunDir::create(args.sim.out.as_deref(), &scenario.name, args.sim.force)?;
    info!(folder = %dir.path().display(), "run folder");
    let resolved = scenario.resolved_toml();
    dir.write(files::SCENARIO, resolved.as_bytes())?;
    let scenario_path = dir.path().join(files::SCENARIO).canonicalize().context("cannot resolve the run folder")?;
    let run_id = dir.run_id();

    let interrupted = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&interrupted)).context("cannot install the signal handlers")?;
    }
    let opts = RunOptions {
        rate: args.rate,
        step_deadline: Duration::from_millis(args.step_deadline),
        startup_timeout: Duration::from_secs(60),
        progress: !crate::logging::is_quiet() && std::io::IsTerminal::is_terminal(&std::io::stderr()),
        window: args.window,
        on_fault: args.on_fault,
        chaos: args.chaos,
        control: true,
    };
    let outcome = runtime::run(&scenario, &run_id, &scenario_path, &opts, &interrupted)?;
    let engine = Engine::Processes {
        processes: outcome.processes,
        stopped: outcome.stopped,
        startup_seconds: outcome.startup.as_secs_f64(),
        stopped_by_user: outcome.stopped_by_user,
        faults: crate::summary::FaultLatencies::of(&outcome.fault_times),
    };
    report::finish(&scenario, &dir, &resolved, &outcome.out, &engine, outcome.stepping.as_secs_f64())
}
