//! The multi-process runtime (DESIGN.md §2–4): the orchestrator creates the
//! run's services, spawns one OS process per role, runs the lockstep clock,
//! and records the run from the members' done + state messages.
//!
//! The clock, per step k: `Tick{k}` to every member; every member answers
//! `Done{k, state}`; the orchestrator assembles the system's state after k,
//! records it with the same [`Recorder`] as the in-process sim, and ticks k+1.
//! The data path between members never passes through here.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use tracing::{debug, info, warn};
use twinlayer_bus::ipc::{IpcEndpoint, Limits, RunBus, create_services};
use twinlayer_bus::mailbox::{Mailbox, WaitError};
use twinlayer_bus::msg::{Kind, Member, Message, Role};
use twinlayer_bus::wire::Wire;
use twinlayer_core::scenario::Scenario;
use twinlayer_core::sim::{Recorder, Sim, SimOutput, SystemState};

mod live;
mod process;
pub use live::{ChaosSpec, FaultTimes, RUN_INFO, RunInfo, epoch_scenario_path};
use process::Process;
pub use process::alive;

/// Environment variable naming the executable to start roles with (tests set
/// it to the built binary: in a test, the current executable is the harness).
pub const ROLE_EXE_ENV: &str = "TWINLAYER_ROLE_EXE";

/// How a run is driven.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Steps per second of wall time (`None`: as fast as possible).
    pub rate: Option<f64>,
    /// The longest a step may take before the run is stopped.
    pub step_deadline: Duration,
    /// The longest start-up (every member's hello) may take.
    pub startup_timeout: Duration,
    /// Show a progress bar.
    pub progress: bool,
    /// Grant window W: members may run up to W steps ahead of the record (1: strict lockstep).
    pub window: u64,
    /// What to do when a member dies or misses the step deadline.
    pub on_fault: FaultPolicy,
    /// Kill a random member every so many steps.
    pub chaos: Option<ChaosSpec>,
    /// Serve `twinlayer ctl` (off for benchmarks).
    pub control: bool,
}

/// What the orchestrator does when a member dies or misses a deadline (DESIGN.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FaultPolicy {
    /// Start it again with a new incarnation from its state after the last
    /// recorded step; it redoes the step, and the trajectory is unchanged.
    Respawn,
    /// End the run with an error (exit 4), keeping the steps before.
    Stop,
    /// Drop the follower (its twin and agent) at the step: the topology
    /// shrinks (a new epoch, recorded, so `replay` drops it too) and the run
    /// goes on; the leader and the adversary are respawned instead.
    Drop,
}

/// How often one member may be respawned at one step before the run gives up
/// (a member that dies at the same step every time will not stop dying).
const RESPAWNS_PER_STEP: u32 = 3;

/// What a multi-process run produced.
pub struct Outcome {
    /// The record, exactly as the sim would have made it.
    pub out: SimOutput,
    /// Processes that took part, the orchestrator included.
    pub processes: usize,
    /// Why the run stopped before its last step (not a breakdown), if it did.
    pub stopped: Option<String>,
    /// Wall time from the first process spawned to every member's hello.
    pub startup: Duration,
    /// Wall time of the stepping loop alone (what steps/s is measured on).
    pub stepping: Duration,
    /// Voluntary context switches (wake-ups after a blocking wait) of every
    /// process, the orchestrator included, during the stepping loop.
    pub wakeups: u64,
    /// Why the run ended early at a user's request (`ctl stop`), if it did.
    pub stopped_by_user: Option<String>,
    /// Latencies of the faults the orchestrator caused (`ctl kill`, chaos).
    pub fault_times: FaultTimes,
}

/// The executable that runs roles: `$TWINLAYER_ROLE_EXE`, else this one.
pub fn role_exe() -> anyhow::Result<PathBuf> {
    match std::env::var_os(ROLE_EXE_ENV) {
        Some(p) => Ok(PathBuf::from(p)),
        None => std::env::current_exe().context("cannot find the twinlayer executable to start roles with"),
    }
}

/// Every member of a run of `s`, the orchestrator first.
pub fn members(s: &Scenario) -> Vec<Member> {
    let mut m = vec![Member::ORCHESTRATOR, Member::LEADER, Member::ATTACKER];
    if s.twin_layer {
        m.extend(s.topology.ids().iter().map(|&id| Member::twin(id)));
    }
    m.extend(s.topology.ids().iter().map(|&id| Member::agent(id)));
    m
}

/// The longest payload any member of `s` sends, in f64 values.
pub fn max_payload(s: &Scenario) -> usize {
    // With room for followers that join.
    payload(s.topology.max_in_degree() + 1 + JOIN_ROOM, s.len() + JOIN_ROOM).max(16)
}

/// The longest payload `s` needs as it is.
pub fn payload_needed(s: &Scenario) -> usize {
    payload(s.topology.max_in_degree() + 1, s.len())
}

/// A delivery holds a value and a flag per link (the leader's included); the
/// attacker's state k, dos and χ per follower.
fn payload(links: usize, followers: usize) -> usize {
    (2 * links).max(2 + followers)
}

/// How many followers may join a running system beyond its scenario's.
pub const JOIN_ROOM: usize = 8;

struct Proc {
    member: Member,
    incarnation: u32,
    child: Process,
}

/// Children of the orchestrator, killed if still running when dropped.
struct Children {
    procs: Vec<Proc>,
}

impl Children {
    /// The first child that has exited, with its status.
    fn exited(&mut self) -> Option<(Member, u32, String)> {
        self.procs.iter_mut().find_map(|p| p.child.exited().map(|status| (p.member, p.child.id(), status)))
    }

    /// Whether `m` runs in a process started by hand.
    fn is_external(&self, m: Member) -> bool {
        self.procs.iter().any(|p| p.member == m && matches!(p.child, Process::External { .. }))
    }

    /// Whether some child has exited.
    fn any_exited(&mut self) -> bool {
        self.exited().is_some()
    }

    /// Waits up to `grace` for every child to exit, then kills the rest.
    fn reap(&mut self, grace: Duration) {
        let until = Instant::now() + grace;
        loop {
            let running = self.procs.iter_mut().map(|p| p.child.exited()).filter(Option::is_none).count();
            if running == 0 || Instant::now() >= until {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        for p in &mut self.procs {
            if p.child.exited().is_none() {
                warn!(member = %p.member, pid = p.child.id(), "did not exit after stop; killed");
                let _ = p.child.kill();
            }
            p.child.wait();
        }
        self.procs.clear();
    }
}

fn voluntary_switches_of(status: &str) -> u64 {
    status
        .lines()
        .find_map(|l| l.strip_prefix("voluntary_ctxt_switches:"))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0)
}

impl Children {
    /// Voluntary context switches so far of the children and this process
    /// (Linux `/proc`; 0 where unavailable).
    fn voluntary_switches(&self) -> u64 {
        let own = std::fs::read_to_string("/proc/self/status").map_or(0, |s| voluntary_switches_of(&s));
        own + self
            .procs
            .iter()
            .map(|p| {
                std::fs::read_to_string(format!("/proc/{}/status", p.child.id()))
                    .map_or(0, |s| voluntary_switches_of(&s))
            })
            .sum::<u64>()
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.reap(Duration::from_millis(0));
    }
}

/// How a member process is started.
#[derive(Debug, Clone, Copy)]
struct Spawn {
    window: u64,
    incarnation: u32,
    epoch: u64,
}

fn spawn(exe: &Path, run_id: &str, scenario_path: &Path, member: Member, how: Spawn) -> anyhow::Result<Child> {
    use std::os::unix::process::CommandExt as _;
    let mut cmd = Command::new(exe);
    cmd.arg(member.role.name()).arg("--run").arg(run_id).arg("--scenario").arg(scenario_path);
    cmd.arg("--window").arg(how.window.to_string()).arg("--incarnation").arg(how.incarnation.to_string());
    if how.epoch > 0 {
        cmd.arg("--epoch").arg(how.epoch.to_string());
    }
    if matches!(member.role, Role::Twin | Role::Agent) {
        cmd.arg("--id").arg(member.id.to_string());
    }
    // A process group of its own: a terminal's Ctrl-C reaches the orchestrator
    // only, which then stops everyone in order.
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::inherit()).process_group(0);
    cmd.spawn().with_context(|| format!("cannot start {member} with {}", exe.display()))
}

/// Why waiting for members stopped.
enum Stop {
    Fault(String),
}

/// Runs `scenario` (resolved and saved at `scenario_path`) as one process per
/// role under run id `run_id`, until its last step, a breakdown, a fault or
/// an interrupt.
pub fn run(
    scenario: &Scenario,
    run_id: &str,
    scenario_path: &Path,
    opts: &RunOptions,
    interrupted: &Arc<AtomicBool>,
) -> anyhow::Result<Outcome> {
    let folder = scenario_path.parent().unwrap_or(scenario_path).display().to_string();
    let cleaned = RunBus::clean_stale_runs();
    if !cleaned.is_empty() {
        info!(runs = cleaned.len(), "removed shared memory left by killed runs");
    }
    let members = members(scenario);
    // About 5 descriptors per peer in the clock and in the attacker (DESIGN.md §8).
    let want = (members.len() as u64) * 8 + 256;
    if let Ok(got) = rlimit::increase_nofile_limit(want)
        && got < want
    {
        warn!(limit = got, wanted = want, "the open-file limit is low for this many processes");
    }
    // A child's exit interrupts the orchestrator's blocking waits (a socket
    // receive with a timeout returns EINTR on any handled signal, SA_RESTART or
    // not), so a dead member is noticed at once rather than at the next poll,
    // whose timeout the kernel rounds up to its tick (4–8 ms measured here).
    // The flag closes the race of an exit just before a wait blocks.
    let child_exited = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGCHLD, Arc::clone(&child_exited))
        .context("cannot install the SIGCHLD handler")?;
    let bus = RunBus::new(run_id)?;
    if bus.in_use() {
        anyhow::bail!("run {run_id} is in use by live processes: choose another --out");
    }
    // Whatever an earlier run of this id left (no process of it is alive).
    bus.clean_dead_nodes();
    bus.remove_files();
    let info = RunInfo {
        run: run_id.to_owned(),
        folder,
        scenario: scenario.name.clone(),
        pid: std::process::id(),
        window: opts.window,
    };
    let result = run_on(scenario, &bus, &members, info, scenario_path, opts, interrupted, child_exited);
    bus.remove_files();
    let leftover = bus.shm_files();
    if !leftover.is_empty() {
        warn!(files = leftover.len(), "shared memory of the run is still present after clean-up");
    }
    result
}

#[allow(clippy::too_many_arguments)]
fn run_on(
    scenario: &Scenario,
    bus: &RunBus,
    members: &[Member],
    info: RunInfo,
    scenario_path: &Path,
    opts: &RunOptions,
    interrupted: &Arc<AtomicBool>,
    child_exited: Arc<AtomicBool>,
) -> anyhow::Result<Outcome> {
    let run_id = info.run.as_str();
    let node = bus.node(Member::ORCHESTRATOR)?;
    // iceoryx2 makes the folders group-readable; this user's alone is the
    // intent (its shared memory and sockets are owner-only already).
    {
        use std::os::unix::fs::PermissionsExt as _;
        let base = twinlayer_bus::ipc::root_base();
        if let Err(e) = std::fs::set_permissions(&base, std::fs::Permissions::from_mode(0o700)) {
            warn!(folder = %base.display(), "cannot make the runs' folder owner-only: {e}");
        }
    }
    // Room for respawned and joining processes: a dead incarnation holds its
    // slots until the orchestrator cleans it up.
    let limits = Limits {
        senders: members.len() + 32,
        nodes: members.len() + 64,
        max_len: max_payload(scenario),
        // A sender is at most W steps ahead of its receiver, with a message or
        // two per step: the buffer holds that, so safe overflow never drops one.
        buffer: 2 * opts.window as usize + 8,
    };
    let _services = create_services(&node, members, limits)?;
    let server = if opts.control {
        let server = twinlayer_bus::control::ControlServer::create(&node)?;
        let json = serde_json::to_string(&info).expect("run info serialises");
        let path = bus.root().join(RUN_INFO);
        std::fs::write(&path, json).context("cannot register the run for `twinlayer ctl`")?;
        use std::os::unix::fs::PermissionsExt as _;
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
            .context("cannot make the run's registration owner-only")?;
        Some(server)
    } else {
        None
    };
    let mut ep = IpcEndpoint::open(node, Member::ORCHESTRATOR, 0, limits.max_len)?;
    let peers: Vec<Member> = members[1..].to_vec();
    for &m in &peers {
        ep.connect(m)?;
    }
    // A short poll: a member's exit is noticed within it (DESIGN.md §4).
    let mut mb = Mailbox::new(ep, DETECTION_POLL);
    mb.set_alarm(child_exited);
    // It sends a tick to every member every step and is never asked to resend.
    mb.keep_history(0);

    // The initial state first: a scenario that breaks down at k = 0 starts no process.
    let mut recorder = Recorder::new(scenario, scenario.steps as usize + 1);
    let state = match SystemState::initial(scenario) {
        Ok(s) => s,
        Err(b) => {
            let out = recorder.finish(Some(b));
            return Ok(Outcome {
                out,
                processes: 1,
                stopped: None,
                startup: Duration::ZERO,
                stepping: Duration::ZERO,
                wakeups: 0,
                stopped_by_user: None,
                fault_times: FaultTimes::default(),
            });
        }
    };

    let exe = role_exe()?;
    let started = Instant::now();
    let mut children = Children { procs: Vec::with_capacity(peers.len()) };
    for &m in &peers {
        match spawn(&exe, run_id, scenario_path, m, Spawn { window: opts.window, incarnation: 0, epoch: 0 }) {
            Ok(child) => children.procs.push(Proc { member: m, incarnation: 0, child: Process::Child(child) }),
            Err(e) => {
                children.reap(Duration::ZERO);
                return Err(e);
            }
        }
    }
    let processes = peers.len() + 1;
    info!(processes, "started");

    let mut drive = Drive {
        current: scenario.clone(),
        opts,
        interrupted,
        peers: peers.clone(),
        children: &mut children,
        mb: &mut mb,
        stop: None,
        fault: None,
        spawn: Spawner { bus, exe: &exe, run_id, scenario_path: scenario_path.to_path_buf() },
        live: live::Live::new(server, info.clone(), opts.rate, opts.chaos, scenario.seed, &peers),
        limits,
        services: Vec::new(),
        initial_followers: scenario.len(),
    };
    let result = drive.run(state, &mut recorder, started);
    let peers = drive.peers.clone();
    let processes = processes + drive.live.joined;
    let stop = drive.stop.take();
    let stopped_by_user = drive.live.stop.take();
    let fault_times = std::mem::take(&mut drive.live.times);
    // Every way out, error or not, stops the members in order.
    let up = matches!(&result, Ok(r) if r.up);
    stop_all(&mut mb, &peers, &mut children, if up { Duration::from_secs(2) } else { Duration::from_millis(300) });
    let r = result?;
    let stale = mb.stale();
    if stale > 0 {
        debug!(messages = stale, "late or duplicate messages dropped");
    }
    Ok(Outcome {
        out: recorder.finish(r.breakdown),
        processes,
        stopped: stop.map(|Stop::Fault(s)| s),
        startup: r.startup,
        stepping: r.stepping,
        wakeups: r.wakeups,
        stopped_by_user,
        fault_times,
    })
}

/// How often the Reload admitting a hand-started process is sent again
/// until it says hello.
const JOINER_NUDGE: Duration = Duration::from_millis(20);

/// How often a waiting orchestrator looks for dead members.
const DETECTION_POLL: Duration = Duration::from_millis(2);

/// The clock's state while a run goes on.
struct Drive<'a> {
    /// The scenario in force (changed by live commands).
    current: Scenario,
    opts: &'a RunOptions,
    interrupted: &'a AtomicBool,
    peers: Vec<Member>,
    children: &'a mut Children,
    mb: &'a mut Mailbox<IpcEndpoint>,
    stop: Option<Stop>,
    fault: Option<Fault>,
    spawn: Spawner<'a>,
    live: live::Live,
    /// How the run's services are sized (joiners' services too).
    limits: Limits,
    /// Services created for joining members.
    services: Vec<twinlayer_bus::ipc::Services>,
    /// The scenario's followers at the start.
    initial_followers: usize,
}

/// What starting a member again needs.
struct Spawner<'a> {
    bus: &'a RunBus,
    exe: &'a Path,
    run_id: &'a str,
    /// The scenario of the current epoch.
    scenario_path: PathBuf,
}

/// A member's failure, for the fault policy to handle.
enum Fault {
    /// A member's process exited.
    Died { member: Member, pid: u32, status: String, at: Instant },
    /// The step deadline passed with these members still owing their done.
    Late { members: Vec<Member>, message: String },
}

impl Fault {
    fn message(&self) -> String {
        match self {
            Self::Died { member, pid, status, .. } => format!("{member} (pid {pid}) exited unexpectedly ({status})"),
            Self::Late { message, .. } => message.clone(),
        }
    }
}

/// What driving a run measured.
struct Driven {
    up: bool,
    breakdown: Option<twinlayer_core::breakdown::Breakdown>,
    startup: Duration,
    stepping: Duration,
    wakeups: u64,
}

impl Drive<'_> {
    /// Grants every step up to `upto`.
    fn grant(&mut self, upto: u64) -> anyhow::Result<()> {
        if self.opts.window == 1 {
            // Twins and agents are woken by their data, which is causally after
            // their tick; the leader and the attacker, last, are woken by it.
            for &m in &self.peers {
                if matches!(m.role, Role::Twin | Role::Agent) {
                    self.mb.send_quiet(m, Kind::Tick, upto, &[])?;
                }
            }
            self.mb.send(Member::LEADER, Kind::Tick, upto, &[])?;
            self.mb.send(Member::ATTACKER, Kind::Tick, upto, &[])?;
        } else {
            for &m in &self.peers {
                self.mb.send(m, Kind::Tick, upto, &[])?;
            }
        }
        Ok(())
    }

    /// Starts the members of `fault` again from their states after step k−1
    /// (`state`), lets them redo step k, and has every other member resend
    /// them what it sent for step k and later.
    fn respawn(
        &mut self,
        fault: &Fault,
        k: u64,
        state: &SystemState,
        granted: u64,
        recorder: &mut Recorder,
    ) -> anyhow::Result<()> {
        let detected = match fault {
            Fault::Died { at, .. } => *at,
            Fault::Late { .. } => Instant::now(),
        };
        let (members, cause) = match fault {
            Fault::Died { member, status, .. } => (vec![*member], format!("exited ({status})")),
            Fault::Late { members, .. } => {
                (members.clone(), format!("missed the deadline of {:?}", self.opts.step_deadline))
            }
        };
        let started = Instant::now();
        let mut members = members;
        for &m in &members {
            self.restart(m, k, &cause, recorder)?;
        }
        // Free the dead incarnations' ports, so that services never run out of slots.
        self.spawn.bus.clean_dead_nodes();
        // Each says hello; then its state, its grant, and the resends.
        if !self.await_hellos(members.clone(), &mut members, k, recorder, "respawning")? {
            return Ok(());
        }
        let mut buf = Vec::new();
        for &m in &members {
            buf.clear();
            encode_member_state(state, &self.current, m, &mut buf);
            self.mb.send(m, Kind::Restore, k - 1, &buf)?;
            self.mb.send(m, Kind::Tick, granted, &[])?;
            for &peer in &self.peers {
                if peer != m {
                    self.mb.send(peer, Kind::Resend, k, &twinlayer_bus::wire::encode_member(m))?;
                }
            }
        }
        info!(step = k, members = members.len(), ms = started.elapsed().as_millis() as u64, "respawned and restored");
        for m in &members {
            if let Some(killed) = self.live.killed_at.remove(m) {
                self.live.times.detection.push(detected.saturating_duration_since(killed));
                self.live.times.respawn.push(detected.elapsed());
            }
        }
        Ok(())
    }

    /// Waits for a hello from each of `waiting`. A member that dies meanwhile
    /// is started again (each at most twice, and it joins `restarted`);
    /// anything else ends the run (`false`), `what` saying what was going on.
    fn await_hellos(
        &mut self,
        mut waiting: Vec<Member>,
        restarted: &mut Vec<Member>,
        k: u64,
        recorder: &mut Recorder,
        what: &str,
    ) -> anyhow::Result<bool> {
        let deadline = Instant::now() + self.opts.startup_timeout;
        let mut restarts: HashMap<Member, u32> = HashMap::new();
        let respawn = self.opts.on_fault != FaultPolicy::Stop;
        while !waiting.is_empty() {
            // A process started by hand may open its inbox only after the
            // Reload that admits it was sent: it is sent again until it answers.
            let external: Vec<Member> = waiting.iter().copied().filter(|m| self.children.is_external(*m)).collect();
            let until = if external.is_empty() { deadline } else { deadline.min(Instant::now() + JOINER_NUDGE) };
            match self.hello(&waiting, until, &format!("{what}: a member did not start"))? {
                Some(m) => waiting.retain(|&w| w != m),
                None => match self.fault.take() {
                    Some(Fault::Late { .. }) if Instant::now() < deadline => {
                        for &m in &external {
                            self.mb.send(m, Kind::Reload, k, &[self.mb.epoch() as f64])?;
                        }
                    }
                    Some(Fault::Died { member, status, .. })
                        if respawn && restarts.get(&member).is_none_or(|&n| n < 2) =>
                    {
                        *restarts.entry(member).or_insert(0) += 1;
                        self.restart(member, k, &format!("exited ({status})"), recorder)?;
                        if !waiting.contains(&member) {
                            waiting.push(member);
                        }
                        if !restarted.contains(&member) {
                            restarted.push(member);
                        }
                    }
                    // Hung while starting or reloading: killed and started again.
                    Some(Fault::Late { members, .. })
                        if respawn && members.iter().all(|m| restarts.get(m).is_none_or(|&n| n < 2)) =>
                    {
                        for member in members {
                            *restarts.entry(member).or_insert(0) += 1;
                            self.restart(member, k, "did not say hello in time", recorder)?;
                            if !restarted.contains(&member) {
                                restarted.push(member);
                            }
                        }
                    }
                    other => {
                        let why = other.map_or_else(|| "interrupted".to_owned(), |f| f.message());
                        self.stop = Some(Stop::Fault(format!("{what} {}: {why}", waiting_list(&waiting))));
                        return Ok(false);
                    }
                },
            }
        }
        Ok(true)
    }

    /// The next hello from one of `waiting`; `None` when waiting was abandoned
    /// (an interrupt, a member's exit, or `deadline` — then `late` says so).
    fn hello(&mut self, waiting: &[Member], deadline: Instant, late: &str) -> anyhow::Result<Option<Member>> {
        // Only the incarnation running now: a hello of one that died since counts for nothing.
        let expected: Vec<(Member, u32)> = self
            .children
            .procs
            .iter()
            .filter(|p| waiting.contains(&p.member))
            .map(|p| (p.member, p.incarnation))
            .collect();
        let (children, interrupted, stop, fault) =
            (&mut *self.children, self.interrupted, &mut self.stop, &mut self.fault);
        let mut go_on = || {
            watch(children, interrupted, deadline, stop, fault, || {
                (waiting.to_vec(), format!("{late}: no hello from {}", waiting_list(waiting)))
            })
        };
        let wanted = |m: &Message| m.kind == Kind::Hello && expected.contains(&(m.from, m.incarnation));
        match self.mb.wait_match(None, &wanted, &mut go_on) {
            Ok(m) => Ok(Some(m.from)),
            Err(WaitError::Orphaned) => Ok(None),
            Err(e) => Err(e.into()),
        }
    }

    /// Kills `m`'s process if it still runs and starts its next incarnation.
    fn restart(&mut self, m: Member, k: u64, cause: &str, recorder: &mut Recorder) -> anyhow::Result<()> {
        let Some(p) = self.children.procs.iter_mut().find(|p| p.member == m) else { return Ok(()) };
        let _ = p.child.kill();
        p.child.wait();
        p.incarnation += 1;
        // A member started by hand comes back as the orchestrator's child.
        let how = Spawn { window: self.opts.window, incarnation: p.incarnation, epoch: self.mb.epoch() };
        p.child = Process::Child(spawn(self.spawn.exe, self.spawn.run_id, &self.spawn.scenario_path, m, how)?);
        warn!(step = k, member = %m, incarnation = p.incarnation, "{cause}: respawned");
        recorder.push_event(twinlayer_core::record::Event {
            step: k,
            kind: twinlayer_core::record::EventKind::Respawned {
                member: m.to_string(),
                incarnation: p.incarnation,
                cause: cause.to_owned(),
            },
        });
        Ok(())
    }

    fn run(&mut self, mut state: SystemState, recorder: &mut Recorder, started: Instant) -> anyhow::Result<Driven> {
        let opts = self.opts;
        let steps = self.current.steps;
        let mut driven =
            Driven { up: false, breakdown: None, startup: Duration::ZERO, stepping: Duration::ZERO, wakeups: 0 };

        // Start-up: every member says hello; then each gets its state after step 0.
        let deadline = started + opts.startup_timeout;
        let mut waiting: Vec<Member> = self.peers.to_vec();
        let late = format!("start-up took longer than {:?}", opts.startup_timeout);
        while !waiting.is_empty() {
            match self.hello(&waiting, deadline, &late)? {
                Some(m) => waiting.retain(|&w| w != m),
                None => {
                    // No respawn during start-up: a member that cannot start will not start again.
                    if let Some(f) = self.fault.take() {
                        self.stop = Some(Stop::Fault(f.message()));
                    }
                    return Ok(driven);
                }
            }
        }
        driven.up = true;
        driven.startup = started.elapsed();
        info!(ms = driven.startup.as_millis() as u64, "every member is up");
        let mut buf = Vec::new();
        for &m in &self.peers {
            buf.clear();
            encode_member_state(&state, &self.current, m, &mut buf);
            self.mb.send(m, Kind::Restore, 0, &buf)?;
        }
        recorder.record(&state);

        let progress = opts.progress.then(|| {
            let bar = indicatif::ProgressBar::new(steps);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {per_sec}  eta {eta}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar
        });
        let switches_before = self.children.voluntary_switches();
        let mut granted = 0;
        let clock = Instant::now();
        let index_of = |s: &Scenario| -> HashMap<u32, usize> {
            s.topology.ids().iter().enumerate().map(|(i, &id)| (id, i)).collect()
        };
        let mut index = index_of(&self.current);
        let mut index_epoch = self.mb.epoch();
        self.live.pace = (clock, 1);
        for k in 1..=steps {
            // The boundary before step k: control requests, changes due, pause, pace.
            let go_on = self.boundary(k, granted, &mut state, recorder)?;
            if index_epoch != self.mb.epoch() {
                index = index_of(&self.current);
                index_epoch = self.mb.epoch();
            }
            // Checked every step: a busy run never waits long enough to poll.
            if self.interrupted.load(Ordering::Relaxed) {
                self.stop = Some(Stop::Fault("interrupted".into()));
                break;
            }
            if !go_on || self.stop.is_some() {
                break;
            }
            // Keep the grant W steps ahead (in chunks of W/2 when W > 1; every
            // step in strict lockstep), never past a change still to come.
            let cap = self.live.grant_cap().unwrap_or(steps).min(steps);
            if granted < k + opts.window / 2 && granted < cap {
                let upto = (k + opts.window - 1).min(cap);
                self.grant(upto)?;
                granted = upto;
            }
            self.chaos(k, recorder);
            let tick_at = Instant::now();
            let mut next = state.clone();
            let mut waiting: Vec<Member> = self.peers.to_vec();
            let mut failed = None;
            let mut deadline = tick_at + opts.step_deadline;
            let mut respawns: HashMap<Member, u32> = HashMap::new();
            while !waiting.is_empty() {
                let (children, interrupted, stop, fault) =
                    (&mut *self.children, self.interrupted, &mut self.stop, &mut self.fault);
                let mut go_on = || {
                    watch(children, interrupted, deadline, stop, fault, || {
                        let message = format!(
                            "step {k} missed its deadline of {:?}: no done from {}",
                            opts.step_deadline,
                            waiting_list(&waiting)
                        );
                        (waiting.clone(), message)
                    })
                };
                // Only the members of this run that still owe step k count.
                let wanted =
                    |m: &Message| m.k == k && matches!(m.kind, Kind::Done | Kind::Failed) && waiting.contains(&m.from);
                match self.mb.wait_match(Some(k), &wanted, &mut go_on) {
                    Ok(m) if m.kind == Kind::Failed => {
                        failed = Some(m.from);
                        break;
                    }
                    Ok(m) => {
                        decode_member_state(&mut next, &index, &m)
                            .with_context(|| format!("{} sent a malformed state for step {k}", m.from))?;
                        waiting.retain(|&w| w != m.from);
                    }
                    Err(WaitError::Orphaned) => {
                        let Some(fault) = self.fault.take() else { break };
                        let members = match &fault {
                            Fault::Died { member, .. } => vec![*member],
                            Fault::Late { members, .. } => members.clone(),
                        };
                        let most = members.iter().map(|m| *respawns.get(m).unwrap_or(&0)).max().unwrap_or(0);
                        if opts.on_fault == FaultPolicy::Stop || most >= RESPAWNS_PER_STEP {
                            let also =
                                if most > 0 { format!(" (after {most} respawns at this step)") } else { String::new() };
                            self.stop = Some(Stop::Fault(format!("{}{also}", fault.message())));
                            break;
                        }
                        let followers: Vec<u32> = members
                            .iter()
                            .filter(|m| matches!(m.role, Role::Twin | Role::Agent))
                            .map(|m| m.id)
                            .collect();
                        if opts.on_fault == FaultPolicy::Drop && followers.len() == members.len() {
                            // The step begun under the old membership is dropped
                            // with it, and done again without the follower.
                            self.drop_followers(&followers, &fault.message(), k, &mut state, granted, recorder)?;
                            if self.stop.is_some() {
                                break;
                            }
                            next = state.clone();
                            waiting = self.peers.clone();
                            index = index_of(&self.current);
                            index_epoch = self.mb.epoch();
                            deadline = Instant::now() + opts.step_deadline;
                            continue;
                        }
                        if opts.on_fault == FaultPolicy::Drop {
                            warn!(
                                step = k,
                                "{}: the leader and the adversary cannot be dropped; respawned",
                                fault.message()
                            );
                        }
                        for m in members {
                            *respawns.entry(m).or_insert(0) += 1;
                        }
                        self.respawn(&fault, k, &state, granted, recorder)?;
                        if self.stop.is_some() {
                            break;
                        }
                        // Start-up is not the step's: its deadline starts again.
                        deadline = Instant::now() + opts.step_deadline;
                    }
                    Err(e) => return Err(e.into()),
                }
            }
            if let Some(who) = failed {
                // The member's step broke down: reproduce the report from the
                // states after k−1, with the very same step code.
                match Sim::from_state(&self.current, state.clone()).step() {
                    Err(b) => driven.breakdown = Some(b),
                    Ok(()) => {
                        self.stop = Some(Stop::Fault(format!(
                            "{who} reported a breakdown at step {k} that the same step in process does not reproduce"
                        )))
                    }
                }
                break;
            }
            if self.stop.is_some() {
                break;
            }
            state = next;
            recorder.record(&state);
            self.live.recorded(k);
            if let Some(bar) = &progress {
                bar.set_position(k);
            }
            debug!(step = k, us = tick_at.elapsed().as_micros() as u64, "step done");
        }
        driven.stepping = clock.elapsed();
        driven.wakeups = self.children.voluntary_switches().saturating_sub(switches_before);
        if let Some(bar) = progress {
            bar.finish_and_clear();
        }
        Ok(driven)
    }
}

fn waiting_list(w: &[Member]) -> String {
    let names: Vec<String> = w.iter().take(8).map(|m| m.to_string()).collect();
    if w.len() > 8 { format!("{} and {} more", names.join(", "), w.len() - 8) } else { names.join(", ") }
}

/// Between polls: stop waiting on an interrupt, a member's exit or the deadline.
fn watch(
    children: &mut Children,
    interrupted: &AtomicBool,
    deadline: Instant,
    stop: &mut Option<Stop>,
    fault: &mut Option<Fault>,
    late: impl FnOnce() -> (Vec<Member>, String),
) -> bool {
    if interrupted.load(Ordering::Relaxed) {
        *stop = Some(Stop::Fault("interrupted".into()));
        return false;
    }
    if let Some((member, pid, status)) = children.exited() {
        *fault = Some(Fault::Died { member, pid, status, at: Instant::now() });
        return false;
    }
    if Instant::now() >= deadline {
        let (members, message) = late();
        *fault = Some(Fault::Late { members, message });
        return false;
    }
    true
}

fn stop_all(mb: &mut Mailbox<IpcEndpoint>, peers: &[Member], children: &mut Children, grace: Duration) {
    for &m in peers {
        let _ = mb.send(m, Kind::Stop, 0, &[]);
    }
    children.reap(grace);
}

fn encode_member_state(state: &SystemState, s: &Scenario, m: Member, out: &mut Vec<f64>) {
    let i = || s.topology.index_of(m.id).expect("a member of the run");
    match m.role {
        Role::Leader => state.leader.encode(out),
        Role::Attacker => state.attacker.encode(out),
        Role::Twin => state.twins[i()].encode(out),
        Role::Agent => state.agents[i()].encode(out),
        Role::Orchestrator => {}
    }
}

fn decode_member_state(next: &mut SystemState, index: &HashMap<u32, usize>, m: &Message) -> anyhow::Result<()> {
    let i =
        || index.get(&m.from.id).copied().ok_or_else(|| anyhow::anyhow!("{} is not a follower of this run", m.from));
    let k = match m.from.role {
        Role::Leader => {
            next.leader = Wire::decode(&m.payload)?;
            next.leader.k
        }
        Role::Attacker => {
            next.attacker = Wire::decode(&m.payload)?;
            next.attacker.k
        }
        Role::Twin => {
            let i = i()?;
            next.twins[i] = Wire::decode(&m.payload)?;
            next.twins[i].k
        }
        Role::Agent => {
            let i = i()?;
            next.agents[i] = Wire::decode(&m.payload)?;
            next.agents[i].k
        }
        Role::Orchestrator => anyhow::bail!("the orchestrator does not report to itself"),
    };
    anyhow::ensure!(k == m.k, "its state is after step {k}, not {}", m.k);
    Ok(())
}
