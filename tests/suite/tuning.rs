//! Live tuning (issue 11): a change applied at a cycle boundary reaches the outputs, is an
//! event in the record, and `verify` replays it bit for bit; a record whose event was edited
//! does not verify; the model refuses what is out of range.

use std::path::Path;

use leafhil::model::TuneError;
use leafhil::replay::loadcase::LoadCase;
use leafhil::replay::record;
use leafhil::replay::rig::{RigPlayer, Stimulus};
use leafhil::rt::hil::{Hil, State};
use leafhil::rt::requests::{TuneRequest, tune_channel};

/// The shipped set-up on the in-process bus, recording into `dir`: K1, the rig, the loop
/// (its config text, to be given what it takes), the record's writer, the `z.fz_n` index.
struct Setup {
    text: String,
    lc: LoadCase,
    rig: RigPlayer,
    emu: Hil,
    writer: record::LoopRecordWriter,
    fz: usize,
}

fn setup(dir: &Path) -> Setup {
    let hil = leafhil::config::hil::load(Path::new("config/hil.toml")).unwrap();
    let text = leafhil::config::record_text(&hil.model_path).unwrap();
    let model = leafhil::config::parse(&hil.model_path, &text)
        .unwrap()
        .into_model();
    let _ = std::fs::remove_dir_all(dir);
    let (rec, writer) =
        record::start_loop(dir, &text, model.as_ref(), record::Delivery::Block).unwrap();
    let lc = LoadCase::load(
        Path::new("config/loadcases/K1.toml"),
        &model.input_defaults(),
        1e-3,
    )
    .unwrap();
    let mut nodes = leafhil::can::sim::bus(2, 4096);
    let rig_node = nodes.pop().unwrap();
    let emu_node = nodes.pop().unwrap();
    let rig = RigPlayer::new(
        hil.rig_map(model.as_ref(), model.step_ns()).unwrap(),
        Box::new(rig_node),
        model.default_inputs(),
        model.outputs().len(),
    );
    let fz = model.output_index("z.fz_n").unwrap();
    let map = hil.emulator_map(model.as_ref(), 1_000_000).unwrap();
    let emu = Hil::new(
        model,
        map,
        Box::new(emu_node),
        Box::new(leafhil::rt::MockClock::new(1_000_000_000)),
        hil.loop_settings(1_000_000),
    )
    .with_observer(Box::new(rec));
    Setup {
        text,
        lc,
        rig,
        emu,
        writer,
        fz,
    }
}

/// K1 through the shipped set-up on the in-process bus, recorded, with `changes` (cycle,
/// tunable name, value) sent into the loop; returns the record's folder and the vertical
/// force per cycle.
fn run(name: &str, changes: &[(u64, &str, f64)]) -> (std::path::PathBuf, Vec<f64>, u64) {
    let dir = std::env::temp_dir().join(format!("leafhil-tune-{name}-{}", std::process::id()));
    let s = setup(&dir);
    let tunables = s.emu.model().tunables();
    let (tx, rx) = tune_channel();
    let (mut lc, mut rig, writer, fz) = (s.lc, s.rig, s.writer, s.fz);
    let mut emu = s.emu.with_tunes(rx);
    let mut forces = Vec::new();
    for k in 0..1500u64 {
        for (at, n, v) in changes {
            if *at == k {
                let index = tunables.iter().position(|t| t.name == *n).unwrap();
                tx.send(TuneRequest {
                    index,
                    value: *v,
                    who: 0,
                })
                .unwrap();
            }
        }
        rig.tick(&mut lc as &mut dyn Stimulus, 0);
        emu.cycle();
        forces.push(emu.outputs()[fz]);
    }
    assert_eq!(emu.state(), State::Run);
    let applied = emu.counters().tunes_applied;
    drop(emu.take_observer());
    writer.finish().unwrap();
    (dir, forces, applied)
}

#[test]
fn a_change_reaches_the_force_is_recorded_and_verifies() {
    let (plain, base, _) = run("plain", &[]);
    let (dir, tuned, applied) = run(
        "tuned",
        &[
            (600, "design_load_n", 60_000.0),
            (900, "friction.coulomb_scale", 2.0),
        ],
    );
    assert_eq!(applied, 2);
    // Before the change the runs are the same cycle for cycle; from the first cycle that
    // saw it the preload is 10 kN higher.
    for k in 0..600 {
        assert_eq!(base[k].to_bits(), tuned[k].to_bits(), "cycle {k}");
    }
    for k in 601..900 {
        let d = tuned[k] - base[k];
        assert!((d - 10_000.0).abs() < 600.0, "cycle {k}: +{d} N");
    }
    let events = std::fs::read_to_string(dir.join("events.csv")).unwrap();
    let lines: Vec<&str> = events.lines().collect();
    assert_eq!(lines[0], "cycle,name,old,new,who");
    assert!(
        lines[1].contains(",design_load_n,50000.0,60000.0,api"),
        "{events}"
    );
    assert!(
        lines[2].contains(",friction.coulomb_scale,1.0,2.0,api"),
        "{events}"
    );
    let v = record::verify(&dir).unwrap();
    assert_eq!((v.cycles, v.first_mismatch.clone()), (1500, None));
    // The untuned run's record (an empty events.csv) verifies as before.
    let v0 = record::verify(&plain).unwrap();
    assert_eq!(v0.first_mismatch, None);
    let edited = events.replace(",60000.0,", ",61000.0,");
    std::fs::write(dir.join("events.csv"), edited).unwrap();
    let v = record::verify(&dir).unwrap();
    let m = v.first_mismatch.expect("an edited event does not verify");
    assert!(m.cycle >= 600, "{m:?}");
    let wrong_old = events.replace(",50000.0,", ",40000.0,");
    std::fs::write(dir.join("events.csv"), wrong_old).unwrap();
    let e = match record::verify(&dir) {
        Ok(v) => panic!("verified: {v:?}"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("events.csv:2") && e.contains("design_load_n"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&plain);
}

#[test]
fn tunables_have_ranges_and_the_model_refuses_outside_them() {
    let mut m = leafhil::config::load(Path::new("config/rig_spring.toml"))
        .unwrap()
        .into_model();
    let t = m.tunables();
    let names: Vec<&str> = t.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "design_load_n",
            "friction.coulomb_scale",
            "front.sbump.gap_mm",
            "front.sbump.stiffness_scale"
        ],
        "{t:?}"
    );
    assert_eq!(t[0].value, 50_000.0);
    assert_eq!(t[2].value, 12.0);
    assert_eq!(
        m.set_tunable(1, 11.0),
        Err(TuneError::OutOfRange {
            min: 0.0,
            max: 10.0
        })
    );
    assert_eq!(
        m.set_tunable(1, f64::NAN),
        Err(TuneError::OutOfRange {
            min: 0.0,
            max: 10.0
        })
    );
    assert_eq!(m.set_tunable(9, 1.0), Err(TuneError::Unknown));
    assert_eq!(m.set_tunable(2, 5.0), Ok(12.0));
    assert_eq!(m.tunables()[2].value, 5.0);
    // An assembly lists its parts' under their names and routes a change to its part.
    let mut a = leafhil::config::load(Path::new("config/truck_3axle.toml"))
        .unwrap()
        .into_model();
    let t = a.tunables();
    let i = t
        .iter()
        .position(|t| t.name == "rear.c_m_nm_per_rad")
        .unwrap();
    assert!(t.iter().any(|t| t.name == "front.right.front.sbump.gap_mm"));
    let old = a.set_tunable(i, 1000.0).unwrap();
    assert!((old - 360e3 * 1.96 / 16.0).abs() < 0.01 * old, "{old}");
    assert_eq!(a.tunables()[i].value, 1000.0);
}

/// A geometry change (issue 11): a model rebuilt off the loop from changed config text takes
/// over at a cycle boundary; the record keeps its config (`model_<id>.toml`) and a
/// `model.swap` event, and `verify` rebuilds it there — the run verifies bit for bit; a model
/// with other ports is refused and the old one keeps running.
#[test]
fn a_rebuilt_model_takes_over_at_a_cycle_boundary_and_the_record_verifies() {
    let dir = std::env::temp_dir().join(format!("leafhil-swap-{}", std::process::id()));
    let s = setup(&dir);
    let text = s.text.clone();
    let stiffer = text.replace(
        "thickness_mm = 15, length_mm = 620",
        "thickness_mm = 17, length_mm = 620",
    );
    assert_ne!(stiffer, text);
    std::fs::write(dir.join("model_1.toml"), &stiffer).unwrap();
    let ((stx, srx), (rtx, rrx)) = leafhil::rt::requests::swap_channels();
    let (mut lc, mut rig, writer, fz) = (s.lc, s.rig, s.writer, s.fz);
    let mut emu = s.emu.with_swaps(srx, rtx);
    let build = |t: &str| {
        leafhil::config::parse(Path::new("x.toml"), t)
            .unwrap()
            .into_model()
    };
    let mut forces = Vec::new();
    for k in 0..1500u64 {
        if k == 400 {
            let bogie = std::fs::read_to_string("config/bogie_multi_leaf_12.toml").unwrap();
            stx.send(leafhil::rt::requests::ModelSwap {
                model: build(&bogie),
                id: 9,
                who: 0,
            })
            .unwrap();
        }
        if k == 700 {
            stx.send(leafhil::rt::requests::ModelSwap {
                model: build(&stiffer),
                id: 1,
                who: 0,
            })
            .unwrap();
        }
        rig.tick(&mut lc as &mut dyn Stimulus, 0);
        emu.cycle();
        forces.push(emu.outputs()[fz]);
    }
    let c = emu.counters();
    assert_eq!((c.model_swaps, c.swaps_refused), (1, 1));
    assert_eq!(
        rrx.try_iter().count(),
        2,
        "both the refused and the replaced model came back"
    );
    drop(emu.take_observer());
    writer.finish().unwrap();
    let ev = std::fs::read_to_string(dir.join("events.csv")).unwrap();
    assert!(ev.contains("\n700,model.swap,1,0,api"), "{ev}");
    let v = record::verify(&dir).unwrap();
    assert_eq!((v.cycles, v.first_mismatch), (1500, None));
    // The stiffer stack answers the same deflection with more force than the plain run did.
    let (_, plain, _) = run("swap-plain", &[]);
    let later: f64 = (1000..1400).map(|k| (forces[k] - plain[k]).abs()).sum();
    assert!(later > 1000.0, "{later}");
    for k in 0..700 {
        assert_eq!(forces[k].to_bits(), plain[k].to_bits(), "cycle {k}");
    }
    // Without its config the record cannot be replayed past the swap.
    std::fs::remove_file(dir.join("model_1.toml")).unwrap();
    assert!(record::verify(&dir).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}
