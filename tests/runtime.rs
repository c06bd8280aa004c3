//! End-to-end tests of `twinlayer run`: real processes over real iceoryx2.
//!
//! Each test runs in a temporary folder of its own, with its own run id (so
//! its own iceoryx2 prefix), and they run one at a time (a lock) so that a
//! busy 2-core machine does not trip step deadlines. Every test checks that
//! no process and no shared memory of its run is left, even when it fails:
//! [`Run`] kills its orchestrator on drop, and the orchestrator kills its
//! children.

mod common;

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use twinlayer_bus::ipc::RunBus;

use common::{
    Work, assert_clean, eventually, json, processes_with, read, run_id, serial, start, stderr, wait_until_stepping,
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
    ];
    for (i, (name, extra)) in cases.iter().enumerate() {
        let (run, sim) = (format!("run{i}"), format!("sim{i}"));
        let mut args = vec!["-q", "run", name, "--out", &run];
        args.extend_from_slice(extra);
        let o = w.run(&args);
        assert!(o.status.success(), "{name} {extra:?}: {}", stderr(&o));
        let mut args = vec!["-q", "sim", name, "--out", &sim];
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
        assert_clean(&run_id(&w, &run));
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
        let run = start(&w, &["-q", "run", "paper", "--steps", "100000", "--rate", "500", "--out", out], &[]);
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
        assert_clean(&id);
    }
}

/// Guards the step deadline under `--on-fault stop`: a member that hangs is
/// reported by name and step, the run ends with exit 4 instead of hanging,
/// the steps before are kept, and the hung process is killed.
#[test]
fn a_hung_member_misses_the_deadline() {
    let _g = serial();
    let w = Work::new();
    let run = start(
        &w,
        &["run", "paper", "--step-deadline", "300", "--on-fault", "stop", "--out", "r"],
        &[("TWINLAYER_FAULT", "hang:agent-2:5")],
    );
    let o = run.wait();
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains("step 5 missed its deadline of 300ms: no done from agent-2"), "{}", stderr(&o));
    let s = json(&w.path("r/summary.json"));
    assert_eq!((s["complete"].as_bool(), s["last_step"].as_u64()), (Some(false), Some(4)));
    assert_eq!(read(&w.path("r/trajectory.csv")).lines().count(), 1 + 5 * 4);
    assert_clean(&run_id(&w, "r"));
}

/// Guards a member that dies mid-run under `--on-fault stop`: reported with
/// its pid and status, exit 4.
#[test]
fn a_dead_member_is_reported() {
    let _g = serial();
    let w = Work::new();
    let o = start(&w, &["run", "paper", "--on-fault", "stop", "--out", "r"], &[("TWINLAYER_FAULT", "crash:twin-3:7")])
        .wait();
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    assert!(stderr(&o).contains("twin-3 (pid") && stderr(&o).contains("exited unexpectedly"), "{}", stderr(&o));
    // It dies as it starts step 7, after its part of step 6; its death is
    // seen at once, possibly before its peers' dones of step 6 are in.
    let last = json(&w.path("r/summary.json"))["last_step"].as_u64().unwrap();
    assert!(last == 5 || last == 6, "last step {last}");
    assert_eq!(read(&w.path("r/trajectory.csv")).lines().count() as u64, 1 + 4 * (last + 1));
    assert_clean(&run_id(&w, "r"));
}

/// Guards isolation: two runs at once (different scenarios, one slowed down)
/// never see each other's messages; both equal their sims.
#[test]
fn two_runs_at_once_never_see_each_other() {
    let _g = serial();
    let w = Work::new();
    let a = start(&w, &["-q", "run", "paper", "--out", "a", "--rate", "2000"], &[]);
    let b = start(&w, &["-q", "run", "paper-random-dos", "--out", "b"], &[]);
    let (oa, ob) = (a.wait(), b.wait());
    assert!(oa.status.success(), "{}", stderr(&oa));
    assert!(ob.status.success(), "{}", stderr(&ob));
    for (run, name) in [("a", "paper"), ("b", "paper-random-dos")] {
        let sim = format!("sim-{run}");
        assert!(w.run(&["-q", "sim", name, "--out", &sim]).status.success());
        assert_eq!(
            read(&w.path(&format!("{run}/trajectory.csv"))),
            read(&w.path(&format!("{sim}/trajectory.csv"))),
            "{run}"
        );
        assert_clean(&run_id(&w, run));
    }
}

/// Guards the killed orchestrator: after SIGKILL every child exits on its own
/// within about a second, and the next start cleans the stale shared memory.
#[test]
fn a_killed_orchestrator_leaves_nothing_for_long() {
    let _g = serial();
    let w = Work::new();
    let run = start(&w, &["-q", "run", "paper", "--steps", "100000", "--rate", "200", "--out", "killed"], &[]);
    wait_until_stepping(&w, "killed");
    let id = run_id(&w, "killed");
    let bus = RunBus::new(&id).unwrap();
    assert!(!bus.shm_files().is_empty());
    assert!(Command::new("kill").arg("-KILL").arg(run.pid().to_string()).status().unwrap().success());
    let killed_at = Instant::now();
    drop(run.wait());
    assert!(
        eventually(Duration::from_secs(3), || processes_with(&id).is_empty()),
        "children outlived the orchestrator"
    );
    let gone_after = killed_at.elapsed();
    assert!(gone_after < Duration::from_secs(3));
    let o = w.run(&["-q", "run", "paper", "--steps", "5", "--out", "next"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(bus.shm_files(), Vec::<PathBuf>::new(), "the next start removed the killed run's shared memory");
    assert!(!bus.root().exists());
    assert_clean(&run_id(&w, "next"));
}

/// Guards respawn (the default policy): a member of each role that dies at a
/// chosen step (the first step, an early one, a late one; in strict lockstep
/// and with a window), or hangs past the deadline, is started again from its
/// state after the last recorded step, redoes the step, and the trajectory is
/// byte-identical to the undisturbed run.
#[test]
fn respawn_keeps_the_trajectory() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "paper", "--out", "sim"]).status.success());
    let want = read(&w.path("sim/trajectory.csv"));
    let faults: &[(&str, &[&str])] = &[
        ("crash:leader:1", &[]),
        ("crash:twin-2:5", &[]),
        ("crash:agent-3:333", &[]),
        ("crash:attacker:999", &[]),
        ("crash:attacker:1", &["--window", "8"]),
        ("crash:twin-4:50", &["--window", "8"]),
        ("crash:agent-1:1000", &["--window", "8"]),
        ("hang:agent-2:20", &["--step-deadline", "300"]),
    ];
    for (i, (fault, extra)) in faults.iter().enumerate() {
        let out = format!("r{i}");
        let mut args = vec!["-q", "run", "paper", "--out", &out];
        args.extend_from_slice(extra);
        let o = start(&w, &args, &[("TWINLAYER_FAULT", fault)]).wait();
        assert!(o.status.success(), "{fault} {extra:?}: {}", stderr(&o));
        assert!(read(&w.path(&format!("{out}/trajectory.csv"))) == want, "{fault} {extra:?}: the trajectory changed");
        let events = read(&w.path(&format!("{out}/events.jsonl")));
        let member = fault.split(':').nth(1).unwrap();
        assert!(
            events.contains(&format!("\"event\":\"respawned\",\"member\":\"{member}\",\"incarnation\":1")),
            "{events}"
        );
        assert_clean(&run_id(&w, &out));
    }
}

/// Guards the chaos case: `kill -9` of random members while the run goes on
/// (ten kills, any role, at any point of a step) leaves the trajectory
/// byte-identical to the undisturbed run, with every kill recorded.
#[test]
fn random_kill_9_keeps_the_trajectory() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["-q", "sim", "paper", "--steps", "2000", "--out", "sim"]).status.success());
    let run = start(&w, &["-q", "run", "paper", "--steps", "2000", "--rate", "1000", "--out", "r"], &[]);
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
        if Command::new("kill").arg("-KILL").arg(victim.to_string()).status().unwrap().success() {
            kills += 1;
        }
        std::thread::sleep(Duration::from_millis(80));
    }
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(kills >= 5, "only {kills} kills landed");
    assert!(read(&w.path("r/trajectory.csv")) == read(&w.path("sim/trajectory.csv")), "the trajectory changed");
    let respawns = read(&w.path("r/events.jsonl")).matches("\"event\":\"respawned\"").count();
    assert!(respawns >= kills, "{respawns} respawns recorded for {kills} kills");
    assert_clean(&id);
}
