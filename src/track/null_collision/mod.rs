//! The one walk every null-collision tracker shares.
//!
//! Tentative collisions are a Poisson process whose rate is constant on each majorant
//! segment; the walk restarts at every segment boundary (exact, by memorylessness). At
//! each collision the driver looks the density up and hands a [`Collision`] to the
//! tracker's rule, which updates its state and may stop the walk. The driver also keeps
//! the optical depths of the rate and of the control so far, from which a tracker's
//! estimate of `T(t)` between collisions follows ([`Tracker::value`]).
//!
//! The walk has two forms, one per arithmetic, both made of the same steps ([`step`], over
//! [`Real`]) on the segment walk every estimator shares
//! ([`walk::segments`](crate::track::walk::segments)): [`scalar_walk`] (one estimate, with
//! its curve) and [`lane_walk`] (16 estimates at once, the batch API's).

mod delta;
pub(crate) mod lane_walk;
mod next_flight_delta;
mod next_flight_ratio;
mod ratio;
mod ratio_delta;
mod residual;
pub(crate) mod scalar_walk;
mod step;

pub use delta::DeltaTracking;
pub use next_flight_delta::NextFlightDeltaTracking;
pub use next_flight_ratio::NextFlightRatioTracking;
pub use ratio::RatioTracking;
pub use ratio_delta::RatioDeltaTracking;
pub use residual::ResidualRatioTracking;
pub(crate) use step::{Hit, Sampled, collide, depth_of, flight, sample};

use crate::simd::{Lanewise, Real};

/// Which bound the tracker's collision rate is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum RateKind {
    /// Collisions at the majorant; a density above it is a violation.
    Majorant,
    /// Collisions at the residual majorant; `|density - control|` above it is a violation.
    Residual,
}

/// What a tracker sees at a tentative collision.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Collision<V: Real> {
    /// The density there (already sanitised).
    pub density: V,
    /// The segment's majorant.
    pub majorant: V,
    /// The segment's control density.
    pub control: V,
    /// The segment's residual majorant.
    pub residual: V,
    /// A uniform in `[0, 1)` for the tracker's own decision (only drawn when
    /// [`Tracker::DECIDES`]).
    pub u: V,
    /// The optical depth of the collision rate from the ray's start to here.
    pub depth: V,
}

/// Optical depths from the ray's start to a distance `t`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Depths<V: Real> {
    /// Of the collision rate (the majorant or the residual majorant).
    pub rate: V,
    /// Of the control density.
    pub control: V,
}

/// A collision rule on top of the driver.
pub(crate) trait Tracker: Sync {
    /// The walk's state (weights, flags), per lane: [`Lanewise`], so that the SIMD walk can
    /// restart single lanes.
    type State<V: Real>: Lanewise<V>;
    /// Which bound the collision rate is.
    const RATE: RateKind;
    /// Whether the rule draws a uniform at each collision.
    const DECIDES: bool;
    /// Whether the estimate after the walk stopped still depends on the majorant's optical
    /// depth further along (next-flight estimators), so the driver must finish the segments.
    const TAIL: bool;

    /// The collision budget of one walk.
    fn max_collisions(&self) -> u32;

    /// What the walk uses the segments for: the structure it asks the medium for
    /// ([`Medium::majorants_for`](crate::Medium::majorants_for)), and whether a density
    /// above the segment's rate is a violation ([`SegmentUse::bounds`](crate::SegmentUse)).
    /// A method, not a constant: the clamped ratio tracking is the same type as the
    /// unclamped one but needs a bound.
    fn segment_use(&self) -> crate::SegmentUse;

    /// The state of a fresh walk; `one` is 1 in every lane.
    fn start<V: Real>(&self, one: V) -> Self::State<V>;

    /// Process a collision in the `active` lanes; returns the lanes whose walk ends here.
    fn collide<V: Real>(
        &self,
        s: &mut Self::State<V>,
        c: &Collision<V>,
        active: V::Mask,
    ) -> V::Mask;

    /// The estimate of `T(t)` for a `t` past every collision so far, given the depths at `t`.
    fn value<V: Real>(&self, s: &Self::State<V>, at: Depths<V>) -> V;
}
