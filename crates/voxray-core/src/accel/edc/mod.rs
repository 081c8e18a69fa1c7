//! The EDC encoders (SPEC §5, dissertation §4.4): each returns a coherence distance per voxel
//! (meaningful for non-empty voxels), which [`super::Coding::build`] caps by the distance to the
//! nearest empty voxel.
//!
//! Distances are chessboard lengths in voxels: a segment of coherence distance `d` from a voxel
//! reaches the surface of the cube of half-edge `d` around it, as the brute force's box directions
//! do (Fig. 4.20b).

pub mod brute;
pub mod taylor;

/// Opacity of a quantised voxel in [0, 1].
#[inline]
pub(crate) fn unit(q: u16) -> f32 {
    q as f32 * (1.0 / crate::transfer::OPACITY_ONE)
}
