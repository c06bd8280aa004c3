//! The end of every run, in process or multi-process: warnings to the
//! terminal, the record and summary to the run folder, the table to stdout.

use tracing::warn;
use twinlayer_core::check;
use twinlayer_core::metrics;
use twinlayer_core::record::EventKind;
use twinlayer_core::scenario::Scenario;
use twinlayer_core::sim::SimOutput;

use crate::Exit;
use twinlayer_report::ReportError;
use twinlayer_report::figures::Options;
use twinlayer_report::page::Style;
use twinlayer_report::run_dir::{RunDir, files};
use twinlayer_report::summary::{FaultLatencies, Performance, Provenance, Summary};

/// The folder a command writes its output into: `out`, or a new one under
/// `base` named after `name` ([`RunDir::create_in`]: this user's own, and
/// empty unless `force`); refused when a live run writes into it; with
/// `force`, what an earlier run wrote there is removed first, so nothing of
/// it is left beside the new output.
pub fn output_folder(out: Option<&std::path::Path>, base: &str, name: &str, force: bool) -> anyhow::Result<RunDir> {
    let dir = RunDir::create_in(out, base, name, force)?;
    refuse_if_live(&dir)?;
    if force {
        dir.remove_earlier_output()?;
    }
    Ok(dir)
}

/// Refuses run folder `dir` when a live run writes into it (its
/// orchestrator alive, or processes of its run id): nothing of it may be
/// overwritten, `--force` or not.
fn refuse_if_live(dir: &RunDir) -> anyhow::Result<()> {
    let here = dir.path().canonicalize().unwrap_or_else(|_| dir.path().to_path_buf());
    let live = twinlayer_ipc::registry::running()
        .into_iter()
        .find(|r| std::path::Path::new(&r.folder).canonicalize().is_ok_and(|f| f == here));
    if let Some(r) = live {
        return Err(crate::Invalid(format!(
            "run folder {} is in use by a live run (orchestrator pid {}): choose another --out",
            dir.path().display(),
            r.pid
        ))
        .into());
    }
    if twinlayer_ipc::RunBus::new(&dir.run_id()).is_ok_and(|b| b.in_use()) {
        return Err(crate::Invalid(format!(
            "run folder {} is in use by live processes of its run: choose another --out",
            dir.path().display()
        ))
        .into());
    }
    Ok(())
}

/// How many assumption warnings are printed before the rest go to the record only.
const WARNINGS_SHOWN: usize = 12;

/// Which engine produced the record.
#[derive(Debug, Clone)]
pub enum Engine {
    /// `twinlayer sim`: every role in this process.
    Sim,
    /// `twinlayer run`: one OS process per role.
    Processes {
        /// The run id.
        run_id: String,
        /// How many processes took part (the orchestrator included).
        processes: usize,
        /// Why the run ended before its last step, when it did (not a breakdown).
        stopped: Option<String>,
        /// Wall time of start-up (spawning until every member said hello).
        startup_seconds: f64,
        /// Why the run ended early at a user's request (`ctl stop`), if it did.
        stopped_by_user: Option<String>,
        /// Latencies of the faults the orchestrator caused (kills).
        faults: Option<FaultLatencies>,
        /// Where the processes ran on the CPUs, and why.
        cpus: String,
    },
}

/// The figures' style for a run of `scenario` (none with `--no-figures`),
/// refused before anything runs when the figures cannot fit its size.
pub fn figure_style(
    no_figures: bool,
    args: &crate::cli::FigureArgs,
    scenario: &Scenario,
) -> anyhow::Result<Option<Style>> {
    if no_figures {
        return Ok(None);
    }
    let style = args.style();
    let ids = scenario.topology.ids();
    twinlayer_report::figures::preview(&style, scenario.steps, ids, scenario.twin_layer)
        .map_err(|e| crate::Invalid(format!("{:#}", anyhow::Error::from(e))))?;
    Ok(Some(style))
}

/// Writes the record and summary of `out`, prints the warnings and the table,
/// and says how the command should exit. `wall` is the stepping time; with
/// `figures`, the figures are drawn too, in that style.
pub fn finish(
    scenario: &Scenario,
    dir: &RunDir,
    resolved: &str,
    out: &SimOutput,
    engine: &Engine,
    wall: f64,
    figures: Option<&Style>,
) -> anyhow::Result<Exit> {
    warn_assumptions(out);
    if let Some(e) = &out.journal_error {
        eprintln!(
            "error: the record cannot be written to {}: {e}\nits whole lines written before are kept there (the folder is marked INCOMPLETE)",
            dir.path().display(),
        );
        return Ok(Exit::Fault);
    }
    let summary = summarise(scenario, resolved, out, engine, wall);
    match write_record(scenario, dir, out, &summary, figures) {
        Ok(()) => {}
        // A full disk: what is written stays, and says it is not all.
        Err(e @ ReportError::Io { .. }) => {
            eprintln!(
                "error: {:#}\nthe record is kept in {} (the folder stays marked INCOMPLETE); once there is room, \
                 `twinlayer plot` draws its figures",
                anyhow::Error::from(e),
                dir.path().display(),
            );
            return Ok(Exit::Fault);
        }
        Err(e) => return Err(e.into()),
    }
    if !crate::logging::is_quiet() {
        print_table(scenario, dir, out, engine, wall, &summary);
    }
    let (stopped, by_user) = match engine {
        Engine::Sim => (None, None),
        Engine::Processes { stopped, stopped_by_user, .. } => (stopped.as_ref(), stopped_by_user.as_ref()),
    };
    let written = format!("the {} steps before it are written to {}", out.last_step, dir.path().display());
    if let Some(b) = &out.breakdown {
        eprintln!("error: {b}\n{written}");
        return Ok(Exit::Breakdown);
    }
    if let Some(why) = by_user {
        crate::say!("{why}: {written}");
    }
    if let Some(why) = stopped {
        eprintln!("error: {why}\n{written}");
        return Ok(Exit::Fault);
    }
    Ok(Exit::Ok)
}

/// Writes what the run folder still lacks, each file whole or not at all:
/// the record (when it did not stream there), `summary.json`, the figures,
/// then `summary.md` linking those written, and only then takes the
/// folder's INCOMPLETE mark away. A figure that cannot be drawn (not
/// written) is a warning; a file that cannot be written ends it.
pub fn write_record(
    scenario: &Scenario,
    dir: &RunDir,
    out: &SimOutput,
    summary: &Summary,
    figures: Option<&Style>,
) -> Result<(), ReportError> {
    // A record that streamed to the folder as the run went is there already.
    if !out.journaled {
        dir.write_trajectory(&out.rows)?;
        dir.write_events(&out.events)?;
    }
    dir.write(files::SUMMARY, summary.to_json().as_bytes())?;
    let drawn = match figures {
        Some(style) => {
            let opts = Options { style: style.clone(), ..Options::default() };
            drawn(twinlayer_report::figures::draw(dir.folder(), &out.rows, &out.events, scenario.transient, &opts))?
        }
        None => Vec::new(),
    };
    dir.write(files::SUMMARY_MD, summary.markdown(&drawn).as_bytes())?;
    dir.complete()
}

/// The figures a drawing wrote; one that cannot be drawn is a warning (the
/// rest is kept, and no file of it is there); one that cannot be written
/// (a full disk) is the error.
pub fn drawn(figures: Result<Vec<std::path::PathBuf>, ReportError>) -> Result<Vec<std::path::PathBuf>, ReportError> {
    match figures {
        Ok(files) => {
            tracing::debug!(files = files.len(), "figures drawn");
            Ok(files)
        }
        Err(e @ ReportError::Figure { .. }) => {
            warn!("the figures were not drawn: {:#}", anyhow::Error::from(e));
            Ok(Vec::new())
        }
        Err(e) => Err(e),
    }
}

/// The first assumption warnings to the terminal; the rest are in the record.
fn warn_assumptions(out: &SimOutput) {
    let mut shown = 0;
    for e in &out.events {
        if let EventKind::AssumptionViolated { assumption, layer, follower, message } = &e.kind {
            shown += 1;
            if shown <= WARNINGS_SHOWN {
                warn!(step = e.step, follower, %layer, assumption, "{message}");
            }
        }
    }
    if shown > WARNINGS_SHOWN {
        warn!("{} more assumption warnings in {}", shown - WARNINGS_SHOWN, files::EVENTS);
    }
}

/// The summary of a run's record.
pub fn summarise(scenario: &Scenario, resolved: &str, out: &SimOutput, engine: &Engine, wall: f64) -> Summary {
    let (engine_name, run_id, processes, stopped, startup, faults) = match engine {
        Engine::Sim => ("sim", None, 1, None, 0.0, None),
        Engine::Processes { run_id, processes, stopped, startup_seconds, stopped_by_user, faults, .. } => (
            "processes",
            Some(run_id.clone()),
            *processes,
            stopped.clone().or_else(|| stopped_by_user.clone()),
            *startup_seconds,
            *faults,
        ),
    };
    let metrics = metrics::compute(&out.rows, scenario.transient);
    let killed = matches!(engine, Engine::Processes { stopped: Some(_), .. });
    Summary {
        scenario: scenario.name.clone(),
        engine: engine_name,
        processes,
        run_id,
        complete: out.breakdown.is_none() && !killed && out.last_step == scenario.steps,
        stopped,
        steps: scenario.steps,
        last_step: out.last_step,
        seed: scenario.seed,
        followers: scenario.len(),
        followers_recorded: metrics.followers.len(),
        twin_layer: scenario.twin_layer,
        breakdown: out.breakdown.clone(),
        followers_detail: twinlayer_report::summary::follower_details(&out.rows, &metrics),
        faults_and_changes: twinlayer_report::summary::Happenings::of(&out.events),
        detection: scenario.armed().map(|armed| twinlayer_core::detect::report(&out.events, armed)),
        transmissions: scenario.followers.iter().any(|f| f.trigger.is_some()).then(|| {
            let trigger = |id| scenario.followers.iter().find(|f| f.id == id).and_then(|f| f.trigger);
            metrics::transmissions(&out.rows, trigger)
        }),
        metrics,
        assumption_violations: out.violations,
        theorem_conditions: check::check(scenario),
        performance: Performance {
            steps_per_second: out.last_step as f64 / wall.max(1e-9),
            wall_seconds: wall,
            startup_seconds: startup,
            faults,
            cpus: match engine {
                Engine::Processes { cpus, .. } => Some(cpus.clone()),
                Engine::Sim => None,
            },
        },
        provenance: Provenance::new(resolved),
    }
}

/// What ran and how fast, the kills' latencies, and the summary table.
fn print_table(scenario: &Scenario, dir: &RunDir, out: &SimOutput, engine: &Engine, wall: f64, summary: &Summary) {
    let how = match engine {
        Engine::Sim => "in process".to_owned(),
        Engine::Processes { processes, startup_seconds, .. } => {
            format!("{processes} processes (up in {:.0} ms)", startup_seconds * 1e3)
        }
    };
    let followers = match summary.followers_recorded {
        n if n != scenario.len() => format!("{} followers at the start, {n} in the record", scenario.len()),
        n => format!("{n} followers"),
    };
    crate::say!(
        "{} — {followers}, {} of {} steps, seed {}, {how}: {:.2} ms ({:.0} steps/s)",
        scenario.name,
        out.last_step,
        scenario.steps,
        scenario.seed,
        wall * 1e3,
        summary.performance.steps_per_second
    );
    if let Some(f) = &summary.performance.faults {
        crate::say!(
            "{} kills: detected in {:.1} ms (median; max {:.1}), back in {:.1} ms (median; max {:.1})",
            f.count,
            f.detection_ms[0],
            f.detection_ms[1],
            f.respawn_ms[0],
            f.respawn_ms[1]
        );
    }
    crate::say!("run folder: {}\n", dir.path().display());
    crate::say_raw!("{}", summary.table());
}
