//! `leafhil bench SPRING.toml [--json]`: the virtual spring test bench.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;

use leafhil::config::{self, Built};
use leafhil::model::bench;

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Spring config file (kind = "spring").
    pub config: PathBuf,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    let built = config::load(&a.config)?;
    let (mut model, design_load, set, fit) = match built {
        Built::Spring {
            model,
            design_load,
            bench: set,
            fit,
        } => (model, design_load, set, fit),
        Built::Bogie(b) => return bogie(&a, &b),
        Built::Assembly(_) => bail!(
            "{}: `leafhil bench` characterises one spring or one bogie; bench an assembly's \
             parts from their own files",
            a.config.display()
        ),
    };
    let rep = bench::run(&mut model, design_load, &set)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("bench of {}", a.config.display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rep)?);
        return Ok(());
    }
    println!("leafhil bench {}", a.config.display());
    if let Some(f) = fit {
        println!(
            "  stiffness-based: σ_B = {:.1} MPa at F_N after {} iterations",
            f.sigma / 1e6,
            f.iterations
        );
    }
    println!("  design load            {:>12.1} N", rep.design_load_n);
    println!(
        "  vertical rate          {:>12.1} N/mm",
        rep.vertical_rate_n_per_m / 1e3
    );
    println!(
        "  torsional (roll) rate  {:>12.1} N·m/deg",
        rep.torsional_rate_nm_per_rad * std::f64::consts::PI / 180.0
    );
    println!(
        "  wind-up rate           {:>12.1} N·m/deg",
        rep.windup_rate_nm_per_rad * std::f64::consts::PI / 180.0
    );
    println!(
        "  lateral rate           {:>12.1} N/mm",
        rep.lateral_rate_n_per_m / 1e3
    );
    println!(
        "  longitudinal rate      {:>12.1} N/mm",
        rep.longitudinal_rate_n_per_m / 1e3
    );
    println!("  shortening over the travel:");
    println!(
        "    {:>8} {:>10} {:>10} {:>10} {:>10}",
        "z mm", "Fz N", "seat x mm", "front mm", "rear mm"
    );
    for p in &rep.shortening_curve {
        println!(
            "    {:>8.1} {:>10.0} {:>10.3} {:>10.3} {:>10.3}",
            p.z_mm, p.fz_n, p.seat_x_mm, p.front_shortening_mm, p.rear_shortening_mm
        );
    }
    match &rep.hysteresis {
        Some(h) => println!(
            "  friction loop ±{:.1} mm at {:.2} Hz: area {:.2} J, closure {:.3} N",
            h.amplitude_mm, h.frequency_hz, h.loop_area_j, h.closure_n
        ),
        None => println!("  friction: none configured"),
    }
    Ok(())
}

fn bogie(a: &BenchArgs, b: &leafhil::model::equalizer::Bogie) -> anyhow::Result<()> {
    let rep = bench::bogie(b);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rep)?);
        return Ok(());
    }
    println!(
        "leafhil bench {} (tandem bogie, elastic)",
        a.config.display()
    );
    println!(
        "  vertical rate per end  {:>12.1} N/mm   (all four ends together)",
        rep.vertical_rate_n_per_m / 1e3
    );
    println!(
        "  C_M                    {:>12.1} kN·m/rad (from the rate: {:.1})",
        rep.c_m_nm_per_rad / 1e3,
        rep.c_m_from_rate_nm_per_rad / 1e3
    );
    println!(
        "  roll rate              {:>12.1} kN·m/rad (both axles, eq. 7)",
        rep.roll_rate_nm_per_rad / 1e3
    );
    println!(
        "  differential rate      {:>12.3} N/mm   ({})",
        rep.differential_rate_n_per_m / 1e3,
        if rep.equalizing {
            "equalizing: axles moving against each other cost nothing"
        } else {
            "NOT equalizing"
        }
    );
    Ok(())
}
