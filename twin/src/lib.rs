//! A twin process: the TL step of virtual follower i (DESIGN.md §1, steps
//! 1–4). It learns of DoS only from the adversary's delivery mask.

use twinlayer_core::scenario::Scenario;
use twinlayer_core::twin::TwinState;
use twinlayer_wire::mailbox::Mailbox;
use twinlayer_wire::msg::{Member, Role};
use twinlayer_wire::payload::{Delivery, Reference, TwinOutput};
use twinlayer_wire::protocol::{Flow, Grants, Protocol};
use twinlayer_wire::role::{self, RoleError, RoleResult};
use twinlayer_wire::transport::Endpoint;

/// Runs twin `index` (follower index in the scenario) until stopped.
pub fn run<E: Endpoint>(
    scenario: &Scenario,
    index: usize,
    protocol: &Protocol,
    mb: &mut Mailbox<E>,
    go_on: &mut dyn FnMut() -> bool,
) -> RoleResult {
    let Some(cfg) = scenario.twin_config(index) else {
        return Err(RoleError::NoTwinLayer);
    };
    let topo = &scenario.topology;
    let mut grants = Grants::new(protocol, Role::Twin);
    role::until_stopped(|| {
        let mut state: TwinState = role::restore(mb, go_on)?;
        let (mut heard, mut buf) = (Delivery::default(), Vec::new());
        // ỹ(k+1) is known at the end of step k: published then (b(k+1),
        // the value held under event-triggered transmission).
        role::send(mb, protocol, Flow::Restated, Member::ATTACKER, state.k + 1, &TwinOutput { yt: state.sent })?;
        loop {
            let k = state.k + 1;
            role::granted(mb, &mut grants, k, go_on)?;
            let delivery = role::delivery(mb, topo, index, k, &mut heard, go_on)?;
            state = match cfg.step(&state, delivery) {
                Ok(s) => s,
                Err(_) => return role::failed(mb, k, go_on),
            };
            // Done and the next output before the reference: the agent's done,
            // which wakes the orchestrator, is causally after both. The
            // reference goes to the agent, or to the adversary when it stands
            // between them (DESIGN.md §10).
            role::done(mb, protocol, k, &state, &mut buf)?;
            role::send(mb, protocol, Flow::FollowerOutput, Member::ATTACKER, k + 1, &TwinOutput { yt: state.sent })?;
            let reference = Reference { yt_next: state.y_next, yt: state.y };
            role::send(mb, protocol, Flow::Reference, protocol.reference_to(cfg.id), k, &reference)?;
        }
    })
}
