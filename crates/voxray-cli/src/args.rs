//! Command-line options shared by the subcommands, and their parsers.
//!
//! Options that a `--scene` also sets are `Option`s: given, they override the scene; absent, the
//! scene's value (or the documented default) holds.

use std::path::PathBuf;

use clap::Args;
use voxray_core::raycast;

use crate::scenes::View;

/// Parses `a,b,c` into three numbers.
pub fn parse_vec3(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!("expected three comma-separated numbers like 1,0.5,2, got '{s}'"));
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = p.parse::<f64>().map_err(|_| format!("'{p}' is not a number"))?;
        if !o.is_finite() {
            return Err(format!("'{p}' is not finite"));
        }
    }
    Ok(out)
}

/// Parses `a,b,c` into three positive integers.
pub fn parse_dims(s: &str) -> Result<[usize; 3], String> {
    let v = parse_vec3(s)?;
    if v.iter().any(|x| *x < 1.0 || x.fract() != 0.0) {
        return Err(format!("expected three positive whole numbers like 256,256,128, got '{s}'"));
    }
    Ok(v.map(|x| x as usize))
}

/// Parses an image size `N` or `WxH`.
pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("expected an image size like 512 or 640x480, got '{s}'");
    let (w, h) = match s.split_once(['x', 'X']) {
        Some((w, h)) => (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?),
        None => {
            let n = s.parse().map_err(|_| bad())?;
            (n, n)
        }
    };
    // 8192² RGBA f32 pixels are 1 GiB already; larger images would exhaust memory.
    if w == 0 || h == 0 || w > 8192 || h > 8192 {
        return Err(format!("image size {w}x{h} must be between 1 and 8192 on each side"));
    }
    Ok((w, h))
}

/// Parses a byte count like `8G`, `512M`, `100000`.
pub fn parse_bytes(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let (num, mul) = match t.chars().last().map(|c| c.to_ascii_uppercase()) {
        Some('K') => (&t[..t.len() - 1], 1u64 << 10),
        Some('M') => (&t[..t.len() - 1], 1 << 20),
        Some('G') => (&t[..t.len() - 1], 1 << 30),
        Some('T') => (&t[..t.len() - 1], 1 << 40),
        _ => (t, 1),
    };
    let n: f64 = num.parse().map_err(|_| format!("expected a size like 8G or 512M, got '{s}'"))?;
    if !(n.is_finite() && n > 0.0) {
        return Err(format!("a memory budget must be positive, got '{s}'"));
    }
    Ok((n * mul as f64) as u64)
}

/// Parses an opacity in [0, 1].
pub fn parse_unit(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !(0.0..=1.0).contains(&v) {
        return Err(format!("{v} must be between 0 and 1"));
    }
    Ok(v)
}

/// Parses a positive number.
pub fn parse_positive(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("{v} must be a positive number"));
    }
    Ok(v)
}

/// Parses a non-negative number.
pub fn parse_non_negative(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !(v.is_finite() && v >= 0.0) {
        return Err(format!("{v} must be zero or positive"));
    }
    Ok(v)
}

/// Parses a number within `lo..=hi`, saying the range when it is not.
fn parse_within(s: &str, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !(lo..=hi).contains(&v) {
        return Err(format!("{v}{unit} is out of range; it must be between {lo}{unit} and {hi}{unit}"));
    }
    Ok(v)
}

/// Parses a step in voxels ([`raycast::STEP_RANGE`]).
pub fn parse_step(s: &str) -> Result<f64, String> {
    parse_within(s, raycast::STEP_RANGE.0, raycast::STEP_RANGE.1, " voxels")
}

/// Parses a perspective field of view in degrees ([`raycast::FOV_RANGE`]).
pub fn parse_fov(s: &str) -> Result<f64, String> {
    parse_within(s, raycast::FOV_RANGE.0, raycast::FOV_RANGE.1, "°")
}

/// Parses the volume's scale in the scene ([`raycast::SCALE_RANGE`]).
pub fn parse_scale(s: &str) -> Result<f64, String> {
    parse_within(s, raycast::SCALE_RANGE.0, raycast::SCALE_RANGE.1, "")
}

/// Parses a camera zoom: 1/1000 to 1000.
pub fn parse_zoom(s: &str) -> Result<f64, String> {
    parse_within(s, 1e-3, 1e3, "")
}

/// Parses the diffusion step λ: above 0, at most 1/6 (larger steps are unstable).
pub fn parse_lambda(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("'{s}' is not a number"))?;
    if !(v > 0.0 && v <= voxray_core::filter::MAX_LAMBDA) {
        return Err(format!(
            "{v} is out of range; it must be above 0 and at most 1/6 ≈ 0.1667 (larger steps are unstable)"
        ));
    }
    Ok(v)
}

/// Where the volume comes from.
#[derive(Args, Debug, Clone)]
pub struct InputArgs {
    /// Volume file (.nii, .nii.gz, .hdr/.img, .nrrd, .nhdr, .mha, .mhd, .vti), a DICOM directory, or a
    /// raw file / printf slice pattern with --raw-*. Omitted: the built-in Shepp–Logan phantom (or the
    /// --scene's file).
    pub input: Option<PathBuf>,

    /// A BENCH.md scene: E-semi, E-opaque, A-semi, A-opaque. Sets data, transfer function, camera,
    /// light, material, step and early termination; explicit options override it.
    #[arg(long, value_name = "NAME", allow_hyphen_values = true)]
    pub scene: Option<String>,

    /// Scene view: standard (az 30°, el 20°), inner (eye at the centre looking +x, 60° fov) or orbit
    /// (12 views, az 0…330°). [default: standard]
    #[arg(long, value_enum)]
    pub view: Option<View>,

    /// Directory holding the scenes' data.
    #[arg(long, value_name = "DIR", default_value = "../shared/data", allow_hyphen_values = true)]
    pub data_dir: PathBuf,

    /// Edge of the built-in phantom in voxels.
    #[arg(long, value_name = "N", default_value_t = 128, value_parser = clap::value_parser!(u16).range(2..=512), allow_hyphen_values = true)]
    pub phantom_size: u16,

    /// Raw input: dimensions X,Y,Z (with --raw-series, Z may be given as the slice count).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_dims, allow_hyphen_values = true)]
    pub raw_dims: Option<[usize; 3]>,

    /// Raw input: voxel type (u8, i8, u16, i16, u32, i32, u64, i64, f32, f64). [default: u8]
    #[arg(long, value_name = "TYPE", allow_hyphen_values = true)]
    pub raw_type: Option<String>,

    /// Raw input: byte order.
    #[arg(long, value_enum, default_value = "little")]
    pub raw_endian: EndianArg,

    /// Raw input: bytes to skip at the start of each file.
    #[arg(long, value_name = "BYTES", default_value_t = 0, allow_hyphen_values = true)]
    pub raw_header: u64,

    /// Raw input: voxel spacing X,Y,Z. [default: 1,1,1]
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub raw_spacing: Option<[f64; 3]>,

    /// Raw input is a numbered slice series: the input is a printf pattern such as `quarter.%d` and
    /// this gives the first and last number, e.g. 1,93.
    #[arg(long, value_name = "FIRST,LAST", allow_hyphen_values = true)]
    pub raw_series: Option<String>,

    /// Resample the loaded volume onto X,Y,Z voxels over the same world box (trilinear): for
    /// scaling studies and quick previews.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_dims, allow_hyphen_values = true)]
    pub resample: Option<[usize; 3]>,

    /// Memory budget: the most bytes loading, classifying, encoding and rendering one volume may
    /// take (about 15 bytes a voxel besides the voxels themselves), checked from the file's header
    /// before anything is read. [default: three quarters of the memory available now]
    #[arg(long, value_name = "SIZE", value_parser = parse_bytes, allow_hyphen_values = true)]
    pub max_memory: Option<u64>,
}

impl InputArgs {
    /// The memory budget: `--max-memory`, else three quarters of the available memory.
    pub fn budget(&self) -> u64 {
        self.max_memory.unwrap_or_else(voxray_io::common::default_budget)
    }
}

/// Byte order on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EndianArg {
    /// Least significant byte first.
    Little,
    /// Most significant byte first.
    Big,
}

/// Transfer function, camera, light, material and sampling.
#[derive(Args, Debug, Clone)]
pub struct RenderArgs {
    /// Image size: N for N×N, or WxH. [default: 512]
    #[arg(long, value_name = "N|WxH", value_parser = parse_size, allow_hyphen_values = true)]
    pub size: Option<(usize, usize)>,

    /// Transfer-function preset: ct-bone, ct-soft-tissue, ct-angio, mr-brain, semi-transparent, opaque.
    /// [default: the phantom's own, or semi-transparent for files]
    #[arg(long, value_name = "NAME", conflicts_with_all = ["ramp", "tf"], allow_hyphen_values = true)]
    pub preset: Option<String>,

    /// The seed's ramp in physical values: 0…LTh → 0, LTh…HTh → 0…HIGHOP, HTh…max → HIGHOP…1.
    #[arg(long, value_name = "LTH,HTH,HIGHOP", value_parser = parse_vec3, conflicts_with = "tf", allow_hyphen_values = true)]
    pub ramp: Option<[f64; 3]>,

    /// Transfer function from a JSON file (format in the README).
    #[arg(long, value_name = "FILE", allow_hyphen_values = true)]
    pub tf: Option<PathBuf>,

    /// Colour of semi-transparent material with --ramp. [default: 0.85,0.55,0.35]
    #[arg(long, value_name = "R,G,B", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub semi_color: Option<[f64; 3]>,

    /// Colour of opaque material with --ramp. [default: 1,0.97,0.9]
    #[arg(long, value_name = "R,G,B", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub opaque_color: Option<[f64; 3]>,

    /// Orbit azimuth around the volume centre, degrees. [default: 30]
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    pub azimuth: Option<f64>,

    /// Orbit elevation, degrees. [default: 20]
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    pub elevation: Option<f64>,

    /// Zoom, 0.001 to 1000: 1 fits the volume's bounding sphere to 90 % of the image height.
    /// [default: 1; 1.5 for the phantom]
    #[arg(long, value_parser = parse_zoom, allow_hyphen_values = true)]
    pub zoom: Option<f64>,

    /// Vertical field of view, degrees (perspective), 0.01 to 170. [default: 30; 60 for the inner view]
    #[arg(long, value_name = "DEG", value_parser = parse_fov, allow_hyphen_values = true)]
    pub fov: Option<f64>,

    /// Parallel (orthographic) projection instead of perspective.
    #[arg(long)]
    pub ortho: bool,

    /// Explicit eye position X,Y,Z in scene (world) coordinates; the eye may be inside the volume.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub eye: Option<[f64; 3]>,

    /// Point looked at, with --eye. [default: the volume centre]
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub target: Option<[f64; 3]>,

    /// Up vector, with --eye. [default: 0,0,1]
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub up: Option<[f64; 3]>,

    /// Near clipping distance along the view direction. [default: 0]
    #[arg(long, value_parser = parse_non_negative, allow_hyphen_values = true)]
    pub near: Option<f64>,

    /// Far clipping distance along the view direction. [default: infinite]
    #[arg(long, value_parser = parse_positive, allow_hyphen_values = true)]
    pub far: Option<f64>,

    /// Rotate the volume about its centre by X,Y,Z degrees (x first, then y, then z).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub rotate: Option<[f64; 3]>,

    /// Scale the volume about its centre, 0.001 to 1000. [default: 1]
    #[arg(long, value_parser = parse_scale, allow_hyphen_values = true)]
    pub scale: Option<f64>,

    /// Translate the volume by X,Y,Z scene units.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub translate: Option<[f64; 3]>,

    /// A light, repeatable: `dir:X,Y,Z` (direction towards it) or `point:X,Y,Z` (position), each
    /// optionally `@R,G,B`. [default: one white directional light towards o(az+30°, el+30°)]
    #[arg(long, value_name = "SPEC", allow_hyphen_values = true)]
    pub light: Vec<String>,

    /// Ambient coefficient ka. [default: 0.3]
    #[arg(long, value_parser = parse_non_negative, allow_hyphen_values = true)]
    pub ambient: Option<f64>,
    /// Diffuse coefficient kd. [default: 0.6]
    #[arg(long, value_parser = parse_non_negative, allow_hyphen_values = true)]
    pub diffuse: Option<f64>,
    /// Specular coefficient ks. [default: 0.3]
    #[arg(long, value_parser = parse_non_negative, allow_hyphen_values = true)]
    pub specular: Option<f64>,
    /// Specular exponent. [default: 20]
    #[arg(long, value_parser = parse_positive, allow_hyphen_values = true)]
    pub shininess: Option<f64>,

    /// Sample distance in voxels (the shortest voxel edge), 0.01 to 64. [default: 0.5]
    #[arg(long, value_parser = parse_step, allow_hyphen_values = true)]
    pub step: Option<f64>,

    /// Distance in voxels for which transfer-function opacities are given, 0.01 to 64. [default: 1]
    #[arg(long, value_parser = parse_step, allow_hyphen_values = true)]
    pub reference_step: Option<f64>,

    /// Early ray termination at this accumulated opacity; 1 disables it. [default: 0.95]
    #[arg(long, value_name = "OPACITY", value_parser = parse_unit, allow_hyphen_values = true)]
    pub early_termination: Option<f64>,

    /// Background colour R,G,B in [0, 1]. [default: 0,0,0]
    #[arg(long, value_name = "R,G,B", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub background: Option<[f64; 3]>,

    /// Gray-scale output.
    #[arg(long)]
    pub gray: bool,

    /// Nearest-neighbour sampling (a fast preview) instead of trilinear.
    #[arg(long)]
    pub nearest: bool,

    /// Rendering method: reference (every sample), old (space leaping + early termination), new
    /// (+ coherence: segment ends only, error-bounded by --edc-bound). [default: new]
    #[arg(long, value_name = "METHOD", allow_hyphen_values = true)]
    pub method: Option<String>,

    /// Deform the volume by moving its B-spline control lattice (SPEC §8), rays bent back into it:
    /// circle:amplitude=A[,phase=P,frequency=F] (the seed's circle wave), sine:axis=x|y|z,amplitude=A[,…],
    /// random:amplitude=A[,seed=S], or points:FILE (control-point displacements in voxels, JSON; the
    /// README gives the format). Amplitudes in voxels, phases in radians.
    #[arg(long, value_name = "MOTION", allow_hyphen_values = true)]
    pub deform: Option<String>,

    /// Subcube edge of the deformation's control lattice, in voxels. [default: 8]
    #[arg(long, value_name = "VOXELS", value_parser = parse_positive, requires = "deform", allow_hyphen_values = true)]
    pub subcube: Option<f64>,

    /// How a deformed ray is cut into straight pieces: adaptive (pieces from half a voxel to half
    /// a subcube, within 0.5 voxel of the curve; adaptive:D for D voxels), or fixed:N, a division
    /// point every N voxels (Fig. 6.14). [default: adaptive]
    #[arg(long, value_name = "adaptive[:D]|fixed:N", requires = "deform", allow_hyphen_values = true)]
    pub division: Option<String>,

    /// The deformed-point cache: the inverse evaluated once on a grid every 2 voxels and
    /// interpolated at the division points (on, the default; off evaluates the lattice at every
    /// one).
    #[arg(long, value_name = "on|off", requires = "deform", allow_hyphen_values = true)]
    pub point_cache: Option<String>,

    /// Shading adjustment: normals follow the deformation (the inverse transpose of its Jacobian,
    /// §6.3 with Barr's rule), or stay as in the undeformed volume (off, the default for now: the
    /// adjusted pieces are marched one sample at a time, several times slower).
    #[arg(long, value_name = "on|off", requires = "deform", allow_hyphen_values = true)]
    pub shading_adjust: Option<String>,

    /// The inverse of the deformation taken at the division points: first-order (eq. 6.6, the
    /// dissertation's) or exact (Newton iteration). [default: first-order]
    #[arg(long, value_name = "INVERSE", requires = "deform", allow_hyphen_values = true)]
    pub inverse: Option<String>,

    /// EDC encoder for --method new: taylor (fast, the default), brute (exhaustive; slow), dir26
    /// (26 directions only; may miss thin structures). [default: taylor]
    #[arg(long, value_name = "ENCODER", allow_hyphen_values = true)]
    pub encoder: Option<String>,

    /// EDC error bound: allowed linearisation error of opacity along a coherent segment (eq. 4.1).
    /// [default: 0.015]
    #[arg(long, value_name = "ERR", value_parser = parse_positive, allow_hyphen_values = true)]
    pub edc_bound: Option<f64>,

    /// How coherent segments are composited: loop (sub-samples, the default) or integrate (closed
    /// form, constant time per segment). [default: loop]
    #[arg(long, value_name = "MODE", allow_hyphen_values = true)]
    pub segments: Option<String>,

    /// Ordinary samples the accelerated walk takes, at least, where a code gives an ordinary step,
    /// before it reads the codes again (1 = the dissertation's walk). Exact samples: `old` stays
    /// identical to `reference` for any value, and `new` takes fewer coherent segments the longer
    /// the run. [default: 1 where the step is half the reference step or equal to it, whose rays
    /// are cast in packets; 8 for any other step]
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=4096), allow_hyphen_values = true)]
    pub dense_run: Option<u32>,

    /// The fewest samples (steps) a coherent segment of method `new` spans: 4, the default, is
    /// SPEC §6's d ≥ 2 voxels at the half-voxel step; 2 takes every segment Fig. 4.27 would (fewer
    /// samples, but a segment costs about three samples' evaluation, so short ones lose time).
    /// [default: 4]
    #[arg(long, value_name = "STEPS", value_parser = clap::value_parser!(u32).range(2..=4096), allow_hyphen_values = true)]
    pub shortest_segment: Option<u32>,

    /// Cast every ray that meets the volume's box, also those that meet no cell a non-empty voxel
    /// touches (by default methods `old` and `new` leave those out: their pixels are the
    /// background either way). For comparisons; the image is the same.
    #[arg(long)]
    pub no_occupancy: bool,

    /// Leap through empty space by each cell's distance to material in any direction, as the
    /// dissertation's distance coding does, instead of by how far ahead of the cell space is empty
    /// in the direction the rays go (by default methods `old` and `new` make that, a byte per voxel
    /// for each octant of directions a view uses, once per coding). For comparisons; the image is
    /// the same.
    #[arg(long)]
    pub no_octant_leaps: bool,

    /// Cast the rays of methods `old` and `new` in batches of one ray's samples in the SIMD lanes
    /// instead of in packets of rays, one ray a lane (the default where the lanes take the scene).
    /// For comparisons; the image is the same.
    #[arg(long)]
    pub no_packets: bool,

    /// SIMD lanes for sampling: auto (the widest this CPU has), scalar, avx2 or avx512. Every path
    /// gives the same image bytes; a path the CPU lacks falls back to the next narrower one.
    /// [default: auto]
    #[arg(long, value_name = "PATH", allow_hyphen_values = true)]
    pub simd: Option<String>,

    /// Noise suppression before classification: this many Perona–Malik diffusion steps (0 = off).
    #[arg(long, value_name = "STEPS", default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=1000), allow_hyphen_values = true)]
    pub denoise: u32,

    /// Diffusion edge threshold in physical units: differences above it are kept as edges.
    /// [default: 4 % of the data range]
    #[arg(long, value_name = "K", value_parser = parse_positive, allow_hyphen_values = true)]
    pub denoise_kappa: Option<f64>,

    /// Diffusion step size, above 0 and at most 1/6. [default: 0.14]
    #[arg(long, value_name = "L", value_parser = parse_lambda, allow_hyphen_values = true)]
    pub denoise_lambda: Option<f64>,

    /// Directory of the encoding cache. [default: $VOXRAY_CACHE_DIR, $XDG_CACHE_HOME/voxray or
    /// ~/.cache/voxray]
    #[arg(long, value_name = "DIR", allow_hyphen_values = true)]
    pub cache_dir: Option<std::path::PathBuf>,

    /// Neither read nor write the encoding cache.
    #[arg(long)]
    pub no_cache: bool,

    /// Worker threads. [default: all cores]
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024), allow_hyphen_values = true)]
    pub threads: Option<u16>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parsers_accept_good_and_explain_bad() {
        assert_eq!(parse_vec3("1, -2,3.5"), Ok([1.0, -2.0, 3.5]));
        assert!(parse_vec3("1,2").unwrap_err().contains("three"));
        assert!(parse_vec3("1,nan,2").is_err());
        assert_eq!(parse_size("640x480"), Ok((640, 480)));
        assert_eq!(parse_size("256"), Ok((256, 256)));
        assert!(parse_size("0").is_err());
        assert!(parse_size("9000x10").is_err());
        assert_eq!(parse_bytes("8G"), Ok(8 << 30));
        assert_eq!(parse_bytes("512m"), Ok(512 << 20));
        assert!(parse_bytes("-1").is_err());
        assert!(parse_dims("2,0,3").is_err());
        assert!(parse_unit("1.5").is_err());
    }
}
