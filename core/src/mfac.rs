//! The equations of the DMFAC scheme, one function each (DESIGN.md §1).
//!
//! Both layers share the projection-type PPD estimator and the gain form
//! γφ/(λ+φ²); they differ in their error signal and in what their input
//! increment is. Every function is a plain formula on numbers so that the sim,
//! each role process and the tests evaluate exactly the same operations.

use serde::{Deserialize, Serialize};

/// Gains of one layer's MFAC (η, μ, γ, λ, φ̂(0), ε).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// η: estimator step.
    pub eta: f64,
    /// μ > 0: estimator penalty.
    pub mu: f64,
    /// γ: control step.
    pub gamma: f64,
    /// λ > 0: control penalty.
    pub lambda: f64,
    /// φ̂(0): the PPD estimate's initial (and reset) value.
    pub phi0: f64,
    /// ε: estimates below this magnitude are reset.
    pub epsilon: f64,
}

/// The attack-increment estimator of eq. (control_compensattion_AAs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Compensator {
    /// γ of r_i(k) = γφ̂/(λ_c+φ̂²), 0 < γ < γ_c.
    pub gain: f64,
    /// d̄ > |Δχ|: the bound of the attack's increments.
    pub d_bar: f64,
}

/// Eq. (16) with the reset of eq. (control_DoS), errata R1: the PPD estimate
/// after one observation `(du, dy)`, where `du` is the input increment at
/// k−1 and `dy` the output increment at k.
///
/// `φ̂(k) = φ̂(k−1) + η du/(μ + du²) · (dy − φ̂(k−1) du)`, reset to φ̂(0) when
/// `|φ̂(k)| < ε` or its sign differs from φ̂(0)'s.
#[inline]
pub fn estimate_ppd(phi_prev: f64, du: f64, dy: f64, g: &Gains) -> f64 {
    let phi = phi_prev + g.eta * du / (g.mu + du * du) * (dy - phi_prev * du);
    if needs_reset(phi, g) { g.phi0 } else { phi }
}

/// Whether an estimate must be reset to φ̂(0) (R1): too small, or of the wrong sign.
#[inline]
pub fn needs_reset(phi: f64, g: &Gains) -> bool {
    phi.abs() < g.epsilon || (phi > 0.0) != (g.phi0 > 0.0)
}

/// ρ(φ̂) = γφ̂/(λ + φ̂²), the gain of both control laws (R2 for the CPL).
#[inline]
pub fn law_gain(phi: f64, gamma: f64, lambda: f64) -> f64 {
    gamma * phi / (lambda + phi * phi)
}

/// The local tracking error ξ̃_i(k) = Σ_j a_ij (ỹ_j − ỹ_i) + c_i (y_0 − ỹ_i),
/// from the values that were delivered: neighbours in ascending id order
/// first, then the leader. `None` entries (links cut) contribute nothing.
#[inline]
pub fn local_error(own: f64, neighbours: &[Option<f64>], leader: Option<f64>) -> f64 {
    let mut xi = 0.0;
    for y in neighbours.iter().flatten() {
        xi += y - own;
    }
    if let Some(y0) = leader {
        xi += y0 - own;
    }
    xi
}

/// Eq. (control_compensattion_AAs), steps 6 of DESIGN.md §1: the new
/// attack-increment estimate Δχ̂(k) from Δχ̂(k−1), φ̂(k) and σ(k) = ỹ(k) − y(k).
/// Saturating: |Δχ̂| < d̄ always.
#[inline]
pub fn estimate_attack_increment(dchi_prev: f64, phi: f64, sigma: f64, lambda_c: f64, c: &Compensator) -> f64 {
    let x = dchi_prev - law_gain(phi, c.gain, lambda_c) * sigma;
    c.d_bar * x / (c.d_bar + x.abs())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const PAPER: Gains = Gains { eta: 1.0, mu: 1.0, gamma: 0.6, lambda: 1.0, phi0: 1.0, epsilon: 1e-5 };

    /// Guards eq. (16) against a hand computation:
    /// φ̂ = 1 + 1·0.5/(1+0.25)·(0.3 − 1·0.5) = 1 − 0.08 = 0.92.
    #[test]
    fn estimator_by_hand() {
        let phi = estimate_ppd(1.0, 0.5, 0.3, &PAPER);
        assert!((phi - 0.92).abs() < 1e-15, "{phi}");
    }

    /// Guards R1: an estimate of the wrong sign or too small returns to φ̂(0).
    #[test]
    fn reset_by_hand() {
        // 1 + 1·1/(1+1)·(−5 − 1) = −2 → wrong sign → reset.
        assert_eq!(estimate_ppd(1.0, 1.0, -5.0, &PAPER), 1.0);
        // 1 + 0.5·(−1 − 1)... lands on exactly 0 → below ε → reset.
        assert_eq!(estimate_ppd(1.0, 1.0, -1.0, &PAPER), 1.0);
        let negative = Gains { phi0: -1.0, ..PAPER };
        assert_eq!(estimate_ppd(-1.0, 1.0, 5.0, &negative), -1.0);
    }

    /// Guards that ρ(φ̂) peaks at γ/(2√λ) at φ̂ = √λ (used in Theorem 1).
    #[test]
    fn law_gain_bound() {
        assert!((law_gain(1.0, 0.6, 1.0) - 0.3).abs() < 1e-15);
        assert!((law_gain(2.0, 0.8, 4.0) - 0.2).abs() < 1e-15);
    }

    /// Guards eq. (eq_E_TL) for the paper's follower 2 (hears 1 and 3, not the leader).
    #[test]
    fn local_error_by_hand() {
        let xi = local_error(0.2, &[Some(0.1), Some(0.2)], None);
        assert!((xi - (-0.1)).abs() < 1e-15);
        let xi = local_error(0.1, &[Some(0.3)], Some(0.5));
        assert!((xi - 0.6).abs() < 1e-15);
        assert_eq!(local_error(0.1, &[None], None), 0.0);
    }

    /// Guards the compensator by hand: x = 0 − 0.2·0.5 = −0.1 (r = 0.4·1/2),
    /// Δχ̂ = 0.03·(−0.1)/(0.03+0.1).
    #[test]
    fn compensator_by_hand() {
        let c = Compensator { gain: 0.4, d_bar: 0.03 };
        let d = estimate_attack_increment(0.0, 1.0, 0.5, 1.0, &c);
        assert!((d - 0.03 * -0.1 / 0.13).abs() < 1e-15, "{d}");
    }

    proptest! {
        /// Guards R1 in general: the estimate always keeps φ̂(0)'s sign and |φ̂| ≥ ε.
        #[test]
        fn estimate_keeps_sign(phi_prev in 1e-5f64..10.0, du in -10.0f64..10.0, dy in -10.0f64..10.0,
                               eta in 0.01f64..1.99, mu in 0.01f64..10.0, neg in any::<bool>()) {
            let s = if neg { -1.0 } else { 1.0 };
            let g = Gains { eta, mu, phi0: s, ..PAPER };
            let phi = estimate_ppd(s * phi_prev, du, dy, &g);
            prop_assert!(phi.abs() >= g.epsilon);
            prop_assert_eq!(phi > 0.0, s > 0.0);
        }

        /// Guards the paper's claim that no input change means no estimator change
        /// (why the PPD estimates do not move at k = 1).
        #[test]
        fn no_input_change_no_estimate_change(phi_prev in 1e-4f64..10.0, dy in -10.0f64..10.0) {
            prop_assert_eq!(estimate_ppd(phi_prev, 0.0, dy, &PAPER), phi_prev);
        }

        /// Guards the saturation: |Δχ̂| < d̄ whatever the inputs.
        #[test]
        fn attack_increment_is_bounded(prev in -1.0f64..1.0, phi in 1e-5f64..10.0, sigma in -1e6f64..1e6,
                                       d_bar in 1e-4f64..1.0, gain in 0.0f64..1.0) {
            let c = Compensator { gain, d_bar };
            let d = estimate_attack_increment(prev, phi, sigma, 1.0, &c);
            prop_assert!(d.abs() < d_bar);
        }
    }
}
