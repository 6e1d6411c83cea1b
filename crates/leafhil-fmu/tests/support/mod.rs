//! What the tests and the bench share as an importer written in Rust: an FMI 3.0
//! co-simulation instance of a resources folder.

use std::ffi::{CString, c_void};

use leafhil_fmu::{fmi2, fmi3};

/// `fmi3InstantiateCoSimulation` of the model under `dir` (a resources folder), checked
/// against `token`, logging to `log` (if any), logging on.
pub fn fmi3_instance(dir: &str, token: &str, log: Option<fmi3::LogMessage>) -> *mut c_void {
    let tok = CString::new(token).unwrap_or_default();
    let res = CString::new(format!("{dir}/")).unwrap_or_default();
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    unsafe {
        fmi3::fmi3InstantiateCoSimulation(
            c"test".as_ptr(),
            tok.as_ptr(),
            res.as_ptr(),
            false,
            true,
            false,
            false,
            std::ptr::null(),
            0,
            std::ptr::null_mut(),
            log,
            std::ptr::null(),
        )
    }
}

/// One `fmi3DoStep` from `t` by `h`: (status, terminateSimulation, lastSuccessfulTime).
#[allow(dead_code)]
pub fn step3(c: *mut c_void, t: f64, h: f64) -> (std::ffi::c_int, bool, f64) {
    let (mut e, mut term, mut early, mut last) = (false, false, false, 0.0);
    // SAFETY: as an importer must: the instance comes from this test's instantiate and is freed once; every array is a live local of the length passed.
    let s = unsafe { fmi3::fmi3DoStep(c, t, h, true, &mut e, &mut term, &mut early, &mut last) };
    (s, term, last)
}

/// FMI 2.0 callbacks with nothing in them: no logger (a Rust importer cannot write C's
/// variadic one), no allocator, no step-finished notice.
#[allow(dead_code)] // the bench uses FMI 3.0 only
pub fn fmi2_no_callbacks() -> fmi2::Callbacks {
    fmi2::Callbacks {
        logger: None,
        allocate: std::ptr::null(),
        free: std::ptr::null(),
        step_finished: std::ptr::null(),
        environment: std::ptr::null_mut(),
    }
}
