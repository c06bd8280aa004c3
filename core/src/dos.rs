//! DoS attacks on the twin layer: schedules of `[on, off)` intervals, the energy
//! bound of Assumption 5, and generation of random schedules from a seed.
//!
//! DoS acts from k = 2 on (ψ(1) = 1, DESIGN.md §1). The energy bound
//! |Ξ_d(0,k)| ≤ M + βk counts the attacked instants in {0..k} (R11).

use serde::{Deserialize, Serialize};

use crate::rng::Rng;

/// The first step at which DoS can act: ψ(1) = 1 by the paper's initialisation.
pub const FIRST_DOS_STEP: u64 = 2;

/// One DoS interval: steps `on ≤ k < off` are attacked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Interval {
    /// First attacked step.
    pub on: u64,
    /// First step after the attack.
    pub off: u64,
}

impl Interval {
    /// Number of attacked steps.
    pub fn len(&self) -> u64 {
        self.off - self.on
    }

    /// Whether the interval has no steps.
    pub fn is_empty(&self) -> bool {
        self.off <= self.on
    }
}

/// Assumption 5: at most `m + beta * k` attacked instants in {0..k}.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnergyBound {
    /// M > 0, the attacker's stored energy (longest burst from rest).
    pub m: f64,
    /// 0 < β < 1, the recharge rate.
    pub beta: f64,
}

impl EnergyBound {
    /// The budget M + βk at step k.
    pub fn budget(&self, k: u64) -> f64 {
        self.m + self.beta * k as f64
    }
}

/// The first step at which a schedule exceeds the energy bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyViolation {
    /// The step k at which |Ξ_d(0,k)| > M + βk.
    pub step: u64,
    /// |Ξ_d(0,k)| at that step.
    pub attacked: u64,
    /// M + βk at that step.
    pub budget: f64,
}

/// A validated DoS schedule: sorted, disjoint, non-empty intervals starting at
/// [`FIRST_DOS_STEP`] or later.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Schedule {
    intervals: Vec<Interval>,
}

/// Why a list of intervals is not a schedule.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ScheduleError {
    /// `off <= on`.
    #[error("interval {index} [{on}, {off}) is empty: the end must be after the start")]
    Empty {
        /// Position in the list.
        index: usize,
        /// Its start.
        on: u64,
        /// Its end.
        off: u64,
    },
    /// Starts before DoS can act.
    #[error(
        "interval {index} starts at k = {on}, but DoS acts from k = {FIRST_DOS_STEP} on (ψ(1) = 1); start it at {FIRST_DOS_STEP} or later"
    )]
    TooEarly {
        /// Position in the list.
        index: usize,
        /// Its start.
        on: u64,
    },
    /// Not after the previous interval.
    #[error(
        "interval {index} [{on}, {off}) overlaps or precedes the one before it, which ends at {prev_off}; list intervals in order, without overlap"
    )]
    Unordered {
        /// Position in the list.
        index: usize,
        /// Its start.
        on: u64,
        /// Its end.
        off: u64,
        /// End of the previous interval.
        prev_off: u64,
    },
}

impl Schedule {
    /// A schedule with no attack.
    pub fn none() -> Self {
        Self::default()
    }

    /// Validates explicit intervals.
    pub fn new(intervals: Vec<Interval>) -> Result<Self, ScheduleError> {
        let mut prev_off = 0;
        for (index, iv) in intervals.iter().enumerate() {
            let Interval { on, off } = *iv;
            if iv.is_empty() {
                return Err(ScheduleError::Empty { index, on, off });
            }
            if on < FIRST_DOS_STEP {
                return Err(ScheduleError::TooEarly { index, on });
            }
            if index > 0 && on < prev_off {
                return Err(ScheduleError::Unordered { index, on, off, prev_off });
            }
            prev_off = off;
        }
        Ok(Self { intervals })
    }

    /// The union of possibly overlapping, unordered intervals (each must
    /// start at [`FIRST_DOS_STEP`] or later; empty ones are skipped).
    pub fn merged(mut intervals: Vec<Interval>) -> Self {
        intervals.retain(|iv| !iv.is_empty());
        intervals.sort_by_key(|iv| iv.on);
        let mut out: Vec<Interval> = Vec::with_capacity(intervals.len());
        for iv in intervals {
            match out.last_mut() {
                Some(last) if iv.on <= last.off => last.off = last.off.max(iv.off),
                _ => out.push(iv),
            }
        }
        Self { intervals: out }
    }

    /// The intervals, in order.
    pub fn intervals(&self) -> &[Interval] {
        &self.intervals
    }

    /// Whether step k is attacked. Binary search: O(log n) per step.
    pub fn is_attacked(&self, k: u64) -> bool {
        let i = self.intervals.partition_point(|iv| iv.off <= k);
        self.intervals.get(i).is_some_and(|iv| iv.on <= k)
    }

    /// Attacked steps in {0..=k}.
    pub fn attacked_up_to(&self, k: u64) -> u64 {
        self.intervals.iter().take_while(|iv| iv.on <= k).map(|iv| iv.off.min(k + 1) - iv.on).sum()
    }

    /// Attacked steps in {1..=steps}, as a share of `steps`.
    pub fn share(&self, steps: u64) -> f64 {
        if steps == 0 {
            return 0.0;
        }
        self.attacked_up_to(steps) as f64 / steps as f64
    }

    /// The first step at which the schedule breaks the bound, if any. The
    /// count only grows inside intervals, so checking their attacked steps is
    /// enough; within an interval the slack shrinks by 1 − β per step, so the
    /// last step of each interval is the one to check.
    pub fn check_energy(&self, bound: &EnergyBound) -> Option<EnergyViolation> {
        let mut before = 0u64;
        for iv in &self.intervals {
            // The first k in the interval with before + (k - on + 1) > budget(k).
            for k in iv.on..iv.off {
                let attacked = before + (k - iv.on + 1);
                if attacked as f64 > bound.budget(k) {
                    return Some(EnergyViolation { step: k, attacked, budget: bound.budget(k) });
                }
            }
            before += iv.len();
        }
        None
    }
}

/// How random DoS is drawn (DESIGN.md §5): at each step of `[from, to)` not
/// under attack, an attack starts with probability `p_start` and lasts a
/// uniform number of steps in `length`, cut short where it would break the
/// energy bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RandomDos {
    /// Probability that an attack starts at a free step.
    pub p_start: f64,
    /// Shortest and longest attack, in steps (inclusive).
    pub length: [u64; 2],
    /// First step at which an attack may start (≥ 2).
    pub from: u64,
    /// No attacked step at or after this one.
    pub to: u64,
}

/// Draws a schedule that never breaks `bound`. Each attack extends step by
/// step only while the count stays within M + βk, so the bound holds by
/// construction; `to` caps every interval.
pub fn generate(spec: &RandomDos, bound: &EnergyBound, rng: &mut Rng) -> Schedule {
    let mut intervals = Vec::new();
    let mut attacked = 0u64;
    let mut k = spec.from.max(FIRST_DOS_STEP);
    while k < spec.to {
        if rng.uniform() < spec.p_start {
            let length = rng.uniform_int(spec.length[0], spec.length[1]);
            let on = k;
            while k < spec.to && k - on < length && (attacked + 1) as f64 <= bound.budget(k) {
                attacked += 1;
                k += 1;
            }
            if k > on {
                intervals.push(Interval { on, off: k });
            }
        }
        // The step after an attack (or a step where none started) is free.
        k += 1;
    }
    Schedule { intervals }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::rng::Rng;

    fn paper() -> Schedule {
        Schedule::new(
            [(20, 28), (60, 66), (110, 118), (150, 155), (200, 208)]
                .into_iter()
                .map(|(on, off)| Interval { on, off })
                .collect(),
        )
        .unwrap()
    }

    /// Guards the `[on, off)` reading of the paper's intervals.
    #[test]
    fn half_open_intervals() {
        let s = paper();
        assert!(!s.is_attacked(19));
        assert!(s.is_attacked(20));
        assert!(s.is_attacked(27));
        assert!(!s.is_attacked(28));
        assert!(s.is_attacked(207));
        assert!(!s.is_attacked(208));
        assert_eq!(s.attacked_up_to(1000), 8 + 6 + 8 + 5 + 8);
        assert_eq!(s.attacked_up_to(21), 2);
        assert!((s.share(1000) - 0.035).abs() < 1e-12);
    }

    /// Guards the paper's schedule against its stated bound M = 10, β = 0.2.
    #[test]
    fn paper_schedule_respects_its_bound() {
        let bound = EnergyBound { m: 10.0, beta: 0.2 };
        assert_eq!(paper().check_energy(&bound), None);
        let tight = EnergyBound { m: 1.0, beta: 0.01 };
        let v = paper().check_energy(&tight).unwrap();
        assert_eq!((v.step, v.attacked), (21, 2));
    }

    /// Guards each way a list of intervals can be malformed.
    #[test]
    fn malformed_schedules_are_rejected() {
        let iv = |on, off| Interval { on, off };
        assert!(matches!(Schedule::new(vec![iv(5, 5)]), Err(ScheduleError::Empty { index: 0, .. })));
        assert!(matches!(Schedule::new(vec![iv(1, 5)]), Err(ScheduleError::TooEarly { on: 1, .. })));
        assert!(matches!(Schedule::new(vec![iv(10, 20), iv(15, 30)]), Err(ScheduleError::Unordered { index: 1, .. })));
        assert!(Schedule::new(vec![iv(10, 20), iv(20, 30)]).is_ok(), "adjacent intervals are fine");
    }

    proptest! {
        /// Guards that generated DoS never exceeds the energy bound, never acts
        /// before k = 2 or at/after `to`, and forms a valid schedule.
        #[test]
        fn generated_dos_respects_the_bound(
            seed in any::<u64>(),
            p in 0.0f64..1.0,
            lo in 1u64..20,
            extra in 0u64..20,
            m in 0.5f64..20.0,
            beta in 0.01f64..0.99,
            from in 0u64..50,
            span in 1u64..2000,
        ) {
            let spec = RandomDos { p_start: p, length: [lo, lo + extra], from, to: from + span };
            let bound = EnergyBound { m, beta };
            let s = generate(&spec, &bound, &mut Rng::new(seed, 0));
            prop_assert!(Schedule::new(s.intervals.clone()).is_ok());
            prop_assert_eq!(s.check_energy(&bound), None);
            for iv in s.intervals() {
                prop_assert!(iv.on >= FIRST_DOS_STEP && iv.off <= spec.to && iv.len() <= lo + extra);
            }
        }

        /// Guards determinism: one seed, one schedule.
        #[test]
        fn generation_is_deterministic(seed in any::<u64>()) {
            let spec = RandomDos { p_start: 0.08, length: [3, 10], from: 2, to: 250 };
            let bound = EnergyBound { m: 10.0, beta: 0.2 };
            let a = generate(&spec, &bound, &mut Rng::new(seed, 0));
            let b = generate(&spec, &bound, &mut Rng::new(seed, 0));
            prop_assert_eq!(a, b);
        }
    }
}
