//! How much faster than real time a lock-step replay runs: 1 s of K1 (1000 cycles of rig
//! player → DBC frames → in-process bus → emulator loop → frames back) per iteration.
//! `cargo bench --bench replay_sim`; the median over 1 s of rig time is the real-time ratio.
//! This replaces the wall-clock assertions the tests used to make.

use criterion::{Criterion, criterion_group, criterion_main};
use leafhil::replay::session::{self, Case};

#[path = "../tests/common/mod.rs"]
mod common;

fn bench(c: &mut Criterion) {
    c.bench_function("replay_sim_k1_1s", |b| {
        b.iter(|| {
            let (hil, model, text, mut lc) = common::model_and_case("config/hil.toml", "K1");
            let s = session::run_sim(
                &hil,
                model,
                &text,
                Case {
                    name: "K1",
                    stim: &mut lc,
                    ticks: 1000,
                    record: None,
                },
                |_, _| {},
            )
            .unwrap();
            assert_eq!(s.final_state, "Run");
        })
    });
}

criterion_group! {
    name = g;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(5));
    targets = bench
}
criterion_main!(g);
