//! The protocol, in threads: whole systems run by the real clock
//! ([`twinlayer_orchestrator::run`]) with the real role crates as threads
//! over the in-memory bus ([`ThreadSupervisor`]), checked byte for byte
//! against the in-process sim. No processes, no shared memory, no sleeps:
//! what these tests cover (lockstep, windows, respawn of every role at chosen
//! steps, hung and lying members, the drop policy, joins and every live
//! change with its replay) runs in seconds. What needs real processes
//! (iceoryx2, kill -9, signals, /dev/shm, hand-started joiners) is in
//! `runtime.rs` and `live.rs`.
//!
//! The misbehaving members are here, in test code: each is an endpoint
//! wrapped around a member's own, with a line saying which test uses it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use twinlayer_core::live::{Change, NewFollower};
use twinlayer_core::record::{self, EventKind};
use twinlayer_core::scenario::{self, Overrides, Scenario};
use twinlayer_core::sim::{self, SimOutput};
use twinlayer_ipc::registry::RunInfo;
use twinlayer_net::zenoh::{Security, ZenohEndpoint};
use twinlayer_orchestrator::control::{self, ControlHandle};
use twinlayer_orchestrator::threads::{Launch, ThreadSupervisor, ThreadTransport, ZenohThreads};
use twinlayer_orchestrator::{ControlPort, Ending, FaultPolicy, Outcome, RunOptions};
use twinlayer_wire::bells::{BellBus, BellEndpoint, PATIENCE};
use twinlayer_wire::control::{Answer, Command, Refusal, Reply};
use twinlayer_wire::mem::MemEndpoint;
use twinlayer_wire::msg::{Kind, Member, Message, Role};
use twinlayer_wire::protocol::{Flow, Protocol, Ring};
use twinlayer_wire::transport::{Endpoint, RecvError, SendError};

/// An embedded scenario with `--set` overrides.
fn scenario(name: &str, set: &[(&str, &str)]) -> Scenario {
    let e = scenario::embedded(name).unwrap_or_else(|| panic!("no embedded scenario {name}"));
    let set = set.iter().map(|(p, v)| ((*p).to_owned(), (*v).to_owned())).collect();
    scenario::load(name, e.text, &Overrides { set, ..Overrides::default() }).unwrap()
}

fn opts(window: u64, on_fault: FaultPolicy) -> RunOptions {
    // Generous deadlines: a busy machine must not turn into a fault; the
    // hang test sets its own.
    RunOptions { window, on_fault, step_deadline: Duration::from_secs(10), ..RunOptions::default() }
}

fn info(s: &Scenario, window: u64) -> RunInfo {
    RunInfo {
        run: format!("threads-{}", s.name),
        folder: String::new(),
        scenario: s.name.clone(),
        pid: 0,
        window,
        hosts: vec![],
    }
}

/// Runs `s` in threads under `sup`.
fn run_with<T: ThreadTransport>(
    s: &Scenario,
    sup: &mut ThreadSupervisor<T>,
    o: &RunOptions,
    control: Option<Box<dyn ControlPort>>,
) -> Outcome {
    let never = AtomicBool::new(false);
    twinlayer_orchestrator::run(s, sup, control, info(s, o.window), o, &never, &mut |_| {}).expect("the engine runs")
}

fn csv(out: &SimOutput) -> String {
    record::csv(&out.rows)
}

fn respawned(out: &SimOutput) -> Vec<(u64, String, u32)> {
    out.events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::Respawned { member, incarnation, .. } => Some((e.step, member.clone(), *incarnation)),
            _ => None,
        })
        .collect()
}

/// The recorded live changes, as `replay` reads them.
fn plan(out: &SimOutput) -> Vec<(u64, Change)> {
    out.events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::Changed { change, .. } => Some((e.step, change.clone())),
            _ => None,
        })
        .collect()
}

/// What misbehaves, and how.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Fault {
    /// Dies as it would report step k done (its process gone mid-step).
    /// Used by `respawn_of_every_role_at_chosen_steps`, `stop_policy_ends_the_run`, `drop_policy_*`.
    Crash(u64),
    /// Hangs as it would report step k done, until it is killed.
    /// Used by `a_hung_member_is_killed_and_respawned_after_its_deadline`.
    Hang(u64),
    /// Reports step k done with a state that is not one.
    /// Used by `a_lying_member_is_an_error_not_a_panic`.
    Lie(u64),
}

/// The methods of a wrapping endpoint that only pass on to its `ep`.
macro_rules! forward_to_ep {
    () => {
        fn me(&self) -> Member {
            self.ep.me()
        }

        fn malformed(&self) -> u64 {
            self.ep.malformed()
        }

        fn set_epoch(&mut self, epoch: u64) {
            self.ep.set_epoch(epoch);
        }

        fn fence(&mut self, member: Member, incarnation: u32) {
            self.ep.fence(member, incarnation);
        }
    };
}

/// A member's endpoint with a [`Fault`] at one step.
struct Faulty<E = MemEndpoint> {
    ep: E,
    fault: Fault,
    killed: Arc<AtomicBool>,
}

impl<E: Endpoint> Faulty<E> {
    /// What to do instead of sending `kind` for step `k`, if anything.
    fn intercept(&mut self, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Option<Result<(), SendError>> {
        if kind != Kind::Done {
            return None;
        }
        // As a process that is gone: nothing it sends arrives.
        let crashed = || Err(SendError::Killed { kind, to });
        match self.fault {
            Fault::Crash(at) if at == k => Some(crashed()),
            Fault::Hang(at) if at == k => {
                // As a hung process: nothing more from it until it is killed.
                while !self.killed.load(Ordering::Acquire) {
                    std::thread::park_timeout(Duration::from_millis(1));
                }
                Some(crashed())
            }
            Fault::Lie(at) if at == k => Some(self.ep.send(to, kind, k, &payload[..payload.len() - 1])),
            _ => None,
        }
    }
}

impl<E: Endpoint> Endpoint for Faulty<E> {
    forward_to_ep!();

    fn send_as(&mut self, ring: Ring, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        self.intercept(to, kind, k, payload).unwrap_or_else(|| self.ep.send_as(ring, to, kind, k, payload))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, RecvError> {
        self.ep.recv(timeout)
    }
}

/// Threads whose `member` misbehaves with `fault` in its first incarnation;
/// every other member, and every later incarnation, runs normally.
fn faulty(member: Member, fault: Fault) -> ThreadSupervisor {
    ThreadSupervisor::with_roles(move |launch: Launch| {
        if launch.member == member && launch.start.incarnation == 0 {
            let killed = Arc::clone(&launch.killed);
            launch.run_over(move |ep| Faulty { ep, fault, killed })
        } else {
            launch.run()
        }
    })
}

/// Guards the core promise in threads: for every shipped scenario (the
/// 64-follower ring among them) and the ablations, strict lockstep and
/// windows, the record of the real clock and roles is byte-identical to the
/// sim's, events included.
#[test]
fn threads_equal_sim_for_every_shipped_scenario_and_window() {
    let cases: &[Case] = &[
        ("paper", &[], &[1, 2, 8]),
        ("paper-as-printed", &[], &[1, 64]),
        ("paper-random-dos", &[], &[1, 8]),
        ("paper-link-dos", &[], &[1, 8]),
        ("paper-link-dos", &[("attack.dos.rule", "\"use-received\"")], &[1, 8]),
        ("paper-link-dos", &[("twin_layer", "false")], &[1, 4]),
        ("paper", &[("twin_layer", "false")], &[1, 4]),
        ("paper", &[("agent_control.compensator", "false")], &[1]),
        ("ring64", &[], &[1, 8]),
        // Attacks on links (DESIGN.md §10) and the multiplicative actuation attack.
        ("paper-fdi", &[], &[1, 8]),
        ("paper-replay", &[], &[1, 8]),
        ("paper-delay", &[], &[1, 8]),
        ("paper-loss", &[], &[1, 8]),
        ("paper-delay", &[("twin_layer", "false")], &[1, 4]),
        // Attacks on readings: references and measurements through the adversary.
        ("paper-sensor", &[], &[1, 8]),
        ("paper-sensor", &[("twin_layer", "false")], &[1, 4]),
        // A law per follower (PID, an expression law, W-MSR, DMFAC), with and without twins.
        ("paper-laws", &[], &[1, 8]),
        ("paper-laws", &[("twin_layer", "false")], &[1, 4]),
        ("paper-wmsr", &[("twin_control.law", "\"wmsr\"")], &[1, 8]),
    ];
    for (name, set, windows) in cases {
        let s = scenario(name, set);
        let want = sim::simulate(&s);
        for &w in *windows {
            let got = run_with(&s, &mut ThreadSupervisor::new(), &opts(w, FaultPolicy::Stop), None);
            assert_eq!(got.ending, Ending::Completed, "{name} {set:?} W={w}");
            assert!(csv(&got.out) == csv(&want), "{name} {set:?} W={w}: threads and sim differ");
            assert_eq!(got.out.events, want.events, "{name} {set:?} W={w}");
            assert_eq!(got.members, twinlayer_orchestrator::members(&s).len());
        }
    }
}

/// Guards the adversary's tape as part of its state (DESIGN.md §10): killed
/// while it records a replay, while it replays, in a delay, under loss and
/// false data, in strict lockstep and with a window, the adversary is
/// started again from its state and the record is the sim's.
#[test]
fn killing_the_adversary_mid_attack_changes_nothing() {
    let a = Member::ATTACKER;
    let cases: &[(&str, Member, &[u64])] = &[
        ("paper-replay", a, &[150, 199, 400, 555]),
        ("paper-delay", a, &[300, 302, 700, 760]),
        ("paper-loss", a, &[400]),
        ("paper-fdi", a, &[300, 700]),
        // Readings through the adversary: it, and an agent holding its reference, killed mid-attack.
        ("paper-sensor", a, &[300, 560, 760]),
        ("paper-sensor", Member::agent(4), &[760]),
    ];
    for (name, victim, steps) in cases {
        let s = scenario(name, &[]);
        let want = csv(&sim::simulate(&s));
        for window in [1, 8] {
            for &k in *steps {
                let sup = &mut faulty(*victim, Fault::Crash(k));
                let got = run_with(&s, sup, &opts(window, FaultPolicy::Respawn), None);
                assert_eq!(got.ending, Ending::Completed, "{name}: {victim} at {k}, W={window}");
                assert!(csv(&got.out) == want, "{name}: {victim} at {k}, W={window}: the trajectory changed");
                assert_eq!(respawned(&got.out).len(), 1, "{name}: {victim} at {k}, W={window}");
            }
        }
    }
}

/// A scenario, its `--set`s and the windows to run it with.
type Case = (&'static str, &'static [(&'static str, &'static str)], &'static [u64]);

/// What a member received of one kind: (k, the payload).
type Received = Arc<std::sync::Mutex<Vec<(u64, Vec<f64>)>>>;

/// A member's endpoint that writes down every message of `kind` it
/// receives, as it came off the transport. Used by the tests that the
/// adversary really attacks what twins receive and agents read.
struct Spy<E> {
    ep: E,
    kind: Kind,
    seen: Received,
}

impl<E: Endpoint> Endpoint for Spy<E> {
    forward_to_ep!();

    fn send_as(&mut self, ring: Ring, to: Member, kind: Kind, k: u64, payload: &[f64]) -> Result<(), SendError> {
        self.ep.send_as(ring, to, kind, k, payload)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Message>, RecvError> {
        let m = self.ep.recv(timeout)?;
        if let Some(m) = m.as_ref().filter(|m| m.kind == self.kind) {
            self.seen.lock().unwrap().push((m.k, m.payload.to_vec()));
        }
        Ok(m)
    }
}

/// Runs `s` in threads with what `member` receives of `kind` written down;
/// returns it by step (the first of each step: later copies are duplicates).
fn received_by(s: &Scenario, member: Member, kind: Kind, window: u64) -> std::collections::BTreeMap<u64, Vec<f64>> {
    let seen: Received = Arc::default();
    let log = Arc::clone(&seen);
    let mut sup = ThreadSupervisor::with_roles(move |launch: Launch| {
        if launch.member == member {
            let seen = Arc::clone(&log);
            launch.run_over(move |ep| Spy { ep, kind, seen })
        } else {
            launch.run()
        }
    });
    let got = run_with(s, &mut sup, &opts(window, FaultPolicy::Stop), None);
    assert_eq!(got.ending, Ending::Completed);
    let mut by_step = std::collections::BTreeMap::new();
    for (k, payload) in seen.lock().unwrap().drain(..) {
        by_step.entry(k).or_insert(payload);
    }
    by_step
}

/// What twin `id` was delivered, by step: the values per link, `None` where nothing came.
fn deliveries_to(s: &Scenario, id: u32, window: u64) -> std::collections::BTreeMap<u64, Vec<Option<f64>>> {
    use twinlayer_wire::payload::{Delivery, Payload};
    let got = received_by(s, Member::twin(id), Kind::Delivery, window);
    got.into_iter().map(|(k, p)| (k, Delivery::decode(&p).expect("a delivery").links)).collect()
}

/// Guards that the attacks on readings happen on the wire (DESIGN.md §10):
/// in paper-sensor, what agents 2, 3 and 4 read from the adversary differs
/// from what twin 2 sent and plant 3 measured — the sim's ỹ and y — by
/// exactly each attack of docs/algorithm.md (a reference 0.2 too high over
/// [550, 650), a sensor 0.1 too high over [300, 450), no reference over
/// [750, 800)), and equals it outside their steps.
#[test]
fn the_adversary_really_attacks_what_agents_read() {
    use twinlayer_wire::payload::{Payload, Readings};
    let s = scenario("paper-sensor", &[]);
    let out = sim::simulate(&s);
    let value =
        |k: u64, id: u32, f: &dyn Fn(&record::Row) -> f64| f(out.rows.iter().find(|r| r.k == k && r.id == id).unwrap());
    let yt = |r: &record::Row| r.twin.expect("twins").yt;
    for window in [1, 8] {
        let read = |id| received_by(&s, Member::agent(id), Kind::Readings, window);
        let (two, three, four) = (read(2), read(3), read(4));
        assert_eq!(two.len() as u64, s.steps, "one readings message a step, W={window}");
        for k in 1..=s.steps {
            let r2 = Readings::decode(&two[&k]).unwrap();
            let bias = if (550..650).contains(&k) { 0.2 } else { 0.0 };
            // ỹ(k + 1) is in the record up to the last step's.
            let want_next = if k < s.steps { value(k + 1, 2, &yt) } else { r2.yt_next - bias };
            let add = |v: f64| if bias == 0.0 { v } else { v + bias };
            let want = (true, add(want_next), add(value(k, 2, &yt)));
            assert_eq!((r2.reference, r2.yt_next, r2.yt), want, "agent 2, k={k}");
            assert_eq!(r2.y, value(k, 2, &|r| r.y), "agent 2 reads its true y, k={k}");
            let r3 = Readings::decode(&three[&k]).unwrap();
            let y3 = value(k, 3, &|r| r.y);
            let want = if (300..450).contains(&k) { y3 + 0.1 } else { y3 };
            assert_eq!(r3.y, want, "agent 3's sensor, k={k}");
            let r4 = Readings::decode(&four[&k]).unwrap();
            assert_eq!(r4.reference, !(750..800).contains(&k), "agent 4's reference, k={k}");
        }
    }
}

/// Guards that the attacks happen on the wire, in the real adversary role:
/// what twin 1 receives (it hears twin 4, then the leader) differs from
/// what was sent — the sim's ỹ_4 and y_0 — by exactly each attack of
/// docs/algorithm.md, and equals it outside the attacks' steps.
#[test]
fn the_adversary_really_attacks_what_twins_receive() {
    let sent = |s: &Scenario| {
        let out = sim::simulate(s);
        // y_0(k) and ỹ_4(k) by step, as the leader and twin 4 sent them.
        let mut y0 = vec![0.0; s.steps as usize + 1];
        let mut yt4 = vec![0.0; s.steps as usize + 1];
        for r in out.rows.iter() {
            y0[r.k as usize] = r.y0;
            if r.id == 4 {
                yt4[r.k as usize] = r.twin.expect("twins").yt;
            }
        }
        (y0, yt4)
    };
    let dos = |s: &Scenario, k: u64| s.attack.cuts(k).cut(4, 1);
    for window in [1, 8] {
        // False data: 0->1 carries v + 0.3 over [300, 500).
        let s = scenario("paper-fdi", &[]);
        let (y0, _) = sent(&s);
        for (k, links) in deliveries_to(&s, 1, window) {
            let want = if (300..500).contains(&k) { y0[k as usize] + 0.3 } else { y0[k as usize] };
            assert_eq!(links[1], (!dos(&s, k)).then_some(want), "fdi, W={window}, k={k}");
        }
        // Replay: 0->1 carries y_0 of [100, 200), looped, over [400, 700).
        let s = scenario("paper-replay", &[]);
        let (y0, _) = sent(&s);
        for (k, links) in deliveries_to(&s, 1, window) {
            let from = if (400..700).contains(&k) { 100 + (k - 400) % 100 } else { k };
            assert_eq!(links[1], (!dos(&s, k)).then_some(y0[from as usize]), "replay, W={window}, k={k}");
        }
        // Delay: 4->1 carries ỹ_4(k − 3) over [300, 600).
        let s = scenario("paper-delay", &[]);
        let (_, yt4) = sent(&s);
        for (k, links) in deliveries_to(&s, 1, window) {
            let from = if (300..600).contains(&k) { k - 3 } else { k };
            assert_eq!(links[0], (!dos(&s, k)).then_some(yt4[from as usize]), "delay, W={window}, k={k}");
        }
        // Loss: 4->1 loses exactly the messages the draw says, over [250, 750).
        let s = scenario("paper-loss", &[]);
        let (_, yt4) = sent(&s);
        let mut lost = 0;
        for (k, links) in deliveries_to(&s, 1, window) {
            let drop = (250..750).contains(&k) && twinlayer_core::rng::link_draw(s.seed, 4, 1, k) < 0.3;
            lost += usize::from(drop);
            assert_eq!(links[0], (!dos(&s, k) && !drop).then_some(yt4[k as usize]), "loss, W={window}, k={k}");
        }
        assert!((110..190).contains(&lost), "{lost} of 500 lost at p = 0.3");
    }
}

/// Guards respawn (DESIGN.md §4) for every role at the first step, early,
/// in the middle, at the last two steps, in strict lockstep and with a
/// window: the member dies mid-step, is started again from its state after
/// the last recorded step, redoes the steps since, and the record is the sim's.
#[test]
fn respawn_of_every_role_at_chosen_steps() {
    let s = scenario("paper", &[]);
    let want = csv(&sim::simulate(&s));
    let members = [Member::LEADER, Member::ATTACKER, Member::twin(2), Member::agent(3)];
    for window in [1, 8] {
        for m in members {
            for k in [1, 5, 333, 999, 1000] {
                let got = run_with(&s, &mut faulty(m, Fault::Crash(k)), &opts(window, FaultPolicy::Respawn), None);
                assert_eq!(got.ending, Ending::Completed, "{m} at {k}, W={window}");
                assert!(csv(&got.out) == want, "{m} at {k}, W={window}: the trajectory changed");
                // Noticed at the clock's step: step k in strict lockstep; with a
                // window the member may have run ahead of the record.
                let r = respawned(&got.out);
                assert_eq!(r.len(), 1, "{m} at {k}, W={window}: {r:?}");
                assert_eq!((r[0].1.as_str(), r[0].2), (m.to_string().as_str(), 1), "{m} at {k}, W={window}");
                assert!(if window == 1 { r[0].0 == k } else { r[0].0 <= k }, "{m} at {k}, W={window}: {r:?}");
            }
        }
    }
}

/// Guards the laws' memory as part of a member's state: in paper-laws the
/// twins and agents that run PID (follower 1: its integral and last error),
/// the expression law (2: its last error) and W-MSR (3), killed early, in the
/// middle and at the end, strict and windowed, and with the twin layer off,
/// are started again from their states and the record is the sim's.
#[test]
fn respawn_of_members_running_each_law() {
    let members = [Member::twin(1), Member::agent(1), Member::twin(2), Member::agent(2), Member::twin(3)];
    for (set, members) in [(&[][..], &members[..]), (&[("twin_layer", "false")][..], &members[1..2])] {
        let s = scenario("paper-laws", set);
        let want = csv(&sim::simulate(&s));
        for window in [1, 8] {
            for &m in members {
                for k in [2, 333, 999] {
                    let sup = &mut faulty(m, Fault::Crash(k));
                    let got = run_with(&s, sup, &opts(window, FaultPolicy::Respawn), None);
                    assert_eq!(got.ending, Ending::Completed, "{set:?} {m} at {k}, W={window}");
                    assert!(csv(&got.out) == want, "{set:?} {m} at {k}, W={window}: the trajectory changed");
                    assert_eq!(respawned(&got.out).len(), 1, "{set:?} {m} at {k}, W={window}");
                }
            }
        }
    }
}

/// Guards ring64 (129 member threads) with a respawn in the middle of a
/// windowed run: still the sim's record.
#[test]
fn ring64_with_a_respawn_equals_sim() {
    let s = scenario("ring64", &[]);
    let got = run_with(&s, &mut faulty(Member::twin(33), Fault::Crash(200)), &opts(8, FaultPolicy::Respawn), None);
    assert_eq!(got.ending, Ending::Completed);
    assert!(csv(&got.out) == csv(&sim::simulate(&s)), "the trajectory changed");
    let r = respawned(&got.out);
    assert_eq!(r.len(), 1, "{r:?}");
    assert!(r[0].0 <= 200 && r[0].1 == "twin-33" && r[0].2 == 1, "{r:?}");
}

/// Guards the step deadline: a member that hangs mid-step is noticed when
/// the deadline passes, killed and started again; the record is the sim's.
#[test]
fn a_hung_member_is_killed_and_respawned_after_its_deadline() {
    let s = scenario("paper", &[]);
    let o = RunOptions { step_deadline: Duration::from_millis(200), ..opts(1, FaultPolicy::Respawn) };
    let got = run_with(&s, &mut faulty(Member::agent(2), Fault::Hang(20)), &o, None);
    assert_eq!(got.ending, Ending::Completed);
    assert!(csv(&got.out) == csv(&sim::simulate(&s)));
    let r = respawned(&got.out);
    assert_eq!(r.len(), 1);
    assert_eq!((r[0].0, r[0].1.as_str()), (20, "agent-2"));
    let cause = got.out.events.iter().find_map(|e| match &e.kind {
        EventKind::Respawned { cause, .. } => Some(cause.clone()),
        _ => None,
    });
    assert!(cause.unwrap().contains("missed the deadline of 200ms"));
}

/// Guards `--on-fault stop`: a member that dies ends the run with a fault
/// naming it; the steps before are the sim's.
#[test]
fn stop_policy_ends_the_run() {
    let s = scenario("paper", &[]);
    let got = run_with(&s, &mut faulty(Member::twin(3), Fault::Crash(7)), &opts(1, FaultPolicy::Stop), None);
    match &got.ending {
        Ending::Fault(why) => assert!(why.contains("twin-3") && why.contains("exited unexpectedly"), "{why}"),
        other => panic!("{other:?}"),
    }
    assert_eq!(got.out.last_step, 6);
    assert!(csv(&sim::simulate(&s)).starts_with(&csv(&got.out)));
}

/// Guards a member that reports a state that is not one: the engine says
/// which member and step, as an error, and stops every member (no panic, no
/// hang) — also when only its detector's memory is a value short (paper-replay
/// has detectors: the state decodes, the memory is not its detector's size).
#[test]
fn a_lying_member_is_an_error_not_a_panic() {
    for name in ["paper", "paper-replay"] {
        let s = scenario(name, &[]);
        let mut sup = faulty(Member::agent(1), Fault::Lie(12));
        let never = AtomicBool::new(false);
        let o = opts(1, FaultPolicy::Respawn);
        let err = match twinlayer_orchestrator::run(&s, &mut sup, None, info(&s, 1), &o, &never, &mut |_| {}) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("{name}: a malformed state was accepted"),
        };
        assert!(err.contains("agent-1 sent a malformed state for step 12"), "{name}: {err}");
    }
}

/// Guards the drop policy: a twin that dies at step 300 takes its follower
/// out from that step (a new epoch, recorded as a change); the rest goes on,
/// and the record is exactly what `replay` computes from the recorded change.
#[test]
fn drop_policy_removes_the_follower_and_replays() {
    // paper-delay: twin 4 leaves mid-delay, and with it its links out of the attack.
    for (name, window) in [("paper", 1), ("paper", 8), ("ring64", 4), ("paper-delay", 1), ("paper-delay", 8)] {
        let s = scenario(name, &[]);
        let victim = match name {
            "paper" => Member::twin(2),
            "paper-delay" => Member::twin(4),
            _ => Member::agent(10),
        };
        let got = run_with(&s, &mut faulty(victim, Fault::Crash(300)), &opts(window, FaultPolicy::Drop), None);
        assert_eq!(got.ending, Ending::Completed, "{name} W={window}");
        let plan = plan(&got.out);
        assert_eq!(plan.len(), 1, "{name} W={window}: {plan:?}");
        // Dropped at the clock's step: 300 in strict lockstep; with a window
        // the member may have run ahead of the record.
        let at = plan[0].0;
        assert!(if window == 1 { at == 300 } else { at <= 300 }, "{name} W={window}: {plan:?}");
        assert_eq!(plan[0].1, Change::DropFollower { follower: victim.id }, "{name} W={window}");
        let replay = sim::simulate_with(&s, &plan).unwrap();
        assert!(csv(&got.out) == csv(&replay), "{name} W={window}: the run and its replay differ");
        assert!(!got.out.rows.iter().any(|r| r.k >= at && r.id == victim.id));
    }
}

fn accepted(r: Reply) -> u64 {
    match r {
        Ok(Answer::Accepted { step, .. }) => step,
        other => panic!("{other:?}"),
    }
}

/// Ends the run if the session driving it fails, so that a failed
/// assertion fails the test instead of leaving the run paused forever.
struct StopOnPanic<'a>(&'a ControlHandle);

impl Drop for StopOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let _ = self.0.call(Command::Stop, Duration::from_secs(30));
        }
    }
}

/// `add follower` for a paper-like follower `id` hearing followers 2 and 4.
fn joiner(id: u32) -> Command {
    Command::Change(Change::AddFollower(NewFollower {
        id,
        plant: "abs(y)*u/(1+abs(y)^2) + 0.6*u".into(),
        twin: Some("abs(y)*u/(1+abs(y)^2) + u".into()),
        hears: vec![2, 4],
        pinned: false,
        y0: 0.0,
        twin_y0: 0.1,
    }))
}

/// Drives a live session over the control channel of a run in threads:
/// pause, then every kind of change and a kill, then resume.
fn session(ctl: &ControlHandle, kill: Member) -> Vec<u64> {
    let _guard = StopOnPanic(ctl);
    let call = |c: Command| ctl.call(c, Duration::from_secs(30)).expect("the clock answers");
    let mut steps = vec![accepted(call(Command::Pause))];
    // Refused commands change nothing and say why.
    assert!(matches!(call(Command::Step { steps: 0 }), Err(Refusal::OutOfRange(_))));
    assert!(matches!(call(Command::Kill { member: "twin-9".into() }), Err(Refusal::NoSuchMember { .. })));
    assert!(matches!(
        call(Command::Change(Change::AaSet { follower: 1, signal: "k*z".into(), gain: None })),
        Err(Refusal::Change(_))
    ));
    for c in [
        Command::Change(Change::DosStart { links: None, steps: Some(60) }),
        Command::Change(Change::AaSet { follower: 2, signal: "0.02*k + 0.2*sin(t/50)".into(), gain: None }),
        joiner(5),
        Command::Kill { member: kill.to_string() },
        Command::Step { steps: 40 },
    ] {
        steps.push(accepted(call(c)));
    }
    // `step 40` paused it again 40 steps on: more changes there, then go.
    loop {
        match call(Command::Status) {
            Ok(Answer::Status(s)) if s.paused => break,
            Ok(Answer::Status(_)) => std::thread::yield_now(),
            other => panic!("{other:?}"),
        }
    }
    steps.push(accepted(call(Command::Change(Change::AaClear { follower: 2 }))));
    steps.push(accepted(call(Command::Change(Change::AaSet { follower: 3, signal: "-0.01*k".into(), gain: None }))));
    steps.push(accepted(call(Command::Resume)));
    steps
}

/// Guards live operation end to end in threads: a session of every live
/// change (DoS, actuation attacks, a joining follower), a kill and
/// pause/step/resume, with strict lockstep and a window; the record keeps
/// every command with its step, the joiner's rows start where it joined, and
/// `replay`'s computation of the recorded changes gives the same bits.
#[test]
fn a_live_session_replays_exactly() {
    for (window, kill) in [(1, Member::agent(2)), (8, Member::ATTACKER)] {
        let s = scenario("paper", &[("steps", "3000")]);
        let (port, handle) = control::channel();
        let o = RunOptions { rate: Some(20_000.0), ..opts(window, FaultPolicy::Respawn) };
        let driver = std::thread::spawn(move || session(&handle, kill));
        let got = run_with(&s, &mut ThreadSupervisor::new(), &o, Some(Box::new(port)));
        let steps = driver.join().expect("the session ran");
        assert_eq!(got.ending, Ending::Completed, "W={window}");
        let plan = plan(&got.out);
        assert_eq!(plan.len(), 5, "W={window}: {plan:?}");
        let joined = plan.iter().find(|(_, c)| matches!(c, Change::AddFollower(_))).unwrap().0;
        let rows_of_5: Vec<u64> = got.out.rows.iter().filter(|r| r.id == 5).map(|r| r.k).collect();
        assert_eq!(rows_of_5, (joined..=3000).collect::<Vec<_>>(), "W={window}");
        assert_eq!(respawned(&got.out).len(), 1, "W={window}");
        // A change takes effect beyond the granted window; every one is recorded at its step.
        for (at, _) in &plan {
            assert!(steps.contains(at), "W={window}: a change at {at}, replies {steps:?}");
        }
        let replay = sim::simulate_with(&s, &plan).unwrap();
        assert!(csv(&got.out) == csv(&replay), "W={window}: the run and its replay differ");
        assert!(csv(&got.out) != csv(&sim::simulate(&s)), "W={window}: the changes changed nothing");
    }
}

/// Waits until the run driven by `call` is paused.
fn until_paused(call: &dyn Fn(Command) -> Reply) {
    while !matches!(call(Command::Status), Ok(Answer::Status(s)) if s.paused) {
        std::thread::yield_now();
    }
}

/// A session of live attacks on links: at step ~300, a looped replay of
/// what the leader sent over [100, 200), a delay, false data and a
/// multiplicative actuation attack; 40 steps
/// on, the replay stopped, the false data stopped on one of its links, a
/// kill of the adversary mid-delay; refusals of what does not fit.
fn attack_session(ctl: &ControlHandle) -> Vec<u64> {
    use twinlayer_core::attacker::Link;
    use twinlayer_core::live::LinkTamper;
    let _guard = StopOnPanic(ctl);
    let call = |c: Command| ctl.call(c, Duration::from_secs(30)).expect("the clock answers");
    let link = |from, to| Link { from, to };
    let attack =
        |attack, links: &[Link], steps| Command::Change(Change::Attack { attack, links: links.to_vec(), steps });
    let mut steps = vec![accepted(call(Command::Step { steps: 300 }))];
    until_paused(&call);
    // A recording that is not over, a link not in the topology, a second delay on one link.
    let replay = |from| LinkTamper::Replay { record: [from, from + 100], looped: true };
    assert!(matches!(call(attack(replay(500), &[link(0, 1)], None)), Err(Refusal::Change(_))));
    assert!(matches!(call(attack(replay(100), &[link(0, 2)], None)), Err(Refusal::Change(_))));
    for c in [
        attack(replay(100), &[link(0, 1), link(0, 3)], None),
        attack(LinkTamper::Delay { steps: "3".into() }, &[link(4, 1), link(1, 2)], Some(200)),
        attack(LinkTamper::Fdi { value: "v + 0.2".into() }, &[link(3, 2), link(2, 3)], None),
        Command::Change(Change::AaSet { follower: 2, signal: "0.02*k".into(), gain: Some("0.001*t".into()) }),
        Command::Step { steps: 40 },
    ] {
        steps.push(accepted(call(c)));
    }
    assert!(matches!(
        call(attack(LinkTamper::Delay { steps: "1".into() }, &[link(1, 2)], None)),
        Err(Refusal::Change(_))
    ));
    until_paused(&call);
    for c in [
        Command::Change(Change::AttackStop { kind: Some("replay".into()), links: None }),
        Command::Change(Change::AttackStop { kind: None, links: Some(vec![link(2, 3)]) }),
        Command::Kill { member: Member::ATTACKER.to_string() },
        Command::Resume,
    ] {
        steps.push(accepted(call(c)));
    }
    steps
}

/// Guards live attacks on links (DESIGN.md §10) end to end in threads, with
/// strict lockstep and a window: each is recorded with its step, a kill of
/// the adversary mid-attack changes nothing, and `replay`'s computation of
/// the recorded changes gives the run's bits.
#[test]
fn live_attacks_on_links_replay_exactly() {
    for window in [1, 8] {
        let s = scenario("paper", &[("steps", "1200")]);
        let (port, handle) = control::channel();
        let o = RunOptions { rate: Some(20_000.0), ..opts(window, FaultPolicy::Respawn) };
        let driver = std::thread::spawn(move || attack_session(&handle));
        let got = run_with(&s, &mut ThreadSupervisor::new(), &o, Some(Box::new(port)));
        let steps = driver.join().expect("the session ran");
        assert_eq!(got.ending, Ending::Completed, "W={window}");
        let plan = plan(&got.out);
        assert_eq!(plan.len(), 6, "W={window}: {plan:?}");
        for (at, _) in &plan {
            assert!(steps.contains(at), "W={window}: a change at {at}, replies {steps:?}");
        }
        assert_eq!(respawned(&got.out).len(), 1, "W={window}");
        let replay = sim::simulate_with(&s, &plan).unwrap();
        assert!(csv(&got.out) == csv(&replay), "W={window}: the run and its replay differ");
        assert!(csv(&got.out) != csv(&sim::simulate(&s)), "W={window}: the attacks changed nothing");
        let starts = got.out.events.iter().filter(|e| matches!(e.kind, EventKind::AttackStart { .. })).count();
        assert_eq!(starts, 3, "W={window}");
    }
}

/// A live session of attacks on readings against a run that passes them
/// through the adversary: after 300 steps, a follower not in the run
/// refused; a sensor bias on 3 for 100 steps, a cut of 4's reference for 50,
/// false data on 2's reference; 40 steps on, 2's stopped and agent 4 (holding
/// its reference) killed. Returns the steps the changes took effect at.
fn readings_session(ctl: &ControlHandle) -> Vec<u64> {
    use twinlayer_core::live::ReadingTamper;
    let _guard = StopOnPanic(ctl);
    let call = |c: Command| ctl.call(c, Duration::from_secs(30)).expect("the clock answers");
    let reading = |attack, followers: &[u32], steps| {
        Command::Change(Change::Reading { attack, followers: followers.to_vec(), steps })
    };
    let sensor = ReadingTamper::Sensor { value: "y + 0.1".into() };
    let mut steps = vec![accepted(call(Command::Step { steps: 300 }))];
    until_paused(&call);
    assert!(matches!(call(reading(sensor.clone(), &[9], None)), Err(Refusal::Change(_))));
    for c in [
        reading(sensor, &[3], Some(100)),
        reading(ReadingTamper::Cut, &[4], Some(50)),
        reading(ReadingTamper::Reference { value: "v + 0.2".into() }, &[2], None),
        Command::Step { steps: 40 },
    ] {
        steps.push(accepted(call(c)));
    }
    until_paused(&call);
    for c in [
        Command::Change(Change::ReadingStop { kind: Some("reference".into()), followers: Some(vec![2]) }),
        Command::Kill { member: Member::agent(4).to_string() },
        Command::Resume,
    ] {
        steps.push(accepted(call(c)));
    }
    steps
}

/// Guards live attacks on readings (DESIGN.md §10) end to end in threads,
/// strict and windowed: each is recorded with its step, a kill of an agent
/// holding its reference changes nothing, and `replay`'s computation of the
/// recorded changes gives the run's bits; a run that passes readings
/// directly refuses them, saying why.
#[test]
fn live_attacks_on_readings_replay_exactly() {
    for window in [1, 8] {
        let s = scenario("paper", &[("attack.through_adversary", "true")]);
        let (port, handle) = control::channel();
        let o = RunOptions { rate: Some(20_000.0), ..opts(window, FaultPolicy::Respawn) };
        let driver = std::thread::spawn(move || readings_session(&handle));
        let got = run_with(&s, &mut ThreadSupervisor::new(), &o, Some(Box::new(port)));
        let steps = driver.join().expect("the session ran");
        assert_eq!(got.ending, Ending::Completed, "W={window}");
        let plan = plan(&got.out);
        assert_eq!(plan.len(), 4, "W={window}: {plan:?}");
        for (at, _) in &plan {
            assert!(steps.contains(at), "W={window}: a change at {at}, replies {steps:?}");
        }
        assert_eq!(respawned(&got.out).len(), 1, "W={window}");
        let replay = sim::simulate_with(&s, &plan).unwrap();
        assert!(csv(&got.out) == csv(&replay), "W={window}: the run and its replay differ");
        assert!(csv(&got.out) != csv(&sim::simulate(&s)), "W={window}: the attacks changed nothing");
        // Each live attack on readings is announced at its start and its end
        // (the stop of 2's reference at the stop's step), as the sim records them.
        let marks = |kind: fn(&EventKind) -> bool| -> Vec<u64> {
            got.out.events.iter().filter(|e| kind(&e.kind)).map(|e| e.step).collect()
        };
        let (stop, at) = (plan[3].0, plan[0].0);
        assert_eq!(marks(|k| matches!(k, EventKind::AttackStart { .. })), [at, at, at], "W={window}");
        let mut stops = marks(|k| matches!(k, EventKind::AttackStop { .. }));
        let mut want = [at + 50, at + 100, stop];
        stops.sort_unstable();
        want.sort_unstable();
        assert_eq!(stops, want, "W={window}");
        let replayed: Vec<_> = replay
            .events
            .iter()
            .filter(|e| {
                !matches!(e.kind, EventKind::Respawned { .. } | EventKind::Killed { .. } | EventKind::Command { .. })
            })
            .collect();
        let ran: Vec<_> = got
            .out
            .events
            .iter()
            .filter(|e| {
                !matches!(e.kind, EventKind::Respawned { .. } | EventKind::Killed { .. } | EventKind::Command { .. })
            })
            .collect();
        assert_eq!(ran, replayed, "W={window}: the events differ from the replay's");
    }
    let direct = scenario("paper", &[]);
    let change = Change::Reading { attack: twinlayer_core::live::ReadingTamper::Cut, followers: vec![2], steps: None };
    let why = change.apply(&direct, 10).unwrap_err().0;
    assert!(why.contains("through_adversary = true"), "{why}");
}

/// Guards `ctl stop`: it ends the run at a boundary as its own [`Ending`],
/// with the steps so far exactly the sim's.
#[test]
fn ctl_stop_ends_at_a_boundary() {
    let s = scenario("paper", &[("steps", "100000")]);
    let (port, handle) = control::channel();
    let driver = std::thread::spawn(move || {
        let _guard = StopOnPanic(&handle);
        let call = |c| handle.call(c, Duration::from_secs(30)).expect("the clock answers");
        let from = accepted(call(Command::Step { steps: 500 }));
        while !matches!(call(Command::Status), Ok(Answer::Status(s)) if s.paused) {
            std::thread::yield_now();
        }
        accepted(call(Command::Stop));
        from
    });
    let got = run_with(&s, &mut ThreadSupervisor::new(), &opts(1, FaultPolicy::Respawn), Some(Box::new(port)));
    let from = driver.join().unwrap();
    assert!(matches!(&got.ending, Ending::StoppedByCtl(why) if why.contains("ctl stop")), "{:?}", got.ending);
    assert_eq!(got.out.last_step, from + 499);
    assert!(csv(&sim::simulate(&s)).starts_with(&csv(&got.out)));
}

/// A control port that hands the clock all its commands in one serve, as
/// requests of several `ctl`s that arrive together: used by
/// `commands_racing_ctl_stop_are_refused_or_recorded` to race `ctl stop`
/// at one boundary, which real processes hit only now and then.
struct Batch {
    commands: Vec<Command>,
    replies: std::sync::mpsc::Sender<Reply>,
}

impl ControlPort for Batch {
    fn serve(
        &mut self,
        handle: &mut dyn FnMut(Command) -> Reply,
    ) -> Result<usize, twinlayer_wire::transport::CallError> {
        let n = self.commands.len();
        for c in self.commands.drain(..) {
            let _ = self.replies.send(handle(c));
        }
        Ok(n)
    }
}

/// Guards finding 9 of issue 20: commands that reach the clock at the
/// boundary where `ctl stop` does. One answered before the stop (a joiner)
/// does not take effect: the stop's reply names it and the record says it
/// was not applied; those after the stop are refused as the run is
/// stopping (they were acknowledged, "k = 1: follower 6 joins", and never
/// took effect); `status` is still answered; nothing changed the model.
#[test]
fn commands_racing_ctl_stop_are_refused_or_recorded() {
    let s = scenario("paper", &[]);
    let (tx, rx) = std::sync::mpsc::channel();
    let commands = vec![joiner(5), Command::Stop, joiner(6), Command::Pause, Command::Status];
    let port = Batch { commands, replies: tx };
    let got = run_with(&s, &mut ThreadSupervisor::new(), &opts(1, FaultPolicy::Respawn), Some(Box::new(port)));
    let replies: Vec<Reply> = rx.try_iter().collect();
    assert_eq!(replies.len(), 5, "{replies:?}");
    assert_eq!(accepted(replies[0].clone()), 1);
    match &replies[1] {
        Ok(Answer::Accepted { effect, .. }) => {
            assert!(effect.contains("will not take effect: k = 1: add follower --id 5"), "{effect}")
        }
        other => panic!("{other:?}"),
    }
    for r in &replies[2..4] {
        assert!(matches!(r, Err(Refusal::Stopping(why)) if why.contains("the run is stopping")), "{r:?}");
    }
    assert!(matches!(replies[4], Ok(Answer::Status(_))), "{:?}", replies[4]);
    assert!(matches!(&got.ending, Ending::StoppedByCtl(_)), "{:?}", got.ending);
    let events: Vec<&EventKind> = got.out.events.iter().map(|e| &e.kind).collect();
    assert!(!events.iter().any(|e| matches!(e, EventKind::Changed { .. })), "{events:?}");
    let dropped = events.iter().any(|e| {
        matches!(e, EventKind::Command { command } if command.starts_with("add follower --id 5") && command.contains("not applied: the run stopped"))
    });
    assert!(dropped, "{events:?}");
    assert!(!got.out.rows.iter().any(|r| r.id == 5 || r.id == 6));
}

/// Guards an interrupt (the caller's flag, as SIGINT sets it): the run ends
/// at the next boundary as [`Ending::Interrupted`], every step before it recorded.
#[test]
fn an_interrupt_ends_at_the_next_boundary() {
    let s = scenario("paper", &[]);
    let interrupted = AtomicBool::new(false);
    let o = opts(1, FaultPolicy::Respawn);
    let mut sup = ThreadSupervisor::new();
    let mut on_step = |k: u64| {
        if k == 300 {
            interrupted.store(true, Ordering::Relaxed);
        }
    };
    let got = twinlayer_orchestrator::run(&s, &mut sup, None, info(&s, 1), &o, &interrupted, &mut on_step).unwrap();
    assert_eq!(got.ending, Ending::Interrupted);
    assert_eq!(got.out.last_step, 300);
    assert!(csv(&sim::simulate(&s)).starts_with(&csv(&got.out)));
}

/// Guards the protocol over the transport between hosts: the paper's system
/// with every member a Zenoh session of its own, every message through a
/// router on a Unix socket, in strict lockstep and with a window, and a
/// twin that dies mid-run and is respawned — the record is the sim's.
#[test]
fn the_protocol_over_zenoh_equals_sim() {
    let s = scenario("paper", &[]);
    let want = csv(&sim::simulate(&s));
    for window in [1, 8] {
        let dir = tempfile::tempdir().unwrap();
        let endpoint = twinlayer_net::zenoh::unix_endpoint(&dir.path().join("router.sock"));
        let net = ZenohThreads::new(&format!("engine-zenoh-{window}"), endpoint, Security::Local).unwrap();
        let (victim, fault) = (Member::twin(2), Fault::Crash(300));
        let mut sup = ThreadSupervisor::over(net, move |launch: Launch<ZenohEndpoint>| {
            if launch.member == victim && launch.start.incarnation == 0 {
                let killed = Arc::clone(&launch.killed);
                launch.run_over(move |ep| Faulty { ep, fault, killed })
            } else {
                launch.run()
            }
        });
        let got = run_with(&s, &mut sup, &opts(window, FaultPolicy::Respawn), None);
        assert_eq!(got.ending, Ending::Completed, "W={window}");
        assert!(csv(&got.out) == want, "W={window}: over Zenoh the record differs from the sim's");
        assert_eq!(respawned(&got.out).len(), 1, "W={window}");
    }
}

/// The data messages a run of `s` under `p` sends over `steps` steps with
/// no fault and no change, by kind and how each rings: the protocol's
/// flows every step, each flow's first output after the restore, and the
/// ticks of its grants.
fn predicted(s: &Scenario, p: &Protocol) -> std::collections::HashMap<(Kind, Ring), u64> {
    let n = s.len() as u64;
    let follower = |r: Role| matches!(r, Role::Twin | Role::Agent);
    let kind = |flow: Flow, from: Role| match flow {
        Flow::Tick => Kind::Tick,
        Flow::LeaderOutput => Kind::LeaderOutput,
        Flow::FollowerOutput if from == Role::Twin => Kind::TwinOutput,
        Flow::FollowerOutput => Kind::AgentOutput,
        Flow::Restated => unreachable!("not a flow of every step"),
        Flow::Delivery => Kind::Delivery,
        Flow::Reference => Kind::Reference,
        Flow::Command => Kind::Command,
        Flow::Actuation => Kind::Actuation,
        Flow::Measurement => Kind::Measurement,
        Flow::Readings => Kind::Readings,
        Flow::Done => Kind::Done,
    };
    let mut grants = 0;
    let mut granted = 0;
    for k in 1..=s.steps {
        if let Some(upto) = p.next_grant(k, granted, s.steps) {
            granted = upto;
            grants += 1;
        }
    }
    let mut want = std::collections::HashMap::new();
    for (flow, from, to) in p.flows() {
        let per = if follower(from) || follower(to) { n } else { 1 };
        let times = if flow == Flow::Tick { grants } else { s.steps };
        *want.entry((kind(flow, from), p.ring(flow))).or_insert(0) += per * times;
    }
    // Each output of step k + 1 is published at step k: the first after the restore.
    *want.entry((Kind::LeaderOutput, p.ring(Flow::Restated))).or_insert(0) += 1;
    let net = if p.twin_layer() { Kind::TwinOutput } else { Kind::AgentOutput };
    *want.entry((net, p.ring(Flow::Restated))).or_insert(0) += n;
    if p.readings_through_adversary() {
        *want.entry((Kind::Measurement, p.ring(Flow::Restated))).or_insert(0) += n;
    }
    want
}

const DATA: [Kind; 11] = [
    Kind::Tick,
    Kind::LeaderOutput,
    Kind::TwinOutput,
    Kind::AgentOutput,
    Kind::Delivery,
    Kind::Reference,
    Kind::Command,
    Kind::Actuation,
    Kind::Measurement,
    Kind::Readings,
    Kind::Done,
];

/// Guards the step protocol as one module predicts it (wire::protocol),
/// over a transport that wakes as the doorbells do (quiet messages wake
/// nobody, counted ones only the last awaited): for both layers, strict and
/// windowed, every wait is woken (no message ever waits in an inbox with
/// nothing to ring for it), nothing overflows, the messages sent are
/// exactly the protocol's flows by kind and ring, the wake-ups of strict
/// lockstep stay within its rings per step, and the record is the sim's.
#[test]
fn the_protocol_wakes_every_wait_and_sends_what_it_predicts() {
    let cases: [Case; 4] = [
        ("paper", &[], &[1, 8]),
        ("paper", &[("twin_layer", "false")], &[1, 4]),
        // Readings through the adversary (DESIGN.md §10), with and without twins.
        ("paper-sensor", &[], &[1, 8]),
        ("paper-sensor", &[("twin_layer", "false")], &[1, 4]),
    ];
    for (name, set, windows) in cases {
        let mut set = set.to_vec();
        set.push(("steps", "300"));
        let s = scenario(name, &set);
        let want = csv(&sim::simulate(&s));
        for &w in windows {
            let p = Protocol::of(w, &s).unwrap();
            let bus = BellBus::patient(1, PATIENCE);
            let mut sup = ThreadSupervisor::over(bus.clone(), Launch::run);
            let got = run_with(&s, &mut sup, &opts(w, FaultPolicy::Stop), None);
            assert_eq!(got.ending, Ending::Completed, "{set:?} W={w}");
            assert!(csv(&got.out) == want, "{set:?} W={w}: the trajectory changed");
            let c = bus.counts();
            assert_eq!((c.lost, c.overflowed), (0, 0), "{set:?} W={w}: {c:?}");
            eprintln!("{set:?} W={w}: {:.2} wake-ups a step", c.wakeups as f64 / s.steps as f64);
            let predicted = predicted(&s, &p);
            for kind in DATA {
                for ring in [Ring::Quiet, Ring::Counted, Ring::Now] {
                    let sent = c.sent.get(&(kind, ring)).copied().unwrap_or(0);
                    let want = predicted.get(&(kind, ring)).copied().unwrap_or(0);
                    assert_eq!(sent, want, "{set:?} W={w}: {kind:?} {ring:?}");
                }
            }
            if w == 1 {
                // Start-up and the end (hellos, restores, stops) ring once a member each.
                let members = twinlayer_orchestrator::members(&s).len() as u64;
                let bound = s.steps * p.traffic(s.len(), true).rings() as u64 + 3 * members;
                assert!(c.wakeups <= bound, "{set:?}: {} wake-ups, more than the protocol's {bound}", c.wakeups);
            }
        }
    }
}

/// Guards the inbox size (wire::protocol's `inbox_buffer`) against the
/// burst it was once too small for: every member hangs at the same step,
/// all miss the deadline, and all are respawned at once — the clock's
/// burst to each (a notice per restarted peer, state, grant, a resend
/// request per other) and the peers' resends fit every inbox of the size
/// the run's sizing gives, and the record is the sim's.
#[test]
fn a_respawn_burst_of_every_member_fits_every_inbox() {
    let s = scenario("paper", &[("steps", "120")]);
    let want = csv(&sim::simulate(&s));
    for w in [1, 8] {
        let bus = BellBus::new(1);
        let mut sup = ThreadSupervisor::over(bus.clone(), |launch: Launch<BellEndpoint>| {
            if launch.start.incarnation == 0 {
                let killed = Arc::clone(&launch.killed);
                launch.run_over(move |ep| Faulty { ep, fault: Fault::Hang(60), killed })
            } else {
                launch.run()
            }
        });
        let o = RunOptions { step_deadline: Duration::from_millis(300), ..opts(w, FaultPolicy::Respawn) };
        let got = run_with(&s, &mut sup, &o, None);
        assert_eq!(got.ending, Ending::Completed, "W={w}");
        assert!(csv(&got.out) == want, "W={w}: the trajectory changed");
        let r = respawned(&got.out);
        let members = twinlayer_orchestrator::members(&s).len() - 1;
        assert_eq!(r.len(), members, "W={w}: every member respawned once: {r:?}");
        assert!(r.iter().all(|e| e.0 == r[0].0), "W={w}: all at one step: {r:?}");
        let c = bus.counts();
        assert_eq!(c.overflowed, 0, "W={w}: {c:?}");
    }
}
