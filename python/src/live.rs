//! The CLI's commands that Python drives with its own arguments: `ctl`
//! (answers of a running system, as JSON) and `sweep` (with Python's
//! scenario and a progress callback).

use std::path::PathBuf;

use clap::Parser as _;
use pyo3::prelude::*;
use twinlayer::cli::{Cli, Command};
use twinlayer::cmd::sweep::{Seeds, SweepArgs};
use twinlayer_core::sweep::{Axis, parse_seeds};
use twinlayer_wire::control::Answer;

use crate::scenario::Scenario;
use crate::{ScenarioError, TwinlayerError, to_py};

/// `twinlayer ctl ARGS…` (e.g. `["--run", ID, "dos", "start"]`): the
/// running system's answer as JSON — the status (`ctl status --json`), or
/// `{"step", "effect", "warnings"}` for a command it accepted. A refusal,
/// a run that is not there, or bad arguments raise.
#[pyfunction]
pub fn ctl(py: Python<'_>, args: Vec<String>) -> PyResult<String> {
    let argv = ["twinlayer".to_owned(), "ctl".to_owned()].into_iter().chain(args);
    let cli = Cli::try_parse_from(argv).map_err(|e| ScenarioError::new_err(e.render().to_string()))?;
    let Some(Command::Ctl(args)) = &cli.command else {
        return Err(TwinlayerError::new_err("ctl: not a ctl command"));
    };
    let answer = py.detach(|| twinlayer::cmd::ctl::ask(args)).map_err(|e| to_py(&e))?;
    let json = match answer {
        Answer::Status(status) => serde_json::to_string(&status),
        Answer::Accepted { step, effect, warnings } => {
            serde_json::to_string(&serde_json::json!({ "step": step, "effect": effect, "warnings": warnings }))
        }
    };
    json.map_err(|e| TwinlayerError::new_err(e.to_string()))
}

/// `twinlayer sweep` of `scenario` over `vary` (`PATH=VALUES` each, as
/// `--vary`) into `out`: returns the sweep folder. `progress(done, total)`
/// is called after each run (from the sweep's threads, with the GIL).
#[pyfunction]
#[pyo3(signature = (scenario, vary, out, seeds = None, jobs = None, force = false, figures = false, progress = None))]
#[allow(clippy::too_many_arguments)]
pub fn sweep(
    py: Python<'_>,
    scenario: &Scenario,
    vary: Vec<String>,
    out: PathBuf,
    seeds: Option<String>,
    jobs: Option<u64>,
    force: bool,
    figures: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<PathBuf> {
    let crate::scenario::Parts { source: name, text, sets, steps, seed } = scenario.parts();
    let bad = |e: &dyn std::fmt::Display| ScenarioError::new_err(e.to_string());
    let vary = vary.iter().map(|v| Axis::parse(v).map_err(|e| bad(&e))).collect::<PyResult<Vec<_>>>()?;
    let seeds = match seeds {
        Some(s) => Some(Seeds(parse_seeds(&s).map_err(|e| bad(&e))?)),
        None => seed.map(|s| Seeds(vec![s])),
    };
    if jobs.is_some_and(|j| !(1..=256).contains(&j)) {
        return Err(ScenarioError::new_err("jobs: 1 to 256"));
    }
    let args = SweepArgs {
        scenario: name.to_owned(),
        vary,
        seeds,
        jobs,
        steps,
        set: sets.to_vec(),
        out: Some(out.clone()),
        force,
        no_figures: !figures,
        figures: Default::default(),
    };
    let source = twinlayer::source::Source { name: name.to_owned(), text: text.to_owned() };
    let tell = progress.map(|cb| {
        move |done: usize, total: usize| {
            Python::attach(|py| {
                if let Err(e) = cb.call1(py, (done, total)) {
                    e.print(py);
                }
            });
        }
    });
    let exit = py
        .detach(|| {
            let quiet = twinlayer::logging::is_quiet();
            twinlayer::logging::init(0, true);
            let exit = twinlayer::cmd::sweep::run_with(
                &args,
                &source,
                tell.as_ref().map(|t| t as twinlayer::cmd::sweep::Progress<'_>),
            );
            twinlayer::logging::init(0, quiet);
            exit
        })
        .map_err(|e| to_py(&e))?;
    match exit {
        twinlayer::Exit::Ok => Ok(out),
        _ => Err(TwinlayerError::new_err(format!("the sweep was interrupted: the runs done are in {}", out.display()))),
    }
}
