//! Step benchmarks: one TL+CPL step of one follower, and the whole 1000-step
//! paper model loop (in memory, no file output).
//!
//! `cargo bench -p twinlayer-core --bench step`

#![allow(missing_docs)] // criterion's macros generate undocumented functions

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use twinlayer_core::agent::Guidance;
use twinlayer_core::scenario::{self, Overrides};
use twinlayer_core::sim::{self, Sim};
use twinlayer_core::twin::Delivery;

fn paper() -> scenario::Scenario {
    let e = scenario::embedded("paper").expect("embedded");
    scenario::load(e.name, e.text, &Overrides::default()).expect("valid")
}

fn one_follower_step(c: &mut Criterion) {
    let s = paper();
    // Follower 1 of the paper hears follower 4 and the leader.
    let twin = s.twin_config(0).expect("twin layer on");
    let agent = s.agent_config(0);
    let f = &s.followers[0];
    let t0 = twin.initial(f.twin_y0, f.twin_u0).unwrap();
    let a0 = agent.initial(f.y0, f.u0, 0.0).unwrap();
    let heard = [Some(0.3)];
    c.bench_function("one follower: TL step + CPL step", |b| {
        b.iter(|| {
            let t = twin.step(black_box(&t0), Delivery { neighbours: &heard, leader: Some(black_box(0.5)) }).unwrap();
            let reference = Guidance::Reference { yt_next: t.y_next, yt: t.y };
            let cmd = agent.control(black_box(&a0), reference, a0.y_next).unwrap();
            let ubar = cmd.u + black_box(0.01);
            let a = agent.actuate(&a0, cmd, ubar).unwrap();
            black_box(a)
        })
    });
}

fn paper_loop(c: &mut Criterion) {
    let s = paper();
    c.bench_function("paper model: 1000 steps, 4 followers (with record and monitor)", |b| {
        b.iter(|| black_box(sim::simulate(black_box(&s))).rows.len())
    });
    c.bench_function("paper model: 1000 steps, 4 followers (stepping only)", |b| {
        b.iter_batched(
            || Sim::new(&s).unwrap(),
            |mut sim| {
                for _ in 0..s.steps {
                    sim.step().unwrap();
                }
                black_box(sim.state().leader.y0)
            },
            criterion::BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, one_follower_step, paper_loop);
criterion_main!(benches);
