//! leafhil's FMUs under someone else's importer: `leafhil fmu` builds FMI 3.0 and FMI 2.0
//! co-simulation FMUs of a spring, a bogie and the truck; fmpy validates every
//! `modelDescription.xml`, steps the spring's FMUs with K1's recorded inputs and gets K1's
//! outputs bit for bit (then resets and does it again), runs two instances at once, and sees
//! the refusals the standard names. Needs `pip install fmpy`; runs with `--features fmu` (as
//! `.ci/run` does) and fails — never skips — if it is missing. (The C boundary without
//! Python: `crates/leafhil-fmu/tests/c_abi.rs`.)
#![cfg(feature = "fmu")]

mod common;

use std::process::Command;

use common::Scratch;

fn py(args: &[&str]) -> serde_json::Value {
    let out = common::output_within(Command::new("python3").arg("tools/fmu_check.py").args(args));
    assert!(
        out.status.success(),
        "fmu_check.py {args:?} failed (pip install fmpy):\n{}{}",
        out.stdout,
        out.stderr
    );
    serde_json::from_str(out.stdout.trim().lines().last().unwrap_or("")).unwrap()
}

fn fmu(config: &str, fmi: &str, out: &str) -> String {
    let (ok, o, e) = common::leafhil(&["fmu", config, "--fmi", fmi, "-o", out]);
    assert!(ok, "leafhil fmu {config} --fmi {fmi}: {o}{e}");
    o
}

#[test]
fn fmpy_validates_and_replays_our_fmus_bit_for_bit() {
    let d = Scratch::new("fmu");
    let (ok, o, e) = common::leafhil(&[
        "replay",
        "config/loadcases/K1.toml",
        "--record",
        &d.s("rec"),
        "--quiet",
    ]);
    assert!(ok, "{o}{e}");
    for fmi in ["3", "2"] {
        let f = d.s(&format!("spring{fmi}.fmu"));
        let said = fmu("config/rig_spring.toml", fmi, &f);
        assert!(said.contains("18 inputs, 47 outputs"), "{said}");
        assert_eq!(py(&["validate", &f])["problems"], 0);
        let r = py(&["replay", &f, &d.s("rec/K1/loop.csv")]);
        assert_eq!(r["rows"], 7000, "{r}");
        assert_eq!(r["outputs"], 47, "{r}");
        let two = py(&["two", &f]);
        assert!(
            two["a"].as_f64().unwrap() > two["b"].as_f64().unwrap(),
            "{two}"
        );
        let e = py(&["errors", &f]);
        for k in ["parameter", "step", "after", "half_step"] {
            assert_eq!(e[k], 3, "{k}: fmi{fmi}Error expected: {e}");
        }
        let msgs = e["messages"].to_string();
        for want in [
            "outside",
            "did not converge",
            "reset the instance first",
            "whole multiple",
        ] {
            assert!(msgs.contains(want), "no logged `{want}`: {msgs}");
        }
    }
    // A bogie and the truck (an assembly of springs and a bogie): their descriptions validate
    // and fmpy simulates them on their own.
    for (config, name) in [
        ("config/bogie_multi_leaf_12.toml", "bogie"),
        ("config/truck_3axle.toml", "truck"),
    ] {
        for fmi in ["3", "2"] {
            let f = d.s(&format!("{name}{fmi}.fmu"));
            fmu(config, fmi, &f);
            assert_eq!(py(&["validate", &f])["problems"], 0, "{name} FMI {fmi}");
            let s = py(&["sim", &f]);
            assert!(s["rows"].as_u64().unwrap() >= 100, "{name} FMI {fmi}: {s}");
        }
    }
}
