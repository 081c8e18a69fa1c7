//! The scalar march: a path's pieces one sample at a time, each piece cut into intervals by its
//! walker (the reference every faster path is compared with).

use super::composite::Sample;
use super::{Kernel, RayWalk};
use crate::accel::intervals::Interval;
use crate::camera::Ray;
use crate::raycast::Stats;
use crate::raycast::lanes::RayLine;
use crate::raycast::path::{Accumulator, Piece};

impl<'a> Kernel<'a> {
    /// One sample, counted (the scalar path evaluates exactly what it composites).
    #[inline]
    pub(super) fn sample_counted(&self, line: &RayLine, k: i64, to_scene: &glam::Mat3, stats: &mut Stats) -> Sample {
        let (p, pos) = line.at(k);
        let s = self.sample(p, pos, -line.d_scene, to_scene);
        stats.samples += 1;
        stats.evaluated += 1;
        stats.shaded += (s.alpha > 0.0) as u64;
        s
    }

    /// Casts one ray one sample at a time: the scalar path, without batches (the same samples,
    /// composited in the same order, as [`Kernel::cast_group`]); returns its pixel.
    pub(crate) fn cast_one(&self, ray: &Ray, stats: &mut Stats, leap_codes: Option<&'a [u8]>) -> [f32; 4] {
        match self.begin(ray, stats, leap_codes) {
            Some(w) => self.pixel(&self.walk_from(&w, w.k, Accumulator::EMPTY, &self.gradient_to_scene, stats)),
            None => self.miss(),
        }
    }

    /// The straight ray `ray` as a path of one piece, where it meets the volume: its samples
    /// inside the volume's box and its clipping range, mapping gradients as the scene does.
    pub fn straight(&self, ray: &Ray) -> Option<Piece> {
        let (first, last, line) = self.locate(ray)?;
        Some(Piece { line, first, last, gradient_to_scene: self.gradient_to_scene })
    }

    /// Marches one ray's path, its pieces in order, from `acc` (what the pieces before them
    /// accumulated; [`Accumulator::EMPTY`] at the eye): cuts each piece into intervals
    /// ([`Walker::over`](crate::accel::intervals::Walker::over): the coding's leaps, coherent segments and dense runs, none past the
    /// piece's end), samples, shades (each piece's gradient map) and composites them, and stops
    /// at early termination. The scalar path, one sample at a time; [`Kernel::march_many`] casts
    /// many paths on the kernel's fastest path with the same bytes.
    pub fn march(&self, pieces: &[Piece], mut acc: Accumulator, stats: &mut Stats) -> Accumulator {
        for piece in pieces {
            if self.terminated(&acc) {
                break;
            }
            let walk = self.walk_of((piece.first, piece.last), piece.line, self.piece_codes(piece));
            acc = self.walk_from(&walk, piece.first, acc, &piece.gradient_to_scene, stats);
        }
        acc
    }

    /// [`Kernel::cast_one`] of a ray (or piece) begun, from its sample `k` (before that sample's
    /// fetch, and with no coherent segment's end buffered) with `acc` accumulated; returns what is
    /// accumulated at its end (or at early termination).
    pub(super) fn walk_from(
        &self,
        w: &RayWalk,
        k: i64,
        mut acc: Accumulator,
        to_scene: &glam::Mat3,
        stats: &mut Stats,
    ) -> Accumulator {
        // The far end of the last coherent segment, reused as the next one's start (`sampleBuffered`).
        let mut buffered: Option<(i64, Sample)> = None;
        let sample = |j: i64, stats: &mut Stats| self.sample_counted(&w.line, j, to_scene, stats);
        let every = [(k, Interval::Dense { end: w.k1 + 1 })];
        let mut reference;
        let mut walked;
        let intervals: &mut dyn Iterator<Item = (i64, Interval)> = match &w.walker {
            Some(walker) => {
                walked = walker.over(k, w.k1, |j| w.at(j).0);
                &mut walked
            }
            None => {
                reference = every.into_iter().filter(|_| k <= w.k1);
                &mut reference
            }
        };
        let counted = w.walker.is_some() as u64;
        for (k, interval) in intervals {
            stats.fetches += counted;
            let start = match buffered.take() {
                Some((bk, s)) if bk == k => Some(s),
                _ => None,
            };
            match interval {
                Interval::Empty { .. } => {}
                Interval::Dense { end } => {
                    for j in k..end {
                        let s = match (j == k, start) {
                            (true, Some(s)) => s,
                            _ => sample(j, stats),
                        };
                        stats.composited += 1;
                        if s.alpha > 0.0 && self.composite(&mut acc, s.alpha, &s.shading, s.color) {
                            stats.terminated += 1;
                            return acc;
                        }
                    }
                }
                Interval::Coherent { end } => {
                    let s0 = start.unwrap_or_else(|| sample(k, stats));
                    let s1 = sample(end, stats);
                    stats.segments += 1;
                    stats.composited += (end - k) as u64;
                    if self.composite_segment(&mut acc, &s0, &s1, end - k) {
                        stats.terminated += 1;
                        return acc;
                    }
                    buffered = Some((end, s1));
                }
            }
        }
        acc
    }
}
