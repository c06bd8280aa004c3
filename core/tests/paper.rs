//! The paper's example against hand computation (DESIGN.md §1, steps 1–8),
//! and the properties the paper's rules promise along a whole run.

use std::f64::consts::PI;

use twinlayer_core::record::Row;
use twinlayer_core::scenario::{self, Overrides, Scenario};
use twinlayer_core::sim;

fn load(name: &str) -> Scenario {
    let e = scenario::embedded(name).unwrap();
    scenario::load(e.name, e.text, &Overrides::default()).unwrap()
}

fn row(rows: &[Row], k: u64, id: u32) -> Row {
    *rows.iter().find(|r| r.k == k && r.id == id).unwrap()
}

fn close(what: &str, got: f64, want: f64) {
    assert!((got - want).abs() <= 1e-14 * (1.0 + want.abs()), "{what}: got {got}, want {want}");
}

/// Guards the first two steps of follower 1 (pinned, hears 4) on both layers,
/// written out from the equations of DESIGN.md §1 with the paper's values.
#[test]
fn first_two_steps_of_follower_1_by_hand() {
    let out = sim::simulate(&load("paper"));
    let rows = &out.rows;
    let y0 = |k: f64| (PI * k / 100.0).sin() + 0.5 * (PI * k / 40.0).cos();
    let twin1 = |y: f64, u: f64| y.abs() * u / (1.0 + y.abs().powf(2.0)) + u;
    let plant1 = |y: f64, u: f64| y.abs() * u / (1.0 + y.abs().powf(2.0)) + 0.2 * u;
    let rho = |gamma: f64, phi: f64| gamma * phi / (1.0 + phi * phi);

    // k = 0: initial values; ỹ1(1) = f̃1(0.1, 0) = 0, y1(1) = f1(0, 0) = 0.
    let r0 = row(rows, 0, 1);
    close("y0(0)", r0.y0, 0.5);
    let t0 = r0.twin.unwrap();
    assert_eq!((t0.yt, t0.ut, t0.phit, r0.y, r0.u, r0.phi, r0.dchi_hat), (0.1, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0));

    // k = 1, TL: Φ̂ unchanged (Δũ(0) = 0); twin 4 is at ỹ4(1) = f̃4(0.3, 0) = 0,
    // so ξ̃1(1) = (0 − 0) + (y0(1) − 0); ũ1(1) = 0.3·y0(1).
    let (yt1, ut0) = (twin1(0.1, 0.0), 0.0);
    assert_eq!(yt1, 0.0);
    let xi1 = (0.0 - yt1) + (y0(1.0) - yt1);
    let ut1 = ut0 + rho(0.6, 1.0) * xi1;
    let yt2 = twin1(yt1, ut1);
    let r1 = row(rows, 1, 1);
    let t1 = r1.twin.unwrap();
    close("y0(1)", r1.y0, y0(1.0));
    close("ỹ1(1)", t1.yt, yt1);
    close("ũ1(1)", t1.ut, ut1);
    assert_eq!(t1.phit, 1.0, "Φ̂(1) = Φ̂(0): Δũ(0) = 0");

    // k = 1, CPL: σ(1) = ỹ(1) − y(1) = 0, so Δχ̂(1) = 0; u1(1) = 0.4·(ỹ1(2) − y1(1));
    // the attack adds χ1(1) = 0.01.
    let y1 = plant1(0.0, 0.0);
    let u1 = 0.0 + rho(0.8, 1.0) * (yt2 - y1) - 0.0;
    let ubar1 = u1 + 0.01;
    close("u1(1)", r1.u, u1);
    close("ū1(1)", r1.ubar, ubar1);
    assert_eq!((r1.phi, r1.dchi_hat, r1.chi), (1.0, 0.0, 0.01));

    // k = 2, TL: Δũ(1) = ũ1(1), Δỹ(2) = ỹ1(2) − ỹ1(1); twin 4 stays at 0
    // (ξ̃4(1) = ỹ1(1) + ỹ3(1) − 2ỹ4(1) = 0).
    let (du, dy) = (ut1 - ut0, yt2 - yt1);
    let mut phit2 = 1.0 + 1.0 * du / (1.0 + du * du) * (dy - 1.0 * du);
    if phit2.abs() < 1e-5 || phit2 <= 0.0 {
        phit2 = 1.0;
    }
    let xi2 = (0.0 - yt2) + (y0(2.0) - yt2);
    let ut2 = ut1 + rho(0.6, phit2) * xi2;
    let yt3 = twin1(yt2, ut2);
    let r2 = row(rows, 2, 1);
    let t2 = r2.twin.unwrap();
    close("Φ̂1(2)", t2.phit, phit2);
    close("ỹ1(2)", t2.yt, yt2);
    close("ũ1(2)", t2.ut, ut2);

    // k = 2, CPL: φ̂ on the compensated increment Δu(1) + Δχ̂(1) (R8), Δχ̂(2) from
    // σ(2) = ỹ1(2) − y1(2) (R7: before u), then u1(2).
    let y2 = plant1(y1, ubar1);
    let v = (u1 - 0.0) + 0.0;
    let mut phi2 = 1.0 + 1.0 * v / (1.0 + v * v) * ((y2 - y1) - 1.0 * v);
    if phi2.abs() < 1e-5 || phi2 <= 0.0 {
        phi2 = 1.0;
    }
    let sigma2 = yt2 - y2;
    let x = 0.0 - 0.4 * phi2 / (1.0 + phi2 * phi2) * sigma2;
    let dchi2 = 0.03 * x / (0.03 + x.abs());
    let u2 = u1 + rho(0.8, phi2) * (yt3 - y2) - dchi2;
    close("y1(2)", r2.y, y2);
    close("φ̂1(2)", r2.phi, phi2);
    close("Δχ̂1(2)", r2.dchi_hat, dchi2);
    close("u1(2)", r2.u, u2);
    close("ū1(2)", r2.ubar, u2 + 0.02);
    assert!(dchi2 != 0.0, "the compensator acts from k = 2 here");
}

/// Guards the paper's DoS rule along the run: ũ is held exactly while a link
/// into the twin is cut, the `dos` column marks those steps, DoS never acts at
/// k = 1, and the PPD estimates do not move at k = 1.
#[test]
fn dos_holds_the_twin_input() {
    let s = load("paper");
    let out = sim::simulate(&s);
    let n = s.len();
    for chunk in out.rows.chunks(n).skip(1) {
        for r in chunk {
            let k = r.k;
            let attacked = s.attack.dos.is_attacked(k);
            assert_eq!(r.dos, attacked, "dos column at k = {k}");
            if attacked {
                let prev = row(&out.rows, k - 1, r.id);
                assert_eq!(r.twin.unwrap().ut, prev.twin.unwrap().ut, "ũ{} held at k = {k}", r.id);
            }
            if k == 1 {
                assert!(!r.dos);
                assert_eq!((r.twin.unwrap().phit, r.phi), (1.0, 1.0));
            }
        }
    }
    assert!(out.rows.iter().any(|r| r.dos), "the paper's DoS is present");
}

/// Guards the headline numbers against DESIGN.md's independent implementation
/// (a sanity range, not an oracle): TL ≈ 0.49, CPL ≈ 0.59 for k ≥ 200, the
/// worst being follower 2 near k = 910.
#[test]
fn paper_bounds_are_those_of_the_independent_implementation() {
    let s = load("paper");
    let out = sim::simulate(&s);
    assert!(out.breakdown.is_none());
    assert_eq!(out.last_step, 1000);
    assert_eq!(out.rows.len(), 1001 * 4);
    let m = twinlayer_core::metrics::compute(&out.rows, 200);
    let tl = m.tl.unwrap();
    assert!((tl.max_abs_after.unwrap() - 0.49).abs() < 0.01, "{tl:?}");
    assert!((m.cpl.max_abs_after.unwrap() - 0.59).abs() < 0.01, "{:?}", m.cpl);
    assert_eq!(m.cpl.worst_follower, 2);
    assert!((900..=920).contains(&m.cpl.worst_step), "{:?}", m.cpl);
    // No assumption of the paper fails in the |y|^p reading.
    assert_eq!(out.violations, Default::default(), "{:?}", out.events);
}

/// Guards that the literal reading is reported, not silent: the control
/// direction of followers 2 and 4 changes sign (Assumption 4), and no value
/// written is NaN.
#[test]
fn paper_as_printed_reports_the_sign_change() {
    let out = sim::simulate(&load("paper-as-printed"));
    let flipped: std::collections::BTreeSet<u32> = out
        .events
        .iter()
        .filter_map(|e| match &e.kind {
            twinlayer_core::record::EventKind::AssumptionViolated { assumption: 4, follower, .. } => Some(*follower),
            _ => None,
        })
        .collect();
    assert!(flipped.contains(&2) && flipped.contains(&4), "{flipped:?}");
    assert!(out.rows.iter().all(|r| r.y.is_finite() && r.u.is_finite()));
    assert!(out.violations.control_direction > 0);
}

/// Guards the ablations: without the compensator Δχ̂ stays 0 and the CPL error
/// grows (only a little: MFAC's incremental law already absorbs a ramp into a
/// bounded offset — see the README); without the twin layer the single-layer
/// baseline runs with DoS on the CPL links and no twin columns.
#[test]
fn ablations_change_the_result() {
    let base = load("paper");
    let with = twinlayer_core::metrics::compute(&sim::simulate(&base).rows, 200);
    let e = scenario::embedded("paper").unwrap();
    let set = |k: &str, v: &str| Overrides { set: vec![(k.into(), v.into())], ..Overrides::default() };
    let off = scenario::load(e.name, e.text, &set("agent_control.compensator", "false")).unwrap();
    let without = twinlayer_core::metrics::compute(&sim::simulate(&off).rows, 200);
    assert!(without.cpl.max_abs_after.unwrap() > with.cpl.max_abs_after.unwrap(), "{without:?}");
    assert!(without.cpl.rms > with.cpl.rms, "{without:?}");
    assert_eq!(without.tl, with.tl, "the compensator is on the CPL only");
    assert!(sim::simulate(&off).rows.iter().all(|r| r.dchi_hat == 0.0));

    let single = scenario::load(e.name, e.text, &set("twin_layer", "false")).unwrap();
    let out = sim::simulate(&single);
    assert!(out.breakdown.is_none(), "{:?}", out.breakdown);
    assert!(out.rows.iter().all(|r| r.twin.is_none()));
    assert!(out.rows.iter().filter(|r| r.k >= 2).any(|r| r.dos), "DoS cuts the CPL links");
}

/// Guards the respawn contract in process: the whole system's state after a
/// step, serialised and read back, continues with exactly the same rows as an
/// uninterrupted run (the multi-process runtime hands states back this way).
#[test]
fn serialised_state_continues_bit_for_bit() {
    let s = load("paper-random-dos");
    let full = sim::simulate(&s);
    let mut first = sim::Sim::new(&s).unwrap();
    for _ in 0..437 {
        first.step().unwrap();
    }
    let json = serde_json::to_string(first.state()).unwrap();
    let restored: sim::SystemState = serde_json::from_str(&json).unwrap();
    assert_eq!(&restored, first.state());
    let rest = sim::Sim::from_state(&s, restored).run();
    assert_eq!(rest.rows[..], full.rows[438 * 4..], "rows after the restore");
    assert_eq!(rest.last_step, 1000);
}
