//! `twinlayer scenarios`: the embedded scenarios.

use clap::{Args, Subcommand};
use twinlayer_core::scenario::{self, EMBEDDED};

use crate::{Exit, Invalid};

/// `twinlayer scenarios`.
#[derive(Debug, Clone, Args)]
pub struct ScenariosArgs {
    /// List (the default) or show one.
    #[command(subcommand)]
    pub action: Option<ScenariosAction>,
}

/// What `twinlayer scenarios` does.
#[derive(Debug, Clone, Subcommand)]
pub enum ScenariosAction {
    /// List the embedded scenarios with their descriptions.
    List,
    /// Print an embedded scenario's TOML, to start a file of your own from.
    Show {
        /// Its name.
        name: String,
    },
}

/// Lists the embedded scenarios or prints one.
pub fn run(args: &ScenariosArgs) -> anyhow::Result<Exit> {
    match &args.action {
        None | Some(ScenariosAction::List) => {
            for e in EMBEDDED {
                let d = scenario::description_of(e.text).unwrap_or_default();
                crate::say!("{:<18} {d}", e.name);
            }
        }
        Some(ScenariosAction::Show { name }) => match scenario::embedded(name) {
            Some(e) => crate::say_raw!("{}", e.text),
            None => {
                let names: Vec<&str> = EMBEDDED.iter().map(|e| e.name).collect();
                return Err(Invalid(format!("no embedded scenario `{name}`; there are {}", names.join(", "))).into());
            }
        },
    }
    Ok(Exit::Ok)
}
