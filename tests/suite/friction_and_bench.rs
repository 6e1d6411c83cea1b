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

/// The shipped rig spring, its default inputs and an output buffer.
fn rig_spring() -> (Box<dyn leafhil::model::Model>, Vec<f64>, Vec<f64>) {
    let m = config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model();
    let (input, output) = (m.default_inputs(), vec![0.0; m.outputs().len()]);
    (m, input, output)
}

#[test]
fn same_inputs_give_bit_identical_outputs() {
    let run = || {
        let (mut m, mut input, mut output) = rig_spring();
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
    let (mut m, mut input, mut output) = rig_spring();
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

/// Bench rates are the model's tangent at the design point (issue 10, point 7): a central
/// difference of ±0.2 mm / ±0.2 mrad — small enough that the curvature of the shortening is
/// gone, large enough that the solve's 0.2 N tolerance stays under 0.3 % — meets them, for
/// the shipped spring and the same spring with both eyes fixed (where tension stiffening makes
/// the ±1 mm secant differ most).
#[test]
fn tangent_rates_are_the_limit_of_the_secant() {
    let text = std::fs::read_to_string("config/rig_spring.toml").unwrap();
    let fixed = text.replace(
        "end = \"shackle\"\nshackle_length_mm = 110\nshackle = \"hanging\"",
        "end = \"fixed\"",
    );
    assert_ne!(fixed, text);
    for t in [&text, &fixed] {
        let Built::Spring { mut model, .. } =
            config::parse(Path::new("config/rig_spring.toml"), t).unwrap()
        else {
            panic!("spring expected")
        };
        let tan = bench::tangent_rates(&mut model).unwrap();
        use leafhil::model::spring::{AX_ROLL, AX_WINDUP, AX_Y, AX_Z};
        for (axis, h, k) in [
            (AX_Z, 2e-4, tan.vertical_rate_n_per_m),
            (AX_ROLL, 2e-4, tan.torsional_rate_nm_per_rad),
            (AX_WINDUP, 2e-4, tan.windup_rate_nm_per_rad),
            (AX_Y, 2e-4, tan.lateral_rate_n_per_m),
        ] {
            let sec = bench::rate(&mut model, axis, h).unwrap();
            assert!(
                ((sec - k) / k).abs() < 3e-3,
                "axis {axis}: tangent {k}, secant ±{h} {sec}"
            );
        }
    }
}

/// The main leaf's stress at the design load, by hand for the shipped spring: six 90 × 15 mm
/// leaves at the rear clamp edge (90 mm from the seat centre) carry the rear eye's share
/// F_N·760/1560 on an arm of 800 − 90 mm; each leaf bends with the stack's curvature, so
/// σ = M·(h/2)/(6·b·h³/12). For the stiffness-based spring the fit's σ is the design stress
/// of every parabolic section.
#[test]
fn main_leaf_stress_is_the_beam_statics_at_the_design_load() {
    let v = bench_json("config/rig_spring.toml");
    let m = 50e3 * 760.0 / 1560.0 * (0.8 - 0.09);
    let (b, h) = (0.09, 0.015);
    let sigma = m * (h / 2.0) / (6.0 * b * h * h * h / 12.0) / 1e6;
    let got = v["main_leaf_stress_mpa"].as_f64().unwrap();
    assert!((got - sigma).abs() < 0.5, "{got} vs {sigma} MPa");
    assert!(
        (v["main_leaf_stress_at_mm"].as_f64().unwrap() + 90.0).abs() < 2.0,
        "{v}"
    );
    let Built::Spring { model, fit, .. } =
        config::load(Path::new("config/parabolic_spring.toml")).unwrap()
    else {
        panic!("spring expected")
    };
    let (s, _) = model.main_leaf_stress();
    let fit = fit.unwrap();
    assert!(
        ((s - fit.sigma) / fit.sigma).abs() < 1e-3,
        "{s} vs {}",
        fit.sigma
    );
}

/// Each leaf's stress (issue 32, point 4): with one curvature for the stack, leaf i's fibre
/// stress is M·E·(h_i/2)/ΣE·I — a thin leaf beside thick ones carries less, and a leaf is
/// stressed only where it is. The main leaf's row is the bench's main-leaf figure; the
/// construction block gives a solid model what the config resolved.
#[test]
fn each_leaf_reports_its_own_stress_and_shape() {
    let v = bench_json("config/rig_spring.toml");
    let leaves = v["leaves"].as_array().unwrap();
    assert_eq!(leaves.len(), 12, "six leaves a half");
    let rear_main = leaves
        .iter()
        .find(|l| l["half"] == "rear" && l["leaf"] == 1)
        .unwrap();
    assert_eq!(
        rear_main["peak_stress_mpa"].as_f64(),
        v["main_leaf_stress_mpa"].as_f64()
    );
    assert_eq!(rear_main["carries_eye_force"], true);
    let wrapper = leaves
        .iter()
        .find(|l| l["half"] == "front" && l["leaf"] == 2)
        .unwrap();
    assert_eq!(wrapper["carries_eye_force"], true, "it wraps the eye");
    assert_eq!(wrapper["length_mm"].as_f64(), Some(740.0));
    let profile = wrapper["profile_mm"].as_array().unwrap();
    assert_eq!(profile[0].as_array().unwrap()[0].as_f64(), Some(0.0));
    assert!(profile.iter().all(|p| p[2].as_f64() == Some(15.0)));
    let c = &v["construction"];
    assert_eq!(c["rear"]["end"], "shackle");
    assert_eq!(c["rear"]["shackle_length_mm"].as_f64(), Some(110.0));
    assert_eq!(c["front"]["clamp_mm"].as_f64(), Some(90.0));
    assert_eq!(c["brake_lever_mm"].as_f64(), Some(520.0));

    // A stack of unequal leaves: a 15 mm main leaf over a 10 mm one, both to the eye.
    let text = std::fs::read_to_string("config/rig_spring.toml")
        .unwrap()
        .replace(
            "  { thickness_mm = 15, length_mm = 740, wraps_eye = true },   # wrapper leaf\n",
            "",
        );
    let text = text.replacen(
        "  { thickness_mm = 15, length_mm = 620 },",
        "  { thickness_mm = 10, length_mm = 760 },",
        1,
    );
    // Removed when the test ends, passed or failed.
    struct Gone(std::path::PathBuf);
    impl Drop for Gone {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }
    let file =
        Gone(std::env::temp_dir().join(format!("leafhil-unequal-{}.toml", std::process::id())));
    std::fs::write(&file.0, text).unwrap();
    let v = bench_json(file.0.to_str().unwrap());
    let front: Vec<&serde_json::Value> = v["leaves"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|l| l["half"] == "front")
        .collect();
    let (s1, s2) = (
        front[0]["peak_stress_mpa"].as_f64().unwrap(),
        front[1]["peak_stress_mpa"].as_f64().unwrap(),
    );
    assert!((s2 / s1 - 10.0 / 15.0).abs() < 1e-9, "{s1} {s2}");
}

/// A bogie whose equalizer names a spring file (issue 10, point 3): C_M = k·l_b²/16 with k
/// the spring's own tangent rate, so the bogie's common-mode end rate is k/2 (two ends share
/// the trunnion) and it still equalizes.
#[test]
fn a_bogie_takes_its_c_m_from_the_equalizer_spring() {
    let Built::Spring { mut model, .. } =
        config::load(Path::new("config/equalizer/few_leaf_3.toml")).unwrap()
    else {
        panic!("spring expected")
    };
    let k = bench::tangent_rate(&mut model, leafhil::model::spring::AX_Z).unwrap();
    assert!(
        ((k - 360e3) / 360e3).abs() < 0.006,
        "Table 1: 360 kN/m, got {k}"
    );
    let j = bench_json("config/bogie_few_leaf_3_geometry.toml");
    let l = 1.4;
    let c_m = j["c_m_nm_per_rad"].as_f64().unwrap();
    assert!(((c_m - k * l * l / 16.0) / c_m).abs() < 1e-9, "{j}");
    let end = j["vertical_rate_n_per_m"].as_f64().unwrap();
    assert!(((end - k / 2.0) / end).abs() < 1e-6, "{end} vs {}", k / 2.0);
    assert_eq!(j["equalizing"], true);
    // Both ways of giving the stiffness at once is refused by key.
    let text = std::fs::read_to_string("config/bogie_few_leaf_3_geometry.toml").unwrap();
    let bad = text.replace("[bogie]\n", "[bogie]\nc_m_nm_per_rad = 1000\n");
    let e = match config::parse(Path::new("config/bogie_few_leaf_3_geometry.toml"), &bad) {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("bogie.equalizer") && e.contains("drop `c_m_nm_per_rad`"),
        "{e}"
    );
}

/// Seed 000 Table 1's four springs, synthesised to their stiffness: each meets its rate, and
/// its main-leaf stress at the design load is what it is — the few-leaf springs land inside
/// the table's von Mises ranges, the multi-leaf ones far below (parabolic leaves at 6–9×
/// the rate need far less stress; the table's stepped multi-leaf stacks concentrate it).
/// A change of the model that moves them is a finding, so the figures are pinned here.
#[test]
fn table_1_springs_meet_their_rates_and_report_their_stress() {
    for (file, rate, stress) in [
        ("few_leaf_3", 360e3, 1861.7),
        ("few_leaf_5", 320e3, 1698.5),
        ("multi_leaf_9", 2250e3, 380.4),
        ("multi_leaf_12", 3120e3, 278.0),
    ] {
        let v = bench_json(&format!("config/equalizer/{file}.toml"));
        let k = v["vertical_rate_n_per_m"].as_f64().unwrap();
        assert!(((k - rate) / rate).abs() < 0.006, "{file}: {k} vs {rate}");
        let s = v["main_leaf_stress_mpa"].as_f64().unwrap();
        assert!((s - stress).abs() < 0.5, "{file}: {s} MPa");
    }
}

/// Each leaf's stress is an output of the step (issue 32, point 4): at the design position
/// it is the bench's design-load stress of that leaf, it grows with the load the spring
/// carries, and a record of format 3 is rebuilt without those outputs.
#[test]
fn each_leafs_stress_is_an_output_of_the_step() {
    let v = bench_json("config/rig_spring.toml");
    let (mut m, mut input, mut output) = rig_spring();
    let zi = m.input_index("z.z_mm").unwrap();
    let at = |m: &dyn leafhil::model::Model, name: &str| {
        m.outputs().iter().position(|p| p.name == name).unwrap()
    };
    let mut stress = |z: f64, half: &str, leaf: usize| {
        input[zi] = z;
        for _ in 0..5 {
            assert!(m.step(&input, &mut output).ok());
        }
        output[at(m.as_ref(), &format!("{half}.leaf{leaf}.stress_mpa"))]
    };
    for l in v["leaves"].as_array().unwrap() {
        let (half, leaf) = (l["half"].as_str().unwrap(), l["leaf"].as_u64().unwrap());
        let want = l["peak_stress_mpa"].as_f64().unwrap();
        let got = stress(0.0, half, usize::try_from(leaf).unwrap());
        assert!(
            (got / want - 1.0).abs() < 1e-6,
            "{half} leaf {leaf}: {got} vs {want}"
        );
    }
    // 20 mm up adds some 9.6 kN to the 50 kN, 20 mm down takes as much away.
    let (up, rest, down) = (
        stress(20.0, "front", 1),
        stress(0.0, "front", 1),
        stress(-20.0, "front", 1),
    );
    assert!(up > 1.1 * rest && down < 0.9 * rest, "{down} {rest} {up}");
    // A format-3 record's spring has no such outputs.
    let old = config::load_with(
        Path::new("config/rig_spring.toml"),
        config::Defaults::RECORD_3,
    )
    .unwrap()
    .into_model();
    assert_eq!(old.outputs().len() + 12, m.outputs().len());
    assert!(!old.outputs().iter().any(|p| p.name.contains(".leaf")));
}
