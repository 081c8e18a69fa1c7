//! Resampling the classified volume (SPEC §3): trilinear (eq. 4.6) or nearest opacity, central-
//! difference gradients computed on the fly (eqs. 2.32–2.33), and colour.
//!
//! Invariant: positions are in index space and clamped to `[0, dims − 1]`, so any finite position
//! reads inside the arrays; a sample whose 8 corner voxels have opacity 0 is exactly 0.

use glam::Vec3;

use crate::transfer::{OPACITY_ONE, OpacityVolume, VoxelColor};

/// How the volume is reconstructed between voxels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Interpolation {
    /// Trilinear interpolation of the 8 surrounding voxels.
    #[default]
    Trilinear,
    /// The nearest voxel (previews).
    Nearest,
}

/// The 8 voxels around a position and the weights inside their cell.
struct Cell {
    base: usize,
    dx: usize,
    dy: usize,
    dz: usize,
    f: Vec3,
}

/// Reads opacity, gradient and colour of one [`OpacityVolume`] at index-space positions (clamped to
/// its box), as every renderer samples it.
pub struct Sampler<'a> {
    opacity: &'a [u16],
    color: &'a VoxelColor,
    dims: [usize; 3],
    max: Vec3,
    stride_y: usize,
    stride_z: usize,
    interpolation: Interpolation,
}

impl<'a> Sampler<'a> {
    /// The sampler of `volume` with the reconstruction `interpolation`.
    pub fn new(volume: &'a OpacityVolume, interpolation: Interpolation) -> Sampler<'a> {
        let d = volume.dims();
        Sampler {
            opacity: volume.opacity(),
            color: volume.color(),
            dims: d,
            max: Vec3::new((d[0] - 1) as f32, (d[1] - 1) as f32, (d[2] - 1) as f32),
            stride_y: d[0],
            stride_z: d[0] * d[1],
            interpolation,
        }
    }

    #[inline(always)]
    fn cell(&self, p: Vec3) -> Cell {
        let p = p.clamp(Vec3::ZERO, self.max);
        let i = [p.x as usize, p.y as usize, p.z as usize];
        let step = |a: usize, n: usize, s: usize| if i[a] + 1 < n { s } else { 0 };
        Cell {
            // The base voxel: `p` clamped, then truncated, as the interval walker takes it, so the two
            // always agree on which cell a sample reads.
            base: i[0] + i[1] * self.stride_y + i[2] * self.stride_z,
            dx: step(0, self.dims[0], 1),
            dy: step(1, self.dims[1], self.stride_y),
            dz: step(2, self.dims[2], self.stride_z),
            f: p - Vec3::new(i[0] as f32, i[1] as f32, i[2] as f32),
        }
    }

    /// Voxel `k` as f32, unchecked in release builds.
    ///
    /// Callers pass indices built from clamped coordinates: a [`Cell`] only steps to a neighbour that
    /// exists (`i + 1 < n`), and [`Sampler::gradient_interior`] only runs on cells at least one voxel
    /// from every face, reaching at most one voxel below and two above.
    #[inline(always)]
    fn voxel(&self, k: usize) -> f32 {
        debug_assert!(k < self.opacity.len());
        // SAFETY: see above; every caller's index lies inside the dims, so inside the slice.
        (unsafe { *self.opacity.get_unchecked(k) }) as f32
    }

    #[inline(always)]
    fn trilinear(&self, c: &Cell) -> f32 {
        let v = |k: usize| self.voxel(k);
        let b = c.base;
        let x00 = v(b) + c.f.x * (v(b + c.dx) - v(b));
        let x10 = v(b + c.dy) + c.f.x * (v(b + c.dy + c.dx) - v(b + c.dy));
        let x01 = v(b + c.dz) + c.f.x * (v(b + c.dz + c.dx) - v(b + c.dz));
        let x11 = v(b + c.dz + c.dy) + c.f.x * (v(b + c.dz + c.dy + c.dx) - v(b + c.dz + c.dy));
        let y0 = x00 + c.f.y * (x10 - x00);
        let y1 = x01 + c.f.y * (x11 - x01);
        y0 + c.f.z * (y1 - y0)
    }

    /// Opacity in `[0, 1]` at an index-space position.
    #[inline]
    pub fn opacity(&self, p: Vec3) -> f32 {
        let raw = match self.interpolation {
            Interpolation::Trilinear => self.trilinear(&self.cell(p)),
            Interpolation::Nearest => self.opacity[self.nearest(p)] as f32,
        };
        raw * (1.0 / OPACITY_ONE)
    }

    #[inline]
    fn nearest(&self, p: Vec3) -> usize {
        let p = (p + Vec3::splat(0.5)).clamp(Vec3::ZERO, self.max);
        p.x as usize + p.y as usize * self.stride_y + p.z as usize * self.stride_z
    }

    /// Central-difference gradient of the opacity, in index space (per voxel): taps one voxel
    /// either side on each axis, `(f(p + e) − f(p − e)) / 2` of the trilinear field, clamped at the
    /// border.
    ///
    /// Away from the border the six taps share voxels: along x, `f(p ± eₓ)` are blends of the same
    /// bilinear (y, z) interpolants `B(i − 1) … B(i + 2)` of four voxel layers, so
    /// `gₓ = ((1 − fₓ)(B(i+1) − B(i−1)) + fₓ(B(i+2) − B(i))) / 2` — the same quantity in 32 voxel
    /// reads instead of 48, equal up to float rounding. Cells at the border take the six taps.
    #[inline]
    pub fn gradient(&self, p: Vec3) -> Vec3 {
        if self.interpolation == Interpolation::Trilinear {
            let p = p.clamp(Vec3::ZERO, self.max);
            let i = [p.x as usize, p.y as usize, p.z as usize];
            if (0..3).all(|a| i[a] >= 1 && i[a] + 2 < self.dims[a]) {
                return self.gradient_interior(i, p - Vec3::new(i[0] as f32, i[1] as f32, i[2] as f32));
            }
        }
        let g = |e: Vec3| self.opacity(p + e) - self.opacity(p - e);
        Vec3::new(g(Vec3::X), g(Vec3::Y), g(Vec3::Z)) * 0.5
    }

    /// [`Sampler::gradient`] for a cell `i` at least one voxel from every face, fractions `f`.
    #[inline(always)]
    fn gradient_interior(&self, i: [usize; 3], f: Vec3) -> Vec3 {
        let strides = [1usize, self.stride_y, self.stride_z];
        let base = i[0] + i[1] * self.stride_y + i[2] * self.stride_z;
        let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
        // Along `axis`: the bilinear interpolant over the two other axes, on layer `base + k·s`.
        let axis_gradient = |axis: usize| {
            let (s, u, v) = (strides[axis], strides[(axis + 1) % 3], strides[(axis + 2) % 3]);
            let (fu, fv) = (f[(axis + 1) % 3], f[(axis + 2) % 3]);
            let layer = |k: isize| {
                let b = (base as isize + k * s as isize) as usize;
                let at = |d: usize| self.voxel(b + d);
                lerp(lerp(at(0), at(u), fu), lerp(at(v), at(u + v), fu), fv)
            };
            let (m1, c0, c1, c2) = (layer(-1), layer(0), layer(1), layer(2));
            let t = f[axis];
            ((1.0 - t) * (c1 - m1) + t * (c2 - c0)) * 0.5
        };
        Vec3::new(axis_gradient(0), axis_gradient(1), axis_gradient(2)) * (1.0 / OPACITY_ONE)
    }

    /// Material colour from the opacity alone (white when colour is per voxel).
    #[inline]
    pub fn color_by_opacity(&self, alpha: f32) -> Vec3 {
        match self.color {
            VoxelColor::ByOpacity { semi, opaque } => {
                let s = Vec3::from_array(*semi);
                s + (Vec3::from_array(*opaque) - s) * alpha
            }
            VoxelColor::PerVoxel(_) => Vec3::ONE,
        }
    }

    /// Material colour at a position whose interpolated opacity is `alpha`.
    #[inline]
    pub fn color(&self, p: Vec3, alpha: f32) -> Vec3 {
        match self.color {
            VoxelColor::ByOpacity { .. } => self.color_by_opacity(alpha),
            VoxelColor::PerVoxel(rgb) => {
                let ch = |k: usize, ch: usize| rgb[k][ch] as f32;
                let c = self.cell(p);
                let one = |ch_i: usize| {
                    let b = c.base;
                    let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
                    let x00 = lerp(ch(b, ch_i), ch(b + c.dx, ch_i), c.f.x);
                    let x10 = lerp(ch(b + c.dy, ch_i), ch(b + c.dy + c.dx, ch_i), c.f.x);
                    let x01 = lerp(ch(b + c.dz, ch_i), ch(b + c.dz + c.dx, ch_i), c.f.x);
                    let x11 = lerp(ch(b + c.dz + c.dy, ch_i), ch(b + c.dz + c.dy + c.dx, ch_i), c.f.x);
                    lerp(lerp(x00, x10, c.f.y), lerp(x01, x11, c.f.y), c.f.z)
                };
                Vec3::new(one(0), one(1), one(2)) * (1.0 / 255.0)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trilinear_reproduces_a_linear_field() {
        // opacity = x + 2y + 3z (scaled), exactly representable.
        let dims = [4, 4, 4];
        let op: Vec<u16> = (0..64).map(|i| ((i % 4) + 2 * ((i / 4) % 4) + 3 * (i / 16)) as u16 * 1000).collect();
        let v = OpacityVolume::from_parts(dims, op, VoxelColor::ByOpacity { semi: [0.0; 3], opaque: [1.0; 3] });
        let s = Sampler::new(&v, Interpolation::Trilinear);
        let p = Vec3::new(1.25, 2.5, 0.75);
        let expect = (1.25 + 5.0 + 2.25) * 1000.0 / OPACITY_ONE;
        assert!((s.opacity(p) - expect).abs() < 1e-6);
        let g = s.gradient(Vec3::new(1.5, 1.5, 1.5)) * OPACITY_ONE / 1000.0;
        assert!((g - Vec3::new(1.0, 2.0, 3.0)).length() < 1e-3, "{g}");
        // An interior cell takes the shared-layer path; it must equal the six taps.
        let six = |p: Vec3| {
            let t = |e: Vec3| s.opacity(p + e) - s.opacity(p - e);
            Vec3::new(t(Vec3::X), t(Vec3::Y), t(Vec3::Z)) * 0.5
        };
        for p in [Vec3::new(1.25, 1.5, 1.75), Vec3::new(1.0, 1.99, 1.01)] {
            assert!((s.gradient(p) - six(p)).length() < 1e-6, "{p}");
        }
        // On a random field, at random positions, the shared-layer gradient equals the six taps.
        let mut x = 12345u32;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x
        };
        let op: Vec<u16> = (0..512).map(|_| (rnd() % 65536) as u16).collect();
        let r = OpacityVolume::from_parts([8, 8, 8], op, VoxelColor::ByOpacity { semi: [0.0; 3], opaque: [1.0; 3] });
        let s8 = Sampler::new(&r, Interpolation::Trilinear);
        for _ in 0..500 {
            let p = Vec3::new(rnd() as f32, rnd() as f32, rnd() as f32) / u32::MAX as f32 * 7.0;
            let t = |e: Vec3| s8.opacity(p + e) - s8.opacity(p - e);
            let six = Vec3::new(t(Vec3::X), t(Vec3::Y), t(Vec3::Z)) * 0.5;
            assert!((s8.gradient(p) - six).length() < 1e-5, "{p}: {} vs {six}", s8.gradient(p));
        }
        // Far outside clamps to the border without reading out of bounds.
        assert!(s.opacity(Vec3::splat(1e9)).is_finite());
        assert!(s.opacity(Vec3::splat(-1e9)).is_finite());
    }
}
