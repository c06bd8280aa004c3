//! twinlayer on one host (DESIGN.md §2, §8): every process has one *inbox*,
//! an iceoryx2 publish-subscribe service of `[f64]` slices with a
//! `#[repr(C)]` header (zero-copy), and a *doorbell* ([`doorbell`]): a futex
//! word in shared memory that senders ring after publishing, so that a
//! receiver blocks on exactly one word, for one system call.
//!
//! # Layout
//!
//! - the crate's root ([`RunBus`], [`IpcEndpoint`]): a run's namespace, its
//!   services sized by the orchestrator, each member's endpoint, clean-up.
//! - [`doorbell`]: the futex doorbells beside the inboxes (the crate's only `unsafe`).
//! - [`registry`]: the running systems of this user, found by run id or folder.
//! - [`private`]: owner-only files (the runs' folder's secret).

mod bus;
pub mod doorbell;
pub mod private;
pub mod registry;

pub use bus::*;
