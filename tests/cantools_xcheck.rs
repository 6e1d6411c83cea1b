//! leafhil's packing against cantools, both ways, across random values, both byte orders,
//! signed and multiplexed signals. Needs `pip install cantools`; runs with
//! `--features cantools` (as `.ci/run` does) and fails — never skips — if cantools is missing.
#![cfg(feature = "cantools")]

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use leafhil::can::dbc::{Database, Mux};
use proptest::test_runner::{RngAlgorithm, TestRng};
use rand_core::RngCore;

#[test]
fn cantools_agrees_both_ways() {
    let db = Database::load(Path::new("dbc/leafhil.dbc")).unwrap();
    let mut rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut lines = String::new();
    let mut written = 0;
    for m in &db.messages {
        let muxes: Vec<u64> = m
            .signals
            .iter()
            .filter_map(|s| {
                if let Mux::Multiplexed(v) = s.mux {
                    Some(v)
                } else {
                    None
                }
            })
            .collect();
        for _ in 0..200 {
            let mut data = vec![0u8; m.dlc as usize];
            let sel = (!muxes.is_empty()).then(|| muxes[(rng.next_u32() as usize) % muxes.len()]);
            let mut values = serde_json::Map::new();
            for s in &m.signals {
                let v = match s.mux {
                    Mux::Multiplexor => sel.unwrap_or(0) as f64,
                    Mux::Multiplexed(v) if Some(v) != sel => continue,
                    _ => {
                        let steps = ((s.max - s.min) / s.factor).floor() as u64;
                        s.min + s.factor * (rng.next_u64() % (steps + 1)) as f64
                    }
                };
                assert!(
                    !s.encode(&mut data, v),
                    "{}.{} = {v} in range",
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
    let mut child = Command::new("python3")
        .args(["tools/cantools_xcheck.py", "dbc/leafhil.dbc", "200"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(lines.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "cantools disagreed or is missing: {err}"
    );
    assert!(err.contains(&format!("{written} leafhil values")), "{err}");
    // Now decode what cantools encoded.
    let mut decoded = 0;
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let m = db.message(v["message"].as_str().unwrap()).unwrap();
        let hex = v["data"].as_str().unwrap();
        let data: Vec<u8> = (0..hex.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
            .collect();
        for (name, want) in v["values"].as_object().unwrap() {
            let (_, s) = m.signal(name).unwrap();
            assert!(m.present(s, &data));
            let (got, _) = s.decode(&data);
            let want = want.as_f64().unwrap();
            assert!(
                (got - want).abs() <= s.factor.abs() / 2.0 + 1e-9,
                "{}.{name}: cantools {want}, leafhil {got} from {hex}",
                m.name
            );
            decoded += 1;
        }
    }
    assert!(decoded > 1000, "{decoded} values decoded");
}
