//! The step benchmark both bench binaries share: a spring settled at an operating point,
//! then stepped with a ±0.5 mm vertical ripple per step, like a 1 kHz rig sine.

use std::hint::black_box;

use criterion::Criterion;
use leafhil::model::{Model, StepStatus};

/// Settles `m` at `z0_mm` with `brake_n` on the brake axis and benches its step as `name`.
/// `settled` sees the model, its outputs and the last settling step's status first.
pub fn spring_ripple(
    c: &mut Criterion,
    name: &str,
    m: &mut dyn Model,
    z0_mm: f64,
    brake_n: f64,
    settled: impl FnOnce(&dyn Model, &[f64], StepStatus),
) {
    let mut input = m.default_inputs();
    let mut output = vec![0.0; m.outputs().len()];
    let zi = m.input_index("z.z_mm").unwrap();
    let bi = m.input_index("brake.fx_n").unwrap();
    input[zi] = z0_mm;
    input[bi] = brake_n;
    let mut st = StepStatus::default();
    for _ in 0..50 {
        st = m.step(&input, &mut output);
    }
    settled(m, &output, st);
    let mut k = 0u64;
    c.bench_function(name, |b| {
        b.iter(|| {
            k += 1;
            input[zi] = z0_mm + 0.5 * ((k % 16) as f64 / 8.0 - 1.0);
            black_box(m.step(black_box(&input), &mut output))
        })
    });
}
