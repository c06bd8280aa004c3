//! `twinlayer check`: the paper's sufficient conditions (Theorems 1 and 2)
//! evaluated for a scenario, with the constants b_t, b_c taken from the file or
//! estimated from the models over the operating range.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::breakdown::Layer;
use crate::expr::Expr;
use crate::leader::LeaderModel;
use crate::scenario::Scenario;
use crate::topology::FollowerId;

/// Points per axis of the grid b_t, b_c and the control direction are sampled on.
const GRID: usize = 201;

/// Where a constant came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "kebab-case")]
pub enum Bound {
    /// Given in `[assumptions]`.
    Given {
        /// The value.
        value: f64,
    },
    /// max |∂f/∂u| over y, u in the operating range.
    Estimated {
        /// The value (infinite when a model has a pole in the range).
        value: f64,
        /// The follower whose model attains it.
        follower: FollowerId,
        /// At which y.
        y: f64,
    },
}

impl Bound {
    /// The number.
    pub fn value(&self) -> f64 {
        match self {
            Self::Given { value } | Self::Estimated { value, .. } => *value,
        }
    }
}

/// One condition of the paper, evaluated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Condition {
    /// Where the paper states it.
    pub source: String,
    /// The condition as written.
    pub condition: String,
    /// The left-hand side's value, when it can be computed.
    pub value: Option<f64>,
    /// Whether it holds (`None`: not evaluated, see `note`).
    pub holds: Option<bool>,
    /// How it was evaluated, or why not.
    pub note: String,
}

/// Every condition's short stable name (a column of `sweep.csv`) and the
/// layer it is about, by its source.
const NAMES: [(&str, &str, Layer); 8] = [
    ("Theorem 1 (a)", "t1a", Layer::Tl),
    ("Theorem 1 (b)", "t1b", Layer::Tl),
    ("Theorem 1", "t1", Layer::Tl),
    ("eq. (16) and the twin's control law", "eq16", Layer::Tl),
    ("Theorem 2 (c)", "t2c", Layer::Cpl),
    ("Theorem 2, proof (R6)", "r6", Layer::Cpl),
    ("the compensator's gain bound", "compensator", Layer::Cpl),
    ("Theorem 2", "t2", Layer::Cpl),
];

impl Condition {
    /// Its short stable name: `t1a`, `t1b`, `eq16`, `t2c`, `r6`,
    /// `compensator` (`t1`, `t2` where a theorem does not apply).
    pub fn id(&self) -> &'static str {
        NAMES.iter().find(|n| n.0 == self.source).map_or("other", |n| n.1)
    }

    /// The layer whose bound it is a condition of: the twin layer's
    /// (Theorem 1, eq. 16) or the cyber-physical layer's (Theorem 2, R6,
    /// the compensator's gain).
    pub fn layer(&self) -> Layer {
        NAMES.iter().find(|n| n.0 == self.source).map_or(Layer::Cpl, |n| n.2)
    }
}

/// A sign change of a model's control direction found in the operating range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DirectionProblem {
    /// Which follower.
    pub follower: FollowerId,
    /// `plant` or `twin`.
    pub model: String,
    /// A y at which ∂f/∂u has the wrong sign (or is not finite).
    pub y: f64,
    /// The derivative there.
    pub derivative: f64,
}

/// What `check` found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckReport {
    /// The range of y (and u) the models were sampled on.
    pub operating_range: [f64; 2],
    /// b_t (absent with the twin layer off).
    pub b_t: Option<Bound>,
    /// b_c.
    pub b_c: Bound,
    /// The theorem conditions.
    pub conditions: Vec<Condition>,
    /// Control-direction sign changes in the range (Assumptions 4 and 7).
    pub direction_problems: Vec<DirectionProblem>,
    /// Other observations.
    pub notes: Vec<String>,
}

/// The range y0 covers over the run, widened by half its span on each side.
pub fn default_operating_range(s: &Scenario) -> [f64; 2] {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut state = s.leader.initial(&s.limits).ok();
    while let Some(st) = state {
        lo = lo.min(st.y0);
        hi = hi.max(st.y0);
        if st.k >= s.steps {
            break;
        }
        state = s.leader.step(&st, &s.limits).ok();
    }
    for f in &s.followers {
        lo = lo.min(f.y0).min(f.twin_y0);
        hi = hi.max(f.y0).max(f.twin_y0);
    }
    let half = ((hi - lo) / 2.0).max(0.5);
    [lo - half, hi + half]
}

fn grid(range: [f64; 2]) -> impl Iterator<Item = f64> {
    (0..GRID).map(move |i| range[0] + (range[1] - range[0]) * i as f64 / (GRID - 1) as f64)
}

/// max |∂f/∂u| over the grid, and where; non-finite derivatives count as ∞.
fn estimate(models: &[(FollowerId, Expr)], range: [f64; 2]) -> (f64, FollowerId, f64) {
    let mut best = (0.0, models.first().map_or(0, |m| m.0), range[0]);
    for (id, d) in models {
        for y in grid(range) {
            for u in grid(range).step_by(20) {
                let v = d.eval(&[y, u, 0.0]).abs();
                let v = if v.is_finite() { v } else { f64::INFINITY };
                if v > best.0 {
                    best = (v, *id, y);
                }
            }
        }
    }
    best
}

fn direction_problems(models: &[(FollowerId, Expr)], kind: &str, sign: f64, range: [f64; 2]) -> Vec<DirectionProblem> {
    let mut out = Vec::new();
    for (id, d) in models {
        let bad = grid(range).flat_map(|y| grid(range).step_by(20).map(move |u| (y, u))).find_map(|(y, u)| {
            let v = d.eval(&[y, u, 0.0]);
            let right_sign = v * sign > 0.0;
            (!right_sign).then_some((y, v))
        });
        if let Some((y, derivative)) = bad {
            out.push(DirectionProblem { follower: *id, model: kind.into(), y, derivative });
        }
    }
    out
}

/// Evaluates the paper's conditions for `s`.
pub fn check(s: &Scenario) -> CheckReport {
    let range = s.assumptions.operating_range.unwrap_or_else(|| default_operating_range(s));
    let plants: Vec<(FollowerId, Expr)> = s.followers.iter().map(|f| (f.id, f.plant.derivative("u"))).collect();
    let twins: Vec<(FollowerId, Expr)> =
        s.followers.iter().filter_map(|f| f.twin.as_ref().map(|t| (f.id, t.derivative("u")))).collect();
    let bound = |given: Option<f64>, models: &[(FollowerId, Expr)]| match given {
        Some(value) => Bound::Given { value },
        None => {
            let (value, follower, y) = estimate(models, range);
            Bound::Estimated { value, follower, y }
        }
    };
    let b_c = bound(s.assumptions.b_c, &plants);
    let b_t = s.twin_layer.then(|| bound(s.assumptions.b_t, &twins));
    let mut direction = direction_problems(&plants, "plant", s.agent_gains.phi0.signum(), range);
    direction.extend(direction_problems(&twins, "twin", s.twin_gains.phi0.signum(), range));

    let conditions = conditions(s, b_t.as_ref(), &b_c);
    let notes = notes(s);
    CheckReport { operating_range: range, b_t, b_c, conditions, direction_problems: direction, notes }
}

/// Every theorem condition of `s`, with its value, given the PPD bounds.
fn conditions(s: &Scenario, b_t: Option<&Bound>, b_c: &Bound) -> Vec<Condition> {
    let mut conditions = Vec::new();
    let tg = s.twin_gains;
    let ag = s.agent_gains;
    let degree = s.topology.max_in_degree() as f64;
    let tl_other = s.twin_layer.then(|| other_laws(s, true)).flatten();
    let cpl_other = other_laws(s, false);
    match b_t {
        Some(_) if tl_other.is_some() => conditions.push(not_applicable("Theorem 1", tl_other.as_deref())),
        Some(b) => {
            let v = b.value() * tg.gamma * degree / (2.0 * tg.lambda.sqrt());
            conditions.push(Condition {
                source: "Theorem 1 (a)".into(),
                condition: "b_t·γ_t·max_i(Σ_j a_ij + c_i) / (2√λ_t) < 1".into(),
                value: v.is_finite().then_some(v),
                holds: Some(v < 1.0),
                note: format!(
                    "b_t = {:.4}, γ_t = {}, max in-degree = {degree}, λ_t = {}",
                    b.value(),
                    tg.gamma,
                    tg.lambda
                ),
            });
        }
        None => conditions.push(Condition {
            source: "Theorem 1".into(),
            condition: "(twin layer)".into(),
            value: None,
            holds: None,
            note:
                "the twin layer is off (single-layer ablation): Theorem 1 does not apply, and DoS hits the CPL directly"
                    .into(),
        }),
    }
    if tl_other.is_none() {
        conditions.push(dos_condition(s));
    }
    if cpl_other.is_some() {
        conditions.push(not_applicable("Theorem 2", cpl_other.as_deref()));
        return conditions;
    }
    let v = ag.gamma * b_c.value() / (2.0 * ag.lambda.sqrt());
    conditions.push(Condition {
        source: "Theorem 2 (c)".into(),
        condition: "0 < γ_c·b_c / (2√λ_c) < 1".into(),
        value: v.is_finite().then_some(v),
        holds: Some(v > 0.0 && v < 1.0),
        note: format!("b_c = {:.4}, γ_c = {}, λ_c = {}", b_c.value(), ag.gamma, ag.lambda),
    });
    conditions.push(Condition {
        source: "Theorem 2, proof (R6)".into(),
        condition: "0 < η_c < 1".into(),
        value: Some(ag.eta),
        holds: Some(ag.eta > 0.0 && ag.eta < 1.0),
        note: "the paper's simulation uses η_c = 1, which its proof excludes".into(),
    });
    if let Some(c) = s.compensator {
        conditions.push(Condition {
            source: "the compensator's gain bound".into(),
            condition: "0 < γ < γ_c".into(),
            value: Some(c.gain),
            holds: Some(c.gain > 0.0 && c.gain < ag.gamma),
            note: format!("compensator gain γ = {}, γ_c = {}", c.gain, ag.gamma),
        });
    }
    if s.twin_layer && tl_other.is_none() {
        conditions.push(Condition {
            source: "eq. (16) and the twin's control law".into(),
            condition: "η_t ≤ 1 and γ_t < 1".into(),
            value: None,
            holds: Some(tg.eta <= 1.0 && tg.gamma < 1.0),
            note: format!("η_t = {}, γ_t = {}", tg.eta, tg.gamma),
        });
    }
    conditions
}

/// Which followers run another law than the paper's on the twin layer
/// (`twin`) or the CPL, as "follower(s) 2, 3 run pid", if any do.
fn other_laws(s: &Scenario, twin: bool) -> Option<String> {
    let mut by: BTreeMap<&'static str, Vec<String>> = BTreeMap::new();
    for f in &s.followers {
        let law = if twin { &f.twin_law } else { &f.agent_law };
        if !law.is_papers() {
            by.entry(law.name()).or_default().push(f.id.to_string());
        }
    }
    let parts: Vec<String> =
        by.into_iter().map(|(law, ids)| format!("follower(s) {} run {law}", ids.join(", "))).collect();
    (!parts.is_empty()).then(|| parts.join("; "))
}

/// A theorem that does not apply, because some followers run another law.
fn not_applicable(theorem: &str, why: Option<&str>) -> Condition {
    Condition {
        source: theorem.into(),
        condition: "(the paper's law)".into(),
        value: None,
        holds: None,
        note: format!(
            "does not apply: {}, and {theorem} is about the paper's DMFAC law",
            why.unwrap_or("another law runs")
        ),
    }
}

/// The W-MSR trim against what each follower hears: trimming F on each
/// side needs at least 2F + 1 values (a necessary condition of resilient
/// consensus; sufficient ones are about the graph's robustness).
fn wmsr_notes(s: &Scenario) -> Vec<String> {
    let mut notes = Vec::new();
    for (i, f) in s.followers.iter().enumerate() {
        for (layer, law, on) in [("twin", &f.twin_law, s.twin_layer), ("agent", &f.agent_law, !s.twin_layer)] {
            if let (crate::law::Law::Wmsr { trim, trust_leader }, true) = (law, on) {
                let heard = s.topology.in_degree(i) - usize::from(*trust_leader && s.topology.pinned(i));
                if heard < 2 * trim + 1 {
                    notes.push(format!(
                        "W-MSR on follower {}'s {layer} trims F = {trim} on each side of the {heard} value(s) it trims among (a trusted leader's aside): fewer than 2F + 1 = {}, so it can discard all of them.",
                        f.id,
                        2 * trim + 1
                    ));
                }
            }
        }
    }
    notes
}

/// What `check` says beside the conditions: Assumption 1, the attacks, the leader.
fn notes(s: &Scenario) -> Vec<String> {
    let mut notes = Vec::new();
    let lost = s.topology.unreachable();
    notes.push(if lost.is_empty() {
        format!(
            "Assumption 1 holds: every follower has a path from the leader ({} pinned of {}).",
            s.topology.pinned_ids().len(),
            s.len()
        )
    } else {
        let ids: Vec<String> = lost.iter().map(|i| i.to_string()).collect();
        format!(
            "Assumption 1 fails (allowed by topology.allow_unreachable): follower(s) {} have no path from the leader, so neither theorem covers them.",
            ids.join(", ")
        )
    });
    notes.extend(attack_notes(s));
    notes.extend(wmsr_notes(s));
    if matches!(s.leader, LeaderModel::Dynamics { .. }) {
        notes.push("The leader is given by dynamics; its range was found by iterating them.".into());
    }
    notes
}

fn dos_condition(s: &Scenario) -> Condition {
    let source = "Theorem 1 (b)".to_string();
    let condition = "β < −ln α_1 / (ln α_2 − ln α_1) < 1".to_string();
    let (Some(a1), Some(a2)) = (s.assumptions.alpha1, s.assumptions.alpha2) else {
        return Condition {
            source,
            condition,
            value: None,
            holds: None,
            note: "not evaluated: give assumptions.alpha1 and alpha2 (the paper reads them off its simulation)".into(),
        };
    };
    let ratio = -a1.ln() / (a2.ln() - a1.ln());
    match s.energy {
        Some(e) => Condition {
            source,
            condition,
            value: Some(ratio),
            holds: Some(e.beta < ratio && ratio < 1.0),
            note: format!("β = {}, α_1 = {a1}, α_2 = {a2}", e.beta),
        },
        None => Condition {
            source,
            condition,
            value: Some(ratio),
            holds: None,
            note: "no energy bound given (attack.dos.energy), so β is unknown".into(),
        },
    }
}

/// What an attack on links leaves of the paper's assumptions.
fn link_attack_note(a: &crate::tamper::LinkAttack) -> String {
    use crate::tamper::Tamper;
    let until = a.until.map_or_else(|| "the end".to_owned(), |u| u.to_string());
    let leaves = match a.tamper {
        Tamper::FalseData(_) => {
            "No assumption of the paper covers false data on a link: Theorem 1 assumes a twin receives what its neighbours sent, so its bounds do not hold while it acts."
        }
        Tamper::Replay { .. } => {
            "No assumption of the paper covers a replay: Theorem 1 assumes a twin receives the values of the step, so its bounds do not hold while it acts."
        }
        Tamper::Delay { .. } => {
            "No assumption of the paper covers delays: Theorem 1 assumes synchronous delivery; before anything arrives a twin holds ũ as under DoS, but the delayed values themselves are outside the theorem."
        }
        Tamper::Loss { .. } => {
            "A lost message is handled by the DoS rule at the receiver, but loss is random and outside Assumption 5's energy bound, so condition 1(b) does not account for it."
        }
    };
    format!("{} for k in [{}, {until}) (beyond the paper). {leaves}", a.describe(), a.from)
}

/// What an attack on readings leaves of the paper's assumptions.
fn reading_attack_note(a: &crate::cpl_attack::CplAttack) -> String {
    use crate::cpl_attack::CplTamper;
    let until = a.until.map_or_else(|| "the end".to_owned(), |u| u.to_string());
    let leaves = match a.tamper {
        CplTamper::Sensor(_) => {
            "No assumption of the paper covers a sensor attack: Theorem 2 assumes the controller measures y, so the CPL bound holds for what it reads, not for the plant, while it acts. The twin layer (Theorem 1) is untouched."
        }
        CplTamper::Reference(_) => {
            "R9 leaves the TL→CPL link unattacked: with false data on it, Theorem 2 bounds the agent's distance to what it receives, not to its twin, while it acts. The twin layer is untouched."
        }
        CplTamper::Cut => {
            "R9 leaves the TL→CPL link unattacked: while it is cut the agent holds its last reference, a constant target outside Theorem 2's tracking of ỹ(k+1). The twin layer is untouched."
        }
    };
    format!("{} for k in [{}, {until}) (beyond the paper). {leaves}", a.describe(), a.from)
}

fn attack_notes(s: &Scenario) -> Vec<String> {
    let mut notes = Vec::new();
    let dos = &s.attack.dos;
    if !dos.intervals().is_empty() {
        let share = dos.share(s.steps);
        notes.push(format!(
            "DoS: {} interval(s), {:.1}% of steps{}.",
            dos.intervals().len(),
            100.0 * share,
            match s.energy {
                Some(e) => format!(", within the energy bound M = {}, β = {}", e.m, e.beta),
                None => String::new(),
            }
        ));
    }
    if !s.attack.targeted.is_empty() {
        let links: Vec<String> = s
            .attack
            .targeted
            .iter()
            .flat_map(|t| t.links.iter().map(|l| l.to_string()))
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .collect();
        let share = s.attack.union().share(s.steps);
        notes.push(format!(
            "Per-link DoS on {} (beyond the paper): with every link's attacks, {:.1}% of steps are attacked somewhere.",
            links.join(", "),
            100.0 * share
        ));
        notes.push(match s.attack.rule {
            crate::attacker::DosRule::Hold => "Rule `hold`: a twin holds ũ while any of its links is cut, so each twin has its own ψ_i. Theorem 1 is proved for the paper's common DoS; Assumption 5 (and so condition 1(b)) is checked on the union of attacked steps, a conservative reading the proof does not cover. Theorem 2 does not depend on DoS.".to_owned(),
            crate::attacker::DosRule::UseReceived => "Rule `use-received`: ξ̃ comes from the links that delivered, a time-varying graph outside Theorem 1, whose conditions above then do not apply to the twin layer. Theorem 2 does not depend on DoS.".to_owned(),
        });
    }
    notes.extend(s.attack.links.attacks().iter().map(link_attack_note));
    notes.extend(s.attack.cpl.attacks.iter().map(reading_attack_note));
    for (i, segments) in s.attack.actuation.iter().enumerate() {
        if segments.is_empty() {
            continue;
        }
        let id = s.attack.ids[i];
        if let Some(a) = segments.iter().find(|a| a.gain.is_some()) {
            notes.push(format!(
                "Multiplicative actuation attack on follower {id} from k = {} (beyond the paper): ū = (1 + θ)·u + χ. Assumption 6 bounds |Δχ| only; the attack is then θu + χ, covered only while |Δ(θu + χ)| < d̄, which depends on u and is not known before the run.",
                a.from
            ));
        }
        let chi = |k| s.attack.chi(i, k);
        if chi(0) != 0.0 {
            notes.push(format!("Assumption 6: χ_{id}(0) = {} ≠ 0 (attacks should grow from zero).", chi(0)));
        }
        if let Some(c) = s.compensator {
            let worst = (1..=s.steps)
                .map(|k| ((chi(k) - chi(k - 1)).abs(), k))
                .fold((0.0, 0), |b, x| if x.0 > b.0 { x } else { b });
            if worst.0 >= c.d_bar {
                notes.push(format!(
                    "Assumption 6: |Δχ_{id}| = {:.4} at k = {} is not below d̄ = {}.",
                    worst.0, worst.1, c.d_bar
                ));
            }
        }
    }
    notes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{self, Overrides};

    /// Guards the conditions' names and layers (a sweep's columns, the heat
    /// maps' lines): every condition of every shipped scenario, with the
    /// twin layer off and with other laws too, has a name of the table,
    /// none twice in one check.
    #[test]
    fn every_condition_has_a_name_and_a_layer() {
        let set = |k: &str, v: &str| (k.to_owned(), v.to_owned());
        let variants = [
            vec![],
            vec![set("twin_layer", "false")],
            vec![
                set("twin_control.law", "\"pid\""),
                set("twin_control.pid", "{ kp = 0.1, ki = 0.2 }"),
                set("agent_control.law", "\"pid\""),
                set("agent_control.pid", "{ kp = 0.3, ki = 0.3 }"),
            ],
        ];
        for v in &variants {
            let mut checked = 0;
            for e in scenario::EMBEDDED {
                let o = Overrides { set: v.clone(), ..Default::default() };
                let Ok(s) = scenario::load(e.name, e.text, &o) else { continue };
                checked += 1;
                let report = check(&s);
                let mut ids: Vec<&str> = report.conditions.iter().map(Condition::id).collect();
                assert!(!ids.contains(&"other"), "{}: {:?}", e.name, report.conditions);
                let n = ids.len();
                ids.sort_unstable();
                ids.dedup();
                assert_eq!(ids.len(), n, "{}: a name twice", e.name);
                for c in &report.conditions {
                    let tl = c.source.starts_with("Theorem 1") || c.source.starts_with("eq. (16)");
                    assert_eq!(c.layer() == Layer::Tl, tl, "{}: {}", e.name, c.source);
                }
            }
            assert!(checked >= 3, "{v:?}: only {checked} scenarios load");
        }
    }
}
