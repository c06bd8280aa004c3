//! The control laws of a scenario (docs/algorithm.md, "Controllers"): what
//! each is refused for, how a follower's own law replaces its layer's, and
//! that a law written as an expression reproduces the paper's to the bit.

use twinlayer_core::law::Law;
use twinlayer_core::scenario::{self, Overrides, Scenario, ScenarioError, embedded};
use twinlayer_core::sim;

fn paper(set: &[(&str, &str)]) -> Result<Scenario, ScenarioError> {
    let o = Overrides {
        set: set.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect(),
        ..Overrides::default()
    };
    let e = embedded("paper").unwrap();
    scenario::load(e.name, e.text, &o)
}

fn error(set: &[(&str, &str)]) -> String {
    match paper(set) {
        Ok(_) => panic!("accepted: {set:?}"),
        Err(e) => e.to_string(),
    }
}

fn csv(s: &Scenario) -> String {
    twinlayer_core::record::csv(&sim::simulate(s).rows)
}

/// Guards the expression law against the paper's: the twin law written as
/// `u + g*phi/(l + phi*phi)*err` with the paper's γ_t, λ_t, and the CPL's as
/// its own expression (compensator off on both sides), give the same bits
/// as the built-in law — two independent paths to one equation.
#[test]
fn the_papers_law_as_an_expression_gives_its_bits() {
    let tl = [
        ("twin_control.law", "expr"),
        ("twin_control.expr", r#"{ u = "u + g*phi/(l + phi*phi)*err", params = { g = 0.6, l = 1.0 } }"#),
    ];
    assert!(csv(&paper(&tl).unwrap()) == csv(&paper(&[]).unwrap()), "the twin layer's expression law differs");
    let off = [("agent_control.compensator", "false")];
    let cpl = [("agent_control.law", "expr"), ("agent_control.expr", r#"{ u = "u + 0.8*phi/(1.0 + phi*phi)*err" }"#)];
    assert!(csv(&paper(&cpl).unwrap()) == csv(&paper(&off).unwrap()), "the CPL's expression law differs");
}

/// Guards that another law changes the trajectory (the law is really used)
/// and that the default is the paper's.
#[test]
fn a_law_is_used_and_dmfac_is_the_default() {
    let s = paper(&[]).unwrap();
    assert!(s.followers.iter().all(|f| f.twin_law == Law::Dmfac && f.agent_law == Law::Dmfac));
    let pid = paper(&[("twin_control.law", "pid"), ("twin_control.pid", "{ kp = 0.1, ki = 0.2 }")]).unwrap();
    assert!(csv(&pid) != csv(&s));
    assert!(pid.twin_config(0).unwrap().law == Law::Pid(twinlayer_core::law::Pid { kp: 0.1, ki: 0.2, kd: 0.0 }));
}

/// Guards per-follower laws: a follower's table replaces the layer's fields
/// it gives (its law, its own `pid`), the others keep the layer's; the
/// compensator goes only to agents on the paper's law.
#[test]
fn a_followers_own_law_replaces_its_layers() {
    let s = paper(&[
        ("twin_control.pid", "{ kp = 0.1, ki = 0.2 }"),
        ("follower[id=2].twin_control", "{ law = \"pid\" }"),
        ("follower[id=3].twin_control", "{ law = \"pid\", pid = { kp = 0.5 } }"),
        ("follower[id=4].agent_control", "{ law = \"pid\", pid = { kp = 0.3, ki = 0.3 } }"),
    ])
    .unwrap();
    let pid = |kp, ki| Law::Pid(twinlayer_core::law::Pid { kp, ki, kd: 0.0 });
    let twin: Vec<&Law> = s.followers.iter().map(|f| &f.twin_law).collect();
    assert_eq!(twin, [&Law::Dmfac, &pid(0.1, 0.2), &pid(0.5, 0.0), &Law::Dmfac]);
    assert!(s.agent_config(2).compensator.is_some() && s.agent_config(3).compensator.is_none());
    // The resolved scenario keeps them, and reproduces the run.
    let again = scenario::load("resolved", &s.resolved_toml(), &Overrides::default()).unwrap();
    assert!(csv(&again) == csv(&s));
}

/// Guards each refusal, with the field it is about and what to do.
#[test]
fn bad_laws_are_refused_by_field() {
    let e = error(&[("twin_control.law", "pdi")]);
    assert!(
        e.contains("twin_control.law") && e.contains("unknown law `pdi`") && e.contains("did you mean `pid`?"),
        "{e}"
    );
    let e = error(&[("agent_control.law", "pid")]);
    assert!(e.contains("agent_control.law") && e.contains("needs `pid = {"), "{e}");
    let e = error(&[("agent_control.law", "wmsr"), ("agent_control.wmsr", "{ trim = 1 }")]);
    assert!(e.contains("an agent that tracks its twin has none"), "{e}");
    assert!(
        paper(&[("twin_layer", "false"), ("agent_control.law", "wmsr"), ("agent_control.wmsr", "{ trim = 1 }")])
            .is_ok()
    );
    let e = error(&[("twin_control.law", "wmsr"), ("twin_control.wmsr", "{ trim = -1 }")]);
    assert!(e.contains("twin_control.wmsr") && e.contains("trim must be from 0"), "{e}");
    let e = error(&[("twin_control.law", "pid"), ("twin_control.pid", "{ kp = nan }")]);
    assert!(e.contains("twin_control.pid.kp") && e.contains("finite"), "{e}");
    let e =
        error(&[("twin_control.law", "expr"), ("twin_control.expr", r#"{ u = "u + kq*err", params = { kp = 1.0 } }"#)]);
    assert!(e.contains("twin_control.expr.u") && e.contains("unknown variable `kq`"), "{e}");
    for (name, why) in
        [("err", "one of the law's variables"), ("sin", "function or constant"), ("pi", "function or constant")]
    {
        let expr = format!(r#"{{ u = "u", params = {{ {name} = 1.0 }} }}"#);
        let e = error(&[("twin_control.law", "expr"), ("twin_control.expr", &expr)]);
        assert!(e.contains(&format!("twin_control.expr.params.{name}")) && e.contains(why), "{name}: {e}");
    }
    // A follower's own: named by its entry, and every problem at once.
    let e = error(&[
        ("follower[id=2].twin_control", "{ law = \"expr\" }"),
        ("follower[id=3].agent_control", "{ law = \"dmfca\" }"),
    ]);
    assert!(e.contains("follower[1].twin_control.law") && e.contains("needs `expr = {"), "{e}");
    assert!(e.contains("follower[2].agent_control.law") && e.contains("did you mean `dmfac`?"), "{e}");
}
