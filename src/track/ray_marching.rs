//! The control optical-depth coordinate, shared by the estimators that are not
//! null-collision walks: the power series ([`PowerSeriesCumulative`](crate::PowerSeriesCumulative),
//! [`PowerSeriesCmf`](crate::PowerSeriesCmf)) and ray marching
//! ([`UnbiasedRayMarching`](crate::UnbiasedRayMarching),
//! [`DebiasedRayMarching`](crate::DebiasedRayMarching)).
//!
//! These estimators place their density lookups uniformly (or on jittered combs) in a
//! coordinate along the positive-majorant segments: the covered length (ray marching
//! uniform in `t`, vacuum skipped; integrand `mu`), or the control optical depth
//! `s(t) = integral_0^t mubar` of the majorant segments (`s` runs over `[0, tau_c]`,
//! `tau_c = sum majorant * length`; with `dt = ds / mubar`,
//! `tau = integral_0^tau_c (mu / mubar)(t(s)) ds`, so the integrand is `mu / mubar`). The
//! power series sample in the control coordinate (their samples are drawn with density
//! `mubar / tau_c`); ray marching uses the length by default. On a single segment the two
//! coincide. A point maps back to the distance `t` inside the segment that holds it. The
//! majorant need not bound the density: the estimators are unbiased as long as the density
//! is 0 wherever no segment with a positive majorant covers the ray (which the [`Medium`]
//! contract already promises).
//!
//! # One algorithm, two evaluations of the density
//!
//! The estimators are written once, generic over [`Densities`]: "the sanitised density at
//! these distances along the ray". [`ScalarDensities`] calls [`Medium::density`] point by
//! point (the scalar [`estimate`](crate::TransmittanceEstimator::estimate) and
//! `estimate_curve`); [`LaneDensities`] evaluates up to 16 points in one
//! [`Medium::density_lanes`] call (the batch API's
//! [`estimate_jobs`](crate::TransmittanceEstimator::estimate_jobs), dispatched once per
//! batch by [`marching_jobs`]). The lookups the estimators make independently of one
//! another, a jittered comb's points and the power series' sure terms, are gathered 16 at a
//! time ([`comb_ratios`], [`Densities::block`]) and their values consumed in the scalar
//! order, so the sums are formed in the same order on both paths: where the medium's lane
//! density is bitwise its scalar one (homogeneous, ramp, voxel grid) the two paths give
//! bitwise the same estimates from the same stream; elsewhere they differ by the lanes'
//! few ulps ([`math`](crate::simd::math)). Each job of a batch draws from its own stream
//! ([`Job::rng`](crate::batch::Job::rng)), as the scalar engine does, and lookups and
//! invalid densities are counted by the shared code, the same on both paths.
//!
//! Segments of majorant 0 are vacuum and skipped. An infinite segment (from
//! `t_max = f32::INFINITY` on an unbounded medium) with a positive majorant has an infinite
//! extent that no comb can cover: the estimate is then
//! `Status::InvalidInput(InputError::InvalidTMax)`, at no cost.

use super::driver::{check_distances, sanitise};
use super::{Estimate, Status, TransmittanceEstimator};
use crate::batch::Jobs;
use crate::error::InputError;
use crate::simd::Vec3x16;
use crate::{Medium, Ray};
use fearless_simd::{Select, Simd, SimdBase, SimdFrom, SimdMask, f32x16, mask32x16};
use rand::Rng;

/// One majorant segment as the sampling coordinate sees it.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ControlSegment {
    /// Where the segment starts along the ray.
    pub t0: f32,
    /// Where it ends (finite).
    pub t1: f32,
    /// The control depth from the ray's start to `t0`.
    pub start: f64,
    /// `1 / majorant`.
    pub inv: f64,
}

/// Segments kept on the stack before the table spills to the heap.
const INLINE: usize = 16;

/// The positive-majorant segments over `[0, t_max]` of a ray, with their cumulative control
/// depths: the map between the control coordinate `s` and the distance `t`.
///
/// Up to 16 segments live inline, so that the common case allocates nothing; a longer DDA
/// walk spills into a `Vec`.
pub(crate) struct ControlTable {
    inline: [ControlSegment; INLINE],
    len: usize,
    spill: Vec<ControlSegment>,
    /// The coordinate's extent: `tau_c`, or the covered length.
    total: f64,
    /// The control depth `tau_c`.
    control: f64,
}

impl ControlTable {
    /// Walk `medium`'s segments over `[0, t_max]` of `ray` (`t_max` already validated). The
    /// coordinate is the control depth, or with `by_length` the length covered by the
    /// positive-majorant segments (ray marching uniform in `t`, skipping vacuum; the
    /// integrand is then `mu` itself).
    ///
    /// Errors with the status the estimate must report: `InvalidMedium` for an invalid or
    /// out-of-order segment (checked as the driver does), `InvalidInput(InvalidTMax)` for an
    /// infinite segment with a positive majorant.
    pub(crate) fn build<M: Medium + ?Sized>(
        medium: &M,
        ray: &Ray,
        t_max: f32,
        by_length: bool,
    ) -> Result<ControlTable, Status> {
        let mut table = ControlTable {
            inline: [ControlSegment::default(); INLINE],
            len: 0,
            spill: Vec::new(),
            total: 0.0,
            control: 0.0,
        };
        let mut covered = 0.0f32;
        for seg in medium.majorants(ray, t_max) {
            if !seg.is_valid() || seg.t_min < covered {
                return Err(Status::InvalidMedium);
            }
            let (t0, t1) = (seg.t_min, seg.t_max.min(t_max));
            if !(t1 > t0) {
                continue;
            }
            covered = t1;
            if seg.majorant == 0.0 {
                continue;
            }
            if !t1.is_finite() {
                return Err(Status::InvalidInput(InputError::InvalidTMax));
            }
            let len = t1 as f64 - t0 as f64;
            let weight = if by_length { 1.0 } else { seg.majorant as f64 };
            let c = ControlSegment {
                t0,
                t1,
                start: table.total,
                inv: 1.0 / weight,
            };
            table.push(c);
            table.total += weight * len;
            table.control += seg.majorant as f64 * len;
        }
        Ok(table)
    }

    fn push(&mut self, c: ControlSegment) {
        if self.len < INLINE {
            self.inline[self.len] = c;
        } else {
            if self.len == INLINE {
                self.spill.extend_from_slice(&self.inline);
            }
            self.spill.push(c);
        }
        self.len += 1;
    }

    /// The segments, in increasing `t`.
    #[inline(always)]
    pub(crate) fn segments(&self) -> &[ControlSegment] {
        if self.len <= INLINE {
            &self.inline[..self.len]
        } else {
            &self.spill
        }
    }

    /// The control optical depth `tau_c` of the whole ray.
    #[inline(always)]
    pub(crate) fn depth(&self) -> f64 {
        self.control
    }

    /// The coordinate's extent (`tau_c`, or the covered length).
    #[inline(always)]
    pub(crate) fn extent(&self) -> f64 {
        self.total
    }

    /// The distance of the coordinate `s` in `[0, extent)` (binary search), and the
    /// segment that holds it.
    #[inline]
    pub(crate) fn locate(&self, s: f64) -> (f32, &ControlSegment) {
        let segs = self.segments();
        let i = segs.partition_point(|c| c.start <= s).max(1) - 1;
        let c = &segs[i];
        (to_distance(c, s), c)
    }
}

/// The distance of control coordinate `s` inside segment `c`, kept within the segment
/// against rounding.
#[inline(always)]
fn to_distance(c: &ControlSegment, s: f64) -> f32 {
    let t = c.t0 as f64 + (s - c.start) * c.inv;
    (t as f32).clamp(c.t0, c.t1)
}

/// A uniform in `[0, 1)` with 53 random bits, for the roulettes' decisions: `P(u < p)` is
/// then `p` to `2^-53`, where the 24-bit [`uniform`](super::driver::uniform) would round
/// a probability such as `c / k` by up to `2^-24`, a bias of the weights `1 / p`.
#[inline(always)]
pub(crate) fn decision<R: rand::Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
}

/// Points evaluated together: the lanes of one [`Medium::density_lanes`] call.
pub(crate) const BLOCK: usize = 16;

/// The sanitised density at distances along one ray: the one thing the estimators of this
/// family ask of a medium, so that their algorithm is written once for the scalar path and
/// the lanes. Sanitising is the driver's: a NaN, infinite or negative density is taken as
/// 0 and reported; the caller counts lookups and invalid densities, so that a lookup it
/// does not use is not counted.
pub(crate) trait Densities {
    /// The densities at `t[..n]` (`n` in `1..=BLOCK`) into `out[..n]`, and the bitmask of
    /// the points whose density was invalid.
    fn block(&self, t: &[f32; BLOCK], n: usize, out: &mut [f32; BLOCK]) -> u32;

    /// The density at one distance, and whether it was invalid: the lookups that depend on
    /// the one before (the power series' roulettes).
    fn one(&self, t: f32) -> (f32, bool);
}

/// [`Densities`] by [`Medium::density`], point by point.
pub(crate) struct ScalarDensities<'a, M: ?Sized> {
    medium: &'a M,
    ray: &'a Ray,
}

impl<'a, M: Medium + ?Sized> ScalarDensities<'a, M> {
    pub(crate) fn new(medium: &'a M, ray: &'a Ray) -> Self {
        ScalarDensities { medium, ray }
    }
}

impl<M: Medium + ?Sized> Densities for ScalarDensities<'_, M> {
    #[inline(always)]
    fn block(&self, t: &[f32; BLOCK], n: usize, out: &mut [f32; BLOCK]) -> u32 {
        let mut bad = 0;
        for l in 0..n {
            let (d, invalid) = self.one(t[l]);
            out[l] = d;
            bad |= (invalid as u32) << l;
        }
        bad
    }

    #[inline(always)]
    fn one(&self, t: f32) -> (f32, bool) {
        sanitise(self.medium.density(self.ray.at(t)))
    }
}

/// [`Densities`] by [`Medium::density_lanes`], a block of up to 16 points in one call; the
/// points are `origin + dir * t` in the lanes, as [`Ray::at`] computes them (the same
/// products and sums, so the same points). Single lookups ([`Densities::one`]) call
/// [`Medium::density`]: one point gains nothing from the lanes.
pub(crate) struct LaneDensities<'a, S: Simd, M: ?Sized> {
    medium: &'a M,
    ray: Ray,
    origin: Vec3x16<S>,
    dir: Vec3x16<S>,
}

impl<'a, S: Simd, M: Medium + ?Sized> LaneDensities<'a, S, M> {
    #[inline(always)]
    pub(crate) fn new(simd: S, medium: &'a M, ray: &Ray) -> Self {
        LaneDensities {
            medium,
            ray: *ray,
            origin: Vec3x16::splat(simd, ray.origin()),
            dir: Vec3x16::splat(simd, ray.dir()),
        }
    }
}

impl<S: Simd, M: Medium + ?Sized> Densities for LaneDensities<'_, S, M> {
    #[inline(always)]
    fn block(&self, t: &[f32; BLOCK], n: usize, out: &mut [f32; BLOCK]) -> u32 {
        let simd = self.origin.x.simd;
        let t = f32x16::simd_from(simd, *t);
        let p = Vec3x16 {
            x: self.origin.x + self.dir.x * t,
            y: self.origin.y + self.dir.y * t,
            z: self.origin.z + self.dir.z * t,
        };
        let used = (1u64 << n) - 1;
        let raw = self
            .medium
            .density_lanes(&p, mask32x16::from_bitmask(simd, used));
        // As `sanitise`: in [0, inf), else 0 and reported.
        let valid = raw.simd_ge(0.0) & raw.simd_lt(f32::INFINITY);
        *out = valid.select(raw, f32x16::splat(simd, 0.0)).into();
        (!valid.to_bitmask() & used) as u32
    }

    #[inline(always)]
    fn one(&self, t: f32) -> (f32, bool) {
        sanitise(self.medium.density(self.ray.at(t)))
    }
}

/// Count `n` lookups of which those in the bitmask `bad` were invalid.
#[inline(always)]
pub(crate) fn count_lookups(est: &mut Estimate, n: usize, bad: u32) {
    est.lookups += n as u32;
    est.invalid_densities += bad.count_ones();
}

/// The jittered comb of `count` points `s_j = (offset + j) extent / count`, `j = 0..count`
/// (`offset` in `[0, 1)`), in increasing `t`: `visit(j, t, integrand)`, the integrand
/// being the sanitised density times the segment's `1 / weight` (`mu / mubar` in the
/// control coordinate, `mu` in the length coordinate). Every point is a lookup, counted in
/// `est`.
///
/// The points are evaluated [`BLOCK`] at a time and visited in order, so a sum over the
/// visits is formed in the same order whatever `D`. The segments are walked alongside the
/// comb: a comb costs `O(count + segments)`.
#[inline(always)]
pub(crate) fn comb_ratios<D: Densities>(
    table: &ControlTable,
    dens: &D,
    offset: f64,
    count: u32,
    est: &mut Estimate,
    mut visit: impl FnMut(u32, f32, f64),
) {
    let segs = table.segments();
    let h = table.extent() / count as f64;
    let (mut t, mut inv, mut d) = ([0.0f32; BLOCK], [0.0f64; BLOCK], [0.0f32; BLOCK]);
    let mut i = 0;
    let mut j = 0;
    while j < count {
        let n = (count - j).min(BLOCK as u32) as usize;
        for l in 0..n {
            let s = (offset + (j + l as u32) as f64) * h;
            while i + 1 < segs.len() && segs[i + 1].start <= s {
                i += 1;
            }
            t[l] = to_distance(&segs[i], s);
            inv[l] = segs[i].inv;
        }
        let bad = dens.block(&t, n, &mut d);
        count_lookups(est, n, bad);
        for l in 0..n {
            visit(j + l as u32, t[l], d[l] as f64 * inv[l]);
        }
        j += n as u32;
    }
}

/// The checks every estimate of this family makes before any lookup, as the driver does:
/// `t_max` (NaN or negative is invalid), the curve's distances, then the segments.
/// `Err` carries the estimate to return as is.
pub(crate) fn prepare<M: Medium + ?Sized>(
    medium: &M,
    ray: &Ray,
    t_max: f32,
    curve: Option<(&[f32], usize)>,
    by_length: bool,
) -> Result<ControlTable, Estimate> {
    if !(t_max >= 0.0) {
        return Err(Estimate::invalid(InputError::InvalidTMax));
    }
    if let Some((distances, out_len)) = curve
        && !check_distances(distances, out_len, t_max)
    {
        return Err(Estimate::invalid(InputError::InvalidCurveDistances));
    }
    ControlTable::build(medium, ray, t_max, by_length).map_err(|status| Estimate {
        status,
        ..Estimate::empty()
    })
}

/// The estimate of a ray whose control depth is 0: transmittance exactly 1, at no cost.
pub(crate) fn transparent(out: Option<&mut [f32]>) -> Estimate {
    if let Some(out) = out {
        out.fill(1.0);
    }
    Estimate {
        value: 1.0,
        ..Estimate::empty()
    }
}

/// Set `value` and flag an estimate that is not finite as `Overflow` (unless another status
/// was already set).
#[inline(always)]
pub(crate) fn finish(est: &mut Estimate, value: f64) {
    est.value = value as f32;
    if !est.value.is_finite() && matches!(est.status, Status::Complete | Status::BudgetExhausted) {
        est.status = Status::Overflow;
    }
}

/// Where a curve distance `d` stands against a sample at distance `t`: `true` when the
/// sample lies before `d` and so counts for `T(d)`. Every sample counts at `d >= t_max`, so
/// that the curve's value there is the estimate itself.
#[inline(always)]
pub(crate) fn counts_for(t: f32, d: f32, t_max: f32) -> bool {
    t < d || d >= t_max
}

/// The estimators of this family, written once over [`Densities`]: the power series and
/// ray marching. [`marching_estimator!`] turns one into a
/// [`TransmittanceEstimator`]: `estimate` and
/// `estimate_curve` prepare the [`ControlTable`] and call [`march`](Self::march) with
/// [`ScalarDensities`]; `estimate_jobs` calls the same `march` with [`LaneDensities`]
/// ([`marching_jobs`]).
pub(crate) trait Marching: Sync {
    /// `false` when no lookups can be evaluated together (each depends on the sample before
    /// it): the batched form is then the scalar estimate per job.
    const LANES: bool;

    /// `true` when the coordinate is the covered length, `false` for the control depth.
    fn by_length(&self) -> bool;

    /// One estimate over `[0, t_max]` of `ray` (`t_max` valid, the curve's distances
    /// checked), on the segments of `table`, with densities from `dens` (along `ray`).
    /// Everything that runs on the lanes must be `#[inline(always)]`, so implementations
    /// are too.
    #[allow(clippy::too_many_arguments)]
    fn march<M: Medium + ?Sized, D: Densities, R: Rng + ?Sized>(
        &self,
        medium: &M,
        dens: &D,
        ray: &Ray,
        t_max: f32,
        table: &ControlTable,
        curve: Option<(&[f32], &mut [f32])>,
        rng: &mut R,
    ) -> Estimate;
}

/// The scalar estimate (and curve) of a [`Marching`] estimator.
#[inline]
pub(crate) fn estimate<E: Marching, M: Medium + ?Sized, R: Rng + ?Sized>(
    e: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    curve: Option<(&[f32], &mut [f32])>,
    rng: &mut R,
) -> Estimate {
    let check = curve.as_ref().map(|(d, o)| (*d, o.len()));
    match prepare(medium, ray, t_max, check, e.by_length()) {
        Ok(table) => e.march(
            medium,
            &ScalarDensities::new(medium, ray),
            ray,
            t_max,
            &table,
            curve,
            rng,
        ),
        Err(est) => est,
    }
}

/// The batched form of a [`Marching`] estimator: each job on its own stream, as
/// [`scalar_jobs`](crate::batch::scalar_jobs) runs it, with its blocks of lookups on 16
/// lanes at the jobs' SIMD level, dispatched here once per batch. When every job estimates
/// the same segment ([`Jobs::common_segment`]) its [`ControlTable`] is built once: the
/// [`Medium`] contract makes the segments the same every time.
pub(crate) fn marching_jobs<E, M>(e: &E, medium: &M, jobs: &Jobs<'_>, out: &mut [Estimate])
where
    E: Marching + TransmittanceEstimator,
    M: Medium + ?Sized,
{
    if !E::LANES {
        return crate::batch::scalar_jobs(e, medium, jobs, out);
    }
    let level = jobs.level();
    // The levels `track::lanes::run_jobs` compiles (SSE4.2 runs the SSE2 code).
    #[cfg(target_arch = "x86_64")]
    {
        if let Some(t) = level.as_avx512() {
            return t.vectorize(
                #[inline(always)]
                || lane_jobs(t, e, medium, jobs, out),
            );
        }
        if let Some(t) = level.as_avx2() {
            return t.vectorize(
                #[inline(always)]
                || lane_jobs(t, e, medium, jobs, out),
            );
        }
        match level
            .as_sse2()
            .or(fearless_simd::Level::baseline().as_sse2())
        {
            Some(t) => t.vectorize(
                #[inline(always)]
                || lane_jobs(t, e, medium, jobs, out),
            ),
            // x86-64 always has SSE2; this is only for completeness.
            None => crate::batch::scalar_jobs(e, medium, jobs, out),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    fearless_simd::dispatch!(level, simd => lane_jobs(simd, e, medium, jobs, out))
}

#[inline(always)]
fn lane_jobs<S: Simd, E: Marching, M: Medium + ?Sized>(
    simd: S,
    e: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [Estimate],
) {
    let shared = jobs
        .common_segment()
        .map(|(ray, t_max)| prepare(medium, &ray, t_max, None, e.by_length()));
    for (i, o) in out.iter_mut().enumerate().take(jobs.len()) {
        let job = jobs.get(i);
        let own;
        let table = match &shared {
            Some(table) => table,
            None => {
                own = prepare(medium, &job.ray, job.t_max, None, e.by_length());
                &own
            }
        };
        *o = match table {
            Ok(table) => e.march(
                medium,
                &LaneDensities::new(simd, medium, &job.ray),
                &job.ray,
                job.t_max,
                table,
                None,
                &mut job.rng(),
            ),
            Err(est) => *est,
        };
    }
}

/// Implements [`TransmittanceEstimator`] for a [`Marching`]
/// estimator.
macro_rules! marching_estimator {
    ($t:ty) => {
        impl $crate::TransmittanceEstimator for $t {
            #[inline]
            fn estimate<M: $crate::Medium + ?Sized, R: rand::Rng + ?Sized>(
                &self,
                medium: &M,
                ray: &$crate::Ray,
                t_max: f32,
                rng: &mut R,
            ) -> $crate::Estimate {
                $crate::track::ray_marching::estimate(self, medium, ray, t_max, None, rng)
            }

            #[inline]
            fn estimate_curve<M: $crate::Medium + ?Sized, R: rand::Rng + ?Sized>(
                &self,
                medium: &M,
                ray: &$crate::Ray,
                t_max: f32,
                distances: &[f32],
                out: &mut [f32],
                rng: &mut R,
            ) -> $crate::Estimate {
                $crate::track::ray_marching::estimate(
                    self,
                    medium,
                    ray,
                    t_max,
                    Some((distances, out)),
                    rng,
                )
            }

            /// Each job on its own stream, its independent lookups 16 at a time on SIMD
            /// lanes (see [`batch`](crate::batch)).
            #[inline]
            fn estimate_jobs<M: $crate::Medium + ?Sized>(
                &self,
                medium: &M,
                jobs: &$crate::batch::Jobs<'_>,
                out: &mut [$crate::Estimate],
            ) {
                $crate::track::ray_marching::marching_jobs(self, medium, jobs, out)
            }
        }
    };
}
pub(crate) use marching_estimator;
