//! Leaf-spring configs into [`crate::spring`] definitions: both parameterizations
//! (geometry- and stiffness-based), eyes, bushings, S-bump, friction and damper.

use super::Built;
use super::error::{ConfigError, Source};
use super::schema::*;
use crate::beam::Leaf;
use crate::bench::BenchSettings;
use crate::friction::UmtriParams;
use crate::half::{Bushing, HalfDef, SBumpDef, SectionLaw, Stack};
use crate::param::{self, LeafStack, Parabolic, Profile, StackLeaf};
use crate::spring::{EndKind, LeafSpring, SpringDef};
use crate::table::Table;
use crate::units::{MM, MPA, N_PER_MM};
use crate::{ModelError, bench};

/// The conical rates of an eye bushing when the config gives none [N·m/rad]: about
/// 260 N·m/deg, a rubber truck eye bushing.
pub const DEFAULT_CONICAL_NM_PER_RAD: f64 = 15_000.0;

/// The most leaves a stack may have: the heaviest multi-leaf springs have about 20; the
/// count sizes loops over the leaves, so it is bounded.
const MAX_LEAVES: usize = 50;

pub(super) fn umtri(
    src: &Source,
    key: &str,
    f: &FrictionConfig,
) -> Result<UmtriParams, ConfigError> {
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

pub(super) fn damper(src: &Source, key: &str, d: &DamperConfig) -> Result<Table, ConfigError> {
    src.table(key, &d.velocity_mm_per_s, MM, &d.force_n, 1.0)
}

struct HalfCommon {
    e: f64,
    g: f64,
    clamp: f64,
    elements: usize,
    stack: Stack,
}

/// One half of a spring from its config: length, sections (stiffness-based, leaf by leaf or
/// as a profile), eye bushing, S-bump, and how its end is held.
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
        (None, Some(leaves), None) => leaf_stack(src, key, h, leaves, c, length)?,
        (None, None, Some(p)) => profile(src, key, p, c)?,
        (None, _, _) => {
            return Err(src.err(
                key,
                "(geometry)",
                "give exactly one of `leaves` or `profile`, or use [spring.stiffness]",
            ));
        }
    };
    Ok((
        HalfDef {
            length,
            clamp: c.clamp,
            elements: c.elements,
            eye_radius: src.finite(&format!("{key}.eye_radius_mm"), h.eye_radius_mm)? * MM,
            bushing: eye_bushing(src, key, h)?,
            s_bump: s_bump(src, key, h)?,
            sections,
            stack: c.stack,
        },
        half_end(src, key, h)?,
    ))
}

/// A half given leaf by leaf: each leaf's width, thickness and extent checked, the main leaf
/// reaching the eye.
fn leaf_stack(
    src: &Source,
    key: &str,
    h: &HalfConfig,
    leaves: &[LeafConfig],
    c: &HalfCommon,
    length: f64,
) -> Result<Box<dyn SectionLaw>, ConfigError> {
    let wkey = format!("{key}.width_mm");
    let width = src.positive(
        &wkey,
        h.width_mm
            .ok_or_else(|| src.err(&wkey, "(missing)", "`leaves` need `width_mm`"))?,
    )?;
    if leaves.is_empty() || leaves.len() > MAX_LEAVES {
        return Err(src.err(
            &format!("{key}.leaves"),
            format!("{} leaves", leaves.len()),
            format!("must be 1…{MAX_LEAVES} leaves"),
        ));
    }
    let mut out = Vec::new();
    for (i, l) in leaves.iter().enumerate() {
        let t = src.positive(&format!("{key}.leaves[{i}].thickness_mm"), l.thickness_mm)? * MM;
        let lk = format!("{key}.leaves[{i}].length_mm");
        let ext = src.positive(&lk, l.length_mm)? * MM;
        if ext <= c.clamp {
            return Err(src.err(&lk, l.length_mm, "leaf ends inside the clamp"));
        }
        let reaches = ext >= length - 1e-9;
        out.push(StackLeaf {
            leaf: Leaf {
                width: l.width_mm.map_or(Ok(width), |w| {
                    src.positive(&format!("{key}.leaves[{i}].width_mm"), w)
                })? * MM,
                thickness: t,
            },
            extent: ext.min(length),
            axial: reaches || l.wraps_eye,
        });
    }
    if out.iter().all(|l| l.extent < length - 1e-9) {
        return Err(src.err(
            &format!("{key}.leaves"),
            format!("{} leaves", leaves.len()),
            format!(
                "no leaf reaches the eye at {:.1} mm: the main leaf must",
                h.length_mm
            ),
        ));
    }
    Ok(Box::new(LeafStack {
        leaves: out,
        e: c.e,
        g: c.g,
    }))
}

/// A half given as width and thickness profiles along it, with a leaf count.
fn profile(
    src: &Source,
    key: &str,
    p: &ProfileConfig,
    c: &HalfCommon,
) -> Result<Box<dyn SectionLaw>, ConfigError> {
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
    if !(1..=MAX_LEAVES).contains(&p.count) {
        return Err(src.err(
            &format!("{k}.count"),
            p.count,
            format!("must be 1…{MAX_LEAVES} leaves"),
        ));
    }
    if !(1..=p.count).contains(&p.eye_leaves) {
        return Err(src.err(
            &format!("{k}.eye_leaves"),
            p.eye_leaves,
            format!("must be 1…count ({})", p.count),
        ));
    }
    Ok(Box::new(Profile {
        width,
        thickness: thick,
        count: p.count,
        eye_leaves: p.eye_leaves,
        e: c.e,
        g: c.g,
    }))
}

/// The eye's bushing: radial and axial rates given together, the conical rates defaulted;
/// none at all is a rigid eye, and a conical rate without the bushing is refused.
fn eye_bushing(src: &Source, key: &str, h: &HalfConfig) -> Result<Option<Bushing>, ConfigError> {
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
            let conical = |name: &str, v: Option<f64>| {
                src.nonneg(
                    &format!("{key}.{name}"),
                    v.unwrap_or(DEFAULT_CONICAL_NM_PER_RAD),
                )
            };
            Some(Bushing {
                radial: radial * N_PER_MM,
                axial: axial * N_PER_MM,
                twist: Some(conical(
                    "eye_twist_stiffness_nm_per_rad",
                    h.eye_twist_stiffness_nm_per_rad,
                )?),
                yaw: Some(conical(
                    "eye_yaw_stiffness_nm_per_rad",
                    h.eye_yaw_stiffness_nm_per_rad,
                )?),
            })
        }
    };
    if bushing.is_none() {
        for (name, v) in [
            (
                "eye_twist_stiffness_nm_per_rad",
                h.eye_twist_stiffness_nm_per_rad,
            ),
            (
                "eye_yaw_stiffness_nm_per_rad",
                h.eye_yaw_stiffness_nm_per_rad,
            ),
        ] {
            if let Some(v) = v {
                return Err(src.err(
                    &format!("{key}.{name}"),
                    v,
                    "an eye bushing's conical rate needs the bushing: give `eye_radial_stiffness_n_per_mm` and `eye_axial_stiffness_n_per_mm` too",
                ));
            }
        }
    }
    Ok(bushing)
}

/// The S-bump (contact with the frame bracket) if the half has one: where, the gap, the
/// direction, a linear rate or a force table.
fn s_bump(src: &Source, key: &str, h: &HalfConfig) -> Result<Option<SBumpDef>, ConfigError> {
    Ok(match &h.s_bump {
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
    })
}

/// How the half's end is held: fixed, or a shackle of its length and kind.
fn half_end(src: &Source, key: &str, h: &HalfConfig) -> Result<EndKind, ConfigError> {
    Ok(match h.end {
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
    })
}

/// The stack as the config says, or as its defaults say where it does not.
fn stack(src: &Source, s: &SpringConfig) -> Result<Stack, ConfigError> {
    Ok(match s.stack.unwrap_or(src.defaults.stack) {
        StackKind::Summed => Stack::Summed,
        StackKind::Tied => Stack::Tied {
            liner: src.within("spring.tip_liner_mm", s.tip_liner_mm, 1.0, 500.0)? * MM,
        },
    })
}

pub(super) fn build_spring(
    src: &Source,
    s: &SpringConfig,
    rig: Option<&RigConfig>,
    friction: Option<&FrictionConfig>,
    damper_cfg: Option<&DamperConfig>,
    bench_cfg: &BenchConfig,
    dt: f64,
) -> Result<Built, ConfigError> {
    let elements = s.elements;
    if elements == 0 || elements > crate::half::MAX_ELEMENTS {
        return Err(src.err(
            "spring.elements",
            elements,
            "must be 1..=10 per half (seed 001)",
        ));
    }
    let common = HalfCommon {
        // Spring steels are 190–215 GPa, composites down to ~30 GPa: a generous bracket.
        e: src.within("spring.youngs_modulus_mpa", s.youngs_modulus_mpa, 1e3, 1e6)? * MPA,
        g: src.within("spring.shear_modulus_mpa", s.shear_modulus_mpa, 1e2, 5e5)? * MPA,
        clamp: 0.5 * src.nonneg("spring.clamp_length_mm", s.clamp_length_mm)? * MM,
        elements,
        stack: stack(src, s)?,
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
            leaf_stress_ports: s
                .leaf_stress_outputs
                .unwrap_or(src.defaults.leaf_stress_outputs),
        })
        .map_err(|e| src.model("spring", e))
    };
    let (model, fit) = match &s.stiffness {
        None => (build([None, None])?, None),
        Some(st) => {
            let (m, f) = stiffness_based(src, st, &build, lengths, &common, design_load)?;
            (m, Some(f))
        }
    };
    let bench = bench_settings(src, bench_cfg, dt)?;
    let mut model = model;
    bench::sanity(&mut model).map_err(|e| src.err("spring", "(as configured)", e))?;
    Ok(Built::Spring {
        model: Box::new(model),
        design_load,
        bench,
        fit,
    })
}

/// A spring built from its halves' section laws (`None`: from the config's leaves).
type Build<'a> = dyn Fn([Option<Box<dyn SectionLaw>>; 2]) -> Result<LeafSpring, ConfigError> + 'a;

/// The stiffness-based parameterization (seed 001 Fig. 2): parabolic halves whose bending
/// stress is iterated until the spring's vertical rate meets `[spring.stiffness]`'s target.
fn stiffness_based(
    src: &Source,
    st: &StiffnessConfig,
    build: &Build<'_>,
    lengths: [f64; 2],
    common: &HalfCommon,
    design_load: f64,
) -> Result<(LeafSpring, param::Fit), ConfigError> {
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
    if !(1..=MAX_LEAVES).contains(&st.leaf_count) {
        return Err(src.err(
            &format!("{k}.leaf_count"),
            st.leaf_count,
            format!("must be 1…{MAX_LEAVES} leaves"),
        ));
    }
    if !(1..=st.leaf_count).contains(&st.eye_leaves) {
        return Err(src.err(
            &format!("{k}.eye_leaves"),
            st.eye_leaves,
            format!("must be 1…leaf_count ({})", st.leaf_count),
        ));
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
        eye_leaves: st.eye_leaves,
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
    Ok((
        build([
            Some(Box::new(para(fit.sigma, 0))),
            Some(Box::new(para(fit.sigma, 1))),
        ])?,
        fit,
    ))
}

/// The `[bench]` settings, each bounded: they size the bench's memory and its run time, never
/// wrapped or looped on.
fn bench_settings(
    src: &Source,
    bench_cfg: &BenchConfig,
    dt: f64,
) -> Result<BenchSettings, ConfigError> {
    let within = |key: &str, v: f64, lo: f64, hi: f64| -> Result<f64, ConfigError> {
        if v.is_finite() && v > lo && v <= hi {
            Ok(v)
        } else {
            Err(src.err(key, v, format!("must be > {lo} and ≤ {hi}")))
        }
    };
    if !(2..=10_000).contains(&bench_cfg.sweep_points) {
        return Err(src.err(
            "bench.sweep_points",
            bench_cfg.sweep_points,
            "must be 2…10000",
        ));
    }
    Ok(BenchSettings {
        travel: within("bench.travel_mm", bench_cfg.travel_mm, 0.0, 500.0)? * MM,
        sweep_points: bench_cfg.sweep_points,
        amplitude: within("bench.amplitude_mm", bench_cfg.amplitude_mm, 0.0, 500.0)? * MM,
        frequency: within(
            "bench.frequency_hz",
            bench_cfg.frequency_hz,
            0.0099,
            (100.0f64).min(0.5 / dt),
        )?,
        dt,
    })
}
