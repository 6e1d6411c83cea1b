//! Read and verify a record: check it is whole (its digest, its row count, every cycle), then
//! rebuild the model from the record's own config, step it with every recorded input row and
//! compare every output bit.
//!
//! `cargo run --example verify_record [RECORD_DIR]` (default: the record the tests keep,
//! `tests/fixtures/records/mixed_x86_64`).

use std::path::PathBuf;

use leafhil::replay::columns::LoopData;
use leafhil::replay::record;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args_os().nth(1).map_or_else(
        || PathBuf::from("tests/fixtures/records/mixed_x86_64"),
        PathBuf::from,
    );
    let data = LoopData::load(&dir.join("loop.csv"))?;
    let outputs = data.header.iter().filter(|h| h.starts_with("out:")).count();
    println!(
        "{}: {} cycles, {outputs} outputs",
        dir.display(),
        data.rows.len()
    );
    let v = record::verify(&dir)?;
    match v.first_mismatch {
        None => println!("verified: {} cycles bit for bit", v.cycles),
        Some(m) => return Err(format!("does not verify: {m:?}").into()),
    }
    Ok(())
}
