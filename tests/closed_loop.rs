//! The spring the rig feels: the shipped rig spring on a light mass in a closed loop whose
//! delay turns part of its stiffness into negative damping (`leafhil_model::closed_loop`),
//! and the polynomial extrapolation that compensates it (`[compensation]`,
//! `leafhil_model::compensate`) — stable and true to the spring's own hysteresis energy, and
//! replayed bit for bit from its record.

mod common;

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
