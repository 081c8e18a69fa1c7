//! voxray as a library: the facade the command line, the viewer and the Python module use.
//!
//! A [`Session`] holds one volume and everything made from it — the transfer function and its
//! classification, the optional noise filter, the encoder and the coding arrays the methods
//! need, the encoding cache, the volume's placement, lights and material — and renders frames
//! from it: [`Session::render`] takes a camera, the render settings, an image size and a
//! [`Cancel`] flag, and returns a [`Frame`] or a typed [`Error`]. What a setting changes is rebuilt
//! on the next render, and only that: a new transfer function re-classifies and re-encodes (from
//! the cache where it holds the coding), new lights re-render.
//!
//! ```
//! use voxray::{Cancel, Session};
//! use voxray::core::camera::{Camera, Projection};
//! use voxray::core::raycast::{Method, RenderSettings};
//!
//! let mut session = Session::phantom(32);
//! let (center, radius) = session.bounds();
//! let camera = Camera::orbit(center, radius, 30.0, 20.0, 1.5, Projection::Perspective { fov_y_deg: 30.0 });
//! let settings = RenderSettings::with_method(Method::New);
//! let frame = session.render(&camera, &settings, (64, 64), &Cancel::new()).unwrap();
//! assert_eq!(frame.stats.rays, 64 * 64);
//! ```
//!
//! Invariant: a session's classification and codings always belong to its current volume,
//! transfer function, filter, encoder and bound; nothing the caller passes can panic it — every
//! misconfiguration is an [`Error`] that says what is wrong in the library's terms.

mod session;

pub use session::{Cancel, DEFAULT_BOUND, Error, Preparation, Session};
pub use voxray_core as core;
pub use voxray_core::raycast::Frame;
pub use voxray_io as io;
