//! A spring inside a closed loop through a rig, before a rig is at hand: a mass on the
//! emulated spring, driven near its resonance, the spring's force applied a delay later by a
//! servo of finite bandwidth. Prints, per loop delay, the energy the loop adds per cycle as a
//! share of the spring's own hysteresis energy, and whether the motion stayed bounded —
//! without compensation, with each polynomial extrapolation order over the known delay, and
//! with the adaptive quadratic that estimates the delay from the load cell as it runs.
//!
//! `cargo run --release --example closed_loop [SPRING.toml] [MASS_KG] [HZ]` (default: the
//! shipped rig spring on 100 kg driven at 12 Hz).

use std::path::PathBuf;

use leafhil::config;
use leafhil::model::closed_loop::Plant;
use leafhil::model::compensate::{AdaptDef, Compensated, CompensationDef};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args_os().skip(1);
    let path = args
        .next()
        .map_or_else(|| PathBuf::from("config/rig_spring.toml"), PathBuf::from);
    let mut num = |default: f64| -> Result<f64, std::num::ParseFloatError> {
        args.next()
            .map_or(Ok(default), |a| a.to_string_lossy().parse())
    };
    let mass_kg = num(100.0)?;
    let frequency_hz = num(12.0)?;
    let build = || config::load(&path).map(config::Built::into_model);
    let plant = |delay_ms: f64| Plant {
        mass_kg,
        delay_s: delay_ms * 1e-3,
        servo_hz: 0.0,
        noise_n: 0.0,
        amplitude_n: 3000.0,
        frequency_hz,
        duration_s: 6.0,
        seed: 1,
    };
    println!(
        "{} on {mass_kg} kg, driven at {frequency_hz} Hz:",
        path.display()
    );
    println!("delay ms  compensation   added/own   peak mm first→last   stable");
    for delay_ms in [0.0, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0] {
        // Order 4 here: the adaptive quadratic, on a 0 ms fallback, estimating the delay from
        // the load cell (which reads the cycle just ended: 1 ms of its own).
        for order in [0usize, 1, 2, 3, 4] {
            let mut model = build()?;
            if order > 0 {
                let adapt = (order == 4).then(|| AdaptDef {
                    measured: "z.fz_n".into(),
                    window_s: 0.1,
                    cell_lag_s: 1e-3,
                    min_fit: 0.9,
                    max_delay_s: 0.02,
                    min_std: 100.0,
                    hold_s: 1.0,
                });
                let def = CompensationDef {
                    ports: vec!["z.z_mm".into()],
                    order: if order == 4 { 2 } else { order },
                    delay_s: if adapt.is_some() {
                        0.0
                    } else {
                        delay_ms * 1e-3
                    },
                    max_lead: if adapt.is_some() { 50.0 } else { 5.0 },
                    adapt,
                };
                model = Box::new(Compensated::new(model, &def)?);
            }
            let mut reference = build()?;
            let e = plant(delay_ms).run(model.as_mut(), reference.as_mut())?;
            let how = match order {
                0 => "none".to_string(),
                4 => "adaptive 2".to_string(),
                _ => format!("order {order}"),
            };
            match e.diverged_at_s {
                Some(t) => println!("{delay_ms:8.1}  {how:<12}   diverged at {t:.2} s"),
                None => println!(
                    "{delay_ms:8.1}  {how:<12} {:>10.3}   {:>7.2} → {:<7.2}   {}   (own {:.1} J/cycle)",
                    e.added_share(),
                    e.peak_mm.0,
                    e.peak_mm.1,
                    if e.stable() { "yes" } else { "no" },
                    e.spring_j
                ),
            }
        }
    }
    Ok(())
}
