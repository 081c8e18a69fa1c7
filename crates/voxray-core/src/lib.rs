//! voxray's computation: volumes, transfer functions, cameras, shading and ray casting.
//!
//! No file or network I/O happens here; `voxray-io` reads volumes and writes images.
//!
//! ```
//! use voxray_core::{camera::{Camera, Placement, Projection}, phantom, raycast, shade::{Light, Material}, transfer};
//! let volume = phantom::shepp_logan(32);
//! let opacity = transfer::classify(&volume, &phantom::default_transfer());
//! let light = Light::Directional { towards: [1.0, 1.0, 1.0], color: [1.0; 3] };
//! let scene = raycast::Scene::new(&opacity, None, &volume.geometry(), &Placement::default(), &[light],
//!     &Material::default(), raycast::RenderSettings::reference()).unwrap();
//! let camera = Camera::orbit(scene.center(), scene.radius(), 30.0, 20.0, 1.0,
//!     Projection::Perspective { fov_y_deg: 30.0 });
//! let frame = raycast::render(&scene, &camera, 64, 64);
//! assert_eq!(frame.stats.rays, 64 * 64);
//! ```

pub mod accel;
pub mod camera;
pub mod deform;
pub mod filter;
pub mod image;
pub mod phantom;
pub mod raycast;
pub mod shade;
pub mod transfer;
pub mod volume;

pub use volume::{ScalarType, Scalars, ValueScaling, Volume};
