//! The raw scenario file, exactly as serde reads it from TOML. Nothing here is
//! checked beyond TOML types and unknown fields; [`super::validate`] turns it
//! into a [`super::Scenario`].

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

fn is_false(b: &bool) -> bool {
    !*b
}

fn yes() -> bool {
    true
}

fn is_true(b: &bool) -> bool {
    *b
}

/// A scenario file (see the README's scenario reference).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Short name; run folders and run ids start with it.
    pub name: String,
    /// One line for listings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Steps k = 1..steps are computed; rows k = 0..steps are recorded.
    pub steps: u64,
    /// Seed of every random draw (random DoS).
    #[serde(default)]
    pub seed: u64,
    /// Ablation: `false` runs single-layer DMFAC on the CPL (no twins).
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub twin_layer: bool,
    /// The leader's trajectory.
    pub leader: LeaderFile,
    /// Who hears whom.
    pub topology: TopologyFile,
    /// Twin-layer gains.
    pub twin_control: ControlFile,
    /// Cyber-physical-layer gains and the attack compensator.
    pub agent_control: AgentControlFile,
    /// Values for followers that do not give their own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub follower_defaults: Option<FollowerDefaultsFile>,
    /// The followers.
    #[serde(default, rename = "follower", skip_serializing_if = "Vec::is_empty")]
    pub followers: Vec<FollowerFile>,
    /// DoS and actuation attacks.
    #[serde(default)]
    pub attack: AttackFile,
    /// Constants of the paper's assumptions, for `check` and the monitor.
    #[serde(default, skip_serializing_if = "AssumptionsFile::is_empty")]
    pub assumptions: AssumptionsFile,
    /// How results are summarised.
    #[serde(default)]
    pub metrics: MetricsFile,
    /// When a run counts as broken down.
    #[serde(default)]
    pub breakdown: BreakdownFile,
    /// Detectors, off unless given (beyond the paper).
    #[serde(default, skip_serializing_if = "DetectFile::is_empty")]
    pub detect: DetectFile,
}

/// `[detect]`: `[detect.links]` and `[detect.residual]`, each off when absent.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectFile {
    /// On every received value against its prediction 2v(k−1) − v(k−2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub links: Option<TestFile>,
    /// On each agent's r = y − ỹ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual: Option<TestFile>,
}

impl DetectFile {
    fn is_empty(&self) -> bool {
        self.links.is_none() && self.residual.is_none()
    }
}

/// One detector: σ, and a χ² test, a CUSUM or both.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TestFile {
    /// The residual's nominal scale: z = r / σ.
    pub sigma: f64,
    /// `{ window = w, threshold = h }`: alarm while Σ z² over the last w residuals > h.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chi2: Option<Chi2File>,
    /// `{ drift = b, threshold = h }`: alarm while S = max(0, S + |z| − b) > h.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cusum: Option<CusumFile>,
    /// The first step tested (default: `[metrics] transient`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<i64>,
}

/// `chi2 = { window, threshold }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chi2File {
    /// w, in residuals.
    pub window: i64,
    /// h.
    pub threshold: f64,
}

/// `cusum = { drift, threshold }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CusumFile {
    /// b.
    pub drift: f64,
    /// h.
    pub threshold: f64,
}

/// `[leader]`: exactly one of `output` or `next` (with `y0_init`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeaderFile {
    /// y_0(k) as an expression in `k`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output: Option<String>,
    /// y_0(k+1) as an expression in `y0`, `k`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub next: Option<String>,
    /// y_0(0), with `next`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y0_init: Option<f64>,
}

/// `[topology]`: explicit `hears` lists, or a generated `kind` with `n`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopologyFile {
    /// Follower id → ids it hears.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hears: Option<BTreeMap<String, Vec<i64>>>,
    /// `ring`, `line`, `star` or `complete`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<String>,
    /// Number of followers of a generated topology (ids 1..=n).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub n: Option<i64>,
    /// Generated edges one way only (i hears i−1).
    #[serde(default, skip_serializing_if = "is_false")]
    pub directed: bool,
    /// Followers that hear the leader (c_i = 1).
    #[serde(default)]
    pub pinned: Vec<i64>,
    /// Let followers have no path from the leader (Assumption 1 broken: a
    /// dropped member's neighbours may lose theirs). Checked otherwise.
    #[serde(default, skip_serializing_if = "is_false")]
    pub allow_unreachable: bool,
}

/// `[twin_control]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlFile {
    /// η.
    pub eta: f64,
    /// μ.
    pub mu: f64,
    /// γ.
    pub gamma: f64,
    /// λ.
    pub lambda: f64,
    /// Φ̂(0) (default 1, R5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phi0: Option<f64>,
    /// ε (default 1e-5, R5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub epsilon: Option<f64>,
    /// The control law: `dmfac` (default), `wmsr`, `pid` or `expr`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<String>,
    /// The gains of `law = "pid"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pid: Option<PidFile>,
    /// The trim of `law = "wmsr"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wmsr: Option<WmsrFile>,
    /// The law of `law = "expr"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expr: Option<ExprLawFile>,
    /// δ ≥ 0: event-triggered transmission, a twin sends its output only
    /// when it moved more than δ from what it last sent (any law).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trigger: Option<f64>,
}

/// A follower's own law on one layer (`[[follower]] twin_control` or
/// `agent_control`): what it gives replaces the layer's.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LawFile {
    /// As in the layer's table.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<String>,
    /// As in the layer's table.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pid: Option<PidFile>,
    /// As in the layer's table.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wmsr: Option<WmsrFile>,
    /// As in the layer's table.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expr: Option<ExprLawFile>,
    /// As in `[twin_control]` (the twin layer only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trigger: Option<f64>,
}

/// `pid = { kp, ki, kd }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidFile {
    /// K_p.
    pub kp: f64,
    /// K_i (default 0).
    #[serde(default)]
    pub ki: f64,
    /// K_d (default 0).
    #[serde(default)]
    pub kd: f64,
}

/// `wmsr = { trim }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WmsrFile {
    /// F: values discarded above and below one's own.
    pub trim: i64,
    /// Never discard the leader's value (default false: it is trimmed like any).
    #[serde(default, skip_serializing_if = "is_false")]
    pub trust_leader: bool,
}

/// `expr = { u, params }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExprLawFile {
    /// u(k) in `err`, `err1`, `y`, `u`, `phi`, `k` and the parameters.
    pub u: String,
    /// Named constants the expression may read.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub params: BTreeMap<String, f64>,
}

/// `[agent_control]`: the CPL gains and the attack compensator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentControlFile {
    /// η_c.
    pub eta: f64,
    /// μ_c.
    pub mu: f64,
    /// γ_c.
    pub gamma: f64,
    /// λ_c.
    pub lambda: f64,
    /// φ̂(0) (default 1, R5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phi0: Option<f64>,
    /// ε (default 1e-5, R5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub epsilon: Option<f64>,
    /// Ablation: `false` switches the attack compensator off (default: on
    /// with the paper's law, off with any other).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compensator: Option<bool>,
    /// γ of the compensator (default 0.4, R5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compensator_gain: Option<f64>,
    /// d̄, the bound of |Δχ| (required with the compensator).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d_bar: Option<f64>,
    /// As in `[twin_control]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<String>,
    /// As in `[twin_control]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pid: Option<PidFile>,
    /// As in `[twin_control]` (single-layer only: a tracking agent has no neighbours).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wmsr: Option<WmsrFile>,
    /// As in `[twin_control]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expr: Option<ExprLawFile>,
}

impl ControlFile {
    /// Its law's fields.
    pub fn law_file(&self) -> LawFile {
        LawFile {
            law: self.law.clone(),
            pid: self.pid,
            wmsr: self.wmsr,
            expr: self.expr.clone(),
            trigger: self.trigger,
        }
    }
}

impl AgentControlFile {
    /// Its law's fields.
    pub fn law_file(&self) -> LawFile {
        LawFile { law: self.law.clone(), pid: self.pid, wmsr: self.wmsr, expr: self.expr.clone(), trigger: None }
    }
}

impl LawFile {
    /// `own` over `self`: each field `own` gives replaces this one.
    pub fn over(&self, own: Option<&LawFile>) -> LawFile {
        let Some(own) = own else { return self.clone() };
        LawFile {
            law: own.law.clone().or_else(|| self.law.clone()),
            pid: own.pid.or(self.pid),
            wmsr: own.wmsr.or(self.wmsr),
            expr: own.expr.clone().or_else(|| self.expr.clone()),
            trigger: own.trigger.or(self.trigger),
        }
    }
}

/// `[follower_defaults]`: like a follower without `id`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowerDefaultsFile {
    /// Plant f(y, u, k).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<String>,
    /// Twin model f̃(y, u, k).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin: Option<String>,
    /// y(0) (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y0: Option<f64>,
    /// ỹ(0) (default: y0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin_y0: Option<f64>,
    /// u(0) (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u0: Option<f64>,
    /// ũ(0) (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin_u0: Option<f64>,
}

/// `[[follower]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FollowerFile {
    /// Follower id ≥ 1.
    pub id: i64,
    /// Plant f(y, u, k).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<String>,
    /// Twin model f̃(y, u, k).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin: Option<String>,
    /// y(0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y0: Option<f64>,
    /// ỹ(0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin_y0: Option<f64>,
    /// u(0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u0: Option<f64>,
    /// ũ(0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin_u0: Option<f64>,
    /// This follower's own twin-layer law (beyond the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twin_control: Option<LawFile>,
    /// This follower's own CPL law (beyond the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agent_control: Option<LawFile>,
}

/// `[attack]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttackFile {
    /// DoS on the twin layer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dos: Option<DosFile>,
    /// Actuation attacks.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub actuation: Vec<ActuationFile>,
    /// False data on links.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fdi: Vec<FdiFile>,
    /// Replays on links.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub replay: Vec<ReplayFile>,
    /// Delays on links.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub delay: Vec<DelayFile>,
    /// Random loss on links.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub loss: Vec<LossFile>,
    /// Attacks on agents' sensors.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sensor: Vec<SensorFile>,
    /// Attacks on twins' references to their agents (the TL→CPL link).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub reference: Vec<ReferenceFile>,
    /// Whether `run` passes each twin's reference and each agent's
    /// measurement through the adversary (default: when an attack above
    /// needs it); a live `ctl attack sensor|reference` needs it on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub through_adversary: Option<bool>,
}

/// `[[attack.sensor]]`: what the controllers of `followers` read of their
/// output y becomes `value`, an expression in `y`, `k` and `t` = k − from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorFile {
    /// Follower ids.
    pub followers: Vec<i64>,
    /// s(k, t, y).
    pub value: String,
    /// First attacked step (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<i64>,
    /// First step no longer attacked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until: Option<i64>,
}

/// `[[attack.reference]]`: each value v of the references twins send the
/// agents of `followers` becomes `value` (in `v`, `k`, `t`), or, with
/// `cut = true`, none arrives and the agents hold their last one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceFile {
    /// Follower ids.
    pub followers: Vec<i64>,
    /// a(k, t, v), unless `cut`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value: Option<String>,
    /// DoS on the link: nothing arrives.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cut: Option<bool>,
    /// First attacked step (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<i64>,
    /// First step no longer attacked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until: Option<i64>,
}

/// `[[attack.fdi]]`: what the links carry becomes `value`, an expression in
/// `v` (the true value), `k` and `t` = k − from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FdiFile {
    /// Links `"J->I"` (follower I hears J; 0 is the leader).
    pub links: Vec<String>,
    /// a(k, t, v).
    pub value: String,
    /// First attacked step (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<i64>,
    /// First step no longer attacked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until: Option<i64>,
}

/// `[[attack.replay]]`: the links' values over `record = [from, until)`
/// are delivered again over the attack's steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayFile {
    /// Links `"J->I"`.
    pub links: Vec<String>,
    /// The recorded steps `[from, until)`, all before the attack's `from`.
    #[serde(deserialize_with = "interval")]
    pub record: [i64; 2],
    /// Whether the recording repeats (default: played once, which ends the
    /// attack when it is over).
    #[serde(default, rename = "loop", skip_serializing_if = "is_false")]
    pub looped: bool,
    /// First replayed step.
    pub from: i64,
    /// First step no longer replayed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until: Option<i64>,
}

/// `[[attack.delay]]`: the links' values arrive `steps` steps late.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DelayFile {
    /// Links `"J->I"`.
    pub links: Vec<String>,
    /// d: a whole number, or an expression in `k` and `t` whose value is one.
    pub steps: StepsFile,
    /// First delayed step (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<i64>,
    /// First step no longer delayed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until: Option<i64>,
}

/// A number of steps: written as a whole number or as an expression.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum StepsFile {
    /// `steps = 5`.
    Whole(i64),
    /// `steps = "2 + (k > 400)"`.
    Expr(String),
}

/// `[[attack.loss]]`: each message of the links is dropped with probability `p`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossFile {
    /// Links `"J->I"`.
    pub links: Vec<String>,
    /// The probability, in [0, 1].
    pub p: f64,
    /// First step (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<i64>,
    /// First step without loss.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until: Option<i64>,
}

/// `[attack.dos]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DosFile {
    /// Explicit `[on, off)` intervals.
    #[serde(default, deserialize_with = "intervals")]
    pub intervals: Vec<[i64; 2]>,
    /// Assumption 5's bound; checked for intervals, used to draw random DoS.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub energy: Option<EnergyFile>,
    /// Draw intervals from the seed instead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub random: Option<RandomDosFile>,
    /// `hold` (default) or `use-received`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rule: Option<String>,
    /// DoS on chosen links only.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub targeted: Vec<TargetedDosFile>,
}

/// `[[attack.dos.targeted]]`: DoS on chosen twin-layer links.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetedDosFile {
    /// Links `"J->I"` (follower I hears J; 0 is the leader).
    pub links: Vec<String>,
    /// `[on, off)` intervals.
    #[serde(deserialize_with = "intervals")]
    pub intervals: Vec<[i64; 2]>,
}

/// `[on, off)` intervals, each exactly two steps (a third value was once
/// dropped without a word).
fn intervals<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<[i64; 2]>, D::Error> {
    let lists = Vec::<Vec<i64>>::deserialize(d)?;
    lists
        .into_iter()
        .map(|l| match l.as_slice() {
            [on, off] => Ok([*on, *off]),
            _ => Err(serde::de::Error::custom(format!(
                "an interval is [on, off), two steps, not {} value{}: {l:?}",
                l.len(),
                if l.len() == 1 { "" } else { "s" }
            ))),
        })
        .collect()
}

/// One `[on, off)` interval, exactly two steps.
fn interval<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[i64; 2], D::Error> {
    let l = Vec::<i64>::deserialize(d)?;
    match l.as_slice() {
        [on, off] => Ok([*on, *off]),
        _ => Err(serde::de::Error::custom(format!("an interval is [on, off), two steps, not {l:?}"))),
    }
}

/// `energy = { M = .., beta = .. }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnergyFile {
    /// M.
    #[serde(rename = "M")]
    pub m: f64,
    /// β.
    pub beta: f64,
}

/// `random = { p_start = .., length = [lo, hi], from = .., to = .. }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomDosFile {
    /// Probability that an attack starts at a free step.
    pub p_start: f64,
    /// Shortest and longest attack (inclusive).
    pub length: [i64; 2],
    /// First step an attack may start (default 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<i64>,
    /// No attack at or after this step (default: steps + 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to: Option<i64>,
}

/// `[[attack.actuation]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuationFile {
    /// The attacked follower.
    pub follower: i64,
    /// χ, an expression in `k` and `t` = k − from.
    pub signal: String,
    /// θ, the multiplicative part (ū = (1 + θ)·u + χ), an expression in `k` and `t`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<String>,
    /// First attacked step (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<i64>,
    /// First step no longer attacked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until: Option<i64>,
}

/// `[assumptions]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AssumptionsFile {
    /// b_t: |Φ| ≤ b_t on the TL (estimated from the twin models when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b_t: Option<f64>,
    /// b_c: |φ| ≤ b_c on the CPL (estimated from the plants when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b_c: Option<f64>,
    /// α_1 < 1: the TL error's contraction without DoS.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha1: Option<f64>,
    /// α_2 > 1: its growth under DoS.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha2: Option<f64>,
    /// The range of y over which b_t, b_c are estimated (default: the
    /// leader's range widened by half its span on each side).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub operating_range: Option<[f64; 2]>,
}

impl AssumptionsFile {
    fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

/// `[metrics]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricsFile {
    /// First step counted as after the transient (default 200).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transient: Option<i64>,
    /// The bounds after the transient that the scenario's source claims
    /// (a paper's), for comparison: `sweep` marks them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub claimed: Option<ClaimedFile>,
}

/// `[metrics] claimed = { tl = …, cpl = … }`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClaimedFile {
    /// The twin layer's bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tl: Option<f64>,
    /// The cyber-physical layer's bound.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpl: Option<f64>,
}

/// `[breakdown]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BreakdownFile {
    /// |value| above this stops the run (default 1e6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub divergence_bound: Option<f64>,
    /// A model denominator below this stops the run (default 1e-9).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_denominator: Option<f64>,
}
