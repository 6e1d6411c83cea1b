//! The text targets: configs of every kind, DBC files, candump and ASC logs, CSV traces, a
//! record's `meta.json`. Each goes through the entry point the commands use, and whatever
//! parses is used a little (stepped, played, encoded), so a value the parser let through
//! that the user of it cannot take is found too. The bytes are read as UTF-8, lossily: the
//! readers take text (the DBC reader's own cp1252 decoding is tested on its own).

use std::path::Path;
use std::sync::OnceLock;

use leafhil::config;
use leafhil::model::Model;
use leafhil::replay::loadcase::LoadCase;
use leafhil::replay::rig::Stimulus;
use leafhil::replay::trace::{CsvTrace, parse_asc, parse_candump};

use crate::{repo_text, root, scratch};

fn text(data: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(data)
}

/// A fresh shipped rig spring (its text read once): what the targets that need a model of
/// their own bind to.
pub(crate) fn rig_spring() -> Box<dyn Model> {
    static TEXT: OnceLock<String> = OnceLock::new();
    let t = TEXT.get_or_init(|| repo_text("config/rig_spring.toml"));
    config::parse(&root().join("config/rig_spring.toml"), t)
        .map(config::Built::into_model)
        .unwrap_or_else(|e| panic!("the shipped rig spring does not build: {e}"))
}

/// One rig spring for the process, for targets that only read its ports (building one takes
/// milliseconds: a fuzzer's budget).
pub(crate) fn shared_spring() -> std::sync::MutexGuard<'static, Box<dyn Model>> {
    static M: OnceLock<std::sync::Mutex<Box<dyn Model>>> = OnceLock::new();
    M.get_or_init(|| std::sync::Mutex::new(rig_spring()))
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A model config: built, and stepped twenty times at its defaults.
pub fn config_model(data: &[u8]) {
    if let Ok(b) = config::parse(Path::new("fuzz.toml"), &text(data)) {
        let mut m = b.into_model();
        let input = m.default_inputs();
        let mut out = vec![0.0; m.outputs().len()];
        for _ in 0..20 {
            m.step(&input, &mut out);
        }
    }
}

/// A HIL set-up (its model and DBC the shipped ones): loaded and both maps bound.
pub fn config_hil(data: &[u8]) {
    let r = root();
    let t = text(data)
        .replace(
            "\"rig_spring.toml\"",
            &format!("\"{}\"", r.join("config/rig_spring.toml").display()),
        )
        .replace(
            "\"../dbc/leafhil.dbc\"",
            &format!("\"{}\"", r.join("dbc/leafhil.dbc").display()),
        );
    let p = scratch("hil").join("hil.toml");
    if std::fs::write(&p, t).is_err() {
        return;
    }
    if let Ok(h) = config::hil::load(&p)
        && let Ok(b) = config::load(&h.model_path)
    {
        let m = b.into_model();
        let _ = h.emulator_map(m.as_ref(), m.step_ns());
        let _ = h.rig_map(m.as_ref(), m.step_ns());
    }
}

/// A load case, bound to the rig spring's inputs and played at its start, middle and end:
/// every command finite.
pub fn config_loadcase(data: &[u8]) {
    let m = shared_spring();
    let defaults = m.input_defaults();
    if let Ok(mut lc) = LoadCase::parse(Path::new("k.toml"), &text(data), &defaults, 1e-3) {
        let mut cmd = m.default_inputs();
        let n = lc.ticks();
        for k in (0..100).chain([n / 2, n.saturating_sub(1), n]) {
            lc.at(k, &mut cmd);
            assert!(cmd.iter().all(|v| v.is_finite()), "a command is not finite");
        }
    }
}

/// A plant (a mass on the spring through a delayed actuator), bound to the rig spring and
/// stepped as the rig would, the spring answering. The plant takes its reference spring by
/// value, so one is built for every input that is TOML at all (text that is not fails in the
/// TOML reader every config shares, before any spring is looked at); the spring it steps is
/// the process's one, set back to its start.
pub fn config_plant(data: &[u8]) {
    let text = text(data);
    if text.parse::<toml::Table>().is_err() {
        return;
    }
    let mut m = shared_spring();
    m.reset();
    let Ok(mut p) = leafhil::replay::plant::PlantRig::parse(
        Path::new("p.toml"),
        &text,
        m.as_ref(),
        rig_spring(),
    ) else {
        return;
    };
    let mut cmd = m.default_inputs();
    let mut out: Vec<f64> = m.outputs().iter().map(|o| o.default).collect();
    for k in 0..200 {
        p.feedback(&out);
        if !p.at(k, &mut cmd) {
            break;
        }
        let _ = m.step(&cmd, &mut out);
    }
}

/// A fault scenario against the shipped emulator map's messages.
pub fn config_faults(data: &[u8]) {
    static MESSAGES: OnceLock<Vec<leafhil::can::map::TxMessage>> = OnceLock::new();
    let messages = MESSAGES.get_or_init(|| {
        let h = config::hil::load(&root().join("config/hil.toml"))
            .unwrap_or_else(|e| panic!("config/hil.toml: {e}"));
        let m = shared_spring();
        h.emulator_map(m.as_ref(), m.step_ns())
            .map(|map| map.tx_messages())
            .unwrap_or_default()
    });
    let p = scratch("faults").join("faults.toml");
    if std::fs::write(&p, data).is_ok() {
        let _ = config::faults::load_scenario(&p, messages, 1_000_000);
    }
}

/// A DBC: parsed, and every signal of every message encoded and decoded once.
pub fn dbc(data: &[u8]) {
    if let Ok(db) = leafhil::can::dbc::Database::parse(Path::new("f.dbc"), &text(data)) {
        let mut d = [0u8; 64];
        for m in &db.messages {
            for s in &m.signals {
                s.encode(&mut d, 1.0);
                let _ = s.decode(&d);
            }
        }
    }
}

/// A candump log.
pub fn candump(data: &[u8]) {
    let _ = parse_candump(Path::new("f.log"), &text(data), |_, _| true);
}

/// A Vector ASC log.
pub fn asc(data: &[u8]) {
    let _ = parse_asc(Path::new("f.asc"), &text(data), |_, _| true);
}

/// A CSV trace against two ports, played at its start and end.
pub fn csv_trace(data: &[u8]) {
    let ports = [("z.z_mm", "mm"), ("brake.fx_n", "N")];
    if let Ok(mut tr) = CsvTrace::parse(Path::new("f.csv"), &text(data), &ports, 1e-3) {
        let mut cmd = [0.0; 2];
        let n = tr.ticks();
        for k in (0..50).chain([n.saturating_sub(1)]) {
            tr.at(k, &mut cmd);
        }
    }
}

/// A record's `meta.json` beside the checked-in record's `loop.csv` and `model.toml`:
/// `verify` either refuses it with a reason or verifies.
pub fn record_meta(data: &[u8]) {
    let dir = scratch("rec");
    let src = root().join("tests/fixtures/records/mixed_x86_64");
    for f in ["loop.csv", "model.toml"] {
        if !dir.join(f).exists() && std::fs::copy(src.join(f), dir.join(f)).is_err() {
            return;
        }
    }
    if std::fs::write(dir.join("meta.json"), data).is_ok() {
        let _ = leafhil::replay::record::verify(&dir);
    }
}
