//! twinlayer between hosts (DESIGN.md §9): Zenoh sessions with mutual TLS
//! over QUIC (or, on one host, over a Unix socket in the owner-only runs'
//! folder), and a host's gateway between its iceoryx2 and Zenoh.
//!
//! # Layout
//!
//! - [`zenoh`]: the Zenoh transport, and which endpoints a session may use.
//! - [`keys`]: a deployment's certificate authority and host keys.
//! - [`gateway`]: a host's gateway between its iceoryx2 and Zenoh.
//! - [`host`]: what an orchestrator asks of a host daemon, and what it reports.

pub mod gateway;
pub mod host;
pub mod keys;
pub mod zenoh;

#[cfg(test)]
mod conformance;
