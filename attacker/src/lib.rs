//! The adversary process, a man in the middle (DESIGN.md §2): twin-layer
//! messages and actuator commands pass through it. With no attack it
//! forwards unchanged; under DoS it drops what it cuts and says so in the
//! delivery's mask; it adds χ_i(k) to agent i's command.

use twinlayer_bus::mailbox::Mailbox;
use twinlayer_bus::msg::Member;
use twinlayer_bus::role::{self, Grants, RoleError, RoleResult};
use twinlayer_bus::transport::{Endpoint, SendError};
use twinlayer_bus::wire::{Actuation, AgentOutput, Command, Delivery, LeaderOutput, Payload, TwinOutput};
use twinlayer_core::attacker::AttackerState;
use twinlayer_core::scenario::Scenario;
use twinlayer_core::topology::Topology;

/// Runs the adversary until stopped.
pub fn run<E: Endpoint>(
    scenario: &Scenario,
    mut grants: Grants,
    mb: &mut Mailbox<E>,
    go_on: &mut dyn FnMut() -> bool,
) -> RoleResult {
    let topo = &scenario.topology;
    let n = topo.len();
    role::until_stopped(|| {
        let mut state: AttackerState = role::restore(mb, go_on)?;
        let (mut outputs, mut delivery, mut buf) = (vec![0.0; n], Delivery::default(), Vec::new());
        let mut got = vec![false; n];
        loop {
            let k = state.k + 1;
            grants.wait(mb, k, go_on)?;
            if scenario.attack.advance(&mut state, k, &scenario.limits).is_err() {
                return role::failed(mb, k, go_on);
            }
            // Done before the deliveries: the agents' dones are causally after it.
            role::done(mb, k, &state, &mut buf)?;
            let (_, LeaderOutput { y0 }) = role::receive(mb, Some(Member::LEADER), k, go_on)?;
            // With the twin layer, the TL links run twin → twin; without it,
            // the single-layer baseline's links run agent → agent.
            if scenario.twin_layer {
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
            let receiver = if scenario.twin_layer { Member::twin } else { Member::agent };
            for (i, &id) in topo.ids().iter().enumerate() {
                scenario.attack.deliver(&cuts, topo, i, |j| outputs[j], y0, &mut delivery.links);
                mb.post(true, receiver(id), k, &delivery)?;
            }
            // Each command comes back as its actuation, χ added, at once.
            from_each(mb, topo, Member::agent, k, &mut got, go_on, |mb, i, c: Command| {
                mb.post(true, Member::agent(topo.ids()[i]), k, &Actuation { ubar: c.u + state.chi[i] })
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
