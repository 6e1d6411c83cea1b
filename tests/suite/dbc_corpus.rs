//! A rig's own DBC and logs, as CANdb++, cantools and can-utils write them: every frame
//! right on the wire, or a clear refusal naming the message, the line and the value. The
//! vendored third-party files (tests/fixtures/dbc, with their licences) load message by
//! message; leafhil's own reading of them is checked against cantools in cantools_xcheck.rs.

use crate::common;

use std::path::{Path, PathBuf};

use leafhil::can::Frame;
use leafhil::can::dbc::{Cycle, Database, Mux, ValueType};
use leafhil::can::e2e::{Crc, DataId};
use leafhil::can::map::RxOutcome;
use leafhil::config;
use leafhil::replay::export::Format;
use leafhil::replay::record::Side;
use leafhil::replay::session::{self, Case, RecordTo};
use leafhil::replay::trace::{parse_asc, parse_candump};

const FOREIGN: &str = "tests/fixtures/rig/hil_foreign.toml";
const FOREIGN_DBC: &str = "tests/fixtures/rig/rig_foreign.dbc";

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("leafhil-corpus-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect(needle) + 1
}

fn foreign_text() -> String {
    let bytes = std::fs::read(FOREIGN_DBC).unwrap();
    bytes.iter().map(|&b| b as char).collect() // cp1252 ⊇ ASCII: enough to find lines
}

/// A HIL config in a temp folder with the foreign one's bindings edited by `edit`; the
/// DBC is `dbc` (default: the foreign DBC).
fn hil_with(name: &str, edit: impl Fn(String) -> String, dbc: Option<&str>) -> PathBuf {
    let root = std::env::current_dir().unwrap();
    let dir = tmp(name);
    let text = std::fs::read_to_string(FOREIGN).unwrap();
    let text = text
        .replace(
            "model = \"../../../config/rig_spring.toml\"",
            &format!(
                "model = \"{}\"",
                root.join("config/rig_spring.toml").display()
            ),
        )
        .replace(
            "dbc = \"rig_foreign.dbc\"",
            &format!(
                "dbc = \"{}\"",
                dbc.map_or(root.join(FOREIGN_DBC), |d| root.join(d))
                    .display()
            ),
        );
    let p = dir.join("hil.toml");
    std::fs::write(&p, edit(text)).unwrap();
    p
}

/// The emulator map of a HIL config, or its error text.
fn bind(hil: &Path) -> Result<leafhil::can::map::CanMap, String> {
    bind_map(hil)
}

/// The error text of a HIL config that must not bind.
fn bind_err(hil: &Path) -> String {
    match bind_map(hil) {
        Ok(_) => panic!("{} bound", hil.display()),
        Err(e) => e,
    }
}

fn bind_map(hil: &Path) -> Result<leafhil::can::map::CanMap, String> {
    let h = config::hil::load(hil).map_err(|e| e.to_string())?;
    let m = config::load(&h.model_path).unwrap().into_model();
    h.emulator_map(m.as_ref(), m.step_ns())
        .map_err(|e| e.to_string())
}

#[test]
fn every_corpus_dbc_loads_message_by_message() {
    let mut files = vec![PathBuf::from(FOREIGN_DBC), PathBuf::from("dbc/leafhil.dbc")];
    for dir in ["tests/fixtures/dbc/cantools", "tests/fixtures/dbc/opendbc"] {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "dbc") {
                files.push(p);
            }
        }
    }
    let mut messages = 0;
    let mut defective = 0;
    for f in &files {
        let db = Database::load(f).unwrap_or_else(|e| panic!("{e}"));
        messages += db.messages.len();
        for m in &db.messages {
            defective += usize::from(!m.defects.is_empty());
            for d in &m.defects {
                assert!(d.line > 0, "{}: {} defect has a line", f.display(), m.name);
            }
            if m.defects.is_empty() {
                // A clean message is a frame: its ID fits, its signals sit in its payload.
                assert!(Frame::new(m.id, m.extended, &vec![0; m.dlc as usize]).is_ok());
                for s in &m.signals {
                    assert!(s.last_byte() < m.dlc as usize);
                }
            }
        }
    }
    assert!(messages > 150, "{messages}");
    assert!(defective >= 8, "{defective}");
}

#[test]
fn extended_ids_are_29_bits_as_the_dbc_says_and_impossible_ids_are_named() {
    let db = Database::load(Path::new(FOREIGN_DBC)).unwrap();
    let text = foreign_text();
    let fast = db.message("RigCmdFast").unwrap();
    assert_eq!((fast.id, fast.extended), (0x18FF_1000, true));
    assert_eq!(fast.dbc_id(), 2_566_852_608);
    assert_eq!(fast.id_text(), "18FF1000");
    assert_eq!(fast.line, line_of(&text, "BO_ 2566852608"));
    let aux = db.message("EmuAux").unwrap();
    assert_eq!((aux.id, aux.extended), (0x500, false));
    let bad = db.message("BadStd").unwrap();
    assert_eq!(bad.defects.len(), 1, "{:?}", bad.defects);
    assert_eq!(bad.defects[0].line, line_of(&text, "BO_ 70000"));
    assert!(
        bad.defects[0].text.contains("70000") && bad.defects[0].text.contains("11 bits"),
        "{:?}",
        bad.defects
    );
    assert!(
        db.message("VECTOR__INDEPENDENT_SIG_MSG").is_none(),
        "CANdb++'s holder of unassigned signals is not a frame"
    );
    // cantools' 29-bit fixtures; opendbc's Toyota file has IDs > 0x7FF without bit 31.
    let j = Database::load(Path::new("tests/fixtures/dbc/cantools/j1939.dbc")).unwrap();
    assert!(
        j.messages
            .iter()
            .all(|m| m.extended && m.defects.is_empty())
    );
    let t = Database::load(Path::new(
        "tests/fixtures/dbc/opendbc/toyota_2017_ref_pt.dbc",
    ))
    .unwrap();
    let (bad, good): (Vec<_>, Vec<_>) = t.messages.iter().partition(|m| !m.defects.is_empty());
    assert!(
        bad.len() >= 10 && good.len() > 100,
        "{} / {}",
        bad.len(),
        good.len()
    );
    assert!(bad.iter().all(|m| m.defects[0].text.contains("11 bits")));
    // Bits 29–30 set on an extended ID.
    let d = Database::parse(
        Path::new("x.dbc"),
        "VERSION \"\"\n\nBO_ 4026531840 A: 8 X\n SG_ s : 0|8@1+ (1,0) [0|0] \"\" Y\n",
    );
    let d = d.unwrap();
    assert!(
        d.messages[0].defects[0].text.contains("29 bits"),
        "{:?}",
        d.messages[0].defects
    );
    assert_eq!(d.messages[0].defects[0].line, 3);
    // An ID over 32 bits is beyond the parser (can-dbc refuses the file): its line is named.
    let e = Database::parse(
        Path::new("x.dbc"),
        "VERSION \"\"\n\nBO_ 256 A: 8 X\n\nBO_ 4294967301 B: 8 X\n",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.starts_with("x.dbc:5: DBC syntax") && e.contains("4294967301"),
        "{e}"
    );
}

#[test]
fn a_replay_through_a_rigs_own_dbc_puts_every_frame_on_its_own_id() {
    let (hil, model, text, mut lc) = common::model_and_case(FOREIGN, "K2");
    let ticks = lc.ticks();
    let dir = tmp("foreign-k2");
    let s = session::run_sim(
        &hil,
        model,
        &text,
        Case {
            name: "K2",
            stim: &mut lc,
            ticks,
            record: Some(RecordTo {
                dir: &dir,
                log_iface: "can0",
                epoch_ns: 1_797_285_806_000_000_000,
            }),
        },
        |_, _| {},
    )
    .unwrap();
    assert_eq!(s.final_state, "RUN");
    assert_eq!((s.bad_frames, s.model_faults), (0, 0));
    assert_eq!(s.verified, Some(true));
    // The same physics as through leafhil's own DBC: K2 brakes at 30 kN.
    assert!(
        (s.seat_fx_absmax_n - 30_000.0).abs() < 1.0,
        "{}",
        s.seat_fx_absmax_n
    );
    let db = Database::load(Path::new(FOREIGN_DBC)).unwrap();
    let bound = [
        "RigCmdFast",
        "RigCmdSlow",
        "EmuForce",
        "EmuAux",
        "EmuEyes",
        "EmuState",
    ];
    let ids: Vec<(u32, bool)> = bound
        .iter()
        .map(|n| {
            let m = db.message(n).unwrap();
            (m.id, m.extended)
        })
        .collect();
    let log = std::fs::read_to_string(dir.join("bus.log")).unwrap();
    let (lines, skips) = parse_candump(&dir.join("bus.log"), &log, |_, _| true).unwrap();
    assert_eq!((skips.remote, skips.error), (0, 0));
    let mut per = vec![0u64; ids.len()];
    for l in &lines {
        let k = ids
            .iter()
            .position(|&i| i == (l.frame.raw_id(), l.frame.is_extended()))
            .unwrap_or_else(|| panic!("frame on an ID no bound message has: {:?}", l.frame));
        per[k] += 1;
        assert_eq!(
            l.frame.data().len(),
            db.message(bound[k]).unwrap().dlc as usize
        );
    }
    // 1 ms messages each way, the 10 ms slow command, 20 ms and 100 ms messages.
    let t = ticks;
    assert!(
        per[0].abs_diff(t) <= 1 && per[2].abs_diff(t) <= 1,
        "{per:?}"
    );
    assert!(per[1].abs_diff(t / 10) <= 1, "{per:?}");
    assert!(log.lines().all(|l| l.contains(" can0 ")));
}

#[test]
fn float_signals_are_ieee_on_the_wire_in_both_byte_orders() {
    let db = Database::load(Path::new(FOREIGN_DBC)).unwrap();
    let (_, vz) = db.message("RigCmdFast").unwrap().signal("VertZ").unwrap();
    assert_eq!(vz.value_type, ValueType::Float32);
    let (_, my) = db.message("EmuAux").unwrap().signal("SeatMy").unwrap();
    assert_eq!(my.value_type, ValueType::Float64);
    let mut map = bind(Path::new(FOREIGN)).unwrap();
    let h = config::hil::load(Path::new(FOREIGN)).unwrap();
    let model = config::load(&h.model_path).unwrap().into_model();
    let mut out = vec![0.0; model.outputs().len()];
    out[model.output_index("z.fz_n").unwrap()] = 12_345.5;
    out[model.output_index("brake.x_mm").unwrap()] = -1.25;
    out[model.output_index("seat.my_nm").unwrap()] = -2_500.125;
    let mut frames = Vec::new();
    map.encode_due(0, &out, &[0.0; 64], |f| frames.push(*f));
    let force = frames
        .iter()
        .find(|f| f.is_extended() && f.raw_id() == 0x18FF_1200)
        .unwrap();
    assert_eq!(&force.data()[..4], &12_345.5f32.to_le_bytes());
    assert_eq!(&force.data()[4..], &(-1.25f32).to_le_bytes());
    let aux = frames.iter().find(|f| f.raw_id() == 0x500).unwrap();
    assert_eq!(aux.data(), &(-2_500.125f64).to_le_bytes());
    // A Motorola float32 into the emulator: big-endian bytes 0–3, alive after it, and a
    // Motorola CRC-16 big-endian in bytes 6–7.
    let mut d = [0u8; 8];
    d[..4].copy_from_slice(&(-1_234.5f32).to_be_bytes());
    let mut inputs = model.default_inputs();
    let fy = model.input_index("y.fy_n").unwrap();
    for (k, counter) in [0u8, 1].iter().enumerate() {
        d[4] = counter << 4;
        let crc = Crc::Crc16.compute(&DataId::of_frame(0x18FF_1001, true), &d, 6);
        d[6..8].copy_from_slice(&crc.to_be_bytes());
        let f = Frame::new(0x18FF_1001, true, &d).unwrap();
        let r = map.on_frame(&f, k as u64 * 10_000_000, &mut inputs);
        // E2E accepts the second of two frames in sequence.
        assert_eq!(matches!(r, RxOutcome::Accepted { .. }), k == 1, "{r:?}");
    }
    assert_eq!(inputs[fy], -1_234.5);
}

#[test]
fn multiplexing_plain_and_ranged_work_and_extended_is_refused_by_name() {
    let db = Database::load(Path::new(FOREIGN_DBC)).unwrap();
    let eyes = db.message("EmuEyes").unwrap();
    let (_, rear) = eyes.signal("RearFz").unwrap();
    assert_eq!(rear.mux_ranges, vec![(1, 1), (3, 3)]);
    let present = |v: u8| eyes.present(rear, &[v, 0, 0, 0, 0, 0, 0, 0]);
    assert_eq!(
        [present(0), present(1), present(2), present(3)],
        [false, true, false, true]
    );
    // The emulator alternates the multiplexor between the bound groups' values, 0 and 1.
    let mut map = bind(Path::new(FOREIGN)).unwrap();
    let mut muxes = Vec::new();
    for c in (0..400).step_by(100) {
        map.encode_due(c, &[0.0; 64], &[0.0; 64], |f| {
            if f.raw_id() == 0x501 {
                muxes.push(f.data()[0]);
            }
        });
    }
    assert_eq!(muxes, [0, 1, 0, 1]);
    // cantools' ranged fixture: one multiplexor with SG_MUL_VAL_ 0-0, 3-5 reads as ranges.
    let r = Database::load(Path::new(
        "tests/fixtures/dbc/cantools/issue_184_extended_mux_multiple_values.dbc",
    ))
    .unwrap();
    let m = &r.messages[0];
    assert!(m.defects.is_empty(), "{:?}", m.defects);
    let (_, s) = m.signal("muxed_0_3_4_5").unwrap();
    assert_eq!(s.mux_ranges, vec![(0, 0), (3, 5)]);
    // Several multiplexors: a defect by name, and binding it fails with that name.
    for (f, n) in [
        ("issue_184_extended_mux_cascaded.dbc", "ext_MUX_cascaded"),
        (
            "issue_184_extended_mux_independent_multiplexors.dbc",
            "ext_MUX_indep_multiplexors",
        ),
    ] {
        let path = format!("tests/fixtures/dbc/cantools/{f}");
        let db = Database::load(Path::new(&path)).unwrap();
        let m = db.message(n).unwrap_or_else(|| panic!("{f}: {n}"));
        assert!(
            m.defects[0]
                .text
                .contains("extended multiplexing with 2 multiplexors")
                && m.defects[0].text.contains("is not supported"),
            "{:?}",
            m.defects
        );
        let hil = hil_with(
            n,
            |t| {
                t.replace(
                    "message = \"EmuEyes\"\n[tx.bind]\nFrontFz = \"front_eye.fz_n\"\nRearFz = \"rear_eye.fz_n\"",
                    &format!("message = \"{n}\"\nperiod_ms = 100\n[tx.bind]"),
                )
                .replace("message = \"RigCmdFast\"", "message = \"RigCmdFast_\"")
            },
            Some(&path),
        );
        let e = bind_err(&hil);
        assert!(e.contains("RigCmdFast_") || e.contains(n), "{e}");
    }
    // The map owns the multiplexor: binding it is an error naming it.
    let hil = hil_with(
        "bind-mux",
        |t| t.replace("RearFz = \"rear_eye.fz_n\"", "EyeMux = \"rear_eye.fz_n\""),
        None,
    );
    let e = bind_err(&hil);
    assert!(
        e.contains("EyeMux") && e.contains("multiplexor") && e.contains("tx[2].bind.EyeMux"),
        "{e}"
    );
    let text = std::fs::read_to_string(&hil).unwrap();
    assert!(
        e.contains(&format!("hil.toml:{}:", line_of(&text, "EyeMux ="))),
        "{e}"
    );
}

#[test]
fn cp1252_dbcs_read_with_their_lines() {
    let db = Database::load(Path::new(FOREIGN_DBC)).unwrap();
    assert_eq!(db.encoding, "windows-1252");
    let oil = db.message("OilTemp").unwrap();
    assert_eq!(oil.signals[0].unit, "°C");
    assert_eq!(oil.cycle, Cycle::Event, "BA_DEF_DEF_ GenMsgCycleTime 0");
    assert!(
        oil.signals[0]
            .comment
            .as_deref()
            .is_some_and(|c| c.contains("250 µs"))
    );
    assert_eq!(oil.line, line_of(&foreign_text(), "BO_ 1792"));
    let c = Database::load(Path::new("tests/fixtures/dbc/cantools/cp1252.dbc")).unwrap();
    assert_eq!(c.encoding, "windows-1252");
    let u = Database::load(Path::new("dbc/leafhil.dbc")).unwrap();
    assert_eq!(u.encoding, "UTF-8");
}

#[test]
fn bind_what_is_bound_defects_elsewhere_are_warnings() {
    // The foreign config binds although BadStd and Overlap are defective.
    assert!(bind(Path::new(FOREIGN)).is_ok());
    let hil = hil_with(
        "bind-bad",
        |t| {
            t.replace(
                "message = \"EmuAux\"",
                "message = \"Overlap\"\nperiod_ms = 20",
            )
            .replace("SeatMy = \"seat.my_nm\"", "")
        },
        None,
    );
    let e = bind_err(&hil);
    let line = line_of(&foreign_text(), " SG_ B : 4|8@1+");
    assert!(
        e.contains("message Overlap")
            && e.contains(&format!("DBC line {line}"))
            && e.contains("signals A and B share bits")
            && e.contains("tx[1].message"),
        "{e}"
    );
    // `dbc check` lists the two as warnings and passes.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_leafhil"))
        .args(["dbc", "check", "--config", FOREIGN, "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let w = v["warnings"].as_array().unwrap();
    assert_eq!(w.len(), 2, "{w:?}");
    assert!(
        w[0].as_str()
            .unwrap()
            .contains("rig_foreign.dbc:70: message BadStd")
    );
    assert_eq!(v["encoding"], "windows-1252");
}

#[test]
fn periods_come_from_config_or_dbc_and_absurd_ones_are_refused() {
    // No period anywhere: said once, with the key to set.
    let hil = hil_with("no-period", |t| t.replace("period_ms = 10 ", "#"), None);
    let e = bind_err(&hil);
    assert!(
        e.contains("RigCmdSlow has no period")
            && e.contains("GenMsgCycleTime 0 (an event message)")
            && e.contains("set `period_ms`")
            && e.contains("rx[1].period_ms"),
        "{e}"
    );
    assert_eq!(e.matches("no period").count(), 1, "{e}");
    for bad in ["-5", "0", "1e12", "nan"] {
        let hil = hil_with(
            &format!("period{bad}"),
            |t| t.replace("period_ms = 10 ", &format!("period_ms = {bad} ")),
            None,
        );
        let e = bind_err(&hil);
        assert!(e.contains("period"), "{bad}: {e}");
    }
    // The rig player sends what the emulator receives: a period must be whole cycles there.
    let hil = hil_with(
        "period2.5",
        |t| t.replace("period_ms = 10 ", "period_ms = 2.5 "),
        None,
    );
    assert!(bind(&hil).is_ok(), "the emulator only times out on it");
    let h = config::hil::load(&hil).unwrap();
    let m = config::load(&h.model_path).unwrap().into_model();
    let e = match h.rig_map(m.as_ref(), m.step_ns()) {
        Ok(_) => panic!("rig side bound 2.5 ms"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("2.5 ms is not a whole number of 1000 µs cycles")
            && e.contains("rx[1].period_ms"),
        "{e}"
    );
    // The rig side sends at the configured period: RigCmdSlow every 10 cycles.
    let h = config::hil::load(Path::new(FOREIGN)).unwrap();
    let m = config::load(&h.model_path).unwrap().into_model();
    let mut rig = h.rig_map(m.as_ref(), m.step_ns()).unwrap();
    let mut n = 0;
    for c in 0..100 {
        rig.encode_due(c, &m.default_inputs(), &[], |f| {
            n += usize::from(f.raw_id() == 0x18FF_1001)
        });
    }
    assert_eq!(n, 10);
    // DBC cycle times that cannot be periods are defects of their message.
    for (v, want) in [
        ("-1", "GenMsgCycleTime = -1"),
        ("99999999", "GenMsgCycleTime = 99999999"),
        ("12.5", "GenMsgCycleTime = 12.5"),
    ] {
        let t = format!(
            "VERSION \"\"\n\nBO_ 256 A: 8 X\n SG_ s : 0|8@1+ (1,0) [0|0] \"\" Y\n\nBA_DEF_ BO_ \"GenMsgCycleTime\" INT -10 100000000;\nBA_ \"GenMsgCycleTime\" BO_ 256 {v};\n"
        );
        let db = Database::parse(Path::new("c.dbc"), &t).unwrap();
        let d = &db.messages[0].defects;
        assert!(
            d.len() == 1 && d[0].text.contains(want) && d[0].line == 7,
            "{v}: {d:?}"
        );
    }
}

#[test]
fn dbc_numbers_that_do_not_fit_are_defects_with_their_line() {
    let case = |bo: &str, sg: &str| {
        let t = format!("VERSION \"\"\n\n{bo}\n{sg}\n");
        let db = Database::parse(Path::new("n.dbc"), &t).unwrap();
        db.messages[0].defects.clone()
    };
    let d = case("BO_ 256 A: 256 X", "");
    assert!(
        d[0].text.contains("length 256 bytes") && d[0].line == 3,
        "{d:?}"
    );
    for dlc in ["65", "10", "255"] {
        let d = case(&format!("BO_ 256 A: {dlc} X"), "");
        assert!(d[0].text.contains(&format!("length {dlc} bytes")), "{d:?}");
    }
    let d = case("BO_ 256 A: 8 X", " SG_ s : 65552|8@1+ (1,0) [0|0] \"\" Y");
    assert!(
        d[0].text.contains("start bit 65552") && d[0].line == 4,
        "{d:?}"
    );
    let d = case("BO_ 256 A: 8 X", " SG_ s : 0|65@1+ (1,0) [0|0] \"\" Y");
    assert!(d[0].text.contains("length 65 bits"), "{d:?}");
    let d = case("BO_ 256 A: 8 X", " SG_ s : 0|8@1+ (0,0) [0|0] \"\" Y");
    assert!(d[0].text.contains("factor 0"), "{d:?}");
    let d = case("BO_ 256 A: 8 X", " SG_ s : 0|16@1+ (1,0) [0|1e999] \"\" Y");
    assert!(d[0].text.contains("maximum inf"), "{d:?}");
    let d = case(
        "BO_ 256 A: 2 X",
        " SG_ s : 7|16@0+ (1,0) [0|0] \"\" Y\n SG_ t : 15|16@0+ (1,0) [0|0] \"\" Y",
    );
    assert!(
        d[0].text.contains("signal t") && d[0].text.contains("reaches byte 3"),
        "{d:?}"
    );
    let d = case(
        "BO_ 256 A: 8 X",
        " SG_ f : 0|16@1- (1,0) [0|0] \"\" Y\n\nSIG_VALTYPE_ 256 f : 1;",
    );
    assert!(
        d[0].text.contains("Float32 needs 32 bits") && d[0].line == 6,
        "{d:?}"
    );
    // More receive messages than timeout bits: refused at load.
    let mut specs = String::new();
    for i in 0..33 {
        specs.push_str(&format!("[[rx]]\nmessage = \"M{i}\"\n"));
    }
    let mut dbc = String::from("VERSION \"\"\n\n");
    for i in 0..33 {
        dbc.push_str(&format!("BO_ {} M{i}: 1 X\n SG_ s{i} : 0|8@1+ (1,0) [0|0] \"\" Y\n\nBA_DEF_ BO_ \"GenMsgCycleTime\" INT 0 1000;\n", 256 + i));
    }
    for i in 0..33 {
        dbc.push_str(&format!("BA_ \"GenMsgCycleTime\" BO_ {} 10;\n", 256 + i));
    }
    let dir = tmp("many-rx");
    std::fs::write(dir.join("m.dbc"), dbc).unwrap();
    let root = std::env::current_dir().unwrap();
    std::fs::write(
        dir.join("hil.toml"),
        format!(
            "model = \"{}\"\ndbc = \"m.dbc\"\n{specs}",
            root.join("config/rig_spring.toml").display()
        ),
    )
    .unwrap();
    let e = bind_err(&dir.join("hil.toml"));
    assert!(e.contains("33 receive messages: at most 32"), "{e}");
}

#[test]
fn errors_print_their_cause_once_with_their_place() {
    let run = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_leafhil"))
            .args(args)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let hil = hil_with(
        "twice",
        |t| t.replace("message = \"EmuAux\"", "message = \"NoSuch\""),
        None,
    );
    let e = run(&["dbc", "check", "--config", hil.to_str().unwrap()]);
    assert_eq!(e.matches("is not in the DBC").count(), 1, "{e}");
    let text = std::fs::read_to_string(&hil).unwrap();
    assert!(
        e.contains(&format!(
            "hil.toml:{}: key `tx[1].message`",
            line_of(&text, "\"NoSuch\"")
        )),
        "{e}"
    );
    let e = run(&["dbc", "check", "--config", "/nonexistent/hil.toml"]);
    assert_eq!(e.matches("No such file").count(), 1, "{e}");
    let dir = tmp("missing-dbc");
    std::fs::write(
        dir.join("hil.toml"),
        "model = \"x.toml\"\ndbc = \"nope.dbc\"\n",
    )
    .unwrap();
    let model = std::env::current_dir()
        .unwrap()
        .join("config/rig_spring.toml");
    std::fs::write(
        dir.join("hil.toml"),
        format!("model = \"{}\"\ndbc = \"nope.dbc\"\n", model.display()),
    )
    .unwrap();
    let e = run(&[
        "dbc",
        "check",
        "--config",
        dir.join("hil.toml").to_str().unwrap(),
    ]);
    assert_eq!(e.matches("No such file").count(), 1, "{e}");
    assert!(e.contains("nope.dbc: cannot read"), "{e}");
    // A TOML type error names key, value and line from the parser's spans.
    let hil = hil_with(
        "type",
        |t| t.replace("bitrate = 1000000", "bitrate = \"fast\""),
        None,
    );
    let e = config::hil::load(&hil).unwrap_err();
    let text = std::fs::read_to_string(&hil).unwrap();
    assert_eq!(e.line, Some(line_of(&text, "bitrate =")));
    assert_eq!(e.key.as_deref(), Some("bitrate"));
    assert_eq!(e.value.as_deref(), Some("\"fast\""));
    // An array element's error points at that element, not the array's first line.
    let hil = hil_with(
        "elem",
        |t| t.replace("period_ms = 10 ", "period_ms = \"ten\" "),
        None,
    );
    let e = config::hil::load(&hil).unwrap_err();
    let text = std::fs::read_to_string(&hil).unwrap();
    assert_eq!(e.line, Some(line_of(&text, "period_ms = \"ten\"")), "{e}");
    assert_eq!(e.key.as_deref(), Some("rx[1].period_ms"), "{e}");
}

#[test]
fn candump_logs_as_can_utils_writes_them() {
    let db = Database::load(Path::new(FOREIGN_DBC)).unwrap();
    let known = |id, ext| db.by_id(id, ext).is_some();
    let log = "(1797285806.000000) can0 18FF1000#5C60000000000000\n\
               (1797285806.000100) can0 123#R\n\
               (1797285806.000200) can0 18FF1000#R8\n\
               (1797285806.000300) can0 20000080#0000000000000000\n\
               (1797285806.000400) can0 500##1000000000000000000000000\n\
               (1797285806.001000) can0 18FF1000#5D60000000000000 R\n";
    let (lines, skips) = parse_candump(Path::new("a.log"), log, known).unwrap();
    assert_eq!(lines.len(), 3);
    assert_eq!((skips.remote, skips.error), (2, 1));
    assert!(lines[0].frame.is_extended() && lines[0].frame.raw_id() == 0x18FF_1000);
    assert_eq!(lines[1].frame.raw_id(), 0x500);
    assert_eq!(
        lines[1].frame.data().len(),
        12,
        "an FD frame keeps its 12 bytes"
    );
    for (bad, want) in [
        ("(nan) can0 123#00\n", "a.log:1: bad timestamp `(nan)`"),
        ("(inf) can0 123#00\n", "bad timestamp"),
        ("(1.5) can0 123#00\n", "six digits"),
        ("(0.000000) can0 100#€0\n", "a.log:1: bad frame `100#€0`"),
        (
            "(0.000000) can0 1234#00\n",
            "3-digit (11-bit) or 8-digit (29-bit) ID",
        ),
        ("(0.000000) can0 800#00\n", "bad frame"),
        ("(0.000000) can0 123#00 X\n", "bad direction"),
        ("(0.000000) can0\n", "truncated"),
    ] {
        let e = parse_candump(Path::new("a.log"), bad, |_, _| true)
            .unwrap_err()
            .to_string();
        assert!(e.contains(want), "{bad}: {e}");
    }
    let asc = "date Mon Dec 14 10:03:26.000 pm 2026\nbase hex  timestamps absolute\n\
               0.001000 1  18FF1000x       Rx   d 8 5C 60 00 00 00 00 00 00\n\
               0.002000 1  123             Rx   r\n\
               0.003000 1  ErrorFrame\n";
    let (l, s) = parse_asc(Path::new("a.asc"), asc, known).unwrap();
    assert_eq!((l.len(), s.remote, s.error), (1, 1, 1));
    assert!(l[0].frame.is_extended());
}

#[test]
fn exported_logs_play_as_they_are() {
    let (hil, model, text, mut lc) = common::model_and_case("config/hil.toml", "K1");
    let dir = tmp("export");
    session::run_sim(
        &hil,
        model,
        &text,
        Case {
            name: "K1",
            stim: &mut lc,
            ticks: 300,
            record: Some(RecordTo {
                dir: &dir,
                log_iface: "sim0",
                epoch_ns: 1_797_285_806_000_000_000,
            }),
        },
        |_, _| {},
    )
    .unwrap();
    let (rig, n) = common::export_text(&dir, Side::Rig, Some("vcan0"), Format::Log);
    let (emu, m) = common::export_text(&dir, Side::Emulator, None, Format::Log);
    assert_eq!(n, 300 + 3, "RIG_CMD_A every tick, RIG_CMD_B every 100");
    assert!(m > 300);
    for l in rig.lines() {
        // canplayer -I reads `(sec.usec) iface frame`: exactly three fields.
        let f: Vec<&str> = l.split(' ').collect();
        assert_eq!(f.len(), 3, "{l}");
        assert_eq!(f[1], "vcan0");
        assert!(f[2].starts_with("100#") || f[2].starts_with("101#"), "{l}");
    }
    assert!(
        emu.lines().all(|l| l.contains(" sim0 2")),
        "emulator IDs 0x2xx"
    );
    assert!(
        rig.starts_with("(1797285806.000000) vcan0 100#"),
        "{}",
        &rig[..40]
    );
    // What was exported replays into the emulator map with every frame accepted but the
    // first of each message (E2E trusts the second of two in sequence).
    let (lines, _) = parse_candump(Path::new("rig.log"), &rig, |_, _| true).unwrap();
    let model = config::parse(&hil.model_path, &text).unwrap().into_model();
    let mut map = hil.emulator_map(model.as_ref(), model.step_ns()).unwrap();
    let mut inputs = model.default_inputs();
    let mut first = vec![0x100, 0x101];
    for (k, l) in lines.iter().enumerate() {
        let r = map.on_frame(&l.frame, k as u64 * 1_000_000, &mut inputs);
        let id = l.frame.raw_id();
        if let Some(i) = first.iter().position(|&f| f == id) {
            first.remove(i);
            assert!(
                matches!(
                    r,
                    RxOutcome::Rejected {
                        verdict: leafhil::can::e2e::Verdict::NoSequence,
                        ..
                    }
                ),
                "{k}: {r:?}"
            );
        } else {
            assert!(matches!(r, RxOutcome::Accepted { .. }), "{k}: {r:?}");
        }
    }
    // Two traces with one file name get their own record folders.
    let mut used = Vec::new();
    let names: Vec<String> = ["a/K1", "b/K1", "K1", "K2"]
        .iter()
        .map(|p| {
            leafhil::replay::session::unique_name(
                &mut used,
                Path::new(p).file_name().unwrap().to_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(names, ["K1", "K1_2", "K1_3", "K2"]);
    let _ = Mux::Plain;
}
