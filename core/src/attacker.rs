//! The adversary: DoS on the twin layer's links, actuation attacks χ_i(k)
//! (additive) and θ_i(k) (multiplicative) on the physical actuators
//! (DESIGN.md §1, R4, R9), and the attacks on links of [`crate::tamper`]
//! (§10).

use serde::{Deserialize, Serialize};

use crate::breakdown::{Breakdown, Layer, Limits, Site};
use crate::dos::{FIRST_DOS_STEP, Schedule};
use crate::expr::Expr;
use crate::tamper::LinkAttacks;
use crate::topology::{FollowerId, Source, Topology};

/// What a twin does with a partial delivery under per-link DoS (DESIGN.md §1).
/// Under the paper's global DoS nothing is delivered and both rules hold ũ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DosRule {
    /// ψ = 0 unless every expected value arrived (the paper's rule).
    #[default]
    Hold,
    /// ξ̃ from the links that delivered: a time-varying graph, outside Theorem 1.
    UseReceived,
}

/// The id of the leader where a link's sender is named (`0->1`).
pub const LEADER_ID: u32 = 0;

/// A twin-layer link `j->i`: follower i hears j (j = 0 is the leader).
/// Serialised as that text.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Link {
    /// The sender j (0: the leader).
    pub from: u32,
    /// The receiver i.
    pub to: FollowerId,
}

impl std::fmt::Display for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}->{}", self.from, self.to)
    }
}

/// Why a text is not a link `J->I`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    /// Not two ids joined by `->`.
    #[error("`{text}` is not a link: write J->I, follower I hearing J (0 is the leader){}", shell_hint(text))]
    NotALink {
        /// The text given.
        text: String,
    },
    /// A link into the leader, who hears no one.
    #[error("`{text}`: the leader hears no one, so no link runs into 0")]
    IntoLeader {
        /// The text given.
        text: String,
    },
}

/// What to say of `2-` (a shell took `>1` as a redirection).
fn shell_hint(text: &str) -> &'static str {
    if text.ends_with('-') { " (in a shell, quote it: '2->1'; a bare > redirects)" } else { "" }
}

impl std::str::FromStr for Link {
    type Err = LinkError;

    fn from_str(s: &str) -> Result<Self, LinkError> {
        let bad = || LinkError::NotALink { text: s.to_owned() };
        let (j, i) = s.split_once("->").ok_or_else(bad)?;
        let from = j.trim().parse().map_err(|_| bad())?;
        let to = i.trim().parse().map_err(|_| bad())?;
        if to == LEADER_ID {
            return Err(LinkError::IntoLeader { text: s.to_owned() });
        }
        Ok(Self { from, to })
    }
}

impl TryFrom<String> for Link {
    type Error = LinkError;

    fn try_from(s: String) -> Result<Self, LinkError> {
        s.parse()
    }
}

impl From<Link> for String {
    fn from(l: Link) -> Self {
        l.to_string()
    }
}

impl Link {
    /// Whether the link exists in `topo`: i hears j, or j is the leader and i is pinned.
    pub fn exists_in(&self, topo: &Topology) -> bool {
        let Some(i) = topo.index_of(self.to) else { return false };
        if self.from == LEADER_ID {
            return topo.pinned(i);
        }
        topo.hears(i).iter().any(|&j| topo.ids()[j] == self.from)
    }
}

/// DoS on chosen links only (beyond the paper, DESIGN.md §1).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TargetedDos {
    /// The links it cuts, sorted.
    pub links: Vec<Link>,
    /// When.
    pub schedule: Schedule,
}

/// One segment of an actuation attack on one follower: χ(k) = signal(k, t)
/// and, when `gain` is given, θ(k) = gain(k, t), for `from ≤ k < until`,
/// t = k − from the steps since it began. The actuator then applies
/// ū = (1 + θ)·u + χ (ū = u + χ without a gain).
#[derive(Debug, Clone, PartialEq)]
pub struct Actuation {
    /// χ over `k` and `t`.
    pub signal: Expr,
    /// θ over `k` and `t`: the multiplicative part, if any.
    pub gain: Option<Expr>,
    /// First attacked step.
    pub from: u64,
    /// First step no longer attacked (`None`: never ends).
    pub until: Option<u64>,
}

impl Actuation {
    /// Whether the segment covers step k.
    pub fn covers(&self, k: u64) -> bool {
        in_steps(k, self.from, self.until)
    }

    /// χ(k), unchecked (0 outside the segment).
    pub fn chi(&self, k: u64) -> f64 {
        if !self.covers(k) {
            return 0.0;
        }
        self.signal.eval(&[k as f64, (k - self.from) as f64])
    }
}

/// Whether step k is in `[from, until)` (`until` absent: no end), the steps
/// of every attack segment.
pub(crate) fn in_steps(k: u64, from: u64, until: Option<u64>) -> bool {
    k >= from && until.is_none_or(|u| k < u)
}

/// χ of follower `id` at step k as the adversary checks it every step: a
/// value that is not a number, or whose magnitude passes the divergence
/// bound, is a breakdown of the attack layer (a live `aa set` is refused by
/// the same rule).
pub(crate) fn checked_chi(id: FollowerId, k: u64, chi: f64, limits: &Limits) -> Result<f64, Breakdown> {
    Site { step: k, follower: Some(id), layer: Layer::Attack }.check("chi", chi, limits)
}

/// The adversary's configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct AttackModel {
    /// When DoS cuts every twin-layer link (the paper's DoS).
    pub dos: Schedule,
    /// DoS on chosen links.
    pub targeted: Vec<TargetedDos>,
    /// What twins do under partial delivery.
    pub rule: DosRule,
    /// Per follower index, its actuation attack's segments, in order and disjoint.
    pub actuation: Vec<Vec<Actuation>>,
    /// False data, replay, delay and loss on links.
    pub links: LinkAttacks,
    /// Attacks on what agents read: their twins' references and their sensors.
    pub cpl: crate::cpl_attack::CplAttacks,
    /// Follower ids by index, for reports.
    pub ids: Vec<FollowerId>,
}

/// The adversary after step k.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttackerState {
    /// The last step computed.
    pub k: u64,
    /// Whether DoS cuts some link at step k.
    pub dos: bool,
    /// χ_i(k) per follower index.
    pub chi: Vec<f64>,
    /// What the adversary recorded of the links it delays or replays (the
    /// layout is [`LinkAttacks`]'s); empty without such attacks.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tape: Vec<f64>,
}

/// Which links DoS cuts at one step.
#[derive(Debug, Clone, Copy)]
pub struct Cuts<'a> {
    model: &'a AttackModel,
    k: u64,
    all: bool,
    some: bool,
}

impl Cuts<'_> {
    /// The step.
    pub fn step(&self) -> u64 {
        self.k
    }

    /// Whether the link from `from` (0: the leader) to follower `to` is cut.
    pub fn cut(&self, from: u32, to: FollowerId) -> bool {
        self.all
            || (self.some
                && self
                    .model
                    .targeted
                    .iter()
                    .any(|t| t.schedule.is_attacked(self.k) && t.links.binary_search(&Link { from, to }).is_ok()))
    }

    /// Whether some link is cut.
    pub fn any(&self) -> bool {
        self.all || self.some
    }
}

impl AttackModel {
    /// Whether DoS cuts every link at step k (never before k = 2: ψ(1) = 1).
    pub fn dos_at(&self, k: u64) -> bool {
        k >= FIRST_DOS_STEP && self.dos.is_attacked(k)
    }

    /// The links cut at step k.
    pub fn cuts(&self, k: u64) -> Cuts<'_> {
        let all = self.dos_at(k);
        let some = !all && k >= FIRST_DOS_STEP && self.targeted.iter().any(|t| t.schedule.is_attacked(k));
        Cuts { model: self, k, all, some }
    }

    /// Every step attacked on some link, as one schedule (Assumption 5 is
    /// checked on it: a conservative reading for per-link DoS).
    pub fn union(&self) -> Schedule {
        let mut all: Vec<crate::dos::Interval> = self.dos.intervals().to_vec();
        for t in &self.targeted {
            all.extend_from_slice(t.schedule.intervals());
        }
        Schedule::merged(all)
    }

    /// χ_i(k) for follower index i, unchecked.
    pub fn chi(&self, i: usize, k: u64) -> f64 {
        self.actuation[i].iter().find(|a| a.covers(k)).map_or(0.0, |a| a.chi(k))
    }

    /// ū_i(k) for the command `u` of follower index i, whose χ_i(k) is `chi`:
    /// (1 + θ_i(k))·u + χ_i(k) while a segment with a gain covers k,
    /// u + χ_i(k) otherwise.
    pub fn ubar(&self, i: usize, k: u64, u: f64, chi: f64) -> f64 {
        let segment = self.actuation[i].iter().find(|a| a.covers(k));
        match segment.and_then(|a| a.gain.as_ref().map(|g| (a, g))) {
            Some((a, gain)) => (1.0 + gain.eval(&[k as f64, (k - a.from) as f64])) * u + chi,
            None => u + chi,
        }
    }

    /// The state at step `k` with an empty tape (a function of k alone).
    pub fn at(&self, k: u64, limits: &Limits) -> Result<AttackerState, Breakdown> {
        let mut state = AttackerState {
            k,
            dos: false,
            chi: Vec::with_capacity(self.actuation.len()),
            tape: vec![0.0; self.links.tape_len()],
        };
        self.advance(&mut state, k, limits)?;
        Ok(state)
    }

    /// Overwrites `state` with the state at step `k`, reusing its buffer;
    /// the tape stays as it is (what was recorded of earlier steps).
    pub fn advance(&self, state: &mut AttackerState, k: u64, limits: &Limits) -> Result<(), Breakdown> {
        state.chi.clear();
        for (i, segments) in self.actuation.iter().enumerate() {
            let value = if segments.is_empty() { 0.0 } else { checked_chi(self.ids[i], k, self.chi(i, k), limits)? };
            state.chi.push(value);
        }
        state.k = k;
        state.dos = self.cuts(k).any();
        Ok(())
    }

    /// The values that reach follower index `i` at step k, in its delivery's
    /// order (the followers it hears by ascending id, then the leader if it is
    /// pinned): `None` where DoS cut the link or an attack on it left nothing
    /// ([`LinkAttacks::deliver`], which records on `tape` what it needs). A
    /// value an attack made that is not a number, or passes the divergence
    /// bound, is a breakdown of the attack layer.
    #[allow(clippy::too_many_arguments)] // the step's inputs, each once
    pub fn deliver(
        &self,
        cuts: &Cuts<'_>,
        topo: &Topology,
        i: usize,
        output: impl Fn(usize) -> f64,
        y0: f64,
        tape: &mut [f64],
        out: &mut Vec<Option<f64>>,
        limits: &Limits,
    ) -> Result<(), Breakdown> {
        let ids = topo.ids();
        let to = ids[i];
        out.clear();
        if self.links.is_empty() {
            out.extend(topo.links_into(i).map(|source| match source {
                Source::Follower(j) => (!cuts.cut(ids[j], to)).then(|| output(j)),
                Source::Leader => (!cuts.cut(LEADER_ID, to)).then_some(y0),
            }));
            return Ok(());
        }
        let k = cuts.step();
        let site = Site { step: k, follower: Some(to), layer: Layer::Attack };
        for source in topo.links_into(i) {
            let (from, v) = match source {
                Source::Follower(j) => (ids[j], output(j)),
                Source::Leader => (LEADER_ID, y0),
            };
            let got = self.links.deliver(Link { from, to }, k, v, cuts.cut(from, to), tape);
            out.push(got.map(|v| site.check("link value", v, limits)).transpose()?);
        }
        Ok(())
    }
}
