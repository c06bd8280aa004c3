//! Live attacks on what agents read ([`Change::Reading`],
//! [`Change::ReadingStop`]): an `[[attack.sensor]]` or `[[attack.reference]]`
//! entry from k₀, or the entries on at k₀ ended there.

use serde::{Deserialize, Serialize};

use super::{Refused, follower_index, refuse, stop_entries};
use crate::scenario::Scenario;
use crate::scenario::file::{ReferenceFile, ScenarioFile, SensorFile};
use crate::topology::FollowerId;

/// What a live attack on readings does, with the fields of its scenario table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReadingTamper {
    /// `[[attack.sensor]]`: the controller reads `value`, in `y`, `k`, `t`.
    Sensor {
        /// s(k, t, y).
        value: String,
    },
    /// `[[attack.reference]]`: each reference value v becomes `value`.
    Reference {
        /// a(k, t, v).
        value: String,
    },
    /// `[[attack.reference]] cut = true`: no reference arrives.
    Cut,
}

impl ReadingTamper {
    /// Its table's name.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Sensor { .. } => "sensor",
            Self::Reference { .. } | Self::Cut => "reference",
        }
    }
}

/// The kinds of attack on readings, as `ctl attack stop` names them.
pub const READING_ATTACK_KINDS: &[&str] = &["sensor", "reference"];

/// Why a run cannot take an attack on readings it does not route through the adversary.
fn routed(s: &Scenario) -> Result<(), Refused> {
    if s.attack.cpl.through_adversary {
        return Ok(());
    }
    refuse(
        "in this run twins send their references and agents read their sensors directly, not through the adversary: \
         start it from a scenario with `through_adversary = true` under [attack] (or an [[attack.sensor]] or \
         [[attack.reference]] entry)",
    )
}

fn check_followers(s: &Scenario, followers: &[FollowerId]) -> Result<(), Refused> {
    if followers.is_empty() {
        return refuse("name at least one follower");
    }
    for &id in followers {
        follower_index(s, id)?;
    }
    Ok(())
}

fn ids(followers: &[FollowerId]) -> Vec<i64> {
    followers.iter().map(|&id| i64::from(id)).collect()
}

fn names(followers: &[FollowerId]) -> String {
    followers.iter().map(u32::to_string).collect::<Vec<_>>().join(",")
}

/// The attack `attack` on `followers` from k₀ for `steps` steps (to the end: `None`).
pub(super) fn reading_start(
    s: &Scenario,
    file: &mut ScenarioFile,
    k0: u64,
    attack: &ReadingTamper,
    followers: &[FollowerId],
    steps: Option<u64>,
) -> Result<String, Refused> {
    routed(s)?;
    if steps == Some(0) {
        return refuse("an attack of 0 steps does nothing: give --for N with N ≥ 1");
    }
    if attack.kind() == "reference" && !s.twin_layer {
        return refuse("the run has no twin layer (twin_layer = false): no reference to attack");
    }
    check_followers(s, followers)?;
    let (from, until) = (Some(k0 as i64), steps.map(|n| k0.saturating_add(n).min(s.steps + 1) as i64));
    let a = &mut file.attack;
    match attack {
        ReadingTamper::Sensor { value } => {
            a.sensor.push(SensorFile { followers: ids(followers), value: value.clone(), from, until });
        }
        ReadingTamper::Reference { value } => a.reference.push(ReferenceFile {
            followers: ids(followers),
            value: Some(value.clone()),
            cut: None,
            from,
            until,
        }),
        ReadingTamper::Cut => {
            a.reference.push(ReferenceFile { followers: ids(followers), value: None, cut: Some(true), from, until });
        }
    }
    let end = until.map_or_else(|| "the end".to_owned(), |u| u.to_string());
    Ok(format!("{} attack on {} for k in [{k0}, {end})", attack.kind(), names(followers)))
}

/// Ends at k₀ the attacks on readings of `kind` (both when `None`) on
/// `followers` (all when `None`).
pub(super) fn reading_stop(
    s: &Scenario,
    file: &mut ScenarioFile,
    k0: u64,
    kind: Option<&str>,
    followers: Option<&[FollowerId]>,
) -> Result<String, Refused> {
    if let Some(kind) = kind.filter(|k| !READING_ATTACK_KINDS.contains(k)) {
        return refuse(format!("`{kind}` is not a kind of attack on readings ({})", READING_ATTACK_KINDS.join(", ")));
    }
    if let Some(f) = followers {
        check_followers(s, f)?;
    }
    let stopping = |k: &str| kind.is_none_or(|want| want == k);
    let on = |&f: &i64| followers.is_none_or(|fs| fs.iter().any(|&id| i64::from(id) == f));
    let (a, k) = (&mut file.attack, k0 as i64);
    let mut stopped = 0;
    if stopping("sensor") {
        stopped += stop_entries(&mut a.sensor, k, &on);
    }
    if stopping("reference") {
        stopped += stop_entries(&mut a.reference, k, &on);
    }
    if stopped == 0 {
        return refuse(format!(
            "no attack on readings{} is on at step {k0}",
            kind.map(|k| format!(" of kind {k}")).unwrap_or_default()
        ));
    }
    Ok(format!("attacks on readings stopped at k = {k0} ({stopped})"))
}
