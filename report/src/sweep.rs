//! A sweep's files: `sweep.csv` (tidy, one row per point and seed) and
//! `sweep.md` (per point statistics over seeds, the best point).

use std::fmt::Write as _;

use twinlayer_core::breakdown::{Cause, Layer};
use twinlayer_core::detect::DetectionReport;
use twinlayer_core::sweep::{Axis, Outcome, Stats};

/// One simulated point: its grid index, its values (one per axis), its
/// seed, and what it gave.
#[derive(Debug, Clone)]
pub struct Done {
    /// The point's index in the grid.
    pub point: usize,
    /// One value per axis.
    pub values: Vec<String>,
    /// The seed.
    pub seed: u64,
    /// The result.
    pub outcome: Outcome,
}

/// A CSV field, quoted when it must be.
pub(crate) fn field(text: &str) -> String {
    if text.contains([',', '"', '\n']) { format!("\"{}\"", text.replace('"', "\"\"")) } else { text.to_owned() }
}

/// The theorem conditions of the sweep, in the order first met: (source, condition).
pub fn conditions(done: &[Done]) -> Vec<(String, String)> {
    let mut all: Vec<(String, String)> = Vec::new();
    for d in done {
        for c in &d.outcome.conditions {
            if !all.iter().any(|(s, _)| *s == c.source) {
                all.push((c.source.clone(), c.condition.clone()));
            }
        }
    }
    all
}

/// The conditions that fail at every run of the sweep, as (source,
/// condition): they tell nothing about where in the grid a bound holds, so
/// the best point and the heat maps' lines leave them out, and say so.
pub fn failing_everywhere(done: &[Done]) -> Vec<(String, String)> {
    conditions(done)
        .into_iter()
        .filter(|(source, _)| {
            !done.is_empty()
                && done
                    .iter()
                    .all(|d| d.outcome.conditions.iter().any(|c| c.source == *source && c.holds == Some(false)))
        })
        .collect()
}

/// Whether the conditions of run `d` hold — those of `layer` only, when
/// given — leaving out those named in `except`.
pub fn holds_except(d: &Done, layer: Option<Layer>, except: &[(String, String)]) -> bool {
    d.outcome
        .conditions
        .iter()
        .filter(|c| layer.is_none_or(|l| c.layer == l))
        .filter(|c| !except.iter().any(|(s, _)| *s == c.source))
        .all(|c| c.holds != Some(false))
}

/// How the detectors did at one run, in the numbers a detection curve needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Detected {
    /// Attack windows in which an alarm was raised.
    pub detected: u64,
    /// Attack windows without one.
    pub missed: u64,
    /// Alarms outside every window (and its linger).
    pub false_alarms: u64,
    /// Alarms raised in all.
    pub alarms: u64,
    /// The first detected window's delay, in steps.
    pub first_delay: Option<u64>,
}

impl Detected {
    /// The numbers of `report`.
    pub fn of(report: &DetectionReport) -> Self {
        Self {
            detected: report.attacks.len() as u64 - report.missed,
            missed: report.missed,
            false_alarms: report.false_alarms,
            alarms: report.alarms,
            first_delay: report.first_delay(),
        }
    }
}

/// The detection columns of `sweep.csv`, present when some run had detectors.
const DETECTION_COLUMNS: [&str; 5] = ["detected", "missed", "false_alarms", "alarms", "first_delay"];

/// A number for a CSV cell (empty when there is none), in shortest round-trip form.
pub(crate) fn number(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v}"))
}

/// The version of `sweep.csv`'s and `sweep-summary.csv`'s columns (the
/// README's "Sweep tables"): 2 has short stable condition names, the
/// breakdown as fields and no bound for a run that broke down.
pub const SCHEMA: u32 = 2;

/// The theorem conditions' columns, in order: (short name, whether it has
/// a value column besides its `_holds`).
const CONDITION_COLUMNS: [(&str, bool); 6] =
    [("t1a", true), ("t1b", true), ("eq16", false), ("t2c", true), ("r6", true), ("compensator", true)];

/// A layer as a column says it.
fn layer_name(l: Layer) -> &'static str {
    match l {
        Layer::Leader => "leader",
        Layer::Tl => "tl",
        Layer::Cpl => "cpl",
        Layer::Attack => "attack",
    }
}

/// The followers of the sweep's runs, in id order.
fn followers(done: &[Done]) -> Vec<twinlayer_core::topology::FollowerId> {
    let mut ids: Vec<_> = done.iter().flat_map(|d| d.outcome.per_follower.iter().map(|f| f.0)).collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

/// `sweep.csv` (schema [`SCHEMA`]): one row per point and seed, in grid
/// order then seed order.
pub fn csv(axes: &[Axis], done: &[Done]) -> String {
    let ids = followers(done);
    let mut out = String::new();
    let mut head: Vec<String> = axes.iter().map(|a| field(&a.path)).collect();
    head.extend(
        [
            "seed",
            "tl_bound",
            "cpl_bound",
            "tl_worst_follower",
            "cpl_worst_follower",
            "tl_rms",
            "cpl_rms",
            "dos_share",
            "dchi_error_rms",
            "dchi_error_max",
            "assumption_violations",
            "last_step",
            "breakdown_step",
            "breakdown_layer",
            "breakdown_follower",
            "breakdown_cause",
            "breakdown_quantity",
        ]
        .map(String::from),
    );
    for (id, valued) in CONDITION_COLUMNS {
        if valued {
            head.push(id.into());
        }
        head.push(format!("{id}_holds"));
    }
    head.push("conditions_hold".into());
    for id in &ids {
        head.push(format!("tl_bound_{id}"));
        head.push(format!("cpl_bound_{id}"));
    }
    let detectors = done.iter().any(|d| d.outcome.detection.is_some());
    if detectors {
        head.extend(DETECTION_COLUMNS.map(String::from));
    }
    let _ = writeln!(out, "{}", head.join(","));
    let opt = |v: Option<u64>| v.map_or(String::new(), |v| v.to_string());
    for d in done {
        let o = &d.outcome;
        let mut row: Vec<String> = d.values.iter().map(|v| field(v)).collect();
        row.push(d.seed.to_string());
        row.push(number(o.tl_bound));
        row.push(number(o.cpl_bound));
        row.push(opt(o.worst.0.map(u64::from)));
        row.push(opt(o.worst.1.map(u64::from)));
        row.push(number(o.tl_rms));
        row.push(format!("{}", o.cpl_rms));
        row.push(format!("{}", o.dos_share));
        row.push(number(o.dchi_error.map(|e| e.0)));
        row.push(number(o.dchi_error.map(|e| e.1)));
        row.push(o.assumption_violations.iter().map(|v| v.1).sum::<u64>().to_string());
        row.push(o.last_step.to_string());
        match &o.breakdown {
            Some(b) => {
                let (cause, quantity) = match &b.cause {
                    Cause::NonFinite { quantity } => ("non-finite", quantity.as_str()),
                    Cause::Divergence { quantity, .. } => ("divergence", quantity.as_str()),
                    Cause::Denominator { model, .. } => ("denominator", model.as_str()),
                };
                row.extend([
                    b.step.to_string(),
                    layer_name(b.layer).into(),
                    opt(b.follower.map(u64::from)),
                    cause.into(),
                    field(quantity),
                ]);
            }
            None => row.extend((0..5).map(|_| String::new())),
        }
        for (id, valued) in CONDITION_COLUMNS {
            let c = o.conditions.iter().find(|c| c.id == id);
            if valued {
                row.push(number(c.and_then(|c| c.value)));
            }
            row.push(c.and_then(|c| c.holds).map_or(String::new(), |h| h.to_string()));
        }
        row.push(o.conditions_hold().to_string());
        for id in &ids {
            let f = o.per_follower.iter().find(|f| f.0 == *id);
            row.push(number(f.and_then(|f| f.1)));
            row.push(number(f.and_then(|f| f.2)));
        }
        if detectors {
            match o.detection.as_ref().map(Detected::of) {
                Some(d) => row.extend([
                    d.detected.to_string(),
                    d.missed.to_string(),
                    d.false_alarms.to_string(),
                    d.alarms.to_string(),
                    d.first_delay.map_or(String::new(), |k| k.to_string()),
                ]),
                None => row.extend(DETECTION_COLUMNS.map(|_| String::new())),
            }
        }
        let _ = writeln!(out, "{}", row.join(","));
    }
    out
}

/// `sweep-summary.csv` (schema [`SCHEMA`]): one row per point, its
/// statistics over seeds — those `sweep.md` prints, unrounded.
pub fn summary_csv(axes: &[Axis], done: &[Done]) -> String {
    let points = per_point(done);
    let mut out = String::new();
    let mut head: Vec<String> = axes.iter().map(|a| field(&a.path)).collect();
    head.extend(["runs", "breakdowns"].map(String::from));
    for layer in ["tl", "cpl"] {
        for s in ["mean", "std", "ci95_low", "ci95_high", "min", "max"] {
            head.push(format!("{layer}_{s}"));
        }
    }
    head.extend(["assumption_violations", "conditions_hold", "telling_conditions_hold"].map(String::from));
    let _ = writeln!(out, "{}", head.join(","));
    for p in &points {
        let mut row: Vec<String> = p.values.iter().map(|v| field(v)).collect();
        row.push(p.runs.to_string());
        row.push(p.breakdowns.to_string());
        for s in [p.tl, p.cpl] {
            let cells = match s {
                Some(s) => [s.mean, s.std, s.ci95.0, s.ci95.1, s.min, s.max].map(|v| format!("{v}")),
                None => std::array::from_fn(|_| String::new()),
            };
            row.extend(cells);
        }
        row.push(p.assumption_violations.iter().map(|v| v.1).sum::<u64>().to_string());
        row.push(p.conditions_hold.to_string());
        row.push(p.telling_conditions_hold.to_string());
        let _ = writeln!(out, "{}", row.join(","));
    }
    out
}

/// A point's numbers over its seeds.
#[derive(Debug, Clone)]
pub struct PointStats {
    /// The point's index in the grid.
    pub point: usize,
    /// One value per axis.
    pub values: Vec<String>,
    /// Seeds simulated.
    pub runs: usize,
    /// Of which broke down.
    pub breakdowns: usize,
    /// TL bound over the seeds that reached the transient.
    pub tl: Option<Stats>,
    /// CPL bound likewise.
    pub cpl: Option<Stats>,
    /// Every condition held at every seed.
    pub conditions_hold: bool,
    /// Every condition that holds somewhere in the sweep held at every
    /// seed here (those failing everywhere left out).
    pub telling_conditions_hold: bool,
    /// The TL and CPL bounds at each seed that reached the transient.
    pub tl_values: Vec<f64>,
    /// The CPL bounds.
    pub cpl_values: Vec<f64>,
    /// How the detectors did at each seed that had them.
    pub detection: Vec<Detected>,
    /// Assumption warnings over its seeds, per assumption: (number, how many).
    pub assumption_violations: Vec<(u8, u64)>,
}

/// Groups `done` (in grid order) by point.
pub fn per_point(done: &[Done]) -> Vec<PointStats> {
    let everywhere = failing_everywhere(done);
    let mut out: Vec<PointStats> = Vec::new();
    for d in done {
        if out.last().is_none_or(|p| p.point != d.point) {
            out.push(PointStats {
                point: d.point,
                values: d.values.clone(),
                runs: 0,
                breakdowns: 0,
                tl: None,
                cpl: None,
                conditions_hold: true,
                telling_conditions_hold: true,
                tl_values: Vec::new(),
                cpl_values: Vec::new(),
                detection: Vec::new(),
                assumption_violations: Vec::new(),
            });
        }
        let p = out.last_mut().expect("just pushed");
        p.runs += 1;
        p.breakdowns += usize::from(d.outcome.breakdown.is_some());
        p.conditions_hold &= d.outcome.conditions_hold();
        p.telling_conditions_hold &= holds_except(d, None, &everywhere);
        p.detection.extend(d.outcome.detection.as_ref().map(Detected::of));
        for &(a, n) in &d.outcome.assumption_violations {
            match p.assumption_violations.iter_mut().find(|v| v.0 == a) {
                Some(v) => v.1 += n,
                None => p.assumption_violations.push((a, n)),
            }
        }
        p.assumption_violations.sort_unstable();
        if d.outcome.breakdown.is_none() {
            p.tl_values.extend(d.outcome.tl_bound);
            p.cpl_values.extend(d.outcome.cpl_bound);
        }
    }
    for p in &mut out {
        p.tl = Stats::of(&p.tl_values);
        p.cpl = Stats::of(&p.cpl_values);
    }
    out
}

/// The point with the least mean CPL bound among those where every
/// theorem condition holds (but those failing at every point) and no seed
/// broke down.
pub fn best(points: &[PointStats]) -> Option<&PointStats> {
    points
        .iter()
        .filter(|p| p.telling_conditions_hold && p.breakdowns == 0 && p.cpl.is_some())
        .min_by(|a, b| a.cpl.map(|s| s.mean).partial_cmp(&b.cpl.map(|s| s.mean)).expect("bounds are finite"))
}

/// What `sweep.md` says besides the numbers.
pub struct About<'a> {
    /// The scenario's name.
    pub scenario: &'a str,
    /// The command line.
    pub command: &'a str,
    /// The seeds.
    pub seeds: &'a [u64],
    /// Steps and transient of the base scenario.
    pub steps: u64,
    /// First step after the transient.
    pub transient: u64,
    /// Jobs, wall seconds, and whether it was cut short.
    pub jobs: usize,
    /// Wall time.
    pub seconds: f64,
    /// Runs planned (points × seeds).
    pub planned: usize,
    /// The bounds the scenario's source claims.
    pub claimed: (Option<f64>, Option<f64>),
}

fn stat_cells(s: Option<Stats>, seeds: usize) -> String {
    match s {
        None => if seeds > 1 { "– | – | – | – | –" } else { "–" }.to_owned(),
        Some(s) if seeds > 1 => {
            format!("{:.4} | {:.4} | [{:.4}, {:.4}] | {:.4} | {:.4}", s.mean, s.std, s.ci95.0, s.ci95.1, s.min, s.max)
        }
        Some(s) => format!("{:.4}", s.mean),
    }
}

/// A point's assumption warnings: "A6: 12, A4: 1", or "–".
fn warnings_cell(v: &[(u8, u64)]) -> String {
    if v.is_empty() {
        return "–".into();
    }
    v.iter().map(|(a, n)| format!("A{a}: {n}")).collect::<Vec<_>>().join(", ")
}

/// The mean of `values` for a table cell: as is for one run, two decimals
/// over several, `–` for none.
fn mean_cell(values: &[u64]) -> String {
    match values {
        [] => "–".to_owned(),
        [one] => one.to_string(),
        _ => format!("{:.2}", values.iter().sum::<u64>() as f64 / values.len() as f64),
    }
}

/// A point's detection cells: detected, missed, false alarms, alarms (means
/// over its seeds) and the first delay (mean over the seeds that detected,
/// with how many did when not all).
fn detection_cells(d: &[Detected]) -> [String; 5] {
    let of = |f: fn(&Detected) -> u64| mean_cell(&d.iter().map(f).collect::<Vec<_>>());
    let delays: Vec<u64> = d.iter().filter_map(|x| x.first_delay).collect();
    let delay = match (delays.len(), d.len()) {
        (0, _) => "–".to_owned(),
        (n, all) if n == all => mean_cell(&delays),
        (n, all) => format!("{} ({n} of {all} seeds)", mean_cell(&delays)),
    };
    [of(|x| x.detected), of(|x| x.missed), of(|x| x.false_alarms), of(|x| x.alarms), delay]
}

/// `sweep.md`.
pub fn markdown(about: &About<'_>, axes: &[Axis], done: &[Done]) -> String {
    let points = per_point(done);
    let mut o = String::new();
    let n_points = axes.iter().map(|a| a.values.len()).product::<usize>();
    let _ = writeln!(o, "# Sweep of {}\n", about.scenario);
    let _ = writeln!(o, "`{}`\n", about.command);
    let seeds = match about.seeds {
        [one] => format!("seed {one}"),
        s => format!("{} seeds ({} … {})", s.len(), s[0], s[s.len() - 1]),
    };
    // Steps and transient as the base scenario has them, unless varied.
    let varied = |path: &str| axes.iter().any(|a| a.path == path);
    let steps = if varied("steps") { "steps as varied".to_owned() } else { format!("{} steps each", about.steps) };
    let transient = if varied("metrics.transient") {
        "the transient as varied".to_owned()
    } else {
        format!("k = {}", about.transient)
    };
    let _ = writeln!(
        o,
        "{n_points} points × {seeds}: {} of {} runs in {:.2} s with {} jobs ({:.1} runs/s); {steps}, bounds after {transient}.{}\n",
        done.len(),
        about.planned,
        about.seconds,
        about.jobs,
        done.len() as f64 / about.seconds.max(1e-9),
        if done.len() < about.planned { " **Interrupted**: the runs done are kept." } else { "" }
    );
    for a in axes {
        let _ = writeln!(o, "- `{}`: {}", a.path, a.values.join(", "));
    }
    let (tl, cpl) = about.claimed;
    if tl.is_some() || cpl.is_some() {
        let show = |v: Option<f64>| v.map_or("–".to_owned(), |v| v.to_string());
        let _ = writeln!(o, "- claimed by the scenario's source: TL {}, CPL {}", show(tl), show(cpl));
    }
    let conds = conditions(done);
    let everywhere = failing_everywhere(done);
    let _ = writeln!(o, "\n## Best point where every theorem condition holds\n");
    if !everywhere.is_empty() {
        let named: Vec<String> = everywhere.iter().map(|(s, c)| format!("{s} ({c})")).collect();
        let _ = writeln!(
            o,
            "{} {} at every point, so {} left out here: the best point is where every other condition holds.\n",
            named.join("; "),
            if named.len() == 1 { "fails" } else { "fail" },
            if named.len() == 1 { "it is" } else { "they are" },
        );
    }
    match best(&points) {
        Some(b) => {
            let at: Vec<String> = axes.iter().zip(&b.values).map(|(a, v)| format!("`{}` = {v}", a.path)).collect();
            let _ = writeln!(
                o,
                "{}: CPL bound {:.4}, TL bound {}.",
                at.join(", "),
                b.cpl.map_or(f64::NAN, |s| s.mean),
                b.tl.map_or("–".to_owned(), |s| format!("{:.4}", s.mean))
            );
        }
        None => {
            let _ = writeln!(o, "None: at every point some condition fails, or a run broke down.");
        }
    }
    let _ = writeln!(o, "\nThe conditions (`twinlayer check`):\n");
    for (source, condition) in &conds {
        let _ = writeln!(o, "- {source}: {condition}");
    }
    let _ = writeln!(o, "\n## Per point\n");
    let multi = about.seeds.len() > 1;
    let stat_head = |layer: &str| {
        if multi { format!("{layer} mean | std | 95 % CI | min | max") } else { format!("{layer} bound") }
    };
    let mut head: Vec<String> = axes.iter().map(|a| format!("`{}`", a.path)).collect();
    head.extend([
        stat_head("TL"),
        stat_head("CPL"),
        "breakdowns".into(),
        "conditions hold".into(),
        "assumption warnings".into(),
    ]);
    let detectors = points.iter().any(|p| !p.detection.is_empty());
    if detectors {
        let mean = if multi { " (mean)" } else { "" };
        head.extend(
            ["windows detected", "missed", "false alarms", "alarms", "first delay"].map(|h| format!("{h}{mean}")),
        );
    }
    let cols = head.iter().map(|h| h.matches(" | ").count() + 1).sum::<usize>();
    let _ = writeln!(o, "| {} |", head.join(" | "));
    let _ = writeln!(o, "|{}", "---|".repeat(cols));
    for p in &points {
        let mut row: Vec<String> = p.values.clone();
        row.push(stat_cells(p.tl, about.seeds.len()));
        row.push(stat_cells(p.cpl, about.seeds.len()));
        row.push(format!("{}/{}", p.breakdowns, p.runs));
        row.push(if p.conditions_hold { "yes" } else { "no" }.into());
        row.push(warnings_cell(&p.assumption_violations));
        if detectors {
            row.extend(detection_cells(&p.detection));
        }
        let _ = writeln!(o, "| {} |", row.join(" | "));
    }
    let warned: Vec<&PointStats> = points.iter().filter(|p| !p.assumption_violations.is_empty()).collect();
    if !warned.is_empty() {
        let _ = writeln!(
            o,
            "\nAssumption warnings (the `WARN`s `sim` would print, over all seeds; \"A6: 3\" is Assumption 6 three times): {} of {} points warned.",
            warned.len(),
            points.len()
        );
    }
    let _ = writeln!(
        o,
        "\n`sweep.csv` (a row per run) and `sweep-summary.csv` (a row per point, this table unrounded) follow schema {SCHEMA} (README, \"Sweep tables\")."
    );
    if detectors {
        let _ = writeln!(
            o,
            "\nDetectors (`[detect]`): attack windows detected and missed, alarms outside every window \
             (false) and in all, and the first detected window's delay in steps, as in a run's summary."
        );
    }
    o
}
