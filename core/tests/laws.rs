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

/// Guards event-triggered transmission by hand: a twin that hears nobody,
/// ỹ(k+1) = ỹ(k) + 0.1 from ỹ(0) = 0, δ = 0.25, sends b(1) = ỹ(1) = 0.1,
/// holds it while ỹ moves by at most δ (0.2, 0.3), sends 0.4 at k = 4;
/// and the record's recount finds the same two sends of four.
#[test]
fn event_triggered_transmission_by_hand() {
    use twinlayer_core::breakdown::Limits;
    use twinlayer_core::expr::Expr;
    use twinlayer_core::mfac::Gains;
    use twinlayer_core::twin::{Delivery, TwinConfig};
    let gains = Gains { eta: 1.0, mu: 1.0, gamma: 0.5, lambda: 1.0, phi0: 1.0, epsilon: 1e-5 };
    let cfg = TwinConfig {
        id: 1,
        model: Expr::parse("y + 0.1", scenario::MODEL_VARS).unwrap(),
        gains,
        law: Law::Dmfac,
        trigger: Some(0.25),
        pinned: false,
        rule: twinlayer_core::attacker::DosRule::Hold,
        limits: Limits::default(),
        detect: None,
    };
    let mut state = cfg.initial(0.0, 0.0).unwrap();
    let mut sent = vec![state.sent];
    let nobody = Delivery { neighbours: &[], leader: None };
    for _ in 0..3 {
        state = cfg.step(&state, nobody).unwrap();
        sent.push(state.sent);
    }
    // b(1..=4): 0.1, held twice, then ỹ(4) = ((0.1 + 0.1) + 0.1) + 0.1.
    assert_eq!(sent, [0.1, 0.1, 0.1, 0.1 + 0.1 + 0.1 + 0.1]);
    let untriggered = TwinConfig { trigger: None, ..cfg.clone() };
    assert_eq!(untriggered.step(&untriggered.initial(0.0, 0.0).unwrap(), nobody).unwrap().sent, 0.1 + 0.1);
}

/// Guards the recount of transmissions from a record against the twins':
/// in paper-laws (follower 4 event-triggered, δ = 0.05), what the summary
/// counts equals the sends of the twin's own state, step by step.
#[test]
fn transmissions_recounted_from_the_record_are_the_twins() {
    let e = embedded("paper-laws").unwrap();
    let s = scenario::load(e.name, e.text, &Overrides::default()).unwrap();
    let i = s.topology.index_of(4).unwrap();
    let cfg = s.twin_config(i).unwrap();
    assert_eq!(cfg.trigger, Some(0.05));
    let out = sim::simulate(&s);
    let counted =
        twinlayer_core::metrics::transmissions(&out.rows, |id| s.followers.iter().find(|f| f.id == id)?.trigger);
    let four = counted.iter().find(|t| t.id == 4).unwrap();
    assert_eq!(four.steps, s.steps);
    assert!(four.sent > 10 && four.sent < four.steps / 2, "{four:?}");
    assert!(counted.iter().filter(|t| t.id != 4).all(|t| t.sent == t.steps));
    // The twin's own broadcasts, b(k) of its state step by step: a send is
    // a change of b (a send moves it by more than δ ≥ 0), b(1) the first.
    let mut sim = sim::Sim::new(&s).unwrap();
    let mut b = sim.state().twins[i].sent;
    let mut by_state = 1;
    for _ in 1..s.steps {
        sim.step().unwrap();
        let next = sim.state().twins[i].sent;
        by_state += u64::from(next.to_bits() != b.to_bits());
        b = next;
    }
    assert_eq!(four.sent, by_state);
}

/// Guards the trigger's refusals: below zero, and on an agent.
#[test]
fn bad_triggers_are_refused() {
    let e = error(&[("twin_control.trigger", "-0.1")]);
    assert!(e.contains("twin_control.trigger") && e.contains("≥ 0"), "{e}");
    let e = error(&[("follower[id=2].agent_control", "{ trigger = 0.1 }")]);
    assert!(e.contains("follower[1].agent_control.trigger") && e.contains("twin layer's"), "{e}");
    assert!(paper(&[("twin_control.trigger", "0.0")]).is_ok());
}

/// Guards `check` under other laws: the theorems are marked not applicable,
/// naming the followers and laws, only for the layer that leaves the
/// paper's law, and W-MSR's 2F + 1 is checked against what each hears.
#[test]
fn check_applies_the_theorems_only_to_the_papers_law() {
    use twinlayer_core::check::check;
    let sources = |s: &Scenario| -> Vec<(String, Option<bool>)> {
        check(s).conditions.iter().map(|c| (c.source.clone(), c.holds)).collect()
    };
    let paper_conditions = sources(&paper(&[]).unwrap());
    assert!(paper_conditions.iter().any(|(s, h)| s == "Theorem 1 (a)" && h.is_some()));
    let pid = paper(&[("follower[id=3].twin_control", "{ law = \"pid\", pid = { kp = 0.1 } }")]).unwrap();
    let report = check(&pid);
    let t1 = report.conditions.iter().find(|c| c.source == "Theorem 1").expect("Theorem 1 marked");
    assert_eq!(t1.holds, None);
    assert!(t1.note.contains("follower(s) 3 run pid"), "{}", t1.note);
    assert!(report.conditions.iter().all(|c| c.source != "Theorem 1 (a)"));
    // The CPL keeps the paper's law: Theorem 2 is still evaluated.
    assert!(report.conditions.iter().any(|c| c.source == "Theorem 2 (c)" && c.holds.is_some()));
    let wmsr = paper(&[("twin_control.law", "wmsr"), ("twin_control.wmsr", "{ trim = 1 }")]).unwrap();
    let notes = check(&wmsr).notes.join("\n");
    assert!(notes.contains("follower 2's twin trims F = 1 on each side of the 2 value(s)"), "{notes}");
    let trim0 = paper(&[("twin_control.law", "wmsr"), ("twin_control.wmsr", "{ trim = 0 }")]).unwrap();
    assert!(!check(&trim0).notes.iter().any(|n| n.contains("W-MSR")));
}

/// Guards W-MSR where it can work: on paper-wmsr (complete graph, every
/// twin pinned, F = 1, trusted leader) the twin layer's bound after the
/// transient is the same with paper-fdi's false data as without it, while
/// the paper's law on the same graph is moved by it.
#[test]
fn wmsr_discards_false_data_where_the_graph_allows() {
    let e = embedded("paper-wmsr").unwrap();
    let load = |set: &[(&str, &str)]| {
        let o = Overrides {
            set: set.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect(),
            ..Overrides::default()
        };
        scenario::load(e.name, e.text, &o).unwrap()
    };
    let tl = |s: &Scenario| {
        let out = sim::simulate(s);
        twinlayer_core::metrics::compute(&out.rows, s.transient).tl.unwrap().max_abs_after.unwrap()
    };
    let wmsr = [("twin_control.law", "wmsr")];
    let clean = [("twin_control.law", "wmsr"), ("attack.fdi", "[]")];
    assert_eq!(tl(&load(&wmsr)).to_bits(), tl(&load(&clean)).to_bits());
    assert!(tl(&load(&[])) > tl(&load(&[("attack.fdi", "[]")])), "the paper's law does not feel the false data");
    assert!(tl(&load(&wmsr)) < tl(&load(&[])));
}
