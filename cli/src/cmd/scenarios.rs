//! `twinlayer scenarios`: the embedded scenarios.

use twinlayer_core::scenario::{self, EMBEDDED};

use crate::cli::{ScenariosAction, ScenariosArgs};
use crate::{Exit, Invalid};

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
