//! `twinlayer bench`: whole-system steps/s, in process and as separate
//! processes placed by `--cpus auto` and by the operating system, beside the
//! hop between two processes measured on one CPU and across two in the same
//! run, the protocol's and the measured wake-ups of a step, and the bound
//! those imply (DESIGN.md §8).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Args;
use serde::Serialize;
use twinlayer_core::scenario::{self, Overrides, Scenario};
use twinlayer_core::sim::Sim;
use twinlayer_ipc::registry::RunInfo;
use twinlayer_ipc::{IpcEndpoint, Limits, RunBus, create_services};
use twinlayer_net::host::HostRequest;
use twinlayer_net::keys::Ephemeral;
use twinlayer_net::zenoh::{Mode, Security, ZenohBus, ZenohConfig};
use twinlayer_orchestrator::host::{self, HostSpec};
use twinlayer_orchestrator::process::role_exe;
use twinlayer_orchestrator::threads::{Launch, ThreadSupervisor, ZenohThreads};
use twinlayer_orchestrator::{Ending, FaultPolicy, RunOptions};
use twinlayer_wire::mailbox::Mailbox;
use twinlayer_wire::msg::{Kind, Member};
use twinlayer_wire::transport::Endpoint as _;

use super::run::{Placement, Transport};
use crate::Exit;
use crate::cmd::keys::SecurityArgs;
use twinlayer_orchestrator::cpus::{self, CpuPlan, Cpus, Hops};
use twinlayer_report::run_dir::files;

/// `twinlayer bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Follower counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "4,16,64")]
    pub sizes: Vec<u32>,
    /// Steps per run (default 2000: enough for `--cpus auto` to time one
    /// CPU against spread before it settles).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps: Option<u64>,
    /// Round trips of the wake-up ping-pong.
    #[arg(long, default_value_t = 2000)]
    pub round_trips: u32,
    /// The grant window of the windowed runs measured beside strict lockstep.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(2..=64))]
    pub window: u64,
    /// Also print the numbers as JSON.
    #[arg(long)]
    pub json: bool,
    /// Also run each system (up to 16 followers) as threads over Zenoh: every
    /// member a session of its own, every message over TCP through a router
    /// on loopback — what the protocol costs on the transport between hosts.
    #[arg(long)]
    pub zenoh: bool,
    /// Instead of the table: the paper's system with members on other hosts,
    /// placed by a hosts file as for `run --hosts` (say, the agents on a
    /// second host whose daemon runs `twinlayer host`). Prints the Zenoh round
    /// trips on this host and to each host, the iceoryx2 hop, the hops of a
    /// step's critical path that cross hosts, the bound they imply, and the
    /// steps/s measured.
    #[arg(long, value_name = "FILE")]
    pub hosts: Option<PathBuf>,
    /// With --hosts, how the hosts are reached: `--keys DIR` (this host's
    /// keys, as for `run --hosts`) or `--insecure`.
    #[command(flatten)]
    pub security: SecurityArgs,
}

/// `twinlayer bench-pong`.
#[derive(Debug, Clone, Args)]
pub struct PongArgs {
    /// The ping-pong's run id.
    #[arg(long)]
    pub run: String,
}

/// The scenario of size `n`: the paper's for 4, else a ring with every fourth
/// follower pinned, paper-like models, the paper's DoS and three ramp attacks.
pub fn scenario_text(n: u32) -> String {
    if n == 4 {
        return scenario::embedded("paper").expect("embedded").text.to_owned();
    }
    let pinned: Vec<String> = (1..=n).step_by(4).map(|i| i.to_string()).collect();
    let attacked = [1, n / 2, n];
    let mut text = format!(
        r#"name = "bench-ring{n}"
steps = 1000
[leader]
output = "sin(pi*k/400) + 0.5*cos(pi*k/160)"
[topology]
kind = "ring"
n = {n}
pinned = [{}]
[twin_control]
eta = 1.0
mu = 1.0
gamma = 0.4
lambda = 1.0
[agent_control]
eta = 1.0
mu = 1.0
gamma = 0.8
lambda = 1.0
d_bar = 0.03
[follower_defaults]
plant = "abs(y)*u/(1+abs(y)^2) + 0.5*u"
twin = "abs(y)*u/(1+abs(y)^2) + u"
twin_y0 = 0.1
[attack.dos]
intervals = [[20, 28], [60, 66], [110, 118], [150, 155], [200, 208]]
energy = {{ M = 10, beta = 0.2 }}
"#,
        pinned.join(", ")
    );
    for (i, f) in attacked.iter().enumerate() {
        text.push_str(&format!(
            "[[attack.actuation]]\nfollower = {f}\nsignal = \"{}0.0{}*k\"\n",
            ["", "-", ""][i],
            i + 1
        ));
    }
    text
}

/// One size's measurements.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Followers.
    pub n: u32,
    /// Processes of the multi-process run.
    pub processes: usize,
    /// Steps per run.
    pub steps: u64,
    /// In-process steps/s (best of 3).
    pub sim_steps_per_s: f64,
    /// Multi-process steps/s in strict lockstep (W = 1), placed by `--cpus
    /// auto`, stepping loop only.
    pub run_steps_per_s: f64,
    /// The same where the operating system puts the processes (`--cpus os`).
    pub os_steps_per_s: f64,
    /// The grant window of the windowed run.
    pub window: u64,
    /// Multi-process steps/s with windowed grants (placed by `--cpus auto`).
    pub windowed_steps_per_s: f64,
    /// Measured wake-ups per step with windowed grants.
    pub windowed_wakeups_per_step: f64,
    /// Start-up of the multi-process run, seconds.
    pub startup_s: f64,
    /// Where `--cpus auto` put the processes, and why.
    pub placement: String,
    /// Wake-ups of a step by the protocol (strict lockstep).
    pub planned_wakeups_per_step: usize,
    /// Measured voluntary context switches per step, all processes (W = 1).
    pub wakeups_per_step: f64,
    /// Wake-ups of a step that cross CPUs under the chosen placement.
    pub crossings_per_step: usize,
    /// 1 / the predicted step under the chosen placement, from the hops
    /// measured here: steps/s if a step cost nothing but its wake-ups.
    pub bound: f64,
}

/// Runs the benchmark and prints the table (and JSON with `--json`).
pub fn run(args: &BenchArgs) -> anyhow::Result<Exit> {
    if let Some(file) = &args.hosts {
        return over_hosts(args, file);
    }
    let hops = measure_hops(args.round_trips)?;
    let mut rows = Vec::new();
    for &n in &args.sizes {
        rows.push(measure(n, args, hops)?);
    }
    print_rows(&rows, args.window, hops);
    if args.zenoh {
        crate::say!("\nover Zenoh (threads, every message through a router on tcp/127.0.0.1):");
        for &n in args.sizes.iter().filter(|&&n| n <= 16) {
            let s = bench_scenario(n, args)?;
            let (strict, windowed) = (zenoh_rate(&s, 1)?, zenoh_rate(&s, args.window)?);
            crate::say!("N = {n}: {strict:.0} steps/s in strict lockstep, {windowed:.0} with W = {}", args.window);
        }
    }
    if args.json {
        let j = serde_json::json!({ "hop_same_cpu_s": hops.same, "hop_cross_cpu_s": hops.cross, "rows": rows });
        crate::say!("{}", serde_json::to_string_pretty(&j)?);
    }
    Ok(Exit::Ok)
}

/// The hop between two processes (an iceoryx2 message and its doorbell)
/// on one CPU and across two, each the mean of a ping-pong's half round trips.
fn measure_hops(round_trips: u32) -> anyhow::Result<Hops> {
    let cpus = twinlayer_orchestrator::cpus::allowed();
    let (a, b) = (cpus.first().copied().unwrap_or(0), cpus.last().copied().unwrap_or(0));
    let same = ping_pong(round_trips, Some((b, b)))? / 2.0;
    let cross = if a == b { same } else { ping_pong(round_trips, Some((b, a)))? / 2.0 };
    crate::say!(
        "hop between two processes (an iceoryx2 message and its doorbell; ping-pongs of {round_trips} round trips): \
         {:.1} µs on one CPU ({b}), {:.1} µs across CPUs ({b} → {a}){}",
        same * 1e6,
        cross * 1e6,
        if a == b { " (one CPU only: no crossing measured)" } else { "" }
    );
    Ok(Hops { same, cross })
}

/// One row of the table: the system of `n` followers in process and as processes.
fn measure(n: u32, args: &BenchArgs, hops: Hops) -> anyhow::Result<Row> {
    let s = bench_scenario(n, args)?;
    let steps = s.steps;
    let sim = (0..3).map(|_| sim_rate(&s)).fold(0.0, f64::max);
    let here = Placement::default();
    let os = Placement { cpus: Cpus::Os, ..Placement::default() };
    let (run, startup, wakeups, plan) = run_rate(&s, 1, Transport::Ipc, &here)?;
    let (os_rate, _, _, _) = run_rate(&s, 1, Transport::Ipc, &os)?;
    let (windowed, _, windowed_wakeups, _) = run_rate(&s, args.window, Transport::Ipc, &here)?;
    Ok(Row {
        n,
        processes: twinlayer_orchestrator::members(&s).len(),
        steps,
        sim_steps_per_s: sim,
        run_steps_per_s: run,
        os_steps_per_s: os_rate,
        window: args.window,
        windowed_steps_per_s: windowed,
        windowed_wakeups_per_step: windowed_wakeups,
        startup_s: startup,
        planned_wakeups_per_step: cpus::wakeups(&s).len(),
        wakeups_per_step: wakeups,
        crossings_per_step: cpus::crossings(&s, &plan),
        bound: 1.0 / cpus::predicted_step(&s, &plan, hops),
        placement: plan.why,
    })
}

/// The table, and what its bounds mean.
fn print_rows(rows: &[Row], window: u64, hops: Hops) {
    crate::say!(
        "\n{:>4} {:>6} {:>11} {:>9} {:>9} {:>9} {:>8} {:>13} {:>9} {:>8} {:>6}",
        "N",
        "procs",
        "sim step/s",
        "run W=1",
        "(os W=1)",
        format!("W={window}"),
        "startup",
        "wakes/step",
        "crossings",
        "bound",
        "ratio"
    );
    for r in rows {
        crate::say!(
            "{:>4} {:>6} {:>11.0} {:>9.0} {:>9.0} {:>9.0} {:>7.2}s {:>13} {:>9} {:>8.0} {:>6.2}",
            r.n,
            r.processes,
            r.sim_steps_per_s,
            r.run_steps_per_s,
            r.os_steps_per_s,
            r.windowed_steps_per_s,
            r.startup_s,
            format!("{} / {:.1}", r.planned_wakeups_per_step, r.wakeups_per_step),
            r.crossings_per_step,
            r.bound,
            r.run_steps_per_s / r.bound
        );
    }
    crate::say!(
        "\nrun W=1: strict lockstep placed by --cpus auto; (os W=1): the same where the operating system puts \
         the processes; W={window}: windowed grants, placed by auto. wakes/step: the protocol's / measured \
         (voluntary context switches of every process per step, W = 1). crossings: wake-ups of a step that \
         cross CPUs as placed. bound: 1 / (the busiest CPU's wake-ups × {:.1} µs + the critical path's \
         crossings × {:.1} µs), what a step of nothing but its wake-ups allows; ratio: run W=1 / bound.",
        hops.same * 1e6,
        hops.cross * 1e6
    );
    for r in rows {
        crate::say!(
            "N = {}: {}; W = {} takes {:.1} wake-ups per step",
            r.n,
            r.placement,
            r.window,
            r.windowed_wakeups_per_step
        );
    }
}

/// The system of `n` followers, for as many steps as `args` asks (by default
/// fewer for larger systems).
fn bench_scenario(n: u32, args: &BenchArgs) -> anyhow::Result<Scenario> {
    // Long enough for `--cpus auto` to time its placements (DESIGN.md §8).
    let steps = args.steps.unwrap_or(2000);
    let text = scenario_text(n);
    Ok(scenario::load(&format!("bench-{n}"), &text, &Overrides { steps: Some(steps), ..Overrides::default() })?)
}

/// Steps/s of `s` as threads over Zenoh through a router on loopback (over
/// TLS, as between hosts).
fn zenoh_rate(s: &Scenario, window: u64) -> anyhow::Result<f64> {
    let (endpoint, keys) = loopback_quic()?;
    let security = Security::Tls(keys.keys().clone());
    let net = ZenohThreads::new(&format!("bench-{}", std::process::id()), endpoint, security)?;
    let mut sup = ThreadSupervisor::over(net, Launch::run);
    let info = RunInfo {
        run: "bench-zenoh".into(),
        folder: String::new(),
        scenario: s.name.clone(),
        pid: 0,
        window,
        hosts: vec![],
    };
    let opts = RunOptions { window, on_fault: FaultPolicy::Stop, ..RunOptions::default() };
    let outcome = twinlayer_orchestrator::run(s, &mut sup, None, info, &opts, &AtomicBool::new(false), &mut |_| {})?;
    if outcome.ending != Ending::Completed {
        anyhow::bail!("the {}-follower run over Zenoh stopped: {:?}", s.len(), outcome.ending);
    }
    Ok(outcome.out.last_step as f64 / outcome.stepping.as_secs_f64())
}

fn sim_rate(s: &Scenario) -> f64 {
    let started = Instant::now();
    let mut sim = Sim::new(s).expect("bench scenarios do not break down");
    for _ in 0..s.steps {
        sim.step().expect("bench scenarios do not break down");
    }
    s.steps as f64 / started.elapsed().as_secs_f64()
}

/// Steps/s, start-up (s), wake-ups per step of `s` as processes, and where they ran.
fn run_rate(
    s: &Scenario,
    window: u64,
    transport: Transport,
    placement: &Placement,
) -> anyhow::Result<(f64, f64, f64, CpuPlan)> {
    // A folder of this user's in the shared temporary folder (one another
    // user made first under this name is refused), the scenario written in it.
    let dir = std::env::temp_dir().join(format!("twinlayer-bench-{}-{}", std::process::id(), s.name));
    twinlayer_report::folder::Folder::create(&dir)?.write(files::SCENARIO, s.resolved_toml().as_bytes())?;
    let path = dir.join(files::SCENARIO);
    let opts = RunOptions {
        rate: None,
        step_deadline: Duration::from_secs(5),
        startup_timeout: Duration::from_secs(120),
        window,
        on_fault: FaultPolicy::Stop,
        chaos: None,
        paused: false,
        journal: None,
    };
    let id = format!("bench-w{window}@{}", dir.display());
    let outcome =
        super::run::as_processes(s, &id, &path, &opts, transport, placement, false, false, &AtomicBool::new(false));
    let _ = std::fs::remove_dir_all(&dir);
    let (outcome, plan) = outcome?;
    if let Some(why) = outcome.ending.reason().filter(|_| outcome.ending != Ending::Completed) {
        anyhow::bail!("the {}-follower run stopped: {why}", s.len());
    }
    let steps = outcome.out.last_step as f64;
    Ok((steps / outcome.stepping.as_secs_f64(), outcome.startup.as_secs_f64(), outcome.wakeups as f64 / steps, plan))
}

/// `bench --hosts`: the paper's system placed on hosts, against the bound
/// of its critical path's hops.
fn over_hosts(args: &BenchArgs, file: &Path) -> anyhow::Result<Exit> {
    let s = bench_scenario(4, args)?;
    let placement = Placement::read(Some(file), &args.security, &s)?;
    let local = zenoh_round_trip(args.round_trips)?;
    crate::say!(
        "Zenoh round trip on this host (member → router → member and back, {} round trips): {:.0} µs",
        args.round_trips,
        local * 1e6
    );
    let mut net = HashMap::new();
    for h in &placement.hosts {
        let rtt = host_round_trip(h, &placement.security, (args.round_trips / 4).max(1))?;
        crate::say!("round trip to host {} ({}, to its daemon and back): {:.0} µs", h.name, h.endpoint, rtt * 1e6);
        net.insert(h.name.clone(), rtt);
    }
    let wake = ping_pong(args.round_trips, None)? / 2.0;
    crate::say!("iceoryx2 hop between processes on this host (a ping-pong's half round trip): {:.0} µs", wake * 1e6);
    // Members talk iceoryx2 on every host; a hop that crosses hosts goes
    // through its host's gateway and the other's (two iceoryx2 hops) and a
    // network leg per remote host it touches (the gateways of other hosts
    // are clients of the orchestrator's router, in the orchestrator's
    // process beside this host's gateway). Beside it, the cost model where
    // every member holds its own Zenoh session: a member → router → member
    // hop for each, plus the same legs.
    let first = s.topology.ids().first().copied().context("the bench system has followers")?;
    let path = cpus::critical_path(&s, first);
    let (mut gateways, mut sessions, mut legs, mut crossings) = (0.0, 0.0, 0, 0);
    for &(from, to) in &path {
        let (hf, ht) = (placement.host_of(from), placement.host_of(to));
        sessions += local / 2.0;
        if hf == ht {
            gateways += wake;
            continue;
        }
        crossings += 1;
        gateways += 2.0 * wake;
        for h in [hf, ht].into_iter().flatten() {
            gateways += net[h] / 2.0;
            sessions += net[h] / 2.0;
            legs += 1;
        }
    }
    let (bound, sessions_bound) = (1.0 / gateways, 1.0 / sessions);
    crate::say!(
        "critical path of a step (W = 1): {} hops, {crossings} of them across hosts, {legs} network legs: \
         bound {bound:.0} steps/s through gateways ({sessions_bound:.0} if every member held a Zenoh session)",
        path.len()
    );
    let (strict, startup, _, _) = run_rate(&s, 1, Transport::Zenoh, &placement)?;
    let (windowed, _, _, _) = run_rate(&s, args.window, Transport::Zenoh, &placement)?;
    crate::say!(
        "measured ({} steps, start-up {startup:.2} s): {strict:.0} steps/s in strict lockstep ({:.2} of the bound), {windowed:.0} with W = {}",
        s.steps,
        strict / bound,
        args.window
    );
    if args.json {
        let j = serde_json::json!({
            "local_round_trip_s": local, "host_round_trip_s": net, "legs_between_hosts": legs,
            "iceoryx2_hop_s": wake, "crossings": crossings, "sessions_bound_steps_per_s": sessions_bound,
            "bound_steps_per_s": bound, "strict_steps_per_s": strict, "windowed_steps_per_s": windowed,
            "window": args.window, "startup_s": startup,
        });
        crate::say!("{}", serde_json::to_string_pretty(&j)?);
    }
    Ok(Exit::Ok)
}

/// A Zenoh endpoint on loopback, mutual TLS over QUIC with keys made for the bench (as
/// links between hosts are), and those keys (removed when dropped).
fn loopback_quic() -> anyhow::Result<(String, Ephemeral)> {
    let keys = Ephemeral::new(&twinlayer_ipc::secure_root()?)?;
    let port = std::net::UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port();
    Ok((format!("quic/127.0.0.1:{port}"), keys))
}

/// Mean round trip between two member sessions through a Zenoh router on
/// loopback (over TLS, as between hosts), in seconds.
fn zenoh_round_trip(round_trips: u32) -> anyhow::Result<f64> {
    let (endpoint, keys) = loopback_quic()?;
    let security = Security::Tls(keys.keys().clone());
    let key = format!("bench-rtt-{}", std::process::id());
    let members = [Member::ORCHESTRATOR, Member::LEADER];
    let router =
        ZenohConfig { mode: Mode::Router, listen: vec![endpoint.clone()], connect: vec![], security: security.clone() };
    let _router = ZenohBus::open(&key, &members, &router)?;
    let client = ZenohConfig { mode: Mode::Client, listen: vec![], connect: vec![endpoint], security };
    let mut ping = ZenohBus::open(&key, &members, &client)?.endpoint(Member::ORCHESTRATOR, 0)?;
    let mut pong = ZenohBus::open(&key, &members, &client)?.endpoint(Member::LEADER, 0)?;
    for (ep, to) in [(&mut ping, Member::LEADER), (&mut pong, Member::ORCHESTRATOR)] {
        anyhow::ensure!(ep.connect(to, Duration::from_secs(5))?, "the Zenoh sessions on loopback did not meet");
    }
    let echo = std::thread::spawn(move || -> anyhow::Result<()> {
        while let Some(m) = pong.recv(Duration::from_secs(5))? {
            if m.kind == Kind::Stop {
                return Ok(());
            }
            pong.send(Member::ORCHESTRATOR, Kind::Done, m.k, &[])?;
        }
        anyhow::bail!("the ping-pong over Zenoh stalled")
    });
    let warm = round_trips / 10;
    let mut started = Instant::now();
    for k in 0..u64::from(round_trips + warm) {
        if k == u64::from(warm) {
            started = Instant::now();
        }
        ping.send(Member::LEADER, Kind::Tick, k, &[])?;
        anyhow::ensure!(ping.recv(Duration::from_secs(5))?.is_some(), "the ping-pong over Zenoh stalled");
    }
    let rtt = started.elapsed().as_secs_f64() / f64::from(round_trips);
    ping.send(Member::LEADER, Kind::Stop, 0, &[])?;
    echo.join().map_err(|_| anyhow::anyhow!("the pong thread panicked"))??;
    Ok(rtt)
}

/// Mean round trip of a ping to host `h`'s daemon, router to router, in seconds.
fn host_round_trip(h: &HostSpec, security: &Security, round_trips: u32) -> anyhow::Result<f64> {
    // A client of the daemon's router, as the orchestrator's link to it is.
    let config = ZenohConfig {
        mode: Mode::Client,
        listen: vec![],
        connect: vec![h.endpoint.clone()],
        security: security.clone(),
    };
    let net = ZenohBus::open("bench-hosts", &[], &config)
        .with_context(|| format!("host {} ({}) cannot be reached", h.name, h.endpoint))?;
    host::await_host(&net, &h.name, Duration::from_secs(5))
        .map_err(|why| anyhow::anyhow!("host {} does not answer: {why}", h.name))?;
    let ping = || host::ask(&net, &h.name, &HostRequest::Ping, Duration::from_secs(5));
    let started = Instant::now();
    for _ in 0..round_trips {
        ping().map_err(|why| anyhow::anyhow!("host {} does not answer: {why}", h.name))?;
    }
    Ok(started.elapsed().as_secs_f64() / f64::from(round_trips))
}

/// Mean round trip of a message ping-pong with a child process, in
/// seconds; with `cpus` = (mine, the child's), each pinned there.
fn ping_pong(round_trips: u32, cpus: Option<(usize, usize)>) -> anyhow::Result<f64> {
    let before = cpus::current();
    if let Some((mine, _)) = cpus {
        cpus::pin(None, mine)?;
    }
    let rtt = ping_pong_pinned(round_trips, cpus.map(|(_, child)| child));
    if let Some(set) = before {
        cpus::restore(&set);
    }
    rtt
}

fn ping_pong_pinned(round_trips: u32, child_cpu: Option<usize>) -> anyhow::Result<f64> {
    let id = format!("bench-pong-{}", std::process::id());
    let bus = RunBus::new(&id)?;
    let result = (|| -> anyhow::Result<f64> {
        let node = bus.node(Member::ORCHESTRATOR)?;
        let members = [Member::ORCHESTRATOR, Member::LEADER];
        let _services =
            create_services(&node, &members, Limits { senders: 4, few_senders: 4, nodes: 4, max_len: 4, buffer: 4 })?;
        let mut mb = Mailbox::new(IpcEndpoint::open(node, Member::ORCHESTRATOR, 0, 4)?, Duration::from_millis(100));
        let program = role_exe()?;
        let mut child = std::process::Command::new(&program.exe)
            .args(&program.prefix)
            .args(["bench-pong", "--run", &id])
            .stdin(std::process::Stdio::null())
            .spawn()
            .context("cannot start the pong process")?;
        if let Some(cpu) = child_cpu {
            cpus::pin(Some(child.id()), cpu)?;
        }
        let mut alive = || matches!(child.try_wait(), Ok(None));
        mb.wait_any_step(Kind::Hello, Some(Member::LEADER), &mut alive)?;
        let warm = round_trips / 10;
        let mut started = Instant::now();
        for k in 0..u64::from(round_trips + warm) {
            if k == u64::from(warm) {
                started = Instant::now();
            }
            mb.send(Member::LEADER, Kind::Tick, k, &[])?;
            mb.wait(Kind::Done, Some(Member::LEADER), k, &mut alive)?;
        }
        let rtt = started.elapsed().as_secs_f64() / f64::from(round_trips);
        mb.send(Member::LEADER, Kind::Stop, 0, &[])?;
        let _ = child.wait();
        Ok(rtt)
    })();
    bus.remove_files();
    result
}

/// The other end of the ping-pong: answers every tick with a done.
pub fn pong(args: &PongArgs) -> anyhow::Result<Exit> {
    let bus = RunBus::new(&args.run)?;
    let me = Member::LEADER;
    let mut mb = Mailbox::new(IpcEndpoint::open(bus.node(me)?, me, 0, 4)?, Duration::from_millis(100));
    let parent = std::os::unix::process::parent_id();
    let mut go_on = || std::os::unix::process::parent_id() == parent;
    mb.send(Member::ORCHESTRATOR, Kind::Hello, 0, &[])?;
    let mut k = 0;
    loop {
        match mb.wait(Kind::Tick, Some(Member::ORCHESTRATOR), k, &mut go_on) {
            Ok(_) => mb.send(Member::ORCHESTRATOR, Kind::Done, k, &[])?,
            Err(_) => return Ok(Exit::Ok),
        }
        k += 1;
    }
}
