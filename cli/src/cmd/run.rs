//! `twinlayer run`: the multi-process system, one OS process per role.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::Context as _;
use tracing::info;
use twinlayer_bus::registry::RunInfo;
use twinlayer_core::scenario::Scenario;
use twinlayer_orchestrator::process::ProcessSupervisor;
use twinlayer_orchestrator::{ControlPort, Ending, Outcome, RunOptions};
use twinlayer_report::run_dir::{RunDir, files};
use twinlayer_report::summary::FaultLatencies;

use crate::Exit;
use crate::cli::RunArgs;
use crate::report::{self, Engine};
use crate::source;

/// Runs the scenario as separate processes and writes the run folder.
pub fn run(args: &RunArgs) -> anyhow::Result<Exit> {
    let scenario = source::load(&args.sim.scenario)?;
    let dir = RunDir::create(args.sim.out.as_deref(), &scenario.name, args.sim.force)?;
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
    };
    let progress = !crate::logging::is_quiet() && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let run_id = dir.run_id();
    let outcome = as_processes(&scenario, &run_id, &scenario_path, &opts, true, progress, &interrupted)?;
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
    };
    report::finish(&scenario, &dir, &resolved, &outcome.out, &engine, outcome.stepping.as_secs_f64())
}

/// Runs `scenario` (saved at `scenario_path`) as one OS process per member
/// under run id `run_id`; with `control`, `twinlayer ctl` reaches it; with
/// `progress`, a progress bar on stderr.
pub fn as_processes(
    scenario: &Scenario,
    run_id: &str,
    scenario_path: &Path,
    opts: &RunOptions,
    control: bool,
    progress: bool,
    interrupted: &AtomicBool,
) -> anyhow::Result<Outcome> {
    let members = twinlayer_orchestrator::members(scenario).len();
    let mut sup = ProcessSupervisor::new(run_id, scenario_path, members)?;
    let info = RunInfo {
        run: run_id.to_owned(),
        folder: scenario_path.parent().unwrap_or(scenario_path).display().to_string(),
        scenario: scenario.name.clone(),
        pid: std::process::id(),
        window: opts.window,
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
    Ok(outcome?)
}
