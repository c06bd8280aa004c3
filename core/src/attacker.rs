//! The adversary: DoS on the twin layer's links and actuation attacks χ_i(k)
//! on the physical actuators (DESIGN.md §1, R4, R9).

use serde::{Deserialize, Serialize};

use crate::breakdown::{Breakdown, Layer, Limits, Site};
use crate::dos::{FIRST_DOS_STEP, Schedule};
use crate::expr::Expr;
use crate::topology::FollowerId;

/// What a twin does with a partial delivery under per-link DoS (DESIGN.md §1).
/// Under the paper's global DoS nothing is delivered and both rules hold ũ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DosRule {
    /// ψ = 0 unless every expected value arrived (the paper's rule).
    #[default]
    Hold,
    /// ξ̃ from the links that delivered: a time-varying graph, outside Theorem 1.
    UseReceived,
}

/// An actuation attack on one follower: χ(k) = signal(k) for `from ≤ k < until`, else 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Actuation {
    /// χ over `k`.
    pub signal: Expr,
    /// First step attacked.
    pub from: u64,
    /// First step no longer attacked (`None`: never ends).
    pub until: Option<u64>,
}

impl Actuation {
    /// χ(k), unchecked.
    pub fn chi(&self, k: u64) -> f64 {
        if k < self.from || self.until.is_some_and(|u| k >= u) {
            return 0.0;
        }
        self.signal.eval(&[k as f64])
    }
}

/// The adversary's configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct AttackModel {
    /// When DoS cuts every twin-layer link.
    pub dos: Schedule,
    /// What twins do under partial delivery.
    pub rule: DosRule,
    /// Per follower index, its actuation attack if any.
    pub actuation: Vec<Option<Actuation>>,
    /// Follower ids by index, for reports.
    pub ids: Vec<FollowerId>,
}

/// The adversary after step k.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttackerState {
    /// The last step computed.
    pub k: u64,
    /// Whether DoS cuts the links at step k.
    pub dos: bool,
    /// χ_i(k) per follower index.
    pub chi: Vec<f64>,
}

impl AttackModel {
    /// Whether DoS is on at step k (never before k = 2: ψ(1) = 1).
    pub fn dos_at(&self, k: u64) -> bool {
        k >= FIRST_DOS_STEP && self.dos.is_attacked(k)
    }

    /// The state at step `k` (the adversary's state is a function of k alone
    /// for scenario attacks; live attacks will add to it).
    pub fn at(&self, k: u64, limits: &Limits) -> Result<AttackerState, Breakdown> {
        let mut state = AttackerState { k, dos: false, chi: Vec::with_capacity(self.actuation.len()) };
        self.advance(&mut state, k, limits)?;
        Ok(state)
    }

    /// Overwrites `state` with the state at step `k`, reusing its buffer.
    pub fn advance(&self, state: &mut AttackerState, k: u64, limits: &Limits) -> Result<(), Breakdown> {
        state.chi.clear();
        for (i, a) in self.actuation.iter().enumerate() {
            let value = match a {
                None => 0.0,
                Some(a) => Site { step: k, follower: Some(self.ids[i]), layer: Layer::Attack }.check(
                    "chi",
                    a.chi(k),
                    limits,
                )?,
            };
            state.chi.push(value);
        }
        state.k = k;
        state.dos = self.dos_at(k);
        Ok(())
    }
}
