//! The clock's endpoint among member processes: the run's iceoryx2
//! endpoint (with or without other hosts), or its Zenoh one when every
//! member talks Zenoh (`run --transport zenoh`).

use std::time::Duration;

use twinlayer_ipc::{IpcEndpoint, Ring};
use twinlayer_net::zenoh::ZenohEndpoint;
use twinlayer_wire::msg::{Kind, Member, Message};
use twinlayer_wire::transport::{Endpoint, RecvError, SendError};

/// The clock's endpoint among member processes: over iceoryx2 (one host),
/// or over Zenoh (every message over TCP, as between hosts).
pub enum ProcessEndpoint {
    /// iceoryx2 shared memory (boxed: its ports are large).
    Ipc(Box<IpcEndpoint>),
    /// Zenoh (boxed likewise).
    Zenoh(Box<ZenohEndpoint>),
}

impl Endpoint for ProcessEndpoint {
    fn me(&self) -> Member {
        match self {
            Self::Ipc(e) => e.me(),
            Self::Zenoh(e) => e.me(),
        }
    }

    fn send_as(&mut self, ring: Ring, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        match self {
            Self::Ipc(e) => e.send_as(ring, to, kind, k, payload),
            Self::Zenoh(e) => e.send_as(ring, to, kind, k, payload),
        }
    }

    fn expect(&mut self, n: usize) {
        match self {
            Self::Ipc(e) => e.expect(n),
            Self::Zenoh(e) => e.expect(n),
        }
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, RecvError> {
        match self {
            Self::Ipc(e) => e.recv(timeout),
            Self::Zenoh(e) => e.recv(timeout),
        }
    }

    fn malformed(&self) -> u64 {
        match self {
            Self::Ipc(e) => e.malformed(),
            Self::Zenoh(e) => e.malformed(),
        }
    }

    fn fence(&mut self, member: Member, incarnation: u32) {
        match self {
            Self::Ipc(e) => e.fence(member, incarnation),
            Self::Zenoh(e) => e.fence(member, incarnation),
        }
    }

    fn set_epoch(&mut self, epoch: u64) {
        match self {
            Self::Ipc(e) => e.set_epoch(epoch),
            Self::Zenoh(e) => e.set_epoch(epoch),
        }
    }
}
