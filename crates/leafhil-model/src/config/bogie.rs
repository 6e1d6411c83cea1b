//! Tandem equalizer bogie configs (seed 000) into [`crate::equalizer`] definitions,
//! and the four spring presets of its Table 1.
//!
//! C_M comes from a preset, a bench rate, a figure, or the equalizer leaf's own spring
//! config. From a spring it is k·l_b²/16 with k the spring's tangent vertical rate at its
//! design load: eq. 8's chord angles make a symmetric bend of both arms by h cost
//! 2·ΔF = 16·C_M·h/l_b² at the trunnion, so this C_M gives the bogie exactly the bench rate
//! the leaf has — the definition that matches how the model uses C_M. An end moment per end
//! rotation of a clamped arm would count the arm's slope at the tip, not its chord, and be
//! 3/2 of it for a uniform arm.

use super::Built;
use super::error::{ConfigError, Source};
use super::schema::*;
use super::spring::{damper, umtri};
use crate::bench;
use crate::equalizer::{Bogie, BogieDef};
use crate::friction::UmtriParams;
use crate::spring::AX_Z;
use crate::table::Table;
use crate::units::{MM, N_PER_MM};

/// The equalizer leaf from its own spring config: its eye-to-eye length [m], its tangent
/// vertical rate at its design load [N/m] and that load [N].
struct EqualizerLeaf {
    length: f64,
    rate: f64,
    design_load: f64,
}

fn equalizer_leaf(src: &Source, eq: &EqualizerSpringConfig) -> Result<EqualizerLeaf, ConfigError> {
    let key = "bogie.equalizer";
    let (path, text) = super::nested_text(src, key, eq.config.as_ref(), eq.text.as_ref())?;
    let Built::Spring {
        mut model,
        design_load,
        ..
    } = super::parse_nested(src.files, &path, &text, true, src.defaults)?
    else {
        return Err(src.err(
            &format!("{key}.config"),
            path.display(),
            "the equalizer leaf must be a kind = \"spring\" config",
        ));
    };
    // The tangent at the design load: what the trunnion feels for small bending about the
    // loaded position, the definition eq. 8's linear C_M stands for.
    let rate =
        bench::tangent_rate(&mut model, AX_Z).map_err(|e| src.err(key, path.display(), e))?;
    Ok(EqualizerLeaf {
        length: model.lengths[0] + model.lengths[1],
        rate,
        design_load,
    })
}

pub(super) fn build_bogie(src: &Source, b: &BogieConfig, dt: f64) -> Result<Built, ConfigError> {
    let preset = b.preset.map(Preset::get);
    let leaf = b
        .equalizer
        .as_ref()
        .map(|e| equalizer_leaf(src, e))
        .transpose()?;
    let length = match (b.equalizer_length_mm, &leaf) {
        (Some(l), Some(leaf)) if (l * MM - leaf.length).abs() > 1.0 * MM => {
            return Err(src.err(
                "bogie.equalizer_length_mm",
                l,
                format!(
                    "the equalizer spring is {:.1} mm eye to eye: drop the key or make them agree",
                    leaf.length / MM
                ),
            ));
        }
        (_, Some(leaf)) => leaf.length,
        (l, None) => src.positive("bogie.equalizer_length_mm", l.unwrap_or(1400.0))? * MM,
    };
    if leaf.is_some() && (b.c_m_nm_per_rad.is_some() || b.bench_rate_n_per_mm.is_some()) {
        return Err(src.err(
            "bogie.equalizer",
            "(spring)",
            "C_M comes from the equalizer spring: drop `c_m_nm_per_rad` and `bench_rate_n_per_mm`",
        ));
    }
    let c_m = match (b.c_m_nm_per_rad, b.bench_rate_n_per_mm, preset) {
        _ if leaf.is_some() => leaf.as_ref().map_or(0.0, |l| l.rate) * length * length / 16.0,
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
    let design = src.nonneg(
        "bogie.design_load_per_side_n",
        b.design_load_per_side_n
            .or(leaf.as_ref().map(|l| l.design_load))
            .unwrap_or(0.0),
    )?;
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
    /// Leaves in the equalizer spring.
    pub leaves: u32,
    /// Bench rate at the trunnion seat (centre load over centre deflection, ends supported).
    pub bench_rate_n_per_m: f64,
    /// Coulomb force per end as a fraction of the end load: leafhil's numbers for the
    /// table's qualitative "leaf friction presence".
    pub coulomb_fraction: f64,
}

impl Preset {
    /// The preset's figures.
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
