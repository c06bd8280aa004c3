//! One member's life, whatever runs it (a process, a thread): its role's
//! loop over the mailbox it is given, and a reload into the new epoch's
//! scenario whenever the model changes (DESIGN.md §4), until the
//! orchestrator says stop.

use twinlayer_core::scenario::Scenario;
use twinlayer_wire::mailbox::Mailbox;
use twinlayer_wire::msg::{Member, Role};
use twinlayer_wire::protocol::{BadWindow, Protocol};
use twinlayer_wire::role::RoleError;
use twinlayer_wire::transport::Endpoint;

/// Why a member stopped other than by the orchestrator's `Stop`.
#[derive(Debug, thiserror::Error)]
pub enum MemberError {
    /// Its role's loop failed (the orchestrator is gone, the transport broke,
    /// a message did not decode).
    #[error(transparent)]
    Role(#[from] RoleError),
    /// Its follower is not in the scenario it was given.
    #[error("follower {0} is not in the scenario")]
    NotInScenario(u32),
    /// Its grant window is not one the protocol runs.
    #[error(transparent)]
    Window(#[from] BadWindow),
    /// The orchestrator cannot be one.
    #[error("the orchestrator is not a member role")]
    NotARole,
    /// The scenario of a new epoch could not be had.
    #[error("cannot load the scenario of epoch {epoch}")]
    Load {
        /// The epoch.
        epoch: u64,
        /// What the loader said.
        #[source]
        source: LoadError,
    },
}

/// Why a loader could not give the scenario of an epoch: whatever its
/// source says (a file that cannot be read or is not a scenario, an epoch
/// never published).
pub type LoadError = Box<dyn std::error::Error + Send + Sync>;

/// The follower index of `me` in `s` (none for the leader and the attacker).
pub fn index_in(me: Member, s: &Scenario) -> Result<Option<usize>, MemberError> {
    match me.role {
        Role::Twin | Role::Agent => s.topology.index_of(me.id).map(Some).ok_or(MemberError::NotInScenario(me.id)),
        Role::Leader | Role::Attacker => Ok(None),
        Role::Orchestrator => Err(MemberError::NotARole),
    }
}

/// Runs `me` from `scenario` until the orchestrator stops it: one role loop
/// per epoch, the same mailbox throughout. `load(epoch)` gives the scenario
/// of a later epoch; `go_on()` says whether to keep waiting (the
/// orchestrator alive, no signal to stop).
pub fn serve<E: Endpoint>(
    me: Member,
    mut scenario: Scenario,
    window: u64,
    mb: &mut Mailbox<E>,
    load: &mut dyn FnMut(u64) -> Result<Scenario, LoadError>,
    go_on: &mut dyn FnMut() -> bool,
) -> Result<(), MemberError> {
    let mut index = index_in(me, &scenario)?;
    loop {
        let protocol = Protocol::of(window, &scenario)?;
        mb.keep_history(protocol.history_depth(me.role));
        let result = match (me.role, index) {
            (Role::Leader, _) => twinlayer_leader::run(&scenario, &protocol, mb, go_on),
            (Role::Attacker, _) => twinlayer_attacker::run(&scenario, &protocol, mb, go_on),
            (Role::Twin, Some(i)) => twinlayer_twin::run(&scenario, i, &protocol, mb, go_on),
            (Role::Agent, Some(i)) => twinlayer_agent::run(&scenario, i, &protocol, mb, go_on),
            _ => return Err(MemberError::NotARole),
        };
        match result {
            // The model changed: the same mailbox goes on under the new
            // epoch's scenario, from the state the orchestrator hands back.
            Err(RoleError::Reload { epoch, from }) => {
                tracing::debug!(member = %me, epoch, from, "loading the changed scenario");
                scenario = load(epoch).map_err(|source| MemberError::Load { epoch, source })?;
                index = index_in(me, &scenario)?;
            }
            other => return Ok(other?),
        }
    }
}
