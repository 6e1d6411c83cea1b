//! Analytic checks of the massless model against closed forms (issue: verification).

use leafhil::model::AxisMode::{Displacement as D, Force as F};
use leafhil::model::beam::{Leaf, stack_section};
use leafhil::model::half::{Bushing, Pin};
use leafhil::model::half::{HalfDef, HalfSpring, SBumpDef, Stack};
use leafhil::model::param::{LeafStack, Parabolic, StackLeaf};
use leafhil::model::spring::{AX_Z, EndKind, LeafSpring, SpringDef};
use leafhil::model::table::Table;
use leafhil::model::{AxisMode, bench};
use nalgebra::DMatrix;

const E: f64 = 206e9;
const G: f64 = 79e9;

/// A stack of (width, thickness, reach) leaves; those of the longest reach carry the axial
/// force (they reach the eye).
fn stack(leaves: &[(f64, f64, f64)]) -> Box<LeafStack> {
    let reach = leaves.iter().map(|l| l.2).fold(0.0, f64::max);
    Box::new(LeafStack {
        leaves: leaves
            .iter()
            .map(|&(b, h, ext)| StackLeaf {
                leaf: Leaf {
                    width: b,
                    thickness: h,
                },
                extent: ext,
                axial: ext >= reach,
            })
            .collect(),
        e: E,
        g: G,
    })
}

fn half(length: f64, clamp: f64, elements: usize, leaves: &[(f64, f64, f64)]) -> HalfDef {
    HalfDef {
        length,
        clamp,
        elements,
        eye_radius: 0.0,
        bushing: None,
        s_bump: None,
        sections: stack(leaves),
        stack: Stack::Summed,
    }
}

fn ei(b: f64, h: f64) -> f64 {
    E * b * h.powi(3) / 12.0
}

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

#[test]
fn uniform_cantilever_vertical_rate_is_3ei_over_l3() {
    let (l, c, b, h) = (0.75, 0.08, 0.09, 0.02);
    for n in [1, 3, 10] {
        let hs = HalfSpring::new(half(l, c, n, &[(b, h, l)])).unwrap();
        let lf = l - c;
        assert!(
            rel(hs.k[(2, 2)], 3.0 * ei(b, h) / lf.powi(3)) < 1e-9,
            "n={n}"
        );
    }
}

#[test]
fn whole_spring_rate_is_sum_of_halves_for_symmetric_spring() {
    let (l, c, b, h) = (0.7, 0.1, 0.09, 0.02);
    let def = SpringDef {
        front: half(l, c, 6, &[(b, h, l)]),
        rear: half(l, c, 6, &[(b, h, l)]),
        front_end: EndKind::Fixed,
        rear_end: EndKind::Shackle {
            length: 0.12,
            hanging: true,
        },
        design_load: 0.0,
        brake_lever: 0.5,
        friction: None,
        damper: None,
        dt: 1e-3,
        modes: [F, F, D, D, F, D],
        leaf_stress_ports: false,
    };
    let mut s = LeafSpring::new(def).unwrap();
    let k = bench::vertical_rate(&mut s).unwrap();
    let lf = l - c;
    assert!(rel(k, 2.0 * 3.0 * ei(b, h) / lf.powi(3)) < 1e-6, "k = {k}");
}

#[test]
fn stepped_beam_matches_closed_form() {
    // Two leaves: the main leaf to the eye, a second leaf to 0.45 m. The element boundary sits
    // at the leaf end, so the Hermite solution is exact.
    let (l, c, b, h1, h2, x2) = (0.8, 0.05, 0.08, 0.018, 0.016, 0.45);
    let hs = HalfSpring::new(half(l, c, 4, &[(b, h1, l), (b, h2, x2)])).unwrap();
    let ei_root = ei(b, h1) + ei(b, h2);
    let ei_tip = ei(b, h1);
    let lf = l - c;
    let tip = l - x2; // length of the single-leaf part
    // Unit tip load: δ = tip³/(3EI_tip) + (lf³ − tip³)/(3EI_root).
    let delta = tip.powi(3) / (3.0 * ei_tip) + (lf.powi(3) - tip.powi(3)) / (3.0 * ei_root);
    assert!(
        rel(hs.k[(2, 2)], 1.0 / delta) < 1e-9,
        "{} vs {}",
        hs.k[(2, 2)],
        1.0 / delta
    );
    assert!(
        hs.nodes.iter().any(|&x| (x - x2).abs() < 1e-12),
        "a node at the leaf end"
    );
}

#[test]
fn parabolic_constant_stress_beam_matches_closed_form() {
    let p = Parabolic {
        length: 0.75,
        clamp: 0.07,
        eye_load: 20e3,
        width: 0.09,
        count: 1,
        eye_leaves: 1,
        sigma: 900e6,
        ratio: 3.0,
        e: E,
        g: G,
    };
    let hs = HalfSpring::new(HalfDef {
        length: p.length,
        clamp: p.clamp,
        elements: 4,
        eye_radius: 0.0,
        bushing: None,
        s_bump: None,
        sections: Box::new(p),
        stack: Stack::Summed,
    })
    .unwrap();
    let lf = p.length - p.clamp;
    let i0 = p.width * p.h_max().powi(3) / 12.0;
    let imin = p.width * p.h_min().powi(3) / 12.0;
    let xi0 = p.length - p.transition();
    // δ/F = ξ0³/(3 E I_min) + (2/3) L^1.5 (L^1.5 − ξ0^1.5)/(E I0), L the flexible length.
    let flex = xi0.powi(3) / (3.0 * E * imin)
        + (2.0 / 3.0) * lf.powf(1.5) * (lf.powf(1.5) - xi0.powf(1.5)) / (E * i0);
    assert!(
        rel(hs.k[(2, 2)], 1.0 / flex) < 1e-5,
        "{} vs {}",
        hs.k[(2, 2)],
        1.0 / flex
    );
    // The stress really is constant on the parabolic part: σ = 6 F ξ / (b h²).
    for xi in [0.2, 0.4, 0.6] {
        let h = p.thickness(p.length - xi);
        let sigma = 6.0 * p.eye_load * xi / (p.width * h * h);
        assert!(rel(sigma, p.sigma) < 1e-12);
    }
}

#[test]
fn guyan_reduction_equals_full_solve() {
    let mut d = half(
        0.72,
        0.06,
        7,
        &[(0.09, 0.02, 0.72), (0.09, 0.018, 0.5), (0.09, 0.016, 0.3)],
    );
    d.eye_radius = 0.025;
    d.bushing = Some(Bushing {
        radial: 2e7,
        axial: 1e7,
        twist: Some(2e4),
        yaw: Some(3e4),
    });
    let hs = HalfSpring::new(d).unwrap();
    let full = &hs.full;
    let n = full.k.nrows();
    let m = [3e-4, -2e-3, 0.03, 0.01, 4e-3];
    // Full solve: masters prescribed, slaves free (zero force).
    let slaves: Vec<usize> = (0..n).filter(|i| !full.masters.contains(i)).collect();
    let kss = DMatrix::from_fn(slaves.len(), slaves.len(), |i, j| {
        full.k[(slaves[i], slaves[j])]
    });
    let mut rhs = DMatrix::zeros(slaves.len(), 1);
    for (i, &s) in slaves.iter().enumerate() {
        for (j, &mm) in full.masters.iter().enumerate() {
            rhs[(i, 0)] -= full.k[(s, mm)] * m[j];
        }
    }
    let us = kss.lu().solve(&rhs).unwrap();
    let mut u = DMatrix::zeros(n, 1);
    for (j, &mm) in full.masters.iter().enumerate() {
        u[(mm, 0)] = m[j];
    }
    for (i, &s) in slaves.iter().enumerate() {
        u[(s, 0)] = us[(i, 0)];
    }
    let f = &full.k * &u;
    for j in 0..5 {
        let red: f64 = (0..5).map(|c| hs.k[(j, c)] * m[c]).sum();
        let fullf = f[(full.masters[j], 0)];
        assert!(
            (red - fullf).abs() <= 1e-9 * fullf.abs().max(1.0),
            "master {j}: {red} vs {fullf}"
        );
    }
    // Shortening: the full form on the full displacement equals the reduced form.
    let short_full = 0.5 * (u.transpose() * &full.h * &u)[(0, 0)];
    let mv = nalgebra::SVector::<f64, 6>::new(m[0], m[1], m[2], m[3], m[4], 0.0);
    let short_red = 0.5 * (mv.transpose() * hs.d * mv)[(0, 0)];
    assert!(rel(short_red, short_full) < 1e-9);
}

#[test]
fn shortening_of_uniform_cantilever_is_three_fifths_delta_squared_over_l() {
    let (l, c) = (0.7, 0.0);
    let mut hs = HalfSpring::new(half(l, c, 1, &[(0.09, 0.02, l)])).unwrap();
    let delta = 0.05;
    let expect = 0.6 * delta * delta / l;
    // A free (shackle-like) pin sits at x = −Δ with no axial force.
    let sol = hs.solve(&Pin::new(-expect, 0.0, delta, 0.0, 0.0));
    assert!(sol.converged);
    assert!(
        rel(sol.shortening, expect) < 1e-9,
        "{} vs {expect}",
        sol.shortening
    );
    assert!(
        sol.force[0].abs() < 1e-3 * sol.force[2].abs(),
        "axial {}",
        sol.force[0]
    );
    // A fixed pin takes the shortening as tension: EA·Δ/L to first order.
    let sol = hs.solve(&Pin::new(0.0, 0.0, delta, 0.0, 0.0));
    let ea = E * 0.09 * 0.02;
    assert!(
        rel(sol.force[0], ea * expect / l) < 1e-2,
        "{} vs {}",
        sol.force[0],
        ea * expect / l
    );
}

#[test]
fn sbump_contact_stiffens_and_reports_force() {
    let l = 0.7;
    let mut d = half(l, 0.05, 6, &[(0.09, 0.02, l)]);
    d.s_bump = Some(SBumpDef {
        x: 0.3,
        gap: 0.002,
        direction: 1.0,
        law: Table::linear(5e6),
    });
    let mut hs = HalfSpring::new(d).unwrap();
    assert!(hs.contact_node.is_some());
    let open = hs.solve(&Pin::new(0.0, 0.0, 0.002, 0.0, 0.0));
    assert!(open.converged && open.contact_force == 0.0);
    let closed = hs.solve(&Pin::new(0.0, 0.0, 0.03, 0.0, 0.0));
    assert!(closed.converged && closed.contact_force > 0.0);
    // Stiffer once in contact than the open secant.
    assert!(closed.tangent[(2, 2)] > 1.5 * open.force[2] / 0.002);
}

#[test]
fn equalizer_with_zero_cm_shares_load_equally() {
    use leafhil::model::Model;
    use leafhil::model::equalizer::{Bogie, BogieDef, END_OUT, out};
    let mk = |c_m| {
        Bogie::new(BogieDef {
            spring_track: 1.0,
            length: 1.4,
            c_m,
            design_load_per_side: 60e3,
            friction: None,
            damper: None,
            dt: 1e-3,
        })
        .unwrap()
    };
    let mut b = mk(0.0);
    let mut o = vec![0.0; out::COUNT];
    for z in [[30.0, -20.0, 5.0, 12.0], [-40.0, 40.0, 0.0, 90.0]] {
        assert!(b.step(&z, &mut o).ok());
        for side in 0..2 {
            assert_eq!(o[END_OUT[0][side]], 30e3);
            assert_eq!(o[END_OUT[1][side]], 30e3);
        }
    }
    // With C_M the common-mode rate per end is 2·C_M/a², differential motion still free.
    let (c_m, a) = (80e3, 0.7);
    let mut b = mk(c_m);
    assert!(b.step(&[10.0, 10.0, 10.0, 10.0], &mut o).ok());
    let f = o[END_OUT[0][0]] - 30e3;
    assert!(rel(f, 2.0 * c_m / (a * a) * 0.010) < 1e-12);
    assert!(b.step(&[10.0, 0.0, -10.0, 0.0], &mut o).ok());
    assert_eq!(o[END_OUT[0][0]], 30e3);
    assert_eq!(o[out::AXLE2_MX], 0.0);
}

#[test]
fn vertical_force_depends_on_axis_modes_consistently() {
    // Force-driven z at the force a displacement run produced returns that displacement.
    let l = 0.7;
    let def = || SpringDef {
        front: half(l, 0.08, 6, &[(0.09, 0.02, l), (0.09, 0.02, 0.5)]),
        rear: half(0.8, 0.08, 6, &[(0.09, 0.02, 0.8), (0.09, 0.02, 0.55)]),
        front_end: EndKind::Fixed,
        rear_end: EndKind::Shackle {
            length: 0.12,
            hanging: true,
        },
        design_load: 40e3,
        brake_lever: 0.5,
        friction: None,
        damper: None,
        dt: 1e-3,
        modes: [F, F, D, D, F, D],
        leaf_stress_ports: false,
    };
    let mut s = LeafSpring::new(def()).unwrap();
    let mut t: [(AxisMode, f64); 6] = [
        (F, 3000.0),
        (F, 0.0),
        (D, 0.04),
        (D, 0.0),
        (F, 0.0),
        (D, 0.0),
    ];
    let st = s.solve(&t, false).unwrap();
    t[AX_Z] = (F, st.f_rig[AX_Z]);
    let mut s2 = LeafSpring::new(def()).unwrap();
    let st2 = s2.solve(&t, false).unwrap();
    assert!(
        (st2.rig_pose[AX_Z] - 0.04).abs() < 1e-7,
        "{}",
        st2.rig_pose[AX_Z]
    );
    assert!(
        (st2.f_seat[0] - 3000.0).abs() < 0.2,
        "within the solver tolerance"
    );
    // The design load is carried at the design position.
    let st0 = s
        .solve(
            &[(F, 0.0), (F, 0.0), (D, 0.0), (D, 0.0), (F, 0.0), (D, 0.0)],
            false,
        )
        .unwrap();
    assert!((st0.f_seat[2] - 40e3).abs() < 1e-6);
    let _ = stack_section(std::iter::empty(), E, G);
}

#[test]
fn the_bogie_bench_gives_eq_8_worked_by_hand_for_table_1() {
    // Seed 000 Table 1: bench rate at the trunnion seat (centre load, ends supported), kN/m.
    for (file, table_rate_kn_per_m) in [
        ("config/bogie_few_leaf_3.toml", 360.0),
        ("config/bogie_few_leaf_5.toml", 320.0),
        ("config/bogie_multi_leaf_9.toml", 2250.0),
        ("config/bogie_multi_leaf_12.toml", 3120.0),
    ] {
        let text = std::fs::read_to_string(file).unwrap();
        let t: toml::Table = toml::from_str(&text).unwrap();
        let b = &t["bogie"];
        let mm = |k: &str| b[k].as_integer().unwrap() as f64 * 1e-3;
        let (l_b, b1) = (mm("equalizer_length_mm"), mm("spring_track_mm"));
        let leafhil::config::Built::Bogie(bogie) =
            leafhil::config::load(std::path::Path::new(file)).unwrap()
        else {
            panic!("{file} is a bogie")
        };
        let r = bench::bogie(&bogie);
        // Eq. 8 by hand: the trunnion δ against the ends turns each arm (a = l_b/2) by δ/a, so
        // Δφ = 2δ/a, M = C_M·Δφ, ΔF = M/a per end and 2ΔF on the trunnion: rate 4·C_M/a².
        // The ends moved by h with the trunnion held give the same 2·C_M/a² per end.
        let a = 0.5 * l_b;
        let c_tab = table_rate_kn_per_m * 1e3;
        let c_m = c_tab * a * a / 4.0;
        let k_end = 2.0 * c_m / (a * a);
        assert!(
            rel(r.c_m_nm_per_rad, c_m) < 1e-9,
            "{file}: C_M {}",
            r.c_m_nm_per_rad
        );
        assert!(rel(r.vertical_rate_n_per_m, k_end) < 1e-9, "{file}");
        assert!(
            rel(2.0 * r.vertical_rate_n_per_m, c_tab) < 1e-9,
            "{file}: the table's rate"
        );
        // Eq. 7: rolling both axles by ψ moves the ends ±B1/2·ψ; each axle's moment is
        // B1/2·(F_left − F_right) = B1/2·k·B1·ψ, two axles: k·B1².
        assert!(
            rel(r.roll_rate_nm_per_rad, k_end * b1 * b1) < 1e-9,
            "{file}"
        );
        assert_eq!(r.differential_rate_n_per_m, 0.0, "{file}: equalizing");
        assert!(r.equalizing);
    }
}

/// Only the leaves the eye's force enters stretch with it (issue 10, point 5): a straight
/// half pulled at a fixed eye is the main leaf and the wrapper in series with the bushing, by
/// hand: 1/k = L_f/(E·(A₁+A₂)) + 1/k_b. The other leaves add nothing axially.
#[test]
fn axial_stiffness_comes_from_the_leaves_at_the_eye_only() {
    let (l, c, b) = (0.76, 0.09, 0.09);
    let h = [0.015, 0.015, 0.015, 0.015, 0.015];
    let reach = [0.76, 0.74, 0.62, 0.5, 0.38];
    let k_b = 2e7;
    let build = |wrapped: bool| {
        let leaves = (0..5)
            .map(|i| StackLeaf {
                leaf: Leaf {
                    width: b,
                    thickness: h[i],
                },
                extent: reach[i],
                axial: i == 0 || (i == 1 && wrapped),
            })
            .collect();
        HalfSpring::new(HalfDef {
            length: l,
            clamp: c,
            elements: 6,
            eye_radius: 0.0,
            bushing: Some(Bushing {
                radial: k_b,
                axial: 1e7,
                twist: None,
                yaw: None,
            }),
            s_bump: None,
            sections: Box::new(LeafStack { leaves, e: E, g: G }),
            stack: Stack::Summed,
        })
        .unwrap()
    };
    let lf = l - c;
    let a = b * 0.015;
    // The wrapper ends at 740 mm: from there to the eye only the main leaf carries it.
    let wrap_flex = (reach[1] - c) / (E * 2.0 * a) + (l - reach[1]) / (E * a);
    for (wrapped, flex) in [(false, lf / (E * a)), (true, wrap_flex)] {
        let hs = build(wrapped);
        let expect = 1.0 / (flex + 1.0 / k_b);
        assert!(
            rel(hs.k[(0, 0)], expect) < 1e-9,
            "wrapped {wrapped}: {} vs {expect} N/m",
            hs.k[(0, 0)]
        );
    }
}

/// The eye bushing's conical rates in series with the leaf (issue 10, point 6), by hand for a
/// uniform single leaf with the eye on its axis: twist 1/k = L_f/GJ + 1/k_t; the lateral
/// (y) rate of a cantilever whose tip rotation is held by a spring k_c:
/// 12EI/L³ − (6EI/L²)² / (4EI/L + k_c) — 3EI/L³ free (seed 001), 12EI/L³ clamped.
#[test]
fn eye_bushing_twist_and_yaw_rates_act_in_series() {
    let (l, c, b, t) = (0.7, 0.05, 0.09, 0.02);
    let lf = l - c;
    let sec = stack_section(
        [Leaf {
            width: b,
            thickness: t,
        }],
        E,
        G,
    );
    let build = |twist: Option<f64>, yaw: Option<f64>| {
        let mut d = half(l, c, 4, &[(b, t, l)]);
        d.bushing = Some(Bushing {
            radial: 1e12,
            axial: 1e12,
            twist,
            yaw,
        });
        HalfSpring::new(d).unwrap()
    };
    let series = |a: f64, b: f64| 1.0 / (1.0 / a + 1.0 / b);
    let ei = sec.ei_z;
    let lateral = |kc: f64| {
        let k = 12.0 * ei / lf.powi(3) - (6.0 * ei / lf.powi(2)).powi(2) / (4.0 * ei / lf + kc);
        series(k, 1e12)
    };
    let free = build(None, None);
    assert!(rel(free.k[(3, 3)], sec.gj / lf) < 1e-9, "rigid twist");
    assert!(rel(free.k[(1, 1)], lateral(0.0)) < 1e-6, "free yaw");
    for kk in [5e3, 1.5e4, 1e5] {
        let hs = build(Some(kk), Some(kk));
        let twist = series(sec.gj / lf, kk);
        assert!(
            rel(hs.k[(3, 3)], twist) < 1e-9,
            "{} vs {twist}",
            hs.k[(3, 3)]
        );
        assert!(
            rel(hs.k[(1, 1)], lateral(kk)) < 1e-6,
            "{} vs {}",
            hs.k[(1, 1)],
            lateral(kk)
        );
        // The yaw spring takes the tip's moment: the pin's yaw row sees it.
        assert!(hs.k[(4, 4)] > 0.0 && hs.k[(4, 4)] < kk);
    }
}
