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
use twinlayer_core::sim;
use twinlayer_report::run_dir::{RunDir, Saved, files};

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

/// Replays the run folder into a new one.
pub fn run(args: &ReplayArgs) -> anyhow::Result<Exit> {
    let saved = Saved::read(&args.run_dir)?;
    let (scenario, text) = (&saved.scenario, &saved.scenario_text);
    let plan = recorded_changes(&saved.events);
    let out = args.out.clone().unwrap_or_else(|| default_out(&args.run_dir));
    if out.canonicalize().ok().is_some_and(|o| args.run_dir.canonicalize().is_ok_and(|r| o == r)) {
        return Err(Invalid("replay writes a new folder, never over the original: choose another --out".into()).into());
    }
    let dir = RunDir::create(Some(&out), &scenario.name, args.force)?;
    info!(folder = %dir.path().display(), changes = plan.len(), "replaying");
    // The original's file, so the provenance hash is the same.
    dir.write(files::SCENARIO, text.as_bytes())?;

    let started = Instant::now();
    let out = sim::simulate_with(scenario, &plan).map_err(|(k, e)| {
        let path = args.run_dir.join(files::SCENARIO);
        Invalid(format!("the change recorded for step {k} does not apply to {}: {e}", path.display()))
    })?;
    let wall = started.elapsed().as_secs_f64();
    crate::report::finish(scenario, &dir, text, &out, &Engine::Sim, wall)
}
