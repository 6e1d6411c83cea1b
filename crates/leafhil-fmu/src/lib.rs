//! leafhil's models as FMI co-simulation FMUs (FMI 3.0 and FMI 2.0): the shared library an FMU
//! carries, and the model description that says what is in it.
//!
//! One library serves every model: it exports both standards' C functions ([`fmi2`],
//! [`fmi3`]) and builds its model at instantiation from the FMU's `resources/model.toml` (a
//! config with every file it names inlined, as a record stores it). The model is
//! `leafhil-model`'s, the same code at the same step as in the emulator, so an FMU stepped
//! with a record's inputs gives that record's outputs bit for bit.
//!
//! - [`Layout`]: the variables, the one place ports and tunables become value references.
//! - [`describe`]: `modelDescription.xml` for either standard.
//! - [`instance`]: one instance — state machine, steps, values — in safe Rust.
//! - [`fmi2`], [`fmi3`]: the C ABI, each function a thin shell that never lets a panic
//!   cross it.
//!
//! Owns: the C boundary and the description. Must not: do I/O beyond reading its own
//! resources, keep global state (two instances in one process are two springs), or panic
//! across the boundary.

use std::fmt::Write as _;

use leafhil_model::Model;

mod ffi {
    //! What both standards' shells share at the C boundary: the importer's arrays and strings.

    use std::ffi::{CStr, c_char, c_int, c_void};
    use std::panic::{AssertUnwindSafe, catch_unwind};

    use crate::instance::Refusal;

    /// `fmi2OK`, `fmi3OK`: both standards number their statuses alike.
    pub(crate) const OK: c_int = 0;
    /// `fmi2Error`, `fmi3Error`.
    pub(crate) const ERROR: c_int = 3;
    /// `fmi2Fatal`, `fmi3Fatal`.
    pub(crate) const FATAL: c_int = 4;

    /// One standard's instance as its shells see it: a way to the importer's logger.
    pub(crate) trait Shell {
        /// Logs `message` with `status` under `category`, as this standard's logger takes it.
        fn log(&self, status: c_int, category: &str, message: &str);

        /// A refusal's status (`fmiError`), logged.
        fn refused(&self, r: Refusal) -> c_int {
            self.log(ERROR, "logStatusError", &r.message);
            ERROR
        }

        /// `fmiOK`, or the refusal's status, logged.
        fn status(&self, r: Result<(), Refusal>) -> c_int {
            match r {
                Ok(()) => OK,
                Err(e) => self.refused(e),
            }
        }
    }

    /// Runs `f` on the instance behind `c`; a null pointer or a panic is `fmiFatal` (the
    /// panic logged), so no panic unwinds into the importer.
    ///
    /// # Safety
    /// A non-null `c` is an instance of type `C` this library returned and has not freed (the
    /// standards' contract with the importer).
    pub(crate) unsafe fn with<C: Shell>(c: *mut c_void, f: impl FnOnce(&mut C) -> c_int) -> c_int {
        if c.is_null() {
            return FATAL;
        }
        // SAFETY: see the function's contract.
        let comp = unsafe { &mut *c.cast::<C>() };
        match catch_unwind(AssertUnwindSafe(|| f(comp))) {
            Ok(s) => s,
            Err(_) => {
                comp.log(
                    FATAL,
                    "logStatusFatal",
                    "internal error (a panic, caught at the FMU's edge)",
                );
                FATAL
            }
        }
    }

    /// The slice behind an importer's (pointer, length); empty for length 0, `None` for a
    /// null pointer with a length.
    ///
    /// # Safety
    /// A non-null `p` points at `n` elements (the standards' contract with the importer).
    pub(crate) unsafe fn slice<'a, T>(p: *const T, n: usize) -> Option<&'a [T]> {
        if n == 0 {
            return Some(&[]);
        }
        if p.is_null() {
            return None;
        }
        // SAFETY: the importer passes `n` elements at `p`.
        Some(unsafe { std::slice::from_raw_parts(p, n) })
    }

    /// As [`slice`], writable.
    ///
    /// # Safety
    /// As [`slice`], and nothing else refers to them during the call.
    pub(crate) unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> Option<&'a mut [T]> {
        if n == 0 {
            return Some(&mut []);
        }
        if p.is_null() {
            return None;
        }
        // SAFETY: as `slice`, writable.
        Some(unsafe { std::slice::from_raw_parts_mut(p, n) })
    }

    /// An importer's NUL-terminated string (empty for null), lossily UTF-8.
    pub(crate) fn cstr(p: *const c_char) -> String {
        if p.is_null() {
            return String::new();
        }
        // SAFETY: the importer passes NUL-terminated strings.
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

pub mod fmi2;
pub mod fmi3;
pub mod instance;

/// A variable's role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The independent variable, time \[s\] (value reference 0).
    Time,
    /// Input port `i`.
    Input(usize),
    /// Output port `i`.
    Output(usize),
    /// Tunable `i`: a tunable parameter.
    Parameter(usize),
}

/// One FMI variable.
#[derive(Debug, Clone, PartialEq)]
pub struct Var {
    /// Its value reference (unique over all variables).
    pub vr: u32,
    /// Its name: a port's as a record's column names it (`in:z.z_mm`, `out:z.fz_n`: a port
    /// may be both an input and an output), a tunable's as it is (`spring.design_load_n`).
    pub name: String,
    /// What it is.
    pub role: Role,
    /// An integer (an axis mode: 0 displacement, 1 force), else a float64.
    pub integer: bool,
    /// Its unit (empty for none).
    pub unit: String,
    /// Its start value (inputs and parameters).
    pub start: f64,
    /// Its range (parameters).
    pub range: Option<(f64, f64)>,
    /// One line for a person.
    pub doc: String,
}

/// The variables of a model, in value-reference order: time, inputs, outputs, tunables.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// Every variable.
    pub vars: Vec<Var>,
    /// The model's step \[s\]: the FMU's fixed internal step.
    pub step_s: f64,
}

/// An axis mode port: an integer (0 displacement, 1 force), not a float.
fn is_mode(p: &leafhil_model::Port) -> bool {
    p.unit.is_empty() && (p.name == "mode" || p.name.ends_with(".mode"))
}

impl Layout {
    /// The layout of `model`.
    pub fn of(model: &dyn Model) -> Self {
        let mut vars = vec![Var {
            vr: 0,
            name: "time".into(),
            role: Role::Time,
            integer: false,
            unit: "s".into(),
            start: 0.0,
            range: None,
            doc: "simulation time".into(),
        }];
        let sides = [
            (model.inputs(), "in", Role::Input as fn(usize) -> Role),
            (model.outputs(), "out", Role::Output),
        ];
        for (ports, side, role) in sides {
            vars.extend(ports.iter().enumerate().map(|(i, p)| Var {
                vr: 0,
                name: format!("{side}:{}", p.name),
                role: role(i),
                // Axis modes are inputs: an output is a float whatever its name.
                integer: side == "in" && is_mode(p),
                unit: p.unit.into(),
                start: p.default,
                range: None,
                doc: p.doc.into(),
            }));
        }
        vars.extend(model.tunables().into_iter().enumerate().map(|(i, t)| Var {
            vr: 0,
            name: t.name,
            role: Role::Parameter(i),
            integer: false,
            unit: t.unit.into(),
            start: t.value,
            range: Some((t.min, t.max)),
            doc: t.doc.into(),
        }));
        // A variable's value reference is its place in the list: what `var` looks it up by.
        for (i, v) in vars.iter_mut().enumerate() {
            v.vr = u32::try_from(i).unwrap_or(u32::MAX);
        }
        Self {
            vars,
            step_s: model.step_ns() as f64 * 1e-9,
        }
    }

    /// The variable of value reference `vr`.
    pub fn var(&self, vr: u32) -> Option<&Var> {
        self.vars.get(usize::try_from(vr).ok()?)
    }
}

/// A token tying a model description to the model text it was made from (FNV-1a, 64 bits,
/// as hex): instantiation refuses resources that are not the FMU's own.
pub fn token(model_text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in model_text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{{leafhil-{h:016x}}}")
}

/// Which standard.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Version {
    /// FMI 2.0.
    Fmi2,
    /// FMI 3.0.
    Fmi3,
}

impl Version {
    /// The folder under `binaries/` the library goes into.
    pub fn platform_dir(self) -> &'static str {
        match self {
            Self::Fmi2 => "linux64",
            Self::Fmi3 => "x86_64-linux",
        }
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A number as the XML schema's `xs:double` reads it (shortest round trip).
fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:?}")
    } else if x > 0.0 {
        "INF".into()
    } else if x < 0.0 {
        "-INF".into()
    } else {
        "NaN".into()
    }
}

/// SI base-unit exponents and factor of the units ports use (`m`, `kg`, `s`, `rad`).
fn base_unit(u: &str) -> Option<(&'static str, f64)> {
    Some(match u {
        "s" => ("s=\"1\"", 1.0),
        "ns" => ("s=\"1\"", 1e-9),
        "mm" => ("m=\"1\"", 1e-3),
        "m" => ("m=\"1\"", 1.0),
        "N" => ("kg=\"1\" m=\"1\" s=\"-2\"", 1.0),
        "kN" => ("kg=\"1\" m=\"1\" s=\"-2\"", 1e3),
        "N·m" | "N*m" | "Nm" => ("kg=\"1\" m=\"2\" s=\"-2\"", 1.0),
        "mrad" => ("rad=\"1\"", 1e-3),
        "rad" => ("rad=\"1\"", 1.0),
        "N/mm" => ("kg=\"1\" s=\"-2\"", 1e3),
        "N·m/rad" => ("kg=\"1\" m=\"2\" s=\"-2\" rad=\"-1\"", 1.0),
        _ => return None,
    })
}

/// The units the float variables use, each once, sorted.
fn used_units(layout: &Layout) -> Vec<&str> {
    let mut units: Vec<&str> = layout
        .vars
        .iter()
        .filter(|v| !v.integer)
        .map(|v| v.unit.as_str())
        .filter(|u| !u.is_empty())
        .collect();
    units.sort_unstable();
    units.dedup();
    units
}

fn unit_definitions(layout: &Layout, out: &mut String) {
    let units = used_units(layout);
    out.push_str("  <UnitDefinitions>\n");
    for u in units {
        match base_unit(u) {
            Some((exps, factor)) => {
                let f = if factor == 1.0 {
                    String::new()
                } else {
                    format!(" factor=\"{}\"", num(factor))
                };
                let _ = writeln!(
                    out,
                    "    <Unit name=\"{}\"><BaseUnit {exps}{f}/></Unit>",
                    esc(u)
                );
            }
            None => {
                let _ = writeln!(out, "    <Unit name=\"{}\"/>", esc(u));
            }
        }
    }
    out.push_str("  </UnitDefinitions>\n");
}

/// `modelDescription.xml` of `model` (whose text gave `token`) for `version`, its binary
/// named `model_identifier`.
pub fn describe(
    model: &dyn Model,
    version: Version,
    model_identifier: &str,
    token: &str,
    description: &str,
) -> String {
    let layout = Layout::of(model);
    let mut x = String::new();
    x.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let head = Head {
        name: esc(model_identifier),
        desc: esc(description),
        id: esc(model_identifier),
        step: num(layout.step_s),
        token,
    };
    match version {
        Version::Fmi2 => describe_fmi2(&layout, &head, &mut x),
        Version::Fmi3 => describe_fmi3(&layout, &head, &mut x),
    }
    x
}

/// What a model description's head says: names escaped, the step as the XML gives it.
struct Head<'a> {
    name: String,
    desc: String,
    id: String,
    step: String,
    token: &'a str,
}

/// An FMI 2.0 model description of `layout` after the XML declaration in `x`.
fn describe_fmi2(layout: &Layout, head: &Head, x: &mut String) {
    let Head {
        name,
        desc,
        id,
        step,
        token,
    } = head;
    let _ = writeln!(
        x,
        "<fmiModelDescription fmiVersion=\"2.0\" modelName=\"{name}\" guid=\"{token}\" \
         description=\"{desc}\" generationTool=\"leafhil {}\" \
         variableNamingConvention=\"flat\" numberOfEventIndicators=\"0\">",
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(
        x,
        "  <CoSimulation modelIdentifier=\"{id}\" \
         canHandleVariableCommunicationStepSize=\"true\" \
         canInterpolateInputs=\"false\" canBeInstantiatedOnlyOncePerProcess=\"false\" \
         canNotUseMemoryManagementFunctions=\"true\" canGetAndSetFMUstate=\"false\" \
         canSerializeFMUstate=\"false\"/>"
    );
    unit_definitions(layout, x);
    let _ = writeln!(
        x,
        "  <DefaultExperiment startTime=\"0.0\" stepSize=\"{step}\"/>"
    );
    x.push_str("  <ModelVariables>\n");
    let mut index = 0;
    let mut outputs = Vec::new();
    for v in layout.vars.iter().filter(|v| v.role != Role::Time) {
        index += 1;
        let (causality, variability, initial, start) = match v.role {
            Role::Input(_) => (
                "input",
                if v.integer { "discrete" } else { "continuous" },
                "",
                true,
            ),
            Role::Output(_) => {
                outputs.push(index);
                ("output", "continuous", " initial=\"calculated\"", false)
            }
            Role::Parameter(_) => ("parameter", "tunable", " initial=\"exact\"", true),
            Role::Time => continue,
        };
        let _ = writeln!(
            x,
            "    <ScalarVariable name=\"{}\" valueReference=\"{}\" description=\"{}\" \
             causality=\"{causality}\" variability=\"{variability}\"{initial}>",
            esc(&v.name),
            v.vr,
            esc(&v.doc)
        );
        let start = if start {
            format!(
                " start=\"{}\"",
                if v.integer {
                    format!("{}", v.start.round())
                } else {
                    num(v.start)
                }
            )
        } else {
            String::new()
        };
        if v.integer {
            let _ = writeln!(x, "      <Integer min=\"0\" max=\"1\"{start}/>");
        } else {
            let unit = if v.unit.is_empty() {
                String::new()
            } else {
                format!(" unit=\"{}\"", esc(&v.unit))
            };
            let range = v.range.map_or(String::new(), |(lo, hi)| {
                format!(" min=\"{}\" max=\"{}\"", num(lo), num(hi))
            });
            let _ = writeln!(x, "      <Real{unit}{range}{start}/>");
        }
        x.push_str("    </ScalarVariable>\n");
    }
    x.push_str("  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n");
    for i in &outputs {
        let _ = writeln!(x, "      <Unknown index=\"{i}\"/>");
    }
    x.push_str("    </Outputs>\n    <InitialUnknowns>\n");
    for i in &outputs {
        let _ = writeln!(x, "      <Unknown index=\"{i}\"/>");
    }
    x.push_str("    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n");
}

/// FMI 3.0's `<Float64>` or `<Int32>` of variable `v` in `x`; an output's value reference
/// joins `outputs`.
fn fmi3_variable(v: &Var, outputs: &mut Vec<u32>, x: &mut String) {
    let (causality, variability, extra) = match v.role {
        Role::Time => ("independent", "continuous", String::new()),
        Role::Input(_) => (
            "input",
            if v.integer { "discrete" } else { "continuous" },
            format!(
                " start=\"{}\"",
                if v.integer {
                    format!("{}", v.start.round())
                } else {
                    num(v.start)
                }
            ),
        ),
        Role::Output(_) => {
            outputs.push(v.vr);
            (
                "output",
                "continuous",
                " initial=\"calculated\"".to_string(),
            )
        }
        Role::Parameter(_) => {
            let (lo, hi) = v.range.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
            (
                "parameter",
                "tunable",
                format!(
                    " initial=\"exact\" start=\"{}\" min=\"{}\" max=\"{}\"",
                    num(v.start),
                    num(lo),
                    num(hi)
                ),
            )
        }
    };
    let ty = if v.integer { "Int32" } else { "Float64" };
    let unit = if v.unit.is_empty() || v.integer {
        String::new()
    } else {
        format!(" declaredType=\"{}\"", esc(&v.unit))
    };
    let range = if v.integer {
        " min=\"0\" max=\"1\""
    } else {
        ""
    };
    let _ = writeln!(
        x,
        "    <{ty} name=\"{}\" valueReference=\"{}\" description=\"{}\" \
         causality=\"{causality}\" variability=\"{variability}\"{unit}{range}{extra}/>",
        esc(&v.name),
        v.vr,
        esc(&v.doc)
    );
}

/// An FMI 3.0 model description of `layout` after the XML declaration in `x`.
fn describe_fmi3(layout: &Layout, head: &Head, x: &mut String) {
    let Head {
        name,
        desc,
        id,
        step,
        token,
    } = head;
    let _ = writeln!(
        x,
        "<fmiModelDescription fmiVersion=\"3.0\" modelName=\"{name}\" \
         instantiationToken=\"{token}\" description=\"{desc}\" \
         generationTool=\"leafhil {}\" variableNamingConvention=\"flat\">",
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(
        x,
        "  <CoSimulation modelIdentifier=\"{id}\" \
         canHandleVariableCommunicationStepSize=\"true\" fixedInternalStepSize=\"{step}\" \
         canBeInstantiatedOnlyOncePerProcess=\"false\" canGetAndSetFMUState=\"false\" \
         canSerializeFMUState=\"false\" hasEventMode=\"false\" \
         providesIntermediateUpdate=\"false\" canReturnEarlyAfterIntermediateUpdate=\"false\"/>"
    );
    unit_definitions(layout, x);
    // Units through declared types, one per unit: the standard's other way, and the
    // one the `fmi` crate's reader takes (it refuses a `unit` on the variable).
    x.push_str("  <TypeDefinitions>\n");
    for u in used_units(layout) {
        let _ = writeln!(
            x,
            "    <Float64Type name=\"{}\" unit=\"{}\"/>",
            esc(u),
            esc(u)
        );
    }
    x.push_str("  </TypeDefinitions>\n");
    let _ = writeln!(
        x,
        "  <DefaultExperiment startTime=\"0.0\" stepSize=\"{step}\"/>"
    );
    x.push_str("  <ModelVariables>\n");
    let mut outputs = Vec::new();
    for v in &layout.vars {
        fmi3_variable(v, &mut outputs, x);
    }
    x.push_str("  </ModelVariables>\n  <ModelStructure>\n");
    for vr in &outputs {
        let _ = writeln!(x, "    <Output valueReference=\"{vr}\"/>");
    }
    for vr in &outputs {
        let _ = writeln!(x, "    <InitialUnknown valueReference=\"{vr}\"/>");
    }
    x.push_str("  </ModelStructure>\n</fmiModelDescription>\n");
}
