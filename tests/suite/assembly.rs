//! Assemblies: parts stepped together are the parts stepped alone, bit for bit; a record of
//! an assembly verifies on its own; bad assemblies are refused by key.

use std::path::{Path, PathBuf};

use leafhil::config;
use leafhil::model::Model;
use leafhil::replay::record;
use leafhil::rt::hil::CycleObserver;

fn abs(p: &str) -> String {
    std::env::current_dir()
        .unwrap()
        .join(p)
        .display()
        .to_string()
}

/// Two rig springs and a tandem bogie, from the shipped files.
fn assembly_file(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let text = format!(
        "kind = \"assembly\"\n\n[[part]]\nname = \"front.left\"\nconfig = {:?}\n\n\
         [[part]]\nname = \"front.right\"\nconfig = {:?}\n\n[[part]]\nname = \"rear\"\n\
         config = {:?}\n",
        abs("config/rig_spring.toml"),
        abs("config/rig_spring.toml"),
        abs("config/bogie_multi_leaf_12.toml"),
    );
    let path = dir.join("truck.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("leafhil-asm-{name}-{}", std::process::id()))
}

/// Commands for cycle `k`: each spring its own vertical sine, the bogie's ends their own.
fn commands(m: &dyn Model, k: u64, v: &mut [f64]) {
    for (i, p) in m.inputs().iter().enumerate() {
        let t = k as f64 * 1e-3;
        if p.name.ends_with("z.z_mm") {
            let a = if p.name.starts_with("front.left") {
                30.0
            } else {
                -20.0
            };
            v[i] = a * (std::f64::consts::TAU * 1.5 * t).sin();
        } else if p.name.starts_with("rear.") && p.name.ends_with("z_mm") {
            v[i] = 25.0 * (std::f64::consts::TAU * (1.0 + i as f64 * 0.3) * t).sin();
        } else if p.name.ends_with("brake.fx_n") {
            v[i] = -8000.0 * t;
        }
    }
}

#[test]
fn parts_stepped_together_are_the_parts_stepped_alone() {
    let dir = tmp("same");
    let path = assembly_file(&dir);
    let mut a = config::load(&path).unwrap().into_model();
    assert_eq!(a.inputs().len(), 18 + 18 + 4);
    // Each rig spring: 35 outputs and its twelve leaves' stresses.
    assert_eq!(a.outputs().len(), (35 + 12) * 2 + 17);
    assert!(a.output_index("front.left.z.fz_n").is_some());
    assert!(a.output_index("rear.axle3.right.fz_n").is_some());
    assert!(a.input_index("front.right.brake.fx_n").is_some());
    let mut parts: Vec<(String, Box<dyn Model>)> = [
        ("front.left", "config/rig_spring.toml"),
        ("front.right", "config/rig_spring.toml"),
        ("rear", "config/bogie_multi_leaf_12.toml"),
    ]
    .iter()
    .map(|(n, p)| {
        (
            n.to_string(),
            config::load(Path::new(p)).unwrap().into_model(),
        )
    })
    .collect();
    let mut input = a.default_inputs();
    let mut out = vec![0.0; a.outputs().len()];
    for k in 0..1500 {
        commands(a.as_ref(), k, &mut input);
        assert!(a.step(&input, &mut out).ok(), "cycle {k}");
        for (name, m) in &mut parts {
            let mut pi = m.default_inputs();
            for (j, p) in m.inputs().iter().enumerate() {
                pi[j] = input[a.input_index(&format!("{name}.{}", p.name)).unwrap()];
            }
            let mut po = vec![0.0; m.outputs().len()];
            assert!(m.step(&pi, &mut po).ok());
            for (j, p) in m.outputs().iter().enumerate() {
                let got = out[a.output_index(&format!("{name}.{}", p.name)).unwrap()];
                assert_eq!(
                    got.to_bits(),
                    po[j].to_bits(),
                    "cycle {k} {name}.{}",
                    p.name
                );
            }
        }
    }
    // The two springs saw different commands and answer differently.
    let fl = out[a.output_index("front.left.z.fz_n").unwrap()];
    let fr = out[a.output_index("front.right.z.fz_n").unwrap()];
    assert!((fl - fr).abs() > 100.0, "{fl} vs {fr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_record_of_an_assembly_verifies_without_its_part_files() {
    let dir = tmp("rec");
    std::fs::create_dir_all(&dir).unwrap();
    // Wide enough that a cycle crosses the recorder in two pieces (76 + 157 values).
    let mut body = String::from("kind = \"assembly\"\n");
    for (name, file) in [
        ("front.left", "config/rig_spring.toml"),
        ("front.right", "config/rig_spring.toml"),
        ("mid.left", "config/rig_spring.toml"),
        ("mid.right", "config/rig_spring.toml"),
        ("rear", "config/bogie_multi_leaf_12.toml"),
    ] {
        body += &format!("[[part]]\nname = \"{name}\"\nconfig = {:?}\n", abs(file));
    }
    let path = dir.join("wide.toml");
    std::fs::write(&path, body).unwrap();
    let text = config::record_text(&path).unwrap();
    assert!(!text.contains("config ="), "parts inlined: {text}");
    // The record's text builds the same model, wherever it is read.
    let mut m = config::parse(Path::new("/nowhere/model.toml"), &text)
        .unwrap()
        .into_model();
    assert!(m.inputs().len() + m.outputs().len() > 128);
    let rec_dir = dir.join("record");
    let (mut rec, writer) =
        record::start_loop(&rec_dir, &text, m.as_ref(), record::Delivery::Block).unwrap();
    let mut input = m.default_inputs();
    let mut out = vec![0.0; m.outputs().len()];
    for k in 0..600 {
        commands(m.as_ref(), k, &mut input);
        m.step(&input, &mut out);
        rec.on_cycle(k, k * 1_000_000, &input, &out);
    }
    drop(rec);
    assert!(writer.finish().unwrap().complete);
    let v = record::verify(&rec_dir).unwrap();
    assert_eq!((v.cycles, v.first_mismatch), (600, None));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_assemblies_are_refused_by_key() {
    let dir = tmp("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let spring = abs("config/rig_spring.toml");
    let fast = std::fs::read_to_string("config/rig_spring.toml")
        .unwrap()
        .replace("step_us = 1000", "step_us = 100");
    std::fs::write(dir.join("fast.toml"), fast).unwrap();
    let nested = assembly_file(&dir.join("inner"));
    for (body, want) in [
        ("", "needs [[part]]"),
        (
            &format!(
                "[[part]]\nname = \"a\"\nconfig = {spring:?}\n[[part]]\nname = \"a\"\nconfig = {spring:?}\n"
            ),
            "two parts are named `a`",
        ),
        (
            "[[part]]\nname = \"a\"\nconfig = \"fast.toml\"\n",
            "the part steps every 100 µs, the assembly every 1000 µs",
        ),
        (
            &format!(
                "[[part]]\nname = \"a\"\nconfig = {:?}\n",
                nested.display().to_string()
            ),
            "cannot be a part of another",
        ),
        (
            "[[part]]\nname = \"a\"\nconfig = \"missing.toml\"\n",
            "missing.toml",
        ),
        ("[[part]]\nname = \"a\"\n", "needs `config`"),
        // A device is no config: refused at once, not read forever.
        (
            "[[part]]\nname = \"a\"\nconfig = \"/dev/zero\"\n",
            "not a regular file",
        ),
        (
            &format!("[[part]]\nname = \"a b\"\nconfig = {spring:?}\n"),
            "part name `a b`",
        ),
    ] {
        let p = dir.join("asm.toml");
        std::fs::write(&p, format!("kind = \"assembly\"\n{body}")).unwrap();
        let e = match config::load(&p) {
            Ok(_) => panic!("accepted: {body}"),
            Err(e) => e.to_string(),
        };
        assert!(e.contains(want), "{body}\n→ {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
