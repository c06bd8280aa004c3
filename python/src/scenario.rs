//! A scenario as Python holds it: its text, the fields set on it, and the
//! validated scenario they make. Every change loads it again from the text
//! and the sets, as `--set` does, so a value Python sets is checked (and
//! refused) exactly as on the command line.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use twinlayer_core::scenario::{self as core_scenario, Overrides, ScenarioError as CoreError};

use crate::{ScenarioError, to_py};

/// A validated scenario (`twinlayer.Scenario` wraps it).
#[pyclass(frozen, module = "twinlayer._native")]
pub struct Scenario {
    /// The file's path or `<embedded NAME>`, as messages name it.
    source: String,
    text: String,
    sets: Vec<(String, String)>,
    steps: Option<u64>,
    seed: Option<u64>,
    pub(crate) inner: core_scenario::Scenario,
}

/// The Python exception for a scenario's problems: the CLI's message, and
/// `issues`, one dict per problem (`field`, `line`, `col`, `message`).
pub(crate) fn scenario_error(py: Python<'_>, e: &CoreError) -> PyErr {
    let err = ScenarioError::new_err(e.to_string());
    let issues: PyResult<Vec<Bound<'_, PyDict>>> = e
        .issues
        .iter()
        .map(|i| {
            let d = PyDict::new(py);
            d.set_item("field", i.field.as_deref())?;
            d.set_item("line", i.location.map(|l| l.line))?;
            d.set_item("col", i.location.map(|l| l.col))?;
            d.set_item("message", &i.message)?;
            Ok(d)
        })
        .collect();
    if let Ok(issues) = issues {
        let _ = err.value(py).setattr("issues", issues);
    }
    err
}

/// What a scenario was loaded from ([`Scenario::parts`]).
pub(crate) struct Parts<'a> {
    pub source: &'a str,
    pub text: &'a str,
    pub sets: &'a [(String, String)],
    pub steps: Option<u64>,
    pub seed: Option<u64>,
}

impl Scenario {
    /// The text and the sets, for a command that loads the scenario itself (`sweep`).
    pub(crate) fn parts(&self) -> Parts<'_> {
        Parts { source: &self.source, text: &self.text, sets: &self.sets, steps: self.steps, seed: self.seed }
    }
}

#[pymethods]
impl Scenario {
    /// Loads `text` (a scenario's TOML), named `source` in messages, with
    /// `sets` applied as `--set PATH=VALUE` (VALUE a TOML value) and
    /// `steps`, `seed` as `--steps`, `--seed`.
    #[new]
    #[pyo3(signature = (source, text, sets = Vec::new(), steps = None, seed = None))]
    fn new(
        py: Python<'_>,
        source: String,
        text: String,
        sets: Vec<(String, String)>,
        steps: Option<u64>,
        seed: Option<u64>,
    ) -> PyResult<Self> {
        let overrides = Overrides { steps, seed, set: sets.clone() };
        let inner = core_scenario::load(&source, &text, &overrides).map_err(|e| scenario_error(py, &e))?;
        Ok(Self { source, text, sets, steps, seed, inner })
    }

    /// This scenario with `path` set to `value` (a TOML value's text).
    fn set(&self, py: Python<'_>, path: String, value: String) -> PyResult<Self> {
        let mut sets = self.sets.clone();
        sets.push((path, value));
        Self::new(py, self.source.clone(), self.text.clone(), sets, self.steps, self.seed)
    }

    /// This scenario with other `steps` and `seed` (None keeps them).
    #[pyo3(signature = (steps = None, seed = None))]
    fn with_run(&self, py: Python<'_>, steps: Option<u64>, seed: Option<u64>) -> PyResult<Self> {
        Self::new(
            py,
            self.source.clone(),
            self.text.clone(),
            self.sets.clone(),
            steps.or(self.steps),
            seed.or(self.seed),
        )
    }

    /// The scenario's name (`name` in its file).
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }

    /// The file's path or `<embedded NAME>`.
    #[getter]
    fn source(&self) -> &str {
        &self.source
    }

    /// The scenario's text as loaded (before the sets).
    #[getter]
    fn text(&self) -> &str {
        &self.text
    }

    /// The fields set on it, in order, as (path, TOML value).
    #[getter]
    fn sets(&self) -> Vec<(String, String)> {
        self.sets.clone()
    }

    /// Steps it runs.
    #[getter]
    fn steps(&self) -> u64 {
        self.inner.steps
    }

    /// Its seed.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.seed
    }

    /// The followers' ids, in order.
    #[getter]
    fn followers(&self) -> Vec<u32> {
        self.inner.followers.iter().map(|f| f.id).collect()
    }

    /// Whether the twin layer is on.
    #[getter]
    fn twin_layer(&self) -> bool {
        self.inner.twin_layer
    }

    /// The scenario with every default filled in, as the run folder's
    /// `scenario.toml` (it loads again to the same scenario).
    fn to_toml(&self) -> String {
        self.inner.resolved_toml()
    }

    /// `twinlayer check --json`: the theorem conditions, as JSON.
    fn check_json(&self) -> PyResult<String> {
        let report = twinlayer_core::check::check(&self.inner);
        serde_json::to_string(&report).map_err(|e| to_py(&e.into()))
    }
}

/// `(source, text)` of `spec`: an embedded scenario's name, or a path, as
/// the CLI reads them (with its size limit and UTF-8 message).
#[pyfunction]
pub fn read_source(spec: &str) -> PyResult<(String, String)> {
    let source = twinlayer::source::read(spec).map_err(|e| to_py(&e))?;
    Ok((source.name, source.text))
}

/// The embedded scenarios' names.
#[pyfunction]
pub fn embedded() -> Vec<&'static str> {
    core_scenario::EMBEDDED.iter().map(|e| e.name).collect()
}
