//! `twinlayer plot RUN_DIR`: a run folder's figures drawn again from its
//! record alone — `trajectory.csv`, `events.jsonl`, and the transient from
//! its `scenario.toml` — for a window of steps or some followers.

use std::path::PathBuf;

use clap::Args;
use twinlayer_report::figures::{self, Options};
use twinlayer_report::folder::Folder;
use twinlayer_report::run_dir::Saved;

use crate::cli::FigureArgs;
use crate::{Exit, Invalid};

/// `twinlayer plot`.
#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    /// The run folder.
    pub run_dir: PathBuf,
    /// First step shown.
    #[arg(long)]
    pub from: Option<u64>,
    /// Last step shown.
    #[arg(long)]
    pub to: Option<u64>,
    /// Only these followers, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub followers: Vec<u32>,
    /// Where the figures go (default: the run folder itself).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// How the figures look.
    #[command(flatten)]
    pub figures: FigureArgs,
    /// Which files: `svg`, `png`, `pdf`, `csv` (the data behind each
    /// figure) or `all`.
    #[arg(long, default_value = "all", value_parser = ["svg", "png", "pdf", "csv", "all"])]
    pub format: String,
}

/// Draws the figures.
pub fn run(args: &PlotArgs) -> anyhow::Result<Exit> {
    let dir = &args.run_dir;
    let Saved { scenario: s, events, .. } = Saved::read(dir)?;
    let rows = Saved::rows(dir)?;
    if let (Some(from), Some(to)) = (args.from, args.to)
        && from > to
    {
        return Err(Invalid(format!("--from {from} is after --to {to}")).into());
    }
    let known: Vec<u32> = {
        let mut ids: Vec<u32> = rows.iter().map(|r| r.id).collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    };
    if let Some(bad) = args.followers.iter().find(|f| !known.contains(f)) {
        return Err(Invalid(format!("follower {bad} has no rows in this run (followers: {known:?})")).into());
    }
    let (from, to) = (args.from.unwrap_or(0), args.to.unwrap_or(u64::MAX));
    if !rows.iter().any(|r| r.k >= from && r.k <= to) {
        return Err(Invalid("no step of the run is in the window asked for".into()).into());
    }
    // This user's own folder, writable by no one else, whatever it holds.
    let out = Folder::create(args.out.as_deref().unwrap_or(dir))?;
    let opts = Options {
        from: args.from,
        to: args.to,
        followers: (!args.followers.is_empty()).then(|| args.followers.clone()),
        formats: match args.format.as_str() {
            "svg" => vec!["svg"],
            "png" => vec!["png"],
            "pdf" => vec!["pdf"],
            "csv" => vec!["csv"],
            _ => Vec::new(),
        },
        style: args.figures.style(),
    };
    let written = figures::draw(&out, &rows, &events, s.transient, &opts)?;
    if written.is_empty() {
        return Err(Invalid("no step of the run is in the window asked for".into()).into());
    }
    for f in &written {
        crate::say!("{}", f.display());
    }
    Ok(Exit::Ok)
}
