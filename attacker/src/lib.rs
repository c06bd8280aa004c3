//! The adversary process, a man in the middle (DESIGN.md §2): twin-layer
//! messages and actuator commands pass through it. With no attack it
//! forwards unchanged; under DoS it drops what it cuts and says so in the
//! delivery's mask; it falsifies, delays, replays or loses what the attacks
//! on links say (`twinlayer_core::tamper`, DESIGN.md §10); it turns agent
//! i's command u into ū = (1 + θ_i(k))·u + χ_i(k).

use twinlayer_core::attacker::AttackerState;
use twinlayer_core::scenario::Scenario;
use twinlayer_core::topology::Topology;
use twinlayer_wire::mailbox::Mailbox;
use twinlayer_wire::msg::{Member, Role};
use twinlayer_wire::payload::Wire as _;
use twinlayer_wire::payload::{
    Actuation, AgentOutput, Command, Delivery, LeaderOutput, Measurement, Payload, Readings, Reference, TwinOutput,
};
use twinlayer_wire::protocol::{Flow, Grants, Protocol};
use twinlayer_wire::role::{self, RoleError, RoleResult};
use twinlayer_wire::transport::{Endpoint, SendError};

/// Runs the adversary until stopped.
pub fn run<E: Endpoint>(
    scenario: &Scenario,
    protocol: &Protocol,
    mb: &mut Mailbox<E>,
    go_on: &mut dyn FnMut() -> bool,
) -> RoleResult {
    let topo = &scenario.topology;
    let n = topo.len();
    let mut grants = Grants::new(protocol, Role::Attacker);
    role::until_stopped(|| {
        let mut state: AttackerState = role::restore(mb, go_on)?;
        let (mut outputs, mut delivery, mut buf) = (vec![0.0; n], Delivery::default(), Vec::new());
        let (mut got, mut measured) = (vec![false; n], vec![0.0; n]);
        // Pipelined: the step whose commands are still to be answered, with
        // its χ and its done (the twin layer's next step is taken first).
        let mut open = Open::new(n);
        loop {
            let k = state.k + 1;
            // Never wait for a grant with commands unanswered: the grant may
            // wait on their step's dones.
            if grants.needs(k) {
                open.answer(scenario, protocol, mb, &mut got, go_on)?;
            }
            role::granted(mb, &mut grants, k, go_on)?;
            // What comes for the open step meanwhile is kept.
            let since = open.k.unwrap_or(k);
            if scenario.attack.advance(&mut state, k, &scenario.limits).is_err() {
                open.answer(scenario, protocol, mb, &mut got, go_on)?;
                return role::failed(mb, k, go_on);
            }
            let (_, LeaderOutput { y0 }) = role::receive_since(mb, Some(Member::LEADER), k, since, go_on)?;
            // With the twin layer, the TL links run twin → twin; without it,
            // the single-layer baseline's links run agent → agent.
            if protocol.twin_layer() {
                from_each(mb, topo, Member::twin, k, since, &mut got, go_on, |_, i, o: TwinOutput| {
                    outputs[i] = o.yt;
                    Ok(())
                })?;
            } else {
                from_each(mb, topo, Member::agent, k, since, &mut got, go_on, |_, i, o: AgentOutput| {
                    outputs[i] = o.y;
                    Ok(())
                })?;
            }
            let cuts = scenario.attack.cuts(k);
            let networked = protocol.networked();
            for (i, &id) in topo.ids().iter().enumerate() {
                let (tape, limits) = (&mut state.tape, &scenario.limits);
                if scenario
                    .attack
                    .deliver(&cuts, topo, i, |j| outputs[j], y0, tape, &mut delivery.links, limits)
                    .is_err()
                {
                    open.answer(scenario, protocol, mb, &mut got, go_on)?;
                    return role::failed(mb, k, go_on);
                }
                role::send(mb, protocol, Flow::Delivery, Member { role: networked, id }, k, &delivery)?;
            }
            if protocol.pipelined() {
                // The step before's actuations, then its done: a done of the
                // adversary's says it owes nothing more of its step.
                open.answer(scenario, protocol, mb, &mut got, go_on)?;
                open.open(k, &state);
                continue;
            }
            // Done once the tape holds step k's values, before the commands
            // (the protocol's order: the last done of a step is an agent's).
            role::done(mb, protocol, k, &state, &mut buf)?;
            if protocol.readings_through_adversary()
                && !pass_readings(scenario, protocol, mb, k, &mut measured, &mut got, go_on)?
            {
                return role::failed(mb, k, go_on);
            }
            actuate(scenario, protocol, mb, k, &state.chi, &mut got, go_on)?;
        }
    })
}

/// A step whose actuator commands the pipelined adversary has still to
/// answer, and whose done it owes.
struct Open {
    /// The step, if one is open.
    k: Option<u64>,
    /// χ_i of that step per follower index: the state has moved on.
    chi: Vec<f64>,
    /// The state after that step, encoded.
    done: Vec<f64>,
}

impl Open {
    fn new(followers: usize) -> Self {
        Self { k: None, chi: Vec::with_capacity(followers), done: Vec::new() }
    }

    /// Opens step `k`, the state being `state` after it.
    fn open(&mut self, k: u64, state: &AttackerState) {
        self.k = Some(k);
        self.chi.clone_from(&state.chi);
        self.done.clear();
        state.encode(&mut self.done);
    }

    /// Answers the open step's commands, if one is open, then sends its
    /// done; then nothing is open.
    fn answer<E: Endpoint>(
        &mut self,
        scenario: &Scenario,
        protocol: &Protocol,
        mb: &mut Mailbox<E>,
        got: &mut [bool],
        go_on: &mut dyn FnMut() -> bool,
    ) -> Result<(), RoleError> {
        let Some(k) = self.k.take() else { return Ok(()) };
        actuate(scenario, protocol, mb, k, &self.chi, got, go_on)?;
        Ok(role::done_encoded(mb, protocol, k, &self.done)?)
    }
}

/// Answers each command of step `k` with its actuation, attacked with
/// `chi` (χ_i(k) per follower index), as it comes.
fn actuate<E: Endpoint>(
    scenario: &Scenario,
    protocol: &Protocol,
    mb: &mut Mailbox<E>,
    k: u64,
    chi: &[f64],
    got: &mut [bool],
    go_on: &mut dyn FnMut() -> bool,
) -> Result<(), RoleError> {
    let topo = &scenario.topology;
    from_each(mb, topo, Member::agent, k, k, got, go_on, |mb, i, c: Command| {
        let actuation = Actuation { ubar: scenario.attack.ubar(i, k, c.u, chi[i]) };
        role::send(mb, protocol, Flow::Actuation, Member::agent(topo.ids()[i]), k, &actuation)
    })
}

/// Passes each agent what its controller reads at step k (DESIGN.md §10):
/// its measurement y(k), sent the step before, as the sensor attack makes it,
/// and its twin's reference as the reference attacks let it through (with
/// the twin layer). False when an attacked value breaks down.
fn pass_readings<E: Endpoint>(
    scenario: &Scenario,
    protocol: &Protocol,
    mb: &mut Mailbox<E>,
    k: u64,
    measured: &mut [f64],
    got: &mut [bool],
    go_on: &mut dyn FnMut() -> bool,
) -> Result<bool, RoleError> {
    let (topo, cpl, limits) = (&scenario.topology, &scenario.attack.cpl, &scenario.limits);
    from_each(mb, topo, Member::agent, k, k, got, go_on, |_, i, m: Measurement| {
        measured[i] = m.y;
        Ok(())
    })?;
    let mut sound = true;
    let mut pass = |mb: &mut Mailbox<E>, i: usize, reference: Option<(f64, f64)>| {
        let id = topo.ids()[i];
        let read = cpl.measure(id, k, measured[i], limits).and_then(|y| {
            let reference = reference.map(|r| cpl.reference(id, k, r, limits)).transpose()?;
            Ok((y, reference))
        });
        let Ok((y, reference)) = read else {
            sound = false;
            return Ok(());
        };
        let readings = match reference {
            Some(Some((yt_next, yt))) => Readings { reference: true, yt_next, yt, y },
            Some(None) | None => Readings { reference: false, yt_next: 0.0, yt: 0.0, y },
        };
        role::send(mb, protocol, Flow::Readings, Member::agent(id), k, &readings)
    };
    if protocol.twin_layer() {
        from_each(mb, topo, Member::twin, k, k, got, go_on, |mb, i, r: Reference| {
            pass(mb, i, Some((r.yt_next, r.yt)))
        })?;
    } else {
        for i in 0..topo.len() {
            pass(mb, i, None)?;
        }
    }
    Ok(sound)
}

/// Receives the `P` of step `k` from every follower's `member(id)` once, in
/// whatever order they come, and hands each to `take` with its index;
/// what comes for steps from `since` on is kept. Duplicates, and senders
/// that are not followers of this run, are skipped.
#[allow(clippy::too_many_arguments)]
fn from_each<P: Payload, E: Endpoint>(
    mb: &mut Mailbox<E>,
    topo: &Topology,
    member: fn(u32) -> Member,
    k: u64,
    since: u64,
    got: &mut [bool],
    go_on: &mut dyn FnMut() -> bool,
    mut take: impl FnMut(&mut Mailbox<E>, usize, P) -> Result<(), SendError>,
) -> Result<(), RoleError> {
    got.fill(false);
    let mut missing = got.len();
    while missing > 0 {
        // What is counted (the commands) wakes it only once all are in.
        mb.expect(missing);
        let (from, value) = role::receive_since::<P, E>(mb, None, k, since, go_on)?;
        let Some(i) = topo.index_of(from.id).filter(|&i| from == member(topo.ids()[i]) && !got[i]) else {
            continue;
        };
        take(mb, i, value)?;
        got[i] = true;
        missing -= 1;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::time::{Duration, Instant};

    use twinlayer_core::scenario::{self, Overrides};
    use twinlayer_wire::mem::{MemBus, MemEndpoint};
    use twinlayer_wire::msg::Kind;
    use twinlayer_wire::protocol::Ring;

    use super::*;

    /// A mailbox of `me` on `bus`.
    fn mailbox(bus: &MemBus, me: Member) -> Mailbox<MemEndpoint> {
        Mailbox::new(bus.endpoint(me, 0), Duration::from_millis(20))
    }

    /// Waits for the `P` of step `k` from the adversary; gives up (and the
    /// test fails) after 10 s, which only a wrong order takes.
    fn from_adversary<P: Payload>(mb: &mut Mailbox<MemEndpoint>, k: u64) -> P {
        let until = Instant::now() + Duration::from_secs(10);
        role::receive::<P, _>(mb, Some(Member::ATTACKER), k, &mut || Instant::now() < until)
            .unwrap_or_else(|e| panic!("{:?} of step {k} to {}: {e}", P::KIND, mb.endpoint().me()))
            .1
    }

    /// Guards the adversary's pipeline (twinlayer_wire::protocol): with a
    /// window it delivers the twin layer's step 2 before any agent has sent
    /// its command of step 1, answers step 1's commands with χ(1) however
    /// far its state has moved, and sends its done of step 1 only after.
    #[test]
    fn the_twin_layer_runs_a_step_ahead_of_the_actuations() {
        let e = scenario::embedded("paper").expect("the paper's scenario");
        let s = scenario::load("paper", e.text, &Overrides::default()).expect("it loads");
        let protocol = Protocol::of(8, &s).expect("a window of 8");
        assert!(protocol.pipelined());
        let ids = s.topology.ids().to_vec();
        let bus = MemBus::new();
        let mut members = vec![Member::ORCHESTRATOR, Member::LEADER, Member::ATTACKER];
        members.extend(ids.iter().flat_map(|&id| [Member::twin(id), Member::agent(id)]));
        bus.register(&members);
        // Every inbox before the adversary starts: what is sent to an inbox
        // not opened yet is lost.
        let mut clock = mailbox(&bus, Member::ORCHESTRATOR);
        let (mut leader, mut twins, mut agents) = (
            mailbox(&bus, Member::LEADER),
            ids.iter().map(|&id| mailbox(&bus, Member::twin(id))).collect::<Vec<_>>(),
            ids.iter().map(|&id| mailbox(&bus, Member::agent(id))).collect::<Vec<_>>(),
        );
        let adversary = {
            let (s, mut mb) = (s.clone(), mailbox(&bus, Member::ATTACKER));
            std::thread::spawn(move || run(&s, &protocol, &mut mb, &mut || true))
        };
        let until = Instant::now() + Duration::from_secs(10);
        let mut in_time = || Instant::now() < until;
        clock.wait_any_step(Kind::Hello, Some(Member::ATTACKER), &mut in_time).expect("its hello");
        let start = s.attack.at(0, &s.limits).expect("the state at step 0");
        let mut buf = Vec::new();
        start.encode(&mut buf);
        clock.send(Member::ATTACKER, Kind::Restore, 0, &buf).unwrap();
        clock.send(Member::ATTACKER, Kind::Tick, 8, &[]).unwrap();
        let ring = Ring::Now;
        for k in 1..=2 {
            leader.post(ring, Member::ATTACKER, k, &LeaderOutput { y0: 0.5 * k as f64 }).unwrap();
            for (i, t) in twins.iter_mut().enumerate() {
                t.post(ring, Member::ATTACKER, k, &TwinOutput { yt: (i + 1) as f64 * 0.1 * k as f64 }).unwrap();
            }
            for t in &mut twins {
                from_adversary::<Delivery>(t, k);
            }
        }
        // Step 2 delivered, no command of step 1 sent: step 1 is still open.
        let want = s.attack.at(1, &s.limits).expect("the state at step 1");
        for (i, a) in agents.iter_mut().enumerate() {
            a.post(ring, Member::ATTACKER, 1, &Command { u: 1.0 + i as f64 }).unwrap();
        }
        for (i, a) in agents.iter_mut().enumerate() {
            let got = from_adversary::<Actuation>(a, 1).ubar;
            assert_eq!(got.to_bits(), s.attack.ubar(i, 1, 1.0 + i as f64, want.chi[i]).to_bits(), "agent {i}");
        }
        let done = clock.wait(Kind::Done, Some(Member::ATTACKER), 1, &mut in_time).expect("its done of step 1");
        let state = AttackerState::decode(&done.payload).expect("a state");
        assert_eq!((state.k, &state.chi), (1, &want.chi));
        clock.send(Member::ATTACKER, Kind::Stop, 0, &[]).unwrap();
        adversary.join().expect("no panic").expect("stopped");
    }
}
