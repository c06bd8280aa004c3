//! Python callables as external expressions ([`Expr::external`]): a plant
//! or twin model `f(y, u, k)`, a control law `f(err, err1, y, u, phi, k)`,
//! called with the same floats the expression would read (`k` as an int,
//! which Python turns into the same float wherever it meets one).
//!
//! A callable that raises, or returns what is not a float, makes the value
//! NaN — the simulation then stops at that step, as for any non-finite
//! value — and its exception is kept in [`Raised`], which the caller raises
//! in place of the breakdown it caused.

use std::sync::{Arc, Mutex, PoisonError};

use pyo3::prelude::*;
use pyo3::types::PyTuple;
use twinlayer_core::expr::Expr;

/// The first exception a callable of one simulation raised.
#[derive(Clone, Default)]
pub struct Raised {
    first: Arc<Mutex<Option<PyErr>>>,
    /// Printed (with its traceback) when it is kept: in a member process,
    /// where nobody takes it.
    print: bool,
}

impl Raised {
    /// Exceptions printed to stderr as they come (a member's: the
    /// breakdown it causes is what the run reports).
    pub fn printed() -> Self {
        Self { first: Arc::default(), print: true }
    }

    fn keep(&self, py: Python<'_>, err: PyErr) {
        let mut slot = self.first.lock().unwrap_or_else(PoisonError::into_inner);
        if slot.is_none() {
            if self.print {
                err.print(py);
            }
            *slot = Some(err);
        }
    }

    /// The exception kept, if any (taken: a second call gives None).
    pub fn take(&self) -> Option<PyErr> {
        self.first.lock().unwrap_or_else(PoisonError::into_inner).take()
    }
}

/// `func` over `vars` as an expression named `name` (`python:plant`).
pub fn external(name: String, vars: &[&'static str], func: Py<PyAny>, raised: &Raised) -> Expr {
    let k_at = vars.iter().position(|v| *v == "k");
    let raised = raised.clone();
    let call = move |x: &[f64]| -> f64 {
        Python::attach(|py| {
            let args = x.iter().enumerate().map(|(i, &v)| {
                // A step index is a whole number ≥ 0 far below 2^53: exact.
                if Some(i) == k_at {
                    (v as u64).into_pyobject(py).map(Bound::into_any)
                } else {
                    v.into_pyobject(py).map(Bound::into_any)
                }
            });
            let value = args
                .collect::<Result<Vec<_>, _>>()
                .map_err(PyErr::from)
                .and_then(|args| PyTuple::new(py, args))
                .and_then(|args| func.call1(py, args))
                .and_then(|v| v.extract::<f64>(py));
            value.unwrap_or_else(|e| {
                raised.keep(py, e);
                f64::NAN
            })
        })
    };
    Expr::external(name, vars, Arc::new(call))
}

/// The name a callable's expression gets: `python:` and its qualified name.
pub fn name_of(py: Python<'_>, func: &Py<PyAny>) -> String {
    let b = func.bind(py);
    let qual = b
        .getattr("__qualname__")
        .or_else(|_| b.getattr("__name__"))
        .and_then(|n| n.extract::<String>())
        .unwrap_or_else(|_| "callable".to_owned());
    let module = b.getattr("__module__").and_then(|m| m.extract::<String>()).ok();
    match module {
        Some(m) if m != "__main__" => format!("python:{m}.{qual}"),
        _ => format!("python:{qual}"),
    }
}

/// The plant of a `--python-plant FILE[:FUNCTION]` member: the function
/// `twinlayer._member.load_plant` loads from FILE, as an expression over y, u, k.
pub fn python_plant(spec: &str) -> anyhow::Result<Expr> {
    Python::attach(|py| {
        // The CLI's reading of the spec, which the orchestrator made absolute.
        let (file, function) = twinlayer::cmd::role::split_spec(spec);
        let f =
            py.import("twinlayer._member")?.call_method1("load_plant", (file, function.unwrap_or("plant")))?.unbind();
        let name = format!("python:{spec}");
        Ok(external(name, twinlayer_core::scenario::MODEL_VARS, f, &Raised::printed()))
    })
    .map_err(|e: PyErr| anyhow::anyhow!("{e}"))
}
