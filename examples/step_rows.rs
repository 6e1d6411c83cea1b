//! The Rust side of the Python package's throughput benchmark (`tools/py-bench`): a model
//! stepped over a case's inputs, tiled to N rows, in a plain loop with one preallocated
//! output slice — the step's own throughput, what `leafhil.Model.run` is held to.
//!
//! `cargo run --release --example step_rows -- CONFIG CASE N REPEATS`: prints the median
//! nanoseconds a step over REPEATS runs of N steps, each from the model as built (a reset).

use std::path::PathBuf;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config, case, n, repeats] = args.as_slice() else {
        return Err("usage: step_rows CONFIG CASE N REPEATS".into());
    };
    let (n, repeats): (usize, usize) = (n.parse()?, repeats.parse()?);
    let mut model = leafhil::config::load(&PathBuf::from(config))?.into_model();
    let case = leafhil::study::CaseText {
        name: String::new(),
        file: PathBuf::from(case),
        text: std::fs::read_to_string(case)?,
    };
    let rows = leafhil::study::case_inputs(&case, model.as_ref())?;
    let ni = model.inputs().len();
    let cases = rows.len() / ni;
    let mut out = vec![0.0; model.outputs().len()];
    let mut times = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        model.reset();
        let t = Instant::now();
        for k in 0..n {
            let at = (k % cases) * ni;
            model.step(&rows[at..at + ni], &mut out);
        }
        times.push(t.elapsed().as_secs_f64() * 1e9 / n as f64);
        std::hint::black_box(&out);
    }
    times.sort_by(f64::total_cmp);
    println!("{}", times[times.len() / 2]);
    Ok(())
}
