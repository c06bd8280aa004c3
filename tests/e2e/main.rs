//! The end-to-end tests of the `twinlayer` binary, in one test binary
//! (one link, one lock for the heavy process tests): the real executable,
//! real processes over real iceoryx2, each test in a temporary folder and a
//! runs' root of its own.
//!
//! - [`cli`]: the commands a user types, their files, figures and errors.
//! - [`figures`]: every figure type at a paper's column size, checked
//!   from its PDF, PNG and SVG.
//! - [`runtime`]: `twinlayer run`: run == sim, signals, kill -9 and SIGSTOP
//!   of members, two runs at once, a killed orchestrator.
//! - [`hosts`]: several hosts on separate network and mount namespaces
//!   (root): the paper's architecture, a host lost or cut off, a slow link.
//! - [`live`]: `twinlayer ctl` against running systems, chaos, replay, joins
//!   by ctl and by hand, the drop policy, isolation from the user's runs.
//! - [`security`]: who may reach a run: keys between hosts, refused
//!   clients and certificates, a flood of silent connections, other users.
//! - [`sweep`]: `twinlayer sweep` over fields and seeds, its files, figures,
//!   refusals and Ctrl-C.
//! - [`folders`]: the folders commands write into, against other users and
//!   links, on a full disk, under `--force`, after a refused run.
//!
//! The protocol itself is tested in threads, without processes, in
//! `tests/engine.rs`.

mod cli;
mod common;
mod figures;
mod folders;
mod hosts;
mod live;
mod runtime;
mod security;
mod sweep;
