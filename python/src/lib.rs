//! `twinlayer._native`: the Rust half of the `twinlayer` Python package.
//!
//! The Python half (`python/twinlayer/`) is the API; this module gives it
//! the engine, and nothing of its own: scenarios load through
//! [`twinlayer_core::scenario::load`] (the CLI's messages, file:line:field),
//! `sim` is [`twinlayer_core::sim::simulate`], a result saves through the
//! CLI's own run-folder writer, `sweep` and `main` are the CLI's commands.
//! What it adds is the bridge for a researcher's own code: a Python
//! callable as a plant, a twin model or a control law is an
//! [`Expr::external`], evaluated where the expression would be — so a
//! Python function of the same formula gives the same bits.
//!
//! # Layout
//!
//! - this file: the module, its exceptions, and `main` (the CLI);
//! - `scenario`: [`scenario::Scenario`], loaded and set;
//! - `result`: [`result::Result`], a record in memory (from `sim` or a folder);
//! - `external`: Python callables as external expressions, and the error a
//!   callable raised, carried out of the simulation;
//! - `live`: `ctl` (a running system's answers) and `sweep`.

// PyO3's macros expand to `unsafe` blocks (the CPython ABI); this crate
// writes none itself.
#![allow(unsafe_code)]

mod external;
mod live;
mod result;
mod scenario;

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(
    twinlayer,
    TwinlayerError,
    PyException,
    "An error of twinlayer: the message is the one the command line prints."
);
create_exception!(
    twinlayer,
    ScenarioError,
    TwinlayerError,
    "A scenario, a field path or a value that is not valid: nothing was run. The message names the \
     file, line and field of each problem, as the command line does."
);

/// The Python exception for an error of the CLI's library: usage and
/// scenario errors (exit code 2) are [`ScenarioError`], the rest
/// [`TwinlayerError`]; the message is the CLI's, causes included.
pub(crate) fn to_py(err: &anyhow::Error) -> PyErr {
    let message = format!("{err:#}");
    match twinlayer::exit_code_of(err) {
        twinlayer::Exit::Invalid => ScenarioError::new_err(message),
        _ => TwinlayerError::new_err(message),
    }
}

/// Runs the command line with `argv` (its first item the program's name),
/// as the `twinlayer` executable does, and returns its exit code. The GIL
/// is released while it runs; Ctrl-C reaches it as SIGINT does the CLI.
#[pyfunction]
fn main(py: Python<'_>, argv: Vec<String>) -> i32 {
    use clap::Parser as _;
    let cli = match twinlayer::cli::Cli::try_parse_from(&argv) {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return e.exit_code();
        }
    };
    twinlayer::logging::init(cli.verbose, cli.quiet);
    py.detach(|| match twinlayer::run(cli) {
        Ok(code) => code as i32,
        Err(err) => {
            eprintln!("error: {err:#}");
            twinlayer::exit_code_of(&err) as i32
        }
    })
}

/// The version of the engine (the workspace's).
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    // A member this process runs (`python3 -m twinlayer agent --python-plant …`).
    twinlayer::cmd::role::set_python_plants(Box::new(external::python_plant));
    m.add("TwinlayerError", py.get_type::<TwinlayerError>())?;
    m.add("ScenarioError", py.get_type::<ScenarioError>())?;
    m.add_class::<scenario::Scenario>()?;
    m.add_class::<result::Result>()?;
    m.add_function(wrap_pyfunction!(main, m)?)?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    m.add_function(wrap_pyfunction!(scenario::read_source, m)?)?;
    m.add_function(wrap_pyfunction!(scenario::embedded, m)?)?;
    m.add_function(wrap_pyfunction!(result::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(result::open_folder, m)?)?;
    m.add_function(wrap_pyfunction!(live::ctl, m)?)?;
    m.add_function(wrap_pyfunction!(live::sweep, m)?)?;
    Ok(())
}
