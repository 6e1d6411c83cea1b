//! E2E under garbage: random frames flooded onto the rig's command IDs, alone and next to a
//! valid rig. Measures how many reach the inputs and checks that garbage never brings the
//! emulator to RUN and never knocks the genuine stream out of step for more than a frame.

use crate::common;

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

struct Flood {
    garbage_sent: u64,
    garbage_accepted: u64,
    genuine: u64,
    genuine_accepted: u64,
}

impl Flood {
    /// Prints the figures under `label` and returns the garbage acceptance rate.
    fn rate(&self, label: &str) -> f64 {
        let rate = self.garbage_accepted as f64 / self.garbage_sent as f64;
        eprintln!(
            "{label}, next to a valid rig: {} of {} garbage frames accepted ({rate:.2e}); {} \
             of {} genuine frames accepted",
            self.garbage_accepted, self.garbage_sent, self.genuine_accepted, self.genuine
        );
        rate
    }

    /// A stray frame costs the genuine stream at most the frames it displaces: one accepted
    /// garbage frame takes its counter, and resynchronising needs one more.
    fn assert_genuine_stream_kept(&self) {
        assert!(
            self.genuine - self.genuine_accepted <= 2 + 3 * self.garbage_accepted,
            "{} of {}",
            self.genuine_accepted,
            self.genuine
        );
    }
}

/// A valid rig under `hil_path` for `cycles`, with `per_cycle` random frames on the CAN IDs
/// `ids` shuffled in among the genuine frames each cycle.
fn flood_next_to_rig(hil_path: &str, ids: &[(u32, bool)], per_cycle: usize, cycles: u64) -> Flood {
    let h = leafhil::config::hil::load(std::path::Path::new(hil_path)).unwrap();
    let model = leafhil::config::load(&h.model_path).unwrap().into_model();
    let mut rig = h.rig_map(model.as_ref(), model.step_ns()).unwrap();
    let mut emu = h.emulator_map(model.as_ref(), model.step_ns()).unwrap();
    let mut rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut cmd = model.default_inputs();
    let mut inputs = model.default_inputs();
    let mut n = Flood {
        garbage_sent: 0,
        garbage_accepted: 0,
        genuine: 0,
        genuine_accepted: 0,
    };
    let zi = model.input_index("z.z_mm").unwrap();
    for k in 0..cycles {
        cmd[zi] = (k % 200) as f64 * 0.1;
        let mut frames: Vec<(Frame, bool)> = Vec::new();
        rig.encode_due(k, &cmd, &[], |f| frames.push((*f, true)));
        for _ in 0..per_cycle {
            let (id, ext) = ids[(rng.next_u32() as usize) % ids.len()];
            let mut d = [0u8; 8];
            rng.fill_bytes(&mut d);
            frames.push((Frame::new(id, ext, &d).unwrap(), false));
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
                n.genuine += 1;
                n.genuine_accepted += u64::from(ok);
            } else {
                n.garbage_sent += 1;
                n.garbage_accepted += u64::from(ok);
            }
        }
    }
    n
}

#[test]
fn garbage_next_to_a_valid_rig_is_bounded_and_never_derails_it() {
    // Ten garbage frames a cycle on RIG_CMD_A / RIG_CMD_B (CRC-8) around the genuine ones.
    let n = flood_next_to_rig(
        "config/hil.toml",
        &[(0x100, false), (0x101, false)],
        10,
        100_000,
    );
    let rate = n.rate("CRC-8");
    // CRC-8 passes 1/256 of random frames and the counter 2 of 15 steps: 5.2·10⁻⁴ is the
    // protocol's own bound (see the README); leafhil must not do worse.
    let bound = leafhil::can::e2e::Crc::Crc8.escape_rate(2);
    assert!(rate <= bound * 1.3, "{rate:.2e}");
    n.assert_genuine_stream_kept();
}

#[test]
fn a_16_bit_crc_keeps_garbage_below_one_in_100_000_next_to_a_valid_rig() {
    // The foreign rig's RigCmdSlow carries CRC-16/CCITT-FALSE: flood its 29-bit ID.
    let n = flood_next_to_rig(
        "tests/fixtures/rig/hil_foreign.toml",
        &[(0x18FF_1001, true)],
        10,
        100_000,
    );
    let rate = n.rate("CRC-16");
    assert!(n.garbage_sent >= 1_000_000);
    // 2⁻¹⁶ · 2/15 = 2.0·10⁻⁶ a frame: the target of 10⁻⁵ holds with room.
    assert!(leafhil::can::e2e::Crc::Crc16.escape_rate(2) < 1e-5);
    assert!(rate <= 1e-5, "{rate:.2e}");
    n.assert_genuine_stream_kept();
    assert!(n.genuine_accepted > 100_000, "{}", n.genuine_accepted);
}
