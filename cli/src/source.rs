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

/// Most bytes a scenario file may have: a scenario of 4 096 followers each
/// with its own models is a few MB; `/dev/zero` once filled the memory.
pub const MAX_SCENARIO_BYTES: u64 = 16 << 20;

/// Whether `spec` names a file rather than an embedded scenario: it has a
/// `/` or ends in `.toml` (`./paper` is the file, `paper` the embedded one).
fn looks_like_path(spec: &str) -> bool {
    spec.contains('/') || spec.ends_with(".toml")
}

/// Reads `spec`: an embedded scenario's name, unless `spec` looks like a
/// path (a file named `paper` in the working folder never stands in for
/// the embedded `paper`); else an existing file.
pub fn read(spec: &str) -> anyhow::Result<Source> {
    let path = Path::new(spec);
    if !looks_like_path(spec)
        && let Some(e) = scenario::embedded(spec)
    {
        if path.exists() {
            eprintln!("note: `{spec}` is the embedded scenario; for the file of that name, give ./{spec}");
        }
        return Ok(Source { name: format!("<embedded {}>", e.name), text: e.text.to_owned() });
    }
    if looks_like_path(spec) || path.exists() {
        let bytes = read_limited(path, MAX_SCENARIO_BYTES, "scenario file")?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let good = &e.as_bytes()[..e.utf8_error().valid_up_to()];
            let line = good.iter().filter(|&&b| b == b'\n').count() + 1;
            let col = good.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
            crate::Invalid(format!("{spec}:{line}:{col}: not UTF-8 text (a scenario file is TOML, UTF-8)"))
        })?;
        return Ok(Source { name: spec.to_owned(), text });
    }
    let names: Vec<&str> = scenario::EMBEDDED.iter().map(|e| e.name).collect();
    let hint = scenario::closest(spec, names.iter().copied())
        .map_or(String::new(), |name| format!("; did you mean `{name}`?"));
    Err(Invalid(format!(
        "no scenario `{spec}`: it is not a file, and the embedded scenarios are {}{hint}",
        names.join(", ")
    ))
    .into())
}

/// The bytes of the file at `path` (`what` names it in messages), refused
/// beyond `limit` bytes before more is read: a device or a huge file fills
/// no memory.
pub fn read_limited(path: &Path, limit: u64, what: &str) -> anyhow::Result<Vec<u8>> {
    use std::io::Read as _;
    let file = std::fs::File::open(path).with_context(|| format!("cannot read {what} {}", path.display()))?;
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes).with_context(|| format!("cannot read {what} {}", path.display()))?;
    if bytes.len() as u64 > limit {
        return Err(Invalid(format!(
            "{what} {} is larger than the {} MiB a {what} may have",
            path.display(),
            limit >> 20
        ))
        .into());
    }
    Ok(bytes)
}

/// Reads and validates the scenario `args` name, with their overrides.
pub fn load(args: &ScenarioArgs) -> anyhow::Result<Scenario> {
    let source = read(&args.scenario)?;
    let overrides = Overrides { steps: args.steps, seed: args.seed, set: args.set.clone() };
    Ok(scenario::load(&source.name, &source.text, &overrides)?)
}
