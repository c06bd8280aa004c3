//! An agent process: follower i's controller and plant (DESIGN.md §1, steps
//! 5–8). Its command goes through the adversary; only the plant sees ū.

use twinlayer_bus::mailbox::Mailbox;
use twinlayer_bus::msg::Member;
use twinlayer_bus::role::{self, Grants, RoleResult};
use twinlayer_bus::transport::Endpoint;
use twinlayer_bus::wire::{Actuation, AgentOutput, Command, Delivery, Reference};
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
    let topo = &scenario.topology;
    let consensus = matches!(cfg.mode, AgentMode::Consensus { .. });
    role::until_stopped(|| {
        let mut state: AgentState = role::restore(mb, go_on)?;
        let (mut heard, mut buf) = (Delivery::default(), Vec::new());
        if consensus {
            // Single-layer: y(k+1) goes to the adversary as soon as it is known.
            mb.post(true, Member::ATTACKER, state.k + 1, &AgentOutput { y: state.y_next })?;
        }
        loop {
            let k = state.k + 1;
            grants.wait(mb, k, go_on)?;
            let command = if consensus {
                let delivery = role::delivery(mb, topo, index, k, &mut heard, go_on)?;
                cfg.control(&state, Guidance::Neighbours(delivery))
            } else {
                let (_, r): (_, Reference) = role::receive(mb, Some(twin), k, go_on)?;
                cfg.control(&state, Guidance::Reference { yt_next: r.yt_next, yt: r.yt })
            };
            let Ok(command) = command else { return role::failed(mb, k, go_on) };
            // Counted: the adversary wakes once, for the last of the step's commands.
            mb.post_counted(Member::ATTACKER, k, &Command { u: command.u })?;
            let (_, a): (_, Actuation) = role::receive(mb, Some(Member::ATTACKER), k, go_on)?;
            state = match cfg.actuate(&state, &command, a.ubar) {
                Ok(s) => s,
                Err(_) => return role::failed(mb, k, go_on),
            };
            if consensus {
                grants.send_output(mb, k + 1, &AgentOutput { y: state.y_next })?;
            }
            // The agents' dones are the last of a step: they wake the orchestrator.
            role::done(mb, k, &state, &mut buf)?;
        }
    })
}
