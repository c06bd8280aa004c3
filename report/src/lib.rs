//! The run folder of twinlayer (DESIGN.md §6): the record written to it, the
//! summary data and its renderings (the table printed at the end of a run,
//! `summary.md`), and the paper's figures.
//!
//! Nothing here runs anything: it turns a record ([`twinlayer_core::sim::SimOutput`]
//! rows and events) into files, and reads a folder back.
//!
//! # Layout
//!
//! - [`folder`]: a folder of this user's, every file in it made relative to
//!   it without following links (the one place output files are created).
//! - [`run_dir`]: the folder, its files, reading a finished folder back.
//! - [`summary`]: `summary.json`, the table and `summary.md`.
//! - [`figures`]: the paper's figures for every run, SVG and PNG.

mod chart;
pub mod compare;
pub mod figures;
pub mod folder;
pub mod legend;
pub mod page;
mod render;
pub mod run_dir;
pub mod summary;
pub mod sweep;
pub mod sweep_figures;
pub mod symbols;
mod text;

use std::path::PathBuf;

/// What can go wrong writing or reading a run folder.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file or folder could not be created, written or read.
    #[error("cannot {what} {}", path.display())]
    Io {
        /// What was being done (`create`, `write`, …).
        what: &'static str,
        /// To which path.
        path: PathBuf,
        /// The system's error.
        #[source]
        source: std::io::Error,
    },
    /// The folder cannot be used as asked: a file, or not empty without `--force`.
    #[error("{0}")]
    Refused(String),
    /// The folder is not a run folder, or one of its files is malformed.
    #[error("{0}")]
    NotARun(String),
    /// The folder's scenario does not load.
    #[error(transparent)]
    Scenario(#[from] twinlayer_core::scenario::ScenarioError),
    /// A figure could not be drawn.
    #[error("cannot draw {}", path.display())]
    Figure {
        /// The figure's file.
        path: PathBuf,
        /// Why.
        #[source]
        source: figures::DrawError,
    },
}

impl ReportError {
    /// Whether the user asked for something that cannot be (exit 2 in the CLI).
    pub fn is_usage(&self) -> bool {
        matches!(self, Self::Refused(_) | Self::NotARun(_) | Self::Scenario(_))
            || matches!(
                self,
                Self::Figure { source: figures::DrawError::TooSmall { .. } | figures::DrawError::TooLarge { .. }, .. }
            )
    }
}
