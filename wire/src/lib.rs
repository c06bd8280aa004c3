//! The wire of twinlayer, without IO: who talks to whom, what they say, and
//! the rules of the step (DESIGN.md §2–3, §7). Every transport implements
//! [`transport::Endpoint`]; every role is written against it, so this crate
//! is all a role (and `fuzz/`) depends on.
//!
//! Values travel as f64 bit patterns, so what arrives is what was sent, to
//! the last bit.
//!
//! # Layout
//!
//! - [`msg`]: members, message kinds, the header.
//! - [`payload`]: role states and messages ↔ f64 slices, exactly.
//! - [`protocol`]: the step protocol: who is ticked, who rings whom, what is
//!   counted, routes, history depth, inbox sizes — every rule once.
//! - [`transport`]: the [`transport::Endpoint`] interface, and its errors.
//! - [`mailbox`]: step-aware receiving: keeps early messages, drops stale ones.
//! - [`role`]: what every role loop shares (hello/restore, done, failed).
//! - [`mem`]: an in-memory transport, for tests and threads.
//! - [`bells`]: an in-memory transport that wakes as the doorbells do, and
//!   counts: where the protocol's invariants are tested.
//! - [`bytes`]: a message as bytes, for transports of bytes (Zenoh).
//! - [`control`]: the control plane's commands and replies, and their codec
//!   (postcard).
//!
//! The transports are other crates: `twinlayer-ipc` (iceoryx2 and futex
//! doorbells, one host), `twinlayer-net` (Zenoh, between hosts), and
//! `twinlayer-control` (ctl's request-response).

pub mod bells;
pub mod bytes;
pub mod control;
pub mod mailbox;
pub mod mem;
pub mod msg;
pub mod payload;
pub mod protocol;
pub mod role;
pub mod transport;
