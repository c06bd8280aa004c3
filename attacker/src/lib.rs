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
use twinlayer_wire::payload::{Actuation, AgentOutput, Command, Delivery, LeaderOutput, Payload, TwinOutput};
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
        let mut got = vec![false; n];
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
            // Each command comes back as its actuation, attacked, at once.
            from_each(mb, topo, Member::agent, k, &mut got, go_on, |mb, i, c: Command| {
                let actuation = Actuation { ubar: scenario.attack.ubar(i, k, c.u, state.chi[i]) };
                role::send(mb, protocol, Flow::Actuation, Member::agent(topo.ids()[i]), k, &actuation)
            })?;
        }
    })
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
