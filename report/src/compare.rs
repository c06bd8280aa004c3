//! Several runs side by side: a table of their bounds (markdown and CSV)
//! and, per layer, one figure (SVG, PNG, PDF) of their errors overlaid — each run's worst
//! follower's |error| at every step, or chosen followers' errors.

use std::fmt::Write as _;
use std::path::PathBuf;

use plotters::prelude::*;
use twinlayer_core::metrics::{self, Metrics};
use twinlayer_core::record::Row;
use twinlayer_core::topology::FollowerId;

use crate::ReportError;
use crate::figures::{COLORS, FORMATS, Line, Panel, Record, RunFigure, SIZE_IN, Whose};
use crate::folder::Folder;
use crate::page::Style;
use crate::render::save_all;

/// One run to compare.
pub struct Entry {
    /// Its label in the table and legends.
    pub label: String,
    /// Its folder, as given.
    pub folder: PathBuf,
    /// Its scenario's name.
    pub scenario: String,
    /// The first step after its transient.
    pub transient: u64,
    /// Its record.
    pub rows: Vec<Row>,
    /// Each follower's event-trigger threshold δ, where its twin has one.
    pub triggers: Vec<(FollowerId, f64)>,
}

/// The numbers of one run that the table shows.
struct Numbers {
    last_step: u64,
    tl_bound: Option<f64>,
    cpl_bound: Option<f64>,
    tl_rms: Option<f64>,
    cpl_rms: f64,
    /// Σ ũ² and Σ u² over k ≥ T and the followers, per follower.
    tl_effort: Option<f64>,
    cpl_effort: f64,
    /// The twins' outputs sent over the run (event-triggered or not).
    tl_sent: Option<u64>,
}

impl Entry {
    fn numbers(&self) -> Numbers {
        let m: Metrics = metrics::compute(&self.rows, self.transient);
        Numbers {
            last_step: m.last_step,
            tl_bound: m.tl.as_ref().and_then(|l| l.max_abs_after),
            cpl_bound: m.cpl.max_abs_after,
            tl_rms: m.tl.as_ref().map(|l| l.rms),
            cpl_rms: m.cpl.rms,
            tl_effort: m.tl.as_ref().map(|_| self.effort(|r| r.twin.as_ref().map_or(0.0, |t| t.ut))),
            cpl_effort: self.effort(|r| r.u),
            tl_sent: m.tl.as_ref().map(|_| {
                let trigger = |id| self.triggers.iter().find(|t| t.0 == id).map(|t| t.1);
                metrics::transmissions(&self.rows, trigger).iter().map(|t| t.sent).sum()
            }),
        }
    }

    /// Σ v² over the rows after the transient, divided by the number of
    /// followers (the control effort per follower).
    fn effort(&self, v: impl Fn(&Row) -> f64) -> f64 {
        let after = self.rows.iter().filter(|r| r.k >= self.transient);
        let followers = after.clone().map(|r| r.id).collect::<std::collections::BTreeSet<_>>().len().max(1);
        after.map(|r| v(r).powi(2)).sum::<f64>() / followers as f64
    }
}

fn cell(v: Option<f64>) -> String {
    v.map_or("–".to_owned(), |v| format!("{v:.4}"))
}

/// `compare.md`: the bounds side by side.
pub fn markdown(entries: &[Entry]) -> String {
    let mut o = String::from("# Comparison\n\n");
    let _ = writeln!(
        o,
        "| run | folder | scenario | steps | TL max k≥T | CPL max k≥T | TL RMS | CPL RMS | TL Σũ² | CPL Σu² | TL sent |"
    );
    let _ = writeln!(o, "|---|---|---|---|---|---|---|---|---|---|---|");
    for e in entries {
        let n = e.numbers();
        let _ = writeln!(
            o,
            "| {} | `{}` | {} | {} | {} | {} | {} | {:.4} | {} | {:.4} | {} |",
            e.label,
            e.folder.display(),
            e.scenario,
            n.last_step,
            cell(n.tl_bound),
            cell(n.cpl_bound),
            cell(n.tl_rms),
            n.cpl_rms,
            cell(n.tl_effort),
            n.cpl_effort,
            n.tl_sent.map_or("–".to_owned(), |v| v.to_string())
        );
    }
    let _ = writeln!(
        o,
        "\nT is each run's transient (its scenario's `metrics.transient`); RMS is over k ≥ T; Σũ² and Σu², the control effort, are over k ≥ T per follower; TL sent counts the twins' outputs sent over the whole run (each to every twin that hears its sender; fewer under event-triggered transmission)."
    );
    o
}

/// `compare.csv`: the same numbers, one row per run.
pub fn csv(entries: &[Entry]) -> String {
    use crate::sweep::{field, number};
    let mut o = String::from(
        "label,folder,scenario,last_step,transient,tl_bound,cpl_bound,tl_rms,cpl_rms,tl_effort,cpl_effort,tl_sent\n",
    );
    for e in entries {
        let n = e.numbers();
        let _ = writeln!(
            o,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            field(&e.label),
            field(&e.folder.display().to_string()),
            field(&e.scenario),
            n.last_step,
            e.transient,
            number(n.tl_bound),
            number(n.cpl_bound),
            number(n.tl_rms),
            n.cpl_rms,
            number(n.tl_effort),
            n.cpl_effort,
            n.tl_sent.map_or(String::new(), |v| v.to_string())
        );
    }
    o
}

/// One line of a figure.
struct Series {
    label: String,
    color: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
}

/// The lines of one layer: per run, max over followers of |error| at each
/// step, or each chosen follower's error.
fn series(entries: &[Entry], error: impl Fn(&Row) -> Option<f64>, followers: &[FollowerId]) -> Vec<Series> {
    let mut out = Vec::new();
    for (i, e) in entries.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        if followers.is_empty() {
            let mut worst: Vec<(f64, f64)> = Vec::new();
            for r in &e.rows {
                let Some(v) = error(r) else { continue };
                match worst.last_mut() {
                    Some(last) if last.0 == r.k as f64 => last.1 = last.1.max(v.abs()),
                    _ => worst.push((r.k as f64, v.abs())),
                }
            }
            if !worst.is_empty() {
                out.push(Series { label: e.label.clone(), color, dashed: false, points: worst });
            }
        } else {
            for (j, &id) in followers.iter().enumerate() {
                let points: Vec<(f64, f64)> =
                    e.rows.iter().filter(|r| r.id == id).filter_map(|r| error(r).map(|v| (r.k as f64, v))).collect();
                if !points.is_empty() {
                    out.push(Series {
                        label: format!("{}: follower {id}", e.label),
                        color,
                        dashed: j % 2 == 1,
                        points,
                    });
                }
            }
        }
    }
    out
}

/// Draws `compare-tl` (when some run has a twin layer) and `compare-cpl`
/// into `dir`, SVG and PNG; returns the files.
pub fn figures(
    dir: &Folder,
    entries: &[Entry],
    followers: &[FollowerId],
    style: &Style,
) -> Result<Vec<PathBuf>, ReportError> {
    let what = if followers.is_empty() { "worst follower's |error| at each step" } else { "errors" };
    let layers: [(&str, String, &str, Vec<Series>); 2] = [
        ("compare-tl", format!("Twin layer: {what}"), "|ẽ|", series(entries, Row::et, followers)),
        ("compare-cpl", format!("Cyber-physical layer: {what}"), "|e|", series(entries, |r| Some(r.e()), followers)),
    ];
    let mut written = Vec::new();
    for (stem, title, y, lines) in &layers {
        if lines.is_empty() {
            continue;
        }
        let mut ks: Vec<u64> = lines.iter().flat_map(|l| l.points.iter().map(|p| p.0 as u64)).collect();
        ks.sort_unstable();
        ks.dedup();
        let rec = Record::steps(ks);
        let panel = Panel {
            key: "error",
            title: title.clone(),
            y_label: (*y).to_owned(),
            lines: lines
                .iter()
                .map(|s| Line {
                    whose: Whose::Named(s.label.clone()),
                    color: s.color,
                    width: 1.0,
                    dashed: s.dashed,
                    points: s.points.clone(),
                })
                .collect(),
            envelope: None,
            band: None,
            alarms: Vec::new(),
        };
        let figure = RunFigure { rec: &rec, panels: std::slice::from_ref(&panel) };
        written.extend(save_all(dir, stem, style.inches(SIZE_IN), &FORMATS, style, &figure)?);
        let name = format!("{stem}.csv");
        dir.write(&name, crate::figures::data_csv(&rec, std::slice::from_ref(&panel)).as_bytes())?;
        written.push(dir.path().join(name));
    }
    Ok(written)
}
