//! A virtual follower on the twin layer: steps 1–4 of DESIGN.md §1
//! (eq. control_DoS of the paper).

use serde::{Deserialize, Serialize};

use crate::attacker::DosRule;
use crate::breakdown::{Breakdown, Layer, Limits, Site};
use crate::detect::Watching;
use crate::expr::Expr;
use crate::law::{self, Law};
use crate::mfac::{self, Gains};
use crate::topology::FollowerId;

/// What twin i is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct TwinConfig {
    /// Follower id i.
    pub id: FollowerId,
    /// The twin's designed model ỹ(k+1) = f̃(ỹ(k), ũ(k), k), over `y`, `u`, `k`.
    pub model: Expr,
    /// η_t, μ_t, γ_t, λ_t, Φ̂(0), ε.
    pub gains: Gains,
    /// The control law (the paper's unless the scenario chose another).
    pub law: Law,
    /// δ: event-triggered transmission, when given (beyond the paper).
    pub trigger: Option<f64>,
    /// Whether twin i hears the leader (c_i = 1).
    pub pinned: bool,
    /// Under partial delivery: hold ũ, or use what arrived.
    pub rule: DosRule,
    /// Breakdown limits.
    pub limits: Limits,
    /// The detector on its links, if on (one channel per link, as delivered).
    pub detect: Option<Watching>,
}

/// Twin i after step k. Everything a respawned twin needs to redo step k+1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwinState {
    /// The last step computed.
    pub k: u64,
    /// ỹ(k).
    pub y: f64,
    /// ỹ(k+1) = f̃(ỹ(k), ũ(k)): the reference sent to agent i.
    pub y_next: f64,
    /// b(k+1): what twin i sends its neighbours for step k+1 — ỹ(k+1), or
    /// under event-triggered transmission the last value it sent unless
    /// ỹ(k+1) moved more than δ from it.
    pub sent: f64,
    /// ũ(k).
    pub u: f64,
    /// Δũ(k) = ũ(k) − ũ(k−1).
    pub du: f64,
    /// Φ̂(k).
    pub phi_hat: f64,
    /// ξ̃(k), from what was delivered.
    pub xi: f64,
    /// Whether some expected value did not arrive at step k (1 − ψ(k) under `hold`).
    pub dos: bool,
    /// The law's memory ([`Law::fresh`]), then the detector's
    /// ([`crate::detect`]); empty for the paper's law without a detector.
    /// One vector, so that the state stays small enough to move inline.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub memory: Vec<f64>,
}

pub use crate::topology::Delivery;

impl TwinConfig {
    fn site(&self, step: u64) -> Site {
        Site { step, follower: Some(self.id), layer: Layer::Tl }
    }

    /// The state at k = 0: ỹ(0), ũ(0), Φ̂(0), and ỹ(1) = f̃(ỹ(0), ũ(0)); Δũ(0) = 0.
    pub fn initial(&self, y0: f64, u0: f64) -> Result<TwinState, Breakdown> {
        self.initial_at(0, y0, u0)
    }

    fn initial_at(&self, k: u64, y0: f64, u0: f64) -> Result<TwinState, Breakdown> {
        let site = self.site(k);
        let y = site.check("yt", y0, &self.limits)?;
        let u = site.check("ut", u0, &self.limits)?;
        let y_next = site.eval(&self.model, &[y, u, k as f64], "yt", &self.limits)?;
        Ok(TwinState {
            k,
            y,
            y_next,
            sent: y_next,
            u,
            du: 0.0,
            phi_hat: self.gains.phi0,
            xi: 0.0,
            dos: false,
            memory: self.fresh_memory(),
        })
    }

    /// The state after step k of a twin that joins a running system at
    /// k0 = k + 1 with output y0: ỹ(k0) = y0, its first recorded value, the
    /// twin at rest before (ỹ(k) = y0, ũ(k) = u0); Δũ(k) = 0, Φ̂(k) = Φ̂(0).
    pub fn joining_after(&self, k: u64, y0: f64, u0: f64) -> Result<TwinState, Breakdown> {
        let site = self.site(k + 1);
        let y = site.check("yt", y0, &self.limits)?;
        let u = site.check("ut", u0, &self.limits)?;
        let (phi_hat, memory) = (self.gains.phi0, self.fresh_memory());
        Ok(TwinState { k, y, y_next: y, sent: y, u, du: 0.0, phi_hat, xi: 0.0, dos: false, memory })
    }

    fn fresh_memory(&self) -> Vec<f64> {
        law::fresh_memory(&self.law, self.detect.as_ref())
    }

    /// Step k = `state.k + 1`: Φ̂(k) (eq. 16 with reset), ξ̃(k) from the
    /// delivery, ũ(k) by the law and gated by ψ(k), then ỹ(k+1) from the twin model; the
    /// detector, when on, sees each link's value as delivered.
    pub fn step(&self, state: &TwinState, delivery: Delivery<'_>) -> Result<TwinState, Breakdown> {
        let k = state.k + 1;
        let site = self.site(k);
        let y = state.y_next;
        let dy = y - state.y;
        let phi_hat = site.check("Phit", mfac::estimate_ppd(state.phi_hat, state.du, dy, &self.gains), &self.limits)?;
        let complete = delivery.neighbours.iter().all(Option::is_some) && (!self.pinned || delivery.leader.is_some());
        let xi = self.law.local_error(y, delivery.neighbours, delivery.leader);
        let psi = complete || self.rule == DosRule::UseReceived;
        let mut memory = law::memory_or_fresh(&state.memory, &self.law, self.detect.as_ref());
        let (law_memory, watch) = memory.split_at_mut(self.law.memory_len());
        let u = if psi {
            let input = law::Input { err: xi, y, u: state.u, phi: phi_hat, k };
            self.law.update(&self.gains, input, law_memory, site, &self.limits)?
        } else {
            state.u
        };
        let u = site.check("ut", u, &self.limits)?;
        let y_next = site.eval(&self.model, &[y, u, k as f64], "yt", &self.limits)?;
        if let Some(d) = &self.detect {
            let values = delivery.neighbours.iter().copied().chain(self.pinned.then_some(delivery.leader));
            for (c, v) in values.enumerate() {
                d.test.observe_value(watch, c, k, v);
            }
        }
        let sent = match self.trigger {
            Some(delta) if (y_next - state.sent).abs() <= delta => state.sent,
            _ => y_next,
        };
        let du = u - state.u;
        Ok(TwinState { k, y, y_next, sent, u, du, phi_hat, xi, dos: !complete, memory })
    }
}
