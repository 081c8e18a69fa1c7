//! Batches: rays walked side by side, each planning a batch of sample indices ahead of
//! compositing (a dense run is one compositing event), evaluated in SIMD lanes (two rays' half
//! batches share one evaluation where rays terminate at once), then composited in ray order.

use super::composite::Sample;
use super::{GROUP, Kernel, RayWalk};
use crate::accel::empty_at_distance;
use crate::accel::intervals::Interval;
use crate::camera::Ray;
use crate::raycast::lanes::{AHEAD, Batch, Evaluated, HALF, LANES, LanePath, LeapContext, LeapLanes, SEGMENT, WIDE};
use crate::raycast::path::Accumulator;
use crate::raycast::{Stats, lanes};
use glam::Vec3;

/// Where an event's sample is: a lane of this batch met for the first time, a lane already used
/// (the far end of the previous segment), or the sample carried over from the previous batch.
#[derive(Clone, Copy, Debug)]
pub(super) enum Slot {
    Fresh(u8),
    Reused(u8),
    Carried,
}

/// One compositing step of a batch, in ray order.
#[derive(Clone, Copy, Debug)]
pub(super) enum Event {
    /// One dense sample.
    Dense(Slot),
    /// Dense samples in the consecutive fresh lanes `from .. to`.
    Run { from: u8, to: u8 },
    /// A coherent segment of `n` sub-samples from `s0` to lane `s1` that the lanes do not prepare
    /// (from the carried sample, or longer than [`SEGMENT`]).
    Segment { s0: Slot, s1: u8, n: i64 },
    /// Prepared coherent segments from each lane `i` of `from .. to` to lane `i + 1`, one after
    /// the other (each starts at the last one's end), of `Batch::segments[i]` sub-samples;
    /// `fresh`: whether lane `from` is met here for the first time.
    Segments { from: u8, to: u8, fresh: bool },
}

/// The rays of a group whose bits `mask` sets, lowest first.
#[inline(always)]
pub(super) fn rays_of(mut mask: u64) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let g = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            g
        })
    })
}

/// The lanes a batch's lane passes cover: one ray's or two rays' ([`Batch::join`]).
#[inline(always)]
pub(super) fn width(batch: &Batch) -> usize {
    if batch.n > LANES { WIDE } else { LANES }
}

/// The lane of a coherent segment's start whose sub-samples the lanes prepare
/// ([`lanes::segments`]): a segment from a lane of the batch to the next lane, of at most
/// [`SEGMENT`] sub-samples.
#[inline(always)]
pub(super) fn prepared(s0: Slot, s1: u8, n: i64) -> Option<u8> {
    match s0 {
        Slot::Fresh(i) | Slot::Reused(i) if s1 == i + 1 && n <= SEGMENT as i64 => Some(i),
        _ => None,
    }
}

/// Lanes of the first batch of each ray in a band's first group. Later groups of the band take
/// [`HALF`] where most rays of the group before (to the left) finished in their first batch
/// (opaque material: they terminate within a few samples), since two batches of at most `HALF`
/// lanes are evaluated together; [`LANES`] otherwise (semi-transparent material, where a half
/// batch only adds a round).
pub(super) const FIRST_BATCH: usize = LANES;

/// The compositing steps of one batch, in ray order. Every event but a reused or carried start
/// takes a lane of its own: 2·LANES is ample.
pub(super) struct Events {
    pub(super) list: [Event; 2 * LANES],
    pub(super) n: usize,
}

impl Default for Events {
    fn default() -> Self {
        Events { list: [Event::Dense(Slot::Carried); 2 * LANES], n: 0 }
    }
}

impl Events {
    #[inline]
    pub(super) fn push(&mut self, e: Event) {
        self.list[self.n] = e;
        self.n += 1;
    }

    /// The last event pushed.
    #[inline]
    pub(super) fn last_mut(&mut self) -> Option<&mut Event> {
        self.n.checked_sub(1).map(|i| &mut self.list[i])
    }
}

impl RayWalk<'_> {
    /// Sample `k`'s position in index space and in the scene.
    #[inline]
    pub(super) fn at(&self, k: i64) -> (Vec3, Vec3) {
        self.line.at(k)
    }

    /// The code of sample `k`'s cell, from the codes read ahead (the next [`AHEAD`] read where
    /// `k` lies past them). Only for a ray whose walk the lanes take (`k` fits their 32 bits).
    #[inline]
    pub(super) fn code_ahead(&self, ahead: &mut Ahead, path: Option<LanePath>, ctx: &LeapContext) -> u8 {
        let j = self.k.wrapping_sub(ahead.k) as u64;
        if j < AHEAD as u64 {
            return ahead.codes[j as usize] as u8;
        }
        self.read_ahead(ahead, path, ctx);
        ahead.codes[0] as u8
    }

    /// Reads the codes of samples `k .. k + AHEAD` (one at a time where `simd` has no lanes).
    #[inline]
    pub(super) fn read_ahead(&self, ahead: &mut Ahead, path: Option<LanePath>, ctx: &LeapContext) {
        match (path, &self.walker) {
            (Some(path), _) => lanes::codes_ahead(path, ctx, &self.line, self.k as i32, &mut ahead.codes),
            (None, Some(w)) => {
                for (j, c) in ahead.codes.iter_mut().enumerate() {
                    *c = w.code_at(self.at(self.k + j as i64).0) as i32;
                }
            }
            (None, None) => {}
        }
        ahead.k = self.k;
    }

    pub(super) fn start_batch(&mut self, batch: &mut Batch, events: &mut Events) {
        batch.start(self.line);
        events.n = 0;
        self.last_end = self.carried.as_ref().map(|&(bk, _)| (bk, Slot::Carried));
    }

    /// Walks one interval into the batch (`code`: the code at sample `k` where a SIMD walker has
    /// read it already); returns whether there is room and ray left for another.
    #[inline]
    pub(super) fn plan_step(
        &mut self,
        batch: &mut Batch,
        events: &mut Events,
        stats: &mut Stats,
        code: Option<u8>,
    ) -> bool {
        let k = self.k;
        if k > self.k1 || batch.n + 2 > self.cap {
            return false;
        }
        let interval = match &self.walker {
            _ if k < self.run_end => Interval::Dense { end: self.run_end },
            Some(w) => {
                stats.fetches += 1;
                w.interval(code.unwrap_or_else(|| w.code_at(self.at(k).0)), k, self.k1, || self.at(k).0)
            }
            None => Interval::Dense { end: self.k1 + 1 },
        };
        let start = |batch: &mut Batch, last_end: Option<(i64, Slot)>| match last_end {
            Some((bk, Slot::Fresh(i) | Slot::Reused(i))) if bk == k => Slot::Reused(i),
            Some((bk, Slot::Carried)) if bk == k => Slot::Carried,
            _ => Slot::Fresh(batch.push(k) as u8),
        };
        match interval {
            Interval::Empty { end } => {
                self.last_end = None;
                self.k = end;
            }
            Interval::Dense { end } => {
                let first = start(batch, self.last_end);
                // The rest of the run, as far as the batch holds (the walk refetches after).
                let stop = end.min(k + 1 + (self.cap - batch.n) as i64);
                let from = batch.n as u8;
                batch.push_run(k + 1, stop);
                let to = batch.n as u8;
                match first {
                    // A fresh first sample is the lane before the rest: one run.
                    Slot::Fresh(i) => events.push(Event::Run { from: i, to }),
                    _ => {
                        events.push(Event::Dense(first));
                        if to > from {
                            events.push(Event::Run { from, to });
                        }
                    }
                }
                self.last_end = None;
                self.run_end = end;
                self.k = stop;
            }
            Interval::Coherent { end } => {
                let s0 = start(batch, self.last_end);
                let s1 = batch.push(end) as u8;
                // Marked for the lanes, which prepare it where the kernel has them do so; a run of
                // them, each from the last one's end, is one event.
                match prepared(s0, s1, end - k) {
                    Some(i) => {
                        batch.mark_segment(i as usize, (end - k) as i32);
                        match events.last_mut() {
                            Some(Event::Segments { to, .. }) if *to == i => *to = s1,
                            _ => events.push(Event::Segments { from: i, to: s1, fresh: matches!(s0, Slot::Fresh(_)) }),
                        }
                    }
                    None => events.push(Event::Segment { s0, s1, n: end - k }),
                }
                self.last_end = Some((end, Slot::Fresh(s1)));
                self.k = end;
            }
        }
        self.k <= self.k1 && batch.n + 2 <= self.cap
    }
}

/// Per-thread scratch of [`Kernel::cast_group`]: what each ray of a group planned, the group's
/// walker lanes, and one [`Evaluated`] (each batch is composited as soon as it is evaluated, so the
/// rays share it and the group's scratch stays small for the cache). Made once per thread.
pub(crate) struct GroupScratch {
    rays: [Planned; GROUP],
    leap: LeapLanes,
    out: Evaluated,
    /// Lanes of each ray's first batch in the next group.
    first: usize,
}

impl GroupScratch {
    /// Starts a band of rows: its first group's rays take [`FIRST_BATCH`] lanes first (so that a
    /// band's batches, and the statistics that count them, do not depend on the bands a thread did
    /// before).
    pub(crate) fn start_band(&mut self) {
        self.first = FIRST_BATCH;
    }
}

impl Default for GroupScratch {
    fn default() -> Self {
        GroupScratch {
            rays: std::array::from_fn(|_| Planned::default()),
            leap: LeapLanes::default(),
            out: Evaluated::default(),
            first: FIRST_BATCH,
        }
    }
}

/// One ray's planned batch: its sample indices and compositing steps, and the codes it read ahead.
#[derive(Default)]
pub(super) struct Planned {
    pub(super) batch: Batch,
    pub(super) events: Events,
    pub(super) ahead: Ahead,
}

/// The codes of a ray's samples `k .. k + AHEAD` ([`lanes::codes_ahead`]).
pub(super) struct Ahead {
    pub(super) k: i64,
    pub(super) codes: [i32; AHEAD],
}

impl Ahead {
    /// None read.
    const NONE: Ahead = Ahead { k: i64::MIN / 2, codes: [0; AHEAD] };
}

impl Default for Ahead {
    fn default() -> Self {
        Ahead::NONE
    }
}

impl<'a> Kernel<'a> {
    /// Fills `out` with the samples at `batch`'s positions, each seen along its line: in SIMD lanes
    /// where the kernel has them (per-voxel colours too, unless the volume is too large for their
    /// byte offsets), with their compositing weights and the
    /// sub-samples of the short segments the walk marked where the kernel prepares them; all scalar
    /// otherwise.
    pub(super) fn evaluate(&self, batch: &Batch, out: &mut Evaluated) {
        let at = |i: usize| batch.at(i);
        if let (Some(ctx), Some(path)) = (&self.lanes, self.path) {
            lanes::evaluate(path, ctx, batch, out);
            if ctx.tint.is_none() && ctx.rgb.is_none() {
                for i in 0..batch.n {
                    if out.alpha[i] > 0.0 {
                        let c = self.sampler.color(at(i).0, out.alpha[i]);
                        for (ch, o) in out.color.iter_mut().enumerate() {
                            o[i] = c[ch];
                        }
                    }
                }
            }
            if let Some(half) = self.weigh {
                lanes::weigh(path, half, width(batch), out);
            }
            self.prepare_segments(batch, out);
            return;
        }
        debug_assert!(self.weigh.is_none(), "weighing needs the lanes");
        for i in 0..batch.n {
            let (p, pos) = at(i);
            self.sample(p, pos, -batch.line(i).d_scene, &self.gradient_to_scene).put(out, i);
        }
    }

    /// Prepares in the lanes the sub-samples of the short coherent segments the walk marked in
    /// `batch` ([`Batch::mark_segment`]), where the kernel does.
    #[inline]
    pub(super) fn prepare_segments(&self, batch: &Batch, out: &mut Evaluated) {
        if let (Some(tint), Some(half), Some(path), true) = (&self.seg_tint, self.weigh, self.path, batch.longest > 0) {
            lanes::segments(path, half, tint, &batch.segments, width(batch), batch.longest as usize, out);
        }
    }

    /// Composites a coherent segment whose sub-samples the lanes prepared from lane `i` of `out`
    /// (as [`Kernel::composite_segment`] would); returns whether the ray is terminated.
    #[inline(always)]
    pub(super) fn composite_prepared(&self, acc: &mut Accumulator, out: &Evaluated, i: usize, n: i64) -> bool {
        if out.alpha[i] <= 0.0 && out.alpha[i + 1] <= 0.0 {
            return false;
        }
        let mut local = *acc;
        for j in 0..n as usize {
            if out.seg_alpha[j][i] > 0.0 && self.add_weighed(&mut local, &out.seg_weight[j], &out.seg_shaded[j], i) {
                *acc = local;
                return true;
            }
        }
        *acc = local;
        false
    }

    /// Composites the batch `walk` planned, from `out`, whose lanes start at `off` (its events count
    /// from 0); returns whether the ray is finished (terminated early or past its last sample).
    pub(super) fn composite_batch(
        &self,
        walk: &mut RayWalk,
        (events, segments): (&Events, &[i32; WIDE]),
        out: &Evaluated,
        off: usize,
        stats: &mut Stats,
    ) -> bool {
        let carried = walk.carried;
        // A lane met for the first time is a sample taken.
        let count = |slot: Slot, alpha: f32, stats: &mut Stats| {
            if let Slot::Fresh(_) = slot {
                stats.samples += 1;
                stats.shaded += (alpha > 0.0) as u64;
            }
        };
        let take = |slot: Slot, stats: &mut Stats| {
            let s = match slot {
                Slot::Fresh(i) | Slot::Reused(i) => Sample::get(out, i as usize + off),
                Slot::Carried => carried.map(|(_, s)| s).unwrap_or_default(),
            };
            count(slot, s.alpha, stats);
            s
        };
        for &event in &events.list[..events.n] {
            let done = match event {
                Event::Dense(slot) => {
                    stats.composited += 1;
                    match slot {
                        // The lanes weighed the batch's samples: opacity corrected, colour shaded.
                        Slot::Fresh(i) | Slot::Reused(i) if self.weigh.is_some() => {
                            let i = i as usize + off;
                            count(slot, out.alpha[i], stats);
                            out.alpha[i] > 0.0 && self.add_weighed(&mut walk.acc, &out.weight, &out.shaded, i)
                        }
                        _ => {
                            let s = take(slot, stats);
                            s.alpha > 0.0 && self.composite(&mut walk.acc, s.alpha, &s.shading, s.color)
                        }
                    }
                }
                Event::Run { from, to } => {
                    self.composite_run(&mut walk.acc, out, from as usize + off..to as usize + off, stats)
                }
                Event::Segment { s0, s1, n } => {
                    stats.segments += 1;
                    stats.composited += n as u64;
                    let (a, b) = (take(s0, stats), take(Slot::Fresh(s1), stats));
                    self.composite_segment(&mut walk.acc, &a, &b, n)
                }
                Event::Segments { from, to, fresh } => {
                    let mut done = false;
                    for i in from..to {
                        let s0 = if i == from && fresh { Slot::Fresh(i) } else { Slot::Reused(i) };
                        let n = segments[i as usize] as i64;
                        stats.segments += 1;
                        stats.composited += n as u64;
                        done = if self.seg_tint.is_some() {
                            let l = i as usize + off;
                            count(s0, out.alpha[l], stats);
                            count(Slot::Fresh(i + 1), out.alpha[l + 1], stats);
                            self.composite_prepared(&mut walk.acc, out, l, n)
                        } else {
                            let (a, b) = (take(s0, stats), take(Slot::Fresh(i + 1), stats));
                            self.composite_segment(&mut walk.acc, &a, &b, n)
                        };
                        if done {
                            break;
                        }
                    }
                    done
                }
            };
            if done {
                stats.terminated += 1;
                return true;
            }
        }
        walk.carried = match walk.last_end {
            Some((bk, Slot::Fresh(i) | Slot::Reused(i))) => Some((bk, Sample::get(out, i as usize + off))),
            Some((_, Slot::Carried)) => walk.carried,
            None => None,
        };
        walk.k > walk.k1
    }

    /// Composites a ray's evaluated batch (from lane `off` of `out`); a finished ray writes its
    /// pixel and leaves the group. For a ray's first batch, returns whether the ray finished.
    #[inline]
    pub(super) fn finish_batch(
        &self,
        walk: &mut Option<RayWalk<'a>>,
        planned: &Planned,
        out: &Evaluated,
        off: usize,
        stats: &mut Stats,
        pixel: &mut [f32; 4],
    ) -> Option<bool> {
        let w = walk.as_mut()?;
        let first = std::mem::replace(&mut w.fresh, false);
        w.cap = LANES;
        let finished = self.composite_batch(w, (&planned.events, &planned.batch.segments), out, off, stats);
        if finished {
            *pixel = w.acc.to_array();
            *walk = None;
        }
        first.then_some(finished)
    }

    /// Composites the fresh dense samples in `lanes` of `out`, in order; returns whether the ray
    /// is terminated (the samples after the one that terminated it are not taken).
    #[inline(always)]
    pub(super) fn composite_run(
        &self,
        acc: &mut Accumulator,
        out: &Evaluated,
        lanes: std::ops::Range<usize>,
        stats: &mut Stats,
    ) -> bool {
        let (mut lit, mut taken) = (0, lanes.len());
        let mut done = false;
        for i in lanes.clone() {
            let alpha = out.alpha[i];
            if alpha > 0.0 {
                lit += 1;
                done = match self.weigh {
                    Some(_) => self.add_weighed(acc, &out.weight, &out.shaded, i),
                    None => {
                        let s = Sample::get(out, i);
                        self.composite(acc, s.alpha, &s.shading, s.color)
                    }
                };
                if done {
                    taken = i + 1 - lanes.start;
                    break;
                }
            }
        }
        stats.samples += taken as u64;
        stats.composited += taken as u64;
        stats.shaded += lit;
        done
    }

    /// Casts up to [`GROUP`] rays side by side; writes each one's RGB (background composited) and
    /// accumulated opacity to `pixels`.
    ///
    /// Per ray, the walk runs ahead of compositing: it cuts the ray into intervals until a batch of
    /// [`LANES`] samples is full (or [`HALF`], for a first batch where rays terminate at once; two
    /// such halves are evaluated together), the batch is evaluated at once, and its samples are then
    /// composited in ray order. The walk does not depend on compositing, so the samples composited
    /// are exactly those the one-at-a-time loop would take; after early termination, the rest of
    /// the last batch is discarded. Statistics count composited samples only (fetches count the
    /// walk). The rays of a group are walked in lockstep, one interval each in turn, so that their
    /// independent chains of fetches overlap in the processor; each ray's result is its own.
    pub(crate) fn cast_group(
        &self,
        rays: &[Ray],
        stats: &mut Stats,
        group: &mut GroupScratch,
        pixels: &mut [[f32; 4]],
    ) {
        // The group's rays leap by their octant's codes where they share one.
        let leap_codes = self.octant_codes(rays);
        let start = |g: usize, stats: &mut Stats| self.begin(&rays[g], stats, leap_codes);
        self.cast_group_from(rays.len(), start, leap_codes, stats, group, pixels);
        for p in pixels.iter_mut() {
            *p = self.pixel(&Accumulator::raw(*p));
        }
    }

    /// [`Kernel::cast_group`] of `n` rays or pieces, `start(g, stats)` beginning each one's walk
    /// (`None`: it misses) by `leap_codes` (the codes of the octant all share, where they leap by
    /// one), into `accs`: what each one accumulated, `[r, g, b, T]` ([`Accumulator::to_array`];
    /// for a miss, nothing).
    pub(super) fn cast_group_from(
        &self,
        n: usize,
        mut start: impl FnMut(usize, &mut Stats) -> Option<RayWalk<'a>>,
        leap_codes: Option<&'a [u8]>,
        stats: &mut Stats,
        group: &mut GroupScratch,
        pixels: &mut [[f32; 4]],
    ) {
        debug_assert!(n <= GROUP && pixels.len() == n);
        let GroupScratch { rays: scratch, leap, out, first } = group;
        // Rays that finished with their first batch, and rays that went on.
        let mut firsts = [0u32; 2];
        let mut walks: [Option<RayWalk<'a>>; GROUP] = std::array::from_fn(|_| None);
        // The rays whose empty intervals SIMD lanes take (their lanes of `leap` are set here;
        // the others are never live, so what they hold does not matter).
        let mut vector = 0u64;
        let group_leap = self.leap.as_ref().map(|ctx| LeapContext { codes: leap_codes.unwrap_or(ctx.codes), ..*ctx });
        for g in 0..n {
            walks[g] = start(g, stats);
            if let Some(w) = &mut walks[g] {
                w.cap = *first;
                scratch[g].ahead.k = Ahead::NONE.k;
            }
            match &walks[g] {
                None => pixels[g] = Accumulator::EMPTY.to_array(),
                Some(w) => {
                    if let (Some(_), Some(walker)) = (&self.leap, &w.walker) {
                        let (along, down) = walker.leap_terms();
                        // Lane arithmetic is 32-bit: a leap of d < 128 voxels along the axis the
                        // ray moves most along is under 2¹⁴ samples, and k.
                        if along.iter().any(|&s| s < 128.0) && w.k >= 0 && w.k1 < 1 << 30 {
                            leap.set(g, (w.k as i32, w.k1 as i32), &w.line, along, down);
                            vector |= 1u64 << g;
                        }
                    }
                }
            }
        }
        loop {
            // The rays with a batch to plan this round, as bits (rays in order, lowest first).
            let mut planning = 0u64;
            for g in 0..GROUP {
                if let Some(w) = &mut walks[g] {
                    let sc = &mut scratch[g];
                    w.start_batch(&mut sc.batch, &mut sc.events);
                    planning |= 1 << g;
                }
            }
            if planning == 0 {
                break;
            }
            let started = planning;
            // A ray whose last batch filled up inside a dense run finishes the run first (the lanes
            // would read its code afresh).
            for g in rays_of(planning) {
                if let Some(w) = &mut walks[g]
                    && w.k < w.run_end
                {
                    let sc = &mut scratch[g];
                    if !w.plan_step(&mut sc.batch, &mut sc.events, stats, None) {
                        planning &= !(1 << g);
                    }
                }
            }
            // Rays in SIMD lanes walk their whole batch inside `leap`; the others step in turn.
            if let Some(ctx) = &group_leap {
                let live = planning & vector;
                for g in rays_of(live) {
                    if let Some(w) = &walks[g] {
                        leap.k[g] = w.k as i32;
                    }
                }
                let mut fetches = 0;
                let path = self.path;
                // A lane that stops hands its ray's interval to `stop`, which plans it. Where that
                // is a coherent segment (method `new` in material, whose segments are short), the
                // codes of the samples ahead are read at once, for every lane that stopped in this
                // step, and the lanes call `stop` again without a code: it plans on from them,
                // interval after interval, until one is empty and the lanes leap it (reading its
                // code afresh). So the ray does not wait for each segment's code in turn.
                let mut stop = |g: usize, k: i32, code: Option<u8>| {
                    let w = walks[g].as_mut()?;
                    w.k = k as i64;
                    let sc = &mut scratch[g];
                    let Some(code) = code else {
                        let mut more = true;
                        while more {
                            let c = w.code_ahead(&mut sc.ahead, path, ctx);
                            if empty_at_distance(c) {
                                break;
                            }
                            more = w.plan_step(&mut sc.batch, &mut sc.events, stats, Some(c));
                        }
                        return more.then_some((w.k as i32, false));
                    };
                    let more = w.plan_step(&mut sc.batch, &mut sc.events, stats, Some(code));
                    let ahead = more && w.last_end.is_some();
                    if ahead {
                        w.read_ahead(&mut sc.ahead, path, ctx);
                    }
                    more.then_some((w.k as i32, ahead))
                };
                if let (true, Some(path)) = (live != 0, path) {
                    lanes::leap(path, ctx, leap, live, &mut fetches, &mut stop);
                    for g in rays_of(live) {
                        if let Some(w) = &mut walks[g] {
                            // A lane that ran past its ray's end stopped without `stop`.
                            w.k = w.k.max(leap.k[g] as i64);
                        }
                    }
                    planning &= !live;
                }
                stats.fetches += fetches;
            }
            while planning != 0 {
                for g in rays_of(planning) {
                    if let Some(w) = &mut walks[g] {
                        let sc = &mut scratch[g];
                        if !w.plan_step(&mut sc.batch, &mut sc.events, stats, None) {
                            planning &= !(1 << g);
                        }
                    }
                }
            }
            // Evaluate and composite each planned batch. Two of at most `HALF` samples share one
            // evaluation (the first ray's in the lanes below `HALF`, the second's from it on); with
            // AVX-512, two larger ones are joined into one evaluation of two vectors whose
            // instructions interleave.
            let (mut halves, mut wholes): (Option<usize>, Option<usize>) = (None, None);
            for g in rays_of(started) {
                let Some(w) = &walks[g] else { continue };
                let n = scratch[g].batch.n;
                if scratch[g].events.n == 0 {
                    pixels[g] = w.acc.to_array();
                    walks[g] = None;
                    continue;
                }
                stats.evaluated += n as u64;
                let (waiting, off) = match n {
                    ..=HALF => (&mut halves, HALF),
                    _ if self.join => (&mut wholes, LANES),
                    _ => {
                        self.evaluate_and_finish((g, None, 0), &mut walks, scratch, out, stats, pixels, &mut firsts);
                        continue;
                    }
                };
                match waiting.take() {
                    Some(first) => self.evaluate_and_finish(
                        (first, Some(g), off),
                        &mut walks,
                        scratch,
                        out,
                        stats,
                        pixels,
                        &mut firsts,
                    ),
                    None => *waiting = Some(g),
                }
            }
            // The last of each kind: together where there are both (a half fits a whole's second
            // vector).
            let last = match (wholes, halves) {
                (Some(a), Some(b)) => Some((a, Some(b), LANES)),
                (Some(g), None) | (None, Some(g)) => Some((g, None, 0)),
                (None, None) => None,
            };
            if let Some(last) = last {
                self.evaluate_and_finish(last, &mut walks, scratch, out, stats, pixels, &mut firsts);
            }
        }
        let [quick, slow] = firsts;
        if quick + slow > 0 {
            *first = if quick > slow { HALF } else { LANES };
        }
    }

    /// Evaluates the batch of ray `first`, with ray `second`'s put into it from lane `off` where
    /// there is one ([`Batch::pair`] at `HALF`, [`Batch::join`] at `LANES`), and composites each
    /// ray's part; counts first batches by whether they finished their ray.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn evaluate_and_finish(
        &self,
        (first, second, off): (usize, Option<usize>, usize),
        walks: &mut [Option<RayWalk<'a>>; GROUP],
        scratch: &mut [Planned],
        out: &mut Evaluated,
        stats: &mut Stats,
        pixels: &mut [[f32; 4]],
        firsts: &mut [u32; 2],
    ) {
        if let Some(b) = second {
            let (into, from) = if first < b {
                let (lo, hi) = scratch.split_at_mut(b);
                (&mut lo[first].batch, &hi[0].batch)
            } else {
                let (lo, hi) = scratch.split_at_mut(first);
                (&mut hi[0].batch, &lo[b].batch)
            };
            if off == HALF { into.pair(from) } else { into.join(from) }
        }
        self.evaluate(&scratch[first].batch, out);
        for (r, off) in [Some((first, 0)), second.map(|b| (b, off))].into_iter().flatten() {
            if let Some(done) = self.finish_batch(&mut walks[r], &scratch[r], out, off, stats, &mut pixels[r]) {
                firsts[!done as usize] += 1;
            }
        }
    }
}
