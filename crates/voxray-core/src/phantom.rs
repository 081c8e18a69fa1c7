//! Procedural volumes: the built-in default (a 3D Shepp–Logan head) and test objects.
//!
//! Invariant: every phantom is a pure function of its parameters (bit-identical on every machine and
//! thread count), so golden images of it can be committed.

use rayon::prelude::*;

use crate::transfer::{ColorMap, OpacityMap, TransferFunction, ValueRange};
use crate::volume::{Scalars, Volume};

/// One ellipsoid of the phantom: intensity added inside, semi-axes, centre, rotation about z (deg).
struct Ellipsoid {
    intensity: f64,
    axes: [f64; 3],
    center: [f64; 3],
    phi_deg: f64,
}

/// The modified 3D Shepp–Logan head (Kak & Slaney's contrast-enhanced intensities, the 3D semi-axes
/// commonly used for it), in the cube [-1, 1]³, z up. Rotations are about z only.
const SHEPP_LOGAN: [Ellipsoid; 10] = [
    Ellipsoid { intensity: 1.0, axes: [0.69, 0.92, 0.81], center: [0.0, 0.0, 0.0], phi_deg: 0.0 },
    Ellipsoid { intensity: -0.8, axes: [0.6624, 0.874, 0.78], center: [0.0, -0.0184, 0.0], phi_deg: 0.0 },
    Ellipsoid { intensity: -0.2, axes: [0.11, 0.31, 0.22], center: [0.22, 0.0, 0.0], phi_deg: -18.0 },
    Ellipsoid { intensity: -0.2, axes: [0.16, 0.41, 0.28], center: [-0.22, 0.0, 0.0], phi_deg: 18.0 },
    Ellipsoid { intensity: 0.1, axes: [0.21, 0.25, 0.41], center: [0.0, 0.35, -0.15], phi_deg: 0.0 },
    Ellipsoid { intensity: 0.1, axes: [0.046, 0.046, 0.05], center: [0.0, 0.1, 0.25], phi_deg: 0.0 },
    Ellipsoid { intensity: 0.1, axes: [0.046, 0.046, 0.05], center: [0.0, -0.1, 0.25], phi_deg: 0.0 },
    Ellipsoid { intensity: 0.1, axes: [0.046, 0.023, 0.05], center: [-0.08, -0.605, 0.0], phi_deg: 0.0 },
    Ellipsoid { intensity: 0.1, axes: [0.023, 0.023, 0.02], center: [0.0, -0.606, 0.0], phi_deg: 0.0 },
    Ellipsoid { intensity: 0.1, axes: [0.023, 0.046, 0.02], center: [0.06, -0.605, 0.0], phi_deg: 0.0 },
];

/// Phantom intensity at `p`, each ellipsoid's edge anti-aliased over `h`: its coverage is
/// `clamp(0.5 − d/h)` with `d` the first-order signed distance to its surface.
fn shepp_logan_at(p: [f64; 3], h: f64) -> f64 {
    SHEPP_LOGAN
        .iter()
        .map(|e| {
            let (s, c) = e.phi_deg.to_radians().sin_cos();
            let (dx, dy, dz) = (p[0] - e.center[0], p[1] - e.center[1], p[2] - e.center[2]);
            let local = [c * dx + s * dy, -s * dx + c * dy, dz];
            let q2: f64 = (0..3).map(|i| (local[i] / e.axes[i]).powi(2)).sum();
            let q = q2.sqrt();
            // |∇q| = |(x_i / a_i²)| / q; near the centre the distance is simply large and negative.
            let grad = (0..3).map(|i| (local[i] / (e.axes[i] * e.axes[i])).powi(2)).sum::<f64>().sqrt();
            let d = if q > 1e-9 && grad > 1e-12 { (q - 1.0) * q / grad } else { -1.0 };
            e.intensity * (0.5 - d / h).clamp(0.0, 1.0)
        })
        .sum()
}

/// The 3D Shepp–Logan head on an `n³` grid of u8 (intensity × 255: skull 255, brain 51, ventricles 0,
/// small features 76), edges anti-aliased over one voxel, then smoothed twice by a [1 2 1]/4
/// filter along each axis (σ = 1 voxel) so edges span a few voxels as in a scan; 1 mm spacing, centred on the origin.
pub fn shepp_logan(n: usize) -> Volume {
    let n = n.max(2);
    let h = 2.0 / n as f64;
    let mut field: Vec<f64> = (0..n * n * n)
        .into_par_iter()
        .map(|i| {
            let at = |v: usize| -1.0 + (v as f64 + 0.5) * h;
            shepp_logan_at([at(i % n), at((i / n) % n), at(i / (n * n))], h)
        })
        .collect();
    for stride in [1, n, n * n, 1, n, n * n] {
        field = (0..field.len())
            .into_par_iter()
            .map(|i| {
                let c = (i / stride) % n;
                let lo = if c > 0 { field[i - stride] } else { field[i] };
                let hi = if c + 1 < n { field[i + stride] } else { field[i] };
                0.25 * lo + 0.5 * field[i] + 0.25 * hi
            })
            .collect();
    }
    let data: Vec<u8> = field.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    let half = (n - 1) as f64 / 2.0;
    Volume::new(
        [n, n, n],
        Scalars::U8(data),
        [1.0; 3],
        [-half; 3],
        crate::volume::IDENTITY_ROWS,
        crate::ValueScaling::IDENTITY,
    )
    .unwrap_or_else(|e| unreachable!("the phantom's parts are valid: {e}"))
}

/// The transfer function the built-in phantom renders with: brain and ventricles clear, the brighter
/// features orange, the skull a pale translucent shell. Opacity rises gently with the value: a steep
/// step would turn the smoothed edges into thin opacity shells, which pre-classification (the seed's
/// model: classify voxels, then interpolate opacity) renders as terraces along the voxel grid.
pub fn default_transfer() -> TransferFunction {
    TransferFunction {
        range: ValueRange::Absolute,
        opacity: OpacityMap::Points { points: vec![[45.0, 0.0], [80.0, 0.035], [255.0, 0.08]] },
        color: ColorMap::Points {
            points: vec![
                [60.0, 1.0, 0.55, 0.2],
                [90.0, 1.0, 0.75, 0.3],
                [160.0, 0.75, 0.85, 0.95],
                [255.0, 0.85, 0.9, 1.0],
            ],
        },
    }
}

/// A ball of radius `r` voxels in an `n³` u8 volume, 255 inside and 0 outside with a one-voxel linear
/// edge (value = 255 · clamp(r − distance + 0.5)), centred at (n − 1)/2.
pub fn ball(n: usize, r: f64) -> Volume {
    let c = (n as f64 - 1.0) / 2.0;
    let data: Vec<u8> = (0..n * n * n)
        .map(|i| {
            let (x, y, z) = ((i % n) as f64 - c, ((i / n) % n) as f64 - c, (i / (n * n)) as f64 - c);
            let d = (x * x + y * y + z * z).sqrt();
            ((r - d + 0.5).clamp(0.0, 1.0) * 255.0).round() as u8
        })
        .collect();
    Volume::from_scalars([n, n, n], Scalars::U8(data))
        .unwrap_or_else(|e| unreachable!("the ball's parts are valid: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phantom_has_the_expected_intensities() {
        let v = shepp_logan(64);
        let centre = v.index(32, 32, 32);
        // The centre lies in the brain (1 − 0.8 = 0.2 → 51; the nearby ventricle's blurred edge
        // may take a unit off).
        let c = v.scalars().get_f64(centre);
        assert!((49.0..=51.0).contains(&c), "{c}");
        // A corner is outside the head; the skull stays bright through the smoothing.
        assert_eq!(v.scalars().get_f64(0), 0.0);
        let (lo, hi) = v.scalars().min_max().unwrap();
        assert_eq!(lo, 0.0);
        assert!(hi > 150.0, "{hi}");
    }
}
