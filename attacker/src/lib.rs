//! The adversary process, a man in the middle (DESIGN.md §2): twin-layer
//! messages and actuator commands pass through it. With no attack it
//! forwards unchanged; under DoS it drops what it cuts and says so in the
//! delivery's mask; it adds χ_i(k) to agent i's command.

use twinlayer_bus::mailbox::Mailbox;
use twinlayer_bus::msg::{Kind, Member};
use twinlayer_bus::role::{self, Grants, RoleResult};
use twinlayer_bus::transport::Endpoint;
use twinlayer_bus::wire;
use twinlayer_core::attacker::AttackerState;
use twinlayer_core::scenario::Scenario;

/// Runs the adversary until stopped.
pub fn run<E: Endpoint>(
    scenario: &Scenario,
    mut grants: Grants,
    mb: &mut Mailbox<E>,
    go_on: &mut dyn FnMut() -> bool,
) -> RoleResult {
    let topo = &scenario.topology;
    let n = topo.len();
    // With the twin layer, the TL links run twin → twin; without it, the
    // single-layer baseline's links run agent → agent.
    let (output, receiver): (Kind, fn(u32) -> Member) =
        if scenario.twin_layer { (Kind::TwinOutput, Member::twin) } else { (Kind::AgentOutput, Member::agent) };
    role::until_stopped(|| {
        let mut state: AttackerState = role::restore(mb, go_on)?;
        let (mut outputs, mut links, mut buf) = (vec![0.0; n], Vec::new(), Vec::new());
        let mut got = vec![false; n];
        loop {
            let k = state.k + 1;
            grants.wait(mb, k, go_on)?;
            if scenario.attack.advance(&mut state, k, &scenario.limits).is_err() {
                return role::failed(mb, k, go_on);
            }
            // Done before the deliveries: the agents' dones are causally after it.
            role::done_quiet(mb, k, &state, &mut buf)?;
            let y0 = wire::one("leader output", &mb.wait(Kind::LeaderOutput, Some(Member::LEADER), k, go_on)?.payload)?;
            got.fill(false);
            let mut missing = n;
            while missing > 0 {
                let m = mb.wait(output, None, k, go_on)?;
                let Some(i) = topo.index_of(m.from.id).filter(|&i| m.from == receiver(topo.ids()[i]) && !got[i]) else {
                    continue; // a duplicate, or not a follower of this run
                };
                outputs[i] = wire::one("follower output", &m.payload)?;
                got[i] = true;
                missing -= 1;
            }
            let cuts = scenario.attack.cuts(k);
            for i in 0..n {
                scenario.attack.deliver(&cuts, topo, i, |j| outputs[j], y0, &mut links);
                buf.clear();
                wire::encode_delivery(&links, &mut buf);
                mb.send(receiver(topo.ids()[i]), Kind::Delivery, k, &buf)?;
            }
            got.fill(false);
            let mut missing = n;
            while missing > 0 {
                let m = mb.wait(Kind::Command, None, k, go_on)?;
                let Some(i) = topo.index_of(m.from.id).filter(|&i| m.from == Member::agent(topo.ids()[i]) && !got[i])
                else {
                    continue;
                };
                let u = wire::one("command", &m.payload)?;
                mb.send(m.from, Kind::Actuation, k, &[u + state.chi[i]])?;
                got[i] = true;
                missing -= 1;
            }
        }
    })
}
