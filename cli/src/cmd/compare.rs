//! `twinlayer compare`: run folders side by side — a table of their bounds
//! and their errors overlaid in one figure per layer; with `--ablation`, the
//! scheme's ablations of one scenario simulated first, with
//! `--controllers`, the scheme against the baseline controllers.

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
    twinlayer compare --ablation paper --out ablation\n  \
    twinlayer compare --controllers paper-fdi --out controllers")]
pub struct CompareArgs {
    /// The run folders (of `sim`, `run` or `replay`).
    #[arg(required_unless_present_any = ["ablation", "controllers"], conflicts_with_all = ["ablation", "controllers"])]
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
    #[arg(long, value_name = "SCENARIO", conflicts_with = "controllers")]
    pub ablation: Option<String>,
    /// Simulate SCENARIO under the paper's law and each baseline — the
    /// single-layer DMFAC, PID on the twin layer, PID on both layers, W-MSR
    /// on the twin layer and event-triggered twin transmission — into
    /// `<out>/runs/`, then compare them. A baseline's parameters are the
    /// scenario's `pid` / `wmsr` / `trigger` where it has them, else twin
    /// layer kp = 0.1, ki = 0.2; CPL kp = 0.3, ki = 0.3; trim = 1; δ = 0.01.
    #[arg(long, value_name = "SCENARIO")]
    pub controllers: Option<String>,
    /// Where compare.md, compare.csv and the figures go (default:
    /// comparisons/compare-<UTC time>-<4 random chars>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write into --out even if it is not empty.
    #[arg(long)]
    pub force: bool,
    /// How the figures look.
    #[command(flatten)]
    pub figures: crate::cli::FigureArgs,
}

/// A variant of one scenario: its label and the overrides that make it.
type Variant = (String, Vec<(String, String)>);

/// The ablations: label and the overrides that make it.
const ABLATIONS: [(&str, &[(&str, &str)]); 4] = [
    ("double layer", &[]),
    ("compensator off", &[("agent_control.compensator", "false")]),
    ("twin layer off", &[("twin_layer", "false")]),
    ("both off", &[("twin_layer", "false"), ("agent_control.compensator", "false")]),
];

fn ablation_variants() -> Vec<Variant> {
    let owned = |set: &[(&str, &str)]| set.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect();
    ABLATIONS.iter().map(|(label, set)| ((*label).to_owned(), owned(set))).collect()
}

/// The paper's law and the baselines on `s`, with default gains where the
/// scenario gives none.
fn controller_variants(s: &twinlayer_core::scenario::Scenario) -> Vec<Variant> {
    let (tl, cpl) = (&s.resolved.twin_control, &s.resolved.agent_control);
    let set = |pairs: &[(&str, &str)]| -> Vec<(String, String)> {
        pairs.iter().map(|(k, v)| ((*k).to_owned(), (*v).to_owned())).collect()
    };
    let mut tl_pid = set(&[("twin_control.law", "pid")]);
    if tl.pid.is_none() {
        tl_pid.push(("twin_control.pid".into(), "{ kp = 0.1, ki = 0.2 }".into()));
    }
    let mut both_pid = tl_pid.clone();
    both_pid.push(("agent_control.law".into(), "pid".into()));
    if cpl.pid.is_none() {
        both_pid.push(("agent_control.pid".into(), "{ kp = 0.3, ki = 0.3 }".into()));
    }
    let mut wmsr = set(&[("twin_control.law", "wmsr")]);
    if tl.wmsr.is_none() {
        wmsr.push(("twin_control.wmsr".into(), "{ trim = 1 }".into()));
    }
    let mut et = set(&[("twin_control.law", "dmfac"), ("agent_control.law", "dmfac")]);
    if tl.trigger.is_none() {
        et.push(("twin_control.trigger".into(), "0.01".into()));
    }
    vec![
        ("dmfac (paper)".into(), set(&[("twin_control.law", "dmfac"), ("agent_control.law", "dmfac")])),
        ("single-layer dmfac".into(), set(&[("twin_layer", "false")])),
        ("pid twin layer".into(), tl_pid),
        ("pid both layers".into(), both_pid),
        ("wmsr twin layer".into(), wmsr),
        ("dmfac event-triggered".into(), et),
    ]
}

/// Compares.
pub fn run(args: &CompareArgs) -> anyhow::Result<Exit> {
    let create = || crate::report::output_folder(args.out.as_deref(), "comparisons", "compare", args.force);
    // What can be refused is refused before anything is made.
    let variants = match (&args.ablation, &args.controllers) {
        (Some(scenario), _) | (_, Some(scenario)) => {
            let s = crate::source::load(&ScenarioArgs { scenario: scenario.clone(), ..ScenarioArgs::default() })?;
            let (what, variants) = match args.ablation {
                Some(_) => ("ablations", ablation_variants()),
                None => ("controllers", controller_variants(&s)),
            };
            if !args.labels.is_empty() && args.labels.len() != variants.len() {
                return Err(Invalid(format!(
                    "{} labels for the {} {what}: give one per run, comma-separated",
                    args.labels.len(),
                    variants.len()
                ))
                .into());
            }
            Some((scenario, variants))
        }
        (None, None) => None,
    };
    // The variants are simulated into the folder; run folders are read
    // before it is made, so a refused comparison leaves nothing.
    let mut out = None;
    let (folders, mut labels) = match &variants {
        Some((scenario, variants)) => {
            let dir = out.insert(create()?);
            (simulate(scenario, variants, dir)?, variants.iter().map(|v| v.0.clone()).collect())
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
            triggers: saved.scenario.followers.iter().filter_map(|f| Some((f.id, f.trigger?))).collect(),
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
    crate::report::drawn(compare::figures(out.folder(), &entries, &args.followers, &args.figures.style()))?;
    if !crate::logging::is_quiet() {
        crate::say_raw!("{table}");
    }
    crate::say!("comparison folder: {}", out.path().display());
    Ok(Exit::Ok)
}

/// Simulates each variant of `scenario` into `<out>/runs/<n>-<label>`; their folders.
fn simulate(scenario: &str, variants: &[Variant], out: &RunDir) -> anyhow::Result<Vec<PathBuf>> {
    let mut folders = Vec::new();
    for (i, (label, set)) in variants.iter().enumerate() {
        let words: Vec<&str> = label.split(|c: char| !c.is_ascii_alphanumeric()).filter(|w| !w.is_empty()).collect();
        let folder = out.path().join("runs").join(format!("{}-{}", i + 1, words.join("-")));
        let sim = SimArgs {
            scenario: ScenarioArgs { scenario: scenario.to_owned(), set: set.clone(), ..ScenarioArgs::default() },
            out: Some(folder.clone()),
            force: true,
            no_figures: true,
            ..SimArgs::default()
        };
        let quiet = crate::logging::is_quiet();
        crate::logging::set_quiet(true);
        let exit = crate::cmd::sim::run(&sim);
        crate::logging::set_quiet(quiet);
        match exit? {
            Exit::Ok | Exit::Breakdown => folders.push(folder),
            other => return Err(anyhow::anyhow!("simulating `{label}` ended with {other:?}")),
        }
    }
    Ok(folders)
}
