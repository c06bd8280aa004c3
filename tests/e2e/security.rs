//! Who may reach a run (DESIGN.md §9, README "Security"): between hosts
//! only peers with keys of the deployment's authority, over mutual TLS; no
//! router that a client without them can join; a daemon that a flood of
//! silent connections cannot shut; refusals that say what to do. The hosts
//! here are daemons on loopback; `hosts.rs` has the same across network
//! namespaces, and the capture of what crosses the wire.

use std::io::Write as _;
use std::net::TcpStream;
use std::path::Path;

use zenoh::Wait as _;

use crate::common::{Work, assert_clean, assert_host_clean, read, run_id, serial, start, stderr, wait_until_stepping};
use crate::runtime::daemon;

/// A hosts file with one host, `edge`, at `endpoint`, taking the twins.
fn one_host(w: &Work, endpoint: &str) {
    w.write("hosts.toml", &format!("[[host]]\nname = \"edge\"\nendpoint = \"{endpoint}\"\nmembers = [\"twin-*\"]\n"));
}

/// Guards the refusals of `run --hosts` and `host` without keys, with keys
/// of another authority, with plain TCP not asked for, and with the old
/// `--secret`: each is an error saying what to do, and none runs anything
/// (no trajectory). With this deployment's keys the run is the sim's.
#[test]
fn hosts_are_reached_only_with_keys_of_the_authority() {
    let _g = serial();
    let w = Work::new();
    let edge = daemon(&w, "edge", &[]);
    one_host(&w, &edge.endpoint);
    let run = |extra: &[&str]| {
        let mut args = vec!["-q", "run", "paper", "--steps", "50", "--hosts", "hosts.toml", "--out", "refused"];
        args.extend_from_slice(extra);
        w.run(&args)
    };
    // No keys: refused before anything runs, with the commands that make them.
    let o = run(&[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("twinlayer keys init"), "{}", stderr(&o));
    assert!(!w.path("refused").exists(), "a run refused for want of keys made its folder");
    // The old shared secret: refused, pointing to --keys.
    w.write("secret", "twinlayer:s3cr3t\n");
    let o = run(&["--secret", "secret"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--secret is gone") && stderr(&o).contains("--keys"), "{}", stderr(&o));
    // Keys of another authority: the daemon refuses the orchestrator.
    let other = Work::new();
    let foreign = other.keys("main", &["127.0.0.1"]);
    let o = run(&["--keys", &foreign, "--force"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("host edge") && stderr(&o).contains("cannot be reached"), "{}", stderr(&o));
    assert!(!w.path("refused/trajectory.csv").exists(), "a refused run ran");
    // Plain TCP without --insecure, in a hosts file and for a daemon.
    one_host(&w, &edge.endpoint.replace("quic/", "tcp/"));
    let o = run(&["--keys", "ca/main", "--force"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is plain TCP"), "{}", stderr(&o));
    let o = w.run(&["host", "--listen", "tcp/127.0.0.1:1", "--name", "x"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = w.run(&["host", "--listen", "tcp/127.0.0.1:1", "--name", "x", "--keys", "ca/edge"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is plain TCP"), "{}", stderr(&o));
    // Zenoh's TLS over TCP stalls (measured): refused with the reason.
    let o = w.run(&["host", "--listen", "tls/127.0.0.1:1", "--name", "x", "--keys", "ca/edge"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("name it `quic/"), "{}", stderr(&o));
    // A private key others may read is refused, as OpenSSH refuses one.
    let loose = w.keys("loose", &["127.0.0.1"]);
    std::fs::set_permissions(Path::new(&loose).join("key.pem"), std::os::unix::fs::PermissionsExt::from_mode(0o644))
        .unwrap();
    let o = w.run(&["host", "--name", "loose", "--keys", &loose]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("chmod 600"), "{}", stderr(&o));
    // This deployment's keys: the sim's trajectory.
    one_host(&w, &edge.endpoint);
    let o =
        w.run(&["-q", "run", "paper", "--steps", "50", "--hosts", "hosts.toml", "--keys", "ca/main", "--out", "ok"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(w.run(&["-q", "sim", "paper", "--steps", "50", "--out", "sim"]).status.success());
    assert!(read(&w.path("ok/trajectory.csv")) == read(&w.path("sim/trajectory.csv")));
    assert_clean(&w, &run_id(&w, "ok"));
    assert_host_clean(&w, &run_id(&w, "ok"), "edge");
}

/// How a client made for the test knocks on a door.
enum Knock<'a> {
    /// Plain TCP to the port (nothing listens for it there).
    Cleartext,
    /// TLS trusting the server, presenting no certificate.
    NoCertificate { ca: &'a str },
    /// TLS presenting the certificate in this keys folder.
    Certificate { ca: &'a str, keys: &'a str },
}

/// Whether a Zenoh client knocking so on `endpoint` (`quic/ADDR:PORT`) gets
/// a session.
fn admitted(endpoint: &str, knock: &Knock<'_>) -> bool {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| c.insert_json5(k, v).unwrap();
    let q = |s: &str| serde_json::to_string(s).unwrap();
    set(&mut c, "mode", "\"client\"");
    set(&mut c, "scouting/multicast/enabled", "false");
    set(&mut c, "scouting/gossip/enabled", "false");
    set(&mut c, "connect/timeout_ms", "3000");
    set(&mut c, "connect/exit_on_failure", "true");
    let target = match knock {
        Knock::Cleartext => endpoint.replace("quic/", "tcp/"),
        _ => endpoint.to_owned(),
    };
    set(&mut c, "connect/endpoints", &serde_json::to_string(&[&target]).unwrap());
    match knock {
        Knock::Cleartext => {}
        Knock::NoCertificate { ca } => {
            set(&mut c, "transport/link/tls/root_ca_certificate", &q(&format!("{ca}/ca.pem")));
        }
        Knock::Certificate { ca, keys } => {
            set(&mut c, "transport/link/tls/root_ca_certificate", &q(&format!("{ca}/ca.pem")));
            set(&mut c, "transport/link/tls/enable_mtls", "true");
            set(&mut c, "transport/link/tls/connect_private_key", &q(&format!("{keys}/key.pem")));
            set(&mut c, "transport/link/tls/connect_certificate", &q(&format!("{keys}/cert.pem")));
        }
    }
    zenoh::open(c).wait().is_ok()
}

/// Guards finding 1 and 2 of the red-team pass: a client with no
/// certificate, with one of another authority, or speaking plain TCP, is
/// refused by a host daemon and by a running orchestrator's router — it
/// gets no session, so it sees no key and can forge nothing; a client with a
/// certificate of the deployment's authority is admitted (the door is
/// there, and the refusals are not for another reason).
#[test]
fn a_client_without_the_authoritys_certificate_is_refused() {
    let _g = serial();
    let w = Work::new();
    let edge = daemon(&w, "edge", &[]);
    one_host(&w, &edge.endpoint);
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let args = ["-q", "run", "paper", "--hosts", "hosts.toml", "--keys", "ca/main", "--rate", "100", "--steps", "5000"];
    let run = start(&w, &[&args[..], &["--router-port", &port.to_string(), "--out", "live"]].concat(), &[]);
    wait_until_stepping(&w, "live");
    let router = format!("quic/127.0.0.1:{port}");
    let ca = w.path("ca").display().to_string();
    let other = Work::new();
    let intruder = other.keys("intruder", &["127.0.0.1"]);
    let friend = w.keys("friend", &["127.0.0.1"]);
    // The six refused knocks at once: each waits out its client's timeout.
    let refused = [
        ("plain TCP", Knock::Cleartext),
        ("a client without a certificate", Knock::NoCertificate { ca: &ca }),
        ("a certificate of another authority", Knock::Certificate { ca: &ca, keys: &intruder }),
    ];
    std::thread::scope(|s| {
        let knocks: Vec<_> = [&edge.endpoint, &router]
            .into_iter()
            .flat_map(|door| {
                refused.iter().map(move |(what, knock)| (door, *what, s.spawn(move || admitted(door, knock))))
            })
            .collect();
        for (door, what, knock) in knocks {
            assert!(!knock.join().unwrap(), "{door} admitted {what}");
        }
    });
    for door in [&edge.endpoint, &router] {
        assert!(admitted(door, &Knock::Certificate { ca: &ca, keys: &friend }), "{door} refused the deployment's own");
    }
    assert!(w.run(&["ctl", "--run", "live", "stop"]).status.success());
    let o = run.wait();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_clean(&w, &run_id(&w, "live"));
}

/// Guards finding 6 of the red-team pass: 500 would-be clients of a
/// daemon's port from one address — each a socket of its own that sends a
/// datagram of the size of a QUIC Initial and then nothing (garbage, or a
/// QUIC long header that never completes) — and 500 TCP connections tried
/// on the same port do not keep a correct run from starting and
/// completing: a handshake that never completes takes no slot of the
/// sessions Zenoh admits.
#[test]
fn a_flood_of_silent_connections_does_not_shut_a_daemon() {
    let _g = serial();
    let w = Work::new();
    let edge = daemon(&w, "edge", &[]);
    one_host(&w, &edge.endpoint);
    let addr = edge.endpoint.strip_prefix("quic/").unwrap();
    let held: Vec<std::net::UdpSocket> = (0..500)
        .map(|i| {
            let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
            let mut datagram = vec![(i % 251) as u8; 1200];
            if i % 2 == 0 {
                // A long header of QUIC version 1, an Initial, then junk.
                datagram[..5].copy_from_slice(&[0xc0, 0, 0, 0, 1]);
            }
            s.send_to(&datagram, addr).unwrap();
            s
        })
        .collect();
    let tcp: Vec<TcpStream> = (0..500).filter_map(|_| TcpStream::connect(addr).ok()).collect();
    for mut s in &tcp {
        let _ = s.write_all(b"GET / HTTP/1.0\r\n\r\n");
    }
    let o =
        w.run(&["-q", "run", "paper", "--steps", "50", "--hosts", "hosts.toml", "--keys", "ca/main", "--out", "ok"]);
    assert!(o.status.success(), "with 500 silent connections held: {}", stderr(&o));
    assert!(w.run(&["-q", "sim", "paper", "--steps", "50", "--out", "sim"]).status.success());
    assert!(read(&w.path("ok/trajectory.csv")) == read(&w.path("sim/trajectory.csv")));
    drop((held, tcp));
    assert_clean(&w, &run_id(&w, "ok"));
    assert_host_clean(&w, &run_id(&w, "ok"), "edge");
}

/// Guards finding 5 of the red-team pass: another local user, who sees the
/// names of a run's files in `/dev/shm` (and so its key and members), makes
/// files first under the names a joiner's doorbells had (`<key>_bell_twin-5`,
/// `<key>_bell_agent-5`, as the listing suggests) and under the same names
/// with every suffix the listing shows; `ctl add follower --id 5` is still
/// accepted, follower 5 joins and the run ends well. (A joiner's names
/// carry a tag only this user can compute, from a secret of the owner-only
/// runs' folder.)
#[test]
fn another_users_files_in_dev_shm_cannot_stop_a_join() {
    let Some(other) = crate::common::OtherUser::for_test() else { return };
    let _g = serial();
    let w = Work::new();
    let run = start(&w, &["-q", "run", "paper", "--rate", "300", "--steps", "400", "--out", "r"], &[]);
    wait_until_stepping(&w, "r");
    let bus = crate::common::bus(&w, &run_id(&w, "r"));
    // The names the listing shows for follower 4, and those follower 5's would follow from them.
    let mut planted = Vec::new();
    for f in bus.shm_files() {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        if name.contains("-4") {
            planted.push(format!("/dev/shm/{}", name.replace("-4", "-5")));
        }
    }
    let key = bus.key().to_owned();
    planted.extend(["twin-5", "agent-5"].map(|m| format!("/dev/shm/{key}_bell_{m}")));
    let mut args = vec!["-c", "for f in \"$@\"; do : > \"$f\" || exit 1; done", "sh"];
    args.extend(planted.iter().map(String::as_str));
    let o = other.command("sh", &args).output().unwrap();
    assert!(o.status.success(), "the other user could not make its files: {}", stderr(&o));
    let add = ["add", "follower", "--id", "5", "--plant", "0.5*u", "--twin", "0.5*u", "--hears", "4"];
    let o = w.run(&[&["ctl", "--run", "r"][..], &add].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(w.run(&["ctl", "--run", "r", "rate", "max"]).status.success());
    let o = run.wait();
    assert!(o.status.success(), "the run did not end well: {}", stderr(&o));
    let traj = read(&w.path("r/trajectory.csv"));
    assert!(traj.lines().any(|l| l.split(',').nth(1) == Some("5")), "follower 5 never joined");
    assert_clean(&w, &run_id(&w, "r"));
}
