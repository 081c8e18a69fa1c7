//! Rays walked through empty cells as a stream through AVX-512 lanes (two vectors of 16): a lane
//! whose ray meets a live cell, or leaves the volume, takes the next ray waiting at once, so the
//! lanes stay full while rays wait. [`super::leap`] walks chunks of rays, each until the last of
//! them stops, and a chunk's lanes idle as its rays stop (A-semi's keep 6 of 16 lanes a step
//! busy); the walk's chain of reads, not the lanes' work, sets the pace of a step, so idle lanes
//! are steps lost.
//!
//! Rays come in by expand-loads from the queue's fields (written before the walk, so no load
//! waits for a store in flight, which is what lost a walker refilled by scalar stores) and leave
//! by a scatter of the sample each stopped at to its place in the queue. Each lane steps its ray
//! exactly as [`super::leap`]'s lanes do ([`super::walk::walk_step`]: the same positions, cells,
//! codes, corner codes and leap lengths).

// The lanes' kernels are `unsafe fn`s whose every vector operation is an `unsafe` `Lanes`
// method (it needs the instruction set): their bodies are the unsafe context, and each function
// says what its caller guarantees. An `unsafe` block around each of the operations would say
// nothing more.
#![allow(unsafe_op_in_unsafe_fn)]

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

#[cfg(target_arch = "x86_64")]
use super::avx512::Avx512;
use super::batch::RayLine;
#[cfg(target_arch = "x86_64")]
use super::ops::Lanes;
#[cfg(target_arch = "x86_64")]
use super::walk::{LeapContext, walk_step};

/// The rays waiting to walk, field by field, and where each one's walk stopped.
#[derive(Clone, Debug, Default)]
pub(crate) struct WalkQueue {
    o: [Vec<f32>; 3],
    d: [Vec<f32>; 3],
    along: [Vec<f32>; 3],
    /// −1 where the ray goes down the axis, else 0.
    down: [Vec<i32>; 3],
    k: Vec<i32>,
    /// One past each ray's last sample.
    end: Vec<i32>,
    /// The sample at which each ray met a live cell, or [`WalkQueue::LEFT`] where it walked out of
    /// the volume (after [`walk`]).
    pub met: Vec<i32>,
}

impl WalkQueue {
    /// [`WalkQueue::met`] of a ray that walked past its last sample.
    pub const LEFT: i32 = i32::MIN;

    /// Empties the queue.
    pub fn clear(&mut self) {
        for a in 0..3 {
            self.o[a].clear();
            self.d[a].clear();
            self.along[a].clear();
            self.down[a].clear();
        }
        self.k.clear();
        self.end.clear();
        self.met.clear();
    }

    /// Queues a ray at sample `k`, its last one `k1`, on `line`, with its walker's samples per voxel
    /// `along` each axis and the axes it goes `down` (as [`super::LeapLanes::set`] takes them).
    pub fn push(&mut self, (k, k1): (i32, i32), line: &RayLine, along: [f32; 3], down: [bool; 3]) {
        for a in 0..3 {
            self.o[a].push(line.o[a]);
            self.d[a].push(line.d[a]);
            self.along[a].push(along[a]);
            self.down[a].push(-(down[a] as i32));
        }
        self.k.push(k);
        self.end.push(k1.saturating_add(1));
    }

    /// Rays queued.
    pub fn len(&self) -> usize {
        self.k.len()
    }
}

/// Vectors of 16 lanes stepped in turn, so that their reads are in flight together: two, whose
/// state stays in the registers (four, as the chunks have, measured 1–2 % slower: their state
/// spills, and a full stream has reads enough in flight).
#[cfg(target_arch = "x86_64")]
const V: usize = 2;

/// Walks every queued ray through empty cells from its sample, as [`super::leap`] does, and sets
/// [`WalkQueue::met`]. Adds the empty intervals taken to `fetches`.
///
/// # Safety
/// The CPU has AVX-512F; `ctx.codes` is padded by 3 bytes; the queue's rays are inside `ctx`'s
/// volume as [`super::leap`]'s are.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn walk(ctx: &LeapContext, q: &mut WalkQueue, fetches: &mut u64) {
    let n = q.len();
    assert!(n < i32::MAX as usize);
    q.met.clear();
    q.met.resize(n, WalkQueue::LEFT);
    let zero = Avx512::splat(0.0);
    let izero = Avx512::isplat(0);
    let one = Avx512::isplat(1);
    // SAFETY (this block and the function's intrinsics): AVX-512F is enabled here.
    unsafe {
        let iota = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        let mut o = [[zero; 3]; V];
        let mut d = [[zero; 3]; V];
        let mut along = [[zero; 3]; V];
        let mut down = [[0 as __mmask16; 3]; V];
        let mut k = [izero; V];
        let mut end = [izero; V];
        let mut id = [izero; V];
        let mut live = [0 as __mmask16; V];
        let mut next = 0usize;
        loop {
            // Free lanes take the next rays waiting, in order.
            for v in 0..V {
                let free = !live[v];
                if free == 0 || next == n {
                    continue;
                }
                let mut m = free;
                while m.count_ones() as usize > n - next {
                    m &= !(1 << (15 - m.leading_zeros()));
                }
                for a in 0..3 {
                    o[v][a] = _mm512_mask_expandloadu_ps(o[v][a], m, q.o[a].as_ptr().add(next));
                    d[v][a] = _mm512_mask_expandloadu_ps(d[v][a], m, q.d[a].as_ptr().add(next));
                    along[v][a] = _mm512_mask_expandloadu_ps(along[v][a], m, q.along[a].as_ptr().add(next));
                    // The new lanes' axes down (their −1s), the other lanes' as they were.
                    let taken = _mm512_maskz_expandloadu_epi32(m, q.down[a].as_ptr().add(next).cast());
                    down[v][a] = (down[v][a] & !m) | Avx512::ilt(taken, izero);
                }
                k[v] = _mm512_mask_expandloadu_epi32(k[v], m, q.k.as_ptr().add(next).cast());
                end[v] = _mm512_mask_expandloadu_epi32(end[v], m, q.end.as_ptr().add(next).cast());
                id[v] = _mm512_mask_expand_epi32(id[v], m, Avx512::iadd(Avx512::isplat(next as i32), iota));
                live[v] |= m;
                next += m.count_ones() as usize;
            }
            // One step of every lane, as `leap_lanes` takes it.
            let mut any = false;
            for v in 0..V {
                live[v] = Avx512::and(live[v], Avx512::ilt(k[v], end[v]));
                if live[v] == 0 {
                    continue;
                }
                any = true;
                // SAFETY: the caller pads the codes and vouches for the rays.
                let (_, empty, j) = walk_step::<Avx512>(ctx, &o[v], &d[v], k[v], live[v], &along[v], &down[v]);
                let stopped = Avx512::and_not(live[v], empty);
                live[v] = Avx512::and(live[v], empty);
                k[v] = Avx512::iselect(live[v], Avx512::iadd(k[v], Avx512::iadd(j, one)), k[v]);
                *fetches += live[v].count_ones() as u64;
                if stopped != 0 {
                    _mm512_mask_i32scatter_epi32::<4>(q.met.as_mut_ptr().cast(), stopped, id[v], k[v]);
                }
            }
            if !any && next == n {
                break;
            }
        }
    }
}
