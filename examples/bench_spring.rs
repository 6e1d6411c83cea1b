//! Bench a spring from Rust: load a spring config and measure it the way a spring test bench
//! does — the rates at the design load as tangents and as ±1 mm secants.
//!
//! `cargo run --example bench_spring [SPRING.toml]` (default: the shipped rig spring).

use std::path::PathBuf;

use leafhil::config::{self, Built};
use leafhil::model::bench;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args_os()
        .nth(1)
        .map_or_else(|| PathBuf::from("config/rig_spring.toml"), PathBuf::from);
    let Built::Spring {
        mut model,
        design_load,
        bench: settings,
        ..
    } = config::load(&path)?
    else {
        return Err(format!("{}: not a kind = \"spring\" config", path.display()).into());
    };
    let report = bench::run(&mut model, design_load, &settings)?;
    println!("{} at {:.0} N:", path.display(), report.design_load_n);
    for (name, tangent, secant, unit, scale) in [
        (
            "vertical",
            report.tangent.vertical_rate_n_per_m,
            report.secant.vertical_rate_n_per_m,
            "N/mm",
            1e-3,
        ),
        (
            "lateral",
            report.tangent.lateral_rate_n_per_m,
            report.secant.lateral_rate_n_per_m,
            "N/mm",
            1e-3,
        ),
        (
            "roll",
            report.tangent.torsional_rate_nm_per_rad,
            report.secant.torsional_rate_nm_per_rad,
            "N·m/rad",
            1.0,
        ),
        (
            "wind-up",
            report.tangent.windup_rate_nm_per_rad,
            report.secant.windup_rate_nm_per_rad,
            "N·m/rad",
            1.0,
        ),
    ] {
        println!(
            "  {name:<9} tangent {:>12.2} {unit}   secant {:>12.2} {unit}",
            tangent * scale,
            secant * scale
        );
    }
    println!("  main leaf stress {:.0} MPa", report.main_leaf_stress_mpa);
    Ok(())
}
