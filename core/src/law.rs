//! The control laws a layer can run: the paper's MFAC update (the default)
//! and the baselines beside it (docs/algorithm.md, "Controllers").
//!
//! A law turns an error signal e(k) into the command u(k). The error is the
//! layer's own: ξ̃_i(k) on the twin layer and in single-layer consensus, the
//! tracking error ỹ_i(k+1) − ŷ_i(k) of an agent that tracks its twin. The
//! PPD estimate φ̂(k) is computed for every law (it is part of the follower's
//! state, and the expression law may read it); only the MFAC laws use it.
//!
//! What a law remembers between steps lives in its follower's state as a
//! short vector ([`Law::fresh`]), so it travels in dones and restores like
//! the rest and a respawned member goes on exactly.

use crate::breakdown::{Breakdown, Limits, Site};
use crate::detect::Watching;
use crate::expr::Expr;
use crate::mfac::{self, Gains};

/// The variables of an expression law, in [`Law::Expr`]'s evaluation order.
pub const EXPR_VARS: [&str; 6] = ["err", "err1", "y", "u", "phi", "k"];

/// A layer's control law (per follower: each may run its own).
#[derive(Debug, Clone, PartialEq)]
pub enum Law {
    /// The paper's law: u(k) = u(k−1) + ρ(φ̂(k))·e(k), ρ = γφ̂/(λ+φ̂²).
    Dmfac,
    /// The MFAC update on W-MSR-trimmed values: of the values delivered, up
    /// to `trim` above the follower's own and up to `trim` below it are
    /// discarded before ξ is formed (a twin-layer or single-layer law).
    Wmsr {
        /// F, the number of values discarded on each side.
        trim: usize,
        /// Whether the leader's value is trusted: never discarded, and not
        /// counted among those trimmed (the trusted-node variant).
        trust_leader: bool,
    },
    /// Distributed PID on the error: I(k) = I(k−1) + e(k),
    /// u(k) = K_p e(k) + K_i I(k) + K_d (e(k) − e(k−1)).
    Pid(Pid),
    /// u(k) given as an expression of e(k), e(k−1), y, u(k−1), φ̂(k), k and
    /// named parameters.
    Expr(Expr),
}

/// The gains of [`Law::Pid`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    /// K_p.
    pub kp: f64,
    /// K_i.
    pub ki: f64,
    /// K_d.
    pub kd: f64,
}

/// What a law reads at step k besides its memory.
#[derive(Debug, Clone, Copy)]
pub struct Input {
    /// e(k).
    pub err: f64,
    /// The follower's output as its controller read it.
    pub y: f64,
    /// u(k−1).
    pub u: f64,
    /// φ̂(k).
    pub phi: f64,
    /// k.
    pub k: u64,
}

impl Law {
    /// Its name in a scenario file.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Dmfac => "dmfac",
            Self::Wmsr { .. } => "wmsr",
            Self::Pid(_) => "pid",
            Self::Expr(_) => "expr",
        }
    }

    /// Whether it is the paper's law, the one the theorems are about.
    pub fn is_papers(&self) -> bool {
        matches!(self, Self::Dmfac)
    }

    /// Its memory before the first step: PID's [I, e(k−1)] = [0, 0], the
    /// expression law's [e(k−1)] = [0], nothing for the MFAC laws.
    pub fn fresh(&self) -> Vec<f64> {
        vec![0.0; self.memory_len()]
    }

    /// How many values its memory holds.
    pub fn memory_len(&self) -> usize {
        match self {
            Self::Dmfac | Self::Wmsr { .. } => 0,
            Self::Pid(_) => 2,
            Self::Expr(_) => 1,
        }
    }

    /// The local error ξ from what was delivered: [`mfac::local_error`],
    /// after the W-MSR trim for [`Law::Wmsr`].
    #[inline]
    pub fn local_error(&self, own: f64, neighbours: &[Option<f64>], leader: Option<f64>) -> f64 {
        match self {
            Self::Wmsr { trim, trust_leader } => trimmed_error(own, neighbours, leader, *trim, *trust_leader),
            _ => mfac::local_error(own, neighbours, leader),
        }
    }

    /// u(k), updating the memory (a vector of [`Law::memory_len`] values).
    #[inline]
    pub(crate) fn update(
        &self,
        gains: &Gains,
        input: Input,
        memory: &mut [f64],
        site: Site,
        limits: &Limits,
    ) -> Result<f64, Breakdown> {
        let e = input.err;
        match self {
            Self::Dmfac | Self::Wmsr { .. } => Ok(input.u + mfac::law_gain(input.phi, gains.gamma, gains.lambda) * e),
            Self::Pid(p) => {
                let integral = memory[0] + e;
                let u = p.kp * e + p.ki * integral + p.kd * (e - memory[1]);
                memory[0] = site.check("pid integral", integral, limits)?;
                memory[1] = e;
                Ok(u)
            }
            Self::Expr(f) => {
                let values = [e, memory[0], input.y, input.u, input.phi, input.k as f64];
                let u = site.eval(f, &values, "u", limits)?;
                memory[0] = e;
                Ok(u)
            }
        }
    }
}

/// A follower state's memory before any step: its law's, then its
/// detector's (one vector, so that the state stays small enough to move
/// inline).
pub(crate) fn fresh_memory(law: &Law, detect: Option<&Watching>) -> Vec<f64> {
    let mut memory = law.fresh();
    if let Some(d) = detect {
        memory.extend(d.fresh());
    }
    memory
}

/// The memory of a state from elsewhere, or a fresh one if it is not of
/// `law`'s and `detect`'s size (the clock refuses such states; a
/// detector's channel is never read past its end).
pub(crate) fn memory_or_fresh(memory: &[f64], law: &Law, detect: Option<&Watching>) -> Vec<f64> {
    if memory.len() == law.memory_len() + detect.map_or(0, Watching::len) {
        memory.to_vec()
    } else {
        fresh_memory(law, detect)
    }
}

/// ξ over the values W-MSR keeps. The delivered values (neighbours in
/// ascending id order, then the leader) are ordered by (value, position);
/// of those above `own`, the last `trim` are discarded (all of them when
/// fewer), of those below it the first `trim`. The kept ones are summed as
/// [`mfac::local_error`] sums, in delivery order. A trusted leader's value
/// is neither trimmed nor counted, and is added last: the trim is over the
/// neighbours' values.
fn trimmed_error(own: f64, neighbours: &[Option<f64>], leader: Option<f64>, trim: usize, trust_leader: bool) -> f64 {
    let untrusted = if trust_leader { None } else { leader };
    let delivered =
        || neighbours.iter().copied().chain(std::iter::once(untrusted)).enumerate().filter_map(|(p, v)| Some((v?, p)));
    // A value's rank among the others on its side, by counting: in-degrees
    // are small, and this keeps the step free of allocation.
    let after = |v: f64, p: usize| delivered().filter(|&(w, q)| w > own && (w, q) > (v, p)).count();
    let before = |v: f64, p: usize| delivered().filter(|&(w, q)| w < own && (w, q) < (v, p)).count();
    let mut xi = 0.0;
    for (v, p) in delivered() {
        let dropped = (v > own && after(v, p) < trim) || (v < own && before(v, p) < trim);
        if !dropped {
            xi += v - own;
        }
    }
    if let (true, Some(y0)) = (trust_leader, leader) {
        xi += y0 - own;
    }
    xi
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::breakdown::Layer;

    const GAINS: Gains = Gains { eta: 1.0, mu: 1.0, gamma: 0.6, lambda: 1.0, phi0: 1.0, epsilon: 1e-5 };

    fn site() -> Site {
        Site { step: 1, follower: None, layer: Layer::Tl }
    }

    fn input(err: f64) -> Input {
        Input { err, y: 0.5, u: 0.2, phi: 1.0, k: 3 }
    }

    /// Guards the W-MSR trim by hand: own 0, values 5, −1, 0.5, −4 and the
    /// leader 2; F = 1 drops the largest above (5) and the smallest below
    /// (−4), leaving −1 + 0.5 + 2 = 1.5.
    #[test]
    fn wmsr_by_hand() {
        let law = Law::Wmsr { trim: 1, trust_leader: false };
        let xi = law.local_error(0.0, &[Some(5.0), Some(-1.0), Some(0.5), Some(-4.0)], Some(2.0));
        assert_eq!(xi, -1.0 + 0.5 + 2.0);
        // Fewer above than F: every one above goes, none below is touched
        // beyond F. Own 1: above {3}, below {0, −2}; F = 2 drops all three.
        let law = Law::Wmsr { trim: 2, trust_leader: false };
        assert_eq!(law.local_error(1.0, &[Some(3.0), Some(0.0), Some(-2.0)], None), 0.0);
        // Cut links and values equal to one's own: equal values are kept.
        let law = Law::Wmsr { trim: 1, trust_leader: false };
        assert_eq!(law.local_error(1.0, &[None, Some(1.0), Some(9.0)], Some(1.5)), 0.0 + 0.5);
        // F = 0 is the plain local error.
        let values = [Some(0.3), None, Some(-0.7)];
        assert_eq!(
            Law::Wmsr { trim: 0, trust_leader: false }.local_error(0.1, &values, Some(0.2)),
            mfac::local_error(0.1, &values, Some(0.2))
        );
    }

    /// Guards the trusted leader by hand: own 0, neighbours 5, −1, 0.5 and
    /// the leader 9. Untrusted, F = 1 drops 9 (the largest above) and −1;
    /// trusted, the leader stays and F = 1 drops 5 and −1 among the
    /// neighbours: 0.5 + 9.
    #[test]
    fn wmsr_trusted_leader_by_hand() {
        let values = [Some(5.0), Some(-1.0), Some(0.5)];
        assert_eq!(Law::Wmsr { trim: 1, trust_leader: false }.local_error(0.0, &values, Some(9.0)), 5.0 + 0.5);
        assert_eq!(Law::Wmsr { trim: 1, trust_leader: true }.local_error(0.0, &values, Some(9.0)), 0.5 + 9.0);
        // A leader not delivered (cut) adds nothing.
        assert_eq!(Law::Wmsr { trim: 1, trust_leader: true }.local_error(0.0, &values, None), 0.5);
    }

    /// Guards that of equal values above one's own the later one goes first.
    #[test]
    fn wmsr_ties_drop_the_later() {
        // Own 0: values 0.1, 2, 2 (positions 0, 1, 2); F = 1 drops position 2,
        // so the sum is (0.1 + 2) in that order.
        let xi = Law::Wmsr { trim: 1, trust_leader: false }.local_error(0.0, &[Some(0.1), Some(2.0), Some(2.0)], None);
        assert_eq!(xi, 0.1 + 2.0);
    }

    /// Guards the trim beyond the stack buffer (more than 32 neighbours).
    #[test]
    fn wmsr_many_neighbours() {
        let values: Vec<Option<f64>> = (0..40).map(|j| Some(f64::from(j) - 20.0)).collect();
        // Own 0: above 1..=19, below −20..=−1; F = 3 drops 17, 18, 19 and −20, −19, −18.
        let xi = Law::Wmsr { trim: 3, trust_leader: false }.local_error(0.0, &values, None);
        let kept: f64 = (-17..=16).map(f64::from).sum();
        assert_eq!(xi, kept);
    }

    /// Guards PID by hand over three steps: K = (0.5, 0.1, 0.2), e = 1, 0.5, −0.5.
    #[test]
    fn pid_by_hand() {
        let law = Law::Pid(Pid { kp: 0.5, ki: 0.1, kd: 0.2 });
        let mut m = law.fresh();
        let limits = Limits::default();
        // I = 1,   u = 0.5 + 0.1 + 0.2·1      = 0.8
        // I = 1.5, u = 0.25 + 0.15 + 0.2·(−0.5) = 0.3
        // I = 1,   u = −0.25 + 0.1 + 0.2·(−1) = −0.35
        let expect = [0.8, 0.3, -0.35];
        for (e, want) in [1.0, 0.5, -0.5].into_iter().zip(expect) {
            let u = law.update(&GAINS, input(e), &mut m, site(), &limits).unwrap();
            assert!((u - want).abs() < 1e-15, "e = {e}: {u} vs {want}");
        }
        assert_eq!(m, [1.0, -0.5]);
    }

    /// Guards that the MFAC laws are the paper's update: 0.2 + 0.3·0.5.
    #[test]
    fn dmfac_by_hand() {
        let u = Law::Dmfac.update(&GAINS, input(0.5), &mut [], site(), &Limits::default()).unwrap();
        assert_eq!(u, 0.2 + 0.3 * 0.5);
    }

    /// Guards the expression law's variables: err, err1, y, u, phi, k and a parameter.
    #[test]
    fn expr_by_hand() {
        let f = Expr::parse_with("u + kp*err + err1 + y*phi + k", &EXPR_VARS, &[("kp".to_owned(), 2.0)]).unwrap();
        let law = Law::Expr(f);
        let mut m = law.fresh();
        let limits = Limits::default();
        let u = law.update(&GAINS, input(0.25), &mut m, site(), &limits).unwrap();
        assert_eq!(u, 0.2 + 0.5 + 0.0 + 0.5 + 3.0);
        let u = law.update(&GAINS, input(1.0), &mut m, site(), &limits).unwrap();
        assert_eq!(u, 0.2 + 2.0 + 0.25 + 0.5 + 3.0);
    }

    /// Guards that a law which diverges is a breakdown, not a number.
    #[test]
    fn expr_breakdown() {
        let law = Law::Expr(Expr::parse("u/(err - err)", &EXPR_VARS).unwrap());
        let err = law.update(&GAINS, input(1.0), &mut law.fresh(), site(), &Limits::default());
        assert!(err.is_err());
    }
}
