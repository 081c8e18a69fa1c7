//! Samples in SIMD lanes: up to [`LANES`] samples of one ray (opacity, gradient, Phong shading and
//! colour) computed side by side with AVX2 (8 lanes) or AVX-512 (16 lanes), chosen at run time, so
//! the binary still runs on any x86-64 (scalar path). A batch is evaluated in two vectors at once
//! where it fills them ([`pair::Pair`]: two AVX2 vectors, or with AVX-512 two rays' batches
//! joined), so that the two chains of dependent instructions overlap.
//!
//! Invariant: every lane performs the scalar kernel's IEEE operations in the scalar kernel's order
//! (no fused multiply-add, no approximate reciprocals), so a lane's result is bit-identical to
//! [`super::Kernel`]'s scalar sample, cells at the volume's border included (their gradient takes
//! the six clamped trilinear taps, as the scalar one does).
//!
//! One file per concept: [`dispatch`] picks an instruction set at run time and holds the entry
//! points the kernel calls; [`ops`] is the vector operations' trait, which [`avx2`], [`avx512`]
//! and [`pair`] implement; [`batch`] holds a ray's planned samples and what the lanes compute
//! from them; [`sample`] interpolates the opacity (cells, gathers, trilinear, voxel colour),
//! [`shade`] evaluates points (gradient, Phong, colour), [`weights`] corrects opacities for
//! compositing, and [`segment`] prepares coherent segments' sub-samples; [`walk`] leaps the
//! walker lanes through empty cells, [`stream`] walks rays as a stream, and [`packet`] casts
//! rays in packets, one a lane. [`rays`] sets up a row's camera rays in AVX-512 lanes.

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
mod batch;
mod dispatch;
mod ops;
mod packet;
#[cfg(target_arch = "x86_64")]
mod pair;
mod rays;
mod sample;
mod segment;
mod shade;
mod stream;
mod walk;
mod weights;

pub(crate) use batch::{Batch, Evaluated, HALF, LANES, LaneContext, RayLine, WIDE};
pub use dispatch::Simd;
#[cfg(target_arch = "x86_64")]
pub(crate) use dispatch::walk_stream;
pub(crate) use dispatch::{LanePath, cast_packets, codes_ahead, evaluate, leap, resample, segments, streams, weigh};
pub(crate) use packet::{Entry, PacketContext, PacketLanes, PacketRay};
#[cfg(target_arch = "x86_64")]
pub(crate) use rays::locate_rays;
pub(crate) use rays::{LOCATE, Located};
pub(crate) use segment::SEGMENT;
pub(crate) use stream::WalkQueue;
pub(crate) use walk::{AHEAD, LeapContext, LeapLanes, WALKERS};
