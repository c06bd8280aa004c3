//! Finding a scenario: a path to a TOML file, or the name of an embedded one.

use std::path::Path;

use anyhow::Context as _;
use twinlayer_core::scenario::{self, Overrides, Scenario};

use crate::Invalid;
use crate::cli::ScenarioArgs;

/// A scenario's text and the name messages use for it.
pub struct Source {
    /// The path as given, or `<embedded NAME>`.
    pub name: String,
    /// The TOML text.
    pub text: String,
}

/// Reads `spec`: an existing file, else an embedded scenario's name.
pub fn read(spec: &str) -> anyhow::Result<Source> {
    let path = Path::new(spec);
    let looks_like_path = spec.contains('/') || spec.ends_with(".toml") || path.exists();
    if looks_like_path {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read scenario file {spec}"))?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let good = &e.as_bytes()[..e.utf8_error().valid_up_to()];
            let line = good.iter().filter(|&&b| b == b'\n').count() + 1;
            let col = good.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
            crate::Invalid(format!("{spec}:{line}:{col}: not UTF-8 text (a scenario file is TOML, UTF-8)"))
        })?;
        return Ok(Source { name: spec.to_owned(), text });
    }
    match scenario::embedded(spec) {
        Some(e) => Ok(Source { name: format!("<embedded {}>", e.name), text: e.text.to_owned() }),
        None => {
            let names: Vec<&str> = scenario::EMBEDDED.iter().map(|e| e.name).collect();
            let hint = scenario::closest(spec, names.iter().copied())
                .map_or(String::new(), |name| format!("; did you mean `{name}`?"));
            Err(Invalid(format!(
                "no scenario `{spec}`: it is not a file, and the embedded scenarios are {}{hint}",
                names.join(", ")
            ))
            .into())
        }
    }
}

/// Reads and validates the scenario `args` name, with their overrides.
pub fn load(args: &ScenarioArgs) -> anyhow::Result<Scenario> {
    let source = read(&args.scenario)?;
    let overrides = Overrides { steps: args.steps, seed: args.seed, set: args.set.clone() };
    Ok(scenario::load(&source.name, &source.text, &overrides)?)
}
