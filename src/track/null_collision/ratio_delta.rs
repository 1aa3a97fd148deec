use super::{Collision, Depths, RateKind, Tracker};
use crate::ParamError;
use crate::error::{UnitInterval, at_least_one, in_unit_interval};
use crate::simd::{Real, lanewise, settle};
use crate::track::{DEFAULT_MAX_COLLISIONS, driven_estimator};

/// Ratio tracking that switches to delta tracking once its weight drops below a threshold
/// (the practical advice of the SIGGRAPH course "Production Volume Rendering", Fong,
/// Wrenninge, Kulla, Habel 2017, as the project's reference records it; default 0.1).
///
/// While the weight `w >= threshold`, each collision multiplies it by `r = 1 - mu/mubar`;
/// after the collision that takes it below, `w` is frozen and each later collision ends the
/// walk with probability `mu / mubar` (score 0). Unbiased while `0 <= r <= 1`; its cost
/// stays bounded in thick media where ratio tracking's grows with the majorant's optical
/// depth.
///
/// # Against the course and other public code
///
/// The rule and the threshold 0.1 are the course's: no difference. The other rule found
/// in public code (Falcor's, as the project's reference records it) survives with probability `w` once
/// `w < 0.1`, resets `w = 1` and goes on with ratio tracking; it is unbiased too, but each
/// reset restarts the decay, so in a thick medium it ends near-binary. It is not offered.
/// Measured (`cargo run --release --example parity_measure`, 10^6 estimates each, the
/// other rule written out in the example) on a homogeneous density over a unit length:
/// density 1 under majorants 2, 4 and 16, efficiency ratios 1.03, 1.03 and 1.00 (the
/// same); density 4 under majorant 16, 0.164 times the other rule's variance for 1.28
/// times its lookups (efficiency 4.8x), under 64, 0.291 times for 1.27 times (2.7x).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RatioDeltaTracking {
    threshold: f32,
    max_collisions: u32,
}

impl RatioDeltaTracking {
    /// The default threshold, 0.1.
    pub const DEFAULT_THRESHOLD: f32 = 0.1;

    /// Switch to delta tracking below `threshold`, in `[0, 1]` (0 is pure ratio tracking,
    /// 1 is delta tracking after the first collision where the density is positive), with
    /// the default collision budget, [`DEFAULT_MAX_COLLISIONS`]. Any other value (or NaN)
    /// is [`ParamError::NotInUnitInterval`].
    pub fn new(threshold: f32) -> Result<RatioDeltaTracking, ParamError> {
        in_unit_interval("threshold", threshold as f64, UnitInterval::Closed)?;
        Ok(RatioDeltaTracking {
            threshold,
            max_collisions: DEFAULT_MAX_COLLISIONS,
        })
    }

    /// The same estimator with a collision budget of `max_collisions` (at least 1) per walk.
    pub fn with_max_collisions(
        self,
        max_collisions: u32,
    ) -> Result<RatioDeltaTracking, ParamError> {
        Ok(RatioDeltaTracking {
            max_collisions: at_least_one("max_collisions", max_collisions)?,
            ..self
        })
    }

    /// The threshold.
    pub fn threshold(&self) -> f32 {
        self.threshold
    }

    /// The collision budget of one walk.
    pub fn max_collisions(&self) -> u32 {
        self.max_collisions
    }
}

impl Default for RatioDeltaTracking {
    /// The recommended threshold, [`DEFAULT_THRESHOLD`](Self::DEFAULT_THRESHOLD) = 0.1, and
    /// the default collision budget.
    fn default() -> Self {
        RatioDeltaTracking {
            threshold: Self::DEFAULT_THRESHOLD,
            max_collisions: DEFAULT_MAX_COLLISIONS,
        }
    }
}

/// The weight, and the phase: set once the walk tracks as delta tracking.
#[derive(Clone, Copy)]
pub(crate) struct WeightPhase<V: Real> {
    w: V,
    /// The lanes that have switched to delta tracking.
    delta: V::Mask,
}
lanewise!(WeightPhase {
    w: Real,
    delta: Mask
});

impl Tracker for RatioDeltaTracking {
    type State<V: Real> = WeightPhase<V>;
    const RATE: RateKind = RateKind::Majorant;
    const DECIDES: bool = true;
    const TAIL: bool = false;

    #[inline(always)]
    fn max_collisions(&self) -> u32 {
        self.max_collisions
    }

    #[inline(always)]
    fn segment_use(&self) -> crate::SegmentUse {
        crate::SegmentUse::Rate
    }

    #[inline(always)]
    fn start<V: Real>(&self, one: V) -> WeightPhase<V> {
        WeightPhase {
            w: one,
            delta: one.mask_like(false),
        }
    }

    #[inline(always)]
    fn collide<V: Real>(
        &self,
        s: &mut WeightPhase<V>,
        c: &Collision<V>,
        active: V::Mask,
    ) -> V::Mask {
        let (zero, one) = (c.density.splat_like(0.0), c.density.splat_like(1.0));
        let in_delta = s.delta;
        let ratio_step = active & !in_delta;
        let real = active & in_delta & (c.u * c.majorant).lt(c.density);
        let (w, done) = settle(s.w * (one - c.density / c.majorant));
        s.w = V::select(ratio_step, w, s.w);
        s.w = V::select(real, zero, s.w);
        let switch = ratio_step & s.w.lt(c.density.splat_like(self.threshold));
        s.delta = s.delta | switch;
        real | (ratio_step & done)
    }

    #[inline(always)]
    fn value<V: Real>(&self, s: &WeightPhase<V>, _at: Depths<V>) -> V {
        s.w
    }
}

driven_estimator!(RatioDeltaTracking);
