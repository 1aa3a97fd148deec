//! The SIMD walk: the scalar walk's steps on 16 lanes at once, each lane an independent
//! estimate, refilled with the next job as soon as it finishes.
//!
//! The steps are the scalar walk's own, written once over [`Real`](crate::simd::Real)
//! ([`step`](super::step)): the segments to sample ([`sample`]), the flight ([`flight`]),
//! the tentative collision with its lookup ([`Medium::density_lanes`]), sanitising, the
//! bound's test and the tracker's rule ([`collide`]), the depths across a segment
//! ([`Depths::across`]); the segment walk is every walk's ([`Clip`]). What differs is the
//! control flow: where the scalar walk branches, the lanes mask (the flight's segment test,
//! the budget, the counts), and what happens at most once per segment (fetching the next
//! segment from the lane's own iterator, the depths of vacuum and tail segments) and once
//! per estimate (finishing, refilling) is scalar work on the lanes that need it, the "slow
//! path" of a step.
//!
//! Each lane draws from its estimate's own xoshiro128++ stream ([`LaneRng`]) in the scalar
//! walk's order (a flight word, then a decision word at a collision), so a lane computes
//! the same walk as the scalar walk given that stream, apart from the rounding of the
//! vectorised `ln` and `exp` ([`math`](crate::simd::math)). Lanes never interact, so an
//! estimate does not depend on which lane ran it, on the other jobs, or on the thread.

use super::{Depths, Sampled, Tracker, collide, flight, sample};
use crate::simd::{LaneRng, Lanewise, Vec3x16, uniform};
use crate::track::walk::{Clip, Jobs, RayLanes, check_t_max, finish};
use crate::track::{Estimate, Status};
use crate::{MajorantSegment, Medium, SegmentUse};
use fearless_simd::{Select, Simd, SimdBase, SimdMask, f32x16, mask32x16, u32x16};

/// The number of lanes.
const L: usize = 16;

/// The majorant segments of the one segment all jobs share ([`Jobs::common_segment`]),
/// walked once and kept for every lane: `majorants` is deterministic (the [`Medium`]
/// contract), so each lane reads the very segments its own walk would have produced, at no
/// cost per estimate (a voxel grid's DDA set-up, for one).
struct Shared<'m, M: Medium + ?Sized + 'm> {
    ray: crate::Ray,
    t_max: f32,
    segments: Vec<MajorantSegment>,
    walk: M::Majorants<'m>,
    exhausted: bool,
}

/// Segments [`Shared`] keeps at most; a lane that walks further (a medium with a very long
/// list of segments) continues with its own walk.
const SHARED_MAX: usize = 1 << 12;

/// The lanes' scalar side: per lane, its job and its segment walk.
struct Side<'m, M: Medium + ?Sized + 'm> {
    shared: Option<Shared<'m, M>>,
    /// Each lane's position in the shared segments.
    position: [usize; L],
    /// Each lane's own walk (when segments are not shared, or past `SHARED_MAX`).
    iters: [Option<M::Majorants<'m>>; L],
    job: [usize; L],
    clip: [Clip; L],
    stopped: [bool; L],
    status: [Status; L],
    /// The structure the tracker asks for ([`Tracker::segment_use`]).
    use_: SegmentUse,
}

impl<'m, M: Medium + ?Sized + 'm> Side<'m, M> {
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
    fn next_segment(&mut self, medium: &'m M, l: usize) -> Option<MajorantSegment> {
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
        v: &mut Vectors<S, T>,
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
        let stream = job.stream();
        for (w, word) in stream.into_iter().enumerate() {
            v.rng.s[w][l] = word;
        }
        v.depths.rate[l] = 0.0;
        v.depths.control[l] = 0.0;
        v.collisions[l] = 0;
        v.invalid[l] = 0;
        v.violations[l] = 0;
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

    /// Walk lane `l`'s segments to the next one to sample (`true`, and the lane's segment
    /// set in `v`) or to the end of the walk (`false`), as the scalar driver's loop over
    /// segments does: invalid or out-of-order segments end the walk with `InvalidMedium`,
    /// empty ones are skipped, and the depths of those not sampled (vacuum, or after a
    /// stop for next-flight trackers) are added.
    #[inline(always)]
    fn advance<E: Tracker, S: Simd, T: Copy>(
        &mut self,
        medium: &'m M,
        l: usize,
        v: &mut Vectors<S, T>,
    ) -> bool {
        loop {
            if self.stopped[l] && !E::TAIL {
                return false;
            }
            let Some(seg) = self.next_segment(medium, l) else {
                return false;
            };
            let Ok(piece) = self.clip[l].clip(&seg) else {
                self.status[l] = Status::InvalidMedium;
                return false;
            };
            let Some((t0, t1)) = piece else {
                continue;
            };
            if let Some(p) = sample::<E>(&seg, t0, t1, self.stopped[l]) {
                v.s[l] = 0.0;
                let q = &mut v.seg;
                (q.t0[l], q.len[l], q.rate[l], q.inv_rate[l]) = (p.t0, p.len, p.rate, p.inv_rate);
                (q.majorant[l], q.control[l], q.residual[l]) = (p.majorant, p.control, p.residual);
                return true;
            }
            let at = Depths {
                rate: v.depths.rate[l],
                control: v.depths.control[l],
            }
            .across(E::RATE.rate(&seg), seg.control, t1 - t0);
            (v.depths.rate[l], v.depths.control[l]) = (at.rate, at.control);
        }
    }

    /// Lane `l`'s finished estimate with its final `value`, from the counts in `v`.
    #[inline]
    fn estimate<S: Simd, T: Copy>(&self, l: usize, value: f32, v: &Vectors<S, T>) -> Estimate {
        let mut est = Estimate {
            value: 0.0,
            lookups: v.collisions[l],
            collisions: v.collisions[l],
            majorant_violations: v.violations[l],
            invalid_densities: v.invalid[l],
            status: self.status[l],
        };
        finish(&mut est, value);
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

/// The lanes' vector state: the segment being sampled, the depths at its start, the ray,
/// the random streams, the counts and the tracker's state.
#[derive(Clone, Copy)]
struct Vectors<S: Simd, T: Copy> {
    /// Distance into the segment.
    s: f32x16<S>,
    seg: Sampled<f32x16<S>>,
    /// At the segment's start.
    depths: Depths<f32x16<S>>,
    ray: RayLanes<S>,
    rng: LaneRng<S>,
    collisions: u32x16<S>,
    invalid: u32x16<S>,
    violations: u32x16<S>,
    state: T,
}

/// What a run of steps ends on, per lane: the flight left the segment, the budget ran
/// out, or the tracker's rule ended the walk.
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

/// The walk of `jobs` on 16 lanes: runs of steps ([`steps`], every lane one tentative
/// collision per step) until some lane needs scalar work, then that work ([`slow_path`]).
///
/// The slow path is a separate function, so that the steps' loop has no call in it and
/// keeps the lanes' state in registers.
#[inline(always)]
pub(crate) fn run_lanes<S: Simd, E: Tracker, M: Medium + ?Sized>(
    simd: S,
    e: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [Estimate],
) {
    let zero = f32x16::splat(simd, 0.0);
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
        depths: Depths {
            rate: zero,
            control: zero,
        },
        ray: RayLanes {
            origin,
            dir: origin,
        },
        rng: LaneRng { s: [u0; 4] },
        collisions: u0,
        invalid: u0,
        violations: u0,
        state: e.start(f32x16::splat(simd, 1.0)),
    };
    let mut side = Side::<M>::new(medium, jobs, e.segment_use());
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

/// How many lanes may wait for the slow path before a run of steps ends (fewer when fewer
/// are active).
///
/// A lane that leaves its segment, runs out of budget or ends its walk is parked: it stops
/// counting and colliding, and its stream is kept where the scalar driver would have it,
/// until the slow path serves it, while the other lanes keep stepping. Waiting for a few
/// lanes costs their idle steps but makes the loop's exit (a branch the predictor cannot
/// foresee, which drains the pipeline of the steps in flight) and the slow path's fixed
/// cost rarer: measured best at 3 to 4 on AVX-512.
const PARK: u32 = 4;

/// Steps until `PARK` lanes (or every active lane) have left their segment, run out of
/// budget or ended their walk.
#[inline(always)]
fn steps<S: Simd, E: Tracker, M: Medium + ?Sized>(
    simd: S,
    e: &E,
    medium: &M,
    v: &mut Vectors<S, E::State<f32x16<S>>>,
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
        depths,
        ray,
        mut rng,
        mut collisions,
        mut invalid,
        mut violations,
        mut state,
        ..
    } = *v;
    let none = mask32x16::from_bitmask(simd, 0);
    let (mut crossed, mut over, mut ended) = (none, none, none);
    // Every lane draws its flight each step; a lane's stream as it parks (where the scalar
    // driver would have it) is kept here and restored on exit.
    let mut parked_rng = rng;
    // The loop is software-pipelined: each step draws the next step's flight before it
    // looks up this step's density. Nothing in the flight depends on the density, so the
    // logarithm and the point overlap the gathers and the collision rule instead of
    // waiting behind them in the out-of-order window. `rng` is one flight ahead; the stream
    // as the scalar driver would have it after this step (`rng_here`) is what parking and
    // the exit keep, so a lane's draws are unchanged.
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
        let found = collide(
            e,
            &mut state,
            medium,
            &ray,
            &seg,
            depths.rate,
            s_here,
            decision,
            hit,
        );
        // Rare for a medium that keeps its contract, so a branch that is almost never taken
        // costs less than counting in every step.
        if (hit & (found.invalid | found.violated)).any_true() {
            invalid = (hit & found.invalid).select(invalid + u1, invalid);
            violations = (hit & found.violated).select(violations + u1, violations);
        }
        let done = found.done;
        let left = active & !inside;
        // Branch-free bookkeeping: which lanes stop is random, so a branch on it would be
        // mispredicted at every stop; only the exit is a branch.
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
fn slow_path<'m, S: Simd, E: Tracker, M: Medium + ?Sized>(
    simd: S,
    e: &E,
    medium: &'m M,
    jobs: &Jobs<'_>,
    out: &mut [Estimate],
    v: &mut Vectors<S, E::State<f32x16<S>>>,
    side: &mut Side<'m, M>,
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
fn slow_path_body<'m, S: Simd, E: Tracker, M: Medium + ?Sized>(
    simd: S,
    e: &E,
    medium: &'m M,
    jobs: &Jobs<'_>,
    out: &mut [Estimate],
    v: &mut Vectors<S, E::State<f32x16<S>>>,
    side: &mut Side<'m, M>,
    sched: &mut Schedule,
    events: Events,
) {
    let n = jobs.len().min(out.len());

    // Lane values are written into the vectors' memory directly, lane by lane, rather
    // than staged in arrays and blended: a vector load of memory just written by scalar
    // stores waits for them to commit, which this way happens once, when the steps resume.
    let attention = events.crossed | events.over | events.ended;
    let mut finished: u64 = 0;
    if attention != 0 {
        // The scalar driver adds the segment's depths after its collision loop, however the
        // loop ended.
        let m = mask32x16::from_bitmask(simd, attention);
        let after = v.depths.across(v.seg.rate, v.seg.control, v.seg.len);
        v.depths = Depths {
            rate: m.select(after.rate, v.depths.rate),
            control: m.select(after.control, v.depths.control),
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
        let value: [f32; L] = e.value(&v.state, v.depths).into();
        for l in lanes_of(finished) {
            out[side.job[l]] = side.estimate(l, value[l], v);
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
                out[j] = Estimate::invalid(crate::error::InputError::InvalidTMax);
                continue;
            }
            if side.advance::<E, S, _>(medium, l, v) {
                refilled |= 1 << l;
                break;
            }
            let at = Depths {
                rate: v.depths.rate[l],
                control: v.depths.control[l],
            };
            out[j] = side.estimate(l, e.value(&e.start(1.0f32), at), v);
        }
    }
    sched.idle &= !refilled;
    sched.active |= (attention & !finished) | refilled;
    if refilled != 0 {
        let fresh = e.start(f32x16::splat(simd, 1.0));
        v.state = Lanewise::select(mask32x16::from_bitmask(simd, refilled), &fresh, &v.state);
    }
}
