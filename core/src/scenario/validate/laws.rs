//! The control laws of `[twin_control]`, `[agent_control]` and each
//! follower's own (`[[follower]] twin_control` / `agent_control`).

use super::{Checker, Seg};
use crate::expr::{self, Expr};
use crate::law::{EXPR_VARS, Law, Pid};
use crate::scenario::file::{LawFile, ScenarioFile};
use crate::topology::FollowerId;

/// The names `law` takes.
pub const NAMES: [&str; 4] = ["dmfac", "wmsr", "pid", "expr"];

/// A W-MSR trim beyond any sensible in-degree.
const MAX_TRIM: i64 = 1 << 16;

/// Which layer a law runs on, for what it may be.
#[derive(Clone, Copy, PartialEq)]
pub(super) enum Layer {
    Twin,
    /// The CPL; `consensus` when the twin layer is off.
    Agent {
        consensus: bool,
    },
}

impl Layer {
    fn section(self) -> &'static str {
        match self {
            Self::Twin => "twin_control",
            Self::Agent { .. } => "agent_control",
        }
    }
}

/// A follower's laws: its twin's and its agent's, and its twin's
/// transmission threshold δ (event-triggered, when given).
pub(super) struct Laws {
    pub twin: Law,
    pub agent: Law,
    pub trigger: Option<f64>,
}

/// Each follower's laws, in `ids` order: the layer's, or the follower's own
/// where it gives one. `None` after an error (said).
pub(super) fn laws(c: &mut Checker<'_>, f: &ScenarioFile, ids: &[FollowerId]) -> Option<Vec<Laws>> {
    let agent = Layer::Agent { consensus: !f.twin_layer };
    let tl_file = f.twin_control.law_file();
    let cpl_file = f.agent_control.law_file();
    let tl = law(c, &[Seg::Key("twin_control")], &tl_file, Layer::Twin);
    let cpl = law(c, &[Seg::Key("agent_control")], &cpl_file, agent);
    let tl_trigger = trigger(c, &[Seg::Key("twin_control")], tl_file.trigger);
    let by_id: std::collections::BTreeMap<i64, usize> =
        f.followers.iter().enumerate().map(|(i, fl)| (fl.id, i)).collect();
    let mut out = Vec::with_capacity(ids.len());
    for &id in ids {
        let entry = by_id.get(&i64::from(id)).map(|&i| (i, &f.followers[i]));
        let own = |layer: Layer| {
            entry.and_then(|(i, fl)| match layer {
                Layer::Twin => Some((i, fl.twin_control.as_ref()?)),
                Layer::Agent { .. } => Some((i, fl.agent_control.as_ref()?)),
            })
        };
        let at = |i: usize, layer: Layer| [Seg::Key("follower"), Seg::Index(i), Seg::Key(layer.section())];
        let pick = |c: &mut Checker<'_>, layer: Layer, base: &LawFile, given: &Option<Law>| match own(layer) {
            Some((i, own)) => law(c, &at(i, layer), &base.over(Some(own)), layer),
            None => given.clone(),
        };
        let twin = pick(c, Layer::Twin, &tl_file, &tl);
        let agent_law = pick(c, agent, &cpl_file, &cpl);
        let trigger = match own(Layer::Twin) {
            Some((i, own)) if own.trigger.is_some() => trigger(c, &at(i, Layer::Twin), own.trigger),
            _ => tl_trigger,
        };
        if let Some((i, own)) = own(agent)
            && own.trigger.is_some()
        {
            let field = [&at(i, agent)[..], &[Seg::Key("trigger")]].concat();
            c.err(&field, "`trigger` is the twin layer's (a twin's transmissions): give it in `twin_control`");
        }
        out.push(twin.zip(agent_law).map(|(twin, agent)| Laws { twin, agent, trigger: trigger.flatten() }));
    }
    out.into_iter().collect()
}

/// δ of `at.trigger`, checked: `Some(None)` when absent, `None` after an error.
fn trigger(c: &mut Checker<'_>, at: &[Seg<'_>], given: Option<f64>) -> Option<Option<f64>> {
    match given {
        Some(d) if !(d.is_finite() && d >= 0.0) => {
            let field = [at, &[Seg::Key("trigger")]].concat();
            c.err(&field, format!("the transmission threshold δ must be a finite number ≥ 0, not {d}"));
            None
        }
        d => Some(d),
    }
}

/// One law from its fields at `at`.
fn law(c: &mut Checker<'_>, at: &[Seg<'_>], file: &LawFile, layer: Layer) -> Option<Law> {
    let field = |name: &'static str| [at, &[Seg::Key(name)]].concat();
    let name = file.law.as_deref().unwrap_or("dmfac");
    let needs = |c: &mut Checker<'_>, table: &str, example: &str| {
        c.err(&field("law"), format!("law = \"{name}\" needs `{table} = {example}` beside it"));
        None
    };
    match name {
        "dmfac" => Some(Law::Dmfac),
        "wmsr" => {
            if layer == (Layer::Agent { consensus: false }) {
                c.err(
                    &field("law"),
                    "wmsr trims neighbours' values, and an agent that tracks its twin has none: use it on the twin layer, or set `twin_layer = false`",
                );
                return None;
            }
            let Some(w) = file.wmsr else { return needs(c, "wmsr", "{ trim = 1 }") };
            if !(0..=MAX_TRIM).contains(&w.trim) {
                c.err(&field("wmsr"), format!("trim must be from 0 to {MAX_TRIM}, not {}", w.trim));
                return None;
            }
            Some(Law::Wmsr { trim: w.trim as usize, trust_leader: w.trust_leader })
        }
        "pid" => {
            let Some(p) = file.pid else { return needs(c, "pid", "{ kp = 0.3, ki = 0.01, kd = 0.0 }") };
            let table = field("pid");
            let mut ok = true;
            for (key, v) in [("kp", p.kp), ("ki", p.ki), ("kd", p.kd)] {
                if !v.is_finite() {
                    c.err(&[&table[..], &[Seg::Key(key)]].concat(), format!("must be a finite number, not {v}"));
                    ok = false;
                }
            }
            ok.then_some(Law::Pid(Pid { kp: p.kp, ki: p.ki, kd: p.kd }))
        }
        "expr" => {
            let Some(e) = &file.expr else { return needs(c, "expr", "{ u = \"u + kp*err\", params = { kp = 0.3 } }") };
            let table = field("expr");
            let mut ok = true;
            for (key, v) in &e.params {
                let at = [&table[..], &[Seg::Key("params"), Seg::Key(key)]].concat();
                let why = if EXPR_VARS.contains(&key.as_str()) {
                    Some(format!("`{key}` is one of the law's variables ({})", EXPR_VARS.join(", ")))
                } else if !expr::is_name(key) {
                    Some(format!("`{key}` is not a name an expression can read (letters, digits, `_`)"))
                } else if expr::is_reserved(key) {
                    Some(format!("`{key}` is a function or constant of expressions"))
                } else if !v.is_finite() {
                    Some(format!("must be a finite number, not {v}"))
                } else {
                    None
                };
                if let Some(why) = why {
                    c.err(&at, why);
                    ok = false;
                }
            }
            let params: Vec<(String, f64)> = e.params.iter().map(|(k, v)| (k.clone(), *v)).collect();
            let vars = EXPR_VARS;
            match Expr::parse_with(&e.u, &vars, &params) {
                Ok(f) if ok => Some(Law::Expr(f)),
                Ok(_) => None,
                Err(why) => {
                    c.err(&[&table[..], &[Seg::Key("u")]].concat(), format!("in `{}`: {why}", e.u));
                    None
                }
            }
        }
        other => {
            let hint =
                crate::scenario::closest(other, NAMES).map(|n| format!("; did you mean `{n}`?")).unwrap_or_default();
            c.err(&field("law"), format!("unknown law `{other}`: one of {}{hint}", NAMES.join(", ")));
            None
        }
    }
}
