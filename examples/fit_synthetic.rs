//! The fit's worked example, in one command: a "prototype" spring (the shipped rig spring with
//! 4 % thicker leaves and other friction) is measured on the rig through the DBC — K1–K8, the
//! responses 2 ms late, noisy and quantised — and its keys are fitted back from the shipped
//! config as the start.
//!
//! `cargo run --release --example fit_synthetic [DIR]` (default `target/fit-example`): writes
//! `DIR/truth.toml` and the measured runs `DIR/K1.csv` … `DIR/K8.csv`, fits them, prints the
//! truth beside what was recovered, and the `leafhil fit` command that does the same from the
//! files (with a report).

use std::path::{Path, PathBuf};

use leafhil::config::DiskFiles;
use leafhil::fit::{self, FreeSpec, Options, Quiet};
use leafhil::replay::loadcase::LoadCase;
use leafhil::replay::measured::{self, Synth};

const START: &str = "config/rig_spring.toml";

/// The free parameters and the truth the synthetic spring was built with.
const FREE: [(&str, f64); 5] = [
    ("spring.*.leaves[*].thickness_mm=*0.8..1.2", 1.04),
    ("friction.coulomb_n=500..6000", 3000.0),
    ("friction.beta_c_loading_mm=0.3..5", 2.0),
    ("friction.beta_c_unloading_mm=0.3..5", 1.0),
    ("delay_ms=0..5", 2.0),
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args_os()
        .nth(1)
        .map_or_else(|| PathBuf::from("target/fit-example"), PathBuf::from);
    std::fs::create_dir_all(&dir)?;
    let start = std::fs::read_to_string(START)?;
    let truth = start
        .replace("thickness_mm = 15,", "thickness_mm = 15.6,")
        .replace("coulomb_n = 2500", "coulomb_n = 3000")
        .replace("beta_c_loading_mm = 1.5", "beta_c_loading_mm = 2.0")
        .replace("beta_c_unloading_mm = 1.5", "beta_c_unloading_mm = 1.0");
    std::fs::write(dir.join("truth.toml"), &truth)?;
    let mut runs = Vec::new();
    let mut files = Vec::new();
    for (i, case) in ["K1", "K2", "K3", "K4", "K5", "K6", "K7", "K8"]
        .iter()
        .enumerate()
    {
        let mut model = leafhil::config::parse(Path::new(START), &truth)?.into_model();
        #[allow(clippy::cast_precision_loss)]
        let dt = model.step_ns() as f64 * 1e-9;
        let mut lc = LoadCase::load(
            Path::new(&format!("config/loadcases/{case}.toml")),
            &model.input_defaults(),
            dt,
        )?;
        let ticks = lc.ticks();
        let synth = Synth::rig_dbc(2, 100 + i as u64);
        let (m, _) = measured::synthesize(case, model.as_mut(), &mut lc, ticks, &synth);
        let path = dir.join(format!("{case}.csv"));
        std::fs::write(&path, measured::write_csv(&m))?;
        // Read back as `leafhil fit` reads it: the file's bytes, its digest.
        runs.push(measured::read(&path, model.as_ref(), None)?);
        files.push(path.display().to_string());
    }
    let specs = FREE
        .iter()
        .map(|(a, _)| FreeSpec::parse(a))
        .collect::<Result<Vec<_>, _>>()?;
    let problem = fit::Problem::new(&DiskFiles, Path::new(START), &start, specs, &runs, None)?;
    let r = fit::fit(&problem, Options::default(), &mut Quiet);
    println!(
        "{:<36} {:>10} {:>12} {:>12} {:>10}",
        "parameter", "truth", "fitted", "std. error", "off by"
    );
    for (p, (_, truth)) in r.params.iter().zip(FREE) {
        let se = p.se.unwrap_or(f64::NAN);
        println!(
            "{:<36} {:>10} {:>12.5} {:>12.3e} {:>8.2} SE",
            p.key,
            truth,
            p.value,
            se,
            (p.value - truth).abs() / se
        );
    }
    for t in &r.targets {
        println!("RMS residual {:<12} {:.4} {}", t.port, t.rms, t.unit);
    }
    println!(
        "{} evaluations; the same from the files:\n  leafhil fit {} --config {START} {} -o {} --report {}",
        r.evaluations,
        files.join(" "),
        FREE.iter()
            .map(|(a, _)| format!("--free '{a}'"))
            .collect::<Vec<_>>()
            .join(" "),
        dir.join("fitted.toml").display(),
        dir.join("report").display()
    );
    Ok(())
}
