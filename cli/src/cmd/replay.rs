//! `twinlayer replay RUN_DIR`: the run again, in process, with the live
//! changes its `events.jsonl` records applied at the same steps
//! (DESIGN.md §4). Kills, respawns and other commands change nothing in the
//! model, so they are not replayed; the trajectory is the same bits.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use tracing::info;
use twinlayer_core::live::Plan;
use twinlayer_core::record::{Event, EventKind};
use twinlayer_core::sim::{self, JournalHandle, SimOutput};
use twinlayer_report::run_dir::{Saved, files};

use crate::report::Engine;
use crate::{Exit, Invalid};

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
    /// Draw no figures (the record and summary only; `twinlayer plot` draws them later).
    #[arg(long)]
    pub no_figures: bool,
    /// How the figures look.
    #[command(flatten)]
    pub figures: crate::cli::FigureArgs,
}

/// The live changes among a run's events, with their steps.
pub fn recorded_changes(events: &[Event]) -> Plan {
    events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::Changed { change, .. } => Some((e.step, change.clone())),
            _ => None,
        })
        .collect()
}

/// The last step whose rows are all in the record: the last one written,
/// unless it has fewer rows than the step before and no change of the
/// followers explains it (a writer killed while writing it).
fn last_complete_step(rows: &[twinlayer_core::record::Row], events: &[Event]) -> Option<u64> {
    let last = rows.last()?.k;
    let count = |k: u64| rows.iter().rev().take_while(|r| r.k >= k).filter(|r| r.k == k).count();
    let changed = events.iter().any(|e| e.step == last && matches!(e.kind, EventKind::Changed { .. }));
    if last > 0 && !changed && count(last) < count(last - 1) { Some(last - 1) } else { Some(last) }
}

/// `<run_dir>-replay`, or `-replay-2`, … when that exists.
fn default_out(run_dir: &Path) -> PathBuf {
    let base = run_dir.as_os_str().to_string_lossy().trim_end_matches('/').to_owned();
    let mut n = 1;
    loop {
        let p = PathBuf::from(if n == 1 { format!("{base}-replay") } else { format!("{base}-replay-{n}") });
        if !p.exists() {
            return p;
        }
        n += 1;
    }
}

/// Simulates run folder `dir` (read as `saved`) again with the changes its
/// events record, as far as the record goes: a run stopped early (by `ctl
/// stop`, a fault, or a writer killed) to its last complete step, one that
/// broke down to the breakdown. `replay` and `verify` both re-run this way.
pub(crate) fn rerun(dir: &Path, saved: &Saved, journal: Option<JournalHandle>) -> anyhow::Result<SimOutput> {
    let plan = recorded_changes(&saved.events);
    let broke_down = saved.events.iter().any(|e| matches!(e.kind, EventKind::Breakdown(_)));
    let until = if broke_down { None } else { last_complete_step(&Saved::rows(dir)?, &saved.events) };
    Ok(sim::simulate_journaled(&saved.scenario, &plan, until, journal).map_err(|(k, e)| {
        let path = dir.join(files::SCENARIO);
        Invalid(format!("the change recorded for step {k} does not apply to {}: {e}", path.display()))
    })?)
}

/// Replays the run folder into a new one.
pub fn run(args: &ReplayArgs) -> anyhow::Result<Exit> {
    let saved = Saved::read(&args.run_dir)?;
    let (scenario, text) = (&saved.scenario, &saved.scenario_text);
    let style = crate::report::figure_style(args.no_figures, &args.figures, scenario)?;
    let plan = recorded_changes(&saved.events);
    let out = args.out.clone().unwrap_or_else(|| default_out(&args.run_dir));
    if out.canonicalize().ok().is_some_and(|o| args.run_dir.canonicalize().is_ok_and(|r| o == r)) {
        return Err(Invalid("replay writes a new folder, never over the original: choose another --out".into()).into());
    }
    let dir = crate::report::output_folder(Some(&out), "runs", &scenario.name, args.force)?;
    info!(folder = %dir.path().display(), changes = plan.len(), "replaying");
    // The original's file, so the provenance hash is the same.
    dir.write(files::SCENARIO, text.as_bytes())?;

    let journal = dir.journal();
    let started = Instant::now();
    let out = rerun(&args.run_dir, &saved, Some(journal))?;
    let wall = started.elapsed().as_secs_f64();
    crate::report::finish(scenario, &dir, text, &out, &Engine::Sim, wall, style.as_ref())
}
