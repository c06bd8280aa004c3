//! Transport round trips: a message to a peer thread that answers at once,
//! over memory and over Zenoh on loopback (through a router, and peer to
//! peer), all in this process. What a cross-host hop costs is the Zenoh
//! number's half (DESIGN.md §9).
//!
//! `cargo bench -p twinlayer-bus --bench round_trip`

#![allow(missing_docs)] // criterion's macros generate undocumented functions

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use twinlayer_bus::mem::MemBus;
use twinlayer_bus::msg::{Kind, Member};
use twinlayer_bus::transport::Endpoint;
use twinlayer_bus::zenoh::{Mode, ZenohBus, ZenohConfig, ZenohEndpoint};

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

fn zenoh_pair(router: bool) -> (ZenohEndpoint, ZenohEndpoint, Option<ZenohBus>) {
    let (a, b) = (Member::ORCHESTRATOR, Member::LEADER);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (first, second, hub) = if router {
        let hub = ZenohBus::open(
            "bench",
            &[],
            &ZenohConfig { mode: Mode::Router, listen: vec![endpoint.clone()], connect: vec![], auth: None },
        )
        .unwrap();
        let client = ZenohConfig { mode: Mode::Client, listen: vec![], connect: vec![endpoint], auth: None };
        (client.clone(), client, Some(hub))
    } else {
        let listen = ZenohConfig { mode: Mode::Peer, listen: vec![endpoint.clone()], connect: vec![], auth: None };
        let connect = ZenohConfig { mode: Mode::Peer, listen: vec![], connect: vec![endpoint], auth: None };
        (listen, connect, None)
    };
    let mut ea = ZenohBus::open("bench", &[a, b], &first).unwrap().endpoint(a, 0).unwrap();
    let mut eb = ZenohBus::open("bench", &[a, b], &second).unwrap().endpoint(b, 0).unwrap();
    assert!(ea.connect(b, WAIT).unwrap() && eb.connect(a, WAIT).unwrap());
    (ea, eb, hub)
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
        let (ea, eb, hub) = zenoh_pair(router);
        let t = echo(eb, a);
        ping(c, name, ea, b);
        t.join().unwrap();
        drop(hub);
    }
}

criterion_group!(benches, round_trips);
criterion_main!(benches);
