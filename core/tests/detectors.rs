//! The detectors against the attacks on links (DESIGN.md §10), on the
//! shipped scenarios: a replay is caught by the χ² test at its first step,
//! a stealthy false-data ramp is not, and the alarm's statistic is the one
//! the recorded values give.

use twinlayer_core::detect::{self, Statistic};
use twinlayer_core::record::{EventKind, Row};
use twinlayer_core::scenario::{self, Overrides, Scenario};
use twinlayer_core::sim;

fn load(name: &str, set: &[(&str, &str)]) -> Scenario {
    let e = scenario::embedded(name).unwrap();
    let o =
        Overrides { set: set.iter().map(|(p, v)| ((*p).to_owned(), (*v).to_owned())).collect(), ..Default::default() };
    scenario::load(e.name, e.text, &o).unwrap()
}

fn y0(rows: &[Row], k: u64) -> f64 {
    rows.iter().find(|r| r.k == k).unwrap().y0
}

/// Guards detection of the classic replay: paper-replay's recording of the
/// leader over [100, 200), played to followers 1 and 3 from k = 400, is
/// caught by the χ² test on 0->1 at k = 400 (delay 0), with no false alarm
/// before; the alarm's value is at least the jump's z² computed by hand from
/// the leader's recorded outputs.
#[test]
fn a_replay_is_caught_by_chi2_at_its_first_step() {
    let s = load("paper-replay", &[]);
    let out = sim::simulate(&s);
    let report = detect::report(&out.events, s.armed().unwrap());
    let replay = report.attacks.iter().find(|a| a.attack.starts_with("replay")).unwrap();
    assert_eq!((replay.from, replay.delay), (400, Some(0)), "{report:?}");
    assert_eq!(replay.by.as_deref(), Some("chi2 on 0->1 (TL)"));
    assert_eq!(report.false_alarms_before_first, 0);
    let first = out
        .events
        .iter()
        .find_map(|e| match &e.kind {
            EventKind::Alarm { statistic: Statistic::Chi2, link: Some(l), value, .. } if l.to_string() == "0->1" => {
                Some((e.step, *value))
            }
            _ => None,
        })
        .unwrap();
    let sigma = s.detect.links.unwrap().sigma;
    let jump = y0(&out.rows, 100) - (2.0 * y0(&out.rows, 399) - y0(&out.rows, 398));
    assert_eq!(first.0, 400);
    assert!(first.1 >= (jump / sigma).powi(2), "g = {} < z² = {}", first.1, (jump / sigma).powi(2));
}

/// Guards the other side: a false-data ramp v + 0.001·t on 0->1 (its second
/// difference is 0) passes under every threshold while it acts, so its window is missed,
/// while the shipped bias v + 0.3 on the same link is caught at once.
#[test]
fn a_stealthy_ramp_is_missed_and_a_bias_is_caught() {
    let stealthy = load("paper-fdi", &[("attack.fdi[0].value", "\"v + 0.001*t\"")]);
    let out = sim::simulate(&stealthy);
    let report = detect::report(&out.events, stealthy.armed().unwrap());
    let ramp = report.attacks.iter().find(|a| a.attack.starts_with("fdi on 0->1")).unwrap();
    assert_eq!((ramp.from, ramp.delay), (300, None), "{report:?}");
    assert!(
        !out.events.iter().any(|e| (300..500).contains(&e.step) && matches!(e.kind, EventKind::Alarm { .. })),
        "no alarm anywhere while the ramp acts (its end, a step back of 0.2 at k = 500, is seen)"
    );
    let shipped = load("paper-fdi", &[]);
    let out = sim::simulate(&shipped);
    let report = detect::report(&out.events, shipped.armed().unwrap());
    let bias = report.attacks.iter().find(|a| a.attack.starts_with("fdi on 0->1")).unwrap();
    assert_eq!(bias.delay, Some(0), "{report:?}");
}

/// Guards that detectors only watch: the trajectory with them is the one
/// without them, bit for bit.
#[test]
fn detectors_change_no_trajectory() {
    let s = load("paper-replay", &[]);
    let mut off = s.clone();
    off.detect = Default::default();
    let (a, b) = (sim::simulate(&s), sim::simulate(&off));
    assert_eq!(a.rows, b.rows);
    assert!(a.events.len() > b.events.len());
}
