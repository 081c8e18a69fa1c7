//! Transfer functions and classification (SPEC §2, dissertation App. B `LTh, HTh, highOp`).
//!
//! A [`TransferFunction`] maps physical values to opacity per reference distance (one voxel) and to
//! colour. [`classify`] turns a [`Volume`] into the [`OpacityVolume`] every renderer and acceleration
//! structure reads.
//!
//! Invariant: classified opacity is exactly 0 where the transfer function gives 0 (quantisation rounds
//! towards zero only below half a step), so "empty" means `opacity == 0` everywhere downstream.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::volume::{Volume, par_map};

/// Opacity as a function of the physical value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum OpacityMap {
    /// The seed's ramp: `[min, lth] → 0`; `[lth, hth] → 0…high_op`; `[hth, max] → high_op…1`, where
    /// max is the top of the data's physical range.
    Ramp {
        /// Lower threshold `LTh`.
        lth: f64,
        /// Upper threshold `HTh`.
        hth: f64,
        /// Opacity at `HTh`.
        high_op: f64,
    },
    /// Piecewise-linear points `(value, opacity)`, clamped beyond the ends.
    Points {
        /// `[value, opacity]` pairs in increasing value.
        points: Vec<[f64; 2]>,
    },
}

/// Colour as a function of the sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum ColorMap {
    /// The seed's pair: linear blend from `semi` at opacity 0 to `opaque` at opacity 1, evaluated on
    /// the interpolated opacity.
    ByOpacity {
        /// Colour of semi-transparent material (`trnsColor`).
        semi: [f64; 3],
        /// Colour of opaque material (`opaqueColor`).
        opaque: [f64; 3],
    },
    /// Piecewise-linear RGB points over the physical value, classified per voxel and interpolated.
    Points {
        /// `[value, r, g, b]` in increasing value.
        points: Vec<[f64; 4]>,
    },
}

/// Whether transfer-function values are physical values or fractions of the data's range.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ValueRange {
    /// Values are physical values (HU for CT).
    #[default]
    Absolute,
    /// Values in [0, 1] stand for the data's physical min … max.
    Relative,
}

/// A complete transfer function: opacity, colour, and how to read its values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TransferFunction {
    /// How values are to be read.
    #[serde(default)]
    pub range: ValueRange,
    /// Opacity per reference distance.
    pub opacity: OpacityMap,
    /// Colour.
    #[serde(default = "default_color")]
    pub color: ColorMap,
}

fn default_color() -> ColorMap {
    ColorMap::ByOpacity { semi: SEMI_COLOR, opaque: OPAQUE_COLOR }
}

/// BENCH.md's semi-transparent colour.
pub const SEMI_COLOR: [f64; 3] = [0.85, 0.55, 0.35];
/// BENCH.md's opaque colour.
pub const OPAQUE_COLOR: [f64; 3] = [1.0, 0.97, 0.9];

/// The names [`TransferFunction::preset`] knows.
pub const PRESETS: &[(&str, &str)] = &[
    ("ct-bone", "CT in HU: bone opaque ivory, soft tissue invisible"),
    ("ct-soft-tissue", "CT in HU: skin and muscle semi-transparent red, bone white"),
    ("ct-angio", "CT angiography in HU: contrast-filled vessels red, bone white"),
    ("mr-brain", "MRI, relative to the data range: tissue semi-transparent, bright structures opaque"),
    ("semi-transparent", "relative ramp 0.15…0.7 up to opacity 0.2, the seed's semi-transparent case"),
    ("opaque", "relative ramp 0.39…0.43 up to opacity 0.95, the seed's empty-or-opaque case"),
];

/// What is wrong with a transfer function.
#[derive(Debug, Error)]
pub enum TransferError {
    /// The JSON could not be parsed.
    #[error("transfer function JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// An unknown preset name.
    #[error("unknown transfer-function preset '{0}'; must be one of: {list}", list = preset_names())]
    UnknownPreset(String),
    /// Points out of order, non-finite, or opacities outside [0, 1].
    #[error("transfer function: {0}")]
    Invalid(String),
}

fn preset_names() -> String {
    PRESETS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

impl TransferFunction {
    /// The seed's ramp with BENCH.md's colour pair.
    pub fn ramp(lth: f64, hth: f64, high_op: f64) -> TransferFunction {
        TransferFunction {
            range: ValueRange::Absolute,
            opacity: OpacityMap::Ramp { lth, hth, high_op },
            color: default_color(),
        }
    }

    /// A named preset (see [`PRESETS`]).
    pub fn preset(name: &str) -> Result<TransferFunction, TransferError> {
        let pts = |p: &[[f64; 2]]| OpacityMap::Points { points: p.to_vec() };
        let cols = |p: &[[f64; 4]]| ColorMap::Points { points: p.to_vec() };
        let tf = match name {
            "ct-bone" => TransferFunction {
                range: ValueRange::Absolute,
                opacity: pts(&[[150.0, 0.0], [400.0, 0.6], [1000.0, 0.95]]),
                color: cols(&[[150.0, 0.9, 0.8, 0.6], [400.0, 1.0, 0.95, 0.85], [1000.0, 1.0, 1.0, 0.97]]),
            },
            "ct-soft-tissue" => TransferFunction {
                range: ValueRange::Absolute,
                opacity: pts(&[[-500.0, 0.0], [-100.0, 0.03], [100.0, 0.06], [300.0, 0.4], [1000.0, 0.9]]),
                color: cols(&[
                    [-500.0, 0.55, 0.25, 0.15],
                    [-100.0, 0.85, 0.55, 0.4],
                    [100.0, 0.8, 0.3, 0.25],
                    [300.0, 1.0, 0.95, 0.85],
                    [1000.0, 1.0, 1.0, 1.0],
                ]),
            },
            "ct-angio" => TransferFunction {
                range: ValueRange::Absolute,
                opacity: pts(&[[120.0, 0.0], [200.0, 0.35], [400.0, 0.6], [1200.0, 0.9]]),
                color: cols(&[[120.0, 0.7, 0.1, 0.1], [250.0, 0.9, 0.2, 0.15], [450.0, 1.0, 0.95, 0.85]]),
            },
            "mr-brain" => TransferFunction {
                range: ValueRange::Relative,
                opacity: pts(&[[0.1, 0.0], [0.3, 0.02], [0.6, 0.08], [0.9, 0.6]]),
                color: cols(&[[0.1, 0.6, 0.45, 0.4], [0.5, 0.9, 0.75, 0.65], [0.9, 1.0, 0.98, 0.95]]),
            },
            "semi-transparent" => {
                TransferFunction { range: ValueRange::Relative, ..TransferFunction::ramp(0.15, 0.7, 0.2) }
            }
            "opaque" => TransferFunction { range: ValueRange::Relative, ..TransferFunction::ramp(0.39, 0.43, 0.95) },
            _ => return Err(TransferError::UnknownPreset(name.to_string())),
        };
        Ok(tf)
    }

    /// Parses the JSON format documented in the README and validates it.
    pub fn from_json(text: &str) -> Result<TransferFunction, TransferError> {
        let tf: TransferFunction = serde_json::from_str(text)?;
        tf.validate()?;
        Ok(tf)
    }

    /// Serialises to the JSON format [`TransferFunction::from_json`] reads.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks points are finite, increasing, and opacities and colours inside [0, 1].
    pub fn validate(&self) -> Result<(), TransferError> {
        let bad = |m: String| Err(TransferError::Invalid(m));
        let unit = |x: f64| x.is_finite() && (0.0..=1.0).contains(&x);
        match &self.opacity {
            OpacityMap::Ramp { lth, hth, high_op } => {
                if !(lth.is_finite() && hth.is_finite() && lth < hth) {
                    return bad(format!("ramp needs finite lth < hth, got lth {lth}, hth {hth}"));
                }
                if !unit(*high_op) {
                    return bad(format!("ramp high_op must be in [0, 1], got {high_op}"));
                }
            }
            OpacityMap::Points { points } => {
                if points.is_empty() {
                    return bad("opacity points: at least one point is needed".into());
                }
                check_increasing(points.iter().map(|p| p[0]), "opacity")?;
                if let Some(p) = points.iter().find(|p| !unit(p[1])) {
                    return bad(format!("opacity {} at value {} is outside [0, 1]", p[1], p[0]));
                }
            }
        }
        match &self.color {
            ColorMap::ByOpacity { semi, opaque } => {
                if !semi.iter().chain(opaque).all(|c| unit(*c)) {
                    return bad("colours must have components in [0, 1]".into());
                }
            }
            ColorMap::Points { points } => {
                if points.is_empty() {
                    return bad("colour points: at least one point is needed".into());
                }
                check_increasing(points.iter().map(|p| p[0]), "colour")?;
                if let Some(p) = points.iter().find(|p| !p[1..].iter().all(|c| unit(*c))) {
                    return bad(format!("colour at value {} has a component outside [0, 1]", p[0]));
                }
            }
        }
        Ok(())
    }

    /// Resolves relative values and the ramp's top against the data's physical range.
    pub fn resolve(&self, data_min: f64, data_max: f64) -> ResolvedTransfer {
        let to_abs = |v: f64| match self.range {
            ValueRange::Absolute => v,
            ValueRange::Relative => data_min + v * (data_max - data_min),
        };
        let opacity = match &self.opacity {
            OpacityMap::Ramp { lth, hth, high_op } => {
                let (l, h) = (to_abs(*lth), to_abs(*hth));
                let mut p = vec![[l, 0.0], [h, *high_op]];
                if data_max > h {
                    p.push([data_max, 1.0]);
                }
                p
            }
            OpacityMap::Points { points } => points.iter().map(|p| [to_abs(p[0]), p[1]]).collect(),
        };
        let color = match &self.color {
            ColorMap::ByOpacity { semi, opaque } => {
                ResolvedColor::ByOpacity { semi: semi.map(|c| c as f32), opaque: opaque.map(|c| c as f32) }
            }
            ColorMap::Points { points } => {
                ResolvedColor::Points(points.iter().map(|p| [to_abs(p[0]), p[1], p[2], p[3]]).collect())
            }
        };
        ResolvedTransfer { opacity, color }
    }
}

fn check_increasing(values: impl Iterator<Item = f64>, what: &str) -> Result<(), TransferError> {
    let mut prev = f64::NEG_INFINITY;
    for v in values {
        if !v.is_finite() || v < prev {
            return Err(TransferError::Invalid(format!(
                "{what} point values must be finite and non-decreasing; {v} follows {prev}"
            )));
        }
        prev = v;
    }
    Ok(())
}

/// A transfer function with every value made absolute.
#[derive(Clone, Debug, PartialEq)]
pub struct ResolvedTransfer {
    /// `(value, opacity)` points, piecewise linear, clamped beyond the ends.
    pub opacity: Vec<[f64; 2]>,
    /// Colour.
    pub color: ResolvedColor,
}

/// Colour of a resolved transfer function.
#[derive(Clone, Debug, PartialEq)]
pub enum ResolvedColor {
    /// Blend from `semi` at opacity 0 to `opaque` at opacity 1.
    ByOpacity {
        /// Colour at opacity 0.
        semi: [f32; 3],
        /// Colour at opacity 1.
        opaque: [f32; 3],
    },
    /// `(value, r, g, b)` points.
    Points(Vec<[f64; 4]>),
}

/// Piecewise-linear interpolation through `(x, y…)` rows, clamped at the ends.
fn piecewise<const N: usize>(points: &[[f64; N]], x: f64, col: usize) -> f64 {
    let Some(first) = points.first() else { return 0.0 };
    if x <= first[0] {
        return first[col];
    }
    for w in points.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if x <= b[0] {
            let span = b[0] - a[0];
            let f = if span > 0.0 { (x - a[0]) / span } else { 1.0 };
            return a[col] + f * (b[col] - a[col]);
        }
    }
    points[points.len() - 1][col]
}

impl ResolvedTransfer {
    /// Opacity per reference distance at a physical value.
    pub fn opacity_at(&self, value: f64) -> f64 {
        // The first point's opacity holds below it; a ramp's 0 below LTh comes out this way.
        piecewise(&self.opacity, value, 1).clamp(0.0, 1.0)
    }
    /// Colour at a physical value (for [`ResolvedColor::Points`]).
    pub fn color_at(&self, value: f64) -> [f64; 3] {
        match &self.color {
            ResolvedColor::Points(p) => [piecewise(p, value, 1), piecewise(p, value, 2), piecewise(p, value, 3)],
            ResolvedColor::ByOpacity { semi, opaque } => {
                let a = self.opacity_at(value) as f32;
                std::array::from_fn(|i| (semi[i] + a * (opaque[i] - semi[i])) as f64)
            }
        }
    }
}

/// Opacity quantisation: `u16` opacity `q` stands for `q / OPACITY_ONE`.
pub const OPACITY_ONE: f32 = 65535.0;

/// How colour is found at a sample.
#[derive(Clone, Debug, PartialEq)]
pub enum VoxelColor {
    /// Blend on the interpolated opacity.
    ByOpacity {
        /// Colour at opacity 0.
        semi: [f32; 3],
        /// Colour at opacity 1.
        opaque: [f32; 3],
    },
    /// RGB per voxel (0…255 each, 4th byte unused), trilinearly interpolated.
    PerVoxel(Vec<[u8; 4]>),
}

/// The classified volume: opacity per voxel (per reference distance) and colour.
#[derive(Clone, Debug, PartialEq)]
pub struct OpacityVolume {
    dims: [usize; 3],
    opacity: Vec<u16>,
    color: VoxelColor,
}

impl OpacityVolume {
    /// Makes an opacity volume from parts (tests, procedural scenes). Panics if sizes disagree.
    pub fn from_parts(dims: [usize; 3], opacity: Vec<u16>, color: VoxelColor) -> OpacityVolume {
        assert_eq!(dims.iter().product::<usize>(), opacity.len(), "opacity length must match dims");
        if let VoxelColor::PerVoxel(c) = &color {
            assert_eq!(c.len(), opacity.len(), "colour length must match dims");
        }
        OpacityVolume { dims, opacity, color }
    }
    /// Dimensions.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    /// Quantised opacities, x fastest.
    pub fn opacity(&self) -> &[u16] {
        &self.opacity
    }
    /// Colour source.
    pub fn color(&self) -> &VoxelColor {
        &self.color
    }
    /// Fraction of voxels with non-zero opacity.
    pub fn occupancy(&self) -> f64 {
        let n = self.opacity.par_iter().filter(|&&q| q != 0).count();
        n as f64 / self.opacity.len().max(1) as f64
    }
}

fn quantise(a: f64) -> u16 {
    (a.clamp(0.0, 1.0) * OPACITY_ONE as f64).round() as u16
}

/// Classifies a volume: every voxel's physical value through the transfer function, in parallel.
///
/// Integer volumes of up to 2¹⁶ distinct stored values go through a lookup table built once.
pub fn classify(volume: &Volume, tf: &TransferFunction) -> OpacityVolume {
    // One scan for the stored range; the physical range follows from the scaling.
    let (slo, shi) = volume.scalars().min_max().unwrap_or((0.0, 0.0));
    let (a, b) = (volume.scaling().apply(slo), volume.scaling().apply(shi));
    let (lo, hi) = (a.min(b), a.max(b));
    let r = tf.resolve(lo, hi);
    let scaling = volume.scaling();
    let phys = |stored: f64| scaling.apply(stored);
    let opacity_of = |stored: f64| quantise(r.opacity_at(phys(stored)));
    let color_of = |stored: f64| {
        let c = r.color_at(phys(stored));
        [
            (c[0].clamp(0.0, 1.0) * 255.0).round() as u8,
            (c[1].clamp(0.0, 1.0) * 255.0).round() as u8,
            (c[2].clamp(0.0, 1.0) * 255.0).round() as u8,
            255,
        ]
    };
    let per_voxel = matches!(r.color, ResolvedColor::Points(_));

    // A lookup table over the stored values pays for integer types with a small range.
    let int_lut = !volume.scalar_type().is_float() && shi - slo < 65536.0;
    let s = volume.scalars();
    let (opacity, colors) = if int_lut {
        let base = slo as i64;
        let len = (shi - slo) as usize + 1;
        let op_lut: Vec<u16> = (0..len).map(|k| opacity_of((base + k as i64) as f64)).collect();
        let col_lut: Vec<[u8; 4]> =
            if per_voxel { (0..len).map(|k| color_of((base + k as i64) as f64)).collect() } else { Vec::new() };
        let colors = if per_voxel { s.lookup(base, &col_lut) } else { Vec::new() };
        (s.lookup(base, &op_lut), colors)
    } else {
        let colors = if per_voxel { par_map(s.len(), |i| color_of(s.get_f64(i))) } else { Vec::new() };
        (par_map(s.len(), |i| opacity_of(s.get_f64(i))), colors)
    };
    let color = match r.color {
        ResolvedColor::ByOpacity { semi, opaque } => VoxelColor::ByOpacity { semi, opaque },
        ResolvedColor::Points(_) => VoxelColor::PerVoxel(colors),
    };
    OpacityVolume { dims: volume.dims(), opacity, color }
}

/// Quantises one opacity the way [`classify`] does (for tests and procedural volumes).
pub fn quantise_opacity(a: f64) -> u16 {
    quantise(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::Scalars;

    #[test]
    fn ramp_matches_the_seed() {
        let r = TransferFunction::ramp(40.0, 180.0, 0.2).resolve(0.0, 255.0);
        assert_eq!(r.opacity_at(0.0), 0.0);
        assert_eq!(r.opacity_at(40.0), 0.0);
        assert!((r.opacity_at(110.0) - 0.1).abs() < 1e-12);
        assert!((r.opacity_at(180.0) - 0.2).abs() < 1e-12);
        assert!((r.opacity_at(255.0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn presets_are_valid_and_json_round_trips() {
        for (name, _) in PRESETS {
            let tf = TransferFunction::preset(name).unwrap();
            tf.validate().unwrap();
            assert_eq!(TransferFunction::from_json(&tf.to_json()).unwrap(), tf);
        }
        let e = TransferFunction::preset("ct-bones").unwrap_err().to_string();
        assert!(e.contains("ct-bone,"), "{e}");
    }

    #[test]
    fn json_errors_are_clear() {
        let bad = r#"{"opacity":{"kind":"points","points":[[10,0.5],[5,0.2]]}}"#;
        assert!(TransferFunction::from_json(bad).unwrap_err().to_string().contains("non-decreasing"));
        let bad = r#"{"opacity":{"kind":"points","points":[[10,1.5]]}}"#;
        assert!(TransferFunction::from_json(bad).unwrap_err().to_string().contains("outside [0, 1]"));
        let bad = r#"{"opacity":{"kind":"ramp","lth":10,"hth":5,"high_op":0.2}}"#;
        assert!(TransferFunction::from_json(bad).is_err());
        assert!(TransferFunction::from_json("{").is_err());
    }

    #[test]
    fn classify_lut_and_direct_paths_agree() {
        let vals: Vec<u16> = (0..1000).map(|i| (i * 7 % 300) as u16).collect();
        let v16 = Volume::from_scalars([10, 10, 10], Scalars::U16(vals.clone())).unwrap();
        let vf = Volume::from_scalars([10, 10, 10], Scalars::F32(vals.iter().map(|&x| x as f32).collect())).unwrap();
        let tf = TransferFunction::preset("ct-angio").unwrap();
        assert_eq!(classify(&v16, &tf), classify(&vf, &tf));
        let o = classify(&v16, &TransferFunction::ramp(40.0, 180.0, 0.2));
        assert!(o.opacity().iter().zip(&vals).all(|(&q, &v)| (q == 0) == (v <= 40)));
    }
}
