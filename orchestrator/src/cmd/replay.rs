//! `twinlayer replay RUN_DIR`: the run again, in process, with the live
//! changes its `events.jsonl` records applied at the same steps
//! (DESIGN.md §4). Kills, respawns and other commands change nothing in the
//! model, so they are not replayed; the trajectory is the same bits.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use tracing::info;
use twinlayer_core::live::Plan;
use twinlayer_core::record::{Event, EventKind};
use twinlayer_core::scenario::{self, Overrides};
use twinlayer_core::sim;

use crate::cli::ReplayArgs;
use crate::report::Engine;
use crate::run_dir::{RunDir, files};
use crate::{Exit, Invalid};

/// The live changes recorded in an `events.jsonl`, with their steps.
pub fn recorded_changes(path: &Path) -> anyhow::Result<Plan> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut plan = Plan::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let event: Event = serde_json::from_str(line)
            .map_err(|e| Invalid(format!("{}:{}: not an event of twinlayer: {e}", path.display(), n + 1)))?;
        if let EventKind::Changed { change, .. } = event.kind {
            plan.push((event.step, change));
        }
    }
    Ok(plan)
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
    let scenario_path = args.run_dir.join(files::SCENARIO);
    let text = std::fs::read_to_string(&scenario_path).map_err(|e| {
        Invalid(format!("{} is not a run folder: cannot read its {}: {e}", args.run_dir.display(), files::SCENARIO))
    })?;
    let scenario = scenario::load(&scenario_path.display().to_string(), &text, &Overrides::default())?;
    let plan = recorded_changes(&args.run_dir.join(files::EVENTS))?;
    let out = args.out.clone().unwrap_or_else(|| default_out(&args.run_dir));
    if out.canonicalize().ok().is_some_and(|o| args.run_dir.canonicalize().is_ok_and(|r| o == r)) {
        return Err(Invalid("replay writes a new folder, never over the original: choose another --out".into()).into());
    }
    let dir = RunDir::create(Some(&out), &scenario.name, args.force)?;
    info!(folder = %dir.path().display(), changes = plan.len(), "replaying");
    // The original's file, so the provenance hash is the same.
    dir.write(files::SCENARIO, text.as_bytes())?;

    let started = Instant::now();
    let out = sim::simulate_with(&scenario, &plan).map_err(|(k, e)| {
        Invalid(format!("the change recorded for step {k} does not apply to {}: {e}", scenario_path.display()))
    })?;
    let wall = started.elapsed().as_secs_f64();
    crate::report::finish(&scenario, &dir, &text, &out, &Engine::Sim, wall)
}
