//! Property tests over random geometries, with a deterministic runner (as nalgebra does) so a
//! failure reproduces on every machine.

use leafhil::model::beam::Leaf;
use leafhil::model::half::{Bushing, HalfDef, HalfSpring, Stack};
use leafhil::model::param::{LeafStack, StackLeaf};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

#[derive(Debug, Clone)]
struct Geo {
    length: f64,
    clamp: f64,
    width: f64,
    thick: Vec<f64>,
    reach: Vec<f64>,
    elements: usize,
    eye_radius: f64,
    bushing: Option<(f64, f64)>,
}

fn geo() -> impl Strategy<Value = Geo> {
    (
        0.4f64..1.0,
        0.02f64..0.12,
        0.05f64..0.12,
        prop::collection::vec(0.006f64..0.03, 1..6),
        prop::collection::vec(0.2f64..1.0, 6),
        1usize..=10,
        -0.03f64..0.03,
        prop::option::of((1e6f64..1e8, 1e6f64..1e8)),
    )
        .prop_map(
            |(length, clamp, width, thick, fr, elements, eye_radius, bushing)| {
                // Leaf reaches between the clamp and the eye; the main leaf reaches the eye.
                let reach = fr
                    .iter()
                    .take(thick.len())
                    .enumerate()
                    .map(|(i, f)| {
                        if i == 0 {
                            length
                        } else {
                            clamp + 0.01 + f * (length - clamp - 0.02)
                        }
                    })
                    .collect();
                Geo {
                    length,
                    clamp,
                    width,
                    thick,
                    reach,
                    elements,
                    eye_radius,
                    bushing,
                }
            },
        )
}

fn build(g: &Geo, scale: f64) -> Result<HalfSpring, leafhil::model::ModelError> {
    HalfSpring::new(HalfDef {
        length: g.length,
        clamp: g.clamp,
        elements: g.elements.max(g.thick.len()),
        eye_radius: g.eye_radius,
        bushing: g.bushing.map(|(radial, axial)| Bushing {
            radial,
            axial,
            twist: Some(1.5e4),
            yaw: Some(1.5e4),
        }),
        s_bump: None,
        sections: Box::new(LeafStack {
            leaves: g
                .thick
                .iter()
                .zip(&g.reach)
                .map(|(t, r)| StackLeaf {
                    leaf: Leaf {
                        width: g.width,
                        thickness: t * scale,
                    },
                    extent: *r,
                    axial: *r >= g.length,
                })
                .collect(),
            e: 206e9,
            g: 79e9,
        }),
        stack: Stack::default(),
    })
}

fn runner() -> TestRunner {
    TestRunner::new_with_rng(
        Config {
            cases: 128,
            ..Config::default()
        },
        proptest::test_runner::TestRng::deterministic_rng(
            proptest::test_runner::RngAlgorithm::ChaCha,
        ),
    )
}

#[test]
fn reduced_stiffness_is_symmetric_positive_definite() {
    runner()
        .run(&geo(), |g| {
            let h = match build(&g, 1.0) {
                Ok(h) => h,
                // Too many distinct leaf ends for the element count is a config error, not a bug.
                Err(leafhil::model::ModelError::Geometry(m)) if m.contains("need") => return Ok(()),
                Err(e) => return Err(TestCaseError::fail(e.to_string())),
            };
            let k = h.k.fixed_view::<4, 4>(0, 0).into_owned();
            let asym = (k - k.transpose()).abs().max();
            prop_assert!(asym <= 1e-9 * k.abs().max(), "asymmetry {asym}");
            let eig = k.symmetric_eigen().eigenvalues;
            prop_assert!(eig.iter().all(|&e| e > 0.0), "eigenvalues {eig:?}");
            // Shortening form is positive semi-definite: bending never lengthens the chord.
            let d = h.d.fixed_view::<4, 4>(0, 0).into_owned();
            let de = d.symmetric_eigen().eigenvalues;
            prop_assert!(
                de.iter().all(|&e| e > -1e-9 * d.abs().max()),
                "D eigenvalues {de:?}"
            );
            Ok(())
        })
        .unwrap();
}

#[test]
fn vertical_rate_grows_with_thickness() {
    runner()
        .run(&(geo(), 1.01f64..1.5), |(g, s)| {
            let (Ok(a), Ok(b)) = (build(&g, 1.0), build(&g, s)) else {
                return Ok(());
            };
            prop_assert!(
                b.k[(2, 2)] > a.k[(2, 2)],
                "{} !> {}",
                b.k[(2, 2)],
                a.k[(2, 2)]
            );
            Ok(())
        })
        .unwrap();
}
