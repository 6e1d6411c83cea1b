//! `leafhil bench CONFIG [--json]`: the virtual test bench of a spring, a bogie, or every
//! part of an assembly by its prefix.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use leafhil::config::{self, Built};
use leafhil::model::bench::{self, BenchReport, BogieReport, Rates};

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Model config file (a spring, a bogie, or an assembly of them).
    pub config: PathBuf,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// One model's bench, as JSON: a spring's or a bogie's report.
#[derive(Serialize)]
#[serde(untagged)]
enum Report {
    Spring(Box<BenchReport>),
    Bogie(BogieReport),
}

fn bench_one(a: &BenchArgs, name: &str, built: Built) -> anyhow::Result<Report> {
    let what = if name.is_empty() {
        a.config.display().to_string()
    } else {
        format!("{} part `{name}`", a.config.display())
    };
    match built {
        Built::Spring {
            mut model,
            design_load,
            bench: set,
            fit,
        } => {
            let rep = bench::run(&mut model, design_load, &set)
                .map_err(anyhow::Error::msg)
                .with_context(|| format!("bench of {what}"))?;
            if !a.json {
                print_spring(&what, &rep, fit);
            }
            Ok(Report::Spring(Box::new(rep)))
        }
        Built::Bogie(b) => {
            let rep = bench::bogie(&b);
            if !a.json {
                print_bogie(&what, &rep);
            }
            Ok(Report::Bogie(rep))
        }
        Built::Assembly(_) => anyhow::bail!("{what}: an assembly inside an assembly"),
        Built::Compensated(_) => anyhow::bail!(
            "{what} has a [compensation] table: the bench measures the spring itself (remove \
             the table to bench it; compensation belongs to a closed loop through a rig)"
        ),
    }
}

pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    let parts = config::load_parts(&a.config)?;
    let whole = parts.len() == 1 && parts[0].0.is_empty();
    let mut reports = serde_json::Map::new();
    for (name, built) in parts {
        let rep = bench_one(&a, &name, built)?;
        if whole && a.json {
            println!("{}", serde_json::to_string_pretty(&rep)?);
            return Ok(());
        }
        reports.insert(name, serde_json::to_value(rep)?);
    }
    if a.json {
        let mut out = serde_json::Map::new();
        out.insert("parts".into(), serde_json::Value::Object(reports));
        println!("{}", serde_json::to_string_pretty(&out)?);
    }
    Ok(())
}

fn print_spring(what: &str, rep: &BenchReport, fit: Option<leafhil::model::param::Fit>) {
    println!("leafhil bench {what}");
    if let Some(f) = fit {
        println!(
            "  stiffness-based: σ_B = {:.1} MPa at F_N after {} iterations",
            f.sigma / 1e6,
            f.iterations
        );
    }
    println!("  design load            {:>12.1} N", rep.design_load_n);
    println!(
        "  main leaf stress       {:>12.1} MPa at {:.0} mm (design load, outer fibre)",
        rep.main_leaf_stress_mpa, rep.main_leaf_stress_at_mm
    );
    print_leaves(rep);
    println!("  {:<22} {:>12} {:>12}", "rate", "tangent", "±1 mm secant");
    let deg = std::f64::consts::PI / 180.0;
    type Row = (&'static str, fn(&Rates) -> f64, f64, &'static str);
    let rows: [Row; 5] = [
        ("vertical", |r| r.vertical_rate_n_per_m, 1e-3, "N/mm"),
        (
            "torsional (roll)",
            |r| r.torsional_rate_nm_per_rad,
            deg,
            "N·m/deg",
        ),
        ("wind-up", |r| r.windup_rate_nm_per_rad, deg, "N·m/deg"),
        ("lateral", |r| r.lateral_rate_n_per_m, 1e-3, "N/mm"),
        (
            "longitudinal",
            |r| r.longitudinal_rate_n_per_m,
            1e-3,
            "N/mm",
        ),
    ];
    for (name, get, scale, unit) in rows {
        println!(
            "  {name:<22} {:>12.1} {:>12.1} {unit}",
            get(&rep.tangent) * scale,
            get(&rep.secant) * scale
        );
    }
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
}

/// Each leaf's peak stress, front and rear beside each other.
fn print_leaves(rep: &BenchReport) {
    let how = match rep.construction.stack {
        "summed" => "summed stack: one curvature",
        _ => "tied stack: each leaf its own beam",
    };
    println!("  leaf stress at the design load ({how}), MPa at mm:");
    let n = rep.leaves.iter().map(|l| l.leaf).max().unwrap_or(0);
    for k in 1..=n {
        let cell = |half: &str| {
            rep.leaves
                .iter()
                .find(|l| l.half == half && l.leaf == k)
                .map_or(String::from("-"), |l| {
                    format!("{:7.1} at {:5.0}", l.peak_stress_mpa, l.peak_at_mm)
                })
        };
        println!(
            "    leaf {k:>2}   front {:>18}   rear {:>18}",
            cell("front"),
            cell("rear")
        );
    }
}

fn print_bogie(what: &str, rep: &BogieReport) {
    println!("leafhil bench {what} (tandem bogie, elastic)");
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
}
