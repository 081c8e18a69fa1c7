//! Rays in lanes: a packet of rays, one in each lane, each pass taking one sample of every ray in
//! material, so that compositing runs in the lanes too (the rays' recurrences side by side, where a
//! batch of one ray's samples composites them in turn). Method `old`: each lane walks its ray as
//! the scalar walker does (the same codes, leaps and dense runs, in the same `f32` and integer
//! operations), samples as the scalar sampler does and composites as `Kernel::composite` does, so
//! a lane's pixel is bit-identical to the scalar path's; a lane whose ray is finished (past its
//! last sample, or terminated early) takes the next ray of the band.

use super::{
    Evaluated, LaneContext, Lanes, LeapContext, Points, RayLine, WIDE, cell_codes, evaluate_points, weigh_lanes,
};
use crate::accel::intervals::LEAP_MARGIN;

/// Most rays a packet holds: two AVX-512 vectors.
pub(crate) const PACKET: usize = WIDE;

/// One ray as a packet takes it: its line, its samples `k0 ..= k1`, and its walker's terms.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct PacketRay {
    pub line: RayLine,
    pub k0: i32,
    pub k1: i32,
    /// Samples per voxel along each axis, and whether the ray goes down it (`Walker::leap`).
    pub along: [f32; 3],
    pub down: [bool; 3],
    /// Samples per voxel of chessboard length, and the rounding margin, in the walker's fixed
    /// point (`Walker::interval`'s dense runs).
    pub per_voxel: i32,
    pub margin: i32,
}

/// What a packet needs besides the volume and the codes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PacketContext {
    /// The walker's minimum ordinary run.
    pub run: i32,
    /// Accumulated opacity at which a ray stops (above 1: never).
    pub termination: f32,
    /// The opacity correction's exponent is ½ (else 1).
    pub half: bool,
    /// Transparency below which a ray counts as opaque.
    pub opaque_below: f32,
    /// Whether the lights need the samples' scene positions.
    pub scene: bool,
    /// Method `new`: the fewest samples a coherent segment spans (0: method `old`, no segments).
    pub segments_from: i32,
}

/// A finished ray: its accumulated colour and transparency.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Accum {
    pub color: [f32; 3],
    pub transparency: f32,
}

/// A ray waiting for a lane (or parked by one): which it is, the sample it goes on from, and
/// what it has accumulated (colour, transparency).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Entry {
    pub ray: u32,
    pub k: i32,
    pub acc: [f32; 4],
}

/// What a packet counted, as the scalar path counts it.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct PacketCounts {
    pub samples: u64,
    pub shaded: u64,
    pub fetches: u64,
    pub terminated: u64,
}

/// The lanes' rays, one a lane.
#[derive(Clone, Debug)]
pub(crate) struct PacketLanes {
    o: [[f32; PACKET]; 3],
    d: [[f32; PACKET]; 3],
    o_scene: [[f32; PACKET]; 3],
    d_scene: [[f32; PACKET]; 3],
    k: [i32; PACKET],
    k1: [i32; PACKET],
    run_end: [i32; PACKET],
    along: [[f32; PACKET]; 3],
    down: [[i32; PACKET]; 3],
    per_voxel: [i32; PACKET],
    margin: [i32; PACKET],
    /// Colour and transparency.
    acc: [[f32; PACKET]; 4],
    ray: [usize; PACKET],
}

impl Default for PacketLanes {
    fn default() -> Self {
        PacketLanes {
            o: [[0.0; PACKET]; 3],
            d: [[0.0; PACKET]; 3],
            o_scene: [[0.0; PACKET]; 3],
            d_scene: [[0.0; PACKET]; 3],
            k: [0; PACKET],
            k1: [0; PACKET],
            run_end: [0; PACKET],
            along: [[0.0; PACKET]; 3],
            down: [[0; PACKET]; 3],
            per_voxel: [0; PACKET],
            margin: [0; PACKET],
            acc: [[0.0; PACKET]; 4],
            ray: [0; PACKET],
        }
    }
}

impl PacketLanes {
    /// Puts the ray of `e` (`ray`) into lane `l`, at its sample `e.k`, before that sample's fetch.
    #[inline]
    fn set(&mut self, l: usize, e: &Entry, ray: &PacketRay) {
        let line = &ray.line;
        for a in 0..3 {
            self.o[a][l] = line.o[a];
            self.d[a][l] = line.d[a];
            self.o_scene[a][l] = line.o_scene[a];
            self.d_scene[a][l] = line.d_scene[a];
            self.along[a][l] = ray.along[a];
            self.down[a][l] = -(ray.down[a] as i32);
        }
        for c in 0..4 {
            self.acc[c][l] = e.acc[c];
        }
        self.k[l] = e.k;
        self.run_end[l] = e.k;
        self.k1[l] = ray.k1;
        self.per_voxel[l] = ray.per_voxel;
        self.margin[l] = ray.margin;
        self.ray[l] = e.ray as usize;
    }

    /// Lane `l`'s ray as an entry, from its `k`.
    #[inline]
    fn entry(&self, l: usize) -> Entry {
        Entry {
            ray: self.ray[l] as u32,
            k: self.k[l],
            acc: [self.acc[0][l], self.acc[1][l], self.acc[2][l], self.acc[3][l]],
        }
    }

    /// Lane `l`'s ray as finished.
    #[inline]
    fn result(&self, l: usize) -> Accum {
        Accum { color: [self.acc[0][l], self.acc[1][l], self.acc[2][l]], transparency: self.acc[3][l] }
    }
}

/// Casts `rays` in packets of `L::N` lanes into `results` (one per ray, in order).
///
/// # Safety
/// Runs with `L`'s instruction set; `ctx` satisfies [`LaneContext::supports`], `leap.codes` is
/// padded by 3 bytes, every ray's samples lie in `0 .. 2³⁰` and its leaps fit the lanes' 32 bits
/// (as [`super::leap`] requires), and `per_voxel · 127` fits 31 bits.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn cast_lanes<L: Lanes>(
    ctx: &LaneContext,
    leap: &LeapContext,
    pc: &PacketContext,
    rays: &[PacketRay],
    (queue, parked, handoff): (&[Entry], &mut Vec<Entry>, &mut Vec<Entry>),
    results: &mut [Accum],
    counts: &mut PacketCounts,
    (st, live): (&mut PacketLanes, &mut u32),
    out: &mut Evaluated,
) {
    debug_assert!(L::N <= PACKET && results.len() == rays.len());
    let all = if L::N >= 32 { u32::MAX } else { (1u32 << L::N) - 1 };
    let (zero, one) = (L::splat(0.0), L::splat(1.0));
    let ione = L::isplat(1);
    let run = L::isplat(pc.run - 1);
    let mut next = 0usize;
    loop {
        let mut free = all & !*live;
        while free != 0 && next < queue.len() {
            let l = free.trailing_zeros() as usize;
            free &= free - 1;
            let e = &queue[next];
            st.set(l, e, &rays[e.ray as usize]);
            *live |= 1 << l;
            next += 1;
        }
        // The queue taken, the lanes go on until enough rays are parked to walk together.
        if *live == 0 || (next == queue.len() && parked.len() >= super::WALKERS) {
            break;
        }
        let o = [L::load(&st.o[0], 0), L::load(&st.o[1], 0), L::load(&st.o[2], 0)];
        let d = [L::load(&st.d[0], 0), L::load(&st.d[1], 0), L::load(&st.d[2], 0)];
        let k1 = L::iload(&st.k1, 0);
        let mut k = L::iload(&st.k, 0);
        let run_end = L::iload(&st.run_end, 0);
        let lanes = L::from_bits(*live);
        // The next interval starts at `run_end`: lanes walking (`k = run_end`) and lanes at the
        // last sample of their run (`k + 1 = run_end`) read its code now, and take it after this
        // round's samples, so that the read is in flight while the lanes sample (the walk does
        // not depend on compositing). A run that reaches the ray's last sample reads nothing.
        let fetch = L::and_not(L::and(lanes, L::ilt(run_end, L::iadd(k, L::isplat(2)))), L::ilt(k1, run_end));
        // SAFETY: the caller pads the codes.
        let (c, [p, cell]) = unsafe { cell_codes::<L>(leap, &o, &d, run_end, fetch) };
        let ready = L::and(lanes, L::ilt(k, run_end));
        let mut finished = 0u32;
        let mut terminated = 0u32;
        if L::bits(ready) != 0 {
            let t = L::mul(L::to_float(k), L::splat(leap.step));
            let index = [L::add(o[0], L::mul(d[0], t)), L::add(o[1], L::mul(d[1], t)), L::add(o[2], L::mul(d[2], t))];
            let ds = [L::load(&st.d_scene[0], 0), L::load(&st.d_scene[1], 0), L::load(&st.d_scene[2], 0)];
            let scene = if pc.scene {
                let os = [L::load(&st.o_scene[0], 0), L::load(&st.o_scene[1], 0), L::load(&st.o_scene[2], 0)];
                Some([
                    L::add(os[0], L::mul(ds[0], t)),
                    L::add(os[1], L::mul(ds[1], t)),
                    L::add(os[2], L::mul(ds[2], t)),
                ])
            } else {
                None
            };
            let points =
                Points::<L> { active: ready, index, view: [L::neg(ds[0]), L::neg(ds[1]), L::neg(ds[2])], scene };
            // SAFETY: the caller's contract.
            unsafe {
                evaluate_points::<L, true>(ctx, &points, out, 0);
                weigh_lanes::<L>(pc.half, out, 0);
            }
            // `Accumulator::add_shaded` in the lanes of lit samples.
            let lit = L::and(ready, L::gt(L::load(&out.alpha, 0), zero));
            let a = L::load(&out.weight, 0);
            let tr = L::load(&st.acc[3], 0);
            let w = L::mul(tr, a);
            for c in 0..3 {
                let acc = L::load(&st.acc[c], 0);
                let added = L::add(acc, L::mul(L::load(&out.shaded[c], 0), w));
                L::store(L::select(lit, added, acc), &mut st.acc[c], 0);
            }
            let att = L::mul(tr, L::sub(one, a));
            let att = L::select(L::gt(L::splat(pc.opaque_below), att), zero, att);
            let tr = L::select(lit, att, tr);
            L::store(tr, &mut st.acc[3], 0);
            // Early termination: `1 − T ≥ termination`.
            let term = L::and_not(lit, L::gt(L::splat(pc.termination), L::sub(one, tr)));
            k = L::iselect(ready, L::iadd(k, ione), k);
            let past = L::and(ready, L::ilt(k1, k));
            terminated = L::bits(term);
            finished = terminated | L::bits(past);
            counts.samples += L::bits(ready).count_ones() as u64;
            counts.shaded += L::bits(lit).count_ones() as u64;
            counts.terminated += terminated.count_ones() as u64;
        }
        // The codes read above, for the lanes still going: `Walker::interval` at `run_end`.
        let fetch = L::and_not(fetch, L::from_bits(terminated));
        counts.fetches += L::bits(fetch).count_ones() as u64;
        // SAFETY: the instruction set is the caller's.
        let (k, run_end, walking, past, coherent) =
            unsafe { interval::<L>(st, fetch, c, p, cell, k, run_end, k1, run, pc.segments_from) };
        finished |= past;
        // Lanes that walked into this round and leapt again are in a gap of empty cells: parked,
        // for the walker lanes to take them across it together. A coherent segment goes to the
        // scalar loop with the rest of its ray (which reads its code again).
        let park = L::bits(L::and_not(walking, ready)) & !finished;
        counts.fetches -= coherent.count_ones() as u64;
        L::istore(k, &mut st.k, 0);
        L::istore(run_end, &mut st.run_end, 0);
        *live &= !(finished | park | coherent);
        let mut left = park;
        while left != 0 {
            let l = left.trailing_zeros() as usize;
            left &= left - 1;
            parked.push(st.entry(l));
        }
        let mut left = coherent;
        while left != 0 {
            let l = left.trailing_zeros() as usize;
            left &= left - 1;
            handoff.push(st.entry(l));
        }
        let mut left = finished;
        while left != 0 {
            let l = left.trailing_zeros() as usize;
            left &= left - 1;
            results[st.ray[l]] = st.result(l);
        }
    }
}

/// `Walker::interval` at `run_end` in the lanes of `fetch`, from the codes `c` of the cells there
/// (at the clamped positions `p`, in cells `cell`): an empty voxel at distance ≥ 1 (codes 1 ..=
/// 127) is a leap (`Walker::leap`, as `leap_lanes` takes it), which moves the lane on; anything
/// else is a dense run from there. Returns the lanes' `k` and `run_end`, the lanes that leapt and
/// are still inside their ray, and (as bits) those whose leap took them past their last sample.
///
/// # Safety
/// Runs with `L`'s instruction set.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn interval<L: Lanes>(
    st: &PacketLanes,
    fetch: L::M,
    c: L::I,
    p: [L::F; 3],
    cell: [L::F; 3],
    k: L::I,
    run_end: L::I,
    k1: L::I,
    run: L::I,
    shortest: i32,
) -> (L::I, L::I, L::M, u32, u32) {
    let (izero, ione, one) = (L::isplat(0), L::isplat(1), L::splat(1.0));
    let empty = L::and(fetch, L::and(L::ilt(izero, c), L::ilt(c, L::isplat(128))));
    // Written out: closures are not inlined.
    let dist = L::to_float(c);
    let mut room = [dist; 3];
    for a in 0..3 {
        let down = L::ilt(L::iload(&st.down[a], 0), izero);
        let along = L::load(&st.along[a], 0);
        let f = L::select(down, L::sub(L::add(cell[a], one), p[a]), L::sub(p[a], cell[a]));
        room[a] = L::sub(L::mul(dist, along), L::mul(L::add(f, L::splat(LEAP_MARGIN)), along));
    }
    let j = L::imax(L::to_int(L::min(L::min(room[0], room[1]), room[2])), izero);
    let leapt = L::iadd(run_end, L::iadd(j, ione));
    // A dense run: `((d − 1)·per_voxel − margin) >> FIXED` more samples where the voxel is
    // non-empty at distance ≥ 1, at least the minimum run, trimmed at the last sample.
    let dn = L::iand(c, L::isplat(127));
    let long = L::and(L::ilt(L::isplat(127), c), L::ilt(izero, dn));
    let by_distance = L::sar(
        L::isub(L::imul(L::isub(dn, ione), L::iload(&st.per_voxel, 0)), L::iload(&st.margin, 0)),
        crate::accel::intervals::FIXED,
    );
    let left = L::isub(k1, run_end);
    let (jr, coherent) = if shortest > 0 {
        // Method `new`: a coherent segment of `(d·per_voxel) >> FIXED` samples, trimmed at the
        // last one, where it spans at least `shortest`; the minimum run otherwise.
        let n = L::imin(L::sar(L::imul(dn, L::iload(&st.per_voxel, 0)), crate::accel::intervals::FIXED), left);
        (run, L::and_not(L::and(fetch, long), L::ilt(n, L::isplat(shortest))))
    } else {
        (L::iselect(long, L::imax(by_distance, run), run), L::and(fetch, L::gt(one, one)))
    };
    let jr = L::imax(L::imin(jr, left), izero);
    let runs = L::and_not(L::and_not(fetch, empty), coherent);
    let k = L::iselect(empty, leapt, k);
    let run_end = L::iselect(runs, L::iadd(run_end, L::iadd(jr, ione)), L::iselect(empty, leapt, run_end));
    let past = L::and(empty, L::ilt(k1, k));
    (k, run_end, L::and_not(empty, past), L::bits(past), L::bits(coherent))
}
