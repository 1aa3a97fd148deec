use super::{Collision, Depths, RateKind, Tracker};
use crate::ParamError;
use crate::error::at_least_one;
use crate::simd::{Real, lanewise, settle};
use crate::track::{DEFAULT_MAX_COLLISIONS, driven_estimator};

/// Next-flight ratio tracking (Cramer 1978): at the start and at every tentative collision,
/// score the running ratio product times the probability that the next flight leaves the
/// segment, `X = sum_{i=0..N} [prod_{j<=i} r(x_j)] Tbar(x_i, b)`, with `x_0` the start,
/// `r = 1 - mu/mubar` and `Tbar(x, b) = exp(-integral_x^b mubar)`.
///
/// Unbiased for any majorant `mubar > 0`. Lower variance than ratio tracking in thin media;
/// not zero-variance in vacuum: `E[X^2] = 1.5 - 0.5 exp(-2 mubar L)` there. The sum is kept
/// as `A_i = A_{i-1} Tbar(x_{i-1}, x_i) + P_i`, so nothing is allocated and the segments
/// ahead need not be known; the estimate is `A_N Tbar(x_N, b)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NextFlightRatioTracking {
    max_collisions: u32,
}

impl NextFlightRatioTracking {
    /// Next-flight ratio tracking with the default collision budget, [`DEFAULT_MAX_COLLISIONS`]. It has no
    /// defining parameter, so it cannot fail; [`with_max_collisions`](Self::with_max_collisions)
    /// sets the budget.
    pub fn new() -> NextFlightRatioTracking {
        NextFlightRatioTracking {
            max_collisions: DEFAULT_MAX_COLLISIONS,
        }
    }

    /// The same estimator with a collision budget of `max_collisions` (at least 1) per walk.
    pub fn with_max_collisions(
        self,
        max_collisions: u32,
    ) -> Result<NextFlightRatioTracking, ParamError> {
        Ok(NextFlightRatioTracking {
            max_collisions: at_least_one("max_collisions", max_collisions)?,
        })
    }

    /// The collision budget of one walk.
    pub fn max_collisions(&self) -> u32 {
        self.max_collisions
    }
}

impl Default for NextFlightRatioTracking {
    /// [`new`](Self::new): the default collision budget.
    fn default() -> Self {
        NextFlightRatioTracking::new()
    }
}

/// A next-flight ratio walk: the scored sum `a` carried to the last scored point, that
/// point's majorant depth `last`, and the running product `p`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct NextFlight<V> {
    a: V,
    p: V,
    last: V,
}
lanewise!(NextFlight {
    a: Real,
    p: Real,
    last: Real
});

/// A next-flight sum `a`, scored up to the point of majorant depth `last`, carried on to
/// depth `depth`: `a Tbar(last, depth)`.
#[inline(always)]
pub(crate) fn carried<V: Real>(a: V, last: V, depth: V) -> V {
    a * (last - depth).exp()
}

impl Tracker for NextFlightRatioTracking {
    type State<V: Real> = NextFlight<V>;
    const RATE: RateKind = RateKind::Majorant;
    const DECIDES: bool = false;
    const TAIL: bool = true;

    #[inline(always)]
    fn max_collisions(&self) -> u32 {
        self.max_collisions
    }

    #[inline(always)]
    fn segment_use(&self) -> crate::SegmentUse {
        crate::SegmentUse::NextFlightRate
    }

    #[inline(always)]
    fn start<V: Real>(&self, one: V) -> NextFlight<V> {
        NextFlight {
            a: one,
            p: one,
            last: one.splat_like(0.0),
        }
    }

    #[inline(always)]
    fn collide<V: Real>(
        &self,
        s: &mut NextFlight<V>,
        c: &Collision<V>,
        active: V::Mask,
    ) -> V::Mask {
        let (p, done) = settle(s.p * (c.density.splat_like(1.0) - c.density / c.majorant));
        let a = carried(s.a, s.last, c.depth) + p;
        s.p = V::select(active, p, s.p);
        s.a = V::select(active, a, s.a);
        s.last = V::select(active, c.depth, s.last);
        active & done
    }

    #[inline(always)]
    fn value<V: Real>(&self, s: &NextFlight<V>, at: Depths<V>) -> V {
        carried(s.a, s.last, at.rate)
    }
}

driven_estimator!(NextFlightRatioTracking);
