//! Turns command-line options (and a `--scene`) into a loaded volume and a render job.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use glam::DVec3;
use voxray::{Preparation, Session};
use voxray_core::accel::Encoder;
use voxray_core::camera::{Camera, Placement, Projection};
use voxray_core::deform::{self, Deformation, Division, InverseMethod, Lattice, Motion, PointsFile};
use voxray_core::raycast::{
    self, Interpolation, Method, RayCasting, RenderSettings, Renderer, Scene, SegmentMode, Simd,
};
use voxray_core::shade::{Light, Material};
use voxray_core::transfer::{ColorMap, OPAQUE_COLOR, SEMI_COLOR, TransferFunction};
use voxray_core::volume::pipeline_bytes;
use voxray_core::{ScalarType, Volume, phantom};
use voxray_io::common::human_bytes;
use voxray_io::raw::RawSpec;
use voxray_io::{Endian, ReadOptions};

use crate::args::{EndianArg, InputArgs, RenderArgs};
use crate::scenes::{self, BenchScene, View};

/// A volume, the session over it, and where it came from.
pub struct Input {
    /// The session: the volume and what is made from it.
    pub session: Session,
    /// Format name.
    pub format: &'static str,
    /// What to call it in messages.
    pub label: String,
    /// Whether it is the built-in phantom.
    pub is_phantom: bool,
}

/// Everything a subcommand starts from: the `--scene` (if any), the loaded input and the job.
pub fn open(input: &InputArgs, render: &RenderArgs) -> Result<(Option<&'static BenchScene>, Input, Job)> {
    let scene = bench_scene(input)?;
    let mut loaded = load_input(input, scene)?;
    let job = Job::new(render, input, scene, &loaded)?;
    job.configure(&mut loaded.session)?;
    Ok((scene, loaded, job))
}

/// The scene named by `--scene`, if any.
pub fn bench_scene(input: &InputArgs) -> Result<Option<&'static BenchScene>> {
    input.scene.as_deref().map(scenes::find).transpose()
}

fn parse_scalar_type(s: &str) -> Result<ScalarType> {
    use ScalarType::*;
    Ok(match s.to_ascii_lowercase().as_str() {
        "u8" | "uint8" | "uchar" => U8,
        "i8" | "int8" | "char" => I8,
        "u16" | "uint16" | "ushort" => U16,
        "i16" | "int16" | "short" => I16,
        "u32" | "uint32" | "uint" => U32,
        "i32" | "int32" | "int" => I32,
        "u64" | "uint64" => U64,
        "i64" | "int64" => I64,
        "f32" | "float" | "float32" => F32,
        "f64" | "double" | "float64" => F64,
        _ => bail!("unknown --raw-type '{s}'; must be one of: u8, i8, u16, i16, u32, i32, u64, i64, f32, f64"),
    })
}

/// Loads the input (see [`load_raw_input`]) and applies `--resample`. (The readers checked a
/// file's pipeline bytes against the memory budget from its header; the session checks the
/// phantom's and a resampled volume's before it classifies.)
pub fn load_input(args: &InputArgs, scene: Option<&BenchScene>) -> Result<Input> {
    let budget = args.budget();
    let (mut volume, format, mut label, is_phantom) = load_raw_input(args, scene, budget)?;
    if let Some(dims) = args.resample {
        // The resampling works in f64 before converting to the stored type.
        let voxels = dims.iter().map(|&d| d as u128).product::<u128>();
        let bytes = voxels * (8 + volume.scalar_type().size() as u128) + pipeline_bytes(voxels, volume.scalar_type());
        if bytes > budget as u128 {
            bail!(
                "--resample {dims:?} needs {} with the pipeline, more than the memory budget of {} (--max-memory)",
                human_bytes(bytes),
                human_bytes(budget as u128)
            );
        }
        volume = volume.resampled(dims).context("--resample")?;
        label = format!("{label} resampled to {}×{}×{}", dims[0], dims[1], dims[2]);
    }
    let mut session = Session::new(volume);
    session.set_budget(budget);
    Ok(Input { session, format, label, is_phantom })
}

/// Loads the input: a file or DICOM directory, a raw file or series, a scene's file, or the phantom.
/// Returns the volume, its format's name, its label and whether it is the phantom.
fn load_raw_input(
    args: &InputArgs,
    scene: Option<&BenchScene>,
    budget: u64,
) -> Result<(Volume, &'static str, String, bool)> {
    let opts = ReadOptions::with_budget(budget);
    let path: PathBuf = match (&args.input, scene) {
        (Some(p), _) => p.clone(),
        (None, Some(s)) => {
            let p = args.data_dir.join(s.file);
            if !p.exists() {
                bail!(
                    "scene {} needs {} which is not there; point --data-dir at the shared data directory",
                    s.name,
                    p.display()
                );
            }
            p
        }
        (None, None) => {
            let n = args.phantom_size as usize;
            return Ok((phantom::shepp_logan(n), "procedural", format!("Shepp–Logan phantom {n}³"), true));
        }
    };
    let label = path.display().to_string();
    if let Some(dims) = args.raw_dims {
        let spec = RawSpec {
            dims,
            scalar_type: parse_scalar_type(args.raw_type.as_deref().unwrap_or("u8"))?,
            endian: match args.raw_endian {
                EndianArg::Little => Endian::Little,
                EndianArg::Big => Endian::Big,
            },
            header_bytes: args.raw_header,
            spacing: args.raw_spacing.unwrap_or([1.0; 3]),
            origin: [0.0; 3],
        };
        let volume = match &args.raw_series {
            Some(range) => {
                let (a, b) = range
                    .split_once(',')
                    .and_then(|(a, b)| Some((a.trim().parse::<i64>().ok()?, b.trim().parse::<i64>().ok()?)))
                    .with_context(|| format!("--raw-series expects FIRST,LAST like 1,93, got '{range}'"))?;
                let pattern = path.to_str().context("the slice pattern must be valid UTF-8")?;
                voxray_io::raw::read_slice_series(pattern, a, b, &spec, &opts)?
            }
            None => voxray_io::raw::read_raw(&path, &spec, &opts)?,
        };
        return Ok((volume, "raw", label, false));
    }
    if args.raw_type.is_some() || args.raw_series.is_some() || args.raw_spacing.is_some() {
        bail!("--raw-type, --raw-series and --raw-spacing describe raw input and need --raw-dims");
    }
    let (volume, format) = voxray_io::load(&path, &opts).map_err(|e| match e {
        voxray_io::ReadError::UnknownFormat { .. } => {
            anyhow::anyhow!("{e} (for raw voxels: --raw-dims and --raw-type)")
        }
        e => e.into(),
    })?;
    Ok((volume, format.name(), label, false))
}

/// The largest text input read (a transfer function, control-point displacements): 16 MiB (one is
/// a few hundred bytes to a few hundred kilobytes).
const TEXT_FILE_BYTES: u64 = 16 << 20;

/// One view to render: a label, its camera and its lights.
pub struct ViewJob {
    /// Label used in file names and reports (`az030`, `inner`, …).
    pub label: String,
    /// Camera.
    pub camera: Camera,
    /// Lights.
    pub lights: Vec<Light>,
}

/// The EDC bound of BENCH.md.
pub const DEFAULT_EDC_BOUND: f64 = 0.015;

/// Parses a `--method` name.
pub fn parse_method(s: &str) -> Result<Method> {
    Method::parse(s).with_context(|| format!("unknown method '{s}'; must be one of: reference, old, new"))
}

/// Parses an `--encoder` name.
pub fn parse_encoder(s: &str) -> Result<Encoder> {
    match Encoder::parse(s) {
        Some(Encoder::None) | None => bail!("unknown encoder '{s}'; must be one of: taylor, brute, dir26"),
        Some(e) => Ok(e),
    }
}

/// Everything a render needs except the volume.
#[derive(Clone)]
pub struct Job {
    /// Transfer function.
    pub tf: TransferFunction,
    /// Volume placement.
    pub placement: Placement,
    /// Material.
    pub material: Material,
    /// Sampling and compositing settings.
    pub settings: RenderSettings,
    /// Image width and height.
    pub size: (usize, usize),
    /// Which view(s).
    pub view: View,
    /// Explicit lights (empty: BENCH.md's rule per view).
    pub lights: Vec<Light>,
    /// EDC encoder.
    pub encoder: Encoder,
    /// EDC error bound.
    pub edc_bound: f64,
    /// Zoom when `--zoom` is not given: the phantom's head fills little of its cube's bounding sphere.
    default_zoom: f64,
    args: RenderArgs,
}

fn parse_light(spec: &str) -> Result<Light> {
    let (kind, rest) = spec
        .split_once(':')
        .with_context(|| format!("light '{spec}' must look like dir:X,Y,Z or point:X,Y,Z, optionally @R,G,B"))?;
    let (pos, color) = match rest.split_once('@') {
        Some((p, c)) => (p, Some(c)),
        None => (rest, None),
    };
    let v = crate::args::parse_vec3(pos).map_err(|e| anyhow::anyhow!("light '{spec}': {e}"))?;
    let color = match color {
        Some(c) => crate::args::parse_vec3(c).map_err(|e| anyhow::anyhow!("light '{spec}' colour: {e}"))?,
        None => [1.0; 3],
    };
    match kind {
        "dir" | "directional" => {
            if v == [0.0; 3] {
                bail!("light '{spec}': a direction cannot be 0,0,0");
            }
            Ok(Light::Directional { towards: v, color })
        }
        "point" => Ok(Light::Point { position: v, color, reference_distance: 0.0 }),
        _ => bail!("light '{spec}': kind must be one of: dir, point"),
    }
}

impl Job {
    /// Resolves options against the scene and the input.
    pub fn new(args: &RenderArgs, input_args: &InputArgs, scene: Option<&BenchScene>, input: &Input) -> Result<Job> {
        let mut tf = if let Some(file) = &args.tf {
            let text = voxray_io::read_text(file, TEXT_FILE_BYTES, &ReadOptions::with_budget(input_args.budget()))
                .context("cannot read the transfer function (--tf)")?;
            TransferFunction::from_json(&text).with_context(|| format!("in {}", file.display()))?
        } else if let Some([lth, hth, high_op]) = args.ramp {
            let tf = TransferFunction::ramp(lth, hth, high_op);
            tf.validate().context("--ramp")?;
            tf
        } else if let Some(p) = &args.preset {
            TransferFunction::preset(p)?
        } else if let Some(s) = scene {
            TransferFunction::ramp(s.lth, s.hth, s.high_op)
        } else if input.is_phantom {
            phantom::default_transfer()
        } else {
            TransferFunction::preset("semi-transparent")?
        };
        if args.semi_color.is_some() || args.opaque_color.is_some() {
            tf.color = ColorMap::ByOpacity {
                semi: args.semi_color.unwrap_or(SEMI_COLOR),
                opaque: args.opaque_color.unwrap_or(OPAQUE_COLOR),
            };
            tf.validate().context("--semi-color/--opaque-color")?;
        }
        let defaults = RenderSettings::default();
        let settings = RenderSettings {
            step: args.step.unwrap_or(defaults.step),
            reference_step: args.reference_step.unwrap_or(defaults.reference_step),
            early_termination: args.early_termination.unwrap_or(defaults.early_termination),
            background: args.background.unwrap_or(defaults.background),
            gray: args.gray,
            interpolation: if args.nearest { Interpolation::Nearest } else { Interpolation::Trilinear },
            simd: match args.simd.as_deref() {
                None => Simd::Auto,
                Some(s) => Simd::parse(s)
                    .with_context(|| format!("unknown --simd '{s}'; must be one of: auto, scalar, avx2, avx512"))?,
            },
            renderer: Renderer::RayCaster(parse_method(args.method.as_deref().unwrap_or("new"))?),
            ray: RayCasting {
                segments: match args.segments.as_deref().unwrap_or("loop") {
                    "loop" => SegmentMode::Loop,
                    "integrate" => SegmentMode::Integrate,
                    s => bail!("unknown --segments '{s}'; must be one of: loop, integrate"),
                },
                dense_run: args.dense_run.or(defaults.ray.dense_run),
                shortest_segment: args.shortest_segment.unwrap_or(defaults.ray.shortest_segment),
                occupancy: !args.no_occupancy,
                octant_leaps: !args.no_octant_leaps,
                packets: !args.no_packets,
            },
        };
        let encoder = parse_encoder(args.encoder.as_deref().unwrap_or("taylor"))?;
        let material = Material::default();
        let material = Material {
            ambient: args.ambient.unwrap_or(material.ambient),
            diffuse: args.diffuse.unwrap_or(material.diffuse),
            specular: args.specular.unwrap_or(material.specular),
            shininess: args.shininess.unwrap_or(material.shininess),
        };
        let placement = Placement {
            rotate_deg: args.rotate.unwrap_or([0.0; 3]),
            scale: args.scale.unwrap_or(1.0),
            translate: args.translate.unwrap_or([0.0; 3]),
        };
        settings.validate().context("the render settings")?;
        let lights = args.light.iter().map(|s| parse_light(s)).collect::<Result<Vec<_>>>()?;
        if let (Some(n), Some(f)) = (args.near, args.far)
            && n >= f
        {
            bail!("--near {n} must be less than --far {f}");
        }
        Ok(Job {
            tf,
            placement,
            material,
            settings,
            size: args.size.unwrap_or((512, 512)),
            view: input_args.view.unwrap_or(View::Standard),
            lights,
            encoder,
            edc_bound: args.edc_bound.unwrap_or(DEFAULT_EDC_BOUND),
            default_zoom: if input.is_phantom { 1.5 } else { 1.0 },
            args: args.clone(),
        })
    }

    /// Sets the session up as the options say: transfer function, noise filter (its defaults
    /// resolved against the data), encoder and bound, cache, placement and material (the budget
    /// came with the input).
    pub fn configure(&self, session: &mut Session) -> Result<()> {
        session.set_transfer_function(self.tf.clone()).context("the transfer function")?;
        session.set_diffusion(self.diffusion(session.volume())).context("--denoise")?;
        session.set_encoder(self.encoder, self.edc_bound).context("--encoder/--edc-bound")?;
        session.set_cache_dir((!self.args.no_cache).then(|| self.cache_dir()));
        session.set_placement(self.placement).context("the volume's placement (--rotate, --scale, --translate)")?;
        session.set_material(self.material);
        session.set_deformation(self.deformation(session.volume())?).context("--deform")?;
        Ok(())
    }

    /// The deformation `--deform`, `--subcube`, `--division` and `--inverse` ask for, over `volume`.
    fn deformation(&self, volume: &Volume) -> Result<Option<Deformation>> {
        let Some(spec) = self.args.deform.as_deref() else { return Ok(None) };
        let mut lattice = Lattice::new(volume.dims(), self.args.subcube.unwrap_or(deform::lattice::DEFAULT_SUBCUBE))
            .context("--subcube")?;
        let motion = match spec.strip_prefix("points:") {
            Some(file) => {
                let text = voxray_io::read_text(Path::new(file), TEXT_FILE_BYTES, &ReadOptions::default())
                    .with_context(|| format!("--deform points:{file}"))?;
                PointsFile::from_json(&text)
                    .and_then(|p| p.motion_for(&lattice))
                    .with_context(|| format!("--deform points:{file}"))?
            }
            None => Motion::parse(spec).context("--deform")?,
        };
        motion.apply(&mut lattice).context("--deform")?;
        let division = Division::parse(self.args.division.as_deref().unwrap_or("adaptive"))
            .map_err(anyhow::Error::msg)
            .context("--division")?;
        let inverse: InverseMethod =
            self.args.inverse.as_deref().unwrap_or("first-order").parse().context("--inverse")?;
        let cache = match self.args.point_cache.as_deref().unwrap_or("on") {
            "on" => Some(
                deform::PointCache::build(&lattice, inverse, 2.0)
                    .context("--point-cache: the grid would be too large for this volume; use --point-cache off")?,
            ),
            "off" => None,
            s => bail!("unknown --point-cache '{s}'; must be one of: on, off"),
        };
        let shading = match self.args.shading_adjust.as_deref().unwrap_or("off") {
            "on" => true,
            "off" => false,
            s => bail!("unknown --shading-adjust '{s}'; must be one of: on, off"),
        };
        Ok(Some(Deformation { lattice, inverse, division, cache, shading }))
    }

    /// The views of the job, with cameras placed around the volume as it sits in the session's
    /// scene; every camera is checked (the frame's work is checked as it renders).
    pub fn views_of(&self, session: &Session) -> Result<Vec<ViewJob>> {
        let (center, radius) = session.bounds();
        let views = self.views(center, radius);
        for v in &views {
            raycast::validate_camera(&v.camera).with_context(|| format!("the camera of view {}", v.label))?;
        }
        Ok(views)
    }

    /// Prepares what the job's method (or `method`) needs in the session, warning on stderr where
    /// the cache could not be written.
    pub fn prepare(&self, session: &mut Session, method: Method) -> Result<Preparation> {
        let report = session.prepare(method).map_err(budget_hint)?;
        if let Some(w) = &report.cache_warning {
            note!("voxray: warning: {w}");
        }
        Ok(report)
    }

    /// The session's scene for the job's settings with `method`, lit by `lights`, checked for a
    /// `size` frame.
    pub fn scene<'a>(&self, session: &'a Session, method: Method, lights: &[Light]) -> Result<Scene<'a>> {
        let scene =
            session.scene(&RenderSettings { renderer: Renderer::RayCaster(method), ..self.settings }, lights)?;
        scene.check_work(self.size.0, self.size.1).context("this render cannot be done as asked")?;
        Ok(scene)
    }

    fn projection(&self, default_fov: f64) -> Projection {
        if self.args.ortho {
            Projection::Orthographic { height: 1.0 }
        } else {
            Projection::Perspective { fov_y_deg: self.args.fov.unwrap_or(default_fov) }
        }
    }

    /// The views to render, with cameras placed around the volume as the scene sits in `center`
    /// with bounding `radius`.
    pub fn views(&self, center: DVec3, radius: f64) -> Vec<ViewJob> {
        let a = &self.args;
        let lights = |az: f64, el: f64| {
            if self.lights.is_empty() { vec![scenes::bench_light(az, el)] } else { self.lights.clone() }
        };
        let clip = |mut c: Camera| {
            c.near = a.near.unwrap_or(0.0);
            c.far = a.far.unwrap_or(f64::INFINITY);
            c
        };
        let zoom = a.zoom.unwrap_or(self.default_zoom);
        let el = a.elevation.unwrap_or(20.0);
        let orbit = |az: f64, label: String| {
            let mut cam = Camera::orbit(center, radius, az, el, zoom, self.projection(30.0));
            if let Some(up) = a.up {
                cam.up = DVec3::from_array(up);
            }
            ViewJob { label, camera: clip(cam), lights: lights(az, el) }
        };
        if let Some(eye) = a.eye {
            let eye = DVec3::from_array(eye);
            let target = a.target.map(DVec3::from_array).unwrap_or(center);
            let mut projection = self.projection(30.0);
            if let Projection::Orthographic { height } = &mut projection {
                *height = 2.0 * radius / 0.9 / zoom;
            }
            let camera = Camera {
                eye,
                target,
                up: a.up.map(DVec3::from_array).unwrap_or(DVec3::Z),
                projection,
                near: 0.0,
                far: f64::INFINITY,
            };
            let d = (target - eye).normalize_or(DVec3::X);
            let az = d.y.atan2(d.x).to_degrees();
            let el = d.z.clamp(-1.0, 1.0).asin().to_degrees();
            return vec![ViewJob { label: "eye".into(), camera: clip(camera), lights: lights(az + 180.0, -el) }];
        }
        match self.view {
            View::Standard => vec![orbit(a.azimuth.unwrap_or(30.0), "standard".into())],
            View::Orbit => (0..12).map(|i| orbit(i as f64 * 30.0, format!("az{:03}", i * 30))).collect(),
            View::Inner => {
                let mut projection = self.projection(60.0);
                if let Projection::Orthographic { height } = &mut projection {
                    *height = radius / zoom;
                }
                let camera = Camera {
                    eye: center,
                    target: center + DVec3::X,
                    up: a.up.map(DVec3::from_array).unwrap_or(DVec3::Z),
                    projection,
                    near: 0.0,
                    far: f64::INFINITY,
                };
                vec![ViewJob { label: "inner".into(), camera: clip(camera), lights: lights(0.0, 0.0) }]
            }
        }
    }

    /// Worker threads asked for.
    pub fn threads(&self) -> Option<usize> {
        self.args.threads.map(|t| t as usize)
    }
}

impl Job {
    /// The noise filter asked for, if any, with its defaults resolved against the data.
    pub fn diffusion(&self, volume: &Volume) -> Option<voxray_core::filter::Diffusion> {
        (self.args.denoise > 0).then(|| {
            let (lo, hi) = volume.physical_range();
            voxray_core::filter::Diffusion {
                iterations: self.args.denoise,
                kappa: self.args.denoise_kappa.unwrap_or(0.04 * (hi - lo).max(f64::MIN_POSITIVE)),
                lambda: self.args.denoise_lambda.unwrap_or(0.14),
            }
        })
    }

    /// The encoding cache directory.
    pub fn cache_dir(&self) -> PathBuf {
        self.args.cache_dir.clone().unwrap_or_else(voxray_io::cache::default_dir)
    }
}

/// The session's errors, with the options that fix the one the command line can: a volume over
/// the memory budget.
pub fn budget_hint(e: voxray::Error) -> anyhow::Error {
    match e {
        voxray::Error::TooLarge { .. } => anyhow::anyhow!("{e}; raise --max-memory or --resample to fewer voxels"),
        e => e.into(),
    }
}

/// Runs `f` on a pool of `threads` workers (all cores when `None`).
pub fn with_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .context("cannot start worker threads")?;
    Ok(pool.install(f))
}

/// `path` with `-label` inserted before the extension.
pub fn labelled_path(path: &Path, label: &str) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let ext = path.extension().map(|e| e.to_string_lossy().into_owned()).unwrap_or_else(|| "png".into());
    path.with_file_name(format!("{stem}-{label}.{ext}"))
}
