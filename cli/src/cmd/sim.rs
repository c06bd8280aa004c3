//! `twinlayer sim`: the in-process simulator and its run folder.

use std::time::Instant;

use tracing::info;
use twinlayer_core::sim;

use crate::Exit;

pub use crate::cli::SimArgs;
use crate::report::Engine;
use crate::source;
use twinlayer_report::run_dir::files;

/// Simulates the scenario and writes the run folder.
pub fn run(args: &SimArgs) -> anyhow::Result<Exit> {
    let scenario = source::load(&args.scenario)?;
    let style = crate::report::figure_style(args.no_figures, &args.figures, &scenario)?;
    let dir = crate::report::output_folder(args.out.as_deref(), "runs", &scenario.name, args.force)?;
    info!(folder = %dir.path().display(), "run folder");
    let resolved = scenario.resolved_toml();
    dir.write(files::SCENARIO, resolved.as_bytes())?;

    let journal = dir.journal();
    let started = Instant::now();
    let out = sim::simulate_journaled(&scenario, &Default::default(), None, Some(journal))
        .map_err(|(k, e)| anyhow::anyhow!("step {k}: {e}"))?;
    let wall = started.elapsed().as_secs_f64();

    crate::report::finish(&scenario, &dir, &resolved, &out, &Engine::Sim, wall, style.as_ref())
}
