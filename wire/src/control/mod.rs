//! The control plane (DESIGN.md §4): the commands `twinlayer ctl` sends a
//! running orchestrator and the replies it gets, and how they travel. Every
//! command takes effect at a step boundary and its reply names that step.
//!
//! The messages are versioned: a request or reply starts with the protocol
//! version, and either end refuses one it does not speak, with both versions
//! in the message.
//!
//! # Layout
//!
//! - [`request`]: client → orchestrator ([`Command`]).
//! - [`reply`]: orchestrator → client ([`Reply`]: an [`Answer`] or a [`Refusal`]).
//! - [`codec`]: the encoding (postcard), and the only module that names it.
//!
//! How the bytes travel (iceoryx2 request-response) is `twinlayer-control`'s.

pub mod codec;
pub mod reply;
pub mod request;

pub use reply::{Answer, MemberStatus, Refusal, Reply, Status};
pub use request::{Command, Join, JoinPart};

/// The protocol version this build speaks: 4 since `Status` has the alarms
/// up (postcard has no optional fields, so a reply of version 3 is refused
/// by name rather than misread).
pub const VERSION: u16 = 5;
