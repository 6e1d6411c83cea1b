//! The FMI 3.0 co-simulation C functions, shells over [`Instance`] as in [`crate::fmi2`]:
//! pointers checked, panics caught (`fmi3Fatal`, logged), refusals logged with `fmi3Error`;
//! a failed step leaves the instance in error until `fmi3Reset`. Float64 and Int32 variables
//! only; model exchange, scheduled execution, event mode, clocks, FMU state and derivatives
//! are not offered: those functions answer `fmi3Error` and say so.

#![allow(non_snake_case, clippy::missing_safety_doc)]

use std::ffi::{CString, c_char, c_int, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

use crate::ffi::{Shell, cstr, slice, slice_mut, with};
use crate::instance::{Instance, Refusal, load_model, refusal};

/// `fmi3OK`.
pub const OK: c_int = 0;
/// `fmi3Error`.
pub const ERROR: c_int = 3;
/// `fmi3Fatal`.
pub const FATAL: c_int = 4;

/// `fmi3LogMessageCallback`.
pub type LogMessage = unsafe extern "C" fn(*mut c_void, c_int, *const c_char, *const c_char);

/// One FMI 3.0 instance.
pub struct Component {
    inst: Instance,
    logger: Option<LogMessage>,
    env: *mut c_void,
    logging: bool,
}

impl crate::ffi::Shell for Component {
    fn log(&self, status: c_int, category: &str, message: &str) {
        if let Some(l) = self.logger
            && (self.logging || status >= ERROR)
        {
            log_with(l, self.env, status, category, message);
        }
    }
}

fn log_with(l: LogMessage, env: *mut c_void, status: c_int, category: &str, message: &str) {
    let cat = CString::new(category).unwrap_or_default();
    let msg = CString::new(message.replace('\0', " ")).unwrap_or_default();
    // SAFETY: the importer gave this callback for this environment.
    unsafe { l(env, status, cat.as_ptr(), msg.as_ptr()) };
}

/// FMI 3.0 `fmi3GetVersion`: The FMI version this library implements.
#[unsafe(no_mangle)]
pub extern "C" fn fmi3GetVersion() -> *const c_char {
    c"3.0".as_ptr()
}

/// FMI 3.0 `fmi3InstantiateCoSimulation`: A new co-simulation instance of the packed model (its config from the FMU's resources); null when it cannot be made (the reason logged).
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
    _instance_name: *const c_char,
    token: *const c_char,
    resource_path: *const c_char,
    _visible: bool,
    logging_on: bool,
    event_mode_used: bool,
    _early_return_allowed: bool,
    _required_intermediate: *const u32,
    _n_required: usize,
    env: *mut c_void,
    log_message: Option<LogMessage>,
    _intermediate_update: *const c_void,
) -> *mut c_void {
    let r = catch_unwind(AssertUnwindSafe(|| {
        let fail = |msg: String| {
            if let Some(l) = log_message {
                log_with(l, env, ERROR, "logStatusError", &msg);
            }
            std::ptr::null_mut()
        };
        if event_mode_used {
            return fail("event mode is not offered (hasEventMode=false)".into());
        }
        let dir = cstr(resource_path);
        if dir.is_empty() {
            return fail("no resource path: the FMU's model is under resources/".into());
        }
        let model = match load_model(&PathBuf::from(dir), &cstr(token)) {
            Ok(m) => m,
            Err(e) => return fail(e),
        };
        let comp = Box::new(Component {
            inst: Instance::new(model),
            logger: log_message,
            env,
            logging: logging_on,
        });
        Box::into_raw(comp).cast::<c_void>()
    }));
    r.unwrap_or(std::ptr::null_mut())
}

/// FMI 3.0 `fmi3FreeInstance`: Frees an instance made by this library (null is ignored).
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3FreeInstance(c: *mut c_void) {
    if c.is_null() {
        return;
    }
    // SAFETY: `c` came from `fmi3InstantiateCoSimulation` and is freed once.
    let b = unsafe { Box::from_raw(c.cast::<Component>()) };
    let _ = catch_unwind(AssertUnwindSafe(|| drop(b)));
}

/// FMI 3.0 `fmi3SetDebugLogging`: Turns the instance's log messages on or off.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3SetDebugLogging(
    c: *mut c_void,
    logging_on: bool,
    _n: usize,
    _categories: *const *const c_char,
) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            comp.logging = logging_on;
            OK
        })
    }
}

/// FMI 3.0 `fmi3EnterInitializationMode`: Enters initialization: parameters and inputs may be set.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3EnterInitializationMode(
    c: *mut c_void,
    _tolerance_defined: bool,
    _tolerance: f64,
    start: f64,
    _stop_defined: bool,
    _stop: f64,
) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let r = comp.inst.enter_init(Some(start));
            comp.status(r)
        })
    }
}

/// FMI 3.0 `fmi3ExitInitializationMode`: Leaves initialization: the instance is ready to step.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3ExitInitializationMode(c: *mut c_void) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let r = comp.inst.exit_init();
            comp.status(r)
        })
    }
}

/// FMI 3.0 `fmi3EnterStepMode`: Enters step mode (after initialization, as FMI 3.0 orders it).
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3EnterStepMode(c: *mut c_void) -> c_int {
    // Without event mode the instance steps right after initialisation.
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let r = comp.inst.usable("enter step mode");
            comp.status(r)
        })
    }
}

/// FMI 3.0 `fmi3Terminate`: Ends the simulation: no more steps until a reset.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3Terminate(c: *mut c_void) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            comp.inst.terminate();
            OK
        })
    }
}

/// FMI 3.0 `fmi3Reset`: Back to the state right after instantiation.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3Reset(c: *mut c_void) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            comp.inst.reset();
            OK
        })
    }
}

/// The type name a refusal gives: `an Int32` or `a Float64`.
fn kind(integer: bool) -> (bool, &'static str) {
    (integer, if integer { "an Int32" } else { "a Float64" })
}

/// A refusal unless there is one value per variable: this FMU has no arrays.
fn scalars(n: usize, n_values: usize) -> Result<(), Refusal> {
    if n_values == n {
        Ok(())
    } else {
        Err(refusal(format!(
            "{n_values} values for {n} scalar variables: this FMU has no arrays"
        )))
    }
}

/// Gets values of one type into the importer's array.
unsafe fn get_values<T: Copy>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    out: *mut T,
    n_values: usize,
    integer: bool,
    conv: impl Fn(f64) -> T,
) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let (Some(vrs), Some(vals)) = (slice(vr, n), slice_mut(out, n_values)) else {
                return comp.refused(refusal("a null value array"));
            };
            let r = scalars(n, n_values)
                .and_then(|()| comp.inst.get_many(vrs, vals, kind(integer), conv));
            comp.status(r)
        })
    }
}

/// Sets values of one type from the importer's array.
unsafe fn set_values<T: Copy>(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    values: *const T,
    n_values: usize,
    integer: bool,
    conv: impl Fn(T) -> f64,
) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let (Some(vrs), Some(vals)) = (slice(vr, n), slice(values, n_values)) else {
                return comp.refused(refusal("a null value array"));
            };
            let r = scalars(n, n_values)
                .and_then(|()| comp.inst.set_many(vrs, vals, kind(integer), conv));
            comp.status(r)
        })
    }
}

/// FMI 3.0 `fmi3GetFloat64`: Reads `n` Float64 variables (outputs, inputs, parameters) by value reference.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3GetFloat64(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *mut f64,
    nv: usize,
) -> c_int {
    // SAFETY: the importer passes `n` value references at `vr` and `n` values at `v`, and `c` as for `with` (the standard's contract).
    unsafe { get_values(c, vr, n, v, nv, false, |x| x) }
}

/// FMI 3.0 `fmi3SetFloat64`: Writes `n` Float64 variables (inputs, tunable parameters) by value reference; a value out of range is refused, logged.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3SetFloat64(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *const f64,
    nv: usize,
) -> c_int {
    // SAFETY: the importer passes `n` value references at `vr` and `n` values at `v`, and `c` as for `with` (the standard's contract).
    unsafe { set_values(c, vr, n, v, nv, false, |x| x) }
}

/// FMI 3.0 `fmi3GetInt32`: Reads `n` Int32 variables (the axis modes) by value reference.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3GetInt32(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *mut i32,
    nv: usize,
) -> c_int {
    // SAFETY: the importer passes `n` value references at `vr` and `n` values at `v`, and `c` as for `with` (the standard's contract).
    unsafe { get_values(c, vr, n, v, nv, true, |x| if x == 1.0 { 1 } else { 0 }) }
}

/// FMI 3.0 `fmi3SetInt32`: Writes `n` Int32 variables (the axis modes: 0 displacement, 1 force) by value reference.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3SetInt32(
    c: *mut c_void,
    vr: *const u32,
    n: usize,
    v: *const i32,
    nv: usize,
) -> c_int {
    // SAFETY: the importer passes `n` value references at `vr` and `n` values at `v`, and `c` as for `with` (the standard's contract).
    unsafe { set_values(c, vr, n, v, nv, true, f64::from) }
}

/// FMI 3.0 `fmi3DoStep`: Advances the model by the communication step (whole model steps); a step the model cannot make fails the instance until a reset.
///
/// # Safety
/// The importer's pointers are valid as the standard requires; an instance pointer is
/// null or one this library made and has not freed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi3DoStep(
    c: *mut c_void,
    t: f64,
    h: f64,
    _no_set_prior: bool,
    event_handling_needed: *mut bool,
    terminate_simulation: *mut bool,
    early_return: *mut bool,
    last_successful_time: *mut f64,
) -> c_int {
    // SAFETY: `c` is null or an instance this library made and has not freed (the standard's contract); `with` refuses null.
    unsafe {
        with::<Component>(c, |comp| {
            let r = comp.inst.do_step(t, h);
            let status = comp.status(r);
            // SAFETY: each is null or the importer's flag to fill.
            if let Some(p) = event_handling_needed.as_mut() {
                *p = false;
            }
            if let Some(p) = terminate_simulation.as_mut() {
                *p = status != OK;
            }
            if let Some(p) = early_return.as_mut() {
                *p = false;
            }
            if let Some(p) = last_successful_time.as_mut() {
                *p = comp.inst.time();
            }
            status
        })
    }
}

/// A function this FMU does not offer: logs why and answers `fmi3Error` (or, without an
/// instance, returns null or `fmi3Error` as its signature asks).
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

/// FMI 3.0 `fmi3InstantiateModelExchange`: Not offered: this FMU is co-simulation only; always null.
#[unsafe(no_mangle)]
pub extern "C" fn fmi3InstantiateModelExchange() -> *mut c_void {
    std::ptr::null_mut()
}

/// FMI 3.0 `fmi3InstantiateScheduledExecution`: Not offered: this FMU is co-simulation only; always null.
#[unsafe(no_mangle)]
pub extern "C" fn fmi3InstantiateScheduledExecution() -> *mut c_void {
    std::ptr::null_mut()
}

not_offered! {
    fmi3EnterEventMode: "event mode is not offered (hasEventMode=false)",
    fmi3EnterConfigurationMode: "the FMU has no structural parameters",
    fmi3ExitConfigurationMode: "the FMU has no structural parameters",
    fmi3GetFloat32: "the FMU has no Float32 variables",
    fmi3SetFloat32: "the FMU has no Float32 variables",
    fmi3GetInt8: "the FMU has no Int8 variables",
    fmi3SetInt8: "the FMU has no Int8 variables",
    fmi3GetUInt8: "the FMU has no UInt8 variables",
    fmi3SetUInt8: "the FMU has no UInt8 variables",
    fmi3GetInt16: "the FMU has no Int16 variables",
    fmi3SetInt16: "the FMU has no Int16 variables",
    fmi3GetUInt16: "the FMU has no UInt16 variables",
    fmi3SetUInt16: "the FMU has no UInt16 variables",
    fmi3GetUInt32: "the FMU has no UInt32 variables",
    fmi3SetUInt32: "the FMU has no UInt32 variables",
    fmi3GetInt64: "the FMU has no Int64 variables",
    fmi3SetInt64: "the FMU has no Int64 variables",
    fmi3GetUInt64: "the FMU has no UInt64 variables",
    fmi3SetUInt64: "the FMU has no UInt64 variables",
    fmi3GetBoolean: "the FMU has no Boolean variables",
    fmi3SetBoolean: "the FMU has no Boolean variables",
    fmi3GetString: "the FMU has no String variables",
    fmi3SetString: "the FMU has no String variables",
    fmi3GetBinary: "the FMU has no Binary variables",
    fmi3SetBinary: "the FMU has no Binary variables",
    fmi3GetClock: "the FMU has no clocks",
    fmi3SetClock: "the FMU has no clocks",
    fmi3GetIntervalDecimal: "the FMU has no clocks",
    fmi3GetIntervalFraction: "the FMU has no clocks",
    fmi3GetShiftDecimal: "the FMU has no clocks",
    fmi3GetShiftFraction: "the FMU has no clocks",
    fmi3SetIntervalDecimal: "the FMU has no clocks",
    fmi3SetIntervalFraction: "the FMU has no clocks",
    fmi3SetShiftDecimal: "the FMU has no clocks",
    fmi3SetShiftFraction: "the FMU has no clocks",
    fmi3EvaluateDiscreteStates: "event mode is not offered",
    fmi3UpdateDiscreteStates: "event mode is not offered",
    fmi3GetNumberOfVariableDependencies: "variable dependencies are not offered",
    fmi3GetVariableDependencies: "variable dependencies are not offered",
    fmi3GetFMUState: "FMU state is not offered (canGetAndSetFMUState=false)",
    fmi3SetFMUState: "FMU state is not offered (canGetAndSetFMUState=false)",
    fmi3FreeFMUState: "FMU state is not offered (canGetAndSetFMUState=false)",
    fmi3SerializedFMUStateSize: "FMU state is not offered (canSerializeFMUState=false)",
    fmi3SerializeFMUState: "FMU state is not offered (canSerializeFMUState=false)",
    fmi3DeserializeFMUState: "FMU state is not offered (canSerializeFMUState=false)",
    fmi3GetDirectionalDerivative: "derivatives are not offered",
    fmi3GetAdjointDerivative: "derivatives are not offered",
    fmi3GetOutputDerivatives: "output derivatives are not offered",
    fmi3ActivateModelPartition: "scheduled execution is not offered",
    fmi3EnterContinuousTimeMode: "model exchange is not offered",
    fmi3CompletedIntegratorStep: "model exchange is not offered",
    fmi3SetTime: "model exchange is not offered",
    fmi3SetContinuousStates: "model exchange is not offered",
    fmi3GetContinuousStateDerivatives: "model exchange is not offered",
    fmi3GetEventIndicators: "model exchange is not offered",
    fmi3GetContinuousStates: "model exchange is not offered",
    fmi3GetNominalsOfContinuousStates: "model exchange is not offered",
    fmi3GetNumberOfEventIndicators: "model exchange is not offered",
    fmi3GetNumberOfContinuousStates: "model exchange is not offered",
}
