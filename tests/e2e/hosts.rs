//! Several hosts on separate network stacks: each "host" is a network
//! namespace of its own and a mount namespace with a private `/dev/shm` and
//! `/tmp` (made by `scripts/hosts.sh`, the tutorial's script), joined by veth
//! pairs to a bridge in a switch namespace. Nothing passes between hosts but
//! what crosses the network: no shared memory, no run files, so a run whose
//! members talked any other way than Zenoh over TCP could not pass.
//!
//! Hosts: `main` (10.77.0.1: the orchestrator, the leader and the attacker),
//! `edge` (10.77.0.2: the agents) and `cloud` (10.77.0.3: the twins). Each
//! test makes its own set (a prefix of its own: another copy of the suite
//! beside it makes another), sends traffic only inside it, and removes it.
//! Without root or `ip` the tests say why and skip.

use std::net::{SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsFd as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::{Duration, Instant};

use crate::common::{BIN, Daemon, PAPER_ON_HOSTS, Work, eventually, read, serial, stderr, stdout};

/// The tutorial's script.
fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/hosts.sh")
}

/// One set of hosts, removed (with everything running on them) on drop.
struct Hosts {
    prefix: String,
    names: Vec<&'static str>,
}

impl Hosts {
    /// Makes hosts `names` (the i-th is 10.77.0.i), or says why it cannot.
    fn up(w: &Work, names: &[&'static str]) -> Option<Self> {
        if !rustix::process::geteuid().is_root() {
            eprintln!("skipped: network namespaces need root (run the suite as root to test several hosts)");
            return None;
        }
        if Command::new("ip").arg("-V").output().is_err() {
            eprintln!("skipped: iproute2 (`ip`) is not installed");
            return None;
        }
        static SETS: AtomicU32 = AtomicU32::new(0);
        let prefix = format!("t{}x{}", std::process::id(), SETS.fetch_add(1, Ordering::Relaxed));
        let hosts = Self { prefix, names: names.to_vec() };
        // A set of this name is one a killed earlier suite (same pid) left.
        let _ = hosts.script().arg("down").status();
        let bin_dir = Path::new(BIN).parent().unwrap();
        let keep = [w.path("").display().to_string(), bin_dir.display().to_string()];
        let o = hosts.script().args(["--keep", &keep[0], "--keep", &keep[1], "up"]).args(names).output().unwrap();
        assert!(o.status.success(), "scripts/hosts.sh up: {}", stderr(&o));
        Some(hosts)
    }

    fn script(&self) -> Command {
        let mut c = Command::new("bash");
        c.arg(script()).arg("--prefix").arg(&self.prefix);
        c
    }

    fn addr(&self, host: &str) -> String {
        let i = self.names.iter().position(|&n| n == host).expect("a host of the set");
        format!("10.77.0.{}", i + 1)
    }

    /// `twinlayer ARGS` on `host`, in the test's folder, with the host's own
    /// runs' root (its private /tmp) and no inherited log settings.
    fn on(&self, w: &Work, host: &str, args: &[&str]) -> Command {
        let mut c = self.script();
        c.args(["on", host, BIN])
            .args(args)
            .current_dir(w.path(""))
            .env("TWINLAYER_ROLE_EXE", BIN)
            .env_remove(twinlayer_ipc::registry::ROOT_ENV)
            .env_remove("TWINLAYER_LOG");
        c
    }

    /// `twinlayer ARGS` on `host`, in the background (its log kept for `wait_with_output`).
    fn start(&self, w: &Work, host: &str, args: &[&str]) -> std::process::Child {
        let mut c = self.on(w, host, args);
        c.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap()
    }

    fn run(&self, w: &Work, host: &str, args: &[&str]) -> Output {
        self.on(w, host, args).output().unwrap()
    }

    /// Keys of the test's authority for every host of the set (`ca/NAME`),
    /// each for its address (and loopback).
    fn keys(&self, w: &Work) {
        for &name in &self.names {
            w.keys(name, &[&self.addr(name), "127.0.0.1"]);
        }
    }

    /// A host daemon on `host`, listening on `listen` (TLS on its address,
    /// if None) with its keys (`ca/HOST`), unless `extra` says otherwise.
    fn daemon(&self, w: &Work, host: &str, listen: Option<&str>, extra: &[&str]) -> Daemon {
        self.keys(w);
        let insecure = extra.contains(&"--insecure");
        let scheme = if insecure { "tcp" } else { "quic" };
        let endpoint = listen.map_or_else(|| format!("{scheme}/{}:7447", self.addr(host)), str::to_owned);
        let keys = format!("ca/{host}");
        let mut args = vec!["host", "--listen", &endpoint, "--name", host];
        if !insecure {
            args.extend(["--keys", &keys]);
        }
        args.extend_from_slice(extra);
        Daemon::spawn(self.on(w, host, &args), endpoint)
    }

    /// The processes running on `host`.
    fn pids(&self, host: &str) -> Vec<u32> {
        let o = Command::new("ip").args(["netns", "pids", &format!("{}-{host}", self.prefix)]).output().unwrap();
        stdout(&o).split_whitespace().filter_map(|p| p.parse().ok()).collect()
    }

    /// What is in `host`'s /dev/shm: every file and folder but its runs'
    /// root (`twinlayer-<uid>`, which stays) and that root's salt.
    fn shm(&self, host: &str) -> String {
        let o = self.script().args(["on", host, "find", "/dev/shm", "-mindepth", "1"]).output().unwrap();
        // The root itself, or its salt; anything else is left over.
        let kept = |p: &str| {
            p.strip_prefix("/dev/shm/twinlayer-")
                .is_some_and(|rest| rest.split_once('/').is_none_or(|(_, f)| f == "salt"))
        };
        stdout(&o).lines().filter(|p| !kept(p)).collect::<Vec<_>>().join("\n")
    }

    /// Unplugs (or plugs back) `host`'s cable.
    fn cable(&self, host: &str, plugged: bool) {
        let o = self.script().args([if plugged { "heal" } else { "cut" }, host]).output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    }

    /// The step the run in `rel` on `main` has recorded, while it answers.
    fn step(&self, w: &Work, rel: &str) -> Option<(u64, serde_json::Value)> {
        let o = self.run(w, "main", &["ctl", "--run", rel, "status", "--json"]);
        let s: serde_json::Value = serde_json::from_slice(&o.stdout).ok()?;
        Some((s["step"].as_u64()?, s))
    }

    fn wait_for_step(&self, w: &Work, rel: &str, k: u64) {
        let reached = eventually(Duration::from_secs(60), || self.step(w, rel).is_some_and(|(s, _)| s >= k));
        assert!(reached, "run {rel} did not reach step {k}");
    }

    /// Asserts that nothing of a run is left on any host: no shared memory,
    /// and no process but the daemons `kept`.
    fn assert_clean(&self, kept: &[&Daemon]) {
        let kept: Vec<u32> = kept.iter().map(|d| d.child.id()).collect();
        for &host in &self.names {
            assert_eq!(self.shm(host), "", "shared memory left in {host}'s /dev/shm");
            let left = || self.pids(host).into_iter().filter(|p| !kept.contains(p)).collect::<Vec<_>>();
            assert!(eventually(Duration::from_secs(5), || left().is_empty()), "processes left on {host}: {:?}", left());
        }
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        let _ = self.script().arg("down").status();
    }
}

/// The placement of the tests: agents on edge, twins on cloud (daemons on
/// QUIC with mutual TLS).
fn hosts_file(w: &Work, hosts: &Hosts) {
    let host = |name: &str, members: &str| {
        format!(
            "[[host]]\nname = \"{name}\"\nendpoint = \"quic/{}:7447\"\nmembers = [\"{members}\"]\n",
            hosts.addr(name)
        )
    };
    w.write("hosts.toml", &(host("edge", "agent-*") + &host("cloud", "twin-*")));
}

/// The sim's trajectory of the paper scenario.
fn sim(w: &Work) -> String {
    assert!(w.run(&["-q", "sim", "--no-figures", "paper", "--out", "sim"]).status.success());
    read(&w.path("sim/trajectory.csv"))
}

/// Guards the paper's architecture on separate network stacks: twins on one
/// host, agents on another, the leader and the attacker on the
/// orchestrator's, each with its own /dev/shm and /tmp. An orchestrator
/// with keys of another authority is refused (naming the host) before
/// anything runs; with the deployment's, `run --hosts` writes the sim's trajectory byte for byte in
/// strict lockstep (the orchestrator's router on a port given), and with a
/// window of 8 under chaos (members on the remote
/// hosts killed and respawned there); afterwards no shared memory is left on
/// any host and no process but the daemons. So do false data and delays,
/// the adversary's attacked messages crossing to the twins' host. Live, `ctl ls` and `ctl status`
/// name the hosts, a follower added with `--host edge` runs there, an
/// unknown host is refused, and the record with the join replays exactly.
#[test]
fn hosts_on_separate_network_stacks_equal_sim() {
    let _g = serial();
    let w = Work::new();
    let Some(hosts) = Hosts::up(&w, &["main", "edge", "cloud"]) else { return };
    let want = sim(&w);
    let edge = hosts.daemon(&w, "edge", None, &[]);
    let cloud = hosts.daemon(&w, "cloud", None, &[]);
    hosts_file(&w, &hosts);

    let other = Work::new();
    let foreign = other.keys("main", &["10.77.0.1"]);
    // Its folder must be visible inside the hosts: a copy in the test's.
    std::fs::create_dir(w.path("foreign")).unwrap();
    for f in ["ca.pem", "cert.pem", "key.pem"] {
        std::fs::copy(Path::new(&foreign).join(f), w.path("foreign").join(f)).unwrap();
    }
    let o = hosts.run(
        &w,
        "main",
        &["-q", "run", "--no-figures", "paper", "--hosts", "hosts.toml", "--keys", "foreign", "--out", "refused"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("cannot be reached"), "{}", stderr(&o));
    assert!(!w.path("refused/trajectory.csv").exists(), "a refused run ran");

    for (out, extra) in [("strict", &["--router-port", "7500"][..]), ("w8", &["--window", "8", "--chaos", "60"][..])] {
        let o = hosts.run(&w, "main", &[&PAPER_ON_HOSTS[..], &["--out", out], extra].concat());
        assert!(o.status.success(), "{extra:?}: {}", stderr(&o));
        assert!(read(&w.path(&format!("{out}/trajectory.csv"))) == want, "{extra:?}: the trajectory changed");
        let placement = read(&w.path(&format!("{out}/placement.toml")));
        assert!(placement.contains("\"agent-1\" = \"edge\"") && placement.contains("\"twin-4\" = \"cloud\""));
        hosts.assert_clean(&[&edge, &cloud]);
    }
    let events = read(&w.path("w8/events.jsonl"));
    assert!(events.contains("on host edge") || events.contains("on host cloud"), "no remote respawn: {events}");

    // Attacks on links across the network (DESIGN.md §10): the adversary on
    // main falsifies, then delays, what the twins on cloud receive — the sim's bits.
    // And a law per follower, the baselines' memory in states that cross hosts.
    for (name, extra) in [("paper-fdi", &[][..]), ("paper-delay", &["--window", "8"][..]), ("paper-laws", &[][..])] {
        let (sim, out) = (format!("{name}-sim"), format!("{name}-hosts"));
        assert!(w.run(&["-q", "sim", "--no-figures", name, "--out", &sim]).status.success());
        let mut args =
            vec!["-q", "run", "--no-figures", name, "--hosts", "hosts.toml", "--keys", "ca/main", "--out", &out];
        args.extend_from_slice(extra);
        let o = hosts.run(&w, "main", &args);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let (got, want) =
            (read(&w.path(&format!("{out}/trajectory.csv"))), read(&w.path(&format!("{sim}/trajectory.csv"))));
        assert!(got == want, "{name} across hosts: the trajectory changed");
        hosts.assert_clean(&[&edge, &cloud]);
    }

    // Live: `ctl ls` and `ctl status` say where members run; a follower that
    // joins goes where `--host` says (or the globs), and the record replays.
    let args = [&PAPER_ON_HOSTS[..], &["--rate", "200", "--steps", "600", "--out", "live"]].concat();
    let run = hosts.start(&w, "main", &args);
    hosts.wait_for_step(&w, "live", 5);
    let ls = stdout(&hosts.run(&w, "main", &["ctl", "ls"]));
    assert!(ls.contains("hosts edge,cloud"), "{ls}");
    let add = |id: &str, host: &str| {
        let plant = ["--plant", "0.5*u + 0.1*sin(y)", "--twin", "0.5*u", "--hears", "4", "--host", host];
        hosts.run(&w, "main", &[&["ctl", "add", "follower", "--id", id][..], &plant].concat())
    };
    let o = add("9", "nowhere");
    assert!(
        !o.status.success() && stderr(&o).contains("no host nowhere among this run's: edge, cloud"),
        "{}",
        stderr(&o)
    );
    assert!(add("5", "edge").status.success());
    let host_of = |s: &serde_json::Value, m: &str| {
        s["members"].as_array().unwrap().iter().find(|x| x["member"] == m).map(|x| x["host"].clone())
    };
    let placed = eventually(Duration::from_secs(30), || {
        hosts.step(&w, "live").is_some_and(|(_, s)| host_of(&s, "twin-5") == Some(serde_json::json!("edge")))
    });
    assert!(placed, "twin-5 did not start on edge");
    let (_, s) = hosts.step(&w, "live").unwrap();
    assert_eq!(host_of(&s, "agent-5"), Some(serde_json::json!("edge")));
    assert_eq!(host_of(&s, "twin-1"), Some(serde_json::json!("cloud")));
    assert_eq!(host_of(&s, "leader"), Some(serde_json::Value::Null), "the leader runs on the orchestrator's host");
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(w.run(&["-q", "replay", "live", "--out", "replayed"]).status.success());
    assert!(read(&w.path("live/trajectory.csv")) == read(&w.path("replayed/trajectory.csv")), "the replay differs");
    hosts.assert_clean(&[&edge, &cloud]);
}

/// Guards a host lost, both ways it happens on a network. (1) Its daemon
/// and its members are killed with SIGKILL mid-run: the orchestrator notices
/// (the daemon's liveliness), starts the members again on its own host from
/// its state, records the move, and the trajectory does not change by a bit.
/// (2) Its cable is unplugged mid-run: nothing is closed, only silence; the
/// host is declared lost, its members move, and when the cable is plugged
/// back in the old members — still running, cut off — are fenced off (their
/// daemon stops them, the orchestrator having gone silent for them; and
/// nothing they send is counted): again the sim's trajectory.
#[test]
fn a_host_lost_on_the_network_is_replaced() {
    let _g = serial();
    let w = Work::new();
    let Some(hosts) = Hosts::up(&w, &["main", "edge", "cloud"]) else { return };
    let want = sim(&w);
    let cloud = hosts.daemon(&w, "cloud", None, &[]);
    hosts_file(&w, &hosts);

    let edge = hosts.daemon(&w, "edge", None, &[]);
    let run = hosts.start(&w, "main", &[&PAPER_ON_HOSTS[..], &["--rate", "250", "--out", "killed"]].concat());
    hosts.wait_for_step(&w, "killed", 20);
    for pid in hosts.pids("edge") {
        let _ = Command::new("kill").args(["-KILL", &pid.to_string()]).status();
    }
    drop(edge);
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("killed/trajectory.csv")) == want, "a host killed changed the trajectory");
    let events = read(&w.path("killed/events.jsonl"));
    assert!(events.contains("\"event\":\"host-lost\",\"host\":\"edge\""), "the loss is not recorded: {events}");

    let edge = hosts.daemon(&w, "edge", None, &[]);
    let run = hosts.start(&w, "main", &[&PAPER_ON_HOSTS[..], &["--rate", "250", "--out", "cut"]].concat());
    hosts.wait_for_step(&w, "cut", 20);
    let before = hosts.pids("edge").len();
    assert!(before >= 5, "the daemon and its 4 agents run on edge: {:?}", hosts.pids("edge"));
    hosts.cable("edge", false);
    let moved = |s: &serde_json::Value| {
        s["members"].as_array().is_some_and(|ms| {
            ms.iter()
                .filter(|m| m["member"].as_str().is_some_and(|n| n.starts_with("agent-")))
                .all(|m| m["incarnation"] != 0)
        })
    };
    assert!(
        eventually(Duration::from_secs(30), || hosts.step(&w, "cut").is_some_and(|(_, s)| moved(&s))),
        "the agents of the cut-off host were not started again"
    );
    hosts.cable("edge", true);
    let o = run.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("cut/trajectory.csv")) == want, "a host cut off changed the trajectory");
    let events = read(&w.path("cut/events.jsonl"));
    assert!(events.contains("\"event\":\"host-lost\",\"host\":\"edge\""), "the loss is not recorded: {events}");
    hosts.assert_clean(&[&edge, &cloud]);
}

/// A link that delays every byte by `delay` each way: it listens on
/// `listen` inside the network namespace `netns` and forwards each
/// connection to `to` there. (This kernel has no `netem` qdisc; the relay
/// delays exactly the traffic that crosses the host's link.)
struct SlowLink {
    stop: Arc<AtomicBool>,
}

impl SlowLink {
    fn new(netns: &str, listen: SocketAddr, to: SocketAddr, delay: Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready, is_ready) = std::sync::mpsc::channel();
        let netns = format!("/run/netns/{netns}");
        let stopped = Arc::clone(&stop);
        std::thread::spawn(move || {
            let ns = std::fs::File::open(&netns).unwrap();
            rustix::thread::move_into_link_name_space(ns.as_fd(), Some(rustix::thread::LinkNameSpaceType::Network))
                .unwrap();
            let listener = TcpListener::bind(listen).unwrap();
            listener.set_nonblocking(true).unwrap();
            ready.send(()).unwrap();
            while !stopped.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((near, _)) => {
                        near.set_nonblocking(false).unwrap();
                        let Ok(far) = TcpStream::connect(to) else { continue };
                        for s in [&near, &far] {
                            s.set_nodelay(true).unwrap();
                        }
                        Self::pipe(near.try_clone().unwrap(), far.try_clone().unwrap(), delay);
                        Self::pipe(far, near, delay);
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        });
        is_ready.recv().unwrap();
        Self { stop }
    }

    fn pipe(mut from: TcpStream, mut to: TcpStream, delay: Duration) {
        use std::io::{Read as _, Write as _};
        let (tx, rx) = std::sync::mpsc::channel::<(Instant, Vec<u8>)>();
        std::thread::spawn(move || {
            let mut buf = vec![0; 1 << 16];
            while let Ok(n @ 1..) = from.read(&mut buf) {
                if tx.send((Instant::now() + delay, buf[..n].to_vec())).is_err() {
                    break;
                }
            }
        });
        std::thread::spawn(move || {
            for (due, bytes) in rx {
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
                if to.write_all(&bytes).is_err() {
                    break;
                }
            }
            let _ = to.shutdown(std::net::Shutdown::Both);
        });
    }
}

impl Drop for SlowLink {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Guards a slow network: with every byte between the agents' host and the
/// orchestrator's delayed by 1 ms each way — the daemon's link and the
/// members' (each through a relay on edge: the hosts file's `orchestrator`
/// sends edge's members to it) — the run completes and is the sim's, byte
/// for byte (the clock's deadlines are about liveness, not speed). It prints
/// the steps/s it got; nothing asserts on time. The relays are TCP, so the
/// links are plain TCP (`--insecure`): the test is about time, not keys.
#[test]
fn a_slow_link_keeps_the_trajectory() {
    let _g = serial();
    let w = Work::new();
    let Some(hosts) = Hosts::up(&w, &["main", "edge"]) else { return };
    let want = sim(&w);
    let edge = hosts.daemon(&w, "edge", Some("tcp/127.0.0.1:7447"), &["--insecure"]);
    let netns = format!("{}-edge", hosts.prefix);
    let at = |host: &str, port: u16| -> SocketAddr { format!("{}:{port}", hosts.addr(host)).parse().unwrap() };
    let delay = Duration::from_millis(1);
    let _daemon_link = SlowLink::new(&netns, at("edge", 7447), "127.0.0.1:7447".parse().unwrap(), delay);
    let _members_link = SlowLink::new(&netns, at("edge", 7501), at("main", 7500), delay);
    w.write(
        "hosts.toml",
        &format!(
            "[[host]]\nname = \"edge\"\nendpoint = \"tcp/{}\"\norchestrator = \"tcp/{}\"\nmembers = [\"agent-*\"]\n",
            at("edge", 7447),
            at("edge", 7501)
        ),
    );
    let started = Instant::now();
    let o = hosts.run(
        &w,
        "main",
        &[
            "-q",
            "run",
            "--no-figures",
            "paper",
            "--hosts",
            "hosts.toml",
            "--insecure",
            "--router-port",
            "7500",
            "--out",
            "slow",
        ],
    );
    let took = started.elapsed();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(read(&w.path("slow/trajectory.csv")) == want, "a slow link changed the trajectory");
    let rate = crate::common::json(&w.path("slow/summary.json"))["performance"]["steps_per_second"].as_f64();
    eprintln!("1 ms each way to the agents' host: {rate:.0?} steps/s stepping, {took:.1?} in all with start and end");
    hosts.assert_clean(&[&edge]);
}

/// Every byte on the wire between hosts, captured from the switch's
/// network namespace (all its interfaces: the hosts' veth peers and the
/// bridge) until dropped.
struct Capture {
    stop: Arc<AtomicBool>,
    bytes: Option<std::thread::JoinHandle<Vec<u8>>>,
}

impl Capture {
    fn start(hosts: &Hosts) -> Self {
        use rustix::net::{AddressFamily, SocketType, eth, recv, sockopt};
        let netns = format!("/run/netns/{}-sw", hosts.prefix);
        let stop = Arc::new(AtomicBool::new(false));
        let stopped = Arc::clone(&stop);
        let (ready, is_ready) = std::sync::mpsc::channel();
        let bytes = std::thread::spawn(move || {
            let ns = std::fs::File::open(&netns).unwrap();
            rustix::thread::move_into_link_name_space(ns.as_fd(), Some(rustix::thread::LinkNameSpaceType::Network))
                .unwrap();
            let sock = rustix::net::socket(AddressFamily::PACKET, SocketType::RAW, Some(eth::ALL)).unwrap();
            sockopt::set_socket_timeout(&sock, sockopt::Timeout::Recv, Some(Duration::from_millis(50))).unwrap();
            ready.send(()).unwrap();
            let (mut all, mut frame) = (Vec::new(), vec![0u8; 1 << 16]);
            // Bounded: 256 MiB at most (a run across hosts sends a few MB).
            while !stopped.load(Ordering::Relaxed) && all.len() < 256 << 20 {
                if let Ok((n, _)) = recv(&sock, &mut frame[..], rustix::net::RecvFlags::empty()) {
                    all.extend_from_slice(&frame[..n]);
                }
            }
            all
        });
        is_ready.recv().unwrap();
        Self { stop, bytes: Some(bytes) }
    }

    /// What was captured.
    fn finish(mut self) -> Vec<u8> {
        self.stop.store(true, Ordering::Relaxed);
        self.bytes.take().unwrap().join().unwrap()
    }
}

impl Drop for Capture {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// What must never cross the network in clear during run `rel`: its run
/// key, the scenario's text, and sample values as they travel (f64 bits,
/// little-endian) — the leader's output and the twins' at steps 300..310.
fn secrets_of(w: &Work, rel: &str) -> Vec<(String, Vec<u8>)> {
    let id = crate::common::run_id(w, rel);
    let key = twinlayer_ipc::RunBus::new(&id).unwrap().key().to_owned();
    let mut needles = vec![
        (format!("run key {key}"), key.into_bytes()),
        ("the scenario's text".to_owned(), b"abs(y)*u/(1+abs(y)^2)".to_vec()),
        ("a key expression".to_owned(), b"twinlayer/".to_vec()),
    ];
    let csv = read(&w.path(&format!("{rel}/trajectory.csv")));
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let k: u64 = f[0].parse().unwrap();
        if (300..310).contains(&k) {
            for c in ["y0", "yt"] {
                let v: f64 = f[col(c)].parse().unwrap();
                needles.push((format!("{c} = {v} at k = {k}"), v.to_bits().to_le_bytes().to_vec()));
            }
        }
    }
    needles
}

/// The needles found in `hay`.
fn found(hay: &[u8], needles: &[(String, Vec<u8>)]) -> Vec<String> {
    needles
        .iter()
        .filter(|(_, n)| hay.windows(n.len()).any(|w| w == n.as_slice()))
        .map(|(what, _)| what.clone())
        .collect()
}

/// Guards finding 3 of the red-team pass: on the wire between two hosts,
/// during a run with the deployment's keys, no sample value, no scenario
/// text, no key expression and no run key appear in clear (mutual TLS).
/// The same capture of an `--insecure` run finds them — the capture sees
/// the traffic, so its silence under TLS means something.
#[test]
fn nothing_crosses_the_network_in_clear() {
    let _g = serial();
    let w = Work::new();
    let Some(hosts) = Hosts::up(&w, &["main", "edge"]) else { return };
    let one_host = |scheme: &str| {
        let file =
            format!("[[host]]\nname = \"edge\"\nendpoint = \"{scheme}/10.77.0.2:7447\"\nmembers = [\"twin-*\"]\n");
        w.write("hosts.toml", &file);
    };
    let run = |extra: &[&str], out: &str| {
        let args = [
            &["-q", "run", "--no-figures", "paper", "--steps", "400", "--hosts", "hosts.toml", "--out", out][..],
            extra,
        ]
        .concat();
        let capture = Capture::start(&hosts);
        let o = hosts.run(&w, "main", &args);
        assert!(o.status.success(), "{extra:?}: {}", stderr(&o));
        capture.finish()
    };
    let edge = hosts.daemon(&w, "edge", None, &[]);
    one_host("quic");
    let wire = run(&["--keys", "ca/main"], "tls");
    let secrets = secrets_of(&w, "tls");
    assert!(wire.len() > 100_000, "the capture saw only {} bytes", wire.len());
    assert_eq!(found(&wire, &secrets), Vec::<String>::new(), "in clear on the wire under TLS");
    drop(edge);

    let edge = hosts.daemon(&w, "edge", None, &["--insecure"]);
    one_host("tcp");
    let wire = run(&["--insecure"], "cleartext");
    let seen = found(&wire, &secrets_of(&w, "cleartext"));
    assert!(seen.iter().any(|s| s.starts_with("y0")), "no sample seen in a cleartext run's capture: {seen:?}");
    assert!(seen.iter().any(|s| s == "the scenario's text"), "{seen:?}");
    drop(edge);
    hosts.assert_clean(&[]);
}
