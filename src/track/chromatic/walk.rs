//! The chromatic walk: one walk of tentative collisions at a segment's shared rate, one
//! lookup of every channel at each, and the collision rule run on every channel at once
//! ([`Channels`] as its [`Real`](crate::simd::Real)).
//!
//! It is the scalar walk ([`scalar_walk`](crate::track::null_collision::scalar_walk)) with
//! the rule's numbers per channel: the same draws in the same order, the same flights, the
//! same depths; a channel whose rule ends its walk stops being updated and counted, and the
//! walk ends when every channel's has (or, for the next-flight rules, goes on adding the
//! depths). With equal channels each channel therefore computes bitwise what the scalar
//! walk computes.

use super::{ChannelRule, ChromaticEstimate};
use crate::Ray;
use crate::medium::ChromaticMedium;
use crate::simd::{ChannelMask, Channels, Mask, Real, uniform};
use crate::track::Status;
use crate::track::null_collision::{Collision, Depths, Hit, RateKind, Sampled, flight};
use crate::track::walk::{Clip, Density, check_t_max, sanitise};
use rand::Rng;

impl<const N: usize, V: Density> Density for Channels<N, V> {
    #[inline(always)]
    fn invalid(self) -> ChannelMask<N, V::Mask> {
        // As `Channels`' comparisons: a loop, no `array::map` (see `simd/channels.rs`).
        let mut out = self.lt(self).0;
        for (k, d) in out.iter_mut().zip(self.0) {
            *k = d.invalid();
        }
        ChannelMask(out)
    }
}

/// The step both chromatic walks share, written once over the channels' number type `V`
/// (`f32` here, `f32x16` in the [lane walk](super::lanes)): the tentative collision at
/// distance `s` into segment `seg`, whose looked-up densities are `raw`: sanitised, tested
/// against the rule's bound, and handed with the decision draw `u` and the rate's optical
/// depth (`depth_rate` at the segment's start) to `e`'s rule in the channels `active`.
/// The caller counts what `active`'s channels found.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn collide<const N: usize, E: ChannelRule<N>, V: Density>(
    e: &E,
    state: &mut E::State<V>,
    raw: Channels<N, V>,
    seg: &Sampled<Channels<N, V>>,
    depth_rate: Channels<N, V>,
    s: V,
    u: V,
    active: ChannelMask<N, V::Mask>,
) -> Hit<ChannelMask<N, V::Mask>> {
    let (density, invalid) = sanitise(raw);
    let c = Collision {
        density,
        majorant: seg.majorant,
        control: seg.control,
        residual: seg.residual,
        u: Channels::splat(u),
        depth: depth_rate + seg.rate * Channels::splat(s),
    };
    // Under a use whose segments need not bound (`SegmentUse::AnyRate`) a density above
    // the rate is no violation.
    let bounds = density.mask_like(e.segment_use().bounds());
    Hit {
        invalid,
        violated: E::RATE.violated(density, seg) & bounds,
        done: e.collide(state, &c, active),
    }
}

/// One walk of rule `e` over `[0, t_max]` of `ray` through `medium`.
#[inline(always)]
pub(crate) fn run<const N: usize, E, M, R>(
    e: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    rng: &mut R,
) -> ChromaticEstimate<N>
where
    E: ChannelRule<N>,
    M: ChromaticMedium<N> + ?Sized,
    R: Rng + ?Sized,
{
    if let Err(err) = check_t_max(t_max) {
        return ChromaticEstimate::invalid(err);
    }
    let splat = |x: f32| Channels([x; N]);
    let budget = e.max_collisions();
    let mut est = ChromaticEstimate::empty();
    let mut state = e.start(splat(1.0));
    let mut depths = Depths {
        rate: splat(0.0),
        control: splat(0.0),
    };
    let mut active = ChannelMask([true; N]);
    let mut stopped = false;
    let mut clip = Clip::new(t_max);

    for seg in medium.majorants_for(ray, t_max, e.segment_use()) {
        if !seg.is_valid() {
            est.walk_status = Status::InvalidMedium;
            break;
        }
        let (t0, t1) = match clip.clip(&seg.shared()) {
            Ok(Some(part)) => part,
            Ok(None) => continue,
            Err(_) => {
                est.walk_status = Status::InvalidMedium;
                break;
            }
        };
        let rate = match E::RATE {
            RateKind::Majorant => seg.majorant,
            RateKind::Residual => seg.residual,
        };
        let controls = Channels(seg.controls);
        if !stopped && rate > 0.0 {
            let (len, inv_rate) = (t1 - t0, 1.0 / rate);
            let sampled = Sampled {
                t0: splat(t0),
                len: splat(len),
                majorant: splat(seg.majorant),
                control: controls,
                residual: splat(seg.residual),
                rate: splat(rate),
                inv_rate: splat(inv_rate),
            };
            let mut s = 0.0f32; // distance into the segment
            loop {
                s = flight(s, rng.next_u32(), inv_rate);
                if !(s < len) {
                    break;
                }
                if est.collisions >= budget {
                    est.walk_status = Status::BudgetExhausted;
                    stopped = true;
                    break;
                }
                est.collisions += 1;
                let u = if E::DECIDES {
                    uniform(rng.next_u32())
                } else {
                    0.0
                };
                let raw = Channels(medium.densities(ray.at(t0 + s)));
                let hit = collide(e, &mut state, raw, &sampled, depths.rate, s, u, active);
                est.lookups += 1;
                for ch in 0..N {
                    if active.0[ch] {
                        est.invalid_densities[ch] += hit.invalid.0[ch] as u32;
                        est.majorant_violations[ch] += hit.violated.0[ch] as u32;
                    }
                }
                active = active & !hit.done;
                if !active.any() {
                    stopped = true;
                    break;
                }
            }
        }
        depths = depths.across(splat(rate), controls, splat(t1 - t0));
        if stopped && !E::TAIL {
            break;
        }
    }
    est.finish(e.value(&state, depths).0);
    est
}
