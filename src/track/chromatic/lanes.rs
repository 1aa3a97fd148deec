//! The chromatic lane walk: 16 chromatic walks at once, each lane one walk of `N` channels
//! (channel `c` of lane `l` in `[c][l]` of a [`Channels`]`<N, f32x16>`), refilled with the
//! next job as soon as it finishes; the chromatic batch API's engine for the trackers.
//!
//! It is the monochrome lane walk ([`lane_walk`](crate::track::null_collision::lane_walk))
//! with every number of the rule per channel, as the scalar chromatic walk
//! ([`walk`](super::walk)) is the scalar walk with them: the same flights, draws, budget
//! and segment steps per lane, and at each tentative collision one lookup of every channel
//! ([`ChromaticMedium::densities_lanes`]) and the step both chromatic walks share
//! ([`collide`], which runs the rule, [`ChannelRule`], on `Channels<N, f32x16>`). Per lane,
//! a channel whose rule ends its walk stops being updated and counted, and the lane's walk
//! ends when every channel's has (the next-flight rules go on adding depths). What happens
//! once per segment or per estimate is scalar work on the lanes that need it.
//!
//! Each lane draws from its estimate's own xoshiro128++ stream in the scalar chromatic
//! walk's order, so a lane computes that walk apart from the rounding of the vectorised
//! `ln` and `exp`; with equal channels each channel computes bitwise what the monochrome
//! lane walk computes. Lanes never interact, so an estimate depends on its own job only.

use super::walk::{collide, run as scalar_run};
use super::{ChannelRule, ChromaticEstimate};
use crate::error::InputError;
use crate::medium::{ChromaticMedium, ChromaticSegment};
use crate::simd::{ChannelMask, Channels, LaneRng, Lanewise, Real, Vec3x16, uniform};
use crate::track::Status;
use crate::track::null_collision::{Depths, RateKind, Sampled, flight};
use crate::track::walk::{Clip, Jobs, RayLanes, check_t_max};
use crate::{Ray, SegmentUse};
use fearless_simd::{Level, Select, Simd, SimdBase, SimdMask, f32x16, mask32x16, u32x16};

/// The number of lanes.
const L: usize = 16;

/// Segments [`Shared`] keeps at most (as the monochrome lane walk).
const SHARED_MAX: usize = 1 << 12;

/// How many lanes may wait for the slow path before a run of steps ends (the monochrome
/// lane walk's choice).
const PARK: u32 = 4;

/// The segments of the one segment all jobs share ([`Jobs::common_segment`]), walked once
/// and kept for every lane (`majorants` is deterministic, the medium's contract).
struct Shared<'m, M: ChromaticMedium<N> + ?Sized + 'm, const N: usize> {
    ray: Ray,
    t_max: f32,
    segments: Vec<ChromaticSegment<N>>,
    walk: M::Majorants<'m>,
    exhausted: bool,
}

/// The lanes' scalar side: per lane, its job and its segment walk.
struct Side<'m, M: ChromaticMedium<N> + ?Sized + 'm, const N: usize> {
    shared: Option<Shared<'m, M, N>>,
    /// Each lane's position in the shared segments.
    position: [usize; L],
    /// Each lane's own walk (when segments are not shared, or past `SHARED_MAX`).
    iters: [Option<M::Majorants<'m>>; L],
    job: [usize; L],
    clip: [Clip; L],
    stopped: [bool; L],
    status: [Status; L],
    use_: SegmentUse,
}

/// The lanes' vector state.
#[derive(Clone, Copy)]
struct Vectors<S: Simd, T: Copy, const N: usize> {
    /// Distance into the segment.
    s: f32x16<S>,
    /// The segment being sampled: what every channel shares (its `control` unused).
    seg: Sampled<f32x16<S>>,
    /// The segment's per-channel controls.
    control: Channels<N, f32x16<S>>,
    /// At the segment's start.
    depths: Depths<Channels<N, f32x16<S>>>,
    ray: RayLanes<S>,
    rng: LaneRng<S>,
    /// Per lane, the channels whose walk goes on.
    channels: ChannelMask<N, mask32x16<S>>,
    collisions: u32x16<S>,
    invalid: [u32x16<S>; N],
    violations: [u32x16<S>; N],
    state: T,
}

impl<'m, M: ChromaticMedium<N> + ?Sized + 'm, const N: usize> Side<'m, M, N> {
    fn new(medium: &'m M, jobs: &Jobs<'_>, use_: SegmentUse) -> Self {
        Side {
            shared: jobs.common_segment().map(|(ray, t_max)| Shared {
                ray,
                t_max,
                segments: Vec::new(),
                walk: medium.majorants_for(&ray, t_max, use_),
                exhausted: false,
            }),
            position: [0; L],
            iters: core::array::from_fn(|_| None),
            job: [0; L],
            clip: [Clip::new(0.0); L],
            stopped: [false; L],
            status: [Status::Complete; L],
            use_,
        }
    }

    /// Lane `l`'s next majorant segment.
    #[inline(always)]
    fn next_segment(&mut self, medium: &'m M, l: usize) -> Option<ChromaticSegment<N>> {
        if let Some(sh) = self.shared.as_mut()
            && self.iters[l].is_none()
        {
            let p = self.position[l];
            if let Some(&seg) = sh.segments.get(p) {
                self.position[l] = p + 1;
                return Some(seg);
            }
            if sh.exhausted {
                return None;
            }
            if sh.segments.len() < SHARED_MAX {
                let next = sh.walk.next();
                match next {
                    Some(seg) => {
                        sh.segments.push(seg);
                        self.position[l] = p + 1;
                    }
                    None => sh.exhausted = true,
                }
                return next;
            }
            // Past the shared list: the lane's own walk, from where it is.
            let mut walk = medium.majorants_for(&sh.ray, sh.t_max, self.use_);
            for _ in 0..p {
                walk.next();
            }
            self.iters[l] = Some(walk);
        }
        self.iters[l].as_mut().and_then(Iterator::next)
    }

    /// Lane `l` takes job `j`: its ray, stream and segments, depths and counts 0 (`false`,
    /// and nothing changed, when the job's `t_max` is invalid).
    #[inline]
    fn start<S: Simd, T: Copy>(
        &mut self,
        medium: &'m M,
        l: usize,
        j: usize,
        jobs: &Jobs<'_>,
        v: &mut Vectors<S, T, N>,
    ) -> bool {
        let job = jobs.get(j);
        self.job[l] = j;
        if check_t_max(job.t_max).is_err() {
            return false;
        }
        let (o, d) = (job.ray.origin(), job.ray.dir());
        let ray = &mut v.ray;
        (ray.origin.x[l], ray.origin.y[l], ray.origin.z[l]) = (o.x, o.y, o.z);
        (ray.dir.x[l], ray.dir.y[l], ray.dir.z[l]) = (d.x, d.y, d.z);
        for (w, word) in job.stream().into_iter().enumerate() {
            v.rng.s[w][l] = word;
        }
        for c in 0..N {
            v.depths.rate.0[c][l] = 0.0;
            v.depths.control.0[c][l] = 0.0;
            v.invalid[c][l] = 0;
            v.violations[c][l] = 0;
        }
        v.collisions[l] = 0;
        self.clip[l] = Clip::new(job.t_max);
        self.stopped[l] = false;
        self.status[l] = Status::Complete;
        if self.shared.is_some() {
            self.position[l] = 0;
            self.iters[l] = None;
        } else {
            self.iters[l] = Some(medium.majorants_for(&job.ray, job.t_max, self.use_));
        }
        true
    }

    /// Walk lane `l`'s segments to the next one to sample (`true`, the lane's segment set
    /// in `v`) or to the end of the walk (`false`), as the scalar chromatic walk's loop over
    /// segments does: invalid or out-of-order segments end the walk with `InvalidMedium`,
    /// empty ones are skipped, and the depths of those not sampled are added.
    #[inline(always)]
    fn advance<E: ChannelRule<N>, S: Simd, T: Copy>(
        &mut self,
        medium: &'m M,
        l: usize,
        v: &mut Vectors<S, T, N>,
    ) -> bool {
        loop {
            if self.stopped[l] && !E::TAIL {
                return false;
            }
            let Some(seg) = self.next_segment(medium, l) else {
                return false;
            };
            if !seg.is_valid() {
                self.status[l] = Status::InvalidMedium;
                return false;
            }
            let Ok(piece) = self.clip[l].clip(&seg.shared()) else {
                self.status[l] = Status::InvalidMedium;
                return false;
            };
            let Some((t0, t1)) = piece else {
                continue;
            };
            let rate = match E::RATE {
                RateKind::Majorant => seg.majorant,
                RateKind::Residual => seg.residual,
            };
            if !self.stopped[l] && rate > 0.0 {
                v.s[l] = 0.0;
                let q = &mut v.seg;
                (q.t0[l], q.len[l], q.rate[l], q.inv_rate[l]) = (t0, t1 - t0, rate, 1.0 / rate);
                (q.majorant[l], q.residual[l]) = (seg.majorant, seg.residual);
                for c in 0..N {
                    v.control.0[c][l] = seg.controls[c];
                }
                return true;
            }
            for c in 0..N {
                let (r, k) = (&mut v.depths.rate.0[c], &mut v.depths.control.0[c]);
                let at = Depths {
                    rate: r[l],
                    control: k[l],
                }
                .across(rate, seg.controls[c], t1 - t0);
                (r[l], k[l]) = (at.rate, at.control);
            }
        }
    }

    /// Lane `l`'s finished estimate with its final `values`, from the counts in `v`.
    #[inline]
    fn estimate<S: Simd, T: Copy>(
        &self,
        l: usize,
        values: [f32; N],
        v: &Vectors<S, T, N>,
    ) -> ChromaticEstimate<N> {
        let mut est = ChromaticEstimate::empty();
        est.lookups = v.collisions[l];
        est.collisions = v.collisions[l];
        for c in 0..N {
            est.majorant_violations[c] = v.violations[c][l];
            est.invalid_densities[c] = v.invalid[c][l];
        }
        est.walk_status = self.status[l];
        est.finish(values);
        est
    }
}

/// The lanes of a bitmask, lowest first.
#[inline(always)]
fn lanes_of(mut bits: u64) -> impl Iterator<Item = usize> {
    core::iter::from_fn(move || {
        (bits != 0).then(|| {
            let l = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            l
        })
    })
}

/// What a run of steps ends on, per lane.
#[derive(Clone, Copy, Default)]
struct Events {
    crossed: u64,
    over: u64,
    ended: u64,
}

/// The scheduling of jobs onto lanes.
struct Schedule {
    next_job: usize,
    /// Lanes sampling a segment.
    active: u64,
    /// Lanes without a job.
    idle: u64,
}

/// The chromatic walk of rule `e` over `jobs` on 16 lanes of `simd`, one estimate per job
/// into `out`: runs of steps ([`steps`]) until some lanes need scalar work, then that work
/// ([`slow_path`]), as the monochrome lane walk.
#[inline(always)]
pub(crate) fn run_lanes<
    S: Simd,
    const N: usize,
    E: ChannelRule<N>,
    M: ChromaticMedium<N> + ?Sized,
>(
    simd: S,
    e: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [ChromaticEstimate<N>],
) {
    let zero = f32x16::splat(simd, 0.0);
    let zeros = Channels::splat(zero);
    let u0 = u32x16::splat(simd, 0);
    let origin = Vec3x16::splat(simd, glam::Vec3::ZERO);
    let mut v = Vectors {
        s: zero,
        seg: Sampled {
            t0: zero,
            len: zero,
            majorant: zero,
            control: zero,
            residual: zero,
            rate: zero,
            inv_rate: zero,
        },
        control: zeros,
        depths: Depths {
            rate: zeros,
            control: zeros,
        },
        ray: RayLanes {
            origin,
            dir: origin,
        },
        rng: LaneRng { s: [u0; 4] },
        channels: ChannelMask::splat(mask32x16::from_bitmask(simd, (1 << L) - 1)),
        collisions: u0,
        invalid: [u0; N],
        violations: [u0; N],
        state: e.start(Channels::splat(f32x16::splat(simd, 1.0))),
    };
    let mut side = Side::<M, N>::new(medium, jobs, e.segment_use());
    let mut sched = Schedule {
        next_job: 0,
        active: 0,
        idle: (1 << L) - 1,
    };
    let mut events = Events::default();
    loop {
        slow_path(
            simd, e, medium, jobs, out, &mut v, &mut side, &mut sched, events,
        );
        if sched.active == 0 {
            break;
        }
        events = steps(simd, e, medium, &mut v, sched.active);
    }
}

/// Steps until `PARK` lanes (or every active lane) have left their segment, run out of
/// budget or ended their walk in every channel (the monochrome lane walk's steps, with the
/// rule's numbers per channel).
#[inline(always)]
fn steps<S: Simd, const N: usize, E: ChannelRule<N>, M: ChromaticMedium<N> + ?Sized>(
    simd: S,
    e: &E,
    medium: &M,
    v: &mut Vectors<S, E::State<f32x16<S>>, N>,
    active: u64,
) -> Events {
    let zero = f32x16::splat(simd, 0.0);
    let u1 = u32x16::splat(simd, 1);
    let budget = u32x16::splat(simd, e.max_collisions());
    let park = PARK.min(active.count_ones());
    let mut active = mask32x16::from_bitmask(simd, active);
    let Vectors {
        s,
        seg,
        control,
        depths,
        ray,
        mut rng,
        mut channels,
        mut collisions,
        mut invalid,
        mut violations,
        mut state,
    } = *v;
    // The segment as the rule sees it: the shared numbers in every channel.
    let split = Channels::splat;
    let rule_seg = Sampled {
        t0: split(seg.t0),
        len: split(seg.len),
        majorant: split(seg.majorant),
        control,
        residual: split(seg.residual),
        rate: split(seg.rate),
        inv_rate: split(seg.inv_rate),
    };
    let none = mask32x16::from_bitmask(simd, 0);
    let (mut crossed, mut over, mut ended) = (none, none, none);
    let mut parked_rng = rng;
    // Software-pipelined as the monochrome steps: the next flight is drawn before this
    // step's lookup.
    let mut s_next = flight(s, rng.next(), seg.inv_rate);
    loop {
        let s_here = s_next;
        let inside = s_here.simd_lt(seg.len);
        let live = active & inside;
        let out_of_budget = live & collisions.simd_ge(budget);
        let hit = live & !out_of_budget;
        collisions = hit.select(collisions + u1, collisions);
        let decision = if E::DECIDES {
            uniform(rng.next_masked(hit))
        } else {
            zero
        };
        let rng_here = rng;
        s_next = flight(s_here, rng.next(), seg.inv_rate);
        // The point as `RayLanes` computes it for the monochrome walk.
        let t = seg.t0 + s_here;
        let (o, d) = (&ray.origin, &ray.dir);
        let p = Vec3x16 {
            x: o.x + d.x * t,
            y: o.y + d.y * t,
            z: o.z + d.z * t,
        };
        let raw = Channels(medium.densities_lanes(&p, hit));
        let hit_channels = channels.and(hit);
        let found = collide(
            e,
            &mut state,
            raw,
            &rule_seg,
            depths.rate,
            s_here,
            decision,
            hit_channels,
        );
        // Rare for a medium that keeps its contract: a branch almost never taken.
        let bad = (found.invalid | found.violated).any_channel(none) & hit;
        if bad.any_true() {
            for c in 0..N {
                let h = hit_channels.0[c];
                invalid[c] = (h & found.invalid.0[c]).select(invalid[c] + u1, invalid[c]);
                violations[c] = (h & found.violated.0[c]).select(violations[c] + u1, violations[c]);
            }
        }
        channels = channels & !found.done;
        let done = hit & !channels.any_channel(none);
        let left = active & !inside;
        let stop = left | out_of_budget | done;
        active &= !stop;
        for w in 0..4 {
            parked_rng.s[w] = stop.select(rng_here.s[w], parked_rng.s[w]);
        }
        crossed |= left;
        over |= out_of_budget;
        ended |= done;
        let stopped = crossed | over | ended;
        if stopped.to_bitmask().count_ones() >= park {
            for w in 0..4 {
                v.rng.s[w] = stopped.select(parked_rng.s[w], rng_here.s[w]);
            }
            v.s = s_here;
            v.channels = channels;
            v.collisions = collisions;
            v.invalid = invalid;
            v.violations = violations;
            v.state = state;
            return Events {
                crossed: crossed.to_bitmask(),
                over: over.to_bitmask(),
                ended: ended.to_bitmask(),
            };
        }
    }
}

/// The scalar work of the lanes that need it after a run of steps: close their segments,
/// walk to their next ones, finish their estimates, refill them with the next jobs.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn slow_path<'m, S: Simd, const N: usize, E: ChannelRule<N>, M: ChromaticMedium<N> + ?Sized>(
    simd: S,
    e: &E,
    medium: &'m M,
    jobs: &Jobs<'_>,
    out: &mut [ChromaticEstimate<N>],
    v: &mut Vectors<S, E::State<f32x16<S>>, N>,
    side: &mut Side<'m, M, N>,
    sched: &mut Schedule,
    events: Events,
) {
    simd.vectorize(
        #[inline(always)]
        || slow_path_body(simd, e, medium, jobs, out, v, side, sched, events),
    )
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn slow_path_body<
    'm,
    S: Simd,
    const N: usize,
    E: ChannelRule<N>,
    M: ChromaticMedium<N> + ?Sized,
>(
    simd: S,
    e: &E,
    medium: &'m M,
    jobs: &Jobs<'_>,
    out: &mut [ChromaticEstimate<N>],
    v: &mut Vectors<S, E::State<f32x16<S>>, N>,
    side: &mut Side<'m, M, N>,
    sched: &mut Schedule,
    events: Events,
) {
    let n = jobs.len().min(out.len());
    let attention = events.crossed | events.over | events.ended;
    let mut finished: u64 = 0;
    if attention != 0 {
        // The scalar walk adds the segment's depths after its collision loop, however the
        // loop ended.
        let m = mask32x16::from_bitmask(simd, attention);
        let split = Channels::splat;
        let after = v
            .depths
            .across(split(v.seg.rate), v.control, split(v.seg.len));
        let m = ChannelMask::splat(m);
        v.depths = Depths {
            rate: Real::select(m, after.rate, v.depths.rate),
            control: Real::select(m, after.control, v.depths.control),
        };
        for l in lanes_of(events.over) {
            side.status[l] = Status::BudgetExhausted;
            side.stopped[l] = true;
        }
        for l in lanes_of(events.ended) {
            side.stopped[l] = true;
        }
        for l in lanes_of(attention) {
            if !side.advance::<E, S, _>(medium, l, v) {
                finished |= 1 << l;
            }
        }
        sched.active &= !finished;
    }
    if finished != 0 {
        let value = e.value(&v.state, v.depths).0;
        let mut lanes = [[0.0f32; L]; N];
        for c in 0..N {
            lanes[c] = value[c].into();
        }
        for l in lanes_of(finished) {
            out[side.job[l]] = side.estimate(l, core::array::from_fn(|c| lanes[c][l]), v);
        }
        sched.idle |= finished;
    }
    // Refill idle lanes with the next jobs; a job with no segment to sample finishes here
    // with the fresh state's value.
    let mut refilled: u64 = 0;
    for l in lanes_of(sched.idle) {
        while sched.next_job < n {
            let j = sched.next_job;
            sched.next_job += 1;
            if !side.start(medium, l, j, jobs, v) {
                out[j] = ChromaticEstimate::invalid(InputError::InvalidTMax);
                continue;
            }
            if side.advance::<E, S, _>(medium, l, v) {
                refilled |= 1 << l;
                break;
            }
            let at = Depths {
                rate: Channels(core::array::from_fn(|c| v.depths.rate.0[c][l])),
                control: Channels(core::array::from_fn(|c| v.depths.control.0[c][l])),
            };
            let value = e.value(&e.start(Channels([1.0f32; N])), at);
            out[j] = side.estimate(l, value.0, v);
        }
    }
    sched.idle &= !refilled;
    sched.active |= (attention & !finished) | refilled;
    if refilled != 0 {
        let m = mask32x16::from_bitmask(simd, refilled);
        let fresh = e.start(Channels::splat(f32x16::splat(simd, 1.0)));
        v.state = Lanewise::select(ChannelMask::splat(m), &fresh, &v.state);
        v.channels = v.channels.or(m);
    }
}

/// One scalar chromatic estimate per job, with the job's own stream, into `out`: layout
/// (b), the channels in one walk's [`Channels`]. The default of
/// [`ChromaticEstimator::estimate_channel_jobs`](super::ChromaticEstimator).
pub(super) fn scalar_rule_jobs<
    const N: usize,
    E: ChannelRule<N>,
    M: ChromaticMedium<N> + ?Sized,
>(
    e: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [ChromaticEstimate<N>],
) {
    for (i, o) in out.iter_mut().enumerate().take(jobs.len()) {
        let job = jobs.get(i);
        *o = scalar_run(e, medium, &job.ray, job.t_max, &mut job.rng());
    }
}

/// Work on the 16 lanes of a SIMD level, run by [`dispatch_level`]: the chromatic lane
/// walk, or the marching estimators' chromatic batches.
pub(super) trait LaneTask: Sized {
    /// The work at `simd`'s level. Everything it calls must be `#[inline(always)]`, so that
    /// it is compiled for the instruction set `dispatch_level` enables.
    fn run<S: Simd>(self, simd: S);
    /// The work without lanes (where no level is available).
    fn fallback(self);
}

/// Run `task` at `level`: the one place a chromatic batch chooses its instruction set,
/// once per batch (as the monochrome [`dispatch`](crate::track::walk::dispatch): AVX-512,
/// AVX2 and SSE2 on x86-64, SSE4.2 running the SSE2 code; elsewhere `fearless_simd`'s
/// `dispatch!`).
#[inline(always)]
pub(super) fn dispatch_level<T: LaneTask>(level: Level, task: T) {
    #[cfg(target_arch = "x86_64")]
    {
        if let Some(t) = level.as_avx512() {
            return t.vectorize(
                #[inline(always)]
                || task.run(t),
            );
        }
        if let Some(t) = level.as_avx2() {
            return t.vectorize(
                #[inline(always)]
                || task.run(t),
            );
        }
        match level.as_sse2().or(Level::baseline().as_sse2()) {
            Some(t) => t.vectorize(
                #[inline(always)]
                || task.run(t),
            ),
            // x86-64 always has SSE2; this is only for completeness.
            None => task.fallback(),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    fearless_simd::dispatch!(level, simd => task.run(simd))
}

/// The chromatic lane walk of `e` on `jobs`, as a [`LaneTask`].
struct Walk<'a, 'j, E, M: ?Sized, const N: usize> {
    e: &'a E,
    medium: &'a M,
    jobs: &'a Jobs<'j>,
    out: &'a mut [ChromaticEstimate<N>],
}

impl<const N: usize, E: ChannelRule<N>, M: ChromaticMedium<N> + ?Sized> LaneTask
    for Walk<'_, '_, E, M, N>
{
    #[inline(always)]
    fn run<S: Simd>(self, simd: S) {
        run_lanes(simd, self.e, self.medium, self.jobs, self.out)
    }

    fn fallback(self) {
        scalar_rule_jobs(self.e, self.medium, self.jobs, self.out)
    }
}

/// Run `e`'s chromatic lane walk on `jobs` at their level ([`dispatch_level`]).
#[inline(always)]
pub(super) fn dispatch<const N: usize, E: ChannelRule<N>, M: ChromaticMedium<N> + ?Sized>(
    e: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [ChromaticEstimate<N>],
) {
    dispatch_level(
        jobs.level(),
        Walk {
            e,
            medium,
            jobs,
            out,
        },
    );
}
