//! Attacks on what a link carries, beyond the paper (DESIGN.md §10): false
//! data, replay, delay and random loss on the twin layer's links `J->I` and
//! the leader's `0->I` (the agents' links in the single-layer baseline).
//!
//! Each attack acts on the value `v` that link `j->i` carries at step k (ỹ_j(k)
//! or y_0(k)) and says what follower i receives instead: a value, or nothing.
//! The rules, in the order they apply (docs/algorithm.md, "Attacks on links"):
//!
//! 1. the adversary records the true `v` wherever a delay or a replay needs it;
//! 2. DoS cuts the link: nothing arrives, whatever else is on;
//! 3. a *source* attack replaces `v`: a delay by v(k − d(k)) (nothing when
//!    k − d(k) < 1: nothing sent yet), a replay by the recorded value;
//! 4. false data maps what is left: a(k, t, v);
//! 5. random loss drops it with probability p (a counter-based draw, [`crate::rng::link_draw`]).
//!
//! At most one attack of each of the classes (source, false data, loss) acts
//! on one link at one step; validation refuses overlaps. What the adversary
//! recorded is its *tape*, part of its state ([`crate::attacker::AttackerState`]),
//! so a respawned adversary goes on with the same values.

use crate::attacker::Link;
use crate::expr::Expr;

/// Variables of a false-data map: `k`, `t` (steps since the attack began), `v`.
pub const FDI_VARS: &[&str] = &["k", "t", "v"];

/// The longest delay in steps.
pub const MAX_DELAY: u64 = 1000;

/// The most values the adversary's tapes may hold together: its state
/// travels in one message every step, and every message buffer of the run
/// is sized for the longest.
pub const MAX_TAPE: usize = 4096;

/// What an attack does to a link's value.
#[derive(Debug, Clone, PartialEq)]
pub enum Tamper {
    /// False data: the receiver gets a(k, t, v).
    FalseData(Expr),
    /// The receiver gets v(k − d(k)); d(k) is a whole number of steps, at
    /// most `longest` over the attack's steps.
    Delay {
        /// d(k, t).
        steps: Expr,
        /// max d over the attack's steps (the tape keeps `longest + 1` values per link).
        longest: u64,
    },
    /// The receiver gets what the link carried over `[from, until)`, in order
    /// from the attack's first step; `looped` starts it again at the end.
    Replay {
        /// First recorded step.
        from: u64,
        /// First step not recorded.
        until: u64,
        /// Whether the recording repeats.
        looped: bool,
    },
    /// Each message is dropped with probability `p`.
    Loss {
        /// The probability.
        p: f64,
    },
}

/// Which rule of the module's order an attack belongs to; one of each per
/// link and step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Class {
    /// Delay and replay: where the value comes from.
    Source,
    /// False data.
    FalseData,
    /// Random loss.
    Loss,
}

impl Tamper {
    /// Its class.
    pub fn class(&self) -> Class {
        match self {
            Self::Delay { .. } | Self::Replay { .. } => Class::Source,
            Self::FalseData(_) => Class::FalseData,
            Self::Loss { .. } => Class::Loss,
        }
    }

    /// Its name in scenario files and events.
    pub fn name(&self) -> &'static str {
        match self {
            Self::FalseData(_) => "fdi",
            Self::Delay { .. } => "delay",
            Self::Replay { .. } => "replay",
            Self::Loss { .. } => "loss",
        }
    }

    /// Values its tape keeps per link.
    fn tape_per_link(&self) -> usize {
        match self {
            Self::Delay { longest, .. } => *longest as usize + 1,
            Self::Replay { from, until, .. } => (until - from) as usize,
            Self::FalseData(_) | Self::Loss { .. } => 0,
        }
    }
}

/// One attack on some links over steps `[from, until)`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkAttack {
    /// What it does.
    pub tamper: Tamper,
    /// The links, sorted, without repeats.
    pub links: Vec<Link>,
    /// First attacked step.
    pub from: u64,
    /// First step no longer attacked (`None`: never ends).
    pub until: Option<u64>,
    /// Where its tape starts in the adversary's.
    tape: usize,
}

impl LinkAttack {
    /// An attack; its place on the tape is given by [`LinkAttacks::new`].
    pub fn new(tamper: Tamper, mut links: Vec<Link>, from: u64, until: Option<u64>) -> Self {
        links.sort();
        links.dedup();
        Self { tamper, links, from, until, tape: 0 }
    }

    /// What it does on which links, in words (`fdi on 2->1, 0->3: v + 0.2`).
    pub fn describe(&self) -> String {
        let links: Vec<String> = self.links.iter().map(Link::to_string).collect();
        let what = match &self.tamper {
            Tamper::FalseData(a) => a.source().to_owned(),
            Tamper::Delay { steps, .. } => format!("d = {}", steps.source()),
            Tamper::Replay { from, until, looped } => {
                format!("of [{from}, {until}){}", if *looped { ", looped" } else { "" })
            }
            Tamper::Loss { p } => format!("p = {p}"),
        };
        format!("{} on {}: {what}", self.tamper.name(), links.join(", "))
    }

    /// Whether it acts at step k.
    pub fn covers(&self, k: u64) -> bool {
        crate::attacker::in_steps(k, self.from, self.until)
    }

    /// The tape slot of value `step` of link number `l` of this attack, when it keeps it.
    fn slot(&self, l: usize, step: u64) -> Option<usize> {
        let per = self.tamper.tape_per_link();
        let offset = match self.tamper {
            // A ring of the last `longest + 1` values, kept from the first step it may reach back to.
            Tamper::Delay { longest, .. } => {
                let first = self.from.saturating_sub(longest).max(1);
                (step >= first && self.until.is_none_or(|u| step < u)).then(|| (step % per as u64) as usize)?
            }
            Tamper::Replay { from, until, .. } => ((from..until).contains(&step)).then(|| (step - from) as usize)?,
            Tamper::FalseData(_) | Tamper::Loss { .. } => return None,
        };
        Some(self.tape + l * per + offset)
    }

    /// What link number `l` of this attack delivers at step k (covered) in
    /// place of `v`: `None` for nothing.
    fn apply(&self, l: usize, link: Link, k: u64, v: Option<f64>, tape: &[f64], seed: u64) -> Option<f64> {
        let t = k - self.from;
        match &self.tamper {
            Tamper::FalseData(a) => v.map(|v| a.eval(&[k as f64, t as f64, v])),
            Tamper::Delay { steps, .. } => {
                let d = steps.eval(&[k as f64, t as f64]) as u64;
                let sent = k.checked_sub(d).filter(|&s| s >= 1)?;
                v.and(self.slot(l, sent).map(|at| tape[at]))
            }
            Tamper::Replay { from, until, looped } => {
                let len = until - from;
                let i = if *looped { t % len } else { t };
                v.and(self.slot(l, from + i).map(|at| tape[at]))
            }
            Tamper::Loss { p } => v.filter(|_| crate::rng::link_draw(seed, link.from, link.to, k) >= *p),
        }
    }
}

/// Whether two attacks tamper alike (a delay's longest aside, which follows its end).
fn same_tampering(a: &Tamper, b: &Tamper) -> bool {
    match (a, b) {
        (Tamper::FalseData(x), Tamper::FalseData(y)) => x.source() == y.source(),
        (Tamper::Delay { steps: x, .. }, Tamper::Delay { steps: y, .. }) => x.source() == y.source(),
        (Tamper::Replay { .. }, Tamper::Replay { .. }) | (Tamper::Loss { .. }, Tamper::Loss { .. }) => a == b,
        _ => false,
    }
}

/// Every attack on links of a scenario, with the layout of the adversary's tape.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkAttacks {
    attacks: Vec<LinkAttack>,
    tape_len: usize,
    seed: u64,
}

impl LinkAttacks {
    /// The attacks, in the order given, each given its place on the tape;
    /// `seed` keys the loss draws.
    pub fn new(mut attacks: Vec<LinkAttack>, seed: u64) -> Self {
        let mut tape_len = 0;
        for a in &mut attacks {
            a.tape = tape_len;
            tape_len += a.links.len() * a.tamper.tape_per_link();
        }
        Self { attacks, tape_len, seed }
    }

    /// The attacks.
    pub fn attacks(&self) -> &[LinkAttack] {
        &self.attacks
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.attacks.is_empty()
    }

    /// Values on the adversary's tape.
    pub fn tape_len(&self) -> usize {
        self.tape_len
    }

    /// What `link` delivers at step k: its true value `v` recorded on `tape`
    /// where an attack needs it, then the rules of the module's order; `cut`
    /// says that DoS cuts it.
    pub fn deliver(&self, link: Link, k: u64, v: f64, cut: bool, tape: &mut [f64]) -> Option<f64> {
        let mut out = (!cut).then_some(v);
        if self.attacks.is_empty() {
            return out;
        }
        let on = |a: &LinkAttack| a.links.binary_search(&link).ok();
        for a in &self.attacks {
            if let Some(at) = on(a).and_then(|l| a.slot(l, k)) {
                tape[at] = v;
            }
        }
        for class in [Class::Source, Class::FalseData, Class::Loss] {
            let mut acting = self.attacks.iter().filter(|a| a.tamper.class() == class && a.covers(k));
            let acting = acting.find_map(|a| on(a).map(|l| (a, l)));
            if let Some((a, l)) = acting {
                out = a.apply(l, link, k, out, tape, self.seed);
            }
        }
        out
    }

    /// The tape of these attacks after step k, from `old_tape` of the
    /// attacks `old` (a live change, or a follower gone): each attack that
    /// was there before (the same tampering from the same step, whatever its
    /// end) keeps what it recorded on each link it still attacks; the rest
    /// starts empty.
    pub fn carry(&self, old: &LinkAttacks, old_tape: &[f64], k: u64) -> Vec<f64> {
        let mut tape = vec![0.0; self.tape_len];
        for a in &self.attacks {
            let Some(b) = old.attacks.iter().find(|b| b.from == a.from && same_tampering(&a.tamper, &b.tamper)) else {
                continue;
            };
            for (l, link) in a.links.iter().enumerate() {
                let Ok(m) = b.links.binary_search(link) else { continue };
                // Every step either keeps, back to the longest reach of either.
                let reach = a.tamper.tape_per_link().max(b.tamper.tape_per_link()) as u64;
                let steps = match a.tamper {
                    Tamper::Replay { from, until, .. } => from..until,
                    _ => k.saturating_sub(reach)..k + 1,
                };
                for step in steps {
                    if let (Some(to), Some(from)) = (a.slot(l, step), b.slot(m, step)) {
                        tape[to] = old_tape.get(from).copied().unwrap_or(0.0);
                    }
                }
            }
        }
        tape
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::SIGNAL_VARS;

    fn link(from: u32, to: u32) -> Link {
        Link { from, to }
    }

    fn attacks(list: Vec<LinkAttack>) -> (LinkAttacks, Vec<f64>) {
        let a = LinkAttacks::new(list, 7);
        let tape = vec![0.0; a.tape_len()];
        (a, tape)
    }

    /// The value link 2->1 carries at step k in these tests: distinct per step.
    fn sent(k: u64) -> f64 {
        100.0 + k as f64
    }

    fn run(a: &LinkAttacks, tape: &mut [f64], l: Link, steps: std::ops::Range<u64>) -> Vec<Option<f64>> {
        steps.map(|k| a.deliver(l, k, sent(k), false, tape)).collect()
    }

    /// Guards false data: a(k, t, v) inside its window, v outside, on its links only.
    #[test]
    fn false_data_maps_the_value_in_its_window_only() {
        let fdi = Tamper::FalseData(Expr::parse("1.5*v + t", FDI_VARS).unwrap());
        let (a, mut tape) = attacks(vec![LinkAttack::new(fdi, vec![link(2, 1)], 3, Some(5))]);
        assert_eq!(
            run(&a, &mut tape, link(2, 1), 1..7),
            [Some(101.0), Some(102.0), Some(1.5 * 103.0), Some(1.5 * 104.0 + 1.0), Some(105.0), Some(106.0)]
        );
        assert_eq!(run(&a, &mut tape, link(3, 1), 3..4), [Some(103.0)]);
        // DoS wins over everything.
        assert_eq!(a.deliver(link(2, 1), 3, 1.0, true, &mut tape), None);
    }

    /// Guards the delay: v(k − d), nothing before anything was sent, the
    /// true value again after the window; d may change with k.
    #[test]
    fn a_delay_delivers_old_values_and_nothing_before_the_first() {
        let d = Tamper::Delay { steps: Expr::parse("2", SIGNAL_VARS).unwrap(), longest: 2 };
        let (a, mut tape) = attacks(vec![LinkAttack::new(d, vec![link(2, 1)], 1, Some(6))]);
        assert_eq!(a.tape_len(), 3);
        assert_eq!(
            run(&a, &mut tape, link(2, 1), 1..8),
            [None, None, Some(101.0), Some(102.0), Some(103.0), Some(106.0), Some(107.0)]
        );
        // A delay that grows by one each step: every step delivers the first value.
        let d = Tamper::Delay { steps: Expr::parse("t", SIGNAL_VARS).unwrap(), longest: 3 };
        let (a, mut tape) = attacks(vec![LinkAttack::new(d, vec![link(2, 1)], 5, Some(9))]);
        assert_eq!(
            run(&a, &mut tape, link(2, 1), 1..10),
            [
                Some(101.0),
                Some(102.0),
                Some(103.0),
                Some(104.0),
                Some(105.0),
                Some(105.0),
                Some(105.0),
                Some(105.0),
                Some(109.0)
            ]
        );
    }

    /// Guards the replay: the recorded window in order, then again when
    /// looped; true values while recording and after.
    #[test]
    fn a_replay_repeats_the_recorded_window() {
        let r = Tamper::Replay { from: 2, until: 4, looped: true };
        let (a, mut tape) = attacks(vec![LinkAttack::new(r, vec![link(0, 1), link(2, 1)], 5, Some(10))]);
        assert_eq!(a.tape_len(), 4);
        let got = run(&a, &mut tape, link(2, 1), 1..11);
        let want: Vec<Option<f64>> =
            [101.0, 102.0, 103.0, 104.0, 102.0, 103.0, 102.0, 103.0, 102.0, 110.0].map(Some).to_vec();
        assert_eq!(got, want);
    }

    /// Guards loss: about p of the messages dropped, the same ones for the
    /// same seed, link and step whatever else is computed in between.
    #[test]
    fn loss_drops_about_p_and_always_the_same() {
        let loss = LinkAttack::new(Tamper::Loss { p: 0.3 }, vec![link(2, 1)], 1, None);
        let (a, mut tape) = attacks(vec![loss]);
        let first = run(&a, &mut tape, link(2, 1), 1..10_001);
        let lost = first.iter().filter(|v| v.is_none()).count();
        assert!((2_800..3_200).contains(&lost), "{lost} of 10 000 lost at p = 0.3");
        let again: Vec<Option<f64>> =
            (1..10_001).rev().map(|k| a.deliver(link(2, 1), k, sent(k), false, &mut tape)).collect();
        assert_eq!(first, again.into_iter().rev().collect::<Vec<_>>());
    }

    /// Guards the order of the classes: the delayed value is falsified, then lost.
    #[test]
    fn source_then_false_data_then_loss() {
        let d = Tamper::Delay { steps: Expr::parse("1", SIGNAL_VARS).unwrap(), longest: 1 };
        let fdi = Tamper::FalseData(Expr::parse("-v", FDI_VARS).unwrap());
        let l = vec![link(2, 1)];
        let (a, mut tape) =
            attacks(vec![LinkAttack::new(fdi, l.clone(), 1, None), LinkAttack::new(d, l.clone(), 1, None)]);
        assert_eq!(run(&a, &mut tape, link(2, 1), 1..4), [None, Some(-101.0), Some(-102.0)]);
        let (a, mut tape) = attacks(vec![LinkAttack::new(Tamper::Loss { p: 1.0 }, l.clone(), 2, None)]);
        assert_eq!(run(&a, &mut tape, link(2, 1), 1..3), [Some(101.0), None]);
    }
}
