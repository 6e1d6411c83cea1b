//! Wrong config ends with a message naming file, line, key and value — never a panic.

use std::path::Path;

use leafhil::config::{self, ConfigError};

const GOOD: &str = include_str!("../../config/rig_spring.toml");

fn err(text: &str) -> ConfigError {
    match config::parse(Path::new("cfg/test_spring.toml"), text) {
        Ok(_) => panic!("config was accepted"),
        Err(e) => e,
    }
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .expect("needle")
        + 1
}

#[test]
fn shipped_configs_load() {
    // Every model and HIL config the repository ships, in every config folder (the load cases
    // are tests/suite/loadcases.rs's); each folder must hold some, so a moved folder fails here.
    let mut loaded = 0;
    for folder in ["config", "config/equalizer", "config/plant"] {
        let before = loaded;
        for f in std::fs::read_dir(folder).unwrap_or_else(|e| panic!("{folder}: {e}")) {
            let p = f.unwrap().path();
            if p.extension().is_some_and(|e| e == "toml") {
                load_shipped(&p);
                loaded += 1;
            }
        }
        assert!(loaded > before, "{folder} holds no config");
    }
}

fn load_shipped(p: &std::path::Path) {
    {
        if p.file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("hil"))
        {
            // The model as the HIL config runs it (with its own `[compensation]`).
            let h = config::hil::load(p).unwrap_or_else(|e| panic!("{e}"));
            let m = h.model().unwrap_or_else(|e| panic!("{e}"));
            h.emulator_map(m.as_ref(), m.step_ns())
                .unwrap_or_else(|e| panic!("{e}"));
        } else if p.parent().is_some_and(|d| d.ends_with("plant")) {
            let text = std::fs::read_to_string(p).unwrap();
            assert!(
                leafhil::replay::plant::is_plant_file(&text),
                "{}",
                p.display()
            );
            let spring = || {
                config::load(Path::new("config/rig_spring.toml"))
                    .unwrap()
                    .into_model()
            };
            leafhil::replay::plant::PlantRig::parse(p, &text, spring().as_ref(), spring())
                .unwrap_or_else(|e| panic!("{e}"));
        } else {
            config::load(p).unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

#[test]
fn unknown_key_is_named_with_its_line() {
    let text = GOOD.replace(
        "eye_radius_mm = 24\neye_radial",
        "eye_radius_mm = 24\neye_radus_mm = 3\neye_radial",
    );
    let e = err(&text);
    let msg = e.to_string();
    assert!(msg.contains("cfg/test_spring.toml"), "{msg}");
    assert!(msg.contains("eye_radus_mm"), "{msg}");
    assert_eq!(e.line, Some(line_of(&text, "eye_radus_mm")), "{msg}");
}

#[test]
fn nan_is_rejected_with_key_and_value() {
    let text = GOOD.replace("design_load_n = 50000", "design_load_n = nan");
    let e = err(&text);
    let msg = e.to_string();
    assert_eq!(e.key.as_deref(), Some("spring.design_load_n"), "{msg}");
    assert!(msg.contains("NaN"), "{msg}");
    assert_eq!(e.line, Some(line_of(&text, "design_load_n")));
}

#[test]
fn negative_length_is_rejected() {
    let text = GOOD.replace("length_mm = 800\nend", "length_mm = -800\nend");
    let e = err(&text);
    let msg = e.to_string();
    assert_eq!(e.key.as_deref(), Some("spring.rear.length_mm"), "{msg}");
    assert!(msg.contains("-800"), "{msg}");
    assert_eq!(e.line, Some(line_of(&text, "length_mm = -800")));
}

#[test]
fn negative_leaf_thickness_names_the_leaf() {
    let text = GOOD.replace(
        "{ thickness_mm = 15, length_mm = 620 }",
        "{ thickness_mm = -15, length_mm = 620 }",
    );
    let e = err(&text);
    assert_eq!(
        e.key.as_deref(),
        Some("spring.front.leaves[2].thickness_mm"),
        "{e}"
    );
    assert!(e.to_string().contains("-15"));
    assert!(e.line.is_some());
}

#[test]
fn more_than_ten_elements_is_rejected() {
    let text = GOOD.replace("elements = 8", "elements = 11");
    let e = err(&text);
    let msg = e.to_string();
    assert_eq!(e.key.as_deref(), Some("spring.elements"), "{msg}");
    assert!(msg.contains("11") && msg.contains("1..=10"), "{msg}");
    assert_eq!(e.line, Some(line_of(&text, "elements = 11")));
}

#[test]
fn non_monotonic_table_is_rejected() {
    let text = GOOD.replace(
        "coulomb_n = 2500",
        "coulomb = { deflection_mm = [-50, 10, 0, 50], force_n = [2000, 2500, 2500, 2000] }",
    );
    let e = err(&text);
    let msg = e.to_string();
    assert_eq!(e.key.as_deref(), Some("friction.coulomb"), "{msg}");
    assert!(msg.contains("increase"), "{msg}");
    assert!(msg.contains("[-50.0, 10.0, 0.0, 50.0]"), "{msg}");
}

#[test]
fn unreachable_stiffness_target_is_rejected() {
    let text = include_str!("../../config/parabolic_spring.toml").replace(
        "vertical_rate_n_per_mm = 300",
        "vertical_rate_n_per_mm = 40",
    );
    let e = match config::parse(Path::new("p.toml"), &text) {
        Ok(_) => panic!("accepted"),
        Err(e) => e,
    };
    let msg = e.to_string();
    assert!(
        msg.contains("vertical_rate_n_per_mm") && msg.contains("40"),
        "{msg}"
    );
    assert!(msg.contains("not reachable"), "{msg}");
}

#[test]
fn sbump_outside_the_half_is_rejected() {
    let text = GOOD.replace("x_mm = 330", "x_mm = 900");
    let msg = err(&text).to_string();
    assert!(msg.contains("S-bump"), "{msg}");
}

#[test]
fn missing_file_is_named() {
    let e = config::load(Path::new("config/does_not_exist.toml"))
        .err()
        .unwrap();
    assert!(e.to_string().contains("does_not_exist.toml"));
}

#[test]
fn a_short_xcp_secret_is_refused_with_its_file_line_and_key() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("xcp_secret");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("hil.toml");
    let text = "model = \"m.toml\"\ndbc = \"d.dbc\"\n\n[xcp]\nsecret = \"too short\"\n";
    std::fs::write(&p, text).unwrap();
    let e = config::hil::load(&p).unwrap_err().to_string();
    assert!(e.contains("hil.toml:5"), "{e}");
    assert!(
        e.contains("xcp.secret") && e.contains("at least 16 characters"),
        "{e}"
    );
    assert!(
        !e.contains("too short"),
        "the secret itself is never echoed: {e}"
    );
}

/// `[xcp.can]`: each refusal names the file, the line and the key, with the value.
#[test]
fn a_bad_xcp_can_table_is_refused_with_its_line_key_and_value() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("xcp_can_table");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("hil.toml");
    let cases = [
        (
            "master_id = 0x800\nslave_id = 0x7F1",
            "xcp.can.master_id",
            "0x800",
            "11-bit",
        ),
        (
            "master_id = 0xA0000000\nslave_id = 0x7F1",
            "xcp.can.master_id",
            "0xA0000000",
            "29-bit",
        ),
        (
            "master_id = 0x7F1\nslave_id = 0x7F1",
            "xcp.can.slave_id",
            "0x7F1",
            "xcp.can.master_id",
        ),
        (
            "master_id = 0x7F0\nslave_id = 0x7F1\nmax_dlc = 64",
            "xcp.can.max_dlc",
            "64",
            "fd = true",
        ),
        (
            "master_id = 0x7F0\nslave_id = 0x7F1\nfd = true\nmax_dlc = 13",
            "xcp.can.max_dlc",
            "13",
            "12, 16",
        ),
        (
            "master_id = 0x7F0\nslave_id = 0x7F1\ndaq_frames_per_s = -1.0",
            "xcp.can.daq_frames_per_s",
            "-1",
            "≥ 0",
        ),
    ];
    for (table, key, value, why) in cases {
        let text = format!("model = \"m.toml\"\ndbc = \"d.dbc\"\n\n[xcp.can]\n{table}\n");
        std::fs::write(&p, &text).unwrap();
        let e = config::hil::load(&p).unwrap_err().to_string();
        let last = key.rsplit('.').next().unwrap();
        let line = text.lines().position(|l| l.starts_with(last)).unwrap() + 1;
        assert!(e.contains(&format!("hil.toml:{line}")), "{e}");
        assert!(
            e.contains(key) && e.contains(value) && e.contains(why),
            "{e}"
        );
    }
}

#[test]
fn a_stack_that_is_neither_tied_nor_summed_and_a_bad_liner_are_named() {
    let text = GOOD.replace("elements = 8", "elements = 8\nstack = \"glued\"");
    let e = err(&text);
    let msg = e.to_string();
    assert!(msg.contains("glued") && msg.contains("tied"), "{msg}");
    assert_eq!(e.line, Some(line_of(&text, "stack = \"glued\"")), "{msg}");
    let text = GOOD.replace("elements = 8", "elements = 8\ntip_liner_mm = 0");
    let e = err(&text);
    let msg = e.to_string();
    assert_eq!(e.key.as_deref(), Some("spring.tip_liner_mm"), "{msg}");
    assert!(msg.contains("1…500"), "{msg}");
    assert_eq!(e.line, Some(line_of(&text, "tip_liner_mm = 0")));
}

#[test]
fn the_summed_stack_is_there_when_asked_for_and_differs_from_the_tied_one() {
    let lateral = |text: &str| {
        let built = config::parse(Path::new("cfg/test_spring.toml"), text).unwrap();
        let config::Built::Spring { mut model, .. } = built else {
            panic!("not a spring")
        };
        leafhil::model::bench::tangent_rates(&mut model)
            .unwrap()
            .lateral_rate_n_per_m
    };
    let tied = lateral(GOOD);
    let summed = lateral(&GOOD.replace("elements = 8", "elements = 8\nstack = \"summed\""));
    // The referee's figures (docs/model.md): 9078 and 11462 N/mm.
    assert!((tied / 9.0776e6 - 1.0).abs() < 1e-3, "{tied}");
    assert!((summed / 11.462e6 - 1.0).abs() < 1e-3, "{summed}");
}
