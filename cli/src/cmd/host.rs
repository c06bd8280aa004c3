//! `twinlayer host`: a host daemon that starts members of runs on an
//! orchestrator's request (`twinlayer run --hosts FILE`).

use anyhow::Context as _;
use clap::Args;
use twinlayer_orchestrator::host::{self, HostOptions};
use twinlayer_orchestrator::process::role_exe;

use crate::Exit;

/// `twinlayer host`.
#[derive(Debug, Clone, Args)]
pub struct HostArgs {
    /// The Zenoh endpoint to listen on; orchestrators connect to it.
    #[arg(long, value_name = "ENDPOINT", default_value = "tcp/127.0.0.1:7447")]
    pub listen: String,
    /// This host's name, as the orchestrator's hosts file calls it.
    #[arg(long, default_value = "host")]
    pub name: String,
    /// A file whose first line is `user:password`: only an orchestrator that
    /// presents the same (`run --secret FILE`) may connect. Without it anyone
    /// who reaches the port can start members here.
    #[arg(long, value_name = "FILE")]
    pub secret: Option<std::path::PathBuf>,
}

/// Runs the daemon until SIGINT or SIGTERM.
pub fn run(args: &HostArgs) -> anyhow::Result<Exit> {
    let opts = HostOptions {
        name: args.name.clone(),
        listen: args.listen.clone(),
        exe: role_exe()?,
        secret: args.secret.clone(),
    };
    host::serve(&opts).with_context(|| format!("host daemon {}", args.name))?;
    Ok(Exit::Ok)
}
