//! `twinlayer compare`: run folders side by side — a table of their bounds
//! and their errors overlaid in one figure per layer; with `--ablation`, the
//! scheme's ablations of one scenario simulated first.

use std::path::PathBuf;

use clap::Args;
use twinlayer_report::compare::{self, Entry};
use twinlayer_report::run_dir::{RunDir, Saved};

use crate::cli::{ScenarioArgs, SimArgs};
use crate::{Exit, Invalid};

/// `twinlayer compare`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "Examples:\n  \
    twinlayer compare runs/a runs/b --labels 'with twins,without'\n  \
    twinlayer compare --ablation paper --out ablation")]
pub struct CompareArgs {
    /// The run folders (of `sim`, `run` or `replay`).
    #[arg(required_unless_present = "ablation", conflicts_with = "ablation")]
    pub run_dirs: Vec<PathBuf>,
    /// Their labels, comma-separated, in order (default: the folders' names).
    #[arg(long, value_delimiter = ',')]
    pub labels: Vec<String>,
    /// Draw these followers' errors rather than each run's worst follower's.
    #[arg(long, value_delimiter = ',')]
    pub followers: Vec<u32>,
    /// Simulate SCENARIO's ablations — the double layer with the
    /// compensator (the scheme), without it, the twin layer off, and both
    /// off — into `<out>/runs/`, then compare them.
    #[arg(long, value_name = "SCENARIO")]
    pub ablation: Option<String>,
    /// Where compare.md, compare.csv and the figures go (default:
    /// comparisons/compare-<UTC time>-<4 random chars>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write into --out even if it is not empty.
    #[arg(long)]
    pub force: bool,
}

/// The ablations: label and the overrides that make it.
const ABLATIONS: [(&str, &[(&str, &str)]); 4] = [
    ("double layer", &[]),
    ("compensator off", &[("agent_control.compensator", "false")]),
    ("twin layer off", &[("twin_layer", "false")]),
    ("both off", &[("twin_layer", "false"), ("agent_control.compensator", "false")]),
];

/// Compares.
pub fn run(args: &CompareArgs) -> anyhow::Result<Exit> {
    let create = || crate::report::output_folder(args.out.as_deref(), "comparisons", "compare", args.force);
    // What can be refused is refused before anything is made.
    if let Some(scenario) = &args.ablation {
        crate::source::load(&ScenarioArgs { scenario: scenario.clone(), ..ScenarioArgs::default() })?;
        if !args.labels.is_empty() && args.labels.len() != ABLATIONS.len() {
            return Err(Invalid(format!(
                "{} labels for the {} ablations: give one per run, comma-separated",
                args.labels.len(),
                ABLATIONS.len()
            ))
            .into());
        }
    }
    // The ablations are simulated into the folder; run folders are read
    // before it is made, so a refused comparison leaves nothing.
    let mut out = None;
    let (folders, mut labels) = match &args.ablation {
        Some(scenario) => {
            let dir = out.insert(create()?);
            (ablations(scenario, dir)?, ABLATIONS.iter().map(|a| a.0.to_owned()).collect())
        }
        None => (args.run_dirs.clone(), Vec::new()),
    };
    if !args.labels.is_empty() {
        if args.labels.len() != folders.len() {
            return Err(Invalid(format!(
                "{} labels for {} runs: give one per run, comma-separated",
                args.labels.len(),
                folders.len()
            ))
            .into());
        }
        labels = args.labels.clone();
    }
    let mut entries = Vec::with_capacity(folders.len());
    for (i, folder) in folders.iter().enumerate() {
        let saved = Saved::read(folder)?;
        let rows = Saved::rows(folder)?;
        let label = labels.get(i).cloned().unwrap_or_else(|| {
            folder.file_name().map_or_else(|| folder.display().to_string(), |n| n.to_string_lossy().into_owned())
        });
        if let Some(&bad) = args.followers.iter().find(|&&id| !rows.iter().any(|r| r.id == id)) {
            return Err(Invalid(format!("follower {bad} has no rows in {}", folder.display())).into());
        }
        entries.push(Entry {
            label,
            folder: folder.clone(),
            scenario: saved.scenario.name.clone(),
            transient: saved.scenario.transient,
            rows,
        });
    }
    let out = match out {
        Some(dir) => dir,
        None => create()?,
    };
    let table = compare::markdown(&entries);
    out.write("compare.md", table.as_bytes())?;
    out.write("compare.csv", compare::csv(&entries).as_bytes())?;
    // After the table: a figure that cannot be drawn loses nothing else.
    crate::report::drawn(compare::figures(out.folder(), &entries, &args.followers))?;
    if !crate::logging::is_quiet() {
        crate::say_raw!("{table}");
    }
    crate::say!("comparison folder: {}", out.path().display());
    Ok(Exit::Ok)
}

/// Simulates the ablations of `scenario` into `<out>/runs/<n>-<label>`; their folders.
fn ablations(scenario: &str, out: &RunDir) -> anyhow::Result<Vec<PathBuf>> {
    let mut folders = Vec::new();
    for (i, (label, set)) in ABLATIONS.iter().enumerate() {
        let folder = out.path().join("runs").join(format!("{}-{}", i + 1, label.replace(' ', "-")));
        let sim = SimArgs {
            scenario: ScenarioArgs {
                scenario: scenario.to_owned(),
                set: set.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect(),
                ..ScenarioArgs::default()
            },
            out: Some(folder.clone()),
            force: true,
            no_figures: true,
        };
        let quiet = crate::logging::is_quiet();
        crate::logging::set_quiet(true);
        let exit = crate::cmd::sim::run(&sim);
        crate::logging::set_quiet(quiet);
        match exit? {
            Exit::Ok | Exit::Breakdown => folders.push(folder),
            other => return Err(anyhow::anyhow!("simulating the ablation `{label}` ended with {other:?}")),
        }
    }
    Ok(folders)
}
