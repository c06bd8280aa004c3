//! An agent process: follower i's controller and plant (DESIGN.md §1, steps
//! 5–8). Its command goes through the adversary; only the plant sees ū.

use twinlayer_core::agent::{AgentMode, AgentState, Guidance};
use twinlayer_core::scenario::Scenario;
use twinlayer_wire::mailbox::Mailbox;
use twinlayer_wire::msg::{Member, Role};
use twinlayer_wire::payload::{Actuation, AgentOutput, Command, Delivery, Measurement, Readings, Reference};
use twinlayer_wire::protocol::{Flow, Grants, Protocol};
use twinlayer_wire::role::{self, RoleResult};
use twinlayer_wire::transport::Endpoint;

/// Runs agent `index` (follower index in the scenario) until stopped.
pub fn run<E: Endpoint>(
    scenario: &Scenario,
    index: usize,
    protocol: &Protocol,
    mb: &mut Mailbox<E>,
    go_on: &mut dyn FnMut() -> bool,
) -> RoleResult {
    let cfg = scenario.agent_config(index);
    let twin = Member::twin(cfg.id);
    let topo = &scenario.topology;
    let consensus = matches!(cfg.mode, AgentMode::Consensus { .. });
    let mut grants = Grants::new(protocol, Role::Agent);
    let through_adversary = protocol.readings_through_adversary();
    role::until_stopped(|| {
        let mut state: AgentState = role::restore(mb, go_on)?;
        let (mut heard, mut buf) = (Delivery::default(), Vec::new());
        if consensus {
            // Single-layer: y(k+1) goes to the adversary as soon as it is known.
            role::send(mb, protocol, Flow::Restated, Member::ATTACKER, state.k + 1, &AgentOutput { y: state.y_next })?;
        }
        if through_adversary {
            // So does the measurement the controller will read, when the adversary stands between.
            role::send(mb, protocol, Flow::Restated, Member::ATTACKER, state.k + 1, &Measurement { y: state.y_next })?;
        }
        loop {
            let k = state.k + 1;
            role::granted(mb, &mut grants, k, go_on)?;
            // What the controller reads: its own sensor and its twin's reference
            // directly, or both as the adversary lets them through (DESIGN.md §10).
            let readings = if through_adversary {
                Some(role::receive::<Readings, E>(mb, Some(Member::ATTACKER), k, go_on)?.1)
            } else {
                None
            };
            let y_seen = readings.map_or(state.y_next, |r| r.y);
            let command = if consensus {
                let delivery = role::delivery(mb, topo, index, k, &mut heard, go_on)?;
                cfg.control(&state, Guidance::Neighbours(delivery), y_seen)
            } else if let Some(r) = readings {
                let guidance =
                    if r.reference { Guidance::Reference { yt_next: r.yt_next, yt: r.yt } } else { Guidance::Held };
                cfg.control(&state, guidance, y_seen)
            } else {
                // Counted when the adversary is pipelined: it wakes the agent only now.
                mb.expect(1);
                let (_, r): (_, Reference) = role::receive(mb, Some(twin), k, go_on)?;
                cfg.control(&state, Guidance::Reference { yt_next: r.yt_next, yt: r.yt }, y_seen)
            };
            let Ok(command) = command else { return role::failed(mb, k, go_on) };
            role::send(mb, protocol, Flow::Command, Member::ATTACKER, k, &Command { u: command.u })?;
            // The actuation rings; the twin's reference for k+1, which may come
            // first, is for the next wait (Protocol::pipelined).
            mb.expect_none();
            let (_, a): (_, Actuation) = role::receive(mb, Some(Member::ATTACKER), k, go_on)?;
            state = match cfg.actuate(&state, command, a.ubar) {
                Ok(s) => s,
                Err(_) => return role::failed(mb, k, go_on),
            };
            if consensus {
                role::send(
                    mb,
                    protocol,
                    Flow::FollowerOutput,
                    Member::ATTACKER,
                    k + 1,
                    &AgentOutput { y: state.y_next },
                )?;
            }
            if through_adversary {
                role::send(mb, protocol, Flow::Measurement, Member::ATTACKER, k + 1, &Measurement { y: state.y_next })?;
            }
            // The agents' dones are the last of a step: they wake the orchestrator.
            role::done(mb, protocol, k, &state, &mut buf)?;
        }
    })
}
