//! A record in memory — from `sim`, or read from a run folder — and what
//! Python makes of it: the trajectory as column buffers (one per column,
//! little-endian, for numpy to view without a Python object per row), the
//! events as JSON lines, the summary as JSON.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use pyo3::prelude::*;
use pyo3::types::PyBytes;
use twinlayer::report::Engine;
use twinlayer_core::law::{EXPR_VARS, Law};
use twinlayer_core::record::{Event, Row};
use twinlayer_core::scenario::MODEL_VARS;
use twinlayer_core::sim::{self, SimOutput};
use twinlayer_report::figures;
use twinlayer_report::folder::Folder;
use twinlayer_report::run_dir::{Saved, files, read_saved_file};
use twinlayer_report::summary::Summary;

use crate::external::{Raised, external, name_of};
use crate::scenario::Scenario;
use crate::{ScenarioError, TwinlayerError, to_py};

/// Where a result's record is.
enum Record {
    /// Simulated here: the scenario as it ran (Python's models in it).
    /// The resolved scenario and the summary are made when first asked for:
    /// `sim` itself costs the simulation (and a copy of the scenario).
    Sim(Box<Simulated>),
    /// Read from a run folder (perhaps one still being written).
    Folder {
        path: PathBuf,
        rows: Vec<Row>,
        events: Vec<Event>,
        scenario_toml: String,
        summary: Option<String>,
        incomplete: bool,
    },
}

/// A simulation's record, and what is made of it once asked for.
struct Simulated {
    scenario: twinlayer_core::scenario::Scenario,
    /// The models and laws Python gave: (follower, field, name).
    marks: Vec<(u32, &'static str, String)>,
    out: SimOutput,
    /// The simulation's wall time in seconds.
    wall: f64,
    resolved: OnceLock<String>,
    summary: OnceLock<Summary>,
}

impl Simulated {
    fn resolved(&self) -> &str {
        self.resolved.get_or_init(|| marked(&self.scenario.resolved_toml(), &self.marks))
    }

    fn summary(&self) -> &Summary {
        self.summary.get_or_init(|| {
            twinlayer::report::summarise(&self.scenario, self.resolved(), &self.out, &Engine::Sim, self.wall)
        })
    }
}

/// A run's record (`twinlayer.Result` wraps it).
#[pyclass(frozen, module = "twinlayer._native")]
pub struct Result {
    record: Record,
}

impl Result {
    fn rows(&self) -> &[Row] {
        match &self.record {
            Record::Sim(sim) => &sim.out.rows,
            Record::Folder { rows, .. } => rows,
        }
    }

    fn event_list(&self) -> &[Event] {
        match &self.record {
            Record::Sim(sim) => &sim.out.events,
            Record::Folder { events, .. } => events,
        }
    }
}

/// The trajectory's columns, in `trajectory.csv`'s order: name, numpy dtype.
const COLUMNS: [(&str, &str); 15] = [
    ("k", "<i8"),
    ("id", "<i8"),
    ("y0", "<f8"),
    ("dos", "|b1"),
    ("yt", "<f8"),
    ("ut", "<f8"),
    ("Phit", "<f8"),
    ("y", "<f8"),
    ("u", "<f8"),
    ("ubar", "<f8"),
    ("phi", "<f8"),
    ("dchi_hat", "<f8"),
    ("chi", "<f8"),
    ("et", "<f8"),
    ("e", "<f8"),
];

/// Column `c` of `rows` as bytes of its dtype (absent twin values NaN).
fn column(rows: &[Row], c: usize) -> Vec<u8> {
    let twin = |r: &Row, f: fn(&twinlayer_core::record::TwinColumns) -> f64| r.twin.as_ref().map_or(f64::NAN, f);
    let float = |f: &dyn Fn(&Row) -> f64| rows.iter().flat_map(|r| f(r).to_le_bytes()).collect();
    match c {
        0 => rows.iter().flat_map(|r| (r.k as i64).to_le_bytes()).collect(),
        1 => rows.iter().flat_map(|r| i64::from(r.id).to_le_bytes()).collect(),
        2 => float(&|r| r.y0),
        3 => rows.iter().map(|r| u8::from(r.dos)).collect(),
        4 => float(&|r| twin(r, |t| t.yt)),
        5 => float(&|r| twin(r, |t| t.ut)),
        6 => float(&|r| twin(r, |t| t.phit)),
        7 => float(&|r| r.y),
        8 => float(&|r| r.u),
        9 => float(&|r| r.ubar),
        10 => float(&|r| r.phi),
        11 => float(&|r| r.dchi_hat),
        12 => float(&|r| r.chi),
        13 => float(&|r| r.et().unwrap_or(f64::NAN)),
        _ => float(&|r| r.e()),
    }
}

#[pymethods]
impl Result {
    /// The trajectory as `(name, bytes, dtype)` per column, in
    /// `trajectory.csv`'s order (absent twin values NaN).
    fn columns<'py>(&self, py: Python<'py>) -> Vec<(&'static str, Bound<'py, PyBytes>, &'static str)> {
        let rows = self.rows();
        COLUMNS
            .iter()
            .enumerate()
            .map(|(c, (name, dtype))| (*name, PyBytes::new(py, &column(rows, c)), *dtype))
            .collect()
    }

    /// The events, one JSON object per line (`events.jsonl`).
    fn events_jsonl(&self) -> PyResult<String> {
        let mut out = String::new();
        for e in self.event_list() {
            out.push_str(&serde_json::to_string(e).map_err(|e| TwinlayerError::new_err(e.to_string()))?);
            out.push('\n');
        }
        Ok(out)
    }

    /// `summary.json` (None for a folder that has none yet).
    fn summary_json(&self) -> Option<String> {
        match &self.record {
            Record::Sim(sim) => Some(sim.summary().to_json()),
            Record::Folder { summary, .. } => summary.clone(),
        }
    }

    /// The resolved scenario (`scenario.toml`).
    fn scenario_toml(&self) -> String {
        match &self.record {
            Record::Sim(sim) => sim.resolved().to_owned(),
            Record::Folder { scenario_toml, .. } => scenario_toml.clone(),
        }
    }

    /// Why the simulation broke down, if it did (the steps before it are kept).
    fn breakdown(&self) -> Option<String> {
        match &self.record {
            Record::Sim(sim) => sim.out.breakdown.as_ref().map(ToString::to_string),
            Record::Folder { .. } => None,
        }
    }

    /// The folder it was read from (None for a simulation).
    fn folder(&self) -> Option<PathBuf> {
        match &self.record {
            Record::Folder { path, .. } => Some(path.clone()),
            Record::Sim(_) => None,
        }
    }

    /// Whether the folder it was read from is marked INCOMPLETE (a run
    /// still going, or killed).
    fn incomplete(&self) -> bool {
        matches!(self.record, Record::Folder { incomplete: true, .. })
    }

    /// The figures as SVG texts, `(name, text)` (`fig-tl`, …): for a
    /// simulation drawn into `scratch` (a folder the caller removes), for a
    /// run folder read from it (drawn there into `scratch` when it has none).
    fn svg_figures(&self, py: Python<'_>, scratch: PathBuf) -> PyResult<Vec<(String, String)>> {
        py.detach(|| -> anyhow::Result<Vec<(String, String)>> {
            let drawn_in = |dir: &Path, transient: u64| -> anyhow::Result<Vec<PathBuf>> {
                let folder = Folder::open(dir)?;
                let opts = figures::Options { formats: vec!["svg"], ..Default::default() };
                Ok(figures::draw(&folder, self.rows(), self.event_list(), transient, &opts)?)
            };
            let files = match &self.record {
                Record::Sim(sim) => drawn_in(&scratch, sim.scenario.transient)?,
                Record::Folder { path, scenario_toml, .. } => {
                    let mut have: Vec<PathBuf> = std::fs::read_dir(path)?
                        .filter_map(|e| e.ok().map(|e| e.path()))
                        .filter(|p| {
                            let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                            name.starts_with("fig-") && name.ends_with(".svg")
                        })
                        .collect();
                    have.sort();
                    if have.is_empty() {
                        // The transient the run had, when its scenario loads (a
                        // Python plant's does not: then the whole record).
                        let transient =
                            twinlayer_core::scenario::load("scenario.toml", scenario_toml, &Default::default())
                                .map_or(0, |s| s.transient);
                        have = drawn_in(&scratch, transient)?;
                    }
                    have
                }
            };
            files
                .iter()
                .filter(|p| p.extension().is_some_and(|e| e == "svg"))
                .map(|p| {
                    let name = p.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                    Ok((name, std::fs::read_to_string(p)?))
                })
                .collect()
        })
        .map_err(|e| to_py(&e))
    }

    /// Writes the run folder `sim` writes — scenario.toml, trajectory.csv,
    /// events.jsonl, summary.json and .md, and with `figures` the figures —
    /// into `folder` (refused when it holds a record, unless `force`);
    /// returns its path.
    #[pyo3(signature = (folder, force = false, figures = true, size = None, font_size = None, dpi = None, line_width = None, legend = None))]
    #[allow(clippy::too_many_arguments)]
    fn save(
        &self,
        py: Python<'_>,
        folder: PathBuf,
        force: bool,
        figures: bool,
        size: Option<(f64, f64)>,
        font_size: Option<f64>,
        dpi: Option<f64>,
        line_width: Option<f64>,
        legend: Option<String>,
    ) -> PyResult<PathBuf> {
        let Record::Sim(sim) = &self.record else {
            let from = self.folder().unwrap_or_default();
            return Err(TwinlayerError::new_err(format!(
                "this record was read from {}: it is saved there already (copy the folder to keep it elsewhere)",
                from.display()
            )));
        };
        let args = twinlayer::cli::FigureArgs {
            size,
            dpi,
            font_size,
            line_width,
            legend: legend.unwrap_or_else(|| "auto".into()),
        };
        let style = args.checked_style().map_err(|e| ScenarioError::new_err(e.to_string()))?;
        if figures {
            // Refused before anything is written, as `sim` refuses before it runs.
            let ids = sim.scenario.topology.ids();
            twinlayer_report::figures::preview(&style, sim.scenario.steps, ids, sim.scenario.twin_layer)
                .map_err(|e| ScenarioError::new_err(format!("{:#}", anyhow::Error::from(e))))?;
        }
        py.detach(|| {
            let dir = twinlayer::report::output_folder(Some(&folder), "runs", &sim.scenario.name, force)?;
            dir.write(files::SCENARIO, sim.resolved().as_bytes())?;
            let style = figures.then_some(style);
            twinlayer::report::write_record(&sim.scenario, &dir, &sim.out, sim.summary(), style.as_ref())?;
            Ok(dir.path().to_owned())
        })
        .map_err(|e: anyhow::Error| to_py(&e))
    }
}

/// Simulates `scenario` in this process, with Python's own models and laws
/// in place of the scenario's: `plants` and `twins` as (follower id,
/// f(y, u, k)), `laws` as (layer "twin" or "agent", follower id,
/// f(err, err1, y, u, phi, k)) where the scenario gives that follower and
/// layer an `expr` law (the Python side sets one), whose memory and
/// refusals the callable's law then has.
#[pyfunction]
#[pyo3(signature = (scenario, plants = Vec::new(), twins = Vec::new(), laws = Vec::new()))]
pub fn simulate(
    py: Python<'_>,
    scenario: &Scenario,
    plants: Vec<(u32, Py<PyAny>)>,
    twins: Vec<(u32, Py<PyAny>)>,
    laws: Vec<(String, u32, Py<PyAny>)>,
) -> PyResult<Result> {
    let raised = Raised::default();
    let mut s = scenario.inner.clone();
    // What the resolved scenario says instead of the models and laws replaced.
    let mut marks: Vec<(u32, &'static str, String)> = Vec::new();
    let index = |s: &twinlayer_core::scenario::Scenario, id: u32, what: &str| {
        s.followers.iter().position(|f| f.id == id).ok_or_else(|| {
            let ids: Vec<String> = s.followers.iter().map(|f| f.id.to_string()).collect();
            ScenarioError::new_err(format!("{what}: no follower {id} (the followers are {})", ids.join(", ")))
        })
    };
    for (id, f) in plants {
        let i = index(&s, id, "plants")?;
        marks.push((id, "plant", name_of(py, &f)));
        s.followers[i].plant = external(name_of(py, &f), MODEL_VARS, f, &raised);
    }
    for (id, f) in twins {
        let i = index(&s, id, "twins")?;
        if s.followers[i].twin.is_none() {
            return Err(ScenarioError::new_err(format!("twins: follower {id} has no twin (the twin layer is off)")));
        }
        marks.push((id, "twin", name_of(py, &f)));
        s.followers[i].twin = Some(external(name_of(py, &f), MODEL_VARS, f, &raised));
    }
    for (layer, id, f) in laws {
        let i = index(&s, id, "controllers")?;
        let name = name_of(py, &f);
        let law = match layer.as_str() {
            "twin" => &mut s.followers[i].twin_law,
            "agent" => &mut s.followers[i].agent_law,
            other => return Err(ScenarioError::new_err(format!("controllers: no layer `{other}` (twin or agent)"))),
        };
        if !matches!(law, Law::Expr(_)) {
            return Err(ScenarioError::new_err(format!(
                "controllers: follower {id}'s {layer} law is `{}`, not the `expr` a Python law takes the place of",
                law.name()
            )));
        }
        marks.push((id, if layer == "twin" { "twin_control" } else { "agent_control" }, name.clone()));
        *law = Law::Expr(external(name, &EXPR_VARS, f, &raised));
    }
    let (out, wall) = py.detach(|| {
        let started = Instant::now();
        let out = sim::simulate(&s);
        (out, started.elapsed().as_secs_f64())
    });
    if let Some(e) = raised.take() {
        return Err(e);
    }
    let simulated = Simulated { scenario: s, marks, out, wall, resolved: OnceLock::new(), summary: OnceLock::new() };
    Ok(Result { record: Record::Sim(Box::new(simulated)) })
}

/// `resolved` with each (follower, field, name) of `marks` written in:
/// `plant = "python:f"`, or an `expr` law's `u = "python:f"`. The record
/// then says what ran; such a file does not load again without Python.
fn marked(resolved: &str, marks: &[(u32, &'static str, String)]) -> String {
    if marks.is_empty() {
        return resolved.to_owned();
    }
    let Ok(mut doc) = resolved.parse::<toml::Table>() else { return resolved.to_owned() };
    if let Some(toml::Value::Array(followers)) = doc.get_mut("follower") {
        for (id, field, name) in marks {
            let follower = followers
                .iter_mut()
                .filter_map(toml::Value::as_table_mut)
                .find(|t| t.get("id").and_then(toml::Value::as_integer) == Some(i64::from(*id)));
            let Some(follower) = follower else { continue };
            let name = toml::Value::String(name.clone());
            match *field {
                "plant" | "twin" => {
                    follower.insert((*field).to_owned(), name);
                }
                law => {
                    let expr = follower
                        .get_mut(law)
                        .and_then(toml::Value::as_table_mut)
                        .and_then(|t| t.get_mut("expr"))
                        .and_then(toml::Value::as_table_mut);
                    if let Some(expr) = expr {
                        expr.insert("u".to_owned(), name);
                    }
                }
            }
        }
    }
    toml::to_string(&doc).unwrap_or_else(|_| resolved.to_owned())
}

/// The record in run folder `path` — finished, still being written, or
/// left by a killed run (its whole lines).
#[pyfunction]
pub fn open_folder(py: Python<'_>, path: PathBuf) -> PyResult<Result> {
    py.detach(|| read_folder(&path)).map_err(|e| to_py(&e))
}

fn read_folder(path: &Path) -> anyhow::Result<Result> {
    let scenario_toml = read_saved_file(path, files::SCENARIO)?;
    let rows = Saved::rows(path)?;
    let events = Saved::events(path)?;
    let summary = std::fs::read_to_string(path.join(files::SUMMARY)).ok();
    let incomplete = path.join(files::INCOMPLETE).exists();
    Ok(Result { record: Record::Folder { path: path.to_owned(), rows, events, scenario_toml, summary, incomplete } })
}
