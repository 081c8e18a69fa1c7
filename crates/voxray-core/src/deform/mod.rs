//! Volume deformation by a B-spline free-form deformation (SPEC §8; dissertation Ch. 5–6).
//!
//! The foundation the deformed ray caster stands on, pure computation:
//!
//! - [`Lattice`]: the uniform cubic B-spline control lattice over the volume's index-space box
//!   (§6.2.1, eqs. 6.2–6.5), its forward map from undeformed to deformed space
//!   ([`Lattice::map`]), the map's analytic Jacobian and the per-subcube "deformed" flags;
//! - [`Motion`]: the space functions that set the control points (sine wave, circle wave, random,
//!   explicit points from JSON) and their command-line form `circle:amplitude=15,phase=0,frequency=1`;
//! - [`inverse`]: the maps from deformed space back to the volume that bend the rays — the
//!   dissertation's first-order inverse (eq. 6.6) and an exact inverse by Newton iteration.
//!
//! Everything is in the volume's index space, in voxels, and computed in `f64`: the exact inverse
//! iterates to 1e-6 voxel, below `f32`'s resolution far from the origin. The renderer converts
//! positions and normal maps to `f32` where it builds the kernel's pieces (`DVec3::as_vec3`,
//! `DMat3::as_mat3`).
//!
//! Invariant: unmoved control points leave space exactly as it is. Where the 64 control points
//! covering a point all rest, [`Lattice::map`] and both inverses return the point itself and
//! [`Lattice::jacobian`] returns exactly `I`; the flags ([`Lattice::deformed_at`]) say where.

use thiserror::Error;

pub mod cache;
pub mod inverse;
pub mod lattice;
pub mod motion;
pub mod paths;

pub use cache::PointCache;
pub use inverse::{InverseError, InverseGap, InverseMethod};
pub use lattice::Lattice;
pub use motion::{Axis, ControlDisplacement, Motion, PointsFile};
pub use paths::{Deformation, Division, InverseRays};

/// What is wrong with a deformation: its lattice, a motion, or a control-point file.
#[derive(Debug, Error)]
pub enum DeformError {
    /// The volume is too thin along some axis for a lattice.
    #[error("a deformation lattice needs at least 2 voxels along every axis, not {dims:?}")]
    Dims {
        /// The volume's dimensions.
        dims: [usize; 3],
    },
    /// The subcube edge is zero, negative, not finite, or longer than the volume.
    #[error(
        "the deformation's subcube edge must be a positive, finite number of voxels no larger than the \
         volume's longest edge ({longest} voxels), not {edge}"
    )]
    Subcube {
        /// The edge asked for.
        edge: f64,
        /// The volume's longest edge in index space (`dims − 1`).
        longest: f64,
    },
    /// The subcube edge is so small that the lattice would exhaust memory.
    #[error(
        "a subcube edge of {edge} voxels needs {count} control points, more than the {limit} a lattice \
         may hold; choose a larger edge"
    )]
    TooManyControlPoints {
        /// The edge asked for.
        edge: f64,
        /// The control points it would need.
        count: u128,
        /// [`lattice::MAX_CONTROL_POINTS`].
        limit: usize,
    },
    /// A control point's index lies outside the lattice.
    #[error("control point ({}, {}, {}) lies outside the lattice of {}×{}×{} control points (indices from 0)",
        index[0], index[1], index[2], points[0], points[1], points[2])]
    ControlPointOutOfRange {
        /// The index given.
        index: [usize; 3],
        /// Control points per axis.
        points: [usize; 3],
    },
    /// A control point's displacement is not finite or is absurdly large.
    #[error(
        "control point ({}, {}, {})'s displacement [{}, {}, {}] must be finite and at most {} voxels on each axis",
        index[0], index[1], index[2], d[0], d[1], d[2], lattice::MAX_DISPLACEMENT
    )]
    Displacement {
        /// The control point.
        index: [usize; 3],
        /// The displacement given, in voxels.
        d: [f64; 3],
    },
    /// A control point is listed twice in one set of explicit displacements.
    #[error("control point ({}, {}, {}) is listed more than once", index[0], index[1], index[2])]
    DuplicateControlPoint {
        /// The control point.
        index: [usize; 3],
    },
    /// A control-point file's subcube edge is zero, negative or not finite.
    #[error("the control-point file's subcube edge must be a positive, finite number of voxels, not {edge}")]
    FileSubcube {
        /// The file's `subcube`.
        edge: f64,
    },
    /// A control-point file was made for another subcube edge than the lattice's.
    #[error("the control points were made for a subcube edge of {file} voxels, the lattice has {lattice}")]
    SubcubeMismatch {
        /// The file's `subcube`.
        file: f64,
        /// The lattice's subcube edge.
        lattice: f64,
    },
    /// A control-point file is not valid JSON of the documented form.
    #[error("control-point JSON: {source}{hint}")]
    Json {
        /// What the JSON parser found.
        source: serde_json::Error,
        /// A hint where the text holds something JSON cannot (NaN, Infinity).
        hint: &'static str,
    },
    /// A motion's name is not one voxray knows.
    #[error("unknown deformation '{name}'; must be one of: {names}", names = motion::motion_names())]
    UnknownMotion {
        /// The name given.
        name: String,
    },
    /// A motion was given a key it does not take.
    #[error("deformation '{motion}' has no key '{key}'; its keys are: {valid}")]
    UnknownKey {
        /// The motion.
        motion: &'static str,
        /// The key given.
        key: String,
        /// The keys it takes, comma separated.
        valid: String,
    },
    /// A motion was given the same key twice.
    #[error("deformation '{motion}' is given '{key}' more than once")]
    DuplicateKey {
        /// The motion.
        motion: &'static str,
        /// The key.
        key: String,
    },
    /// A motion's parameter list holds an item that is not `key=value`.
    #[error("deformation '{motion}': '{item}' is not key=value (e.g. {example})")]
    NotKeyValue {
        /// The motion.
        motion: &'static str,
        /// The item.
        item: String,
        /// The motion's form with every key.
        example: &'static str,
    },
    /// A motion lacks a key it needs.
    #[error("deformation '{motion}' needs {key}=…; its form is {example}")]
    MissingKey {
        /// The motion.
        motion: &'static str,
        /// The key.
        key: &'static str,
        /// The motion's form with every key.
        example: &'static str,
    },
    /// A motion's value could not be read.
    #[error("deformation '{motion}': {key}={value} is not {expected}")]
    BadValue {
        /// The motion.
        motion: &'static str,
        /// The key.
        key: &'static str,
        /// The text given.
        value: String,
        /// What the key takes.
        expected: &'static str,
    },
    /// A motion's parameter is out of range.
    #[error("deformation '{motion}': {key} = {value} must be finite and at most {limit} in size", limit = motion::PARAMETER_LIMIT)]
    Parameter {
        /// The motion.
        motion: &'static str,
        /// The parameter.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// An inverse method's name is not one voxray knows.
    #[error("unknown inverse '{name}'; must be one of: first-order, exact")]
    UnknownInverse {
        /// The name given.
        name: String,
    },
}
