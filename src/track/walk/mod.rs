//! The one walk over a ray's majorant segments that every estimator and the exact
//! reference share, and what every walk does the same way around it.
//!
//! [`Clip`] is the segment step: a segment that is not
//! [`MajorantSegment::is_valid`] or starts before the last one ended stops the walk with
//! [`Invalid`]; the rest is clipped to `t_max`, and a segment left empty is skipped.
//! [`segments`] is that step over a medium's whole walk; the SIMD lanes keep one `Clip`
//! per lane. Around the walk: the input checks ([`check_t_max`], [`check_input`]), the
//! density along a ray in the walks' arithmetic ([`Along`]) and as the walks use it
//! ([`sanitise`]), the final value ([`finish`]), and the jobs
//! of a batch ([`Jobs`], [`scalar_jobs`]) with the one dispatch of a batch onto its SIMD
//! level ([`dispatch`]).

mod jobs;

pub use jobs::{Job, Jobs, scalar_jobs};
pub(crate) use jobs::{LaneJobs, dispatch};

use crate::error::InputError;
use crate::simd::{Real, Vec3x16};
use crate::track::{Estimate, Status};
use crate::{MajorantSegment, Medium, Ray, SegmentUse};
use fearless_simd::{Simd, SimdBase, SimdFrom, f32x16, mask32x16};

/// A medium yielded a segment that is not valid or out of order: the walk stops there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Invalid;

/// Where a walk over the segments of `[0, t_max]` stands: the end of the last segment used.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Clip {
    covered: f32,
    t_max: f32,
}

impl Clip {
    /// A walk over `[0, t_max]` (`t_max` already checked), at its start.
    #[inline(always)]
    pub(crate) fn new(t_max: f32) -> Clip {
        Clip {
            covered: 0.0,
            t_max,
        }
    }

    /// The part `[t0, t1]` of `seg` the walk uses (`None` when clipping to `t_max` leaves
    /// it empty), or [`Invalid`] when `seg` is not valid or starts before the end of the
    /// last part used.
    #[inline(always)]
    pub(crate) fn clip(&mut self, seg: &MajorantSegment) -> Result<Option<(f32, f32)>, Invalid> {
        if !seg.is_valid() || seg.t_min < self.covered {
            return Err(Invalid);
        }
        let (t0, t1) = (seg.t_min, seg.t_max.min(self.t_max));
        if !(t1 > t0) {
            return Ok(None);
        }
        self.covered = t1;
        Ok(Some((t0, t1)))
    }
}

/// The non-empty parts `(segment, t0, t1)` of `medium`'s majorant segments for `use_` within
/// `[0, t_max]` of `ray` (`t_max` already checked), in order, each step by [`Clip`]; an
/// invalid or out-of-order segment yields `Err(Invalid)`, after which the walk ends.
#[inline(always)]
pub(crate) fn segments<'m, M: Medium + ?Sized>(
    medium: &'m M,
    ray: &Ray,
    t_max: f32,
    use_: SegmentUse,
) -> impl Iterator<Item = Result<(MajorantSegment, f32, f32), Invalid>> + 'm {
    let mut clip = Clip::new(t_max);
    let mut walk = Some(medium.majorants_for(ray, t_max, use_));
    core::iter::from_fn(move || {
        loop {
            let seg = walk.as_mut()?.next()?;
            match clip.clip(&seg) {
                Ok(Some((t0, t1))) => return Some(Ok((seg, t0, t1))),
                Ok(None) => continue,
                Err(e) => {
                    walk = None;
                    return Some(Err(e));
                }
            }
        }
    })
}

/// Check the end of a walk: NaN or negative is [`InputError::InvalidTMax`].
#[inline(always)]
pub(crate) fn check_t_max(t_max: f32) -> Result<(), InputError> {
    if t_max >= 0.0 {
        Ok(())
    } else {
        Err(InputError::InvalidTMax)
    }
}

/// The checks every estimate makes before any lookup: `t_max`, then a curve's distances
/// (`distances` and the output's length): sorted, not NaN, within `[0, t_max]`, as many
/// as outputs.
#[inline(always)]
pub(crate) fn check_input(t_max: f32, curve: Option<(&[f32], usize)>) -> Result<(), InputError> {
    check_t_max(t_max)?;
    match curve {
        Some((distances, out_len))
            if !(distances.len() == out_len
                && distances.iter().all(|&t| t >= 0.0 && t <= t_max)
                && distances.windows(2).all(|w| w[0] <= w[1])) =>
        {
            Err(InputError::InvalidCurveDistances)
        }
        _ => Ok(()),
    }
}

/// A density as the walks use it: NaN, infinite or negative becomes 0, and the lanes where
/// it did (`-0` is valid).
#[inline(always)]
pub(crate) fn sanitise<V: Density>(d: V) -> (V, V::Mask) {
    let bad = d.invalid();
    (V::select(bad, d.splat_like(0.0), d), bad)
}

/// The walks' test of a density, per lane ([`sanitise`]).
pub(crate) trait Density: Real {
    /// Per lane, whether `self` is NaN, infinite or negative (`-0` is valid): the
    /// complement of `d >= 0 && d < inf`.
    fn invalid(self) -> Self::Mask;
}

impl Density for f32 {
    #[inline(always)]
    fn invalid(self) -> bool {
        !(0.0..f32::INFINITY).contains(&self)
    }
}

/// On AVX-512 one classification instead of two comparisons and their AND.
impl<S: Simd> Density for f32x16<S> {
    #[inline(always)]
    fn invalid(self) -> mask32x16<S> {
        #[cfg(target_arch = "x86_64")]
        {
            fearless_simd::kernel!(
                #[inline(always)]
                fn classify(
                    token: Avx512,
                    d: core::arch::x86_64::__m512,
                ) -> core::arch::x86_64::__mmask16 {
                    // The classes quiet NaN (0x01), +inf (0x08), -inf (0x10), negative
                    // finite nonzero (0x40, subnormals included) and signalling NaN (0x80).
                    core::arch::x86_64::_mm512_fpclass_ps_mask::<0xD9>(d)
                }
            );
            if let Some(t) = self.simd.level().as_avx512() {
                return mask32x16::simd_from(self.simd, classify(t, self.into()));
            }
        }
        !(self.simd_ge(0.0) & self.simd_lt(f32::INFINITY))
    }
}

/// A ray in a walk's arithmetic: a [`Ray`] for the scalar walks, [`RayLanes`] for the
/// lanes.
pub(crate) trait Along<V: Real> {
    /// The medium's density (raw, not sanitised) at distance `t` along the ray, in the
    /// lanes `used` (the others are whatever the medium gives).
    fn density<M: Medium + ?Sized>(&self, medium: &M, t: V, used: V::Mask) -> V;
}

impl Along<f32> for Ray {
    #[inline(always)]
    fn density<M: Medium + ?Sized>(&self, medium: &M, t: f32, _: bool) -> f32 {
        medium.density(self.at(t))
    }
}

/// Rays on 16 lanes, one per lane (the lane walk's jobs), or one in every lane.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RayLanes<S: Simd> {
    /// The origins.
    pub origin: Vec3x16<S>,
    /// The unit directions.
    pub dir: Vec3x16<S>,
}

impl<S: Simd> RayLanes<S> {
    /// `ray` in every lane.
    #[inline(always)]
    pub(crate) fn splat(simd: S, ray: &Ray) -> RayLanes<S> {
        RayLanes {
            origin: Vec3x16::splat(simd, ray.origin()),
            dir: Vec3x16::splat(simd, ray.dir()),
        }
    }
}

/// The points are `origin + dir * t` in the lanes, as [`Ray::at`] computes them (the same
/// products and sums, so the same points).
impl<S: Simd> Along<f32x16<S>> for RayLanes<S> {
    #[inline(always)]
    fn density<M: Medium + ?Sized>(
        &self,
        medium: &M,
        t: f32x16<S>,
        used: mask32x16<S>,
    ) -> f32x16<S> {
        let (o, d) = (&self.origin, &self.dir);
        let p = Vec3x16 {
            x: o.x + d.x * t,
            y: o.y + d.y * t,
            z: o.z + d.z * t,
        };
        medium.density_lanes(&p, used)
    }
}

/// Store the walk's final value, reporting `Status::Overflow` where it is not finite
/// (unless the walk already reported that its input or medium was invalid). A value beyond
/// `f32` overrides `PrecisionLost` too: a power series under a control far below the
/// density can both lose precision and leave `f32`'s range.
#[inline(always)]
pub(crate) fn finish(est: &mut Estimate, value: f32) {
    est.value = value;
    if !value.is_finite()
        && matches!(
            est.status,
            Status::Complete | Status::BudgetExhausted | Status::PrecisionLost
        )
    {
        est.status = Status::Overflow;
    }
}
