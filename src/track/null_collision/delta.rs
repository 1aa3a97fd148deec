use super::{Collision, Depths, RateKind, Tracker};
use crate::ParamError;
use crate::error::at_least_one;
use crate::simd::{Real, lanewise};
use crate::track::{DEFAULT_MAX_COLLISIONS, driven_estimator};

/// Delta tracking (Woodcock et al. 1965) as a track-length estimator: walk tentative
/// collisions at the majorant's rate and stop at the first real one, which a collision is
/// with probability `mu / mubar`; score 1 if the walk leaves the segment, else 0.
///
/// `E[X] = T` and `Var = T (1 - T)` when `0 <= mu <= mubar` along the whole segment; where
/// the density exceeds the majorant the mean is `exp(-integral min(mu, mubar))`, too bright
/// (see [`Estimate::majorant_violations`](crate::Estimate)). Expected lookups:
/// `integral mubar(t) T(0, t) dt`. Its curve is a step from 1 to 0 at the real collision.
///
/// ```
/// use nulltrack::{DeltaTracking, Homogeneous, Ray, Vec3, TransmittanceEstimator};
/// use rand::SeedableRng;
/// let fog = Homogeneous::new(1.0).unwrap();
/// let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
/// let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
/// let x = DeltaTracking::default().estimate(&fog, &ray, 1.0, &mut rng).value;
/// assert!(x == 0.0 || x == 1.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DeltaTracking {
    max_collisions: u32,
}

impl DeltaTracking {
    /// Delta tracking with the default collision budget, [`DEFAULT_MAX_COLLISIONS`]. It has no
    /// defining parameter, so it cannot fail; [`with_max_collisions`](Self::with_max_collisions)
    /// sets the budget.
    pub fn new() -> DeltaTracking {
        DeltaTracking {
            max_collisions: DEFAULT_MAX_COLLISIONS,
        }
    }

    /// The same estimator with a collision budget of `max_collisions` (at least 1) per walk.
    pub fn with_max_collisions(self, max_collisions: u32) -> Result<DeltaTracking, ParamError> {
        Ok(DeltaTracking {
            max_collisions: at_least_one("max_collisions", max_collisions)?,
        })
    }

    /// The collision budget of one walk.
    pub fn max_collisions(&self) -> u32 {
        self.max_collisions
    }
}

impl Default for DeltaTracking {
    /// [`new`](Self::new): the default collision budget.
    fn default() -> Self {
        DeltaTracking::new()
    }
}

/// Delta tracking's walk state: 1 while no real collision has happened, then 0.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Alive<V> {
    pub(crate) alive: V,
}
lanewise!(Alive { alive: Real });

impl Tracker for DeltaTracking {
    type State<V: Real> = Alive<V>;
    const RATE: RateKind = RateKind::Majorant;
    const DECIDES: bool = true;
    const TAIL: bool = false;

    #[inline(always)]
    fn max_collisions(&self) -> u32 {
        self.max_collisions
    }

    #[inline(always)]
    fn segment_use(&self) -> crate::SegmentUse {
        crate::SegmentUse::Bound
    }

    #[inline(always)]
    fn start<V: Real>(&self, one: V) -> Alive<V> {
        Alive { alive: one }
    }

    #[inline(always)]
    fn collide<V: Real>(&self, s: &mut Alive<V>, c: &Collision<V>, active: V::Mask) -> V::Mask {
        let real = active & (c.u * c.majorant).lt(c.density);
        s.alive = V::select(real, c.u.splat_like(0.0), s.alive);
        real
    }

    #[inline(always)]
    fn value<V: Real>(&self, s: &Alive<V>, _at: Depths<V>) -> V {
        s.alive
    }
}

driven_estimator!(DeltaTracking);
