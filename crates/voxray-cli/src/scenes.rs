//! The benchmark scenes of BENCH.md, by name, so tests, benchmarks and users name them alike.

use voxray_core::camera::orbit_direction;
use voxray_core::shade::Light;

/// A BENCH.md scene: its data file and its ramp transfer function (physical values).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BenchScene {
    /// Name (`E-semi`, …).
    pub name: &'static str,
    /// File under the data directory.
    pub file: &'static str,
    /// Ramp lower threshold.
    pub lth: f64,
    /// Ramp upper threshold.
    pub hth: f64,
    /// Opacity at the upper threshold.
    pub high_op: f64,
}

/// Every scene of BENCH.md.
pub const SCENES: &[BenchScene] = &[
    BenchScene { name: "E-semi", file: "opensciviz/engine.nii.gz", lth: 40.0, hth: 180.0, high_op: 0.2 },
    BenchScene { name: "E-opaque", file: "opensciviz/engine.nii.gz", lth: 100.0, hth: 110.0, high_op: 0.95 },
    BenchScene { name: "A-semi", file: "ct/CT_AVM.nii.gz", lth: 60.0, hth: 300.0, high_op: 0.15 },
    BenchScene { name: "A-opaque", file: "ct/CT_AVM.nii.gz", lth: 150.0, hth: 160.0, high_op: 0.95 },
];

/// Looks a scene up by name (case-insensitive).
pub fn find(name: &str) -> anyhow::Result<&'static BenchScene> {
    SCENES.iter().find(|s| s.name.eq_ignore_ascii_case(name)).ok_or_else(|| {
        let names: Vec<_> = SCENES.iter().map(|s| s.name).collect();
        anyhow::anyhow!("unknown scene '{name}'; must be one of: {}", names.join(", "))
    })
}

/// Which views of a scene to render.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum View {
    /// The standard orbit view, az 30°, el 20°.
    Standard,
    /// Eye at the volume centre looking along +x, 60° field of view.
    Inner,
    /// The 12-view orbit az 0°, 30°, …, 330° at el 20°.
    Orbit,
}

/// BENCH.md's light: one white directional light towards `o(az + 30°, el + 30°)`.
pub fn bench_light(az_deg: f64, el_deg: f64) -> Light {
    Light::Directional { towards: orbit_direction(az_deg + 30.0, el_deg + 30.0).to_array(), color: [1.0; 3] }
}
