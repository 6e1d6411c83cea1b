//! The spring the rig feels: the shipped rig spring on a light mass in a closed loop whose
//! delay turns part of its stiffness into negative damping (`leafhil_model::closed_loop`),
//! and the polynomial extrapolation that compensates it (`[compensation]`,
//! `leafhil_model::compensate`) — stable and true to the spring's own hysteresis energy, and
//! replayed bit for bit from its record.

use crate::common;

use common::Scratch;
use leafhil::config;
use leafhil::model::Model;
use leafhil::model::closed_loop::Plant;
use leafhil::model::compensate::{Compensated, CompensationDef};

const SPRING: &str = "config/rig_spring.toml";

/// A stiff spring on a light mass: the rig spring (about 1 kN/mm) on 100 kg, resonant near
/// 16 Hz, driven at 12 Hz by ±3 kN, through a 3 ms loop delay and a load cell with 20 N of
/// noise.
fn plant() -> Plant {
    Plant {
        mass_kg: 100.0,
        delay_s: 3e-3,
        servo_hz: 0.0,
        noise_n: 20.0,
        amplitude_n: 3000.0,
        frequency_hz: 12.0,
        duration_s: 4.0,
        seed: 7,
    }
}

fn spring() -> Box<dyn Model> {
    config::load(std::path::Path::new(SPRING))
        .unwrap()
        .into_model()
}

#[test]
fn a_3_ms_loop_delay_feeds_the_mass_until_its_motion_diverges() {
    let e = plant().run(spring().as_mut(), spring().as_mut()).unwrap();
    assert!(
        e.diverged_at_s.is_some() || e.added_j > e.spring_j,
        "the uncompensated loop stayed true: {e:?}"
    );
    // Without the delay the same plant is stable and the rig records the spring's own loop.
    let e = Plant {
        delay_s: 0.0,
        ..plant()
    }
    .run(spring().as_mut(), spring().as_mut())
    .unwrap();
    assert!(e.stable(), "{e:?}");
    assert!(e.added_share().abs() < 0.01, "{e:?}");
    assert!(e.spring_j > 10.0, "the spring dissipates: {e:?}");
}

#[test]
fn each_compensator_keeps_the_loop_stable_and_within_5_percent_of_the_spring() {
    for order in 1..=3 {
        let def = CompensationDef {
            ports: vec!["z.z_mm".into()],
            order,
            delay_s: 3e-3,
            max_lead: 5.0,
            adapt: None,
        };
        let mut model = Compensated::new(spring(), &def).unwrap();
        let e = plant().run(&mut model, spring().as_mut()).unwrap();
        assert!(e.stable(), "order {order}: {e:?}");
        assert!(
            e.added_share().abs() <= 0.05,
            "order {order}: the loop added {:.1} % of the spring's {:.1} J a cycle",
            100.0 * e.added_share(),
            e.spring_j
        );
    }
}

/// A compensated spring's record holds the measured and the predicted displacement, and
/// `verify` replays every bit of it.
#[test]
fn a_compensated_record_holds_both_inputs_and_verifies_bit_for_bit() {
    let s = Scratch::new("closed-loop-record");
    let text = std::fs::read_to_string(SPRING).unwrap()
        + "\n[compensation]\nports = [\"z.z_mm\"]\norder = 2\ndelay_ms = 3.0\nmax_lead = 5.0\n";
    common::record_case_on(&s, &text, "config/loadcases/K1.toml");
    let dir = s.p("rec/K1");
    let head = std::fs::read_to_string(dir.join("loop.csv")).unwrap();
    let head = head.lines().next().unwrap();
    assert!(
        head.contains("in:z.z_mm") && head.contains("out:predicted.z.z_mm"),
        "{head}"
    );
    let v = leafhil::replay::record::verify(&dir).unwrap();
    assert!(v.first_mismatch.is_none(), "{:?}", v.first_mismatch);
    assert!(v.cycles > 1000, "{}", v.cycles);
}

#[test]
fn a_bad_compensation_names_its_key_and_value() {
    let s = Scratch::new("closed-loop-bad");
    let base = std::fs::read_to_string(SPRING).unwrap();
    for (table, key, value) in [
        ("order = 4\ndelay_ms = 3.0", "compensation.order", "4"),
        ("delay_ms = 80.0", "compensation.delay_ms", "80"),
        (
            "delay_ms = 3.0\nmax_lead = -1.0",
            "compensation.max_lead",
            "-1",
        ),
        (
            "ports = [\"z.nope_mm\"]\ndelay_ms = 3.0",
            "compensation.ports",
            "z.nope_mm",
        ),
    ] {
        let p = s.p("bad.toml");
        std::fs::write(&p, format!("{base}\n[compensation]\n{table}\n")).unwrap();
        let e = match config::load(&p) {
            Ok(_) => panic!("{table}: taken"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains(key) && e.contains(value), "{table}: {e}");
        assert!(e.contains("bad.toml"), "{e}");
    }
}

/// A ramp is predicted exactly (a line through the last samples, a delay ahead); a jump is
/// held at the largest lead and says so.
#[test]
fn a_ramp_is_predicted_a_delay_ahead_and_a_jump_is_held_at_the_largest_lead() {
    let def = CompensationDef {
        ports: vec!["z.z_mm".into()],
        order: 1,
        delay_s: 3e-3,
        max_lead: 5.0,
        adapt: None,
    };
    let mut m = Compensated::new(spring(), &def).unwrap();
    let (zi, pi, li) = (
        m.input_index("z.z_mm").unwrap(),
        m.output_index("predicted.z.z_mm").unwrap(),
        m.output_index("predicted.limited").unwrap(),
    );
    let mut inp = m.default_inputs();
    let mut out = vec![0.0; m.outputs().len()];
    for k in 0..50 {
        inp[zi] = 0.1 * f64::from(k); // 0.1 mm a step
        assert!(m.step(&inp, &mut out).ok());
        if k >= 1 {
            let want = inp[zi] + 3.0 * 0.1;
            assert!(
                (out[pi] - want).abs() < 1e-12,
                "k {k}: {} for {want}",
                out[pi]
            );
            assert_eq!(out[li], 0.0);
        }
    }
    inp[zi] += 10.0; // a 10 mm jump: the line through it leads 30 mm, held at 5
    assert!(m.step(&inp, &mut out).ok());
    assert!((out[pi] - inp[zi] - 5.0).abs() < 1e-12, "{}", out[pi]);
    assert_eq!(out[li], 1.0);
}

/// The emulator's force frame echoes the alive counter of the command it answered
/// (`FORCE_ECHO = "@echo.RIG_CMD_A"`), and the rig times the round trip: on the in-process
/// bus, in virtual time, exactly one loop tick for every command after the first.
#[test]
fn the_rig_times_the_round_trip_from_command_to_the_force_that_answers_it() {
    let s = Scratch::new("closed-loop-round-trip");
    let (ok, out, err) = common::leafhil(&[
        "replay",
        "config/loadcases/K1.toml",
        "--record",
        &s.s("rec"),
        "--quiet",
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("K1: round trip command → force"), "{out}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s.p("rec/summary.json")).unwrap()).unwrap();
    let rt = &summary[0]["round_trip"];
    let ticks = summary[0]["ticks"].as_u64().unwrap();
    assert_eq!(rt["count"].as_u64(), Some(ticks - 1), "{rt}");
    assert_eq!(rt["unmatched"].as_u64(), Some(0), "{rt}");
    for q in ["p50_us", "p99_us", "max_us"] {
        assert_eq!(rt[q].as_f64(), Some(1000.0), "{q}: {rt}");
    }
}

/// `leafhil replay config/plant/light_mass.toml --config CONFIG --record REC --quiet`.
fn replay_plant(config: &str, rec: &str) -> (bool, String, String) {
    common::leafhil(&[
        "replay",
        "config/plant/light_mass.toml",
        "--config",
        config,
        "--record",
        rec,
        "--quiet",
    ])
}

/// `leafhil replay config/loadcases/K1.toml --config CONFIG --quiet`.
fn replay_k1_with(config: &str) -> (bool, String, String) {
    common::leafhil(&[
        "replay",
        "config/loadcases/K1.toml",
        "--config",
        config,
        "--quiet",
    ])
}

/// `closed_loop` of a replay's summary.json: (added share, stable, diverged).
fn closed_loop_of(summary: &std::path::Path) -> (f64, bool, bool) {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(summary).unwrap()).unwrap();
    let e = &v[0]["closed_loop"];
    let (added, spring) = (
        e["added_j"].as_f64().unwrap(),
        e["spring_j"].as_f64().unwrap(),
    );
    let peak = (
        e["peak_mm"][0].as_f64().unwrap(),
        e["peak_mm"][1].as_f64().unwrap(),
    );
    let diverged = !e["diverged_at_s"].is_null();
    assert!(diverged || spring > 10.0, "the spring dissipates: {e}");
    (
        added / spring,
        !e["diverged_at_s"].is_null() || peak.1 > 1.1 * peak.0,
        !e["diverged_at_s"].is_null(),
    )
}

/// The plant closes the loop through the whole stack on the in-process bus (`leafhil replay
/// config/plant/light_mass.toml`): its 2 ms actuator delay plus the loop's own cycle make the
/// uncompensated spring feed the mass; the HIL config's `[compensation]` over the 3 ms keeps
/// it within 5 % of the spring's own hysteresis, and the record still verifies bit for bit.
#[test]
fn the_plant_closes_the_loop_through_the_stack_and_the_hil_configs_compensation_holds_it() {
    let s = Scratch::new("closed-loop-plant");
    let (_, out, err) = replay_plant("config/hil.toml", &s.s("raw"));
    assert!(out.contains("light_mass: closed loop"), "{out}{err}");
    let (share, grew, _) = closed_loop_of(&s.p("raw/summary.json"));
    assert!(
        grew || share > 1.0,
        "uncompensated, the loop stayed true: {share} {out}"
    );

    let hil = common::hil_config_with(
        &s.p("cfg"),
        "hil.toml",
        "[compensation]\nports = [\"z.z_mm\"]\norder = 2\ndelay_ms = 3.0",
    );
    let (ok, out, err) = replay_plant(hil.to_str().unwrap(), &s.s("comp"));
    assert!(ok, "{out}{err}");
    assert!(
        out.contains("verified") && out.contains("motion stable"),
        "{out}"
    );
    let (share, grew, diverged) = closed_loop_of(&s.p("comp/summary.json"));
    assert!(!grew && !diverged, "{out}");
    assert!(
        share.abs() <= 0.05,
        "the loop added {:.1} %: {out}",
        100.0 * share
    );
    // The record carries the compensation it ran with: it verifies alone.
    let model = std::fs::read_to_string(s.p("comp/light_mass/model.toml")).unwrap();
    assert!(
        model.contains("[compensation]") && model.contains("delay_ms = 3.0"),
        "{model}"
    );
}

/// The HIL config's `[compensation]` is checked as the model will be built, its errors named
/// at the HIL file's key; a model config with its own table and a HIL config with one is
/// refused, not silently doubled.
#[test]
fn the_hil_configs_compensation_is_checked_at_its_own_key() {
    let s = Scratch::new("closed-loop-hil-comp");
    let hil = common::hil_config_with(&s.p("a"), "hil.toml", "[compensation]\ndelay_ms = 80.0");
    let (ok, _, err) = replay_k1_with(hil.to_str().unwrap());
    assert!(!ok);
    assert!(
        err.contains("hil.toml") && err.contains("compensation.delay_ms") && err.contains("80"),
        "{err}"
    );
    // Both places: the model config of the HIL config has a table of its own.
    let spring = s.p("b/spring.toml");
    std::fs::create_dir_all(s.p("b")).unwrap();
    std::fs::write(
        &spring,
        std::fs::read_to_string(SPRING).unwrap() + "\n[compensation]\ndelay_ms = 3.0\n",
    )
    .unwrap();
    let hil = common::hil_config_with(&s.p("b"), "hil.toml", "[compensation]\ndelay_ms = 3.0");
    let text = std::fs::read_to_string(&hil).unwrap();
    let root = std::env::current_dir().unwrap();
    let text = text.replace(
        &format!("model = {:?}", root.join("config/rig_spring.toml")),
        &format!("model = {spring:?}"),
    );
    std::fs::write(&hil, text).unwrap();
    let (ok, _, err) = replay_k1_with(hil.to_str().unwrap());
    assert!(!ok);
    assert!(
        err.contains("its own [compensation]") && err.contains("one place"),
        "{err}"
    );
}

/// A plant file's parameters are range-checked, each named by its key and value.
#[test]
fn a_bad_plant_names_its_key_and_value() {
    let s = Scratch::new("closed-loop-bad-plant");
    let base = std::fs::read_to_string("config/plant/light_mass.toml").unwrap();
    for (from, to, key) in [
        ("mass_kg = 100.0", "mass_kg = -5.0", "plant.mass_kg"),
        ("delay_ms = 2.0", "delay_ms = 4000.0", "plant.delay_ms"),
        (
            "duration_s = 4.0",
            "duration_s = 100000.0",
            "plant.duration_s",
        ),
        (
            "frequency_hz = 12.0",
            "frequency_hz = 0.0",
            "plant.frequency_hz",
        ),
    ] {
        let p = s.p("bad.toml");
        std::fs::write(&p, base.replace(from, to)).unwrap();
        let (ok, _, err) = common::leafhil(&["replay", p.to_str().unwrap(), "--quiet"]);
        assert!(!ok, "{to}: taken");
        let value = to.split(" = ").nth(1).unwrap().trim_end_matches(".0");
        assert!(
            err.contains("bad.toml") && err.contains(key) && err.contains(value),
            "{to}: {err}"
        );
    }
}

/// The adaptive compensator (`config/hil_closed_loop.toml`): it starts on a 1 ms fallback
/// (the loop's own cycle, not the plant's 3 ms), estimates the delay from the load cell's
/// reading within its window, and holds the loop within 5 % of the spring's own hysteresis;
/// the record holds every estimate and verifies bit for bit.
#[test]
fn the_adaptive_compensator_finds_the_loops_delay_from_the_load_cell() {
    let s = Scratch::new("closed-loop-adaptive");
    let (ok, out, err) = replay_plant("config/hil_closed_loop.toml", &s.s("rec"));
    assert!(ok, "{out}{err}");
    assert!(
        out.contains("verified") && out.contains("motion stable"),
        "{out}"
    );
    let (share, grew, _) = closed_loop_of(&s.p("rec/summary.json"));
    assert!(!grew, "{out}");
    assert!(
        share.abs() <= 0.05,
        "the loop added {:.1} %: {out}",
        100.0 * share
    );
    // (delay used, on the estimate) per cycle: the fallback first, then the estimate — the
    // plant's 2 ms and the loop's cycle.
    let rows = common::loop_columns(
        &s.p("rec/light_mass"),
        &["out:compensation.delay_ms", "out:compensation.adapted"],
    );
    assert_eq!(rows[10], [1.0, 0.0]);
    let first = rows
        .iter()
        .position(|r| r[1] == 1.0)
        .expect("the estimate was trusted");
    assert!(first < 500, "trusted only at cycle {first}");
    for r in &rows[first + 100..] {
        assert!(r[1] == 1.0 && (r[0] - 3.0).abs() < 0.1, "{r:?}");
    }
}

/// `[compensation.adapt]`'s keys are range-checked, each error naming its key and value.
#[test]
fn a_bad_adaptive_compensation_names_its_key_and_value() {
    let s = Scratch::new("closed-loop-bad-adapt");
    let base = std::fs::read_to_string("config/hil_closed_loop.toml")
        .unwrap()
        .replace(
            "\"rig_spring.toml\"",
            &format!("{:?}", std::fs::canonicalize(SPRING).unwrap()),
        )
        .replace(
            "\"../dbc/leafhil.dbc\"",
            &format!("{:?}", std::fs::canonicalize("dbc/leafhil.dbc").unwrap()),
        );
    for (from, to, key) in [
        (
            "window_s = 0.1",
            "window_s = 0.0",
            "compensation.adapt.window_s",
        ),
        (
            "cell_lag_ms = 1.0",
            "cell_lag_ms = 70.0",
            "compensation.adapt.cell_lag_ms",
        ),
        (
            "min_fit = 0.9",
            "min_fit = 1.5",
            "compensation.adapt.min_fit",
        ),
        (
            "max_delay_ms = 20.0",
            "max_delay_ms = 0.0",
            "compensation.adapt.max_delay_ms",
        ),
        ("hold_s = 1.0", "hold_s = -1.0", "compensation.adapt.hold_s"),
        (
            "measured = \"z.fz_n\"",
            "measured = \"z.nope\"",
            "compensation",
        ),
    ] {
        let p = s.p("hil.toml");
        assert!(base.contains(from), "{from}");
        std::fs::write(&p, base.replace(from, to)).unwrap();
        let (ok, _, err) = replay_k1_with(p.to_str().unwrap());
        assert!(!ok, "{to}: taken");
        let value = to
            .split(" = ")
            .nth(1)
            .unwrap()
            .trim_end_matches(".0")
            .trim_matches('"');
        assert!(
            err.contains("hil.toml") && err.contains(key) && err.contains(value),
            "{to}: {err}"
        );
    }
}
