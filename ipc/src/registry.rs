//! The running systems of this user (DESIGN.md §4): each orchestrator writes
//! a [`RunInfo`] into its run's private folder under the runs' root
//! ([`crate::root_base`]), owner-only like the run's shared memory, so
//! only the user who started a run finds it. `twinlayer ctl`, the monitor and
//! a hand-started joiner find runs here, by run id, folder name or path.
//!
//! The root can be moved with [`ROOT_ENV`]: the tests give every test its
//! own, so that a run of the user's beside the suite is never found by it
//! (and the other way round).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{RunBus, root_base};

/// Environment variable that moves the runs' root folder (default: see
/// [`crate::root_base`]). Runs under different roots never see each other.
pub const ROOT_ENV: &str = "TWINLAYER_RUNTIME_DIR";

/// What `ctl ls` (and a joining process) finds of a run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunInfo {
    /// The run id.
    pub run: String,
    /// The run folder.
    pub folder: String,
    /// The scenario's name.
    pub scenario: String,
    /// The orchestrator's process id.
    pub pid: u32,
    /// The grant window W.
    pub window: u64,
    /// The other hosts its members were placed on at start (`run --hosts`).
    #[serde(default)]
    pub hosts: Vec<String>,
}

/// The file in a run's private folder that holds its [`RunInfo`].
pub const RUN_INFO: &str = "run.json";

/// The scenario in force from epoch `epoch` on, in the run's private folder.
pub fn epoch_scenario_path(bus: &RunBus, epoch: u64) -> PathBuf {
    bus.root().join(format!("scenario-{epoch}.toml"))
}

/// Whether process `pid` is alive: it exists and is not a zombie.
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state is the field after the command name in parentheses.
        Ok(stat) => !stat.rsplit(')').next().is_some_and(|rest| rest.trim_start().starts_with(['Z', 'X'])),
        Err(_) => false,
    }
}

/// Registers `info` for `ctl`: written owner-only into the run's folder.
pub fn register(bus: &RunBus, info: &RunInfo) -> std::io::Result<PathBuf> {
    use std::os::unix::fs::PermissionsExt as _;
    let path = bus.root().join(RUN_INFO);
    let json = serde_json::to_string(info).map_err(std::io::Error::other)?;
    std::fs::write(&path, json)?;
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))?;
    Ok(path)
}

/// The running systems of this user: those whose orchestrator is alive.
pub fn running() -> Vec<RunInfo> {
    let mut runs: Vec<RunInfo> = std::fs::read_dir(root_base())
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| std::fs::read_to_string(e.path().join(RUN_INFO)).ok())
        .filter_map(|text| serde_json::from_str::<RunInfo>(&text).ok())
        .filter(|r| alive(r.pid))
        .collect();
    runs.sort_by(|a, b| a.run.cmp(&b.run));
    runs
}

/// Why no single run was found.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FindError {
    /// Nothing is running.
    #[error("no twinlayer run is running (start one with `twinlayer run`)")]
    NoneRunning,
    /// Nothing is running, so not the one named.
    #[error("no twinlayer run is running, so none is `{0}`")]
    NoneRunningNamed(String),
    /// Several are running and none was named.
    #[error("{} runs are running; choose one with --run:\n{}", .0.len(), list(.0))]
    Ambiguous(Vec<String>),
    /// None of the running runs is the one named.
    #[error("no running run is `{wanted}`; running:\n{}", list(.running))]
    NoSuchRun {
        /// What was named.
        wanted: String,
        /// The folders of the runs that are running.
        running: Vec<String>,
    },
    /// The name fits several runs.
    #[error("`{wanted}` names several runs; give the folder's path:\n{}", list(.matches))]
    SeveralMatch {
        /// What was named.
        wanted: String,
        /// The folders it fits.
        matches: Vec<String>,
    },
}

impl FindError {
    /// Whether the user named something wrong (rather than nothing running).
    pub fn is_usage(&self) -> bool {
        matches!(self, Self::Ambiguous(_) | Self::NoSuchRun { .. } | Self::SeveralMatch { .. })
    }
}

fn list(folders: &[String]) -> String {
    folders.iter().map(|f| format!("  {f}")).collect::<Vec<_>>().join("\n")
}

/// The run `wanted` names (its id, its folder's name or path), or the only one.
pub fn find(wanted: Option<&str>) -> Result<RunInfo, FindError> {
    let runs = running();
    let folders = |runs: &[RunInfo]| runs.iter().map(|r| r.folder.clone()).collect::<Vec<_>>();
    let Some(w) = wanted else {
        return match runs.len() {
            0 => Err(FindError::NoneRunning),
            1 => Ok(runs.into_iter().next().expect("one run")),
            _ => Err(FindError::Ambiguous(folders(&runs))),
        };
    };
    let canonical = std::fs::canonicalize(w).ok().map(|p| p.display().to_string());
    let matches: Vec<RunInfo> = runs
        .iter()
        .filter(|r| {
            r.run == w
                || Path::new(&r.folder).file_name().is_some_and(|n| n == w)
                || canonical.as_deref() == Some(r.folder.as_str())
        })
        .cloned()
        .collect();
    match matches.len() {
        1 => Ok(matches.into_iter().next().expect("one run")),
        0 if runs.is_empty() => Err(FindError::NoneRunningNamed(w.to_owned())),
        0 => Err(FindError::NoSuchRun { wanted: w.to_owned(), running: folders(&runs) }),
        _ => Err(FindError::SeveralMatch { wanted: w.to_owned(), matches: folders(&matches) }),
    }
}
