//! The FFD lattice, its motions and its inverses against their contracts, as properties: unmoved
//! control points are the identity bit for bit, a translation translates, an affine motion is
//! reproduced, the exact inverse undoes the map where it does not fold, and every motion's
//! command-line form reads back to the same motion.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use glam::{DMat3, DVec3};
use proptest::prelude::*;
use voxray_core::deform::inverse::{self, TOLERANCE};
use voxray_core::deform::{Axis, InverseMethod, Lattice, Motion};

/// A lattice of random size and subcube edge, and points over its box (as fractions).
fn lattice_and_points() -> impl Strategy<Value = (Lattice, Vec<DVec3>)> {
    let dims = prop::array::uniform3(2usize..80);
    (dims, 1.0f64..12.0, prop::collection::vec(prop::array::uniform3(0.0f64..=1.0), 1..40)).prop_filter_map(
        "the subcube must fit the volume",
        |(dims, edge, fractions)| {
            let lattice = Lattice::new(dims, edge).ok()?;
            let extent = lattice.extent();
            Some((lattice, fractions.into_iter().map(|f| DVec3::from_array(f) * extent).collect()))
        },
    )
}

fn axis() -> impl Strategy<Value = Axis> {
    prop_oneof![Just(Axis::X), Just(Axis::Y), Just(Axis::Z)]
}

fn motion() -> impl Strategy<Value = Motion> {
    prop_oneof![
        (axis(), -50.0f64..50.0, -7.0f64..7.0, 0.0f64..4.0)
            .prop_map(|(axis, amplitude, phase, frequency)| Motion::Sine { axis, amplitude, phase, frequency }),
        (-50.0f64..50.0, -7.0f64..7.0, 0.0f64..4.0).prop_map(|(amplitude, phase, frequency)| Motion::Circle {
            amplitude,
            phase,
            frequency
        }),
        (0.0f64..20.0, any::<u64>()).prop_map(|(amplitude, seed)| Motion::Random { amplitude, seed }),
    ]
}

proptest! {
    #[test]
    fn unmoved_control_points_are_the_identity((lattice, points) in lattice_and_points(), margin in -30.0f64..30.0) {
        for p in points {
            let p = p + DVec3::splat(margin);
            prop_assert_eq!(lattice.map(p), p);
            prop_assert_eq!(lattice.jacobian(p), DMat3::IDENTITY);
            prop_assert_eq!(inverse::first_order(&lattice, p), p);
            prop_assert_eq!(inverse::exact(&lattice, p), Ok(p));
        }
    }

    #[test]
    fn amplitude_zero_is_the_identity((mut lattice, points) in lattice_and_points(), motion in motion()) {
        let still = match motion {
            Motion::Sine { axis, phase, frequency, .. } => Motion::Sine { axis, amplitude: 0.0, phase, frequency },
            Motion::Circle { phase, frequency, .. } => Motion::Circle { amplitude: 0.0, phase, frequency },
            Motion::Random { seed, .. } => Motion::Random { amplitude: 0.0, seed },
            Motion::Points(_) => unreachable!("not generated"),
        };
        motion.apply(&mut lattice).unwrap();
        still.apply(&mut lattice).unwrap();
        prop_assert!(!lattice.is_deformed());
        for p in points {
            prop_assert_eq!(lattice.map(p), p);
        }
    }

    #[test]
    fn a_translation_translates((mut lattice, points) in lattice_and_points(), v in prop::array::uniform3(-20.0f64..20.0)) {
        let v = DVec3::from_array(v);
        lattice.set_each(|_, _| v).unwrap();
        for p in points {
            prop_assert!((lattice.map(p) - (p + v)).length() < 1e-9);
            prop_assert!(lattice.jacobian(p).abs_diff_eq(DMat3::IDENTITY, 1e-12));
            // Inside the box (beyond it the lattice's field fades out) the inverse takes it back.
            let q = p + v;
            if q.cmpge(DVec3::ZERO).all() && q.cmple(lattice.extent()).all() {
                prop_assert!((inverse::exact(&lattice, q).unwrap() - p).length() < 1e-6);
            }
        }
    }

    #[test]
    fn an_affine_motion_is_reproduced(
        (mut lattice, points) in lattice_and_points(),
        a in prop::array::uniform9(-0.3f64..0.3),
        b in prop::array::uniform3(-5.0f64..5.0),
    ) {
        let (a, b) = (DMat3::from_cols_array(&a), DVec3::from_array(b));
        lattice.set_each(|_, rest| a * rest + b).unwrap();
        for p in points {
            let expected = p + a * p + b;
            prop_assert!((lattice.map(p) - expected).length() < 1e-9 * (1.0 + expected.length()));
            prop_assert!(lattice.jacobian(p).abs_diff_eq(DMat3::IDENTITY + a, 1e-12));
        }
    }

    #[test]
    fn the_exact_inverse_undoes_the_circle_wave(
        amplitude in 0.0f64..15.0,
        phase in -3.2f64..3.2,
        fractions in prop::collection::vec(prop::array::uniform3(0.0f64..=1.0), 1..60),
    ) {
        let mut lattice = Lattice::new([256, 256, 128], 8.0).unwrap();
        Motion::Circle { amplitude, phase, frequency: 1.0 }.apply(&mut lattice).unwrap();
        for f in fractions {
            let q = DVec3::from_array(f) * lattice.extent();
            let p = InverseMethod::Exact.invert(&lattice, q).unwrap();
            prop_assert!((lattice.map(p) - q).length() <= TOLERANCE);
        }
    }

    #[test]
    fn command_line_forms_read_back(motion in motion()) {
        prop_assert_eq!(motion.to_string().parse::<Motion>().unwrap(), motion);
    }
}
