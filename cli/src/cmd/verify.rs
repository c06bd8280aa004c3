//! `twinlayer verify RUN_DIR`: re-runs a run folder's scenario with its
//! recorded changes, in process, and says whether every byte of its
//! `trajectory.csv` agrees — the check a reader of a paper can make of a
//! folder someone sent them.

use std::path::PathBuf;

use clap::Args;
use twinlayer_core::record;
use twinlayer_report::run_dir::{Saved, files, read_saved_file, whole_lines};

use crate::Exit;
use crate::cmd::replay::{recorded_changes, rerun};

/// `twinlayer verify`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "Example:\n  twinlayer verify runs/paper-20261215T093000Z-ab12")]
pub struct VerifyArgs {
    /// The run folder (of `sim`, `run` or `replay`).
    pub run_dir: PathBuf,
}

/// Verifies; exit 0 when every byte agrees, 1 when not.
pub fn run(args: &VerifyArgs) -> anyhow::Result<Exit> {
    let dir = &args.run_dir;
    let saved = Saved::read(dir)?;
    let recorded = read_saved_file(dir, files::TRAJECTORY)?;
    let changes = recorded_changes(&saved.events).len();
    let out = rerun(dir, &saved, None)?;
    let again = record::csv(&out.rows);
    // An incomplete record is compared as far as its whole lines go.
    let whole = whole_lines(&recorded, saved.incomplete);
    // A writer killed mid-step leaves some rows of the step after the last
    // complete one: the re-run stops before them, and they are not compared.
    let cut_short = if saved.incomplete && whole.starts_with(&again) { whole.len() - again.len() } else { 0 };
    let whole = &whole[..whole.len() - cut_short];
    let lines = whole.lines().count();
    let what = if saved.incomplete {
        format!(
            " (an incomplete record: its whole lines{})",
            if cut_short > 0 { ", but for the rows of a step cut short" } else { "" }
        )
    } else {
        String::new()
    };
    if again.as_bytes() == whole.as_bytes() {
        crate::say!(
            "{}: every byte of trajectory.csv agrees{what}: {lines} lines, steps 0 to {}, {} recorded changes",
            dir.display(),
            out.last_step,
            changes
        );
        return Ok(Exit::Ok);
    }
    let differs = whole.lines().zip(again.lines()).position(|(a, b)| a != b);
    let line = differs.map_or_else(|| whole.lines().count().min(again.lines().count()) + 1, |i| i + 1);
    let show = |text: &str| text.lines().nth(line - 1).unwrap_or("(no such line)").to_owned();
    eprintln!(
        "{}: trajectory.csv differs from a re-run of its scenario{what}, first at line {line}:\n  recorded: {}\n  re-run:   {}\n({} lines recorded, {} re-run)",
        dir.display(),
        show(whole),
        show(&again),
        lines,
        again.lines().count()
    );
    Ok(Exit::Failure)
}
