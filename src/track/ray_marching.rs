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
//! Segments of majorant 0 are vacuum and skipped. An infinite segment (from
//! `t_max = f32::INFINITY` on an unbounded medium) with a positive majorant has an infinite
//! extent that no comb can cover: the estimate is then
//! `Status::InvalidInput(InputError::InvalidTMax)`, at no cost.

use super::driver::{check_distances, sanitise};
use super::{Estimate, Status};
use crate::error::InputError;
use crate::{Medium, Ray};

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

    /// Visit the `count` points `s_j = (offset + j) extent / count`, `j = 0..count`, of a
    /// jittered comb (`offset` in `[0, 1)`), in increasing `t`: `visit(j, t, segment)`.
    ///
    /// The segments are walked alongside the comb, so a comb costs `O(count + segments)`.
    #[inline]
    pub(crate) fn comb(
        &self,
        offset: f64,
        count: u32,
        mut visit: impl FnMut(u32, f32, &ControlSegment),
    ) {
        let segs = self.segments();
        let h = self.total / count as f64;
        let mut i = 0;
        for j in 0..count {
            let s = (offset + j as f64) * h;
            while i + 1 < segs.len() && segs[i + 1].start <= s {
                i += 1;
            }
            visit(j, to_distance(&segs[i], s), &segs[i]);
        }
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

/// Look the density up at distance `t` and return the integrand there (`mu / mubar` in the
/// control coordinate, `mu` in the length coordinate), counting the lookup
/// and sanitising the density as the driver does.
#[inline(always)]
pub(crate) fn ratio_at<M: Medium + ?Sized>(
    medium: &M,
    ray: &Ray,
    c: &ControlSegment,
    t: f32,
    est: &mut Estimate,
) -> f64 {
    let (d, invalid) = sanitise(medium.density(ray.at(t)));
    est.lookups += 1;
    est.invalid_densities += invalid as u32;
    d as f64 * c.inv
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
