//! Rays in lanes: a packet of rays, one in each lane, each round taking one sample of every ray in
//! material, so that compositing runs in the lanes too (the rays' recurrences side by side, where a
//! batch of one ray's samples composites them in turn). Methods `old` and `new`: each lane walks
//! its ray as the scalar walker does (the same codes, leaps, dense runs and coherent segments, in
//! the same `f32` and integer operations), samples as the scalar sampler does and composites as
//! `Kernel::composite` and `Kernel::composite_segment` do, so a lane's pixel is bit-identical to
//! the scalar path's. A segment takes a round for its start (none where the last segment ended
//! there) and one for its end, whose round composites its sub-samples. A lane whose ray is finished
//! (past its last sample, or terminated early) or parked (in a gap of empty cells, for the walker
//! lanes) takes the next ray waiting.

// The lanes' kernels are `unsafe fn`s whose every vector operation is an `unsafe` `Lanes`
// method (it needs the instruction set): their bodies are the unsafe context, and each function
// says what its caller guarantees. An `unsafe` block around each of the operations would say
// nothing more.
#![allow(unsafe_op_in_unsafe_fn)]

use super::batch::{Evaluated, LaneContext, RayLine, WIDE};
use super::ops::Lanes;
use super::segment::mean_or_lit;
use super::shade::{Points, evaluate_points};
use super::walk::{LeapContext, cell_codes, empty_codes, leap_samples};
use super::weights::{corrected, weigh_lanes};
use crate::accel::intervals::FIXED;
use crate::accel::{MAX_DISTANCE, NON_EMPTY};
use crate::raycast::Stats;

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
    /// Whether the lanes composite coherent segments (sub-sample by sub-sample, colour by opacity
    /// `tint` (semi, opaque − semi) or else interpolated between the ends); a ray is handed to the
    /// scalar loop at its first segment otherwise (segments integrated in closed form).
    pub segment_lanes: bool,
    pub tint: Option<([f32; 3], [f32; 3])>,
}

/// A ray waiting for a lane (or parked by one): which it is, the sample it goes on from, and
/// what it has accumulated (colour, transparency).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Entry {
    pub ray: u32,
    pub k: i32,
    pub acc: [f32; 4],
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
    /// What a lane samples at `k`: 0 an ordinary sample (or nothing, walking), 1 a coherent
    /// segment's start (the segment ends at `run_end`), 2 its end (it starts at `seg_start`).
    mode: [i32; PACKET],
    seg_start: [i32; PACKET],
    /// The far end of the last segment, `buf_k` (−1: none): opacity, diffuse, specular and
    /// colour; while a segment is planned from its start, that start's.
    buf_k: [i32; PACKET],
    end: [[f32; PACKET]; 10],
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
            mode: [0; PACKET],
            seg_start: [0; PACKET],
            buf_k: [-1; PACKET],
            end: [[0.0; PACKET]; 10],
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
        self.mode[l] = 0;
        self.buf_k[l] = -1;
    }

    /// Lane `l`'s ray as an entry, from its `k`.
    #[inline]
    fn entry(&self, l: usize) -> Entry {
        Entry { ray: self.ray[l] as u32, k: self.k[l], acc: self.acc(l) }
    }

    /// What lane `l`'s ray accumulated: colour, transparency.
    #[inline]
    fn acc(&self, l: usize) -> [f32; 4] {
        [self.acc[0][l], self.acc[1][l], self.acc[2][l], self.acc[3][l]]
    }
}

/// Casts the rays of `queue` (entries into `rays`) in packets of `L::N` lanes, each one's colour
/// and transparency into `results` (one per ray of `rays`), counting into `stats` as the scalar path
/// counts; parks the rays that reach a gap of empty cells in `parked` (and returns once the queue
/// is taken and enough are parked to walk together, the lanes that are `live` kept in `st`), and
/// hands those at a coherent segment to `handoff` where the lanes do not composite segments.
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
    results: &mut [[f32; 4]],
    stats: &mut Stats,
    (st, live): (&mut PacketLanes, &mut u32),
    out: &mut Evaluated,
) {
    debug_assert!(L::N <= PACKET && results.len() == rays.len());
    let all = if L::N >= 32 { u32::MAX } else { (1u32 << L::N) - 1 };
    let (zero, one) = (L::splat(0.0), L::splat(1.0));
    let (izero, ione) = (L::isplat(0), L::isplat(1));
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
        let mode = L::iload(&st.mode, 0);
        let seg0 = L::and(lanes, L::and_not(L::ilt(izero, mode), L::ilt(ione, mode)));
        let seg1 = L::and(lanes, L::ilt(ione, mode));
        let ordinary = L::and_not(L::and_not(lanes, seg0), seg1);
        let ready = L::and(ordinary, L::ilt(k, run_end));
        let evaluated = L::or(L::or(ready, seg0), seg1);
        let mut finished = 0u32;
        let mut terminated = 0u32;
        if L::bits(evaluated) != 0 {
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
            let points = Points::<L> {
                whole_rows: true,
                active: evaluated,
                index,
                view: [L::neg(ds[0]), L::neg(ds[1]), L::neg(ds[2])],
                scene,
            };
            // SAFETY: the caller's contract.
            unsafe {
                evaluate_points::<L, true>(ctx, &points, out, 0);
                weigh_lanes::<L>(pc.half, out, 0);
            }
            let positive = L::gt(L::load(&out.alpha, 0), zero);
            let shaded_lanes = L::and(evaluated, positive);
            // The first sample of a run right after a segment is that segment's end, buffered:
            // composited, not taken again.
            let buffered = L::and(ready, ieq::<L>(k, L::iload(&st.buf_k, 0)));
            let taken = L::and_not(evaluated, buffered);
            stats.samples += L::bits(taken).count_ones() as u64;
            stats.evaluated += L::bits(evaluated).count_ones() as u64;
            stats.shaded += L::bits(L::and_not(shaded_lanes, buffered)).count_ones() as u64;
            stats.composited += L::bits(ready).count_ones() as u64;
            // `Accumulator::add_shaded` in the lanes of lit samples.
            let lit = L::and(ready, positive);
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
            // A segment's start: kept, and its end is sampled next.
            if L::bits(seg0) != 0 {
                keep_end::<L>(st, seg0, out);
                k = L::iselect(seg0, run_end, k);
            }
            // A segment's end: its sub-samples composited, the end buffered for what follows.
            if L::bits(seg1) != 0 {
                // SAFETY: the instruction set is the caller's.
                let ended =
                    unsafe { composite_segments::<L>(st, pc, seg1, L::isub(k, L::iload(&st.seg_start, 0)), out) };
                stats.segments += L::bits(seg1).count_ones() as u64;
                stats.composited += ended.1;
                terminated |= ended.0;
                finished |= ended.0;
                keep_end::<L>(st, seg1, out);
                L::istore(L::iselect(seg1, k, L::iload(&st.buf_k, 0)), &mut st.buf_k, 0);
            }
            let next = L::iselect(seg0, L::isplat(2), L::iselect(seg1, izero, mode));
            L::istore(next, &mut st.mode, 0);
            stats.terminated += terminated.count_ones() as u64;
        }
        // The codes read above, for the lanes still going: `Walker::interval` at `run_end`.
        let fetch = L::and_not(fetch, L::from_bits(terminated));
        stats.fetches += L::bits(fetch).count_ones() as u64;
        // SAFETY: the instruction set is the caller's.
        let Step { mut k, mut run_end, walking, past, coherent, n } =
            unsafe { interval::<L>(st, fetch, c, p, cell, k, run_end, k1, run, pc.segments_from) };
        finished |= past;
        // Lanes that walked into this round and leapt again are in a gap of empty cells: parked,
        // for the walker lanes to take them across it together.
        let park = L::bits(L::and_not(walking, evaluated)) & !finished;
        let handed = if pc.segment_lanes {
            // A coherent segment from `run_end`: its start sampled next round, or taken from the
            // buffer where the last segment ended there, and its end the round after.
            if L::bits(coherent) != 0 {
                let from_buffer = L::and(coherent, ieq::<L>(run_end, L::iload(&st.buf_k, 0)));
                L::istore(L::iselect(coherent, run_end, L::iload(&st.seg_start, 0)), &mut st.seg_start, 0);
                let end = L::iadd(run_end, n);
                k = L::iselect(from_buffer, end, k);
                run_end = L::iselect(coherent, end, run_end);
                let mode = L::iload(&st.mode, 0);
                let mode = L::iselect(coherent, L::iselect(from_buffer, L::isplat(2), ione), mode);
                L::istore(mode, &mut st.mode, 0);
            }
            0
        } else {
            // The scalar loop takes the rest of the ray (and reads the segment's code again).
            let handed = L::bits(coherent);
            stats.fetches -= handed.count_ones() as u64;
            handed
        };
        L::istore(k, &mut st.k, 0);
        L::istore(run_end, &mut st.run_end, 0);
        *live &= !(finished | park | handed);
        let mut left = park;
        while left != 0 {
            let l = left.trailing_zeros() as usize;
            left &= left - 1;
            parked.push(st.entry(l));
        }
        let mut left = handed;
        while left != 0 {
            let l = left.trailing_zeros() as usize;
            left &= left - 1;
            handoff.push(st.entry(l));
        }
        let mut left = finished;
        while left != 0 {
            let l = left.trailing_zeros() as usize;
            left &= left - 1;
            results[st.ray[l]] = st.acc(l);
        }
    }
}

/// `Walker::interval` at `run_end` in the lanes of `fetch`, from the codes `c` of the cells there
/// (at the clamped positions `p`, in cells `cell`): an empty voxel at distance ≥ 1 (codes 1 ..=
/// `MAX_DISTANCE`) is a leap (`Walker::leap`, as `leap_lanes` takes it), which moves the lane on; with
/// `shortest` (method `new`) a coherent segment of at least that many samples, which the caller
/// plans; anything else is a dense run from there.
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
) -> Step<L> {
    let (izero, ione) = (L::isplat(0), L::isplat(1));
    let empty = L::and(fetch, empty_codes::<L>(c));
    let along = [L::load(&st.along[0], 0), L::load(&st.along[1], 0), L::load(&st.along[2], 0)];
    let down = [
        L::ilt(L::iload(&st.down[0], 0), izero),
        L::ilt(L::iload(&st.down[1], 0), izero),
        L::ilt(L::iload(&st.down[2], 0), izero),
    ];
    let j = leap_samples::<L>(c, &p, &cell, &along, &down);
    let leapt = L::iadd(run_end, L::iadd(j, ione));
    // A dense run: `((d − 1)·per_voxel − margin) >> FIXED` more samples where the voxel is
    // non-empty at distance ≥ 1, at least the minimum run, trimmed at the last sample.
    // The distance bits, and whether the voxel is non-empty (c ≥ NON_EMPTY) at distance ≥ 1.
    let dn = L::iand(c, L::isplat(i32::from(MAX_DISTANCE)));
    let long = L::and(L::ilt(L::isplat(i32::from(NON_EMPTY) - 1), c), L::ilt(izero, dn));
    let per_voxel = L::iload(&st.per_voxel, 0);
    let left = L::isub(k1, run_end);
    let (jr, coherent, n) = if shortest > 0 {
        // Method `new`: a coherent segment of `(d·per_voxel) >> FIXED` samples, trimmed at the
        // last one, where it spans at least `shortest`; the minimum run otherwise.
        let n = L::imin(L::sar(L::imul(dn, per_voxel), FIXED), left);
        (run, L::and_not(L::and(fetch, long), L::ilt(n, L::isplat(shortest))), n)
    } else {
        let by_distance = L::sar(L::isub(L::imul(L::isub(dn, ione), per_voxel), L::iload(&st.margin, 0)), FIXED);
        (L::iselect(long, L::imax(by_distance, run), run), L::from_bits(0), izero)
    };
    let jr = L::imax(L::imin(jr, left), izero);
    let runs = L::and_not(L::and_not(fetch, empty), coherent);
    let k = L::iselect(empty, leapt, k);
    let run_end = L::iselect(runs, L::iadd(run_end, L::iadd(jr, ione)), L::iselect(empty, leapt, run_end));
    let past = L::and(empty, L::ilt(k1, k));
    Step { k, run_end, walking: L::and_not(empty, past), past: L::bits(past), coherent, n }
}

/// Where [`interval`] leaves the lanes.
struct Step<L: Lanes> {
    k: L::I,
    run_end: L::I,
    /// The lanes that leapt and are still inside their ray.
    walking: L::M,
    /// Those whose leap took them past their last sample, as bits.
    past: u32,
    /// The lanes at a coherent segment, and its sub-samples.
    coherent: L::M,
    n: L::I,
}

/// `a = b` in every lane.
#[inline(always)]
unsafe fn ieq<L: Lanes>(a: L::I, b: L::I) -> L::M {
    L::and_not(L::and_not(L::from_bits(u32::MAX), L::ilt(a, b)), L::ilt(b, a))
}

/// Keeps the lanes of `m` of `out` (opacity, diffuse, specular, colour) as their segment ends.
#[inline(always)]
unsafe fn keep_end<L: Lanes>(st: &mut PacketLanes, m: L::M, out: &Evaluated) {
    let from: [&[f32; WIDE]; 10] = [
        &out.alpha,
        &out.diffuse[0],
        &out.diffuse[1],
        &out.diffuse[2],
        &out.specular[0],
        &out.specular[1],
        &out.specular[2],
        &out.color[0],
        &out.color[1],
        &out.color[2],
    ];
    for (i, v) in from.iter().enumerate() {
        let kept = L::load(&st.end[i], 0);
        L::store(L::select(m, L::load(*v, 0), kept), &mut st.end[i], 0);
    }
}

/// `Kernel::composite_segment` (sub-sample by sub-sample) in the lanes of `m`: the segment of `n`
/// sub-samples from the kept start (`st.end`) to the end just evaluated (`out`), opacity
/// interpolated linearly, shading the ends' mean where both are lit (else the lit one's), colour
/// by opacity or interpolated; each lit sub-sample composited as `Kernel::composite` does. Returns
/// the lanes terminated (as bits) and the sub-samples composited.
///
/// # Safety
/// Runs with `L`'s instruction set.
#[inline(always)]
unsafe fn composite_segments<L: Lanes>(
    st: &mut PacketLanes,
    pc: &PacketContext,
    m: L::M,
    n: L::I,
    out: &Evaluated,
) -> (u32, u64) {
    let (zero, one) = (L::splat(0.0), L::splat(1.0));
    let (a0, a1) = (L::load(&st.end[0], 0), L::load(&out.alpha, 0));
    let (lit0, lit1) = (L::gt(a0, zero), L::gt(a1, zero));
    let both = L::and(lit0, lit1);
    let only0 = L::and_not(lit0, lit1);
    // Segments with no lit end add nothing.
    let mut going = L::and(m, L::or(lit0, lit1));
    let mut d = [zero; 3];
    let mut sp = [zero; 3];
    let mut c0 = [zero; 3];
    let mut c1 = [zero; 3];
    for c in 0..3 {
        d[c] = mean_or_lit::<L>(both, only0, L::load(&st.end[1 + c], 0), L::load(&out.diffuse[c], 0));
        sp[c] = mean_or_lit::<L>(both, only0, L::load(&st.end[4 + c], 0), L::load(&out.specular[c], 0));
        c0[c] = L::load(&st.end[7 + c], 0);
        c1[c] = L::load(&out.color[c], 0);
    }
    let inv = L::div(one, L::to_float(L::iselect(m, n, L::isplat(1))));
    let rise = L::sub(a1, a0);
    // The longest segment's sub-samples, and all of them (the scalar loop counts a segment's
    // sub-samples whole, terminated or not).
    let (mut most, mut subs) = (0, 0u64);
    let mut ns = [0i32; PACKET];
    L::istore(n, &mut ns, 0);
    let mut left = L::bits(m);
    while left != 0 {
        let l = left.trailing_zeros() as usize;
        left &= left - 1;
        most = most.max(ns[l]);
        subs += ns[l] as u64;
    }
    let mut tr = L::load(&st.acc[3], 0);
    let mut acc = [L::load(&st.acc[0], 0), L::load(&st.acc[1], 0), L::load(&st.acc[2], 0)];
    let mut terminated = 0u32;
    for j in 0..most {
        going = L::and(going, L::ilt(L::isplat(j), n));
        if L::bits(going) == 0 {
            break;
        }
        let f = L::mul(L::splat(j as f32), inv);
        let alpha = L::add(a0, L::mul(rise, f));
        let lit = L::and(going, L::gt(alpha, zero));
        let a = corrected::<L>(pc.half, alpha);
        let w = L::mul(tr, a);
        for c in 0..3 {
            let material = match pc.tint {
                Some((semi, span)) => L::add(L::splat(semi[c]), L::mul(L::splat(span[c]), alpha)),
                // `Vec3::lerp`: `c0·(1 − f) + c1·f`.
                None => L::add(L::mul(c0[c], L::sub(one, f)), L::mul(c1[c], f)),
            };
            let shaded = L::add(L::mul(d[c], material), sp[c]);
            acc[c] = L::select(lit, L::add(acc[c], L::mul(shaded, w)), acc[c]);
        }
        let att = L::mul(tr, L::sub(one, a));
        let att = L::select(L::gt(L::splat(pc.opaque_below), att), zero, att);
        tr = L::select(lit, att, tr);
        let term = L::and_not(lit, L::gt(L::splat(pc.termination), L::sub(one, tr)));
        terminated |= L::bits(term);
        going = L::and_not(going, term);
    }
    for (c, v) in acc.into_iter().chain([tr]).enumerate() {
        L::store(v, &mut st.acc[c], 0);
    }
    (terminated, subs)
}
