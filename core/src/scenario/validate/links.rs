//! `[[attack.fdi]]`, `[[attack.replay]]`, `[[attack.delay]]` and
//! `[[attack.loss]]` → [`LinkAttacks`], every problem at once.

use super::{Checker, link};
use crate::expr::Expr;
use crate::scenario::SIGNAL_VARS;
use crate::scenario::file::{AttackFile, StepsFile};
use crate::scenario::spans::Seg;
use crate::tamper::{Class, FDI_VARS, LinkAttack, LinkAttacks, MAX_DELAY, MAX_TAPE, Tamper};
use crate::topology::Topology;

/// Links and steps of one attack, as read.
struct Window {
    links: Vec<crate::attacker::Link>,
    from: u64,
    until: Option<u64>,
}

/// The attacks on links of `f`, checked against `topology`, for a run of
/// `steps` steps; `seed` keys the loss draws.
pub(super) fn link_attacks(
    c: &mut Checker<'_>,
    f: &AttackFile,
    topology: &Topology,
    steps: u64,
    seed: u64,
) -> LinkAttacks {
    // (table, entry) of each attack, for messages.
    let mut read: Vec<(&'static str, usize, LinkAttack)> = Vec::new();
    for (n, a) in f.fdi.iter().enumerate() {
        let w = window(c, "fdi", n, &a.links, a.from, a.until, topology);
        let value = c.expr(path!["attack", "fdi", n, "value"], &a.value, FDI_VARS);
        if let (Some(w), Some(value)) = (w, value) {
            read.push(("fdi", n, LinkAttack::new(Tamper::FalseData(value), w.links, w.from, w.until)));
        }
    }
    for (n, a) in f.replay.iter().enumerate() {
        let w = window(c, "replay", n, &a.links, Some(a.from), a.until, topology);
        if let Some(w) = w
            && let Some(attack) = replay(c, n, a.record, a.looped, w)
        {
            read.push(("replay", n, attack));
        }
    }
    for (n, a) in f.delay.iter().enumerate() {
        let w = window(c, "delay", n, &a.links, a.from, a.until, topology);
        if let Some(w) = w
            && let Some(attack) = delay(c, n, &a.steps, w, steps)
        {
            read.push(("delay", n, attack));
        }
    }
    for (n, a) in f.loss.iter().enumerate() {
        let w = window(c, "loss", n, &a.links, a.from, a.until, topology);
        let p = a.p;
        if !(0.0..=1.0).contains(&p) {
            c.err(path!["attack", "loss", n, "p"], format!("a probability is in [0, 1], not {p}"));
        } else if let Some(w) = w {
            read.push(("loss", n, LinkAttack::new(Tamper::Loss { p }, w.links, w.from, w.until)));
        }
    }
    check_overlaps(c, &read);
    let attacks = LinkAttacks::new(read.into_iter().map(|(_, _, a)| a).collect(), seed);
    if attacks.tape_len() > MAX_TAPE {
        c.err(
            path!["attack"],
            format!(
                "the delays and replays keep {} values of the links they attack, more than the {MAX_TAPE} the adversary's state may hold (each delay d keeps d + 1 per link, each replay its recording's length per link)",
                attacks.tape_len()
            ),
        );
    }
    attacks
}

/// The links and steps of entry `n` of `[[attack.<table>]]`.
#[allow(clippy::too_many_arguments)] // the entry's fields, each once
fn window(
    c: &mut Checker<'_>,
    table: &'static str,
    n: usize,
    texts: &[String],
    from: Option<i64>,
    until: Option<i64>,
    topology: &Topology,
) -> Option<Window> {
    let links: Vec<_> = texts
        .iter()
        .enumerate()
        .filter_map(|(l, text)| link(c, path!["attack", table, n, "links", l], text, topology))
        .collect();
    let mut ok = links.len() == texts.len();
    if texts.is_empty() {
        c.err(path!["attack", table, n, "links"], "name at least one link J->I");
        ok = false;
    }
    let steps = attack_steps(c, table, n, from, until, "attacks on links act from step 1 on (step 0 delivers nothing)");
    let (from, until) = steps?;
    ok.then_some(Window { links, from, until })
}

/// The steps [from, until) of entry `n` of `[[attack.<table>]]`: `from` ≥ 1
/// (default 1; refused with `rule`), `until` after it; `None` when refused.
pub(super) fn attack_steps(
    c: &mut Checker<'_>,
    table: &'static str,
    n: usize,
    from: Option<i64>,
    until: Option<i64>,
    rule: &str,
) -> Option<(u64, Option<u64>)> {
    let mut ok = true;
    let from = match from {
        None => 1,
        Some(v) => match u64::try_from(v) {
            Ok(k) if k >= 1 => k,
            _ => {
                c.err(path!["attack", table, n, "from"], format!("{rule}, not {v}"));
                ok = false;
                1
            }
        },
    };
    let until = until.and_then(|v| c.step(path!["attack", table, n, "until"], v));
    if let Some(u) = until
        && u <= from
    {
        c.err(path!["attack", table, n, "until"], format!("must be after `from` = {from}, not {u}"));
        ok = false;
    }
    ok.then_some((from, until))
}

/// A replay of `record` over `w`: recorded before it is played; played
/// once, it lasts as long as the recording (its `until` by default).
fn replay(c: &mut Checker<'_>, n: usize, record: [i64; 2], looped: bool, w: Window) -> Option<LinkAttack> {
    let at = path!["attack", "replay", n, "record"];
    let (Some(rf), Some(ru)) = (c.step(at, record[0]), c.step(at, record[1])) else { return None };
    if rf < 1 || ru <= rf {
        c.err(at, format!("the recording is [from, until) with 1 ≤ from < until, not [{rf}, {ru})"));
        return None;
    }
    if ru > w.from {
        c.err(
            at,
            format!(
                "the recording [{rf}, {ru}) must be over before the replay starts at {}: until ≤ {}",
                w.from, w.from
            ),
        );
        return None;
    }
    let len = ru - rf;
    let until = match (w.until, looped) {
        (None, false) => Some(w.from + len),
        (Some(u), false) if u - w.from > len => {
            c.err(
                path!["attack", "replay", n, "until"],
                format!(
                    "a replay played once lasts as long as its recording, {len} steps: until ≤ {} (or loop = true)",
                    w.from + len
                ),
            );
            return None;
        }
        (until, _) => until,
    };
    Some(LinkAttack::new(Tamper::Replay { from: rf, until: ru, looped }, w.links, w.from, until))
}

/// A delay of `d` steps over `w`: d is a whole number from 0 to
/// [`MAX_DELAY`] at every step of the attack up to the run's `steps`.
fn delay(c: &mut Checker<'_>, n: usize, d: &StepsFile, w: Window, steps: u64) -> Option<LinkAttack> {
    let at = path!["attack", "delay", n, "steps"];
    let expr = match d {
        StepsFile::Whole(d) => Expr::parse(&d.to_string(), SIGNAL_VARS).ok(),
        StepsFile::Expr(text) => c.expr(at, text, SIGNAL_VARS),
    }?;
    let last = w.until.map_or(steps, |u| (u - 1).min(steps));
    let mut longest = 0;
    for k in w.from..=last {
        let d = expr.eval(&[k as f64, (k - w.from) as f64]);
        if !(d.fract() == 0.0 && (0.0..=MAX_DELAY as f64).contains(&d)) {
            c.err(at, format!("a delay is a whole number of steps from 0 to {MAX_DELAY}, but it is {d} at k = {k}"));
            return None;
        }
        longest = longest.max(d as u64);
    }
    Some(LinkAttack::new(Tamper::Delay { steps: expr, longest }, w.links, w.from, w.until))
}

/// Refuses two attacks of one class (where the value comes from, false
/// data, loss) on one link at one step: which should act would be a guess.
fn check_overlaps(c: &mut Checker<'_>, read: &[(&'static str, usize, LinkAttack)]) {
    for (i, (table, n, a)) in read.iter().enumerate() {
        for (other_table, m, b) in &read[..i] {
            if a.tamper.class() != b.tamper.class() {
                continue;
            }
            let overlap = a.from.max(b.from);
            let ends = |x: &LinkAttack| x.until.unwrap_or(u64::MAX);
            if overlap >= ends(a).min(ends(b)) {
                continue;
            }
            if let Some(l) = a.links.iter().find(|l| b.links.binary_search(l).is_ok()) {
                let what = match a.tamper.class() {
                    Class::Source => "delays or replays",
                    Class::FalseData => "false-data attacks",
                    Class::Loss => "losses",
                };
                c.err(
                    path!["attack", *table, *n],
                    format!(
                        "link {l} has two {what} at step {overlap}: this one and [[attack.{other_table}]] entry {m} (one of each acts on a link at a time)"
                    ),
                );
            }
        }
    }
}
