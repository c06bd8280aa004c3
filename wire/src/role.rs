//! What every role loop shares: announcing itself, receiving its state, and
//! reporting a step done or broken down.

use crate::mailbox::{Mailbox, WaitError};
use crate::msg::{Kind, Member, Message};
use crate::payload::{Malformed, Payload, Wire};
use crate::protocol::{Flow, Grants, Protocol};
use crate::transport::{BusError, Endpoint, SendError};

/// Why a role stopped other than by the orchestrator's `Stop`.
#[derive(Debug, thiserror::Error)]
pub enum RoleError {
    /// Waiting failed (orphaned, or the transport broke).
    #[error(transparent)]
    Wait(WaitError),
    /// A message did not decode.
    #[error(transparent)]
    Malformed(#[from] Malformed),
    /// Sending failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// A twin was started for a scenario without the twin layer.
    #[error("a twin runs only with the twin layer on")]
    NoTwinLayer,
    /// The orchestrator changed the model from step `from` on: the role is to
    /// load the scenario of `epoch` and run again from its handed-back state.
    #[error("the scenario changed (epoch {epoch}, from step {from})")]
    Reload {
        /// The new epoch.
        epoch: u64,
        /// The first step under it.
        from: u64,
    },
}

impl From<SendError> for RoleError {
    fn from(e: SendError) -> Self {
        Self::Bus(e.into())
    }
}

impl From<WaitError> for RoleError {
    fn from(e: WaitError) -> Self {
        match e {
            WaitError::Reload { epoch, from } => Self::Reload { epoch, from },
            e => Self::Wait(e),
        }
    }
}

/// Outcome of a role's loop.
pub type RoleResult = Result<(), RoleError>;

/// Waits until step `k` is granted: at once for a member the clock does
/// not tick ([`crate::protocol::Protocol::ticked`]), else for the tick.
pub fn granted<E: Endpoint>(
    mb: &mut Mailbox<E>,
    grants: &mut Grants,
    k: u64,
    go_on: &mut dyn FnMut() -> bool,
) -> Result<(), RoleError> {
    while grants.needs(k) {
        let tick = |m: &Message| m.kind == Kind::Tick && m.from == Member::ORCHESTRATOR;
        let m = mb.wait_match(None, &tick, go_on)?;
        grants.granted(m.k);
    }
    Ok(())
}

/// Sends `flow`'s `payload` of step `k` to `to`, ringing as the protocol says.
pub fn send<P: Payload, E: Endpoint>(
    mb: &mut Mailbox<E>,
    protocol: &Protocol,
    flow: Flow,
    to: Member,
    k: u64,
    payload: &P,
) -> Result<(), SendError> {
    mb.post(protocol.ring(flow), to, k, payload)
}

/// Waits for the `P` of step `k` from `from` (from anyone when `None`):
/// its sender and its value.
pub fn receive<P: Payload, E: Endpoint>(
    mb: &mut Mailbox<E>,
    from: Option<Member>,
    k: u64,
    go_on: &mut dyn FnMut() -> bool,
) -> Result<(Member, P), RoleError> {
    receive_since(mb, from, k, k, go_on)
}

/// Like [`receive`], keeping what comes for steps from `open` on (at most
/// `k`): the step a pipelined adversary has still open on the other layer.
pub fn receive_since<P: Payload, E: Endpoint>(
    mb: &mut Mailbox<E>,
    from: Option<Member>,
    k: u64,
    open: u64,
    go_on: &mut dyn FnMut() -> bool,
) -> Result<(Member, P), RoleError> {
    let m = mb.wait_since(P::KIND, from, k, open, go_on)?;
    Ok((m.from, P::decode(&m.payload)?))
}

/// The delivery of step `k` to follower index `i` (twin, or single-layer
/// agent), split as the topology lays it out.
pub fn delivery<'a, E: Endpoint>(
    mb: &mut Mailbox<E>,
    topo: &twinlayer_core::topology::Topology,
    i: usize,
    k: u64,
    heard: &'a mut crate::payload::Delivery,
    go_on: &mut dyn FnMut() -> bool,
) -> Result<twinlayer_core::topology::Delivery<'a>, RoleError> {
    let m = mb.wait(Kind::Delivery, Some(Member::ATTACKER), k, go_on)?;
    heard.decode_into(&m.payload)?;
    let (got, want) = (heard.links.len(), topo.in_degree(i));
    topo.delivery(i, &heard.links).ok_or_else(|| {
        RoleError::Malformed(Malformed { what: "delivery", why: format!("{got} links, expected {want}") })
    })
}

/// Says hello to the orchestrator and waits for the state to continue from.
pub fn restore<S: Wire, E: Endpoint>(mb: &mut Mailbox<E>, go_on: &mut dyn FnMut() -> bool) -> Result<S, RoleError> {
    mb.send(Member::ORCHESTRATOR, Kind::Hello, 0, &[])?;
    let m = mb.wait_any_step(Kind::Restore, Some(Member::ORCHESTRATOR), go_on)?;
    Ok(S::decode(&m.payload)?)
}

/// Reports step `k` done with the state after it ([`Flow::Done`]: counted,
/// so that only the last done of a step wakes the orchestrator).
pub fn done<S: Wire, E: Endpoint>(
    mb: &mut Mailbox<E>,
    protocol: &Protocol,
    k: u64,
    state: &S,
    buf: &mut Vec<f64>,
) -> Result<(), SendError> {
    buf.clear();
    state.encode(buf);
    done_encoded(mb, protocol, k, buf)
}

/// Like [`done`], with the state already encoded (a done sent later than
/// its state was known: the pipelined adversary's).
pub fn done_encoded<E: Endpoint>(
    mb: &mut Mailbox<E>,
    protocol: &Protocol,
    k: u64,
    encoded: &[f64],
) -> Result<(), SendError> {
    mb.send_as(protocol.ring(Flow::Done), Member::ORCHESTRATOR, Kind::Done, k, encoded)
}

/// Reports that step `k` broke down, then waits for the orchestrator's stop.
/// The orchestrator reproduces the breakdown's report from the recorded states.
pub fn failed<E: Endpoint>(mb: &mut Mailbox<E>, k: u64, go_on: &mut dyn FnMut() -> bool) -> RoleResult {
    mb.send(Member::ORCHESTRATOR, Kind::Failed, k, &[])?;
    match mb.wait_any_step(Kind::Stop, None, go_on) {
        Ok(_) | Err(WaitError::Stopped) => Ok(()),
        Err(e) => Err(e.into()),
    }
}

/// Runs a role's loop body, turning the orchestrator's `Stop` into success.
pub fn until_stopped(body: impl FnOnce() -> RoleResult) -> RoleResult {
    match body() {
        Err(RoleError::Wait(WaitError::Stopped)) => Ok(()),
        other => other,
    }
}
