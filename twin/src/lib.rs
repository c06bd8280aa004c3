//! A twin process: the TL step of virtual follower i (DESIGN.md §1, steps
//! 1–4). It learns of DoS only from the adversary's delivery mask.

use twinlayer_bus::mailbox::Mailbox;
use twinlayer_bus::msg::Member;
use twinlayer_bus::role::{self, Grants, RoleError, RoleResult};
use twinlayer_bus::transport::Endpoint;
use twinlayer_bus::wire::{Delivery, Reference, TwinOutput};
use twinlayer_core::scenario::Scenario;
use twinlayer_core::twin::TwinState;

/// Runs twin `index` (follower index in the scenario) until stopped.
pub fn run<E: Endpoint>(
    scenario: &Scenario,
    index: usize,
    mut grants: Grants,
    mb: &mut Mailbox<E>,
    go_on: &mut dyn FnMut() -> bool,
) -> RoleResult {
    let Some(cfg) = scenario.twin_config(index) else {
        return Err(RoleError::NoTwinLayer);
    };
    let topo = &scenario.topology;
    role::until_stopped(|| {
        let mut state: TwinState = role::restore(mb, go_on)?;
        let (mut heard, mut buf) = (Delivery::default(), Vec::new());
        // ỹ(k+1) is known at the end of step k: published then, quietly (the
        // adversary reads it when ticked for k+1, which is causally later) —
        // except after a restore, where nothing orders it before that tick.
        mb.post(true, Member::ATTACKER, state.k + 1, &TwinOutput { yt: state.y_next })?;
        loop {
            let k = state.k + 1;
            grants.wait(mb, k, go_on)?;
            let delivery = role::delivery(mb, topo, index, k, &mut heard, go_on)?;
            state = match cfg.step(&state, delivery) {
                Ok(s) => s,
                Err(_) => return role::failed(mb, k, go_on),
            };
            // Done and the next output before the reference: the agent's done,
            // which wakes the orchestrator, is causally after both.
            role::done(mb, k, &state, &mut buf)?;
            grants.send_output(mb, k + 1, &TwinOutput { yt: state.y_next })?;
            mb.post(true, Member::agent(cfg.id), k, &Reference { yt_next: state.y_next, yt: state.y })?;
        }
    })
}
