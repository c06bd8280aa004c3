//! Live changes to a running scenario (DESIGN.md §4): DoS started or stopped,
//! actuation attacks set or cleared, each from a step k₀ on.
//!
//! A change is an edit of the resolved scenario that leaves every step before
//! k₀ as it was: DoS becomes an interval from k₀, an actuation attack a
//! segment from k₀ (`t` counts the steps since). The edited scenario is
//! validated again like a file, so a running system, the in-process sim and
//! `replay` all see one and the same model; the run's `events.jsonl` holds
//! the changes with their steps, which is all a replay needs.

use serde::{Deserialize, Serialize};

mod readings;

pub use readings::{READING_ATTACK_KINDS, ReadingTamper};

use crate::attacker::Link;
use crate::breakdown::{Breakdown, Cause};
use crate::dos::{EnergyBound, FIRST_DOS_STEP, Interval, Schedule};
use crate::expr::Expr;
use crate::scenario::file::{
    ActuationFile, DelayFile, DosFile, FdiFile, LossFile, ReferenceFile, ReplayFile, ScenarioFile, SensorFile,
    StepsFile, TargetedDosFile,
};
use crate::scenario::{Overrides, SIGNAL_VARS, Scenario, load};
use crate::sim::{Sim, SystemState};
use crate::topology::FollowerId;

/// A change to the model, taking effect at a step boundary.
///
/// Serialised externally tagged and with every field present, so that
/// non-self-describing codecs (the control plane's postcard) read it too.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Change {
    /// DoS from the step on: on every link (`links` absent, the paper's DoS)
    /// or on the links named, for `steps` steps or to the end.
    DosStart {
        /// The links cut; `None`: every link.
        links: Option<Vec<Link>>,
        /// How long; `None`: to the end of the run.
        steps: Option<u64>,
    },
    /// Every DoS on at the step ends there (scheduled later ones stay).
    DosStop,
    /// From the step on, χ of `follower` is `signal` (in `k` and `t`, the
    /// steps since the change), and θ is `gain` when given: ū = (1 + θ)·u + χ.
    AaSet {
        /// The attacked follower.
        follower: FollowerId,
        /// χ(k, t).
        signal: String,
        /// θ(k, t), the multiplicative part (beyond the paper); absent in
        /// records written before it existed.
        #[serde(default)]
        gain: Option<String>,
    },
    /// From the step on, no actuation attack on `follower`.
    AaClear {
        /// The follower.
        follower: FollowerId,
    },
    /// From the step on, an attack on `links` (false data, a replay, a delay,
    /// loss) for `steps` steps or to the end (DESIGN.md §10).
    Attack {
        /// What it does.
        attack: LinkTamper,
        /// The links `J->I`.
        links: Vec<Link>,
        /// How long; `None`: to the end of the run.
        steps: Option<u64>,
    },
    /// Every attack on links on at the step ends there — of one kind
    /// (`fdi`, `replay`, `delay`, `loss`) or every kind, on the links given
    /// or on all (scheduled later ones stay).
    AttackStop {
        /// Only attacks of this kind.
        kind: Option<String>,
        /// Only these links (an attack on others goes on there).
        links: Option<Vec<Link>>,
    },
    /// A new follower (twin and agent) takes part from the step on.
    AddFollower(NewFollower),
    /// A follower leaves at the step (the `drop` fault policy); the followers
    /// that heard it no longer do.
    DropFollower {
        /// The follower.
        follower: FollowerId,
    },
    /// From the step on, an attack on what the agents of `followers` read —
    /// their sensor or their twin's reference — for `steps` steps or to the
    /// end (DESIGN.md §10); the run must route readings through the adversary.
    Reading {
        /// What it does.
        attack: ReadingTamper,
        /// Whose readings.
        followers: Vec<FollowerId>,
        /// How long; `None`: to the end of the run.
        steps: Option<u64>,
    },
    /// Every attack on readings on at the step ends there — of one kind
    /// (`sensor`, `reference`) or both, on the followers given or on all.
    ReadingStop {
        /// Only attacks of this kind.
        kind: Option<String>,
        /// Only these followers.
        followers: Option<Vec<FollowerId>>,
    },
}

/// What a live attack on links does ([`Change::Attack`]), with the fields of
/// its scenario table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinkTamper {
    /// `[[attack.fdi]]`: the links carry `value`, in `v`, `k`, `t`.
    Fdi {
        /// a(k, t, v).
        value: String,
    },
    /// `[[attack.replay]]`: the values of steps `record` = [r0, r1), again.
    Replay {
        /// [r0, r1).
        record: [u64; 2],
        /// Looped.
        looped: bool,
    },
    /// `[[attack.delay]]`: the values `steps` steps late (a whole number or
    /// an expression in `k`, `t`).
    Delay {
        /// d(k, t).
        steps: String,
    },
    /// `[[attack.loss]]`: each message dropped with probability `p`.
    Loss {
        /// The probability.
        p: f64,
    },
}

impl LinkTamper {
    /// Its name: the scenario table's and the command's.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Fdi { .. } => "fdi",
            Self::Replay { .. } => "replay",
            Self::Delay { .. } => "delay",
            Self::Loss { .. } => "loss",
        }
    }
}

/// The kinds of attack on links, as `ctl attack stop` names them.
pub const LINK_ATTACK_KINDS: &[&str] = &["fdi", "replay", "delay", "loss"];

/// A follower joining a running system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NewFollower {
    /// Its id (not in the run).
    pub id: FollowerId,
    /// Its plant f(y, u, k).
    pub plant: String,
    /// Its twin's model f̃(y, u, k) (with the twin layer).
    pub twin: Option<String>,
    /// The followers it hears.
    pub hears: Vec<FollowerId>,
    /// Whether it hears the leader.
    pub pinned: bool,
    /// Its y when it joins.
    pub y0: f64,
    /// Its twin's ỹ when it joins.
    pub twin_y0: f64,
}

impl std::fmt::Display for Change {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::DosStart { links, steps } => {
                write!(f, "dos start")?;
                if let Some(links) = links {
                    let names: Vec<String> = links.iter().map(Link::to_string).collect();
                    write!(f, " --links {}", names.join(","))?;
                }
                if let Some(n) = steps {
                    write!(f, " --for {n}")?;
                }
                Ok(())
            }
            Self::DosStop => write!(f, "dos stop"),
            Self::AaSet { follower, signal, gain } => {
                write!(f, "aa set {follower} '{signal}'")?;
                if let Some(gain) = gain {
                    write!(f, " --gain '{gain}'")?;
                }
                Ok(())
            }
            Self::AaClear { follower } => write!(f, "aa clear {follower}"),
            Self::Attack { attack, links, steps } => {
                write!(f, "attack {} --links {}", attack.kind(), join_links(links))?;
                match attack {
                    LinkTamper::Fdi { value } => write!(f, " --value '{value}'")?,
                    LinkTamper::Replay { record, looped } => {
                        write!(f, " --record {}:{}{}", record[0], record[1], if *looped { " --loop" } else { "" })?;
                    }
                    LinkTamper::Delay { steps } => write!(f, " --steps '{steps}'")?,
                    LinkTamper::Loss { p } => write!(f, " --p {p}")?,
                }
                if let Some(n) = steps {
                    write!(f, " --for {n}")?;
                }
                Ok(())
            }
            Self::AttackStop { kind, links } => {
                write!(f, "attack stop")?;
                if let Some(kind) = kind {
                    write!(f, " --kind {kind}")?;
                }
                if let Some(links) = links {
                    write!(f, " --links {}", join_links(links))?;
                }
                Ok(())
            }
            Self::Reading { attack, followers, steps } => {
                let ids: Vec<String> = followers.iter().map(u32::to_string).collect();
                write!(f, "attack {} --followers {}", attack.kind(), ids.join(","))?;
                match attack {
                    ReadingTamper::Sensor { value } | ReadingTamper::Reference { value } => {
                        write!(f, " --value '{value}'")?;
                    }
                    ReadingTamper::Cut => write!(f, " --cut")?,
                }
                if let Some(n) = steps {
                    write!(f, " --for {n}")?;
                }
                Ok(())
            }
            Self::ReadingStop { kind, followers } => {
                // Neither a kind nor followers: `--readings` says it is these attacks.
                write!(f, "attack stop")?;
                match (kind, followers) {
                    (None, None) => write!(f, " --readings")?,
                    (Some(kind), _) => write!(f, " --kind {kind}")?,
                    (None, Some(_)) => {}
                }
                if let Some(ids) = followers {
                    let ids: Vec<String> = ids.iter().map(u32::to_string).collect();
                    write!(f, " --followers {}", ids.join(","))?;
                }
                Ok(())
            }
            Self::AddFollower(n) => {
                let hears: Vec<String> = n.hears.iter().map(|h| h.to_string()).collect();
                write!(f, "add follower --id {} --plant '{}'", n.id, n.plant)?;
                if let Some(t) = &n.twin {
                    write!(f, " --twin '{t}'")?;
                }
                write!(f, " --hears {}", if hears.is_empty() { "''".to_owned() } else { hears.join(",") })?;
                if n.pinned {
                    write!(f, " --pinned")?;
                }
                write!(f, " --y0 {} --twin-y0 {}", n.y0, n.twin_y0)
            }
            Self::DropFollower { follower } => write!(f, "drop follower {follower}"),
        }
    }
}

fn join_links(links: &[Link]) -> String {
    links.iter().map(Link::to_string).collect::<Vec<_>>().join(",")
}

/// A change applied: the scenario from its step on, and what it did.
#[derive(Debug, Clone)]
pub struct Applied {
    /// The scenario in force from the change's step on.
    pub scenario: Scenario,
    /// What took effect, in words (e.g. "DoS on every link for k in [300, 340)").
    pub effect: String,
    /// What the change breaks of the paper's assumptions, in words.
    pub warnings: Vec<String>,
}

/// Why a change was refused; the scenario is unchanged.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Refused(pub String);

fn refuse<T>(message: impl Into<String>) -> Result<T, Refused> {
    Err(Refused(message.into()))
}

impl Change {
    /// Applies the change to `s` from step `k0` on. Steps before `k0` are
    /// unaffected, so a run that reached k₀ − 1 continues under the result.
    pub fn apply(&self, s: &Scenario, k0: u64) -> Result<Applied, Refused> {
        if k0 == 0 || k0 > s.steps {
            return refuse(format!("step {k0} is outside the run's steps 1..={}", s.steps));
        }
        let mut file = s.resolved.clone();
        let mut warnings = Vec::new();
        let effect = match self {
            Self::DosStart { links, steps } => dos_start(s, &mut file, k0, links.as_deref(), *steps, &mut warnings)?,
            Self::DosStop => dos_stop(&mut file, k0)?,
            Self::AaSet { follower, signal, gain } => {
                aa_set(s, &mut file, k0, *follower, signal, gain.as_deref(), &mut warnings)?
            }
            Self::AaClear { follower } => aa_clear(s, &mut file, k0, *follower)?,
            Self::Attack { attack, links, steps } => {
                warnings.push(match attack {
                    LinkTamper::Loss { .. } => {
                        "loss is handled by the DoS rule but is outside Assumption 5's energy bound".to_owned()
                    }
                    _ => {
                        format!("{} on links is beyond the paper: no assumption of Theorem 1 covers it", attack.kind())
                    }
                });
                attack_start(s, &mut file, k0, attack, links, *steps)?
            }
            Self::AttackStop { kind, links } => attack_stop(s, &mut file, k0, kind.as_deref(), links.as_deref())?,
            Self::AddFollower(n) => add_follower(s, &mut file, n)?,
            Self::DropFollower { follower } => drop_follower(s, &mut file, *follower, &mut warnings)?,
            Self::Reading { attack, followers, steps } => {
                warnings.push(format!(
                    "a {} attack is beyond the paper: no assumption of Theorem 1 covers it",
                    attack.kind()
                ));
                readings::reading_start(s, &mut file, k0, attack, followers, *steps)?
            }
            Self::ReadingStop { kind, followers } => {
                readings::reading_stop(s, &mut file, k0, kind.as_deref(), followers.as_deref())?
            }
        };
        let scenario = reload(s, &file)?;
        if let Self::AddFollower(n) = self {
            starts(&scenario, n.id, k0)?;
        }
        Ok(Applied { scenario, effect, warnings })
    }
}

/// Refuses a joiner that could not start: its twin's and agent's initial
/// values, as its outputs at the step it joins, are checked as the run will
/// (the bounds of `breakdown`), so that an accepted change never breaks
/// down when it takes effect.
fn starts(s: &Scenario, id: u32, k0: u64) -> Result<(), Refused> {
    let Some(i) = s.topology.index_of(id) else { return Ok(()) };
    let f = &s.followers[i];
    let cannot = |b: crate::breakdown::Breakdown| Refused(format!("follower {id} cannot start: {b}"));
    if let Some(t) = s.twin_config(i) {
        t.joining_after(k0 - 1, f.twin_y0, f.twin_u0).map_err(cannot)?;
    }
    s.agent_config(i).joining_after(k0 - 1, f.y0, f.u0).map_err(cannot)?;
    Ok(())
}

/// Validates an edited scenario file as `load` validates a file.
fn reload(s: &Scenario, file: &ScenarioFile) -> Result<Scenario, Refused> {
    let text = toml::to_string(file).map_err(|e| Refused(format!("the changed scenario does not serialise: {e}")))?;
    load(&s.name, &text, &Overrides::default()).map_err(|e| Refused(format!("the changed scenario is invalid: {e}")))
}

fn dos_file(file: &mut ScenarioFile) -> &mut DosFile {
    file.attack.dos.get_or_insert_with(DosFile::default)
}

/// DoS from k₀ (or [`FIRST_DOS_STEP`]) for `steps` steps: the interval is
/// checked, its links, then cut to what the energy bound allows, then
/// written into `file`; returns its effect in words.
fn dos_start(
    s: &Scenario,
    file: &mut ScenarioFile,
    k0: u64,
    links: Option<&[Link]>,
    steps: Option<u64>,
    warnings: &mut Vec<String>,
) -> Result<String, Refused> {
    if steps == Some(0) {
        return refuse("a DoS of 0 steps does nothing: give --for N with N ≥ 1");
    }
    let on = k0.max(FIRST_DOS_STEP);
    let end = s.steps + 1;
    let mut off = steps.map_or(end, |n| on.saturating_add(n).min(end));
    if on >= end {
        return refuse(format!("DoS acts from k = {FIRST_DOS_STEP} on, and the run ends at {}", s.steps));
    }
    if let Some(links) = links {
        check_links(s, links)?;
    }
    if links.is_none() && s.attack.dos_at(on) {
        let until = s.attack.dos.intervals().iter().find(|iv| iv.on <= on && on < iv.off).map_or(end, |iv| iv.off);
        return refuse(format!("DoS already cuts every link at step {on} (until {until}): stop it first"));
    }
    if let Some(bound) = &s.energy {
        off = within_energy(s, bound, on, off, warnings)?;
    }
    let what = write_dos(s, file, on, off, links, warnings);
    Ok(format!("DoS on {what} for k in [{on}, {off})"))
}

/// Refuses an empty list of links, or one with a link the topology lacks.
fn check_links(s: &Scenario, links: &[Link]) -> Result<(), Refused> {
    if links.is_empty() {
        return refuse("name at least one link J->I");
    }
    let missing: Vec<String> = links.iter().filter(|l| !l.exists_in(&s.topology)).map(Link::to_string).collect();
    if !missing.is_empty() {
        return refuse(format!(
            "not a link of the topology: {} (J->I means follower I hears J; 0 is the leader)",
            missing.join(", ")
        ));
    }
    Ok(())
}

/// Assumption 5, when the scenario bounds DoS: the attack [on, off) lasts
/// as long as the bound allows, like a drawn one; returns its end, said in
/// `warnings` when cut short, refused when not even step `on` fits.
fn within_energy(
    s: &Scenario,
    bound: &EnergyBound,
    on: u64,
    off: u64,
    warnings: &mut Vec<String>,
) -> Result<u64, Refused> {
    let fits = |off: u64| {
        let mut all = s.attack.union().intervals().to_vec();
        all.push(Interval { on, off });
        Schedule::merged(all).check_energy(bound).is_none()
    };
    if !fits(on + 1) {
        return refuse(format!(
            "the energy bound of Assumption 5 (M = {}, β = {}) leaves no DoS at step {on}: {} steps are attacked by then",
            bound.m,
            bound.beta,
            s.attack.union().attacked_up_to(on)
        ));
    }
    if fits(off) {
        return Ok(off);
    }
    // The longest attack that fits: fits() is monotone in off.
    let (mut lo, mut hi) = (on + 1, off);
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if fits(mid) { lo = mid } else { hi = mid }
    }
    warnings.push(format!(
        "cut short at k = {lo} by the energy bound of Assumption 5 (M = {}, β = {}); asked until {off}",
        bound.m, bound.beta
    ));
    Ok(lo)
}

/// Writes DoS on [on, off) into `file`: merged into the schedule of every
/// link, or a targeted attack on `links`; returns what it cuts, in words.
fn write_dos(
    s: &Scenario,
    file: &mut ScenarioFile,
    on: u64,
    off: u64,
    links: Option<&[Link]>,
    warnings: &mut Vec<String>,
) -> String {
    let interval = [on as i64, off as i64];
    let dos = dos_file(file);
    match links {
        None => {
            let mut all: Vec<Interval> = s.attack.dos.intervals().to_vec();
            all.push(Interval { on, off });
            dos.intervals = Schedule::merged(all).intervals().iter().map(|iv| [iv.on as i64, iv.off as i64]).collect();
            "every link".to_owned()
        }
        Some(links) => {
            let mut links = links.to_vec();
            links.sort();
            links.dedup();
            let names: Vec<String> = links.iter().map(Link::to_string).collect();
            dos.targeted.push(TargetedDosFile { links: names.clone(), intervals: vec![interval] });
            if s.attack.rule == crate::attacker::DosRule::UseReceived {
                warnings.push("per-link DoS under `use-received`: a time-varying graph, outside Theorem 1".into());
            }
            format!("link{} {}", if names.len() == 1 { "" } else { "s" }, names.join(", "))
        }
    }
}

fn dos_stop(file: &mut ScenarioFile, k0: u64) -> Result<String, Refused> {
    let dos = dos_file(file);
    let mut stopped = 0;
    let mut cut = |intervals: &mut Vec<[i64; 2]>| {
        let k = k0 as i64;
        for iv in intervals.iter_mut() {
            if iv[0] < k && k < iv[1] {
                iv[1] = k;
                stopped += 1;
            } else if iv[0] == k {
                iv[1] = k; // starts now: removed below
                stopped += 1;
            }
        }
        intervals.retain(|iv| iv[0] < iv[1]);
    };
    cut(&mut dos.intervals);
    for t in &mut dos.targeted {
        cut(&mut t.intervals);
    }
    dos.targeted.retain(|t| !t.intervals.is_empty());
    if stopped == 0 {
        return refuse(format!("no DoS is on at step {k0}"));
    }
    Ok(format!("DoS stopped at k = {k0} ({stopped} attack{})", if stopped == 1 { "" } else { "s" }))
}

/// Ends follower `id`'s actuation segments at `k0`, dropping later ones;
/// returns whether any was on or scheduled.
fn end_segments(file: &mut ScenarioFile, id: FollowerId, k0: u64) -> bool {
    let k = k0 as i64;
    let before = file.attack.actuation.len();
    let mut changed = false;
    file.attack.actuation.retain(|a| !(a.follower == i64::from(id) && a.from.unwrap_or(0) >= k));
    changed |= file.attack.actuation.len() != before;
    for a in &mut file.attack.actuation {
        if a.follower == i64::from(id) && a.until.is_none_or(|u| u > k) {
            a.until = Some(k);
            changed = true;
        }
    }
    changed
}

fn follower_index(s: &Scenario, id: FollowerId) -> Result<usize, Refused> {
    s.topology.index_of(id).ok_or_else(|| {
        let ids: Vec<String> = s.topology.ids().iter().map(|i| i.to_string()).collect();
        Refused(format!("follower {id} is not in the run (followers: {})", ids.join(", ")))
    })
}

fn aa_set(
    s: &Scenario,
    file: &mut ScenarioFile,
    k0: u64,
    id: FollowerId,
    signal: &str,
    gain: Option<&str>,
    warnings: &mut Vec<String>,
) -> Result<String, Refused> {
    let i = follower_index(s, id)?;
    let expr = Expr::parse(signal, SIGNAL_VARS).map_err(|e| Refused(format!("in `{signal}`: {e}")))?;
    if let Some(g) = gain {
        Expr::parse(g, SIGNAL_VARS).map_err(|e| Refused(format!("in the gain `{g}`: {e}")))?;
        warnings.push(format!(
            "θ_{id} = {g}: a multiplicative attack (beyond the paper) is covered by Assumption 6 only while |Δ(θu + χ)| < d̄"
        ));
    }
    // A χ the adversary would break down on at some step of the run (not a
    // number, or beyond the divergence bound) is refused: it would only
    // end the run there (`1/0` and `2e6` were once taken, with a warning).
    for k in k0..=s.steps {
        let v = expr.eval(&[k as f64, (k - k0) as f64]);
        if let Err(b) = crate::attacker::checked_chi(id, k, v, &s.limits) {
            return refuse(match b.cause {
                Cause::NonFinite { .. } => {
                    format!("χ_{id} = {signal} is {v} at k = {k}: an attack is a finite number at every step")
                }
                _ => format!(
                    "χ_{id} = {signal} is {v} at k = {k}, beyond the divergence bound {} (`breakdown.divergence_bound`): the run would break down there",
                    s.limits.divergence_bound
                ),
            });
        }
    }
    end_segments(file, id, k0);
    file.attack.actuation.push(ActuationFile {
        follower: i64::from(id),
        signal: signal.to_owned(),
        gain: gain.map(str::to_owned),
        from: Some(k0 as i64),
        until: None,
    });
    if let Some(c) = s.compensator {
        // Assumption 6 asks |Δχ| < d̄: the jump at k₀, then the new signal's own increments.
        let before = s.attack.chi(i, k0 - 1);
        let at = |k: u64| expr.eval(&[k as f64, (k - k0) as f64]);
        // NaN counts as too big.
        let too_big = |d: f64| d.is_nan() || d >= c.d_bar;
        let jump = (at(k0) - before).abs();
        if too_big(jump) {
            warnings.push(format!(
                "χ_{id} jumps by {jump} at k = {k0} (from {before} to {}): Assumption 6 asks |Δχ| < d̄ = {}",
                at(k0),
                c.d_bar
            ));
        }
        if let Some((worst, k)) = (k0 + 1..=s.steps).map(|k| ((at(k) - at(k - 1)).abs(), k)).find(|(d, _)| too_big(*d))
        {
            warnings.push(format!("|Δχ_{id}| = {worst} at k = {k} is not below d̄ = {} (Assumption 6)", c.d_bar));
        }
    }
    Ok(format!("χ_{id} = {signal} from k = {k0} (t = k − {k0})"))
}

fn aa_clear(s: &Scenario, file: &mut ScenarioFile, k0: u64, id: FollowerId) -> Result<String, Refused> {
    follower_index(s, id)?;
    if !end_segments(file, id, k0) {
        return refuse(format!("follower {id} has no actuation attack at or after step {k0}"));
    }
    Ok(format!("no actuation attack on follower {id} from k = {k0}"))
}

/// An attack on links from k₀ for `steps` steps, added to `file` as its
/// table's entry (the scenario's validation then checks it with the rest).
fn attack_start(
    s: &Scenario,
    file: &mut ScenarioFile,
    k0: u64,
    attack: &LinkTamper,
    links: &[Link],
    steps: Option<u64>,
) -> Result<String, Refused> {
    if steps == Some(0) {
        return refuse("an attack of 0 steps does nothing: give --for N with N ≥ 1");
    }
    check_links(s, links)?;
    let texts: Vec<String> = links.iter().map(Link::to_string).collect();
    let (from, until) = (Some(k0 as i64), steps.map(|n| k0.saturating_add(n).min(s.steps + 1) as i64));
    let a = &mut file.attack;
    match attack {
        LinkTamper::Fdi { value } => a.fdi.push(FdiFile { links: texts, value: value.clone(), from, until }),
        LinkTamper::Replay { record, looped } => a.replay.push(ReplayFile {
            links: texts,
            record: [record[0] as i64, record[1] as i64],
            looped: *looped,
            from: k0 as i64,
            until,
        }),
        LinkTamper::Delay { steps } => {
            let steps = steps.trim().parse::<i64>().map_or_else(|_| StepsFile::Expr(steps.clone()), StepsFile::Whole);
            a.delay.push(DelayFile { links: texts, steps, from, until });
        }
        LinkTamper::Loss { p } => a.loss.push(LossFile { links: texts, p: *p, from, until }),
    }
    let end = until.map_or_else(|| "the end".to_owned(), |u| u.to_string());
    Ok(format!("{} on {} for k in [{k0}, {end})", attack.kind(), join_links(links)))
}

/// Ends at k₀ the attacks on links of `kind` (every kind when `None`) on
/// `links` (every link when `None`); one that also acts on other links goes
/// on there. Scheduled later ones stay.
fn attack_stop(
    s: &Scenario,
    file: &mut ScenarioFile,
    k0: u64,
    kind: Option<&str>,
    links: Option<&[Link]>,
) -> Result<String, Refused> {
    if let Some(kind) = kind.filter(|k| !LINK_ATTACK_KINDS.contains(k)) {
        return refuse(format!("`{kind}` is not a kind of attack on links ({})", LINK_ATTACK_KINDS.join(", ")));
    }
    if let Some(links) = links {
        check_links(s, links)?;
    }
    let stopping = |k: &str| kind.is_none_or(|want| want == k);
    let on = |l: &String| links.is_none_or(|ls| l.parse::<Link>().is_ok_and(|l| ls.contains(&l)));
    let (a, k) = (&mut file.attack, k0 as i64);
    let mut stopped = 0;
    if stopping("fdi") {
        stopped += stop_entries(&mut a.fdi, k, &on);
    }
    if stopping("replay") {
        stopped += stop_entries(&mut a.replay, k, &on);
    }
    if stopping("delay") {
        stopped += stop_entries(&mut a.delay, k, &on);
    }
    if stopping("loss") {
        stopped += stop_entries(&mut a.loss, k, &on);
    }
    if stopped == 0 {
        return refuse(format!(
            "no attack on links{} is on at step {k0}",
            kind.map(|k| format!(" of kind {k}")).unwrap_or_default()
        ));
    }
    Ok(format!("attacks on links stopped at k = {k0} ({stopped})"))
}

/// An entry of an attack table, as `attack stop` edits it: what it acts on
/// (links, or followers' readings) and its steps.
trait Entry: Clone {
    /// A link's text, or a follower's id.
    type Target;
    fn targets(&mut self) -> &mut Vec<Self::Target>;
    fn from(&self) -> i64;
    fn until(&mut self) -> &mut Option<i64>;
}

macro_rules! entry {
    ($($ty:ty, $targets:ident: $target:ty => $from:expr),+ $(,)?) => {$(
        impl Entry for $ty {
            type Target = $target;
            fn targets(&mut self) -> &mut Vec<$target> {
                &mut self.$targets
            }
            fn from(&self) -> i64 {
                $from(self)
            }
            fn until(&mut self) -> &mut Option<i64> {
                &mut self.until
            }
        }
    )+};
}

entry!(
    FdiFile, links: String => |e: &FdiFile| e.from.unwrap_or(1),
    ReplayFile, links: String => |e: &ReplayFile| e.from,
    DelayFile, links: String => |e: &DelayFile| e.from.unwrap_or(1),
    LossFile, links: String => |e: &LossFile| e.from.unwrap_or(1),
    SensorFile, followers: i64 => |e: &SensorFile| e.from.unwrap_or(1),
    ReferenceFile, followers: i64 => |e: &ReferenceFile| e.from.unwrap_or(1),
);

/// Ends at k the entries of `list` on at k on a target `on` names; an entry
/// also on other targets is split, those going on as they were (same `from`,
/// so `t` and a replay's place run on). Returns how many were on.
fn stop_entries<E: Entry>(list: &mut Vec<E>, k: i64, on: &impl Fn(&E::Target) -> bool) -> usize {
    let mut stopped = 0;
    let mut going_on = Vec::new();
    for e in list.iter_mut() {
        if e.from() >= k || e.until().is_some_and(|u| u <= k) || !e.targets().iter().any(on) {
            continue;
        }
        stopped += 1;
        let (stop, keep): (Vec<E::Target>, Vec<E::Target>) = e.targets().drain(..).partition(|t| on(t));
        if !keep.is_empty() {
            let mut rest = e.clone();
            *rest.targets() = keep;
            going_on.push(rest);
        }
        *e.targets() = stop;
        *e.until() = Some(k);
    }
    list.extend(going_on);
    stopped
}

fn hears_map(file: &mut ScenarioFile) -> &mut std::collections::BTreeMap<String, Vec<i64>> {
    // The resolved file always lists `hears` explicitly.
    file.topology.hears.get_or_insert_with(Default::default)
}

fn add_follower(s: &Scenario, file: &mut ScenarioFile, n: &NewFollower) -> Result<String, Refused> {
    if n.id == 0 {
        return refuse("follower ids start at 1 (0 is the leader)");
    }
    if s.topology.index_of(n.id).is_some() {
        return refuse(format!("follower {} is in the run already", n.id));
    }
    if n.hears.contains(&crate::attacker::LEADER_ID) {
        return refuse(format!("0 is the leader: follower {} hears it with --pinned, not in --hears", n.id));
    }
    for h in &n.hears {
        follower_index(s, *h)?;
    }
    match (&n.twin, s.twin_layer) {
        (None, true) => return refuse("the run has a twin layer: give the twin's model too (--twin)"),
        (Some(_), false) => return refuse("the run has no twin layer (twin_layer = false): give no --twin"),
        _ => {}
    }
    for (what, src) in [("plant", Some(&n.plant)), ("twin", n.twin.as_ref())] {
        if let Some(src) = src {
            Expr::parse(src, crate::scenario::MODEL_VARS).map_err(|e| Refused(format!("{what} `{src}`: {e}")))?;
        }
    }
    if !n.pinned && n.hears.iter().all(|h| s.topology.unreachable().contains(h)) {
        return refuse(format!(
            "follower {} would have no path from the leader (Assumption 1): pin it (--pinned) or let it hear a follower that has one",
            n.id
        ));
    }
    let mut hears: Vec<i64> = n.hears.iter().map(|&h| i64::from(h)).collect();
    hears.sort_unstable();
    hears.dedup();
    hears_map(file).insert(n.id.to_string(), hears);
    if n.pinned {
        file.topology.pinned.push(i64::from(n.id));
        file.topology.pinned.sort_unstable();
    }
    let id = i64::from(n.id);
    let at = file.followers.partition_point(|f| f.id < id);
    file.followers.insert(
        at,
        crate::scenario::file::FollowerFile {
            id,
            plant: Some(n.plant.clone()),
            twin: n.twin.clone(),
            y0: Some(n.y0),
            twin_y0: s.twin_layer.then_some(n.twin_y0),
            u0: Some(0.0),
            twin_u0: s.twin_layer.then_some(0.0),
            twin_control: None,
            agent_control: None,
        },
    );
    let heard = if n.hears.is_empty() {
        "no follower".to_owned()
    } else {
        n.hears.iter().map(|h| h.to_string()).collect::<Vec<_>>().join(", ")
    };
    Ok(format!("follower {} joins, hearing {heard}{}", n.id, if n.pinned { " and the leader" } else { "" }))
}

fn drop_follower(
    s: &Scenario,
    file: &mut ScenarioFile,
    id: FollowerId,
    warnings: &mut Vec<String>,
) -> Result<String, Refused> {
    follower_index(s, id)?;
    if s.len() == 1 {
        return refuse(format!("follower {id} is the last one: a run needs at least one follower"));
    }
    let gone = i64::from(id);
    file.followers.retain(|f| f.id != gone);
    let hears = hears_map(file);
    hears.remove(&id.to_string());
    let mut deaf = Vec::new();
    for (i, js) in hears.iter_mut() {
        if js.contains(&gone) {
            js.retain(|&j| j != gone);
            deaf.push(i.clone());
        }
    }
    file.topology.pinned.retain(|&p| p != gone);
    file.attack.actuation.retain(|a| a.follower != gone);
    let untouched = |l: &String| l.parse::<Link>().is_ok_and(|l| l.from != id && l.to != id);
    if let Some(dos) = &mut file.attack.dos {
        for t in &mut dos.targeted {
            t.links.retain(untouched);
        }
        dos.targeted.retain(|t| !t.links.is_empty());
    }
    let a = &mut file.attack;
    a.fdi.iter_mut().for_each(|e| e.links.retain(untouched));
    a.fdi.retain(|e| !e.links.is_empty());
    a.replay.iter_mut().for_each(|e| e.links.retain(untouched));
    a.replay.retain(|e| !e.links.is_empty());
    a.delay.iter_mut().for_each(|e| e.links.retain(untouched));
    a.delay.retain(|e| !e.links.is_empty());
    a.loss.iter_mut().for_each(|e| e.links.retain(untouched));
    a.loss.retain(|e| !e.links.is_empty());
    a.sensor.iter_mut().for_each(|e| e.followers.retain(|&f| f != gone));
    a.sensor.retain(|e| !e.followers.is_empty());
    a.reference.iter_mut().for_each(|e| e.followers.retain(|&f| f != gone));
    a.reference.retain(|e| !e.followers.is_empty());
    // Who is left without a path from the leader: warned, and allowed.
    let mut probe = file.clone();
    probe.topology.allow_unreachable = true;
    let after = reload(s, &probe)?;
    let lost = after.topology.unreachable();
    if !lost.is_empty() {
        let ids: Vec<String> = lost.iter().map(|i| i.to_string()).collect();
        warnings.push(format!(
            "follower{} {} lost every path to the leader (Assumption 1): {} on without it",
            if lost.len() == 1 { "" } else { "s" },
            ids.join(", "),
            if lost.len() == 1 { "it goes" } else { "they go" }
        ));
        file.topology.allow_unreachable = true;
    }
    Ok(if deaf.is_empty() {
        format!("follower {id} leaves")
    } else {
        format!("follower {id} leaves; follower(s) {} no longer hear it", deaf.join(", "))
    })
}

/// Changes with the steps they take effect at, in order.
pub type Plan = Vec<(u64, Change)>;

/// Steps a live change is rehearsed for before it is accepted, from the
/// step it takes effect at (fewer where the run ends sooner).
pub const REHEARSAL_STEPS: u64 = 10;

/// Rehearses `change`, to take effect at step `at`, on a running system
/// before it is accepted: from `state` (the system after some step of
/// `s`), with the changes already accepted (`pending`, at their steps),
/// the system is stepped in process through [`REHEARSAL_STEPS`] steps from
/// `at` by the very step functions its members run, so by the same
/// breakdown rules. Refused when it breaks down there with `change` and
/// not without it: a joiner whose model breaks down at its first steps
/// (`u/(y-y)`, `exp(1000)*u`), say. A breakdown that comes anyway is not
/// the change's.
pub fn rehearse(
    s: &Scenario,
    state: &SystemState,
    pending: &[(u64, Change)],
    at: u64,
    change: &Change,
) -> Result<(), Refused> {
    let through = at.saturating_add(REHEARSAL_STEPS - 1).min(s.steps);
    let Some(b) = trial(s, state, pending, Some((at, change)), through)? else { return Ok(()) };
    if let Some(anyway) = trial(s, state, pending, None, through)?
        && anyway.step <= b.step
    {
        return Ok(());
    }
    refuse(match change {
        Change::AddFollower(n) => format!("follower {} cannot start: {b}", n.id),
        _ => format!("it would break the run down: {b}"),
    })
}

/// Steps `s` from `state` through step `through` with `pending` and then
/// `candidate` applied at their steps; the breakdown, if one comes. A
/// pending change that no longer applies is left out, as the run leaves
/// it out; the candidate refused is the refusal.
fn trial(
    s: &Scenario,
    state: &SystemState,
    pending: &[(u64, Change)],
    candidate: Option<(u64, &Change)>,
    through: u64,
) -> Result<Option<Breakdown>, Refused> {
    let mut sim = Sim::rehearsal(s, state.clone(), through.saturating_sub(state.leader.k));
    let mut plan =
        pending.iter().map(|(at, c)| (*at, c, false)).chain(candidate.map(|(at, c)| (at, c, true))).peekable();
    while sim.state().leader.k < through {
        let k = sim.state().leader.k + 1;
        while let Some((_, change, is_candidate)) = plan.next_if(|(at, _, _)| *at <= k) {
            match sim.change(change) {
                Err(why) if is_candidate => return Err(why),
                _ => {}
            }
        }
        if let Err(b) = sim.step() {
            return Ok(Some(b));
        }
    }
    Ok(None)
}

/// The attacks of `s` in force at step `k`, and the next DoS after it, in words
/// (for `ctl status` and the monitor).
pub fn attacks_at(s: &Scenario, k: u64) -> Vec<String> {
    let mut out = Vec::new();
    let covering = |sch: &Schedule| sch.intervals().iter().find(|iv| iv.on <= k && k < iv.off).copied();
    if let Some(iv) = covering(&s.attack.dos).filter(|_| k >= FIRST_DOS_STEP) {
        out.push(format!("DoS on every link until k = {}", iv.off));
    }
    for t in &s.attack.targeted {
        if let Some(iv) = covering(&t.schedule).filter(|_| k >= FIRST_DOS_STEP) {
            let names: Vec<String> = t.links.iter().map(Link::to_string).collect();
            out.push(format!("DoS on {} until k = {}", names.join(", "), iv.off));
        }
    }
    let next = s
        .attack
        .dos
        .intervals()
        .iter()
        .chain(s.attack.targeted.iter().flat_map(|t| t.schedule.intervals()))
        .filter(|iv| iv.on > k)
        .min_by_key(|iv| iv.on);
    if let Some(iv) = next {
        out.push(format!("next DoS at k = {} (to {})", iv.on, iv.off));
    }
    for (i, segments) in s.attack.actuation.iter().enumerate() {
        if let Some(a) = segments.iter().find(|a| a.covers(k)) {
            let until = a.until.map_or(String::new(), |u| format!(" until k = {u}"));
            let gain = a.gain.as_ref().map_or(String::new(), |g| format!(", θ = {}", g.source()));
            out.push(format!("χ_{} = {}{gain} from k = {}{until}", s.attack.ids[i], a.signal.source(), a.from));
        }
    }
    for a in s.attack.links.attacks().iter().filter(|a| a.covers(k)) {
        let until = a.until.map_or(String::new(), |u| format!(" until k = {u}"));
        out.push(format!("{} from k = {}{until}", a.describe(), a.from));
    }
    for a in s.attack.cpl.attacks.iter().filter(|a| crate::attacker::in_steps(k, a.from, a.until)) {
        let until = a.until.map_or(String::new(), |u| format!(" until k = {u}"));
        out.push(format!("{} from k = {}{until}", a.describe(), a.from));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::embedded;
    use crate::sim::{simulate, simulate_with};

    /// Guards a drop of a follower whose readings are attacked: it leaves
    /// the attacks (an entry of it alone goes), the others keep theirs, and
    /// the run still passes readings through the adversary.
    #[test]
    fn a_dropped_follower_leaves_the_attacks_on_readings() {
        let e = embedded("paper-sensor").unwrap();
        let s = load(e.name, e.text, &Overrides::default()).unwrap();
        for id in [2, 3, 4] {
            let applied = Change::DropFollower { follower: id }.apply(&s, 310).unwrap();
            let cpl = &applied.scenario.attack.cpl;
            assert_eq!(cpl.attacks.len(), 2, "follower {id}");
            assert!(cpl.attacks.iter().all(|a| !a.followers.contains(&id)) && cpl.through_adversary);
        }
    }

    /// Guards reading records written before `aa set --gain` existed: an
    /// `aa-set` without a gain is one without a multiplicative attack.
    #[test]
    fn an_old_aa_set_reads_without_a_gain() {
        let c: Change = serde_json::from_str(r#"{"aa-set":{"follower":1,"signal":"0.01*k"}}"#).unwrap();
        assert_eq!(c, Change::AaSet { follower: 1, signal: "0.01*k".into(), gain: None });
        let with = Change::AaSet { follower: 1, signal: "0.01*k".into(), gain: Some("0.1".into()) };
        let a = with.apply(&paper(), 400).unwrap();
        assert_eq!(a.scenario.attack.ubar(0, 450, 2.0, 0.5), (1.0 + 0.1) * 2.0 + 0.5);
        assert_eq!(a.scenario.attack.ubar(0, 399, 2.0, 0.5), 2.0 + 0.5);
    }

    fn paper() -> Scenario {
        let e = embedded("paper").unwrap();
        load(e.name, e.text, &Overrides::default()).unwrap()
    }

    fn rows_before(out: &crate::sim::SimOutput, k: u64) -> Vec<crate::record::Row> {
        out.rows.iter().filter(|r| r.k < k).cloned().collect()
    }

    /// Guards the contract of a change: nothing before its step moves, and
    /// something after it does (a change that did nothing would pass the first half).
    #[test]
    fn a_change_leaves_the_past_alone_and_changes_the_future() {
        let s = paper();
        let base = simulate(&s);
        for change in [
            Change::DosStart { links: None, steps: Some(15) },
            Change::DosStart { links: Some(vec!["0->1".parse().unwrap(), "3->2".parse().unwrap()]), steps: None },
            Change::AaSet { follower: 2, signal: "0.02*t".into(), gain: None },
            Change::AaClear { follower: 1 },
        ] {
            let out = simulate_with(&s, &vec![(300, change.clone())]).unwrap();
            assert_eq!(rows_before(&out, 300), rows_before(&base, 300), "{change}");
            assert_ne!(out.rows, base.rows, "{change} changed nothing");
            assert!(out.breakdown.is_none(), "{change}");
        }
    }

    /// Guards the energy bound: a live DoS without an end lasts only as long as
    /// Assumption 5 allows, and the resulting scenario validates.
    #[test]
    fn open_dos_is_cut_by_the_energy_bound() {
        let s = paper();
        let a = Change::DosStart { links: None, steps: None }.apply(&s, 300).unwrap();
        assert!(a.warnings.iter().any(|w| w.contains("energy bound")), "{:?}", a.warnings);
        let e = s.energy.unwrap();
        assert!(a.scenario.attack.union().check_energy(&e).is_none());
        assert!(a.scenario.attack.dos_at(300) && a.scenario.attack.dos_at(301));
        assert!(!a.scenario.attack.dos_at(s.steps));
    }

    /// Guards refusals: each bad change says why and names the offending part.
    #[test]
    fn bad_changes_are_refused() {
        let s = paper();
        let refused = |c: Change, k: u64| c.apply(&s, k).unwrap_err().0;
        assert!(refused(Change::DosStop, 300).contains("no DoS is on"));
        assert!(refused(Change::DosStart { links: None, steps: Some(3) }, 22).contains("already cuts"));
        assert!(
            refused(Change::DosStart { links: Some(vec!["2->1".parse().unwrap()]), steps: None }, 300).contains("2->1")
        );
        assert!(refused(Change::AaSet { follower: 9, signal: "k".into(), gain: None }, 300).contains("follower 9"));
        assert!(refused(Change::AaSet { follower: 1, signal: "k*z".into(), gain: None }, 300).contains("k*z"));
        let cleared = Change::AaClear { follower: 2 }.apply(&s, 300).unwrap().scenario;
        assert!(Change::AaClear { follower: 2 }.apply(&cleared, 301).unwrap_err().0.contains("no actuation attack"));
        assert!(refused(Change::DosStop, 5000).contains("outside"));
        assert!("1-2".parse::<Link>().is_err() && "2->0".parse::<Link>().is_err());
    }

    /// Guards the segment semantics: after `aa set` at k₀, χ = signal(k, k − k₀);
    /// after `aa clear`, 0; the jump warning fires for a step change.
    #[test]
    fn actuation_segments() {
        let s = paper();
        let a = Change::AaSet { follower: 1, signal: "0.5 + 0.001*t".into(), gain: None }.apply(&s, 400).unwrap();
        assert_eq!(a.scenario.attack.chi(0, 399), s.attack.chi(0, 399));
        assert_eq!(a.scenario.attack.chi(0, 400), 0.5);
        assert_eq!(a.scenario.attack.chi(0, 410), 0.5 + 0.001 * 10.0);
        assert!(a.warnings.iter().any(|w| w.contains("jumps")), "{:?}", a.warnings);
        let c = Change::AaClear { follower: 1 }.apply(&a.scenario, 500).unwrap();
        assert_eq!(c.scenario.attack.chi(0, 499), a.scenario.attack.chi(0, 499));
        assert_eq!(c.scenario.attack.chi(0, 500), 0.0);
    }

    fn joiner(id: FollowerId, hears: Vec<FollowerId>, pinned: bool) -> NewFollower {
        NewFollower {
            id,
            plant: "abs(y)*u/(1+abs(y)^2) + 0.6*u".into(),
            twin: Some("abs(y)*u/(1+abs(y)^2) + u".into()),
            hears,
            pinned,
            y0: 0.0,
            twin_y0: 0.1,
        }
    }

    /// Guards membership changes in the model: a joiner's rows start at its
    /// step with its y0 (finding: `--y0` had no effect), its transient is its
    /// own, a dropped follower's rows end before it, everyone else's rows
    /// before the change are untouched, and the run completes without a
    /// breakdown.
    #[test]
    fn followers_join_and_leave() {
        let s = paper();
        let base = simulate(&s);
        let plan =
            vec![(300, Change::AddFollower(joiner(5, vec![2, 4], false))), (500, Change::DropFollower { follower: 4 })];
        let out = simulate_with(&s, &plan).unwrap();
        assert!(out.breakdown.is_none());
        assert_eq!(rows_before(&out, 300), rows_before(&base, 300));
        let ks = |id: FollowerId| -> Vec<u64> { out.rows.iter().filter(|r| r.id == id).map(|r| r.k).collect() };
        assert_eq!(ks(5), (300..=1000).collect::<Vec<_>>());
        assert_eq!(ks(4), (0..500).collect::<Vec<_>>());
        assert_eq!(ks(1).len(), 1001);
        // Sorted by (k, id), as the CSV promises.
        assert!(out.rows.windows(2).all(|w| (w[0].k, w[0].id) < (w[1].k, w[1].id)));
        // The joiner tracks the leader after its own transient.
        let m = crate::metrics::compute(&out.rows, 200);
        let five = m.followers.iter().find(|f| f.id == 5).unwrap();
        assert!(five.cpl.max_abs_after.unwrap() < 1.0, "{five:?}");
        assert_eq!(m.followers.len(), 5);
        // ... counted from its join on: after k0 + 200 = 500.
        assert!(five.cpl.max_abs_after_step.unwrap() >= 500, "{five:?}");
        // Its y0 and twin's y0 are its outputs at the step it joins, recorded.
        let first = out.rows.iter().find(|r| r.id == 5).unwrap();
        assert_eq!((first.k, first.y, first.twin.unwrap().yt), (300, 0.0, 0.1));
        let moved = NewFollower { y0: 0.7, twin_y0: -0.3, ..joiner(5, vec![2, 4], false) };
        let out = simulate_with(&s, &vec![(300, Change::AddFollower(moved))]).unwrap();
        let first = out.rows.iter().find(|r| r.id == 5).unwrap();
        assert_eq!((first.k, first.y, first.twin.unwrap().yt), (300, 0.7, -0.3));
    }

    /// Guards the refusals of membership changes and the warning when a drop
    /// leaves followers without a path from the leader.
    #[test]
    fn membership_refusals_and_lost_paths() {
        let s = paper();
        let refused = |c: Change| c.apply(&s, 300).unwrap_err().0;
        assert!(refused(Change::AddFollower(joiner(3, vec![1], false))).contains("in the run already"));
        // A χ that is not a number at some step is refused, not accepted.
        let why = refused(Change::AaSet { follower: 1, signal: "1/(k-700)".into(), gain: None });
        assert!(why.contains("is inf at k = 700"), "{why}");
        // A joiner that would break down as it starts is refused, not accepted.
        let far = NewFollower { y0: 2e6, ..joiner(6, vec![1], false) };
        let why = refused(Change::AddFollower(far));
        assert!(why.contains("follower 6 cannot start") && why.contains("divergence bound"), "{why}");
        assert!(refused(Change::AddFollower(joiner(6, vec![9], false))).contains("follower 9 is not in the run"));
        assert!(refused(Change::AddFollower(joiner(6, vec![], false))).contains("no path from the leader"));
        let mut no_twin = joiner(6, vec![1], false);
        no_twin.twin = None;
        assert!(refused(Change::AddFollower(no_twin)).contains("--twin"));
        let mut bad = joiner(6, vec![1], false);
        bad.plant = "u*q".into();
        assert!(refused(Change::AddFollower(bad)).contains("u*q"));
        assert!(refused(Change::DropFollower { follower: 8 }).contains("follower 8 is not in the run"));
        let a = Change::DropFollower { follower: 1 }.apply(&s, 300).unwrap();
        assert!(a.warnings.is_empty(), "{:?}", a.warnings);
        let b = Change::DropFollower { follower: 3 }.apply(&a.scenario, 301).unwrap();
        assert!(b.warnings.iter().any(|w| w.contains("2, 4 lost every path")), "{:?}", b.warnings);
        assert_eq!(b.scenario.topology.ids(), &[2, 4]);
        let out = simulate_with(
            &s,
            &vec![(300, Change::DropFollower { follower: 1 }), (301, Change::DropFollower { follower: 3 })],
        )
        .unwrap();
        assert!(out.breakdown.is_none() && out.last_step == 1000);
    }

    /// The system of `s` after step `k`, as a run holds it at boundary k + 1.
    fn after(s: &Scenario, k: u64) -> SystemState {
        let mut sim = Sim::new(s).unwrap();
        for _ in 0..k {
            sim.step().unwrap();
        }
        sim.state().clone()
    }

    /// Guards finding 8 of issue 20: a joiner whose model breaks down at its
    /// first steps (a zero denominator, inf, NaN, in the plant or the twin)
    /// is refused with the simulator's report, where it was once accepted
    /// and the run broke down (exit 3); a sound joiner passes, and so does
    /// a change made just before a breakdown that comes anyway.
    #[test]
    fn a_joiner_that_breaks_down_at_once_is_refused() {
        let s = paper();
        let state = after(&s, 299);
        let rehearsed = |n: NewFollower| rehearse(&s, &state, &[], 300, &Change::AddFollower(n));
        rehearsed(joiner(6, vec![1], false)).unwrap();
        let with = |plant: &str, twin: &str| NewFollower {
            plant: plant.into(),
            twin: Some(twin.into()),
            ..joiner(6, vec![1], false)
        };
        for (plant, twin, cause) in [
            ("u/(y-y)", "u", "a denominator of `u/(y-y)` is 0"),
            ("u*1e308*1e308", "u", "is not a finite number"),
            ("exp(1000)*u", "u", "is not a finite number"),
            ("u", "u/0", "a denominator of `u/0` is 0"),
        ] {
            let why = rehearsed(with(plant, twin)).unwrap_err().0;
            assert!(why.starts_with("follower 6 cannot start: breakdown at step 30"), "{plant} / {twin}: {why}");
            assert!(why.contains(cause), "{plant} / {twin}: {why}");
        }
        // A run that breaks down at k = 295 by itself (χ₁ = 3400 k passes
        // the bound): a change at 290 is not refused for it, a joiner that
        // breaks down at once still is.
        let doomed = load(
            "paper",
            embedded("paper").unwrap().text,
            &Overrides {
                set: vec![("attack.actuation[0].signal".into(), "\"3.4e3*k\"".into())],
                ..Overrides::default()
            },
        )
        .unwrap();
        let state = after(&doomed, 289);
        rehearse(&doomed, &state, &[], 290, &Change::DosStart { links: None, steps: Some(3) }).unwrap();
        rehearse(&doomed, &state, &[], 290, &Change::AaClear { follower: 2 }).unwrap();
        let why = rehearse(&doomed, &state, &[], 290, &Change::AddFollower(with("u/(y-y)", "u"))).unwrap_err().0;
        assert!(why.contains("step 290"), "{why}");
    }

    /// Guards finding 8 of issue 20 for attacks: `aa set` with a χ beyond
    /// the divergence bound at any step it would act in the run (`2e6` at
    /// once, `1e4*t` a hundred steps on) is refused, naming the step and
    /// the bound, where it was only warned about and the run broke down; a
    /// χ within the bound to the end is taken.
    #[test]
    fn an_attack_beyond_the_divergence_bound_is_refused() {
        let s = paper();
        let refused = |signal: &str| {
            Change::AaSet { follower: 1, signal: signal.into(), gain: None }.apply(&s, 300).unwrap_err().0
        };
        let why = refused("2e6");
        assert!(why.contains("is 2000000 at k = 300") && why.contains("divergence bound 1000000"), "{why}");
        assert!(refused("1e4*t").contains("at k = 401"));
        assert!(refused("1/(k-700)").contains("is inf at k = 700"));
        Change::AaSet { follower: 1, signal: "1e3*t/700".into(), gain: None }.apply(&s, 300).unwrap();
    }

    /// Guards finding 11 of issue 20: a joiner that names 0 (the leader)
    /// among those it hears is pointed to `--pinned`, not told that
    /// "follower 0 is not in the run".
    #[test]
    fn hearing_the_leader_is_pinned() {
        let why = Change::AddFollower(joiner(6, vec![0, 1], false)).apply(&paper(), 300).unwrap_err().0;
        assert!(why.contains("0 is the leader") && why.contains("--pinned"), "{why}");
    }

    /// Guards the stop semantics: `dos stop` inside a scheduled interval ends
    /// it there; the later scheduled intervals stay.
    #[test]
    fn dos_stop_ends_the_current_interval_only() {
        let s = paper();
        let a = Change::DosStop.apply(&s, 22).unwrap();
        assert!(a.scenario.attack.dos_at(21) && !a.scenario.attack.dos_at(22) && a.scenario.attack.dos_at(60));
    }
}
