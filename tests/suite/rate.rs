//! The loop rate is configuration: the same load case in virtual time at 1 kHz and 10 kHz.
//! The DBC's messages keep their periods (the rig's 1 ms command frame arrives every tenth
//! 10 kHz cycle, held in between), so at every millisecond both runs have the same inputs
//! and a quasi-static model must give the same outputs up to its own discretisation.

use std::path::Path;

use leafhil::config;
use leafhil::replay::loadcase::LoadCase;
use leafhil::replay::session::{self, Case};

/// Outputs of `case` every millisecond, run with the shipped model at `step_us`.
fn outputs_per_ms(case: &str, step_us: u32, ms: u64) -> (Vec<String>, Vec<Vec<f64>>, String) {
    let hil = config::hil::load(Path::new("config/hil.toml")).unwrap();
    let text = std::fs::read_to_string(&hil.model_path)
        .unwrap()
        .replace("step_us = 1000", &format!("step_us = {step_us}"));
    let model = config::parse(&hil.model_path, &text).unwrap().into_model();
    assert_eq!(model.step_ns(), u64::from(step_us) * 1000);
    let names: Vec<String> = model.output_names().into_iter().map(String::from).collect();
    let mut lc = LoadCase::load(
        Path::new(&format!("config/loadcases/{case}.toml")),
        &model.input_defaults(),
        model.step_ns() as f64 * 1e-9,
    )
    .unwrap();
    let per_ms = u64::from(1000 / step_us);
    let mut rows = Vec::new();
    let s = session::run_sim(
        &hil,
        model,
        &text,
        Case {
            name: case,
            stim: &mut lc,
            ticks: ms * per_ms,
            record: None,
        },
        |k, out| {
            if (k + 1) % per_ms == 0 {
                rows.push(out.to_vec());
            }
        },
    )
    .unwrap();
    (names, rows, s.final_state)
}

#[test]
fn a_load_case_at_10_khz_matches_1_khz_at_every_millisecond() {
    for case in ["K1", "K5"] {
        let (names, slow, st1) = outputs_per_ms(case, 1000, 3000);
        let (_, fast, st10) = outputs_per_ms(case, 100, 3000);
        assert_eq!((st1.as_str(), st10.as_str()), ("RUN", "RUN"), "{case}");
        assert_eq!(slow.len(), fast.len());
        let col = |n: &str| names.iter().position(|x| x == n).unwrap();
        let mut worst = Vec::new();
        for port in ["z.fz_n", "brake.x_mm", "y.y_mm", "seat.my_nm", "friction_n"] {
            let i = col(port);
            let scale = slow
                .iter()
                .map(|r| r[i].abs())
                .fold(0.0, f64::max)
                .max(1e-9);
            // From the rig's first frames on (the first milliseconds are the start-up).
            let d = slow
                .iter()
                .zip(&fast)
                .skip(20)
                .map(|(a, b)| (a[i] - b[i]).abs())
                .fold(0.0, f64::max);
            worst.push((port, d, d / scale));
        }
        eprintln!(
            "{case}: largest 1 kHz vs 10 kHz difference (port, absolute, relative to the port's range): {worst:?}"
        );
        for (port, abs, _) in worst {
            // What separates the two is the rig solve's path — it stops within its force
            // tolerance (0.2 N), from a start point predicted with a Jacobian remembered from
            // wherever Newton last refreshed it, and the ten cycles of a held input leave it
            // elsewhere in that band than one cycle does — and the friction's rate terms (a held
            // input is zero velocity for nine cycles, ten times the velocity in the tenth).
            // Measured: 0.06 N and 0.1 N·m at most, 1.5e-4 mm; the DBC resolves 5 N and 0.01 mm.
            let bound = if port.ends_with("_mm") { 1e-3 } else { 0.2 };
            assert!(abs < bound, "{case} {port}: {abs:.2e}");
        }
    }
}

#[test]
fn rates_outside_1_hz_to_10_khz_are_refused_by_key() {
    let base = std::fs::read_to_string("config/rig_spring.toml").unwrap();
    let p = Path::new("config/rig_spring.toml");
    for (from, to, key) in [
        ("step_us = 1000", "step_us = 50", "step_us"),
        ("step_us = 1000", "step_us = 2000000", "step_us"),
        ("step_us = 1000", "rate_hz = 20000", "rate_hz"),
        ("step_us = 1000", "rate_hz = 3", "rate_hz"),
        (
            "step_us = 1000",
            "step_us = 1000\nrate_hz = 1000",
            "rate_hz",
        ),
    ] {
        let t = base.replace(from, to);
        let e = config::parse(p, &t)
            .err()
            .unwrap_or_else(|| panic!("{to} accepted"))
            .to_string();
        assert!(e.contains(key), "{to}: {e}");
    }
    let t = base.replace("step_us = 1000", "rate_hz = 10000");
    assert_eq!(
        config::parse(p, &t).unwrap().into_model().step_ns(),
        100_000
    );
}
