//! The pure core of twinlayer: the double-layer DMFAC scheme of Gong et al.,
//! "Data-Driven Leader-following Consensus for Nonlinear Multi-Agent Systems
//! against Composite Attacks: A Twins Layer Approach", as DESIGN.md §1 reads it.
//!
//! Nothing here does IO, reads a clock or spawns anything: time (the step k)
//! and data come in as arguments, so the in-process simulator and every role
//! process compute the same bits from the same inputs.
//!
//! # Example
//!
//! ```
//! use twinlayer_core::{metrics, scenario, sim};
//!
//! let paper = scenario::embedded("paper").unwrap();
//! let s = scenario::load(paper.name, paper.text, &scenario::Overrides::default()).unwrap();
//! let out = sim::simulate(&s);
//! assert!(out.breakdown.is_none());
//! let m = metrics::compute(&out.rows, s.transient);
//! // The TL tracking-error bound after the transient (DESIGN.md §1: ≈ 0.49).
//! assert!((m.tl.unwrap().max_abs_after.unwrap() - 0.49).abs() < 0.01);
//! ```
//!
//! # Layout
//!
//! - [`expr`]: model expressions, compiled once, with ∂/∂u.
//! - [`scenario`]: the TOML format, validation into [`scenario::Scenario`],
//!   embedded scenarios.
//! - [`topology`]: the graph Ḡ, generated families, Assumption 1.
//! - [`mfac`]: the equations — PPD estimator with reset, law gain, local
//!   error, attack-increment estimator.
//! - [`leader`], [`twin`], [`agent`], [`attacker`]: one role each, a config,
//!   a serialisable state, and a step function.
//! - [`dos`], [`rng`]: DoS schedules, the energy bound, seeded generation.
//! - [`breakdown`]: stopping with a report instead of computing NaN.
//! - [`record`]: trajectory rows, the one float formatter, events.
//! - [`monitor`]: warnings when the paper's assumptions stop holding.
//! - [`metrics`]: tracking-error bounds per layer and follower.
//! - [`check`]: the theorem conditions.
//! - [`live`]: changes to a running scenario (DoS, actuation attacks).
//! - [`sim`]: the in-process simulator.

pub mod agent;
pub mod attacker;
pub mod breakdown;
pub mod check;
pub mod cpl_attack;
pub mod detect;
pub mod dos;
pub mod expr;
pub mod law;
pub mod leader;
pub mod live;
pub mod metrics;
pub mod mfac;
pub mod monitor;
pub mod record;
pub mod rng;
pub mod scenario;
pub mod sim;
pub mod sweep;
pub mod tamper;
pub mod topology;
pub mod twin;
