//! How much faster than real time a lock-step replay runs: 1 s of K1 (1000 cycles of rig
//! player → DBC frames → in-process bus → emulator loop → frames back) per iteration.
//! `cargo bench --bench replay_sim`; the median over 1 s of rig time is the real-time ratio.
//! This replaces the wall-clock assertions the tests used to make.

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use leafhil::config;
use leafhil::replay::loadcase::LoadCase;
use leafhil::replay::session::{self, Case};

fn bench(c: &mut Criterion) {
    let hil = config::hil::load(Path::new("config/hil.toml")).unwrap();
    let text = std::fs::read_to_string(&hil.model_path).unwrap();
    c.bench_function("replay_sim_k1_1s", |b| {
        b.iter(|| {
            let model = config::parse(&hil.model_path, &text).unwrap().into_model();
            let names: Vec<&str> = model.inputs().iter().map(|p| p.name.as_str()).collect();
            let mut lc = LoadCase::load(
                Path::new("config/loadcases/K1.toml"),
                &names,
                &model.default_inputs(),
                1e-3,
            )
            .unwrap();
            drop(names);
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
