//! The leader process: y_0(k) each step, to the adversary (who forwards it to
//! the pinned twins) and to the orchestrator's record.
//!
//! y_0(k+1) depends on nothing but the leader's own state, so it is computed
//! and published at step k, before the done of step k: when the adversary
//! is ticked for k+1 it is already there (how it rings: the protocol's
//! [`Flow::LeaderOutput`]).

use twinlayer_core::leader::LeaderState;
use twinlayer_core::scenario::Scenario;
use twinlayer_wire::mailbox::Mailbox;
use twinlayer_wire::msg::{Member, Role};
use twinlayer_wire::payload::LeaderOutput;
use twinlayer_wire::protocol::{Flow, Grants, Protocol};
use twinlayer_wire::role::{self, RoleResult};
use twinlayer_wire::transport::Endpoint;

/// Runs the leader until the orchestrator stops it.
pub fn run<E: Endpoint>(
    scenario: &Scenario,
    protocol: &Protocol,
    mb: &mut Mailbox<E>,
    go_on: &mut dyn FnMut() -> bool,
) -> RoleResult {
    let mut grants = Grants::new(protocol, Role::Leader);
    role::until_stopped(|| {
        let mut state: LeaderState = role::restore(mb, go_on)?;
        let mut buf = Vec::new();
        let mut next = scenario.leader.step(&state, &scenario.limits).ok();
        if let Some(n) = &next {
            role::send(mb, protocol, Flow::Restated, Member::ATTACKER, n.k, &LeaderOutput { y0: n.y0 })?;
        }
        loop {
            let k = state.k + 1;
            role::granted(mb, &mut grants, k, go_on)?;
            let Some(now) = next.take() else { return role::failed(mb, k, go_on) };
            state = now;
            next = scenario.leader.step(&state, &scenario.limits).ok();
            if let Some(n) = &next {
                role::send(mb, protocol, Flow::LeaderOutput, Member::ATTACKER, n.k, &LeaderOutput { y0: n.y0 })?;
            }
            role::done(mb, protocol, k, &state, &mut buf)?;
        }
    })
}
