//! A spring inside a closed loop through a rig, in virtual time: a mass on the emulated spring,
//! driven by a load case, with the spring's force applied by an actuator that answers late
//! (a pure delay: the rig's cycle, the CAN frames, the emulator's cycle) and slowly (a servo
//! of finite bandwidth), read back by a load cell with noise.
//!
//! It measures what the loop does to the spring the rig feels: the hysteresis energy the rig
//! records per cycle of motion, ∮ F_applied dz, against the spring's own, ∮ F dz of a second,
//! uncompensated instance of the spring stepped on the true motion without delay. A delay τ
//! turns part of a stiffness k into a negative damping k·τ: the loop adds energy the spring
//! never would, and past some delay the motion grows.
//!
//! Owns the plant's dynamics and the energy bookkeeping. Pure computation over two
//! [`Model`]s; no I/O, no clock: the same inputs give the same bits.

use crate::Model;

/// The rig around the spring.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    /// The mass on the spring \[kg\].
    pub mass_kg: f64,
    /// The pure delay between the emulator's force and the actuator's command \[s\], rounded
    /// to whole model steps.
    pub delay_s: f64,
    /// The actuator's bandwidth (a first-order lag) \[Hz\]; 0 for an ideal actuator.
    pub servo_hz: f64,
    /// The load cell's noise, the standard deviation of a uniform error \[N\].
    pub noise_n: f64,
    /// The load case: a force on the mass A·sin(2π f t) of this amplitude \[N\]…
    pub amplitude_n: f64,
    /// …and frequency \[Hz\].
    pub frequency_hz: f64,
    /// How long to run \[s\].
    pub duration_s: f64,
    /// The noise's seed.
    pub seed: u64,
}

/// What a closed-loop run showed, over the whole cycles of its second half (the first is the
/// transient).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopEnergy {
    /// Whole cycles of the load case measured.
    pub cycles: u32,
    /// The hysteresis energy the rig recorded per cycle, ∮ F_applied dz \[J\] (negative: the
    /// loop fed the mass).
    pub rig_j: f64,
    /// The spring's own hysteresis energy per cycle on the same motion, ∮ F dz \[J\].
    pub spring_j: f64,
    /// The energy the loop added per cycle, `spring_j − rig_j` \[J\].
    pub added_j: f64,
    /// The largest deflection from the design position in the first and the last measured
    /// cycle \[mm\].
    pub peak_mm: (f64, f64),
    /// When the motion grew without bound (past a metre) or the spring's step failed \[s\];
    /// `None` if it never did.
    pub diverged_at_s: Option<f64>,
}

impl LoopEnergy {
    /// The added energy as a share of the spring's own (0 when the loop is true; infinite
    /// when the motion diverged).
    pub fn added_share(&self) -> f64 {
        if self.diverged_at_s.is_some() {
            f64::INFINITY
        } else {
            self.added_j / self.spring_j
        }
    }

    /// Stable: not diverged, and the last cycle's peak within 10 % of the first's.
    pub fn stable(&self) -> bool {
        self.diverged_at_s.is_none() && self.peak_mm.1 <= 1.1 * self.peak_mm.0
    }
}

/// Why a closed-loop run could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LoopError {
    /// A model lacks the vertical ports the plant drives and reads.
    #[error("the model has no `{0}` port: the plant drives `z.z_mm` and reads `z.fz_n`")]
    NoPort(&'static str),
    /// A plant parameter is out of range.
    #[error("plant {name} = {value}: {reason}")]
    Parameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// Why not.
        reason: &'static str,
    },
}

/// The vertical ports: (`z.z_mm` input, `z.fz_n` output) of `m`.
fn ports(m: &dyn Model) -> Result<(usize, usize), LoopError> {
    Ok((
        m.input_index("z.z_mm").ok_or(LoopError::NoPort("z.z_mm"))?,
        m.output_index("z.fz_n")
            .ok_or(LoopError::NoPort("z.fz_n"))?,
    ))
}

impl Plant {
    fn check(&self) -> Result<(), LoopError> {
        let bad = |name, value, reason| {
            Err(LoopError::Parameter {
                name,
                value,
                reason,
            })
        };
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.mass_kg) {
            return bad("mass_kg", self.mass_kg, "must be > 0");
        }
        if !(self.delay_s.is_finite() && (0.0..=1.0).contains(&self.delay_s)) {
            return bad("delay_s", self.delay_s, "must be 0 … 1 s");
        }
        if !(self.servo_hz.is_finite() && self.servo_hz >= 0.0) {
            return bad("servo_hz", self.servo_hz, "must be ≥ 0 (0: ideal)");
        }
        if !(self.noise_n.is_finite() && self.noise_n >= 0.0) {
            return bad("noise_n", self.noise_n, "must be ≥ 0");
        }
        if !positive(self.frequency_hz) {
            return bad("frequency_hz", self.frequency_hz, "must be > 0");
        }
        if !(positive(self.duration_s) && self.duration_s <= 3600.0) {
            return bad(
                "duration_s",
                self.duration_s,
                "must be > 0, at most an hour",
            );
        }
        if !self.amplitude_n.is_finite() {
            return bad("amplitude_n", self.amplitude_n, "must be finite");
        }
        Ok(())
    }

    /// Runs `model` (the emulator, compensated or not) in the loop, with `reference` (the
    /// same spring, uncompensated) stepped on the true motion, both from their design
    /// position.
    pub fn run(
        &self,
        model: &mut dyn Model,
        reference: &mut dyn Model,
    ) -> Result<LoopEnergy, LoopError> {
        self.check()?;
        let (zi, fo) = ports(model)?;
        let (rzi, rfo) = ports(reference)?;
        let dt = model.step_ns() as f64 * 1e-9;
        let steps = crate::num::saturating_usize((self.duration_s / dt).round());
        let delay = crate::num::saturating_usize((self.delay_s / dt).round());
        let period = crate::num::saturating_usize((1.0 / (self.frequency_hz * dt)).round()).max(1);
        let (mut inp, mut out) = (model.default_inputs(), vec![0.0; model.outputs().len()]);
        let (mut rinp, mut rout) = (
            reference.default_inputs(),
            vec![0.0; reference.outputs().len()],
        );
        // The design load: the force at the design position, which the load case rides on.
        model.step(&inp, &mut out);
        reference.step(&rinp, &mut rout);
        let f0 = out[fo];
        let mut line = vec![f0; delay + 1];
        let alpha = if self.servo_hz > 0.0 {
            1.0 - crate::detmath::exp(-2.0 * std::f64::consts::PI * self.servo_hz * dt)
        } else {
            1.0
        };
        let (mut z, mut v, mut f_act) = (0.0f64, 0.0f64, f0);
        let mut noise = Noise(self.seed | 1);
        let first = (steps / 2).div_ceil(period) * period;
        let cycles = (steps - first.min(steps)) / period;
        let end = first + cycles * period;
        let (mut rig_w, mut ref_w) = (0.0, 0.0);
        let mut peaks = (0.0f64, 0.0f64);
        let mut diverged_at_s = None;
        for k in 0..end {
            let z_mm = z * 1e3;
            inp[zi] = z_mm;
            rinp[rzi] = z_mm;
            let ok = model.step(&inp, &mut out).ok() && reference.step(&rinp, &mut rout).ok();
            if !ok || !z.is_finite() || z.abs() > 1.0 {
                diverged_at_s = Some(k as f64 * dt);
                break;
            }
            // The force the emulator sent `delay` steps ago reaches the actuator now: a ring of
            // `delay + 1` forces, the oldest the one after this step's.
            line[k % (delay + 1)] = out[fo];
            f_act += alpha * (line[(k + 1) % (delay + 1)] - f_act);
            let f_cell = f_act + self.noise_n * noise.uniform();
            let t = k as f64 * dt;
            let f_ext =
                self.amplitude_n * libm::sin(2.0 * std::f64::consts::PI * self.frequency_hz * t);
            // Up is compression: the spring pushes the mass down by what it carries above its
            // design load.
            let a = (f_ext - (f_act - f0)) / self.mass_kg;
            v += a * dt;
            let dz = v * dt;
            if k >= first {
                rig_w += (f_cell - f0) * dz;
                ref_w += (rout[rfo] - f0) * dz;
                let c = (k - first) / period;
                if c == 0 {
                    peaks.0 = peaks.0.max(z_mm.abs());
                }
                if c + 1 == cycles {
                    peaks.1 = peaks.1.max(z_mm.abs());
                }
            }
            z += dz;
        }
        let n = f64::from(u32::try_from(cycles.max(1)).unwrap_or(u32::MAX));
        let (rig_j, spring_j) = (rig_w / n, ref_w / n);
        Ok(LoopEnergy {
            cycles: u32::try_from(cycles).unwrap_or(u32::MAX),
            rig_j,
            spring_j,
            added_j: spring_j - rig_j,
            peak_mm: peaks,
            diverged_at_s,
        })
    }
}

/// A deterministic uniform noise (xorshift64*), the same on every machine.
struct Noise(u64);

impl Noise {
    /// Uniform on ±√3, so that its standard deviation is 1.
    fn uniform(&mut self) -> f64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        let u = (x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
        (2.0 * u - 1.0) * 3f64.sqrt()
    }
}
