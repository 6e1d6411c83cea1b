//! Step a model in your own loop: the model is a step function over preallocated input and
//! output slices whose meaning its named, unit-carrying ports give. Nothing here knows CAN or
//! time: the step size is the model's, fixed at construction.
//!
//! `cargo run --example own_loop`: a 1 Hz ±20 mm vertical sine on the shipped rig spring for
//! two seconds, printing the vertical force every 100 ms.

use std::path::Path;

use leafhil::config;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut model = config::load(Path::new("config/rig_spring.toml"))?.into_model();
    let dt = model.step_ns() as f64 * 1e-9;
    let z = model.input_index("z.z_mm").ok_or("no input z.z_mm")?;
    let fz = model.output_index("z.fz_n").ok_or("no output z.fz_n")?;
    // Allocated once, before the loop; the step itself never allocates.
    let mut input = model.default_inputs();
    let mut output = vec![0.0; model.outputs().len()];
    let steps = leafhil::num::ticks(2.0, dt);
    for k in 0..steps {
        let t = k as f64 * dt;
        input[z] = 20.0 * (std::f64::consts::TAU * t).sin();
        if !model.step(&input, &mut output).ok() {
            return Err(format!("the step failed at t = {t:.3} s").into());
        }
        if k % 100 == 0 {
            println!(
                "t = {t:.1} s  z = {:>6.2} mm  Fz = {:>9.1} N",
                input[z], output[fz]
            );
        }
    }
    Ok(())
}
