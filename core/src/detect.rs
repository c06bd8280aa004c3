//! Detectors (DESIGN.md §10, beyond the paper): a χ² test and a CUSUM on a
//! residual, run where a defender sits — each twin on what it receives (every
//! link's value against its own prediction 2v(k−1) − v(k−2)), each agent on
//! r = y − ỹ, the gap between its plant and its twin that the double layer
//! gives for free. With the twin layer off an agent watches its links
//! instead.
//!
//! A detector's memory is part of its role's state ([`crate::twin::TwinState`],
//! [`crate::agent::AgentState`]): a flat vector of f64, one block per
//! channel laid out as [`Block`], so that it travels in dones and restores
//! like every other value and a respawned twin or agent alarms as the one it
//! replaces would have. The recorder turns each alarm's rising and falling
//! edge into an event; [`report`] scores the alarms against the attacks.

use serde::{Deserialize, Serialize};

use crate::attacker::Link;
use crate::breakdown::Layer;
use crate::record::{Event, EventKind};
use crate::topology::{FollowerId, Source, Topology};

/// The longest χ² window: what a detector keeps per channel stays small.
pub const MAX_WINDOW: usize = 100;

/// A χ² test over a window: g(k) = Σ z² over the last `window` residuals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chi2 {
    /// w, in residuals.
    pub window: usize,
    /// Alarm while g(k) > threshold.
    pub threshold: f64,
}

/// A one-sided CUSUM on |z|: S(k) = max(0, S(k−1) + |z(k)| − drift).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cusum {
    /// b, subtracted each step.
    pub drift: f64,
    /// Alarm while S(k) > threshold.
    pub threshold: f64,
}

/// The tests on one kind of residual, z = r / σ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Test {
    /// σ, the residual's nominal scale.
    pub sigma: f64,
    /// The χ² test, if on.
    pub chi2: Option<Chi2>,
    /// The CUSUM, if on.
    pub cusum: Option<Cusum>,
    /// The first step whose residual is tested (the statistics stay at 0
    /// before; a predicted channel still learns its history).
    pub from: u64,
}

/// The scenario's detectors, each off when `None`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Detectors {
    /// On every received value, against its prediction (in each twin; in
    /// each agent with the twin layer off).
    pub links: Option<Test>,
    /// On r = y − ỹ, in each agent (double layer only).
    pub residual: Option<Test>,
}

/// Which statistic alarmed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Statistic {
    /// The windowed χ² test.
    Chi2,
    /// The CUSUM.
    Cusum,
}

impl Statistic {
    /// Both, in the order flags are kept.
    pub const ALL: [Statistic; 2] = [Statistic::Chi2, Statistic::Cusum];

    /// As written in events and tables.
    pub fn name(self) -> &'static str {
        match self {
            Statistic::Chi2 => "chi2",
            Statistic::Cusum => "cusum",
        }
    }

    fn bit(self) -> u8 {
        match self {
            Statistic::Chi2 => 1,
            Statistic::Cusum => 2,
        }
    }
}

/// The slots of one channel's block, then the χ² ring of `window` values.
#[derive(Debug, Clone, Copy)]
#[repr(usize)]
enum Block {
    /// v(k−1): the last value received (predicted channels).
    Last,
    /// v(k−2).
    Before,
    /// How many of those two are from consecutive steps (0, 1 or 2).
    Seen,
    /// g: the χ² statistic at the last residual.
    Chi2,
    /// S: the CUSUM statistic.
    Cusum,
    /// Alarms raised: 1 for χ², 2 for CUSUM, summed.
    Flags,
    /// Residuals tested so far (the ring's write position, modulo w).
    Count,
    /// The first ring slot.
    Ring,
}

/// A channel's state and statistics as read from a watch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// g(k).
    pub chi2: f64,
    /// S(k).
    pub cusum: f64,
    /// Alarm flags (see [`Reading::alarm`]).
    flags: u8,
}

impl Reading {
    /// Whether `s` alarms.
    pub fn alarm(&self, s: Statistic) -> bool {
        self.flags & s.bit() != 0
    }

    /// The value of `s`.
    pub fn value(&self, s: Statistic) -> f64 {
        match s {
            Statistic::Chi2 => self.chi2,
            Statistic::Cusum => self.cusum,
        }
    }
}

impl Test {
    /// Values per channel.
    pub fn stride(&self) -> usize {
        Block::Ring as usize + self.chi2.map_or(0, |c| c.window)
    }

    /// The watch of `channels` channels before any value: all zero.
    pub fn fresh(&self, channels: usize) -> Vec<f64> {
        vec![0.0; channels * self.stride()]
    }

    fn block<'w>(&self, watch: &'w mut [f64], c: usize) -> &'w mut [f64] {
        let s = self.stride();
        &mut watch[c * s..(c + 1) * s]
    }

    /// Channel `c` receives `v` at step k (`None`: nothing arrived). With
    /// the two steps before it received, the residual is
    /// r = v − (2·v(k−1) − v(k−2)); a gap restarts the history.
    pub fn observe_value(&self, watch: &mut [f64], c: usize, k: u64, v: Option<f64>) {
        let b = self.block(watch, c);
        let Some(v) = v else {
            b[Block::Seen as usize] = 0.0;
            return;
        };
        let seen = b[Block::Seen as usize];
        if seen == 2.0 {
            let r = v - (2.0 * b[Block::Last as usize] - b[Block::Before as usize]);
            self.test(b, k, r);
        }
        b[Block::Before as usize] = b[Block::Last as usize];
        b[Block::Last as usize] = v;
        b[Block::Seen as usize] = (seen + 1.0).min(2.0);
    }

    /// Channel `c` has residual `r` at step k.
    pub fn observe_residual(&self, watch: &mut [f64], c: usize, k: u64, r: f64) {
        let b = self.block(watch, c);
        self.test(b, k, r);
    }

    fn test(&self, b: &mut [f64], k: u64, r: f64) {
        if k < self.from {
            return;
        }
        let z = r / self.sigma;
        let mut flags = 0;
        if let Some(c) = self.chi2 {
            // The count is kept below 2w: n and w + (n mod w) fill the same
            // slot and sum the same min(n, w) values (a restored state may
            // hold any number there).
            let w = c.window;
            let count = b[Block::Count as usize] as usize;
            let count = if count >= w { w + count % w } else { count };
            let ring = &mut b[Block::Ring as usize..];
            ring[count % w] = z * z;
            let count = if count + 1 >= 2 * w { count + 1 - w } else { count + 1 };
            let m = count.min(w);
            let g = (count - m..count).fold(0.0, |g, j| g + ring[j % w]);
            b[Block::Count as usize] = count as f64;
            b[Block::Chi2 as usize] = g;
            if g > c.threshold {
                flags |= Statistic::Chi2.bit();
            }
        }
        if let Some(c) = self.cusum {
            let s = (b[Block::Cusum as usize] + z.abs() - c.drift).max(0.0);
            b[Block::Cusum as usize] = s;
            if s > c.threshold {
                flags |= Statistic::Cusum.bit();
            }
        }
        b[Block::Flags as usize] = f64::from(flags);
    }

    /// Channel `c`'s statistics and alarms, when the watch has it.
    pub fn read(&self, watch: &[f64], c: usize) -> Option<Reading> {
        let s = self.stride();
        let b = watch.get(c * s..(c + 1) * s)?;
        Some(Reading {
            chi2: b[Block::Chi2 as usize],
            cusum: b[Block::Cusum as usize],
            flags: b[Block::Flags as usize] as u8,
        })
    }

    /// The watch of a receiver whose channels come from `new` after coming
    /// from `old` (a live change of the followers): each channel's block
    /// moves with its sender, a new sender's starts fresh.
    pub fn carry(&self, old: &[Channel], new: &[Channel], watch: &[f64]) -> Vec<f64> {
        let s = self.stride();
        let mut out = self.fresh(new.len());
        for (c, ch) in new.iter().enumerate() {
            if let Some(o) = old.iter().position(|x| x == ch)
                && let Some(b) = watch.get(o * s..(o + 1) * s)
            {
                out[c * s..(c + 1) * s].copy_from_slice(b);
            }
        }
        out
    }
}

/// A detector in one role: its test and how many channels it watches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Watching {
    /// The test.
    pub test: Test,
    /// Its channels: the receiver's links (as laid out by
    /// [`Topology::links_into`]) or the one residual.
    pub channels: usize,
}

impl Watching {
    /// The watch before any value.
    pub fn fresh(&self) -> Vec<f64> {
        self.test.fresh(self.channels)
    }

    /// The length of its memory.
    pub fn len(&self) -> usize {
        self.channels * self.test.stride()
    }

    /// Whether it watches nothing (no channel).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What a channel watches, for events: a link into a follower, or its residual.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    /// Twin layer (links into twins) or CPL (an agent's residual or links).
    pub layer: Layer,
    /// The follower that watches.
    pub follower: FollowerId,
    /// The link watched, or `None` for the residual r = y − ỹ.
    pub link: Option<Link>,
}

/// The channels of follower `i`'s detector of `layer` in `topo`, in watch order.
pub fn channels(topo: &Topology, i: usize, layer: Layer, links: bool) -> Vec<Channel> {
    let follower = topo.ids()[i];
    if !links {
        return vec![Channel { layer, follower, link: None }];
    }
    topo.links_into(i)
        .map(|src| {
            let from = match src {
                Source::Follower(j) => topo.ids()[j],
                Source::Leader => crate::attacker::LEADER_ID,
            };
            Channel { layer, follower, link: Some(Link { from, to: follower }) }
        })
        .collect()
}

/// Where an alarm is, in words: `chi2 on 0->1 (TL)`, `cusum on r3 (CPL)`
/// (r3: agent 3's residual y − ỹ).
pub fn alarm_site(statistic: Statistic, layer: Layer, follower: FollowerId, link: Option<Link>) -> String {
    let on = link.map_or_else(|| format!("r{follower}"), |l| l.to_string());
    format!("{} on {on} ({layer})", statistic.name())
}

/// An attack's window as the record shows it, for scoring alarms.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scored {
    /// What it was (`dos`, or the attack's words).
    pub attack: String,
    /// Its first step.
    pub from: u64,
    /// Its first step no longer attacked, if it ended.
    pub until: Option<u64>,
    /// The first alarm raised in [from, until): its step minus `from`.
    pub delay: Option<u64>,
    /// Which alarm that was (`chi2 on 0->1 (tl)`).
    pub by: Option<String>,
}

/// How the detectors did on a record.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct DetectionReport {
    /// Every attack window with its detection delay, in step order.
    pub attacks: Vec<Scored>,
    /// Alarms raised outside every attack window.
    pub false_alarms: u64,
    /// Alarms raised before the first attack began.
    pub false_alarms_before_first: u64,
    /// Alarms raised in all.
    pub alarms: u64,
    /// Attack windows in which no alarm was raised.
    pub missed: u64,
}

impl DetectionReport {
    /// The detection delay of the first attack that has one.
    pub fn first_delay(&self) -> Option<u64> {
        self.attacks.iter().find_map(|a| a.delay)
    }
}

/// Steps after an attack's end whose alarms are its after-effects (the
/// system settling back), counted neither as detections nor as false alarms.
pub const LINGER: u64 = 10;

/// Scores the alarms of `events` against the attack windows they record
/// (DoS episodes, the attacks on links and on readings, each from its start
/// event to its stop event or the end of the record). Windows over before
/// step `armed`, when no detector tested yet, are not scored. An alarm in
/// [from, until) of a scored window detects it; one in none of the windows,
/// nor in the [`LINGER`] steps after one, is false; of those, the ones
/// before the first window's start are counted apart.
pub fn report(events: &[Event], armed: u64) -> DetectionReport {
    let mut attacks: Vec<Scored> = Vec::new();
    let open = |attacks: &mut Vec<Scored>, attack: String, from: u64| {
        attacks.push(Scored { attack, from, until: None, delay: None, by: None });
    };
    let close = |attacks: &mut Vec<Scored>, attack: &str, until: u64| {
        if let Some(a) = attacks.iter_mut().rev().find(|a| a.attack == attack && a.until.is_none()) {
            a.until = Some(until);
        }
    };
    let mut alarms = Vec::new();
    for e in events {
        match &e.kind {
            EventKind::DosStart => open(&mut attacks, "dos".to_owned(), e.step),
            EventKind::DosStop => close(&mut attacks, "dos", e.step),
            EventKind::AttackStart { attack } => open(&mut attacks, attack.clone(), e.step),
            EventKind::AttackStop { attack } => close(&mut attacks, attack, e.step),
            EventKind::Alarm { statistic, layer, follower, link, .. } => {
                alarms.push((e.step, alarm_site(*statistic, *layer, *follower, *link)));
            }
            _ => {}
        }
    }
    // Every window excuses the alarms of its steps and its linger; those over
    // before `armed` are not scored (listed, detected or missed).
    let inside = |a: &Scored, k: u64| k >= a.from && a.until.is_none_or(|u| k < u);
    let after = |a: &Scored, k: u64| k >= a.from && a.until.is_none_or(|u| k < u + LINGER);
    let first_attack = attacks.iter().map(|a| a.from).min();
    let excused: Vec<bool> = alarms.iter().map(|(k, _)| attacks.iter().any(|a| after(a, *k))).collect();
    attacks.retain(|a| a.until.is_none_or(|u| u > armed));
    let mut out = DetectionReport { alarms: alarms.len() as u64, ..Default::default() };
    for ((k, by), excused) in alarms.iter().zip(excused) {
        if !excused {
            out.false_alarms += 1;
            if first_attack.is_none_or(|f| *k < f) {
                out.false_alarms_before_first += 1;
            }
        }
        for a in attacks.iter_mut().filter(|a| a.delay.is_none()) {
            if inside(a, *k) {
                a.delay = Some(k - a.from);
                a.by = Some(by.clone());
            }
        }
    }
    out.missed = attacks.iter().filter(|a| a.delay.is_none()).count() as u64;
    attacks.sort_by_key(|a| a.from);
    out.attacks = attacks;
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test(window: usize) -> Test {
        Test {
            sigma: 0.5,
            chi2: Some(Chi2 { window, threshold: 10.0 }),
            cusum: Some(Cusum { drift: 1.0, threshold: 3.0 }),
            from: 0,
        }
    }

    /// Guards the prediction: a straight line has residual 0, a jump of a
    /// is a residual of a at its step (computed by hand).
    #[test]
    fn a_predicted_channel_sees_jumps_not_ramps() {
        let t = test(3);
        let mut w = t.fresh(1);
        for k in 1..=6 {
            t.observe_value(&mut w, 0, k, Some(0.1 * k as f64));
        }
        let r = t.read(&w, 0).unwrap();
        assert!(r.chi2 < 1e-20 && r.cusum == 0.0, "{r:?}");
        // v(7) = 0.7 + 2: r = 2, z = 4, z² = 16 > 10, S = 0 + 4 − 1 = 3 (not > 3).
        t.observe_value(&mut w, 0, 7, Some(2.7));
        let r = t.read(&w, 0).unwrap();
        assert!((r.chi2 - 16.0).abs() < 1e-9 && (r.cusum - 3.0).abs() < 1e-9, "{r:?}");
        assert!(r.alarm(Statistic::Chi2) && !r.alarm(Statistic::Cusum));
    }

    /// Guards the window: g sums the last w values of z² only, and a gap
    /// restarts the prediction (no residual until two values are seen again).
    #[test]
    fn the_window_forgets_and_a_gap_restarts_the_history() {
        let t = test(2);
        let mut w = t.fresh(2);
        for (k, r) in [(1, 1.0), (2, 0.5), (3, 0.0)] {
            t.observe_residual(&mut w, 1, k, r);
        }
        // z = 2, 1, 0: g(3) = 1 + 0; S = max(0, 0+2−1) = 1, then 1+1−1 = 1, then 0.
        let r = t.read(&w, 1).unwrap();
        assert_eq!((r.chi2, r.cusum), (1.0, 0.0));
        assert_eq!(t.read(&w, 0).unwrap().chi2, 0.0, "channel 0 untouched");
        t.observe_value(&mut w, 0, 1, Some(1.0));
        t.observe_value(&mut w, 0, 2, Some(1.0));
        t.observe_value(&mut w, 0, 3, None);
        t.observe_value(&mut w, 0, 4, Some(9.0));
        t.observe_value(&mut w, 0, 5, Some(9.0));
        assert_eq!(t.read(&w, 0).unwrap().chi2, 0.0, "no residual yet after the gap");
        t.observe_value(&mut w, 0, 6, Some(9.5));
        assert_eq!(t.read(&w, 0).unwrap().chi2, 1.0, "z = 0.5 / 0.5");
    }

    /// Guards arming: before `from` nothing is tested.
    #[test]
    fn nothing_is_tested_before_from() {
        let t = Test { from: 5, ..test(2) };
        let mut w = t.fresh(1);
        t.observe_residual(&mut w, 0, 4, 100.0);
        assert_eq!(t.read(&w, 0).unwrap().chi2, 0.0);
        t.observe_residual(&mut w, 0, 5, 1.0);
        assert_eq!(t.read(&w, 0).unwrap().chi2, 4.0);
    }

    /// Guards the carry across a change of followers: a block moves with its sender.
    #[test]
    fn blocks_follow_their_senders() {
        let t = test(1);
        let s = t.stride();
        let watch: Vec<f64> = (0..2 * s).map(|x| x as f64).collect();
        let ch = |from| Channel { layer: Layer::Tl, follower: 1, link: Some(Link { from, to: 1 }) };
        let (old, new) = ([ch(2), ch(0)], [ch(3), ch(0)]);
        let out = t.carry(&old, &new, &watch);
        assert_eq!(&out[..s], &vec![0.0; s][..]);
        assert_eq!(&out[s..], &watch[s..]);
    }

    fn alarm(step: u64) -> Event {
        Event {
            step,
            kind: EventKind::Alarm {
                statistic: Statistic::Chi2,
                layer: Layer::Tl,
                follower: 1,
                link: Some(Link { from: 0, to: 1 }),
                value: 50.0,
                threshold: 10.0,
            },
        }
    }

    /// Guards the scoring: delay from the window's start, false alarms outside
    /// every window, a window without an alarm missed.
    #[test]
    fn alarms_are_scored_against_the_windows() {
        let start = |step, a: &str| Event { step, kind: EventKind::AttackStart { attack: a.into() } };
        let stop = |step, a: &str| Event { step, kind: EventKind::AttackStop { attack: a.into() } };
        let events = vec![
            alarm(5),
            start(10, "replay"),
            alarm(13),
            alarm(14),
            stop(20, "replay"),
            alarm(25),
            Event { step: 30, kind: EventKind::DosStart },
            Event { step: 32, kind: EventKind::DosStop },
            alarm(42),
        ];
        let r = report(&events, 0);
        // 5 before the first attack and 42 after every window's linger are false; 25 lingers after the replay.
        assert_eq!((r.alarms, r.false_alarms, r.false_alarms_before_first, r.missed), (5, 2, 1, 1));
        assert_eq!(r.attacks[0].delay, Some(3));
        assert_eq!(r.attacks[0].by.as_deref(), Some("chi2 on 0->1 (TL)"));
        assert_eq!((r.attacks[1].attack.as_str(), r.attacks[1].delay), ("dos", None));
        // Armed from 21 on, the replay of [10, 20) is not scored; the DoS is, and missed.
        let r = report(&events, 21);
        assert_eq!((r.attacks.len(), r.attacks[0].attack.as_str(), r.missed), (1, "dos", 1));
    }
}
