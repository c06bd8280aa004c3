//! `twinlayer keys`: a deployment's certificate authority and its hosts'
//! keys (mutual TLS between hosts, DESIGN.md §9), and the `--keys` /
//! `--insecure` flags of the commands that talk to other hosts.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use tracing::warn;
use twinlayer_net::keys::{self, Keys};
use twinlayer_net::zenoh::Security;

use crate::{Exit, Invalid};

/// `twinlayer keys`.
#[derive(Debug, Clone, Args)]
#[command(after_help = KEYS_EXAMPLES)]
pub struct KeysArgs {
    /// What to make.
    #[command(subcommand)]
    pub action: KeysAction,
}

const KEYS_EXAMPLES: &str = "\
Examples (three hosts: main runs the orchestrator, edge and cloud run daemons):
  twinlayer keys init ca                                  the deployment's authority, in ./ca
  twinlayer keys issue main  --dir ca --address 10.0.0.1  a key and certificate for each host,
  twinlayer keys issue edge  --dir ca --address 10.0.0.2  for the addresses it is dialled by
  twinlayer keys issue cloud --dir ca --address 10.0.0.3
  # copy ca/edge to edge, ca/cloud to cloud (ca/ca.key stays where it is), then:
  twinlayer host --listen quic/10.0.0.2:7447 --name edge --keys ca/edge         (on edge)
  twinlayer run paper --hosts hosts.toml --keys ca/main                         (on main)";

/// `twinlayer keys init|issue`.
#[derive(Debug, Clone, Subcommand)]
pub enum KeysAction {
    /// Make a deployment's certificate authority in DIR (made owner-only):
    /// `ca.pem`, its certificate, and `ca.key`, its private key, which
    /// signs the hosts' certificates and should stay on this machine.
    Init {
        /// The authority's folder.
        dir: PathBuf,
    },
    /// Issue host NAME a key and a certificate from the authority in --dir:
    /// the folder DIR/NAME (`ca.pem`, `cert.pem`, `key.pem`, owner-only), to
    /// copy to that host and hand to its `--keys`.
    Issue {
        /// The host's name (as the hosts file calls it); the certificate is
        /// valid for it as a DNS name too.
        name: String,
        /// The authority's folder (made by `keys init`).
        #[arg(long, value_name = "CA_DIR")]
        dir: PathBuf,
        /// An IP address or DNS name the host is dialled by (its daemon's
        /// `--listen`, the address the orchestrator's router is reached
        /// at); repeatable. A peer dialled by an address its certificate
        /// does not name is refused.
        #[arg(long = "address", value_name = "ADDR")]
        addresses: Vec<String>,
        /// How many days the certificate is valid.
        #[arg(long, default_value_t = keys::HOST_DAYS, value_parser = clap::value_parser!(u32).range(1..=36_500))]
        days: u32,
    },
}

/// Runs `twinlayer keys`.
pub fn run(args: &KeysArgs) -> anyhow::Result<Exit> {
    match &args.action {
        KeysAction::Init { dir } => {
            keys::init(dir)?;
            crate::say!(
                "certificate authority in {dir}: {ca} (its certificate) and {key} (its private key: keep it here)\n\
                 next, for each host: twinlayer keys issue NAME --dir {dir} --address ADDR",
                dir = dir.display(),
                ca = dir.join(keys::CA_CERT).display(),
                key = dir.join(keys::CA_KEY).display(),
            );
        }
        KeysAction::Issue { name, dir, addresses, days } => {
            let out = keys::issue(dir, name, addresses, *days)?;
            let names = std::iter::once(name.as_str()).chain(addresses.iter().map(String::as_str));
            crate::say!(
                "keys of host {name} in {out} (valid {days} days for {}): copy the folder to {name} and give it to --keys there",
                names.collect::<Vec<_>>().join(", "),
                out = out.display(),
            );
        }
    }
    Ok(Exit::Ok)
}

/// How the links of a command that talks to other hosts are secured.
#[derive(Debug, Clone, Default, Args)]
pub struct SecurityArgs {
    /// This host's keys folder (made by `twinlayer keys issue NAME --dir
    /// CA_DIR`): every link to other hosts is mutual TLS, encrypted, and
    /// only peers with a certificate of the same authority are admitted.
    #[arg(long, value_name = "DIR")]
    pub keys: Option<PathBuf>,
    /// Plain TCP between hosts, for a closed lab: nothing is encrypted and
    /// anyone who reaches a port is admitted (endpoints `tcp/ADDR:PORT`).
    #[arg(long, conflicts_with = "keys")]
    pub insecure: bool,
    /// Gone: replaced by --keys (a user:password secret crossed the network in clear).
    #[arg(long, value_name = "FILE", hide = true)]
    pub secret: Option<PathBuf>,
}

/// What a command that talks to other hosts without keys is told.
pub const NO_KEYS: &str = "links between hosts are mutual TLS over QUIC (endpoints quic/ADDR:PORT) and need this host's keys: give --keys DIR. \
Make them once: `twinlayer keys init ca`, then `twinlayer keys issue NAME --dir ca --address ADDR` for each \
host (copy ca/NAME to it). In a closed lab, --insecure uses plain TCP instead (anyone who reaches a port \
reads and forges everything)";

impl SecurityArgs {
    /// Whether any of the flags is given.
    pub fn given(&self) -> bool {
        self.keys.is_some() || self.insecure || self.secret.is_some()
    }

    /// The security these flags ask for: TLS with the keys of `--keys`
    /// (checked), plain TCP with `--insecure` (warned about), else an error
    /// that says how to make keys.
    pub fn security(&self) -> anyhow::Result<Security> {
        if self.secret.is_some() {
            return Err(
                Invalid(format!("--secret is gone (its password crossed the network in clear): {NO_KEYS}")).into()
            );
        }
        match (&self.keys, self.insecure) {
            (Some(dir), _) => Ok(Security::Tls(Keys::open(dir).map_err(|e| Invalid(format!("--keys: {e}")))?)),
            (None, true) => {
                warn!(
                    "INSECURE (--insecure): links between hosts are plain TCP; anyone who reaches a port reads and forges every message"
                );
                Ok(Security::Insecure)
            }
            (None, false) => Err(Invalid(NO_KEYS.to_owned()).into()),
        }
    }
}
