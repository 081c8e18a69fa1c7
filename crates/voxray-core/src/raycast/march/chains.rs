//! Many paths of pieces cast together on the kernel's fastest path, a round per piece index.

use super::batch::GroupScratch;
use super::packets::PacketScratch;
use super::{GROUP, Kernel, RayWalk};
use crate::accel::intervals::Walker;
use crate::raycast::Stats;
use crate::raycast::lanes::Simd;
use crate::raycast::path::{Accumulator, Piece};

/// A thread's scratch for [`Kernel::march_many`]: made once, kept from call to call.
#[derive(Default)]
pub struct MarchScratch {
    group: Box<GroupScratch>,
    packets: PacketScratch,
    /// A round's pieces: their octants and paths.
    round: Vec<(usize, usize)>,
    out: Vec<[f32; 4]>,
}

impl<'a> Kernel<'a> {
    /// [`Kernel::march`] of many paths, `paths[i]` from `accs[i]` into `accs[i]`, on the kernel's
    /// fastest path: a round per piece index, the round's pieces (of the paths not terminated yet)
    /// grouped by the octant of their direction and cast in packets (methods `old` and `new` where
    /// the lanes weigh and colour) or in batches (SIMD lanes), the accumulators passed in and out
    /// of each cast. The same bytes as [`Kernel::march`] on every path. A piece whose gradient map
    /// is not the scene's ([`Kernel::gradient_to_scene`]) is marched by the scalar loop.
    pub fn march_many(
        &self,
        paths: &[&[Piece]],
        accs: &mut [Accumulator],
        stats: &mut Stats,
        scratch: &mut MarchScratch,
    ) -> Result<(), crate::raycast::RenderError> {
        if paths.len() != accs.len() {
            return Err(crate::raycast::RenderError::BadPiece(format!(
                "{} paths but {} accumulators: give each path its own",
                paths.len(),
                accs.len()
            )));
        }
        if self.simd == Simd::Scalar {
            for (path, acc) in paths.iter().zip(accs.iter_mut()) {
                *acc = self.march(path, *acc, stats);
            }
            return Ok(());
        }
        let MarchScratch { group, packets, round, out } = scratch;
        let longest = paths.iter().map(|p| p.len()).max().unwrap_or(0);
        for j in 0..longest {
            round.clear();
            for (c, path) in paths.iter().enumerate() {
                let Some(piece) = path.get(j) else { continue };
                if self.terminated(&accs[c]) {
                    continue;
                }
                if piece.gradient_to_scene != self.gradient_to_scene {
                    accs[c] = self.march(std::slice::from_ref(piece), accs[c], stats);
                    continue;
                }
                round.push((crate::accel::octant::octant_of(piece.line.d.into()), c));
            }
            round.sort_by_key(|&(o, _)| o);
            for same in round.chunk_by(|a, b| a.0 == b.0) {
                let octant = same[0].0;
                let codes = self.octants.map(|c| c.octant_bricked(octant));
                let piece = |i: usize| &paths[same[i].1][j];
                let chunk = if self.packet.is_some() { same.len() } else { GROUP };
                for (at, part) in same.chunks(chunk).enumerate() {
                    let at = at * chunk;
                    out.clear();
                    out.resize(part.len(), [0.0; 4]);
                    if self.packet.is_some() {
                        let start = |i: usize, _: &mut Stats| {
                            let p = piece(at + i);
                            Some((p.first, p.last, p.line, Walker::terms(p.line.d * p.line.step)))
                        };
                        let ends = (|i: usize| accs[part[i].1], |acc: Accumulator| acc.to_array());
                        self.cast_packet_from(part.len(), start, ends, (codes, Some(octant)), stats, packets, out);
                    } else {
                        group.start_band();
                        let start = |i: usize, _: &mut Stats| {
                            let p = piece(at + i);
                            Some(RayWalk { acc: accs[part[i].1], ..self.walk_of((p.first, p.last), p.line, codes) })
                        };
                        self.cast_group_from(part.len(), start, codes, stats, group, out);
                    }
                    for (&(_, c), &acc) in part.iter().zip(out.iter()) {
                        accs[c] = Accumulator::raw(acc);
                    }
                }
            }
        }
        Ok(())
    }
}
