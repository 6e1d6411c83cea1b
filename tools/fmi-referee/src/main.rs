//! `fmi-referee FMU LOOP.csv`: the `fmi` crate, someone else's FMI 3.0 importer, loads the
//! FMU, steps it with every row's `in:` columns and compares every `out:` column with the
//! record's, bit for bit; then a second instance beside it, and a reset. Prints
//! `ok ROWS rows, OUTPUTS outputs` or exits non-zero with the first difference.

use fmi::fmi3::import::Fmi3Import;
use fmi::fmi3::{CoSimulation, Common, Fmi3Model, GetSet};
use fmi::schema::fmi3::VariableType;
use fmi::traits::FmiImport;

fn fail(msg: String) -> ! {
    eprintln!("fmi-referee: {msg}");
    std::process::exit(1)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, fmu, csv] = &args[..] else {
        fail("usage: fmi-referee FMU LOOP.csv".into())
    };
    let imp: Fmi3Import =
        fmi::import::from_path(fmu).unwrap_or_else(|e| fail(format!("{fmu}: {e}")));
    let md = imp.model_description();
    let text = std::fs::read_to_string(csv).unwrap_or_else(|e| fail(format!("{csv}: {e}")));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let var = |name: &str| {
        md.model_variables
            .find_by_name(name)
            .map(|v| (v.value_reference(), v.data_type()))
            .unwrap_or_else(|| fail(format!("the FMU has no variable `{name}`")))
    };
    let mut reals = Vec::new();
    let mut ints = Vec::new();
    let mut outs = Vec::new();
    for (i, h) in header.iter().enumerate() {
        if h.starts_with("in:") {
            match var(h) {
                (vr, VariableType::FmiInt32) => ints.push((vr, i)),
                (vr, _) => reals.push((vr, i)),
            }
        } else if h.starts_with("out:") {
            outs.push((var(h).0, i));
        }
    }
    let dt = 1e-3;
    let out_vrs: Vec<u32> = outs.iter().map(|o| o.0).collect();
    let new = |name: &str| {
        let mut inst = imp
            .instantiate_cs(name, false, true, false, false, &[])
            .unwrap_or_else(|e| fail(format!("instantiate {name}: {e}")));
        Common::enter_initialization_mode(&mut inst, None, 0.0, None)
            .unwrap_or_else(|e| fail(format!("enter initialization: {e:?}")));
        Common::exit_initialization_mode(&mut inst)
            .unwrap_or_else(|e| fail(format!("exit initialization: {e:?}")));
        inst
    };
    let mut a = new("a");
    let mut b = new("b");
    let mut got = vec![0.0f64; out_vrs.len()];
    for (k, row) in rows.iter().enumerate() {
        let rv: Vec<u32> = reals.iter().map(|r| r.0).collect();
        let rx: Vec<f64> = reals.iter().map(|r| row[r.1]).collect();
        let iv: Vec<u32> = ints.iter().map(|r| r.0).collect();
        let ix: Vec<i32> = ints.iter().map(|r| row[r.1] as i32).collect();
        for inst in [&mut a, &mut b] {
            inst.set_float64(&rv, &rx)
                .unwrap_or_else(|e| fail(format!("cycle {k}: set: {e:?}")));
            inst.set_int32(&iv, &ix)
                .unwrap_or_else(|e| fail(format!("cycle {k}: set: {e:?}")));
            let (mut ev, mut term, mut early, mut last) = (false, false, false, 0.0);
            inst.do_step(
                k as f64 * dt,
                dt,
                true,
                &mut ev,
                &mut term,
                &mut early,
                &mut last,
            )
            .unwrap_or_else(|e| fail(format!("cycle {k}: do step: {e:?}")));
            inst.get_float64(&out_vrs, &mut got)
                .unwrap_or_else(|e| fail(format!("cycle {k}: get: {e:?}")));
            for ((vr, c), x) in outs.iter().zip(&got) {
                if f64::to_bits(*x) != row[*c].to_bits() {
                    fail(format!(
                        "cycle {k}: {} (vr {vr}) = {x:?}, the record has {:?}",
                        header[*c], row[*c]
                    ));
                }
            }
        }
    }
    Common::reset(&mut a).unwrap_or_else(|e| fail(format!("reset: {e:?}")));
    println!(
        "ok {} rows, {} outputs, two instances (FMI {})",
        rows.len(),
        outs.len(),
        Common::get_version(&a)
    );
}
