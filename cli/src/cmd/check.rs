//! `twinlayer check`: validation and the paper's theorem conditions.

use clap::Args;
use twinlayer_core::check::{self, Bound};

use crate::Exit;
use crate::cli::ScenarioArgs;
use crate::source;

/// `twinlayer check`.
#[derive(Debug, Clone, Args)]
pub struct CheckArgs {
    /// The scenario.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Exit 1 when a theorem condition does not hold (for scripts and CI);
    /// without it the conditions are warnings and a valid scenario exits 0.
    #[arg(long)]
    pub strict: bool,
}

/// Validates the scenario and prints its conditions. The conditions are
/// sufficient, not necessary: one that fails is a warning, and the exit code
/// is 0 for every valid scenario, unless `--strict`.
pub fn run(args: &CheckArgs) -> anyhow::Result<Exit> {
    let s = source::load(&args.scenario)?;
    let report = check::check(&s);
    let failed: Vec<&str> =
        report.conditions.iter().filter(|c| c.holds == Some(false)).map(|c| c.source.as_str()).collect();
    let exit = if args.strict && !failed.is_empty() { Exit::Failure } else { Exit::Ok };
    if args.json {
        crate::say!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(exit);
    }
    crate::say!(
        "{}: valid — {} followers, {} steps, twin layer {}",
        s.name,
        s.len(),
        s.steps,
        if s.twin_layer { "on" } else { "off" }
    );
    let [lo, hi] = report.operating_range;
    let describe = |b: &Bound| match b {
        Bound::Given { value } => format!("{value} (given)"),
        Bound::Estimated { value, follower, y } => {
            format!(
                "{value:.4} (estimated: max |∂f/∂u| for y, u in [{lo:.2}, {hi:.2}], follower {follower} at y = {y:.3})"
            )
        }
    };
    if let Some(b) = &report.b_t {
        crate::say!("  b_t = {}", describe(b));
    }
    crate::say!("  b_c = {}", describe(&report.b_c));
    crate::say!("");
    crate::say!("theorem conditions (sufficient, not necessary):");
    for c in &report.conditions {
        let mark = match c.holds {
            Some(true) => "ok  ",
            Some(false) => "WARN",
            None => "n/a ",
        };
        let value = c.value.map_or(String::new(), |v| format!(" (value {v:.4})"));
        crate::say!("  [{mark}] {}: {}{value}", c.source, c.condition);
        crate::say!("         {}", c.note);
    }
    if !report.direction_problems.is_empty() {
        crate::say!("");
        crate::say!("control direction (Assumptions 4 and 7) in the operating range:");
        for p in &report.direction_problems {
            crate::say!(
                "  [WARN] follower {} {}: ∂f/∂u = {:.4} at y = {:.3} has the wrong sign",
                p.follower,
                p.model,
                p.derivative,
                p.y
            );
        }
    }
    if !report.notes.is_empty() {
        crate::say!("");
        for n in &report.notes {
            crate::say!("  {n}");
        }
    }
    if args.strict && !failed.is_empty() {
        eprintln!("error: theorem conditions not met (--strict): {}", failed.join("; "));
    }
    Ok(exit)
}
