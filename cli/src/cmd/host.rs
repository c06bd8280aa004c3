//! `twinlayer host`: a host daemon that starts members of runs on an
//! orchestrator's request (`twinlayer run --hosts FILE`).

use anyhow::Context as _;
use clap::Args;
use twinlayer_orchestrator::host::{self, HostOptions};
use twinlayer_orchestrator::process::role_exe;

use crate::Exit;
use crate::cmd::keys::SecurityArgs;

/// `twinlayer host`.
#[derive(Debug, Clone, Args)]
pub struct HostArgs {
    /// The endpoint to listen on, `quic/ADDR:PORT`, mutual TLS over QUIC (`tcp/ADDR:PORT` with
    /// --insecure); orchestrators connect to it. Default: port 7447 on
    /// loopback.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Option<String>,
    /// This host's name, as the orchestrator's hosts file calls it.
    #[arg(long, default_value = "host")]
    pub name: String,
    /// How orchestrators reach it.
    #[command(flatten)]
    pub security: SecurityArgs,
}

/// Runs the daemon until SIGINT or SIGTERM.
pub fn run(args: &HostArgs) -> anyhow::Result<Exit> {
    let security = args.security.security()?;
    let listen = match &args.listen {
        Some(l) => l.clone(),
        None => format!("{}/127.0.0.1:7447", security.scheme().unwrap_or("quic")),
    };
    security.check(&listen).map_err(|e| crate::Invalid(format!("--listen: {e}")))?;
    let opts = HostOptions { name: args.name.clone(), listen, exe: role_exe()?, security };
    host::serve(&opts).with_context(|| format!("host daemon {}", args.name))?;
    Ok(Exit::Ok)
}
