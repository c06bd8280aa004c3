//! An agent process: follower i's controller and plant (DESIGN.md §1, steps
//! 5–8). Its command goes through the adversary; only the plant sees ū.

use twinlayer_bus::mailbox::Mailbox;
use twinlayer_bus::msg::{Kind, Member};
use twinlayer_bus::role::{self, Grants, RoleResult};
use twinlayer_bus::transport::Endpoint;
use twinlayer_bus::wire;
use twinlayer_core::agent::{AgentMode, AgentState, Guidance};
use twinlayer_core::scenario::Scenario;

/// Runs agent `index` (follower index in the scenario) until stopped.
pub fn run<E: Endpoint>(
    scenario: &Scenario,
    index: usize,
    mut grants: Grants,
    mb: &mut Mailbox<E>,
    go_on: &mut dyn FnMut() -> bool,
) -> RoleResult {
    let cfg = scenario.agent_config(index);
    let twin = Member::twin(cfg.id);
    let neighbours = scenario.topology.hears(index).len();
    let pinned = scenario.topology.pinned(index);
    let links = neighbours + usize::from(pinned);
    role::until_stopped(|| {
        let mut state: AgentState = role::restore(mb, go_on)?;
        let (mut heard, mut buf) = (Vec::with_capacity(links), Vec::new());
        let consensus = matches!(cfg.mode, AgentMode::Consensus { .. });
        if consensus {
            // Single-layer: y(k+1) goes to the adversary as soon as it is known.
            mb.send(Member::ATTACKER, Kind::AgentOutput, state.k + 1, &[state.y_next])?;
        }
        loop {
            let k = state.k + 1;
            grants.wait(mb, k, go_on)?;
            let command = if consensus {
                let d = mb.wait(Kind::Delivery, Some(Member::ATTACKER), k, go_on)?;
                wire::decode_delivery(&d.payload, links, &mut heard)?;
                let leader = if pinned { heard[neighbours] } else { None };
                cfg.control(&state, Guidance::Neighbours { neighbours: &heard[..neighbours], leader })
            } else {
                let r = mb.wait(Kind::Reference, Some(twin), k, go_on)?;
                let (yt_next, yt) = wire::two("reference", &r.payload)?;
                cfg.control(&state, Guidance::Reference { yt_next, yt })
            };
            let Ok(command) = command else { return role::failed(mb, k, go_on) };
            mb.send(Member::ATTACKER, Kind::Command, k, &[command.u])?;
            let a = mb.wait(Kind::Actuation, Some(Member::ATTACKER), k, go_on)?;
            let ubar = wire::one("actuation", &a.payload)?;
            state = match cfg.actuate(&state, &command, ubar) {
                Ok(s) => s,
                Err(_) => return role::failed(mb, k, go_on),
            };
            if consensus {
                mb.send_ringing(grants.ring_data(), Member::ATTACKER, Kind::AgentOutput, k + 1, &[state.y_next])?;
            }
            // The agents' dones are the last of a step: they wake the orchestrator.
            role::done(mb, k, &state, &mut buf)?;
        }
    })
}
