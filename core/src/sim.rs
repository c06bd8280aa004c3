//! The in-process simulator: every role's step in one loop, in the order of
//! DESIGN.md §3 (R7: the TL step first, then the CPL). The multi-process
//! runtime calls the same step functions, so both produce the same bits.

use std::borrow::Cow;

use crate::agent::{AgentConfig, AgentState, Guidance};
use crate::attacker::AttackerState;
use crate::breakdown::Breakdown;
use crate::detect::{Channel, Statistic, Test};
use crate::leader::LeaderState;
use crate::live::{Change, Plan, Refused};
use crate::monitor::{Monitor, ViolationCounts};
use crate::record::{Event, EventKind, Row};
use crate::scenario::Scenario;
use crate::twin::{TwinConfig, TwinState};

/// The whole system's state after some step k: every role's serialisable
/// state. A system restored from it continues with the same bits.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SystemState {
    /// The leader.
    pub leader: LeaderState,
    /// Twins by follower index (empty with the twin layer off).
    pub twins: Vec<TwinState>,
    /// Agents by follower index.
    pub agents: Vec<AgentState>,
    /// The adversary.
    pub attacker: AttackerState,
}

impl SystemState {
    /// Every role's state at k = 0, from the scenario's initial values.
    pub fn initial(scenario: &Scenario) -> Result<Self, Breakdown> {
        let limits = &scenario.limits;
        let attacker = scenario.attack.at(0, limits)?;
        let mut twins = Vec::new();
        let mut agents = Vec::with_capacity(scenario.len());
        for (i, f) in scenario.followers.iter().enumerate() {
            if let Some(t) = scenario.twin_config(i) {
                twins.push(t.initial(f.twin_y0, f.twin_u0)?);
            }
            agents.push(scenario.agent_config(i).initial(f.y0, f.u0, attacker.chi[i])?);
        }
        Ok(Self { leader: scenario.leader.initial(limits)?, twins, agents, attacker })
    }

    /// Whether a system moving from `old` to `new` must [`SystemState::rebase`]
    /// its state: the followers changed, or the attacks on links (whose tape
    /// is laid out by them).
    pub fn needs_rebase(old: &Scenario, new: &Scenario) -> bool {
        old.topology.ids() != new.topology.ids() || old.attack.links != new.attack.links
    }

    /// The state after step k of a system whose follower set changes from
    /// `old`'s to `new`'s at k + 1: members that stay keep their state, one
    /// that joins has its y0 as its output at k + 1 (`joining_after`), one
    /// that leaves is gone. The adversary's χ is recomputed at k + 1 anyway; its values
    /// after k follow their followers.
    pub fn rebase(&self, old: &Scenario, new: &Scenario) -> Result<Self, Breakdown> {
        let k = self.leader.k;
        let mut twins = Vec::with_capacity(new.len());
        let mut agents = Vec::with_capacity(new.len());
        let mut chi = Vec::with_capacity(new.len());
        for (i, f) in new.followers.iter().enumerate() {
            match old.topology.index_of(f.id) {
                Some(j) => {
                    // A detector's channels follow their links ([`crate::detect::Test::carry`]).
                    let ((old_tl, old_cpl), (tl, cpl)) = (old.watched(j), new.watched(i));
                    let (tl_test, cpl_test) = new.tests();
                    let (tl_law, cpl_law) = new.law_lens(i);
                    // The law's memory stays; the detector's, after it, is carried.
                    let carry = |t: &crate::detect::Test, old, new, memory: &mut Vec<f64>, law: usize| {
                        let at = law.min(memory.len());
                        let watch = t.carry(old, new, &memory[at..]);
                        memory.truncate(at);
                        memory.extend(watch);
                    };
                    if new.twin_layer {
                        let mut twin = self.twins[j].clone();
                        if let Some(t) = tl_test {
                            carry(&t, &old_tl, &tl, &mut twin.memory, tl_law);
                        }
                        twins.push(twin);
                    }
                    let mut agent = self.agents[j].clone();
                    if let Some(t) = cpl_test {
                        carry(&t, &old_cpl, &cpl, &mut agent.memory, cpl_law);
                    }
                    agents.push(agent);
                    chi.push(self.attacker.chi[j]);
                }
                None => {
                    if let Some(t) = new.twin_config(i) {
                        twins.push(t.joining_after(k, f.twin_y0, f.twin_u0)?);
                    }
                    agents.push(new.agent_config(i).joining_after(k, f.y0, f.u0)?);
                    chi.push(0.0);
                }
            }
        }
        let tape = new.attack.links.carry(&old.attack.links, &self.attacker.tape, k);
        let attacker = AttackerState { k, dos: self.attacker.dos, chi, tape };
        Ok(Self { leader: self.leader, twins, agents, attacker })
    }
}

/// What a simulation produced.
#[derive(Debug, Clone)]
pub struct SimOutput {
    /// Rows for k = 0..=last completed step, sorted by (k, id).
    pub rows: Vec<Row>,
    /// Attacks, assumption warnings, the breakdown if any, in step order.
    pub events: Vec<Event>,
    /// Why the run stopped early, if it did.
    pub breakdown: Option<Breakdown>,
    /// The last step completed and recorded.
    pub last_step: u64,
    /// Assumption-violation episodes.
    pub violations: ViolationCounts,
    /// Whether every row and event went to a [`Journal`] as it was made.
    pub journaled: bool,
    /// Why the journal could not be written, when it could not: the run
    /// stopped there ([`Recorder::journal_error`]).
    pub journal_error: Option<String>,
}

/// Where a record goes while it is made (the run folder's files), so that
/// what was computed outlives the process that computed it: each step's rows
/// and the events since the last call, appended in order.
pub trait Journal: Send {
    /// Appends `rows` and `events` where they last ended.
    fn append(&mut self, rows: &[Row], events: &[Event]) -> std::io::Result<()>;
}

/// A journal, shared with whoever made it.
#[derive(Clone)]
pub struct JournalHandle(pub std::sync::Arc<std::sync::Mutex<dyn Journal>>);

impl JournalHandle {
    /// Wraps `journal`.
    pub fn new(journal: impl Journal + 'static) -> Self {
        Self(std::sync::Arc::new(std::sync::Mutex::new(journal)))
    }
}

impl std::fmt::Debug for JournalHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("JournalHandle")
    }
}

/// Turns the system's state after each step into rows and events, the same
/// way for the in-process sim and the multi-process recorder.
pub struct Recorder {
    ids: Vec<crate::topology::FollowerId>,
    /// The detectors: per follower the channels its twin and agent watch,
    /// the tests, and the alarms up now.
    detect: Alarms,
    /// The attacks on links: their steps [from, until) and what they do, in words.
    link_attacks: Vec<(u64, Option<u64>, String)>,
    monitor: Monitor,
    rows: Vec<Row>,
    events: Vec<Event>,
    last: Option<(u64, bool)>,
    journal: Option<JournalHandle>,
    /// Rows and events appended to the journal so far.
    journaled: (usize, usize),
    journal_error: Option<String>,
}

impl Recorder {
    /// A recorder expecting about `steps` more steps.
    pub fn new(scenario: &Scenario, steps: usize) -> Self {
        Self {
            ids: scenario.topology.ids().to_vec(),
            link_attacks: link_attacks(scenario),
            detect: Alarms::new(scenario),
            monitor: Monitor::new(scenario),
            rows: Vec::with_capacity(steps.saturating_mul(scenario.len()).min(1 << 20)),
            events: Vec::new(),
            last: None,
            journal: None,
            journaled: (0, 0),
            journal_error: None,
        }
    }

    /// Streams the record to `journal` from now on, what was recorded so far first.
    pub fn attach(&mut self, journal: JournalHandle) {
        self.journal = Some(journal);
        self.sync();
    }

    /// Appends what the journal does not have yet. The first failure is kept
    /// ([`Recorder::journal_error`]) and nothing more is appended.
    fn sync(&mut self) {
        let Some(j) = &self.journal else { return };
        if self.journal_error.is_some() {
            return;
        }
        let (r, e) = self.journaled;
        let appended =
            j.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner).append(&self.rows[r..], &self.events[e..]);
        match appended {
            Ok(()) => self.journaled = (self.rows.len(), self.events.len()),
            Err(err) => self.journal_error = Some(err.to_string()),
        }
    }

    /// Why the journal could not be written, once it could not.
    pub fn journal_error(&self) -> Option<&str> {
        self.journal_error.as_deref()
    }

    /// Records the state after step `state.leader.k`: one row per follower,
    /// DoS changes and the monitor's warnings.
    pub fn record(&mut self, state: &SystemState) {
        let k = state.leader.k;
        let cut = state.attacker.dos;
        if let Some((_, was_cut)) = self.last
            && was_cut != cut
        {
            self.events.push(Event { step: k, kind: if cut { EventKind::DosStart } else { EventKind::DosStop } });
        }
        self.last = Some((k, cut));
        for (from, until, attack) in &self.link_attacks {
            if k == *from {
                self.events.push(Event { step: k, kind: EventKind::AttackStart { attack: attack.clone() } });
            } else if Some(k) == *until {
                self.events.push(Event { step: k, kind: EventKind::AttackStop { attack: attack.clone() } });
            }
        }
        self.detect.observe(k, state, &mut self.events);
        for (i, &id) in self.ids.iter().enumerate() {
            let row = Row::assemble(id, i, &state.leader, state.twins.get(i), &state.agents[i], &state.attacker);
            self.monitor.observe(i, &row, &mut self.events);
            self.rows.push(row);
        }
        self.sync();
    }

    /// Follows a change of the model (any accepted change): rows from now on
    /// are `scenario`'s followers', the attacks it announces `scenario`'s,
    /// and the monitor keeps watching those that stay.
    pub fn rebase(&mut self, scenario: &Scenario) {
        self.ids = scenario.topology.ids().to_vec();
        self.link_attacks = link_attacks(scenario);
        self.detect.rebase(scenario);
        self.monitor.rebase(scenario);
    }

    /// Adds an event that the recorder does not derive itself (a fault, a command).
    pub fn push_event(&mut self, event: Event) {
        self.events.push(event);
    }

    /// The events so far.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// The rows so far.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// The last step recorded.
    pub fn last_step(&self) -> Option<u64> {
        self.last.map(|l| l.0)
    }

    /// Closes the record, adding the breakdown if the run ended with one.
    pub fn finish(mut self, breakdown: Option<Breakdown>) -> SimOutput {
        if let Some(b) = &breakdown {
            self.events.push(Event { step: b.step, kind: EventKind::Breakdown(b.clone()) });
        }
        self.sync();
        SimOutput {
            last_step: self.last.map_or(0, |l| l.0),
            rows: self.rows,
            events: self.events,
            breakdown,
            violations: self.monitor.counts(),
            journaled: self.journal.is_some() && self.journal_error.is_none(),
            journal_error: self.journal_error,
        }
    }
}

/// What the recorder knows of the detectors: their channels and tests, and
/// which alarms are up, so that it records each alarm's rise and fall.
struct Alarms {
    watched: Vec<(Vec<Channel>, Vec<Channel>)>,
    /// Per follower, where its twin's and agent's detector memory starts.
    laws: Vec<(usize, usize)>,
    tests: (Option<Test>, Option<Test>),
    up: Vec<(Channel, Statistic)>,
    /// Scratch for the alarms up after a step, reused every step.
    now: Vec<(Channel, Statistic)>,
}

impl Alarms {
    fn new(s: &Scenario) -> Self {
        let watched = (0..s.len()).map(|i| s.watched(i)).collect();
        let laws = (0..s.len()).map(|i| s.law_lens(i)).collect();
        Self { watched, laws, tests: s.tests(), up: Vec::new(), now: Vec::new() }
    }

    fn rebase(&mut self, s: &Scenario) {
        self.watched = (0..s.len()).map(|i| s.watched(i)).collect();
        self.laws = (0..s.len()).map(|i| s.law_lens(i)).collect();
        self.tests = s.tests();
    }

    /// The alarms of the state after step k that rose or fell, as events.
    fn observe(&mut self, k: u64, state: &SystemState, out: &mut Vec<Event>) {
        if self.tests == (None, None) && self.up.is_empty() {
            return;
        }
        let now = &mut self.now;
        now.clear();
        for (i, ((tl, cpl), &(tl_law, cpl_law))) in self.watched.iter().zip(&self.laws).enumerate() {
            let sides = [
                (self.tests.0, tl, state.twins.get(i).and_then(|t| t.memory.get(tl_law..))),
                (self.tests.1, cpl, state.agents.get(i).and_then(|a| a.memory.get(cpl_law..))),
            ];
            for (test, channels, watch) in sides {
                let (Some(test), Some(watch)) = (test, watch) else { continue };
                for (c, &ch) in channels.iter().enumerate() {
                    let Some(reading) = test.read(watch, c) else { continue };
                    for stat in Statistic::ALL {
                        if reading.alarm(stat) {
                            now.push((ch, stat));
                            if !self.up.contains(&(ch, stat)) {
                                let threshold = match stat {
                                    Statistic::Chi2 => test.chi2.map_or(0.0, |x| x.threshold),
                                    Statistic::Cusum => test.cusum.map_or(0.0, |x| x.threshold),
                                };
                                out.push(Event {
                                    step: k,
                                    kind: EventKind::Alarm {
                                        statistic: stat,
                                        layer: ch.layer,
                                        follower: ch.follower,
                                        link: ch.link,
                                        value: reading.value(stat),
                                        threshold,
                                    },
                                });
                            }
                        }
                    }
                }
            }
        }
        for &(ch, stat) in &self.up {
            if !now.contains(&(ch, stat)) {
                out.push(Event {
                    step: k,
                    kind: EventKind::AlarmCleared {
                        statistic: stat,
                        layer: ch.layer,
                        follower: ch.follower,
                        link: ch.link,
                    },
                });
            }
        }
        std::mem::swap(&mut self.up, &mut self.now);
    }
}

/// The attacks on links and on readings of `s`, as the recorder announces them.
fn link_attacks(s: &Scenario) -> Vec<(u64, Option<u64>, String)> {
    let links = s.attack.links.attacks().iter().map(|a| (a.from, a.until, a.describe()));
    links.chain(s.attack.cpl.attacks.iter().map(|a| (a.from, a.until, a.describe()))).collect()
}

/// A simulator stepping one scenario.
pub struct Sim<'s> {
    scenario: Cow<'s, Scenario>,
    twins: Vec<TwinConfig>,
    agents: Vec<AgentConfig>,
    state: SystemState,
    recorder: Recorder,
    // Scratch for deliveries, reused every step.
    heard: Vec<Option<f64>>,
    next_twins: Vec<TwinState>,
    y_now: Vec<f64>,
}

impl<'s> Sim<'s> {
    /// Builds the initial state (k = 0) and records its rows.
    pub fn new(scenario: &'s Scenario) -> Result<Self, Breakdown> {
        let mut sim = Self::from_state(scenario, SystemState::initial(scenario)?);
        sim.record();
        Ok(sim)
    }

    /// Continues from `state` (of this scenario, after some step k); the rows
    /// of steps up to k are not recorded again.
    pub fn from_state(scenario: &'s Scenario, state: SystemState) -> Self {
        let remaining = scenario.steps.saturating_sub(state.leader.k);
        Self::rehearsal(scenario, state, remaining)
    }

    /// Continues from `state` like [`Sim::from_state`], for about `steps`
    /// steps: its record is sized for those (a live change's rehearsal).
    pub fn rehearsal(scenario: &'s Scenario, state: SystemState, steps: u64) -> Self {
        let n = scenario.len();
        let remaining = steps as usize + 1;
        Self {
            scenario: Cow::Borrowed(scenario),
            twins: (0..n).filter_map(|i| scenario.twin_config(i)).collect(),
            agents: (0..n).map(|i| scenario.agent_config(i)).collect(),
            state,
            recorder: Recorder::new(scenario, remaining),
            heard: Vec::new(),
            next_twins: Vec::with_capacity(n),
            y_now: Vec::with_capacity(n),
        }
    }

    /// The current state.
    pub fn state(&self) -> &SystemState {
        &self.state
    }

    /// Computes step k = last + 1 and records it.
    pub fn step(&mut self) -> Result<(), Breakdown> {
        let s = &*self.scenario;
        let limits = &s.limits;
        let topo = &s.topology;
        let leader = s.leader.step(&self.state.leader, limits)?;
        let k = leader.k;
        s.attack.advance(&mut self.state.attacker, k, limits)?;
        let cuts = s.attack.cuts(k);

        // Twin layer: every twin from the values of step k, simultaneously.
        if s.twin_layer {
            self.next_twins.clear();
            for (i, cfg) in self.twins.iter().enumerate() {
                let (twins, tape) = (&self.state.twins, &mut self.state.attacker.tape);
                s.attack.deliver(&cuts, topo, i, |j| twins[j].sent, leader.y0, tape, &mut self.heard, limits)?;
                let delivery = topo.delivery(i, &self.heard).expect("the adversary delivers one value per link");
                self.next_twins.push(cfg.step(&self.state.twins[i], delivery)?);
            }
            std::mem::swap(&mut self.state.twins, &mut self.next_twins);
        }

        // Cyber-physical layer: controller, then the attacked actuator, then the plant.
        // Single-layer mode reads every agent's y(k) before any of them steps.
        if !s.twin_layer {
            self.y_now.clear();
            self.y_now.extend(self.state.agents.iter().map(|a| a.y_next));
        }
        for i in 0..self.agents.len() {
            let cfg = &self.agents[i];
            let prev = &self.state.agents[i];
            // What the controller reads: its sensor and its reference, as
            // the adversary lets them through (DESIGN.md §10).
            let y_seen = s.attack.cpl.measure(cfg.id, k, prev.y_next, limits)?;
            let command = if s.twin_layer {
                let t = &self.state.twins[i];
                let guidance = match s.attack.cpl.reference(cfg.id, k, (t.y_next, t.y), limits)? {
                    Some((yt_next, yt)) => Guidance::Reference { yt_next, yt },
                    None => Guidance::Held,
                };
                cfg.control(prev, guidance, y_seen)?
            } else {
                let (y_now, tape) = (&self.y_now, &mut self.state.attacker.tape);
                s.attack.deliver(&cuts, topo, i, |j| y_now[j], leader.y0, tape, &mut self.heard, limits)?;
                let delivery = topo.delivery(i, &self.heard).expect("the adversary delivers one value per link");
                cfg.control(prev, Guidance::Neighbours(delivery), y_seen)?
            };
            let ubar = s.attack.ubar(i, k, command.u, self.state.attacker.chi[i]);
            self.state.agents[i] = cfg.actuate(prev, command, ubar)?;
        }
        self.state.leader = leader;
        self.record();
        Ok(())
    }

    fn record(&mut self) {
        self.recorder.record(&self.state);
    }

    /// Runs to the scenario's last step or to a breakdown.
    pub fn run(self) -> SimOutput {
        match simulate_from(self, &Plan::new(), None) {
            Ok(out) => out,
            Err(_) => unreachable!("an empty plan refuses nothing"),
        }
    }

    /// Streams the record to `journal` from now on (what is recorded so far first).
    pub fn journal(&mut self, journal: JournalHandle) {
        self.recorder.attach(journal);
    }

    /// The scenario in force now.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Applies `change` from the next step on and records it.
    pub fn change(&mut self, change: &Change) -> Result<(), Refused> {
        let k = self.state.leader.k + 1;
        let applied = change.apply(&self.scenario, k)?;
        let s = applied.scenario;
        if SystemState::needs_rebase(&self.scenario, &s) {
            self.state = self.state.rebase(&self.scenario, &s).map_err(|b| Refused(b.to_string()))?;
        }
        // The attacks it announces may change without the state's layout.
        self.recorder.rebase(&s);
        let n = s.len();
        self.twins = (0..n).filter_map(|i| s.twin_config(i)).collect();
        self.agents = (0..n).map(|i| s.agent_config(i)).collect();
        self.scenario = Cow::Owned(s);
        self.recorder.push_event(Event {
            step: k,
            kind: EventKind::Changed { change: change.clone(), effect: applied.effect, warnings: applied.warnings },
        });
        Ok(())
    }

    fn finish(self, breakdown: Option<Breakdown>) -> SimOutput {
        self.recorder.finish(breakdown)
    }
}

/// Simulates `scenario` with the changes of `plan` applied at their steps
/// (what `replay` does with a run's recorded changes). A change that is
/// refused is an error: the plan does not fit the scenario.
pub fn simulate_with(scenario: &Scenario, plan: &Plan) -> Result<SimOutput, (u64, Refused)> {
    simulate_journaled(scenario, plan, None, None)
}

/// Like [`simulate_with`], stopping after step `until` when given (a
/// replay of a record that stopped early), the record streamed to
/// `journal` as it is made. A journal that cannot be written stops the
/// simulation at once ([`SimOutput::journal_error`]).
pub fn simulate_journaled(
    scenario: &Scenario,
    plan: &Plan,
    until: Option<u64>,
    journal: Option<JournalHandle>,
) -> Result<SimOutput, (u64, Refused)> {
    let mut sim = match Sim::new(scenario) {
        Ok(sim) => sim,
        Err(b) => {
            let mut recorder = Recorder::new(scenario, 0);
            if let Some(j) = journal {
                recorder.attach(j);
            }
            return Ok(recorder.finish(Some(b)));
        }
    };
    if let Some(j) = journal {
        sim.journal(j);
    }
    let last = until.map_or(scenario.steps, |u| u.min(scenario.steps));
    simulate_from(sim, plan, Some(last))
}

/// Steps `sim` to step `last` (the scenario's last when `None`), a
/// breakdown, or a journal that cannot be written; `plan`'s changes at their steps.
fn simulate_from(mut sim: Sim<'_>, plan: &Plan, last: Option<u64>) -> Result<SimOutput, (u64, Refused)> {
    let last = last.unwrap_or(sim.scenario.steps);
    let mut plan = plan.iter().peekable();
    let mut breakdown = None;
    while sim.state.leader.k < last && sim.recorder.journal_error().is_none() {
        let k = sim.state.leader.k + 1;
        while let Some((_, change)) = plan.next_if(|(at, _)| *at <= k) {
            sim.change(change).map_err(|e| (k, e))?;
        }
        if let Err(b) = sim.step() {
            breakdown = Some(b);
            break;
        }
    }
    if sim.recorder.journal_error().is_none()
        && let Some((at, _)) = plan.next()
    {
        return Err((*at, Refused(format!("the run ended at step {} before this change's step", sim.state.leader.k))));
    }
    Ok(sim.finish(breakdown))
}

/// Simulates `scenario` from k = 0 to its last step or to a breakdown.
pub fn simulate(scenario: &Scenario) -> SimOutput {
    match Sim::new(scenario) {
        Ok(sim) => sim.run(),
        Err(b) => Recorder::new(scenario, 0).finish(Some(b)),
    }
}
