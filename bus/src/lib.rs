//! The wire of twinlayer: who talks to whom, what they say, and how it
//! travels (DESIGN.md §2–3, §7–8).
//!
//! Every process has one *inbox*: a publish-subscribe service of `[f64]`
//! slices with a [`msg::Header`] (`#[repr(C)]`, zero-copy), and a
//! *doorbell* ([`doorbell`]): a futex word in shared memory that senders
//! ring after publishing, so that a receiver blocks on exactly one word, for
//! one system call. Values travel as f64 bit patterns, so what arrives is
//! what was sent, to the last bit.
//!
//! # Layout
//!
//! - [`msg`]: members, message kinds, the header.
//! - [`wire`]: role states ↔ f64 slices, exactly.
//! - [`transport`]: the [`transport::Endpoint`] interface every role uses.
//! - [`ipc`]: the iceoryx2 implementation, per-run isolation and clean-up.
//! - [`doorbell`]: the futex doorbells beside the iceoryx2 inboxes (the crate's only `unsafe`).
//! - [`mem`]: an in-memory implementation for tests.
//! - [`zenoh`]: the Zenoh implementation, between hosts (mutual TLS), or on
//!   one host over a Unix socket in the owner-only runs' folder.
//! - [`keys`]: a deployment's certificate authority and host keys.
//! - [`gateway`]: a host's gateway between its iceoryx2 and Zenoh.
//! - [`host`]: what an orchestrator asks of a host daemon, and what it reports.
//! - [`mailbox`]: step-aware receiving: keeps early messages, drops stale ones.
//! - [`role`]: what every role loop shares (hello/restore, done, failed).
//! - [`control`]: the control plane: its commands and replies, their codec
//!   (postcard) and their iceoryx2 request-response transport.
//! - [`registry`]: the running systems of this user, found by run id or folder.

pub mod control;
pub mod doorbell;
pub mod gateway;
pub mod host;
pub mod ipc;
pub mod keys;
pub mod mailbox;
pub mod mem;
pub mod msg;
pub mod registry;
pub mod role;
pub mod transport;
pub mod wire;
pub mod zenoh;

#[cfg(test)]
mod conformance;
