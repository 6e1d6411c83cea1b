//! No input panics, hangs or passes silently: each finding of the garbage-input review as a
//! test — a clear error naming file, line, key and value, or a bounded, interruptible run,
//! or a non-zero exit that says why.

use crate::common;

use std::path::{Path, PathBuf};

use leafhil::config;
use leafhil::replay::loadcase::LoadCase;
use leafhil::replay::session::{self, Case, CaseStats};
use leafhil::replay::trace::CsvTrace;

const SPRING: &str = include_str!("../../config/rig_spring.toml");

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("leafhil-guard-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn spring_err(text: &str) -> String {
    match config::parse(Path::new("s.toml"), text) {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn numbers_that_size_memory_or_time_are_bounded() {
    for (bad, key) in [
        ("sweep_points = 9223372036854775807", "bench.sweep_points"),
        ("sweep_points = 1000000000", "bench.sweep_points"),
        ("sweep_points = 1", "bench.sweep_points"),
        ("frequency_hz = 1e-300", "bench.frequency_hz"),
        ("frequency_hz = 1e9", "bench.frequency_hz"),
        ("travel_mm = 1e12", "bench.travel_mm"),
        ("amplitude_mm = -3", "bench.amplitude_mm"),
    ] {
        let key_name = bad.split(' ').next().unwrap();
        let text: String = SPRING
            .lines()
            .filter(|l| !l.starts_with(&format!("{key_name} ")))
            .map(|l| {
                if l.starts_with("[bench]") {
                    format!("{l}\n{bad}\n")
                } else {
                    format!("{l}\n")
                }
            })
            .collect();
        let e = spring_err(&text);
        let line = text.lines().position(|l| l == bad).unwrap() + 1;
        assert!(
            e.contains(&format!("s.toml:{line}: key `{key}`")),
            "{bad}: {e}"
        );
    }
}

#[test]
fn configs_a_spring_cannot_have_are_refused() {
    let e = spring_err(&SPRING.replace("youngs_modulus_mpa = 206000", "youngs_modulus_mpa = 1e30"));
    assert!(
        e.contains("spring.youngs_modulus_mpa") && e.contains("must be within 1000…1000000"),
        "{e}"
    );
    // Inside every range, a spring whose rates are not a spring's is refused by the bench.
    let e = spring_err(&SPRING.replace("design_load_n = 50000", "design_load_n = 1e30"));
    assert!(e.contains("vertical bench rate comes out 0"), "{e}");
}

#[test]
fn load_cases_with_nothing_or_absurd_values_are_refused() {
    let ports = [("z.mode", 0.0), ("z.z_mm", 0.0)];
    let parse = |t: &str| match LoadCase::parse(Path::new("k.toml"), t, &ports, 1e-3) {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    let e = parse("name = \"X\"\n[[channel]]\nport = \"z.z_mm\"\nsegments = []\n");
    assert!(
        e.contains("k.toml:4:")
            && e.contains("channel[0].segments")
            && e.contains("at least one segment"),
        "{e}"
    );
    for (seg, want) in [
        (
            "{ kind = \"hold\", duration_s = 1.0, value = 1e300 }",
            "within ±1e9",
        ),
        (
            "{ kind = \"sine\", duration_s = 1.0, amplitude = 1e300, frequency_hz = 1.0 }",
            "within ±1e9",
        ),
        (
            "{ kind = \"sine\", duration_s = 1.0, amplitude = 1.0, frequency_hz = 600.0 }",
            "half the step rate",
        ),
        (
            "{ kind = \"hold\", duration_s = 1e9, value = 0.0 }",
            "at most 86400 s",
        ),
    ] {
        let e = parse(&format!(
            "name = \"X\"\n[[channel]]\nport = \"z.z_mm\"\nsegments = [\n  {seg},\n]\n"
        ));
        assert!(e.contains(want) && e.contains("k.toml:"), "{seg}: {e}");
    }
}

#[test]
fn traces_that_would_replay_nothing_or_forever_are_refused() {
    let ports = [("z.z_mm", "mm")];
    let e = CsvTrace::parse(
        Path::new("t.csv"),
        "time [s],z.z_mm [mm]\n0,0\n1e300,1\n",
        &ports,
        1e-3,
    )
    .err()
    .expect("refused")
    .to_string();
    assert!(
        e.starts_with("t.csv:3:") && e.contains("at most 86400 s"),
        "{e}"
    );
    let e = leafhil::replay::trace::parse_candump(
        Path::new("t.log"),
        "(0.000000) can0 100#00\n(9999999.000000) can0 100#00\n",
        |_, _| true,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("at most 86400 s"), "{e}");
}

#[test]
fn run_refuses_durations_that_are_not_times() {
    for d in ["nan", "-5", "0", "inf"] {
        let arg = format!("--duration={d}");
        let (ok, _, err) = common::leafhil(&["run", "--iface", "sim", "--no-rt", "--quiet", &arg]);
        assert!(
            !ok && err.to_lowercase().contains(&format!("--duration {d}")),
            "{d}: {err}"
        );
    }
}

#[test]
fn a_long_sim_replay_stops_at_the_next_tick_when_asked() {
    let (hil, model, text, mut lc) = common::model_and_case("config/hil.toml", "K1");
    let stop = std::sync::atomic::AtomicBool::new(false);
    let dir = tmp("stop");
    let s = session::run_sim_until(
        &hil,
        model,
        &text,
        Case {
            name: "K1",
            stim: &mut lc,
            ticks: 100_000_000, // a day and more of virtual time
            record: Some(session::RecordTo::new(&dir)),
        },
        &stop,
        |k, _| {
            if k == 1500 {
                stop.store(true, std::sync::atomic::Ordering::Relaxed);
            }
        },
    )
    .unwrap();
    assert!(s.stopped);
    assert_eq!(
        s.verified,
        Some(true),
        "the cycles it ran are on record, whole"
    );
    assert!(s.failure().unwrap().contains("stopped before its end"));
}

#[test]
fn a_replay_whose_emulator_ends_out_of_run_exits_non_zero_and_says_why() {
    let dir = tmp("fault");
    let root = std::env::current_dir().unwrap();
    // RIG_CMD_B comes every 100 ms but times out after 50: the emulator cannot stay in RUN.
    let hil = std::fs::read_to_string("config/hil.toml")
        .unwrap()
        .replace(
            "model = \"rig_spring.toml\"",
            &format!(
                "model = \"{}\"",
                root.join("config/rig_spring.toml").display()
            ),
        )
        .replace(
            "dbc = \"../dbc/leafhil.dbc\"",
            &format!("dbc = \"{}\"", root.join("dbc/leafhil.dbc").display()),
        )
        .replace("timeout_ms = 250", "timeout_ms = 50");
    std::fs::write(dir.join("hil.toml"), hil).unwrap();
    let (ok, out, err) = common::leafhil(&[
        "replay",
        "config/loadcases/K8.toml",
        "--quiet",
        "--config",
        dir.join("hil.toml").to_str().unwrap(),
    ]);
    assert!(!ok, "{out}");
    assert!(err.contains("K8: final state"), "{err}");
    let s = CaseStats {
        name: "X".into(),
        final_state: "RUN".into(),
        model_faults: 3,
        ..CaseStats::default()
    };
    assert_eq!(s.failure().as_deref(), Some("X: 3 model faults"));
}

#[test]
fn a_report_of_a_record_without_rows_is_an_error_not_a_hang() {
    let dir = tmp("report");
    let rec = dir.join("K1");
    std::fs::create_dir_all(&rec).unwrap();
    std::fs::write(rec.join("loop.csv"), "cycle,in:z.z_mm,out:z.fz_n\n").unwrap();
    let out = dir.join("out");
    let (ok, _, e) = common::leafhil(&[
        "report",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok, "refused with a failing exit status: {e}");
    assert!(e.contains("no cycles") && e.contains("loop.csv"), "{e}");
}

#[test]
fn non_finite_outputs_never_go_out_as_numbers() {
    use leafhil::can::dbc::{ByteOrder, Signal, ValueType};
    let mut s = Signal::new("f", 0, 16, ByteOrder::Intel, ValueType::Signed);
    s.factor = 5.0;
    s.min = -160_000.0;
    s.max = 160_000.0;
    let mut d = [0u8; 8];
    assert!(s.encode(&mut d, f64::NAN));
    assert_eq!(
        s.raw_value(&d),
        i16::MAX as i64,
        "the largest raw value, not 0"
    );
    assert!(s.encode(&mut d, f64::NEG_INFINITY));
    assert_eq!(s.decode(&d).0, -160_000.0);
    let u = Signal::new("u", 0, 8, ByteOrder::Intel, ValueType::Unsigned);
    assert!(u.encode(&mut d, f64::NAN));
    assert_eq!(d[0], 0xFF, "all ones: not available");
    let f = Signal::new("g", 0, 32, ByteOrder::Intel, ValueType::Float32);
    assert!(f.encode(&mut d, f64::NAN));
    assert!(f32::from_le_bytes([d[0], d[1], d[2], d[3]]).is_nan());
    // The loop flags it in EMU_STATE.OUTPUT_INVALID.
    let db = leafhil::can::dbc::Database::load(Path::new("dbc/leafhil.dbc")).unwrap();
    let st = db.message("EMU_STATE").unwrap();
    assert!(st.signal("OUTPUT_INVALID").is_some());
    let h = config::hil::load(Path::new("config/hil.toml")).unwrap();
    let tx = h.spec.tx.iter().find(|t| t.message == "EMU_STATE").unwrap();
    assert_eq!(tx.bind["OUTPUT_INVALID"], "@output_invalid");
}
