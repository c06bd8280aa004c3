//! End-to-end tests of live operation: `twinlayer ctl` against a real running
//! system (real processes over real iceoryx2), chaos mode, and `replay`.
//!
//! Where a command lands depends on wall time, so these tests never assert
//! the step a command took effect at; they assert what must hold whatever it
//! is: the command is recorded with its step, it changed the trajectory, and
//! the replay of the record reproduces the trajectory bit for bit.

use std::time::Duration;

use crate::common::{
    Work, assert_clean, bus, eventually, json, read, run_id, serial, start, stderr, stdout, wait_for_step,
    wait_until_stepping,
};
use twinlayer_control::ControlClient;
use twinlayer_wire::control::codec::{decode_reply, encode_command};
use twinlayer_wire::control::{Command, Refusal, VERSION};

/// `twinlayer ctl --run RUN ARGS`, checked to succeed; its stdout.
fn ctl(w: &Work, run: &str, args: &[&str]) -> String {
    let mut all = vec!["ctl", "--run", run];
    all.extend_from_slice(args);
    let o = w.run(&all);
    assert!(o.status.success(), "ctl {args:?} failed: {}", stderr(&o));
    stdout(&o)
}

/// `twinlayer ctl --run RUN ARGS`, checked to fail with exit `code`; its stderr.
fn ctl_fails(w: &Work, run: &str, args: &[&str], code: i32) -> String {
    let mut all = vec!["ctl", "--run", run];
    all.extend_from_slice(args);
    let o = w.run(&all);
    assert_eq!(o.status.code(), Some(code), "ctl {args:?}: {}{}", stdout(&o), stderr(&o));
    stderr(&o)
}

/// `twinlayer replay RUN` succeeds and writes `traj`, the original's trajectory,
/// exactly; `twinlayer verify RUN` agrees.
fn assert_replays(w: &Work, run: &str, traj: &str) {
    let o = w.run(&["replay", run, "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path(&format!("{run}-replay/trajectory.csv"))) == traj, "the replay of {run} differs from it");
    // And `verify` says so, in place.
    let o = w.run(&["verify", run]);
    assert!(o.status.success(), "verify {run}: {}", stderr(&o));
}

fn events(w: &Work, run: &str) -> Vec<serde_json::Value> {
    read(&w.path(&format!("{run}/events.jsonl"))).lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

fn count(events: &[serde_json::Value], kind: &str) -> usize {
    events.iter().filter(|e| e["event"] == kind).count()
}

/// Runs one live session against `run paper --rate 250` with `extra`
/// arguments: DoS, an actuation attack, a kill, pause/step/resume and a rate
/// change; then checks the record and that `replay` reproduces it exactly.
fn live_session(extra: &[&str]) {
    let w = Work::new();
    let mut args = vec!["run", "--no-figures", "paper", "--rate", "250", "--out", "r"];
    args.extend_from_slice(extra);
    let run = start(&w, &args, &[]);
    // Past the scenario's own DoS (the last ends at k = 208), so that the
    // session's DoS never meets one, whatever the machine's speed.
    wait_for_step(&w, "r", 210);

    let status = ctl(&w, "r", &["status"]);
    assert!(status.contains("running") && status.contains("agent-4") && status.contains("χ_1 = 0.01*k"), "{status}");
    let json_status: serde_json::Value = serde_json::from_str(&ctl(&w, "r", &["status", "--json"])).unwrap();
    assert_eq!(json_status["members"].as_array().unwrap().len(), 10, "{json_status}");
    let dos = ctl(&w, "r", &["dos", "start", "--for", "12"]);
    assert!(dos.contains("DoS on every link for k in"), "{dos}");
    assert!(ctl(&w, "r", &["aa", "set", "2", "0.002*t"]).contains("χ_2 = 0.002*t from k ="));
    // The next DoS once this one is over: "for k in [a, b)".
    let interval = &dos[dos.find("for k in [").unwrap() + 10..];
    let end: u64 = interval[interval.find(", ").unwrap() + 2..interval.find(')').unwrap()].parse().unwrap();
    wait_for_step(&w, "r", end);
    assert!(ctl(&w, "r", &["dos", "start", "--links", "0->1,3->2", "--for", "10"]).contains("links 0->1, 3->2"));
    assert!(ctl(&w, "r", &["kill", "agent", "2"]).contains("agent-2 killed"));
    ctl(&w, "r", &["pause"]);
    assert!(eventually(Duration::from_secs(5), || ctl(&w, "r", &["status"]).contains("PAUSED")));
    assert!(ctl(&w, "r", &["step", "3"]).contains("then pause"));
    assert!(ctl(&w, "r", &["aa", "clear", "3"]).contains("no actuation attack on follower 3"));
    ctl(&w, "r", &["resume"]);
    ctl(&w, "r", &["rate", "max"]);
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));

    let ev = events(&w, "r");
    assert_eq!(count(&ev, "changed"), 4, "{ev:?}");
    assert_eq!(count(&ev, "killed"), 1);
    assert_eq!(count(&ev, "respawned"), 1);
    for c in ["pause", "step 3", "resume", "rate max"] {
        assert!(ev.iter().any(|e| e["event"] == "command" && e["command"] == c), "{c} not recorded");
    }
    let summary = json(&w.path("r/summary.json"));
    assert_eq!(summary["complete"], true);

    // The changes changed the trajectory; the replay reproduces it exactly.
    assert!(w.run(&["sim", "--no-figures", "paper", "--out", "plain", "-q"]).status.success());
    let traj = read(&w.path("r/trajectory.csv"));
    assert_ne!(traj, read(&w.path("plain/trajectory.csv")), "the live changes had no effect");
    assert_replays(&w, "r", &traj);
    assert_eq!(count(&events(&w, "r-replay"), "changed"), 4);
    assert_clean(&w, &run_id(&w, "r"));
}

/// Guards live control in strict lockstep: each command is answered with its
/// step, recorded, and changes the run as the replay of its record does.
#[test]
fn live_commands_replay_exactly() {
    let _g = serial();
    live_session(&[]);
}

/// Guards live changes under windowed grants, where a change takes effect
/// beyond the granted window: the replay still reproduces the run exactly.
#[test]
fn live_commands_replay_exactly_with_a_window() {
    let _g = serial();
    live_session(&["--window", "8"]);
}

/// The alarms up after step `k` of a record, as `ctl status` words them:
/// raised by an `alarm` event, ended by its `alarm-cleared`, oldest first.
fn alarms_up_at(events: &[serde_json::Value], k: u64) -> Vec<String> {
    let site = |e: &serde_json::Value| {
        let on = e["link"].as_str().map_or_else(|| format!("r{}", e["follower"]), str::to_owned);
        let layer = e["layer"].as_str().unwrap().to_uppercase();
        (format!("{} on {on} ({layer})", e["statistic"].as_str().unwrap()), e["follower"].clone())
    };
    let mut up: Vec<((String, serde_json::Value), u64)> = Vec::new();
    for e in events.iter().filter(|e| e["step"].as_u64().unwrap() <= k) {
        match e["event"].as_str() {
            Some("alarm") => up.push((site(e), e["step"].as_u64().unwrap())),
            Some("alarm-cleared") => up.retain(|(s, _)| *s != site(e)),
            _ => {}
        }
    }
    up.into_iter().map(|((s, _), since)| format!("{s} since {since}")).collect()
}

/// Guards the alarms in `ctl status`: paper-replay run live and paused at
/// a step past the replay's start (k = 400) where its record has alarms up,
/// `status --json` lists exactly the alarms up there in the sim's record of
/// the same scenario, and `status` shows them.
#[test]
fn status_lists_the_alarms_up() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["sim", "--no-figures", "paper-replay", "--out", "plain", "-q"]).status.success());
    let sim = events(&w, "plain");
    let run = start(&w, &["run", "--no-figures", "paper-replay", "--rate", "50", "--out", "r"], &[]);
    wait_for_step(&w, "r", 300);
    ctl(&w, "r", &["pause"]);
    let json_status = || -> serde_json::Value { serde_json::from_str(&ctl(&w, "r", &["status", "--json"])).unwrap() };
    assert!(eventually(Duration::from_secs(5), || json_status()["paused"] == true));
    let paused = json_status()["step"].as_u64().unwrap();
    // The first step from there on, past 400, at which the record has alarms up.
    let target = (paused.max(400)..1000).find(|&k| !alarms_up_at(&sim, k).is_empty()).expect("alarms after 400");
    if target > paused {
        ctl(&w, "r", &["step", &(target - paused).to_string()]);
    }
    assert!(
        eventually(Duration::from_secs(30), || {
            let s = json_status();
            s["paused"] == true && s["step"].as_u64() == Some(target)
        }),
        "the run did not pause at step {target}"
    );
    let want = alarms_up_at(&sim, target);
    let got: Vec<String> =
        json_status()["alarms"].as_array().unwrap().iter().map(|a| a.as_str().unwrap().to_owned()).collect();
    assert_eq!(got, want, "at step {target}");
    let text = ctl(&w, "r", &["status"]);
    assert!(text.contains(&format!("alarms   {}", want[0])), "{text}");
    assert!(ctl(&w, "r", &["stop"]).contains("the run ends here"));
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&w, &run_id(&w, "r"));
}

/// Guards the control plane against bad input while a run goes on: malformed
/// bytes and a foreign protocol version get error replies, refused commands
/// exit 2 with the reason, and none of it changes the run, which then stops
/// on `ctl stop` with the steps so far written and equal to the sim's, and
/// replays to the same step (a replay once ran every step).
#[test]
fn bad_commands_are_refused_and_change_nothing() {
    let _g = serial();
    let w = Work::new();
    let o = w.run(&["ctl", "status"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("no twinlayer run is running"), "{}", stderr(&o));

    let run = start(&w, &["run", "--no-figures", "paper", "--rate", "200", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    let id = run_id(&w, "r");
    {
        let bus = bus(&w, &id);
        let node = bus.named_node("test-client").unwrap();
        let client = ControlClient::open(&node).unwrap();
        let reply = |bytes: &[u8]| decode_reply(&client.call(bytes, Duration::from_secs(5)).unwrap()).unwrap();
        let e = reply(&[0xff, 0xff, 0xff]).unwrap_err();
        assert!(matches!(&e, Refusal::Malformed(m) if m.contains("malformed control message")), "{e}");
        let mut other = encode_command(&Command::Pause);
        other[0] = (VERSION + 1) as u8;
        let e = reply(&other).unwrap_err();
        let foreign = format!("protocol version {}", VERSION + 1);
        assert!(matches!(&e, Refusal::Malformed(m) if m.contains(&foreign)), "{e}");
    }
    assert!(ctl_fails(&w, "r", &["kill", "twin", "9"], 2).contains("no member twin-9"));
    assert!(ctl_fails(&w, "r", &["aa", "set", "1", "k*z"], 2).contains("k*z"));
    assert!(ctl_fails(&w, "r", &["dos", "start", "--links", "2->1"], 2).contains("not a link of the topology: 2->1"));
    assert!(ctl_fails(&w, "r", &["dos", "start", "--links", "2-"], 2).contains("quote it"));
    assert!(ctl_fails(&w, "r", &["kill", "leader", "3"], 2).contains("the leader has no id"));
    let add = ["add", "follower", "--id", "5", "--plant", "0.5*u", "--twin", "0.5*u", "--hears", "4", "--host", "edge"];
    assert!(ctl_fails(&w, "r", &add, 2).contains("this run has no other hosts"));
    assert!(ctl_fails(&w, "nope", &["status"], 2).contains("no running run is `nope`"));
    // A count of steps past the end saturates at the end (it once wrapped:
    // "steps 62..60", and never paused).
    let said = ctl(&w, "r", &["step", "18446744073709551615"]);
    let range = said.split("steps ").nth(1).and_then(|r| r.split(" then").next()).unwrap_or_default().to_owned();
    let ends: Vec<u64> = range.split("..").filter_map(|v| v.trim().parse().ok()).collect();
    assert!(ends.len() == 2 && ends[0] <= ends[1] && ends[1] == 1000, "{said}");
    assert!(ctl(&w, "r", &["stop"]).contains("the run ends here"));
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("stopped by `ctl stop`"), "{}", stdout(&o));
    let summary = json(&w.path("r/summary.json"));
    assert_eq!(summary["complete"], false);
    let last = summary["last_step"].as_u64().unwrap();
    assert!(last > 0 && last < 1000, "{last}");
    let ev = events(&w, "r");
    assert_eq!(count(&ev, "changed"), 0, "a refused command changed the model: {ev:?}");
    // The steps run are the sim's, row for row.
    assert!(w.run(&["sim", "--no-figures", "paper", "--out", "plain", "-q"]).status.success());
    let rows = read(&w.path("r/trajectory.csv"));
    assert!(read(&w.path("plain/trajectory.csv")).starts_with(&rows));
    assert_eq!(rows.lines().count() as u64, 1 + 4 * (last + 1));
    // Its replay stops where the record stops (it once ran every step).
    assert_replays(&w, "r", &rows);
    assert_clean(&w, &id);
}

/// Guards the soak of the issue: a kill -9 every 100 steps over 5 050 steps
/// (50 kills of random members) loses no step and changes no bit; and chaos
/// with a window and another seed likewise. (The run goes on past the last
/// kill: one at the very last step may land after the member's done, and
/// then the run ends with nothing to respawn — seen once in CI.)
#[test]
fn chaos_keeps_every_step_and_every_bit() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["sim", "--no-figures", "paper", "--steps", "5050", "--out", "plain", "-q"]).status.success());
    for (out, extra) in [("c100", &["--chaos", "100"][..]), ("c37", &["--chaos", "37:5", "--window", "8"][..])] {
        let mut args = vec!["run", "--no-figures", "paper", "--steps", "5050", "--out", out];
        args.extend_from_slice(extra);
        let o = w.run(&args);
        assert!(o.status.success(), "{out}: {}", stderr(&o));
        assert_eq!(
            read(&w.path(&format!("{out}/trajectory.csv"))),
            read(&w.path("plain/trajectory.csv")),
            "{out}: chaos changed the trajectory"
        );
        let ev = events(&w, out);
        let kills = 5050 / if out == "c100" { 100 } else { 37 };
        let log = stderr(&o);
        let warned: Vec<&str> = log.lines().filter(|l| l.contains("WARN") && !l.contains("killed")).take(8).collect();
        assert_eq!(count(&ev, "killed"), kills, "{out}: {warned:?}");
        assert_eq!(count(&ev, "respawned"), kills, "{out}: {warned:?}");
        let faults = &json(&w.path(&format!("{out}/summary.json")))["performance"]["faults"];
        assert_eq!(faults["count"], kills as u64, "{out}: {faults}");
        assert_clean(&w, &run_id(&w, out));
    }
}

/// Guards the laws' memory across real kills (DESIGN.md §11): paper-laws
/// (PID, an expression law, W-MSR, DMFAC per follower) under chaos in
/// processes, strict and windowed, kills twins and agents that run each
/// baseline, and the trajectory is byte-identical to the sim's.
#[test]
fn chaos_with_a_law_per_follower_keeps_every_bit() {
    let _g = serial();
    let w = Work::new();
    assert!(w.run(&["sim", "--no-figures", "paper-laws", "--out", "sim", "-q"]).status.success());
    for (out, extra) in [("c7", &["--chaos", "7:5"][..]), ("c9", &["--chaos", "9:2", "--window", "8"][..])] {
        let mut args = vec!["run", "--no-figures", "paper-laws", "--out", out, "-q"];
        args.extend_from_slice(extra);
        let o = w.run(&args);
        assert!(o.status.success(), "{out}: {}", stderr(&o));
        let ev = events(&w, out);
        let baselines = ["twin-1", "agent-1", "twin-2", "agent-2", "twin-3"];
        let hit = ev.iter().filter(|e| e["event"] == "killed" && baselines.contains(&e["member"].as_str().unwrap()));
        assert!(hit.count() > 0, "{out}: chaos killed no member that runs a baseline");
        assert!(
            read(&w.path(&format!("{out}/trajectory.csv"))) == read(&w.path("sim/trajectory.csv")),
            "{out}: chaos changed the trajectory"
        );
        assert_clean(&w, &run_id(&w, out));
    }
}

/// Guards the adversary's tape and the detectors' memory across real kills
/// (DESIGN.md §10): under chaos, in processes, the adversary is killed
/// mid-replay, mid-delay and while it passes attacked readings, and twins and agents while their detectors
/// watch (each seen in the events), started again from their states, and
/// the trajectory is byte-identical to the sim's and so is every alarm, in
/// strict lockstep and with a window.
#[test]
fn chaos_kills_of_the_adversary_mid_attack_keep_every_bit() {
    let _g = serial();
    let w = Work::new();
    // (scenario, the attack's steps, chaos, extra)
    let cases: &[(&str, std::ops::Range<u64>, &str, &[&str])] = &[
        ("paper-replay", 100..700, "7:3", &[]),
        ("paper-delay", 300..850, "9:4", &["--window", "8"]),
        ("paper-sensor", 300..800, "7:5", &[]),
    ];
    for (name, attacked, chaos, extra) in cases {
        let sim = format!("{name}-sim");
        assert!(w.run(&["sim", "--no-figures", name, "--out", &sim, "-q"]).status.success());
        let out = format!("{name}-chaos");
        let mut args = vec!["run", "--no-figures", name, "--out", &out, "--chaos", chaos, "-q"];
        args.extend_from_slice(extra);
        let o = w.run(&args);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let ev = events(&w, &out);
        let mid_attack = ev
            .iter()
            .filter(|e| e["event"] == "killed" && e["member"] == "attacker")
            .filter(|e| attacked.contains(&e["step"].as_u64().unwrap()))
            .count();
        assert!(mid_attack > 0, "{name}: chaos {chaos} never killed the adversary during its attack");
        let watching = |e: &&serde_json::Value| {
            e["event"] == "killed"
                && e["step"].as_u64().unwrap() > 250
                && ["twin-", "agent-"].iter().any(|r| e["member"].as_str().unwrap().starts_with(r))
        };
        assert!(
            ev.iter().filter(watching).count() > 0,
            "{name}: chaos {chaos} killed no twin or agent while detectors watched"
        );
        assert!(
            read(&w.path(&format!("{out}/trajectory.csv"))) == read(&w.path(&format!("{sim}/trajectory.csv"))),
            "{name}: chaos changed the trajectory"
        );
        let alarms = |ev: &[serde_json::Value]| -> Vec<serde_json::Value> {
            ev.iter().filter(|e| e["event"] == "alarm" || e["event"] == "alarm-cleared").cloned().collect()
        };
        let (got, want) = (alarms(&ev), alarms(&events(&w, &sim)));
        assert!(!want.is_empty(), "{name}: the sim raised no alarm");
        assert_eq!(got, want, "{name}: chaos changed the alarms");
        assert_clean(&w, &run_id(&w, &out));
    }
}

/// Guards `replay`'s refusals: a folder that is not a run, and writing over the original.
#[test]
fn replay_refuses_what_is_not_a_run() {
    let w = Work::new();
    std::fs::create_dir(w.path("empty")).unwrap();
    let o = w.run(&["replay", "empty"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("is not a run folder"), "{}", stderr(&o));
    assert!(w.run(&["sim", "--no-figures", "paper", "--steps", "20", "--out", "s", "-q"]).status.success());
    let o = w.run(&["replay", "s", "--out", "s", "--force"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("never over the original"), "{}", stderr(&o));
    std::fs::write(w.path("s/events.jsonl"), "{\"step\":3,\"event\":\"what\"}\n").unwrap();
    let o = w.run(&["replay", "s"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("events.jsonl:1: not an event"), "{}", stderr(&o));
}

/// The step a recorded change of `kind` took effect at.
fn change_step(events: &[serde_json::Value], kind: &str) -> u64 {
    events
        .iter()
        .find(|e| e["event"] == "changed" && e["change"].get(kind).is_some())
        .unwrap_or_else(|| panic!("no {kind} recorded: {events:?}"))["step"]
        .as_u64()
        .unwrap()
}

/// The steps follower `id` has rows for in `traj` (a trajectory.csv), read with the project's reader.
fn rows_of(traj: &str, id: u32) -> Vec<u64> {
    let rows = twinlayer_core::record::parse_csv(traj).expect("a trajectory.csv");
    rows.iter().filter(|r| r.id == id).map(|r| r.k).collect()
}

/// Guards joining, in lockstep and windowed: `ctl add follower` starts its
/// twin and agent, which are admitted at a boundary; its rows run from that
/// step to the end; killing the joiner respawns it; the replay reproduces
/// the whole trajectory; a duplicate id is refused.
#[test]
fn a_follower_joins_a_running_system() {
    let _g = serial();
    for extra in [&[][..], &["--window", "8"][..]] {
        let w = Work::new();
        let mut args = vec!["run", "--no-figures", "paper", "--rate", "300", "--out", "r"];
        args.extend_from_slice(extra);
        let run = start(&w, &args, &[]);
        wait_until_stepping(&w, "r");
        let add = |id: &'static str| {
            let mut a = vec!["add", "follower", "--id", id, "--plant", "abs(y)*u/(1+abs(y)^2) + 0.6*u"];
            a.extend_from_slice(&["--twin", "abs(y)*u/(1+abs(y)^2) + u", "--hears", "2,4", "--twin-y0", "0.1"]);
            a
        };
        assert!(ctl(&w, "r", &add("5")).contains("follower 5 joins, hearing 2, 4"));
        assert!(ctl_fails(&w, "r", &add("3"), 2).contains("follower 3 is in the run already"));
        assert!(eventually(Duration::from_secs(5), || ctl(&w, "r", &["status"]).contains("agent-5")));
        assert!(ctl(&w, "r", &["kill", "agent", "5"]).contains("agent-5 killed"));
        ctl(&w, "r", &["rate", "max"]);
        let o = run.wait();
        assert!(o.status.success(), "{extra:?}: {}", stderr(&o));
        assert!(stdout(&o).contains("4 followers at the start, 5 in the record"), "{}", stdout(&o));
        let ev = events(&w, "r");
        let k0 = change_step(&ev, "add-follower");
        assert_eq!(count(&ev, "respawned"), 1, "{extra:?}");
        let traj = read(&w.path("r/trajectory.csv"));
        assert_eq!(rows_of(&traj, 5), (k0..=1000).collect::<Vec<_>>(), "{extra:?}");
        assert_eq!(rows_of(&traj, 1).len(), 1001);
        assert_replays(&w, "r", &traj);
        assert_clean(&w, &run_id(&w, "r"));
    }
}

/// Guards the `drop` fault policy: a killed agent and a killed twin take
/// their followers out at the step (redone without them), the followers left
/// without a path from the leader are warned about, a killed leader is
/// respawned instead, the run completes, and the replay reproduces it.
#[test]
fn drop_policy_shrinks_the_topology() {
    let _g = serial();
    let w = Work::new();
    let run = start(&w, &["run", "--no-figures", "paper", "--rate", "300", "--on-fault", "drop", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    ctl(&w, "r", &["kill", "agent", "1"]);
    assert!(eventually(Duration::from_secs(5), || !ctl(&w, "r", &["status"]).contains("twin-1 ")));
    ctl(&w, "r", &["kill", "twin", "3"]);
    assert!(eventually(Duration::from_secs(5), || !ctl(&w, "r", &["status"]).contains("agent-3 ")));
    ctl(&w, "r", &["kill", "leader"]);
    ctl(&w, "r", &["rate", "max"]);
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("followers 2, 4 lost every path to the leader"), "{}", stderr(&o));
    let ev = events(&w, "r");
    let drops: Vec<u64> = ev
        .iter()
        .filter(|e| e["event"] == "changed" && e["change"].get("drop-follower").is_some())
        .map(|e| e["step"].as_u64().unwrap())
        .collect();
    assert_eq!(drops.len(), 2, "{ev:?}");
    assert_eq!(count(&ev, "respawned"), 1, "the leader is respawned, not dropped");
    let traj = read(&w.path("r/trajectory.csv"));
    assert_eq!(rows_of(&traj, 1), (0..drops[0]).collect::<Vec<_>>());
    assert_eq!(rows_of(&traj, 3), (0..drops[1]).collect::<Vec<_>>());
    assert_eq!(rows_of(&traj, 2).len(), 1001);
    assert_eq!(json(&w.path("r/summary.json"))["complete"], true);
    assert_replays(&w, "r", &traj);
    assert_clean(&w, &run_id(&w, "r"));
}

/// Guards joining by hand: a twin and an agent a person starts with `--join`
/// announce themselves, are admitted together at a boundary, and are
/// recorded and replayed like any joiner; the hand-started agent, killed,
/// comes back as the orchestrator's own child; a follower that cannot join
/// is refused with the reason.
#[test]
fn processes_started_by_hand_join() {
    let _g = serial();
    let w = Work::new();
    let run = start(&w, &["run", "--no-figures", "paper", "--rate", "300", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    let o = w.run(&["twin", "--run", "r", "--join", "--id", "2", "--model", "u", "--hears", "1"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("follower 2 is in the run already"), "{}", stderr(&o));
    let by_hand = |role: &str, args: &[&str]| {
        let mut all = vec![role, "--run", "r", "--join", "--id", "5"];
        all.extend_from_slice(args);
        w.command(&all).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap()
    };
    let mut twin = by_hand("twin", &["--model", "abs(y)*u/(1+abs(y)^2) + u", "--hears", "2,4", "--y0", "0.1"]);
    // Its announcement answered (it says so before it waits): the
    // orchestrator knows of it, and must not admit it without its agent.
    let mut said = std::io::BufReader::new(twin.stderr.take().unwrap());
    let mut line = String::new();
    std::io::BufRead::read_line(&mut said, &mut line).unwrap();
    assert!(line.contains("waiting for agent-5"), "{line}");
    assert!(!ctl(&w, "r", &["status"]).contains("twin-5"), "admitted before its agent came");
    let mut agent = by_hand("agent", &["--plant", "abs(y)*u/(1+abs(y)^2) + 0.6*u"]);
    let incarnation = |w: &Work| -> Option<u64> {
        let s: serde_json::Value = serde_json::from_str(&ctl(w, "r", &["status", "--json"])).ok()?;
        s["members"].as_array()?.iter().find(|m| m["member"] == "agent-5")?["incarnation"].as_u64()
    };
    assert!(eventually(Duration::from_secs(5), || incarnation(&w) == Some(0)), "agent-5 was not admitted");
    agent.kill().unwrap();
    agent.wait().unwrap();
    assert!(eventually(Duration::from_secs(5), || incarnation(&w) == Some(1)), "agent-5 did not come back");
    ctl(&w, "r", &["rate", "max"]);
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    let t = twin.wait_with_output().unwrap();
    let mut rest = String::new();
    let _ = std::io::Read::read_to_string(&mut said, &mut rest);
    assert!(t.status.success(), "the hand-started twin: {rest}");
    let ev = events(&w, "r");
    let k0 = change_step(&ev, "add-follower");
    assert_eq!(count(&ev, "respawned"), 1);
    let traj = read(&w.path("r/trajectory.csv"));
    assert_eq!(rows_of(&traj, 5), (k0..=1000).collect::<Vec<_>>());
    assert_replays(&w, "r", &traj);
    assert_clean(&w, &run_id(&w, "r"));
}

/// Guards changes that wait while the membership changes under them: with a
/// wide window a DoS change waits beyond the granted steps while follower 3
/// is dropped; the change then applies to the shrunk scenario (follower 3
/// stays gone), and follower 3 added back later reuses its id. The replay
/// reproduces every row.
#[test]
fn a_change_waiting_while_a_follower_is_dropped() {
    let _g = serial();
    let w = Work::new();
    let run = start(
        &w,
        &["run", "--no-figures", "paper", "--rate", "100", "--window", "16", "--on-fault", "drop", "--out", "r"],
        &[],
    );
    wait_until_stepping(&w, "r");
    ctl(&w, "r", &["dos", "start", "--links", "0->1", "--for", "5"]);
    ctl(&w, "r", &["kill", "agent", "3"]);
    assert!(eventually(Duration::from_secs(5), || !ctl(&w, "r", &["status"]).contains("agent-3 ")));
    let add = ["add", "follower", "--id", "3", "--plant", "abs(y)*u/(1+abs(y)^2) + 0.5*u"];
    let mut args = add.to_vec();
    args.extend_from_slice(&["--twin", "abs(y)*u/(1+abs(y)^3) + 0.8*u", "--hears", "2", "--pinned"]);
    assert!(ctl(&w, "r", &args).contains("follower 3 joins"));
    ctl(&w, "r", &["rate", "max"]);
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    let ev = events(&w, "r");
    let (dropped, added) = (change_step(&ev, "drop-follower"), change_step(&ev, "add-follower"));
    assert!(dropped < added, "{ev:?}");
    let traj = read(&w.path("r/trajectory.csv"));
    let three = rows_of(&traj, 3);
    assert_eq!(three, (0..dropped).chain(added..=1000).collect::<Vec<_>>());
    assert_replays(&w, "r", &traj);
    assert_clean(&w, &run_id(&w, "r"));
}

/// Guards orphans of a killed orchestrator among hand-started members: their
/// parent is not the orchestrator, so they watch its pid; after a kill -9 of
/// the orchestrator an admitted twin and agent started by hand exit by
/// themselves, and the next start removes the run's shared memory.
#[test]
fn hand_started_members_outlive_no_killed_orchestrator() {
    let _g = serial();
    let w = Work::new();
    let run =
        start(&w, &["-q", "run", "--no-figures", "paper", "--steps", "100000", "--rate", "200", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    let id = run_id(&w, "r");
    let by_hand = |role: &str, args: &[&str]| {
        let mut all = vec![role, "--run", "r", "--join", "--id", "5"];
        all.extend_from_slice(args);
        w.command(&all).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap()
    };
    let mut twin = by_hand("twin", &["--model", "abs(y)*u/(1+abs(y)^2) + u", "--hears", "2,4"]);
    let mut agent = by_hand("agent", &["--plant", "abs(y)*u/(1+abs(y)^2) + 0.6*u"]);
    assert!(eventually(Duration::from_secs(5), || ctl(&w, "r", &["status"]).contains("agent-5")), "not admitted");
    assert!(std::process::Command::new("kill").arg("-KILL").arg(run.pid().to_string()).status().unwrap().success());
    drop(run.wait());
    assert!(
        eventually(Duration::from_secs(5), || {
            twin.try_wait().unwrap().is_some() && agent.try_wait().unwrap().is_some()
        }),
        "a hand-started member outlived the orchestrator"
    );
    let o = w.run(&["-q", "run", "--no-figures", "paper", "--steps", "5", "--out", "next"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(bus(&w, &id).shm_files().is_empty(), "the next start removed the killed run's shared memory");
    assert_clean(&w, &id);
    assert_clean(&w, &run_id(&w, "next"));
}

/// Guards the suite's isolation from the user's own runs: a `twinlayer run`
/// under the user's default runs' root (as one started in a terminal beside
/// `cargo test`) is not seen by this test's `ctl` (none is running here),
/// and this test's run is not seen by a `ctl` under the default root.
#[test]
fn a_run_of_the_user_beside_the_suite_is_not_seen() {
    let _g = serial();
    let (user, w) = (Work::new(), Work::new());
    let mut theirs =
        user.command(&["-q", "run", "--no-figures", "paper", "--rate", "20", "--steps", "100000", "--out", "theirs"]);
    theirs.env_remove(twinlayer_ipc::registry::ROOT_ENV);
    let mut theirs = theirs.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let as_user = |args: &[&str]| {
        let mut c = user.command(args);
        c.env_remove(twinlayer_ipc::registry::ROOT_ENV);
        c.output().unwrap()
    };
    assert!(
        eventually(Duration::from_secs(30), || as_user(&["ctl", "--run", "theirs", "status"]).status.success()),
        "the user's run did not start"
    );
    let o = w.run(&["ctl", "status"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("no twinlayer run is running"), "{}", stderr(&o));
    let run = start(&w, &["run", "--no-figures", "paper", "--rate", "2000", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    assert!(!stdout(&as_user(&["ctl", "ls"])).contains(&w.path("r").display().to_string()));
    assert!(ctl(&w, "r", &["stop"]).contains("the run ends here"));
    assert!(run.wait().status.success());
    assert!(as_user(&["ctl", "--run", "theirs", "stop"]).status.success());
    assert!(theirs.wait().unwrap().success());
    assert_clean(&w, &run_id(&w, "r"));
}

/// Guards live commands against input that once killed the orchestrator
/// with nothing recorded: a joiner that breaks down as it starts
/// (`--y0 2e6`), a 40-deep plant whose derivative is too deep, a
/// 20 000-term actuation attack and one of `1/0` (once taken, with a
/// warning, and the run broke down) are refused with the reason (exit 2),
/// nothing changes, and the run ends as the sim does. And findings 8 and
/// 11 of issue 20: joiners whose models break down at their first step
/// (`u/(y-y)`, `u*1e308*1e308`, `exp(1000)*u`, a twin `u/0`; once
/// accepted, and the run ended with exit 3), an attack beyond the
/// divergence bound (`aa set 1 2e6`, once only warned about), and
/// `--hears 0` (pointed to `--pinned`).
#[test]
fn live_commands_that_would_crash_are_refused() {
    let _g = serial();
    let w = Work::new();
    let run = start(&w, &["-q", "run", "--no-figures", "paper", "--rate", "300", "--steps", "600", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    let far = ["add", "follower", "--id", "7", "--plant", "u", "--twin", "u", "--pinned", "--y0", "2e6"];
    assert!(ctl_fails(&w, "r", &far, 2).contains("follower 7 cannot start"));
    let deep = (0..40).fold("u".to_owned(), |acc, _| format!("(u+1)*({acc}+y)"));
    let add = ["add", "follower", "--id", "7", "--plant", &deep, "--twin", "u", "--pinned"];
    let why = ctl_fails(&w, "r", &add, 2);
    assert!(why.contains("nested") || why.contains("derivative"), "{why}");
    let long = vec!["k"; 20_000].join("+");
    let why = ctl_fails(&w, "r", &["aa", "set", "1", &long], 2);
    assert!(why.contains("more than"), "{why}");
    let why = ctl_fails(&w, "r", &["aa", "set", "1", "1/0"], 2);
    assert!(why.contains("is inf at k ="), "{why}");
    for (plant, twin) in [("u/(y-y)", "u"), ("u*1e308*1e308", "u"), ("exp(1000)*u", "u"), ("u", "u/0")] {
        let add = ["add", "follower", "--id", "7", "--plant", plant, "--twin", twin, "--pinned", "--y0", "0.3"];
        let why = ctl_fails(&w, "r", &add, 2);
        assert!(why.contains("follower 7 cannot start: breakdown at step"), "{plant} / {twin}: {why}");
    }
    let why = ctl_fails(&w, "r", &["aa", "set", "1", "2e6"], 2);
    assert!(why.contains("beyond the divergence bound"), "{why}");
    let add = ["add", "follower", "--id", "7", "--plant", "u", "--twin", "u", "--hears", "0"];
    assert!(ctl_fails(&w, "r", &add, 2).contains("--pinned"));
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(count(&events(&w, "r"), "changed"), 0);
    assert!(w.run(&["-q", "sim", "--no-figures", "paper", "--steps", "600", "--out", "sim"]).status.success());
    assert!(read(&w.path("r/trajectory.csv")) == read(&w.path("sim/trajectory.csv")));
}

/// Guards `ctl` under load: 30 `ctl status` at once against one run all get
/// their answer (21 % once failed, the control service full).
#[test]
fn thirty_ctl_calls_at_once_are_all_answered() {
    let _g = serial();
    let w = Work::new();
    let run =
        start(&w, &["-q", "run", "--no-figures", "paper", "--rate", "200", "--steps", "100000", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    let piped = |mut c: std::process::Command| {
        c.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap()
    };
    let calls: Vec<_> = (0..30).map(|_| piped(w.command(&["ctl", "--run", "r", "status", "--json"]))).collect();
    let failed: Vec<String> = calls
        .into_iter()
        .map(|c| c.wait_with_output().unwrap())
        .filter(|o| !o.status.success())
        .map(|o| stderr(&o))
        .collect();
    assert!(failed.is_empty(), "{} of 30 failed: {failed:?}", failed.len());
    assert!(ctl(&w, "r", &["stop"]).contains("the run ends here"));
    assert!(run.wait().status.success());
}
