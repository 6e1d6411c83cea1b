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
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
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
        self.run_with(model, reference, |_, _| {})
    }

    /// [`Self::run`], handing `on_step` the plant after each step with the reference
    /// spring's force \[N\] on that step's deflection (to draw the hysteresis loops).
    pub fn run_with(
        &self,
        model: &mut dyn Model,
        reference: &mut dyn Model,
        mut on_step: impl FnMut(&PlantState, f64),
    ) -> Result<LoopEnergy, LoopError> {
        self.check()?;
        let (zi, fo) = ports(model)?;
        let (rzi, rfo) = ports(reference)?;
        let dt = model.step_ns() as f64 * 1e-9;
        let (mut inp, mut out) = (model.default_inputs(), vec![0.0; model.outputs().len()]);
        let (mut rinp, mut rout) = (
            reference.default_inputs(),
            vec![0.0; reference.outputs().len()],
        );
        // The design load: the force at the design position, which the load case rides on.
        model.step(&inp, &mut out);
        reference.step(&rinp, &mut rout);
        let mut st = PlantState::new(self, dt, out[fo])?;
        // An adaptive compensator reads the load cell (`measured.z.fz_n`).
        let cell = model.input_index("measured.z.fz_n");
        while !st.done() {
            let z_mm = st.z_mm();
            inp[zi] = z_mm;
            rinp[rzi] = z_mm;
            if let Some(c) = cell {
                inp[c] = st.cell_n();
            }
            let ok = model.step(&inp, &mut out).ok() && reference.step(&rinp, &mut rout).ok();
            if st.step(out[fo], rout[rfo], ok) {
                on_step(&st, rout[rfo]);
            }
        }
        Ok(st.energy())
    }
}

/// The plant stepped one model step at a time, for a rig that closes the loop through a bus
/// (the emulator's force arrives in a frame): what [`Plant::run`] does, bit for bit, with the
/// two springs stepped by the caller.
#[derive(Debug, Clone)]
pub struct PlantState {
    plant: Plant,
    /// The step \[s\].
    dt: f64,
    /// The design load \[N\].
    f0: f64,
    /// The delay line: a ring of `delay + 1` forces.
    line: Vec<f64>,
    /// The servo's first-order gain a step.
    alpha: f64,
    /// Deflection \[m\], velocity \[m/s\], the actuator's force \[N\].
    z: f64,
    v: f64,
    f_act: f64,
    noise: Noise,
    /// Steps taken.
    k: usize,
    /// Steps a load cycle; the first measured step; whole cycles measured; the last step.
    period: usize,
    first: usize,
    cycles: usize,
    end: usize,
    /// ∮ (F_cell − F0) dz and ∮ (F_ref − F0) dz over the measured cycles \[J\].
    rig_w: f64,
    ref_w: f64,
    peaks: (f64, f64),
    diverged_at_s: Option<f64>,
    /// The load cell's last reading \[N\].
    cell: f64,
    /// The deflection the last step was taken on \[m\].
    z_stepped: f64,
}

impl PlantState {
    /// The plant at rest at the design position, carrying the design load `f0` \[N\], stepped
    /// every `dt` \[s\] (its parameters checked).
    pub fn new(plant: &Plant, dt: f64, f0: f64) -> Result<Self, LoopError> {
        plant.check()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(LoopError::Parameter {
                name: "step",
                value: dt,
                reason: "must be > 0 s",
            });
        }
        let steps = crate::num::saturating_usize((plant.duration_s / dt).round());
        let delay = crate::num::saturating_usize((plant.delay_s / dt).round());
        let period = crate::num::saturating_usize((1.0 / (plant.frequency_hz * dt)).round()).max(1);
        let alpha = if plant.servo_hz > 0.0 {
            1.0 - crate::detmath::exp(-2.0 * std::f64::consts::PI * plant.servo_hz * dt)
        } else {
            1.0
        };
        let first = (steps / 2).div_ceil(period) * period;
        let cycles = (steps - first.min(steps)) / period;
        Ok(Self {
            plant: *plant,
            dt,
            f0,
            line: vec![f0; delay + 1],
            alpha,
            z: 0.0,
            v: 0.0,
            f_act: f0,
            noise: Noise(plant.seed | 1),
            k: 0,
            period,
            first,
            cycles,
            end: first + cycles * period,
            rig_w: 0.0,
            ref_w: 0.0,
            peaks: (0.0, 0.0),
            diverged_at_s: None,
            cell: f0,
            z_stepped: 0.0,
        })
    }

    /// The deflection the rig commands this step \[mm\].
    pub fn z_mm(&self) -> f64 {
        self.z * 1e3
    }

    /// What the load cell read over the last step: the actuator's force, with its noise
    /// \[N\] (the design load before the first step).
    pub fn cell_n(&self) -> f64 {
        self.cell
    }

    /// Steps taken.
    pub fn step_index(&self) -> usize {
        self.k
    }

    /// Steps a cycle of the load case, and the first step of the measured cycles.
    pub fn cycle_steps(&self) -> (usize, usize) {
        (self.period, self.first)
    }

    /// The deflection the last step was taken on \[mm\] (the one its forces answer).
    pub fn stepped_z_mm(&self) -> f64 {
        self.z_stepped * 1e3
    }

    /// The design load \[N\].
    pub fn design_load_n(&self) -> f64 {
        self.f0
    }

    /// Steps the run takes: the transient and the whole measured cycles.
    pub fn steps(&self) -> usize {
        self.end
    }

    /// Every step taken, or the motion diverged.
    pub fn done(&self) -> bool {
        self.k >= self.end || self.diverged_at_s.is_some()
    }

    /// One step on the deflection [`Self::z_mm`]: `f` the emulator's force answering it, `f_ref`
    /// the reference spring's, `ok` whether both steps succeeded. `false` once the motion
    /// diverged (past a metre, or a failed step).
    pub fn step(&mut self, f: f64, f_ref: f64, ok: bool) -> bool {
        let k = self.k;
        let z_mm = self.z * 1e3;
        if !ok || !self.z.is_finite() || self.z.abs() > 1.0 {
            self.diverged_at_s = Some(k as f64 * self.dt);
            return false;
        }
        // The force the emulator sent `delay` steps ago reaches the actuator now: a ring of
        // `delay + 1` forces, the oldest the one after this step's.
        let d = self.line.len();
        self.line[k % d] = f;
        self.f_act += self.alpha * (self.line[(k + 1) % d] - self.f_act);
        let p = &self.plant;
        let f_cell = self.f_act + p.noise_n * self.noise.uniform();
        self.cell = f_cell;
        let t = k as f64 * self.dt;
        let f_ext = p.amplitude_n * libm::sin(2.0 * std::f64::consts::PI * p.frequency_hz * t);
        // Up is compression: the spring pushes the mass down by what it carries above its
        // design load.
        let a = (f_ext - (self.f_act - self.f0)) / p.mass_kg;
        self.v += a * self.dt;
        let dz = self.v * self.dt;
        if k >= self.first {
            self.rig_w += (f_cell - self.f0) * dz;
            self.ref_w += (f_ref - self.f0) * dz;
            let c = (k - self.first) / self.period;
            if c == 0 {
                self.peaks.0 = self.peaks.0.max(z_mm.abs());
            }
            if c + 1 == self.cycles {
                self.peaks.1 = self.peaks.1.max(z_mm.abs());
            }
        }
        self.z_stepped = self.z;
        self.z += dz;
        self.k += 1;
        true
    }

    /// What the run showed so far, over the measured cycles.
    pub fn energy(&self) -> LoopEnergy {
        let cycles = self.cycles;
        let n = f64::from(u32::try_from(cycles.max(1)).unwrap_or(u32::MAX));
        let (rig_j, spring_j) = (self.rig_w / n, self.ref_w / n);
        LoopEnergy {
            cycles: u32::try_from(cycles).unwrap_or(u32::MAX),
            rig_j,
            spring_j,
            added_j: spring_j - rig_j,
            peak_mm: self.peaks,
            diverged_at_s: self.diverged_at_s,
        }
    }
}

/// A deterministic uniform noise (xorshift64*), the same on every machine.
#[derive(Debug, Clone)]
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
