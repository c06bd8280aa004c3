//! Transport round trips: a message to a peer thread that answers at once,
//! over memory and over Zenoh on loopback (through a router, and peer to
//! peer), all in this process. What a cross-host hop costs is the Zenoh
//! number's half (DESIGN.md §9).
//!
//! `cargo bench -p twinlayer-net --bench round_trip`

#![allow(missing_docs)] // criterion's macros generate undocumented functions

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use twinlayer_net::keys::Ephemeral;
use twinlayer_net::zenoh::{Mode, Security, ZenohBus, ZenohConfig, ZenohEndpoint};
use twinlayer_wire::mem::MemBus;
use twinlayer_wire::msg::{Kind, Member};
use twinlayer_wire::transport::Endpoint;

const WAIT: Duration = Duration::from_secs(5);

/// Answers every message with one of the same step until told to stop (k = u64::MAX).
fn echo<E: Endpoint + Send + 'static>(mut ep: E, to: Member) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        while let Ok(Some(m)) = ep.recv(WAIT) {
            if m.k == u64::MAX {
                return;
            }
            ep.send(to, Kind::Done, m.k, &[0.5]).unwrap();
        }
    })
}

fn ping<E: Endpoint>(c: &mut Criterion, name: &str, mut a: E, b: Member) {
    let mut k = 0;
    c.bench_function(name, |bench| {
        bench.iter(|| {
            k += 1;
            a.send(b, Kind::Tick, k, &[0.25]).unwrap();
            a.recv(WAIT).unwrap().expect("an answer");
        })
    });
    a.send(b, Kind::Stop, u64::MAX, &[]).unwrap();
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Two endpoints over mutual TLS (QUIC) on loopback (as between hosts), through a
/// router or peer to peer, and what must outlive them.
fn zenoh_pair(router: bool) -> (ZenohEndpoint, ZenohEndpoint, Option<ZenohBus>, Ephemeral) {
    let (a, b) = (Member::ORCHESTRATOR, Member::LEADER);
    let endpoint = format!("quic/127.0.0.1:{}", free_port());
    let keys = Ephemeral::new(&std::env::temp_dir()).unwrap();
    let security = Security::Tls(keys.keys().clone());
    let config = |mode, listen: &[&String], connect: &[&String]| ZenohConfig {
        mode,
        listen: listen.iter().map(|e| (*e).clone()).collect(),
        connect: connect.iter().map(|e| (*e).clone()).collect(),
        security: security.clone(),
    };
    let (first, second, hub) = if router {
        let hub = ZenohBus::open("bench", &[], &config(Mode::Router, &[&endpoint], &[])).unwrap();
        let client = config(Mode::Client, &[], &[&endpoint]);
        (client.clone(), client, Some(hub))
    } else {
        (config(Mode::Peer, &[&endpoint], &[]), config(Mode::Peer, &[], &[&endpoint]), None)
    };
    let mut ea = ZenohBus::open("bench", &[a, b], &first).unwrap().endpoint(a, 0).unwrap();
    let mut eb = ZenohBus::open("bench", &[a, b], &second).unwrap().endpoint(b, 0).unwrap();
    assert!(ea.connect(b, WAIT).unwrap() && eb.connect(a, WAIT).unwrap());
    (ea, eb, hub, keys)
}

fn round_trips(c: &mut Criterion) {
    let (a, b) = (Member::ORCHESTRATOR, Member::LEADER);
    let bus = MemBus::new();
    let (ea, eb) = (bus.endpoint(a, 0), bus.endpoint(b, 0));
    let t = echo(eb, a);
    ping(c, "round trip: memory (threads)", ea, b);
    t.join().unwrap();

    for (router, name) in [
        (false, "round trip: zenoh peer to peer, tcp loopback"),
        (true, "round trip: zenoh through a router, tcp loopback"),
    ] {
        let (ea, eb, hub, _keys) = zenoh_pair(router);
        let t = echo(eb, a);
        ping(c, name, ea, b);
        t.join().unwrap();
        drop(hub);
    }
}

criterion_group!(benches, round_trips);
criterion_main!(benches);
