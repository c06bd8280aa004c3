//! Attacks on what agent i's controller reads (DESIGN.md §10, beyond the
//! paper): its twin's reference ỹ_i(k+1), ỹ_i(k) — the TL→CPL link that R9
//! leaves unattacked — and its own sensor, y_i(k). The plant is untouched:
//! it always evolves from the true y_i(k).
//!
//! - **Sensor**: the controller reads ŷ(k) = s(k, t, y(k)) (t = k − from).
//! - **False reference**: each value v of the reference becomes a(k, t, v).
//! - **Cut reference** (DoS on the link): nothing arrives; the agent holds
//!   the last reference it received (its own y(0), twice, before any).
//!
//! In `run` the reference and the measurement pass through the adversary
//! only in a run whose scenario routes them there ([`CplAttacks::through_adversary`]),
//! so that an unattacked run keeps its short critical path.

use crate::attacker::in_steps;
use crate::breakdown::{Breakdown, Layer, Limits, Site};
use crate::expr::Expr;
use crate::topology::FollowerId;

/// The variables of a sensor attack's expression: the step, the steps since
/// it began, the true output.
pub const SENSOR_VARS: &[&str] = &["k", "t", "y"];

/// What an attack on agent i's readings does.
#[derive(Debug, Clone, PartialEq)]
pub enum CplTamper {
    /// ŷ = s(k, t, y).
    Sensor(Expr),
    /// Each reference value v → a(k, t, v) (variables [`crate::tamper::FDI_VARS`]).
    Reference(Expr),
    /// The reference does not arrive.
    Cut,
}

impl CplTamper {
    /// Whether it acts on the sensor (else on the reference): one of each
    /// may act on a follower at a step.
    pub fn on_sensor(&self) -> bool {
        matches!(self, CplTamper::Sensor(_))
    }
}

/// One attack on the readings of some followers over [from, until).
#[derive(Debug, Clone, PartialEq)]
pub struct CplAttack {
    /// What it does.
    pub tamper: CplTamper,
    /// Whose readings, by id, sorted.
    pub followers: Vec<FollowerId>,
    /// First attacked step (≥ 1).
    pub from: u64,
    /// First step no longer attacked (`None`: never ends).
    pub until: Option<u64>,
}

impl CplAttack {
    /// Whether it acts on follower `id` at step k.
    pub fn covers(&self, id: FollowerId, k: u64) -> bool {
        in_steps(k, self.from, self.until) && self.followers.binary_search(&id).is_ok()
    }

    /// What it does to whom, in words (`sensor on 3: y + 0.1`, `reference cut on 2`).
    pub fn describe(&self) -> String {
        let whom: Vec<String> = self.followers.iter().map(u32::to_string).collect();
        let whom = whom.join(", ");
        match &self.tamper {
            CplTamper::Sensor(s) => format!("sensor on {whom}: {}", s.source()),
            CplTamper::Reference(a) => format!("reference on {whom}: {}", a.source()),
            CplTamper::Cut => format!("reference cut on {whom}"),
        }
    }
}

/// The attacks on the readings of a scenario, and whether a run routes the
/// references and measurements through the adversary.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CplAttacks {
    /// The attacks, in file order (at most one on a follower's sensor and
    /// one on its reference at any step).
    pub attacks: Vec<CplAttack>,
    /// Whether twin i's reference and agent i's measurement pass through
    /// the adversary in `run`: true when the scenario attacks them or asks
    /// for it (`[attack] through_adversary`); a live attack on them needs it.
    pub through_adversary: bool,
}

impl CplAttacks {
    fn acting(&self, id: FollowerId, k: u64, sensor: bool) -> Option<&CplAttack> {
        self.attacks.iter().find(|a| a.tamper.on_sensor() == sensor && a.covers(id, k))
    }

    /// What agent `id`'s controller reads of its true output `y` at step k.
    pub fn measure(&self, id: FollowerId, k: u64, y: f64, limits: &Limits) -> Result<f64, Breakdown> {
        let Some(a) = self.acting(id, k, true) else { return Ok(y) };
        let CplTamper::Sensor(s) = &a.tamper else { unreachable!("a sensor attack acts on the sensor") };
        site(id, k).eval(s, &[k as f64, (k - a.from) as f64, y], "sensor", limits)
    }

    /// What reaches agent `id` of its twin's reference (ỹ(k+1), ỹ(k)) at
    /// step k: the values, falsified or not, or `None` when the link is cut.
    pub fn reference(
        &self,
        id: FollowerId,
        k: u64,
        reference: (f64, f64),
        limits: &Limits,
    ) -> Result<Option<(f64, f64)>, Breakdown> {
        let Some(a) = self.acting(id, k, false) else { return Ok(Some(reference)) };
        match &a.tamper {
            CplTamper::Cut => Ok(None),
            CplTamper::Reference(f) => {
                let t = (k - a.from) as f64;
                let s = site(id, k);
                let next = s.eval(f, &[k as f64, t, reference.0], "reference", limits)?;
                let now = s.eval(f, &[k as f64, t, reference.1], "reference", limits)?;
                Ok(Some((next, now)))
            }
            CplTamper::Sensor(_) => unreachable!("a reference attack acts on the reference"),
        }
    }
}

fn site(id: FollowerId, k: u64) -> Site {
    Site { step: k, follower: Some(id), layer: Layer::Attack }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn attacks() -> CplAttacks {
        let e = |s: &str, vars| Expr::parse(s, vars).unwrap();
        CplAttacks {
            attacks: vec![
                CplAttack {
                    tamper: CplTamper::Sensor(e("y + 0.5*t", SENSOR_VARS)),
                    followers: vec![2],
                    from: 10,
                    until: Some(20),
                },
                CplAttack {
                    tamper: CplTamper::Reference(e("2*v", crate::tamper::FDI_VARS)),
                    followers: vec![1, 2],
                    from: 5,
                    until: Some(8),
                },
                CplAttack { tamper: CplTamper::Cut, followers: vec![2], from: 8, until: None },
            ],
            through_adversary: true,
        }
    }

    /// Guards each attack's effect by hand: in its steps and on its followers only.
    #[test]
    fn each_acts_on_its_followers_and_steps() {
        let (a, l) = (attacks(), Limits::default());
        assert_eq!(a.measure(2, 12, 1.0, &l), Ok(2.0), "y + 0.5·(12 − 10)");
        assert_eq!(a.measure(1, 12, 1.0, &l), Ok(1.0));
        assert_eq!(a.measure(2, 20, 1.0, &l), Ok(1.0));
        assert_eq!(a.reference(1, 5, (0.25, 0.5), &l), Ok(Some((0.5, 1.0))));
        assert_eq!(a.reference(1, 8, (0.25, 0.5), &l), Ok(Some((0.25, 0.5))));
        assert_eq!(a.reference(2, 8, (0.25, 0.5), &l), Ok(None));
        assert_eq!(a.reference(2, 4, (0.25, 0.5), &l), Ok(Some((0.25, 0.5))));
    }

    /// Guards the limits: a reading the attack makes past the divergence
    /// bound is a breakdown of the attack layer.
    #[test]
    fn a_diverging_reading_is_a_breakdown() {
        let a = attacks();
        let l = Limits { divergence_bound: 10.0, ..Limits::default() };
        let b = a.measure(2, 19, 9.0, &l).unwrap_err();
        assert_eq!((b.step, b.layer), (19, Layer::Attack));
    }
}
