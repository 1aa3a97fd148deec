use super::next_flight_ratio::carried;
use super::{Collision, Depths, RateKind, Tracker};
use crate::ParamError;
use crate::error::at_least_one;
use crate::simd::{Real, lanewise};
use crate::track::{DEFAULT_MAX_COLLISIONS, driven_estimator};

/// Next-flight delta tracking: the delta-tracking walk (a collision is real with
/// probability `mu / mubar` and ends it), scoring at the start and at every null collision
/// the probability that the next flight leaves the segment:
/// `X = sum over visited x_i of Tbar(x_i, b)`, `Tbar(x, b) = exp(-integral_x^b mubar)`.
///
/// Needs a bounding majorant (`0 <= mu <= mubar`). Its curve keeps decaying as `Tbar` after
/// the real collision, so even a walk that stopped early scores something further along.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NextFlightDeltaTracking {
    max_collisions: u32,
}

impl NextFlightDeltaTracking {
    /// Next-flight delta tracking with the default collision budget, [`DEFAULT_MAX_COLLISIONS`]. It has no
    /// defining parameter, so it cannot fail; [`with_max_collisions`](Self::with_max_collisions)
    /// sets the budget.
    pub fn new() -> NextFlightDeltaTracking {
        NextFlightDeltaTracking {
            max_collisions: DEFAULT_MAX_COLLISIONS,
        }
    }

    /// The same estimator with a collision budget of `max_collisions` (at least 1) per walk.
    pub fn with_max_collisions(
        self,
        max_collisions: u32,
    ) -> Result<NextFlightDeltaTracking, ParamError> {
        Ok(NextFlightDeltaTracking {
            max_collisions: at_least_one("max_collisions", max_collisions)?,
        })
    }

    /// The collision budget of one walk.
    pub fn max_collisions(&self) -> u32 {
        self.max_collisions
    }
}

impl Default for NextFlightDeltaTracking {
    /// [`new`](Self::new): the default collision budget.
    fn default() -> Self {
        NextFlightDeltaTracking::new()
    }
}

/// A next-flight delta walk: the scored sum `a` carried to the last scored point, and that
/// point's majorant depth `last`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Scored<V> {
    a: V,
    last: V,
}
lanewise!(Scored {
    a: Real,
    last: Real
});

impl Tracker for NextFlightDeltaTracking {
    type State<V: Real> = Scored<V>;
    const RATE: RateKind = RateKind::Majorant;
    const DECIDES: bool = true;
    const TAIL: bool = true;

    #[inline(always)]
    fn max_collisions(&self) -> u32 {
        self.max_collisions
    }

    #[inline(always)]
    fn segment_use(&self) -> crate::SegmentUse {
        crate::SegmentUse::NextFlightBound
    }

    #[inline(always)]
    fn start<V: Real>(&self, one: V) -> Scored<V> {
        Scored {
            a: one,
            last: one.splat_like(0.0),
        }
    }

    #[inline(always)]
    fn collide<V: Real>(&self, s: &mut Scored<V>, c: &Collision<V>, active: V::Mask) -> V::Mask {
        let real = active & (c.u * c.majorant).lt(c.density);
        let null = active & !real;
        let a = carried(s.a, s.last, c.depth) + c.density.splat_like(1.0);
        s.a = V::select(null, a, s.a);
        s.last = V::select(null, c.depth, s.last);
        real
    }

    #[inline(always)]
    fn value<V: Real>(&self, s: &Scored<V>, at: Depths<V>) -> V {
        carried(s.a, s.last, at.rate)
    }
}

driven_estimator!(NextFlightDeltaTracking);
