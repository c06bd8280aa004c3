//! What the end-to-end test binaries share: a temporary working folder per
//! test in which the real `twinlayer` executable runs, and output helpers.

#![allow(dead_code)] // each test binary uses its own part of this

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use tempfile::TempDir;
use twinlayer_bus::ipc::RunBus;

/// The binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_twinlayer");

/// A temporary working folder for one test; removed when dropped.
pub struct Work {
    dir: TempDir,
}

impl Work {
    pub fn new() -> Self {
        Self { dir: tempfile::tempdir().expect("temp dir") }
    }

    pub fn path(&self, rel: &str) -> PathBuf {
        self.dir.path().join(rel)
    }

    /// `twinlayer ARGS` in the folder, with roles started from the binary
    /// under test and no inherited log or fault settings.
    pub fn command(&self, args: &[&str]) -> Command {
        let mut c = Command::new(BIN);
        c.args(args)
            .current_dir(self.dir.path())
            .env("TWINLAYER_ROLE_EXE", BIN)
            .env_remove("TWINLAYER_LOG")
            .env_remove("TWINLAYER_FAULT");
        c
    }

    /// Runs `twinlayer ARGS` to the end.
    pub fn run(&self, args: &[&str]) -> Output {
        self.command(args).output().expect("the binary runs")
    }

    pub fn write(&self, rel: &str, text: &str) -> PathBuf {
        let p = self.path(rel);
        std::fs::write(&p, text).unwrap();
        p
    }
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

pub fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&read(p)).unwrap()
}

/// One heavy process test at a time.
static SERIAL: Mutex<()> = Mutex::new(());

/// Takes the lock that runs heavy process tests one at a time.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Starts `twinlayer ARGS` in the background, with extra environment.
pub fn start(w: &Work, args: &[&str], env: &[(&str, &str)]) -> Run {
    let mut c = w.command(args);
    for (k, v) in env {
        c.env(k, v);
    }
    let child = c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    Run { child: Some(child) }
}

/// The run id the orchestrator derives for run folder `rel`.
pub fn run_id(w: &Work, rel: &str) -> String {
    let abs = w.path(rel).canonicalize().unwrap();
    format!("{}@{}", abs.file_name().unwrap().to_string_lossy(), abs.display())
}

/// An orchestrator running in the background, killed on drop.
pub struct Run {
    child: Option<Child>,
}

impl Run {
    pub fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }

    pub fn wait(mut self) -> Output {
        self.child.take().unwrap().wait_with_output().unwrap()
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Pids of live processes whose command line mentions `needle` (zombies excluded).
pub fn processes_with(needle: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(cmd) = std::fs::read(entry.path().join("cmdline")) else { continue };
        let stat = std::fs::read_to_string(entry.path().join("stat")).unwrap_or_default();
        let zombie = stat.rsplit(')').next().is_some_and(|rest| rest.trim_start().starts_with('Z'));
        if !zombie && String::from_utf8_lossy(&cmd).contains(needle) {
            pids.push(pid);
        }
    }
    pids
}

/// Waits up to `limit` for `cond`.
pub fn eventually(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let until = Instant::now() + limit;
    while Instant::now() < until {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    cond()
}

/// Asserts that nothing of run `id` is left: no process, no shared memory, no root folder.
pub fn assert_clean(id: &str) {
    assert!(
        eventually(Duration::from_secs(3), || processes_with(id).is_empty()),
        "processes left: {:?}",
        processes_with(id)
    );
    let bus = RunBus::new(id).unwrap();
    assert_eq!(bus.shm_files(), Vec::<PathBuf>::new(), "shared memory left in /dev/shm");
    assert!(!bus.root().exists(), "{} left", bus.root().display());
}

/// Waits until the run has recorded at least one step (its members are up).
pub fn wait_until_stepping(w: &Work, run: &str) {
    // The orchestrator writes scenario.toml before starting; members are up
    // well within this, and a slow start fails the assertions below anyway.
    assert!(eventually(Duration::from_secs(20), || w.path(&format!("{run}/scenario.toml")).exists()));
    let id = run_id(w, run);
    assert!(
        eventually(Duration::from_secs(20), || processes_with(&id).len() >= 10),
        "members did not start: {:?}",
        processes_with(&id)
    );
    std::thread::sleep(Duration::from_millis(500));
}
