//! The leader process: y_0(k) each step, to the adversary (who forwards it to
//! the pinned twins) and to the orchestrator's record.
//!
//! y_0(k+1) depends on nothing but the leader's own state, so it is computed
//! and published (quietly) at step k, before the done of step k: when the
//! adversary is ticked for k+1 it is already there.

use twinlayer_bus::mailbox::Mailbox;
use twinlayer_bus::msg::Member;
use twinlayer_bus::role::{self, Grants, RoleResult};
use twinlayer_bus::transport::Endpoint;
use twinlayer_bus::wire::LeaderOutput;
use twinlayer_core::leader::LeaderState;
use twinlayer_core::scenario::Scenario;

/// Runs the leader until the orchestrator stops it.
pub fn run<E: Endpoint>(
    scenario: &Scenario,
    mut grants: Grants,
    mb: &mut Mailbox<E>,
    go_on: &mut dyn FnMut() -> bool,
) -> RoleResult {
    role::until_stopped(|| {
        let mut state: LeaderState = role::restore(mb, go_on)?;
        let mut buf = Vec::new();
        let mut next = scenario.leader.step(&state, &scenario.limits).ok();
        // Rung, this once: nothing orders it before the adversary's first tick.
        if let Some(n) = &next {
            mb.post(true, Member::ATTACKER, n.k, &LeaderOutput { y0: n.y0 })?;
        }
        loop {
            let k = state.k + 1;
            grants.wait(mb, k, go_on)?;
            let Some(now) = next.take() else { return role::failed(mb, k, go_on) };
            state = now;
            next = scenario.leader.step(&state, &scenario.limits).ok();
            if let Some(n) = &next {
                mb.post(grants.ring_data(), Member::ATTACKER, n.k, &LeaderOutput { y0: n.y0 })?;
            }
            role::done(mb, k, &state, &mut buf)?;
        }
    })
}
