//! What the end-to-end test binaries share: a temporary working folder per
//! test in which the real `twinlayer` executable runs, and output helpers.
//!
//! Every test's runs live under a runs' root of their own (the folder's
//! `rt/`, by `TWINLAYER_RUNTIME_DIR`): `ctl` in a test finds only that test's
//! runs, and a `twinlayer run` of the user's (or another copy of the suite)
//! beside the suite is never seen by it.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use tempfile::TempDir;
use twinlayer_ipc::RunBus;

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

    /// The runs' root of this test's runs. On the disk's file system, as
    /// ever: with it in memory (/dev/shm), `kill_all_rounds_keep_the_trajectory`
    /// saw restored members miss the step after a round in 2 of 6 runs
    /// under load (a race of the respawn the faster files expose; see the
    /// note of 2026-12-24), which is still to be found.
    pub fn runtime_dir(&self) -> PathBuf {
        self.path("rt")
    }

    /// `twinlayer ARGS` in the folder, with roles started from the binary
    /// under test, the test's own runs' root, and no inherited log settings.
    pub fn command(&self, args: &[&str]) -> Command {
        let mut c = Command::new(BIN);
        c.args(args)
            .current_dir(self.dir.path())
            .env("TWINLAYER_ROLE_EXE", BIN)
            .env(twinlayer_ipc::registry::ROOT_ENV, self.runtime_dir())
            .env_remove("TWINLAYER_LOG");
        c
    }

    /// Runs `twinlayer ARGS` to the end.
    pub fn run(&self, args: &[&str]) -> Output {
        self.command(args).output().expect("the binary runs")
    }

    /// The keys folder of host `name` for TLS between hosts (`--keys`),
    /// issued by the test's own authority (`ca/`, made at the first call)
    /// for the addresses `addresses` it is dialled by; issued once.
    pub fn keys(&self, name: &str, addresses: &[&str]) -> String {
        if !self.path("ca/ca.pem").exists() {
            let o = self.run(&["-q", "keys", "init", "ca"]);
            assert!(o.status.success(), "keys init: {}", stderr(&o));
        }
        if !self.path(&format!("ca/{name}")).exists() {
            let mut args = vec!["-q", "keys", "issue", name, "--dir", "ca"];
            for a in addresses {
                args.extend(["--address", a]);
            }
            let o = self.run(&args);
            assert!(o.status.success(), "keys issue {name}: {}", stderr(&o));
        }
        self.path(&format!("ca/{name}")).display().to_string()
    }

    /// Runs `twinlayer ARGS` to the end as [`Work::run`] does, every file it
    /// writes limited to `bytes` (RLIMIT_FSIZE, set by `prlimit`), so that a
    /// write beyond fails with EFBIG as it would on a full disk (SIGXFSZ
    /// ignored, as the shell leaves it); None where there is no `prlimit`.
    pub fn run_with_file_limit(&self, bytes: u64, args: &[&str]) -> Option<Output> {
        Command::new("prlimit").arg("--version").output().ok()?;
        let inner = self.command(args);
        let mut c = Command::new("sh");
        c.args(["-c", "trap '' XFSZ; exec prlimit --fsize=\"$0\" -- \"$@\""]).arg(bytes.to_string());
        c.arg(inner.get_program()).args(inner.get_args()).current_dir(self.dir.path());
        for (k, v) in inner.get_envs() {
            match v {
                Some(v) => c.env(k, v),
                None => c.env_remove(k),
            };
        }
        Some(c.output().expect("sh runs"))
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

/// The start of the tests' `--hosts` runs: the paper, its members placed by
/// the test's `hosts.toml`, over keys of the test's authority (`ca/main`),
/// no figures (no test of hosts reads one). Extend it with what a run adds.
pub const PAPER_ON_HOSTS: [&str; 8] =
    ["-q", "run", "--no-figures", "paper", "--hosts", "hosts.toml", "--keys", "ca/main"];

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

/// `ctl --run RUN status --json` of the test's run `rel`, while it answers.
pub fn status(w: &Work, rel: &str) -> Option<serde_json::Value> {
    let o = w.run(&["ctl", "--run", rel, "status", "--json"]);
    if !o.status.success() {
        return None;
    }
    serde_json::from_slice(&o.stdout).ok()
}

/// The run id of run folder `rel`, from where the orchestrator wrote it:
/// `summary.json` once the run has ended, else the live run's status.
pub fn run_id(w: &Work, rel: &str) -> String {
    let summary = w.path(rel).join("summary.json");
    if summary.exists() {
        return json(&summary)["run_id"].as_str().expect("a multi-process run's summary has its run id").to_owned();
    }
    let s = status(w, rel).unwrap_or_else(|| panic!("run {rel} has no summary and does not answer ctl"));
    s["run"].as_str().unwrap().to_owned()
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

/// Asserts that nothing of the test's run `id` is left: no process, no
/// shared memory, no root folder.
pub fn assert_clean(w: &Work, id: &str) {
    assert!(
        eventually(Duration::from_secs(3), || processes_with(id).is_empty()),
        "processes left: {:?}",
        processes_with(id)
    );
    let bus = RunBus::in_root(id, &w.runtime_dir()).unwrap();
    assert_eq!(bus.shm_files(), Vec::<PathBuf>::new(), "shared memory left in /dev/shm");
    assert!(!bus.root().exists(), "{} left", bus.root().display());
}

/// Asserts that nothing of run `id` is left in the iceoryx2 namespace of
/// host `host` (a daemon of the test's on this machine) within 5 s: its
/// daemon removed it at the run's end, or, killed, when it started again.
pub fn assert_host_clean(w: &Work, id: &str, host: &str) {
    let bus = RunBus::in_root(&twinlayer_ipc::host_run_id(id, host), &w.runtime_dir()).unwrap();
    let clean = || bus.shm_files().is_empty() && !bus.root().exists();
    assert!(eventually(Duration::from_secs(5), clean), "{id} left {:?} on host {host}", bus.shm_files());
}

/// The run's namespace as the test's runs see it.
pub fn bus(w: &Work, id: &str) -> RunBus {
    RunBus::in_root(id, &w.runtime_dir()).unwrap()
}

/// Waits until the run in `rel` has recorded a step (every member is up and
/// the clock answers `ctl`).
pub fn wait_until_stepping(w: &Work, rel: &str) {
    assert!(
        eventually(Duration::from_secs(30), || status(w, rel).is_some_and(|s| s["step"].as_u64() >= Some(1))),
        "run {rel} did not start stepping"
    );
}

/// Waits until the run in `rel` has recorded step `k`.
pub fn wait_for_step(w: &Work, rel: &str, k: u64) {
    assert!(
        eventually(Duration::from_secs(60), || status(w, rel).is_some_and(|s| s["step"].as_u64() >= Some(k))),
        "run {rel} did not reach step {k}"
    );
}

/// The pid and incarnation of `member` in the live run `rel`.
pub fn member_of(w: &Work, rel: &str, member: &str) -> Option<(u32, u32)> {
    let s = status(w, rel)?;
    s["members"]
        .as_array()?
        .iter()
        .find(|m| m["member"] == member)
        .map(|m| (m["pid"].as_u64().unwrap() as u32, m["incarnation"].as_u64().unwrap() as u32))
}

/// A `twinlayer host` daemon of the test's, killed on drop.
pub struct Daemon {
    pub child: Child,
    /// Where it listens.
    pub endpoint: String,
    /// Its log, kept to be printed if the test fails.
    log: std::sync::Arc<Mutex<String>>,
}

impl Daemon {
    /// Starts `cmd` (a `twinlayer host --listen ENDPOINT …` command) and
    /// returns once the daemon says it is up.
    pub fn spawn(mut cmd: Command, endpoint: String) -> Self {
        let mut child = cmd.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
        let mut said = std::io::BufReader::new(child.stderr.take().unwrap());
        let mut line = String::new();
        let mut log = String::new();
        while !line.contains("host daemon up") {
            line.clear();
            let n = std::io::BufRead::read_line(&mut said, &mut line).unwrap();
            log.push_str(&line);
            assert!(n > 0, "the daemon ended: {log}");
        }
        // Keep reading its log, so that it never blocks on a full pipe.
        let kept = std::sync::Arc::new(Mutex::new(log));
        let to = std::sync::Arc::clone(&kept);
        std::thread::spawn(move || {
            let mut line = String::new();
            while std::io::BufRead::read_line(&mut said, &mut line).is_ok_and(|n| n > 0) {
                to.lock().unwrap_or_else(|e| e.into_inner()).push_str(&line);
                line.clear();
            }
        });
        Self { child, endpoint, log: kept }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        // A failing test shows what its daemons said (the last 200 lines).
        if std::thread::panicking() {
            let log = self.log.lock().unwrap_or_else(|e| e.into_inner());
            let lines: Vec<&str> = log.lines().collect();
            let tail = lines[lines.len().saturating_sub(200)..].join("\n");
            eprintln!("--- the log of the daemon on {} ---\n{tail}", self.endpoint);
        }
    }
}

/// A local user made for a test (as root, by `useradd`), removed on drop
/// with what its commands left.
pub struct OtherUser {
    name: String,
    pub uid: u32,
    gid: u32,
}

impl OtherUser {
    /// A user for a test, or None (saying why the test skips) when this is
    /// not root or there is no `useradd`.
    pub fn for_test() -> Option<Self> {
        if !rustix::process::geteuid().is_root() {
            eprintln!("skipped: a second local user is made as root");
            return None;
        }
        let other = Self::create();
        if other.is_none() {
            eprintln!("skipped: no useradd here");
        }
        other
    }

    /// The user, or None where there is no `useradd`.
    pub fn create() -> Option<Self> {
        // One per test: tests that run at once must not share (nor remove) a user.
        static MADE: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = MADE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let name = format!("tlother{}x{n}", std::process::id());
        let made = Command::new("useradd")
            .args(["--system", "--no-create-home", "--user-group", "--shell", "/usr/sbin/nologin", &name])
            .status()
            .ok()?;
        assert!(made.success(), "useradd {name} failed");
        let id = |flag: &str| -> u32 {
            let o = Command::new("id").args([flag, &name]).output().unwrap();
            String::from_utf8_lossy(&o.stdout).trim().parse().unwrap()
        };
        let (uid, gid) = (id("-u"), id("-g"));
        Some(Self { name, uid, gid })
    }

    /// `program args` as this user, with a bare environment.
    pub fn command(&self, program: &str, args: &[&str]) -> Command {
        use std::os::unix::process::CommandExt as _;
        let mut c = Command::new(program);
        c.args(args).env_clear().env("PATH", "/usr/sbin:/usr/bin:/sbin:/bin").uid(self.uid).gid(self.gid);
        c.current_dir("/");
        c
    }
}

impl Drop for OtherUser {
    fn drop(&mut self) {
        for parent in ["/tmp", "/dev/shm"] {
            let _ = std::fs::remove_dir_all(format!("{parent}/twinlayer-{}", self.uid));
        }
        // Whatever it made in /dev/shm (nothing, if all went well).
        let _ = Command::new("find")
            .args(["/dev/shm", "-maxdepth", "1", "-user", &self.uid.to_string(), "-delete"])
            .status();
        let _ = Command::new("userdel").arg(&self.name).status();
    }
}
