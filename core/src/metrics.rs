//! Tracking metrics of a record, per layer and follower (DESIGN.md §6).

use serde::{Deserialize, Serialize};

use crate::record::Row;
use crate::topology::FollowerId;

/// The error metrics of one follower on one layer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// max_k |e(k)| over all recorded steps.
    pub max_abs: f64,
    /// The step of that maximum (the first, on ties).
    pub max_abs_step: u64,
    /// max |e(k)| for k ≥ transient, if the run reaches it.
    pub max_abs_after: Option<f64>,
    /// The step of that maximum.
    pub max_abs_after_step: Option<u64>,
    /// √(mean e²) over all recorded steps.
    pub rms: f64,
    /// √(mean e²) for k ≥ transient.
    pub rms_after: Option<f64>,
}

/// Accumulates [`ErrorStats`] one error at a time.
#[derive(Debug, Clone, Copy)]
struct Acc {
    max: (f64, u64),
    max_after: Option<(f64, u64)>,
    sq: f64,
    n: u64,
    sq_after: f64,
    n_after: u64,
}

impl Acc {
    fn new() -> Self {
        Self { max: (-1.0, 0), max_after: None, sq: 0.0, n: 0, sq_after: 0.0, n_after: 0 }
    }

    fn add(&mut self, k: u64, e: f64, transient: u64) {
        let a = e.abs();
        if a > self.max.0 {
            self.max = (a, k);
        }
        self.sq += e * e;
        self.n += 1;
        if k >= transient {
            if self.max_after.is_none_or(|(m, _)| a > m) {
                self.max_after = Some((a, k));
            }
            self.sq_after += e * e;
            self.n_after += 1;
        }
    }

    fn finish(self) -> ErrorStats {
        let rms = |sq: f64, n: u64| if n == 0 { 0.0 } else { (sq / n as f64).sqrt() };
        ErrorStats {
            max_abs: self.max.0.max(0.0),
            max_abs_step: self.max.1,
            max_abs_after: self.max_after.map(|m| m.0),
            max_abs_after_step: self.max_after.map(|m| m.1),
            rms: rms(self.sq, self.n),
            rms_after: (self.n_after > 0).then(|| rms(self.sq_after, self.n_after)),
        }
    }
}

/// One follower's metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FollowerMetrics {
    /// Its id.
    pub id: FollowerId,
    /// TL error ẽ = y_0 − ỹ (absent with the twin layer off).
    pub tl: Option<ErrorStats>,
    /// CPL error e = y_0 − y.
    pub cpl: ErrorStats,
    /// Share of steps 1..=last at which a link into it was cut.
    pub dos_share: f64,
}

/// The worst follower of a layer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LayerMetrics {
    /// max over followers of max |e| over all steps.
    pub max_abs: f64,
    /// max over followers of max |e| for k ≥ transient.
    pub max_abs_after: Option<f64>,
    /// Which follower, and at which step, reached `max_abs_after` (else `max_abs`).
    pub worst_follower: FollowerId,
    /// The step of that worst error.
    pub worst_step: u64,
    /// √(mean e²) over followers and steps k ≥ transient (all steps if none).
    pub rms: f64,
}

/// The metrics of a whole record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// The first step counted as after the transient.
    pub transient: u64,
    /// The last step recorded.
    pub last_step: u64,
    /// Whether the record reaches the transient.
    pub reaches_transient: bool,
    /// TL summary (absent with the twin layer off).
    pub tl: Option<LayerMetrics>,
    /// CPL summary.
    pub cpl: LayerMetrics,
    /// Per follower.
    pub followers: Vec<FollowerMetrics>,
}

/// Computes the metrics of `rows` (sorted by k, then id, as recorded). The
/// followers may change during the run (live joins and drops): each is
/// measured over the steps it has rows for, and one that joins at k0 is
/// "after the transient" from k0 + `transient` on.
pub fn compute(rows: &[Row], transient: u64) -> Metrics {
    if rows.is_empty() {
        // A run that broke down at k = 0 recorded nothing.
        let none = LayerMetrics { max_abs: 0.0, max_abs_after: None, worst_follower: 0, worst_step: 0, rms: 0.0 };
        return Metrics {
            transient,
            last_step: 0,
            reaches_transient: false,
            tl: None,
            cpl: none,
            followers: Vec::new(),
        };
    }
    let (per, layer_sq) = accumulate(rows, transient);
    let last_step = rows.last().map_or(0, |r| r.k);
    let followers: Vec<FollowerMetrics> = per
        .into_iter()
        .map(|(id, p)| FollowerMetrics {
            id,
            tl: p.tl.map(Acc::finish),
            cpl: p.cpl.finish(),
            dos_share: if p.steps == 0 { 0.0 } else { p.dos as f64 / p.steps as f64 },
        })
        .collect();
    let tl_stats: Option<Vec<(FollowerId, ErrorStats)>> = followers.iter().map(|f| f.tl.map(|s| (f.id, s))).collect();
    Metrics {
        transient,
        last_step,
        reaches_transient: last_step >= transient,
        tl: tl_stats.map(|s| layer(s, layer_sq[0])),
        cpl: layer(followers.iter().map(|f| (f.id, f.cpl)).collect(), layer_sq[1]),
        followers,
    }
}

/// One follower's sums while the record is read.
struct Per {
    tl: Option<Acc>,
    cpl: Acc,
    dos: u64,
    steps: u64,
    /// Its transient's end: a follower that joins at k0 (or comes back
    /// at k0) has a start-up of its own, counted until k0 + transient.
    settled: u64,
    /// Its last step with a row.
    last: u64,
}

/// A layer's squared errors: (Σe² after the transient, how many, Σe² over
/// all steps, how many).
type SquareSums = (f64, u64, f64, u64);

/// Reads `rows` once: each follower's sums, and each layer's (TL, CPL)
/// squared errors over every follower.
fn accumulate(rows: &[Row], transient: u64) -> (std::collections::BTreeMap<FollowerId, Per>, [SquareSums; 2]) {
    let mut per: std::collections::BTreeMap<FollowerId, Per> = std::collections::BTreeMap::new();
    let mut layer_sq = [(0.0f64, 0u64, 0.0f64, 0u64); 2];
    for r in rows {
        let p = per.entry(r.id).or_insert_with(|| Per {
            tl: r.twin.map(|_| Acc::new()),
            cpl: Acc::new(),
            dos: 0,
            steps: 0,
            settled: r.k.saturating_add(transient),
            last: r.k,
        });
        // Back after a gap (dropped, then added again): a start-up of its own.
        if r.k > p.last.saturating_add(1) {
            p.settled = r.k.saturating_add(transient);
        }
        p.last = r.k;
        let settled = p.settled;
        if let (Some(acc), Some(et)) = (p.tl.as_mut(), r.et()) {
            acc.add(r.k, et, settled);
            add_sq(&mut layer_sq[0], r.k, et, settled);
        }
        p.cpl.add(r.k, r.e(), settled);
        add_sq(&mut layer_sq[1], r.k, r.e(), settled);
        if r.k >= 1 {
            p.steps += 1;
            p.dos += u64::from(r.dos);
        }
    }
    (per, layer_sq)
}

/// A layer's worst follower and RMS, from its followers' stats and its
/// squared errors.
fn layer(stats: Vec<(FollowerId, ErrorStats)>, sq: SquareSums) -> LayerMetrics {
    let max_abs = stats.iter().map(|s| s.1.max_abs).fold(0.0, f64::max);
    let after = stats
        .iter()
        .filter_map(|s| s.1.max_abs_after.map(|m| (m, s.0, s.1.max_abs_after_step.unwrap_or(0))))
        .fold(None, |best: Option<(f64, FollowerId, u64)>, x| match best {
            Some(b) if b.0 >= x.0 => Some(b),
            _ => Some(x),
        });
    let worst_all = stats
        .iter()
        .fold((0.0, stats[0].0, 0), |b, s| if s.1.max_abs > b.0 { (s.1.max_abs, s.0, s.1.max_abs_step) } else { b });
    let (_, worst_follower, worst_step) = after.unwrap_or(worst_all);
    let (sq_after, n_after, sq_all, n_all) = sq;
    let rms = if n_after > 0 { (sq_after / n_after as f64).sqrt() } else { (sq_all / n_all.max(1) as f64).sqrt() };
    LayerMetrics { max_abs, max_abs_after: after.map(|a| a.0), worst_follower, worst_step, rms }
}

fn add_sq(acc: &mut SquareSums, k: u64, e: f64, transient: u64) {
    if k >= transient {
        acc.0 += e * e;
        acc.1 += 1;
    }
    acc.2 += e * e;
    acc.3 += 1;
}

/// How many outputs one twin sent its neighbours: every one, or under
/// event-triggered transmission (threshold δ) those that moved more than δ
/// from the last one sent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transmissions {
    /// The follower.
    pub id: FollowerId,
    /// δ, when its twin's transmission is event-triggered.
    pub trigger: Option<f64>,
    /// Outputs sent, one per step k ≥ 1 it took part in without a trigger.
    pub sent: u64,
    /// Steps k ≥ 1 it took part in: what it would have sent without one.
    pub steps: u64,
}

/// Each twin's [`Transmissions`], recounted from the record: the twin's
/// first broadcast is its output at its first step k ≥ 1, b = ỹ(k); at each
/// later step it sends ỹ(k) when |ỹ(k) − b| > δ (and b becomes ỹ(k)),
/// exactly the rule its state followed (docs/algorithm.md, "Controllers").
/// Empty with the twin layer off.
pub fn transmissions(rows: &[Row], trigger: impl Fn(FollowerId) -> Option<f64>) -> Vec<Transmissions> {
    let mut by: std::collections::BTreeMap<FollowerId, (Option<f64>, Transmissions)> = Default::default();
    for r in rows.iter().filter(|r| r.k >= 1) {
        let Some(t) = r.twin else { continue };
        let (b, n) = by
            .entry(r.id)
            .or_insert_with(|| (None, Transmissions { id: r.id, trigger: trigger(r.id), sent: 0, steps: 0 }));
        n.steps += 1;
        let send = match (*b, n.trigger) {
            (Some(last), Some(delta)) => (t.yt - last).abs() > delta,
            _ => true,
        };
        if send {
            *b = Some(t.yt);
            n.sent += 1;
        }
    }
    by.into_values().map(|(_, n)| n).collect()
}
