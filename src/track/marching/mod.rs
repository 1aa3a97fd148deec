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
//! time ([`comb_sums`], [`Densities::block`]). The power series consume theirs in order. A
//! comb is placed and summed in lanes as well ([`Densities::comb_add`]): on a block of
//! points that one majorant segment holds, the lanes compute the points in `f64` with the
//! scalar path's operations, so the same points; point `j`'s integrand goes to lane
//! accumulator `j mod 16` (`j mod 2^J` for a deep debiased level), and the accumulators
//! are folded in a fixed order at the end ([`fold`]). The scalar path forms the same
//! per-lane sums in the same order, so the sums are the same on both paths: where the
//! medium's lane density is bitwise its scalar one (homogeneous, ramp, voxel grid) the two
//! paths give bitwise the same estimates from the same stream; elsewhere they differ by
//! the lanes' few ulps ([`math`](crate::simd::math)). (The lane sums round differently
//! from the running sum over the points that this crate used before; the change is
//! rounding only, not in expectation.) Each job of a batch draws from its own stream
//! ([`Job::rng`](crate::batch::Job::rng)), as the scalar engine does, and lookups and
//! invalid densities are counted by the shared code, the same on both paths.
//!
//! Segments of majorant 0 are vacuum and skipped. An infinite segment (from
//! `t_max = f32::INFINITY` on an unbounded medium) with a positive majorant has an infinite
//! extent that no comb can cover: the estimate is then
//! `Status::InvalidInput(InputError::InvalidTMax)`, at no cost.

mod debiased_ray_marching;
mod power_series;
mod unbiased_ray_marching;

pub use debiased_ray_marching::DebiasedRayMarching;
pub use power_series::{PowerSeriesCmf, PowerSeriesCumulative};
pub use unbiased_ray_marching::UnbiasedRayMarching;

use crate::error::InputError;
use crate::track::walk::{
    self, Along, Density, Invalid, Jobs, LaneJobs, RayLanes, check_input, sanitise, segments,
};
use crate::track::{Estimate, Status};
use crate::{Medium, Ray, SegmentUse};
use fearless_simd::{
    Select, Simd, SimdBase, SimdFrom, SimdMask, SimdNarrow, SimdWiden, f32x16, f64x8, mask32x16,
};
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
    /// [`Marching::sizing`] of `tau_c`, set by [`prepare_for`] (0 otherwise).
    size: u32,
}

impl ControlTable {
    /// An empty table.
    #[inline(always)]
    pub(crate) fn empty() -> ControlTable {
        ControlTable {
            inline: [ControlSegment::default(); INLINE],
            len: 0,
            spill: Vec::new(),
            total: 0.0,
            control: 0.0,
            size: 0,
        }
    }

    /// Walk `medium`'s segments over `[0, t_max]` of `ray` (`t_max` already validated) into
    /// this empty table (the caller's: it is a few hundred bytes, and the scalar path
    /// builds one per estimate), as the medium gives them for `use_`
    /// ([`Medium::majorants_for`]). The coordinate is the control depth, or with `by_length`
    /// the length covered by the positive-majorant segments (ray marching uniform in `t`,
    /// skipping vacuum; the integrand is then `mu` itself).
    ///
    /// Errors with the status the estimate must report: `InvalidMedium` for an invalid or
    /// out-of-order segment (checked as the driver does), `InvalidInput(InvalidTMax)` for an
    /// infinite segment with a positive majorant.
    #[inline]
    fn fill<M: Medium + ?Sized>(
        &mut self,
        medium: &M,
        ray: &Ray,
        t_max: f32,
        by_length: bool,
        use_: SegmentUse,
    ) -> Result<(), Status> {
        for piece in segments(medium, ray, t_max, use_) {
            let (seg, t0, t1) = piece.map_err(|Invalid| Status::InvalidMedium)?;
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
                start: self.total,
                inv: 1.0 / weight,
            };
            self.push(c);
            self.total += weight * len;
            self.control += seg.majorant as f64 * len;
        }
        Ok(())
    }

    /// Empty the table, keeping its spill's allocation.
    #[inline]
    pub(crate) fn clear(&mut self) {
        self.len = 0;
        self.spill.clear();
        self.total = 0.0;
        self.control = 0.0;
        self.size = 0;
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

    /// The estimator's [`Marching::sizing`] of [`depth`](Self::depth), when the table comes
    /// from [`prepare_for`] and the depth is positive.
    #[inline(always)]
    pub(crate) fn size(&self) -> u32 {
        self.size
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
/// then `p` to `2^-53`, where the 24-bit [`uniform`](crate::simd::uniform) would round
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
    /// The densities at `t[..n]` (`n` in `1..=BLOCK`) into `out[..n]` (`out[n..]` left as
    /// it was, or 0), and the bitmask of the points whose density was invalid.
    fn block(&self, t: &[f32; BLOCK], n: usize, out: &mut [f32; BLOCK]) -> u32;

    /// The density at one distance, and whether it was invalid: the lookups that depend on
    /// the one before (the power series' roulettes).
    fn one(&self, t: f32) -> (f32, bool);

    /// Add the integrands (sanitised density times `c.inv`) of the points `j..j + n` (`n`
    /// in `1..=BLOCK`) of `comb`, all inside segment `c`, to `acc`: point `j + l` to
    /// `acc[l]`. Returns the bitmask of the invalid densities. Point by point here
    /// ([`comb_point`]); the lanes compute the same values 16 at a time.
    #[inline(always)]
    fn comb_add(
        &self,
        c: &ControlSegment,
        comb: &Comb,
        j: u32,
        n: usize,
        acc: &mut [f64; BLOCK],
    ) -> u32 {
        // Three loops: the placement and the sums vectorise, the lookups do not (fused,
        // the compiler vectorises all three badly).
        let mut t = [0.0f32; BLOCK];
        for (l, t) in t.iter_mut().enumerate().take(n) {
            *t = comb_point(c, comb, j + l as u32);
        }
        // `block` leaves `d[n..]` at 0, so those lanes add 0.
        let mut d = [0.0f32; BLOCK];
        let bad = self.block(&t, n, &mut d);
        for (a, d) in acc.iter_mut().zip(d) {
            *a += d as f64 * c.inv;
        }
        bad
    }

    /// The same points' distances into `t[..n]` and integrands into `r[..n]`, for a curve,
    /// which consumes them one at a time.
    #[inline(always)]
    fn comb_block(
        &self,
        c: &ControlSegment,
        comb: &Comb,
        j: u32,
        n: usize,
        t: &mut [f32; BLOCK],
        r: &mut [f64; BLOCK],
    ) -> u32 {
        let mut bad = 0;
        for l in 0..n {
            t[l] = comb_point(c, comb, j + l as u32);
            let (d, invalid) = self.one(t[l]);
            r[l] = d as f64 * c.inv;
            bad |= (invalid as u32) << l;
        }
        bad
    }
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
        sanitise(self.ray.density(self.medium, t, true))
    }
}

/// [`Densities`] by [`Medium::density_lanes`], a block of up to 16 points in one call; the
/// points are `origin + dir * t` in the lanes, as [`Ray::at`] computes them (the same
/// products and sums, so the same points). Single lookups ([`Densities::one`]) call
/// [`Medium::density`]: one point gains nothing from the lanes.
pub(crate) struct LaneDensities<'a, S: Simd, M: ?Sized> {
    medium: &'a M,
    ray: Ray,
    lanes: RayLanes<S>,
}

impl<'a, S: Simd, M: Medium + ?Sized> LaneDensities<'a, S, M> {
    #[inline(always)]
    pub(crate) fn new(simd: S, medium: &'a M, ray: &Ray) -> Self {
        LaneDensities {
            medium,
            ray: *ray,
            lanes: RayLanes::splat(simd, ray),
        }
    }

    /// The sanitised densities at `t` (lanes outside `used` are 0) and the bitmask of the
    /// used lanes whose density was invalid.
    #[inline(always)]
    fn lanes(&self, t: f32x16<S>, used: u64) -> (f32x16<S>, u32) {
        let simd = t.simd;
        let used = mask32x16::from_bitmask(simd, used);
        let raw = self.lanes.density(self.medium, t, used);
        // As `sanitise`: in [0, inf), else 0 and reported.
        let bad = raw.invalid() & used;
        let d = (used & !bad).select(raw, f32x16::splat(simd, 0.0));
        (d, bad.to_bitmask() as u32)
    }
}

impl<S: Simd, M: Medium + ?Sized> Densities for LaneDensities<'_, S, M> {
    #[inline(always)]
    fn block(&self, t: &[f32; BLOCK], n: usize, out: &mut [f32; BLOCK]) -> u32 {
        let simd = self.lanes.origin.x.simd;
        let (d, bad) = self.lanes(f32x16::simd_from(simd, *t), (1u64 << n) - 1);
        *out = d.into();
        bad
    }

    #[inline(always)]
    fn one(&self, t: f32) -> (f32, bool) {
        sanitise(self.ray.density(self.medium, t, true))
    }

    /// [`comb_point`]'s products and sums on two `f64x8` (IEEE operations, correctly
    /// rounded, unfused, and the narrowing rounds to nearest as `as f32` does), so the same
    /// points and integrands as the scalar loop. The lanes past `n` add 0, which leaves
    /// their sums as they were (never `-0`: the sums start at `+0` and the integrands are
    /// not negative).
    #[inline(always)]
    fn comb_add(
        &self,
        c: &ControlSegment,
        comb: &Comb,
        j: u32,
        n: usize,
        acc: &mut [f64; BLOCK],
    ) -> u32 {
        let simd = self.lanes.origin.x.simd;
        let t = comb_lanes(simd, c, comb, j);
        let (d, bad) = self.lanes(t, (1u64 << n) - 1);
        let (dl, dh) = d.widen();
        let inv = f64x8::splat(simd, c.inv);
        let (al, ah) = acc.split_at_mut(8);
        (f64x8::from_slice(simd, al) + dl * inv).store_slice(al);
        (f64x8::from_slice(simd, ah) + dh * inv).store_slice(ah);
        bad
    }
}

/// The distances of the comb points `j..j + 16` inside segment `c`: [`comb_point`]'s
/// products and sums on two `f64x8` (IEEE operations, correctly rounded, unfused, and the
/// narrowing rounds to nearest as `as f32` does), so bitwise the scalar points. The lanes
/// past the comb's end hold points of the segment too (clamped into it).
#[inline(always)]
pub(crate) fn comb_lanes<S: Simd>(simd: S, c: &ControlSegment, comb: &Comb, j: u32) -> f32x16<S> {
    let splat = |x: f64| f64x8::splat(simd, x);
    // `j + l` is exact, so the offset is added once, as in `Comb::at`.
    let lo = splat(j as f64) + f64x8::simd_from(simd, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    let hi =
        splat(j as f64) + f64x8::simd_from(simd, [8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0]);
    let (offset, h) = (splat(comb.offset), splat(comb.h));
    let (start, inv, t0) = (splat(c.start), splat(c.inv), splat(c.t0 as f64));
    let at = |k: f64x8<S>| t0 + ((offset + k) * h - start) * inv;
    at(lo)
        .narrow(at(hi))
        .max(f32x16::splat(simd, c.t0))
        .min(f32x16::splat(simd, c.t1))
}

/// Count `n` lookups of which those in the bitmask `bad` were invalid.
#[inline(always)]
pub(crate) fn count_lookups(est: &mut Estimate, n: usize, bad: u32) {
    est.lookups += n as u32;
    est.invalid_densities += bad.count_ones();
}

/// A jittered comb's placement: the points `s_j = (offset + j) h` of the coordinate.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Comb {
    /// The jitter, in `[0, 1)`.
    pub offset: f64,
    /// The spacing, `extent / count`.
    pub h: f64,
}

impl Comb {
    /// The coordinate of point `j`.
    #[inline(always)]
    fn at(&self, j: u32) -> f64 {
        (self.offset + j as f64) * self.h
    }
}

/// The distance of comb point `j`, inside segment `c` that holds it. The lanes
/// ([`LaneDensities::comb_add`]) compute the same products and sums.
#[inline(always)]
pub(crate) fn comb_point(c: &ControlSegment, comb: &Comb, j: u32) -> f32 {
    to_distance(c, comb.at(j))
}

/// The jittered comb of `count` points `s_j = (offset + j) extent / count`, `j = 0..count`
/// (`offset` in `[0, 1)`), in increasing `t`, summed in lanes: the integrand of point `j`
/// (the sanitised density times the segment's `1 / weight`: `mu / mubar` in the control
/// coordinate, `mu` in the length coordinate) is added to `acc[j mod acc.len()]`
/// (`acc.len()` a power of two, at least [`BLOCK`]). Every point is a lookup, counted in
/// `est`. For a curve, `record(q, acc)` is called for each of the `distances` (checked)
/// with the sums of the points before `distances[q]`.
///
/// The lanes are then folded in a fixed order ([`fold`], [`lane_sum`]): that order is the
/// same whatever `D`, and no dependency chain runs through every point (the lanes add a
/// block of 16 points with two vector sums, the scalar path with independent ones).
///
/// A block of [`BLOCK`] points that one segment holds (all of them on a ray of one
/// segment) is placed by [`Densities::comb_add`], in lanes on the SIMD path; a block across
/// segment boundaries is placed point by point, walking the segments alongside the comb,
/// so that a comb costs `O(count + segments)`. The two placements give the same points, so
/// the choice does not change the sums.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn comb_sums<D: Densities, A: AsMut<[f64]> + ?Sized>(
    table: &ControlTable,
    dens: &D,
    offset: f64,
    count: u32,
    est: &mut Estimate,
    acc: &mut A,
    distances: &[f32],
    t_max: f32,
    mut record: impl FnMut(usize, &A),
) {
    let segs = table.segments();
    let comb = Comb {
        offset,
        h: table.extent() / count as f64,
    };
    let wrap = acc.as_mut().len() - 1;
    let (mut t, mut r, mut d) = ([0.0f32; BLOCK], [0.0f64; BLOCK], [0.0f32; BLOCK]);
    let mut inv = [0.0f64; BLOCK];
    let (mut i, mut j, mut q) = (0, 0, 0);
    while j < count {
        let n = (count - j).min(BLOCK as u32) as usize;
        let first = comb.at(j);
        while i + 1 < segs.len() && segs[i + 1].start <= first {
            i += 1;
        }
        let whole = i + 1 == segs.len() || comb.at(j + n as u32 - 1) < segs[i + 1].start;
        // `j` is a multiple of BLOCK; saying so makes `off` 0 for 16 lanes, kept in registers.
        let off = j as usize & wrap & !(BLOCK - 1);
        let bad = if whole && distances.is_empty() {
            dens.comb_add(&segs[i], &comb, j, n, lanes_at(acc.as_mut(), off))
        } else if whole {
            let bad = dens.comb_block(&segs[i], &comb, j, n, &mut t, &mut r);
            for l in 0..n {
                while q < distances.len() && !counts_for(t[l], distances[q], t_max) {
                    record(q, acc);
                    q += 1;
                }
                acc.as_mut()[off + l] += r[l];
            }
            bad
        } else {
            for l in 0..n {
                let s = comb.at(j + l as u32);
                while i + 1 < segs.len() && segs[i + 1].start <= s {
                    i += 1;
                }
                t[l] = to_distance(&segs[i], s);
                inv[l] = segs[i].inv;
            }
            let bad = dens.block(&t, n, &mut d);
            for l in 0..n {
                while q < distances.len() && !counts_for(t[l], distances[q], t_max) {
                    record(q, acc);
                    q += 1;
                }
                lanes_at(acc.as_mut(), off)[l] += d[l] as f64 * inv[l];
            }
            bad
        };
        count_lookups(est, n, bad);
        j += n as u32;
    }
    for q in q..distances.len() {
        record(q, acc);
    }
}

/// The 16 accumulators from `off` (a multiple of [`BLOCK`]).
#[inline(always)]
fn lanes_at(acc: &mut [f64], off: usize) -> &mut [f64; BLOCK] {
    acc[off..]
        .first_chunk_mut::<BLOCK>()
        .expect("the accumulators are a multiple of BLOCK long")
}

/// Fold the lane accumulators `v` (a power-of-two length) of a comb of `count` points down
/// to its first `width` entries by halving: `v[l] += v[l + w]` for
/// `w = len / 2, len / 4, ..., width`. Then `v[c]` sums the lanes `c mod width`: the fixed
/// order in which the comb's sums are formed, on both paths.
///
/// The lanes from `count` on hold `+0` (the sums start at `+0` and the integrands are not
/// negative, so no lane is ever `-0`), and adding `+0` leaves a sum bitwise as it was: the
/// halvings that only add such lanes are skipped, a short comb folds only its own lanes.
#[inline(always)]
pub(crate) fn fold(v: &mut [f64], count: u32, width: usize) {
    let mut w = v.len().min((count as usize).next_power_of_two());
    while w > width {
        w /= 2;
        let (low, high) = v.split_at_mut(w);
        for (a, b) in low.iter_mut().zip(&high[..w]) {
            *a += *b;
        }
    }
}

/// The sum of the 16 lane accumulators of a comb of `count` points, in [`fold`]'s order
/// (unrolled: the lengths are constants).
#[inline(always)]
pub(crate) fn lane_sum(acc: &[f64; BLOCK], count: u32) -> f64 {
    let mut v = *acc;
    let used = (count as usize).min(BLOCK);
    for w in [8, 4, 2, 1] {
        if used > w {
            for l in 0..w {
                v[l] += v[l + w];
            }
        }
    }
    v[0]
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
    use_: SegmentUse,
) -> Result<ControlTable, Estimate> {
    let mut table = ControlTable::empty();
    prepare_into(&mut table, medium, ray, t_max, curve, by_length, use_)?;
    Ok(table)
}

/// [`prepare`] into `table` (empty).
#[inline(always)]
fn prepare_into<M: Medium + ?Sized>(
    table: &mut ControlTable,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    curve: Option<(&[f32], usize)>,
    by_length: bool,
    use_: SegmentUse,
) -> Result<(), Estimate> {
    check_input(t_max, curve).map_err(Estimate::invalid)?;
    table
        .fill(medium, ray, t_max, by_length, use_)
        .map_err(|status| Estimate {
            status,
            ..Estimate::empty()
        })
}

/// [`prepare`] for estimator `e` into `table` (empty), with its [`Marching::sizing`] (when
/// the control depth is positive): the table of a segment all the jobs of a batch share is
/// prepared once, so the sizing is too.
#[inline]
pub(crate) fn prepare_for<E: Marching, M: Medium + ?Sized>(
    e: &E,
    table: &mut ControlTable,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    curve: Option<(&[f32], usize)>,
) -> Result<(), Estimate> {
    prepare_into(table, medium, ray, t_max, curve, e.by_length(), E::USE)?;
    if table.depth() > 0.0 {
        table.size = e.sizing(table.depth());
    }
    Ok(())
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

    /// What the estimator uses the segments for ([`Medium::majorants_for`]): ray marching's
    /// comb wants [`SegmentUse::Control`], the power series [`SegmentUse::PowerSeries`].
    const USE: SegmentUse = SegmentUse::Control;

    /// `true` when the coordinate is the covered length, `false` for the control depth.
    fn by_length(&self) -> bool;

    /// What the estimator derives from the control depth `tau_c > 0` alone (ray marching's
    /// comb size), read back by `march` as [`ControlTable::size`]: computed with the table,
    /// so once per batch when the jobs share a segment. 0 for an estimator that needs none.
    #[inline]
    fn sizing(&self, tau_c: f64) -> u32 {
        let _ = tau_c;
        0
    }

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
    let mut table = ControlTable::empty();
    match prepare_for(e, &mut table, medium, ray, t_max, check) {
        Ok(()) => e.march(
            medium,
            &ScalarDensities::new(medium, ray),
            ray,
            t_max,
            &table,
            curve,
            rng,
        ),
        Err(est) => {
            // A medium found invalid mid-walk still gets a whole curve, as the trackers
            // give it: every point the estimate's value (bad input leaves `out` alone).
            if let (Some((_, out)), Status::InvalidMedium) = (curve, est.status) {
                out.fill(est.value);
            }
            est
        }
    }
}

/// The batched form of a [`Marching`] estimator: each job on its own stream, as
/// [`scalar_jobs`](walk::scalar_jobs) runs it, with its blocks of lookups on 16
/// lanes at the jobs' SIMD level, dispatched here once per batch. When every job estimates
/// the same segment ([`Jobs::common_segment`]) its [`ControlTable`] is built once: the
/// [`Medium`] contract makes the segments the same every time.
pub(crate) fn marching_jobs<E, M>(e: &E, medium: &M, jobs: &Jobs<'_>, out: &mut [Estimate])
where
    E: Marching + LaneJobs,
    M: Medium + ?Sized,
{
    if !E::LANES {
        return walk::scalar_jobs(e, medium, jobs, out);
    }
    walk::dispatch(e, medium, jobs, out)
}

/// The jobs of a batch on the lanes of `simd` ([`LaneJobs::lane_jobs`]).
#[inline(always)]
pub(crate) fn lane_jobs<S: Simd, E: Marching, M: Medium + ?Sized>(
    simd: S,
    e: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [Estimate],
) {
    let shared = jobs.common_segment().map(|(ray, t_max)| {
        let mut table = ControlTable::empty();
        prepare_for(e, &mut table, medium, &ray, t_max, None).map(|()| table)
    });
    // Rebuilt in place for each job of a wavefront: a spilled walk keeps its `Vec`.
    let mut own = ControlTable::empty();
    for (i, o) in out.iter_mut().enumerate().take(jobs.len()) {
        let job = jobs.get(i);
        let table = match &shared {
            Some(table) => table.as_ref().map_err(|est| *est),
            None => {
                own.clear();
                prepare_for(e, &mut own, medium, &job.ray, job.t_max, None).map(|()| &own)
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
            Err(est) => est,
        };
    }
}

/// Implements [`TransmittanceEstimator`] and [`LaneJobs`] for a [`Marching`] estimator.
macro_rules! marching_estimator {
    ($t:ty) => {
        $crate::track::family_estimator!(
            $t,
            $crate::track::marching::estimate,
            $crate::track::marching::marching_jobs,
            $crate::track::marching::lane_jobs,
            "Each job on its own stream, its independent lookups 16 at a time on SIMD lanes \
             (see [`batch`](crate::batch))."
        );
    };
}
pub(crate) use marching_estimator;

#[cfg(test)]
mod tests {
    //! The fixed summation order of the comb sums.
    use super::{BLOCK, fold, lane_sum};
    use rand::{RngExt, SeedableRng};

    #[test]
    fn fold_sums_the_lanes_of_each_residue() {
        // Integers: every sum is exact, so the result says which lanes went where.
        let v0: Vec<f64> = (0..32).map(|i| (1u64 << i) as f64).collect();
        for width in [1, 2, 4, 8, 16] {
            let mut v = v0.clone();
            fold(&mut v, 32, width);
            for (c, &got) in v.iter().enumerate().take(width) {
                let want: f64 = (c..32).step_by(width).map(|i| v0[i]).sum();
                assert_eq!(got, want, "width {width}, residue {c}");
            }
        }
    }

    #[test]
    fn fold_of_a_short_comb_adds_only_its_own_lanes() {
        // Lanes from `count` on hold +0; a comb of 3 points in 32 accumulators folds 4 down.
        let mut v = vec![0.0f64; 32];
        v[..3].copy_from_slice(&[1.0, 2.0, 4.0]);
        v[20] = 1e9; // never reached: the halvings stop at next_power_of_two(3) = 4 lanes
        fold(&mut v, 3, 1);
        assert_eq!(v[0], 7.0);
    }

    #[test]
    fn lane_sum_is_fold_bit_for_bit() {
        // The scalar and lane paths must form the comb sums in the same order; inexact
        // values make any other order show in the last bits.
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        for count in 1..=40u32 {
            let mut acc = [0.0f64; BLOCK];
            for (l, a) in acc.iter_mut().enumerate() {
                if l < count as usize {
                    *a = rng.random::<f64>() * 10f64.powi(rng.random_range(-3..4));
                }
            }
            let mut v = acc.to_vec();
            fold(&mut v, count, 1);
            assert_eq!(
                lane_sum(&acc, count).to_bits(),
                v[0].to_bits(),
                "count {count}"
            );
        }
    }
}
