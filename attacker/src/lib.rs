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
        loop {
            let k = state.k + 1;
            role::granted(mb, &mut grants, k, go_on)?;
            if scenario.attack.advance(&mut state, k, &scenario.limits).is_err() {
                return role::failed(mb, k, go_on);
            }
            let (_, LeaderOutput { y0 }) = role::receive(mb, Some(Member::LEADER), k, go_on)?;
            // With the twin layer, the TL links run twin → twin; without it,
            // the single-layer baseline's links run agent → agent.
            if protocol.twin_layer() {
                from_each(mb, topo, Member::twin, k, &mut got, go_on, |_, i, o: TwinOutput| {
                    outputs[i] = o.yt;
                    Ok(())
                })?;
            } else {
                from_each(mb, topo, Member::agent, k, &mut got, go_on, |_, i, o: AgentOutput| {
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
                    return role::failed(mb, k, go_on);
                }
                role::send(mb, protocol, Flow::Delivery, Member { role: networked, id }, k, &delivery)?;
            }
            // Done once the tape holds step k's values, before the commands
            // (the protocol's order: the last done of a step is an agent's).
            role::done(mb, protocol, k, &state, &mut buf)?;
            if protocol.readings_through_adversary()
                && !pass_readings(scenario, protocol, mb, k, &mut measured, &mut got, go_on)?
            {
                return role::failed(mb, k, go_on);
            }
            // Each command comes back as its actuation, attacked, at once.
            from_each(mb, topo, Member::agent, k, &mut got, go_on, |mb, i, c: Command| {
                let actuation = Actuation { ubar: scenario.attack.ubar(i, k, c.u, state.chi[i]) };
                role::send(mb, protocol, Flow::Actuation, Member::agent(topo.ids()[i]), k, &actuation)
            })?;
        }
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
    from_each(mb, topo, Member::agent, k, got, go_on, |_, i, m: Measurement| {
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
        from_each(mb, topo, Member::twin, k, got, go_on, |mb, i, r: Reference| pass(mb, i, Some((r.yt_next, r.yt))))?;
    } else {
        for i in 0..topo.len() {
            pass(mb, i, None)?;
        }
    }
    Ok(sound)
}

/// Receives the `P` of step `k` from every follower's `member(id)` once, in
/// whatever order they come, and hands each to `take` with its index.
/// Duplicates, and senders that are not followers of this run, are skipped.
fn from_each<P: Payload, E: Endpoint>(
    mb: &mut Mailbox<E>,
    topo: &Topology,
    member: fn(u32) -> Member,
    k: u64,
    got: &mut [bool],
    go_on: &mut dyn FnMut() -> bool,
    mut take: impl FnMut(&mut Mailbox<E>, usize, P) -> Result<(), SendError>,
) -> Result<(), RoleError> {
    got.fill(false);
    let mut missing = got.len();
    while missing > 0 {
        // What is counted (the commands) wakes it only once all are in.
        mb.expect(missing);
        let (from, value) = role::receive::<P, E>(mb, None, k, go_on)?;
        let Some(i) = topo.index_of(from.id).filter(|&i| from == member(topo.ids()[i]) && !got[i]) else {
            continue;
        };
        take(mb, i, value)?;
        got[i] = true;
        missing -= 1;
    }
    Ok(())
}
