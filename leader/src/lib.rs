//! The leader process: y_0(k) each step, to the adversary (who forwards it to
//! the pinned twins) and to the orchestrator's record.

use twinlayer_bus::mailbox::Mailbox;
use twinlayer_bus::msg::{Kind, Member};
use twinlayer_bus::role::{self, RoleResult};
use twinlayer_bus::transport::Endpoint;
use twinlayer_core::leader::LeaderState;
use twinlayer_core::scenario::Scenario;

/// Runs the leader until the orchestrator stops it.
pub fn run<E: Endpoint>(scenario: &Scenario, mb: &mut Mailbox<E>, go_on: &mut dyn FnMut() -> bool) -> RoleResult {
    role::until_stopped(|| {
        let mut state: LeaderState = role::restore(mb, go_on)?;
        let mut buf = Vec::new();
        loop {
            let k = state.k + 1;
            mb.wait(Kind::Tick, Some(Member::ORCHESTRATOR), k, go_on)?;
            state = match scenario.leader.step(&state, &scenario.limits) {
                Ok(s) => s,
                Err(_) => return role::failed(mb, k, go_on),
            };
            mb.send(Member::ATTACKER, Kind::LeaderOutput, k, &[state.y0])?;
            role::done(mb, k, &state, &mut buf)?;
        }
    })
}
