//! How much work the rig solve does a step on smooth motion: counted in Newton iterations (the
//! model's own `solver.iterations` output), never timed. The predictor (a secant-updated
//! Jacobian and a curvature term) should meet a smooth rig motion with its first evaluation;
//! a regression there costs half the step without changing any output past the tolerance.

use std::path::Path;

/// The share of `steps` steps after `warmup` that the shipped rig spring solves with one
/// evaluation, with `drive(k, inputs)` setting step k's inputs.
fn one_evaluation_share(
    steps: u64,
    warmup: u64,
    setup: impl Fn(&dyn leafhil::model::Model, &mut [f64]),
    drive: impl Fn(&dyn leafhil::model::Model, u64, &mut [f64]),
) -> f64 {
    let mut m = leafhil::config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model();
    let mut i = m.default_inputs();
    let mut o = vec![0.0; m.outputs().len()];
    let (it, ok) = (
        m.output_index("solver.iterations").unwrap(),
        m.output_index("solver.converged").unwrap(),
    );
    setup(m.as_ref(), &mut i);
    let mut one = 0;
    for k in 0..warmup + steps {
        drive(m.as_ref(), k, &mut i);
        m.step(&i, &mut o);
        assert_eq!(o[ok], 1.0, "step {k} did not converge");
        if k >= warmup && o[it] == 1.0 {
            one += 1;
        }
    }
    one as f64 / steps as f64
}

#[test]
fn a_fast_sine_with_force_ramps_is_met_by_the_first_evaluation() {
    // The checked-in mixed record's motion, periodic: z ±30 mm at 2 Hz (0.38 mm a step at
    // the crossings), the brake and lateral forces swinging over 1.2 s. Before the curvature
    // term learnt from fast moves this took two evaluations in 99 steps of 100.
    let share = one_evaluation_share(
        2400,
        200,
        |m, i| i[m.input_index("y.mode").unwrap()] = 1.0,
        |m, k, i| {
            let t = k as f64 * 1e-3;
            let slow = 1.0 - (std::f64::consts::TAU * t / 1.2).cos();
            i[m.input_index("z.z_mm").unwrap()] = 30.0 * (std::f64::consts::TAU * 2.0 * t).sin();
            i[m.input_index("brake.fx_n").unwrap()] = -10000.0 * slow;
            i[m.input_index("y.fy_n").unwrap()] = 2500.0 * slow;
        },
    );
    assert!(
        share >= 0.7,
        "one evaluation in {:.0} % of steps",
        share * 100.0
    );
}

#[test]
fn a_sawtooth_ripple_is_met_by_the_first_evaluation() {
    // benches/model_step's ripple: ±0.5 mm in 16 steps and a jump back, contact open.
    let share = one_evaluation_share(
        1600,
        50,
        |m, i| i[m.input_index("brake.fx_n").unwrap()] = 5000.0,
        |m, k, i| {
            i[m.input_index("z.z_mm").unwrap()] = 20.0 + 0.5 * ((k % 16) as f64 / 8.0 - 1.0);
        },
    );
    assert!(
        share >= 0.99,
        "one evaluation in {:.1} % of steps",
        share * 100.0
    );
}
