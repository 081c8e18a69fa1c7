//! Motions: the space functions that move a lattice's control points (SPEC §8 "Deformations"; App. B
//! `sinWaveAlongXAxisDeformSplineGrids`, `circleDeformSplineGrids`, `randomDeformSplineGrids`), and
//! explicit control-point displacements read from JSON.
//!
//! A motion sets every control point at once: those it does not move rest. Displacements are in
//! voxels in the volume's index space; waves are laid over the volume's box `[0, dims − 1]`, so
//! `frequency = 1` is one wave across the volume (BENCH.md "Deformation").
//!
//! Invariant: amplitude 0 leaves every control point exactly at rest (the lattice is reset, not
//! multiplied by zero), so it maps space to itself bit for bit.
//!
//! On the command line a motion is `name:key=value,…`: `circle:amplitude=15,phase=0,frequency=1`,
//! `sine:axis=x,amplitude=10,phase=0,frequency=2`, `random:amplitude=2,seed=7`. Phases are in
//! radians, amplitudes in voxels; `phase` defaults to 0, `frequency` to 1, `axis` to x, `seed` to 0.

use std::collections::{HashMap, HashSet};
use std::f64::consts::TAU;
use std::fmt;
use std::str::FromStr;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::DeformError;
use super::lattice::{Lattice, MAX_DISPLACEMENT};

/// The largest size a motion's amplitude, phase or frequency may have.
pub const PARAMETER_LIMIT: f64 = 1.0e6;

/// The motions [`Motion::parse`] knows, with a line each.
pub const MOTIONS: &[(&str, &str)] = &[
    (
        "sine",
        "a sine wave along an axis, moving control points across it: sine:axis=x,amplitude=15,phase=0,frequency=1",
    ),
    ("circle", "the seed's circle wave, two sines swirling the xy plane: circle:amplitude=15,phase=0,frequency=1"),
    ("random", "every control point moved by a seeded uniform random vector: random:amplitude=2,seed=0"),
];

/// The names of [`MOTIONS`], comma separated.
pub fn motion_names() -> String {
    MOTIONS.iter().map(|(name, _)| *name).collect::<Vec<_>>().join(", ")
}

/// An axis of the volume's index space.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// The x axis (fastest in memory).
    #[default]
    X,
    /// The y axis.
    Y,
    /// The z axis.
    Z,
}

impl Axis {
    /// 0, 1 or 2.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The axis after this one, cyclically: x → y → z → x.
    pub fn next(self) -> Axis {
        match self {
            Axis::X => Axis::Y,
            Axis::Y => Axis::Z,
            Axis::Z => Axis::X,
        }
    }

    /// `x`, `y` or `z`.
    pub fn name(self) -> &'static str {
        ["x", "y", "z"][self.index()]
    }
}

/// One control point's displacement, as the JSON form of [`PointsFile`] writes it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlDisplacement {
    /// Control-point index along x, from 0 at the layer beyond the box (rest position `(i − 1)·s`).
    pub i: usize,
    /// Control-point index along y.
    pub j: usize,
    /// Control-point index along z.
    pub k: usize,
    /// The displacement, in voxels of index space.
    pub d: [f64; 3],
}

impl ControlDisplacement {
    fn index(&self) -> [usize; 3] {
        [self.i, self.j, self.k]
    }
}

/// Explicit control-point displacements in JSON:
///
/// ```json
/// { "subcube": 8, "points": [ { "i": 1, "j": 2, "k": 3, "d": [0.0, 4.5, -1.0] } ] }
/// ```
///
/// `points` lists moved control points by index `(i, j, k)`, counted from 0 at the layer of
/// control points beyond the box, so control point `(i, j, k)` rests at `((i − 1)·s, (j − 1)·s,
/// (k − 1)·s)` in index space for subcube edge `s`; `d` is its displacement in voxels. Unlisted
/// control points rest. `subcube`, optional, is the edge the indices were made for: a lattice with
/// another edge refuses the file. Unknown fields, a point listed twice, an index beyond the lattice
/// and a displacement that is not finite (JSON has no NaN) are errors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointsFile {
    /// The subcube edge the indices were made for, in voxels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subcube: Option<f64>,
    /// The moved control points.
    pub points: Vec<ControlDisplacement>,
}

impl PointsFile {
    /// Reads the JSON form, refusing displacements that are not finite or exceed
    /// [`MAX_DISPLACEMENT`], and a `subcube` that is not positive and finite.
    pub fn from_json(text: &str) -> Result<PointsFile, DeformError> {
        let file: PointsFile = serde_json::from_str(text).map_err(|source| {
            let lower = text.to_ascii_lowercase();
            let hint = if lower.contains("nan") || lower.contains("inf") {
                " (displacements must be finite numbers; JSON has no NaN or Infinity)"
            } else {
                ""
            };
            DeformError::Json { source, hint }
        })?;
        if let Some(edge) = file.subcube
            && !(edge > 0.0 && edge.is_finite())
        {
            return Err(DeformError::FileSubcube { edge });
        }
        for point in &file.points {
            check(point)?;
        }
        Ok(file)
    }

    /// The JSON form.
    pub fn to_json(&self) -> Result<String, DeformError> {
        serde_json::to_string_pretty(self).map_err(|source| DeformError::Json { source, hint: "" })
    }

    /// The motion that sets these displacements on `lattice`, after checking that the file was made
    /// for its subcube edge and every index lies inside it.
    pub fn motion_for(self, lattice: &Lattice) -> Result<Motion, DeformError> {
        if let Some(file) = self.subcube
            && file != lattice.subcube()
        {
            return Err(DeformError::SubcubeMismatch { file, lattice: lattice.subcube() });
        }
        let motion = Motion::Points(self.points);
        motion.validate()?;
        motion.check_indices(lattice)?;
        Ok(motion)
    }
}

/// What moves a lattice's control points.
#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    /// A sine wave along `axis` (App. B `sinWaveAlongXAxisDeformSplineGrids`; SPEC §8 "sine wave
    /// along the X axis"). The dissertation prints no formula; voxray's is, for the control point
    /// resting at `x` and the box's extent `E = dims − 1`,
    ///
    /// `θ = 2π·frequency·x_axis / E_axis + phase`, displacement `amplitude·sin θ` along the next
    /// axis (x → y, y → z, z → x), none along the others.
    ///
    /// The wave runs along `axis` and moves points across it, so the map is a shear with Jacobian
    /// determinant 1 everywhere (it never folds), and eq. 6.6's first-order inverse is exact for it.
    Sine {
        /// The axis the wave runs along.
        axis: Axis,
        /// Peak displacement, in voxels.
        amplitude: f64,
        /// Phase, in radians.
        phase: f64,
        /// Waves across the volume.
        frequency: f64,
    },
    /// The seed's circle wave (Table 6.3, Fig. 6.12; App. B `circleDeformSplineGrids`): "the FFD
    /// control points are shifted by two sine functions, making a circle wave on the volume"
    /// (§6.5, before Table 6.3), the amplitude being the sines'. The dissertation prints no
    /// formula; voxray's is, for the control point resting at `x`, the box's centre `c` and extent
    /// `E = dims − 1`, and `θ_a = 2π·frequency·(x_a − c_a)/E_a + phase`,
    ///
    /// `d_x = −amplitude·sin θ_y`, `d_y = amplitude·sin θ_x`, `d_z = 0`:
    ///
    /// two sines, one along each axis of the xy plane, each moving points along the other. Near the
    /// centre the field is a turn about the z axis through it by `amplitude·2π·frequency/E`
    /// radians, so the control points swirl round the centre — a circular wave. Each sine moves
    /// points along the axis the other varies on, so eq. 6.6's first-order inverse is off by about
    /// `amplitude²·2π·frequency/E` (what `inverse::inverse_gap` measures), and the Jacobian's
    /// determinant `1 + (amplitude·2π·frequency/E)²·cos θ_x·cos θ_y` vanishes — the map folds —
    /// once `amplitude·2π·frequency/E` passes 1 (amplitude about 41 voxels on a 256-voxel-wide
    /// volume at one wave).
    Circle {
        /// Each sine's peak displacement, in voxels.
        amplitude: f64,
        /// Phase, in radians.
        phase: f64,
        /// Waves across the volume.
        frequency: f64,
    },
    /// Every control point, the outer layer included, moved by a vector whose components are
    /// uniform in `[−amplitude, amplitude]`, from a SplitMix64 stream seeded by `seed` (App. B
    /// `randomDeformSplineGrids`): the same seed gives the same lattice on every machine.
    Random {
        /// The largest displacement on each axis, in voxels.
        amplitude: f64,
        /// The random stream's seed.
        seed: u64,
    },
    /// Explicit displacements of the listed control points (from a [`PointsFile`]); the others rest.
    Points(Vec<ControlDisplacement>),
}

/// A motion's command-line form, without the values.
#[derive(Clone, Copy)]
enum Kind {
    Sine,
    Circle,
    Random,
}

impl Kind {
    fn named(name: &str) -> Option<Kind> {
        match name {
            "sine" => Some(Kind::Sine),
            "circle" => Some(Kind::Circle),
            "random" => Some(Kind::Random),
            _ => None,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Kind::Sine => "sine",
            Kind::Circle => "circle",
            Kind::Random => "random",
        }
    }

    fn keys(self) -> &'static [&'static str] {
        match self {
            Kind::Sine => &["axis", "amplitude", "phase", "frequency"],
            Kind::Circle => &["amplitude", "phase", "frequency"],
            Kind::Random => &["amplitude", "seed"],
        }
    }

    fn form(self) -> &'static str {
        match self {
            Kind::Sine => "sine:axis=x,amplitude=15,phase=0,frequency=1",
            Kind::Circle => "circle:amplitude=15,phase=0,frequency=1",
            Kind::Random => "random:amplitude=2,seed=0",
        }
    }
}

impl Motion {
    /// Reads the command-line form `name:key=value,…` (see the module's documentation).
    /// `amplitude` is required; errors name the valid motions, keys and values.
    pub fn parse(spec: &str) -> Result<Motion, DeformError> {
        let spec = spec.trim();
        let (name, list) = spec.split_once(':').unwrap_or((spec, ""));
        let kind = Kind::named(name.trim()).ok_or_else(|| DeformError::UnknownMotion { name: name.trim().into() })?;
        let motion = kind.name();
        // Step 1: the key=value pairs, each key known and given once.
        let mut given: Vec<(&'static str, &str)> = Vec::new();
        for item in list.split(',').map(str::trim).filter(|item| !item.is_empty()) {
            let (key, value) = item.split_once('=').ok_or_else(|| DeformError::NotKeyValue {
                motion,
                item: item.into(),
                example: kind.form(),
            })?;
            let key = key.trim();
            let known = kind.keys().iter().copied().find(|k| *k == key).ok_or_else(|| DeformError::UnknownKey {
                motion,
                key: key.into(),
                valid: kind.keys().join(", "),
            })?;
            if given.iter().any(|(k, _)| *k == known) {
                return Err(DeformError::DuplicateKey { motion, key: key.into() });
            }
            given.push((known, value.trim()));
        }
        // Step 2: the values, with their defaults.
        let value = |key: &str| given.iter().find(|(k, _)| *k == key).map(|(_, v)| *v);
        let number = |key: &'static str, default: Option<f64>| match value(key) {
            Some(text) => text.parse::<f64>().map_err(|_| DeformError::BadValue {
                motion,
                key,
                value: text.into(),
                expected: "a number",
            }),
            None => default.ok_or(DeformError::MissingKey { motion, key, example: kind.form() }),
        };
        let parsed = match kind {
            Kind::Sine => Motion::Sine {
                axis: match value("axis") {
                    None => Axis::X,
                    Some(text) => match text.to_ascii_lowercase().as_str() {
                        "x" => Axis::X,
                        "y" => Axis::Y,
                        "z" => Axis::Z,
                        _ => {
                            let value = text.into();
                            return Err(DeformError::BadValue {
                                motion,
                                key: "axis",
                                value,
                                expected: "one of: x, y, z",
                            });
                        }
                    },
                },
                amplitude: number("amplitude", None)?,
                phase: number("phase", Some(0.0))?,
                frequency: number("frequency", Some(1.0))?,
            },
            Kind::Circle => Motion::Circle {
                amplitude: number("amplitude", None)?,
                phase: number("phase", Some(0.0))?,
                frequency: number("frequency", Some(1.0))?,
            },
            Kind::Random => Motion::Random {
                amplitude: number("amplitude", None)?,
                seed: match value("seed") {
                    None => 0,
                    Some(text) => text.parse().map_err(|_| DeformError::BadValue {
                        motion,
                        key: "seed",
                        value: text.into(),
                        expected: "a whole number from 0 to 18446744073709551615",
                    })?,
                },
            },
        };
        parsed.validate()?;
        Ok(parsed)
    }

    /// `sine`, `circle`, `random` or `points`.
    pub fn name(&self) -> &'static str {
        match self {
            Motion::Sine { .. } => "sine",
            Motion::Circle { .. } => "circle",
            Motion::Random { .. } => "random",
            Motion::Points(_) => "points",
        }
    }

    /// Checks every parameter is finite and within [`PARAMETER_LIMIT`], and every explicit
    /// displacement finite and within [`MAX_DISPLACEMENT`], with no control point listed twice.
    pub fn validate(&self) -> Result<(), DeformError> {
        let motion = self.name();
        let parameters: &[(&'static str, f64)] = match *self {
            Motion::Sine { amplitude, phase, frequency, .. } | Motion::Circle { amplitude, phase, frequency } => {
                &[("amplitude", amplitude), ("phase", phase), ("frequency", frequency)]
            }
            Motion::Random { amplitude, .. } => &[("amplitude", amplitude)],
            Motion::Points(ref points) => {
                let mut seen = HashSet::new();
                for point in points {
                    check(point)?;
                    if !seen.insert(point.index()) {
                        return Err(DeformError::DuplicateControlPoint { index: point.index() });
                    }
                }
                &[]
            }
        };
        for &(key, value) in parameters {
            if !(value.is_finite() && value.abs() <= PARAMETER_LIMIT) {
                return Err(DeformError::Parameter { motion, key, value });
            }
        }
        Ok(())
    }

    /// Sets every control point of `lattice` to this motion's displacement (resting where it moves
    /// none). Errors, leaving the lattice unchanged, where [`Motion::validate`] does or an explicit
    /// control point lies outside the lattice.
    pub fn apply(&self, lattice: &mut Lattice) -> Result<(), DeformError> {
        self.validate()?;
        let extent = lattice.extent();
        match *self {
            Motion::Sine { amplitude, .. } | Motion::Circle { amplitude, .. } | Motion::Random { amplitude, .. }
                if amplitude == 0.0 =>
            {
                lattice.reset();
                Ok(())
            }
            Motion::Sine { axis, amplitude, phase, frequency } => {
                let (along, across) = (axis.index(), axis.next().index());
                lattice.set_each(|_, rest| {
                    let theta = TAU * frequency * rest[along] / extent[along] + phase;
                    let mut d = DVec3::ZERO;
                    d[across] = amplitude * theta.sin();
                    d
                })
            }
            Motion::Circle { amplitude, phase, frequency } => {
                let centre = extent / 2.0;
                lattice.set_each(|_, rest| {
                    let theta = |a: usize| TAU * frequency * (rest[a] - centre[a]) / extent[a] + phase;
                    DVec3::new(-amplitude * theta(1).sin(), amplitude * theta(0).sin(), 0.0)
                })
            }
            Motion::Random { amplitude, seed } => {
                let mut random = SplitMix64(seed);
                lattice
                    .set_each(|_, _| DVec3::new(random.symmetric(), random.symmetric(), random.symmetric()) * amplitude)
            }
            Motion::Points(ref points) => {
                self.check_indices(lattice)?;
                let moved: HashMap<[usize; 3], DVec3> =
                    points.iter().map(|p| (p.index(), DVec3::from_array(p.d))).collect();
                lattice.set_each(|index, _| moved.get(&index).copied().unwrap_or(DVec3::ZERO))
            }
        }
    }

    fn check_indices(&self, lattice: &Lattice) -> Result<(), DeformError> {
        if let Motion::Points(points) = self {
            let limit = lattice.points();
            for point in points {
                let index = point.index();
                if (0..3).any(|a| index[a] >= limit[a]) {
                    return Err(DeformError::ControlPointOutOfRange { index, points: limit });
                }
            }
        }
        Ok(())
    }
}

impl FromStr for Motion {
    type Err = DeformError;

    fn from_str(spec: &str) -> Result<Motion, DeformError> {
        Motion::parse(spec)
    }
}

/// The command-line form, which [`Motion::parse`] reads back to the same motion; explicit points
/// show as `points:count=N` (they come from a [`PointsFile`], not the command line).
impl fmt::Display for Motion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Motion::Sine { axis, amplitude, phase, frequency } => {
                write!(f, "sine:axis={},amplitude={amplitude},phase={phase},frequency={frequency}", axis.name())
            }
            Motion::Circle { amplitude, phase, frequency } => {
                write!(f, "circle:amplitude={amplitude},phase={phase},frequency={frequency}")
            }
            Motion::Random { amplitude, seed } => write!(f, "random:amplitude={amplitude},seed={seed}"),
            Motion::Points(points) => write!(f, "points:count={}", points.len()),
        }
    }
}

fn check(point: &ControlDisplacement) -> Result<(), DeformError> {
    let d = DVec3::from_array(point.d);
    if d.is_finite() && d.abs().max_element() <= MAX_DISPLACEMENT {
        Ok(())
    } else {
        Err(DeformError::Displacement { index: point.index(), d: point.d })
    }
}

/// SplitMix64 (Steele, Lea and Flood 2014): a tiny, well-mixed stream, the same on every machine.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[−1, 1]`, on a grid of 2⁻⁵².
    fn symmetric(&mut self) -> f64 {
        ((self.next() >> 11) as f64 / (1u64 << 52) as f64 - 1.0).min(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::deform::lattice::DEFAULT_SUBCUBE;

    fn engine_lattice() -> Lattice {
        Lattice::new([256, 256, 128], DEFAULT_SUBCUBE).unwrap()
    }

    #[test]
    fn amplitude_zero_leaves_every_control_point_at_rest() {
        for spec in ["circle:amplitude=0", "sine:axis=z,amplitude=0,phase=1.3", "random:amplitude=0,seed=9"] {
            let mut lattice = engine_lattice();
            Motion::parse("random:amplitude=3,seed=1").unwrap().apply(&mut lattice).unwrap();
            Motion::parse(spec).unwrap().apply(&mut lattice).unwrap();
            assert!(lattice.displacements().iter().all(|d| d.to_array().map(f64::to_bits) == [0; 3]), "{spec}");
            assert!(!lattice.is_deformed(), "{spec}");
        }
    }

    #[test]
    fn sine_moves_across_its_axis() {
        let mut lattice = engine_lattice();
        Motion::parse("sine:axis=x,amplitude=10,frequency=1").unwrap().apply(&mut lattice).unwrap();
        let extent = lattice.extent();
        for (index, d) in [[1, 3, 4], [9, 0, 18], [20, 30, 2]].map(|i| (i, lattice.control_displacement(i).unwrap())) {
            let x = lattice.rest_position(index).x;
            assert_eq!(d.x, 0.0);
            assert_eq!(d.z, 0.0);
            assert!((d.y - 10.0 * (TAU * x / extent.x).sin()).abs() < 1e-12);
        }
    }

    #[test]
    fn circle_swirls_round_the_centre() {
        let mut lattice = engine_lattice();
        Motion::parse("circle:amplitude=15,phase=0,frequency=1").unwrap().apply(&mut lattice).unwrap();
        let extent = lattice.extent();
        let centre = extent / 2.0;
        // Near the centre points turn about z: the displacement is perpendicular to the radius,
        // counter-clockwise, of length ≈ amplitude·2π/E·radius.
        let p = centre + DVec3::new(6.0, -4.0, 10.0);
        let (radius, d) = ((p - centre) * DVec3::new(1.0, 1.0, 0.0), lattice.displacement(p));
        assert!(d.z.abs() < 1e-12);
        assert!(d.dot(radius).abs() < 1e-2 * d.length() * radius.length(), "{d} not across {radius}");
        assert!(radius.cross(d).z > 0.0);
        let expected = 15.0 * TAU / extent.x * radius.length();
        assert!((d.length() - expected).abs() < 0.03 * expected, "{d}");
    }

    #[test]
    fn random_is_seeded_and_bounded() {
        let (mut a, mut b, mut c) = (engine_lattice(), engine_lattice(), engine_lattice());
        Motion::Random { amplitude: 2.0, seed: 5 }.apply(&mut a).unwrap();
        Motion::Random { amplitude: 2.0, seed: 5 }.apply(&mut b).unwrap();
        Motion::Random { amplitude: 2.0, seed: 6 }.apply(&mut c).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.displacements().iter().all(|d| d.abs().max_element() <= 2.0));
        let mean = a.displacements().iter().copied().sum::<DVec3>() / a.displacements().len() as f64;
        assert!(mean.abs().max_element() < 0.05, "{mean}");
    }

    #[test]
    fn command_line_forms_are_read_and_written_back() {
        let cases = [
            ("circle:amplitude=15,phase=0,frequency=1", Motion::Circle { amplitude: 15.0, phase: 0.0, frequency: 1.0 }),
            ("circle:amplitude=30", Motion::Circle { amplitude: 30.0, phase: 0.0, frequency: 1.0 }),
            (
                " sine : axis = Y , amplitude=4.5, phase=0.25,frequency=2 ",
                Motion::Sine { axis: Axis::Y, amplitude: 4.5, phase: 0.25, frequency: 2.0 },
            ),
            ("random:amplitude=2,seed=42", Motion::Random { amplitude: 2.0, seed: 42 }),
        ];
        for (spec, expected) in cases {
            let motion: Motion = spec.parse().unwrap();
            assert_eq!(motion, expected, "{spec}");
            assert_eq!(Motion::parse(&motion.to_string()).unwrap(), motion);
        }
    }

    #[test]
    fn bad_command_line_forms_say_what_is_valid() {
        let cases = [
            ("wave:amplitude=1", "unknown deformation 'wave'; must be one of: sine, circle, random"),
            ("", "unknown deformation ''"),
            ("circle:amp=15", "has no key 'amp'; its keys are: amplitude, phase, frequency"),
            ("random:amplitude=1,axis=x", "its keys are: amplitude, seed"),
            ("circle:phase=1", "needs amplitude=…; its form is circle:amplitude=15,phase=0,frequency=1"),
            ("circle:amplitude", "'amplitude' is not key=value"),
            ("circle:amplitude=15,amplitude=3", "given 'amplitude' more than once"),
            ("circle:amplitude=fifteen", "amplitude=fifteen is not a number"),
            ("circle:amplitude=NaN", "amplitude = NaN must be finite"),
            ("sine:axis=w,amplitude=1", "axis=w is not one of: x, y, z"),
            ("random:amplitude=1,seed=-3", "seed=-3 is not a whole number"),
            ("sine:amplitude=1e300", "must be finite and at most 1000000"),
        ];
        for (spec, needle) in cases {
            let message = Motion::parse(spec).unwrap_err().to_string();
            assert!(message.contains(needle), "{spec:?}: {message}");
        }
    }

    #[test]
    fn points_from_json_move_only_the_listed_control_points() {
        let text = r#"{"subcube": 8, "points": [{"i": 4, "j": 5, "k": 6, "d": [1.5, 0, -2]}]}"#;
        let mut lattice = engine_lattice();
        let motion = PointsFile::from_json(text).unwrap().motion_for(&lattice).unwrap();
        motion.apply(&mut lattice).unwrap();
        assert_eq!(lattice.control_displacement([4, 5, 6]), Some(DVec3::new(1.5, 0.0, -2.0)));
        assert_eq!(lattice.displacements().iter().filter(|d| **d != DVec3::ZERO).count(), 1);
        assert_eq!(motion.to_string(), "points:count=1");
        // The writer's JSON reads back the same.
        let file =
            PointsFile { subcube: Some(8.0), points: vec![ControlDisplacement { i: 1, j: 2, k: 3, d: [0.5; 3] }] };
        assert_eq!(PointsFile::from_json(&file.to_json().unwrap()).unwrap(), file);
    }

    #[test]
    fn bad_points_files_are_refused_with_reasons() {
        let lattice = engine_lattice();
        let cases = [
            (r#"{"points": [{"i": 1, "j": 1, "k": 1, "d": [NaN, 0, 0]}]}"#, "JSON has no NaN or Infinity"),
            (r#"{"points": [{"i": 1, "j": 1, "k": 1, "d": [1e999, 0, 0]}]}"#, "number out of range"),
            (
                r#"{"points": [{"i": 1, "j": 1, "k": 1, "d": [2e6, 0, 0]}]}"#,
                "must be finite and at most 1000000 voxels",
            ),
            (r#"{"points": [{"i": -1, "j": 1, "k": 1, "d": [0, 0, 0]}]}"#, "invalid value: integer `-1`"),
            (r#"{"points": [{"i": 1, "j": 1, "k": 1, "d": [0, 0]}]}"#, "control-point JSON"),
            (r#"{"points": [{"i": 1, "j": 1, "k": 1, "d": [0, 0, 0], "w": 1}]}"#, "unknown field `w`"),
            (
                r#"{"subcube": -8, "points": []}"#,
                "file's subcube edge must be a positive, finite number of voxels, not -8",
            ),
            (r#"{"subcube": 4, "points": []}"#, "made for a subcube edge of 4 voxels, the lattice has 8"),
            (r#"{"points": [{"i": 35, "j": 1, "k": 1, "d": [0, 0, 0]}]}"#, "outside the lattice of 35×35×19"),
            (
                r#"{"points": [{"i": 1, "j": 1, "k": 1, "d": [0, 0, 0]}, {"i": 1, "j": 1, "k": 1, "d": [1, 0, 0]}]}"#,
                "listed more than once",
            ),
        ];
        for (text, needle) in cases {
            let result = PointsFile::from_json(text).and_then(|file| file.motion_for(&lattice));
            let message = result.unwrap_err().to_string();
            assert!(message.contains(needle), "{text}: {message}");
        }
        // A motion built in code is checked the same way when applied.
        let mut lattice = engine_lattice();
        let nan = Motion::Points(vec![ControlDisplacement { i: 1, j: 1, k: 1, d: [f64::NAN, 0.0, 0.0] }]);
        assert!(nan.apply(&mut lattice).is_err());
        assert!(!lattice.is_deformed());
    }
}
