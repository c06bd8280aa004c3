//! `twinlayer sweep`: a scenario over a grid of field values and seeds, in
//! process and in parallel; `sweep.csv`, `sweep.md` and figures in one folder.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use clap::Args;
use twinlayer_core::scenario::{self, Overrides, Scenario};
use twinlayer_core::sweep::{self, Axis};
use twinlayer_report::sweep::{About, Done};

use crate::Exit;
use crate::source;

/// `twinlayer sweep`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "Examples:\n  \
    twinlayer sweep paper --vary twin_control.gamma=0.2:1.0:0.1 --vary twin_control.lambda=0.25,0.5,1,2,4\n  \
    twinlayer sweep paper-random-dos --vary agent_control.gamma=0.4,0.8 --seeds 1..32\n  \
    twinlayer sweep paper --vary twin_layer=true,false --vary agent_control.compensator=true,false")]
pub struct SweepArgs {
    /// A scenario file, or the name of an embedded one (`twinlayer scenarios`).
    pub scenario: String,
    /// A field and its values, as PATH=VALUES: a list `0.2,0.4,0.6`, a range
    /// `START:END:STEP` (END included), or `true,false`; PATH as for `--set`
    /// (`follower[2].y0`, `follower[id=3].plant`). Several make a grid.
    #[arg(long, value_name = "PATH=VALUES", required = true, value_parser = Axis::parse)]
    pub vary: Vec<Axis>,
    /// Repeat each point over these seeds: `A..B` (both included) or `1,5,9`
    /// (default: the scenario's seed).
    #[arg(long, value_name = "SEEDS", value_parser = |s: &str| sweep::parse_seeds(s).map(Seeds))]
    pub seeds: Option<Seeds>,
    /// Points simulated at once (default: the machine's cores).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub jobs: Option<u64>,
    /// Replace the number of steps of every point.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=scenario::MAX_STEPS))]
    pub steps: Option<u64>,
    /// Set a field of every point, as for `sim --set` (repeatable).
    #[arg(long = "set", value_name = "PATH=VALUE", value_parser = crate::cli::parse_set)]
    pub set: Vec<(String, String)>,
    /// The sweep's folder (default: sweeps/<name>-<UTC time>-<4 random chars>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write into --out even if it is not empty.
    #[arg(long)]
    pub force: bool,
    /// No figures, only sweep.csv and sweep.md.
    #[arg(long)]
    pub no_figures: bool,
    /// How the figures look.
    #[command(flatten)]
    pub figures: crate::cli::FigureArgs,
}

/// `--seeds`, parsed.
#[derive(Debug, Clone)]
pub struct Seeds(pub Vec<u64>);

/// Most problems listed when points are invalid.
const SHOWN: usize = 8;

/// Runs the sweep, with a progress bar on a terminal.
pub fn run(args: &SweepArgs) -> anyhow::Result<Exit> {
    run_with(args, &source::read(&args.scenario)?, None)
}

/// What a sweep tells of its progress: `(runs done, runs planned)` after
/// each run (from the worker threads, in any order).
pub type Progress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// Runs the sweep of `source` (`args.scenario` is not read again);
/// `progress`, when given, hears of each run done instead of a progress
/// bar (the Python package's notebooks).
pub fn run_with(args: &SweepArgs, source: &source::Source, progress: Option<Progress<'_>>) -> anyhow::Result<Exit> {
    let plan = plan(source, args)?;
    let Plan { first, points, seeds, tasks, planned } = &plan;
    let dir = crate::report::output_folder(args.out.as_deref(), "sweeps", &first.name, args.force)?;
    let jobs = args.jobs.map_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()), |j| j as usize);
    let jobs = jobs.min(tasks.len()).max(1);
    let interrupted = Arc::new(AtomicBool::new(false));
    let mut handlers = Vec::new();
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        handlers.push(signal_hook::flag::register(sig, Arc::clone(&interrupted))?);
    }
    let started = Instant::now();
    let done = simulate(source, args, &plan, jobs, &interrupted, progress);
    // A process that goes on (Python's) keeps no handler of this sweep.
    for id in handlers {
        signal_hook::low_level::unregister(id);
    }
    let seconds = started.elapsed().as_secs_f64();
    let command = std::iter::once("twinlayer".to_owned())
        .chain(std::env::args_os().skip(1).map(|a| a.to_string_lossy().into_owned()))
        .collect::<Vec<_>>()
        .join(" ");
    let about = About {
        scenario: &first.name,
        command: &command,
        seeds,
        steps: first.steps,
        transient: first.transient,
        jobs,
        seconds,
        planned: *planned,
        claimed: (first.claimed.tl, first.claimed.cpl),
    };
    dir.write("sweep.csv", twinlayer_report::sweep::csv(&args.vary, &done).as_bytes())?;
    dir.write("sweep-summary.csv", twinlayer_report::sweep::summary_csv(&args.vary, &done).as_bytes())?;
    dir.write("sweep.md", twinlayer_report::sweep::markdown(&about, &args.vary, &done).as_bytes())?;
    dir.write(twinlayer_report::run_dir::files::SCENARIO, first.resolved_toml().as_bytes())?;
    // After sweep.csv and sweep.md: a figure that cannot be drawn loses nothing else.
    if !args.no_figures {
        crate::report::drawn(twinlayer_report::sweep_figures::draw(
            dir.folder(),
            &args.vary,
            &done,
            about.claimed,
            &args.figures.style(),
        ))?;
    }
    if !crate::logging::is_quiet() {
        crate::say!(
            "{} — {} runs of {planned} ({} points × {} seed{}) in {:.2} s with {jobs} jobs: {:.1} runs/s",
            first.name,
            done.len(),
            points.len(),
            seeds.len(),
            if seeds.len() == 1 { "" } else { "s" },
            seconds,
            done.len() as f64 / seconds.max(1e-9)
        );
        crate::say!("sweep folder: {}", dir.path().display());
        let stats = twinlayer_report::sweep::per_point(&done);
        if let Some(b) = twinlayer_report::sweep::best(&stats) {
            crate::say!(
                "best point with every theorem condition holding: {} (CPL bound {:.4})",
                describe(&args.vary, &b.values),
                b.cpl.map_or(f64::NAN, |s| s.mean)
            );
        }
    }
    if done.len() < *planned {
        crate::say!("interrupted: the {} runs done are written", done.len());
        return Ok(Exit::Fault);
    }
    Ok(Exit::Ok)
}

/// A sweep checked whole before any of it runs.
struct Plan {
    /// The scenario with the common overrides only: its seed is the default.
    first: Scenario,
    /// The grid's points: a value per axis.
    points: Vec<Vec<String>>,
    /// The seeds each point runs with.
    seeds: Vec<u64>,
    /// The runs, as (point, seed): each worker loads its scenario again, so
    /// a grid of 100 000 runs holds no 100 000 scenarios.
    tasks: Vec<(usize, u64)>,
    /// How many runs there are.
    planned: usize,
}

/// The sweep's runs, every point checked: a grid that leaves the valid
/// range is refused whole, with the points that leave it.
fn plan(source: &source::Source, args: &SweepArgs) -> anyhow::Result<Plan> {
    sweep::check_axes(&args.vary, args.steps.is_some())?;
    let size = sweep::grid_size(&args.vary).filter(|&n| n <= sweep::MAX_RUNS).ok_or_else(|| {
        let sizes: Vec<String> = args.vary.iter().map(|a| a.values.len().to_string()).collect();
        crate::Invalid(format!(
            "a grid of {} points is more than the {} runs a sweep takes",
            sizes.join(" × "),
            sweep::MAX_RUNS
        ))
    })?;
    let points = sweep::grid(&args.vary);
    debug_assert_eq!(points.len(), size);
    let first = load(source, args, &[], None)?;
    let seeds = args.seeds.clone().map_or_else(|| vec![first.seed], |s| s.0);
    let planned = points.len() * seeds.len();
    if planned > sweep::MAX_RUNS {
        return Err(crate::Invalid(format!(
            "{} points × {} seeds are {planned} runs, more than the {} a sweep takes",
            points.len(),
            seeds.len(),
            sweep::MAX_RUNS
        ))
        .into());
    }
    let mut tasks: Vec<(usize, u64)> = Vec::with_capacity(planned);
    let mut problems = Vec::new();
    for (i, values) in points.iter().enumerate() {
        for &seed in &seeds {
            match load(source, args, values, Some(seed)) {
                Ok(_) => tasks.push((i, seed)),
                Err(e) => problems.push(format!(
                    "{}: {}",
                    describe(&args.vary, values),
                    format!("{e:#}").trim_end().replace('\n', "\n    ")
                )),
            }
        }
    }
    if !problems.is_empty() {
        let n = problems.len();
        problems.truncate(SHOWN);
        let more = if n > SHOWN { format!("\n  … and {} more", n - SHOWN) } else { String::new() };
        return Err(crate::Invalid(format!(
            "{n} of {planned} runs of the sweep are invalid:\n  {}{more}",
            problems.join("\n  ")
        ))
        .into());
    }
    Ok(Plan { first, points, seeds, tasks, planned })
}

/// Simulates the plan's runs on `jobs` threads, with a progress bar on a
/// terminal, until they are done or `interrupted`; the runs done, in the
/// plan's order.
fn simulate(
    source: &source::Source,
    args: &SweepArgs,
    plan: &Plan,
    jobs: usize,
    interrupted: &AtomicBool,
    progress: Option<Progress<'_>>,
) -> Vec<Done> {
    let Plan { points, tasks, .. } = plan;
    let terminal = progress.is_none() && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let bar = (!crate::logging::is_quiet() && terminal).then(|| {
        let bar = indicatif::ProgressBar::new(tasks.len() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs  {per_sec}  eta {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    let results: Mutex<Vec<Option<Done>>> = Mutex::new(vec![None; tasks.len()]);
    let next = AtomicUsize::new(0);
    let finished = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                loop {
                    if interrupted.load(Ordering::Relaxed) {
                        break;
                    }
                    let t = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(point, seed)) = tasks.get(t) else { break };
                    // Validated above: the same text and overrides load the same.
                    let Ok(scenario) = load(source, args, &points[point], Some(seed)) else { continue };
                    let outcome = sweep::evaluate(&scenario);
                    let done = Done { point, values: points[point].clone(), seed, outcome };
                    results.lock().unwrap_or_else(std::sync::PoisonError::into_inner)[t] = Some(done);
                    if let Some(bar) = &bar {
                        bar.inc(1);
                    }
                    if let Some(tell) = progress {
                        tell(finished.fetch_add(1, Ordering::Relaxed) + 1, tasks.len());
                    }
                }
            });
        }
    });
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    results.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner).into_iter().flatten().collect()
}

/// The scenario at one point (and seed), validated.
fn load(source: &source::Source, args: &SweepArgs, values: &[String], seed: Option<u64>) -> anyhow::Result<Scenario> {
    let mut set = args.set.clone();
    set.extend(args.vary.iter().zip(values).map(|(a, v)| (a.path.clone(), v.clone())));
    let overrides = Overrides { steps: args.steps, seed, set };
    Ok(scenario::load(&source.name, &source.text, &overrides)?)
}

/// `gamma = 0.6, lambda = 1`.
fn describe(axes: &[Axis], values: &[String]) -> String {
    axes.iter().zip(values).map(|(a, v)| format!("{} = {v}", a.path)).collect::<Vec<_>>().join(", ")
}
