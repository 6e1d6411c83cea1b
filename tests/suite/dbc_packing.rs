//! DBC packing: round trips and property tests against an independent reference (whole-payload
//! integer shifts), as opendbc tests its packer; the shipped DBC's layout rules.

use std::path::Path;

use leafhil::can::dbc::{ByteOrder, Database, Signal, ValueType};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn runner() -> TestRunner {
    TestRunner::new_with_rng(
        Config {
            cases: 2000,
            ..Config::default()
        },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    )
}

fn signal(
    start: u16,
    size: u8,
    order: ByteOrder,
    signed: bool,
    factor: f64,
    offset: f64,
) -> Signal {
    let vt = if signed {
        ValueType::Signed
    } else {
        ValueType::Unsigned
    };
    let mut s = Signal::new("S", start, size, order, vt);
    s.factor = factor;
    s.offset = offset;
    s
}

/// A signal that fits in 8 bytes, in either byte order.
fn any_signal() -> impl Strategy<Value = Signal> {
    (1u8..=64, any::<bool>(), any::<bool>(), 0u16..64).prop_map(|(size, motorola, signed, s)| {
        if motorola {
            // MSB position such that size bits fit before the end of byte 7 (BE linear index).
            let max_be_msb = 64 - size as u16;
            let be_msb = s % (max_be_msb + 1);
            let start = (be_msb / 8) * 8 + (7 - be_msb % 8);
            signal(start, size, ByteOrder::Motorola, signed, 1.0, 0.0)
        } else {
            let start = s % (64 - size as u16 + 1);
            signal(start, size, ByteOrder::Intel, signed, 1.0, 0.0)
        }
    })
}

fn mask(size: u8) -> u64 {
    if size == 64 {
        u64::MAX
    } else {
        (1u64 << size) - 1
    }
}

/// Reference unpacking by whole-payload shifts.
fn reference(s: &Signal, d: &[u8; 8]) -> u64 {
    match s.order {
        ByteOrder::Intel => (u64::from_le_bytes(*d) >> s.start_bit) & mask(s.size),
        ByteOrder::Motorola => {
            let be_msb = (s.start_bit / 8) * 8 + (7 - s.start_bit % 8);
            let be_lsb = be_msb + s.size as u16 - 1;
            (u64::from_be_bytes(*d) >> (63 - be_lsb)) & mask(s.size)
        }
    }
}

#[test]
fn raw_roundtrip_matches_reference_and_leaves_other_bits() {
    runner()
        .run(
            &(any_signal(), any::<u64>(), any::<[u8; 8]>()),
            |(s, raw, bg)| {
                let raw = raw & mask(s.size);
                let mut d = bg;
                s.set_raw(&mut d, raw);
                prop_assert_eq!(s.get_raw(&d), raw);
                prop_assert_eq!(reference(&s, &d), raw);
                // Bits outside the signal are untouched.
                let m = s.mask()[0];
                let (a, b) = (u64::from_le_bytes(d), u64::from_le_bytes(bg));
                prop_assert_eq!(a & !m, b & !m);
                prop_assert_eq!(m.count_ones(), s.size as u32);
                Ok(())
            },
        )
        .unwrap();
}

#[test]
fn physical_roundtrip_with_factor_offset_and_sign() {
    let strat = (
        any_signal(),
        -1e3f64..1e3,
        prop::sample::select(vec![0.01, 0.1, 0.5, 1.0, 5.0, 2.0]),
        0.0f64..1.0,
    );
    runner()
        .run(&strat, |(mut s, offset, factor, frac)| {
            s.factor = factor;
            s.offset = offset.round();
            let (lo, hi) = s.raw_range();
            let (lo, hi) = (lo.max(-(1 << 50)) as f64, hi.min(1 << 50) as f64);
            let raw = (lo + frac * (hi - lo)).floor();
            let v = raw * factor + s.offset;
            let mut d = [0u8; 8];
            prop_assert!(!s.encode(&mut d, v), "in range must not clamp");
            let (back, clamped) = s.decode(&d);
            prop_assert!(!clamped);
            prop_assert!(
                (back - v).abs() <= 1e-9 * v.abs().max(1.0),
                "{} vs {}",
                back,
                v
            );
            // Past the raw range it clamps to the end and says so.
            let mut d2 = [0u8; 8];
            prop_assert!(s.encode(
                &mut d2,
                (hi + 10.0) * factor * 2.0 + s.offset.abs() * 4.0 + 1e20
            ));
            Ok(())
        })
        .unwrap();
}

#[test]
fn shipped_dbc_loads_with_units_ranges_and_comments() {
    let db = Database::load(Path::new("dbc/leafhil.dbc")).unwrap();
    assert_eq!(db.messages.len(), 8);
    for m in &db.messages {
        assert!(m.comment.is_some(), "{} has a comment", m.name);
        assert!(m.cycle.ms().is_some(), "{} has a cycle time", m.name);
        for s in &m.signals {
            assert!(s.comment.is_some(), "{}.{} has a comment", m.name, s.name);
            assert!(s.min < s.max, "{}.{} has a range", m.name, s.name);
        }
    }
    let eyes = db.message("EMU_EYES").unwrap();
    assert!(eyes.multiplexor().is_some());
    let b = db.message("RIG_CMD_B").unwrap();
    assert!(b.signals.iter().all(|s| s.order == ByteOrder::Motorola));
}

#[test]
fn overlapping_signals_and_oversized_dlc_are_defects_of_their_message() {
    let base = std::fs::read_to_string("dbc/leafhil.dbc").unwrap();
    let line = base
        .lines()
        .position(|l| l.contains(" SG_ BRAKE_X_MM : 16|16@1-"))
        .unwrap()
        + 1;
    let defect = |text: &str| {
        let db = Database::parse(Path::new("bad.dbc"), text).unwrap();
        let m = db.message("EMU_FORCE").unwrap();
        assert!(
            db.messages
                .iter()
                .filter(|o| o.name != "EMU_FORCE")
                .all(|o| o.defects.is_empty()),
            "the other messages stay clean"
        );
        m.defects.clone()
    };
    let d = defect(&base.replace(" SG_ BRAKE_X_MM : 16|16@1-", " SG_ BRAKE_X_MM : 8|16@1-"));
    assert_eq!(d.len(), 1, "{d:?}");
    assert_eq!(d[0].line, line);
    assert!(
        d[0].text.contains("BRAKE_X_MM") && d[0].text.contains("share bits"),
        "{d:?}"
    );
    let d = defect(&base.replace(" SG_ BRAKE_X_MM : 16|16@1-", " SG_ BRAKE_X_MM : 40|16@1-"));
    assert_eq!(d[0].line, line);
    assert!(
        d[0].text.contains("reaches byte 7") && d[0].text.contains("5 bytes long"),
        "{d:?}"
    );
    let e = Database::parse(
        Path::new("bad.dbc"),
        "VERSION \"\"\nBO_ 1 X: 8 Y\n SG_ broken",
    )
    .unwrap_err()
    .to_string();
    assert!(e.starts_with("bad.dbc:3: DBC syntax"), "{e}");
}
