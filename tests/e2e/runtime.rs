//! End-to-end tests of `twinlayer run`: real processes over real iceoryx2.
//!
//! Each test runs in a temporary folder of its own, with its own run id (so
//! its own iceoryx2 prefix), and they run one at a time (a lock) so that a
//! busy 2-core machine does not trip step deadlines. Every test checks that
//! no process and no shared memory of its run is left, even when it fails:
//! [`Run`] kills its orchestrator on drop, and the orchestrator kills its
//! children.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use crate::common::{
    Daemon, PAPER_ON_HOSTS, Work, assert_clean, assert_host_clean, bus, eventually, json, member_of, processes_with,
    read, run_id, serial, start, status, stderr, stdout, wait_for_step, wait_until_stepping,
};

/// Guards the core promise: for every shipped scenario (the 64-follower ring
/// among them, as 131 processes) and the single-layer ablation, the
/// multi-process run writes a trajectory.csv byte-identical to the sim's, and
/// leaves nothing behind.
#[test]
fn run_equals_sim_for_every_shipped_scenario() {
    let _g = serial();
    let w = Work::new();
    let cases: &[(&str, &[&str])] = &[
        ("paper", &[]),
        ("paper-as-printed", &[]),
        ("paper-random-dos", &[]),
        ("ring64", &[]),
        ("paper", &["--set", "twin_layer=false"]),
        ("paper", &["--set", "agent_control.compensator=false"]),
        // Windowed grants: the same bits for every W (DESIGN.md §3).
        ("paper-random-dos", &["--window", "8"]),
        ("paper-as-printed", &["--window", "64"]),
        ("paper", &["--set", "twin_layer=false", "--window", "4"]),
        // Per-link DoS and segmented actuation attacks, under both rules and layers.
        ("paper-link-dos", &[]),
        ("paper-link-dos", &["--set", "attack.dos.rule=use-received", "--window", "8"]),
        ("paper-link-dos", &["--set", "twin_layer=false"]),
        // Attacks on links and the multiplicative actuation attack (DESIGN.md §10).
        ("paper-fdi", &[]),
        ("paper-fdi", &["--window", "8"]),
        ("paper-replay", &[]),
        ("paper-replay", &["--window", "8"]),
        ("paper-delay", &[]),
        ("paper-delay", &["--window", "8"]),
        ("paper-loss", &[]),
        ("paper-loss", &["--window", "8"]),
        // Attacks on readings: references and measurements through the adversary process.
        ("paper-sensor", &[]),
        ("paper-sensor", &["--window", "8"]),
        // A law per follower: PID, an expression law, W-MSR and DMFAC (DESIGN.md §11).
        ("paper-laws", &[]),
        ("paper-laws", &["--window", "8"]),
        ("paper-laws", &["--set", "twin_layer=false"]),
    ];
    for (i, (name, extra)) in cases.iter().enumerate() {
        let (run, sim) = (format!("run{i}"), format!("sim{i}"));
        let mut args = vec!["-q", "run", "--no-figures", name, "--out", &run];
        args.extend_from_slice(extra);
        let o = w.run(&args);
        assert!(o.status.success(), "{name} {extra:?}: {}", stderr(&o));
        let mut args = vec!["-q", "sim", "--no-figures", name, "--out", &sim];
        // `sim` has no window: the same scenario overrides only.
        let mut rest = extra.iter();
        while let Some(&a) = rest.next() {
            if a == "--window" {
                rest.next();
            } else {
                args.push(a);
            }
        }
        assert!(w.run(&args).status.success());
        let (a, b) = (read(&w.path(&format!("{run}/trajectory.csv"))), read(&w.path(&format!("{sim}/trajectory.csv"))));
        assert!(a == b, "{name} {extra:?}: run and sim differ");
        let s = json(&w.path(&format!("{run}/summary.json")));
        assert_eq!(s["engine"], "processes");
        assert_eq!(s["complete"], true);
        let followers = s["followers"].as_u64().unwrap() as usize;
        let twins = if extra.contains(&"twin_layer=false") { 0 } else { followers };
        assert_eq!(s["processes"].as_u64().unwrap() as usize, 3 + twins + followers, "{name}");
        assert_eq!(read(&w.path(&format!("{run}/events.jsonl"))), read(&w.path(&format!("{sim}/events.jsonl"))));
        assert_clean(&w, &run_id(&w, &run));
    }
}

/// Guards that `cargo run --release`'s default is the multi-process paper run.
#[test]
fn default_is_the_multi_process_paper_run() {
    let _g = serial();
    let w = Work::new();
    let o = w.run(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("paper — 4 followers, 1000 of 1000 steps, seed 1, 11 processes"), "{out}");
    let runs: Vec<PathBuf> = std::fs::read_dir(w.path("runs")).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(json(&runs[0].join("summary.json"))["processes"], 11);
}

/// Guards SIGINT and SIGTERM: the orchestrator stops every child, frees the
/// shared memory, flushes the partial record and marks it incomplete (exit 4).
#[test]
fn interrupt_stops_cleanly() {
    let _g = serial();
    for (sig, out) in [("-INT", "int"), ("-TERM", "term")] {
        let w = Work::new();
        let run =
            start(&w, &["-q", "run", "--no-figures", "paper", "--steps", "100000", "--rate", "500", "--out", out], &[]);
        wait_until_stepping(&w, out);
        let id = run_id(&w, out);
        assert!(Command::new("kill").arg(sig).arg(run.pid().to_string()).status().unwrap().success());
        let o = run.wait();
        assert_eq!(o.status.code(), Some(4), "{sig}: {}", stderr(&o));
        assert!(stderr(&o).contains("error: interrupted"), "{}", stderr(&o));
        let s = json(&w.path(&format!("{out}/summary.json")));
        assert_eq!(s["complete"], false);
        assert_eq!(s["stopped"], "interrupted");
        let last = s["last_step"].as_u64().unwrap();
        assert!(last > 0);
        let csv = read(&w.path(&format!("{out}/trajectory.csv")));
        assert_eq!(csv.lines().count() as u64, 1 + (last + 1) * 4, "every step recorded up to the last");
        assert_clean(&w, &id);
    }
}

/// Sends `signal` (`STOP`, `KILL`, …) to process `pid`.
fn signal(signal: &str, pid: u32) -> bool {
    Command::new("kill").arg(format!("-{signal}")).arg(pid.to_string()).status().unwrap().success()
}

/// Guards the step deadline under `--on-fault stop`: a member whose process
/// hangs (stopped with SIGSTOP: a real hung process, no switch in the
/// binary) is reported by name and step, the run ends with exit 4 instead of
/// hanging, the steps before are kept, and the hung process is killed.
#[test]
fn a_hung_member_misses_the_deadline() {
    let _g = serial();
    let w = Work::new();
    let args =
        ["run", "--no-figures", "paper", "--rate", "100", "--step-deadline", "300", "--on-fault", "stop", "--out", "r"];
    let run = start(&w, &args, &[]);
    wait_until_stepping(&w, "r");
    let id = run_id(&w, "r");
    let (pid, _) = member_of(&w, "r", "agent-2").expect("agent-2 runs");
    assert!(signal("STOP", pid));
    let o = run.wait();
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    let err = stderr(&o);
    let at = err.find("missed its deadline of 300ms: no done from agent-2").unwrap_or_else(|| panic!("{err}"));
    let step: u64 = err[..at].rsplit("step ").next().unwrap().trim().parse().unwrap();
    let s = json(&w.path("r/summary.json"));
    assert_eq!((s["complete"].as_bool(), s["last_step"].as_u64()), (Some(false), Some(step - 1)));
    assert_eq!(read(&w.path("r/trajectory.csv")).lines().count() as u64, 1 + 4 * step);
    assert_clean(&w, &id);
}

/// Guards a member that dies mid-run (kill -9 of its process) under
/// `--on-fault stop`: reported with its pid and status, exit 4, every step
/// recorded before it kept.
#[test]
fn a_dead_member_is_reported() {
    let _g = serial();
    let w = Work::new();
    let run = start(&w, &["run", "--no-figures", "paper", "--rate", "200", "--on-fault", "stop", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    let id = run_id(&w, "r");
    let (pid, _) = member_of(&w, "r", "twin-3").expect("twin-3 runs");
    assert!(signal("KILL", pid));
    let o = run.wait();
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains(&format!("twin-3 (pid {pid}) exited unexpectedly")), "{}", stderr(&o));
    let last = json(&w.path("r/summary.json"))["last_step"].as_u64().unwrap();
    assert!((1..1000).contains(&last), "last step {last}");
    assert_eq!(read(&w.path("r/trajectory.csv")).lines().count() as u64, 1 + 4 * (last + 1));
    assert_clean(&w, &id);
}

/// Guards isolation: two runs at once (different scenarios, one slowed down)
/// never see each other's messages; both equal their sims.
#[test]
fn two_runs_at_once_never_see_each_other() {
    let _g = serial();
    let w = Work::new();
    let a = start(&w, &["-q", "run", "--no-figures", "paper", "--out", "a", "--rate", "2000"], &[]);
    let b = start(&w, &["-q", "run", "--no-figures", "paper-random-dos", "--out", "b"], &[]);
    let (oa, ob) = (a.wait(), b.wait());
    assert!(oa.status.success(), "{}", stderr(&oa));
    assert!(ob.status.success(), "{}", stderr(&ob));
    for (run, name) in [("a", "paper"), ("b", "paper-random-dos")] {
        let sim = format!("sim-{run}");
        assert!(w.run(&["-q", "sim", "--no-figures", name, "--out", &sim]).status.success());
        assert_eq!(
            read(&w.path(&format!("{run}/trajectory.csv"))),
            read(&w.path(&format!("{sim}/trajectory.csv"))),
            "{run}"
        );
        assert_clean(&w, &run_id(&w, run));
    }
}

/// Guards the killed orchestrator: after SIGKILL every child exits on its own
/// within about a second, and the next start cleans the stale shared memory.
#[test]
fn a_killed_orchestrator_leaves_nothing_for_long() {
    let _g = serial();
    let w = Work::new();
    let run = start(
        &w,
        &["-q", "run", "--no-figures", "paper", "--steps", "100000", "--rate", "200", "--out", "killed"],
        &[],
    );
    wait_until_stepping(&w, "killed");
    let id = run_id(&w, "killed");
    let bus = bus(&w, &id);
    assert!(!bus.shm_files().is_empty());
    assert!(Command::new("kill").arg("-KILL").arg(run.pid().to_string()).status().unwrap().success());
    drop(run.wait());
    assert!(
        eventually(Duration::from_secs(3), || processes_with(&id).is_empty()),
        "children outlived the orchestrator"
    );
    let o = w.run(&["-q", "run", "--no-figures", "paper", "--steps", "5", "--out", "next"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(bus.shm_files(), Vec::<PathBuf>::new(), "the next start removed the killed run's shared memory");
    assert!(!bus.root().exists());
    assert_clean(&w, &run_id(&w, "next"));
}

/// Guards the durable record: the orchestrator killed with SIGKILL at
/// several moments (soon after start, mid-run, with a window) leaves a
/// folder marked INCOMPLETE whose lines are the sim's, step for step, with
/// no summary; `plot` draws it, `replay` reproduces it up to its last
/// complete step and `verify` agrees (the record once existed only at the
/// end: a killed run left `scenario.toml` alone).
#[test]
fn a_killed_orchestrator_leaves_a_record_that_plots_and_replays() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "--no-figures", "paper", "--out", "sim"]).status.success());
    let sim = read(&w.path("sim/trajectory.csv"));
    for (out, at, window) in [("k1", 3, "1"), ("k2", 400, "1"), ("k3", 700, "8")] {
        let args = ["-q", "run", "--no-figures", "paper", "--rate", "500", "--window", window, "--out", out];
        let run = start(&w, &args, &[]);
        wait_for_step(&w, out, at);
        let id = run_id(&w, out);
        assert!(signal("KILL", run.pid()));
        drop(run.wait());
        let dir = w.path(out);
        assert!(dir.join("INCOMPLETE").exists(), "{out}: not marked incomplete");
        assert!(!dir.join("summary.json").exists(), "{out}: a summary of a record cut short");
        let text = read(&dir.join("trajectory.csv"));
        let whole = &text[..text.rfind('\n').map_or(0, |i| i + 1)];
        assert!(sim.starts_with(whole), "{out}: the record's lines are not the sim's");
        let steps = whole.lines().count().saturating_sub(1) / 4;
        assert!(steps as u64 > at, "{out}: {steps} steps recorded, killed after step {at}");
        let o = w.run(&["-q", "plot", out, "--out", &format!("{out}-plot")]);
        assert!(o.status.success(), "{out}: plot: {}", stderr(&o));
        let o = w.run(&["-q", "replay", out]);
        assert!(o.status.success(), "{out}: replay: {}", stderr(&o));
        let replayed = read(&w.path(&format!("{out}-replay/trajectory.csv")));
        assert!(whole.starts_with(&replayed), "{out}: the replay is not the record");
        assert!(replayed.lines().count() + 4 >= whole.lines().count(), "{out}: the replay stopped early");
        // And `verify` agrees with the record, as far as it goes.
        let o = w.run(&["verify", out]);
        assert!(o.status.success(), "{out}: verify: {}{}", stdout(&o), stderr(&o));
        assert!(stdout(&o).contains("an incomplete record"), "{out}: {}", stdout(&o));
        assert!(eventually(Duration::from_secs(3), || processes_with(&id).is_empty()), "{out}: members outlived it");
        // What the killed run left in /dev/shm, as the next run would clean it.
        let b = bus(&w, &id);
        b.clean_dead_nodes();
        b.remove_files();
        assert_eq!(b.shm_files(), Vec::<PathBuf>::new(), "{out}: shared memory left");
    }
}

/// Guards respawn of real processes (the default policy): a member of each
/// role killed with SIGKILL, or hung with SIGSTOP past the deadline, in
/// strict lockstep and with a window, is started again as a new process from
/// its state after the last recorded step, and the trajectory is
/// byte-identical to the sim's. (The chosen steps 1, 5, 333, 999, 1000 are
/// covered in threads, `tests/engine.rs`; here the process is what matters.)
#[test]
fn respawn_keeps_the_trajectory() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "--no-figures", "paper", "--out", "sim"]).status.success());
    let want = read(&w.path("sim/trajectory.csv"));
    let faults: &[(&str, &str, &[&str])] = &[
        ("KILL", "leader", &[]),
        ("KILL", "twin-2", &[]),
        ("KILL", "agent-3", &["--window", "8"]),
        ("KILL", "attacker", &["--window", "8"]),
        ("STOP", "agent-2", &["--step-deadline", "300"]),
    ];
    for (i, (sig, member, extra)) in faults.iter().enumerate() {
        let out = format!("r{i}");
        let mut args = vec!["-q", "run", "--no-figures", "paper", "--rate", "500", "--out", &out];
        args.extend_from_slice(extra);
        let run = start(&w, &args, &[]);
        wait_until_stepping(&w, &out);
        let (pid, _) = member_of(&w, &out, member).expect("the member runs");
        assert!(signal(sig, pid));
        // Back as a new process: the fact the run's status shows.
        assert!(
            eventually(Duration::from_secs(10), || member_of(&w, &out, member).is_some_and(|(_, inc)| inc == 1)),
            "{member} did not come back"
        );
        assert!(ctl_ok(&w, &out, &["rate", "max"]));
        let o = run.wait();
        assert!(o.status.success(), "{sig} {member} {extra:?}: {}", stderr(&o));
        assert!(read(&w.path(&format!("{out}/trajectory.csv"))) == want, "{sig} {member}: the trajectory changed");
        let events = read(&w.path(&format!("{out}/events.jsonl")));
        assert!(
            events.contains(&format!("\"event\":\"respawned\",\"member\":\"{member}\",\"incarnation\":1")),
            "{events}"
        );
        assert_clean(&w, &run_id(&w, &out));
    }
}

/// `twinlayer ctl --run RUN ARGS` succeeded.
fn ctl_ok(w: &Work, run: &str, args: &[&str]) -> bool {
    let mut all = vec!["ctl", "--run", run];
    all.extend_from_slice(args);
    w.run(&all).status.success()
}

/// Guards the chaos case: `kill -9` of random members while the run goes on
/// (ten kills, any role, at any point of a step) leaves the trajectory
/// byte-identical to the undisturbed run, with every kill recorded.
#[test]
fn random_kill_9_keeps_the_trajectory() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "--no-figures", "paper", "--steps", "2000", "--out", "sim"]).status.success());
    let run =
        start(&w, &["-q", "run", "--no-figures", "paper", "--steps", "2000", "--rate", "1000", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    let id = run_id(&w, "r");
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let mut kills = 0;
    for _ in 0..10 {
        let members: Vec<u32> = processes_with(&id).into_iter().filter(|&p| p != run.pid()).collect();
        if members.is_empty() {
            break;
        }
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        let victim = members[(rng % members.len() as u64) as usize];
        if signal("KILL", victim) {
            kills += 1;
        }
        // The next kill once the victim is replaced (or the run is over).
        eventually(Duration::from_secs(5), || {
            let now = processes_with(&id);
            now.is_empty() || (!now.contains(&victim) && now.len() == members.len())
        });
    }
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(kills >= 5, "only {kills} kills landed");
    assert!(read(&w.path("r/trajectory.csv")) == read(&w.path("sim/trajectory.csv")), "the trajectory changed");
    let respawns = read(&w.path("r/events.jsonl")).matches("\"event\":\"respawned\"").count();
    assert!(respawns >= kills, "{respawns} respawns recorded for {kills} kills");
    assert_clean(&w, &id);
}

/// Guards respawn after kill-all rounds in quick succession (finding: three
/// in one second ended a run with iceoryx2's
/// `ExceedsMaxSupportedSubscribers`): every member process is killed three
/// times, each round as soon as the run steps again, and the trajectory is
/// the sim's, every death recorded, no restored member stalls, nothing
/// left behind.
#[test]
fn kill_all_rounds_keep_the_trajectory() {
    let _g = serial();
    let w = Work::new();
    // 8 s at 500 steps/s: the three rounds end long before the run, even
    // on a loaded machine (each round's `ctl status` is a process).
    assert!(w.run(&["-q", "sim", "--no-figures", "paper", "--steps", "4000", "--out", "sim"]).status.success());
    let run = start(&w, &["-q", "run", "--no-figures", "paper", "--steps", "4000", "--rate", "500", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    let id = run_id(&w, "r");
    let mut killed = 0;
    for _ in 0..3 {
        let members: Vec<u32> = processes_with(&id).into_iter().filter(|&p| p != run.pid()).collect();
        assert_eq!(members.len(), 10, "members of the paper's run besides the orchestrator");
        killed += members.iter().filter(|&&p| signal("KILL", p)).count();
        let k = status(&w, "r").and_then(|s| s["step"].as_u64()).expect("the run answers");
        wait_for_step(&w, "r", k + 2);
    }
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("r/trajectory.csv")) == read(&w.path("sim/trajectory.csv")), "the trajectory changed");
    let events = read(&w.path("r/events.jsonl"));
    let respawns = events.matches("\"event\":\"respawned\"").count();
    assert!(respawns >= killed, "{respawns} respawns recorded for {killed} kills");
    // Every member restored at once gets its state: none misses the step
    // deadline after a round (finding: the burst of a round overflowed the
    // inboxes, and under load all followers stalled until respawned again).
    assert!(!events.contains("missed the deadline"), "a restored member stalled:\n{events}");
    assert_clean(&w, &id);
}

/// Guards the protocol between processes over Zenoh (the transport between
/// hosts, here on loopback): `run --transport zenoh` writes the sim's
/// trajectory byte for byte, in strict lockstep and with a window under
/// chaos (a member killed with SIGKILL every 77 steps and respawned, its
/// inbox a new Zenoh subscription each time), and leaves nothing behind.
#[test]
fn processes_over_zenoh_equal_sim_under_chaos() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "--no-figures", "paper", "--out", "sim"]).status.success());
    let want = read(&w.path("sim/trajectory.csv"));
    for (out, extra) in [("z1", &[][..]), ("z8", &["--window", "8", "--chaos", "77"][..])] {
        let mut args = vec!["-q", "run", "--no-figures", "paper", "--transport", "zenoh", "--out", out];
        args.extend_from_slice(extra);
        let o = w.run(&args);
        assert!(o.status.success(), "{extra:?}: {}", stderr(&o));
        assert!(read(&w.path(&format!("{out}/trajectory.csv"))) == want, "{extra:?}: the trajectory changed");
        let respawns = read(&w.path(&format!("{out}/events.jsonl"))).matches("\"event\":\"respawned\"").count();
        assert_eq!(respawns, if extra.is_empty() { 0 } else { 12 }, "{extra:?}");
        assert_clean(&w, &run_id(&w, out));
    }
}

/// A `twinlayer host` daemon of the test's on a free port of 127.0.0.1,
/// over QUIC (mutual TLS) with keys of the test's authority (`ca/NAME`), and keys for the
/// orchestrator that reaches it (`--keys ca/main`).
pub(crate) fn daemon(w: &Work, name: &str, extra: &[&str]) -> Daemon {
    w.keys("main", &["127.0.0.1"]);
    let keys = w.keys(name, &["127.0.0.1"]);
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("quic/127.0.0.1:{port}");
    let mut args = vec!["host", "--listen", &endpoint, "--name", name, "--keys", &keys];
    args.extend_from_slice(extra);
    Daemon::spawn(w.command(&args), endpoint)
}

/// Guards placement on other hosts (here a daemon on loopback): with the
/// agents on host `edge`, started by its daemon, the run writes the sim's
/// trajectory; under chaos the remote agents killed are respawned there
/// (their ends reported by the daemon); and when the daemon itself is killed
/// with SIGKILL mid-run, its members start again on the orchestrator's host
/// (a `host-lost` event in the record) and the trajectory still does not change
/// by a bit. A host that does not answer is an error naming it, before
/// anything runs.
#[test]
fn members_on_another_host_keep_the_trajectory() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "--no-figures", "paper", "--out", "sim"]).status.success());
    let want = read(&w.path("sim/trajectory.csv"));
    let mut edge = daemon(&w, "edge", &[]);
    let hosts =
        |endpoint: &str| format!("[[host]]\nname = \"edge\"\nendpoint = \"{endpoint}\"\nmembers = [\"agent-*\"]\n");
    w.write("hosts.toml", &hosts(&edge.endpoint));
    let o = w.run(&[&PAPER_ON_HOSTS[..], &["--window", "4", "--chaos", "50", "--out", "h"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("h/trajectory.csv")) == want, "with agents on another host the trajectory changed");
    let events = read(&w.path("h/events.jsonl"));
    assert!(events.contains("on host edge"), "no remote member was killed and respawned: {events}");
    assert!(read(&w.path("h/placement.toml")).contains("\"agent-1\" = \"edge\""));
    assert_clean(&w, &run_id(&w, "h"));
    assert_host_clean(&w, &run_id(&w, "h"), "edge");

    let run = start(&w, &[&PAPER_ON_HOSTS[..], &["--rate", "300", "--out", "lost"]].concat(), &[]);
    wait_for_step(&w, "lost", 20);
    assert!(signal("KILL", edge.child.id()));
    let _ = edge.child.wait();
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("lost/trajectory.csv")) == want, "losing a host changed the trajectory");
    let events = read(&w.path("lost/events.jsonl"));
    assert!(events.contains("\"event\":\"host-lost\",\"host\":\"edge\""), "the loss is not recorded: {events}");
    // No member of the run is left, on either host (the lost host's exit by themselves).
    assert_clean(&w, &run_id(&w, "lost"));

    // Nobody listens there any more.
    let o = w.run(&[&PAPER_ON_HOSTS[..], &["--out", "nohost"]].concat());
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("host edge") && stderr(&o).contains("cannot be reached"), "{}", stderr(&o));
    // The killed daemon's shared memory goes when a daemon starts there again.
    let mut again = daemon(&w, "edge", &[]);
    assert_host_clean(&w, &run_id(&w, "lost"), "edge");
    let _ = again.child.kill();
}

/// Guards `--on-fault drop` across hosts: when a host is lost, its
/// followers leave together, at one step (here followers 3 and 4, whose
/// agents and twin-4 ran on `edge`, its daemon killed with SIGKILL), rather
/// than being started again; the run goes on with the others to the end,
/// the record names both drops (and the host, when its loss is noticed
/// first: over QUIC a killed host is silent, noticed by the step deadline
/// or by its lease, whichever ends first), nothing is respawned, and the
/// record replays to the same bits.
#[test]
fn a_lost_hosts_followers_leave_under_drop() {
    let _g = serial();
    let w = Work::new();
    let mut edge = daemon(&w, "edge", &[]);
    w.write(
        "hosts.toml",
        &format!(
            "[[host]]\nname = \"edge\"\nendpoint = \"{}\"\nmembers = [\"agent-3\", \"agent-4\", \"twin-4\"]\n",
            edge.endpoint
        ),
    );
    let args = [&PAPER_ON_HOSTS[..], &["--on-fault", "drop", "--rate", "300", "--out", "drop"]].concat();
    let run = start(&w, &args, &[]);
    wait_for_step(&w, "drop", 20);
    assert!(signal("KILL", edge.child.id()));
    let _ = edge.child.wait();
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    let events = read(&w.path("drop/events.jsonl"));
    let steps_of = |needle: &str| -> Vec<u64> {
        events
            .lines()
            .filter(|l| l.contains(needle))
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["step"].as_u64().unwrap())
            .collect()
    };
    let (drop3, drop4) = (steps_of("{\"follower\":3}"), steps_of("{\"follower\":4}"));
    assert!(drop3.len() == 1 && drop3 == drop4, "followers 3 and 4 did not leave together: {events}");
    let lost = steps_of("\"event\":\"host-lost\",\"host\":\"edge\"");
    assert!(lost.is_empty() || lost == drop3, "they did not leave at the step the host was lost: {events}");
    assert!(!events.contains("\"respawned\""), "a member was started again: {events}");
    let o = w.run(&["-q", "replay", "drop"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("drop-replay/trajectory.csv")) == read(&w.path("drop/trajectory.csv")), "the replay differs");
    assert_clean(&w, &run_id(&w, "drop"));
    // The killed daemon's shared memory goes when a daemon starts there again.
    let mut again = daemon(&w, "edge", &[]);
    assert_host_clean(&w, &run_id(&w, "drop"), "edge");
    let _ = again.child.kill();
}

/// Guards a daemon serving two runs at once: each run has its own
/// services and gateway on the host (and its own Zenoh keys), so two runs
/// with their agents on the same daemon, side by side, both write the sim's
/// trajectory, and both leave nothing behind.
#[test]
fn one_daemon_serves_two_runs_at_once() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "--no-figures", "paper", "--out", "sim"]).status.success());
    let want = read(&w.path("sim/trajectory.csv"));
    let mut edge = daemon(&w, "edge", &[]);
    w.write(
        "hosts.toml",
        &format!("[[host]]\nname = \"edge\"\nendpoint = \"{}\"\nmembers = [\"agent-*\"]\n", edge.endpoint),
    );
    let first = start(&w, &[&PAPER_ON_HOSTS[..], &["--rate", "500", "--out", "one"]].concat(), &[]);
    wait_for_step(&w, "one", 10);
    let second = start(&w, &[&PAPER_ON_HOSTS[..], &["--window", "4", "--rate", "500", "--out", "two"]].concat(), &[]);
    wait_for_step(&w, "two", 10);
    assert!(status(&w, "one").is_some(), "the first run ended before the second was under way");
    for (run, out) in [(first, "one"), (second, "two")] {
        let o = run.wait();
        assert!(o.status.success(), "{out}: {}", stderr(&o));
        assert!(read(&w.path(&format!("{out}/trajectory.csv"))) == want, "{out}: the trajectory changed");
        assert_clean(&w, &run_id(&w, out));
        assert_host_clean(&w, &run_id(&w, out), "edge");
    }
    let _ = edge.child.kill();
}

/// Guards a live run's folder: another `run`, a `sim` or a `replay` into it,
/// even with `--force`, is refused (exit 2, "in use") before it writes
/// anything: the folder's scenario.toml stays the live run's (a refused
/// second run once overwrote it), and the live run ends as it would have.
#[test]
fn a_live_runs_folder_is_not_overwritten() {
    let _g = serial();
    let w = Work::new();
    let run = start(&w, &["-q", "run", "paper", "--rate", "300", "--steps", "400", "--out", "live"], &[]);
    wait_until_stepping(&w, "live");
    let scenario = read(&w.path("live/scenario.toml"));
    assert!(w.run(&["-q", "sim", "paper", "--steps", "5", "--out", "other"]).status.success());
    for args in [
        &["-q", "run", "paper-as-printed", "--out", "live", "--force"][..],
        &["-q", "sim", "paper-as-printed", "--out", "live", "--force"][..],
        &["-q", "replay", "other", "--out", "live", "--force"][..],
    ] {
        let o = w.run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains("is in use by a live run"), "{args:?}: {}", stderr(&o));
        assert!(read(&w.path("live/scenario.toml")) == scenario, "{args:?} overwrote the live run's scenario");
    }
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(w.run(&["-q", "sim", "paper", "--steps", "400", "--out", "sim"]).status.success());
    assert!(read(&w.path("live/trajectory.csv")) == read(&w.path("sim/trajectory.csv")));
}

/// Guards local security: every shared-memory file of a live run — the
/// node counter iceoryx2 makes for every user (`…global_mgmt`, mode 0666,
/// into which another user once wrote and stopped every `ctl`) included — is
/// this user's only, and so is the runs' folder.
#[test]
fn a_runs_files_are_this_users_only() {
    use std::os::unix::fs::PermissionsExt as _;
    let _g = serial();
    let w = Work::new();
    let run = start(&w, &["-q", "run", "paper", "--rate", "200", "--steps", "400", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    let files = bus(&w, &run_id(&w, "r")).shm_files();
    assert!(files.iter().any(|f| f.to_string_lossy().ends_with(".global_mgmt")), "{files:?}");
    for f in &files {
        let mode = std::fs::metadata(f).map(|m| m.permissions().mode() & 0o777).unwrap_or(0);
        assert_eq!(mode & 0o077, 0, "{} is mode {mode:o}", f.display());
    }
    let root = std::fs::metadata(w.runtime_dir()).unwrap().permissions().mode() & 0o777;
    assert_eq!(root, 0o700, "the runs' folder is mode {root:o}");
    assert!(run.wait().status.success());
}

/// Guards the runs' folder: one that is a symbolic link (another user who
/// made it first could have a run write where it points) or, as root,
/// another user's (who could move or remove this user's runs) is refused
/// with the reason before anything runs; `ctl` refuses it too.
#[test]
fn an_unsafe_runs_folder_is_refused() {
    let w = Work::new();
    std::fs::create_dir_all(w.path("elsewhere")).unwrap();
    std::os::unix::fs::symlink(w.path("elsewhere"), w.path("link")).unwrap();
    let mut cases = vec![(w.path("link"), "is a symbolic link")];
    if rustix::process::geteuid().is_root() {
        std::fs::create_dir_all(w.path("theirs")).unwrap();
        let nobody = rustix::process::Uid::from_raw(65534);
        rustix::fs::chown(w.path("theirs"), Some(nobody), None).unwrap();
        cases.push((w.path("theirs"), "belongs to uid 65534"));
    }
    for (root, says) in cases {
        for args in [&["-q", "run", "paper", "--steps", "5", "--out", "r"][..], &["ctl", "ls"][..]] {
            let o = w.command(args).env(twinlayer_ipc::registry::ROOT_ENV, &root).output().unwrap();
            assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
            assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
        }
        assert!(!w.path("r").exists(), "a run folder was made for a run refused");
        assert!(
            std::fs::read_dir(w.path("elsewhere")).unwrap().next().is_none(),
            "something was written through the link"
        );
    }
}

/// Guards local security against a second local user (as root: one created
/// by the test, removed after). While the paper runs, that user can read
/// and write none of the run's shared memory (iceoryx2's node counter
/// included) nor anything in the runs' folder, can create nothing there,
/// cannot signal the run's processes, and its `ctl` finds no run to
/// command, with the owner's runs' folder or its own; the owner's `ctl`
/// still works and the trajectory is the sim's.
#[test]
fn a_second_user_can_neither_read_nor_disturb_a_run() {
    let Some(other) = crate::common::OtherUser::for_test() else { return };
    let _g = serial();
    let w = Work::new();
    // The test's folder open to others, as a home or /tmp is: what guards the
    // runs' folder is then its own mode.
    std::fs::set_permissions(w.path(""), std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    assert!(w.run(&["-q", "sim", "paper", "--out", "sim"]).status.success());
    let run = start(&w, &["-q", "run", "paper", "--rate", "400", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    // Paused while the other user tries: every member is there throughout.
    assert!(ctl_ok(&w, "r", &["pause"]));
    let id = run_id(&w, "r");
    let mut targets: Vec<PathBuf> = bus(&w, &id).shm_files();
    assert!(targets.iter().any(|f| f.to_string_lossy().ends_with(".global_mgmt")), "{targets:?}");
    let mut dirs = vec![w.runtime_dir()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            if e.file_type().unwrap().is_dir() {
                dirs.push(e.path());
            }
            targets.push(e.path());
        }
    }
    // The other user tries every file: to read it, to append to it, and
    // (in the runs' folder; /dev/shm is everyone's) to make one beside it.
    let script = r#"for f in "$@"; do
        cat "$f" >/dev/null 2>&1 && echo "read $f"
        printf x | dd of="$f" conv=notrunc,nocreat oflag=append status=none 2>/dev/null && echo "wrote $f"
        d=$(dirname "$f")
        [ "$d" != /dev/shm ] && (: >"$d/intruder") 2>/dev/null && echo "made a file beside $f"
    done; exit 0"#;
    let names: Vec<String> = targets.iter().map(|p| p.display().to_string()).collect();
    let mut args = vec!["-c", script, "sh"];
    args.extend(names.iter().map(String::as_str));
    let o = other.command("sh", &args).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stdout(&o), "", "the other user got in");
    // Nor can it signal the orchestrator or a member.
    let member = processes_with(&id).into_iter().find(|&p| p != run.pid()).expect("a member");
    for pid in [run.pid(), member] {
        let o = other.command("kill", &["-STOP", &pid.to_string()]).output().unwrap();
        assert!(!o.status.success(), "the other user stopped pid {pid}");
    }
    // Its ctl, with the owner's runs' folder or its own, commands nothing.
    let bin = std::path::Path::new(crate::common::BIN);
    let runnable = other.command(crate::common::BIN, &["--version"]).output().is_ok_and(|o| o.status.success());
    if runnable {
        let root = w.runtime_dir().display().to_string();
        let o = other
            .command(bin.to_str().unwrap(), &["ctl", "--run", &id, "stop"])
            .env(twinlayer_ipc::registry::ROOT_ENV, &root)
            .output()
            .unwrap();
        assert!(!o.status.success(), "ctl stop of the owner's run: {}", stdout(&o));
        assert!(stderr(&o).contains("belongs to uid 0"), "{}", stderr(&o));
        let o = other.command(bin.to_str().unwrap(), &["ctl", "--run", &id, "stop"]).output().unwrap();
        assert!(!o.status.success() && stderr(&o).contains("no twinlayer run is running"), "{}", stderr(&o));
    } else {
        eprintln!("note: the other user cannot run {} (its folders are closed); ctl not tried as it", bin.display());
    }
    // The owner's ctl still works, and the run is undisturbed.
    assert!(status(&w, "r").is_some(), "the owner's ctl stopped working");
    assert!(ctl_ok(&w, "r", &["resume"]));
    assert!(ctl_ok(&w, "r", &["rate", "max"]));
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("r/trajectory.csv")) == read(&w.path("sim/trajectory.csv")), "the trajectory changed");
    assert_clean(&w, &id);
}

/// The CPUs this test process may run on, from /proc (as `0-1`, `3`, …).
fn allowed_cpus() -> Vec<usize> {
    let status = read(std::path::Path::new("/proc/self/status"));
    let list = status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:")).unwrap().trim().to_owned();
    let mut cpus = Vec::new();
    for part in list.split(',') {
        match part.split_once('-') {
            Some((a, b)) => cpus.extend(a.parse::<usize>().unwrap()..=b.parse().unwrap()),
            None => cpus.push(part.parse().unwrap()),
        }
    }
    cpus
}

/// Guards placement on the CPUs (`run --cpus`): the trajectory is the sim's
/// for every placement — one CPU, spread, the operating system's, and
/// `auto`, which times two placements and moves every process mid-run —
/// also under chaos; the members really run where they were put (their
/// affinity, read from /proc while the run is live); the summary says where
/// and why; and a CPU this process may not use is refused before anything
/// is made.
#[test]
fn every_placement_keeps_the_trajectory() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "--no-figures", "paper", "--steps", "2000", "--out", "sim"]).status.success());
    let want = read(&w.path("sim/trajectory.csv"));
    let cpus = allowed_cpus();
    let (one, all) = (cpus[cpus.len() - 1].to_string(), format!("{}-{}", cpus[0], cpus[cpus.len() - 1]));
    let cases: &[&[&str]] = &[
        &["--cpus", "auto"],
        &["--cpus", "os"],
        &["--cpus", &one],
        &["--cpus", &all],
        &["--cpus", &one, "--chaos", "150"],
        &["--cpus", "auto", "--chaos", "300"],
    ];
    for (i, extra) in cases.iter().enumerate() {
        let out = format!("r{i}");
        let mut args = vec!["-q", "run", "--no-figures", "paper", "--steps", "2000", "--out", &out];
        args.extend_from_slice(extra);
        let o = w.run(&args);
        assert!(o.status.success(), "{extra:?}: {}", stderr(&o));
        assert!(read(&w.path(&format!("{out}/trajectory.csv"))) == want, "{extra:?}: the trajectory changed");
        let placed = json(&w.path(&format!("{out}/summary.json")))["performance"]["cpus"].as_str().unwrap().to_owned();
        match extra[1] {
            "auto" if cpus.len() > 1 => assert!(placed.contains("timed 100 steps each"), "{placed}"),
            "os" => assert!(placed.contains("operating system"), "{placed}"),
            c if c == one => assert!(placed.starts_with(&format!("every process on CPU {one}")), "{placed}"),
            _ => {}
        }
        assert!(read(&w.path(&format!("{out}/summary.md"))).contains(&placed));
        assert_clean(&w, &run_id(&w, &out));
    }
    // Where the members are: every one on the CPU asked for.
    // Steps enough that it is still running when stopped, however slow the checks.
    let live =
        ["-q", "run", "--no-figures", "paper", "--rate", "200", "--steps", "1000000", "--cpus", &one, "--out", "live"];
    let run = start(&w, &live, &[]);
    wait_until_stepping(&w, "live");
    for member in ["leader", "attacker", "twin-1", "agent-4"] {
        let (pid, _) = member_of(&w, "live", member).expect("the member runs");
        let status = read(std::path::Path::new(&format!("/proc/{pid}/status")));
        let on = status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:")).unwrap().trim().to_owned();
        assert_eq!(on, one, "{member}");
    }
    assert!(ctl_ok(&w, "live", &["stop"]));
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&w, &run_id(&w, "live"));
    // A CPU this process may not run on: refused, nothing made.
    let o = w.run(&["-q", "run", "--no-figures", "paper", "--cpus", "1000", "--out", "refused"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("CPU 1000 is not one this process may run on"), "{}", stderr(&o));
    assert!(!w.path("refused").exists());
}

/// What `member` of a scenario's run received of `kind`, by step, as read
/// by a spy subscribed to its iceoryx2 inbox while the run goes (up to step `last`).
fn received_by(
    w: &Work,
    name: &str,
    member: twinlayer_wire::msg::Member,
    kind: twinlayer_wire::msg::Kind,
    last: u64,
) -> std::collections::BTreeMap<u64, Vec<f64>> {
    use twinlayer_wire::msg::Header;
    let out = format!("{name}-run-{member}");
    let run = start(w, &["-q", "run", "--no-figures", name, "--rate", "300", "--out", &out], &[]);
    wait_until_stepping(w, &out);
    let bus = bus(w, &run_id(w, &out));
    let node = bus.named_node("spy").unwrap();
    let spy = twinlayer_ipc::Own::open(&node, member).unwrap();
    let mut seen = std::collections::BTreeMap::new();
    let until = std::time::Instant::now() + Duration::from_secs(60);
    while !seen.contains_key(&last) && std::time::Instant::now() < until {
        // What is published to the member rings the bell while a spy stands in.
        let _ = spy.listener.timed_wait(|_| {}, Duration::from_millis(100));
        while let Ok(Some(sample)) = spy.subscriber.receive() {
            if let Ok(m) = Header::from(*sample.user_header()).message(sample.payload())
                && m.kind == kind
            {
                seen.entry(m.k).or_insert(m.payload.to_vec());
            }
        }
    }
    drop(spy);
    // What was to be seen is seen: the rest of the run would show nothing more.
    let _ = w.run(&["ctl", "--run", &out, "stop"]);
    let o = run.wait();
    assert!(o.status.success(), "{name}: {}", stderr(&o));
    seen
}

/// What twin 1 of a scenario's run was delivered, by step (see [`received_by`]).
fn deliveries_to_twin_1(w: &Work, name: &str, last: u64) -> std::collections::BTreeMap<u64, Vec<Option<f64>>> {
    use twinlayer_wire::msg::{Kind, Member};
    use twinlayer_wire::payload::{Delivery, Payload};
    let seen = received_by(w, name, Member::twin(1), Kind::Delivery, last);
    seen.into_iter().map(|(k, p)| (k, Delivery::decode(&p).expect("a delivery").links)).collect()
}

/// Guards that the attacks on readings happen on the wire between real
/// processes (DESIGN.md §10): in paper-sensor, what agent 3 reads from the
/// adversary's process, off its iceoryx2 inbox, is its plant's y (the sim's)
/// plus 0.1 over [300, 450) and y itself around it; agent 4 gets no
/// reference over [750, 800) and one around it.
#[test]
fn the_adversary_process_passes_the_attacked_readings() {
    use twinlayer_wire::msg::{Kind, Member};
    use twinlayer_wire::payload::{Payload, Readings};
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "--no-figures", "paper-sensor", "--out", "sim"]).status.success());
    let y3: std::collections::BTreeMap<u64, f64> = read(&w.path("sim/trajectory.csv"))
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[1] == "3")
        .map(|f| (f[0].parse().unwrap(), f[7].parse().unwrap()))
        .collect();
    let three = received_by(&w, "paper-sensor", Member::agent(3), Kind::Readings, 460);
    for k in [299, 300, 301, 400, 449, 450, 451] {
        let r = Readings::decode(&three[&k]).expect("readings");
        let want = if (300..450).contains(&k) { y3[&k] + 0.1 } else { y3[&k] };
        assert_eq!(r.y, want, "agent 3 at k = {k}");
        assert!(r.reference, "agent 3's reference is not attacked, k = {k}");
    }
    let four = received_by(&w, "paper-sensor", Member::agent(4), Kind::Readings, 810);
    for k in [749, 750, 799, 800] {
        let r = Readings::decode(&four[&k]).expect("readings");
        assert_eq!(r.reference, !(750..800).contains(&k), "agent 4's reference at k = {k}");
    }
}

/// Guards that each attack on links happens on the wire between real
/// processes: what twin 1 (hearing twin 4, then the leader) was delivered
/// by the adversary's process, read off its iceoryx2 inbox by a spy,
/// differs from what the sim says was sent — y₀ and ỹ₄ — by exactly the
/// attack over its steps, and equals it before and after (no DoS after 208).
#[test]
fn the_adversary_process_publishes_the_attacked_values() {
    let _g = serial();
    let w = Work::new();
    // (scenario, steps to see through, what twin 1 should get at k from y0 and ỹ₄ by step)
    type Want = fn(u64, &dyn Fn(u64) -> f64, &dyn Fn(u64) -> f64) -> [Option<f64>; 2];
    let cases: [(&str, u64, Want); 4] = [
        ("paper-fdi", 510, |k, y0, yt4| {
            [Some(yt4(k)), Some(if (300..500).contains(&k) { y0(k) + 0.3 } else { y0(k) })]
        }),
        ("paper-replay", 710, |k, y0, yt4| {
            [Some(yt4(k)), Some(y0(if (400..700).contains(&k) { 100 + (k - 400) % 100 } else { k }))]
        }),
        ("paper-delay", 610, |k, y0, yt4| [Some(yt4(if (300..600).contains(&k) { k - 3 } else { k })), Some(y0(k))]),
        ("paper-loss", 760, |k, y0, yt4| {
            let lost = |from| (250..750).contains(&k) && twinlayer_core::rng::link_draw(1, from, 1, k) < 0.3;
            [(!lost(4)).then(|| yt4(k)), (!lost(0)).then(|| y0(k))]
        }),
    ];
    for (name, last, want) in cases {
        let sim = format!("{name}-sim");
        assert!(w.run(&["-q", "sim", "--no-figures", name, "--out", &sim]).status.success());
        // y₀(k) and ỹ₄(k) by step, as the leader and twin 4 sent them.
        let rows: Vec<Vec<String>> = read(&w.path(&format!("{sim}/trajectory.csv")))
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(str::to_owned).collect())
            .collect();
        let column = |id: &str, col: usize| -> std::collections::BTreeMap<u64, f64> {
            rows.iter().filter(|f| f[1] == id).map(|f| (f[0].parse().unwrap(), f[col].parse().unwrap())).collect()
        };
        let (y0, yt4) = (column("1", 2), column("4", 4));
        let seen = deliveries_to_twin_1(&w, name, last);
        for k in [250, 299, 300, 400, 499, 500, 599, 600, 699, 700, 749, 750] {
            if k <= last {
                assert!(seen.contains_key(&k), "{name}: the spy saw no delivery of step {k}");
            }
        }
        for (k, links) in seen.iter().filter(|(k, _)| **k > 208) {
            let got: [Option<f64>; 2] = [links[0], links[1]];
            assert_eq!(got, want(*k, &|s| y0[&s], &|s| yt4[&s]), "{name}, step {k}: what twin 1 got");
        }
    }
}

/// Guards the cost growing with the system, not faster (a run of 256
/// followers once missed the first step's deadline with 283 members and
/// never got past it): 256 followers on a ring, 515 processes, run 1 000
/// steps in strict lockstep with no step's deadline missed and no member
/// respawned — the deadline fixed per step (2 s, whatever the system's
/// size) — and write the sim's trajectory byte for byte.
#[test]
fn two_hundred_and_fifty_six_followers_miss_no_deadline() {
    let _g = serial();
    let w = Work::new();
    let pinned: Vec<String> = (1..=256).step_by(4).map(|i| i.to_string()).collect();
    let pinned = format!("topology.pinned=[{}]", pinned.join(","));
    let scenario = ["ring64", "--set", "topology.n=256", "--set", &pinned, "--steps", "1000"];
    let sim = [&["-q", "sim", "--no-figures"][..], &scenario, &["--out", "sim"]].concat();
    assert!(w.run(&sim).status.success());
    let o = w.run(&[&["-q", "run", "--no-figures"][..], &scenario, &["--out", "run"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("run/trajectory.csv")) == read(&w.path("sim/trajectory.csv")), "the trajectory changed");
    let events = read(&w.path("run/events.jsonl"));
    assert!(!events.contains("respawned") && !events.contains("deadline"), "{events}");
    assert_eq!(json(&w.path("run/summary.json"))["steps"].as_u64(), Some(1000));
    assert_clean(&w, &run_id(&w, "run"));
}
