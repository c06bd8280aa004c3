//! One module per subcommand.

pub mod bench;
pub mod check;
pub mod compare;
pub mod ctl;
pub mod host;
pub mod keys;
pub mod monitor;
pub mod plot;
pub mod replay;
pub mod role;
pub mod run;
pub mod scenarios;
pub mod sim;
pub mod sweep;
pub mod verify;
