//! What the FMU boundary costs against the model's own step. `cargo bench --bench fmu`.
//!
//! - `model_step_direct`: the shipped rig spring's step on a slow vertical sine, as the loop
//!   calls it.
//! - `fmu_step_fmi3`: the same through the FMU's C functions as an importer calls them: set
//!   18 inputs (`fmi3SetFloat64`/`fmi3SetInt32`), `fmi3DoStep` of one model step, get 35
//!   outputs (`fmi3GetFloat64`).

use std::ffi::c_void;
use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use leafhil_fmu::{Layout, Role, fmi3};
use leafhil_model::config::{self, Files};

#[path = "../crates/leafhil-fmu/tests/support/mod.rs"]
mod support;

struct Disk;
impl Files for Disk {
    fn read(&self, p: &Path) -> std::io::Result<String> {
        std::fs::read_to_string(p)
    }
}

fn bench(c: &mut Criterion) {
    let cfg = Path::new("config/rig_spring.toml");
    let text = config::record_text(&Disk, cfg).unwrap();
    let mut model = config::parse(&Disk, cfg, &text).unwrap().into_model();
    let layout = Layout::of(model.as_ref());
    let z = model.input_index("z.z_mm").unwrap();
    let mut input = model.default_inputs();
    let mut output = vec![0.0; model.outputs().len()];
    let mut k = 0u64;
    let mut g = c.benchmark_group("fmu");
    g.bench_function("model_step_direct", |b| {
        b.iter(|| {
            k += 1;
            input[z] = 20.0 * (k as f64 * 1e-3).sin();
            black_box(model.step(black_box(&input), &mut output));
        })
    });
    let dir = std::env::temp_dir().join(format!("leafhil-fmu-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("model.toml"), &text).unwrap();
    let inst: *mut c_void =
        support::fmi3_instance(&dir.display().to_string(), &leafhil_fmu::token(&text), None);
    assert!(!inst.is_null());
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        assert_eq!(
            fmi3::fmi3EnterInitializationMode(inst, false, 0.0, 0.0, false, 0.0),
            0
        );
        assert_eq!(fmi3::fmi3ExitInitializationMode(inst), 0);
    }
    let (mut reals, mut ints): (Vec<u32>, Vec<u32>) = (Vec::new(), Vec::new());
    for v in layout
        .vars
        .iter()
        .filter(|v| matches!(v.role, Role::Input(_)))
    {
        if v.integer {
            ints.push(v.vr)
        } else {
            reals.push(v.vr)
        }
    }
    let outs: Vec<u32> = layout
        .vars
        .iter()
        .filter(|v| matches!(v.role, Role::Output(_)))
        .map(|v| v.vr)
        .collect();
    let zvr = layout
        .vars
        .iter()
        .find(|v| v.name == "in:z.z_mm")
        .unwrap()
        .vr;
    let zi = reals.iter().position(|&r| r == zvr).unwrap();
    let mut rv = vec![0.0; reals.len()];
    let iv: Vec<i32> = ints
        .iter()
        .map(|&vr| {
            let start = layout.var(vr).unwrap().start;
            assert!(start.fract() == 0.0 && start.abs() <= f64::from(i32::MAX));
            #[expect(
                clippy::cast_possible_truncation,
                reason = "whole and in range: checked"
            )]
            let i = start as i32;
            i
        })
        .collect();
    let mut ov = vec![0.0; outs.len()];
    let mut n = 0u64;
    g.bench_function("fmu_step_fmi3", |b| {
        // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
        b.iter(|| unsafe {
            rv[zi] = 20.0 * (n as f64 * 1e-3).sin();
            fmi3::fmi3SetFloat64(inst, reals.as_ptr(), reals.len(), rv.as_ptr(), rv.len());
            fmi3::fmi3SetInt32(inst, ints.as_ptr(), ints.len(), iv.as_ptr(), iv.len());
            let (s, _, _) = support::step3(inst, n as f64 * 1e-3, 1e-3);
            n += 1;
            fmi3::fmi3GetFloat64(inst, outs.as_ptr(), outs.len(), ov.as_mut_ptr(), ov.len());
            black_box((s, &ov));
        })
    });
    g.finish();
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe { fmi3::fmi3FreeInstance(inst) };
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
