//! Live control of a running system (DESIGN.md §4): the control server's
//! commands, changes of the model at step boundaries, and chaos mode.
//!
//! Everything here happens at a step boundary k — every step before k is
//! recorded and none from k on is granted — so a command's effect has a step,
//! and the run's record says which. Changes to the model are applied the way
//! [`twinlayer_core::sim::simulate_with`] applies them, which is what makes a
//! run with live commands replay exactly.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use tracing::{info, warn};
use twinlayer_core::detect::alarm_site;
use twinlayer_core::live::{self, Applied, Change, NewFollower};
use twinlayer_core::record::{AlarmsUp, Event, EventKind};
use twinlayer_core::rng::{Rng, stream};
use twinlayer_core::scenario::Scenario;
use twinlayer_core::sim::{Recorder, SystemState};
use twinlayer_ipc::registry::RunInfo;
use twinlayer_wire::control::{Answer, Command, Join, JoinPart, MemberStatus, Refusal, Reply, Status};
use twinlayer_wire::msg::{Kind, Member, Role};
use twinlayer_wire::payload::Reload;
use twinlayer_wire::protocol::Ring;

use crate::clock::{DETECTION_POLL, Drive, Flow, encode_member_state};
use crate::supervisor::{JoinerError, PlaceError, Start, Supervisor};
use crate::{ControlPort, Ending, EngineError, FaultPolicy, FaultTimes};

/// A change accepted, waiting for its step. It is applied again when its
/// step comes, to the scenario then in force (a follower may have been
/// dropped meanwhile), as `replay` applies it.
struct Pending {
    at: u64,
    change: Change,
}

/// A follower whose hand-started processes have announced themselves, not
/// yet all of them.
#[derive(Default)]
struct PartialJoin {
    twin: Option<(u32, JoinPart)>,
    agent: Option<(u32, JoinPart)>,
}

/// The live state of a run between steps.
pub(crate) struct Live {
    control: Option<Box<dyn ControlPort>>,
    info: RunInfo,
    paused: bool,
    pause_at: Option<u64>,
    rate: Option<f64>,
    /// Pacing: step `pace.1` was due at `pace.0`.
    pub(crate) pace: (Instant, u64),
    pending: Vec<Pending>,
    meter: (Instant, u64, f64),
    chaos: Option<(u64, Rng)>,
    pub(crate) killed_at: HashMap<Member, Instant>,
    pub(crate) times: FaultTimes,
    /// Followers part of whose processes announced themselves.
    partial: HashMap<u32, PartialJoin>,
    /// Hand-started members admitted with the next change, by pid.
    external: HashMap<Member, u32>,
    /// When dead nodes were last cleaned.
    cleaned: Instant,
    /// The detectors' alarms up, as the record's events say.
    alarms: AlarmsUp,
}

impl Live {
    pub(crate) fn new(
        control: Option<Box<dyn ControlPort>>,
        info: RunInfo,
        opts: &crate::RunOptions,
        seed: u64,
    ) -> Self {
        // Paused from the start only where a request can resume it.
        let paused = opts.paused && control.is_some();
        if paused {
            info!("paused before step 1 (`--paused`): `ctl resume` or `ctl step N` to go on");
        }
        Self {
            control,
            info,
            paused,
            pause_at: None,
            rate: opts.rate,
            pace: (Instant::now(), 1),
            pending: Vec::new(),
            meter: (Instant::now(), 0, 0.0),
            chaos: opts.chaos.map(|c| (c.every, Rng::new(c.seed.unwrap_or(seed), stream::CHAOS))),
            killed_at: HashMap::new(),
            times: FaultTimes::default(),
            partial: HashMap::new(),
            external: HashMap::new(),
            cleaned: Instant::now(),
            alarms: AlarmsUp::default(),
        }
    }

    /// The last step that may be granted before a pending change takes effect.
    pub(crate) fn grant_cap(&self) -> Option<u64> {
        self.pending.first().map(|p| p.at - 1)
    }

    /// Updates the measured rate with step `k` recorded.
    pub(crate) fn recorded(&mut self, k: u64) {
        let elapsed = self.meter.0.elapsed();
        if elapsed >= Duration::from_secs(1) {
            self.meter = (Instant::now(), k, (k - self.meter.1) as f64 / elapsed.as_secs_f64());
        }
    }

    fn due(&self, k: u64) -> bool {
        self.pending.first().is_some_and(|p| p.at <= k)
    }
}

/// How often the orchestrator removes what dead nodes (killed `ctl` or
/// monitor processes, say) left in the run's services.
const CLEAN_EVERY: Duration = Duration::from_secs(2);

/// How long to sleep between looks while paused.
const PAUSED_POLL: Duration = Duration::from_millis(5);

/// What a step boundary decided.
pub(crate) enum Boundary {
    /// Grant step k.
    Go,
    /// End the run here.
    End(Ending),
}

impl<S: Supervisor> Drive<'_, S> {
    /// Everything that happens at boundary k before step k is granted:
    /// control requests, changes due at k, pause and pacing.
    pub(crate) fn boundary(
        &mut self,
        k: u64,
        granted: u64,
        state: &mut SystemState,
        recorder: &mut Recorder,
    ) -> Result<Boundary, EngineError> {
        // Control clients (ctl, monitors) that were killed hold slots until cleaned.
        if self.live.cleaned.elapsed() >= CLEAN_EVERY {
            self.sup.clean();
            self.live.cleaned = Instant::now();
        }
        loop {
            if let Some(end) = self.settle(k, granted, state, recorder)? {
                return Ok(Boundary::End(end));
            }
            // Paced: sleep until the step is due, answering requests meanwhile.
            match self.pace(k, granted, state, recorder) {
                Paced::Due => return Ok(Boundary::Go),
                Paced::Again => continue,
                Paced::End(e) => return Ok(Boundary::End(e)),
            }
        }
    }

    /// Serves requests and applies the changes due at k until the clock is
    /// not paused; the run's ending, if it is to end here.
    fn settle(
        &mut self,
        k: u64,
        granted: u64,
        state: &mut SystemState,
        recorder: &mut Recorder,
    ) -> Result<Option<Ending>, EngineError> {
        loop {
            if let Some(why) = self.serve(k, granted, state, recorder) {
                return Ok(Some(Ending::StoppedByCtl(why)));
            }
            if !self.live.partial.is_empty() {
                self.prune_joiners();
            }
            if self.live.due(k)
                && let Flow::End(e) = self.apply_changes(k, state, granted, recorder)?
            {
                return Ok(Some(e));
            }
            if self.interrupted.load(std::sync::atomic::Ordering::Relaxed) {
                return Ok(Some(Ending::Interrupted));
            }
            if self.live.pause_at == Some(k) {
                self.live.pause_at = None;
                self.live.paused = true;
                info!(step = k, "paused after `step`");
            }
            if !self.live.paused {
                return Ok(None);
            }
            std::thread::sleep(PAUSED_POLL);
            self.live.pace = (Instant::now(), k);
        }
    }

    /// Waits, answering requests, until step k is due at the rate set.
    fn pace(&mut self, k: u64, granted: u64, state: &SystemState, recorder: &mut Recorder) -> Paced {
        let Some(rate) = self.live.rate else { return Paced::Due };
        let due = self.live.pace.0 + Duration::from_secs_f64(k.saturating_sub(self.live.pace.1) as f64 / rate);
        while let Some(wait) = due.checked_duration_since(Instant::now()) {
            if self.interrupted.load(std::sync::atomic::Ordering::Relaxed) {
                return Paced::End(Ending::Interrupted);
            }
            std::thread::sleep(wait.min(DETECTION_POLL));
            if let Some(why) = self.serve(k, granted, state, recorder) {
                return Paced::End(Ending::StoppedByCtl(why));
            }
            if self.live.paused || self.live.rate != Some(rate) || self.live.due(k) {
                // Paused, re-paced, or a change due at k: from the top.
                return Paced::Again;
            }
            if self.sup.alarm().is_some_and(|a| a.load(std::sync::atomic::Ordering::Relaxed)) {
                break; // a member died: the step's wait handles it now, not when due
            }
        }
        Paced::Due
    }

    /// Answers every control request waiting; the reason, if one was `ctl
    /// stop`. Once it was, the run is stopping: the requests after it are
    /// refused (but `status`), since none would take effect.
    fn serve(&mut self, k: u64, granted: u64, state: &SystemState, recorder: &mut Recorder) -> Option<String> {
        let mut control = self.live.control.take()?;
        let mut stop: Option<String> = None;
        let mut handle = |c: Command| {
            if let Some(why) = &stop
                && c != Command::Status
            {
                return Err(Refusal::Stopping(format!("the run is stopping ({why}): `{c}` would not take effect")));
            }
            if c == Command::Stop {
                stop = Some(format!("stopped by `ctl stop` before step {k}"));
            }
            self.execute(c, k, granted, state, recorder)
        };
        if let Err(e) = control.serve(&mut handle) {
            warn!("control requests could not be read: {e}");
        }
        self.live.control = Some(control);
        stop
    }

    // Long by design: one short arm per control command, read best side by side.
    fn execute(
        &mut self,
        command: Command,
        k: u64,
        granted: u64,
        state: &SystemState,
        recorder: &mut Recorder,
    ) -> Reply {
        let accepted = |step: u64, effect: String| Ok(Answer::Accepted { step, effect, warnings: Vec::new() });
        let note = |recorder: &mut Recorder, c: &Command| {
            recorder.push_event(Event { step: k, kind: EventKind::Command { command: c.to_string() } });
        };
        let reply = match &command {
            Command::Status => return Ok(Answer::Status(Box::new(self.status(k, recorder)))),
            Command::Pause => {
                self.live.paused = true;
                note(recorder, &command);
                accepted(k, format!("paused before step {k}"))
            }
            Command::Resume => {
                self.live.paused = false;
                self.live.pause_at = None;
                note(recorder, &command);
                accepted(k, format!("resumed at step {k}"))
            }
            Command::Step { steps } => {
                if *steps == 0 {
                    return Err(Refusal::OutOfRange("`step 0` does nothing: give a number of steps ≥ 1".into()));
                }
                let until = k.saturating_add(*steps).min(self.current.steps + 1);
                self.live.paused = false;
                self.live.pause_at = Some(until);
                note(recorder, &command);
                accepted(k, format!("steps {k}..{} then pause", until - 1))
            }
            Command::Rate { hz } => {
                if let Some(hz) = hz
                    && !(hz.is_finite() && *hz >= 0.001 && *hz <= 1e9)
                {
                    return Err(Refusal::OutOfRange(format!(
                        "`{hz}` is not a rate: give steps per second from 0.001 to 1e9, or `max`"
                    )));
                }
                self.live.rate = *hz;
                self.live.pace = (Instant::now(), k);
                note(recorder, &command);
                accepted(k, hz.map_or("as fast as it goes".to_owned(), |hz| format!("{hz} steps/s")))
            }
            Command::Stop => {
                note(recorder, &command);
                let dropped = self.abandon_pending(k, recorder);
                let also = match dropped.as_slice() {
                    [] => String::new(),
                    changes => {
                        format!("; accepted before it, these changes will not take effect: {}", changes.join("; "))
                    }
                };
                accepted(k, format!("the run ends here; the record so far is written{also}"))
            }
            Command::Kill { member } => {
                let m = member.parse::<Member>().map_err(|e| Refusal::BadMember(e.to_string()))?;
                self.kill(m, "ctl", k, recorder)?;
                accepted(k, format!("{m} killed (SIGKILL); the fault policy handles it"))
            }
            Command::Change(change) => return self.accept(change.clone(), k, granted, state),
            Command::Join(join) => return self.join(join, k, granted, state),
            Command::Place { follower, host } => {
                self.place(*follower, host)?;
                note(recorder, &command);
                accepted(k, format!("follower {follower} will run on host {host}"))
            }
        };
        if reply.is_ok() {
            info!(step = k, "ctl {command}");
        }
        reply
    }

    /// Follower `follower`, which is to join, will run on host `host`.
    fn place(&mut self, follower: u32, host: &str) -> Result<(), Refusal> {
        if self.current.topology.ids().contains(&follower) {
            return Err(Refusal::NoHost(format!("follower {follower} runs already: place it before it joins")));
        }
        let refused = |e: PlaceError| Refusal::NoHost(e.to_string());
        let hosts = self.sup.hosts().ok_or_else(|| refused(PlaceError::NoHosts { host: host.to_owned() }))?;
        for m in [Member::twin(follower), Member::agent(follower)] {
            hosts.place(m, host).map_err(refused)?;
        }
        Ok(())
    }

    /// `change` applied to `base` at `at`, within the room this run was sized for.
    fn validate(&self, change: &Change, base: &Scenario, at: u64) -> Result<Applied, Refusal> {
        let applied = change.apply(base, at).map_err(|e| Refusal::Change(e.0))?;
        if let Change::AddFollower(n) = change {
            let room = self.initial_followers + crate::JOIN_ROOM;
            if applied.scenario.len() > room {
                return Err(Refusal::NoRoom(format!(
                    "this run was sized for up to {room} followers ({} + {} joiners)",
                    self.initial_followers,
                    crate::JOIN_ROOM
                )));
            }
            if crate::payload_needed(&applied.scenario) > self.sizing.max_len {
                return Err(Refusal::NoRoom(format!(
                    "follower {} hears more followers than this run's messages were sized for",
                    n.id
                )));
            }
        }
        Ok(applied)
    }

    /// The scenario as it will be once the changes accepted so far are in.
    fn planned(&self) -> Scenario {
        let mut s = self.current.clone();
        for p in &self.live.pending {
            if let Ok(a) = self.validate(&p.change, &s, p.at) {
                s = a.scenario;
            }
        }
        s
    }

    /// Accepts `change` for the first step not granted yet (with W = 1, k
    /// itself), if it applies there after the changes accepted before it
    /// and its rehearsal from `state` (after k − 1) does not break down.
    fn accept(&mut self, change: Change, k: u64, granted: u64, state: &SystemState) -> Reply {
        let at = k.max(granted + 1);
        let applied = self.validate(&change, &self.planned(), at)?;
        let pending: Vec<(u64, Change)> = self.live.pending.iter().map(|p| (p.at, p.change.clone())).collect();
        live::rehearse(&self.current, state, &pending, at, &change).map_err(|e| Refusal::Change(e.0))?;
        info!(step = at, "accepted `{change}`: {}", applied.effect);
        self.live.pending.push(Pending { at, change });
        Ok(Answer::Accepted { step: at, effect: applied.effect, warnings: applied.warnings })
    }

    /// A hand-started process announces itself: its transport is made ready,
    /// and once its follower's processes are all there the follower is
    /// accepted as a change, to be admitted at the next boundary.
    fn join(&mut self, join: &Join, k: u64, granted: u64, state: &SystemState) -> Reply {
        let m = join.member.parse::<Member>().map_err(|e| Refusal::BadMember(e.to_string()))?;
        let id = m.id;
        let joiners = self.sup.joiners().ok_or(JoinerError::Unsupported);
        joiners.and_then(|j| j.joiner_alive(m, join.pid)).map_err(|e| Refusal::Join(e.to_string()))?;
        if self.planned().topology.index_of(id).is_some() {
            return Err(Refusal::Join(format!("follower {id} is in the run already")));
        }
        let slot = match (&join.part, m.role) {
            (JoinPart::Twin { .. }, Role::Twin) if self.current.twin_layer => Role::Twin,
            (JoinPart::Twin { .. }, Role::Twin) => {
                return Err(Refusal::Join("this run has no twin layer: only an agent joins".into()));
            }
            (JoinPart::Agent { .. }, Role::Agent) => Role::Agent,
            _ => return Err(Refusal::Join(format!("{m} cannot join as it announced itself"))),
        };
        let partial = self.live.partial.entry(id).or_default();
        let place = if slot == Role::Twin { &mut partial.twin } else { &mut partial.agent };
        if let Some((pid, _)) = place
            && self.sup.joiners().is_some_and(|j| j.joiner_alive(m, *pid).is_ok())
        {
            return Err(Refusal::Join(format!("{m} has announced itself already (pid {pid})")));
        }
        *place = Some((join.pid, join.part.clone()));
        self.sup.prepare(&[m]).map_err(|e| Refusal::NoRoom(e.to_string()))?;
        info!(step = k, member = %m, pid = join.pid, "a hand-started process announced itself");
        let partial = &self.live.partial[&id];
        let (twin, agent) = (partial.twin.clone(), partial.agent.clone());
        let waiting = |what: &str, how: &str| {
            Ok(Answer::Accepted {
                step: k,
                effect: format!(
                    "waiting for {what}-{id}: start it with `twinlayer {what} --run … --join --id {id} {how} …`"
                ),
                warnings: Vec::new(),
            })
        };
        let Some((agent_pid, JoinPart::Agent { plant, y0, hears, pinned, python_plant })) = agent else {
            return waiting("agent", "--plant");
        };
        let (twin, twin_y0, hears, pinned, twin_pid) = match twin {
            Some((pid, JoinPart::Twin { model, hears, pinned, y0 })) => (Some(model), y0, hears, pinned, Some(pid)),
            _ if self.current.twin_layer => return waiting("twin", "--model"),
            _ => (None, 0.0, hears, pinned, None),
        };
        self.live.partial.remove(&id);
        let change = Change::AddFollower(NewFollower { id, plant, twin, hears, pinned, y0, twin_y0 });
        match self.accept(change, k, granted, state) {
            Ok(reply) => {
                if let (Some(spec), Some(joiners)) = (python_plant, self.sup.joiners()) {
                    joiners.python_plant(id, spec);
                }
                self.live.external.insert(Member::agent(id), agent_pid);
                if let Some(pid) = twin_pid {
                    self.live.external.insert(Member::twin(id), pid);
                }
                Ok(reply)
            }
            Err(why) => {
                // The waiting partner learns of it too: it is told to stop.
                for member in [Member::twin(id), Member::agent(id)] {
                    let _ = self.mb.send(member, Kind::Stop, k, &[]);
                }
                Err(why)
            }
        }
    }

    /// Forgets announced joiners whose processes died before admission.
    fn prune_joiners(&mut self) {
        // A supervisor without joiners announced none.
        let Some(joiners) = self.sup.joiners() else { return };
        self.live.partial.retain(|id, p| {
            let dead = [(&p.twin, Member::twin(*id)), (&p.agent, Member::agent(*id))]
                .into_iter()
                .any(|(part, m)| part.as_ref().is_some_and(|(pid, _)| joiners.joiner_alive(m, *pid).is_err()));
            if dead {
                warn!(follower = id, "a hand-started process of this follower exited before it was admitted");
            }
            !dead
        });
    }

    /// Kills `m`; its death is then found and handled like any other.
    pub(crate) fn kill(&mut self, m: Member, by: &str, k: u64, recorder: &mut Recorder) -> Result<(), Refusal> {
        if !self.peers.contains(&m) {
            let names: Vec<String> = self.peers.iter().map(|m| m.to_string()).collect();
            return Err(Refusal::NoSuchMember { member: m.to_string(), members: names.join(", ") });
        }
        let pid = self.sup.pid(m).unwrap_or(0);
        self.sup.kill(m).map_err(|e| Refusal::CannotKill { member: m.to_string(), pid, why: crate::chain(&e) })?;
        self.live.killed_at.insert(m, Instant::now());
        warn!(step = k, member = %m, pid, by, "killed");
        recorder.push_event(Event { step: k, kind: EventKind::Killed { member: m.to_string(), by: by.to_owned() } });
        Ok(())
    }

    /// Chaos mode: every EVERY steps, a member drawn from the seed is killed
    /// right after its step is granted, so it dies mid-step.
    pub(crate) fn chaos(&mut self, k: u64, recorder: &mut Recorder) {
        let Some((every, rng)) = &mut self.live.chaos else { return };
        if k % *every != 0 {
            return;
        }
        let m = self.peers[rng.uniform_int(0, self.peers.len() as u64 - 1) as usize];
        if let Err(e) = self.kill(m, "chaos", k, recorder) {
            warn!(step = k, "chaos: {e}");
        }
    }

    /// Applies the changes due at k: the new scenario becomes the run's (a new
    /// epoch) and every member moves to it at k.
    fn apply_changes(
        &mut self,
        k: u64,
        state: &mut SystemState,
        granted: u64,
        recorder: &mut Recorder,
    ) -> Result<Flow, EngineError> {
        let old = self.current.clone();
        let mut adopted = false;
        while self.live.due(k) {
            let p = self.live.pending.remove(0);
            debug_assert_eq!(p.at, k, "changes take effect at the first step not granted");
            match self.validate(&p.change, &self.current, k) {
                Ok(applied) => {
                    self.adopt(k, p.change, applied, recorder);
                    adopted = true;
                }
                // Something since its acceptance (a drop) made it impossible.
                Err(why) => {
                    self.not_applied(&p, &format!("refused at k = {k}: {why}"), k, recorder);
                }
            }
        }
        if !adopted {
            return Ok(Flow::Go);
        }
        self.reconfigure(&old, k, state, granted, recorder)
    }

    /// Records that the accepted change `p` does not take effect, and why;
    /// a joiner's hand-started processes waiting for it are told to stop.
    fn not_applied(&mut self, p: &Pending, why: &str, k: u64, recorder: &mut Recorder) {
        warn!(step = k, "`{}` accepted for k = {}, not applied: {why}", p.change, p.at);
        let command = format!("{} (accepted for k = {}, then {why})", p.change, p.at);
        recorder.push_event(Event { step: k, kind: EventKind::Command { command } });
        if let Change::AddFollower(n) = &p.change {
            for m in [Member::twin(n.id), Member::agent(n.id)] {
                if self.live.external.remove(&m).is_some() {
                    let _ = self.mb.send(m, Kind::Stop, k, &[]);
                }
            }
        }
    }

    /// `ctl stop` at boundary k: the changes accepted for k or later will
    /// not take effect; each is recorded so. Returns them, as `k = N: change`.
    fn abandon_pending(&mut self, k: u64, recorder: &mut Recorder) -> Vec<String> {
        let pending = std::mem::take(&mut self.live.pending);
        let why = format!("not applied: the run stopped before step {k} (`ctl stop`)");
        pending
            .iter()
            .map(|p| {
                self.not_applied(p, &why, k, recorder);
                format!("k = {}: {}", p.at, p.change)
            })
            .collect()
    }

    /// Makes an applied change the run's scenario, and records it at k.
    fn adopt(&mut self, k: u64, change: Change, applied: Applied, recorder: &mut Recorder) {
        for w in &applied.warnings {
            warn!(step = k, "{change}: {w}");
        }
        self.current = applied.scenario;
        recorder.push_event(Event {
            step: k,
            kind: EventKind::Changed { change, effect: applied.effect, warnings: applied.warnings },
        });
    }

    /// The `drop` fault policy: followers `ids` leave at k, where step k was
    /// begun and is now redone without them.
    pub(crate) fn drop_followers(
        &mut self,
        ids: &[u32],
        cause: &str,
        k: u64,
        state: &mut SystemState,
        granted: u64,
        recorder: &mut Recorder,
    ) -> Result<Flow, EngineError> {
        let old = self.current.clone();
        let mut ids = ids.to_vec();
        ids.sort_unstable();
        ids.dedup();
        // Every drop checked before any is adopted: all of them, or none.
        let mut scratch = self.current.clone();
        let mut drops = Vec::with_capacity(ids.len());
        for id in ids {
            let change = Change::DropFollower { follower: id };
            match change.apply(&scratch, k) {
                Ok(applied) => {
                    scratch = applied.scenario.clone();
                    drops.push((id, change, applied));
                }
                Err(why) => return Ok(Flow::End(Ending::Fault(format!("{cause}; it cannot be dropped: {}", why.0)))),
            }
        }
        for (id, change, applied) in drops {
            warn!(step = k, follower = id, "{cause}: dropped ({})", applied.effect);
            self.adopt(k, change, applied, recorder);
        }
        self.reconfigure(&old, k, state, granted, recorder)
    }

    /// Moves the running system from `old` to the scenario now current, at
    /// boundary k (`state` is after k − 1): a new epoch; members that leave
    /// are stopped, members that join are started, and every member that
    /// stays loads the new scenario; then each is handed its state after
    /// k − 1 and granted again. Messages of the old epoch are dropped by
    /// everyone, so a step begun under it (a fault mid-step) is simply redone.
    pub(crate) fn reconfigure(
        &mut self,
        old: &Scenario,
        k: u64,
        state: &mut SystemState,
        granted: u64,
        recorder: &mut Recorder,
    ) -> Result<Flow, EngineError> {
        let started = Instant::now();
        // The mailbox holds the epoch: everything the orchestrator sends from here carries it.
        let epoch = self.mb.epoch() + 1;
        self.sup.publish(epoch, &self.current)?;
        self.mb.set_epoch(epoch);

        let now: Vec<Member> = crate::members(&self.current)[1..].to_vec();
        let joining: Vec<Member> = now.iter().copied().filter(|m| !self.peers.contains(m)).collect();
        let leaving: Vec<Member> = self.peers.iter().copied().filter(|m| !now.contains(m)).collect();
        if SystemState::needs_rebase(old, &self.current) {
            *state = state.rebase(old, &self.current).map_err(EngineError::Rebase)?;
        }
        // The attacks the record announces may change without the state's layout.
        recorder.rebase(&self.current);
        // Those that leave: stopped and forgotten, so their exit is no fault.
        for &m in &leaving {
            let _ = self.mb.send(m, Kind::Stop, k, &[]);
            self.incarnations.remove(&m);
        }
        self.sup.reap(&leaving, Duration::from_millis(500));
        // Those that stay load the new scenario; those that join start.
        for &m in &self.peers {
            if !leaving.contains(&m) {
                self.mb.post(Ring::Now, m, k, &Reload { epoch })?;
            }
        }
        self.sup.prepare(&joining)?;
        for &m in &joining {
            match self.live.external.remove(&m) {
                // Started by hand and waiting: admitted like the others reload.
                Some(pid) if self.sup.joiners().is_some_and(|j| j.adopt(m, pid).is_ok()) => {
                    self.mb.post(Ring::Now, m, k, &Reload { epoch })?;
                }
                _ => self.sup.start(m, Start { incarnation: 0, epoch, window: self.opts.window })?,
            }
            self.incarnations.insert(m, 0);
            self.joined += 1;
        }
        self.peers = now;
        let mut restarted = Vec::new();
        // Under the drop policy, a host lost meanwhile (as a publish to it
        // finds) takes its followers along, rather than their members starting here.
        let mut lost = Vec::new();
        let drop_lost = (self.opts.on_fault == FaultPolicy::Drop).then_some(&mut lost);
        if let Flow::End(e) =
            self.await_hellos(self.peers.clone(), &mut restarted, drop_lost, k, recorder, "changing the scenario")?
        {
            return Ok(Flow::End(e));
        }
        // They leave at k too, in a second change of epoch (the others, told
        // to reload again, are restored and granted by that one).
        if !lost.is_empty() {
            let ids: Vec<u32> = lost.iter().map(|m| m.id).collect();
            let names: Vec<String> = lost.iter().map(Member::to_string).collect();
            let cause = format!("{} ended with its host", names.join(", "));
            return self.drop_followers(&ids, &cause, k, state, granted, recorder);
        }
        let mut buf = Vec::new();
        for m in self.peers.clone() {
            buf.clear();
            encode_member_state(state, &self.current, m, &mut buf);
            self.mb.send(m, Kind::Restore, k - 1, &buf)?;
            if granted >= k {
                self.regrant(m, granted)?;
            }
        }
        info!(
            step = k,
            epoch,
            joined = joining.len(),
            left = leaving.len(),
            ms = started.elapsed().as_secs_f64() * 1e3,
            "scenario changed"
        );
        Ok(Flow::Go)
    }

    fn status(&mut self, k: u64, recorder: &Recorder) -> Status {
        let members = self
            .peers
            .iter()
            .map(|&m| MemberStatus {
                member: m.to_string(),
                pid: self.sup.pid(m).unwrap_or(0),
                incarnation: self.incarnations.get(&m).copied().unwrap_or(0),
                // Status is served at boundary k: every member has reported k − 1.
                last_step: k - 1,
                host: self.sup.hosts().and_then(|h| h.host(m)),
            })
            .collect();
        let events = recorder.events();
        self.live.alarms.follow(events);
        Status {
            run: self.live.info.run.clone(),
            folder: self.live.info.folder.clone(),
            scenario: self.live.info.scenario.clone(),
            pid: self.live.info.pid,
            step: k - 1,
            steps: self.current.steps,
            paused: self.live.paused,
            rate: self.live.rate,
            measured_rate: if self.live.paused { 0.0 } else { self.live.meter.2 },
            window: self.opts.window,
            epoch: self.mb.epoch(),
            members,
            attacks: live::attacks_at(&self.current, k),
            pending: self.live.pending.iter().map(|p| format!("k = {}: {}", p.at, p.change)).collect(),
            events: events[events.len().saturating_sub(8)..].iter().map(describe_event).collect(),
            errors: recent_errors(recorder.rows(), STATUS_ERRORS),
            alarms: self.live.alarms.up().iter().map(ToString::to_string).collect(),
        }
    }
}

/// How many steps of errors `status` carries.
const STATUS_ERRORS: usize = 300;

/// Per step of the last `steps`: the largest |ẽ| and |e| over the followers.
fn recent_errors(rows: &[twinlayer_core::record::Row], steps: usize) -> Vec<(u64, f64, f64)> {
    let mut out: Vec<(u64, f64, f64)> = Vec::with_capacity(steps);
    for r in rows.iter().rev() {
        // NaN where there is no twin layer: nothing to draw.
        let (et, e) = (r.et().map_or(f64::NAN, f64::abs), r.e().abs());
        if let Some(last) = out.last_mut().filter(|l| l.0 == r.k) {
            last.1 = if et.is_nan() { last.1 } else { last.1.max(et) };
            last.2 = last.2.max(e);
        } else if out.len() == steps {
            break;
        } else {
            out.push((r.k, et, e));
        }
    }
    out.reverse();
    out
}

/// One event in a line, for `status`.
fn describe_event(e: &Event) -> String {
    let what = match &e.kind {
        EventKind::DosStart => "DoS started".to_owned(),
        EventKind::DosStop => "DoS stopped".to_owned(),
        EventKind::AttackStart { attack } => format!("{attack} started"),
        EventKind::AttackStop { attack } => format!("{attack} stopped"),
        EventKind::Alarm { statistic, layer, follower, link, value, threshold } => {
            format!("alarm: {} at {value:.3} > {threshold}", alarm_site(*statistic, *layer, *follower, *link))
        }
        EventKind::AlarmCleared { statistic, layer, follower, link } => {
            format!("alarm cleared: {}", alarm_site(*statistic, *layer, *follower, *link))
        }
        EventKind::AssumptionViolated { assumption, follower, message, .. } => {
            format!("Assumption {assumption}, follower {follower}: {message}")
        }
        EventKind::AssumptionRestored { assumption, follower, .. } => {
            format!("Assumption {assumption} holds again for follower {follower}")
        }
        EventKind::Breakdown(b) => format!("breakdown: {b}"),
        EventKind::Changed { effect, .. } => effect.clone(),
        EventKind::Command { command } => format!("ctl {command}"),
        EventKind::Killed { member, by } => format!("{member} killed by {by}"),
        EventKind::Respawned { member, incarnation, cause } => {
            format!("{member} respawned (incarnation {incarnation}): {cause}")
        }
        EventKind::HostLost { host, why, members } => {
            format!("host {host} lost ({why}): {} start on the orchestrator's host", members.join(", "))
        }
    };
    format!("{}: {what}", e.step)
}

/// What pacing decided.
enum Paced {
    /// The step is due.
    Due,
    /// Something changed while waiting: the boundary starts over.
    Again,
    /// The run ends.
    End(Ending),
}
