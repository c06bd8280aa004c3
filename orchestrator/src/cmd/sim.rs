//! `twinlayer sim`: the in-process simulator and its run folder.

use std::time::Instant;

use tracing::{info, warn};
use twinlayer_core::check;
use twinlayer_core::metrics;
use twinlayer_core::record::EventKind;
use twinlayer_core::sim;

use crate::Exit;
pub use crate::cli::SimArgs;
use crate::run_dir::{RunDir, files};
use crate::source;
use crate::summary::{Performance, Provenance, Summary};

/// How many assumption warnings are printed before the rest go to the record only.
const WARNINGS_SHOWN: usize = 12;

/// Simulates the scenario and writes the run folder.
pub fn run(args: &SimArgs) -> anyhow::Result<Exit> {
    let scenario = source::load(&args.scenario)?;
    let dir = RunDir::create(args.out.as_deref(), &scenario.name, args.force)?;
    info!(folder = %dir.path().display(), "run folder");
    let resolved = scenario.resolved_toml();
    dir.write(files::SCENARIO, resolved.as_bytes())?;

    let started = Instant::now();
    let out = sim::simulate(&scenario);
    let wall = started.elapsed().as_secs_f64();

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

    dir.write_trajectory(&out.rows)?;
    dir.write_events(&out.events)?;
    let summary = Summary {
        scenario: scenario.name.clone(),
        engine: "sim",
        complete: out.breakdown.is_none(),
        steps: scenario.steps,
        last_step: out.last_step,
        seed: scenario.seed,
        followers: scenario.len(),
        twin_layer: scenario.twin_layer,
        breakdown: out.breakdown.clone(),
        metrics: metrics::compute(&out.rows, scenario.len(), scenario.transient),
        assumption_violations: out.violations,
        theorem_conditions: check::check(&scenario),
        performance: Performance { steps_per_second: out.last_step as f64 / wall.max(1e-9), wall_seconds: wall },
        provenance: Provenance::new(&resolved),
    };
    dir.write(files::SUMMARY, summary.to_json().as_bytes())?;

    if !crate::logging::is_quiet() {
        println!(
            "{} — {} followers, {} of {} steps, seed {}, in process: {:.2} ms ({:.0} steps/s)",
            scenario.name,
            scenario.len(),
            out.last_step,
            scenario.steps,
            scenario.seed,
            wall * 1e3,
            summary.performance.steps_per_second
        );
        println!("run folder: {}\n", dir.path().display());
        print!("{}", summary.table());
    }
    match &out.breakdown {
        Some(b) => {
            eprintln!("error: {b}");
            eprintln!("the {} steps before it are written to {}", out.last_step, dir.path().display());
            Ok(Exit::Breakdown)
        }
        None => Ok(Exit::Ok),
    }
}
