//! Step cost of the model: one spring with the contact open and closed, and the whole bogie
//! with friction. `cargo bench --bench model_step`; medians are quoted in the README.

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use leafhil::config;

#[path = "support/ripple.rs"]
mod ripple;

fn spring_bench(c: &mut Criterion, name: &str, z0_mm: f64, brake_n: f64) {
    let mut m = config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model();
    ripple::spring_ripple(c, name, m.as_mut(), z0_mm, brake_n, |m, output, _| {
        let ci = m.output_index("front.sbump_n").unwrap();
        let contact = output[ci] > 0.0;
        assert_eq!(
            contact,
            name.contains("closed"),
            "{name}: contact {}",
            output[ci]
        );
    });
}

fn benches(c: &mut Criterion) {
    spring_bench(c, "spring_step_contact_open", 20.0, 5_000.0);
    spring_bench(c, "spring_step_contact_closed", -100.0, 5_000.0);
    let mut m = config::load(Path::new("config/bogie_multi_leaf_12.toml"))
        .unwrap()
        .into_model();
    let mut input = m.default_inputs();
    let mut output = vec![0.0; m.outputs().len()];
    let mut k = 0u64;
    c.bench_function("bogie_step_with_friction", |b| {
        b.iter(|| {
            k += 1;
            for (i, v) in input.iter_mut().enumerate() {
                *v = ((k + i as u64) % 32) as f64 - 16.0;
            }
            black_box(m.step(black_box(&input), &mut output))
        })
    });
}

/// What determinism costs: e^x from the platform (glibc, which picks an FMA or SSE2 kernel
/// at run time: not the same bits on every CPU), from the `libm` crate (portable, what the
/// friction used before) and from the model's own table-and-polynomial `detmath::exp`, over
/// 1024 arguments of the range the friction uses (−|s|/β from 0 to −3).
fn exp_benches(c: &mut Criterion) {
    let xs: Vec<f64> = (0..1024).map(|i| -(i as f64) * 0.003).collect();
    c.bench_function("exp_platform_x1024", |b| {
        b.iter(|| black_box(&xs).iter().map(|&x| x.exp()).sum::<f64>())
    });
    c.bench_function("exp_libm_x1024", |b| {
        b.iter(|| black_box(&xs).iter().map(|&x| libm::exp(x)).sum::<f64>())
    });
    c.bench_function("exp_detmath_x1024", |b| {
        b.iter(|| {
            black_box(&xs)
                .iter()
                .map(|&x| leafhil::model::detmath::exp(x))
                .sum::<f64>()
        })
    });
}

criterion_group! {
    name = g;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(3));
    targets = benches, exp_benches
}
criterion_main!(g);
