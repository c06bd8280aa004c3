//! The leader, agent 0: `y_0(k)` given as an expression in k, or as dynamics
//! `y_0(k+1) = f_0(y_0(k), k)`.

use serde::{Deserialize, Serialize};

use crate::breakdown::{Breakdown, Layer, Limits, Site};
use crate::expr::Expr;

/// How the leader's trajectory is given.
#[derive(Debug, Clone, PartialEq)]
pub enum LeaderModel {
    /// `y_0(k) = output(k)`.
    Output(Expr),
    /// `y_0(k+1) = next(y_0(k), k)` from `y_0(0) = init`.
    Dynamics {
        /// f_0 over `y0`, `k`.
        next: Expr,
        /// y_0(0).
        init: f64,
    },
}

/// The leader after step k: its output y_0(k).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LeaderState {
    /// The last step computed.
    pub k: u64,
    /// y_0(k).
    pub y0: f64,
}

fn site(step: u64) -> Site {
    Site { step, follower: None, layer: Layer::Leader }
}

impl LeaderModel {
    /// The state at k = 0.
    pub fn initial(&self, limits: &Limits) -> Result<LeaderState, Breakdown> {
        let y0 = match self {
            Self::Output(out) => site(0).eval(out, &[0.0], "y0", limits)?,
            Self::Dynamics { init, .. } => site(0).check("y0", *init, limits)?,
        };
        Ok(LeaderState { k: 0, y0 })
    }

    /// The state after step `state.k + 1`.
    pub fn step(&self, state: &LeaderState, limits: &Limits) -> Result<LeaderState, Breakdown> {
        let k = state.k + 1;
        let y0 = match self {
            Self::Output(out) => site(k).eval(out, &[k as f64], "y0", limits)?,
            Self::Dynamics { next, .. } => site(k).eval(next, &[state.y0, state.k as f64], "y0", limits)?,
        };
        Ok(LeaderState { k, y0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Guards both ways of giving the leader: an output in k and dynamics in y0, k.
    #[test]
    fn output_and_dynamics() {
        let limits = Limits::default();
        let out = LeaderModel::Output(Expr::parse("sin(pi*k/100) + 0.5*cos(pi*k/40)", &["k"]).unwrap());
        let s0 = out.initial(&limits).unwrap();
        assert_eq!(s0.y0, 0.5);
        let s1 = out.step(&s0, &limits).unwrap();
        let want = (std::f64::consts::PI * 1.0 / 100.0).sin() + 0.5 * (std::f64::consts::PI * 1.0 / 40.0).cos();
        assert_eq!((s1.k, s1.y0), (1, want));

        let dynamics = LeaderModel::Dynamics { next: Expr::parse("0.5*y0 + k", &["y0", "k"]).unwrap(), init: 2.0 };
        let s0 = dynamics.initial(&limits).unwrap();
        let s1 = dynamics.step(&s0, &limits).unwrap();
        let s2 = dynamics.step(&s1, &limits).unwrap();
        assert_eq!((s1.y0, s2.y0), (1.0, 1.5));
    }
}
