//! The step protocol (DESIGN.md §3, §8), in one place: for a run's window,
//! the placement of its members and the scenario's routes, who is ticked,
//! which sends ring their receiver, which are counted (and how many a
//! receiver awaits), when a gateway must be rung, which links pass through
//! the adversary, how far back a member keeps what it sent, and how large
//! each inbox is. The clock, every role and the transports ask this module;
//! none of them decides any of it.
//!
//! # Who wakes whom
//!
//! A wake-up is the dominant cost of a step (DESIGN.md §8), so a message
//! rings its receiver only when nothing later does:
//!
//! - [`Ring::Now`]: the receiver may be waiting for exactly this message.
//! - [`Ring::Quiet`]: something causally later wakes the receiver, and it
//!   finds this one then. A follower's output and the leader's, in strict
//!   lockstep: the clock's tick to the adversary comes after both.
//! - [`Ring::Counted`]: the receiver awaits several such messages and only
//!   the last wakes it ([`crate::transport::Endpoint::expect`]): the dones
//!   of a step (the clock awaits every member's), the commands (the
//!   adversary awaits every agent's), and with a window the followers'
//!   outputs (no tick orders them for the adversary).
//!
//! Control messages (hello, restore, resend, reload, stop, failed) always
//! ring: each may be the one thing its receiver waits for.
//!
//! # Order within a step
//!
//! A member sends its done before its other sends of the step where it can,
//! so that the last done, the one that wakes the clock, is an agent's: the
//! adversary's follows its deliveries (its state then holds what it recorded
//! of the step's link values, for delays and replays) and precedes its
//! actuations, so that every agent's done is causally after it; a twin's
//! precedes its output and reference.
//! A twin's output and done precede its reference, so that the agent's done
//! is causally after both; the leader publishes y₀(k+1) before its done of k.
//!
//! # Ticks
//!
//! The clock grants steps with `Tick{k}` (every step up to k), up to W steps
//! ahead, in chunks of W/2 ([`Protocol::next_grant`]; every step in strict
//! lockstep, W = 1). Only the leader and the adversary are ticked: a
//! follower's step starts when the adversary's delivery (or readings)
//! reaches it, which the adversary sends only once ticked itself, so a
//! follower never runs past the grant either. (Ticking the followers as
//! well, as a window once did, woke each of them once more per W/2 steps
//! for nothing: at N = 64 and W = 8, 218 wake-ups a step against 196 in
//! strict lockstep.)
//!
//! So the answer to "who wakes the adversary at W = 8, and why?": the
//! clock's tick (rung, once per W/2 = 4 steps), then per step the last
//! follower output (counted: it awaits all of them), the leader's output
//! (rung: nothing ticks for it), and the last command (counted).
//!
//! # The adversary's pipeline
//!
//! With a window (W > 1), the twin layer and the readings direct, the adversary
//! keeps one step open on each layer ([`Protocol::pipelined`]): having
//! delivered step k to the twins, it takes the twins' outputs for k+1 (each
//! twin sends its output for k+1 before its reference for k, so they come before
//! the agents' commands for k), delivers step k+1, and only then answers step
//! k's commands with their actuations. The twin layer needs nothing of the
//! physical one, so this changes no number: an actuation of step k is
//! ū = f(u, χ(k)) with χ(k) kept from step k (DESIGN.md §2). What it changes is
//! who sleeps: the twin's reference for k+1 now reaches its agent while the
//! agent awaits its actuation for k, so the reference is counted and the agent
//! awaits none while it waits for the actuation (`Mailbox::expect_none`); when
//! the actuation wakes it, the next reference is already in its inbox. An agent
//! then wakes once a step, not twice. The adversary never waits for a grant
//! while a step's commands are open (the grant may wait on that step's dones),
//! and a breakdown of step k+1 is reported after step k's actuations. Its done
//! of step k (the state after step k, kept) follows its actuations of step k:
//! a done says that the member owes nothing more of its step, so that a hung
//! adversary is the one that misses the step's deadline, not the agents it
//! owes actuations.
//!
//! # Placement
//!
//! A host's gateway forwards only what a ring woke it for, and counts
//! nothing; a quiet message's later ring may cross on another host's gateway.
//! So a member on a host of its own rings every send, and the clock rings
//! every send to a member on another host ([`Placement`]). Members on the
//! clock's host send as the flow says: their quiet messages go only to the
//! adversary, whose tick follows each, and their counted ones to the clock
//! or the adversary, whose proxies a counted ring wakes too.

use std::collections::BTreeSet;
use std::sync::{Arc, RwLock};

use crate::msg::{Member, Role};

/// The longest grant window: a member at most this many steps ahead.
pub const MAX_WINDOW: u64 = 64;

/// Steps of history kept beyond the window: a respawned member redoes the
/// step after the last one recorded, and the step before may still be
/// asked for while its peers' dones are in flight.
pub const SLACK_STEPS: u64 = 3;

/// How a message wakes its receiver (see the module's docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Ring {
    /// Not at all: something causally later wakes the receiver.
    Quiet,
    /// Only if it is the last of those the receiver awaits.
    Counted,
    /// At once.
    Now,
}

/// Every data message of a step: what it carries, from whom to whom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Flow {
    /// Clock → ticked members: steps granted.
    Tick,
    /// Leader → adversary: y₀(k+1), published at step k.
    LeaderOutput,
    /// Twin (or, without the twin layer, agent) → adversary: its output
    /// for step k+1, published at step k.
    FollowerOutput,
    /// The first output after a restore (leader's or follower's): nothing
    /// orders it before the adversary's next tick.
    Restated,
    /// Adversary → twin (or single-layer agent): the neighbours' outputs
    /// that got through, with the mask.
    Delivery,
    /// Twin → agent: the reference ỹ(k+1), ỹ(k).
    Reference,
    /// Agent → adversary: the command u(k).
    Command,
    /// Adversary → agent: ū(k) = u(k) + χ(k).
    Actuation,
    /// Agent → adversary, readings through the adversary: y(k+1), published
    /// at step k.
    Measurement,
    /// Adversary → agent, readings through the adversary: the reference (or
    /// none) and ŷ(k), what its controller reads.
    Readings,
    /// Member → clock: step k done, with the state after it.
    Done,
}

/// How a link runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    /// Through the adversary, who may drop, change or delay it.
    ThroughAdversary,
    /// Straight from sender to receiver.
    Direct,
}

/// Why a window is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("a grant window of {0} steps: it is 1 (strict lockstep) to {MAX_WINDOW}")]
pub struct BadWindow(pub u64);

/// The step protocol of one run in one epoch: its window and whether its
/// followers have twins.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Protocol {
    window: u64,
    twin_layer: bool,
    /// Whether twins' references and agents' measurements pass through the
    /// adversary (a scenario that attacks them, DESIGN.md §10).
    readings: bool,
}

/// The messages of one step over the whole run, as [`Protocol::traffic`]
/// predicts them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Traffic {
    /// Messages sent.
    pub messages: usize,
    /// Of them, rung at once.
    pub rung: usize,
    /// Of them, counted.
    pub counted: usize,
    /// Receivers that await counted messages (each woken once by the last).
    pub counting: usize,
}

impl Traffic {
    /// Wake-ups the step's messages cause at most: every rung message, and
    /// the last counted one of each counting receiver.
    pub fn rings(&self) -> usize {
        self.rung + self.counting
    }
}

impl Protocol {
    /// The protocol of a run with grant window `window` (1: strict
    /// lockstep), with the twin layer or without.
    pub fn new(window: u64, twin_layer: bool) -> Result<Self, BadWindow> {
        if !(1..=MAX_WINDOW).contains(&window) {
            return Err(BadWindow(window));
        }
        Ok(Self { window, twin_layer, readings: false })
    }

    /// Strict lockstep (W = 1), with the twin layer or without.
    pub fn strict(twin_layer: bool) -> Self {
        Self { window: 1, twin_layer, readings: false }
    }

    /// The protocol of a run of `scenario` with window `window`: its layers,
    /// and its readings through the adversary when it routes them there.
    pub fn of(window: u64, scenario: &twinlayer_core::scenario::Scenario) -> Result<Self, BadWindow> {
        Ok(Self::new(window, scenario.twin_layer)?.with_readings(scenario.attack.cpl.through_adversary))
    }

    /// The same with readings through the adversary (`on`) or direct.
    pub fn with_readings(self, on: bool) -> Self {
        Self { readings: on, ..self }
    }

    /// Whether twins' references and agents' measurements pass through the
    /// adversary: then a twin sends its reference to the adversary, each
    /// agent its measurement, and the adversary sends each agent its
    /// [`Flow::Readings`].
    pub fn readings_through_adversary(&self) -> bool {
        self.readings
    }

    /// Whom twin `id` sends its reference to.
    pub fn reference_to(&self, id: u32) -> Member {
        if self.readings { Member::ATTACKER } else { Member::agent(id) }
    }

    /// The grant window W.
    pub fn window(&self) -> u64 {
        self.window
    }

    /// Whether members run ahead of the clock (W > 1).
    pub fn windowed(&self) -> bool {
        self.window > 1
    }

    /// Whether the followers have twins (the double layer) or talk among
    /// themselves (the single-layer baseline).
    pub fn twin_layer(&self) -> bool {
        self.twin_layer
    }

    /// Whether the adversary runs the twin layer's step k+1 before it
    /// answers step k's actuator commands (see the module's docs): with a
    /// window, where step k+1 may be granted before step k is done; with
    /// the twin layer, which never waits on the physical one; and with the
    /// readings direct (through the adversary, its readings of step k+1
    /// would wait on the measurements step k's actuations make).
    pub fn pipelined(&self) -> bool {
        self.windowed() && self.twin_layer && !self.readings
    }

    /// Whether the clock ticks members of `role`: only the leader and the
    /// adversary, whatever the window. A follower is granted a step by its
    /// data: each of its steps begins with a wait for what the adversary
    /// sends it of that step (a delivery, readings, or the twin's reference
    /// after its delivery), which the adversary sends only once granted.
    pub fn ticked(&self, role: Role) -> bool {
        match role {
            Role::Orchestrator | Role::Twin | Role::Agent => false,
            Role::Leader | Role::Attacker => true,
        }
    }

    /// How `flow` rings its receiver.
    pub fn ring(&self, flow: Flow) -> Ring {
        match flow {
            // Through the adversary, it awaits every twin's reference; to an
            // agent in the adversary's pipeline, the reference for k+1 comes
            // while the agent awaits its actuation for k, which rings.
            Flow::Reference if self.readings || self.pipelined() => Ring::Counted,
            Flow::Tick | Flow::Restated | Flow::Delivery | Flow::Reference | Flow::Actuation | Flow::Readings => {
                Ring::Now
            }
            // A measurement is published like an output: before the tick in
            // strict lockstep, awaited (all of them) with a window.
            Flow::Measurement if self.windowed() => Ring::Counted,
            Flow::Measurement => Ring::Quiet,
            // Strict: the adversary's tick, causally later, wakes it.
            // Windowed: nothing ticks it per step, so the leader's output rings.
            Flow::LeaderOutput if self.windowed() => Ring::Now,
            // Windowed: the adversary awaits every follower's; only the last wakes it.
            Flow::FollowerOutput if self.windowed() => Ring::Counted,
            Flow::LeaderOutput | Flow::FollowerOutput => Ring::Quiet,
            Flow::Command | Flow::Done => Ring::Counted,
        }
    }

    /// How `flow` runs.
    pub fn route(&self, flow: Flow) -> Route {
        match flow {
            // The TL links (or the single layer's), the leader's pinning and
            // the actuator commands: what DESIGN.md §2 puts in the middle.
            Flow::LeaderOutput | Flow::FollowerOutput | Flow::Restated | Flow::Command | Flow::Measurement => {
                Route::ThroughAdversary
            }
            Flow::Reference if self.readings => Route::ThroughAdversary,
            Flow::Tick | Flow::Delivery | Flow::Reference | Flow::Actuation | Flow::Readings | Flow::Done => {
                Route::Direct
            }
        }
    }

    /// The role that receives a follower's outputs and deliveries: the
    /// twin with the twin layer, else the agent.
    pub fn networked(&self) -> Role {
        if self.twin_layer { Role::Twin } else { Role::Agent }
    }

    /// The grant to send before step `k`, if one is due, having granted up
    /// to `granted` and with nothing to be granted past `cap` (a live change
    /// still to come, or the last step): the grant stays W steps ahead, in
    /// chunks of W/2 (every step in strict lockstep).
    pub fn next_grant(&self, k: u64, granted: u64, cap: u64) -> Option<u64> {
        (granted < k + self.window / 2 && granted < cap).then(|| (k + self.window - 1).min(cap))
    }

    /// How many steps back a member of `role` keeps what it sent, for a
    /// respawned peer: W + [`SLACK_STEPS`]; none for the clock, whose ticks
    /// a respawned member is sent afresh.
    pub fn history_depth(&self, role: Role) -> u64 {
        match role {
            Role::Orchestrator => 0,
            _ => self.window + SLACK_STEPS,
        }
    }

    /// The data flows of a step, each with its sender's and receiver's
    /// role: one message per pair of members of those roles (a follower's
    /// twin and agent are one follower's; the adversary's delivery goes to
    /// each networked follower). Ticks and dones are every member's.
    pub fn flows(&self) -> Vec<(Flow, Role, Role)> {
        let net = self.networked();
        let mut flows = vec![
            (Flow::LeaderOutput, Role::Leader, Role::Attacker),
            (Flow::FollowerOutput, net, Role::Attacker),
            (Flow::Delivery, Role::Attacker, net),
            (Flow::Command, Role::Agent, Role::Attacker),
            (Flow::Actuation, Role::Attacker, Role::Agent),
        ];
        match (self.twin_layer, self.readings) {
            (true, false) => flows.push((Flow::Reference, Role::Twin, Role::Agent)),
            (true, true) => flows.push((Flow::Reference, Role::Twin, Role::Attacker)),
            (false, _) => {}
        }
        if self.readings {
            flows.push((Flow::Measurement, Role::Agent, Role::Attacker));
            flows.push((Flow::Readings, Role::Attacker, Role::Agent));
        }
        for role in self.roles() {
            if self.ticked(role) {
                flows.push((Flow::Tick, Role::Orchestrator, role));
            }
            flows.push((Flow::Done, role, Role::Orchestrator));
        }
        flows
    }

    /// The longest message from `from` to `to`, in f64 values, in a run
    /// whose messages are up to `max_len` long: room for the adversary's
    /// state too between it and the clock (its dones and restores), whose
    /// tape a live attack may grow up to `tamper::MAX_TAPE` values. Only
    /// those two ports pay for it.
    pub fn room(from: Option<Member>, to: Member, max_len: usize) -> usize {
        let state = |a: Member, b: Member| a.role == Role::Attacker && b == Member::ORCHESTRATOR;
        match from {
            Some(from) if state(from, to) || state(to, from) => max_len + twinlayer_core::tamper::MAX_TAPE,
            _ => max_len,
        }
    }

    /// Whom `me` sends to in a step of a run of the followers `ids`: the
    /// receivers of its flows — its own follower's twin or agent where a
    /// flow runs within a follower, every follower's from the leader and
    /// the adversary. A member opens its ports to them before its first
    /// step, so that the first step pays for no connection.
    pub fn receivers(&self, me: Member, ids: &[u32]) -> Vec<Member> {
        let follower = |role: Role| matches!(role, Role::Twin | Role::Agent);
        let mut out = Vec::new();
        for (_, from, to) in self.flows() {
            match to {
                _ if from != me.role => {}
                to if follower(to) && follower(me.role) => out.push(Member { role: to, id: me.id }),
                to if follower(to) => out.extend(ids.iter().map(|&id| Member { role: to, id })),
                to => out.push(Member { role: to, id: 0 }),
            }
        }
        out.sort();
        out.dedup();
        out
    }

    /// The roles of the run's members other than the clock.
    fn roles(&self) -> Vec<Role> {
        let mut roles = vec![Role::Leader, Role::Attacker];
        if self.twin_layer {
            roles.push(Role::Twin);
        }
        roles.push(Role::Agent);
        roles
    }

    /// The most messages one member sends another in one step: the most
    /// [`Protocol::flows`] between one pair of roles, with the twin layer
    /// or without, whichever is more (2: a single-layer agent's output and
    /// its command both go to the adversary, and its delivery and actuation
    /// come back), so that one layout of the inboxes serves both.
    pub fn most_per_pair(&self) -> usize {
        let most = |p: Protocol| {
            let flows = p.flows();
            let between = |from, to| flows.iter().filter(|&&(_, f, t)| (f, t) == (from, to)).count();
            flows.iter().map(|&(_, from, to)| between(from, to)).max().unwrap_or(0)
        };
        most(Self { twin_layer: true, ..*self }).max(most(Self { twin_layer: false, ..*self }))
    }

    /// The most members that publish to one member of `role`, in any run
    /// whatever its layers and its readings' route: the clock (its control
    /// messages go to everyone) and the senders of the flows to it — one
    /// member for a hub's flow or a follower's own twin's, every follower's
    /// for the clock's and the adversary's inboxes (`None`: that grows with
    /// the run). An iceoryx2 receive scans every publisher slot of its inbox,
    /// so an inbox sized for the run's every member would cost each receive
    /// of a follower O(N) (`twinlayer_ipc::Limits`).
    pub fn senders_to(role: Role) -> Option<usize> {
        let follower = |r: Role| matches!(r, Role::Twin | Role::Agent);
        let mut from = BTreeSet::from([Role::Orchestrator]);
        for (twin_layer, readings) in [(true, false), (true, true), (false, false), (false, true)] {
            let p = Self { window: 1, twin_layer, readings };
            for (_, f, t) in p.flows() {
                if t != role {
                    continue;
                }
                if follower(f) && !follower(t) {
                    return None;
                }
                from.insert(f);
            }
        }
        Some(from.len())
    }

    /// The member of `role` for follower `id` (the singletons' id is 0).
    fn member(role: Role, id: u32) -> Member {
        match role {
            Role::Twin | Role::Agent => Member { role, id },
            _ => Member { role, id: 0 },
        }
    }

    /// The messages of one step that wake their receiver, as (sender,
    /// receiver), for followers `ids` (in the order the adversary serves
    /// them): each rung message, and of each counted flow the last one,
    /// which is the last follower's. 3N + 4 in strict lockstep with the
    /// twin layer.
    pub fn wakeups(&self, ids: &[u32]) -> Vec<(Member, Member)> {
        let mut w = Vec::new();
        for (flow, from, to) in self.flows() {
            let pairs = |id| (Self::member(from, id), Self::member(to, id));
            let follower = |r: Role| matches!(r, Role::Twin | Role::Agent);
            match self.ring(flow) {
                Ring::Now if follower(from) || follower(to) => w.extend(ids.iter().map(|&id| pairs(id))),
                Ring::Now => w.push(pairs(0)),
                // The last done of a step is the last agent's (the order in
                // the module's docs); the last command or output the last follower's.
                Ring::Counted if flow != Flow::Done || from == Role::Agent => {
                    w.extend(ids.last().map(|&id| pairs(id)));
                }
                Ring::Counted | Ring::Quiet => {}
            }
        }
        w
    }

    /// The hops of follower `id`'s step that follow one another, in strict
    /// lockstep: tick → adversary → twin (delivery) → agent (reference) →
    /// adversary (command) → agent (actuation) → clock (done); with readings
    /// through the adversary the reference goes twin → adversary → agent
    /// (readings), one hop more. Every other
    /// message of the step is published before it is needed.
    pub fn critical_path(&self, id: u32) -> Vec<(Member, Member)> {
        let (o, a, t, g) = (Member::ORCHESTRATOR, Member::ATTACKER, Member::twin(id), Member::agent(id));
        let net = Self::member(self.networked(), id);
        let mut path = vec![(o, a), (a, net)];
        match (self.twin_layer, self.readings) {
            (true, false) => path.push((t, g)),
            (true, true) => path.extend([(t, a), (a, g)]),
            (false, _) => {}
        }
        path.extend([(g, a), (a, g), (g, o)]);
        path
    }

    /// The burst the clock sends a member it respawns together with the
    /// others of `members` (every member of the run): a notice per
    /// restarted peer, its state and its grant, then a resend request per
    /// other respawned member — before the member can drain its inbox.
    pub fn respawn_burst(&self, members: usize) -> usize {
        members + 2 + members
    }

    /// Messages an inbox holds per sender (the transport's buffer): a
    /// sender is up to W + [`SLACK_STEPS`] steps ahead of its receiver, or
    /// resends that many from its history, with [`Protocol::most_per_pair`]
    /// a step; and the clock's [`Protocol::respawn_burst`] when every one of
    /// the run's `members` is respawned at once. The buffer holds both, so
    /// that a safe overflow never drops one (a kill-all round under load
    /// once lost a restored member's state that way).
    pub fn inbox_buffer(&self, members: usize) -> usize {
        let ahead = self.most_per_pair() * (self.window + SLACK_STEPS) as usize;
        ahead + self.respawn_burst(members)
    }

    /// The messages of one step of a run of `followers` followers (neither
    /// a respawn nor a restore in it), with the grant's ticks if they are
    /// sent at this step (`ticks`).
    pub fn traffic(&self, followers: usize, ticks: bool) -> Traffic {
        let count = |role: Role| if matches!(role, Role::Twin | Role::Agent) { followers } else { 1 };
        let mut t = Traffic::default();
        let mut counting = Vec::new();
        for (flow, from, to) in self.flows() {
            if flow == Flow::Tick && !ticks {
                continue;
            }
            // One message per pair: per follower where either end is one.
            let n = count(from).max(count(to));
            t.messages += n;
            match self.ring(flow) {
                Ring::Now => t.rung += n,
                Ring::Counted => {
                    t.counted += n;
                    // Each counted flow is awaited in a wait of its own.
                    if !counting.contains(&flow) {
                        counting.push(flow);
                    }
                }
                Ring::Quiet => {}
            }
        }
        t.counting = counting.len();
        t
    }
}

/// Where a sender runs, as far as its quiet and counted sends go (see the
/// module's docs): what makes a send ring although its flow is quiet or
/// counted.
#[derive(Debug, Clone, Default)]
pub enum Placement {
    /// On the clock's host (or the only host): sends ring as their flow says.
    #[default]
    Here,
    /// On a host of its own, beside its gateway: every send rings.
    Alone,
    /// The clock, with these members on other hosts: sends to them ring.
    Clock(Arc<RwLock<BTreeSet<Member>>>),
}

impl Placement {
    /// How a send asked to ring as `ring` to `to` rings.
    pub fn ring(&self, ring: Ring, to: Member) -> Ring {
        let through_gateway = match self {
            Self::Here => false,
            Self::Alone => true,
            Self::Clock(elsewhere) => elsewhere.read().is_ok_and(|e| e.contains(&to)),
        };
        if through_gateway { Ring::Now } else { ring }
    }
}

/// The clock's grants as a member of one role sees them: it may compute
/// step k once granted it.
#[derive(Debug, Clone, Copy)]
pub struct Grants {
    granted: u64,
    ticked: bool,
}

impl Grants {
    /// A member of `role` under `protocol`, granted nothing yet.
    pub fn new(protocol: &Protocol, role: Role) -> Self {
        Self { granted: 0, ticked: protocol.ticked(role) }
    }

    /// Whether step `k` still needs a tick (a member not ticked never does).
    pub fn needs(&self, k: u64) -> bool {
        self.ticked && self.granted < k
    }

    /// The clock granted every step up to `k`.
    pub fn granted(&mut self, k: u64) {
        self.granted = self.granted.max(k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Guards the window's bounds: 0 and more than MAX_WINDOW are refused.
    #[test]
    fn a_window_is_one_to_the_maximum() {
        assert_eq!(Protocol::new(0, true), Err(BadWindow(0)));
        assert!(Protocol::new(1, true).is_ok());
        assert!(Protocol::new(MAX_WINDOW, false).is_ok());
        assert_eq!(Protocol::new(MAX_WINDOW + 1, true), Err(BadWindow(MAX_WINDOW + 1)));
    }

    /// Guards whom each member opens ports to before its first step: its
    /// flows' receivers, its own follower's only between twin and agent.
    #[test]
    fn receivers_are_the_flows_receivers() {
        let p = Protocol::strict(true);
        let ids = [1, 2];
        let o = Member::ORCHESTRATOR;
        assert_eq!(p.receivers(Member::LEADER, &ids), [o, Member::ATTACKER]);
        assert_eq!(p.receivers(Member::twin(2), &ids), [o, Member::agent(2), Member::ATTACKER]);
        assert_eq!(p.receivers(Member::agent(2), &ids), [o, Member::ATTACKER]);
        let all = [o, Member::twin(1), Member::twin(2), Member::agent(1), Member::agent(2)];
        assert_eq!(p.receivers(Member::ATTACKER, &ids), all);
        // Without twins the adversary delivers to the agents.
        let single = Protocol::strict(false);
        assert_eq!(single.receivers(Member::ATTACKER, &ids), [o, Member::agent(1), Member::agent(2)]);
        assert_eq!(single.receivers(Member::agent(1), &ids), [o, Member::ATTACKER]);
    }

    /// Guards the inboxes' sizing: a follower's and the leader's hear from
    /// a few members whatever the run's size, and every sender of a flow
    /// to them is counted (a sender left out would find the inbox full).
    #[test]
    fn only_the_hubs_hear_from_every_follower() {
        assert_eq!(Protocol::senders_to(Role::Orchestrator), None);
        assert_eq!(Protocol::senders_to(Role::Attacker), None);
        // The clock.
        assert_eq!(Protocol::senders_to(Role::Leader), Some(1));
        // The clock and the adversary (deliveries).
        assert_eq!(Protocol::senders_to(Role::Twin), Some(2));
        // The clock, the adversary (actuations, readings) and its twin (references).
        assert_eq!(Protocol::senders_to(Role::Agent), Some(3));
        for (twin_layer, readings) in [(true, false), (true, true), (false, false), (false, true)] {
            let p = Protocol::strict(twin_layer).with_readings(readings);
            for role in [Role::Leader, Role::Twin, Role::Agent] {
                let me = Member { role, id: if role == Role::Leader { 0 } else { 2 } };
                let senders: BTreeSet<Member> = [Member::ORCHESTRATOR, Member::LEADER, Member::ATTACKER]
                    .into_iter()
                    .chain([1, 2, 3].into_iter().flat_map(|id| [Member::twin(id), Member::agent(id)]))
                    .filter(|&m| p.receivers(m, &[1, 2, 3]).contains(&me) || m == Member::ORCHESTRATOR)
                    .collect();
                assert!(senders.len() <= Protocol::senders_to(role).unwrap(), "{role:?}: {senders:?}");
            }
        }
    }

    /// Guards the room for the adversary's state: only between it and the
    /// clock, both ways, are messages longer than the run's.
    #[test]
    fn only_the_adversary_and_the_clock_have_room_for_its_tape() {
        let (a, o) = (Member::ATTACKER, Member::ORCHESTRATOR);
        let big = 30 + twinlayer_core::tamper::MAX_TAPE;
        assert_eq!(Protocol::room(Some(a), o, 30), big);
        assert_eq!(Protocol::room(Some(o), a, 30), big);
        for (from, to) in [(Some(a), Member::twin(1)), (Some(Member::twin(1)), o), (Some(o), Member::LEADER), (None, o)]
        {
            assert_eq!(Protocol::room(from, to, 30), 30, "{from:?} -> {to}");
        }
    }

    /// Guards the grant rule: strict lockstep grants every step; W = 8
    /// grants 8 ahead in chunks of 4, never past the cap.
    #[test]
    fn grants_run_w_ahead_in_half_windows() {
        let strict = Protocol::new(1, true).unwrap();
        assert_eq!(strict.next_grant(1, 0, 100), Some(1));
        assert_eq!(strict.next_grant(2, 1, 100), Some(2));
        let w8 = Protocol::new(8, true).unwrap();
        let mut granted = 0;
        let mut sent = Vec::new();
        for k in 1..=18 {
            if let Some(upto) = w8.next_grant(k, granted, 18) {
                sent.push((k, upto));
                granted = upto;
            }
            assert!(granted >= k, "step {k} not granted");
            assert!(granted < k + 8, "step {k}: granted {granted}, more than W ahead");
        }
        assert_eq!(sent, vec![(1, 8), (5, 12), (9, 16), (13, 18)]);
    }

    /// Guards the tick rule, the one place it is written: the leader and
    /// the adversary are ticked, the followers never (their data grants
    /// them), with or without a window.
    #[test]
    fn only_the_leader_and_the_adversary_are_ticked() {
        let strict = Protocol::new(1, true).unwrap();
        let w = Protocol::new(4, true).unwrap();
        for role in [Role::Leader, Role::Attacker] {
            assert!(strict.ticked(role) && w.ticked(role));
            let mut g = Grants::new(&w, role);
            assert!(g.needs(1));
            g.granted(4);
            assert!(!g.needs(4) && g.needs(5));
        }
        for role in [Role::Twin, Role::Agent] {
            assert!(!strict.ticked(role) && !w.ticked(role));
            assert!(!Grants::new(&w, role).needs(1));
        }
    }

    /// Guards the placement rule: a member alone beside its gateway rings
    /// every send, the clock rings what goes elsewhere, the rest as asked.
    #[test]
    fn sends_through_a_gateway_ring() {
        let far = Member::twin(2);
        let elsewhere = Arc::new(RwLock::new(BTreeSet::from([far])));
        assert_eq!(Placement::Here.ring(Ring::Quiet, far), Ring::Quiet);
        assert_eq!(Placement::Alone.ring(Ring::Counted, Member::ATTACKER), Ring::Now);
        let clock = Placement::Clock(elsewhere);
        assert_eq!(clock.ring(Ring::Counted, far), Ring::Now);
        assert_eq!(clock.ring(Ring::Counted, Member::twin(1)), Ring::Counted);
    }

    /// Guards the inbox size against what it must hold: the value it had
    /// when it was computed apart (2W + 8 + 2·members) is what the rules give.
    #[test]
    fn an_inbox_holds_a_window_and_a_respawn_burst() {
        for w in [1, 2, 8, 64] {
            for twin_layer in [true, false] {
                let p = Protocol::new(w, twin_layer).unwrap();
                assert_eq!(p.most_per_pair(), 2);
                for members in [3, 9, 131] {
                    assert_eq!(p.inbox_buffer(members), 2 * w as usize + 8 + 2 * members);
                }
            }
        }
    }

    /// Guards the wake-ups against the traffic: every rung message and the
    /// last of each counted flow wake someone, nothing else does.
    #[test]
    fn the_wakeups_are_the_rings_of_the_traffic() {
        for w in [1, 8] {
            for twin_layer in [true, false] {
                let p = Protocol::new(w, twin_layer).unwrap();
                let ids = [1, 2, 5, 9];
                assert_eq!(
                    p.wakeups(&ids).len(),
                    p.traffic(ids.len(), true).rings(),
                    "W = {w}, twin layer {twin_layer}"
                );
            }
        }
        let strict = Protocol::new(1, true).unwrap();
        let w = strict.wakeups(&[1, 2]);
        assert!(w.contains(&(Member::agent(2), Member::ORCHESTRATOR)), "the last done is the last agent's");
        assert!(!w.contains(&(Member::LEADER, Member::ATTACKER)), "the leader's output is quiet in strict lockstep");
    }

    /// Guards the predicted traffic of the paper's step (N = 4, strict):
    /// 7N + 5 messages, of which 3N + 2 rung and 2N + 2 + N counted.
    #[test]
    fn the_strict_step_of_four_followers() {
        let p = Protocol::new(1, true).unwrap();
        let t = p.traffic(4, true);
        assert_eq!(t.messages, 7 * 4 + 5);
        assert_eq!(t.rung, 3 * 4 + 2);
        assert_eq!(t.counted, (2 * 4 + 2) + 4);
        assert_eq!(t.rings(), 3 * 4 + 4);
    }
}
