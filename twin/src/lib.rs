//! A twin process: the TL step of virtual follower i (DESIGN.md §1, steps
//! 1–4). It learns of DoS only from the adversary's delivery mask.

use twinlayer_bus::mailbox::Mailbox;
use twinlayer_bus::msg::{Kind, Member};
use twinlayer_bus::role::{self, Grants, RoleResult};
use twinlayer_bus::transport::Endpoint;
use twinlayer_bus::wire;
use twinlayer_core::scenario::Scenario;
use twinlayer_core::twin::{Delivery, TwinState};

/// Runs twin `index` (follower index in the scenario) until stopped.
pub fn run<E: Endpoint>(
    scenario: &Scenario,
    index: usize,
    mut grants: Grants,
    mb: &mut Mailbox<E>,
    go_on: &mut dyn FnMut() -> bool,
) -> RoleResult {
    let cfg = scenario.twin_config(index).expect("a twin process runs only with the twin layer on");
    let id = cfg.id;
    let neighbours = scenario.topology.hears(index).len();
    let links = neighbours + usize::from(cfg.pinned);
    role::until_stopped(|| {
        let mut state: TwinState = role::restore(mb, go_on)?;
        let (mut heard, mut buf) = (Vec::with_capacity(links), Vec::new());
        // ỹ(k+1) is known at the end of step k: published then, quietly (the
        // adversary reads it when ticked for k+1, which is causally later) —
        // except after a restore, where nothing orders it before that tick.
        mb.send(Member::ATTACKER, Kind::TwinOutput, state.k + 1, &[state.y_next])?;
        loop {
            let k = state.k + 1;
            grants.wait(mb, k, go_on)?;
            let d = mb.wait(Kind::Delivery, Some(Member::ATTACKER), k, go_on)?;
            wire::decode_delivery(&d.payload, links, &mut heard)?;
            let delivery = Delivery {
                neighbours: &heard[..neighbours],
                leader: if cfg.pinned { heard[neighbours] } else { None },
            };
            state = match cfg.step(&state, delivery) {
                Ok(s) => s,
                Err(_) => return role::failed(mb, k, go_on),
            };
            // Done and the next output before the reference: the agent's done,
            // which wakes the orchestrator, is causally after both.
            role::done_quiet(mb, k, &state, &mut buf)?;
            mb.send_ringing(grants.ring_data(), Member::ATTACKER, Kind::TwinOutput, k + 1, &[state.y_next])?;
            mb.send(Member::agent(id), Kind::Reference, k, &[state.y_next, state.y])?;
        }
    })
}
