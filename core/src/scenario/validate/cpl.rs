//! `[[attack.sensor]]`, `[[attack.reference]]` and `[attack]
//! through_adversary` → [`CplAttacks`], every problem at once.

use super::{Checker, list_ids};
use crate::cpl_attack::{CplAttack, CplAttacks, CplTamper, SENSOR_VARS};
use crate::scenario::file::AttackFile;
use crate::scenario::spans::Seg;
use crate::tamper::FDI_VARS;
use crate::topology::FollowerId;

/// The attacks on agents' readings of `f`, for followers `ids`. Without the
/// twin layer there is no reference: its attacks are checked, and do nothing
/// (the ablation of a scenario that has them runs its sensor attacks alone).
pub(super) fn cpl_attacks(c: &mut Checker<'_>, f: &AttackFile, ids: &[FollowerId], twin_layer: bool) -> CplAttacks {
    let mut read: Vec<(&'static str, usize, CplAttack)> = Vec::new();
    for (n, a) in f.sensor.iter().enumerate() {
        let w = window(c, "sensor", n, &a.followers, a.from, a.until, ids);
        let value = c.expr(path!["attack", "sensor", n, "value"], &a.value, SENSOR_VARS);
        if let (Some((followers, from, until)), Some(s)) = (w, value) {
            read.push(("sensor", n, CplAttack { tamper: CplTamper::Sensor(s), followers, from, until }));
        }
    }
    for (n, a) in f.reference.iter().enumerate() {
        let w = window(c, "reference", n, &a.followers, a.from, a.until, ids);
        let tamper = match (&a.value, a.cut) {
            (Some(v), None | Some(false)) => {
                c.expr(path!["attack", "reference", n, "value"], v, FDI_VARS).map(CplTamper::Reference)
            }
            (None, Some(true)) => Some(CplTamper::Cut),
            (Some(_), Some(true)) => {
                c.err(
                    path!["attack", "reference", n],
                    "give `value` (false data) or `cut = true` (nothing arrives), not both",
                );
                None
            }
            (None, _) => {
                c.err(
                    path!["attack", "reference", n],
                    "give `value` = a(k, t, v) (false data) or `cut = true` (nothing arrives)",
                );
                None
            }
        };
        if let (Some((followers, from, until)), Some(tamper)) = (w, tamper)
            && twin_layer
        {
            read.push(("reference", n, CplAttack { tamper, followers, from, until }));
        }
    }
    check_overlaps(c, &read);
    let through_adversary = f.through_adversary.unwrap_or(!read.is_empty());
    if !through_adversary && !read.is_empty() {
        c.err(
            path!["attack", "through_adversary"],
            "the attacks on sensors and references act in the adversary: they need through_adversary = true",
        );
    }
    CplAttacks { attacks: read.into_iter().map(|(_, _, a)| a).collect(), through_adversary }
}

/// The followers and steps of entry `n` of `[[attack.<table>]]`.
#[allow(clippy::too_many_arguments)] // the entry's fields, each once
fn window(
    c: &mut Checker<'_>,
    table: &'static str,
    n: usize,
    followers: &[i64],
    from: Option<i64>,
    until: Option<i64>,
    ids: &[FollowerId],
) -> Option<(Vec<FollowerId>, u64, Option<u64>)> {
    let mut ok = true;
    let mut whom = Vec::new();
    for (j, &v) in followers.iter().enumerate() {
        match c.id(path!["attack", table, n, "followers", j], v) {
            Some(id) if ids.binary_search(&id).is_ok() => whom.push(id),
            Some(id) => {
                c.err(
                    path!["attack", table, n, "followers", j],
                    format!("follower {id} is not defined ({})", list_ids(ids)),
                );
                ok = false;
            }
            None => ok = false,
        }
    }
    if followers.is_empty() {
        c.err(path!["attack", table, n, "followers"], "name at least one follower");
        ok = false;
    }
    whom.sort_unstable();
    whom.dedup();
    let (from, until) = super::links::attack_steps(c, table, n, from, until, "attacks on readings act from step 1 on")?;
    ok.then_some((whom, from, until))
}

/// One attack on a follower's sensor and one on its reference at a step.
fn check_overlaps(c: &mut Checker<'_>, read: &[(&'static str, usize, CplAttack)]) {
    for (x, (table, n, a)) in read.iter().enumerate() {
        for (other, m, b) in &read[..x] {
            if other != table {
                continue;
            }
            let overlap = a.from < b.until.unwrap_or(u64::MAX) && b.from < a.until.unwrap_or(u64::MAX);
            if let Some(id) = a.followers.iter().find(|id| b.followers.contains(id)).filter(|_| overlap) {
                c.err(
                    path!["attack", *table, *n],
                    format!(
                        "follower {id} has two {table} attacks at step {}: this one and [[attack.{table}]] entry {m}",
                        a.from.max(b.from)
                    ),
                );
            }
        }
    }
}
