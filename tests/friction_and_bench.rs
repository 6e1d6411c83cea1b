//! UMTRI loops, the stiffness parameterization, the bench command and determinism.

use std::path::Path;
use std::process::Command;

use leafhil::config::{self, Built};
use leafhil::model::bench;
use leafhil::model::friction::{Umtri, UmtriParams};
use leafhil::model::table::Table;

fn params(c: f64) -> UmtriParams {
    UmtriParams {
        coulomb: Table::constant(c),
        beta_c_loading: 1e-3,
        beta_s_loading: 1e-3,
        beta_c_unloading: 1e-3,
        beta_s_unloading: 1e-3,
        v_limit: 1e-3,
        v_viscous: 0.0,
    }
}

/// Drives a linear spring k through `cycles` sine cycles of amplitude `a` with UMTRI friction
/// and returns (z, F) per step.
fn drive(a: f64, cycles: usize) -> Vec<(f64, f64)> {
    let (k, c, dt, per) = (400e3, 2000.0, 1e-3, 1000);
    let mut u = Umtri::new(params(c), dt);
    let mut out = Vec::new();
    for i in 0..=(cycles * per) {
        let z = a * (2.0 * std::f64::consts::PI * i as f64 / per as f64).sin();
        let f = u.eval(z, k * z, k).force;
        u.commit(z, f - k * z);
        out.push((z, f));
    }
    out
}

fn area(pts: &[(f64, f64)]) -> f64 {
    pts.windows(2)
        .map(|w| 0.5 * (w[0].1 + w[1].1) * (w[1].0 - w[0].0))
        .sum::<f64>()
        .abs()
}

#[test]
fn umtri_loops_close_and_stay_inside_the_envelope() {
    let pts = drive(0.02, 3);
    let per = 1000;
    // Closed: the second and third cycles coincide.
    for i in 0..per {
        let (a, b) = (pts[per + i], pts[2 * per + i]);
        assert!((a.1 - b.1).abs() < 1e-6, "step {i}: {} vs {}", a.1, b.1);
    }
    // Inside the envelope k·z ± C, and on it away from the reversals.
    for &(z, f) in &pts {
        let el = 400e3 * z;
        assert!(
            f <= el + 2000.0 + 1e-9 && f >= el - 2000.0 - 1e-9,
            "z {z} f {f}"
        );
    }
    // Loading steadily, the friction part has closed on the envelope: on it to within 1 N.
    let quarter = pts[per + per / 4 - 10];
    let gap = 400e3 * quarter.0 + 2000.0 - quarter.1;
    assert!((0.0..1.0).contains(&gap), "gap to the upper envelope {gap}");
}

#[test]
fn loop_area_grows_with_amplitude() {
    let per = 1000;
    let areas: Vec<f64> = [0.005, 0.01, 0.02]
        .iter()
        .map(|&a| area(&drive(a, 2)[per..=2 * per]))
        .collect();
    assert!(areas[0] < areas[1] && areas[1] < areas[2], "{areas:?}");
    // Approaches the Coulomb rectangle 4·C·a at large amplitude.
    assert!(
        areas[2] < 4.0 * 2000.0 * 0.02 && areas[2] > 0.9 * 4.0 * 2000.0 * 0.02,
        "{areas:?}"
    );
}

#[test]
fn stiffness_parameterization_meets_cz0() {
    let Built::Spring { mut model, fit, .. } =
        config::load(Path::new("config/parabolic_spring.toml")).unwrap()
    else {
        panic!("spring expected")
    };
    let fit = fit.expect("stiffness-based");
    let k = bench::vertical_rate(&mut model).unwrap();
    assert!(((k - 300e3) / 300e3).abs() <= 0.005, "rate {k}");
    assert!(fit.sigma <= 1100e6);
}

/// `leafhil bench FILE --json`, which must succeed, as JSON.
fn bench_json(file: &str) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_leafhil"))
        .args(["bench", file, "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn bench_takes_a_bogie_and_prints_json() {
    let j = bench_json("config/bogie_multi_leaf_12.toml");
    // Table 1: 3120 kN/m at the trunnion seat, half of it per end.
    assert!(
        (j["vertical_rate_n_per_m"].as_f64().unwrap() - 1.56e6).abs() < 1.0,
        "{j}"
    );
    assert_eq!(j["equalizing"], true);
}

#[test]
fn bench_json_has_the_documented_keys() {
    let v = bench_json("config/rig_spring.toml");
    for key in [
        "vertical_rate_n_per_m",
        "torsional_rate_nm_per_rad",
        "windup_rate_nm_per_rad",
        "lateral_rate_n_per_m",
        "longitudinal_rate_n_per_m",
        "design_load_n",
    ] {
        let x = v[key].as_f64().unwrap_or_else(|| panic!("{key} missing"));
        assert!(x.is_finite() && x > 0.0, "{key} = {x}");
    }
    assert!(v["shortening_curve"].as_array().unwrap().len() == 17);
    let h = &v["hysteresis"];
    assert!(h["loop_area_j"].as_f64().unwrap() > 0.0);
    assert!(h["closure_n"].as_f64().unwrap() < 1.0);
    // The design load sits at z = 0 on the curve.
    let mid = &v["shortening_curve"][8];
    assert_eq!(mid["z_mm"].as_f64(), Some(0.0));
    assert!((mid["fz_n"].as_f64().unwrap() - 50_000.0).abs() < 1e-3);
}

#[test]
fn bench_reports_a_bad_config_without_panicking() {
    let dir = std::env::temp_dir().join(format!("leafhil-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("bad.toml");
    std::fs::write(&p, "kind = \"spring\"\n[spring]\nelements = 3\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_leafhil"))
        .args(["bench"])
        .arg(&p)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains("front"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn same_inputs_give_bit_identical_outputs() {
    let run = || {
        let mut m = config::load(Path::new("config/rig_spring.toml"))
            .unwrap()
            .into_model();
        let mut input = m.default_inputs();
        let mut output = vec![0.0; m.outputs().len()];
        let zi = m.input_index("z.z_mm").unwrap();
        let bi = m.input_index("brake.fx_n").unwrap();
        let mut trace = Vec::new();
        for k in 0..3000 {
            let t = k as f64 * 1e-3;
            input[zi] = 50.0 * (7.0 * t).sin();
            input[bi] = 15_000.0 * (2.0 * t).sin();
            m.step(&input, &mut output);
            trace.extend(output.iter().map(|v| v.to_bits()));
        }
        trace
    };
    assert_eq!(run(), run());
}

#[test]
fn invalid_input_is_reported_and_holds_the_outputs() {
    let mut m = config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model();
    let mut input = m.default_inputs();
    let mut output = vec![0.0; m.outputs().len()];
    let zi = m.input_index("z.z_mm").unwrap();
    input[zi] = 10.0;
    assert!(m.step(&input, &mut output).ok());
    let held = output.clone();
    input[zi] = f64::NAN;
    let st = m.step(&input, &mut output);
    assert!(st.invalid_input && !st.ok());
    assert_eq!(output, held);
    input[zi] = 10.0;
    input[m.input_index("z.mode").unwrap()] = 2.0;
    assert!(m.step(&input, &mut output).invalid_input);
    assert!(m.step(&input[..3], &mut output).invalid_input);
}
