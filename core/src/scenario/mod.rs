//! Scenarios: the TOML file format, its validation into [`Scenario`], and the
//! scenarios shipped inside the binary.
//!
//! A raw [`ScenarioFile`] becomes a [`Scenario`] only through [`load`], which
//! reports every problem at once, each with file, line, column and field.
//! Nothing else in twinlayer sees an unvalidated value.

pub mod file;
mod overrides;
mod spans;
mod validate;

pub use validate::{MAX_FOLLOWERS, MAX_LINKS, MAX_ROWS, MAX_STEPS};

use std::fmt;

pub use file::ScenarioFile;
pub use overrides::{MAX_PATH_STEPS, PathError, PathFault, check_path, split_assignment};
use serde::{Deserialize, Serialize};
pub use spans::Location;

use crate::agent::AgentConfig;
use crate::attacker::AttackModel;
use crate::breakdown::{Layer, Limits};
use crate::detect::{self, Channel, Watching};
use crate::dos::{EnergyBound, RandomDos};
use crate::expr::Expr;
use crate::law::Law;
use crate::leader::LeaderModel;
use crate::mfac::{Compensator, Gains};
use crate::topology::{FollowerId, Topology};
use crate::twin::TwinConfig;

/// Variables of plant and twin models.
pub const MODEL_VARS: &[&str] = &["y", "u", "k"];
/// Variables of a leader given as an output.
pub const LEADER_OUTPUT_VARS: &[&str] = &["k"];
/// Variables of a leader given as dynamics.
pub const LEADER_NEXT_VARS: &[&str] = &["y0", "k"];
/// Variables of an actuation attack signal.
pub const SIGNAL_VARS: &[&str] = &["k", "t"];

/// One follower as validated: both models compiled, initial values filled in.
#[derive(Debug, Clone, PartialEq)]
pub struct Follower {
    /// Its id.
    pub id: FollowerId,
    /// f(y, u, k).
    pub plant: Expr,
    /// f̃(y, u, k), absent when the twin layer is off.
    pub twin: Option<Expr>,
    /// y(0).
    pub y0: f64,
    /// ỹ(0).
    pub twin_y0: f64,
    /// u(0).
    pub u0: f64,
    /// ũ(0).
    pub twin_u0: f64,
    /// Its twin's control law.
    pub twin_law: Law,
    /// Its agent's control law.
    pub agent_law: Law,
    /// δ of its twin's event-triggered transmission, if on.
    pub trigger: Option<f64>,
}

/// The constants of the paper's assumptions, as given in the file.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Assumptions {
    /// b_t.
    pub b_t: Option<f64>,
    /// b_c.
    pub b_c: Option<f64>,
    /// α_1.
    pub alpha1: Option<f64>,
    /// α_2.
    pub alpha2: Option<f64>,
    /// Range of y for estimating b_t, b_c.
    pub operating_range: Option<[f64; 2]>,
}

/// A validated scenario. Built only by [`load`].
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Name.
    pub name: String,
    /// Steps k = 1..=steps.
    pub steps: u64,
    /// Seed.
    pub seed: u64,
    /// Whether the twin layer runs (false: single-layer ablation).
    pub twin_layer: bool,
    /// The leader.
    pub leader: LeaderModel,
    /// Followers in id order (index i ↔ `topology.ids()[i]`).
    pub followers: Vec<Follower>,
    /// The graph.
    pub topology: Topology,
    /// TL gains.
    pub twin_gains: Gains,
    /// CPL gains.
    pub agent_gains: Gains,
    /// The attack compensator, if on.
    pub compensator: Option<Compensator>,
    /// DoS and actuation attacks.
    pub attack: AttackModel,
    /// DoS energy bound, if given.
    pub energy: Option<EnergyBound>,
    /// How the DoS intervals were drawn, if they were.
    pub random_dos: Option<RandomDos>,
    /// Assumption constants.
    pub assumptions: Assumptions,
    /// First step after the transient.
    pub transient: u64,
    /// The bounds after the transient the scenario's source claims (TL, CPL).
    pub claimed: file::ClaimedFile,
    /// Breakdown limits.
    pub limits: Limits,
    /// The detectors (beyond the paper), each off when `None`.
    pub detect: crate::detect::Detectors,
    /// The scenario with everything explicit: defaults filled in, generated
    /// topology and random DoS written out. Running it gives the same result.
    pub resolved: ScenarioFile,
}

impl Scenario {
    /// Number of followers.
    pub fn len(&self) -> usize {
        self.followers.len()
    }

    /// Whether there are no followers (never true for a validated scenario).
    pub fn is_empty(&self) -> bool {
        self.followers.is_empty()
    }

    /// Twin i's configuration.
    pub fn twin_config(&self, i: usize) -> Option<TwinConfig> {
        let f = &self.followers[i];
        Some(TwinConfig {
            id: f.id,
            model: f.twin.clone()?,
            gains: self.twin_gains,
            law: f.twin_law.clone(),
            trigger: f.trigger,
            pinned: self.topology.pinned(i),
            rule: self.attack.rule,
            limits: self.limits,
            detect: self.detect.links.map(|test| Watching { test, channels: self.topology.in_degree(i) }),
        })
    }

    /// Agent i's configuration.
    pub fn agent_config(&self, i: usize) -> AgentConfig {
        use crate::agent::AgentMode;
        let f = &self.followers[i];
        AgentConfig {
            id: f.id,
            plant: f.plant.clone(),
            gains: self.agent_gains,
            law: f.agent_law.clone(),
            compensator: if f.agent_law.is_papers() { self.compensator } else { None },
            mode: if self.twin_layer {
                AgentMode::TrackTwin
            } else {
                AgentMode::Consensus { pinned: self.topology.pinned(i), rule: self.attack.rule }
            },
            limits: self.limits,
            detect: if self.twin_layer {
                self.detect.residual.map(|test| Watching { test, channels: 1 })
            } else {
                self.detect.links.map(|test| Watching { test, channels: self.topology.in_degree(i) })
            },
        }
    }

    /// The channels follower `i`'s twin (TL) and agent (CPL) watch, in
    /// their watches' order (none for a detector that is off).
    pub fn watched(&self, i: usize) -> (Vec<Channel>, Vec<Channel>) {
        let topo = &self.topology;
        let tl = if self.twin_layer && self.detect.links.is_some() {
            detect::channels(topo, i, Layer::Tl, true)
        } else {
            Vec::new()
        };
        let cpl = match (self.twin_layer, self.detect.residual, self.detect.links) {
            (true, Some(_), _) => detect::channels(topo, i, Layer::Cpl, false),
            (false, _, Some(_)) => detect::channels(topo, i, Layer::Cpl, true),
            _ => Vec::new(),
        };
        (tl, cpl)
    }

    /// The lengths of follower `i`'s twin's and agent's watches ([`crate::detect`]):
    /// what a state reported by them must hold.
    pub fn watch_lens(&self, i: usize) -> (usize, usize) {
        let (tl, cpl) = self.tests();
        let links = self.topology.in_degree(i);
        let cpl_channels = if self.twin_layer { 1 } else { links };
        (tl.map_or(0, |t| links * t.stride()), cpl.map_or(0, |t| cpl_channels * t.stride()))
    }

    /// The lengths of follower `i`'s twin's and agent's law memories: where
    /// their detectors' memories start in their states' `memory`.
    pub fn law_lens(&self, i: usize) -> (usize, usize) {
        let f = &self.followers[i];
        (f.twin_law.memory_len(), f.agent_law.memory_len())
    }

    /// The first step a detector tests, when one is on (a detector that
    /// watches nothing, the residual without twins, does not count).
    pub fn armed(&self) -> Option<u64> {
        let (tl, cpl) = self.tests();
        [tl, cpl].iter().flatten().map(|t| t.from).min()
    }

    /// The test of the twins' detector and of the agents'.
    pub fn tests(&self) -> (Option<detect::Test>, Option<detect::Test>) {
        let tl = if self.twin_layer { self.detect.links } else { None };
        (tl, if self.twin_layer { self.detect.residual } else { self.detect.links })
    }

    /// The resolved scenario as TOML text, as written to `scenario.toml`.
    pub fn resolved_toml(&self) -> String {
        let body = toml::to_string(&self.resolved).expect("a scenario file always serialises");
        let mut head = String::from("# Resolved scenario: defaults filled in, topology and DoS explicit.\n");
        if let Some(r) = &self.random_dos {
            head.push_str(&format!(
                "# attack.dos.intervals were drawn from seed {} by: random = {{ p_start = {}, length = [{}, {}], from = {}, to = {} }}\n",
                self.seed, r.p_start, r.length[0], r.length[1], r.from, r.to
            ));
        }
        format!("{head}{body}")
    }
}

/// Values from the command line that replace the file's.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// `--steps`.
    pub steps: Option<u64>,
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--set path=value`, TOML values at dotted paths.
    pub set: Vec<(String, String)>,
}

/// One problem found in a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Issue {
    /// The field, as a dotted path (`follower[2].plant`), when known.
    pub field: Option<String>,
    /// Where in the file, when known.
    pub location: Option<Location>,
    /// What is wrong and what to do.
    pub message: String,
}

/// Every problem found in a scenario, with the file's name.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ScenarioError {
    /// The file's path or the embedded scenario's name.
    pub source_name: String,
    /// The problems, in file order where known.
    pub issues: Vec<Issue>,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.issues.len();
        writeln!(f, "{} has {n} problem{}:", self.source_name, if n == 1 { "" } else { "s" })?;
        for (i, issue) in self.issues.iter().enumerate() {
            write!(f, "  {}", self.source_name)?;
            if let Some(loc) = issue.location {
                write!(f, ":{}:{}", loc.line, loc.col)?;
            }
            write!(f, ": ")?;
            if let Some(field) = &issue.field {
                write!(f, "{field}: ")?;
            }
            write!(f, "{}", issue.message)?;
            if i + 1 < n {
                writeln!(f)?;
            }
        }
        Ok(())
    }
}

/// Parses and validates a scenario. `source_name` names it in messages.
pub fn load(source_name: &str, text: &str, overrides: &Overrides) -> Result<Scenario, ScenarioError> {
    validate::load(source_name, text, overrides)
}

/// A scenario shipped inside the binary.
#[derive(Debug, Clone, Copy)]
pub struct Embedded {
    /// The name it is found by.
    pub name: &'static str,
    /// Its TOML text.
    pub text: &'static str,
}

/// The scenarios shipped inside the binary; the first is the default.
pub const EMBEDDED: &[Embedded] = &[
    Embedded { name: "paper", text: include_str!("../../../scenarios/paper.toml") },
    Embedded { name: "paper-as-printed", text: include_str!("../../../scenarios/paper-as-printed.toml") },
    Embedded { name: "paper-random-dos", text: include_str!("../../../scenarios/paper-random-dos.toml") },
    Embedded { name: "paper-link-dos", text: include_str!("../../../scenarios/paper-link-dos.toml") },
    Embedded { name: "paper-laws", text: include_str!("../../../scenarios/paper-laws.toml") },
    Embedded { name: "paper-wmsr", text: include_str!("../../../scenarios/paper-wmsr.toml") },
    Embedded { name: "paper-fdi", text: include_str!("../../../scenarios/paper-fdi.toml") },
    Embedded { name: "paper-replay", text: include_str!("../../../scenarios/paper-replay.toml") },
    Embedded { name: "paper-delay", text: include_str!("../../../scenarios/paper-delay.toml") },
    Embedded { name: "paper-loss", text: include_str!("../../../scenarios/paper-loss.toml") },
    Embedded { name: "paper-sensor", text: include_str!("../../../scenarios/paper-sensor.toml") },
    Embedded { name: "ring64", text: include_str!("../../../scenarios/ring64.toml") },
];

/// The embedded scenario called `name`.
pub fn embedded(name: &str) -> Option<&'static Embedded> {
    EMBEDDED.iter().find(|e| e.name == name)
}

/// The one of `candidates` that `word` is most likely a slip for (a letter
/// or two off, for its length), if any: what "did you mean" offers.
pub fn closest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let allowed = (word.chars().count() / 3).max(1);
    candidates
        .into_iter()
        .map(|c| (strsim::osa_distance(word, c), c))
        .filter(|&(d, _)| d <= allowed)
        .min_by_key(|&(d, _)| d)
        .map(|(_, c)| c)
}

/// `message` with "did you mean `…`?" when it is serde's "unknown field
/// (or variant) `X`, expected …" and one of the expected names is close to X.
pub(crate) fn with_suggestion(message: &str) -> String {
    let suggestion = (|| {
        let rest = message.strip_prefix("unknown field `").or_else(|| message.strip_prefix("unknown variant `"))?;
        let (word, rest) = rest.split_once('`')?;
        let expected = rest.split_once("expected")?.1;
        let names = expected.split('`').skip(1).step_by(2);
        closest(word, names)
    })();
    match suggestion {
        Some(name) => format!("{message}; did you mean `{name}`?"),
        None => message.to_owned(),
    }
}

/// The description line of a scenario text, if it has one (for listings).
pub fn description_of(text: &str) -> Option<String> {
    let file: ScenarioFile = toml::from_str(text).ok()?;
    file.description
}
