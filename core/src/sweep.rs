//! Sweeps: one scenario over a grid of field values and seeds, each point
//! simulated in process and reduced to the numbers a paper reports (the
//! bounds after the transient, RMS, a breakdown, the theorem conditions,
//! and how the detectors did when the scenario has them).

use crate::check;
use crate::detect::{self, DetectionReport};
use crate::metrics;
use crate::scenario::Scenario;
use crate::sim;
use crate::topology::FollowerId;

/// One varied field and its values, as TOML texts (`0.6`, `true`, `"u"`).
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The field, as `--set` takes it.
    pub path: String,
    /// Its values, in order.
    pub values: Vec<String>,
}

/// Most points a sweep takes (grid points × seeds): past this a typo in a
/// range (a step of 0.0001) is likelier than an intent.
pub const MAX_RUNS: usize = 100_000;

/// Why a `--vary` text is not an axis.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AxisError {
    /// No `=` between a path and values.
    #[error("`{spec}` is not PATH=VALUES (e.g. `twin_control.gamma=0.2:1.0:0.1`)")]
    NotAssignment {
        /// The text given.
        spec: String,
    },
    /// Nothing before the `=`.
    #[error("`{spec}` has no PATH before `=`")]
    NoPath {
        /// The text given.
        spec: String,
    },
    /// The path is not a field path.
    #[error(transparent)]
    Path(#[from] crate::scenario::PathError),
    /// Nothing after the `=`.
    #[error("`{spec}` has no values")]
    NoValues {
        /// The text given.
        spec: String,
    },
    /// A range whose step is not positive or whose ends are not finite.
    #[error("range `{range}`: STEP must be positive and the ends finite")]
    RangeStep {
        /// The range, `START:END:STEP`.
        range: String,
    },
    /// A range that ends before it starts.
    #[error("range `{range}`: END is below START")]
    RangeReversed {
        /// The range, `START:END:STEP`.
        range: String,
    },
    /// A range of more values than a sweep takes.
    #[error("range `{range}` has {count:.0} values, more than the {MAX_RUNS} a sweep takes")]
    RangeTooLong {
        /// The range, `START:END:STEP`.
        range: String,
        /// How many values it has (NaN when they cannot be counted).
        count: f64,
    },
    /// A range whose step is too fine for its values to be told apart.
    #[error("range `{range}` gives {value} twice: its STEP is below what 12 digits tell apart")]
    RangeTooFine {
        /// The range, `START:END:STEP`.
        range: String,
        /// The value it gives twice.
        value: String,
    },
}

impl Axis {
    /// `PATH=VALUES`: a list `0.2,0.4,0.6` (TOML values, commas inside
    /// brackets or quotes kept), a range `START:END:STEP` (END included), or
    /// `true,false`.
    pub fn parse(spec: &str) -> Result<Self, AxisError> {
        let (path, values) = crate::scenario::split_assignment(spec)
            .ok_or_else(|| AxisError::NotAssignment { spec: spec.to_owned() })?;
        let path = path.trim();
        if path.is_empty() {
            return Err(AxisError::NoPath { spec: spec.to_owned() });
        }
        crate::scenario::check_path(path)?;
        let values = values.trim();
        let list = if is_range(values) { range(values)? } else { split_list(values) };
        if list.is_empty() {
            return Err(AxisError::NoValues { spec: spec.to_owned() });
        }
        Ok(Self { path: path.to_owned(), values: list })
    }
}

fn is_range(text: &str) -> bool {
    let parts: Vec<&str> = text.split(':').collect();
    parts.len() == 3 && parts.iter().all(|p| p.trim().parse::<f64>().is_ok())
}

/// `START:END:STEP`, END included; each value written with as many
/// decimals as the three have, so 0.2:1.0:0.1 gives 0.6 itself, not
/// 0.6000000000000001.
fn range(text: &str) -> Result<Vec<String>, AxisError> {
    let parts: Vec<&str> = text.split(':').map(str::trim).collect();
    let [start, end, step] = [parts[0], parts[1], parts[2]].map(|p| p.parse::<f64>().expect("checked"));
    if !(step.is_finite() && step > 0.0 && start.is_finite() && end.is_finite()) {
        return Err(AxisError::RangeStep { range: text.to_owned() });
    }
    if end < start {
        return Err(AxisError::RangeReversed { range: text.to_owned() });
    }
    let count = ((end - start) / step + 1e-9).floor() + 1.0;
    if count.is_nan() || count > MAX_RUNS as f64 {
        return Err(AxisError::RangeTooLong { range: text.to_owned(), count });
    }
    let n = count as usize;
    let integers = parts.iter().all(|p| p.parse::<i64>().is_ok());
    // Each value rounded to 12 significant digits and written in shortest
    // form: 0.2 + 4 × 0.1 is 0.6, and 1e-4 steps stay 1e-4 steps.
    let values: Vec<String> = (0..n)
        .map(|i| {
            let v = start + i as f64 * step;
            if integers {
                format!("{}", v.round() as i64)
            } else {
                let rounded: f64 = format!("{v:.11e}").parse().unwrap_or(v);
                let text = format!("{rounded}");
                if text.contains(['.', 'e', 'i', 'N']) { text } else { format!("{text}.0") }
            }
        })
        .collect();
    if let Some(w) = values.windows(2).find(|w| w[0] == w[1]) {
        return Err(AxisError::RangeTooFine { range: text.to_owned(), value: w[0].clone() });
    }
    Ok(values)
}

/// Splits at commas outside brackets and quotes.
fn split_list(text: &str) -> Vec<String> {
    let (mut out, mut cur, mut depth, mut quoted) = (Vec::new(), String::new(), 0usize, false);
    for c in text.chars() {
        match c {
            '"' => quoted = !quoted,
            '[' | '{' | '(' if !quoted => depth += 1,
            ']' | '}' | ')' if !quoted => depth = depth.saturating_sub(1),
            ',' if !quoted && depth == 0 => {
                out.push(std::mem::take(&mut cur).trim().to_owned());
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    out.push(cur.trim().to_owned());
    out.retain(|v| !v.is_empty());
    out
}

/// Why a `--seeds` text is not seeds.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SeedsError {
    /// Neither a range, a list nor one whole number.
    #[error("`{spec}` is not seeds: `A..B` (both included), a list `1,5,9`, or one seed")]
    NotSeeds {
        /// The text given.
        spec: String,
    },
    /// A range `A..B` with B below A.
    #[error("seeds `{spec}`: {to} is below {from}")]
    Reversed {
        /// The text given.
        spec: String,
        /// Its first seed A.
        from: u64,
        /// Its last seed B.
        to: u64,
    },
    /// A range of more seeds than a sweep takes.
    #[error("seeds `{spec}` are more than the {MAX_RUNS} a sweep takes")]
    TooMany {
        /// The text given.
        spec: String,
    },
}

/// `--seeds`: `A..B` (both included), a list `1,5,9`, or one seed.
pub fn parse_seeds(spec: &str) -> Result<Vec<u64>, SeedsError> {
    let bad = || SeedsError::NotSeeds { spec: spec.to_owned() };
    if let Some((a, b)) = spec.split_once("..") {
        let (a, b): (u64, u64) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
        if b < a {
            return Err(SeedsError::Reversed { spec: spec.to_owned(), from: a, to: b });
        }
        if b - a >= MAX_RUNS as u64 {
            return Err(SeedsError::TooMany { spec: spec.to_owned() });
        }
        return Ok((a..=b).collect());
    }
    spec.split(',').map(|s| s.trim().parse().map_err(|_| bad())).collect()
}

/// How many points the grid of `axes` has, if that fits in a usize.
pub fn grid_size(axes: &[Axis]) -> Option<usize> {
    axes.iter().try_fold(1usize, |n, a| n.checked_mul(a.values.len()))
}

/// Why axes cannot make a sweep together.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AxesError {
    /// Two `--vary` of one path.
    #[error("`{path}` is varied twice: give its values in one --vary")]
    VariedTwice {
        /// The path varied twice.
        path: String,
    },
    /// `--vary seed=…`, which `--seeds` does.
    #[error("the seed is varied by --seeds, not --vary (e.g. --seeds 1..32)")]
    Seed,
    /// `--vary steps=…` beside `--steps`.
    #[error("`steps` is varied and set by --steps at once: drop one")]
    StepsSetTwice,
}

/// Refuses axes that cannot make a sweep: a path varied twice, `seed`
/// (that is `--seeds`), or `steps` beside `--steps`.
pub fn check_axes(axes: &[Axis], steps_set: bool) -> Result<(), AxesError> {
    for (i, a) in axes.iter().enumerate() {
        if axes[..i].iter().any(|b| b.path == a.path) {
            return Err(AxesError::VariedTwice { path: a.path.clone() });
        }
        if a.path == "seed" {
            return Err(AxesError::Seed);
        }
        if a.path == "steps" && steps_set {
            return Err(AxesError::StepsSetTwice);
        }
    }
    Ok(())
}

/// The points of the Cartesian grid of `axes` (the first axis varies
/// slowest): one value per axis.
pub fn grid(axes: &[Axis]) -> Vec<Vec<String>> {
    let mut points = vec![Vec::new()];
    for axis in axes {
        points = points
            .into_iter()
            .flat_map(|p| {
                axis.values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push(v.clone());
                    q
                })
            })
            .collect();
    }
    points
}

/// A theorem condition at a point: its name, value, and whether it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionAt {
    /// Where it comes from (`Theorem 1 (a)`).
    pub source: String,
    /// What it says.
    pub condition: String,
    /// Its value, when it has one.
    pub value: Option<f64>,
    /// Whether it holds, when that is known.
    pub holds: Option<bool>,
    /// Its short stable name (`t1a`, `r6`, …: [`crate::check::Condition::id`]).
    pub id: &'static str,
    /// The layer it is a condition of.
    pub layer: crate::breakdown::Layer,
}

/// What one simulation of a point gave.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// max |ẽ| after the transient (None: twin layer off, or not reached).
    pub tl_bound: Option<f64>,
    /// max |e| after the transient (None: not reached).
    pub cpl_bound: Option<f64>,
    /// TL RMS (over k ≥ transient; all steps if not reached).
    pub tl_rms: Option<f64>,
    /// CPL RMS.
    pub cpl_rms: f64,
    /// The followers whose errors set the bounds (TL, CPL).
    pub worst: (Option<FollowerId>, Option<FollowerId>),
    /// Each follower's bounds after the transient: (id, TL, CPL).
    pub per_follower: Vec<(FollowerId, Option<f64>, Option<f64>)>,
    /// The share of steps a link into a follower was cut, mean over followers.
    pub dos_share: f64,
    /// Δχ̂ − Δχ over followers and steps k ≥ transient: (RMS, max |·|);
    /// none when no step after the transient has both.
    pub dchi_error: Option<(f64, f64)>,
    /// Assumption warnings raised (the `WARN`s `sim` prints), per
    /// assumption of the paper: (its number, how many).
    pub assumption_violations: Vec<(u8, u64)>,
    /// The last step computed.
    pub last_step: u64,
    /// The breakdown, if it broke down.
    pub breakdown: Option<crate::breakdown::Breakdown>,
    /// The theorem conditions of `twinlayer check`.
    pub conditions: Vec<ConditionAt>,
    /// The detectors scored against the attack windows, when the scenario
    /// has detectors (as in the run's summary).
    pub detection: Option<DetectionReport>,
}

impl Outcome {
    /// Whether every condition that could be decided holds.
    pub fn conditions_hold(&self) -> bool {
        self.conditions.iter().all(|c| c.holds != Some(false))
    }
}

/// Simulates `scenario` in process (no files) and reduces it.
pub fn evaluate(scenario: &Scenario) -> Outcome {
    let out = sim::simulate(scenario);
    let m = metrics::compute(&out.rows, scenario.transient);
    let report = check::check(scenario);
    // A run that broke down has no bound: its last steps are the breakdown's.
    let fine = out.breakdown.is_none();
    let n = m.followers.len().max(1) as f64;
    Outcome {
        tl_bound: m.tl.as_ref().and_then(|l| l.max_abs_after).filter(|_| fine),
        cpl_bound: m.cpl.max_abs_after.filter(|_| fine),
        tl_rms: m.tl.as_ref().map(|l| l.rms),
        cpl_rms: m.cpl.rms,
        worst: (
            m.tl.as_ref().filter(|l| fine && l.max_abs_after.is_some()).map(|l| l.worst_follower),
            (fine && m.cpl.max_abs_after.is_some()).then_some(m.cpl.worst_follower),
        ),
        per_follower: m
            .followers
            .iter()
            .map(|f| {
                let after = |e: &metrics::ErrorStats| e.max_abs_after.filter(|_| fine);
                (f.id, f.tl.as_ref().and_then(after), after(&f.cpl))
            })
            .collect(),
        dos_share: m.followers.iter().map(|f| f.dos_share).sum::<f64>() / n,
        dchi_error: dchi_error(&out.rows, scenario.transient),
        assumption_violations: violations(&out.events),
        last_step: out.last_step,
        breakdown: out.breakdown,
        conditions: report
            .conditions
            .iter()
            .map(|c| ConditionAt {
                source: c.source.clone(),
                condition: c.condition.clone(),
                value: c.value,
                holds: c.holds,
                id: c.id(),
                layer: c.layer(),
            })
            .collect(),
        detection: scenario.armed().map(|armed| detect::report(&out.events, armed)),
    }
}

/// The assumption warnings among `events`, counted per assumption.
fn violations(events: &[crate::record::Event]) -> Vec<(u8, u64)> {
    let mut by: std::collections::BTreeMap<u8, u64> = std::collections::BTreeMap::new();
    for e in events {
        if let crate::record::EventKind::AssumptionViolated { assumption, .. } = e.kind {
            *by.entry(assumption).or_insert(0) += 1;
        }
    }
    by.into_iter().collect()
}

/// Δχ̂(k) − (χ(k) − χ(k−1)) over every follower and step k ≥ `transient`
/// whose step before is recorded: (RMS, max |·|).
fn dchi_error(rows: &[crate::record::Row], transient: u64) -> Option<(f64, f64)> {
    let mut last: std::collections::BTreeMap<FollowerId, (u64, f64)> = std::collections::BTreeMap::new();
    let (mut sq, mut max, mut n) = (0.0, 0.0_f64, 0u64);
    for r in rows {
        if let Some((k, chi)) = last.insert(r.id, (r.k, r.chi))
            && k + 1 == r.k
            && r.k >= transient
        {
            let e = r.dchi_hat - (r.chi - chi);
            sq += e * e;
            max = max.max(e.abs());
            n += 1;
        }
    }
    (n > 0).then(|| ((sq / n as f64).sqrt(), max))
}

/// Statistics of one number over seeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// How many values.
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// Their sample standard deviation (0 for one value).
    pub std: f64,
    /// The 95 % confidence interval of the mean (Student's t).
    pub ci95: (f64, f64),
    /// The least.
    pub min: f64,
    /// The greatest.
    pub max: f64,
}

impl Stats {
    /// Of `values`, if there are any.
    pub fn of(values: &[f64]) -> Option<Self> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let std =
            if n > 1 { (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt() } else { 0.0 };
        let half = if n > 1 { t95(n - 1) * std / (n as f64).sqrt() } else { 0.0 };
        let min = values.iter().copied().fold(f64::INFINITY, f64::min);
        let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Some(Self { n, mean, std, ci95: (mean - half, mean + half), min, max })
    }
}

/// Student's t for a two-sided 95 % interval with `df` degrees of freedom.
fn t95(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => T[df - 1],
        31..=60 => 2.000,
        61..=120 => 1.980,
        _ => 1.960,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Guards finding 7 of issue 20 for `sweep --vary`: a path of 12 000
    /// steps is refused as the option is read, by its count (it once took
    /// gigabytes for every point, then overflowed the stack).
    #[test]
    fn a_varied_path_of_too_many_steps_is_refused() {
        let spec = format!("x{}=1,2", ".a".repeat(12_000));
        let why = Axis::parse(&spec).unwrap_err().to_string();
        assert!(why.contains("12001 steps") && why.contains("at most 16"), "{why}");
        assert!(Axis::parse("follower[0].y0=1,2").is_ok());
    }

    /// Guards the value specs: a range gives exact decimals, END included,
    /// in exponent notation too, and refuses what it cannot tell apart or
    /// count; lists keep commas inside brackets, parentheses and quotes;
    /// seeds as ranges and lists; grids that overflow or vary a path twice,
    /// or the seed, are refused.
    #[test]
    fn values_and_seeds() {
        let a = Axis::parse("twin_control.gamma=0.2:1.0:0.1").unwrap();
        assert_eq!(a.values.len(), 9);
        assert_eq!(a.values[4], "0.6");
        assert_eq!(a.values[4].parse::<f64>().unwrap(), 0.6);
        assert_eq!(a.values[8], "1.0");
        let tiny = Axis::parse("x=0:1e-3:1e-4").unwrap();
        assert_eq!((tiny.values.len(), tiny.values[3].as_str()), (11, "0.0003"));
        assert!(Axis::parse("x=0:1e20:1").unwrap_err().to_string().contains("more than the 100000"));
        assert!(Axis::parse("x=1:1.0000000000001:1e-15").unwrap_err().to_string().contains("twice"));
        let p = Axis::parse("follower[0].plant=max(u, 1),u").unwrap();
        assert_eq!(p.values, ["max(u, 1)", "u"]);
        assert_eq!(Axis::parse("steps=100:300:100").unwrap().values, ["100", "200", "300"]);
        assert_eq!(Axis::parse("twin_layer=true,false").unwrap().values, ["true", "false"]);
        let l = Axis::parse("attack.dos.intervals=[[20,28],[60,66]],[]").unwrap();
        assert_eq!(l.values, ["[[20,28],[60,66]]", "[]"]);
        let q = Axis::parse(r#"follower[id=1].plant="max(u, 1)","u""#).unwrap();
        assert_eq!((q.path.as_str(), q.values.len()), ("follower[id=1].plant", 2));
        assert!(Axis::parse("gamma").unwrap_err().to_string().contains("not PATH=VALUES"));
        assert!(Axis::parse("x=1:0:0.1").unwrap_err().to_string().contains("END is below START"));
        assert!(Axis::parse("x=0:1:0").unwrap_err().to_string().contains("STEP must be positive"));
        assert_eq!(parse_seeds("1..4").unwrap(), [1, 2, 3, 4]);
        assert_eq!(parse_seeds("7, 9").unwrap(), [7, 9]);
        assert!(parse_seeds("4..1").is_err() && parse_seeds("a").is_err());
        let ab = [Axis::parse("a=1,2").unwrap(), Axis::parse("b=x,y,z").unwrap()];
        assert_eq!(grid_size(&ab), Some(6));
        let huge = Axis::parse("a=0:99999:1").unwrap();
        assert_eq!(grid_size(&[huge.clone(), huge.clone(), huge.clone(), huge.clone()]), None, "overflow is None");
        assert!(check_axes(&[Axis::parse("seed=1,2").unwrap()], false).unwrap_err().to_string().contains("--seeds"));
        assert!(check_axes(&[Axis::parse("steps=10,20").unwrap()], true).unwrap_err().to_string().contains("--steps"));
        assert!(check_axes(&[ab[0].clone(), ab[0].clone()], false).unwrap_err().to_string().contains("varied twice"));
        assert!(check_axes(&ab, false).is_ok());
        let g = grid(&ab);
        assert_eq!(g.len(), 6);
        assert_eq!(g[1], ["1", "y"]);
    }

    /// Guards the statistics: mean, sample deviation, the t interval.
    #[test]
    fn stats_over_seeds() {
        let s = Stats::of(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!((s.n, s.mean, s.min, s.max), (4, 2.5, 1.0, 4.0));
        assert!((s.std - 1.290_994_448_735_805_6).abs() < 1e-12);
        assert!((s.ci95.1 - (2.5 + 3.182 * s.std / 2.0)).abs() < 1e-12);
        assert_eq!(Stats::of(&[0.3]).unwrap().ci95, (0.3, 0.3));
        assert!(Stats::of(&[]).is_none());
    }
}
