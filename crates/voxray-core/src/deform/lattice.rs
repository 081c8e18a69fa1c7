//! The FFD control lattice: a uniform cubic B-spline grid over the volume's index-space box (SPEC §8;
//! dissertation §6.2.1, eqs. 6.2–6.5).
//!
//! The parallelepiped of eq. 6.2 is the volume's own box `[0, dims − 1]` in index space, so its local
//! coordinates (eq. 6.3) are `p / s` for the subcube edge `s`, and knot span `⌊p/s⌋` is the subcube
//! holding `p`. The box is cut into `⌈(dims − 1)/s⌉` subcubes per axis (at least one); control point
//! `(i, j, k)` rests at `((i − 1)·s, (j − 1)·s, (k − 1)·s)`, so the lattice holds one layer of control
//! points beyond the subcubes on every side and every point of the box has its full 4×4×4 covering
//! control points (eq. 6.5 sums those 64).
//!
//! The lattice stores each control point's *displacement* (in voxels) rather than its moved
//! position. Inside the box the two are the same thing — the basis sums the rest positions to `p`
//! exactly (cubic B-splines reproduce linear functions) — and storing displacements makes the map
//! the identity, continuously, beyond the lattice's reach, where eq. 6.5's sum of positions would
//! fall to zero.
//!
//! Invariant: where the 64 control points covering `p` all rest, [`Lattice::map`] returns `p` and
//! [`Lattice::jacobian`] returns `I`, bit for bit (the per-subcube flags decide that before any sum).

use glam::{DMat3, DVec3};

use super::DeformError;

/// The seed's subcube edge (`gridSize`), in voxels (BENCH.md "Deformation").
pub const DEFAULT_SUBCUBE: f64 = 8.0;

/// The most control points a lattice holds (24 bytes each: 100 MB), so no subcube edge a user
/// gives can exhaust memory.
pub const MAX_CONTROL_POINTS: usize = 1 << 22;

/// The largest displacement, in voxels on each axis, a control point may take: far beyond any
/// volume, and small enough that sums of 64 weighted displacements stay finite.
pub const MAX_DISPLACEMENT: f64 = 1.0e6;

/// The uniform cubic B-spline basis on one knot span (§6.2.1: degree 3, uniform knots), as the
/// coefficients of `1, t, t², t³` of each of the four weights, times 6. Row `m` weighs the span's
/// `m`-th covering control point.
///
/// With uniform knots every span has the same four cubics, so this table *is* the tabulated basis:
/// exact at every `t`, where the seed's table sampled at `uSteps` values of `t` would make the map
/// piecewise constant and its Jacobian disagree with it.
const BASIS: [[f64; 4]; 4] =
    [[1.0, -3.0, 3.0, -1.0], [4.0, 0.0, -6.0, 3.0], [1.0, 3.0, 3.0, -3.0], [0.0, 0.0, 0.0, 1.0]];

/// The four cubic B-spline weights at `t ∈ [0, 1]` within a knot span: `(1 − t)³/6`,
/// `(3t³ − 6t² + 4)/6`, `(−3t³ + 3t² + 3t + 1)/6`, `t³/6`. They sum to 1.
pub fn basis(t: f64) -> [f64; 4] {
    BASIS.map(|c| (((c[3] * t + c[2]) * t + c[1]) * t + c[0]) / 6.0)
}

/// The derivatives of [`basis`] with respect to `t`. They sum to 0.
pub fn basis_derivative(t: f64) -> [f64; 4] {
    BASIS.map(|c| ((3.0 * c[3] * t + 2.0 * c[2]) * t + c[1]) / 6.0)
}

/// One axis's part of evaluating a point: the storage index of its span's first covering control
/// point, which of the four exist, and their weights and derivatives (in `t`, per subcube).
struct AxisSpan {
    first: i64,
    range: std::ops::Range<usize>,
    w: [f64; 4],
    dw: [f64; 4],
}

impl AxisSpan {
    /// The span of local coordinate `u = p / s` on an axis of `points` control points, or `None`
    /// where no control point's basis reaches `u` (or `u` is not finite).
    fn new(u: f64, points: usize) -> Option<AxisSpan> {
        // Storage index `m` rests at `(m − 1)·s`; its basis is non-zero on `(m − 3, m + 1)`.
        if !(u > -3.0 && u < points as f64) {
            return None;
        }
        let span = u.floor();
        let t = u - span;
        // The span `[i0, i0 + 1)` is covered by the control points resting at `i0 − 1 ..= i0 + 2`,
        // storage indices `i0 ..= i0 + 3`.
        let first = span as i64;
        let lo = (-first).clamp(0, 4) as usize;
        let hi = (points as i64 - first).clamp(0, 4) as usize;
        Some(AxisSpan { first, range: lo..hi, w: basis(t), dw: basis_derivative(t) })
    }

    fn index(&self, m: usize) -> usize {
        (self.first + m as i64) as usize
    }
}

/// A uniform cubic B-spline FFD lattice over a volume's index-space box, with a displacement (in
/// voxels) per control point and a "deformed" flag per subcube (§6.2.4).
#[derive(Clone, Debug, PartialEq)]
pub struct Lattice {
    dims: [usize; 3],
    subcube: f64,
    cells: [usize; 3],
    points: [usize; 3],
    displacement: Vec<DVec3>,
    deformed: Vec<bool>,
}

impl Lattice {
    /// An unmoved lattice of subcubes of edge `subcube` voxels over a volume of `dims` voxels.
    ///
    /// Errors where an axis has fewer than 2 voxels, the edge is not positive and finite or is
    /// longer than the volume's longest edge (`dims − 1`), or the lattice would hold more than
    /// [`MAX_CONTROL_POINTS`].
    pub fn new(dims: [usize; 3], subcube: f64) -> Result<Lattice, DeformError> {
        if dims.iter().any(|&n| n < 2) {
            return Err(DeformError::Dims { dims });
        }
        let extent = dims.map(|n| (n - 1) as f64);
        let longest = extent.iter().copied().fold(0.0, f64::max);
        if !(subcube > 0.0 && subcube.is_finite() && subcube <= longest) {
            return Err(DeformError::Subcube { edge: subcube, longest });
        }
        let cells_f = extent.map(|e| (e / subcube).ceil().max(1.0));
        let count: u128 = cells_f.iter().map(|&c| c as u128 + 3).product();
        if count > MAX_CONTROL_POINTS as u128 {
            return Err(DeformError::TooManyControlPoints { edge: subcube, count, limit: MAX_CONTROL_POINTS });
        }
        let cells = cells_f.map(|c| c as usize);
        let points = cells.map(|c| c + 3);
        Ok(Lattice {
            dims,
            subcube,
            cells,
            points,
            displacement: vec![DVec3::ZERO; count as usize],
            deformed: vec![false; cells.iter().product()],
        })
    }

    /// The volume's dimensions the lattice was made for.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The subcube edge, in voxels.
    pub fn subcube(&self) -> f64 {
        self.subcube
    }

    /// Subcubes per axis: `⌈(dims − 1)/subcube⌉`, at least 1.
    pub fn cells(&self) -> [usize; 3] {
        self.cells
    }

    /// Control points per axis: the subcubes' corners and one layer beyond them on every side
    /// (`cells + 3`).
    pub fn points(&self) -> [usize; 3] {
        self.points
    }

    /// The far corner of the volume's box in index space: `dims − 1` on each axis.
    pub fn extent(&self) -> DVec3 {
        DVec3::new((self.dims[0] - 1) as f64, (self.dims[1] - 1) as f64, (self.dims[2] - 1) as f64)
    }

    /// Where control point `index` rests, in index space: `(index − 1)·subcube`.
    pub fn rest_position(&self, index: [usize; 3]) -> DVec3 {
        DVec3::new(index[0] as f64 - 1.0, index[1] as f64 - 1.0, index[2] as f64 - 1.0) * self.subcube
    }

    /// Control point `index`'s displacement in voxels, or `None` outside the lattice.
    pub fn control_displacement(&self, index: [usize; 3]) -> Option<DVec3> {
        self.storage(index).map(|i| self.displacement[i])
    }

    /// Every control point's displacement, x fastest, then y, then z.
    pub fn displacements(&self) -> &[DVec3] {
        &self.displacement
    }

    /// The longest control-point displacement, in voxels: how far the deformed volume can reach
    /// beyond its box.
    pub fn max_displacement(&self) -> f64 {
        self.displacement.iter().map(|d| d.length()).fold(0.0, f64::max)
    }

    /// Moves control point `index` by `d` voxels from its rest position (replacing what it had).
    ///
    /// Errors where `index` lies outside the lattice or `d` is not finite or exceeds
    /// [`MAX_DISPLACEMENT`] on an axis; the lattice is unchanged then.
    pub fn set_displacement(&mut self, index: [usize; 3], d: DVec3) -> Result<(), DeformError> {
        let i = self.storage(index).ok_or(DeformError::ControlPointOutOfRange { index, points: self.points })?;
        check_displacement(index, d)?;
        self.displacement[i] = d;
        // Control point `m` covers the subcubes `m − 3 ..= m` on each axis (those whose spans it
        // weighs); only their flags can change.
        let near = |m: usize, cells: usize| m.saturating_sub(3)..(m + 1).min(cells);
        for c in near(index[2], self.cells[2]) {
            for b in near(index[1], self.cells[1]) {
                for a in near(index[0], self.cells[0]) {
                    let (cell, flag) = (self.cell_storage([a, b, c]), self.covering_moved([a, b, c]));
                    self.deformed[cell] = flag;
                }
            }
        }
        Ok(())
    }

    /// Sets every control point's displacement to `f(index, rest_position)`, all at once.
    ///
    /// Errors, leaving the lattice unchanged, where a displacement is not finite or exceeds
    /// [`MAX_DISPLACEMENT`] on an axis.
    pub fn set_each(&mut self, mut f: impl FnMut([usize; 3], DVec3) -> DVec3) -> Result<(), DeformError> {
        let [nx, ny, nz] = self.points;
        let mut next = Vec::with_capacity(self.displacement.len());
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let d = f([i, j, k], self.rest_position([i, j, k]));
                    check_displacement([i, j, k], d)?;
                    next.push(d);
                }
            }
        }
        self.displacement = next;
        self.refresh_flags();
        Ok(())
    }

    /// Returns every control point to rest.
    pub fn reset(&mut self) {
        self.displacement.fill(DVec3::ZERO);
        self.deformed.fill(false);
    }

    /// Whether any control point is moved.
    pub fn is_deformed(&self) -> bool {
        self.deformed.iter().any(|&f| f)
    }

    /// The subcube holding `p` (index space), or `None` where `p` lies outside the subcubes
    /// `[0, cells·subcube)`.
    pub fn subcube_of(&self, p: DVec3) -> Option<[usize; 3]> {
        let u = p / self.subcube;
        let cell = |u: f64, n: usize| (u >= 0.0 && u < n as f64).then(|| (u.floor() as usize).min(n - 1));
        Some([cell(u.x, self.cells[0])?, cell(u.y, self.cells[1])?, cell(u.z, self.cells[2])?])
    }

    /// Subcube `cell`'s flag: whether any of the 64 control points covering it is moved (§6.2.4).
    /// `None` outside the lattice.
    pub fn subcube_deformed(&self, cell: [usize; 3]) -> Option<bool> {
        (cell[0] < self.cells[0] && cell[1] < self.cells[1] && cell[2] < self.cells[2])
            .then(|| self.deformed[self.cell_storage(cell)])
    }

    /// Whether the deformation moves points near `p`: whether any control point whose basis reaches
    /// `p` is moved. Where it is false the map is the identity at `p` exactly. Inside the subcubes
    /// this is one flag read; beyond them the covering control points are checked.
    pub fn deformed_at(&self, p: DVec3) -> bool {
        if let Some(cell) = self.subcube_of(p) {
            return self.deformed[self.cell_storage(cell)];
        }
        let Some([x, y, z]) = self.spans(p) else {
            return false;
        };
        z.range
            .clone()
            .any(|c| y.range.clone().any(|b| x.range.clone().any(|a| self.moved([x.index(a), y.index(b), z.index(c)]))))
    }

    /// The displacement at `p` (index space), in voxels: eq. 6.5's sum over the 64 covering control
    /// points, `Σ D_ijk B(u) B(v) B(w)`. Zero beyond the lattice's reach.
    pub fn displacement(&self, p: DVec3) -> DVec3 {
        if !self.deformed_at(p) {
            return DVec3::ZERO;
        }
        self.evaluate::<false>(p).0
    }

    /// The forward FFD, from undeformed to deformed space: `p + displacement(p)`.
    pub fn map(&self, p: DVec3) -> DVec3 {
        if !self.deformed_at(p) {
            return p;
        }
        p + self.evaluate::<false>(p).0
    }

    /// The Jacobian of [`Lattice::map`] at `p`, analytic: `I + Σ D_ijk ∇(B(u) B(v) B(w))`, the
    /// column `j` being `∂map/∂p_j`.
    pub fn jacobian(&self, p: DVec3) -> DMat3 {
        self.map_and_jacobian(p).1
    }

    /// [`Lattice::map`] and [`Lattice::jacobian`] at `p` from one pass over the control points.
    pub fn map_and_jacobian(&self, p: DVec3) -> (DVec3, DMat3) {
        if !self.deformed_at(p) {
            return (p, DMat3::IDENTITY);
        }
        let (d, grad) = self.evaluate::<true>(p);
        (p + d, DMat3::IDENTITY + DMat3::from_cols(grad[0], grad[1], grad[2]))
    }

    /// The matrix that takes a gradient at `p` in undeformed space to the normal's direction in
    /// deformed space: the inverse transpose of the Jacobian (Barr's rule, eq. 5.1; SPEC §8 — not
    /// eqs. 6.22–6.24 as printed). `None` where the Jacobian is singular (parts of the volume fold
    /// onto each other).
    pub fn normal_map(&self, p: DVec3) -> Option<DMat3> {
        let jacobian = self.jacobian(p);
        let det = jacobian.determinant();
        (det.abs() > SINGULAR_DETERMINANT && det.is_finite()).then(|| jacobian.inverse().transpose())
    }

    /// Eq. 6.5 over the control points whose basis reaches `p`: the displacement and, when
    /// `JACOBIAN`, its partial derivatives `∂D/∂p_x, ∂D/∂p_y, ∂D/∂p_z`.
    fn evaluate<const JACOBIAN: bool>(&self, p: DVec3) -> (DVec3, [DVec3; 3]) {
        let mut d = DVec3::ZERO;
        let mut grad = [DVec3::ZERO; 3];
        let Some([x, y, z]) = self.spans(p) else {
            return (d, grad);
        };
        let [nx, ny, _] = self.points;
        for c in z.range.clone() {
            let plane = z.index(c) * ny;
            for b in y.range.clone() {
                let row = (plane + y.index(b)) * nx;
                let wyz = y.w[b] * z.w[c];
                for a in x.range.clone() {
                    let moved = self.displacement[row + x.index(a)];
                    d += moved * (x.w[a] * wyz);
                    if JACOBIAN {
                        grad[0] += moved * (x.dw[a] * wyz);
                        grad[1] += moved * (x.w[a] * y.dw[b] * z.w[c]);
                        grad[2] += moved * (x.w[a] * y.w[b] * z.dw[c]);
                    }
                }
            }
        }
        // The basis derivatives are per unit of `t = p/s`.
        let per_voxel = 1.0 / self.subcube;
        (d, grad.map(|g| g * per_voxel))
    }

    fn spans(&self, p: DVec3) -> Option<[AxisSpan; 3]> {
        let u = p / self.subcube;
        Some([
            AxisSpan::new(u.x, self.points[0])?,
            AxisSpan::new(u.y, self.points[1])?,
            AxisSpan::new(u.z, self.points[2])?,
        ])
    }

    fn storage(&self, index: [usize; 3]) -> Option<usize> {
        let [nx, ny, nz] = self.points;
        (index[0] < nx && index[1] < ny && index[2] < nz).then(|| (index[2] * ny + index[1]) * nx + index[0])
    }

    fn cell_storage(&self, cell: [usize; 3]) -> usize {
        (cell[2] * self.cells[1] + cell[1]) * self.cells[0] + cell[0]
    }

    fn moved(&self, index: [usize; 3]) -> bool {
        self.storage(index).is_some_and(|i| self.displacement[i] != DVec3::ZERO)
    }

    /// Whether any of the 64 control points covering subcube `cell` (storage indices
    /// `cell ..= cell + 3` on each axis) is moved.
    fn covering_moved(&self, cell: [usize; 3]) -> bool {
        (0..4).any(|c| (0..4).any(|b| (0..4).any(|a| self.moved([cell[0] + a, cell[1] + b, cell[2] + c]))))
    }

    fn refresh_flags(&mut self) {
        let [cx, cy, cz] = self.cells;
        let mut flags = Vec::with_capacity(self.deformed.len());
        for c in 0..cz {
            for b in 0..cy {
                for a in 0..cx {
                    flags.push(self.covering_moved([a, b, c]));
                }
            }
        }
        self.deformed = flags;
    }
}

/// Below this determinant the Jacobian counts as singular: the map folds or crushes space there.
pub const SINGULAR_DETERMINANT: f64 = 1.0e-12;

fn check_displacement(index: [usize; 3], d: DVec3) -> Result<(), DeformError> {
    if d.is_finite() && d.abs().max_element() <= MAX_DISPLACEMENT {
        Ok(())
    } else {
        Err(DeformError::Displacement { index, d: d.to_array() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points spread over (and a little beyond) a box, from a fixed sequence.
    pub(crate) fn points_in(extent: DVec3, margin: f64, count: usize) -> Vec<DVec3> {
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..count)
            .map(|_| {
                let u = DVec3::new(next(), next(), next());
                -DVec3::splat(margin) + u * (extent + DVec3::splat(2.0 * margin))
            })
            .collect()
    }

    #[test]
    fn basis_is_a_partition_of_unity() {
        for step in 0..=100 {
            let t = step as f64 / 100.0;
            let w: f64 = basis(t).iter().sum();
            let dw: f64 = basis_derivative(t).iter().sum();
            assert!((w - 1.0).abs() < 1e-15, "weights at t = {t} sum to {w}");
            assert!(dw.abs() < 1e-15, "derivatives at t = {t} sum to {dw}");
            // The derivative is the weights' slope.
            let h = 1e-6;
            for m in 0..4 {
                let slope = (basis(t + h)[m] - basis(t - h)[m]) / (2.0 * h);
                assert!((slope - basis_derivative(t)[m]).abs() < 1e-8);
            }
        }
        // Neighbouring spans join continuously: a control point's weight at the end of one span
        // (its `m`-th) is its weight at the start of the next (its `m − 1`-th).
        let (end, start) = (basis(1.0), basis(0.0));
        assert_eq!(end[0], 0.0);
        for m in 1..4 {
            assert!((end[m] - start[m - 1]).abs() < 1e-15);
        }
    }

    #[test]
    fn lattice_covers_the_box_with_one_layer_beyond() {
        let lattice = Lattice::new([256, 256, 128], DEFAULT_SUBCUBE).unwrap();
        assert_eq!(lattice.cells(), [32, 32, 16]);
        assert_eq!(lattice.points(), [35, 35, 19]);
        assert_eq!(lattice.rest_position([0, 0, 0]), DVec3::splat(-8.0));
        assert_eq!(lattice.rest_position([34, 34, 18]), DVec3::new(264.0, 264.0, 136.0));
        // A box that is a whole number of subcubes still has its far face covered.
        let exact = Lattice::new([17, 9, 2], 8.0).unwrap();
        assert_eq!(exact.cells(), [2, 1, 1]);
    }

    #[test]
    fn bad_lattices_are_refused_with_reasons() {
        let cases: [([usize; 3], f64, &str); 6] = [
            ([1, 64, 64], 8.0, "at least 2 voxels"),
            ([64, 64, 64], 0.0, "positive, finite"),
            ([64, 64, 64], -4.0, "positive, finite"),
            ([64, 64, 64], f64::NAN, "positive, finite"),
            ([64, 64, 64], 64.0, "longest edge (63 voxels)"),
            ([4096, 4096, 4096], 1.0, "control points"),
        ];
        for (dims, edge, needle) in cases {
            let message = Lattice::new(dims, edge).unwrap_err().to_string();
            assert!(message.contains(needle), "{dims:?}, {edge}: {message}");
        }
        let mut lattice = Lattice::new([64, 64, 64], 8.0).unwrap();
        let message = lattice.set_displacement([11, 0, 0], DVec3::X).unwrap_err().to_string();
        assert!(message.contains("outside the lattice of 11×11×11"), "{message}");
        let message = lattice.set_displacement([1, 1, 1], DVec3::new(f64::NAN, 0.0, 0.0)).unwrap_err().to_string();
        assert!(message.contains("must be finite"), "{message}");
        let bad = lattice.set_each(|index, _| if index == [3, 3, 3] { DVec3::splat(f64::INFINITY) } else { DVec3::X });
        assert!(bad.is_err());
        assert!(!lattice.is_deformed(), "a refused motion leaves the lattice as it was");
    }

    #[test]
    fn unmoved_lattice_is_the_identity_exactly() {
        let lattice = Lattice::new([64, 48, 32], 8.0).unwrap();
        for p in points_in(lattice.extent(), 40.0, 2000) {
            assert_eq!(lattice.map(p), p);
            assert_eq!(lattice.displacement(p), DVec3::ZERO);
            assert_eq!(lattice.jacobian(p), DMat3::IDENTITY);
            assert!(!lattice.deformed_at(p));
        }
    }

    #[test]
    fn translated_lattice_translates_every_point() {
        let mut lattice = Lattice::new([64, 48, 32], 8.0).unwrap();
        let v = DVec3::new(3.5, -2.25, 7.0);
        lattice.set_each(|_, _| v).unwrap();
        for p in points_in(lattice.extent(), 0.0, 2000) {
            assert!((lattice.map(p) - (p + v)).length() < 1e-5, "{p}");
            assert!(lattice.jacobian(p).abs_diff_eq(DMat3::IDENTITY, 1e-12), "{p}");
        }
    }

    #[test]
    fn affine_motion_is_reproduced_with_its_jacobian() {
        // Cubic B-splines reproduce linear functions: control points moved by A·x + b move every
        // point of the box by A·p + b, and the Jacobian is I + A.
        let mut lattice = Lattice::new([40, 33, 20], 6.0).unwrap();
        let a = DMat3::from_cols_array(&[0.1, 0.05, -0.02, 0.2, -0.1, 0.03, 0.0, 0.15, 0.3]);
        let b = DVec3::new(1.0, -2.0, 0.5);
        lattice.set_each(|_, rest| a * rest + b).unwrap();
        for p in points_in(lattice.extent(), 0.0, 2000) {
            assert!((lattice.map(p) - (p + a * p + b)).length() < 1e-9, "{p}");
            assert!(lattice.jacobian(p).abs_diff_eq(DMat3::IDENTITY + a, 1e-12), "{p}");
            // Barr's rule: a tangent plane's normal maps by the inverse transpose.
            let normal = DVec3::new(0.3, -0.8, 0.5).normalize();
            let (t1, t2) = normal.any_orthonormal_pair();
            let jacobian = lattice.jacobian(p);
            let mapped = lattice.normal_map(p).unwrap() * normal;
            assert!(mapped.dot(jacobian * t1).abs() < 1e-12 && mapped.dot(jacobian * t2).abs() < 1e-12);
        }
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let mut lattice = Lattice::new([64, 64, 40], 8.0).unwrap();
        let mut state = 7_u64;
        lattice
            .set_each(|_, _| {
                let mut next = || {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    (state >> 11) as f64 / (1u64 << 53) as f64 * 6.0 - 3.0
                };
                DVec3::new(next(), next(), next())
            })
            .unwrap();
        let h = 1e-4;
        for p in points_in(lattice.extent(), 10.0, 1000) {
            let jacobian = lattice.jacobian(p);
            for (axis, e) in [DVec3::X, DVec3::Y, DVec3::Z].into_iter().enumerate() {
                let column = (lattice.map(p + e * h) - lattice.map(p - e * h)) / (2.0 * h);
                assert!((column - jacobian.col(axis)).length() < 1e-3, "{p}, axis {axis}");
            }
        }
    }

    #[test]
    fn flags_mark_the_subcubes_a_moved_control_point_covers() {
        let mut lattice = Lattice::new([80, 80, 80], 8.0).unwrap();
        lattice.set_displacement([5, 6, 7], DVec3::new(0.0, 2.0, 0.0)).unwrap();
        let [cx, cy, cz] = lattice.cells();
        let covers = |m: usize, cell: usize| cell + 3 >= m && cell <= m;
        for c in 0..cz {
            for b in 0..cy {
                for a in 0..cx {
                    let expected = covers(5, a) && covers(6, b) && covers(7, c);
                    assert_eq!(lattice.subcube_deformed([a, b, c]), Some(expected), "{a} {b} {c}");
                }
            }
        }
        // Far from the moved point the map is the identity exactly; near it, it moves.
        let far = DVec3::new(70.0, 70.0, 5.0);
        assert!(!lattice.deformed_at(far) && lattice.map(far) == far);
        let near = lattice.rest_position([5, 6, 7]);
        assert!(lattice.deformed_at(near) && (lattice.map(near) - near).y > 0.5);
        // Putting it back clears the flags again.
        lattice.set_displacement([5, 6, 7], DVec3::ZERO).unwrap();
        assert!(!lattice.is_deformed());
    }

    #[test]
    fn map_is_continuous_where_the_lattice_ends() {
        let mut lattice = Lattice::new([33, 33, 33], 8.0).unwrap();
        lattice.set_each(|_, _| DVec3::new(1.0, 2.0, 3.0)).unwrap();
        // The map falls back to the identity smoothly over the three subcubes beyond the box.
        let edge = lattice.cells()[0] as f64 * 8.0;
        let mut last = lattice.displacement(DVec3::new(edge, 16.0, 16.0));
        for step in 1..=300 {
            let p = DVec3::new(edge + step as f64 * 0.1, 16.0, 16.0);
            let d = lattice.displacement(p);
            assert!((d - last).length() < 0.05, "a jump at {p}");
            last = d;
        }
        assert_eq!(last, DVec3::ZERO);
        assert!(lattice.map(DVec3::splat(f64::NAN)).x.is_nan());
    }
}
