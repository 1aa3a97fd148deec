use super::{Collision, Depths, RateKind, Tracker};
use crate::ParamError;
use crate::error::at_least_one;
use crate::simd::{Real, lanewise, settle};
use crate::track::{DEFAULT_MAX_COLLISIONS, driven_estimator};

/// Ratio tracking (Cramer 1978; Novak et al. 2014): walk tentative collisions at the
/// majorant's rate and multiply the weight by the null-collision ratio
/// `r = 1 - mu / mubar` at each; score the weight at the end.
///
/// Unbiased for any majorant `mubar > 0`: where `mubar < mu` the factors go negative and
/// the variance grows, but the mean stays right. `E[X^2] = exp(-integral (2 mu - mu^2/mubar))`;
/// expected lookups are the majorant's optical depth exactly. The walk ends early once the
/// weight is 0 (a collision where `mu == mubar`) or below `f32::MIN_POSITIVE`, where it is
/// flushed to 0 (a bias below `1.2e-38`). Its curve is piecewise constant.
///
/// [`RatioTracking::clamped`] is the biased variant of pbrt-v4 and Falcor, which clamps
/// `r` at 0 and so has mean `exp(-integral min(mu, mubar))`; it is offered only to compare
/// against.
///
/// ```
/// use nulltrack::{RatioTracking, Homogeneous, Loosened, Ray, Vec3, TransmittanceEstimator};
/// use rand::SeedableRng;
/// let fog = Loosened::new(Homogeneous::new(1.0).unwrap(), 4.0).unwrap();
/// let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
/// let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
/// let n = 20_000;
/// let mean: f32 = (0..n)
///     .map(|_| RatioTracking::default().estimate(&fog, &ray, 1.0, &mut rng).value)
///     .sum::<f32>() / n as f32;
/// assert!((mean - (-1.0f32).exp()).abs() < 0.01);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RatioTracking {
    max_collisions: u32,
    clamp: bool,
}

impl RatioTracking {
    /// Ratio tracking with the default collision budget, [`DEFAULT_MAX_COLLISIONS`]. It has
    /// no defining parameter, so it cannot fail;
    /// [`with_max_collisions`](Self::with_max_collisions) sets the budget.
    pub fn new() -> RatioTracking {
        RatioTracking {
            max_collisions: DEFAULT_MAX_COLLISIONS,
            clamp: false,
        }
    }

    /// The biased variant that clamps each ratio at 0, as pbrt-v4 and Falcor do. Its mean
    /// is `exp(-integral min(mu, mubar))` where the majorant fails to bound the density.
    pub fn clamped() -> RatioTracking {
        RatioTracking {
            clamp: true,
            ..RatioTracking::new()
        }
    }

    /// The same estimator with a collision budget of `max_collisions` (at least 1) per walk.
    pub fn with_max_collisions(self, max_collisions: u32) -> Result<RatioTracking, ParamError> {
        Ok(RatioTracking {
            max_collisions: at_least_one("max_collisions", max_collisions)?,
            ..self
        })
    }

    /// The collision budget of one walk.
    pub fn max_collisions(&self) -> u32 {
        self.max_collisions
    }

    /// Whether this is the clamped (biased) variant.
    pub fn is_clamped(&self) -> bool {
        self.clamp
    }
}

impl Default for RatioTracking {
    /// [`new`](Self::new): unclamped, with the default collision budget.
    fn default() -> Self {
        RatioTracking::new()
    }
}

/// A ratio-family walk's weight.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Weight<V> {
    pub(crate) w: V,
}
lanewise!(Weight { w: Real });

impl Tracker for RatioTracking {
    type State<V: Real> = Weight<V>;
    const RATE: RateKind = RateKind::Majorant;
    const DECIDES: bool = false;
    const TAIL: bool = false;

    #[inline(always)]
    fn max_collisions(&self) -> u32 {
        self.max_collisions
    }

    /// [`SegmentUse::AnyRate`](crate::SegmentUse::AnyRate): unbiased at any positive rate,
    /// so the medium may give a rate that does not bound; the clamped variant, whose mean
    /// is right only under a bound, [`SegmentUse::Rate`](crate::SegmentUse::Rate).
    #[inline(always)]
    fn segment_use(&self) -> crate::SegmentUse {
        if self.clamp {
            crate::SegmentUse::Rate
        } else {
            crate::SegmentUse::AnyRate
        }
    }

    #[inline(always)]
    fn start<V: Real>(&self, one: V) -> Weight<V> {
        Weight { w: one }
    }

    #[inline(always)]
    fn collide<V: Real>(&self, s: &mut Weight<V>, c: &Collision<V>, active: V::Mask) -> V::Mask {
        let zero = c.density.splat_like(0.0);
        let mut r = c.density.splat_like(1.0) - c.density / c.majorant;
        if self.clamp {
            r = V::select(r.lt(zero), zero, r);
        }
        let (w, done) = settle(s.w * r);
        s.w = V::select(active, w, s.w);
        active & done
    }

    #[inline(always)]
    fn value<V: Real>(&self, s: &Weight<V>, _at: Depths<V>) -> V {
        s.w
    }
}

driven_estimator!(RatioTracking);
