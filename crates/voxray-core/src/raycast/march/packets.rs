//! Packets: a ray in each SIMD lane, walker lanes taking rays to material and across gaps,
//! each ray starting from its accumulator and ending with it.

use super::Kernel;
use crate::accel::intervals::{Method, WalkTerms};
use crate::camera::Ray;
use crate::raycast::lanes::{
    Entry, Evaluated, LeapContext, LeapLanes, PacketContext, PacketLanes, PacketRay, WALKERS, WalkQueue,
};
use crate::raycast::lanes::{LOCATE, Located};
use crate::raycast::path::{Accumulator, OPAQUE_BELOW};
use crate::raycast::{SegmentMode, Stats, lanes};

/// A thread's scratch for [`Kernel::cast_packet`].
#[derive(Default)]
pub(crate) struct PacketScratch {
    rays: Vec<PacketRay>,
    index: Vec<usize>,
    /// Each ray's colour and transparency.
    results: Vec<[f32; 4]>,
    lanes: Box<PacketLanes>,
    out: Box<Evaluated>,
    walk: Box<LeapLanes>,
    stream: WalkQueue,
    queue: Vec<Entry>,
    parked: Vec<Entry>,
    handoff: Vec<Entry>,
}

impl<'a> Kernel<'a> {
    /// The packets' settings, where this kernel can cast rays in packets ([`lanes::cast_packets`]):
    /// methods `old` and `new` on a lane path that weighs its samples and colours them.
    pub(super) fn packet_context(&self) -> Option<PacketContext> {
        let half = self.weigh?;
        let ctx = self.lanes.as_ref()?;
        (matches!(self.method, Method::Old | Method::New)
            && self.leap.is_some()
            && (ctx.tint.is_some() || ctx.rgb.is_some()))
        .then_some(PacketContext {
            run: self.dense_run as i32,
            termination: self.termination,
            half,
            opaque_below: OPAQUE_BELOW,
            scene: ctx.point_lights,
            segments_from: self.segments_from.map_or(0, |n| n.max(2) as i32),
            segment_lanes: self.segments == SegmentMode::Loop,
            tint: ctx.tint,
        })
    }

    /// Whether this kernel casts the rays of methods `old` and `new` in packets, a ray a SIMD lane
    /// (else in batches of one ray's samples where it has lanes, one sample at a time where not).
    pub fn casts_packets(&self) -> bool {
        self.packet.is_some()
    }

    /// Casts `rays` (a band's groups that leap by `leap_codes`, in order) in packets of rays, one a
    /// lane ([`lanes::cast_packets`]), into `pixels`: the scalar path's pixels and statistics but
    /// for the fetches. A ray whose walk the lanes cannot take (or whose coherent segments are
    /// integrated in closed form, from its first) is cast by [`Kernel::cast_one`]'s loop.
    pub(crate) fn cast_packet(
        &self,
        rays: &[Ray],
        leap_codes: Option<&'a [u8]>,
        stats: &mut Stats,
        scratch: &mut PacketScratch,
        pixels: &mut [[f32; 4]],
    ) {
        // The rays share an octant where they leap by its codes.
        let octant = leap_codes.and(rays.first()).map(|ray| self.octant(ray));
        let mut located = [None; LOCATE];
        let start = |g: usize, stats: &mut Stats| {
            stats.rays += 1;
            #[allow(clippy::manual_is_multiple_of)] // the plain remainder of a constant, as it was
            if g % LOCATE == 0 {
                self.locate_many(&rays[g..(g + LOCATE).min(rays.len())], &mut located);
            }
            let hit = located[g % LOCATE];
            stats.rays_hit += hit.is_some() as u64;
            hit
        };
        let finish = |acc: Accumulator| self.pixel(&acc);
        let ends = (|_| Accumulator::EMPTY, finish);
        self.cast_packet_from(rays.len(), start, ends, (leap_codes, octant), stats, scratch, pixels);
    }

    /// [`Kernel::cast_packet`] of `n` rays or pieces, `start(g, stats)` locating each one (its
    /// samples, line and walker's terms; `None`: it misses), each from the accumulator
    /// `begun(g)`, into `out`: `finish` of what each one accumulated (for a miss, of what it
    /// began with). `leap_codes` are the codes of the octant `octant` that every one's direction
    /// lies in, where they leap by one. Every piece's gradients map to the scene as the scene's do.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn cast_packet_from(
        &self,
        n: usize,
        mut start: impl FnMut(usize, &mut Stats) -> Located,
        (begun, finish): (impl Fn(usize) -> Accumulator, impl Fn(Accumulator) -> [f32; 4]),
        (leap_codes, octant): (Option<&'a [u8]>, Option<usize>),
        stats: &mut Stats,
        scratch: &mut PacketScratch,
        accs: &mut [[f32; 4]],
    ) {
        let (Some(pc), Some(ctx), Some(leap), Some(path)) = (&self.packet, &self.lanes, &self.leap, self.path) else {
            unreachable!("cast_packet without packets");
        };
        // The rays share an octant where they leap by its codes: its corner codes too.
        let corners = match (leap_codes, self.octants, octant) {
            (Some(_), Some(coding), Some(o)) => coding.octant_corners(o),
            _ => &[],
        };
        let leap = LeapContext { codes: leap_codes.unwrap_or(leap.codes), corners, ..*leap };
        let PacketScratch { rays: taken, index, results, lanes: st, out, walk, stream, queue, parked, handoff } =
            scratch;
        let mut walk_k = [0i32; WALKERS];
        taken.clear();
        index.clear();
        // An index loop: an iterator's adapters cost a frame of opaque rays about 1 % in
        // instructions here.
        #[allow(clippy::needless_range_loop)]
        for g in 0..n {
            let Some((k0, k1, line, terms)) = start(g, stats) else {
                accs[g] = finish(begun(g));
                continue;
            };
            let WalkTerms { along, down, per_voxel, margin } = terms;
            // Lane arithmetic is 32-bit (as for the walker lanes of `cast_group`), and so are the
            // dense runs' fixed-point counts; the scalar loop takes any other ray.
            if along.iter().any(|&s| s < 128.0) && k0 >= 0 && k1 < 1 << 30 && per_voxel < (1 << 31) / 128 {
                taken.push(PacketRay {
                    line,
                    k0: k0 as i32,
                    k1: k1 as i32,
                    along,
                    down,
                    per_voxel: per_voxel as i32,
                    margin: margin as i32,
                });
                index.push(g);
            } else {
                let w = self.walk_of((k0, k1), line, leap_codes);
                accs[g] = finish(self.walk_from(&w, k0, begun(g), &self.gradient_to_scene, stats));
            }
        }
        results.clear();
        results.resize(taken.len(), [0.0, 0.0, 0.0, 1.0]);
        // Rays walk empty cells in the walker lanes (AVX-512: a stream, a lane taking the next ray
        // as soon as its own stops; AVX2: chunks of rays, their reads in flight together), and
        // sample in the packets' lanes: each ray first walks to its first
        // material, and a ray a packet parks in a gap walks across it. A ray that walks out of
        // the volume keeps what it accumulated; the others queue for a lane.
        parked.clear();
        handoff.clear();
        parked.extend((0..taken.len()).map(|i| Entry {
            ray: i as u32,
            k: taken[i].k0,
            acc: begun(index[i]).to_array(),
        }));
        let mut live = 0u32;
        loop {
            queue.clear();
            if let Some(avx512) = lanes::streams(path) {
                // The walk as a stream of lanes; its rays queue in the order they were parked, as
                // the chunks' do.
                stream.clear();
                for e in parked.iter() {
                    let r = &taken[e.ray as usize];
                    stream.push((e.k, r.k1), &r.line, r.along, r.down);
                }
                let mut fetches = 0;
                #[cfg(target_arch = "x86_64")]
                lanes::walk_stream(avx512, &leap, stream, &mut fetches);
                #[cfg(not(target_arch = "x86_64"))]
                let _ = avx512;
                stats.fetches += fetches;
                for (e, &k) in parked.iter().zip(&stream.met) {
                    if k == WalkQueue::LEFT {
                        results[e.ray as usize] = e.acc;
                    } else {
                        queue.push(Entry { k, ..*e });
                    }
                }
            } else {
                for chunk in parked.chunks(WALKERS) {
                    let mut on = 0u64;
                    for (g, e) in chunk.iter().enumerate() {
                        let r = &taken[e.ray as usize];
                        walk.set(g, (e.k, r.k1), &r.line, r.along, r.down);
                        on |= 1 << g;
                    }
                    let mut met = 0u64;
                    let mut fetches = 0;
                    let mut stop = |g: usize, k: i32, _: Option<u8>| {
                        walk_k[g] = k;
                        met |= 1 << g;
                        None
                    };
                    lanes::leap(path, &leap, walk, on, &mut fetches, &mut stop);
                    stats.fetches += fetches;
                    for (g, e) in chunk.iter().enumerate() {
                        if met >> g & 1 == 1 {
                            queue.push(Entry { k: walk_k[g], ..*e });
                        } else {
                            results[e.ray as usize] = e.acc;
                        }
                    }
                }
            }
            parked.clear();
            if queue.is_empty() && live == 0 {
                break;
            }
            // SAFETY: the lanes' context is this kernel's (checked by `LaneContext::supports`),
            // the codes are the coding's padded bricks, and the rays were checked above.
            unsafe {
                lanes::cast_packets(
                    path,
                    ctx,
                    &leap,
                    pc,
                    taken,
                    (queue, parked, handoff),
                    results,
                    stats,
                    (st, &mut live),
                    out,
                )
            };
            if parked.is_empty() && live == 0 {
                break;
            }
        }
        for (&g, &acc) in index.iter().zip(results.iter()) {
            accs[g] = finish(Accumulator::raw(acc));
        }
        // Rays handed over at a coherent segment go on one sample at a time, from there.
        for e in handoff.iter() {
            let r = &taken[e.ray as usize];
            let w = self.walk_of((r.k0 as i64, r.k1 as i64), r.line, leap_codes);
            let acc = self.walk_from(&w, e.k as i64, Accumulator::raw(e.acc), &self.gradient_to_scene, stats);
            accs[index[e.ray as usize]] = finish(acc);
        }
    }
}
