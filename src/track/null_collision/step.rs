//! The steps of a tracker's walk, written once over [`Real`] for the scalar walk
//! ([`scalar_walk`](super::scalar_walk), `f32`) and the lane walk
//! ([`lane_walk`](super::lane_walk), `f32x16`): the choice of the segments to sample, the
//! free flight, the tentative collision (lookup, sanitising, the bound's test, the rule)
//! and the depths across a segment. What the two walks do not share is their control
//! flow: the scalar walk branches where the lanes mask, and the lanes refill themselves
//! with the next job.

use super::{Collision, Depths, RateKind, Tracker};
use crate::MajorantSegment;
use crate::Medium;
#[cfg(doc)]
use crate::SegmentUse;
use crate::simd::{Real, Word, survival};
use crate::track::walk::{Along, Density, sanitise};

/// A segment a walk samples, per lane: where it starts, its length, its bounds and the
/// collision rate (with its inverse).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Sampled<V> {
    /// Where the segment starts along the ray (distances of the flights are measured from
    /// here, so that a segment far along a long ray keeps the resolution of its own length
    /// rather than that of `t`).
    pub t0: V,
    /// Its length `t1 - t0`.
    pub len: V,
    /// The majorant.
    pub majorant: V,
    /// The control density.
    pub control: V,
    /// The residual majorant.
    pub residual: V,
    /// The tracker's collision rate ([`Tracker::RATE`]).
    pub rate: V,
    /// `1 / rate`.
    pub inv_rate: V,
}

/// The part `[t0, t1]` of `seg` as tracker `E`'s walk samples it, or `None` where the walk
/// does not sample it: the walk has stopped, or the rate is 0 (vacuum for the trackers
/// at the majorant). A part not sampled still adds its depths ([`Depths::across`]).
#[inline(always)]
pub(crate) fn sample<E: Tracker>(
    seg: &MajorantSegment,
    t0: f32,
    t1: f32,
    stopped: bool,
) -> Option<Sampled<f32>> {
    let rate = E::RATE.rate(seg);
    (!stopped && rate > 0.0).then(|| Sampled {
        t0,
        len: t1 - t0,
        majorant: seg.majorant,
        control: seg.control,
        residual: seg.residual,
        rate,
        inv_rate: 1.0 / rate,
    })
}

/// The next tentative collision's distance into the segment after `s`: a free flight
/// `-ln(v) / rate` of the survival draw `v` of `bits` ([`survival`]).
#[inline(always)]
pub(crate) fn flight<W: Word>(s: W::Real, bits: W, inv_rate: W::Real) -> W::Real {
    s - W::ln(survival(bits)) * inv_rate
}

/// Per lane, what a tentative collision found.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Hit<K> {
    /// The density was invalid (NaN, infinite or negative; taken as 0).
    pub invalid: K,
    /// The density broke the bound the tracker relies on ([`RateKind::violated`]).
    pub violated: K,
    /// The tracker's rule ended the walk.
    pub done: K,
}

/// The tentative collision at distance `s` into `seg` in the lanes `hit`: the density
/// looked up along `ray`, sanitised, tested against the tracker's bound (where its
/// [`Tracker::segment_use`] is one that bounds), and handed with
/// the decision draw `u` and the rate's optical depth (`depth_rate` at the segment's start)
/// to `e`'s rule. The lanes outside `hit` are looked up as the medium pleases and their
/// state is left as it was; the caller counts what `hit`'s lanes found.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn collide<E, V, R, M>(
    e: &E,
    state: &mut E::State<V>,
    medium: &M,
    ray: &R,
    seg: &Sampled<V>,
    depth_rate: V,
    s: V,
    u: V,
    hit: V::Mask,
) -> Hit<V::Mask>
where
    E: Tracker,
    V: Density,
    R: Along<V>,
    M: Medium + ?Sized,
{
    let (density, invalid) = sanitise(ray.density(medium, seg.t0 + s, hit));
    let c = Collision {
        density,
        majorant: seg.majorant,
        control: seg.control,
        residual: seg.residual,
        u,
        depth: depth_rate + seg.rate * s,
    };
    // Under a use whose segments need not bound ([`SegmentUse::AnyRate`]) a density above
    // the rate is no violation.
    let bounds = density.mask_like(e.segment_use().bounds());
    Hit {
        invalid,
        violated: E::RATE.violated(density, seg) & bounds,
        done: e.collide(state, &c, hit),
    }
}

impl RateKind {
    /// The collision rate of `seg`: its majorant or its residual majorant.
    #[inline(always)]
    pub(crate) fn rate(self, seg: &MajorantSegment) -> f32 {
        match self {
            RateKind::Majorant => seg.majorant,
            RateKind::Residual => seg.residual,
        }
    }

    /// Per lane, whether `density` breaks the bound: above the majorant, or
    /// `|density - control|` above the residual majorant.
    #[inline(always)]
    pub(crate) fn violated<V: Real>(self, density: V, seg: &Sampled<V>) -> V::Mask {
        match self {
            RateKind::Majorant => seg.majorant.lt(density),
            RateKind::Residual => seg.residual.lt((density - seg.control).abs()),
        }
    }
}

impl<V: Real> Depths<V> {
    /// The depths after a part of length `len` of a segment with collision rate `rate` and
    /// control `control`, from these at its start.
    #[inline(always)]
    pub(crate) fn across(self, rate: V, control: V, len: V) -> Depths<V> {
        Depths {
            rate: self.rate + depth_of(rate, len),
            control: self.control + depth_of(control, len),
        }
    }
}

/// Optical depth of a constant density over a length, with `0 * inf = 0`, per lane.
#[inline(always)]
pub(crate) fn depth_of<V: Real>(density: V, len: V) -> V {
    V::select(
        density.eq(density.splat_like(0.0)),
        density.splat_like(0.0),
        density * len,
    )
}
