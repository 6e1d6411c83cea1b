//! `leafhil road`: an ISO 8608 road under the triple-axle truck, as a CSV trace for
//! `leafhil replay` (see [`leafhil::replay::road`]).

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;

use leafhil::replay::road::{self, RoadSpec};

#[derive(Debug, Args)]
pub struct RoadArgs {
    /// ISO 8608 class, A (smooth) … H; D is a broken dirt road.
    #[arg(long, default_value = "D")]
    pub class: char,
    /// Speed [km/h].
    #[arg(long, default_value_t = 15.0)]
    pub speed_kmh: f64,
    /// Length [s].
    #[arg(long, default_value_t = 20.0)]
    pub duration_s: f64,
    /// Sample interval [ms] (the replay interpolates to the loop's cycle).
    #[arg(long, default_value_t = 5.0)]
    pub sample_ms: f64,
    /// Front axle to axle 2 [mm].
    #[arg(long, default_value_t = 3100.0)]
    pub axle2_mm: f64,
    /// Front axle to axle 3 [mm] (axle 2 plus the bogie's axle spacing, l_b).
    #[arg(long, default_value_t = 4500.0)]
    pub axle3_mm: f64,
    /// Front spring track [mm].
    #[arg(long, default_value_t = 900.0)]
    pub front_track_mm: f64,
    /// Body bounce frequency [Hz]: longer waves than it are ridden along with by the body,
    /// so they are filtered out of the suspension's deflection (first order). 0: none.
    #[arg(long, default_value_t = 1.5)]
    pub body_hz: f64,
    /// Fade-in [s] from the design position onto the road (half-cosine).
    #[arg(long, default_value_t = 1.0)]
    pub ramp_s: f64,
    /// Harmonics per wheel track.
    #[arg(long, default_value_t = 2000)]
    pub harmonics: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output CSV.
    #[arg(short, long)]
    pub out: PathBuf,
}

pub fn run(a: RoadArgs) -> anyhow::Result<()> {
    let gd0 = road::class_gd0(a.class)
        .with_context(|| format!("--class {}: ISO 8608 classes are A…H", a.class))?;
    let checks = [
        ("--speed-kmh", a.speed_kmh, 0.1, 200.0),
        ("--duration-s", a.duration_s, 0.01, 3600.0),
        ("--sample-ms", a.sample_ms, 0.1, 100.0),
        ("--axle2-mm", a.axle2_mm, 100.0, 20_000.0),
        ("--axle3-mm", a.axle3_mm, 100.0, 20_000.0),
        ("--front-track-mm", a.front_track_mm, 100.0, 5_000.0),
        ("--body-hz", a.body_hz, 0.0, 20.0),
        ("--ramp-s", a.ramp_s, 0.0, 60.0),
    ];
    for (name, v, lo, hi) in checks {
        if !(v.is_finite() && (lo..=hi).contains(&v)) {
            bail!("{name} {v}: must be within {lo}…{hi}");
        }
    }
    if a.axle3_mm < a.axle2_mm {
        bail!(
            "--axle3-mm {} is ahead of --axle2-mm {}",
            a.axle3_mm,
            a.axle2_mm
        );
    }
    if !(1..=100_000).contains(&a.harmonics) {
        bail!("--harmonics {}: must be 1…100000", a.harmonics);
    }
    // Each sample sums every harmonic at six axle ends: bound the work (about a minute).
    let samples = a.duration_s / (a.sample_ms * 1e-3);
    let work = samples * a.harmonics as f64 * 6.0;
    if work > 3e9 {
        bail!(
            "--duration-s {} at --sample-ms {} with --harmonics {}: {:.1e} harmonic evaluations, \
             more than 3e9; take fewer harmonics, a longer sample interval or a shorter road",
            a.duration_s,
            a.sample_ms,
            a.harmonics,
            work
        );
    }
    let spec = RoadSpec {
        gd0,
        speed: a.speed_kmh / 3.6,
        duration: a.duration_s,
        dt: a.sample_ms * 1e-3,
        axle2_behind: a.axle2_mm * 1e-3,
        axle3_behind: a.axle3_mm * 1e-3,
        front_track: a.front_track_mm * 1e-3,
        body_hz: a.body_hz,
        ramp: a.ramp_s,
        harmonics: a.harmonics,
        seed: a.seed,
    };
    let rows = road::trace(&spec);
    let text = road::csv(&spec, a.class.to_ascii_uppercase(), &rows);
    std::fs::write(&a.out, text).with_context(|| format!("writing {}", a.out.display()))?;
    let range = |i: usize| {
        rows.iter()
            .map(|r| r.1[i])
            .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)))
    };
    let (lo, hi) = range(4);
    println!(
        "{}: {} rows, axle 2 left deflection {lo:.1} … {hi:.1} mm",
        a.out.display(),
        rows.len()
    );
    Ok(())
}
