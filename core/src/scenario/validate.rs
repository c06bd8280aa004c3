//! Raw file → [`Scenario`]: every check of DESIGN.md §5, all problems at once.

use std::collections::{BTreeMap, BTreeSet};

use super::file::*;
use super::overrides;
use super::spans::{OwnedSeg, Seg, Spans, borrowed, render, render_owned};
use super::{
    Assumptions, Follower, Issue, LEADER_NEXT_VARS, LEADER_OUTPUT_VARS, MODEL_VARS, Overrides, SIGNAL_VARS, Scenario,
    ScenarioError,
};
use crate::attacker::{Actuation, AttackModel, DosRule, LEADER_ID, Link, TargetedDos};
use crate::breakdown::Limits;
use crate::dos::{self, EnergyBound, Interval, RandomDos, Schedule, ScheduleError};
use crate::expr::Expr;
use crate::law::Law;
use crate::leader::LeaderModel;
use crate::mfac::{Compensator, Gains};
use crate::rng::{Rng, stream};
use crate::topology::{Family, FollowerId, Topology};

/// Largest number of steps accepted: about an hour of the paper's system
/// in process here.
pub const MAX_STEPS: u64 = 10_000_000;
/// Largest number of followers accepted (as processes, 2N + 3 of them).
pub const MAX_FOLLOWERS: i64 = 4096;
/// Most links of the twin layer's graph (a complete graph on 256 followers
/// has 65 280): each costs work at every step.
pub const MAX_LINKS: usize = 65_536;
/// Most rows a record may hold ((steps + 1) × followers): each is about
/// 140 bytes in memory, so 20 000 000 rows are about 2.8 GB.
pub const MAX_ROWS: u64 = 20_000_000;

macro_rules! path {
    ($($seg:expr),* $(,)?) => { &[$(Seg::from($seg)),*][..] };
}

mod cpl;
mod detect;
mod laws;
mod links;

struct Checker<'t> {
    spans: Spans<'t>,
    issues: Vec<Issue>,
    /// Fields the command line set: a problem there is the option's, not
    /// the file's line.
    overridden: Overridden,
}

impl Checker<'_> {
    fn err(&mut self, path: &[Seg<'_>], message: impl Into<String>) {
        let field = render(path);
        let by = self.overridden.iter().find(|(key, _)| within(&field, key));
        let (location, message) = match by {
            Some((_, option)) => (None, format!("{} (as set by `{option}`)", message.into())),
            None => (self.spans.locate(path), message.into()),
        };
        self.issues.push(Issue { field: if path.is_empty() { None } else { Some(field) }, location, message });
    }

    fn expr(&mut self, path: &[Seg<'_>], source: &str, vars: &[&'static str]) -> Option<Expr> {
        if let Some(name) = source.strip_prefix("python:") {
            self.err(
                path,
                format!(
                    "`{source}` is the Python function {name} a run of the Python package used here: \
                     this record loads only with it (`twinlayer.sim(..., plants=…)`), or with an expression in its place"
                ),
            );
            return None;
        }
        match Expr::parse(source, vars) {
            Ok(e) => Some(e),
            Err(e) => {
                self.err(path, format!("in `{}`: {e}", abbreviated(source)));
                None
            }
        }
    }

    /// A model f(y, u, k): parsed, and its ∂f/∂u computed now (the
    /// estimators and checks use it), so that a model too deep to
    /// differentiate is refused here rather than failing later.
    fn model(&mut self, path: &[Seg<'_>], source: &str) -> Option<Expr> {
        let e = self.expr(path, source, MODEL_VARS)?;
        if let Err(why) = e.try_derivative("u") {
            self.err(path, format!("in `{}`: {why}", abbreviated(source)));
            return None;
        }
        Some(e)
    }

    fn finite(&mut self, path: &[Seg<'_>], value: f64) -> f64 {
        if !value.is_finite() {
            self.err(path, format!("must be a finite number, not {value}"));
        }
        value
    }

    fn positive(&mut self, path: &[Seg<'_>], value: f64) -> f64 {
        if !(value.is_finite() && value > 0.0) {
            self.err(path, format!("must be positive, not {value}"));
        }
        value
    }

    fn id(&mut self, path: &[Seg<'_>], value: i64) -> Option<FollowerId> {
        match FollowerId::try_from(value) {
            Ok(id) if id >= 1 => Some(id),
            _ => {
                self.err(path, format!("follower ids are whole numbers from 1 on (0 is the leader), not {value}"));
                None
            }
        }
    }

    fn step(&mut self, path: &[Seg<'_>], value: i64) -> Option<u64> {
        match u64::try_from(value) {
            Ok(k) => Some(k),
            Err(_) => {
                self.err(path, format!("steps are whole numbers from 0 on, not {value}"));
                None
            }
        }
    }
}

pub(super) fn load(source_name: &str, text: &str, overrides: &Overrides) -> Result<Scenario, ScenarioError> {
    let fail = |issues| ScenarioError { source_name: source_name.to_owned(), issues };
    let spans = Spans::new(text);
    let (mut file, mut overridden, unknown) = parse(text, &overrides.set, &spans).map_err(fail)?;
    if let Some(steps) = overrides.steps {
        file.steps = steps;
    }
    if let Some(seed) = overrides.seed {
        file.seed = seed;
    }
    overridden.extend(overrides.steps.map(|n| ("steps".to_owned(), format!("--steps {n}"))));
    overridden.extend(overrides.seed.map(|n| ("seed".to_owned(), format!("--seed {n}"))));
    let mut c = Checker { spans, issues: vec![], overridden };
    let scenario = validate(&mut c, file);
    match scenario {
        Some(s) if c.issues.is_empty() && unknown.is_empty() => Ok(s),
        _ => {
            // Every unknown field first (each with its line), then the rest.
            let mut unknown = unknown;
            unknown.sort_by_key(|i| i.location.map(|l| (l.line, l.col)));
            let mut issues = c.issues;
            issues.sort_by_key(|i| i.location.map(|l| (l.line, l.col)));
            Err(fail(unknown.into_iter().chain(issues).collect()))
        }
    }
}

/// Most unknown fields one file reports (each costs a parse of the file).
const MOST_UNKNOWN: usize = 64;

/// Whether `e` is serde's unknown field.
fn is_unknown(e: &toml::de::Error) -> bool {
    e.message().starts_with("unknown field")
}

/// Takes the key at `path` out of `table`, or renames it to `to` when that
/// key is not taken.
fn rename_at(table: &mut toml::Table, path: &[OwnedSeg], to: Option<&str>) -> bool {
    let Some((OwnedSeg::Key(last), parents)) = path.split_last() else { return false };
    let mut node: &mut toml::Table = table;
    let mut parents = parents.iter();
    while let Some(seg) = parents.next() {
        let next = match seg {
            OwnedSeg::Key(k) => node.get_mut(k),
            OwnedSeg::Index(_) => return false,
        };
        // A table, or an array of tables indexed by the next step.
        node = match next {
            Some(toml::Value::Table(t)) => t,
            Some(toml::Value::Array(a)) => match parents.next() {
                Some(OwnedSeg::Index(i)) => match a.get_mut(*i) {
                    Some(toml::Value::Table(t)) => t,
                    _ => return false,
                },
                _ => return false,
            },
            _ => return false,
        };
    }
    let Some(value) = node.remove(last) else { return false };
    if let Some(to) = to
        && !node.contains_key(to)
    {
        node.insert(to.to_owned(), value);
    }
    true
}

/// TOML → [`ScenarioFile`], applying `--set` overrides to the tree first;
/// with the fields each override set (as messages name them) and the
/// option, and every unknown field (each taken out so the next is found).
fn parse(
    text: &str,
    set: &[(String, String)],
    spans: &Spans<'_>,
) -> Result<(ScenarioFile, Overridden, Vec<Issue>), Vec<Issue>> {
    let located = |e: toml::de::Error, field: Option<String>| Issue {
        field,
        location: e.span().map(|s| spans.offset_to_location(s.start)),
        message: super::with_suggestion(e.message().trim_end()),
    };
    if set.is_empty() {
        // The text as it is, so an error's place is its own; unknown fields
        // are found all at once on the tree below.
        match toml::from_str(text) {
            Ok(f) => return Ok((f, Vec::new(), Vec::new())),
            Err(e) if !is_unknown(&e) => return Err(vec![located(e, None)]),
            Err(_) => {}
        }
    }
    let mut table: toml::Table = toml::from_str(text).map_err(|e| vec![located(e, None)])?;
    let mut overridden = Vec::new();
    for (key, value) in set {
        let at = overrides::set(&mut table, key, overrides::value(value))
            .map_err(|e| vec![Issue { field: Some(key.clone()), location: None, message: e.to_string() }])?;
        overridden.push((render_owned(&at), format!("--set {key}={value}")));
    }
    let mut unknown = Vec::new();
    loop {
        // Read back from text, so that an error has a place: in an override,
        // the override is named; elsewhere, the file's line.
        let modified = toml::to_string(&table).map_err(|e| {
            vec![Issue {
                field: None,
                location: None,
                message: format!("the scenario cannot be written back as TOML: {e}"),
            }]
        })?;
        let e: toml::de::Error = match toml::from_str(&modified) {
            Ok(file) => return Ok((file, overridden, unknown)),
            Err(e) => e,
        };
        let message = super::with_suggestion(e.message().trim_end());
        let meant = suggested(&message);
        let path = e.span().and_then(|s| Spans::new(&modified).path_at(s.start));
        let issue = match &path {
            None if set.is_empty() => Issue { field: None, location: None, message },
            None => Issue { field: None, location: None, message: format!("after --set: {message}") },
            Some(path) => {
                let field = render_owned(path);
                // A missing field is said where its table is (the error points
                // at the table's first key); an unknown one at its key, by name.
                let missing = e.message().starts_with("missing field");
                let table = &path[..path.len().saturating_sub(usize::from(missing))];
                let at = if missing { spans.locate(&borrowed(table)) } else { spans.locate_key(&borrowed(path)) };
                let named = if is_unknown(&e) || table.is_empty() { None } else { Some(render_owned(table)) };
                match overridden.iter().find(|(key, _)| within(&field, key)) {
                    Some((_, option)) => Issue {
                        field: Some(field),
                        location: None,
                        message: format!("{message} (as set by `{option}`)"),
                    },
                    None => Issue { field: named, location: at, message },
                }
            }
        };
        // An unknown field is taken out — renamed to the field it was likely
        // meant as, so a required one is not then missing — and the file
        // read again for the next.
        let taken = is_unknown(&e)
            && unknown.len() < MOST_UNKNOWN
            && path.as_ref().is_some_and(|p| rename_at(&mut table, p, meant.as_deref()));
        if !taken {
            // The unknown fields in the file's order, then what stopped the reading.
            unknown.sort_by_key(|i| i.location.map(|l| (l.line, l.col)));
            unknown.push(issue);
            return Err(unknown);
        }
        unknown.push(issue);
    }
}

/// The field a message's "did you mean" names.
fn suggested(message: &str) -> Option<String> {
    let rest = message.split("; did you mean `").nth(1)?;
    Some(rest.split('`').next()?.to_owned())
}

/// Fields set on the command line: (the field as messages name it, the option as typed).
type Overridden = Vec<(String, String)>;

/// Whether field `field` is `key` or inside it.
fn within(field: &str, key: &str) -> bool {
    field.strip_prefix(key).is_some_and(|rest| rest.is_empty() || rest.starts_with(['.', '[']))
}

/// η, μ, γ, λ, Φ̂(0), ε of `section` as given.
type RawGains = (f64, f64, f64, f64, Option<f64>, Option<f64>);

fn gains(c: &mut Checker<'_>, section: &'static str, raw: RawGains) -> Gains {
    let (eta, mu, gamma, lambda, phi0, epsilon) = raw;
    if !(eta.is_finite() && eta > 0.0 && eta < 2.0) {
        c.err(path![section, "eta"], format!("the estimator step η must be in (0, 2), not {eta}"));
    }
    c.positive(path![section, "mu"], mu);
    c.positive(path![section, "gamma"], gamma);
    c.positive(path![section, "lambda"], lambda);
    let epsilon = c.positive(path![section, "epsilon"], epsilon.unwrap_or(1e-5));
    let phi0 = c.finite(path![section, "phi0"], phi0.unwrap_or(1.0));
    if phi0.is_finite() && phi0.abs() < epsilon {
        c.err(
            path![section, "phi0"],
            format!("|phi0| = {} must be at least epsilon = {epsilon}: the estimate would reset forever", phi0.abs()),
        );
    }
    Gains { eta, mu, gamma, lambda, phi0, epsilon }
}

fn validate(c: &mut Checker<'_>, f: ScenarioFile) -> Option<Scenario> {
    check_name_and_steps(c, &f);
    // Out of range, it is refused above; the checks below see it in range,
    // so that none of them overflows or does the work of a billion steps.
    let steps = f.steps.clamp(1, MAX_STEPS);

    // ---- gains
    let tc = &f.twin_control;
    let twin_gains = gains(c, "twin_control", (tc.eta, tc.mu, tc.gamma, tc.lambda, tc.phi0, tc.epsilon));
    let ac = &f.agent_control;
    let agent_gains = gains(c, "agent_control", (ac.eta, ac.mu, ac.gamma, ac.lambda, ac.phi0, ac.epsilon));
    let compensator = compensator(c, ac);

    // ---- leader, DoS schedule, assumptions, limits: whoever the followers are
    let leader = leader(c, &f.leader);
    let dos_file = f.attack.dos.clone().unwrap_or_default();
    let (rule, energy) = rule_and_energy(c, &dos_file);
    let (schedule, random_dos) = dos_schedule(c, &dos_file, energy, steps, f.seed);
    let a = f.assumptions;
    check_assumptions(c, &a);
    let (transient, limits) = transient_and_limits(c, &f);

    // ---- followers and topology; without them (said why), nothing that
    // names a follower can be checked: each would only say it is not defined.
    let (ids, topology_hears) = followers_and_graph(c, &f)?;
    check_record_size(c, &f, steps, ids.len());
    let mut followers = build_followers(c, &f, &ids);
    if let Some(laws) = laws::laws(c, &f, &ids) {
        for (fl, laws) in followers.iter_mut().zip(laws) {
            (fl.twin_law, fl.agent_law) = (laws.twin, laws.agent);
            fl.trigger = laws.trigger.filter(|_| f.twin_layer);
        }
    }
    let topology = topology(c, &f, &ids, &topology_hears);

    // ---- attacks on followers
    let actuation = actuation(c, &f.attack.actuation, &ids);
    let targeted = targeted_dos(c, &dos_file, &topology);
    let links = links::link_attacks(c, &f.attack, &topology, steps, f.seed);
    let cpl = cpl::cpl_attacks(c, &f.attack, &ids, f.twin_layer);
    let attack = AttackModel { dos: schedule, targeted, rule, actuation, links, cpl, ids };
    if let Some(bound) = &energy {
        check_energy(c, &attack, bound);
    }

    let detect = detect::detectors(c, &f.detect, transient);

    let leader = leader?;
    if !c.issues.is_empty() {
        return None;
    }

    let mut resolved =
        resolve(&f, &followers, &topology, &attack.dos, twin_gains, agent_gains, compensator, transient, limits);
    resolved.attack.through_adversary = attack.cpl.through_adversary.then_some(true);
    Some(Scenario {
        name: f.name,
        steps: f.steps,
        seed: f.seed,
        twin_layer: f.twin_layer,
        leader,
        followers,
        topology,
        twin_gains,
        agent_gains,
        compensator,
        attack,
        energy,
        random_dos,
        assumptions: Assumptions {
            b_t: a.b_t,
            b_c: a.b_c,
            alpha1: a.alpha1,
            alpha2: a.alpha2,
            operating_range: a.operating_range,
        },
        transient,
        claimed: f.metrics.claimed.unwrap_or_default(),
        limits,
        detect,
        resolved,
    })
}

/// Refuses a record of more than [`MAX_ROWS`] rows: `steps` (in range) of
/// `followers` followers.
fn check_record_size(c: &mut Checker<'_>, f: &ScenarioFile, steps: u64, followers: usize) {
    let rows = (steps + 1).saturating_mul(followers as u64);
    if rows > MAX_ROWS {
        c.err(
            path!["steps"],
            format!(
                "{} steps of {followers} followers make a record of {rows} rows, more than the {MAX_ROWS} allowed (about 2.8 GB)",
                f.steps,
            ),
        );
    }
}

/// The scenario's name (it names run folders) and its number of steps.
fn check_name_and_steps(c: &mut Checker<'_>, f: &ScenarioFile) {
    let name_ok = !f.name.is_empty()
        && f.name.len() <= 64
        && f.name.chars().all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_' || ch == '.');
    if !name_ok {
        c.err(
            path!["name"],
            format!(
                "`{}` is not a usable name: use 1 to 64 letters, digits, `-`, `_` or `.` (it names run folders)",
                f.name
            ),
        );
    }
    if f.steps == 0 || f.steps > MAX_STEPS {
        c.err(path!["steps"], format!("must be from 1 to {MAX_STEPS}, not {}", f.steps));
    }
}

/// The attack compensator of `[agent_control]`, when on (by default when
/// the layer's law is the paper's). It is part of the paper's law:
/// followers whose CPL law is another run without it
/// ([`Scenario::agent_config`]).
fn compensator(c: &mut Checker<'_>, ac: &AgentControlFile) -> Option<Compensator> {
    let papers = ac.law.as_deref().is_none_or(|l| l == "dmfac");
    if ac.compensator.unwrap_or(papers) {
        let gain = c.positive(path!["agent_control", "compensator_gain"], ac.compensator_gain.unwrap_or(0.4));
        let d_bar = match ac.d_bar {
            Some(d) => c.positive(path!["agent_control", "d_bar"], d),
            None => {
                c.err(
                    path!["agent_control"],
                    "the compensator needs `d_bar`, the bound of |Δχ| (or set `compensator = false`)",
                );
                1.0
            }
        };
        Some(Compensator { gain, d_bar })
    } else {
        None
    }
}

/// The graph Ḡ: whom each follower hears and who hears the leader, every
/// follower reachable from the leader (Assumption 1) unless allowed otherwise.
fn topology(c: &mut Checker<'_>, f: &ScenarioFile, ids: &[FollowerId], topology_hears: &[Vec<FollowerId>]) -> Topology {
    let pinned: Vec<FollowerId> = f
        .topology
        .pinned
        .iter()
        .enumerate()
        .filter_map(|(i, &p)| {
            let id = c.id(path!["topology", "pinned", i], p)?;
            if ids.binary_search(&id).is_err() {
                c.err(path!["topology", "pinned", i], format!("follower {id} is not defined ({})", list_ids(ids)));
                return None;
            }
            Some(id)
        })
        .collect();
    let topology = Topology::new(ids.to_vec(), topology_hears, &pinned);
    if !ids.is_empty() && c.issues.is_empty() && !f.topology.allow_unreachable {
        let lost = topology.unreachable();
        if !lost.is_empty() {
            c.err(
                path!["topology"],
                format!(
                    "follower{} {} ha{} no path from the leader (Assumption 1): pin one of them or let them hear a follower that has one",
                    if lost.len() == 1 { "" } else { "s" },
                    list(&lost),
                    if lost.len() == 1 { "s" } else { "ve" }
                ),
            );
        }
    }
    topology
}

/// The DoS rule of `[attack.dos]` and its energy bound (Assumption 5), if given.
fn rule_and_energy(c: &mut Checker<'_>, dos_file: &DosFile) -> (DosRule, Option<EnergyBound>) {
    let rule = match dos_file.rule.as_deref() {
        None | Some("hold") => DosRule::Hold,
        Some("use-received") => DosRule::UseReceived,
        Some(other) => {
            c.err(
                path!["attack", "dos", "rule"],
                format!("`{other}` is not a rule: use `hold` (the paper's) or `use-received`"),
            );
            DosRule::Hold
        }
    };
    let energy = dos_file.energy.as_ref().map(|e| {
        c.positive(path!["attack", "dos", "energy", "M"], e.m);
        if !(e.beta > 0.0 && e.beta < 1.0) {
            c.err(path!["attack", "dos", "energy", "beta"], format!("β must be in (0, 1), not {}", e.beta));
        }
        EnergyBound { m: e.m, beta: e.beta }
    });
    (rule, energy)
}

/// The bounds and rates of `[assumptions]`.
fn check_assumptions(c: &mut Checker<'_>, a: &AssumptionsFile) {
    if let Some(b) = a.b_t {
        c.positive(path!["assumptions", "b_t"], b);
    }
    if let Some(b) = a.b_c {
        c.positive(path!["assumptions", "b_c"], b);
    }
    if let Some(a1) = a.alpha1
        && !(a1 > 0.0 && a1 < 1.0)
    {
        c.err(path!["assumptions", "alpha1"], format!("α_1 is a contraction rate in (0, 1), not {a1}"));
    }
    if let Some(a2) = a.alpha2
        && !(a2.is_finite() && a2 > 1.0)
    {
        c.err(path!["assumptions", "alpha2"], format!("α_2 is a growth rate above 1, not {a2}"));
    }
    if let Some([lo, hi]) = a.operating_range
        && !(lo.is_finite() && hi.is_finite() && lo < hi)
    {
        c.err(
            path!["assumptions", "operating_range"],
            format!("[{lo}, {hi}] is not a range: give [low, high] with low < high"),
        );
    }
}

/// The first step after the transient, and the breakdown limits.
fn transient_and_limits(c: &mut Checker<'_>, f: &ScenarioFile) -> (u64, Limits) {
    let transient = match f.metrics.transient {
        None => 200,
        Some(t) => c.step(path!["metrics", "transient"], t).unwrap_or(200),
    };
    let claimed = f.metrics.claimed.unwrap_or_default();
    for (layer, bound) in [("tl", claimed.tl), ("cpl", claimed.cpl)] {
        if let Some(b) = bound {
            c.positive(path!["metrics", "claimed", layer], b);
        }
    }
    let limits = Limits {
        divergence_bound: f
            .breakdown
            .divergence_bound
            .map_or(1e6, |b| c.positive(path!["breakdown", "divergence_bound"], b)),
        min_denominator: f.breakdown.min_denominator.unwrap_or(1e-9),
    };
    if !(limits.min_denominator >= 0.0 && limits.min_denominator.is_finite()) {
        c.err(
            path!["breakdown", "min_denominator"],
            format!("must be zero or positive, not {}", limits.min_denominator),
        );
    }
    (transient, limits)
}

fn list(ids: &[FollowerId]) -> String {
    ids.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(", ")
}

fn list_ids(ids: &[FollowerId]) -> String {
    if ids.is_empty() { "no followers are defined".into() } else { format!("followers: {}", list(ids)) }
}

/// The follower ids (sorted) and, per id, the ids it hears; `None` (with
/// the reason said) when the graph gives no follower set: neither or both
/// ways of giving it, an unknown `kind`, a missing or out-of-range `n`.
fn followers_and_graph(c: &mut Checker<'_>, f: &ScenarioFile) -> Option<(Vec<FollowerId>, Vec<Vec<FollowerId>>)> {
    let t = &f.topology;
    let mut declared = BTreeSet::new();
    for (i, fl) in f.followers.iter().enumerate() {
        if let Some(id) = c.id(path!["follower", i, "id"], fl.id)
            && !declared.insert(id)
        {
            c.err(path!["follower", i, "id"], format!("follower {id} is defined twice"));
        }
    }
    match (&t.hears, &t.kind) {
        (Some(_), Some(_)) => {
            c.err(path!["topology", "kind"], "give either `hears` lists or a generated `kind`, not both");
            None
        }
        (None, None) => {
            c.err(path!["topology"], "give `hears` lists (follower id → ids it hears) or a generated `kind` (ring, line, star, complete) with `n`");
            None
        }
        (Some(hears), None) => Some(listed_graph(c, t, hears, declared)),
        (None, Some(kind)) => generated_graph(c, f, kind),
    }
}

/// The graph of `hears` lists over the `declared` [[follower]] ids.
fn listed_graph(
    c: &mut Checker<'_>,
    t: &TopologyFile,
    hears: &BTreeMap<String, Vec<i64>>,
    declared: BTreeSet<FollowerId>,
) -> (Vec<FollowerId>, Vec<Vec<FollowerId>>) {
    if t.n.is_some() {
        c.err(
            path!["topology", "n"],
            "`n` goes with a generated `kind`; with `hears` lists the followers are the [[follower]] entries",
        );
    }
    let ids: Vec<FollowerId> = declared.into_iter().collect();
    if ids.is_empty() {
        c.err(path!["follower"], "no followers: add [[follower]] entries");
    }
    let mut lists: BTreeMap<FollowerId, Vec<FollowerId>> = ids.iter().map(|&id| (id, vec![])).collect();
    for (key, heard) in hears {
        let Some(id) = key.parse::<i64>().ok().and_then(|v| c.id(path!["topology", "hears", key.as_str()], v)) else {
            c.err(path!["topology", "hears", key.as_str()], format!("`{key}` is not a follower id"));
            continue;
        };
        if !lists.contains_key(&id) {
            c.err(
                path!["topology", "hears", key.as_str()],
                format!("follower {id} is not defined ({})", list_ids(&ids)),
            );
            continue;
        }
        for (j, &h) in heard.iter().enumerate() {
            let at = path!["topology", "hears", key.as_str(), j];
            if h == i64::from(crate::attacker::LEADER_ID) {
                c.err(at, format!("0 is the leader: list follower {id} in `pinned` for it to hear the leader"));
                continue;
            }
            let Some(h) = c.id(at, h) else { continue };
            if h == id {
                c.err(at, format!("follower {id} cannot hear itself"));
            } else if !lists.contains_key(&h) {
                c.err(at, format!("follower {h} is not defined ({})", list_ids(&ids)));
            } else {
                lists.get_mut(&id).expect("checked").push(h);
            }
        }
    }
    let links: usize = lists.values().map(Vec::len).sum();
    if links > MAX_LINKS {
        c.err(path!["topology", "hears"], format!("{links} links, more than the {MAX_LINKS} allowed"));
    }
    if ids.len() as i64 > MAX_FOLLOWERS {
        c.err(path!["follower"], format!("{} followers, more than the {MAX_FOLLOWERS} allowed", ids.len()));
    }
    (ids, lists.into_values().collect())
}

/// The graph of a generated `kind` on `n` followers (ids 1..=n); `None`
/// (said why) for an unknown kind, a missing or out-of-range `n`, or too
/// many links.
fn generated_graph(
    c: &mut Checker<'_>,
    f: &ScenarioFile,
    kind: &str,
) -> Option<(Vec<FollowerId>, Vec<Vec<FollowerId>>)> {
    let t = &f.topology;
    let Some(family) = Family::by_name(kind) else {
        c.err(path!["topology", "kind"], format!("`{kind}` is not a topology kind: use ring, line, star or complete"));
        return None;
    };
    let n = match t.n {
        Some(n) if (1..=MAX_FOLLOWERS).contains(&n) => n as FollowerId,
        Some(n) => {
            c.err(path!["topology", "n"], format!("must be from 1 to {MAX_FOLLOWERS}, not {n}"));
            return None;
        }
        None => {
            c.err(path!["topology"], format!("a generated `{kind}` needs `n`, the number of followers"));
            return None;
        }
    };
    let links = match family {
        Family::Complete => u64::from(n) * u64::from(n.saturating_sub(1)),
        _ => 2 * u64::from(n),
    };
    if links > MAX_LINKS as u64 {
        c.err(
            path!["topology", "n"],
            format!("a {kind} graph on {n} followers has {links} links, more than the {MAX_LINKS} allowed"),
        );
        return None;
    }
    for (i, fl) in f.followers.iter().enumerate() {
        if fl.id > i64::from(n) {
            c.err(
                path!["follower", i, "id"],
                format!("follower {} is outside the generated {kind} of n = {n} (ids 1..={n})", fl.id),
            );
        }
    }
    let ids: Vec<FollowerId> = (1..=n).collect();
    let lists = ids.iter().map(|&id| family.hears(id, n, t.directed)).collect();
    Some((ids, lists))
}

fn build_followers(c: &mut Checker<'_>, f: &ScenarioFile, ids: &[FollowerId]) -> Vec<Follower> {
    let defaults = f.follower_defaults.clone().unwrap_or_default();
    if f.follower_defaults.is_some() {
        for (field, src) in [("plant", &defaults.plant), ("twin", &defaults.twin)] {
            if let Some(src) = src {
                c.model(path!["follower_defaults", field], src);
            }
        }
    }
    let by_id: BTreeMap<i64, usize> = f.followers.iter().enumerate().map(|(i, fl)| (fl.id, i)).collect();
    let mut out = Vec::with_capacity(ids.len());
    for &id in ids {
        let entry = by_id.get(&i64::from(id)).map(|&i| (i, &f.followers[i]));
        // Where a field of this follower comes from, for messages.
        let pick = |own: Option<&String>,
                    default: &Option<String>,
                    field: &'static str|
         -> Option<(String, Vec<Seg<'static>>)> {
            match (own, entry) {
                (Some(src), Some((i, _))) => {
                    Some((src.clone(), vec![Seg::Key("follower"), Seg::Index(i), Seg::Key(field)]))
                }
                _ => default.clone().map(|src| (src, vec![Seg::Key("follower_defaults"), Seg::Key(field)])),
            }
        };
        let own = entry.map(|(_, fl)| fl);
        let here: Vec<Seg<'static>> = match entry {
            Some((i, _)) => vec![Seg::Key("follower"), Seg::Index(i)],
            None => vec![Seg::Key("topology")],
        };
        let plant = match pick(own.and_then(|o| o.plant.as_ref()), &defaults.plant, "plant") {
            Some((src, at)) => c.model(&at, &src),
            None => {
                c.err(
                    &here,
                    format!(
                        "follower {id} has no plant: give `plant` in its [[follower]] entry or in [follower_defaults]"
                    ),
                );
                None
            }
        };
        let twin = match pick(own.and_then(|o| o.twin.as_ref()), &defaults.twin, "twin") {
            Some((src, at)) => c.model(&at, &src),
            None if f.twin_layer => {
                c.err(&here, format!("follower {id} has no twin model: give `twin` in its [[follower]] entry or in [follower_defaults] (or set `twin_layer = false`)"));
                None
            }
            None => None,
        };
        let num = |own: Option<f64>, default: Option<f64>| own.or(default);
        let y0 = num(own.and_then(|o| o.y0), defaults.y0).unwrap_or(0.0);
        let fl = Follower {
            id,
            twin_law: Law::Dmfac,
            agent_law: Law::Dmfac,
            trigger: None,
            plant: plant.unwrap_or_else(|| Expr::parse("0", MODEL_VARS).expect("constant")),
            twin: if f.twin_layer { twin } else { None },
            y0,
            twin_y0: num(own.and_then(|o| o.twin_y0), defaults.twin_y0).unwrap_or(y0),
            u0: num(own.and_then(|o| o.u0), defaults.u0).unwrap_or(0.0),
            twin_u0: num(own.and_then(|o| o.twin_u0), defaults.twin_u0).unwrap_or(0.0),
        };
        for (field, v) in [("y0", fl.y0), ("twin_y0", fl.twin_y0), ("u0", fl.u0), ("twin_u0", fl.twin_u0)] {
            let mut at = here.clone();
            at.push(Seg::Key(field));
            c.finite(&at, v);
        }
        out.push(fl);
    }
    out
}

fn leader(c: &mut Checker<'_>, l: &LeaderFile) -> Option<LeaderModel> {
    match (&l.output, &l.next) {
        (Some(out), None) => {
            if l.y0_init.is_some() {
                c.err(path!["leader", "y0_init"], "`y0_init` goes with `next`; an `output` gives y0(0) itself");
            }
            c.expr(path!["leader", "output"], out, LEADER_OUTPUT_VARS).map(LeaderModel::Output)
        }
        (None, Some(next)) => {
            let Some(init) = l.y0_init else {
                c.err(path!["leader"], "a leader given by `next` needs `y0_init`, its value at k = 0");
                return None;
            };
            let init = c.finite(path!["leader", "y0_init"], init);
            c.expr(path!["leader", "next"], next, LEADER_NEXT_VARS).map(|next| LeaderModel::Dynamics { next, init })
        }
        (Some(_), Some(_)) => {
            c.err(
                path!["leader", "next"],
                "give either `output` (y0 as a function of k) or `next` (y0(k+1) from y0, k), not both",
            );
            None
        }
        (None, None) => {
            c.err(
                path!["leader"],
                "give `output = \"<expression in k>\"` or `next = \"<expression in y0, k>\"` with `y0_init`",
            );
            None
        }
    }
}

fn dos_schedule(
    c: &mut Checker<'_>,
    d: &DosFile,
    energy: Option<EnergyBound>,
    steps: u64,
    seed: u64,
) -> (Schedule, Option<RandomDos>) {
    if let Some(r) = d.random {
        if !d.intervals.is_empty() {
            c.err(path!["attack", "dos", "random"], "give either explicit `intervals` or `random`, not both");
        }
        let Some(bound) = energy else {
            c.err(
                path!["attack", "dos"],
                "random DoS needs `energy = { M = .., beta = .. }`: Assumption 5 bounds what is drawn",
            );
            return (Schedule::none(), None);
        };
        if !(0.0..=1.0).contains(&r.p_start) {
            c.err(
                path!["attack", "dos", "random", "p_start"],
                format!("a probability is in [0, 1], not {}", r.p_start),
            );
        }
        let lo = c.step(path!["attack", "dos", "random", "length"], r.length[0]).unwrap_or(1);
        let hi = c.step(path!["attack", "dos", "random", "length"], r.length[1]).unwrap_or(1);
        if lo == 0 || hi < lo {
            c.err(
                path!["attack", "dos", "random", "length"],
                format!("[{lo}, {hi}] is not a length range: give [shortest, longest] with 1 ≤ shortest ≤ longest"),
            );
        }
        let from = r
            .from
            .map_or(Some(dos::FIRST_DOS_STEP), |v| c.step(path!["attack", "dos", "random", "from"], v))
            .unwrap_or(2);
        if from < dos::FIRST_DOS_STEP {
            c.err(
                path!["attack", "dos", "random", "from"],
                format!("DoS acts from k = {} on (ψ(1) = 1), not from {from}", dos::FIRST_DOS_STEP),
            );
        }
        let to =
            r.to.map_or(Some(steps + 1), |v| c.step(path!["attack", "dos", "random", "to"], v)).unwrap_or(steps + 1);
        if to <= from {
            c.err(path!["attack", "dos", "random", "to"], format!("must be after `from` = {from}, not {to}"));
        }
        // Attacks after the last step change nothing: none is drawn there
        // (a `to` far beyond the run once drew them all, gigabytes of them).
        let spec = RandomDos { p_start: r.p_start, length: [lo, hi], from, to: to.min(steps + 1) };
        return (dos::generate(&spec, &bound, &mut Rng::new(seed, stream::DOS)), Some(spec));
    }
    let mut intervals = Vec::with_capacity(d.intervals.len());
    for (i, [on, off]) in d.intervals.iter().enumerate() {
        let (Some(on), Some(off)) =
            (c.step(path!["attack", "dos", "intervals", i], *on), c.step(path!["attack", "dos", "intervals", i], *off))
        else {
            continue;
        };
        intervals.push(Interval { on, off });
    }
    let schedule = match Schedule::new(intervals) {
        Ok(s) => s,
        Err(e) => {
            c.err(path!["attack", "dos", "intervals", schedule_error_index(&e)], e.to_string());
            return (Schedule::none(), None);
        }
    };
    (schedule, None)
}

fn actuation(c: &mut Checker<'_>, list: &[ActuationFile], ids: &[FollowerId]) -> Vec<Vec<Actuation>> {
    let mut out: Vec<Vec<(usize, Actuation)>> = vec![Vec::new(); ids.len()];
    for (n, a) in list.iter().enumerate() {
        let Some(id) = c.id(path!["attack", "actuation", n, "follower"], a.follower) else {
            continue;
        };
        let Ok(i) = ids.binary_search(&id) else {
            c.err(
                path!["attack", "actuation", n, "follower"],
                format!("follower {id} is not defined ({})", list_ids(ids)),
            );
            continue;
        };
        let from = a.from.map_or(Some(0), |v| c.step(path!["attack", "actuation", n, "from"], v)).unwrap_or(0);
        let until = a.until.and_then(|v| c.step(path!["attack", "actuation", n, "until"], v));
        if let Some(u) = until
            && u <= from
        {
            c.err(path!["attack", "actuation", n, "until"], format!("must be after `from` = {from}, not {u}"));
        }
        let gain = a.gain.as_ref().map(|g| c.expr(path!["attack", "actuation", n, "gain"], g, SIGNAL_VARS));
        if let Some(signal) = c.expr(path!["attack", "actuation", n, "signal"], &a.signal, SIGNAL_VARS)
            && let Some(gain) = gain.map_or(Some(None), |g| g.map(Some))
        {
            out[i].push((n, Actuation { signal, gain, from, until }));
        }
    }
    // A follower may be attacked in several segments (live `aa set` makes
    // them), one at a time.
    out.into_iter()
        .enumerate()
        .map(|(i, mut segs)| {
            segs.sort_by_key(|(_, a)| a.from);
            for w in segs.windows(2) {
                let ((_, a), (n, b)) = (&w[0], &w[1]);
                if a.until.is_none_or(|u| u > b.from) {
                    c.err(
                        path!["attack", "actuation", *n, "from"],
                        format!(
                            "follower {}'s attack from k = {} overlaps its attack from k = {}: give the earlier one an `until` ≤ {} (sums are fine in one signal)",
                            ids[i], b.from, a.from, b.from
                        ),
                    );
                }
            }
            segs.into_iter().map(|(_, a)| a).collect()
        })
        .collect()
}

fn targeted_dos(c: &mut Checker<'_>, d: &DosFile, topology: &Topology) -> Vec<TargetedDos> {
    let mut out = Vec::with_capacity(d.targeted.len());
    for (n, t) in d.targeted.iter().enumerate() {
        let mut links: Vec<Link> = (t.links.iter().enumerate())
            .filter_map(|(l, text)| link(c, path!["attack", "dos", "targeted", n, "links", l], text, topology))
            .collect();
        links.sort();
        links.dedup();
        if t.links.is_empty() {
            c.err(path!["attack", "dos", "targeted", n, "links"], "name at least one link J->I");
        }
        let intervals = t
            .intervals
            .iter()
            .enumerate()
            .filter_map(|(i, [on, off])| {
                let at = path!["attack", "dos", "targeted", n, "intervals", i];
                Some(Interval { on: c.step(at, *on)?, off: c.step(at, *off)? })
            })
            .collect();
        match Schedule::new(intervals) {
            Ok(schedule) => out.push(TargetedDos { links, schedule }),
            Err(e) => {
                c.err(path!["attack", "dos", "targeted", n, "intervals", schedule_error_index(&e)], e.to_string())
            }
        }
    }
    out
}

/// The link `text` names, when it is one of `topology`'s.
fn link(c: &mut Checker<'_>, at: &[Seg<'_>], text: &str, topology: &Topology) -> Option<Link> {
    match text.parse::<Link>() {
        Ok(link) if link.exists_in(topology) => Some(link),
        Ok(link) => {
            let sender =
                if link.from == LEADER_ID { "the leader".to_owned() } else { format!("follower {}", link.from) };
            c.err(at, format!("link {link} is not in the topology: follower {} does not hear {sender}", link.to));
            None
        }
        Err(e) => {
            c.err(at, e.to_string());
            None
        }
    }
}

fn schedule_error_index(e: &ScheduleError) -> usize {
    match *e {
        ScheduleError::Empty { index, .. }
        | ScheduleError::TooEarly { index, .. }
        | ScheduleError::Unordered { index, .. } => index,
    }
}

/// Assumption 5 on every attacked step, whatever the link.
fn check_energy(c: &mut Checker<'_>, model: &AttackModel, bound: &EnergyBound) {
    let Some(v) = model.union().check_energy(bound) else { return };
    let message = format!(
        "breaks the energy bound of Assumption 5: {} attacked steps in 0..={} but M + βk = {} + {}·{} = {}",
        v.attacked, v.step, bound.m, bound.beta, v.step, v.budget
    );
    match model.dos.intervals().iter().position(|iv| iv.on <= v.step && v.step < iv.off) {
        Some(index) if model.targeted.is_empty() => c.err(path!["attack", "dos", "intervals", index], message),
        _ if model.targeted.is_empty() => c.err(path!["attack", "dos", "intervals"], message),
        _ => c.err(path!["attack", "dos"], format!("its intervals and the targeted ones together {message}")),
    }
}

/// The scenario with everything explicit.
#[allow(clippy::too_many_arguments)]
fn resolve(
    f: &ScenarioFile,
    followers: &[Follower],
    topology: &Topology,
    schedule: &Schedule,
    twin: Gains,
    agent: Gains,
    compensator: Option<Compensator>,
    transient: u64,
    limits: Limits,
) -> ScenarioFile {
    let mut r = f.clone();
    r.topology = TopologyFile {
        hears: Some(
            topology
                .hears_by_id()
                .into_iter()
                .map(|(id, js)| (id.to_string(), js.into_iter().map(i64::from).collect()))
                .collect(),
        ),
        kind: None,
        n: None,
        directed: false,
        pinned: topology.pinned_ids().into_iter().map(i64::from).collect(),
        allow_unreachable: f.topology.allow_unreachable,
    };
    r.follower_defaults = None;
    r.followers = followers
        .iter()
        .map(|fl| (fl, f.followers.iter().find(|o| o.id == i64::from(fl.id))))
        .map(|(fl, given)| FollowerFile {
            id: i64::from(fl.id),
            plant: Some(fl.plant.source().to_owned()),
            twin: fl.twin.as_ref().map(|t| t.source().to_owned()),
            y0: Some(fl.y0),
            twin_y0: f.twin_layer.then_some(fl.twin_y0),
            u0: Some(fl.u0),
            twin_u0: f.twin_layer.then_some(fl.twin_u0),
            twin_control: given.and_then(|o| o.twin_control.clone()),
            agent_control: given.and_then(|o| o.agent_control.clone()),
        })
        .collect();
    r.twin_control.phi0 = Some(twin.phi0);
    r.twin_control.epsilon = Some(twin.epsilon);
    r.agent_control.phi0 = Some(agent.phi0);
    r.agent_control.epsilon = Some(agent.epsilon);
    r.agent_control.compensator = Some(compensator.is_some());
    if let Some(c) = compensator {
        r.agent_control.compensator_gain = Some(c.gain);
        r.agent_control.d_bar = Some(c.d_bar);
    }
    let mut dos = f.attack.dos.clone().unwrap_or_default();
    dos.random = None;
    dos.intervals = schedule.intervals().iter().map(|iv| [iv.on as i64, iv.off as i64]).collect();
    dos.rule = Some(match f.attack.dos.as_ref().and_then(|d| d.rule.clone()) {
        Some(rule) => rule,
        None => "hold".into(),
    });
    r.attack.dos = Some(dos);
    r.metrics.transient = Some(transient as i64);
    r.breakdown = BreakdownFile {
        divergence_bound: Some(limits.divergence_bound),
        min_denominator: Some(limits.min_denominator),
    };
    r
}

/// `source` for a message: whole when short, else its first and last characters.
pub(super) fn abbreviated(source: &str) -> String {
    const KEEP: usize = 40;
    let chars: Vec<char> = source.chars().collect();
    if chars.len() <= 2 * KEEP + 10 {
        return source.to_owned();
    }
    let head: String = chars[..KEEP].iter().collect();
    let tail: String = chars[chars.len() - KEEP..].iter().collect();
    format!("{head} … {tail} ({} characters)", chars.len())
}
