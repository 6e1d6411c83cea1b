//! Model configuration files (TOML): what they may say, their defaults and units, and their
//! validation into [`crate::model`] definitions.
//!
//! Owns reading and checking config text. Every error names the file, the key, the value and
//! the line where it can be found; nothing here panics on input. It must not touch CAN,
//! threads or clocks: the result is a model ready to step.

pub mod hil;
mod schema;

use std::fmt;
use std::path::{Path, PathBuf};

use thiserror::Error;

pub use schema::*;

use crate::model::beam::Leaf;
use crate::model::bench::BenchSettings;
use crate::model::equalizer::{Bogie, BogieDef};
use crate::model::friction::UmtriParams;
use crate::model::half::{Bushing, HalfDef, SBumpDef, SectionLaw};
use crate::model::param::{self, LeafStack, Parabolic, Profile};
use crate::model::spring::{EndKind, LeafSpring, SpringDef};
use crate::model::table::Table;
use crate::model::units::{MM, MPA, N_PER_MM};
use crate::model::{AxisMode, Model, ModelError, bench};

/// A config error with the place it was found.
#[derive(Debug, Error)]
pub struct ConfigError {
    pub file: PathBuf,
    /// 1-based line, where it could be located.
    pub line: Option<usize>,
    /// Dotted key, for example `spring.front.leaves[1].thickness_mm`.
    pub key: Option<String>,
    /// The offending value as written.
    pub value: Option<String>,
    pub reason: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if let Some(k) = &self.key {
            write!(f, ": key `{k}`")?;
        }
        if let Some(v) = &self.value {
            write!(f, " = {v}")?;
        }
        write!(f, ": {}", self.reason)
    }
}

/// Config text with its origin, for locating keys in messages.
pub struct Source<'a> {
    pub path: &'a Path,
    pub text: &'a str,
}

impl Source<'_> {
    fn err(&self, key: &str, value: impl fmt::Display, reason: impl Into<String>) -> ConfigError {
        ConfigError {
            file: self.path.to_path_buf(),
            line: locate(self.text, key),
            key: Some(key.to_string()),
            value: Some(value.to_string()),
            reason: reason.into(),
        }
    }

    fn positive(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, v, "must be a finite number > 0"))
        }
    }

    fn nonneg(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(key, v, "must be a finite number ≥ 0"))
        }
    }

    fn finite(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(key, v, "must be a finite number"))
        }
    }

    fn table(
        &self,
        key: &str,
        x: &[f64],
        xs: f64,
        y: &[f64],
        ys: f64,
    ) -> Result<Table, ConfigError> {
        Table::new(
            key,
            x.iter().map(|v| v * xs).collect(),
            y.iter().map(|v| v * ys).collect(),
        )
        .map_err(|e| self.err(key, format!("{x:?} / {y:?}"), e.to_string()))
    }

    fn model(&self, key: &str, e: ModelError) -> ConfigError {
        let value = match &e {
            ModelError::Parameter { value, .. } => value.to_string(),
            _ => "(as configured)".to_string(),
        };
        self.err(key, value, e.to_string())
    }
}

/// Finds the line of a dotted key: the `[table]` header of its parent, then `leaf =` below it.
/// Array indices (`leaves[1]`) locate the array's key. Best effort: `None` if not found.
pub fn locate(text: &str, key: &str) -> Option<usize> {
    let clean: Vec<String> = key
        .split('.')
        .map(|p| p.split('[').next().unwrap_or(p).to_string())
        .collect();
    for split in (0..clean.len()).rev() {
        let (table, rest) = clean.split_at(split);
        let header = table.join(".");
        let Some(first) = rest.first() else { continue };
        let mut in_table = header.is_empty();
        for (i, line) in text.lines().enumerate() {
            let t = line.trim();
            if t.starts_with('[') {
                let name = t.trim_matches(|c| c == '[' || c == ']').trim();
                in_table = name == header;
                continue;
            }
            if in_table {
                let lhs = t.split('=').next().unwrap_or("").trim();
                if lhs == first.as_str() || lhs == rest.join(".") {
                    return Some(i + 1);
                }
            }
        }
    }
    None
}

/// A model built from a config file.
pub enum Built {
    Spring {
        model: Box<LeafSpring>,
        design_load: f64,
        bench: BenchSettings,
        fit: Option<param::Fit>,
    },
    Bogie(Box<Bogie>),
}

impl Built {
    pub fn into_model(self) -> Box<dyn Model> {
        match self {
            Built::Spring { model, .. } => model,
            Built::Bogie(b) => b,
        }
    }
}

/// Reads a config-like file, naming it if it cannot be read.
pub fn read_text(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        line: None,
        key: None,
        value: None,
        reason: format!("cannot read: {e}"),
    })
}

/// Deserializes TOML text (unknown keys are errors), naming the file and line of a failure.
pub fn from_toml<T: serde::de::DeserializeOwned>(
    path: &Path,
    text: &str,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError {
        file: path.to_path_buf(),
        line: e
            .span()
            .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1),
        key: None,
        value: None,
        reason: e.message().to_string(),
    })
}

/// Reads, parses and validates a model config file.
pub fn load(path: &Path) -> Result<Built, ConfigError> {
    let text = read_text(path)?;
    parse(path, &text)
}

/// Parses config text; `path` is used in messages only.
pub fn parse(path: &Path, text: &str) -> Result<Built, ConfigError> {
    let file: ModelFile = from_toml(path, text)?;
    let src = Source { path, text };
    let dt = src.positive("step_us", file.step_us as f64)? * 1e-6;
    match file.kind {
        ModelKind::Spring => {
            let s = file.spring.as_ref().ok_or_else(|| {
                src.err(
                    "spring",
                    "(missing)",
                    "kind = \"spring\" needs a [spring] table",
                )
            })?;
            build_spring(
                &src,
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
            build_bogie(&src, b, dt)
        }
    }
}

fn umtri(src: &Source, key: &str, f: &FrictionConfig) -> Result<UmtriParams, ConfigError> {
    let coulomb = match (&f.coulomb_n, &f.coulomb) {
        (Some(c), None) => Table::constant(src.nonneg(&format!("{key}.coulomb_n"), *c)?),
        (None, Some(t)) => {
            let k = format!("{key}.coulomb");
            let tab = src.table(&k, &t.deflection_mm, MM, &t.force_n, 1.0)?;
            if tab.ys().iter().any(|v| *v < 0.0) {
                return Err(src.err(&k, format!("{:?}", t.force_n), "Coulomb forces must be ≥ 0"));
            }
            tab
        }
        _ => {
            return Err(src.err(
                key,
                "(friction)",
                "give exactly one of `coulomb_n` (constant) or `coulomb` (table)",
            ));
        }
    };
    Ok(UmtriParams {
        coulomb,
        beta_c_loading: src.positive(&format!("{key}.beta_c_loading_mm"), f.beta_c_loading_mm)?
            * MM,
        beta_s_loading: src.finite(&format!("{key}.beta_s_loading"), f.beta_s_loading)?,
        beta_c_unloading: src
            .positive(&format!("{key}.beta_c_unloading_mm"), f.beta_c_unloading_mm)?
            * MM,
        beta_s_unloading: src.finite(&format!("{key}.beta_s_unloading"), f.beta_s_unloading)?,
        v_limit: src.positive(&format!("{key}.v_limit_mm_per_s"), f.v_limit_mm_per_s)? * MM,
        v_viscous: src.finite(&format!("{key}.v_viscous_mm_per_s"), f.v_viscous_mm_per_s)? * MM,
    })
}

fn damper(src: &Source, key: &str, d: &DamperConfig) -> Result<Table, ConfigError> {
    src.table(key, &d.velocity_mm_per_s, MM, &d.force_n, 1.0)
}

struct HalfCommon {
    e: f64,
    g: f64,
    clamp: f64,
    elements: usize,
}

fn half_def(
    src: &Source,
    key: &str,
    h: &HalfConfig,
    c: &HalfCommon,
    sections: Option<Box<dyn SectionLaw>>,
) -> Result<(HalfDef, EndKind), ConfigError> {
    let length = src.positive(&format!("{key}.length_mm"), h.length_mm)? * MM;
    if c.clamp >= length {
        return Err(src.err(
            &format!("{key}.length_mm"),
            h.length_mm,
            format!("must exceed half the clamp length ({:.1} mm)", c.clamp / MM),
        ));
    }
    let sections: Box<dyn SectionLaw> = match (sections, &h.leaves, &h.profile) {
        (Some(s), None, None) => s,
        (Some(_), _, _) => {
            return Err(src.err(
                key,
                "(leaves/profile)",
                "stiffness-based parameterization: this half must not give `leaves` or `profile`",
            ));
        }
        (None, Some(leaves), None) => {
            let wkey = format!("{key}.width_mm");
            let width = src.positive(
                &wkey,
                h.width_mm
                    .ok_or_else(|| src.err(&wkey, "(missing)", "`leaves` need `width_mm`"))?,
            )?;
            if leaves.is_empty() {
                return Err(src.err(&format!("{key}.leaves"), "[]", "needs at least one leaf"));
            }
            let mut out = Vec::new();
            for (i, l) in leaves.iter().enumerate() {
                let t =
                    src.positive(&format!("{key}.leaves[{i}].thickness_mm"), l.thickness_mm)? * MM;
                let lk = format!("{key}.leaves[{i}].length_mm");
                let ext = src.positive(&lk, l.length_mm)? * MM;
                if ext <= c.clamp {
                    return Err(src.err(&lk, l.length_mm, "leaf ends inside the clamp"));
                }
                out.push((
                    Leaf {
                        width: l.width_mm.map_or(Ok(width), |w| {
                            src.positive(&format!("{key}.leaves[{i}].width_mm"), w)
                        })? * MM,
                        thickness: t,
                    },
                    ext.min(length),
                ));
            }
            if out.iter().all(|(_, ext)| *ext < length - 1e-9) {
                return Err(src.err(
                    &format!("{key}.leaves"),
                    format!("{} leaves", leaves.len()),
                    format!(
                        "no leaf reaches the eye at {:.1} mm: the main leaf must",
                        h.length_mm
                    ),
                ));
            }
            Box::new(LeafStack {
                leaves: out,
                e: c.e,
                g: c.g,
            })
        }
        (None, None, Some(p)) => {
            let k = format!("{key}.profile");
            let width = src.table(&format!("{k}.width_mm"), &p.x_mm, MM, &p.width_mm, MM)?;
            let thick = src.table(
                &format!("{k}.thickness_mm"),
                &p.x_mm,
                MM,
                &p.thickness_mm,
                MM,
            )?;
            for (name, t) in [("width_mm", &width), ("thickness_mm", &thick)] {
                if let Some(v) = t.ys().iter().find(|v| **v <= 0.0) {
                    return Err(src.err(&format!("{k}.{name}"), v / MM, "must be > 0"));
                }
            }
            if p.count == 0 {
                return Err(src.err(&format!("{k}.count"), 0, "needs at least one leaf"));
            }
            Box::new(Profile {
                width,
                thickness: thick,
                count: p.count,
                e: c.e,
                g: c.g,
            })
        }
        (None, _, _) => {
            return Err(src.err(
                key,
                "(geometry)",
                "give exactly one of `leaves` or `profile`, or use [spring.stiffness]",
            ));
        }
    };
    let bushing = match (
        h.eye_radial_stiffness_n_per_mm,
        h.eye_axial_stiffness_n_per_mm,
    ) {
        (None, None) => None,
        (r, a) => {
            let radial = src.positive(
                &format!("{key}.eye_radial_stiffness_n_per_mm"),
                r.unwrap_or(f64::NAN),
            )?;
            let axial = src.positive(
                &format!("{key}.eye_axial_stiffness_n_per_mm"),
                a.unwrap_or(f64::NAN),
            )?;
            Some(Bushing {
                radial: radial * N_PER_MM,
                axial: axial * N_PER_MM,
            })
        }
    };
    let s_bump = match &h.s_bump {
        None => None,
        Some(sb) => {
            let k = format!("{key}.s_bump");
            let law = match (&sb.stiffness_n_per_mm, &sb.force_table) {
                (Some(kc), None) => {
                    Table::linear(src.positive(&format!("{k}.stiffness_n_per_mm"), *kc)? * N_PER_MM)
                }
                (None, Some(t)) => {
                    let tk = format!("{k}.force_table");
                    let tab = src.table(&tk, &t.penetration_mm, MM, &t.force_n, 1.0)?;
                    if !tab.is_nondecreasing() || tab.xs()[0] != 0.0 || tab.ys()[0] != 0.0 {
                        return Err(src.err(
                            &tk,
                            format!("{:?}", t.force_n),
                            "must start at (0 mm, 0 N) and never decrease",
                        ));
                    }
                    tab
                }
                _ => {
                    return Err(src.err(
                        &k,
                        "(law)",
                        "give exactly one of `stiffness_n_per_mm` or `force_table`",
                    ));
                }
            };
            Some(SBumpDef {
                x: src.positive(&format!("{k}.x_mm"), sb.x_mm)? * MM,
                gap: src.nonneg(&format!("{k}.gap_mm"), sb.gap_mm)? * MM,
                direction: match sb.direction {
                    BumpDirection::Up => 1.0,
                    BumpDirection::Down => -1.0,
                },
                law,
            })
        }
    };
    let end = match h.end {
        EndConfig::Fixed => EndKind::Fixed,
        EndConfig::Shackle => {
            let k = format!("{key}.shackle_length_mm");
            let l = src.positive(
                &k,
                h.shackle_length_mm
                    .ok_or_else(|| src.err(&k, "(missing)", "a shackle end needs its length"))?,
            )?;
            EndKind::Shackle {
                length: l * MM,
                hanging: h.shackle == ShackleKind::Hanging,
            }
        }
    };
    Ok((
        HalfDef {
            length,
            clamp: c.clamp,
            elements: c.elements,
            eye_radius: src.finite(&format!("{key}.eye_radius_mm"), h.eye_radius_mm)? * MM,
            bushing,
            s_bump,
            sections,
        },
        end,
    ))
}

fn build_spring(
    src: &Source,
    s: &SpringConfig,
    rig: Option<&RigConfig>,
    friction: Option<&FrictionConfig>,
    damper_cfg: Option<&DamperConfig>,
    bench_cfg: &BenchConfig,
    dt: f64,
) -> Result<Built, ConfigError> {
    let elements = s.elements;
    if elements == 0 || elements > crate::model::half::MAX_ELEMENTS {
        return Err(src.err(
            "spring.elements",
            elements,
            "must be 1..=10 per half (seed 001)",
        ));
    }
    let common = HalfCommon {
        e: src.positive("spring.youngs_modulus_mpa", s.youngs_modulus_mpa)? * MPA,
        g: src.positive("spring.shear_modulus_mpa", s.shear_modulus_mpa)? * MPA,
        clamp: 0.5 * src.nonneg("spring.clamp_length_mm", s.clamp_length_mm)? * MM,
        elements,
    };
    let design_load = src.nonneg("spring.design_load_n", s.design_load_n)?;
    let rig = rig.cloned().unwrap_or_default();
    let brake_lever = src.finite("rig.brake_lever_mm", rig.brake_lever_mm)? * MM;
    let modes = [
        rig.modes.brake,
        rig.modes.y,
        rig.modes.z,
        rig.modes.roll,
        rig.modes.windup,
        rig.modes.yaw,
    ];
    let fr = friction.map(|f| umtri(src, "friction", f)).transpose()?;
    let dp = damper_cfg.map(|d| damper(src, "damper", d)).transpose()?;
    let lengths = [
        src.positive("spring.front.length_mm", s.front.length_mm)? * MM,
        src.positive("spring.rear.length_mm", s.rear.length_mm)? * MM,
    ];
    let build = |sections: [Option<Box<dyn SectionLaw>>; 2]| -> Result<LeafSpring, ConfigError> {
        let [sf, sr] = sections;
        let (front, front_end) = half_def(src, "spring.front", &s.front, &common, sf)?;
        let (rear, rear_end) = half_def(src, "spring.rear", &s.rear, &common, sr)?;
        LeafSpring::new(SpringDef {
            front,
            rear,
            front_end,
            rear_end,
            design_load,
            brake_lever,
            friction: fr.clone(),
            damper: dp.clone(),
            dt,
            modes,
        })
        .map_err(|e| src.model("spring", e))
    };
    let (model, fit) = match &s.stiffness {
        None => (build([None, None])?, None),
        Some(st) => {
            let k = "spring.stiffness";
            let target = src.positive(
                &format!("{k}.vertical_rate_n_per_mm"),
                st.vertical_rate_n_per_mm,
            )? * N_PER_MM;
            let width = src.positive(&format!("{k}.width_mm"), st.width_mm)? * MM;
            let sigma_b = src.positive(&format!("{k}.sigma_b_mpa"), st.sigma_b_mpa)? * MPA;
            let ratio = src.positive(&format!("{k}.thickness_ratio"), st.thickness_ratio)?;
            if ratio < 1.0 {
                return Err(src.err(
                    &format!("{k}.thickness_ratio"),
                    ratio,
                    "h_max/h_min must be ≥ 1",
                ));
            }
            let tol = src.positive(&format!("{k}.tolerance"), st.tolerance)?;
            if st.leaf_count == 0 {
                return Err(src.err(&format!("{k}.leaf_count"), 0, "needs at least one leaf"));
            }
            if design_load <= 0.0 {
                return Err(src.err(
                    "spring.design_load_n",
                    design_load,
                    "the stiffness-based parameterization needs F_N > 0",
                ));
            }
            let total = lengths[0] + lengths[1];
            let para = |sigma: f64, i: usize| Parabolic {
                length: lengths[i],
                clamp: common.clamp,
                eye_load: design_load * lengths[1 - i] / total,
                width,
                count: st.leaf_count,
                sigma,
                ratio,
                e: common.e,
                g: common.g,
            };
            let mut last_err = None;
            let fit = param::fit_stiffness(target, sigma_b, tol, |sigma| {
                let mut m = build([
                    Some(Box::new(para(sigma, 0))),
                    Some(Box::new(para(sigma, 1))),
                ])
                .map_err(|e| {
                    let msg = e.to_string();
                    last_err = Some(e);
                    ModelError::Geometry(msg)
                })?;
                bench::vertical_rate(&mut m).map_err(ModelError::Geometry)
            });
            let fit = match (fit, last_err) {
                (Ok(f), _) => f,
                (Err(_), Some(e)) => return Err(e),
                (Err(e), None) => {
                    return Err(src.err(
                        &format!("{k}.vertical_rate_n_per_mm"),
                        st.vertical_rate_n_per_mm,
                        e.to_string(),
                    ));
                }
            };
            (
                build([
                    Some(Box::new(para(fit.sigma, 0))),
                    Some(Box::new(para(fit.sigma, 1))),
                ])?,
                Some(fit),
            )
        }
    };
    let bench = BenchSettings {
        travel: src.positive("bench.travel_mm", bench_cfg.travel_mm)? * MM,
        sweep_points: bench_cfg.sweep_points.max(2),
        amplitude: src.positive("bench.amplitude_mm", bench_cfg.amplitude_mm)? * MM,
        frequency: src.positive("bench.frequency_hz", bench_cfg.frequency_hz)?,
        dt,
    };
    Ok(Built::Spring {
        model: Box::new(model),
        design_load,
        bench,
        fit,
    })
}

fn build_bogie(src: &Source, b: &BogieConfig, dt: f64) -> Result<Built, ConfigError> {
    let preset = b.preset.map(Preset::get);
    let length = src.positive("bogie.equalizer_length_mm", b.equalizer_length_mm)? * MM;
    let c_m = match (b.c_m_nm_per_rad, b.bench_rate_n_per_mm, preset) {
        (Some(c), None, _) => src.nonneg("bogie.c_m_nm_per_rad", c)?,
        (None, Some(k), _) => {
            src.nonneg("bogie.bench_rate_n_per_mm", k)? * N_PER_MM * length * length / 16.0
        }
        (None, None, Some(p)) => p.bench_rate_n_per_m * length * length / 16.0,
        (None, None, None) => {
            return Err(src.err(
                "bogie",
                "(stiffness)",
                "give `preset`, `bench_rate_n_per_mm` or `c_m_nm_per_rad`",
            ));
        }
        (Some(_), Some(_), _) => {
            return Err(src.err(
                "bogie.c_m_nm_per_rad",
                "(both)",
                "give `c_m_nm_per_rad` or `bench_rate_n_per_mm`, not both",
            ));
        }
    };
    let design = src.nonneg("bogie.design_load_per_side_n", b.design_load_per_side_n)?;
    let friction = match (&b.friction, preset) {
        (Some(f), _) => Some(umtri(src, "bogie.friction", f)?),
        (None, Some(p)) if p.coulomb_fraction > 0.0 => Some(UmtriParams {
            // Half the end load times the preset's friction level (leafhil's reading of
            // seed 000 Table 1's "minimum … extremely high").
            coulomb: Table::constant(0.5 * design * p.coulomb_fraction),
            beta_c_loading: 1.0 * MM,
            beta_s_loading: 1e-3,
            beta_c_unloading: 1.0 * MM,
            beta_s_unloading: 1e-3,
            v_limit: 1.0 * MM,
            v_viscous: 0.0,
        }),
        _ => None,
    };
    let damper = b
        .damper
        .as_ref()
        .map(|d| damper(src, "bogie.damper", d))
        .transpose()?;
    Bogie::new(BogieDef {
        spring_track: src.positive("bogie.spring_track_mm", b.spring_track_mm)? * MM,
        length,
        c_m,
        design_load_per_side: design,
        friction,
        damper,
        dt,
    })
    .map(|b| Built::Bogie(Box::new(b)))
    .map_err(|e| src.model("bogie", e))
}

/// The four springs of seed 000 Table 1.
#[derive(Debug, Clone, Copy)]
pub struct PresetData {
    pub leaves: u32,
    /// Bench rate at the trunnion seat (centre load over centre deflection, ends supported).
    pub bench_rate_n_per_m: f64,
    /// Coulomb force per end as a fraction of the end load: leafhil's numbers for the
    /// table's qualitative "leaf friction presence".
    pub coulomb_fraction: f64,
}

impl Preset {
    pub fn get(self) -> PresetData {
        match self {
            Preset::FewLeaf3 => PresetData {
                leaves: 3,
                bench_rate_n_per_m: 360e3,
                coulomb_fraction: 0.01,
            },
            Preset::FewLeaf5 => PresetData {
                leaves: 5,
                bench_rate_n_per_m: 320e3,
                coulomb_fraction: 0.04,
            },
            Preset::MultiLeaf9 => PresetData {
                leaves: 9,
                bench_rate_n_per_m: 2250e3,
                coulomb_fraction: 0.08,
            },
            Preset::MultiLeaf12 => PresetData {
                leaves: 12,
                bench_rate_n_per_m: 3120e3,
                coulomb_fraction: 0.12,
            },
        }
    }
}

impl Default for RigConfig {
    fn default() -> Self {
        Self {
            brake_lever_mm: default_brake_lever(),
            modes: RigModes::default(),
        }
    }
}

impl Default for RigModes {
    fn default() -> Self {
        Self {
            brake: AxisMode::Force,
            y: AxisMode::Force,
            z: AxisMode::Displacement,
            roll: AxisMode::Displacement,
            windup: AxisMode::Force,
            yaw: AxisMode::Displacement,
        }
    }
}
