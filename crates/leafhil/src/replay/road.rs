//! Road load cases: an ISO 8608 random road profile under a truck's axles, as the CSV trace a
//! frame-held multi-post rig plays (one actuator under each axle end).
//!
//! Owns the generation (the standard's harmonic superposition) and the geometry that turns
//! one profile per wheel track into axle-end deflections: the wheelbase delay between axles,
//! the front axle's roll for its spring seats, and a first-order high-pass at the body's
//! bounce frequency — with the frame held, the wavelengths a real body rides along with must
//! not deflect the suspension. Pure and deterministic (a seeded generator, `libm`
//! transcendentals); the CLI writes the rows out.
//!
//! ISO 8608:2016: displacement PSD G_d(n) = G_d(n₀)·(n/n₀)^−w, n₀ = 0.1 cycle/m, w = 2,
//! G_d(n₀) of the class's geometric mean (A 16 … H 262 144 × 10⁻⁶ m³), over 0.011…2.83
//! cycle/m. The profile is Σ √(2·G_d(nᵢ)·Δn)·cos(2π nᵢ x + φᵢ) over equally spaced nᵢ with
//! uniform random phases φᵢ, one independent set per wheel track (the standard gives no
//! cross-track coherence: uncorrelated tracks are the rough end of roll input).

use std::f64::consts::PI;

/// ISO 8608 road classes A…H.
pub(crate) const CLASSES: [(char, f64); 8] = [
    ('A', 16e-6),
    ('B', 64e-6),
    ('C', 256e-6),
    ('D', 1024e-6),
    ('E', 4096e-6),
    ('F', 16384e-6),
    ('G', 65536e-6),
    ('H', 262144e-6),
];

/// Reference spatial frequency n₀ [cycle/m].
pub const N0: f64 = 0.1;
/// The lower end of the standard's band [cycle/m].
pub(crate) const N_MIN: f64 = 0.011;
/// The upper end of the standard's band [cycle/m].
pub(crate) const N_MAX: f64 = 2.83;

/// G_d(n₀) of a class letter \[m³\], or `None`.
pub fn class_gd0(class: char) -> Option<f64> {
    let c = class.to_ascii_uppercase();
    CLASSES.iter().find(|(k, _)| *k == c).map(|(_, g)| *g)
}

/// The class PSD at `n` [cycle/m]: G_d(n₀)·(n/n₀)⁻² \[m³\].
pub(crate) fn psd(gd0: f64, n: f64) -> f64 {
    gd0 * (N0 / n) * (N0 / n)
}

/// A road and the truck driving over it.
#[derive(Debug, Clone, Copy)]
pub struct RoadSpec {
    /// G_d(n₀) \[m³\].
    pub gd0: f64,
    /// Speed [m/s].
    pub speed: f64,
    /// Length of the trace \[s\].
    pub duration: f64,
    /// Sample interval of the trace \[s\].
    pub dt: f64,
    /// Distance of axle 2 behind the front axle \[m\].
    pub axle2_behind: f64,
    /// Distance of axle 3 behind the front axle \[m\].
    pub axle3_behind: f64,
    /// Front spring track (the front springs' seat spacing) \[m\], for the axle's roll.
    pub front_track: f64,
    /// Body bounce frequency \[Hz\]: the high-pass corner; 0 for none.
    pub body_hz: f64,
    /// Fade-in \[s\]: the profile grows from zero under a half-cosine window, so the rig
    /// starts from the design position instead of stepping onto the road (a step would be a
    /// velocity spike for every damper).
    pub ramp: f64,
    /// Harmonics per track.
    pub harmonics: usize,
    /// Seed of the phases: the same seed, the same road.
    pub seed: u64,
}

/// One track's profile: (spatial frequency [cycle/m], amplitude \[m\], phase \[rad\]).
pub struct RoadProfile {
    /// The harmonics that sum to the profile.
    pub terms: Vec<(f64, f64, f64)>,
}

/// SplitMix64: a small, well-mixed generator, so that the trace depends on the seed alone
/// (the road's phases here, a synthetic measurement's noise in [`super::measured`]).
pub(crate) struct SplitMix(pub(crate) u64);
impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1), on a grid of 2⁻⁵³.
    pub(crate) fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

impl RoadProfile {
    /// `harmonics` equally spaced frequencies over the standard's band, amplitudes from the
    /// class PSD, phases from the seeded generator.
    pub fn new(gd0: f64, harmonics: usize, seed: u64) -> Self {
        let mut rng = SplitMix(seed);
        let dn = (N_MAX - N_MIN) / harmonics.max(1) as f64;
        let terms = (0..harmonics)
            .map(|i| {
                let n = N_MIN + (i as f64 + 0.5) * dn;
                (n, (2.0 * psd(gd0, n) * dn).sqrt(), 2.0 * PI * rng.unit())
            })
            .collect();
        Self { terms }
    }

    /// Height at `x` \[m\], each harmonic through the body high-pass at speed `v` first
    /// (gain (f/f_c)/√(1+(f/f_c)²), phase lead atan(f_c/f), f = n·v).
    pub fn height(&self, x: f64, v: f64, body_hz: f64) -> f64 {
        self.terms
            .iter()
            .map(|&(n, a, phi)| {
                let (gain, lead) = if body_hz > 0.0 {
                    let r = n * v / body_hz;
                    (r / libm::sqrt(1.0 + r * r), libm::atan(1.0 / r))
                } else {
                    (1.0, 0.0)
                };
                gain * a * libm::cos(2.0 * PI * n * x + phi + lead)
            })
            .sum()
    }
}

/// The trace's columns: command port, unit.
pub const COLUMNS: [(&str, &str); 8] = [
    ("front.left.z.z_mm", "mm"),
    ("front.right.z.z_mm", "mm"),
    ("front.left.roll.angle_mrad", "mrad"),
    ("front.right.roll.angle_mrad", "mrad"),
    ("rear.axle2.left.z_mm", "mm"),
    ("rear.axle2.right.z_mm", "mm"),
    ("rear.axle3.left.z_mm", "mm"),
    ("rear.axle3.right.z_mm", "mm"),
];

/// Rows of (time \[s\], the [`COLUMNS`] values) for `spec`. The truck starts with its rear
/// axle at x = 0 so that every axle is on the profile from the first sample.
pub fn trace(spec: &RoadSpec) -> Vec<(f64, [f64; 8])> {
    let left = RoadProfile::new(spec.gd0, spec.harmonics, spec.seed);
    let right = RoadProfile::new(spec.gd0, spec.harmonics, spec.seed ^ 0xA5A5_5A5A_0F0F_F0F0);
    let samples = crate::num::saturating_usize((spec.duration / spec.dt).round());
    let h = |p: &RoadProfile, x: f64| p.height(x, spec.speed, spec.body_hz) * 1e3;
    (0..=samples)
        .map(|k| {
            let t = k as f64 * spec.dt;
            let w = if t < spec.ramp {
                0.5 * (1.0 - libm::cos(PI * t / spec.ramp))
            } else {
                1.0
            };
            let h = |p: &RoadProfile, x: f64| w * h(p, x);
            let x1 = spec.axle3_behind + spec.speed * t;
            let (fl, fr) = (h(&left, x1), h(&right, x1));
            let roll = (fl - fr) / spec.front_track; // mm/m = mrad
            let x2 = x1 - spec.axle2_behind;
            let x3 = x1 - spec.axle3_behind;
            (
                t,
                [
                    fl,
                    fr,
                    roll,
                    roll,
                    h(&left, x2),
                    h(&right, x2),
                    h(&left, x3),
                    h(&right, x3),
                ],
            )
        })
        .collect()
}

/// The trace as CSV in the format [`super::trace::CsvTrace`] reads, with a header comment
/// saying how it was made.
pub fn csv(spec: &RoadSpec, class: char, rows: &[(f64, [f64; 8])]) -> String {
    let mut s = format!(
        "# ISO 8608 class {class} road (G_d(n0) = {:.0}e-6 m^3 at n0 = 0.1 cycle/m, w = 2, \
         {} harmonics over 0.011..2.83 cycle/m, seed {}), {:.1} km/h, left and right tracks \
         independent; axles 2 and 3 {:.2} m and {:.2} m behind the front axle (the wheelbase \
         delay), front spring track {:.2} m, high-passed at the body bounce {:.2} Hz (the \
         frame is held), faded in over {:.1} s. Made by `leafhil road`.\n",
        spec.gd0 * 1e6,
        spec.harmonics,
        spec.seed,
        spec.speed * 3.6,
        spec.axle2_behind,
        spec.axle3_behind,
        spec.front_track,
        spec.body_hz,
        spec.ramp
    );
    s.push_str("time [s]");
    for (name, unit) in COLUMNS {
        s.push_str(&format!(",{name} [{unit}]"));
    }
    s.push('\n');
    for (t, v) in rows {
        s.push_str(&format!("{t:.3}"));
        for x in v {
            s.push_str(&format!(",{x:.3}"));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_step_by_four_in_psd() {
        for w in CLASSES.windows(2) {
            assert_eq!(w[1].1 / w[0].1, 4.0);
        }
        assert_eq!(class_gd0('d'), Some(1024e-6));
        assert_eq!(class_gd0('Z'), None);
    }
}
