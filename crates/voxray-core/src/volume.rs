//! Scalar volumes and their placement in the world.
//!
//! A [`Volume`] keeps its voxels as loaded (any integer or float type), x fastest, together with the
//! geometry that places index space in world space:
//! `pos_in_world = origin + direction · (spacing ∘ pos_in_index)`.
//! The columns of `direction` are the world directions of the index axes. World ↔ index transforms
//! live here and nowhere else.
//!
//! Invariant: a constructed `Volume` has non-zero dims whose product equals the voxel count, spacing
//! within [`SPACING_RANGE`], a finite direction matrix whose unit columns span a parallelepiped of
//! volume at least [`MIN_DIRECTION_VOLUME`] (no two index axes nearly parallel), finite scaling whose
//! physical values stay finite, and no NaN or infinite voxel. Readers rely on [`Volume::new`] to
//! enforce it.

use glam::{DMat3, DVec3};
use rayon::prelude::*;
use thiserror::Error;

/// Voxel spacings a volume may have, in world units: wide enough for nanometres to light years
/// given in millimetres, narrow enough that squares and products of positions stay finite and
/// normal in `f64`.
pub const SPACING_RANGE: (f64, f64) = (1e-12, 1e12);

/// The smallest volume of the parallelepiped the direction's unit columns span (1 for orthogonal
/// axes; `sin θ` for two axes θ apart): below it the index axes are too nearly parallel to place a
/// voxel (a sheared CT gantry at 60° is 0.87).
pub const MIN_DIRECTION_VOLUME: f64 = 1e-3;

/// Bytes per voxel the render pipeline needs beyond the voxels as loaded, at its peak: classified
/// opacity (2), per-voxel colour (up to 4), the coding array (1) and then either the encoder's
/// temporaries (5) or, once rendering, the octants' leap codes (up to 8, one per octant of view
/// directions used). The readers' memory budget counts these with the loaded voxels
/// ([`pipeline_bytes`]).
pub const PIPELINE_BYTES_PER_VOXEL: u128 = 15;

/// The bytes loading, classifying, encoding and rendering `voxels` voxels stored as `ty` need at
/// the peak: the voxels themselves and [`PIPELINE_BYTES_PER_VOXEL`] more for each. Saturates
/// rather than overflowing, so an absurd count compares as too large.
pub fn pipeline_bytes(voxels: u128, ty: ScalarType) -> u128 {
    voxels.saturating_mul(ty.size() as u128 + PIPELINE_BYTES_PER_VOXEL)
}

/// Voxels per parallel task of the whole-volume scans.
const CHUNK: usize = 1 << 16;

/// `f(0), f(1), …, f(n − 1)`, computed in parallel chunks.
pub(crate) fn par_map<T: Send + Copy + Default>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let mut out = vec![T::default(); n];
    out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, chunk)| {
        for (j, o) in chunk.iter_mut().enumerate() {
            *o = f(c * CHUNK + j);
        }
    });
    out
}

/// The storage type of one voxel, as found in the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ScalarType {
    /// Unsigned 8-bit.
    U8,
    /// Signed 8-bit.
    I8,
    /// Unsigned 16-bit.
    U16,
    /// Signed 16-bit.
    I16,
    /// Unsigned 32-bit.
    U32,
    /// Signed 32-bit.
    I32,
    /// Unsigned 64-bit.
    U64,
    /// Signed 64-bit.
    I64,
    /// 32-bit IEEE float.
    F32,
    /// 64-bit IEEE float.
    F64,
}

impl ScalarType {
    /// Every scalar type, narrowest first.
    pub const ALL: [ScalarType; 10] = [
        ScalarType::U8,
        ScalarType::I8,
        ScalarType::U16,
        ScalarType::I16,
        ScalarType::U32,
        ScalarType::I32,
        ScalarType::U64,
        ScalarType::I64,
        ScalarType::F32,
        ScalarType::F64,
    ];

    /// Bytes per voxel.
    pub fn size(self) -> usize {
        match self {
            ScalarType::U8 | ScalarType::I8 => 1,
            ScalarType::U16 | ScalarType::I16 => 2,
            ScalarType::U32 | ScalarType::I32 | ScalarType::F32 => 4,
            ScalarType::U64 | ScalarType::I64 | ScalarType::F64 => 8,
        }
    }

    /// The smallest and largest value an integer type holds (`None` for the float types).
    pub fn integer_range(self) -> Option<(f64, f64)> {
        Some(match self {
            ScalarType::U8 => (0.0, f64::from(u8::MAX)),
            ScalarType::I8 => (f64::from(i8::MIN), f64::from(i8::MAX)),
            ScalarType::U16 => (0.0, f64::from(u16::MAX)),
            ScalarType::I16 => (f64::from(i16::MIN), f64::from(i16::MAX)),
            ScalarType::U32 => (0.0, f64::from(u32::MAX)),
            ScalarType::I32 => (f64::from(i32::MIN), f64::from(i32::MAX)),
            ScalarType::U64 => (0.0, u64::MAX as f64),
            ScalarType::I64 => (i64::MIN as f64, i64::MAX as f64),
            ScalarType::F32 | ScalarType::F64 => return None,
        })
    }

    /// Whether the type is a floating-point type.
    pub fn is_float(self) -> bool {
        matches!(self, ScalarType::F32 | ScalarType::F64)
    }

    /// Lower-case name (`u8`, `i16`, `f32`, …).
    pub fn name(self) -> &'static str {
        match self {
            ScalarType::U8 => "u8",
            ScalarType::I8 => "i8",
            ScalarType::U16 => "u16",
            ScalarType::I16 => "i16",
            ScalarType::U32 => "u32",
            ScalarType::I32 => "i32",
            ScalarType::U64 => "u64",
            ScalarType::I64 => "i64",
            ScalarType::F32 => "f32",
            ScalarType::F64 => "f64",
        }
    }
}

impl std::fmt::Display for ScalarType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Voxel storage, one variant per [`ScalarType`].
#[derive(Clone, Debug, PartialEq)]
#[allow(missing_docs)]
pub enum Scalars {
    U8(Vec<u8>),
    I8(Vec<i8>),
    U16(Vec<u16>),
    I16(Vec<i16>),
    U32(Vec<u32>),
    I32(Vec<i32>),
    U64(Vec<u64>),
    I64(Vec<i64>),
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// Applies `$body` to the inner vector of a [`Scalars`] whatever its type.
macro_rules! with_scalars {
    ($s:expr, $v:ident => $body:expr) => {
        match $s {
            Scalars::U8($v) => $body,
            Scalars::I8($v) => $body,
            Scalars::U16($v) => $body,
            Scalars::I16($v) => $body,
            Scalars::U32($v) => $body,
            Scalars::I32($v) => $body,
            Scalars::U64($v) => $body,
            Scalars::I64($v) => $body,
            Scalars::F32($v) => $body,
            Scalars::F64($v) => $body,
        }
    };
}

impl Scalars {
    /// The storage type.
    pub fn scalar_type(&self) -> ScalarType {
        match self {
            Scalars::U8(_) => ScalarType::U8,
            Scalars::I8(_) => ScalarType::I8,
            Scalars::U16(_) => ScalarType::U16,
            Scalars::I16(_) => ScalarType::I16,
            Scalars::U32(_) => ScalarType::U32,
            Scalars::I32(_) => ScalarType::I32,
            Scalars::U64(_) => ScalarType::U64,
            Scalars::I64(_) => ScalarType::I64,
            Scalars::F32(_) => ScalarType::F32,
            Scalars::F64(_) => ScalarType::F64,
        }
    }

    /// Number of voxels.
    pub fn len(&self) -> usize {
        with_scalars!(self, v => v.len())
    }

    /// Whether there are no voxels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The stored (unscaled) value of voxel `i` as `f64`. Panics if `i` is out of range.
    #[inline]
    #[allow(clippy::unnecessary_cast)] // the macro casts every type, f64 included
    pub fn get_f64(&self, i: usize) -> f64 {
        with_scalars!(self, v => v[i] as f64)
    }

    /// Calls `f(i, value)` for every voxel, in order, with the stored value as `f64`.
    #[allow(clippy::unnecessary_cast)] // the macro casts every type, f64 included
    pub fn for_each_f64(&self, mut f: impl FnMut(usize, f64)) {
        with_scalars!(self, v => v.iter().enumerate().for_each(|(i, x)| f(i, *x as f64)))
    }

    /// Index of the first NaN or infinite voxel, if any (integer types have none).
    pub fn first_non_finite(&self) -> Option<usize> {
        match self {
            Scalars::F32(v) => v.iter().position(|x| !x.is_finite()),
            Scalars::F64(v) => v.iter().position(|x| !x.is_finite()),
            _ => None,
        }
    }

    /// Converts every voxel to `f32` (stored values, no scaling).
    #[allow(clippy::unnecessary_cast)] // the macro casts every type, f64 included
    pub fn to_f32_vec(&self) -> Vec<f32> {
        with_scalars!(self, v => v.iter().map(|x| *x as f32).collect())
    }

    /// Minimum and maximum stored value (`None` when empty), NaNs ignored; in parallel chunks.
    /// Integers are compared as stored (a vectorised fold) and converted once: the conversion to
    /// `f64` keeps their order, so the result is the same.
    #[allow(clippy::unnecessary_cast)] // the macro casts every type, f64 included
    pub fn min_max(&self) -> Option<(f64, f64)> {
        if self.is_empty() {
            return None;
        }
        macro_rules! integers {
            ($v:expr) => {{
                let (lo, hi) = $v
                    .par_chunks(CHUNK)
                    .map(|c| c.iter().fold((c[0], c[0]), |(lo, hi), &x| (lo.min(x), hi.max(x))))
                    .reduce_with(|a, b| (a.0.min(b.0), a.1.max(b.1)))?;
                Some((lo as f64, hi as f64))
            }};
        }
        let fold = |(lo, hi): (f64, f64), (a, b): (f64, f64)| (lo.min(a), hi.max(b));
        let none = (f64::INFINITY, f64::NEG_INFINITY);
        macro_rules! floats {
            ($v:expr) => {
                Some(
                    $v.par_chunks(CHUNK)
                        .map(|c| c.iter().fold(none, |acc, &x| fold(acc, (x as f64, x as f64))))
                        .reduce(|| none, fold),
                )
            };
        }
        match self {
            Scalars::U8(v) => integers!(v),
            Scalars::I8(v) => integers!(v),
            Scalars::U16(v) => integers!(v),
            Scalars::I16(v) => integers!(v),
            Scalars::U32(v) => integers!(v),
            Scalars::I32(v) => integers!(v),
            Scalars::U64(v) => integers!(v),
            Scalars::I64(v) => integers!(v),
            Scalars::F32(v) => floats!(v),
            Scalars::F64(v) => floats!(v),
        }
    }

    /// `lut[stored − base]` for every voxel, in parallel; the stored value is taken as `f64`, then
    /// truncated, as [`Scalars::get_f64`] gives it. Every voxel's slot must lie in `lut`. Types of up
    /// to 32 bits convert to `f64` exactly, so they index by integer arithmetic.
    #[allow(clippy::unnecessary_cast)] // the macro casts every type, f64 included
    pub fn lookup<T: Copy + Default + Send + Sync>(&self, base: i64, lut: &[T]) -> Vec<T> {
        macro_rules! exact {
            ($v:expr) => {
                par_map($v.len(), |i| lut[($v[i] as i64 - base) as usize])
            };
        }
        match self {
            Scalars::U8(v) => exact!(v),
            Scalars::I8(v) => exact!(v),
            Scalars::U16(v) => exact!(v),
            Scalars::I16(v) => exact!(v),
            Scalars::U32(v) => exact!(v),
            Scalars::I32(v) => exact!(v),
            _ => with_scalars!(self, v => par_map(v.len(), |i| lut[((v[i] as f64) as i64 - base) as usize])),
        }
    }
}

/// Linear map from stored values to physical values: `physical = slope · stored + intercept`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ValueScaling {
    /// Multiplier.
    pub slope: f64,
    /// Offset.
    pub intercept: f64,
}

impl ValueScaling {
    /// The identity scaling.
    pub const IDENTITY: ValueScaling = ValueScaling { slope: 1.0, intercept: 0.0 };

    /// Physical value of a stored value.
    #[inline]
    pub fn apply(&self, stored: f64) -> f64 {
        self.slope * stored + self.intercept
    }
}

impl Default for ValueScaling {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// What is wrong with the parts a volume was to be made of.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum VolumeError {
    /// A dimension is zero.
    #[error("dimensions {0:?} contain a zero; every axis needs at least one voxel")]
    ZeroDim([usize; 3]),
    /// The voxel count does not match the dimensions.
    #[error("dimensions {dims:?} need {expected} voxels but {actual} were given")]
    Length {
        /// Dimensions.
        dims: [usize; 3],
        /// Product of dims.
        expected: usize,
        /// Voxels supplied.
        actual: usize,
    },
    /// Spacing not within [`SPACING_RANGE`].
    #[error("spacing {0:?} must be between {lo:e} and {hi:e} on every axis", lo = SPACING_RANGE.0, hi = SPACING_RANGE.1)]
    Spacing([f64; 3]),
    /// Origin not finite.
    #[error("origin {0:?} must be finite")]
    Origin([f64; 3]),
    /// Direction matrix not finite, or (nearly) singular.
    #[error(
        "direction matrix {0:?} must be finite with index axes that are not (nearly) parallel: the volume \
         its unit columns span must be at least {MIN_DIRECTION_VOLUME}"
    )]
    Direction([[f64; 3]; 3]),
    /// Value scaling not finite or zero slope.
    #[error("value scaling slope {slope} intercept {intercept} must be finite with a non-zero slope")]
    Scaling {
        /// Slope.
        slope: f64,
        /// Intercept.
        intercept: f64,
    },
    /// The value scaling takes a stored value to an infinite physical one.
    #[error(
        "value scaling slope {slope:e} intercept {intercept:e} takes the stored value {stored} to an infinite \
         physical value"
    )]
    Overflow {
        /// Slope.
        slope: f64,
        /// Intercept.
        intercept: f64,
        /// The stored value that overflows.
        stored: f64,
    },
    /// A NaN or infinite voxel.
    #[error("voxel {index} (x {x}, y {y}, z {z}) is NaN or infinite; float volumes must be finite")]
    NonFinite {
        /// Linear index.
        index: usize,
        /// x index.
        x: usize,
        /// y index.
        y: usize,
        /// z index.
        z: usize,
    },
}

/// A 3D scalar volume with its world placement.
#[derive(Clone, Debug, PartialEq)]
pub struct Volume {
    dims: [usize; 3],
    scalars: Scalars,
    spacing: DVec3,
    origin: DVec3,
    direction: DMat3,
    scaling: ValueScaling,
}

impl Volume {
    /// Makes a volume, checking the invariant of this module.
    ///
    /// `direction` is given as rows (`direction[r][c]`); its columns are the world directions of the
    /// index axes.
    pub fn new(
        dims: [usize; 3],
        scalars: Scalars,
        spacing: [f64; 3],
        origin: [f64; 3],
        direction: [[f64; 3]; 3],
        scaling: ValueScaling,
    ) -> Result<Volume, VolumeError> {
        if dims.contains(&0) {
            return Err(VolumeError::ZeroDim(dims));
        }
        let expected = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).unwrap_or(usize::MAX);
        if expected != scalars.len() {
            return Err(VolumeError::Length { dims, expected, actual: scalars.len() });
        }
        if spacing.iter().any(|s| !(SPACING_RANGE.0..=SPACING_RANGE.1).contains(s)) {
            return Err(VolumeError::Spacing(spacing));
        }
        if origin.iter().any(|o| !o.is_finite()) {
            return Err(VolumeError::Origin(origin));
        }
        let m = DMat3::from_cols_array_2d(&direction).transpose();
        // The determinant of the unit columns: the volume of the parallelepiped they span.
        let lengths = m.x_axis.length() * m.y_axis.length() * m.z_axis.length();
        let det = m.determinant() / lengths;
        if !m.is_finite() || !det.is_finite() || det.abs() < MIN_DIRECTION_VOLUME {
            return Err(VolumeError::Direction(direction));
        }
        if !scaling.slope.is_finite() || !scaling.intercept.is_finite() || scaling.slope == 0.0 {
            return Err(VolumeError::Scaling { slope: scaling.slope, intercept: scaling.intercept });
        }
        if let Some(index) = scalars.first_non_finite() {
            let x = index % dims[0];
            let y = (index / dims[0]) % dims[1];
            let z = index / (dims[0] * dims[1]);
            return Err(VolumeError::NonFinite { index, x, y, z });
        }
        // The physical values are finite when the extremes' are (the scaling is linear): where the
        // whole range of an integer type scales to finite values (almost always), no scan of the
        // voxels is needed; otherwise their own extremes decide.
        let type_fits = scalars
            .scalar_type()
            .integer_range()
            .is_some_and(|(lo, hi)| scaling.apply(lo).is_finite() && scaling.apply(hi).is_finite());
        if scaling != ValueScaling::IDENTITY && !type_fits {
            let (lo, hi) = scalars.min_max().unwrap_or((0.0, 0.0));
            if let Some(stored) = [lo, hi].into_iter().find(|&x| !scaling.apply(x).is_finite()) {
                return Err(VolumeError::Overflow { slope: scaling.slope, intercept: scaling.intercept, stored });
            }
        }
        Ok(Volume {
            dims,
            scalars,
            spacing: DVec3::from_array(spacing),
            origin: DVec3::from_array(origin),
            direction: m,
            scaling,
        })
    }

    /// A volume with unit spacing, zero origin and identity direction.
    pub fn from_scalars(dims: [usize; 3], scalars: Scalars) -> Result<Volume, VolumeError> {
        Volume::new(dims, scalars, [1.0; 3], [0.0; 3], IDENTITY_ROWS, ValueScaling::IDENTITY)
    }

    /// Returns the same voxels with another placement (checked like [`Volume::new`]).
    pub fn with_geometry(
        self,
        spacing: [f64; 3],
        origin: [f64; 3],
        direction: [[f64; 3]; 3],
    ) -> Result<Volume, VolumeError> {
        Volume::new(self.dims, self.scalars, spacing, origin, direction, self.scaling)
    }

    /// Dimensions (x, y, z) in voxels.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    /// Number of voxels.
    pub fn len(&self) -> usize {
        self.scalars.len()
    }
    /// Always false: a volume has at least one voxel.
    pub fn is_empty(&self) -> bool {
        false
    }
    /// The voxels as stored.
    pub fn scalars(&self) -> &Scalars {
        &self.scalars
    }
    /// The storage type.
    pub fn scalar_type(&self) -> ScalarType {
        self.scalars.scalar_type()
    }
    /// Voxel spacing in world units (mm for medical data).
    pub fn spacing(&self) -> DVec3 {
        self.spacing
    }
    /// World position of voxel (0, 0, 0).
    pub fn origin(&self) -> DVec3 {
        self.origin
    }
    /// Direction matrix; its columns are the world directions of the index axes.
    pub fn direction(&self) -> DMat3 {
        self.direction
    }
    /// Stored → physical value scaling.
    pub fn scaling(&self) -> ValueScaling {
        self.scaling
    }
    /// Physical value of voxel `i`.
    #[inline]
    pub fn physical(&self, i: usize) -> f64 {
        self.scaling.apply(self.scalars.get_f64(i))
    }
    /// Range of physical values (min, max).
    pub fn physical_range(&self) -> (f64, f64) {
        let (lo, hi) = self.scalars.min_max().unwrap_or((0.0, 0.0));
        let (a, b) = (self.scaling.apply(lo), self.scaling.apply(hi));
        (a.min(b), a.max(b))
    }
    /// Linear index of voxel (x, y, z).
    #[inline]
    pub fn index(&self, x: usize, y: usize, z: usize) -> usize {
        x + self.dims[0] * (y + self.dims[1] * z)
    }

    /// The linear part of `world_from_index` (direction · diag(spacing)).
    pub fn world_from_index_linear(&self) -> DMat3 {
        self.direction * DMat3::from_diagonal(self.spacing)
    }
    /// Maps a position in index space to world space.
    pub fn world_from_index(&self, pos_in_index: DVec3) -> DVec3 {
        self.origin + self.world_from_index_linear() * pos_in_index
    }
    /// Maps a position in world space to index space.
    pub fn index_from_world(&self, pos_in_world: DVec3) -> DVec3 {
        self.world_from_index_linear().inverse() * (pos_in_world - self.origin)
    }
    /// The same world box sampled on `dims` voxels by trilinear interpolation of the stored values
    /// (rounded and clamped for integer types): for scaling studies and previews.
    pub fn resampled(&self, dims: [usize; 3]) -> Result<Volume, VolumeError> {
        use rayon::prelude::*;
        if dims.contains(&0) {
            return Err(VolumeError::ZeroDim(dims));
        }
        let src = self.dims;
        let scale: [f64; 3] =
            std::array::from_fn(|a| if dims[a] > 1 { (src[a] - 1) as f64 / (dims[a] - 1) as f64 } else { 0.0 });
        let at = |x: usize, y: usize, z: usize| self.scalars.get_f64(self.index(x, y, z));
        let plane = dims[0] * dims[1];
        let values: Vec<f64> = (0..plane * dims[2])
            .into_par_iter()
            .map(|i| {
                let q = [i % dims[0], (i / dims[0]) % dims[1], i / plane];
                let p: [f64; 3] = std::array::from_fn(|a| q[a] as f64 * scale[a]);
                let i0: [usize; 3] = std::array::from_fn(|a| (p[a] as usize).min(src[a] - 1));
                let i1: [usize; 3] = std::array::from_fn(|a| (i0[a] + 1).min(src[a] - 1));
                let f: [f64; 3] = std::array::from_fn(|a| p[a] - i0[a] as f64);
                let lerp = |a: f64, b: f64, t: f64| a + t * (b - a);
                let x00 = lerp(at(i0[0], i0[1], i0[2]), at(i1[0], i0[1], i0[2]), f[0]);
                let x10 = lerp(at(i0[0], i1[1], i0[2]), at(i1[0], i1[1], i0[2]), f[0]);
                let x01 = lerp(at(i0[0], i0[1], i1[2]), at(i1[0], i0[1], i1[2]), f[0]);
                let x11 = lerp(at(i0[0], i1[1], i1[2]), at(i1[0], i1[1], i1[2]), f[0]);
                lerp(lerp(x00, x10, f[1]), lerp(x01, x11, f[1]), f[2])
            })
            .collect();
        macro_rules! int {
            ($t:ty, $v:ident) => {
                Scalars::$v(values.iter().map(|&v| v.round().clamp(<$t>::MIN as f64, <$t>::MAX as f64) as $t).collect())
            };
        }
        let scalars = match self.scalar_type() {
            ScalarType::U8 => int!(u8, U8),
            ScalarType::I8 => int!(i8, I8),
            ScalarType::U16 => int!(u16, U16),
            ScalarType::I16 => int!(i16, I16),
            ScalarType::U32 => int!(u32, U32),
            ScalarType::I32 => int!(i32, I32),
            ScalarType::U64 => int!(u64, U64),
            ScalarType::I64 => int!(i64, I64),
            ScalarType::F32 => Scalars::F32(values.iter().map(|&v| v as f32).collect()),
            ScalarType::F64 => Scalars::F64(values),
        };
        let spacing: [f64; 3] =
            std::array::from_fn(|a| if dims[a] > 1 { self.spacing[a] * scale[a] } else { self.spacing[a] });
        let rows = [0, 1, 2].map(|r| [0, 1, 2].map(|c| self.direction.col(c)[r]));
        Volume::new(dims, scalars, spacing, self.origin.to_array(), rows, self.scaling)
    }

    /// The placement alone, detached from the voxels.
    pub fn geometry(&self) -> Geometry {
        Geometry { dims: self.dims, world_from_index: self.world_from_index_linear(), origin: self.origin }
    }
    /// The eight corners of the sampled box `[0, dims − 1]` in world space.
    pub fn world_corners(&self) -> [DVec3; 8] {
        let e = self.extent_in_index();
        let mut out = [DVec3::ZERO; 8];
        for (k, c) in out.iter_mut().enumerate() {
            let p = DVec3::new(
                if k & 1 != 0 { e.x } else { 0.0 },
                if k & 2 != 0 { e.y } else { 0.0 },
                if k & 4 != 0 { e.z } else { 0.0 },
            );
            *c = self.world_from_index(p);
        }
        out
    }
    /// The far corner of the sampled box in index space: `dims − 1` on each axis.
    pub fn extent_in_index(&self) -> DVec3 {
        DVec3::new((self.dims[0] - 1) as f64, (self.dims[1] - 1) as f64, (self.dims[2] - 1) as f64)
    }
    /// Centre of the sampled box in world space.
    pub fn center_in_world(&self) -> DVec3 {
        self.world_from_index(self.extent_in_index() * 0.5)
    }
    /// Radius of the sphere around [`Volume::center_in_world`] that holds the sampled box.
    pub fn bounding_radius_in_world(&self) -> f64 {
        let c = self.center_in_world();
        self.world_corners().iter().map(|p| p.distance(c)).fold(0.0, f64::max)
    }
    /// Axis-aligned world bounding box (min, max) of the sampled box.
    pub fn world_bounds(&self) -> (DVec3, DVec3) {
        let cs = self.world_corners();
        let lo = cs.iter().copied().fold(DVec3::splat(f64::INFINITY), DVec3::min);
        let hi = cs.iter().copied().fold(DVec3::splat(f64::NEG_INFINITY), DVec3::max);
        (lo, hi)
    }
}

/// Where a volume's index space sits in the world: `pos_in_world = origin + world_from_index · pos_in_index`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geometry {
    /// Dimensions in voxels.
    pub dims: [usize; 3],
    /// Linear part of `world_from_index` (direction · diag(spacing)).
    pub world_from_index: DMat3,
    /// World position of voxel (0, 0, 0).
    pub origin: DVec3,
}

impl Geometry {
    /// Length of the shortest voxel edge in world units: "one voxel" for step sizes and for the
    /// transfer function's reference distance, so an anisotropic volume and its isotropic
    /// resampling at that edge render alike.
    pub fn voxel_length(&self) -> f64 {
        (0..3).map(|i| self.world_from_index.col(i).length()).fold(f64::INFINITY, f64::min)
    }
}

/// The identity direction matrix, as rows.
pub const IDENTITY_ROWS: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

#[cfg(test)]
mod tests {
    use super::*;

    /// The parallel scans agree with the per-voxel ones across chunk boundaries: signed values
    /// below zero, NaNs ignored by the range.
    #[test]
    fn parallel_range_and_lookup_match_the_voxels() {
        let n = 3 * CHUNK + 17;
        let s = Scalars::I16((0..n).map(|i| ((i * 7919) % 1000) as i16 - 500).collect());
        assert_eq!(s.min_max(), Some((-500.0, 499.0)));
        let lut: Vec<u32> = (0..1000).map(|k| k * 3 + 1).collect();
        let want: Vec<u32> = (0..n).map(|i| lut[(s.get_f64(i) as i64 + 500) as usize]).collect();
        assert_eq!(s.lookup(-500, &lut), want);
        let mut f: Vec<f32> = (0..n).map(|i| i as f32 * 0.5 - 3.0).collect();
        f[CHUNK + 5] = f32::NAN;
        f[0] = f32::NAN;
        assert_eq!(Scalars::F32(f).min_max(), Some((-2.5, (n - 1) as f64 * 0.5 - 3.0)));
    }

    /// Every integer type's range and lookup (integer paths) equal the per-voxel `f64` definitions,
    /// 64-bit values beyond 2⁵³ (which `f64` rounds) included.
    #[test]
    fn integer_range_and_lookup_match_the_f64_definitions() {
        let n = 2 * CHUNK + 3;
        let pattern = |i: usize| ((i * 7919) % 200) as i64 - 100;
        let cases = [
            Scalars::U8((0..n).map(|i| (pattern(i) + 100) as u8).collect()),
            Scalars::I8((0..n).map(|i| pattern(i) as i8).collect()),
            Scalars::U16((0..n).map(|i| (pattern(i) + 60000) as u16).collect()),
            Scalars::I16((0..n).map(|i| pattern(i) as i16).collect()),
            Scalars::U32((0..n).map(|i| (pattern(i) + 4_000_000_000) as u32).collect()),
            Scalars::I32((0..n).map(|i| pattern(i) as i32 - 2_000_000_000).collect()),
            Scalars::U64((0..n).map(|i| (pattern(i) + (1 << 60)) as u64).collect()),
            Scalars::I64((0..n).map(|i| pattern(i) - (1 << 60)).collect()),
        ];
        for s in cases {
            let vals: Vec<f64> = (0..n).map(|i| s.get_f64(i)).collect();
            let want = vals.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
            assert_eq!(s.min_max(), Some(want), "{:?}", s.scalar_type());
            let base = want.0 as i64;
            let len = (want.1 - want.0) as usize + 1;
            let lut: Vec<u32> = (0..len as u32).collect();
            let expect: Vec<u32> = vals.iter().map(|&v| lut[(v as i64 - base) as usize]).collect();
            assert_eq!(s.lookup(base, &lut), expect, "{:?}", s.scalar_type());
        }
    }

    #[test]
    fn rejects_bad_parts() {
        let s = || Scalars::U8(vec![0; 8]);
        assert!(matches!(Volume::from_scalars([2, 2, 0], s()), Err(VolumeError::ZeroDim(_))));
        assert!(matches!(Volume::from_scalars([2, 2, 3], s()), Err(VolumeError::Length { .. })));
        let v = Volume::from_scalars([2, 2, 2], s()).unwrap();
        assert!(v.clone().with_geometry([1.0, 0.0, 1.0], [0.0; 3], IDENTITY_ROWS).is_err());
        assert!(v.clone().with_geometry([1.0; 3], [f64::NAN, 0.0, 0.0], IDENTITY_ROWS).is_err());
        assert!(v.with_geometry([1.0; 3], [0.0; 3], [[1.0, 0.0, 0.0]; 3]).is_err());
        let nan = Volume::from_scalars([2, 1, 1], Scalars::F32(vec![0.0, f32::NAN]));
        assert_eq!(nan, Err(VolumeError::NonFinite { index: 1, x: 1, y: 0, z: 0 }));
    }

    #[test]
    fn resampling_keeps_the_box_and_a_linear_field() {
        let v = Volume::new(
            [5, 3, 2],
            Scalars::F32((0..30).map(|i| ((i % 5) * 10) as f32).collect()),
            [2.0, 1.0, 3.0],
            [1.0, 2.0, 3.0],
            IDENTITY_ROWS,
            ValueScaling::IDENTITY,
        )
        .unwrap();
        let r = v.resampled([9, 3, 2]).unwrap();
        assert_eq!(r.world_bounds(), v.world_bounds());
        // x·10 at half-voxel steps is 0, 5, 10, …
        assert_eq!(r.scalars().get_f64(3), 15.0);
    }

    #[test]
    fn world_index_round_trip_oblique() {
        let c = (0.3f64).cos();
        let s = (0.3f64).sin();
        let dir = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
        let v = Volume::new(
            [4, 5, 6],
            Scalars::U8(vec![0; 120]),
            [0.5, 2.0, 1.5],
            [10.0, -3.0, 7.0],
            dir,
            ValueScaling::IDENTITY,
        )
        .unwrap();
        let p = DVec3::new(1.25, 3.5, 2.0);
        let w = v.world_from_index(p);
        assert!((v.index_from_world(w) - p).length() < 1e-12);
        // The x index axis points along the first column of the direction matrix.
        let dx = v.world_from_index(DVec3::X) - v.world_from_index(DVec3::ZERO);
        assert!((dx - DVec3::new(c, s, 0.0) * 0.5).length() < 1e-12);
    }

    #[test]
    fn a_scaling_is_refused_only_where_the_voxels_it_meets_overflow() {
        let scaled = |s: Scalars, slope: f64| {
            Volume::new([2, 1, 1], s, [1.0; 3], [0.0; 3], IDENTITY_ROWS, ValueScaling { slope, intercept: 0.0 })
        };
        // The type's whole range scales to finite values: accepted without a scan.
        assert!(scaled(Scalars::I32(vec![-5, i32::MAX]), 1e290).is_ok());
        // It does not, but these voxels do: accepted after one.
        assert!(scaled(Scalars::U16(vec![3, 10]), 1e305).is_ok());
        // These overflow.
        let e = scaled(Scalars::U8(vec![0, 2]), 1e308);
        assert!(matches!(e, Err(VolumeError::Overflow { stored, .. }) if stored == 2.0), "{e:?}");
        let e = scaled(Scalars::F32(vec![1.0, 3e38]), 1e300);
        assert!(matches!(e, Err(VolumeError::Overflow { .. })), "{e:?}");
    }
}
