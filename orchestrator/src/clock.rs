//! The lockstep clock (DESIGN.md §3–4): start-up, the stepping loop with
//! windowed grants, and faults — a member that dies or misses its deadline
//! is respawned from its state after the last recorded step (or its
//! follower dropped, or the run ended, by policy).

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tracing::{debug, info, warn};
use twinlayer_core::record::{Event, EventKind};
use twinlayer_core::scenario::Scenario;
use twinlayer_core::sim::{Recorder, Sim, SystemState};
use twinlayer_ipc::registry::RunInfo;
use twinlayer_wire::mailbox::{Mailbox, WaitError};
use twinlayer_wire::msg::{Kind, Member, Message, Role};
use twinlayer_wire::payload::{self, Reload, Resend, Wire};
use twinlayer_wire::protocol::{Protocol, Ring};

use crate::live::{Boundary, Live};
use crate::supervisor::{Exited, Sizing, Start, Supervisor};
use crate::{ControlPort, Ending, EngineError, FaultPolicy, FaultTimes, Outcome, RunOptions};

/// How often one member may be respawned at one step before the run gives up
/// (a member that dies at the same step every time will not stop dying).
const RESPAWNS_PER_STEP: u32 = 3;

/// How often the Reload admitting a hand-started process is sent again
/// until it says hello.
const JOINER_NUDGE: Duration = Duration::from_millis(20);

/// How often a waiting orchestrator looks for dead members.
pub(crate) const DETECTION_POLL: Duration = Duration::from_millis(2);

/// Runs `scenario` with its members under `sup` until its last step, a
/// breakdown, a fault, `ctl stop` or `interrupted`; `control` serves
/// `twinlayer ctl` between steps, `progress` hears of every recorded step.
/// However it ends, every member is stopped before this returns.
pub fn run<S: Supervisor>(
    scenario: &Scenario,
    sup: &mut S,
    control: Option<Box<dyn ControlPort>>,
    info: RunInfo,
    opts: &RunOptions,
    interrupted: &AtomicBool,
    progress: &mut dyn FnMut(u64),
) -> Result<Outcome, EngineError> {
    let protocol = Protocol::of(opts.window, scenario)?;
    let members = crate::members(scenario);
    let sizing = crate::sizing(scenario, &protocol);
    let mut mb = Mailbox::new(sup.open(&members, sizing)?, DETECTION_POLL);
    if let Some(alarm) = sup.alarm() {
        mb.set_alarm(alarm);
    }
    mb.keep_history(protocol.history_depth(Role::Orchestrator));

    // The initial state first: a scenario that breaks down at k = 0 starts no member.
    let mut recorder = Recorder::new(scenario, scenario.steps as usize + 1);
    if let Some(journal) = &opts.journal {
        recorder.attach(journal.clone());
    }
    let state = match SystemState::initial(scenario) {
        Ok(s) => s,
        Err(b) => return Ok(broken_at_start(recorder, b)),
    };
    sup.publish(0, scenario)?;
    let peers: Vec<Member> = members[1..].to_vec();
    let started = Instant::now();
    start_all(sup, &peers, opts.window)?;
    info!(members = peers.len() + 1, "started");
    let mut drive = Drive {
        current: scenario.clone(),
        protocol,
        opts,
        interrupted,
        incarnations: peers.iter().map(|&m| (m, 0)).collect(),
        peers,
        sup,
        mb: &mut mb,
        live: Live::new(control, info, opts, scenario.seed),
        sizing,
        initial_followers: scenario.len(),
        joined: 0,
        index: (0, index_of(scenario)),
        progress,
    };
    let result = drive.drive(state, &mut recorder, started);
    // Every way out, error or not, stops the members in order.
    let up = matches!(&result, Ok(r) if r.up);
    drive.stop_all(if up { Duration::from_secs(2) } else { Duration::from_millis(300) });
    let members = drive.peers.len() + 1 + drive.joined;
    let fault_times = std::mem::take(&mut drive.live.times);
    let r = result?;
    let stale = mb.stale();
    if stale > 0 {
        debug!(messages = stale, "late or duplicate messages dropped");
    }
    Ok(r.outcome(recorder, members, fault_times))
}

/// Starts the first incarnation of every one of `peers`; if one cannot be
/// started, the others are reaped.
fn start_all<S: Supervisor>(sup: &mut S, peers: &[Member], window: u64) -> Result<(), EngineError> {
    for &m in peers {
        if let Err(e) = sup.start(m, Start { incarnation: 0, epoch: 0, window }) {
            sup.reap(peers, Duration::ZERO);
            return Err(e);
        }
    }
    Ok(())
}

/// The outcome of a run whose initial state breaks down: nothing was started.
fn broken_at_start(recorder: Recorder, b: twinlayer_core::breakdown::Breakdown) -> Outcome {
    Outcome {
        out: recorder.finish(Some(b.clone())),
        ending: Ending::Breakdown(b),
        members: 1,
        startup: Duration::ZERO,
        stepping: Duration::ZERO,
        wakeups: 0,
        fault_times: FaultTimes::default(),
    }
}

/// The clock's state while a run goes on.
pub(crate) struct Drive<'a, S: Supervisor> {
    /// The scenario in force (changed by live commands).
    pub(crate) current: Scenario,
    /// Who is ticked, who rings whom.
    pub(crate) protocol: Protocol,
    pub(crate) opts: &'a RunOptions,
    pub(crate) interrupted: &'a AtomicBool,
    /// Every member but the orchestrator.
    pub(crate) peers: Vec<Member>,
    /// The incarnation of every member running now.
    pub(crate) incarnations: HashMap<Member, u32>,
    pub(crate) sup: &'a mut S,
    pub(crate) mb: &'a mut Mailbox<S::Endpoint>,
    pub(crate) live: Live,
    /// How the run's transport is sized (joiners' too).
    pub(crate) sizing: Sizing,
    /// The scenario's followers at the start.
    pub(crate) initial_followers: usize,
    /// Members started for joining followers.
    pub(crate) joined: usize,
    /// Follower index by id, of the epoch it was made for (not rebuilt every step).
    index: (u64, HashMap<u32, usize>),
    progress: &'a mut dyn FnMut(u64),
}

/// Why a wait for members was abandoned.
pub(crate) enum Why {
    /// The caller's flag (a signal).
    Interrupted,
    /// A member ended.
    Died(Exited, Instant),
    /// The deadline passed with these members still owing their message.
    Late(Vec<Member>, String),
}

impl Why {
    fn message(&self) -> String {
        match self {
            Self::Interrupted => "interrupted".into(),
            Self::Died(e, _) => format!("{} (pid {}) exited unexpectedly ({})", e.member, e.pid, e.status),
            Self::Late(_, message) => message.clone(),
        }
    }
}

/// What driving a run measured, and how it ended.
struct Driven {
    up: bool,
    ending: Ending,
    startup: Duration,
    stepping: Duration,
    wakeups: u64,
}

impl Driven {
    /// The run's outcome: the record `recorder` finishes (with the
    /// breakdown that ended it, if one did), `members` that took part and
    /// the faults' times.
    fn outcome(self, recorder: Recorder, members: usize, fault_times: FaultTimes) -> Outcome {
        let breakdown = match &self.ending {
            Ending::Breakdown(b) => Some(b.clone()),
            _ => None,
        };
        Outcome {
            out: recorder.finish(breakdown),
            ending: self.ending,
            members,
            startup: self.startup,
            stepping: self.stepping,
            wakeups: self.wakeups,
            fault_times,
        }
    }
}

/// How one step went.
enum Stepped {
    /// Every member reported it: the state after it.
    Done(SystemState),
    /// The run ends here.
    End(Ending),
}

/// Whether to go on after handling something, or end the run.
pub(crate) enum Flow {
    /// Go on.
    Go,
    /// End the run, so.
    End(Ending),
}

fn waiting_list(w: &[Member]) -> String {
    let names: Vec<String> = w.iter().take(8).map(|m| m.to_string()).collect();
    if w.len() > 8 { format!("{} and {} more", names.join(", "), w.len() - 8) } else { names.join(", ") }
}

/// The part of a system state that is `m`'s, as it travels in `Restore`.
pub(crate) fn encode_member_state(state: &SystemState, s: &Scenario, m: Member, out: &mut Vec<f64>) {
    let i = || s.topology.index_of(m.id).expect("a member of the run");
    match m.role {
        Role::Leader => state.leader.encode(out),
        Role::Attacker => state.attacker.encode(out),
        Role::Twin => state.twins[i()].encode(out),
        Role::Agent => state.agents[i()].encode(out),
        Role::Orchestrator => {}
    }
}

fn decode_member_state(
    next: &mut SystemState,
    s: &Scenario,
    index: &HashMap<u32, usize>,
    m: &Message,
) -> Result<(), EngineError> {
    let bad = |why: String| EngineError::MalformedState { member: m.from, k: m.k, why };
    let i = || index.get(&m.from.id).copied().ok_or_else(|| bad("not a follower of this run".into()));
    let malformed = |e: payload::Malformed| bad(e.to_string());
    let k = match m.from.role {
        Role::Leader => {
            next.leader = Wire::decode(&m.payload).map_err(malformed)?;
            next.leader.k
        }
        Role::Attacker => {
            next.attacker = Wire::decode(&m.payload).map_err(malformed)?;
            next.attacker.k
        }
        Role::Twin => {
            let i = i()?;
            next.twins[i] = Wire::decode(&m.payload).map_err(malformed)?;
            fits(next.twins[i].memory.len(), s.law_lens(i).0 + s.watch_lens(i).0).map_err(bad)?;
            next.twins[i].k
        }
        Role::Agent => {
            let i = i()?;
            next.agents[i] = Wire::decode(&m.payload).map_err(malformed)?;
            fits(next.agents[i].memory.len(), s.law_lens(i).1 + s.watch_lens(i).1).map_err(bad)?;
            next.agents[i].k
        }
        Role::Orchestrator => return Err(bad("the orchestrator does not report to itself".into())),
    };
    if k != m.k {
        return Err(bad(format!("its state is after step {k}, not {}", m.k)));
    }
    Ok(())
}

/// A reported memory (its law's, then its detector's) has its size, so
/// that the record reads every block where it is and a restored member
/// steps from it.
fn fits(got: usize, want: usize) -> Result<(), String> {
    if got == want { Ok(()) } else { Err(format!("its law's and detector's memory has {got} values, not {want}")) }
}

fn index_of(s: &Scenario) -> HashMap<u32, usize> {
    s.topology.ids().iter().enumerate().map(|(i, &id)| (id, i)).collect()
}

impl<S: Supervisor> Drive<'_, S> {
    /// Makes the follower index the current epoch's, if it is not.
    fn refresh_index(&mut self) {
        let epoch = self.mb.epoch();
        if self.index.0 != epoch {
            self.index = (epoch, index_of(&self.current));
        }
    }

    /// Waits for the first message `wanted` accepts (for step `step`, when
    /// given), giving up on an interrupt, a member's end, or `deadline` —
    /// then `late()` says who is late and how.
    pub(crate) fn wait_for(
        &mut self,
        step: Option<u64>,
        wanted: &dyn Fn(&Message) -> bool,
        deadline: Instant,
        late: &dyn Fn() -> (Vec<Member>, String),
    ) -> Result<Result<Message, Why>, EngineError> {
        let (sup, interrupted) = (&mut *self.sup, self.interrupted);
        let mut why = None;
        let mut go_on = || {
            why = if interrupted.load(Ordering::Relaxed) {
                Some(Why::Interrupted)
            } else if let Some(e) = sup.exited() {
                let seen = e.seen.unwrap_or_else(Instant::now);
                Some(Why::Died(e, seen))
            } else if Instant::now() >= deadline {
                let (members, message) = late();
                Some(Why::Late(members, message))
            } else {
                None
            };
            why.is_none()
        };
        match self.mb.wait_match(step, wanted, &mut go_on) {
            Ok(m) => Ok(Ok(m)),
            Err(WaitError::Orphaned) => Ok(Err(why.unwrap_or(Why::Interrupted))),
            Err(WaitError::Bus(e)) => Err(e.into()),
            Err(e) => Err(EngineError::Wait(e)),
        }
    }

    /// Grants every step up to `upto` to the members the protocol ticks.
    fn grant(&mut self, upto: u64) -> Result<(), EngineError> {
        for &m in &self.peers {
            if self.protocol.ticked(m.role) {
                self.mb.send(m, Kind::Tick, upto, &[])?;
            }
        }
        Ok(())
    }

    /// Grants `m` (just restored) every step granted so far, if the protocol ticks it.
    pub(crate) fn regrant(&mut self, m: Member, granted: u64) -> Result<(), EngineError> {
        if self.protocol.ticked(m.role) {
            self.mb.send(m, Kind::Tick, granted, &[])?;
        }
        Ok(())
    }

    /// Tells every member to stop and waits up to `grace` for them.
    fn stop_all(&mut self, grace: Duration) {
        for &m in &self.peers {
            let _ = self.mb.send(m, Kind::Stop, 0, &[]);
        }
        let peers = self.peers.clone();
        self.sup.reap(&peers, grace);
    }

    /// Starts `m`'s next incarnation (killing what is left of the current one).
    pub(crate) fn restart(
        &mut self,
        m: Member,
        k: u64,
        cause: &str,
        recorder: &mut Recorder,
    ) -> Result<(), EngineError> {
        let incarnation = self.incarnations.get(&m).map_or(0, |i| i + 1);
        // A member started by hand comes back as the orchestrator's own.
        let how = Start { incarnation, epoch: self.mb.epoch(), window: self.opts.window };
        // Whatever its earlier incarnations still send counts for nothing.
        self.mb.fence(m, incarnation);
        let started = self.sup.start(m, how);
        self.note_lost_hosts(k, recorder);
        started?;
        self.incarnations.insert(m, incarnation);
        warn!(step = k, member = %m, incarnation, "{cause}: respawned");
        recorder.push_event(Event {
            step: k,
            kind: EventKind::Respawned { member: m.to_string(), incarnation, cause: cause.to_owned() },
        });
        Ok(())
    }

    /// The next hello from one of `waiting` (of its incarnation running now:
    /// a hello of one that died since counts for nothing).
    fn hello(&mut self, waiting: &[Member], deadline: Instant, late: &str) -> Result<Result<Member, Why>, EngineError> {
        let expected: Vec<(Member, u32)> =
            waiting.iter().filter_map(|m| self.incarnations.get(m).map(|&i| (*m, i))).collect();
        let wanted = |m: &Message| m.kind == Kind::Hello && expected.contains(&(m.from, m.incarnation));
        let late = || (waiting.to_vec(), format!("{late}: no hello from {}", waiting_list(waiting)));
        Ok(self.wait_for(None, &wanted, deadline, &late)?.map(|m| m.from))
    }

    /// Waits for a hello from each of `waiting`. A member that dies meanwhile
    /// is started again (each at most twice, and it joins `restarted`) —
    /// but a follower's member that ended with its lost host, when `lost` is
    /// given, is not: it joins `lost`, for its follower to leave; anything
    /// else ends the run, `what` saying what was going on.
    // Long by design: every way a wait for hellos can end, handled in one place and in order.
    pub(crate) fn await_hellos(
        &mut self,
        mut waiting: Vec<Member>,
        restarted: &mut Vec<Member>,
        mut lost: Option<&mut Vec<Member>>,
        k: u64,
        recorder: &mut Recorder,
        what: &str,
    ) -> Result<Flow, EngineError> {
        let deadline = Instant::now() + self.opts.startup_timeout;
        let mut restarts: HashMap<Member, u32> = HashMap::new();
        let respawn = self.opts.on_fault != FaultPolicy::Stop;
        let again = |restarts: &HashMap<Member, u32>, m: &Member| restarts.get(m).is_none_or(|&n| n < 2);
        while !waiting.is_empty() {
            // A process started by hand may open its inbox only after the
            // Reload that admits it was sent: it is sent again until it answers.
            let external: Vec<Member> = match self.sup.joiners() {
                Some(j) => waiting.iter().copied().filter(|m| j.is_external(*m)).collect(),
                None => Vec::new(),
            };
            let until = if external.is_empty() { deadline } else { deadline.min(Instant::now() + JOINER_NUDGE) };
            let why = match self.hello(&waiting, until, &format!("{what}: a member did not start"))? {
                Ok(m) => {
                    waiting.retain(|&w| w != m);
                    continue;
                }
                Err(why) => why,
            };
            let again_now: Vec<Member> = match why {
                Why::Late(..) if Instant::now() < deadline => {
                    for &m in &external {
                        let epoch = self.mb.epoch();
                        self.mb.post(Ring::Now, m, k, &Reload { epoch })?;
                    }
                    continue;
                }
                // Its host is lost (the loss recorded at k): it is not started here.
                Why::Died(e, _)
                    if e.host_lost && matches!(e.member.role, Role::Twin | Role::Agent) && lost.is_some() =>
                {
                    self.note_lost_hosts(k, recorder);
                    waiting.retain(|&w| w != e.member);
                    lost.as_mut().expect("given").push(e.member);
                    continue;
                }
                Why::Died(e, _) if respawn && again(&restarts, &e.member) => {
                    let cause = format!("exited ({})", e.status);
                    self.restart(e.member, k, &cause, recorder)?;
                    vec![e.member]
                }
                // Hung while starting or reloading: killed and started again.
                Why::Late(members, _) if respawn && members.iter().all(|m| again(&restarts, m)) => {
                    for &m in &members {
                        self.restart(m, k, "did not say hello in time", recorder)?;
                    }
                    members
                }
                Why::Interrupted => return Ok(Flow::End(Ending::Interrupted)),
                Why::Died(e, _) if respawn => {
                    return Ok(Flow::End(Ending::Fault(format!(
                        "{what} {}: {} exited again after it was started twice more at step {k} ({}, pid {})",
                        waiting_list(&waiting),
                        e.member,
                        e.status,
                        e.pid
                    ))));
                }
                other => {
                    return Ok(Flow::End(Ending::Fault(format!(
                        "{what} {}: {}",
                        waiting_list(&waiting),
                        other.message()
                    ))));
                }
            };
            for m in again_now {
                *restarts.entry(m).or_insert(0) += 1;
                if !waiting.contains(&m) {
                    waiting.push(m);
                }
                if !restarted.contains(&m) {
                    restarted.push(m);
                }
            }
        }
        Ok(Flow::Go)
    }

    /// Starts the members `why` names again from their states after step
    /// k−1 (`state`), lets them redo step k, and has every other member
    /// resend them what it sent for step k and later.
    fn respawn(
        &mut self,
        why: &Why,
        k: u64,
        state: &SystemState,
        granted: u64,
        recorder: &mut Recorder,
    ) -> Result<Flow, EngineError> {
        let (mut members, cause, detected) = match why {
            Why::Died(e, at) => (vec![e.member], format!("exited ({})", e.status), *at),
            Why::Late(members, _) => {
                (members.clone(), format!("missed the deadline of {:?}", self.opts.step_deadline), Instant::now())
            }
            Why::Interrupted => return Ok(Flow::End(Ending::Interrupted)),
        };
        let started = Instant::now();
        for &m in &members {
            self.restart(m, k, &cause, recorder)?;
        }
        // Free the dead incarnations' ports, so that services never run out of slots.
        self.sup.clean();
        // Each says hello; then its state, its grant, and the resends.
        if let Flow::End(e) = self.await_hellos(members.clone(), &mut members, None, k, recorder, "respawning")? {
            return Ok(Flow::End(e));
        }
        let mut buf = Vec::new();
        for &m in &members {
            // A new process knows no incarnation but the first: it is told
            // which of its peers were started again, so that it counts
            // nothing from their earlier processes (it has sent nothing, so
            // it resends nothing).
            for (&peer, &incarnation) in &self.incarnations {
                if peer != m && incarnation > 0 {
                    self.mb.post(Ring::Now, m, k, &Resend { member: peer, incarnation })?;
                }
            }
            buf.clear();
            encode_member_state(state, &self.current, m, &mut buf);
            self.mb.send(m, Kind::Restore, k - 1, &buf)?;
            self.regrant(m, granted)?;
            for &peer in &self.peers {
                if peer != m {
                    let incarnation = self.incarnations[&m];
                    self.mb.post(Ring::Now, peer, k, &Resend { member: m, incarnation })?;
                }
            }
        }
        info!(step = k, members = members.len(), ms = started.elapsed().as_millis() as u64, "respawned and restored");
        for m in &members {
            if let Some(killed) = self.live.killed_at.remove(m) {
                self.live.times.detection.push(detected.saturating_duration_since(killed));
                self.live.times.respawn.push(detected.elapsed());
            }
        }
        Ok(Flow::Go)
    }

    /// Start-up: every member says hello; then each gets its state after step 0.
    fn start_up(&mut self, state: &SystemState, started: Instant) -> Result<Flow, EngineError> {
        let deadline = started + self.opts.startup_timeout;
        let mut waiting: Vec<Member> = self.peers.clone();
        let late = format!("start-up took longer than {:?}", self.opts.startup_timeout);
        while !waiting.is_empty() {
            match self.hello(&waiting, deadline, &late)? {
                Ok(m) => waiting.retain(|&w| w != m),
                // No respawn during start-up: a member that cannot start will not start again.
                Err(Why::Interrupted) => return Ok(Flow::End(Ending::Interrupted)),
                Err(why) => return Ok(Flow::End(Ending::Fault(why.message()))),
            }
        }
        let mut buf = Vec::new();
        for &m in &self.peers {
            buf.clear();
            encode_member_state(state, &self.current, m, &mut buf);
            self.mb.send(m, Kind::Restore, 0, &buf)?;
        }
        Ok(Flow::Go)
    }

    fn drive(&mut self, state: SystemState, recorder: &mut Recorder, started: Instant) -> Result<Driven, EngineError> {
        let mut driven = Driven {
            up: false,
            ending: Ending::Completed,
            startup: Duration::ZERO,
            stepping: Duration::ZERO,
            wakeups: 0,
        };
        if let Flow::End(e) = self.start_up(&state, started)? {
            driven.ending = e;
            return Ok(driven);
        }
        driven.up = true;
        driven.startup = started.elapsed();
        info!(ms = driven.startup.as_millis() as u64, "every member is up");
        recorder.record(&state);
        let switches_before = self.wakeups();
        let clock = Instant::now();
        driven.ending = self.steps(state, recorder)?;
        driven.stepping = clock.elapsed();
        driven.wakeups = self.wakeups().saturating_sub(switches_before);
        Ok(driven)
    }

    /// Steps 1 … steps, each after its boundary; how the run ended.
    fn steps(&mut self, mut state: SystemState, recorder: &mut Recorder) -> Result<Ending, EngineError> {
        let steps = self.current.steps;
        let mut granted = 0;
        self.live.pace = (Instant::now(), 1);
        let placements = self.sup.cpus().map_or(1, |c| c.placements());
        let mut trial = Trial::new(placements, steps, self.opts.rate.is_some());
        for k in 1..=steps {
            // The boundary before step k: control requests, changes due, pause, pace.
            if let Boundary::End(e) = self.boundary(k, granted, &mut state, recorder)? {
                return Ok(e);
            }
            // Checked every step: a busy run never waits long enough to poll.
            if self.interrupted.load(Ordering::Relaxed) {
                return Ok(Ending::Interrupted);
            }
            // Never past a change still to come.
            let cap = self.live.grant_cap().unwrap_or(steps).min(steps);
            if let Some(upto) = self.protocol.next_grant(k, granted, cap) {
                self.grant(upto)?;
                granted = upto;
            }
            self.chaos(k, recorder);
            let tick_at = Instant::now();
            match self.step(k, &mut state, granted, recorder)? {
                Stepped::Done(next) => state = next,
                Stepped::End(e) => return Ok(e),
            }
            recorder.record(&state);
            if let Some(e) = recorder.journal_error() {
                return Ok(Ending::Fault(format!("the record cannot be written: {e}")));
            }
            // A trial is made only of a supervisor's placements on the CPUs.
            if let Some(t) = trial.as_mut()
                && let Some(cpus) = self.sup.cpus()
            {
                match t.stepped(k, tick_at.elapsed()) {
                    Tried::Going => {}
                    Tried::Next(i) => cpus.use_placement(i),
                    Tried::Done(best) => {
                        if best + 1 != t.rates.len() {
                            cpus.use_placement(best);
                        }
                        cpus.keep_placement(best, &t.rates);
                        trial = None;
                    }
                }
            }
            self.live.recorded(k);
            (self.progress)(k);
            debug!(step = k, us = tick_at.elapsed().as_micros() as u64, "step done");
        }
        Ok(Ending::Completed)
    }

    /// Collects every member's done for step k (`state` is after k − 1),
    /// handling the members that die or are late meanwhile.
    fn step(
        &mut self,
        k: u64,
        state: &mut SystemState,
        granted: u64,
        recorder: &mut Recorder,
    ) -> Result<Stepped, EngineError> {
        self.refresh_index();
        let mut next = state.clone();
        let mut waiting: Vec<Member> = self.peers.clone();
        let mut deadline = Instant::now() + self.opts.step_deadline;
        let mut respawns: HashMap<Member, u32> = HashMap::new();
        while !waiting.is_empty() {
            // Only the members of this run that still owe step k count.
            let wanted =
                |m: &Message| m.k == k && matches!(m.kind, Kind::Done | Kind::Failed) && waiting.contains(&m.from);
            let late = || {
                let message = format!(
                    "step {k} missed its deadline of {:?}: no done from {}",
                    self.opts.step_deadline,
                    waiting_list(&waiting)
                );
                (waiting.clone(), message)
            };
            // Every done is counted: only the last one owed wakes the clock.
            self.mb.expect(waiting.len());
            let why = match self.wait_for(Some(k), &wanted, deadline, &late)? {
                Ok(m) if m.kind == Kind::Failed => return self.failed(m.from, k, state),
                Ok(m) => {
                    decode_member_state(&mut next, &self.current, &self.index.1, &m)?;
                    waiting.retain(|&w| w != m.from);
                    continue;
                }
                Err(why) => why,
            };
            match self.handle_fault(why, k, state, granted, &mut respawns, recorder)? {
                Handled::Respawned => {}
                Handled::Dropped => {
                    // The step begun under the old membership is done again without the follower.
                    next = state.clone();
                    waiting = self.peers.clone();
                    self.refresh_index();
                }
                Handled::End(e) => return Ok(Stepped::End(e)),
            }
            // Start-up is not the step's: its deadline starts again.
            deadline = Instant::now() + self.opts.step_deadline;
        }
        Ok(Stepped::Done(next))
    }

    /// A member's step broke down: the report is reproduced from the states
    /// after k−1 with the very same step code.
    fn failed(&self, who: Member, k: u64, state: &SystemState) -> Result<Stepped, EngineError> {
        Ok(Stepped::End(match Sim::from_state(&self.current, state.clone()).step() {
            Err(b) => Ending::Breakdown(b),
            Ok(()) => Ending::Fault(format!(
                "{who} reported a breakdown at step {k} that the same step in process does not reproduce"
            )),
        }))
    }

    /// Voluntary context switches of the run's processes so far, where the
    /// supervisor counts them.
    fn wakeups(&mut self) -> u64 {
        self.sup.cpus().map_or(0, |c| c.wakeups())
    }

    /// Records the hosts the supervisor gave up on; returns their members.
    fn note_lost_hosts(&mut self, k: u64, recorder: &mut Recorder) -> Vec<Member> {
        let mut lost = Vec::new();
        let losses = self.sup.hosts().map(|h| h.lost_hosts()).unwrap_or_default();
        for loss in losses {
            lost.extend(loss.members.iter().copied());
            let members = loss.members.iter().map(Member::to_string).collect();
            recorder
                .push_event(Event { step: k, kind: EventKind::HostLost { host: loss.host, why: loss.why, members } });
        }
        lost
    }

    /// The fault policy, for a member that died or members that are late at step k.
    fn handle_fault(
        &mut self,
        why: Why,
        k: u64,
        state: &mut SystemState,
        granted: u64,
        respawns: &mut HashMap<Member, u32>,
        recorder: &mut Recorder,
    ) -> Result<Handled, EngineError> {
        let lost = self.note_lost_hosts(k, recorder);
        let mut members = match &why {
            Why::Interrupted => return Ok(Handled::End(Ending::Interrupted)),
            Why::Died(e, _) => vec![e.member],
            Why::Late(members, _) => members.clone(),
        };
        // A lost host's followers leave together (each one's end, reported
        // after, then concerns no member).
        if self.opts.on_fault == FaultPolicy::Drop && members.iter().any(|m| lost.contains(m)) {
            for m in lost.into_iter().filter(|m| self.peers.contains(m)) {
                if !members.contains(&m) {
                    members.push(m);
                }
            }
        }
        let most = members.iter().map(|m| *respawns.get(m).unwrap_or(&0)).max().unwrap_or(0);
        if self.opts.on_fault == FaultPolicy::Stop || most >= RESPAWNS_PER_STEP {
            let also = if most > 0 { format!(" (after {most} respawns at this step)") } else { String::new() };
            return Ok(Handled::End(Ending::Fault(format!("{}{also}", why.message()))));
        }
        let followers: Vec<u32> =
            members.iter().filter(|m| matches!(m.role, Role::Twin | Role::Agent)).map(|m| m.id).collect();
        if self.opts.on_fault == FaultPolicy::Drop && followers.len() == members.len() {
            return Ok(match self.drop_followers(&followers, &why.message(), k, state, granted, recorder)? {
                Flow::Go => Handled::Dropped,
                Flow::End(e) => Handled::End(e),
            });
        }
        if self.opts.on_fault == FaultPolicy::Drop {
            warn!(step = k, "{}: the leader and the adversary cannot be dropped; respawned", why.message());
        }
        for m in members {
            *respawns.entry(m).or_insert(0) += 1;
        }
        Ok(match self.respawn(&why, k, state, granted, recorder)? {
            Flow::Go => Handled::Respawned,
            Flow::End(e) => Handled::End(e),
        })
    }
}

/// Steps each placement is timed for, after [`TRIAL_FROM`].
pub const TRIAL_STEPS: u64 = 100;

/// The step from which placements are timed (the first are start-up's).
const TRIAL_FROM: u64 = 20;

/// Timing the supervisor's placements on the CPUs, one after the other, for
/// [`TRIAL_STEPS`] steps each; only the steps themselves are timed (not a
/// pause between them), by their median (a step the machine delayed does
/// not decide), and the results do not depend on the placement.
struct Trial {
    n: usize,
    /// Steps/s of each placement tried so far (1 / its median step).
    rates: Vec<f64>,
    /// The steps of the placement being timed.
    took: Vec<Duration>,
}

/// Where a trial stands after a step.
enum Tried {
    Going,
    /// Time placement i next.
    Next(usize),
    /// Every placement was timed: keep this one.
    Done(usize),
}

impl Trial {
    /// A trial of `n` placements in a run of `steps` steps; none when
    /// there is nothing to choose, the run is too short for it to pay, or
    /// paced (a paced step's time says nothing of the placement).
    fn new(n: usize, steps: u64, paced: bool) -> Option<Self> {
        let needed = TRIAL_FROM + n as u64 * TRIAL_STEPS;
        (n > 1 && !paced && steps >= 4 * needed).then(|| Self { n, rates: Vec::new(), took: Vec::new() })
    }

    fn stepped(&mut self, k: u64, took: Duration) -> Tried {
        if k < TRIAL_FROM {
            return Tried::Going;
        }
        self.took.push(took);
        if (self.took.len() as u64) < TRIAL_STEPS {
            return Tried::Going;
        }
        self.took.sort_unstable();
        let median = self.took[self.took.len() / 2];
        self.rates.push(1.0 / median.as_secs_f64().max(1e-9));
        self.took.clear();
        if self.rates.len() < self.n {
            return Tried::Next(self.rates.len());
        }
        let best = (0..self.n).max_by(|&a, &b| self.rates[a].total_cmp(&self.rates[b])).unwrap_or(0);
        Tried::Done(best)
    }
}

/// What the fault policy did.
enum Handled {
    /// The members were started again and redo the step.
    Respawned,
    /// Their followers left; the step is done again without them.
    Dropped,
    /// The run ends.
    End(Ending),
}
