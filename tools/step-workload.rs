//! The model-step workloads of `tools/step-instructions` and `tools/step-time`, written as an
//! example program into each tree they measure (the working tree and a reference commit;
//! both have the `leafhil::config::load(path)?.into_model()` entry point since 7f78a6a).
//!
//! usage: zz_step_workload WORKLOAD STEPS, WORKLOAD one of spring_open, spring_closed,
//! spring_mixed, spring_mixed_dbc, bogie. The setup and warm-up are the same for any STEPS, so a run with 0
//! steps measures what to take off.
use std::path::Path;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let n: u64 = a[2].parse().unwrap();
    if a[1] == "bogie" {
        let mut m = leafhil::config::load(Path::new("config/bogie_multi_leaf_12.toml"))
            .unwrap()
            .into_model();
        let mut i = m.default_inputs();
        let mut o = vec![0.0; m.outputs().len()];
        for k in 0..n {
            for (j, v) in i.iter_mut().enumerate() {
                *v = ((k + j as u64) % 32) as f64 - 16.0;
            }
            m.step(std::hint::black_box(&i), &mut o);
        }
        return;
    }
    let mut m = leafhil::config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model();
    let mut i = m.default_inputs();
    let mut o = vec![0.0; m.outputs().len()];
    let zi = m.input_index("z.z_mm").unwrap();
    let bi = m.input_index("brake.fx_n").unwrap();
    if a[1] == "spring_mixed" || a[1] == "spring_mixed_dbc" {
        // The checked-in mixed case, made periodic: z ±30 mm at 2 Hz, the brake force and the
        // lateral force (y force-driven) swinging slowly to -20 kN and 5 kN and back. The
        // sines come from a rotation recurrence, so the workload costs a few instructions.
        // `_dbc`: the commands as the DBC carries them, z in 0.01 mm and forces in 5 N.
        let dbc = a[1] == "spring_mixed_dbc";
        let q = |v: f64, res: f64| if dbc { (v / res).round() * res } else { v };
        let (yi, ymode) = (
            m.input_index("y.fy_n").unwrap(),
            m.input_index("y.mode").unwrap(),
        );
        i[ymode] = 1.0;
        let (fast, slow) = (
            2.0 * std::f64::consts::PI * 2.0e-3,
            2.0 * std::f64::consts::PI / 1200.0,
        );
        let (cf, sf, cs, ss) = (fast.cos(), fast.sin(), slow.cos(), slow.sin());
        let (mut s1, mut c1, mut s2, mut c2) = (0.0f64, 1.0f64, 0.0f64, 1.0f64);
        for k in 0..50 + n {
            i[zi] = q(30.0 * s1, 0.01);
            i[bi] = q(-10000.0 * (1.0 - c2), 5.0);
            i[yi] = q(2500.0 * (1.0 - c2), 5.0);
            (s1, c1) = (s1 * cf + c1 * sf, c1 * cf - s1 * sf);
            (s2, c2) = (s2 * cs + c2 * ss, c2 * cs - s2 * ss);
            if k < 50 {
                m.step(&i, &mut o);
            } else {
                m.step(std::hint::black_box(&i), &mut o);
            }
        }
        return;
    }
    let z0 = if a[1] == "spring_open" { 20.0 } else { -100.0 };
    i[zi] = z0;
    i[bi] = 5000.0;
    for _ in 0..50 {
        m.step(&i, &mut o);
    }
    for k in 1..=n {
        i[zi] = z0 + 0.5 * ((k % 16) as f64 / 8.0 - 1.0);
        m.step(std::hint::black_box(&i), &mut o);
    }
}
