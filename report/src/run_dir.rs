//! The run folder (DESIGN.md §6): created before a run, written after it.

use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use twinlayer_core::record::{self, Event, Row};
use twinlayer_core::sim::{Journal, JournalHandle};

use crate::ReportError;
use crate::folder::Folder;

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
    /// Which member ran on which other host (`run --hosts`).
    pub const PLACEMENT: &str = "placement.toml";
    /// Agents whose plant was a Python function (`run --python-plant`).
    pub const PYTHON_PLANTS: &str = "python-plants.toml";

    /// The files twinlayer writes into a folder (a run's, a sweep's, a
    /// comparison's, figures), which `--force` removes before writing there.
    const OUTPUTS: [&str; 21] = [
        SCENARIO,
        TRAJECTORY,
        EVENTS,
        SUMMARY,
        SUMMARY_MD,
        INCOMPLETE,
        PLACEMENT,
        PYTHON_PLANTS,
        "sweep.csv",
        "sweep.md",
        "compare.md",
        "compare.csv",
        "sweep-summary.csv",
        // The data behind the figures.
        "fig-tl.csv",
        "fig-tl-error.csv",
        "fig-cpl.csv",
        "fig-cpl-error.csv",
        "fig-estimates.csv",
        "fig-events.csv",
        "compare-tl.csv",
        "compare-cpl.csv",
    ];

    /// Whether `name` is a file twinlayer writes: one of the record's,
    /// sweep's or comparison's files, a figure (`fig-*`, `sweep-*`,
    /// `compare-*` as SVG, PNG or PDF), or the temporary file of one
    /// (`.NAME.*.tmp`).
    pub fn is_output(name: &str) -> bool {
        let stem = |n: &str| {
            OUTPUTS.contains(&n)
                || ["fig-", "sweep-", "compare-"].iter().any(|p| n.starts_with(p))
                    && [".svg", ".png", ".pdf"].iter().any(|e| n.ends_with(e))
        };
        match name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) {
            // `.NAME.tmp` (before) or `.NAME.XXXXXX.tmp`.
            Some(inner) => stem(inner) || inner.rsplit_once('.').is_some_and(|(n, _)| stem(n)),
            None => stem(name),
        }
    }
}

/// The record's files, appended to as the run goes ([`Journal`]): each
/// step's rows in one write, then the events since, so that a process killed
/// at any moment leaves whole lines (but perhaps the last) that are all valid.
/// They are made at the first append, so a run refused before it starts
/// leaves none. A write that fails (a full disk) is cut back to the lines
/// written before it, so the record stops on a whole line.
pub struct FileJournal {
    folder: Arc<Folder>,
    files: Option<[Appended; 2]>,
    buf: String,
}

/// A file of the journal and how much of it holds whole lines.
struct Appended {
    file: fs::File,
    whole: u64,
}

impl Appended {
    /// Appends `bytes`, or, when that fails part way, cuts the file back to
    /// its whole lines.
    fn append(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self.file.write_all(bytes) {
            Ok(()) => {
                self.whole += bytes.len() as u64;
                Ok(())
            }
            Err(e) => {
                let _ = self.file.set_len(self.whole);
                Err(e)
            }
        }
    }
}

impl FileJournal {
    /// Marks the folder [`files::INCOMPLETE`] and starts `trajectory.csv`
    /// (its header) and `events.jsonl`.
    fn open(&mut self) -> std::io::Result<&mut [Appended; 2]> {
        if self.files.is_none() {
            self.folder.replace(files::INCOMPLETE)?.write_all(
                b"The record of this run is being written, or its writer was stopped or killed: every complete \
                  line of trajectory.csv and events.jsonl is valid; the summary and the figures are written last, \
                  and then this file is removed.\n",
            )?;
            let open = |name| self.folder.replace(name).map(|file| Appended { file, whole: 0 });
            let mut trajectory = open(files::TRAJECTORY)?;
            let events = open(files::EVENTS)?;
            trajectory.append(format!("{}\n", record::CSV_HEADER).as_bytes())?;
            self.files = Some([trajectory, events]);
        }
        Ok(self.files.as_mut().expect("just opened"))
    }
}

impl Journal for FileJournal {
    fn append(&mut self, rows: &[Row], events: &[Event]) -> std::io::Result<()> {
        let mut buf = std::mem::take(&mut self.buf);
        let [trajectory, events_file] = self.open()?;
        buf.clear();
        for r in rows {
            r.write_csv(&mut buf);
        }
        if !buf.is_empty() {
            trajectory.append(buf.as_bytes())?;
        }
        buf.clear();
        for e in events {
            buf.push_str(&e.to_json_line());
            buf.push('\n');
        }
        if !buf.is_empty() {
            events_file.append(buf.as_bytes())?;
        }
        self.buf = buf;
        Ok(())
    }
}

/// A created run folder (or a sweep's, a comparison's): a [`Folder`] of
/// this user's, its files written relative to it.
#[derive(Debug, Clone)]
pub struct RunDir {
    folder: Arc<Folder>,
}

impl RunDir {
    /// Creates `out`, or `runs/<name>-<UTC time>-<4 random chars>` when `None`.
    /// An existing non-empty `out` is an error unless `force`.
    pub fn create(out: Option<&Path>, name: &str, force: bool) -> Result<Self, ReportError> {
        Self::create_in(out, "runs", name, force)
    }

    /// As [`RunDir::create`], the default folder under `base` rather than `runs`.
    /// The folder must be this user's and writable by no one else ([`Folder`]).
    pub fn create_in(out: Option<&Path>, base: &str, name: &str, force: bool) -> Result<Self, ReportError> {
        let path = match out {
            Some(p) => p.to_path_buf(),
            None => default_path(base, name),
        };
        let folder = Folder::create(&path)?;
        if !force && !folder.names()?.is_empty() {
            return Err(ReportError::Refused(format!(
                "run folder {} exists and is not empty: choose another --out, or add --force to write into it",
                path.display()
            )));
        }
        Ok(Self { folder: Arc::new(folder) })
    }

    /// The run id: the folder's name (what `ctl ls` will show), made unique
    /// by the folder's absolute path so two folders of one name never share a bus.
    pub fn run_id(&self) -> String {
        let path = self.path();
        let abs = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
        let name = abs.file_name().map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned());
        format!("{name}@{}", abs.display())
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        self.folder.path()
    }

    /// The folder, to write other files into.
    pub fn folder(&self) -> &Folder {
        &self.folder
    }

    /// Removes what an earlier run of twinlayer wrote here ([`files::is_output`]),
    /// for `--force`: links among them are removed, not followed; other files are kept.
    pub fn remove_earlier_output(&self) -> Result<(), ReportError> {
        for name in self.folder.names()? {
            let Some(text) = name.to_str() else { continue };
            if files::is_output(text) && self.folder.has_file(&name) {
                self.folder.remove(&name).map_err(|source| self.folder.error("remove", text, source))?;
            }
        }
        Ok(())
    }

    /// Removes the files written for a run that was refused before its
    /// record began (no [`files::INCOMPLETE`]): the scenario and the
    /// placement; and the folder itself when this run made it and it is
    /// empty then. A retry then finds the folder as it was.
    pub fn discard_unstarted(&self) {
        if self.folder.has_file(files::INCOMPLETE) {
            return;
        }
        for name in [files::SCENARIO, files::PLACEMENT] {
            let _ = self.folder.remove(name);
        }
        if self.folder.was_made() && self.folder.names().is_ok_and(|n| n.is_empty()) {
            let _ = fs::remove_dir(self.path());
        }
    }

    /// Writes `name` in the folder, whole or not at all ([`Folder::write`]).
    pub fn write(&self, name: &str, contents: &[u8]) -> Result<(), ReportError> {
        self.folder.write(name, contents)
    }

    /// The record's journal: `trajectory.csv` (with its header) and
    /// `events.jsonl`, made at its first append, the folder marked
    /// [`files::INCOMPLETE`] from then until [`RunDir::complete`].
    pub fn journal(&self) -> JournalHandle {
        JournalHandle::new(FileJournal { folder: Arc::clone(&self.folder), files: None, buf: String::new() })
    }

    /// Marks the record complete: once the journal's files and the folder
    /// are on disk (fsync), removes [`files::INCOMPLETE`], and syncs the
    /// folder again. A folder without the mark survives a power cut whole.
    pub fn complete(&self) -> Result<(), ReportError> {
        self.folder.sync_file(files::TRAJECTORY)?;
        self.folder.sync_file(files::EVENTS)?;
        self.folder.sync()?;
        self.folder.remove(files::INCOMPLETE).map_err(|e| self.folder.error("remove", files::INCOMPLETE, e))?;
        self.folder.sync()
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
        let incomplete = dir.join(files::INCOMPLETE).exists();
        let events = Self::events(dir)?;
        Ok(Self { scenario_text, scenario, events, incomplete })
    }

    /// `events.jsonl` of `dir` (of an incomplete record, its whole lines).
    pub fn events(dir: &Path) -> Result<Vec<Event>, ReportError> {
        let events_path = dir.join(files::EVENTS);
        let incomplete = dir.join(files::INCOMPLETE).exists();
        let text = read_saved_file(dir, files::EVENTS)?;
        let mut events = Vec::new();
        for (n, line) in whole_lines(&text, incomplete).lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let event: Event = serde_json::from_str(line).map_err(|e| {
                ReportError::NotARun(format!("{}:{}: not an event of twinlayer: {e}", events_path.display(), n + 1))
            })?;
            events.push(event);
        }
        Ok(events)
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

#[cfg(test)]
mod tests {
    use super::files::is_output;

    /// Guards what `--force` removes: the files twinlayer writes and their
    /// temporary files, and nothing else of the user's.
    #[test]
    fn outputs_are_twinlayers_files_only() {
        for name in [
            "trajectory.csv",
            "INCOMPLETE",
            "placement.toml",
            "python-plants.toml",
            "fig-tl.svg",
            "fig-estimates.pdf",
            "sweep-heat-cpl.png",
            "compare.csv",
            "fig-cpl.csv",
            "fig-events.csv",
            "sweep-summary.csv",
            ".summary.json.tmp",
            ".summary.md.a1B2c3.tmp",
            ".fig-cpl.png.xyzxyz.tmp",
        ] {
            assert!(is_output(name), "{name}");
        }
        // Every figure's data, as the figures write it.
        for stem in crate::figures::FIGURES {
            assert!(is_output(&format!("{stem}.csv")), "{stem}.csv");
        }
        assert!(is_output(crate::figures::EVENTS_CSV));
        for name in [
            "notes.txt",
            "fig-notes.txt",
            "fig-mine.csv",
            "my.svg",
            "trajectory.csv.bak",
            ".notes.tmp",
            ".fig-.tmp",
            "runs",
        ] {
            assert!(!is_output(name), "{name}");
        }
    }
}
