//! Chromatic media: `N` extinction densities per lookup (one per colour channel or
//! wavelength); see [`ChromaticMedium`].

mod homogeneous;
mod procedural;
mod stack;
mod tinted;
mod voxel;

pub use homogeneous::ChromaticHomogeneous;
pub use procedural::{ChromaticField, ChromaticProcedural, Tinted};
pub use stack::{ChannelStack, StackMajorants};
pub use tinted::{TintedMajorants, TintedMedium};
pub use voxel::ChromaticVoxelGrid;

use super::{MajorantSegment, Medium, SegmentUse};
use crate::Ray;
use crate::error::ParamError;
use crate::simd::Vec3x16;
use fearless_simd::{Simd, SimdFrom, f32x16, mask32x16};
use glam::Vec3;

/// One piece of the piecewise-constant majorants of a chromatic medium along a ray: over
/// `t` in `[t_min, t_max)` channel `c`'s density is bounded by `bounds[c]`, and the walk
/// samples its tentative collisions at the shared rate `majorant` (residual ratio tracking:
/// `residual`).
///
/// Per channel, `bounds[c]`, `controls[c]` and `residuals[c]` mean what a
/// [`MajorantSegment`]'s `majorant`, `control` and `residual` mean; [`channel`](Self::channel)
/// gives that segment. The shared rates need not bound every channel: ratio tracking and
/// its residual and next-flight variants stay unbiased at any positive rate; the
/// delta-tracking family needs `majorant >= bounds[c]`, and a lookup that finds a channel's
/// density above the shared rate is counted in that channel's
/// [`ChromaticEstimate::majorant_violations`](crate::track::ChromaticEstimate).
///
/// ```
/// use nulltrack::medium::ChromaticSegment;
/// let s = ChromaticSegment::new(0.0, 1.0, [1.0, 2.0, 4.0]).with_controls([0.5, 1.0, 1.0]);
/// assert_eq!(s.majorant, 4.0); // the largest bound
/// assert_eq!(s.residuals, [0.5, 1.0, 3.0]); // max(bound - control, control)
/// assert_eq!(s.residual, 3.0);
/// assert_eq!(s.channel(1).majorant, 2.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChromaticSegment<const N: usize> {
    /// Where the segment starts along the ray.
    pub t_min: f32,
    /// Where the segment ends along the ray (may be `f32::INFINITY`).
    pub t_max: f32,
    /// The shared collision rate of the walk (ratio, next-flight and delta tracking).
    pub majorant: f32,
    /// The shared collision rate of residual ratio tracking.
    pub residual: f32,
    /// Per channel, the bound on its density.
    pub bounds: [f32; N],
    /// Per channel, the control density (a constant with a known integral).
    pub controls: [f32; N],
    /// Per channel, the bound on `|density - control|`.
    pub residuals: [f32; N],
}

/// The largest of `xs` (0 for none), the default shared rate.
#[inline(always)]
fn max_of<const N: usize>(xs: &[f32; N]) -> f32 {
    xs.iter().copied().fold(0.0, f32::max)
}

impl<const N: usize> ChromaticSegment<N> {
    /// The segment over `[t_min, t_max)` with channel bounds `bounds`, controls 0, residual
    /// bounds equal to the bounds, and shared rates the largest bound.
    #[inline(always)]
    pub fn new(t_min: f32, t_max: f32, bounds: [f32; N]) -> ChromaticSegment<N> {
        let m = max_of(&bounds);
        ChromaticSegment {
            t_min,
            t_max,
            majorant: m,
            residual: m,
            bounds,
            controls: [0.0; N],
            residuals: bounds,
        }
    }

    /// The segment whose channel `c` is `channels[c]` (its `majorant` the channel's bound),
    /// over `[t_min, t_max)`; the shared rates are the largest bound and the largest
    /// residual.
    #[inline(always)]
    pub fn from_channels(t_min: f32, t_max: f32, channels: [MajorantSegment; N]) -> Self {
        let bounds = channels.map(|s| s.majorant);
        let residuals = channels.map(|s| s.residual);
        ChromaticSegment {
            t_min,
            t_max,
            majorant: max_of(&bounds),
            residual: max_of(&residuals),
            bounds,
            controls: channels.map(|s| s.control),
            residuals,
        }
    }

    /// The same segment with controls `controls` and, as a consequence, residual bounds
    /// `max(bound - control, control)` per channel (which bound `|density - control|`
    /// whenever `0 <= density <= bound`) and the largest of them as the shared residual rate.
    #[inline(always)]
    pub fn with_controls(self, controls: [f32; N]) -> ChromaticSegment<N> {
        let residuals = core::array::from_fn(|c| (self.bounds[c] - controls[c]).max(controls[c]));
        ChromaticSegment {
            controls,
            residual: max_of(&residuals),
            residuals,
            ..self
        }
    }

    /// The same segment with shared collision rate `majorant` (for instance the channels'
    /// average bound: fewer lookups for ratio tracking, at the price of violations in the
    /// denser channels, which ratio tracking tolerates and the delta family does not).
    #[inline(always)]
    pub fn with_majorant(self, majorant: f32) -> ChromaticSegment<N> {
        ChromaticSegment { majorant, ..self }
    }

    /// The same segment with shared residual rate `residual`.
    #[inline(always)]
    pub fn with_residual(self, residual: f32) -> ChromaticSegment<N> {
        ChromaticSegment { residual, ..self }
    }

    /// Channel `c` as a monochrome segment: its bound, control and residual bound.
    ///
    /// # Panics
    ///
    /// When `c >= N`.
    #[inline(always)]
    pub fn channel(&self, c: usize) -> MajorantSegment {
        MajorantSegment {
            t_min: self.t_min,
            t_max: self.t_max,
            majorant: self.bounds[c],
            control: self.controls[c],
            residual: self.residuals[c],
        }
    }

    /// `true` when every number is usable: `t_min <= t_max`, `t_min` finite, and the shared
    /// rates and every channel's three densities finite and `>= 0`.
    #[inline(always)]
    pub fn is_valid(&self) -> bool {
        let ok = |x: f32| x.is_finite() && x >= 0.0;
        self.t_min.is_finite()
            && !self.t_max.is_nan()
            && self.t_min <= self.t_max
            && ok(self.majorant)
            && ok(self.residual)
            && self.bounds.iter().all(|&x| ok(x))
            && self.controls.iter().all(|&x| ok(x))
            && self.residuals.iter().all(|&x| ok(x))
    }

    /// The segment the shared walk samples, as the monochrome walk sees it: the shared
    /// rates as majorant and residual (control 0: controls are per channel).
    #[inline(always)]
    pub(crate) fn shared(&self) -> MajorantSegment {
        MajorantSegment {
            t_min: self.t_min,
            t_max: self.t_max,
            majorant: self.majorant,
            control: 0.0,
            residual: self.residual,
        }
    }
}

/// A participating medium with `N` extinction densities per point, as the chromatic
/// estimators ([`ChromaticEstimator`](crate::track::ChromaticEstimator)) see it.
///
/// `densities` is every channel's extinction coefficient at a point (per unit length,
/// `>= 0`) from one lookup, and `majorants` yields the [`ChromaticSegment`]s along a ray in
/// increasing `t`, clipped to `[0, t_max]`, covering every place where some channel is
/// non-zero; gaps between segments are vacuum in every channel. Both must be
/// deterministic.
///
/// # Why a separate trait
///
/// [`ChromaticMedium<N>`] is a trait of its own rather than an extension of [`Medium`]:
///
/// - monochrome stays the default and costs nothing more: [`Medium`], its SIMD lookups and
///   every walk built on it are unchanged, and no monochrome medium carries a channel count;
/// - the channel count is a const generic, so a lookup returns `[f32; N]` on the stack and
///   the chromatic walk is compiled for each `N` (no allocation, no run-time channel loop
///   bound);
/// - the two meet through adapters: [`Gray`] shows a monochrome medium as `N` equal
///   channels (with which the chromatic estimators reproduce the monochrome ones bitwise),
///   [`Channel`] shows one channel of a chromatic medium as a monochrome [`Medium`] (for
///   the exact per-channel references of [`reference`](crate::reference) and for the
///   monochrome walks a chromatic walk replaces), [`TintedMedium`] makes any monochrome
///   medium (a voxel grid, a sparse VDB grid) chromatic by a per-channel `sigma` at the
///   cost of one lookup, and [`ChannelStack`] makes `N` monochrome media one chromatic
///   medium.
///
/// # Majorants
///
/// A [`ChromaticSegment`] bounds each channel on its own (`bounds`, `controls`,
/// `residuals`: per channel what a [`MajorantSegment`] holds) and carries the two shared
/// sampling rates one walk uses for every channel: `majorant` (by default the largest
/// channel bound) and `residual` (the largest channel residual). This is Mitsuba 3's
/// per-channel majorant with pbrt-v4's single walk: the walk samples its tentative
/// collisions once, at the shared rate, and every channel weighs the same collisions with
/// its own density. A channel denser than the shared rate is counted as a violation for
/// that channel, never hidden.
///
/// ```
/// use nulltrack::medium::{ChromaticMedium, ChromaticSegment};
/// use nulltrack::{Ray, Vec3};
///
/// /// A slab of reddish smoke between x = 0 and x = 1: blue is absorbed most.
/// struct Smoke;
///
/// impl ChromaticMedium<3> for Smoke {
///     type Majorants<'a> = std::option::IntoIter<ChromaticSegment<3>>;
///     fn densities(&self, p: Vec3) -> [f32; 3] {
///         let d = if (0.0..1.0).contains(&p.x) { 1.0 + p.y.clamp(0.0, 1.0) } else { 0.0 };
///         [0.5 * d, d, 2.0 * d]
///     }
///     fn majorants(&self, _ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
///         Some(ChromaticSegment::new(0.0, t_max, [1.0, 2.0, 4.0])).into_iter()
///     }
/// }
/// ```
///
/// Values the estimators cannot use are reported, not propagated, per channel: a NaN,
/// infinite or negative density is counted in that channel's
/// [`invalid_densities`](crate::track::ChromaticEstimate) and taken as 0; a segment that is
/// not [`ChromaticSegment::is_valid`] or out of order ends the walk with
/// [`Status::InvalidMedium`](crate::Status).
pub trait ChromaticMedium<const N: usize>: Sync {
    /// The iterator over the majorant segments along one ray.
    type Majorants<'a>: Iterator<Item = ChromaticSegment<N>>
    where
        Self: 'a;

    /// Every channel's extinction density at `p`.
    fn densities(&self, p: Vec3) -> [f32; N];

    /// Every channel's density at 16 points at once, one per lane (channel `c` of lane `l`
    /// in `[c][l]`), for the chromatic lane walk of the [`batch`](crate::batch) API; only
    /// the lanes of `active` are used (the others may hold any point, and any value may be
    /// returned there).
    ///
    /// The default calls [`densities`](Self::densities) once per active lane
    /// ([`densities_per_lane`]), so a medium that does not override it works unchanged. An
    /// override must return, in every active lane, what `densities` returns for that lane's
    /// point (bitwise where it can, as [`Medium::density_lanes`]) and must be
    /// `#[inline(always)]`: it is compiled into the walk for each instruction set. The
    /// built-in media override it: [`ChromaticHomogeneous`] (constants), [`Gray`] and
    /// [`TintedMedium`] (one lane lookup of the monochrome medium, times `sigma`),
    /// [`ChromaticProcedural`] of a [`Tinted`] field, [`ChannelStack`] and
    /// [`ChromaticVoxelGrid`] (each channel's lane lookup).
    ///
    /// ```
    /// use nulltrack::medium::{ChromaticMedium, ChromaticSegment};
    /// use nulltrack::simd::{Vec3x16, fearless_simd::{Simd, f32x16, mask32x16}};
    /// use nulltrack::{Ray, Vec3};
    ///
    /// /// Densities (x, 2x) in the slab 0 <= x <= 1, vectorised.
    /// struct Wedge;
    ///
    /// impl ChromaticMedium<2> for Wedge {
    ///     type Majorants<'a> = std::option::IntoIter<ChromaticSegment<2>>;
    ///     fn densities(&self, p: Vec3) -> [f32; 2] {
    ///         [p.x, 2.0 * p.x]
    ///     }
    ///     #[inline(always)]
    ///     fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, _: mask32x16<S>) -> [f32x16<S>; 2] {
    ///         [p.x, p.x * 2.0]
    ///     }
    ///     fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
    ///         let t1 = t_max.min(1.0 / ray.dir().x.max(1e-6));
    ///         Some(ChromaticSegment::new(0.0, t1, [1.0, 2.0])).into_iter()
    ///     }
    /// }
    /// use nulltrack::simd::fearless_simd::{Level, SimdMask, dispatch};
    /// let d: [f32; 2] = dispatch!(Level::new(), simd => {
    ///     let p = Vec3x16::splat(simd, Vec3::splat(0.25));
    ///     let d = Wedge.densities_lanes(&p, mask32x16::from_bitmask(simd, 0xffff));
    ///     [d[0][3], d[1][3]]
    /// });
    /// assert_eq!(d, [0.25, 0.5]);
    /// ```
    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; N] {
        densities_per_lane(p, active, |q| self.densities(q))
    }

    /// The majorant segments along `ray` over `[0, t_max]`, in increasing `t`.
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_>;

    /// The segments as an estimator that uses them for `use_` wants them, as
    /// [`Medium::majorants_for`]: the default is [`majorants`](Self::majorants); the
    /// built-in media built from monochrome ones ask those with the same use, so that a
    /// chromatic walk sees the structure its monochrome twin does.
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        let _ = use_;
        self.majorants(ray, t_max)
    }

    /// Every channel's exact optical depth over `[0, t_max]` of `ray`, where the medium
    /// knows them in closed form; `None` otherwise. [`Channel`] hands channel `c`'s to
    /// [`reference`](crate::reference).
    fn optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; N]> {
        let _ = (ray, t_max);
        None
    }
}

impl<const N: usize, M: ChromaticMedium<N> + ?Sized> ChromaticMedium<N> for &M {
    type Majorants<'a>
        = M::Majorants<'a>
    where
        Self: 'a;

    #[inline(always)]
    fn densities(&self, p: Vec3) -> [f32; N] {
        (**self).densities(p)
    }

    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; N] {
        (**self).densities_lanes(p, active)
    }

    #[inline(always)]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        (**self).majorants(ray, t_max)
    }

    #[inline(always)]
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        (**self).majorants_for(ray, t_max, use_)
    }

    fn optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; N]> {
        (**self).optical_depths(ray, t_max)
    }
}

/// A monochrome medium as `N` equal channels: every channel's density, bound, control and
/// residual are the medium's, and the shared rates are its majorant and residual majorant.
///
/// With it every chromatic estimator gives, in every channel, bitwise the estimate of its
/// monochrome counterpart on the medium itself with the same random stream (the
/// chromatic walk draws what the monochrome walk draws and does the same arithmetic per
/// channel); see the [chromatic estimators](crate::track::ChromaticEstimator) for spectral
/// tracking's conditions.
///
/// ```
/// use nulltrack::medium::{ChromaticMedium, Gray};
/// use nulltrack::{Homogeneous, Vec3};
/// let gray = Gray::<_, 3>::new(Homogeneous::new(0.5).unwrap());
/// assert_eq!(gray.densities(Vec3::ZERO), [0.5; 3]);
/// ```
#[derive(Clone, Copy, Debug)]
pub struct Gray<M, const N: usize> {
    inner: M,
}

impl<M: Medium, const N: usize> Gray<M, N> {
    /// `inner` as `N` equal channels.
    pub fn new(inner: M) -> Gray<M, N> {
        Gray { inner }
    }

    /// The monochrome medium.
    pub fn inner(&self) -> &M {
        &self.inner
    }
}

/// The iterator of [`Gray`]'s segments.
#[derive(Clone, Debug)]
pub struct GrayMajorants<I, const N: usize> {
    inner: I,
}

impl<I: Iterator<Item = MajorantSegment>, const N: usize> Iterator for GrayMajorants<I, N> {
    type Item = ChromaticSegment<N>;
    #[inline(always)]
    fn next(&mut self) -> Option<ChromaticSegment<N>> {
        self.inner.next().map(|s| ChromaticSegment {
            t_min: s.t_min,
            t_max: s.t_max,
            majorant: s.majorant,
            residual: s.residual,
            bounds: [s.majorant; N],
            controls: [s.control; N],
            residuals: [s.residual; N],
        })
    }
}

impl<M: Medium, const N: usize> ChromaticMedium<N> for Gray<M, N> {
    type Majorants<'a>
        = GrayMajorants<M::Majorants<'a>, N>
    where
        Self: 'a;

    #[inline(always)]
    fn densities(&self, p: Vec3) -> [f32; N] {
        [self.inner.density(p); N]
    }

    /// One lane lookup of the monochrome medium in every channel.
    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; N] {
        [self.inner.density_lanes(p, active); N]
    }

    #[inline(always)]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        GrayMajorants {
            inner: self.inner.majorants(ray, t_max),
        }
    }

    #[inline(always)]
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        GrayMajorants {
            inner: self.inner.majorants_for(ray, t_max, use_),
        }
    }

    fn optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; N]> {
        self.inner.optical_depth(ray, t_max).map(|d| [d; N])
    }
}

/// Channel `c` of a chromatic medium as a monochrome [`Medium`]: its density, and segments
/// whose majorant, control and residual are the channel's own bounds
/// ([`ChromaticSegment::channel`]).
///
/// For the exact per-channel references (`reference::transmittance(&Channel::new(&m, c)?,
/// ...)`) and for the monochrome walks, one per channel, that one chromatic walk replaces.
/// Each lookup evaluates every channel and keeps one: it is a reference path, not a fast
/// one.
///
/// ```
/// use nulltrack::medium::{Channel, ChromaticHomogeneous};
/// use nulltrack::{Medium, Vec3};
/// let fog = ChromaticHomogeneous::new([0.5, 1.0, 2.0]).unwrap();
/// let green = Channel::new(&fog, 1).unwrap();
/// assert_eq!(green.density(Vec3::ZERO), 1.0);
/// assert!(Channel::new(&fog, 3).is_err());
/// ```
#[derive(Clone, Copy, Debug)]
pub struct Channel<M, const N: usize> {
    inner: M,
    c: usize,
}

impl<M: ChromaticMedium<N>, const N: usize> Channel<M, N> {
    /// Channel `c` (below `N`, else [`ParamError::CountTooLarge`]) of `inner`.
    pub fn new(inner: M, c: usize) -> Result<Channel<M, N>, ParamError> {
        if N == 0 {
            return Err(ParamError::CountTooSmall {
                name: "channels",
                value: 0,
                min: 1,
            });
        }
        crate::error::count("channel", c as u64, 0, N as u64 - 1)?;
        Ok(Channel { inner, c })
    }

    /// Which channel this is.
    pub fn index(&self) -> usize {
        self.c
    }
}

/// The iterator of [`Channel`]'s segments.
#[derive(Clone, Debug)]
pub struct ChannelMajorants<I, const N: usize> {
    inner: I,
    c: usize,
}

impl<I: Iterator<Item = ChromaticSegment<N>>, const N: usize> Iterator for ChannelMajorants<I, N> {
    type Item = MajorantSegment;
    #[inline(always)]
    fn next(&mut self) -> Option<MajorantSegment> {
        self.inner.next().map(|s| s.channel(self.c))
    }
}

impl<M: ChromaticMedium<N>, const N: usize> Medium for Channel<M, N> {
    type Majorants<'a>
        = ChannelMajorants<M::Majorants<'a>, N>
    where
        Self: 'a;

    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        self.inner.densities(p)[self.c]
    }

    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        self.inner.densities_lanes(p, active)[self.c]
    }

    #[inline(always)]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        ChannelMajorants {
            inner: self.inner.majorants(ray, t_max),
            c: self.c,
        }
    }

    #[inline(always)]
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        ChannelMajorants {
            inner: self.inner.majorants_for(ray, t_max, use_),
            c: self.c,
        }
    }

    fn optical_depth(&self, ray: &Ray, t_max: f32) -> Option<f64> {
        self.inner.optical_depths(ray, t_max).map(|d| d[self.c])
    }
}

/// `densities(p)` of every lane of `active`, and 0 in the others, one scalar call per lane:
/// the default of [`ChromaticMedium::densities_lanes`] (the chromatic
/// [`density_per_lane`](crate::simd::density_per_lane)).
#[inline(always)]
pub fn densities_per_lane<S: Simd, const N: usize>(
    p: &Vec3x16<S>,
    active: mask32x16<S>,
    mut densities: impl FnMut(Vec3) -> [f32; N],
) -> [f32x16<S>; N] {
    let bits = fearless_simd::SimdMask::to_bitmask(active);
    let mut out = [[0.0f32; 16]; N];
    #[allow(clippy::needless_range_loop)] // `l` indexes the inner arrays, and the bits
    for l in 0..16 {
        if bits >> l & 1 != 0 {
            let d = densities(p.lane(l));
            for c in 0..N {
                out[c][l] = d[c];
            }
        }
    }
    let mut lanes = [f32x16::simd_from(p.x.simd, [0.0f32; 16]); N];
    for (v, o) in lanes.iter_mut().zip(out) {
        *v = f32x16::simd_from(p.x.simd, o);
    }
    lanes
}

/// Check that every channel's value is finite and `>= 0` (the first that is not names the
/// error, `name` as given).
pub(crate) fn non_negative_channels<const N: usize>(
    name: &'static str,
    xs: [f32; N],
) -> Result<[f32; N], ParamError> {
    for x in xs {
        crate::error::non_negative(name, x)?;
    }
    Ok(xs)
}
