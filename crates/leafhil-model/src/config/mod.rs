//! Model configuration files (TOML): what they may say, their defaults and units, and their
//! validation into the model definitions of this crate.
//!
//! Owns reading and checking config text. Every error names the file, the key, the value and
//! the line where it can be found; nothing here panics on input. It must not touch CAN,
//! threads or clocks: the result is a model ready to step.
//!
//! Rooms: `error` (errors and where they are), `schema` (every key, unit and default),
//! `spring`, `bogie` and `assembly` (validation into model definitions). The HIL set-up
//! (`hil.toml`) is the `leafhil` library's: it binds CAN, which this crate never sees.

mod assembly;
mod bogie;
mod error;
mod schema;
mod spring;

use std::path::Path;

pub use bogie::PresetData;
pub use error::{
    ConfigError, Defaults, Files, NoFiles, Source, Spans, from_toml, locate, read_text,
};
pub use schema::*;

use crate::Model;
use crate::assembly::Assembly;
use crate::bench::BenchSettings;
use crate::compensate::{AdaptDef, Compensated, CompensationDef, MAX_DELAY_S, MAX_ORDER};
use crate::equalizer::Bogie;
use crate::param;
use crate::spring::LeafSpring;

/// A model built from a config file.
pub enum Built {
    /// A leaf spring on the test rig (`kind = "spring"`).
    Spring {
        /// The spring, ready to step.
        model: Box<LeafSpring>,
        /// Its design load \[N\].
        design_load: f64,
        /// The `[bench]` settings of `leafhil bench`.
        bench: BenchSettings,
        /// For the stiffness-based parameterization: the fit that met the target rate.
        fit: Option<param::Fit>,
    },
    /// A tandem equalizer (`kind = "bogie"`).
    Bogie(Box<Bogie>),
    /// Named parts stepped together (`kind = "assembly"`).
    Assembly(Box<Assembly>),
    /// Any of these with its displacement inputs predicted over the loop's delay
    /// (`[compensation]`).
    Compensated(Box<Compensated>),
}

impl Built {
    /// The model, whatever its kind.
    pub fn into_model(self) -> Box<dyn Model> {
        match self {
            Built::Spring { model, .. } => model,
            Built::Bogie(b) => b,
            Built::Assembly(a) => a,
            Built::Compensated(c) => c,
        }
    }

    /// The model without its delay compensation (the spring itself, as a reference for
    /// what the rig should feel); the model itself where it has none.
    pub fn uncompensated(self) -> Box<dyn Model> {
        match self {
            Built::Compensated(c) => c.into_inner(),
            other => other.into_model(),
        }
    }
}

pub use assembly::record_text;

/// Reads (through `files`), parses and validates a model config file.
pub fn load(files: &dyn Files, path: &Path) -> Result<Built, ConfigError> {
    load_with(files, path, Defaults::default())
}

/// [`load`] with the meaning of absent keys given (an older record's, say).
pub fn load_with(files: &dyn Files, path: &Path, defaults: Defaults) -> Result<Built, ConfigError> {
    let text = read_text(files, path)?;
    parse_nested(files, path, &text, false, defaults)
}

/// An assembly's parts, each built on its own (for `leafhil bench`), named by prefix; for a
/// spring or bogie file, that one model under the name "".
pub fn load_parts(files: &dyn Files, path: &Path) -> Result<Vec<(String, Built)>, ConfigError> {
    parse_parts(files, path, &read_text(files, path)?)
}

/// [`load_parts`] of a config's text (`path` names it in errors; the files it names are read
/// relative to it through `files`).
pub fn parse_parts(
    files: &dyn Files,
    path: &Path,
    text: &str,
) -> Result<Vec<(String, Built)>, ConfigError> {
    let file: ModelFile = from_toml(path, text)?;
    let src = Source {
        path,
        text,
        files,
        defaults: Defaults::default(),
    };
    if file.kind != ModelKind::Assembly {
        return Ok(vec![(String::new(), parse(files, path, text)?)]);
    }
    let dt = step_s(&src, &file)?;
    assembly::build_parts(&src, file.part.as_deref().unwrap_or(&[]), dt)
}

/// The loop rate bounds: 1 Hz to 10 kHz.
/// Shortest step \[µs\] (10 kHz).
pub const STEP_US_MIN: u32 = 100;
/// Longest step \[µs\] (1 Hz).
pub const STEP_US_MAX: u32 = 1_000_000;

/// The model step [s] from `step_us` or `rate_hz` (one of them; default 1 ms).
fn step_s(src: &Source, file: &ModelFile) -> Result<f64, ConfigError> {
    let us = match (file.step_us, file.rate_hz) {
        (Some(_), Some(r)) => {
            return Err(src.err(
                "rate_hz",
                r.to_string(),
                "give `step_us` or `rate_hz`, not both",
            ));
        }
        (Some(us), None) => {
            if !(STEP_US_MIN..=STEP_US_MAX).contains(&us) {
                return Err(src.err(
                    "step_us",
                    us.to_string(),
                    format!("must be {STEP_US_MIN}…{STEP_US_MAX} µs (10 kHz … 1 Hz)"),
                ));
            }
            us
        }
        (None, Some(r)) => {
            if !(1..=10_000).contains(&r) || 1_000_000 % r != 0 {
                return Err(src.err(
                    "rate_hz",
                    r.to_string(),
                    "must be 1…10000 Hz with a period of whole microseconds (1 000 000 / rate \
                     a whole number)",
                ));
            }
            1_000_000 / r
        }
        (None, None) => 1000,
    };
    Ok(f64::from(us) * 1e-6)
}

/// The text of a config nested in another (an assembly's part, a bogie's equalizer leaf):
/// its file relative to the outer one, or the text given inline (as a record stores it).
/// Returns the path messages name — the file, or the outer file and the key.
fn nested_text(
    src: &Source,
    key: &str,
    config: Option<&std::path::PathBuf>,
    text: Option<&String>,
) -> Result<(std::path::PathBuf, String), ConfigError> {
    match (config, text) {
        (Some(c), None) => {
            let path = src.path.parent().unwrap_or(Path::new(".")).join(c);
            Ok((path.clone(), read_text(src.files, &path)?))
        }
        (None, Some(t)) => Ok((
            std::path::PathBuf::from(format!("{}#{key}", src.path.display())),
            t.clone(),
        )),
        (Some(_), Some(_)) => Err(src.err(
            &format!("{key}.text"),
            "(text)",
            "give the `config` file or its `text`, not both",
        )),
        (None, None) => Err(src.err(
            key,
            "(missing)",
            "needs `config` (a model config file) or `text`",
        )),
    }
}

/// Parses config text; `path` is used in messages (and an assembly's part files are found
/// relative to it, read through `files`).
pub fn parse(files: &dyn Files, path: &Path, text: &str) -> Result<Built, ConfigError> {
    parse_nested(files, path, text, false, Defaults::default())
}

fn parse_nested(
    files: &dyn Files,
    path: &Path,
    text: &str,
    in_assembly: bool,
    defaults: Defaults,
) -> Result<Built, ConfigError> {
    let file: ModelFile = from_toml(path, text)?;
    let src = Source {
        path,
        text,
        files,
        defaults,
    };
    let built = build_kind(&src, &file, in_assembly)?;
    match &file.compensation {
        None => Ok(built),
        Some(c) => {
            compensated(&src, built.into_model(), c).map(|m| Built::Compensated(Box::new(m)))
        }
    }
}

/// `[compensation]` around `model`, each of its keys checked.
fn compensated(
    src: &Source,
    model: Box<dyn Model>,
    c: &CompensationConfig,
) -> Result<Compensated, ConfigError> {
    let order = match c.order {
        None => 2,
        Some(o) => usize::try_from(o)
            .ok()
            .filter(|o| (1..=MAX_ORDER).contains(o))
            .ok_or_else(|| {
                src.err(
                    "compensation.order",
                    o,
                    format!("1 (linear) … {MAX_ORDER} (cubic)"),
                )
            })?,
    };
    if !(c.delay_ms.is_finite() && (0.0..=MAX_DELAY_S * 1e3).contains(&c.delay_ms)) {
        return Err(src.err(
            "compensation.delay_ms",
            c.delay_ms,
            format!("must be 0 … {} ms", MAX_DELAY_S * 1e3),
        ));
    }
    let max_lead = c.max_lead.unwrap_or(5.0);
    if !(max_lead.is_finite() && max_lead > 0.0 && max_lead <= 1000.0) {
        return Err(src.err(
            "compensation.max_lead",
            max_lead,
            "must be > 0 and at most 1000 (mm or mrad)",
        ));
    }
    let ports = match &c.ports {
        Some(p) => p.clone(),
        None => model
            .inputs()
            .iter()
            .filter(|p| p.unit == "mm" || p.unit == "mrad")
            .map(|p| p.name.clone())
            .collect(),
    };
    let def = CompensationDef {
        ports,
        order,
        delay_s: c.delay_ms * 1e-3,
        max_lead,
        adapt: c.adapt.as_ref().map(|a| adapt_def(src, a)).transpose()?,
    };
    Compensated::new(model, &def)
        .map_err(|reason| src.err("compensation.ports", format!("{:?}", def.ports), reason))
}

/// `[compensation.adapt]`, each key range-checked.
fn adapt_def(src: &Source, a: &AdaptConfig) -> Result<AdaptDef, ConfigError> {
    let check = |key: &str, v: f64, lo: f64, hi: f64, why: &str| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(src.err(&format!("compensation.adapt.{key}"), v, why.to_string()))
        }
    };
    let max_ms = MAX_DELAY_S * 1e3;
    let max_delay_ms = check(
        "max_delay_ms",
        a.max_delay_ms.unwrap_or(20.0),
        f64::MIN_POSITIVE,
        max_ms,
        "must be > 0 and at most 50 ms",
    )?;
    Ok(AdaptDef {
        measured: a.measured.clone().unwrap_or_else(|| "z.fz_n".into()),
        window_s: check(
            "window_s",
            a.window_s.unwrap_or(0.5),
            0.05,
            60.0,
            "must be 0.05 … 60 s",
        )?,
        cell_lag_s: check(
            "cell_lag_ms",
            a.cell_lag_ms.unwrap_or(0.0),
            0.0,
            max_ms,
            "must be 0 … 50 ms",
        )? * 1e-3,
        min_fit: check(
            "min_fit",
            a.min_fit.unwrap_or(0.9),
            0.5,
            1.0,
            "must be 0.5 … 1",
        )?,
        max_delay_s: max_delay_ms * 1e-3,
        min_std: check(
            "min_std",
            a.min_std.unwrap_or(100.0),
            0.0,
            1e9,
            "must be ≥ 0",
        )?,
        hold_s: check(
            "hold_s",
            a.hold_s.unwrap_or(1.0),
            0.0,
            60.0,
            "must be 0 … 60 s",
        )?,
    })
}

/// The model of `file`'s kind, uncompensated.
fn build_kind(src: &Source, file: &ModelFile, in_assembly: bool) -> Result<Built, ConfigError> {
    let dt = step_s(src, file)?;
    match file.kind {
        ModelKind::Spring => {
            let s = file.spring.as_ref().ok_or_else(|| {
                src.err(
                    "spring",
                    "(missing)",
                    "kind = \"spring\" needs a [spring] table",
                )
            })?;
            spring::build_spring(
                src,
                s,
                file.rig.as_ref(),
                file.friction.as_ref(),
                file.damper.as_ref(),
                &file.bench,
                dt,
            )
        }
        ModelKind::Bogie => {
            let b = file.bogie.as_ref().ok_or_else(|| {
                src.err(
                    "bogie",
                    "(missing)",
                    "kind = \"bogie\" needs a [bogie] table",
                )
            })?;
            bogie::build_bogie(src, b, dt)
        }
        ModelKind::Assembly => {
            if in_assembly {
                return Err(src.err(
                    "kind",
                    "assembly",
                    "an assembly cannot be a part of another (one level: springs and bogies)",
                ));
            }
            assembly::build_assembly(src, file.part.as_deref().unwrap_or(&[]), dt)
        }
    }
}
