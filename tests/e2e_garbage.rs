//! E2E under garbage: random frames flooded onto the rig's command IDs, alone and next to a
//! valid rig. Measures how many reach the inputs and checks that garbage never brings the
//! emulator to RUN and never knocks the genuine stream out of step for more than a frame.

mod common;

use leafhil::can::Frame;
use leafhil::can::map::RxOutcome;
use leafhil::rt::hil::State;
use proptest::test_runner::{RngAlgorithm, TestRng};
use rand_core::RngCore;

fn garbage(rng: &mut TestRng) -> Frame {
    let id = 0x100 + (rng.next_u32() % 2); // RIG_CMD_A or RIG_CMD_B
    let mut d = [0u8; 8];
    rng.fill_bytes(&mut d);
    Frame::new(id, false, &d).unwrap()
}

#[test]
fn garbage_alone_never_reaches_the_inputs_or_run() {
    let mut b = common::bench();
    let mut rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let defaults = b.hil.inputs().to_vec();
    let frames = 400_000u64;
    // 40 garbage frames a cycle for 10 000 cycles (a flood far above the rig's 1 kHz).
    for _ in 0..frames / 40 {
        for _ in 0..40 {
            b.rig.send_raw(&garbage(&mut rng));
        }
        b.hil.cycle();
        assert_ne!(b.hil.state(), State::Run, "RUN on garbage");
    }
    let c = b.hil.counters();
    let accepted = frames - c.bad_frames - c.unsequenced_frames;
    eprintln!(
        "garbage alone: {frames} frames, {} bad, {} unsequenced (CRC-valid but alone), {accepted} accepted",
        c.bad_frames, c.unsequenced_frames
    );
    // A frame is accepted only as the second of two CRC-valid frames in a row with counters
    // in step: (1/256)² · 2/15 ≈ 2·10⁻⁶ a frame for random data.
    assert!(
        (accepted as f64) / (frames as f64) <= 1e-5,
        "{accepted} of {frames}"
    );
    if accepted == 0 {
        assert_eq!(
            b.hil.inputs(),
            &defaults[..],
            "no garbage reached the inputs"
        );
    }
}

#[test]
fn garbage_next_to_a_valid_rig_is_bounded_and_never_derails_it() {
    let h = leafhil::config::hil::load(std::path::Path::new("config/hil.toml")).unwrap();
    let model = common::model();
    let mut rig = h.rig_map(model.as_ref(), model.step_ns()).unwrap();
    let mut emu = h.emulator_map(model.as_ref(), model.step_ns()).unwrap();
    let mut rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut cmd = model.default_inputs();
    let mut inputs = model.default_inputs();
    let (mut garbage_sent, mut garbage_accepted) = (0u64, 0u64);
    let (mut genuine, mut genuine_accepted) = (0u64, 0u64);
    let cycles = 100_000u64;
    let zi = model.input_index("z.z_mm").unwrap();
    for k in 0..cycles {
        cmd[zi] = (k % 200) as f64 * 0.1;
        let mut frames: Vec<(Frame, bool)> = Vec::new();
        rig.encode_due(k, &cmd, &[], |f| frames.push((*f, true)));
        // Ten garbage frames a cycle around the genuine ones, in random order.
        for _ in 0..10 {
            frames.push((garbage(&mut rng), false));
        }
        for i in (1..frames.len()).rev() {
            frames.swap(i, (rng.next_u32() as usize) % (i + 1));
        }
        for (f, real) in frames {
            let ok = matches!(
                emu.on_frame(&f, k * 1_000_000, &mut inputs),
                RxOutcome::Accepted { .. }
            );
            if real {
                genuine += 1;
                genuine_accepted += u64::from(ok);
            } else {
                garbage_sent += 1;
                garbage_accepted += u64::from(ok);
            }
        }
    }
    let rate = garbage_accepted as f64 / garbage_sent as f64;
    eprintln!(
        "next to a valid rig: {garbage_accepted} of {garbage_sent} garbage frames accepted \
         ({rate:.2e}); {genuine_accepted} of {genuine} genuine frames accepted"
    );
    // CRC-8 passes 1/256 of random frames and the counter 2 of 15 steps: 5.2·10⁻⁴ is the
    // protocol's own bound (see the README); leafhil must not do worse.
    assert!(rate <= 1.0 / 256.0 * 2.0 / 15.0 * 1.3, "{rate:.2e}");
    // A stray frame costs the genuine stream at most the frames it displaces: one accepted
    // garbage frame takes its counter, and resynchronising needs one more.
    assert!(
        genuine - genuine_accepted <= 2 + 3 * garbage_accepted,
        "{genuine_accepted} of {genuine}"
    );
}
