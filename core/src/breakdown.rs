//! Breakdown: the run stops with a report instead of computing NaN
//! (DESIGN.md §5). A breakdown names the step, the follower, the layer and the
//! cause.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::expr::Expr;
use crate::topology::FollowerId;

/// When a value counts as broken down.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// |value| above this stops the run (default 1e6).
    pub divergence_bound: f64,
    /// A model denominator of magnitude below this stops the run (default 1e-9).
    pub min_denominator: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self { divergence_bound: 1e6, min_denominator: 1e-9 }
    }
}

/// Which part of the system broke down.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Layer {
    /// The leader's trajectory.
    Leader,
    /// The twin layer (virtual followers).
    Tl,
    /// The cyber-physical layer (controllers and plants).
    Cpl,
    /// The actuation attack signals.
    Attack,
}

impl fmt::Display for Layer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Leader => "leader",
            Self::Tl => "TL",
            Self::Cpl => "CPL",
            Self::Attack => "attack",
        })
    }
}

/// Why a value broke down.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Cause {
    /// A value is NaN or infinite.
    NonFinite {
        /// Which quantity (`y`, `u`, `phi_hat`, …).
        quantity: String,
    },
    /// A value's magnitude passed the divergence bound.
    Divergence {
        /// Which quantity.
        quantity: String,
        /// Its value.
        value: f64,
        /// The bound it passed.
        bound: f64,
    },
    /// A model's denominator came too close to zero.
    Denominator {
        /// The model's expression.
        model: String,
        /// The denominator's value.
        value: f64,
        /// The smallest magnitude allowed.
        min: f64,
    },
}

/// The report of a breakdown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
pub struct Breakdown {
    /// The step being computed.
    pub step: u64,
    /// The follower, when the breakdown is a follower's.
    pub follower: Option<FollowerId>,
    /// Which layer.
    pub layer: Layer,
    /// What happened.
    pub cause: Cause,
}

impl fmt::Display for Breakdown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "breakdown at step {}", self.step)?;
        if let Some(id) = self.follower {
            write!(f, ", follower {id}")?;
        }
        write!(f, ", {}: ", self.layer)?;
        match &self.cause {
            Cause::NonFinite { quantity } => write!(f, "{quantity} is not a finite number"),
            Cause::Divergence { quantity, value, bound } => {
                write!(f, "|{quantity}| = {} exceeds the divergence bound {}", num(value.abs()), num(*bound))
            }
            Cause::Denominator { model, value, min } => {
                write!(f, "a denominator of `{model}` is {}, below {} in magnitude", num(*value), num(*min))
            }
        }
    }
}

/// A number for a message: plain when moderate, scientific when tiny or huge.
fn num(v: f64) -> String {
    if v == 0.0 || (1e-4..1e6).contains(&v.abs()) { format!("{v}") } else { format!("{v:e}") }
}

/// Where a check happens: the step, follower and layer for the report.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Site {
    pub step: u64,
    pub follower: Option<FollowerId>,
    pub layer: Layer,
}

impl Site {
    pub fn fail(self, cause: Cause) -> Breakdown {
        Breakdown { step: self.step, follower: self.follower, layer: self.layer, cause }
    }

    /// Fails unless `value` is finite and within the divergence bound.
    #[inline]
    pub fn check(self, quantity: &str, value: f64, limits: &Limits) -> Result<f64, Breakdown> {
        if !value.is_finite() {
            return Err(self.fail(Cause::NonFinite { quantity: quantity.to_owned() }));
        }
        if value.abs() > limits.divergence_bound {
            return Err(self.fail(Cause::Divergence {
                quantity: quantity.to_owned(),
                value,
                bound: limits.divergence_bound,
            }));
        }
        Ok(value)
    }

    /// Evaluates a model with the denominator check, then checks the result.
    #[inline]
    pub fn eval(self, model: &Expr, values: &[f64], quantity: &str, limits: &Limits) -> Result<f64, Breakdown> {
        let v = model.eval_checked(values, limits.min_denominator).map_err(|d| {
            self.fail(Cause::Denominator {
                model: model.source().to_owned(),
                value: d.value,
                min: limits.min_denominator,
            })
        })?;
        self.check(quantity, v, limits)
    }
}
