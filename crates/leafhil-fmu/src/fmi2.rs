//! The FMI 2.0 co-simulation C functions. Each is a thin shell over [`Instance`]: it checks its
//! pointers, catches any panic (a panic never unwinds into the importer: it becomes
//! `fmi2Fatal`, logged), and turns a [`crate::instance::Refusal`] into the logger message and
//! the status the standard names (`fmi2Error`; a failed step leaves the instance in error
//! until `fmi2Reset`). Model exchange, FMU state and derivatives are not offered: those
//! functions answer `fmi2Error` and say so.

#![allow(non_snake_case, clippy::missing_safety_doc)]

use std::ffi::{CStr, CString, c_char, c_int, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

use crate::ffi::{Shell, cstr, slice, slice_mut, with};
use crate::instance::{Instance, load_model};

/// `fmi2OK`.
pub const OK: c_int = 0;
/// `fmi2Warning`.
pub const WARNING: c_int = 1;
/// `fmi2Error`.
pub const ERROR: c_int = 3;
/// `fmi2Fatal`.
pub const FATAL: c_int = 4;

/// The importer's logger: `(environment, instance name, status, category, format, ...)`.
pub type Logger =
    unsafe extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char, ...);

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct Callbacks {
    /// The logger (may be null).
    pub logger: Option<Logger>,
    /// `allocateMemory` (unused: this FMU allocates with Rust's allocator).
    pub allocate: *const c_void,
    /// `freeMemory` (unused).
    pub free: *const c_void,
    /// `stepFinished` (unused: steps are synchronous).
    pub step_finished: *const c_void,
    /// The importer's environment pointer, handed back to the logger.
    pub environment: *mut c_void,
}

/// One FMI 2.0 instance: the shared instance and how to reach its importer.
pub struct Component {
    inst: Instance,
    name: CString,
    logger: Option<Logger>,
    env: *mut c_void,
    logging: bool,
}

impl crate::ffi::Shell for Component {
    fn log(&self, status: c_int, category: &str, message: &str) {
        if let Some(l) = self.logger
            && (self.logging || status >= ERROR)
        {
            log_with(l, self.env, &self.name, status, category, message);
        }
    }
}

fn log_with(
    l: Logger,
    env: *mut c_void,
    name: &CStr,
    status: c_int,
    category: &str,
    message: &str,
) {
    let cat = CString::new(category).unwrap_or_default();
    // The message is the format itself, its `%` doubled: a C logger prints it as it is, and a
    // logger that cannot read C varargs (fmpy's, any Python one) still gets the text.
    let msg = CString::new(message.replace('\0', " ").replace('%', "%%")).unwrap_or_default();
    // SAFETY: the importer gave this logger; a format without directives reads no varargs.
    unsafe { l(env, name.as_ptr(), status, cat.as_ptr(), msg.as_ptr()) };
}

/// The folder a `file:` URI names (`file:///a/b`, `file:/a/b`, `file://localhost/a/b`),
/// percent-decoded.
pub fn path_of_uri(uri: &str) -> Option<PathBuf> {
    let rest = uri.strip_prefix("file:")?;
    let rest = match rest.strip_prefix("//") {
        Some(r) => &r[r.find('/')?..],
        None => rest,
    };
    let b = rest.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = (b[i] == b'%' && i + 2 < b.len())
            .then(|| std::str::from_utf8(&b[i + 1..i + 3]).ok())
            .flatten()
            .and_then(|h| u8::from_str_radix(h, 16).ok());
        if let Some(x) = hex {
            out.push(x);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    Some(PathBuf::from(String::from_utf8(out).ok()?))
}

/// FMI 2.0 `fmi2GetTypesPlatform`: The platform of the FMU's types: `default`.
#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

/// FMI 2.0 `fmi2GetVersion`: The FMI version this library implements.
#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

/// FMI 2.0 `fmi2Instantiate`: A new co-simulation instance of the packed model (its config from the FMU's resources); null when it cannot be made (the reason logged).
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const Callbacks,
    _visible: c_int,
    logging_on: c_int,
) -> *mut c_void {
    let r = catch_unwind(AssertUnwindSafe(|| {
        let name = cstr(instance_name);
        let cname = CString::new(name.clone()).unwrap_or_default();
        // SAFETY: the importer's callbacks outlive the instance (the standard's contract).
        let cb = unsafe { functions.as_ref() };
        let (logger, env) = cb.map_or((None, std::ptr::null_mut()), |c| (c.logger, c.environment));
        let fail = |msg: String| {
            if let Some(l) = logger {
                log_with(l, env, &cname, ERROR, "logStatusError", &msg);
            }
            std::ptr::null_mut()
        };
        if fmu_type != 1 {
            return fail("this FMU is for co-simulation only (fmi2CoSimulation)".into());
        }
        let uri = cstr(resource_location);
        let Some(dir) = path_of_uri(&uri) else {
            return fail(format!("resource location `{uri}`: not a file: URI"));
        };
        let model = match load_model(&dir, &cstr(guid)) {
            Ok(m) => m,
            Err(e) => return fail(e),
        };
        let comp = Box::new(Component {
            inst: Instance::new(model),
            name: cname,
            logger,
            env,
            logging: logging_on != 0,
        });
        Box::into_raw(comp).cast::<c_void>()
    }));
    r.unwrap_or(std::ptr::null_mut())
}

/// FMI 2.0 `fmi2FreeInstance`: Frees an instance made by this library (null is ignored).
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2FreeInstance(c: *mut c_void) {
    if c.is_null() {
        return;
    }
    // SAFETY: `c` came from `fmi2Instantiate` and is freed once (the standard's contract).
    let b = unsafe { Box::from_raw(c.cast::<Component>()) };
    let _ = catch_unwind(AssertUnwindSafe(|| drop(b)));
}

/// FMI 2.0 `fmi2SetDebugLogging`: Turns the instance's log messages on or off.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: *mut c_void,
    logging_on: c_int,
    _n: usize,
    _categories: *const *const c_char,
) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            comp.logging = logging_on != 0;
            OK
        })
    }
}

/// FMI 2.0 `fmi2SetupExperiment`: The experiment's start time \[s\]; tolerance and stop time are not used (fixed steps).
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: *mut c_void,
    _tolerance_defined: c_int,
    _tolerance: f64,
    start: f64,
    _stop_defined: c_int,
    _stop: f64,
) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let r = comp.inst.set_start(start);
            comp.status(r)
        })
    }
}

/// FMI 2.0 `fmi2EnterInitializationMode`: Enters initialization: parameters and inputs may be set.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: *mut c_void) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let r = comp.inst.enter_init(None);
            comp.status(r)
        })
    }
}

/// FMI 2.0 `fmi2ExitInitializationMode`: Leaves initialization: the instance is ready to step.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: *mut c_void) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let r = comp.inst.exit_init();
            comp.status(r)
        })
    }
}

/// FMI 2.0 `fmi2Terminate`: Ends the simulation: no more steps until a reset.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Terminate(c: *mut c_void) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            comp.inst.terminate();
            OK
        })
    }
}

/// FMI 2.0 `fmi2Reset`: Back to the state right after instantiation.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Reset(c: *mut c_void) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            comp.inst.reset();
            OK
        })
    }
}

/// The type name a refusal gives: `an Integer` or `a Real`.
fn kind(integer: bool) -> (bool, &'static str) {
    (integer, if integer { "an Integer" } else { "a Real" })
}

/// Gets values of one base type into the importer's array.
unsafe fn get_values<T: Copy>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    out: *mut T,
    integer: bool,
    conv: impl Fn(f64) -> T,
) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let (Some(vrs), Some(vals)) = (slice(vr, n), slice_mut(out, n)) else {
                return comp.refused(crate::instance::refusal("a null value array"));
            };
            {
                let r = comp.inst.get_many(vrs, vals, kind(integer), conv);
                comp.status(r)
            }
        })
    }
}

/// Sets values of one base type from the importer's array.
unsafe fn set_values<T: Copy>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    values: *const T,
    integer: bool,
    conv: impl Fn(T) -> f64,
) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let (Some(vrs), Some(vals)) = (slice(vr, n), slice(values, n)) else {
                return comp.refused(crate::instance::refusal("a null value array"));
            };
            {
                let r = comp.inst.set_many(vrs, vals, kind(integer), conv);
                comp.status(r)
            }
        })
    }
}

/// FMI 2.0 `fmi2GetReal`: Reads `n` Real variables (outputs, inputs, parameters) by value reference.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetReal(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *mut f64,
) -> c_int {
    // SAFETY: the importer passes `n` value references at `vr` and `n` values at `v`, and `c` as for `with` (the standard's contract).
    unsafe { get_values(c, vr, n, v, false, |x| x) }
}

/// FMI 2.0 `fmi2GetInteger`: Reads `n` Integer variables (the axis modes) by value reference.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetInteger(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *mut c_int,
) -> c_int {
    // An integer variable holds 0 or 1 (an axis mode).
    // SAFETY: the importer passes `n` value references at `vr` and `n` values at `v`, and `c` as for `with` (the standard's contract).
    unsafe { get_values(c, vr, n, v, true, |x| if x == 1.0 { 1 } else { 0 }) }
}

/// FMI 2.0 `fmi2SetReal`: Writes `n` Real variables (inputs, tunable parameters) by value reference; a value out of range is refused, logged.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetReal(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *const f64,
) -> c_int {
    // SAFETY: the importer passes `n` value references at `vr` and `n` values at `v`, and `c` as for `with` (the standard's contract).
    unsafe { set_values(c, vr, n, v, false, |x| x) }
}

/// FMI 2.0 `fmi2SetInteger`: Writes `n` Integer variables (the axis modes: 0 displacement, 1 force) by value reference.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetInteger(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *const c_int,
) -> c_int {
    // SAFETY: the importer passes `n` value references at `vr` and `n` values at `v`, and `c` as for `with` (the standard's contract).
    unsafe { set_values(c, vr, n, v, true, f64::from) }
}

/// FMI 2.0 `fmi2DoStep`: Advances the model by the communication step (whole model steps); a step the model cannot make fails the instance until a reset.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2DoStep(c: *mut c_void, t: f64, h: f64, _no_set_prior: c_int) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let r = comp.inst.do_step(t, h);
            comp.status(r)
        })
    }
}

/// Functions this FMU does not offer: each answers `fmi2Error` and logs why.
///
/// Each is declared with its first argument only, the instance: the importer passes the rest
/// of the standard's arguments, which the System V x86-64 calling convention lets a callee
/// that never reads them ignore (the caller owns its stack and registers).
macro_rules! not_offered {
    ($($name:ident: $what:literal),* $(,)?) => {$(
        #[doc = concat!("Not offered (", $what, "): answers an error and logs why.")]
        ///
        /// # Safety
        /// `c` is null or an instance this library made and has not freed.
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn $name(c: *mut c_void) -> c_int {
            // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
            unsafe {
                with::<Component>(c, |comp| {
                    comp.log(ERROR, "logStatusError", concat!(stringify!($name), ": ", $what));
                    ERROR
                })
            }
        }
    )*};
}

not_offered! {
    fmi2GetBoolean: "the FMU has no Boolean variables",
    fmi2SetBoolean: "the FMU has no Boolean variables",
    fmi2GetString: "the FMU has no String variables",
    fmi2SetString: "the FMU has no String variables",
    fmi2GetFMUstate: "FMU state is not offered (canGetAndSetFMUstate=false)",
    fmi2SetFMUstate: "FMU state is not offered (canGetAndSetFMUstate=false)",
    fmi2FreeFMUstate: "FMU state is not offered (canGetAndSetFMUstate=false)",
    fmi2SerializedFMUstateSize: "FMU state is not offered (canSerializeFMUstate=false)",
    fmi2SerializeFMUstate: "FMU state is not offered (canSerializeFMUstate=false)",
    fmi2DeSerializeFMUstate: "FMU state is not offered (canSerializeFMUstate=false)",
    fmi2GetDirectionalDerivative: "directional derivatives are not offered",
    fmi2SetRealInputDerivatives: "input derivatives are not used (canInterpolateInputs=false)",
    fmi2GetRealOutputDerivatives: "output derivatives are not offered (maxOutputDerivativeOrder=0)",
    fmi2CancelStep: "steps are synchronous: there is none to cancel",
    fmi2GetStatus: "steps are synchronous: there is no asynchronous status",
    fmi2GetRealStatus: "steps are synchronous: there is no asynchronous status",
    fmi2GetIntegerStatus: "steps are synchronous: there is no asynchronous status",
    fmi2GetBooleanStatus: "steps are synchronous: there is no asynchronous status",
    fmi2GetStringStatus: "steps are synchronous: there is no asynchronous status",
}

#[cfg(test)]
mod tests {
    #[test]
    fn file_uris_become_paths() {
        use super::path_of_uri;
        use std::path::PathBuf;
        assert_eq!(
            path_of_uri("file:///tmp/a%20b/res"),
            Some(PathBuf::from("/tmp/a b/res"))
        );
        assert_eq!(path_of_uri("file:/tmp/r"), Some(PathBuf::from("/tmp/r")));
        assert_eq!(
            path_of_uri("file://localhost/tmp/r/"),
            Some(PathBuf::from("/tmp/r/"))
        );
        assert_eq!(path_of_uri("http://x/y"), None);
        assert_eq!(path_of_uri("file:///a%2"), Some(PathBuf::from("/a%2")));
    }
}
