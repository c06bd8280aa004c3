//! A physical follower on the cyber-physical layer: its controller (steps 5–7
//! of DESIGN.md §1) and its plant (step 8).
//!
//! The controller never sees ū or χ: it computes u(k) from y and the twin's
//! reference; the adversary turns u(k) into ū(k) = u(k) + χ(k) on its way to
//! the actuator, and only the plant sees ū.

use serde::{Deserialize, Serialize};

use crate::attacker::DosRule;
use crate::breakdown::{Breakdown, Layer, Limits, Site};
use crate::detect::Watching;
use crate::expr::Expr;
use crate::law::{self, Law};
use crate::mfac::{self, Compensator, Gains};
use crate::topology::{Delivery, FollowerId};

/// How agent i is guided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AgentMode {
    /// The double-layer scheme: track twin i's reference ỹ_i(k+1).
    TrackTwin,
    /// Ablation "twin layer off": single-layer DMFAC on the CPL, the TL law of
    /// eq. (control_DoS) run on the plant with the CPL gains, DoS cutting the
    /// CPL links. The compensator, when on, uses ξ_i(k) in place of σ_i(k)
    /// and holds Δχ̂ while DoS withholds ξ.
    Consensus {
        /// Whether agent i hears the leader.
        pinned: bool,
        /// Under partial delivery.
        rule: DosRule,
    },
}

/// What agent i is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentConfig {
    /// Follower id i.
    pub id: FollowerId,
    /// The plant y(k+1) = f(y(k), ū(k), k), over `y`, `u`, `k`.
    pub plant: Expr,
    /// η_c, μ_c, γ_c, λ_c, φ̂(0), ε.
    pub gains: Gains,
    /// The control law (the paper's unless the scenario chose another).
    pub law: Law,
    /// The attack compensator, `None` when switched off (Δχ̂ ≡ 0); only
    /// with the paper's law.
    pub compensator: Option<Compensator>,
    /// Tracking the twin, or single-layer consensus.
    pub mode: AgentMode,
    /// Breakdown limits.
    pub limits: Limits,
    /// The detector, if on: on r = y − ỹ (one channel) when tracking the
    /// twin, on the links as delivered in single-layer mode.
    pub detect: Option<Watching>,
}

/// Agent i after step k: its controller's memory and its plant's output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    /// The last step computed.
    pub k: u64,
    /// y(k).
    pub y: f64,
    /// y(k+1) = f(y(k), ū(k)): the plant's physical state, kept across a
    /// controller restart.
    pub y_next: f64,
    /// u(k), the command.
    pub u: f64,
    /// Δu(k) = u(k) − u(k−1).
    pub du: f64,
    /// ū(k), what the actuator received.
    pub ubar: f64,
    /// φ̂(k).
    pub phi_hat: f64,
    /// Δχ̂(k).
    pub dchi_hat: f64,
    /// Whether some expected link was cut at step k (single-layer mode only).
    pub dos: bool,
    /// ŷ(k): y(k) as the controller read it (its sensor may be attacked).
    pub y_seen: f64,
    /// The reference the controller used at step k, ỹ(k+1) and ỹ(k) as they
    /// arrived: what it holds when the next one does not.
    pub ref_next: f64,
    /// See `ref_next`.
    pub ref_now: f64,
    /// The law's memory ([`Law::fresh`]), then the detector's
    /// ([`crate::detect`]); empty for the paper's law without a detector.
    /// One vector, so that the state stays small enough to move inline.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub memory: Vec<f64>,
}

/// What guides agent i at step k.
#[derive(Debug, Clone, Copy)]
pub enum Guidance<'a> {
    /// From twin i: ỹ_i(k+1) and ỹ_i(k).
    Reference {
        /// ỹ_i(k+1).
        yt_next: f64,
        /// ỹ_i(k).
        yt: f64,
    },
    /// From twin i, but nothing arrived (the reference link cut): the
    /// reference of the step before, held.
    Held,
    /// Single-layer mode: y_j(k) of the agents heard (ascending id, `None`
    /// when cut) and y_0(k) when pinned and delivered.
    Neighbours(Delivery<'a>),
}

/// The controller's output at step k, before the actuator: u(k) and the
/// estimates it was computed with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// The step.
    pub k: u64,
    /// y(k), the plant's true output (the plant steps from it).
    pub y: f64,
    /// ŷ(k), what the controller read of it.
    pub y_seen: f64,
    /// The reference used, ỹ(k+1) and ỹ(k) (held or as it arrived).
    pub reference: (f64, f64),
    /// u(k).
    pub u: f64,
    /// φ̂(k).
    pub phi_hat: f64,
    /// Δχ̂(k).
    pub dchi_hat: f64,
    /// Whether a link was cut (single-layer mode).
    pub dos: bool,
    /// The law's and the detector's memory after step k.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub memory: Vec<f64>,
}

impl AgentConfig {
    fn site(&self, step: u64) -> Site {
        Site { step, follower: Some(self.id), layer: Layer::Cpl }
    }

    /// The state at k = 0: y(0), u(0), and y(1) = f(y(0), ū(0)) with
    /// ū(0) = u(0) + χ(0); Δu(0) = Δχ̂(0) = 0.
    pub fn initial(&self, y0: f64, u0: f64, chi0: f64) -> Result<AgentState, Breakdown> {
        self.initial_at(0, y0, u0, chi0)
    }

    fn initial_at(&self, k: u64, y0: f64, u0: f64, chi0: f64) -> Result<AgentState, Breakdown> {
        let site = self.site(k);
        let y = site.check("y", y0, &self.limits)?;
        let u = site.check("u", u0, &self.limits)?;
        let ubar = site.check("ubar", u + chi0, &self.limits)?;
        let y_next = site.eval(&self.plant, &[y, ubar, k as f64], "y", &self.limits)?;
        let memory = self.fresh_memory();
        let (phi_hat, y_seen, ref_next, ref_now) = (self.gains.phi0, y, y, y);
        Ok(AgentState {
            k,
            y,
            y_next,
            u,
            du: 0.0,
            ubar,
            phi_hat,
            dchi_hat: 0.0,
            dos: false,
            y_seen,
            ref_next,
            ref_now,
            memory,
        })
    }

    /// The state after step k of a follower that joins a running system at
    /// k0 = k + 1 with output y0: y(k0) = y0, its first recorded value, the
    /// plant at rest before (y(k) = y0, u(k) = ū(k) = u0, no attack yet);
    /// Δu(k) = Δχ̂(k) = 0, φ̂(k) = φ̂(0).
    pub fn joining_after(&self, k: u64, y0: f64, u0: f64) -> Result<AgentState, Breakdown> {
        let site = self.site(k + 1);
        let y = site.check("y", y0, &self.limits)?;
        let u = site.check("u", u0, &self.limits)?;
        let memory = self.fresh_memory();
        Ok(AgentState {
            k,
            y,
            y_next: y,
            u,
            du: 0.0,
            ubar: u,
            phi_hat: self.gains.phi0,
            dchi_hat: 0.0,
            dos: false,
            y_seen: y,
            ref_next: y,
            ref_now: y,
            memory,
        })
    }

    fn fresh_memory(&self) -> Vec<f64> {
        law::fresh_memory(&self.law, self.detect.as_ref())
    }

    /// The detector's memory after step k (`watch`), from the residual
    /// r = ŷ − ỹ (what the controller read of its output and of its
    /// reference) or the links as delivered.
    fn observe(&self, watch: &mut [f64], k: u64, y: f64, yt: f64, guidance: &Guidance<'_>) {
        let Some(d) = &self.detect else { return };
        match guidance {
            Guidance::Reference { .. } | Guidance::Held => d.test.observe_residual(watch, 0, k, y - yt),
            Guidance::Neighbours(Delivery { neighbours, leader }) => {
                let pinned = matches!(self.mode, AgentMode::Consensus { pinned: true, .. });
                for (c, v) in neighbours.iter().copied().chain(pinned.then_some(*leader)).enumerate() {
                    d.test.observe_value(watch, c, k, v);
                }
            }
        }
    }

    /// The controller at step k = `state.k + 1`, reading `y_seen` for its
    /// output y(k) (the plant's true y(k) unless a sensor attack changed
    /// it): φ̂(k) on the compensated increment Δu(k−1) + Δχ̂(k−1) (R8),
    /// Δχ̂(k) (R7: before u), then u(k).
    pub fn control(&self, state: &AgentState, guidance: Guidance<'_>, y_seen: f64) -> Result<Command, Breakdown> {
        let k = state.k + 1;
        let site = self.site(k);
        let g = &self.gains;
        let y = site.check("y seen", y_seen, &self.limits)?;
        let dy = y - state.y_seen;
        let phi_hat = mfac::estimate_ppd(state.phi_hat, state.du + state.dchi_hat, dy, g);
        let phi_hat = site.check("phi", phi_hat, &self.limits)?;
        let mut reference = (state.ref_next, state.ref_now);
        // e(k) for the law, σ(k) for the compensator (None: DoS withholds ξ).
        let (err, sigma, dos) = match (guidance, self.mode) {
            (Guidance::Reference { yt_next, yt }, AgentMode::TrackTwin) => {
                reference = (yt_next, yt);
                (Some(yt_next - y), Some(yt - y), false)
            }
            (Guidance::Held, AgentMode::TrackTwin) => (Some(reference.0 - y), Some(reference.1 - y), false),
            (Guidance::Neighbours(Delivery { neighbours, leader }), AgentMode::Consensus { pinned, rule }) => {
                let complete = neighbours.iter().all(Option::is_some) && (!pinned || leader.is_some());
                let xi = self.law.local_error(y, neighbours, leader);
                if complete || rule == DosRule::UseReceived {
                    (Some(xi), Some(xi), !complete)
                } else {
                    (None, None, true)
                }
            }
            (guidance, mode) => panic!("agent {} in mode {mode:?} was given {guidance:?}", self.id),
        };
        let dchi_hat = match (self.compensator, sigma) {
            (None, _) => 0.0,
            (Some(c), Some(sigma)) => mfac::estimate_attack_increment(state.dchi_hat, phi_hat, sigma, g.lambda, &c),
            (Some(_), None) => state.dchi_hat,
        };
        let mut memory = law::memory_or_fresh(&state.memory, &self.law, self.detect.as_ref());
        let (law_memory, watch) = memory.split_at_mut(self.law.memory_len());
        let commanded = match err {
            Some(err) => {
                let input = law::Input { err, y, u: state.u, phi: phi_hat, k };
                self.law.update(g, input, law_memory, site, &self.limits)?
            }
            // Held; `+ 0.0` as before the laws, so that −0.0 becomes 0.0 the same way.
            None => state.u + 0.0,
        };
        let u = site.check("u", commanded - dchi_hat, &self.limits)?;
        self.observe(watch, k, y, reference.1, &guidance);
        Ok(Command { k, y: state.y_next, y_seen: y, reference, u, phi_hat, dchi_hat, dos, memory })
    }

    /// The plant at step k: y(k+1) = f(y(k), ū(k)), with ū(k) as delivered by
    /// the adversary.
    pub fn actuate(&self, state: &AgentState, command: Command, ubar: f64) -> Result<AgentState, Breakdown> {
        let site = self.site(command.k);
        let ubar = site.check("ubar", ubar, &self.limits)?;
        let y_next = site.eval(&self.plant, &[command.y, ubar, command.k as f64], "y", &self.limits)?;
        Ok(AgentState {
            k: command.k,
            y: command.y,
            y_next,
            u: command.u,
            du: command.u - state.u,
            ubar,
            phi_hat: command.phi_hat,
            dchi_hat: command.dchi_hat,
            dos: command.dos,
            y_seen: command.y_seen,
            ref_next: command.reference.0,
            ref_now: command.reference.1,
            memory: command.memory,
        })
    }
}
