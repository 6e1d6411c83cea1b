//! The FMU's C functions called as an importer calls them (through the C ABI, from Rust):
//! the checked-in record replays bit for bit through FMI 3.0 and FMI 2.0, two instances keep
//! apart, reset starts over, and every misuse gets the status the standard names with a
//! logged reason — never a panic across the boundary.

use std::ffi::{CStr, CString, c_char, c_int, c_void};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use leafhil_fmu::{Layout, Role, fmi2, fmi3};
use leafhil_model::config::{self, Files};

mod support;
use support::step3;

struct Disk;
impl Files for Disk {
    fn read(&self, p: &Path) -> std::io::Result<String> {
        std::fs::read_to_string(p)
    }
}

/// A resources folder holding `config`'s text inlined, and its token.
struct Resources(PathBuf, String);

impl Resources {
    fn of(name: &str, config: &Path) -> Self {
        let d = std::env::temp_dir().join(format!("leafhil-fmu-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let text = config::record_text(&Disk, config).unwrap();
        std::fs::write(d.join("model.toml"), &text).unwrap();
        Self(d, leafhil_fmu::token(&text))
    }
}

impl Drop for Resources {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

static LOG: Mutex<Vec<(c_int, String)>> = Mutex::new(Vec::new());

unsafe extern "C" fn log3(
    _env: *mut c_void,
    status: c_int,
    _cat: *const c_char,
    msg: *const c_char,
) {
    // SAFETY: the library logs NUL-terminated messages that live for the call.
    let m = unsafe { CStr::from_ptr(msg) }
        .to_string_lossy()
        .into_owned();
    LOG.lock().unwrap().push((status, m));
}

fn logged(what: &str) -> bool {
    LOG.lock()
        .unwrap()
        .iter()
        .any(|(s, m)| *s == fmi3::ERROR && m.contains(what))
}

fn fmi3_new(r: &Resources, token: &str) -> *mut c_void {
    support::fmi3_instance(&r.0.display().to_string(), token, Some(log3))
}

fn fmi3_start(c: *mut c_void) {
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        assert_eq!(
            fmi3::fmi3EnterInitializationMode(c, false, 0.0, 0.0, false, 0.0),
            fmi3::OK
        );
        assert_eq!(fmi3::fmi3ExitInitializationMode(c), fmi3::OK);
    }
}

/// The record's rows: (inputs, outputs) as `loop.csv` holds them.
fn record(dir: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(dir.join("loop.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

const FIXTURE: &str = "../../tests/fixtures/records/mixed_x86_64";

/// Steps an FMU through the record; `set`/`step`/`get` are one standard's calls.
fn replay(
    layout: &Layout,
    header: &[String],
    rows: &[Vec<f64>],
    mut set: impl FnMut(u32, bool, f64) -> c_int,
    mut step: impl FnMut(f64, f64) -> c_int,
    mut get: impl FnMut(&[u32], &mut [f64]) -> c_int,
) {
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let ins: Vec<(u32, bool, usize)> = layout
        .vars
        .iter()
        .filter(|v| matches!(v.role, Role::Input(_)))
        .map(|v| (v.vr, v.integer, col(&v.name)))
        .collect();
    let outs: Vec<(u32, usize)> = layout
        .vars
        .iter()
        .filter(|v| matches!(v.role, Role::Output(_)))
        .map(|v| (v.vr, col(&v.name)))
        .collect();
    let vrs: Vec<u32> = outs.iter().map(|o| o.0).collect();
    let mut got = vec![0.0; vrs.len()];
    for (k, row) in rows.iter().enumerate() {
        for &(vr, int, c) in &ins {
            assert_eq!(set(vr, int, row[c]), 0, "cycle {k}");
        }
        assert_eq!(
            step(k as f64 * layout.step_s, layout.step_s),
            0,
            "cycle {k}"
        );
        assert_eq!(get(&vrs, &mut got), 0);
        for ((_, c), g) in outs.iter().zip(&got) {
            assert_eq!(g.to_bits(), row[*c].to_bits(), "cycle {k}, {}", header[*c]);
        }
    }
}

fn fixture_layout(r: &Resources) -> Layout {
    let text = std::fs::read_to_string(r.0.join("model.toml")).unwrap();
    let m = config::parse(&config::NoFiles, &r.0.join("model.toml"), &text)
        .unwrap()
        .into_model();
    Layout::of(m.as_ref())
}

#[test]
fn the_checked_in_record_replays_bit_for_bit_through_fmi3_and_fmi2() {
    let mut r = Resources::of("record", &Path::new(FIXTURE).join("model.toml"));
    // The fixture is a format-3 record, made when a spring's stack was summed and had no
    // per-leaf outputs: its config says so once it leaves the record (verify reads the
    // format; an FMU has only the text).
    let text = std::fs::read_to_string(r.0.join("model.toml")).unwrap();
    let text = text.replacen(
        "[spring]\n",
        "[spring]\nstack = \"summed\"\nleaf_stress_outputs = false\n",
        1,
    );
    std::fs::write(r.0.join("model.toml"), &text).unwrap();
    r.1 = leafhil_fmu::token(&text);
    let layout = fixture_layout(&r);
    let (header, rows) = record(Path::new(FIXTURE));
    let c = fmi3_new(&r, &r.1);
    assert!(!c.is_null());
    fmi3_start(c);
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        replay(
            &layout,
            &header,
            &rows,
            |vr, int, x| {
                if int {
                    fmi3::fmi3SetInt32(c, &vr, 1, &as_int(x), 1)
                } else {
                    fmi3::fmi3SetFloat64(c, &vr, 1, &x, 1)
                }
            },
            |t, h| step3(c, t, h).0,
            |vrs, out| {
                fmi3::fmi3GetFloat64(c, vrs.as_ptr(), vrs.len(), out.as_mut_ptr(), out.len())
            },
        );
        fmi3::fmi3FreeInstance(c);
    }
    // FMI 2.0, without a logger (a Rust importer cannot write C's variadic one).
    let uri = CString::new(format!("file://{}", r.0.display())).unwrap();
    let guid = CString::new(r.1.clone()).unwrap();
    let cb = support::fmi2_no_callbacks();
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        let c = fmi2::fmi2Instantiate(c"t2".as_ptr(), 1, guid.as_ptr(), uri.as_ptr(), &cb, 0, 0);
        assert!(!c.is_null());
        assert_eq!(fmi2::fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), fmi2::OK);
        assert_eq!(fmi2::fmi2EnterInitializationMode(c), fmi2::OK);
        assert_eq!(fmi2::fmi2ExitInitializationMode(c), fmi2::OK);
        replay(
            &layout,
            &header,
            &rows,
            |vr, int, x| {
                if int {
                    fmi2::fmi2SetInteger(c, &vr, 1, &as_int(x))
                } else {
                    fmi2::fmi2SetReal(c, &vr, 1, &x)
                }
            },
            |t, h| fmi2::fmi2DoStep(c, t, h, 1),
            |vrs, out| fmi2::fmi2GetReal(c, vrs.as_ptr(), vrs.len(), out.as_mut_ptr()),
        );
        assert_eq!(fmi2::fmi2Terminate(c), fmi2::OK);
        fmi2::fmi2FreeInstance(c);
        // Model exchange is not offered: no instance.
        let me = fmi2::fmi2Instantiate(c"me".as_ptr(), 0, guid.as_ptr(), uri.as_ptr(), &cb, 0, 0);
        assert!(me.is_null());
    }
}

#[test]
fn two_instances_keep_apart_and_reset_starts_over() {
    let r = Resources::of("two", Path::new("../../config/rig_spring.toml"));
    let layout = fixture_layout(&r);
    let vr = |name: &str| layout.vars.iter().find(|v| v.name == name).unwrap().vr;
    let (z, fz) = (vr("in:z.z_mm"), vr("out:z.fz_n"));
    let (a, b) = (fmi3_new(&r, &r.1), fmi3_new(&r, &r.1));
    fmi3_start(a);
    fmi3_start(b);
    let step = |c: *mut c_void, k: u32| step3(c, f64::from(k) * 1e-3, 1e-3).0;
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    let get = |c: *mut c_void| unsafe {
        let mut x = 0.0;
        assert_eq!(fmi3::fmi3GetFloat64(c, &fz, 1, &mut x, 1), fmi3::OK);
        x
    };
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        assert_eq!(fmi3::fmi3SetFloat64(a, &z, 1, &20.0, 1), fmi3::OK);
        assert_eq!(fmi3::fmi3SetFloat64(b, &z, 1, &-20.0, 1), fmi3::OK);
    }
    let mut first = Vec::new();
    for k in 0..50 {
        assert_eq!(step(a, k), fmi3::OK);
        assert_eq!(step(b, k), fmi3::OK);
        first.push(get(a));
    }
    assert!(get(a) > get(b) + 1000.0, "{} vs {}", get(a), get(b));
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        assert_eq!(fmi3::fmi3Reset(a), fmi3::OK);
    }
    fmi3_start(a);
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        assert_eq!(fmi3::fmi3SetFloat64(a, &z, 1, &20.0, 1), fmi3::OK);
    }
    for (k, want) in first.iter().enumerate() {
        assert_eq!(step(a, u32::try_from(k).unwrap()), fmi3::OK);
        assert_eq!(get(a).to_bits(), want.to_bits(), "step {k} after reset");
    }
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        fmi3::fmi3FreeInstance(a);
        fmi3::fmi3FreeInstance(b);
    }
}

#[test]
fn misuse_gets_the_standards_status_and_a_logged_reason() {
    let r = Resources::of("misuse", Path::new("../../config/rig_spring.toml"));
    let layout = fixture_layout(&r);
    // Resources that are not the FMU's own.
    assert!(fmi3_new(&r, "{leafhil-0000000000000000}").is_null());
    assert!(
        LOG.lock()
            .unwrap()
            .iter()
            .any(|(_, m)| m.contains("are not this FMU's"))
    );
    let c = fmi3_new(&r, &r.1);
    let p = layout
        .vars
        .iter()
        .find(|v| matches!(v.role, Role::Parameter(_)))
        .unwrap();
    let (_, hi) = p.range.unwrap();
    let vr = |name: &str| layout.vars.iter().find(|v| v.name == name).unwrap().vr;
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        assert_eq!(
            fmi3::fmi3SetFloat64(c, &p.vr, 1, &(hi * 2.0 + 1.0), 1),
            fmi3::ERROR
        );
        assert!(logged("outside"));
        // An output cannot be set; a mode is 0 or 1; a Float64 is not an Int32.
        let out = vr("out:z.fz_n");
        assert_eq!(fmi3::fmi3SetFloat64(c, &out, 1, &1.0, 1), fmi3::ERROR);
        let mode = vr("in:z.mode");
        assert_eq!(fmi3::fmi3SetInt32(c, &mode, 1, &2, 1), fmi3::ERROR);
        assert_eq!(fmi3::fmi3SetFloat64(c, &mode, 1, &0.0, 1), fmi3::ERROR);
        assert_eq!(fmi3::fmi3SetFloat64(c, &9999, 1, &0.0, 1), fmi3::ERROR);
        // Two values for one variable: no arrays here.
        let two = [0.0, 0.0];
        assert_eq!(
            fmi3::fmi3SetFloat64(c, &vr("in:z.z_mm"), 1, two.as_ptr(), 2),
            fmi3::ERROR
        );
        // A step before initialisation; a null instance; an unsupported function.
        assert_eq!(step3(c, 0.0, 1e-3).0, fmi3::ERROR);
        assert_eq!(
            fmi3::fmi3GetFloat64(std::ptr::null_mut(), &0, 1, &mut 0.0, 1),
            fmi3::FATAL
        );
        assert_eq!(fmi3::fmi3GetFMUState(c), fmi3::ERROR);
        assert!(logged("FMU state is not offered"));
    }
    fmi3_start(c);
    // Not a whole number of model steps; not from where the instance is.
    assert_eq!(step3(c, 0.0, 1.5e-3).0, fmi3::ERROR);
    assert_eq!(step3(c, 0.5, 1e-3).0, fmi3::ERROR);
    // Two model steps in one communication step.
    let (s, _, l) = step3(c, 0.0, 2e-3);
    assert_eq!(s, fmi3::OK);
    assert!((l - 2e-3).abs() < 1e-12, "{l}");
    // A step the model cannot make fails the instance until a reset.
    let z = vr("in:z.z_mm");
    assert_eq!(
        // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
        unsafe { fmi3::fmi3SetFloat64(c, &z, 1, &5000.0, 1) },
        fmi3::OK
    );
    let mut k = 2;
    let (terminate, last) = loop {
        let (s, t, l) = step3(c, f64::from(k) * 1e-3, 1e-3);
        if s != fmi3::OK {
            break (t, l);
        }
        k += 1;
        assert!(k < 100, "5 m of compression converged for 100 steps");
    };
    assert!(terminate, "terminateSimulation after a failed step");
    assert!(logged("did not converge") || logged("refused its inputs"));
    assert_eq!(step3(c, last, 1e-3).0, fmi3::ERROR);
    assert!(logged("reset the instance first"));
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    assert_eq!(unsafe { fmi3::fmi3Reset(c) }, fmi3::OK);
    fmi3_start(c);
    assert_eq!(step3(c, 0.0, 1e-3).0, fmi3::OK);
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        fmi3::fmi3FreeInstance(c);
    }
}

/// An integer variable's value as the record holds it (a whole f64), exactly.
fn as_int(x: f64) -> i32 {
    assert!(x.fract() == 0.0 && x.abs() <= f64::from(i32::MAX), "{x}");
    #[expect(
        clippy::cast_possible_truncation,
        reason = "whole and in range: checked above"
    )]
    let i = x as i32;
    i
}
