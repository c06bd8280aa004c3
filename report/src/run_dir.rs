//! The run folder (DESIGN.md §6): created before a run, written after it.

use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use twinlayer_core::record::{self, Event, Row};

use crate::ReportError;

/// The files of a run folder.
pub mod files {
    /// The resolved scenario.
    pub const SCENARIO: &str = "scenario.toml";
    /// One row per step and follower.
    pub const TRAJECTORY: &str = "trajectory.csv";
    /// One JSON object per line.
    pub const EVENTS: &str = "events.jsonl";
    /// Metrics, theorem conditions, provenance.
    pub const SUMMARY: &str = "summary.json";
    /// The summary for a person, with the figures.
    pub const SUMMARY_MD: &str = "summary.md";
}

/// A created run folder.
#[derive(Debug, Clone)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// Creates `out`, or `runs/<name>-<UTC time>-<4 random chars>` when `None`.
    /// An existing non-empty `out` is an error unless `force`.
    pub fn create(out: Option<&Path>, name: &str, force: bool) -> Result<Self, ReportError> {
        let path = match out {
            Some(p) => p.to_path_buf(),
            None => default_path(name),
        };
        if path.is_file() {
            return Err(ReportError::Refused(format!("--out {} is a file, not a folder", path.display())));
        }
        let non_empty = fs::read_dir(&path).is_ok_and(|mut d| d.next().is_some());
        if non_empty && !force {
            return Err(ReportError::Refused(format!(
                "run folder {} exists and is not empty: choose another --out, or add --force to write into it",
                path.display()
            )));
        }
        fs::create_dir_all(&path).map_err(|source| ReportError::Io {
            what: "create run folder",
            path: path.clone(),
            source,
        })?;
        Ok(Self { path })
    }

    /// The run id: the folder's name (what `ctl ls` will show), made unique
    /// by the folder's absolute path so two folders of one name never share a bus.
    pub fn run_id(&self) -> String {
        let abs = self.path.canonicalize().unwrap_or_else(|_| self.path.clone());
        let name = abs.file_name().map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned());
        format!("{name}@{}", abs.display())
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `name` in the folder.
    pub fn write(&self, name: &str, contents: &[u8]) -> Result<(), ReportError> {
        let p = self.path.join(name);
        let mut f =
            fs::File::create(&p).map_err(|source| ReportError::Io { what: "create", path: p.clone(), source })?;
        f.write_all(contents).map_err(|source| ReportError::Io { what: "write", path: p, source })
    }

    /// Writes `trajectory.csv`.
    pub fn write_trajectory(&self, rows: &[Row]) -> Result<(), ReportError> {
        self.write(files::TRAJECTORY, record::csv(rows).as_bytes())
    }

    /// Writes `events.jsonl`.
    pub fn write_events(&self, events: &[Event]) -> Result<(), ReportError> {
        let mut out = String::new();
        for e in events {
            out.push_str(&e.to_json_line());
            out.push('\n');
        }
        self.write(files::EVENTS, out.as_bytes())
    }
}

fn default_path(name: &str) -> PathBuf {
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string().replace(['-', ':'], "");
    let tag: String = (0..4).map(|_| fastrand::alphanumeric().to_ascii_lowercase()).collect();
    PathBuf::from("runs").join(format!("{name}-{stamp}-{tag}"))
}

/// A finished run folder read back (`replay`, `plot`): its resolved scenario,
/// as text and loaded, and its events.
pub struct Saved {
    /// `scenario.toml` as written.
    pub scenario_text: String,
    /// The scenario it holds.
    pub scenario: twinlayer_core::scenario::Scenario,
    /// `events.jsonl`.
    pub events: Vec<Event>,
}

/// `name` in run folder `dir`; a missing file means `dir` is not a run folder.
pub fn read_saved_file(dir: &Path, name: &str) -> Result<String, ReportError> {
    fs::read_to_string(dir.join(name)).map_err(|e| {
        ReportError::NotARun(format!("{} is not a run folder: cannot read its {name}: {e}", dir.display()))
    })
}

impl Saved {
    /// Reads `dir`'s scenario and events; every problem names the file (and line).
    pub fn read(dir: &Path) -> Result<Self, ReportError> {
        let scenario_text = read_saved_file(dir, files::SCENARIO)?;
        let path = dir.join(files::SCENARIO);
        let scenario = twinlayer_core::scenario::load(
            &path.display().to_string(),
            &scenario_text,
            &twinlayer_core::scenario::Overrides::default(),
        )?;
        let events_path = dir.join(files::EVENTS);
        let mut events = Vec::new();
        for (n, line) in read_saved_file(dir, files::EVENTS)?.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let event: Event = serde_json::from_str(line).map_err(|e| {
                ReportError::NotARun(format!("{}:{}: not an event of twinlayer: {e}", events_path.display(), n + 1))
            })?;
            events.push(event);
        }
        Ok(Self { scenario_text, scenario, events })
    }

    /// `trajectory.csv` of `dir`, read back bit for bit.
    pub fn rows(dir: &Path) -> Result<Vec<Row>, ReportError> {
        record::parse_csv(&read_saved_file(dir, files::TRAJECTORY)?)
            .map_err(|e| ReportError::NotARun(format!("{}: {e}", dir.join(files::TRAJECTORY).display())))
    }
}
