//! K1–K8 end to end on the in-process bus (rig player → DBC frames → emulator loop → frames),
//! faster than real time through the mock clock, with assertions from the physics; records
//! that verify, traces that read back.

use std::path::{Path, PathBuf};

use leafhil::config;
use leafhil::replay::loadcase::LoadCase;
use leafhil::replay::record;
use leafhil::replay::session::{self, Case, CaseStats, RecordTo};
use leafhil::replay::trace::{CsvTrace, parse_candump};

/// 2026-12-14 22:03:26 UTC: records made in tests carry this wall-clock start.
const EPOCH_NS: u64 = 1_797_285_806_000_000_000;

fn rec(dir: &Path) -> RecordTo<'_> {
    RecordTo {
        dir,
        log_iface: "vcan0",
        epoch_ns: EPOCH_NS,
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("leafhil-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Runs a load case text; returns the stats and each tick's outputs by port name.
fn run_text(
    name: &str,
    text: &str,
    record: Option<&Path>,
    watch: &[&str],
) -> (CaseStats, Vec<Vec<f64>>) {
    let hil = config::hil::load(Path::new("config/hil.toml")).unwrap();
    let model_text = std::fs::read_to_string(&hil.model_path).unwrap();
    let model = config::parse(&hil.model_path, &model_text)
        .unwrap()
        .into_model();
    let mut lc = LoadCase::parse(Path::new(name), text, &model.input_defaults(), 1e-3).unwrap();
    let idx: Vec<usize> = watch
        .iter()
        .map(|w| model.output_index(w).unwrap())
        .collect();
    let mut seen = Vec::new();
    let ticks = lc.ticks();
    let s = session::run_sim(
        &hil,
        model,
        &model_text,
        Case {
            name,
            stim: &mut lc,
            ticks,
            record: record.map(rec),
        },
        |_, o| seen.push(idx.iter().map(|&i| o[i]).collect()),
    )
    .unwrap();
    (s, seen)
}

fn run_case(k: u32, record: Option<&Path>, watch: &[&str]) -> (CaseStats, Vec<Vec<f64>>) {
    let p = format!("config/loadcases/K{k}.toml");
    run_text(
        &format!("K{k}"),
        &std::fs::read_to_string(&p).unwrap(),
        record,
        watch,
    )
}

#[test]
fn every_load_case_runs_end_to_end_and_its_record_verifies() {
    let root = tmp("all");
    // The speed of a replay is measured in `cargo bench` (replay_sim), never asserted here.
    for k in 1..=8 {
        let dir = root.join(format!("K{k}"));
        let (s, _) = run_case(k, Some(&dir), &[]);
        assert_eq!(s.final_state, "RUN", "K{k}");
        assert_eq!((s.bad_frames, s.model_faults), (0, 0), "K{k}");
        assert!(
            s.rig_frames_in as f64 > 0.9 * s.ticks as f64,
            "K{k}: the rig heard the emulator"
        );
        assert_eq!(s.verified, Some(true), "K{k} verifies bit for bit");
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn k3_winds_the_spring_up_with_a_bounded_vertical_force_change() {
    let (s, seen) = run_case(3, None, &["z.fz_n", "windup.angle_mrad", "seat.my_nm"]);
    // 30 kN at a 520 mm lever: ~15.6 kN·m of wind-up moment.
    assert!(
        s.windup_max_mrad - s.windup_min_mrad > 30.0,
        "wound up: {:?}",
        (s.windup_min_mrad, s.windup_max_mrad)
    );
    // The vertical axis holds the design position; the load transfer through the eye offsets
    // and the shortening stays within 12 % of the design load (6 kN).
    for row in &seen {
        assert!((row[0] - 50_000.0).abs() <= 6_000.0, "Fz {}", row[0]);
    }
    // Braking (negative force) and drive torque (positive) wind up in opposite directions.
    let at = |t: f64| &seen[leafhil::num::saturating_usize(t * 1000.0)];
    assert!(
        at(2.5)[1].signum() != at(5.0)[1].signum(),
        "{} vs {}",
        at(2.5)[1],
        at(5.0)[1]
    );
    assert!(at(2.5)[2].abs() > 10_000.0);
}

#[test]
fn k8_moves_the_axle_laterally_with_symmetric_forces() {
    let (s, seen) = run_case(8, None, &["y.y_mm", "y.fy_n", "z.fz_n"]);
    let at = |t: f64| &seen[leafhil::num::saturating_usize(t * 1000.0)];
    let (plus, minus) = (at(1.5), at(4.5));
    assert!((plus[1] - 15_000.0).abs() < 1.0 && (minus[1] + 15_000.0).abs() < 1.0);
    assert!(plus[0] > 0.5, "moves laterally: {} mm", plus[0]);
    assert!(
        ((plus[0] + minus[0]) / plus[0]).abs() < 0.02,
        "symmetric: {} vs {}",
        plus[0],
        minus[0]
    );
    assert!(
        s.fz_max_n - s.fz_min_n < 500.0,
        "no vertical load from lateral force alone"
    );
}

#[test]
fn k1_with_friction_closes_a_loop_whose_area_grows_with_amplitude() {
    let text = std::fs::read_to_string("config/loadcases/K1.toml").unwrap();
    let mut per_cycle = Vec::new();
    for amp in ["20.0", "40.0"] {
        let t = text.replace("amplitude = 40.0", &format!("amplitude = {amp}"));
        let (_, seen) = run_text("K1", &t, None, &["z.fz_n", "z.z_mm"]);
        // Cycles 3 and 4 (t = 2.5…3.5 s and 3.5…4.5 s) coincide: the loop is closed. Within
        // the rig solve's force tolerance (0.2 N), not to the bit: its start point carries a
        // Jacobian remembered from wherever Newton last refreshed it, which need not repeat
        // with the load cycle.
        for i in 0..1000 {
            let (a, b) = (&seen[2500 + i], &seen[3500 + i]);
            assert!((a[0] - b[0]).abs() < 0.2, "tick {i}: {} vs {}", a[0], b[0]);
        }
        let area: f64 = seen[2500..=3500]
            .windows(2)
            .map(|w| 0.5 * (w[0][0] + w[1][0]) * (w[1][1] - w[0][1]) * 1e-3)
            .sum();
        per_cycle.push(area.abs());
    }
    assert!(per_cycle[1] > 1.5 * per_cycle[0], "{per_cycle:?}");
    // The Coulomb band of 2.5 kN bounds it: 4·C·a.
    assert!(per_cycle[1] < 4.0 * 2500.0 * 0.040, "{per_cycle:?}");
}

#[test]
fn recorded_traces_read_back_identically() {
    let dir = tmp("traces");
    let (orig, _) = run_case(2, Some(&dir), &[]);
    // The candump log parses back to the same text.
    let log = std::fs::read_to_string(dir.join("bus.log")).unwrap();
    let (lines, _) = parse_candump(&dir.join("bus.log"), &log, |_, _| true).unwrap();
    assert!(
        log.starts_with("(1797285806.00"),
        "bus.log carries the wall-clock epoch: {}",
        &log[..40]
    );
    let again: String = lines
        .iter()
        .map(|l| {
            let us = leafhil::num::saturating_u64((l.t_s * 1e6).round());
            format!(
                "({}.{:06}) vcan0 {}\n",
                us / 1_000_000,
                us % 1_000_000,
                leafhil::can::frame::candump_text(&l.frame)
            )
        })
        .collect();
    assert_eq!(again, log);
    assert!(
        lines.len() as u64 > orig.ticks,
        "both directions are in the log"
    );
    // The commands CSV replays to the very same loop inputs, bit for bit.
    let hil = config::hil::load(Path::new("config/hil.toml")).unwrap();
    let model_text = std::fs::read_to_string(&hil.model_path).unwrap();
    let model = config::parse(&hil.model_path, &model_text)
        .unwrap()
        .into_model();
    let ports: Vec<(&str, &str)> = model
        .inputs()
        .iter()
        .map(|p| (p.name.as_str(), p.unit))
        .collect();
    let mut tr = CsvTrace::load(&dir.join("commands.csv"), &ports, 1e-3).unwrap();
    drop(ports);
    let ticks = tr.ticks();
    assert_eq!(ticks, orig.ticks);
    let dir2 = tmp("traces2");
    let s = session::run_sim(
        &hil,
        model,
        &model_text,
        Case {
            name: "again",
            stim: &mut tr,
            ticks,
            record: Some(rec(&dir2)),
        },
        |_, _| {},
    )
    .unwrap();
    assert_eq!(s.verified, Some(true));
    let inputs = |d: &Path| -> Vec<String> {
        let n_in = 18;
        std::fs::read_to_string(d.join("loop.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                l.split(',')
                    .skip(2)
                    .take(n_in)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect()
    };
    assert_eq!(inputs(&dir), inputs(&dir2));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&dir2);
}

#[test]
fn verify_names_the_first_differing_cycle_and_signal() {
    let dir = tmp("tamper");
    run_case(1, Some(&dir), &[]);
    let p = dir.join("loop.csv");
    let text = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = header.iter().position(|h| *h == "out:z.fz_n").unwrap();
    let mut f: Vec<String> = lines[1234].split(',').map(String::from).collect();
    let v: f64 = f[col].parse().unwrap();
    f[col] = format!("{:?}", f64::from_bits(v.to_bits() + 1));
    lines[1234] = f.join(",");
    let tampered = lines.join("\n") + "\n";
    std::fs::write(&p, &tampered).unwrap();
    let e = record::verify(&dir).unwrap_err().to_string();
    assert!(
        e.contains("SHA-256 differs"),
        "the digest catches it first: {e}"
    );
    // Re-signed (a consistent record of a different run), the recomputation names it.
    let meta_p = dir.join("meta.json");
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta_p).unwrap()).unwrap();
    use sha2::Digest;
    meta["sha256"] = sha2::Sha256::digest(tampered.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<String>()
        .into();
    std::fs::write(&meta_p, meta.to_string()).unwrap();
    let r = record::verify(&dir).unwrap();
    let m = r.first_mismatch.expect("a one-ULP change is found");
    assert_eq!((m.cycle, m.output.as_str()), (1233, "z.fz_n"));
    assert_eq!(r.cycles, 1233);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_traces_name_file_and_line() {
    let ports = [("z.z_mm", "mm"), ("brake.fx_n", "N")];
    let p = Path::new("t.csv");
    let err = |text: &str| {
        CsvTrace::parse(p, text, &ports, 1e-3)
            .err()
            .expect("rejected")
            .to_string()
    };
    let e = err("time [s],z.z_mm [mm],w.q [N]\n0,0,0\n");
    assert!(
        e.starts_with("t.csv:1:") && e.contains("unknown column `w.q`"),
        "{e}"
    );
    let e = err("time [s],z.z_mm\n0,0\n");
    assert!(e.starts_with("t.csv:1:") && e.contains("no unit"), "{e}");
    let e = err("time [s],z.z_mm [mm]\n0,0\n0.002,1\n0.001,2\n");
    assert!(e.starts_with("t.csv:4:") && e.contains("backwards"), "{e}");
    let e = err("time [s],z.z_mm [mm],brake.fx_n [N]\n0,0,0\n0.001,1\n");
    assert!(e.starts_with("t.csv:3:") && e.contains("truncated"), "{e}");
    let e = err("time [s],z.z_mm [N]\n0,0\n");
    assert!(e.contains("`N`"), "{e}");
    let db = leafhil::can::dbc::Database::load(Path::new("dbc/leafhil.dbc")).unwrap();
    let log = "(0.000000) vcan0 100#0000000000000000\n(0.001000) vcan0 7AB#01\n";
    let e = parse_candump(Path::new("t.log"), log, |id, ext| {
        db.by_id(id, ext).is_some()
    })
    .unwrap_err()
    .to_string();
    assert!(
        e.starts_with("t.log:2:") && e.contains("7AB") && e.contains("not in the DBC"),
        "{e}"
    );
    let e = parse_candump(Path::new("t.log"), "(0.000000) vcan0\n", |_, _| true)
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("t.log:1:") && e.contains("truncated"), "{e}");
}

#[test]
fn load_case_errors_name_the_key() {
    let names = [("z.mode", 0.0), ("z.z_mm", 0.0)];
    let e = LoadCase::parse(
        Path::new("k.toml"),
        "name = \"X\"\n[[channel]]\nport = \"q.q_mm\"\nsegments = [{ kind = \"hold\", duration_s = 1.0 }]\n",
        &names,
        1e-3,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("k.toml") && e.contains("q.q_mm") && e.contains("channel[0].port"),
        "{e}"
    );
    let e = LoadCase::parse(
        Path::new("k.toml"),
        "name = \"X\"\n[[channel]]\nport = \"z.z_mm\"\nsegments = [{ kind = \"hold\", duration_s = -1.0 }]\n",
        &names,
        1e-3,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("duration_s") && e.contains("-1"), "{e}");
}

#[test]
fn vector_asc_and_candump_traces_replay_alike() {
    use leafhil::replay::trace::{CandumpTrace, parse_asc};
    let dir = tmp("asc");
    run_case(5, Some(&dir), &[]);
    let log = std::fs::read_to_string(dir.join("bus.log")).unwrap();
    let (lines, _) = parse_candump(&dir.join("bus.log"), &log, |_, _| true).unwrap();
    // The same session as Vector ASC, with the header and trigger block around it.
    let mut asc = String::from(
        "date Mon Dec 14 02:00:00 pm 2026\nbase hex  timestamps absolute\nBegin Triggerblock\n",
    );
    for l in &lines {
        let d: Vec<String> = l.frame.data().iter().map(|b| format!("{b:02X}")).collect();
        asc.push_str(&format!(
            "{:>11.6} 1  {:X}             Rx   d {} {}\n",
            l.t_s,
            l.frame.raw_id(),
            d.len(),
            d.join(" ")
        ));
    }
    asc.push_str("End TriggerBlock\n");
    std::fs::write(dir.join("bus.asc"), &asc).unwrap();
    let (parsed, _) = parse_asc(&dir.join("bus.asc"), &asc, |_, _| true).unwrap();
    assert_eq!(parsed.len(), lines.len());
    assert!(
        parsed
            .iter()
            .zip(&lines)
            .all(|(a, b)| a.frame == b.frame && (a.t_s - b.t_s).abs() < 1e-6)
    );
    let hil = config::hil::load(Path::new("config/hil.toml")).unwrap();
    let text = std::fs::read_to_string(&hil.model_path).unwrap();
    let mut inputs = Vec::new();
    for f in ["bus.log", "bus.asc"] {
        let model = config::parse(&hil.model_path, &text).unwrap().into_model();
        let map = hil.emulator_map(model.as_ref(), model.step_ns()).unwrap();
        let mut tr = CandumpTrace::load(&dir.join(f), map, 1e-3).unwrap();
        let ticks = tr.ticks();
        let out = tmp(&format!("asc-{f}"));
        let s = session::run_sim(
            &hil,
            model,
            &text,
            Case {
                name: f,
                stim: &mut tr,
                ticks,
                record: Some(rec(&out)),
            },
            |_, _| {},
        )
        .unwrap();
        assert_eq!(s.verified, Some(true));
        assert_eq!(tr.rejected, 0, "{f}: every recorded rig frame passes E2E");
        inputs.push(std::fs::read_to_string(out.join("loop.csv")).unwrap());
        let _ = std::fs::remove_dir_all(&out);
    }
    assert_eq!(inputs[0], inputs[1]);
    let e = parse_asc(
        Path::new("t.asc"),
        "   0.001000 1  7AB Rx d 1 01\n",
        |id, _| id != 0x7AB,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.starts_with("t.asc:1:") && e.contains("not in the DBC"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
