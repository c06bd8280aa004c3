//! The run folder (DESIGN.md §6): created before a run, written after it.

use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use twinlayer_core::record::{self, Event, Row};
use twinlayer_core::sim::{Journal, JournalHandle};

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
    /// Present while the record is being written, and after a writer that
    /// was killed: the record's complete lines are valid, the summary absent.
    pub const INCOMPLETE: &str = "INCOMPLETE";
}

/// The record's files, appended to as the run goes ([`Journal`]): each
/// step's rows in one write, then the events since, so that a process killed
/// at any moment leaves whole lines (but perhaps the last) that are all valid.
/// They are made at the first append, so a run refused before it starts
/// leaves none.
pub struct FileJournal {
    dir: PathBuf,
    files: Option<(fs::File, fs::File)>,
    buf: String,
}

impl FileJournal {
    /// Marks the folder [`files::INCOMPLETE`] and starts `trajectory.csv`
    /// (its header) and `events.jsonl`.
    fn open(&mut self) -> std::io::Result<&mut (fs::File, fs::File)> {
        if self.files.is_none() {
            fs::write(
                self.dir.join(files::INCOMPLETE),
                "The record of this run is being written, or its writer was killed: every complete line of \
                 trajectory.csv and events.jsonl is valid; summary.json is written last.\n",
            )?;
            let mut trajectory = fs::File::create(self.dir.join(files::TRAJECTORY))?;
            trajectory.write_all(format!("{}\n", record::CSV_HEADER).as_bytes())?;
            let events = fs::File::create(self.dir.join(files::EVENTS))?;
            self.files = Some((trajectory, events));
        }
        Ok(self.files.as_mut().expect("just opened"))
    }
}

impl Journal for FileJournal {
    fn append(&mut self, rows: &[Row], events: &[Event]) -> std::io::Result<()> {
        let mut buf = std::mem::take(&mut self.buf);
        let (trajectory, events_file) = self.open()?;
        buf.clear();
        for r in rows {
            r.write_csv(&mut buf);
        }
        if !buf.is_empty() {
            trajectory.write_all(buf.as_bytes())?;
        }
        buf.clear();
        for e in events {
            buf.push_str(&e.to_json_line());
            buf.push('\n');
        }
        if !buf.is_empty() {
            events_file.write_all(buf.as_bytes())?;
        }
        self.buf = buf;
        Ok(())
    }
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
        Self::create_in(out, "runs", name, force)
    }

    /// As [`RunDir::create`], the default folder under `base` rather than `runs`.
    pub fn create_in(out: Option<&Path>, base: &str, name: &str, force: bool) -> Result<Self, ReportError> {
        let path = match out {
            Some(p) => p.to_path_buf(),
            None => default_path(base, name),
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

    /// Writes `name` in the folder, whole or not at all: into a temporary
    /// file beside it, synced to disk, then renamed over it.
    pub fn write(&self, name: &str, contents: &[u8]) -> Result<(), ReportError> {
        let p = self.path.join(name);
        let tmp = self.path.join(format!(".{name}.tmp"));
        let written = fs::File::create(&tmp)
            .and_then(|mut f| f.write_all(contents).and_then(|()| f.sync_all()))
            .and_then(|()| fs::rename(&tmp, &p));
        written.map_err(|source| {
            let _ = fs::remove_file(&tmp);
            ReportError::Io { what: "write", path: p, source }
        })
    }

    /// The record's journal: `trajectory.csv` (with its header) and
    /// `events.jsonl`, made at its first append, the folder marked
    /// [`files::INCOMPLETE`] from then until [`RunDir::complete`].
    pub fn journal(&self) -> JournalHandle {
        JournalHandle::new(FileJournal { dir: self.path.clone(), files: None, buf: String::new() })
    }

    /// Marks the record complete: once the journal's files and the folder
    /// are on disk (fsync), removes [`files::INCOMPLETE`], and syncs the
    /// folder again. A folder without the mark survives a power cut whole.
    pub fn complete(&self) -> Result<(), ReportError> {
        let sync = |p: PathBuf| {
            let synced = fs::File::open(&p).and_then(|f| f.sync_all());
            match synced {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    Err(ReportError::Io { what: "sync", path: p, source: e })
                }
                _ => Ok(()),
            }
        };
        sync(self.path.join(files::TRAJECTORY))?;
        sync(self.path.join(files::EVENTS))?;
        sync(self.path.clone())?;
        let p = self.path.join(files::INCOMPLETE);
        match fs::remove_file(&p) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(ReportError::Io { what: "remove", path: p, source: e });
            }
            _ => {}
        }
        sync(self.path.clone())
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

fn default_path(base: &str, name: &str) -> PathBuf {
    let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string().replace(['-', ':'], "");
    let tag: String = (0..4).map(|_| fastrand::alphanumeric().to_ascii_lowercase()).collect();
    PathBuf::from(base).join(format!("{name}-{stamp}-{tag}"))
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
    /// Whether the record is marked [`files::INCOMPLETE`]: its writer was
    /// killed (or is still writing), and its last line may be cut short.
    pub incomplete: bool,
}

/// `text` without a last line cut short (no newline at its end), when the
/// record is `incomplete`: a writer killed mid-line leaves one.
pub fn whole_lines(text: &str, incomplete: bool) -> &str {
    if incomplete && !text.ends_with('\n') { &text[..text.rfind('\n').map_or(0, |i| i + 1)] } else { text }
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
        let incomplete = dir.join(files::INCOMPLETE).exists();
        let mut events = Vec::new();
        let text = read_saved_file(dir, files::EVENTS)?;
        for (n, line) in whole_lines(&text, incomplete).lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let event: Event = serde_json::from_str(line).map_err(|e| {
                ReportError::NotARun(format!("{}:{}: not an event of twinlayer: {e}", events_path.display(), n + 1))
            })?;
            events.push(event);
        }
        Ok(Self { scenario_text, scenario, events, incomplete })
    }

    /// `trajectory.csv` of `dir`, read back bit for bit (of an incomplete
    /// record, its whole lines).
    pub fn rows(dir: &Path) -> Result<Vec<Row>, ReportError> {
        let incomplete = dir.join(files::INCOMPLETE).exists();
        let text = read_saved_file(dir, files::TRAJECTORY)?;
        record::parse_csv(whole_lines(&text, incomplete))
            .map_err(|e| ReportError::NotARun(format!("{}: {e}", dir.join(files::TRAJECTORY).display())))
    }
}
