//! `[detect]`: the detectors' tests (DESIGN.md §10).

use super::{Checker, Seg};
use crate::detect::{Chi2, Cusum, Detectors, MAX_WINDOW, Test};
use crate::scenario::file::{DetectFile, TestFile};

/// The detectors of `f`, tested from `transient` on unless they say when.
/// The residual r = y − ỹ exists only with the twin layer: with it off (the
/// ablation) `residual` watches nothing, and `links` watches the agents' links.
pub(super) fn detectors(c: &mut Checker<'_>, f: &DetectFile, transient: u64) -> Detectors {
    Detectors {
        links: f.links.as_ref().and_then(|t| test(c, "links", t, transient)),
        residual: f.residual.as_ref().and_then(|t| test(c, "residual", t, transient)),
    }
}

fn test(c: &mut Checker<'_>, name: &str, t: &TestFile, transient: u64) -> Option<Test> {
    let at = |field: &'static str| [Seg::from("detect"), Seg::from(name), Seg::from(field)];
    let before = c.issues.len();
    let sigma = c.positive(&at("sigma"), t.sigma);
    let chi2 = t.chi2.map(|x| {
        let path = at("chi2");
        let window = match usize::try_from(x.window) {
            Ok(w) if (1..=MAX_WINDOW).contains(&w) => w,
            _ => {
                c.err(
                    &path,
                    format!("window must be a whole number of residuals from 1 to {MAX_WINDOW}, not {}", x.window),
                );
                1
            }
        };
        Chi2 { window, threshold: c.positive(&path, x.threshold) }
    });
    let cusum = t.cusum.map(|x| {
        let path = at("cusum");
        if !(x.drift.is_finite() && x.drift >= 0.0) {
            c.err(&path, format!("drift must be zero or positive, not {}", x.drift));
        }
        Cusum { drift: x.drift, threshold: c.positive(&path, x.threshold) }
    });
    if chi2.is_none() && cusum.is_none() {
        c.err(
            &at("sigma")[..2],
            "give chi2 = { window, threshold }, cusum = { drift, threshold } or both: a detector tests something",
        );
    }
    let from = match t.from {
        None => transient,
        Some(k) => c.step(&at("from"), k).unwrap_or(transient),
    };
    (c.issues.len() == before).then_some(Test { sigma, chi2, cusum, from })
}
