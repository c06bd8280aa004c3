//! One module per subcommand.

pub mod check;
pub mod scenarios;
pub mod sim;
