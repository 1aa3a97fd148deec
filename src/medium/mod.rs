//! Media: deterministic densities and majorant segments along rays.
//!
//! A [`Medium`] answers two questions and never draws a random number: the extinction
//! density at a point, and a piecewise-constant bound on it along a ray (the
//! [`MajorantSegment`]s). Trackers own all randomness; this split follows pbrt-v4's
//! `media.h`. Media of `N` densities per lookup (colour channels) are
//! [`ChromaticMedium`]s, opt-in beside these.

mod aabb;
mod chromatic;
mod homogeneous;
mod loosened;
mod procedural;
mod split;
mod vdb;
mod voxel;

pub use aabb::Aabb;
pub use chromatic::{
    Channel, ChannelMajorants, ChannelStack, ChromaticField, ChromaticHomogeneous, ChromaticMedium,
    ChromaticProcedural, ChromaticSegment, ChromaticVoxelGrid, Gray, GrayMajorants, StackMajorants,
    Tinted, TintedMajorants, TintedMedium, densities_per_lane,
};
pub use homogeneous::Homogeneous;
pub use loosened::{Loosened, LoosenedMajorants};
pub use procedural::{DensityField, Gaussian, Procedural, Ramp, Sin2, Step};
pub use split::{Split, SplitMajorants};
#[doc(hidden)]
pub use vdb::{
    __vdb_grid_names_for_tests, __vdb_read_for_tests, __vdb_read_vec3_for_tests, VdbReadForTests,
};
pub use vdb::{
    ChromaticVdbGrid, VdbError, VdbGrid, VdbMajorantKind, VdbMajorants, VdbRate, VdbRateLevel,
};
pub use voxel::{VolError, VoxelGrid, VoxelMajorants};

use crate::Ray;
use crate::simd::{Vec3x16, density_per_lane};
use fearless_simd::{Simd, f32x16, mask32x16};
use glam::Vec3;

/// One piece of the piecewise-constant majorant along a ray: over `t` in
/// `[t_min, t_max)` the density is bounded by `majorant` (for every [`SegmentUse`] but
/// [`SegmentUse::AnyRate`], under which `majorant` is a sampling rate that need not bound).
///
/// Each segment also carries a `control` density, a constant whose optical depth is known,
/// and a `residual` majorant, a bound on `|density - control|`: residual ratio tracking
/// samples collisions at rate `residual` and weighs them against `control`; the
/// power-series and ray-marching estimators use the segments' optical depths as their
/// control. Where a medium knows nothing better, `control = 0` and `residual = majorant`.
///
/// A segment with `majorant == 0` is vacuum to the null-collision trackers: no collision
/// is sampled there and nothing is looked up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MajorantSegment {
    /// Where the segment starts along the ray.
    pub t_min: f32,
    /// Where the segment ends along the ray (may be `f32::INFINITY`).
    pub t_max: f32,
    /// The bound on the density over the segment.
    pub majorant: f32,
    /// The control density (a constant with a known integral) over the segment.
    pub control: f32,
    /// The bound on `|density - control|` over the segment.
    pub residual: f32,
}

impl MajorantSegment {
    /// A segment with majorant `majorant`, control 0 and residual majorant `majorant`.
    #[inline(always)]
    pub fn new(t_min: f32, t_max: f32, majorant: f32) -> MajorantSegment {
        MajorantSegment {
            t_min,
            t_max,
            majorant,
            control: 0.0,
            residual: majorant,
        }
    }

    /// The same segment with control density `control` and, as a consequence, residual
    /// majorant `max(majorant - control, control)`, which bounds `|density - control|`
    /// whenever `0 <= density <= majorant`.
    #[inline(always)]
    pub fn with_control(self, control: f32) -> MajorantSegment {
        MajorantSegment {
            control,
            residual: (self.majorant - control).max(control),
            ..self
        }
    }

    /// The same segment with residual majorant `residual`.
    #[inline(always)]
    pub fn with_residual(self, residual: f32) -> MajorantSegment {
        MajorantSegment { residual, ..self }
    }

    /// `true` when every number is usable: `t_min <= t_max`, `t_min` finite, the three
    /// densities finite and `>= 0`.
    #[inline(always)]
    pub fn is_valid(&self) -> bool {
        let ok = |x: f32| x.is_finite() && x >= 0.0;
        self.t_min.is_finite()
            && !self.t_max.is_nan()
            && self.t_min <= self.t_max
            && ok(self.majorant)
            && ok(self.control)
            && ok(self.residual)
    }
}

/// What an estimator's walk uses the majorant segments for, so that a medium may give each
/// estimator the structure that suits it ([`Medium::majorants_for`]).
///
/// A tracker that samples free flights at the majorant wants a tight bound (its variance,
/// `T (1 - T)` for delta tracking, does not depend on the bound; its cost does); a
/// ratio-type tracker wants a loose, smooth rate (its variance falls as the rate rises, its
/// cost rises); residual ratio tracking wants a tight residual.
///
/// # The contract per use
///
/// For every use but [`AnyRate`](Self::AnyRate) ([`SegmentUse::bounds`] is `true`), the
/// structure a medium gives must bound the density as [`MajorantSegment`]'s fields say:
/// those uses only choose among valid bounds, and a density above the majorant (or
/// `|density - control|` above the residual) is counted as a violation
/// ([`Estimate::majorant_violations`](crate::Estimate)). Under
/// [`AnyRate`](Self::AnyRate) the segment's `majorant` is a *sampling rate* only: it must
/// be positive wherever the density is not 0 (a segment of rate 0, or a gap, must be
/// vacuum), and a density above it is not a violation and is not counted; `control` and
/// `residual` are not read. Any valid bound is also a valid rate, so a medium that does not
/// distinguish the uses (the default [`Medium::majorants_for`]) serves it with its bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum SegmentUse {
    /// Collisions at the majorant, a density above it a violation, a variance that does not
    /// depend on the bound: delta tracking.
    Bound,
    /// Collisions at the majorant, a bound, a looser one lower in variance: the clamped
    /// ratio tracking ([`RatioTracking::clamped`](crate::RatioTracking::clamped), whose
    /// mean is right only under a bound), and ratio-then-delta tracking, whose ratio phase
    /// wants a loose rate and whose delta phase needs a bound. Pure ratio tracking, which
    /// needs no bound, walks [`AnyRate`](Self::AnyRate).
    Rate,
    /// Collisions at the majorant, a density above it a violation, each collision scoring
    /// the majorant's transmittance to the end: next-flight delta tracking, whose variance
    /// falls as the bound tightens (0 under a homogeneous medium's own density), unlike
    /// delta tracking's.
    NextFlightBound,
    /// Next-flight ratio tracking: unbiased at any rate, but its variance rises with a
    /// looser one, as next-flight delta tracking's does (the efficiency sweep: under ratio
    /// tracking's loose rate its default fell to 0.04 to 0.17 of the best per second on
    /// wavefronts).
    NextFlightRate,
    /// Collisions at the residual majorant around the control: residual ratio tracking.
    Residual,
    /// Collisions at the segment's `majorant` taken as a sampling rate that need not bound
    /// the density: pure ratio tracking ([`RatioTracking::new`](crate::RatioTracking)),
    /// unbiased at any positive rate (`E[X^2] = exp(-integral (2 mu - mu^2 / r))` at rate
    /// `r`; where `r < mu` the weights `1 - mu / r` go negative, the mean stays right). No
    /// violation is counted under it. Not for ratio-then-delta tracking (its delta phase
    /// needs a bound: it walks [`Rate`](Self::Rate)), nor for the clamped ratio tracking,
    /// whose mean changes where the rate is below the density (it walks `Rate` too).
    ///
    /// The optimum over piecewise-constant rates of `integral (mu^2 / r) x integral r` (the
    /// limit of variance x collisions as the rate grows) is a rate in proportion to each
    /// piece's RMS density `sqrt(mean(mu^2))` (Cauchy–Schwarz), not its maximum: a medium
    /// that keeps such statistics ([`VdbGrid`]) answers this use with them.
    AnyRate,
    /// The segments' optical depths as a control: the ray-marching estimators, and
    /// [`reference`](crate::reference).
    Control,
    /// The segments as the power series' control ([`PowerSeriesCmf`](crate::PowerSeriesCmf),
    /// [`PowerSeriesCumulative`](crate::PowerSeriesCumulative)): any control is unbiased,
    /// and their variance depends on the control depth (which sizes the sure terms and the
    /// roulette) and on how the density varies about the control (the samples'
    /// `E[X^2] = tau_c integral (mubar - mu)^2 / mubar`), unlike ray marching's comb, which
    /// wants a coarse, loose control (the efficiency sweep: under ray marching's control the
    /// power series fell to 0.17 to 0.89 of the best per second). A medium with nothing
    /// better gives its [`Control`](Self::Control) structure.
    PowerSeries,
}

impl SegmentUse {
    /// Whether the segments for this use must bound the density (and a density above the
    /// bound is counted as a violation): every use but [`AnyRate`](Self::AnyRate).
    #[inline(always)]
    pub const fn bounds(self) -> bool {
        !matches!(self, SegmentUse::AnyRate)
    }
}

/// A participating medium as the trackers see it.
///
/// Implement it for your own volume: `density` is the extinction coefficient at a point
/// (per unit length, `>= 0`), and `majorants` yields the [`MajorantSegment`]s along a ray in
/// increasing `t`, clipped to `[0, t_max]`, covering every place where the density is
/// non-zero; gaps between segments are vacuum. Both must be deterministic: the trackers
/// own all randomness.
///
/// ```
/// use nulltrack::{Medium, MajorantSegment, Ray, Vec3};
///
/// /// A slab of smoke between x = 0 and x = 1 whose density rises with height.
/// struct Smoke;
///
/// impl Medium for Smoke {
///     type Majorants<'a> = std::option::IntoIter<MajorantSegment>;
///     fn density(&self, p: Vec3) -> f32 {
///         if (0.0..1.0).contains(&p.x) { 0.5 + p.y.clamp(0.0, 1.0) } else { 0.0 }
///     }
///     fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
///         Some(MajorantSegment::new(0.0, t_max, 1.5)).into_iter()
///     }
/// }
/// ```
///
/// Values the trackers cannot use are reported, not propagated: a density that is NaN,
/// infinite or negative is counted in [`Estimate::invalid_densities`](crate::Estimate) and
/// taken as 0; a segment that is not [`MajorantSegment::is_valid`] or out of order ends the
/// walk with [`Status::InvalidMedium`](crate::Status).
pub trait Medium: Sync {
    /// The iterator over the majorant segments along one ray.
    type Majorants<'a>: Iterator<Item = MajorantSegment>
    where
        Self: 'a;

    /// The extinction density at `p`.
    fn density(&self, p: Vec3) -> f32;

    /// The majorant segments along `ray` over `[0, t_max]`, in increasing `t`.
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_>;

    /// The majorant segments along `ray` over `[0, t_max]` as an estimator that uses them for
    /// `use_` wants them ([`SegmentUse`]), with the same contract as
    /// [`majorants`](Self::majorants).
    ///
    /// The default is [`majorants`](Self::majorants) for every use. A medium that can build
    /// several structures (a [`VoxelGrid`] as read: a tight grid for delta tracking, a
    /// coarse, loosened one for ratio tracking, segments coalesced along the ray where a
    /// boundary costs more than the null collisions it saves) overrides it; wrappers that
    /// set their segments explicitly ([`Loosened`], [`Split`]) keep the default, so that an
    /// explicit setting wins.
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        let _ = use_;
        self.majorants(ray, t_max)
    }

    /// The density at 16 points at once, one per lane, for the SIMD walk of the
    /// [`batch`](crate::batch) API; only the lanes of `active` are used (the others may hold
    /// any point, and any value may be returned there).
    ///
    /// The default calls [`density`](Self::density) once per active lane
    /// ([`density_per_lane`]), so a medium that does not
    /// override it works unchanged. An override must return, in every active lane, the value
    /// `density` returns for that lane's point (bitwise where it can; the built-in media
    /// state their bound) and must be `#[inline(always)]`: it is compiled into the walk for
    /// each instruction set, and a call that is not inlined loses the target features.
    ///
    /// ```
    /// use nulltrack::simd::{Vec3x16, fearless_simd::{Simd, f32x16, mask32x16}};
    /// use nulltrack::{MajorantSegment, Medium, Ray, Vec3};
    ///
    /// /// Density 2 - x, vectorised.
    /// struct Wedge;
    ///
    /// impl Medium for Wedge {
    ///     type Majorants<'a> = std::option::IntoIter<MajorantSegment>;
    ///     fn density(&self, p: Vec3) -> f32 {
    ///         2.0 - p.x
    ///     }
    ///     #[inline(always)]
    ///     fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, _active: mask32x16<S>) -> f32x16<S> {
    ///         -p.x + 2.0
    ///     }
    ///     fn majorants(&self, _ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
    ///         Some(MajorantSegment::new(0.0, t_max.min(1.0), 2.0)).into_iter()
    ///     }
    /// }
    /// ```
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        density_per_lane(p, active, |q| self.density(q))
    }

    /// The exact optical depth over `[0, t_max]` of `ray`, where the medium knows it in closed
    /// form; `None` otherwise. [`reference::transmittance`](crate::reference::transmittance)
    /// uses it before falling back to quadrature.
    fn optical_depth(&self, ray: &Ray, t_max: f32) -> Option<f64> {
        let _ = (ray, t_max);
        None
    }
}

impl<M: Medium + ?Sized> Medium for &M {
    type Majorants<'a>
        = M::Majorants<'a>
    where
        Self: 'a;

    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        (**self).density(p)
    }

    #[inline(always)]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        (**self).majorants(ray, t_max)
    }

    #[inline(always)]
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        (**self).majorants_for(ray, t_max, use_)
    }

    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        (**self).density_lanes(p, active)
    }

    fn optical_depth(&self, ray: &Ray, t_max: f32) -> Option<f64> {
        (**self).optical_depth(ray, t_max)
    }
}
