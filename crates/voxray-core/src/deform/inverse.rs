//! Inverse maps from deformed space back to the volume: what bends the rays (SPEC §8 "Inverse ray";
//! dissertation §6.1–6.2.2, eq. 6.6).
//!
//! A renderer of the deformed volume walks straight rays through deformed space and samples the
//! volume where each of their points came from, `p = map⁻¹(q)`. The dissertation takes the
//! first-order inverse `p ≈ q − D(q)` ([`first_order`]; eq. 6.6, `P_inv = 2P − P_ffd(P)` with `P`
//! the point on the ray), whose error is about the displacement's gradient times the displacement.
//! [`exact`] solves `map(p) = q` by Newton's method with the lattice's analytic Jacobian, starting
//! from that estimate, to [`TOLERANCE`]. [`inverse_gap`] measures how far apart the two are.
//!
//! Invariant: where the lattice is undeformed around `q` (its flag, [`Lattice::deformed_at`]) both
//! return `q` itself; neither ever returns a position that is not finite.

use std::fmt;
use std::str::FromStr;

use glam::DVec3;
use rayon::prelude::*;
use thiserror::Error;

use super::DeformError;
use super::lattice::{Lattice, SINGULAR_DETERMINANT};

/// The exact inverse stops when `map(p)` lies this close to `q`, in voxels.
pub const TOLERANCE: f64 = 1.0e-6;

/// The most Newton steps the exact inverse takes.
pub const MAX_STEPS: usize = 32;

/// The most times one Newton step is halved looking for a smaller residual.
const MAX_HALVINGS: usize = 20;

/// Why the exact inverse found no point.
#[derive(Clone, Copy, Debug, Error, PartialEq)]
pub enum InverseError {
    /// The point to invert is not finite.
    #[error("the deformed-space point {q} to invert is not finite")]
    NotFinite {
        /// The point.
        q: DVec3,
    },
    /// Newton's method met a singular Jacobian: there the map folds or crushes space (parts of the
    /// volume interpenetrate) and has no local inverse.
    #[error("the deformation's Jacobian is singular at {at} (parts of the volume fold onto each other there)")]
    Singular {
        /// Where, in undeformed space.
        at: DVec3,
    },
    /// Newton's method stopped short of [`TOLERANCE`].
    #[error("the exact inverse reached only {residual} voxel of its point in {MAX_STEPS} steps, not {TOLERANCE}")]
    NotConverged {
        /// The distance left between `map(p)` and the point, in voxels.
        residual: f64,
    },
}

/// Which inverse a renderer bends its rays by (`--inverse first-order|exact`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum InverseMethod {
    /// Eq. 6.6: `p ≈ q − D(q)`, one evaluation of the lattice.
    #[default]
    FirstOrder,
    /// Newton's method on `map(p) = q` to [`TOLERANCE`].
    Exact,
}

impl InverseMethod {
    /// Every method with its name.
    pub const ALL: [InverseMethod; 2] = [InverseMethod::FirstOrder, InverseMethod::Exact];

    /// `first-order` or `exact`.
    pub fn name(self) -> &'static str {
        match self {
            InverseMethod::FirstOrder => "first-order",
            InverseMethod::Exact => "exact",
        }
    }

    /// The point of undeformed space that `lattice` maps to `q`, by this method.
    pub fn invert(self, lattice: &Lattice, q: DVec3) -> Result<DVec3, InverseError> {
        match self {
            InverseMethod::FirstOrder if q.is_finite() => Ok(first_order(lattice, q)),
            InverseMethod::FirstOrder => Err(InverseError::NotFinite { q }),
            InverseMethod::Exact => exact(lattice, q),
        }
    }

    /// [`InverseMethod::invert`], falling back to the first-order inverse where it has no answer
    /// (the exact inverse where the map folds or Newton does not converge): what a ray's division
    /// points take, so that a ray never loses a point.
    pub fn invert_or_first_order(self, lattice: &Lattice, q: DVec3) -> DVec3 {
        self.invert(lattice, q).unwrap_or_else(|_| first_order(lattice, q))
    }
}

impl FromStr for InverseMethod {
    type Err = DeformError;

    fn from_str(name: &str) -> Result<InverseMethod, DeformError> {
        InverseMethod::ALL
            .into_iter()
            .find(|method| method.name() == name.trim())
            .ok_or_else(|| DeformError::UnknownInverse { name: name.into() })
    }
}

impl fmt::Display for InverseMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The dissertation's first-order inverse (eq. 6.6): `q − D(q)`, the displacement taken at the
/// deformed point. `q` itself where the lattice is undeformed around it.
pub fn first_order(lattice: &Lattice, q: DVec3) -> DVec3 {
    if !lattice.deformed_at(q) {
        return q;
    }
    q - lattice.displacement(q)
}

/// The exact inverse: the `p` with `map(p) = q` within [`TOLERANCE`], by Newton's method with the
/// analytic Jacobian from the first-order estimate, each step halved until the residual shrinks.
/// `q` itself where the lattice is undeformed around it.
///
/// Where the map folds, `q` has several preimages and this finds the one Newton's method reaches
/// from eq. 6.6's estimate; `lattice.jacobian(p).determinant() < 0` tells a folded part. Errors
/// where the Jacobian is singular on the way or [`MAX_STEPS`] do not reach the tolerance.
pub fn exact(lattice: &Lattice, q: DVec3) -> Result<DVec3, InverseError> {
    if !q.is_finite() {
        return Err(InverseError::NotFinite { q });
    }
    if !lattice.deformed_at(q) {
        return Ok(q);
    }
    // Step 1: eq. 6.6's estimate.
    let mut p = first_order(lattice, q);
    let (mut mapped, mut jacobian) = lattice.map_and_jacobian(p);
    let mut residual = (mapped - q).length();
    for _ in 0..MAX_STEPS {
        if residual <= TOLERANCE {
            return Ok(p);
        }
        // Step 2: Newton's step, J(p)·δ = map(p) − q.
        let det = jacobian.determinant();
        if !(det.abs() > SINGULAR_DETERMINANT && det.is_finite()) {
            return Err(InverseError::Singular { at: p });
        }
        let step = jacobian.inverse() * (mapped - q);
        // Step 3: halve it until the residual shrinks; a full step overshoots where the map bends.
        let mut scale = 1.0;
        let mut accepted = None;
        for _ in 0..MAX_HALVINGS {
            let trial = p - step * scale;
            let (trial_mapped, trial_jacobian) = lattice.map_and_jacobian(trial);
            let trial_residual = (trial_mapped - q).length();
            if trial_residual < residual {
                accepted = Some((trial, trial_mapped, trial_jacobian, trial_residual));
                break;
            }
            scale *= 0.5;
        }
        let Some(next) = accepted else {
            return Err(InverseError::NotConverged { residual });
        };
        (p, mapped, jacobian, residual) = next;
    }
    if residual <= TOLERANCE { Ok(p) } else { Err(InverseError::NotConverged { residual }) }
}

/// How far apart the first-order and the exact inverse are over a grid of deformed-space points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InverseGap {
    /// The largest distance between the two, in voxels.
    pub max: f64,
    /// The mean distance, in voxels, over the points the exact inverse found.
    pub mean: f64,
    /// Where (in deformed space) the largest distance is.
    pub at: DVec3,
    /// Points where the exact inverse found a preimage.
    pub evaluated: usize,
    /// Points where it did not ([`InverseError`]): left out of `max` and `mean`.
    pub failed: usize,
}

/// The distance between [`first_order`] and [`exact`] over `samples` points per axis (at least 2)
/// spread evenly over the volume's box `[0, dims − 1]` in deformed space: what eq. 6.6 costs in
/// accuracy. The points are evaluated in parallel.
pub fn inverse_gap(lattice: &Lattice, samples: usize) -> InverseGap {
    let n = samples.max(2);
    let step = lattice.extent() / (n - 1) as f64;
    let empty = InverseGap { max: 0.0, mean: 0.0, at: DVec3::ZERO, evaluated: 0, failed: 0 };
    let merge = |a: InverseGap, b: InverseGap| InverseGap {
        max: a.max.max(b.max),
        at: if b.max > a.max { b.at } else { a.at },
        // `mean` holds the sum until the end.
        mean: a.mean + b.mean,
        evaluated: a.evaluated + b.evaluated,
        failed: a.failed + b.failed,
    };
    let total = (0..n * n * n)
        .into_par_iter()
        .map(|i| {
            let q = DVec3::new((i % n) as f64, (i / n % n) as f64, (i / (n * n)) as f64) * step;
            match exact(lattice, q) {
                Ok(p) => {
                    let gap = (first_order(lattice, q) - p).length();
                    InverseGap { max: gap, mean: gap, at: q, evaluated: 1, failed: 0 }
                }
                Err(_) => InverseGap { failed: 1, ..empty },
            }
        })
        .reduce(|| empty, merge);
    InverseGap { mean: total.mean / total.evaluated.max(1) as f64, ..total }
}

#[cfg(test)]
mod tests {
    use glam::DMat3;

    use super::*;
    use crate::deform::lattice::DEFAULT_SUBCUBE;
    use crate::deform::motion::{Axis, Motion};

    /// BENCH.md's deformation: subcube 8 over a 256×256×128 box, a circle wave at `amplitude`.
    fn circle(amplitude: f64) -> Lattice {
        let mut lattice = Lattice::new([256, 256, 128], DEFAULT_SUBCUBE).unwrap();
        Motion::Circle { amplitude, phase: 0.0, frequency: 1.0 }.apply(&mut lattice).unwrap();
        lattice
    }

    fn points_in(extent: DVec3, count: usize) -> Vec<DVec3> {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..count).map(|_| DVec3::new(next(), next(), next()) * extent).collect()
    }

    #[test]
    fn undeformed_points_invert_to_themselves_exactly() {
        let mut lattice = Lattice::new([96, 96, 96], 8.0).unwrap();
        for q in points_in(lattice.extent(), 500) {
            assert_eq!(first_order(&lattice, q), q);
            assert_eq!(exact(&lattice, q), Ok(q));
        }
        // A moved control point in one corner leaves the far side exactly as it is.
        lattice.set_displacement([2, 2, 2], DVec3::new(3.0, 0.0, 1.0)).unwrap();
        let far = DVec3::new(80.0, 75.5, 90.25);
        assert_eq!(first_order(&lattice, far), far);
        assert_eq!(exact(&lattice, far), Ok(far));
        let near = DVec3::new(5.0, 6.0, 7.0);
        assert_ne!(first_order(&lattice, near), near);
    }

    #[test]
    fn exact_inverse_undoes_the_map_at_amplitude_15() {
        let lattice = circle(15.0);
        for q in points_in(lattice.extent(), 3000) {
            let p = exact(&lattice, q).unwrap();
            assert!((lattice.map(p) - q).length() < 1e-4, "{q}");
            assert!(lattice.jacobian(p).determinant() > 0.0, "amplitude 15 does not fold");
        }
    }

    #[test]
    fn exact_inverse_of_an_affine_motion_is_the_analytic_one() {
        let mut lattice = Lattice::new([64, 64, 64], 8.0).unwrap();
        let a = DMat3::from_cols_array(&[0.2, 0.1, 0.0, -0.15, 0.1, 0.05, 0.0, 0.1, -0.2]);
        let b = DVec3::new(2.0, -1.0, 3.0);
        lattice.set_each(|_, rest| a * rest + b).unwrap();
        let inverse = (DMat3::IDENTITY + a).inverse();
        for q in points_in(DVec3::splat(40.0), 500).into_iter().map(|q| q + 12.0) {
            let p = exact(&lattice, q).unwrap();
            assert!((p - inverse * (q - b)).length() < 1e-5, "{q}");
        }
    }

    #[test]
    fn first_order_and_exact_differ_measurably_at_amplitude_15() {
        let gap = inverse_gap(&circle(15.0), 17);
        assert_eq!(gap.failed, 0);
        assert!(gap.max > 1.0 && gap.mean > 0.1, "{gap:?}");
        // A sine wave moves points across the axis it varies along: there eq. 6.6 is exact, for
        // points whose preimage lies inside the box (beyond it the lattice's field fades out).
        let mut lattice = Lattice::new([256, 256, 128], DEFAULT_SUBCUBE).unwrap();
        Motion::Sine { axis: Axis::X, amplitude: 15.0, phase: 0.0, frequency: 1.0 }.apply(&mut lattice).unwrap();
        for q in points_in(DVec3::new(255.0, 215.0, 127.0), 2000).into_iter().map(|q| q + DVec3::new(0.0, 20.0, 0.0)) {
            let p = exact(&lattice, q).unwrap();
            assert!((first_order(&lattice, q) - p).length() < 1e-9, "{q}");
        }
    }

    #[test]
    fn folding_maps_give_errors_or_true_preimages_never_nan() {
        let mut lattice = Lattice::new([64, 64, 64], 8.0).unwrap();
        Motion::Random { amplitude: 12.0, seed: 3 }.apply(&mut lattice).unwrap();
        let mut failed = 0;
        for q in points_in(lattice.extent(), 2000) {
            match exact(&lattice, q) {
                Ok(p) => assert!((lattice.map(p) - q).length() <= TOLERANCE, "{q}"),
                Err(InverseError::Singular { at }) => {
                    assert!(at.is_finite());
                    failed += 1;
                }
                Err(InverseError::NotConverged { residual }) => {
                    assert!(residual.is_finite() && residual > TOLERANCE);
                    failed += 1;
                }
                Err(InverseError::NotFinite { .. }) => unreachable!("every q is finite"),
            }
            assert!(first_order(&lattice, q).is_finite());
        }
        assert!(failed < 2000);
        let nan = DVec3::new(f64::NAN, 1.0, 1.0);
        assert!(matches!(exact(&lattice, nan), Err(InverseError::NotFinite { .. })));
        assert!(InverseMethod::FirstOrder.invert(&lattice, nan).is_err());
    }

    #[test]
    fn inverse_methods_are_named() {
        for method in InverseMethod::ALL {
            assert_eq!(method.to_string().parse::<InverseMethod>().unwrap(), method);
        }
        let message = "newton".parse::<InverseMethod>().unwrap_err().to_string();
        assert!(message.contains("must be one of: first-order, exact"), "{message}");
    }

    /// The figure: first-order against exact inverse at BENCH.md's circle-wave amplitudes.
    /// `cargo test -p voxray-core --release --lib deform::inverse::tests::report_inverse_gap -- --ignored --nocapture`
    #[test]
    #[ignore = "a report, not a check: prints the inverse gap at amplitudes 15, 30, 45"]
    fn report_inverse_gap() {
        for amplitude in [15.0, 30.0, 45.0] {
            let lattice = circle(amplitude);
            let gap = inverse_gap(&lattice, 129);
            println!(
                "circle amplitude {amplitude}: first-order vs exact max {:.3} voxel at {}, mean {:.3} voxel, \
                 {} points, {} without an exact inverse",
                gap.max, gap.at, gap.mean, gap.evaluated, gap.failed
            );
        }
    }
}
