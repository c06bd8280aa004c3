//! Breakdown: a diverging or ill-defined run stops with a report naming the
//! step, follower, layer and cause, and keeps every step before it.

use twinlayer_core::breakdown::{Cause, Layer};
use twinlayer_core::record::EventKind;
use twinlayer_core::scenario::{self, Overrides};
use twinlayer_core::sim;

fn scenario_with(plant: &str, twin: &str) -> scenario::Scenario {
    let text = format!(
        r#"name = "broken"
steps = 100
[leader]
output = "1"
[topology]
hears = {{ 1 = [] }}
pinned = [1]
[twin_control]
eta = 1.0
mu = 1.0
gamma = 0.5
lambda = 1.0
[agent_control]
eta = 1.0
mu = 1.0
gamma = 0.5
lambda = 1.0
compensator = false
[[follower]]
id = 1
plant = "{plant}"
twin = "{twin}"
y0 = 0.5
"#
    );
    scenario::load("broken.toml", &text, &Overrides::default()).unwrap()
}

/// Guards divergence: a plant that squares its output passes the bound, and the
/// run stops at that step with the rows before it and no NaN anywhere.
#[test]
fn divergence_stops_the_run() {
    let out = sim::simulate(&scenario_with("2*y*y + u", "u"));
    let b = out.breakdown.expect("diverges");
    assert_eq!((b.follower, b.layer), (Some(1), Layer::Cpl));
    assert!(matches!(&b.cause, Cause::Divergence { quantity, .. } if quantity == "y"), "{b}");
    assert_eq!(out.last_step + 1, b.step, "the failing step is not recorded");
    assert_eq!(out.rows.len() as u64, out.last_step + 1);
    assert!(out.rows.iter().all(|r| r.y.is_finite() && r.u.is_finite() && r.phi.is_finite()));
    assert!(matches!(out.events.last().unwrap().kind, EventKind::Breakdown(_)));
    let msg = b.to_string();
    assert!(msg.starts_with(&format!("breakdown at step {}, follower 1, CPL: |y| = ", b.step)), "{msg}");
    assert!(msg.contains("exceeds the divergence bound 1e6"), "{msg}");
}

/// Guards the denominator rule: a twin model dividing by y − 0.5 breaks down at
/// k = 0, where ỹ(0) = 0.5, naming the model.
#[test]
fn vanishing_denominator_stops_the_run() {
    let out = sim::simulate(&scenario_with("u", "u/(y - 0.5)"));
    let b = out.breakdown.expect("breaks down");
    assert_eq!((b.step, b.follower, b.layer), (0, Some(1), Layer::Tl));
    assert!(
        matches!(&b.cause, Cause::Denominator { model, value, .. } if model == "u/(y - 0.5)" && *value == 0.0),
        "{b}"
    );
    assert!(out.rows.is_empty());
    assert!(b.to_string().contains("a denominator of `u/(y - 0.5)` is 0, below 1e-9 in magnitude"), "{b}");
}

/// Guards non-finite values that no denominator catches (sqrt of a negative).
#[test]
fn non_finite_stops_the_run() {
    let out = sim::simulate(&scenario_with("sqrt(y - 2) + u", "u"));
    let b = out.breakdown.expect("breaks down");
    assert!(matches!(&b.cause, Cause::NonFinite { quantity } if quantity == "y"), "{b}");
    assert_eq!(b.to_string(), "breakdown at step 0, follower 1, CPL: y is not a finite number");
}
