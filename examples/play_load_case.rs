//! Play a load case against the emulator on the in-process bus: the rig player sends K1's
//! commands as DBC frames (alive counter, CRC), the emulator's loop decodes them, steps the
//! spring and answers, all in lock step on a mock clock — faster than real time, and
//! recorded so the run can be verified (see the `verify_record` example).
//!
//! `cargo run --example play_load_case [RECORD_DIR]` (default: `target/example-K1`).

use std::path::{Path, PathBuf};

use leafhil::config;
use leafhil::replay::loadcase::LoadCase;
use leafhil::replay::session::{self, Case, RecordTo};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args_os()
        .nth(1)
        .map_or_else(|| PathBuf::from("target/example-K1"), PathBuf::from);
    let hil = config::hil::load(Path::new("config/hil.toml"))?;
    let model_text = hil.model_text()?;
    let model = config::parse(&hil.model_path, &model_text)?.into_model();
    let dt = model.step_ns() as f64 * 1e-9;
    let mut k1 = LoadCase::load(
        Path::new("config/loadcases/K1.toml"),
        &model.input_defaults(),
        dt,
    )?;
    let ticks = k1.ticks();
    let stats = session::run_sim(
        &hil,
        model,
        &model_text,
        Case {
            name: "K1",
            stim: &mut k1,
            ticks,
            record: Some(RecordTo::new(&dir)),
        },
        |_, _| {},
    )?;
    println!(
        "K1: {} ticks, Fz {:.0} … {:.0} N, rate {:.1} N/mm, final state {}, verified: {:?}",
        stats.ticks,
        stats.fz_min_n,
        stats.fz_max_n,
        stats.vertical_rate_n_per_mm,
        stats.final_state,
        stats.verified
    );
    println!("record: {}", dir.display());
    Ok(())
}
