use super::ratio::Weight;
use super::{Collision, Depths, RateKind, Tracker};
use crate::ParamError;
use crate::error::at_least_one;
use crate::simd::{Real, settle};
use crate::track::{DEFAULT_MAX_COLLISIONS, driven_estimator};

/// Residual ratio tracking (Novak, Selle, Jarosz 2014): the transmittance of each
/// segment's control density `mu_c` analytically, times ratio tracking of the residual
/// `mu - mu_c` with collisions at the residual majorant `mubar_r`:
/// `X = exp(-integral mu_c) prod (1 - (mu(x_i) - mu_c) / mubar_r)`.
///
/// Unbiased for any control and any `mubar_r > 0` (factors stay in `[0, 2]` when
/// `mubar_r >= |mu - mu_c|`); zero variance where `mu == mu_c`, with no lookup at all where
/// the residual majorant is 0. `E[X^2] = exp(-2 tau_c) exp(-integral (2 mu_r - mu_r^2/mubar_r))`.
/// The control and residual majorant come from the [`MajorantSegment`](crate::MajorantSegment)s:
/// wrap a medium in [`Split`](crate::Split) to choose them. Its curve is piecewise exponential.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ResidualRatioTracking {
    max_collisions: u32,
}

impl ResidualRatioTracking {
    /// Residual ratio tracking with the default collision budget, [`DEFAULT_MAX_COLLISIONS`]. It has no
    /// defining parameter, so it cannot fail; [`with_max_collisions`](Self::with_max_collisions)
    /// sets the budget.
    pub fn new() -> ResidualRatioTracking {
        ResidualRatioTracking {
            max_collisions: DEFAULT_MAX_COLLISIONS,
        }
    }

    /// The same estimator with a collision budget of `max_collisions` (at least 1) per walk.
    pub fn with_max_collisions(
        self,
        max_collisions: u32,
    ) -> Result<ResidualRatioTracking, ParamError> {
        Ok(ResidualRatioTracking {
            max_collisions: at_least_one("max_collisions", max_collisions)?,
        })
    }

    /// The collision budget of one walk.
    pub fn max_collisions(&self) -> u32 {
        self.max_collisions
    }
}

impl Default for ResidualRatioTracking {
    /// [`new`](Self::new): the default collision budget.
    fn default() -> Self {
        ResidualRatioTracking::new()
    }
}

impl Tracker for ResidualRatioTracking {
    type State<V: Real> = Weight<V>;
    const RATE: RateKind = RateKind::Residual;
    const DECIDES: bool = false;
    const TAIL: bool = false;

    #[inline(always)]
    fn max_collisions(&self) -> u32 {
        self.max_collisions
    }

    #[inline(always)]
    fn segment_use(&self) -> crate::SegmentUse {
        crate::SegmentUse::Residual
    }

    #[inline(always)]
    fn start<V: Real>(&self, one: V) -> Weight<V> {
        Weight { w: one }
    }

    #[inline(always)]
    fn collide<V: Real>(&self, s: &mut Weight<V>, c: &Collision<V>, active: V::Mask) -> V::Mask {
        let r = c.density.splat_like(1.0) - (c.density - c.control) / c.residual;
        let (w, done) = settle(s.w * r);
        s.w = V::select(active, w, s.w);
        active & done
    }

    #[inline(always)]
    fn value<V: Real>(&self, s: &Weight<V>, at: Depths<V>) -> V {
        s.w * (-at.control).exp()
    }
}

driven_estimator!(ResidualRatioTracking);
