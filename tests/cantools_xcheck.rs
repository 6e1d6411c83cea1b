//! leafhil against other people's implementations: its packing against cantools both ways
//! (random values, both byte orders, signed, IEEE float, multiplexed, 29-bit IDs) on the
//! shipped DBC, a rig's own cp1252 DBC and the vendored third-party corpus; its E2E CRC
//! against a bitwise CRC-8/SAE-J1850 in Python; its records and exported logs read by
//! python-can's own readers. Needs `pip install cantools python-can`; runs with
//! `--features cantools` (as `.ci/run` does) and fails — never skips — if they are missing.
#![cfg(feature = "cantools")]

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use leafhil::can::dbc::{Database, Message, Mux, Signal, ValueType};
use leafhil::can::e2e::DataId;
use leafhil::config;
use leafhil::replay::export::Format;
use leafhil::replay::record::Side;
use leafhil::replay::session::{self, Case, RecordTo};
use leafhil::replay::trace::parse_candump;
use proptest::test_runner::{RngAlgorithm, TestRng};
use rand_core::RngCore;

fn unit(rng: &mut TestRng) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// A random physical value the signal can carry exactly (integers on the raw grid, floats
/// already rounded to the signal's precision).
fn random_value(s: &Signal, rng: &mut TestRng) -> f64 {
    match s.value_type {
        ValueType::Float32 | ValueType::Float64 => {
            let (lo, hi) = if s.min < s.max {
                (s.min, s.max)
            } else {
                (-1000.0, 1000.0)
            };
            let raw = (lo + (hi - lo) * unit(rng) - s.offset) / s.factor;
            let raw = if s.value_type == ValueType::Float32 {
                #[expect(clippy::cast_possible_truncation, reason = "a float32 signal's value")]
                let single = raw as f32;
                f64::from(single)
            } else {
                raw
            };
            (raw * s.factor + s.offset).clamp(lo.min(hi), hi.max(lo))
        }
        _ => {
            let (rlo, rhi) = s.raw_range();
            // Stay where an f64 holds every raw integer exactly.
            let (rlo, rhi) = (rlo.max(-(1 << 52)), rhi.min(1 << 52));
            let (mut lo, mut hi) = (rlo, rhi);
            if s.min < s.max {
                // Saturating float-to-int, as Rust's `as` is: clamped to ±2⁵² below.
                #[expect(clippy::cast_possible_truncation, reason = "saturating, clamped after")]
                let (a, b) = (
                    ((s.min - s.offset) / s.factor).ceil() as i128,
                    ((s.max - s.offset) / s.factor).floor() as i128,
                );
                let (a, b) = (a.min(b), a.max(b));
                lo = lo.max(a);
                hi = hi.min(b);
            }
            if lo > hi {
                return s.offset;
            }
            let span = u128::try_from(hi - lo).unwrap() + 1;
            let raw = lo + i128::try_from(u128::from(rng.next_u64()) % span).unwrap();
            raw as f64 * s.factor + s.offset
        }
    }
}

/// JSON lines of random frames of every clean message, as leafhil encodes them.
fn encode_all(db: &Database, rng: &mut TestRng, per_message: usize) -> (String, usize) {
    let mut lines = String::new();
    let mut written = 0;
    for m in db.messages.iter().filter(|m| m.defects.is_empty()) {
        let muxes: Vec<u64> = m.signals.iter().filter_map(Signal::tx_mux_value).collect();
        for _ in 0..per_message {
            let mut data = vec![0u8; m.dlc as usize];
            let sel = (!muxes.is_empty()).then(|| muxes[(rng.next_u32() as usize) % muxes.len()]);
            let mut values = serde_json::Map::new();
            for s in &m.signals {
                let v = match s.mux {
                    Mux::Multiplexor => sel.unwrap_or(0) as f64,
                    Mux::Multiplexed(_) if s.tx_mux_value() != sel => continue,
                    _ => random_value(s, rng),
                };
                assert!(
                    !s.encode(&mut data, v),
                    "{}: {}.{} = {v} in range",
                    db.file.display(),
                    m.name,
                    s.name
                );
                values.insert(s.name.clone(), serde_json::json!(v));
                written += 1;
            }
            let hex: String = data.iter().map(|b| format!("{b:02x}")).collect();
            lines.push_str(
                &serde_json::json!({"message": m.name, "data": hex, "values": values}).to_string(),
            );
            lines.push('\n');
        }
    }
    (lines, written)
}

fn python(args: &[&str], stdin: &str) -> (String, String) {
    let mut child = Command::new("python3")
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3");
    let mut pipe = child.stdin.take().unwrap();
    let input = stdin.to_string();
    // Fed from a thread: a script that fails early closes the pipe, and its stderr says why.
    let feeder = std::thread::spawn(move || {
        let _ = pipe.write_all(input.as_bytes());
    });
    let out = child.wait_with_output().unwrap();
    let _ = feeder.join();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(
        out.status.success(),
        "{args:?} disagreed or is missing: {err}"
    );
    (String::from_utf8_lossy(&out.stdout).to_string(), err)
}

fn hex_bytes(hex: &str) -> Vec<u8> {
    (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
        .collect()
}

/// Both ways through cantools for one DBC; returns (leafhil → cantools, cantools → leafhil).
fn both_ways(path: &Path, per_message: usize) -> (usize, usize) {
    let db = Database::load(path).unwrap();
    let mut rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let (lines, written) = encode_all(&db, &mut rng, per_message);
    let p = path.to_string_lossy().to_string();
    let n = per_message.to_string();
    let (out, err) = python(&["tools/cantools_xcheck.py", &p, &n], &lines);
    assert!(err.contains(&format!("{written} leafhil values")), "{err}");
    // The referee drops exactly the messages whose ID leafhil refuses.
    let mut bad_ids: Vec<String> = db
        .defects()
        .filter(|(_, d)| d.text.starts_with("ID "))
        .map(|(m, _)| format!("'{}'", m.name))
        .collect();
    bad_ids.sort();
    bad_ids.dedup();
    assert!(
        err.contains(&format!("frames: [{}]", bad_ids.join(", "))),
        "{p}: leafhil refuses the IDs of {bad_ids:?}; {err}"
    );
    let mut decoded = 0;
    for line in out.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let Some(m) = db.message(v["message"].as_str().unwrap()) else {
            continue;
        };
        if !m.defects.is_empty() {
            continue; // leafhil refuses this message by name; nothing to compare
        }
        let data = hex_bytes(v["data"].as_str().unwrap());
        for (name, want) in v["values"].as_object().unwrap() {
            let (_, s) = m.signal(name).unwrap();
            if s.mux == Mux::Multiplexor {
                assert_eq!(s.get_raw(&data) as f64, want.as_f64().unwrap());
                continue;
            }
            assert!(m.present(s, &data), "{}: {}.{name} present", p, m.name);
            let (got, _) = s.decode(&data);
            let want = want.as_f64().unwrap();
            let tol = if s.is_float() {
                1e-6 * want.abs() + 1e-9
            } else {
                s.factor.abs() / 2.0 + 1e-9 + 1e-12 * want.abs()
            };
            assert!(
                (got - want).abs() <= tol,
                "{p}: {}.{name}: cantools {want}, leafhil {got} from {}",
                m.name,
                v["data"]
            );
            decoded += 1;
        }
    }
    (written, decoded)
}

#[test]
fn cantools_agrees_both_ways_on_the_shipped_dbc() {
    let (w, d) = both_ways(Path::new("dbc/leafhil.dbc"), 200);
    assert!(w > 1000 && d > 1000, "{w} / {d}");
    // The truck's CAN FD frames (20 and 16 bytes) too.
    let (w, d) = both_ways(Path::new("dbc/leafhil_truck.dbc"), 200);
    assert!(w > 1000 && d > 1000, "{w} / {d}");
}

#[test]
fn cantools_agrees_both_ways_on_a_rigs_own_dbc_and_the_corpus() {
    let mut files: Vec<PathBuf> = vec!["tests/fixtures/rig/rig_foreign.dbc".into()];
    for dir in ["tests/fixtures/dbc/cantools", "tests/fixtures/dbc/opendbc"] {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "dbc") {
                files.push(p);
            }
        }
    }
    files.sort();
    let mut total = (0, 0);
    for f in &files {
        let (w, d) = both_ways(f, 20);
        total.0 += w;
        total.1 += d;
    }
    eprintln!(
        "{} DBCs: {} values leafhil → cantools, {} cantools → leafhil",
        files.len(),
        total.0,
        total.1
    );
    assert!(total.0 > 10_000 && total.1 > 10_000, "{total:?}");
}

/// Frames the rig player sends under a HIL config — and the emulator's own E2E-protected
/// frames — with each E2E message's CRC recomputed by the Python reference (data ID bytes,
/// then the payload without the CRC's bytes).
fn e2e_against_reference(hil_path: &str) {
    let hil = config::hil::load(Path::new(hil_path)).unwrap();
    let model = config::load(&hil.model_path).unwrap().into_model();
    let mut rig = hil.rig_map(model.as_ref(), model.step_ns()).unwrap();
    let mut emu = hil.emulator_map(model.as_ref(), model.step_ns()).unwrap();
    let mut rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut cmd = model.default_inputs();
    let mut out = vec![0.0; model.outputs().len()];
    let mut lines = String::new();
    let mut frames = 0;
    for cycle in 0..300u64 {
        for (i, p) in model.inputs().iter().enumerate() {
            if p.name.ends_with(".mode") {
                cmd[i] = (rng.next_u32() % 2) as f64;
            } else {
                cmd[i] = 100.0 * (unit(&mut rng) - 0.5);
            }
        }
        for v in out.iter_mut() {
            *v = 100.0 * (unit(&mut rng) - 0.5);
        }
        let mut sent = Vec::new();
        rig.encode_due(cycle, &cmd, &[], |f| sent.push(*f));
        emu.encode_due(cycle, &out, &[0.0; 64], |f| sent.push(*f));
        for f in sent {
            let (_, m): (usize, &Message) = rig.db.by_id(f.raw_id(), f.is_extended()).unwrap();
            let crc = hil
                .spec
                .rx
                .iter()
                .find(|r| r.message == m.name)
                .map(|r| &r.crc)
                .or_else(|| {
                    hil.spec
                        .tx
                        .iter()
                        .find(|t| t.message == m.name)
                        .map(|t| &t.crc)
                })
                .unwrap();
            let data = f.data();
            let mut values = serde_json::Map::new();
            for s in &m.signals {
                if m.present(s, data) && s.mux != Mux::Multiplexor {
                    values.insert(s.name.clone(), serde_json::json!(s.decode(data).0));
                }
            }
            let mut rec = serde_json::json!({
                "message": m.name,
                "data": data.iter().map(|b| format!("{b:02x}")).collect::<String>(),
                "values": values,
            });
            if let Some(c) = crc {
                let (_, cs) = m.signal(c).unwrap();
                rec["crc"] = serde_json::json!({
                    "signal": c,
                    "byte": cs.start_bit / 8,
                    "data_id": DataId::of_frame(f.raw_id(), f.is_extended())
                        .bytes()
                        .iter()
                        .map(|b| format!("{b:02x}"))
                        .collect::<String>(),
                });
                frames += 1;
            }
            lines.push_str(&rec.to_string());
            lines.push('\n');
        }
    }
    let dbc = hil.dbc_path.to_string_lossy().to_string();
    let (_, err) = python(&["tools/cantools_xcheck.py", &dbc, "1"], &lines);
    assert!(err.contains(&format!("{frames} CRCs recomputed")), "{err}");
    assert!(frames >= 300, "{frames}");
}

#[test]
fn e2e_crc_matches_an_independent_implementation() {
    // 11-bit IDs (data ID two bytes) and 29-bit IDs (four bytes, bit 31 set); CRC-8, and
    // CRC-16 on the foreign rig's RigCmdSlow.
    e2e_against_reference("config/hil.toml");
    e2e_against_reference("tests/fixtures/rig/hil_foreign.toml");
    // The truck: CRC-16 in 20-byte CAN FD frames, the rig's and the emulator's.
    e2e_against_reference("config/hil_truck.toml");
}

#[test]
fn python_can_reads_records_and_exported_logs() {
    let (hil, model, text, mut lc) =
        common::model_and_case("tests/fixtures/rig/hil_foreign.toml", "K8");
    let dir = std::env::temp_dir().join(format!("leafhil-pycan-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let ticks = 500;
    let s = session::run_sim(
        &hil,
        model,
        &text,
        Case {
            name: "K8",
            stim: &mut lc,
            ticks,
            record: Some(RecordTo {
                dir: &dir,
                log_iface: "can1",
                epoch_ns: 1_797_285_806_000_000_000,
            }),
        },
        |_, _| {},
    )
    .unwrap();
    assert_eq!(s.verified, Some(true));
    let log_path = dir.join("bus.log");
    let log = std::fs::read_to_string(&log_path).unwrap();
    let (ours, _) = parse_candump(&log_path, &log, |_, _| true).unwrap();
    let (asc, n) = common::export_text(&dir, Side::Rig, Some("vcan0"), Format::Asc);
    std::fs::write(dir.join("rig.asc"), asc).unwrap();
    let rig: Vec<_> = ours
        .iter()
        .filter(|l| l.frame.is_extended() && l.frame.raw_id() >> 8 == 0x18FF10)
        .collect();
    assert_eq!(n, rig.len());
    for (file, want) in [
        ("bus.log", ours.iter().collect::<Vec<_>>()),
        ("rig.asc", rig),
    ] {
        let p = dir.join(file).to_string_lossy().to_string();
        let (out, err) = python(&["tools/pycan_xcheck.py", &p], "");
        let got: Vec<serde_json::Value> = out
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(got.len(), want.len(), "{file}: {err}");
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(g["id"].as_u64(), Some(w.frame.raw_id() as u64), "{file}");
            assert_eq!(g["ext"].as_bool(), Some(w.frame.is_extended()), "{file}");
            assert_eq!(hex_bytes(g["data"].as_str().unwrap()), w.frame.data());
            let t = g["t"].as_f64().unwrap();
            if file == "bus.log" {
                assert_eq!(g["channel"], "can1");
                assert!(
                    (t - w.t_s).abs() < 1e-6,
                    "{file}: epoch time {t} vs {}",
                    w.t_s
                );
            } else {
                // ASC times run from the record's start.
                assert!((t - (w.t_s - 1_797_285_806.0)).abs() < 2e-6, "{file}: {t}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
