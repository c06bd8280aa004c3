//! The assumption monitor (DESIGN.md §5): watches the record as it is made
//! and warns, with step and follower, when an assumption of the paper stops
//! holding — the control direction ∂f/∂u changing sign (Assumptions 4 and 7),
//! |Δy| > b|Δu| when b is given (Assumptions 3 and 7), |Δχ| ≥ d̄
//! (Assumption 6). Warnings are episodes: one event when an assumption fails,
//! one when it holds again, so a chaotic run does not flood the record.
//!
//! It reads only rows, so the sim and the multi-process recorder run the same
//! monitor on the same record.

use crate::breakdown::Layer;
use crate::expr::Expr;
use crate::record::{Event, EventKind, Row};
use crate::scenario::Scenario;
use crate::topology::FollowerId;

/// One watched condition for one follower.
#[derive(Debug, Clone)]
struct Watch {
    assumption: u8,
    layer: Layer,
    violated: bool,
    episodes: u64,
}

impl Watch {
    fn new(assumption: u8, layer: Layer) -> Self {
        Self { assumption, layer, violated: false, episodes: 0 }
    }

    /// Records the condition's state at `step`, emitting an event on change.
    fn observe(
        &mut self,
        step: u64,
        follower: FollowerId,
        holds: bool,
        message: impl FnOnce() -> String,
        out: &mut Vec<Event>,
    ) {
        if holds != self.violated {
            return;
        }
        self.violated = !holds;
        let kind = if holds {
            EventKind::AssumptionRestored { assumption: self.assumption, layer: self.layer, follower }
        } else {
            self.episodes += 1;
            EventKind::AssumptionViolated {
                assumption: self.assumption,
                layer: self.layer,
                follower,
                message: message(),
            }
        };
        out.push(Event { step, kind });
    }
}

struct FollowerWatch {
    id: FollowerId,
    plant_du: Expr,
    twin_du: Option<Expr>,
    direction: Watch,
    twin_direction: Watch,
    lipschitz: Watch,
    twin_lipschitz: Watch,
    attack_rate: Watch,
    /// The rows of steps k−1 and k−2.
    prev: Option<Row>,
    prev2: Option<Row>,
}

impl FollowerWatch {
    fn new(f: &crate::scenario::Follower) -> Self {
        Self {
            id: f.id,
            plant_du: f.plant.derivative("u"),
            twin_du: f.twin.as_ref().map(|t| t.derivative("u")),
            direction: Watch::new(4, Layer::Cpl),
            twin_direction: Watch::new(7, Layer::Tl),
            lipschitz: Watch::new(3, Layer::Cpl),
            twin_lipschitz: Watch::new(7, Layer::Tl),
            attack_rate: Watch::new(6, Layer::Attack),
            prev: None,
            prev2: None,
        }
    }

    /// Assumptions 4 and 7: the plant's and the twin's control directions
    /// keep the signs `sign` and `twin_sign` the controllers assume.
    fn watch_directions(&mut self, row: &Row, sign: f64, twin_sign: f64, out: &mut Vec<Event>) {
        let (k, id) = (row.k, self.id);
        let kf = k as f64;
        let d = self.plant_du.eval(&[row.y, row.ubar, kf]);
        self.direction.observe(
            k,
            id,
            d * sign > 0.0,
            || {
                format!(
                    "the plant's control direction ∂f/∂u = {d:.4} at y = {:.4} is no longer {} (Assumption 4)",
                    row.y,
                    sign_name(sign)
                )
            },
            out,
        );
        if let (Some(t), Some(tw)) = (&self.twin_du, row.twin) {
            let d = t.eval(&[tw.yt, tw.ut, kf]);
            self.twin_direction.observe(
                k,
                id,
                d * twin_sign > 0.0,
                || {
                    format!(
                        "the twin's control direction ∂f̃/∂ũ = {d:.4} at ỹ = {:.4} is no longer {} (Assumption 7)",
                        tw.yt,
                        sign_name(twin_sign)
                    )
                },
                out,
            );
        }
    }

    /// Assumptions 3 and 7, when b_c and b_t are given: |Δy(k)| ≤ b·|Δū(k−1)|,
    /// Δy(k) = y(k) − y(k−1) paired with Δū(k−1) = ū(k−1) − ū(k−2).
    fn watch_lipschitz(&mut self, row: &Row, b_c: Option<f64>, b_t: Option<f64>, out: &mut Vec<Event>) {
        let (k, id) = (row.k, self.id);
        let (Some(p1), Some(p2)) = (self.prev, self.prev2) else { return };
        if let Some(b) = b_c {
            let (dy, du) = (row.y - p1.y, p1.ubar - p2.ubar);
            let holds = du == 0.0 || dy.abs() <= b * du.abs();
            self.lipschitz.observe(
                k,
                id,
                holds,
                || format!("|Δy| = {:.4} exceeds b_c·|Δū| = {b}·{:.4} (Assumption 3)", dy.abs(), du.abs()),
                out,
            );
        }
        if let (Some(b), Some(t0), Some(t1), Some(t2)) = (b_t, row.twin, p1.twin, p2.twin) {
            let (dy, du) = (t0.yt - t1.yt, t1.ut - t2.ut);
            let holds = du == 0.0 || dy.abs() <= b * du.abs();
            self.twin_lipschitz.observe(
                k,
                id,
                holds,
                || format!("|Δỹ| = {:.4} exceeds b_t·|Δũ| = {b}·{:.4} (Assumption 7)", dy.abs(), du.abs()),
                out,
            );
        }
    }

    /// Assumption 6: |Δχ| < d̄, and χ grows from zero (at the first row).
    fn watch_attack_rate(&mut self, row: &Row, d_bar: f64, out: &mut Vec<Event>) {
        let (k, id) = (row.k, self.id);
        match self.prev {
            Some(p1) => {
                let dchi = row.chi - p1.chi;
                self.attack_rate.observe(
                    k,
                    id,
                    dchi.abs() < d_bar,
                    || {
                        format!(
                            "the attack's increment |Δχ| = {:.4} is not below d̄ = {d_bar} (Assumption 6)",
                            dchi.abs()
                        )
                    },
                    out,
                );
            }
            None => self.attack_rate.observe(
                k,
                id,
                row.chi == 0.0,
                || format!("χ({k}) = {} ≠ 0: Assumption 6 asks attacks to grow from zero", row.chi),
                out,
            ),
        }
    }
}

/// Counts of violation episodes, for the summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ViolationCounts {
    /// Assumption 4 (CPL control direction).
    pub control_direction: u64,
    /// Assumption 7 (TL control direction).
    pub twin_control_direction: u64,
    /// Assumption 3 (CPL generalised Lipschitz, when b_c is given).
    pub lipschitz: u64,
    /// Assumption 7 (TL generalised Lipschitz, when b_t is given).
    pub twin_lipschitz: u64,
    /// Assumption 6 (|Δχ| < d̄).
    pub attack_rate: u64,
}

/// The monitor of one run.
pub struct Monitor {
    followers: Vec<FollowerWatch>,
    sign: f64,
    twin_sign: f64,
    b_c: Option<f64>,
    b_t: Option<f64>,
    d_bar: Option<f64>,
}

fn sign_name(s: f64) -> &'static str {
    if s > 0.0 { "positive" } else { "negative" }
}

impl Monitor {
    /// A monitor for `scenario`: the expected control directions are the signs
    /// of φ̂(0) and Φ̂(0), the controllers' assumption.
    pub fn new(scenario: &Scenario) -> Self {
        let followers = scenario.followers.iter().map(FollowerWatch::new).collect();
        Self {
            followers,
            sign: scenario.agent_gains.phi0.signum(),
            twin_sign: scenario.twin_gains.phi0.signum(),
            b_c: scenario.assumptions.b_c,
            b_t: scenario.assumptions.b_t,
            d_bar: scenario.compensator.map(|c| c.d_bar),
        }
    }

    /// Watches `scenario`'s followers from now on: those that stay keep their
    /// history (and open episodes), new ones start afresh.
    pub fn rebase(&mut self, scenario: &Scenario) {
        let mut old: Vec<FollowerWatch> = std::mem::take(&mut self.followers);
        self.followers = scenario
            .followers
            .iter()
            .map(|f| match old.iter().position(|w| w.id == f.id) {
                Some(i) => old.swap_remove(i),
                None => FollowerWatch::new(f),
            })
            .collect();
    }

    /// Observes follower index `i`'s row of step k; warnings go to `out`
    /// (Assumptions 4 and 7's directions, 3 and 7's Lipschitz bounds, then
    /// 6's attack rate, in that order).
    pub fn observe(&mut self, i: usize, row: &Row, out: &mut Vec<Event>) {
        let (sign, twin_sign, b_c, b_t, d_bar) = (self.sign, self.twin_sign, self.b_c, self.b_t, self.d_bar);
        let w = &mut self.followers[i];
        w.watch_directions(row, sign, twin_sign, out);
        w.watch_lipschitz(row, b_c, b_t, out);
        if let Some(d_bar) = d_bar {
            w.watch_attack_rate(row, d_bar, out);
        }
        w.prev2 = w.prev;
        w.prev = Some(*row);
    }

    /// Episodes counted so far.
    pub fn counts(&self) -> ViolationCounts {
        let mut c = ViolationCounts::default();
        for w in &self.followers {
            c.control_direction += w.direction.episodes;
            c.twin_control_direction += w.twin_direction.episodes;
            c.lipschitz += w.lipschitz.episodes;
            c.twin_lipschitz += w.twin_lipschitz.episodes;
            c.attack_rate += w.attack_rate.episodes;
        }
        c
    }
}
