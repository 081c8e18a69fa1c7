//! The walker lanes: rays leaping through empty cells side by side, each lane as the scalar walker
//! steps its ray (the same positions, cells, codes and leap lengths in the same `f32` and integer
//! operations), and a ray's codes ahead read at once.
//!
//! Invariant: a lane steps as [`Walker::leap`](crate::accel::intervals::Walker) does, except
//! where the context has corner codes and its brick's is set (the packets' walk), by which it
//! leaps; either way every sample it leaps over lies in an empty cell.

// The lanes' kernels are `unsafe fn`s whose every vector operation is an `unsafe` `Lanes`
// method (it needs the instruction set): their bodies are the unsafe context, and each function
// says what its caller guarantees. An `unsafe` block around each of the operations would say
// nothing more.
#![allow(unsafe_op_in_unsafe_fn)]

use super::batch::{LANES, RayLine};
use super::ops::{Lanes, low_lanes};
use crate::accel::intervals::LEAP_MARGIN;

/// Rays [`super::leap`] walks at once: four vectors of 16 lanes, whose independent chains of code
/// reads overlap (each step of a walk waits for its read).
pub(crate) const WALKERS: usize = 4 * LANES;

/// Rays of a group in lanes for [`super::leap`]: where each one is and how its walker counts.
#[derive(Clone, Debug)]
pub(crate) struct LeapLanes {
    pub k: [i32; WALKERS],
    pub k1: [i32; WALKERS],
    pub o: [[f32; WALKERS]; 3],
    pub d: [[f32; WALKERS]; 3],
    /// Samples per voxel along each axis, and −1 where the ray goes down it (else 0):
    /// [`Walker::leap`](crate::accel::intervals::Walker)'s terms.
    pub along: [[f32; WALKERS]; 3],
    pub down: [[i32; WALKERS]; 3],
    /// The code each lane last read.
    pub code: [i32; WALKERS],
}

impl Default for LeapLanes {
    fn default() -> Self {
        LeapLanes {
            k: [0; WALKERS],
            k1: [0; WALKERS],
            o: [[0.0; WALKERS]; 3],
            d: [[0.0; WALKERS]; 3],
            along: [[0.0; WALKERS]; 3],
            down: [[0; WALKERS]; 3],
            code: [0; WALKERS],
        }
    }
}

impl LeapLanes {
    /// Puts a ray into lane `g`: at sample `k`, its last one `k1`, on `line`, with its walker's
    /// samples per voxel `along` each axis and the axes it goes `down`.
    #[inline]
    pub fn set(&mut self, g: usize, (k, k1): (i32, i32), line: &RayLine, along: [f32; 3], down: [bool; 3]) {
        self.k[g] = k;
        self.k1[g] = k1;
        for a in 0..3 {
            self.o[a][g] = line.o[a];
            self.d[a][g] = line.d[a];
            self.along[a][g] = along[a];
            self.down[a][g] = -(down[a] as i32);
        }
    }
}

/// The coding array as [`super::leap`] reads it.
#[derive(Clone, Copy)]
pub(crate) struct LeapContext<'a> {
    /// Bricked codes, followed by at least 3 bytes of padding.
    pub codes: &'a [u8],
    /// The bricks' corner codes for the octant the rays share ([`crate::accel::octant::corner_codes`],
    /// padded by 3 bytes), by which [`walk_step`] leaps where they are set; empty where the walk
    /// takes the cells' codes only.
    pub corners: &'a [u8],
    pub brick_row: i32,
    pub brick_slice: i32,
    pub max: [f32; 3],
    pub step: f32,
}

/// [`super::leap`] for the `V` vectors of lanes from `at` (`at .. at + L::N`, …), stepped in turn
/// so that their code reads are in flight together.
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx.codes` is padded by 3 bytes.
#[inline(always)]
pub(crate) unsafe fn leap_lanes<L: Lanes, const V: usize>(
    ctx: &LeapContext,
    lanes: &mut LeapLanes,
    at: usize,
    live: u64,
    fetches: &mut u64,
    stop: &mut dyn FnMut(usize, i32, Option<u8>) -> Option<(i32, bool)>,
) {
    let one = L::isplat(1);
    let lane_bits = (1u64 << L::N) - 1;
    let first: [usize; V] = std::array::from_fn(|v| at + v * L::N);
    let o: [[L::F; 3]; V] = std::array::from_fn(|v| std::array::from_fn(|a| L::load(&lanes.o[a], first[v])));
    let d: [[L::F; 3]; V] = std::array::from_fn(|v| std::array::from_fn(|a| L::load(&lanes.d[a], first[v])));
    let end: [L::I; V] = std::array::from_fn(|v| L::iadd(L::iload(&lanes.k1, first[v]), one));
    let along: [[L::F; 3]; V] = std::array::from_fn(|v| std::array::from_fn(|a| L::load(&lanes.along[a], first[v])));
    let down: [[L::M; 3]; V] =
        std::array::from_fn(|v| std::array::from_fn(|a| L::ilt(L::iload(&lanes.down[a], first[v]), L::isplat(0))));
    let mut k: [L::I; V] = std::array::from_fn(|v| L::iload(&lanes.k, first[v]));
    let mut live: [L::M; V] = std::array::from_fn(|v| L::from_bits(((live >> first[v]) & lane_bits) as u32));
    loop {
        let mut code = [L::isplat(0); V];
        let mut stopped = [0u32; V];
        let mut any = false;
        for v in 0..V {
            // Lanes still inside their ray.
            live[v] = L::and(live[v], L::ilt(k[v], end[v]));
            if L::bits(live[v]) == 0 {
                continue;
            }
            any = true;
            // SAFETY: the caller pads the codes.
            let (c, empty, j) = unsafe { walk_step::<L>(ctx, &o[v], &d[v], k[v], live[v], &along[v], &down[v]) };
            // Next k = k + j + 1.
            stopped[v] = L::bits(L::and_not(live[v], empty));
            live[v] = L::and(live[v], empty);
            k[v] = L::iselect(live[v], L::iadd(k[v], L::iadd(j, one)), k[v]);
            // The scalar walker counts a fetch per interval: here the empty ones; the fetch a lane
            // stops at is `stop`'s.
            *fetches += L::bits(live[v]).count_ones() as u64;
            code[v] = c;
        }
        if !any {
            break;
        }
        let mut keep: [u32; V] = std::array::from_fn(|v| L::bits(live[v]));
        let mut ahead_lanes = [0u32; V];
        for v in 0..V {
            if stopped[v] == 0 {
                continue;
            }
            let at = first[v];
            L::istore(k[v], &mut lanes.k, at);
            L::istore(code[v], &mut lanes.code, at);
            let mut left = stopped[v];
            while left != 0 {
                let b = left.trailing_zeros() as usize;
                if let Some((next, ahead)) = stop(at + b, lanes.k[at + b], Some(lanes.code[at + b] as u8)) {
                    lanes.k[at + b] = next;
                    keep[v] |= 1 << b;
                    ahead_lanes[v] |= (ahead as u32) << b;
                }
                left &= left - 1;
            }
        }
        for v in 0..V {
            if stopped[v] == 0 {
                continue;
            }
            let at = first[v];
            let mut left = ahead_lanes[v];
            while left != 0 {
                let b = left.trailing_zeros() as usize;
                match stop(at + b, lanes.k[at + b], None) {
                    Some((next, _)) => lanes.k[at + b] = next,
                    None => keep[v] &= !(1 << b),
                }
                left &= left - 1;
            }
            k[v] = L::iload(&lanes.k, at);
            live[v] = L::from_bits(keep[v]);
        }
    }
    for v in 0..V {
        L::istore(k[v], &mut lanes.k, first[v]);
    }
}

/// One step of the walker lanes `live` at samples `k` of the lines `(o, d)` (with their walkers'
/// `along` and `down`): each lane's code, whether its cell is empty at a distance (codes 1 ..=
/// 127), and how many samples after this one an empty cell's lane leaps over, as
/// [`leap_samples`] counts them. Where `ctx` has corner codes, a lane in a brick whose corner
/// code is set leaps by it, the distance along each axis being the code less the cell's offset
/// from the brick's corner the ray's way ([`crate::accel::octant::corner_codes`]), and reads no
/// cell code (its code is returned as 0; it is empty): the corner codes are 64 times smaller,
/// so a walk far from material reads them from cache where the cells' codes are mostly read from
/// memory.
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx.codes` and `ctx.corners` are padded by 3 bytes.
#[inline(always)]
pub(super) unsafe fn walk_step<L: Lanes>(
    ctx: &LeapContext,
    o: &[L::F; 3],
    d: &[L::F; 3],
    k: L::I,
    live: L::M,
    along: &[L::F; 3],
    down: &[L::M; 3],
) -> (L::I, L::M, L::I) {
    let (izero, three) = (L::isplat(0), L::isplat(3));
    let (index, [p, cell], brick, i) = cell_index::<L>(ctx, o, d, k);
    // The lanes that leap by their brick's corner code, and by how much.
    let (mut far, mut by_corner) = (L::from_bits(0), izero);
    if !ctx.corners.is_empty() {
        // Bricks are 64 bytes, so a brick's number is its offset / 64.
        // SAFETY: clamped cells lie in the bricks; the caller pads the corner codes.
        let corner = unsafe { code_bytes::<L>(ctx.corners, L::sar(brick, 6), live) };
        far = L::and(live, L::ilt(izero, corner));
        if L::bits(far) != 0 {
            let mut dist = [L::splat(0.0); 3];
            for a in 0..3 {
                let w = L::iand(i[a], three);
                dist[a] = L::to_float(L::isub(corner, L::iselect(down[a], L::isub(three, w), w)));
            }
            by_corner = leap_by::<L>(&dist, &p, &cell, along, down);
        }
    }
    // SAFETY: as above; the caller pads the codes.
    let c = unsafe { code_bytes::<L>(ctx.codes, index, L::and_not(live, far)) };
    let empty = L::or(far, empty_codes::<L>(c));
    (c, empty, L::iselect(far, by_corner, leap_samples::<L>(c, &p, &cell, along, down)))
}

/// The code bytes `codes[i]` in the lanes of `m` (0 in the others, which read nothing).
///
/// # Safety
/// Runs with `L`'s instruction set; `i + 4 ≤ codes.len()` in every lane of `m` (codes padded by 3
/// bytes).
#[inline(always)]
unsafe fn code_bytes<L: Lanes>(codes: &[u8], i: L::I, m: L::M) -> L::I {
    // SAFETY: the caller's contract.
    L::iand(unsafe { L::gather_bytes(codes, i, m) }, L::isplat(0xff))
}

/// The lanes whose codes `c` are an empty voxel's distance (1 ..= `MAX_DISTANCE`): those a walk
/// leaps from.
#[inline(always)]
pub(crate) unsafe fn empty_codes<L: Lanes>(c: L::I) -> L::M {
    L::and(L::ilt(L::isplat(0), c), L::ilt(c, L::isplat(i32::from(crate::accel::NON_EMPTY))))
}

/// `Walker::leap` in the lanes: how many samples after the one at the clamped position `p` (in
/// cells `cell`), whose code `c` is an empty distance, lie in empty cells at least: `max(min over
/// the axes of d·along − (f + margin)·along, 0)`, `f` the position's fraction in its cell the way
/// the ray goes (`along`: samples per voxel, `down`: the axes it goes down), in the scalar
/// walker's `f32` operations. Written out: a closure is not inlined into the
/// `#[target_feature]` caller.
#[inline(always)]
pub(super) unsafe fn leap_samples<L: Lanes>(
    c: L::I,
    p: &[L::F; 3],
    cell: &[L::F; 3],
    along: &[L::F; 3],
    down: &[L::M; 3],
) -> L::I {
    let dist = L::to_float(c);
    leap_by::<L>(&[dist; 3], p, cell, along, down)
}

/// [`leap_samples`] with a distance of its own along each axis.
#[inline(always)]
unsafe fn leap_by<L: Lanes>(
    dist: &[L::F; 3],
    p: &[L::F; 3],
    cell: &[L::F; 3],
    along: &[L::F; 3],
    down: &[L::M; 3],
) -> L::I {
    let mut room = *dist;
    for a in 0..3 {
        let f = L::select(down[a], L::sub(L::add(cell[a], L::splat(1.0)), p[a]), L::sub(p[a], cell[a]));
        room[a] = L::sub(L::mul(dist[a], along[a]), L::mul(L::add(f, L::splat(LEAP_MARGIN)), along[a]));
    }
    L::imax(L::to_int(L::min(L::min(room[0], room[1]), room[2])), L::isplat(0))
}

/// The codes of the cells holding samples `k` of the lines `(o, d)`, in the lanes of `live` (the
/// others read nothing and hold 0): each position as `RayWalk::at` computes it, clamped and
/// truncated as `Walker::code_at` takes it, its byte read from the bricks.
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx.codes` is padded by 3 bytes.
#[inline(always)]
pub(super) unsafe fn cell_codes<L: Lanes>(
    ctx: &LeapContext,
    o: &[L::F; 3],
    d: &[L::F; 3],
    k: L::I,
    live: L::M,
) -> (L::I, [[L::F; 3]; 2]) {
    let (index, clamped, _, _) = cell_index::<L>(ctx, o, d, k);
    // SAFETY: clamped cells index inside the bricks; the caller pads them by 3 bytes.
    (unsafe { code_bytes::<L>(ctx.codes, index, live) }, clamped)
}

/// Where [`cell_index`] finds samples: each one's offset in the bricks, its position clamped and
/// its cell (as floats), its brick's offset, and its cell.
type CellIndex<L> = (<L as Lanes>::I, [[<L as Lanes>::F; 3]; 2], <L as Lanes>::I, [<L as Lanes>::I; 3]);

/// The cells of samples `k` of the lines `(o, d)` as [`cell_codes`] takes them.
#[inline(always)]
unsafe fn cell_index<L: Lanes>(ctx: &LeapContext, o: &[L::F; 3], d: &[L::F; 3], k: L::I) -> CellIndex<L> {
    let three = L::isplat(3);
    let t = L::mul(L::to_float(k), L::splat(ctx.step));
    let mut i = [L::isplat(0); 3];
    let (mut clamped, mut cell) = ([L::splat(0.0); 3], [L::splat(0.0); 3]);
    for a in 0..3 {
        let p = L::add(o[a], L::mul(d[a], t));
        clamped[a] = L::min(L::max(p, L::splat(0.0)), L::splat(ctx.max[a]));
        i[a] = L::to_int(clamped[a]);
        cell[a] = L::to_float(i[a]);
    }
    // `Bricks::index`.
    let bricks = L::iadd(
        L::iadd(L::shl(L::sar(i[0], 2), 6), L::imul(L::sar(i[1], 2), L::isplat(ctx.brick_row))),
        L::imul(L::sar(i[2], 2), L::isplat(ctx.brick_slice)),
    );
    let within = L::ior(L::ior(L::shl(L::iand(i[2], three), 4), L::shl(L::iand(i[1], three), 2)), L::iand(i[0], three));
    (L::iadd(bricks, within), [clamped, cell], bricks, i)
}

/// Samples whose codes [`super::codes_ahead`] reads at once.
pub(crate) const AHEAD: usize = 2 * LANES;

/// [`super::codes_ahead`] in vectors of `L`.
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx.codes` is padded by 3 bytes.
#[inline(always)]
pub(crate) unsafe fn codes_ahead_lanes<L: Lanes>(ctx: &LeapContext, line: &RayLine, k: i32, out: &mut [i32; AHEAD]) {
    const STEPS: [i32; AHEAD] = {
        let mut s = [0; AHEAD];
        let mut j = 0;
        while j < AHEAD {
            s[j] = j as i32;
            j += 1;
        }
        s
    };
    let o = [L::splat(line.o.x), L::splat(line.o.y), L::splat(line.o.z)];
    let d = [L::splat(line.d.x), L::splat(line.d.y), L::splat(line.d.z)];
    let all = L::from_bits(low_lanes(L::N));
    for at in (0..AHEAD).step_by(L::N) {
        let kv = L::iadd(L::isplat(k), L::iload(&STEPS, at));
        // SAFETY: as the caller vouches.
        L::istore(unsafe { cell_codes::<L>(ctx, &o, &d, kv, all) }.0, out, at);
    }
}
