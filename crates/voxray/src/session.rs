//! [`Session`]: one volume and what is made from it, rebuilt only where a setting changed.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use glam::DVec3;
use voxray_core::accel::{Coding, Encoder};
use voxray_core::camera::{Camera, Placement};
use voxray_core::deform::Deformation;
use voxray_core::filter::{Diffusion, FilterError};
use voxray_core::raycast::{self, Frame, Method, RenderError, RenderSettings, Scene};
use voxray_core::shade::{Light, Material};
use voxray_core::transfer::{OpacityVolume, TransferError, TransferFunction};
use voxray_core::volume::pipeline_bytes;
use voxray_core::{Volume, phantom};
use voxray_io::common::human_bytes;
use voxray_io::{ReadError, ReadOptions, cache};

/// Why a session could not do what it was asked.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The volume could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The transfer function is not valid.
    #[error(transparent)]
    Transfer(#[from] TransferError),
    /// The noise filter's parameters are not valid, or the data do not fit it.
    #[error("the noise filter: {0}")]
    Filter(#[from] FilterError),
    /// A render setting, the camera or the placement is out of range, or the frame is too much work.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The coherence bound is not a positive finite number.
    #[error("the coherence error bound is {0}; it must be a positive finite number")]
    Bound(f64),
    /// `Encoder::None` asked for as the coherence encoder (it makes none).
    #[error("the coherence encoder must be one of: taylor, brute, dir26 (`none` makes no coherence distances)")]
    NoEncoder,
    /// Classifying, encoding and rendering the volume would need more memory than the budget.
    #[error(
        "classifying, encoding and rendering {voxels} voxels needs about {}, more than the memory budget of {}",
        human_bytes(*.needed), human_bytes(*.budget as u128)
    )]
    TooLarge {
        /// Voxels of the volume.
        voxels: usize,
        /// Bytes the pipeline needs.
        needed: u128,
        /// The budget.
        budget: u64,
    },
    /// The deformation does not fit the session's volume.
    #[error("the deformation's lattice is for {lattice:?} voxels but the volume has {volume:?}")]
    DeformationMismatch {
        /// The lattice's volume dims.
        lattice: [usize; 3],
        /// The session volume's.
        volume: [usize; 3],
    },
    /// The render was cancelled through its [`Cancel`] flag before it finished.
    #[error("the render was cancelled")]
    Cancelled,
}

/// A flag that stops a render: set it (from any thread) when the frame is no longer wanted — a
/// viewer sets it when a newer frame is asked for. Clones share the flag.
#[derive(Clone, Debug, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A flag not set.
    pub fn new() -> Cancel {
        Cancel::default()
    }
    /// Asks every render watching this flag to stop.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::Relaxed);
    }
    /// Whether the flag is set.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// What a [`Session::prepare`] did: the times of the steps it ran (0 for those it did not need).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Preparation {
    /// Noise filtering, ms.
    pub filter_ms: f64,
    /// Classification, ms.
    pub classify_ms: f64,
    /// Building (or reading from the cache) the method's coding, ms.
    pub encode_ms: f64,
    /// Whether the coding came from the cache.
    pub cached: bool,
    /// Why the coding could not be written to the cache, if it could not (the render goes on).
    pub cache_warning: Option<String>,
}

/// One volume and everything made from it: see the [crate docs](crate).
pub struct Session {
    volume: Volume,
    tf: TransferFunction,
    diffusion: Option<Diffusion>,
    encoder: Encoder,
    bound: f64,
    cache_dir: Option<PathBuf>,
    budget: u64,
    placement: Placement,
    lights: Vec<Light>,
    material: Material,
    /// The filtered volume, where a filter is set and has run.
    filtered: Option<Volume>,
    /// The classification of the (filtered) volume by `tf`.
    opacity: Option<OpacityVolume>,
    /// The codings made so far: `Encoder::None`'s for method `old`, `encoder`'s for `new`.
    codings: Vec<Coding>,
    /// The deformation rendered through, where one is set.
    deformation: Option<Deformation>,
}

/// The coherence bound [`Session::new`] starts with (BENCH.md's).
pub const DEFAULT_BOUND: f64 = 0.015;

impl Session {
    /// A session over `volume`, with the semi-transparent preset as its transfer function, the
    /// Taylor encoder at [`DEFAULT_BOUND`], no cache, the default memory budget
    /// ([`voxray_io::common::default_budget`]), the volume unplaced (identity placement), one
    /// white light towards (1, 1, 1) and the default material.
    pub fn new(volume: Volume) -> Session {
        let tf = TransferFunction::preset("semi-transparent").unwrap_or_else(|_| TransferFunction::ramp(0.0, 1.0, 0.1));
        Session {
            volume,
            tf,
            diffusion: None,
            encoder: Encoder::Taylor,
            bound: DEFAULT_BOUND,
            cache_dir: None,
            budget: voxray_io::common::default_budget(),
            placement: Placement::default(),
            lights: vec![Light::Directional { towards: [1.0, 1.0, 1.0], color: [1.0; 3] }],
            material: Material::default(),
            filtered: None,
            opacity: None,
            codings: Vec::new(),
            deformation: None,
        }
    }

    /// A session over the file at `path` (any format [`voxray_io::load`] reads), read with
    /// `opts`, whose budget the session keeps.
    pub fn open(path: &Path, opts: &ReadOptions) -> Result<Session, Error> {
        let (volume, _) = voxray_io::load(path, opts)?;
        let mut s = Session::new(volume);
        s.budget = opts.max_bytes;
        Ok(s)
    }

    /// A session over the built-in Shepp–Logan head of `n`³ voxels with its own transfer function.
    pub fn phantom(n: usize) -> Session {
        let mut s = Session::new(phantom::shepp_logan(n.max(2)));
        s.tf = phantom::default_transfer();
        s
    }

    /// The volume as loaded.
    pub fn volume(&self) -> &Volume {
        &self.volume
    }
    /// The volume that is classified: the filtered one where a filter has run, else the volume.
    pub fn classified_volume(&self) -> &Volume {
        self.filtered.as_ref().unwrap_or(&self.volume)
    }
    /// The transfer function.
    pub fn transfer_function(&self) -> &TransferFunction {
        &self.tf
    }
    /// The classification, once a [`Session::prepare`] made it.
    pub fn opacity(&self) -> Option<&OpacityVolume> {
        self.opacity.as_ref()
    }
    /// The coherence encoder and its bound.
    pub fn encoder(&self) -> (Encoder, f64) {
        (self.encoder, self.bound)
    }
    /// The encoder `method` needs: none for `reference`, distances only for `old`, the session's
    /// coherence encoder for `new`.
    pub fn encoder_for(&self, method: Method) -> Option<Encoder> {
        match method {
            Method::Reference => None,
            Method::Old => Some(Encoder::None),
            Method::New => Some(self.encoder),
        }
    }
    /// The coding `method` walks, once a [`Session::prepare`] made it.
    pub fn coding(&self, method: Method) -> Option<&Coding> {
        let e = self.encoder_for(method)?;
        self.codings.iter().find(|c| c.encoder() == e)
    }
    /// The volume's placement in the scene.
    pub fn placement(&self) -> &Placement {
        &self.placement
    }
    /// The lights.
    pub fn lights(&self) -> &[Light] {
        &self.lights
    }
    /// The memory budget.
    pub fn budget(&self) -> u64 {
        self.budget
    }

    /// Sets the transfer function (checked); the classification and codings are made anew on the
    /// next render.
    pub fn set_transfer_function(&mut self, tf: TransferFunction) -> Result<(), Error> {
        tf.validate()?;
        if tf != self.tf {
            self.tf = tf;
            self.opacity = None;
            self.codings.clear();
        }
        Ok(())
    }

    /// Sets (or, with `None`, removes) the noise filter run before classification (checked).
    pub fn set_diffusion(&mut self, diffusion: Option<Diffusion>) -> Result<(), Error> {
        if let Some(d) = &diffusion {
            d.validate()?;
        }
        if diffusion != self.diffusion {
            self.diffusion = diffusion;
            self.filtered = None;
            self.opacity = None;
            self.codings.clear();
        }
        Ok(())
    }

    /// Sets the coherence encoder and its error bound (method `new`'s coding is made anew).
    pub fn set_encoder(&mut self, encoder: Encoder, bound: f64) -> Result<(), Error> {
        if encoder == Encoder::None {
            return Err(Error::NoEncoder);
        }
        if !(bound.is_finite() && bound > 0.0) {
            return Err(Error::Bound(bound));
        }
        if (encoder, bound) != (self.encoder, self.bound) {
            // Every coding records the bound it was made with (and the cache keys it): all anew.
            self.codings.clear();
            self.encoder = encoder;
            self.bound = bound;
        }
        Ok(())
    }

    /// Uses (or, with `None`, stops using) an encoding cache in `dir`.
    pub fn set_cache_dir(&mut self, dir: Option<PathBuf>) {
        self.cache_dir = dir;
    }

    /// Sets the memory budget the classification and codings must fit.
    pub fn set_budget(&mut self, bytes: u64) {
        self.budget = bytes;
    }

    /// Places the volume in the scene (checked).
    pub fn set_placement(&mut self, placement: Placement) -> Result<(), Error> {
        raycast::validate_placement(&placement)?;
        self.placement = placement;
        Ok(())
    }

    /// Sets the lights.
    pub fn set_lights(&mut self, lights: Vec<Light>) {
        self.lights = lights;
    }

    /// Sets the material.
    pub fn set_material(&mut self, material: Material) {
        self.material = material;
    }

    /// Renders `scene` (one of this session's, [`Session::scene`]) seen by `camera` into a
    /// `width × height` frame, through the session's deformation where one is set: for benchmarks
    /// and comparisons that render a scene many times (no cancel flag, no checks beyond the
    /// scene's).
    pub fn render_scene(&self, scene: &Scene, camera: &Camera, size: (usize, usize)) -> Result<Frame, Error> {
        self.frame(scene, camera, size, &|_, _| {}, &AtomicBool::new(false))?.ok_or(Error::Cancelled)
    }

    /// A frame of `scene`, straight or through the deformation; `None` where `cancel` was set.
    fn frame(
        &self,
        scene: &Scene,
        camera: &Camera,
        (width, height): (usize, usize),
        progress: &(dyn Fn(usize, usize) + Sync),
        cancel: &AtomicBool,
    ) -> Result<Option<Frame>, Error> {
        Ok(match &self.deformation {
            None => raycast::render_cancellable(scene, camera, width, height, progress, cancel),
            Some(d) => {
                let rays = d.rays();
                let path = |k: &raycast::Kernel, r: &voxray_core::camera::Ray, out: &mut Vec<raycast::Piece>| {
                    rays.path(k, r, out)
                };
                raycast::render_paths(scene, camera, (width, height), &path, progress, cancel)?
            }
        })
    }

    /// Renders through `deformation` (its rays bent back into the volume), or undeformed with
    /// `None`. The lattice must be the session volume's.
    pub fn set_deformation(&mut self, deformation: Option<Deformation>) -> Result<(), Error> {
        if let Some(d) = &deformation
            && d.lattice.dims() != self.volume.dims()
        {
            return Err(Error::DeformationMismatch { lattice: d.lattice.dims(), volume: self.volume.dims() });
        }
        self.deformation = deformation;
        Ok(())
    }

    /// The centre of the volume's box in the scene and the radius of the sphere about it that
    /// holds the box: where an orbit camera looks, and how far it stands.
    pub fn bounds(&self) -> (DVec3, f64) {
        raycast::bounds_in_scene(&self.volume.geometry(), &self.placement)
    }

    /// Makes what `method` needs and is not made yet: the filtered volume, the classification
    /// (checked against the memory budget first) and the method's coding, from the cache where
    /// one is set and holds it.
    pub fn prepare(&mut self, method: Method) -> Result<Preparation, Error> {
        let mut report = Preparation::default();
        if self.opacity.is_none() {
            let voxels = self.volume.len();
            let needed = pipeline_bytes(voxels as u128, self.volume.scalar_type());
            if needed > self.budget as u128 {
                return Err(Error::TooLarge { voxels, needed, budget: self.budget });
            }
            if let (Some(d), None) = (&self.diffusion, &self.filtered) {
                let t = Instant::now();
                self.filtered = Some(voxray_core::filter::diffuse(&self.volume, d)?);
                report.filter_ms = ms(t);
            }
            let t = Instant::now();
            self.opacity = Some(voxray_core::transfer::classify(self.classified_volume(), &self.tf));
            report.classify_ms = ms(t);
        }
        if let (Some(encoder), Some(opacity)) = (self.encoder_for(method), &self.opacity)
            && self.coding(method).is_none()
        {
            let t = Instant::now();
            let coding = self.build_coding(opacity, encoder, &mut report);
            report.encode_ms = ms(t);
            self.codings.push(coding);
        }
        Ok(report)
    }

    /// A coding by `encoder` of the classification: read from the cache where it holds an intact
    /// one for this data, transfer function, encoder and bound, else built (and written back).
    fn build_coding(&self, opacity: &OpacityVolume, encoder: Encoder, report: &mut Preparation) -> Coding {
        let bound = self.bound;
        let Some(dir) = &self.cache_dir else {
            return Coding::build(opacity, encoder, bound);
        };
        let volume = self.classified_volume();
        let key = cache::Key::new(volume, &self.tf, encoder, bound);
        let path = cache::path_in(dir, &key);
        if let Ok(c) = cache::load(&path, &key, volume.dims()) {
            report.cached = true;
            return c;
        }
        let c = Coding::build(opacity, encoder, bound);
        if let Err(e) = cache::save(&path, &key, &c) {
            report.cache_warning = Some(format!("cannot write the encoding cache {}: {e}", path.display()));
        }
        c
    }

    /// The prepared scene for `settings` lit by `lights`, for callers that render it themselves
    /// (timing loops, the resampling bound): [`Session::prepare`] for `settings.method()` must have
    /// run since the last change.
    pub fn scene(&self, settings: &RenderSettings, lights: &[Light]) -> Result<Scene<'_>, Error> {
        settings.validate()?;
        let (opacity, coding) = match (&self.opacity, self.encoder_for(settings.method())) {
            (Some(o), None) => (o, None),
            (Some(o), Some(_)) => match self.coding(settings.method()) {
                Some(c) => (o, Some(c)),
                None => return Err(Error::Render(unprepared(settings.method()))),
            },
            (None, _) => return Err(Error::Render(unprepared(settings.method()))),
        };
        Ok(Scene::new(
            opacity,
            coding,
            &self.classified_volume().geometry(),
            &self.placement,
            lights,
            &self.material,
            *settings,
        )?)
    }

    /// Renders a `size` (width, height) frame seen by `camera`: prepares what the method needs,
    /// checks the camera and that the frame is bounded work, and renders, stopping with
    /// [`Error::Cancelled`] (and no frame) once `cancel` is set.
    pub fn render(
        &mut self,
        camera: &Camera,
        settings: &RenderSettings,
        size: (usize, usize),
        cancel: &Cancel,
    ) -> Result<Frame, Error> {
        self.render_with_progress(camera, settings, size, cancel, &|_, _| {})
    }

    /// [`Session::render`], calling `progress(done, total)` as bands of rows finish.
    pub fn render_with_progress(
        &mut self,
        camera: &Camera,
        settings: &RenderSettings,
        (width, height): (usize, usize),
        cancel: &Cancel,
        progress: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<Frame, Error> {
        if width == 0 || height == 0 {
            return Err(Error::Render(RenderError::OutOfRange {
                what: "the image width and height",
                value: width.min(height) as f64,
                lo: 1.0,
                hi: f64::from(u32::MAX),
            }));
        }
        raycast::validate_camera(camera)?;
        self.prepare(settings.method())?;
        let scene = self.scene(settings, &self.lights)?;
        scene.check_work(width, height)?;
        self.frame(&scene, camera, (width, height), progress, &cancel.0)?.ok_or(Error::Cancelled)
    }
}

/// The error of a scene asked for before its method was prepared.
fn unprepared(method: Method) -> RenderError {
    RenderError::Unprepared(method.name())
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
