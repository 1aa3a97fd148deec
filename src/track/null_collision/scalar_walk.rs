//! The scalar walk of a [`Tracker`]: one estimate, optionally with its curve, made of the
//! [`step`](super::step)s the lane walk shares, with branches where the lanes mask.

use super::{Depths, Tracker, collide, depth_of, flight, sample};
use crate::simd::uniform;
use crate::track::walk::{check_input, finish, segments};
use crate::track::{Estimate, Status};
use crate::{Medium, Ray};
use rand::Rng;

/// Where a curve is written, and how far it has been.
struct Curve<'a> {
    distances: &'a [f32],
    out: &'a mut [f32],
    next: usize,
}

impl Curve<'_> {
    /// Write every remaining distance below `limit` with the current state, interpolating
    /// the depths inside the segment that starts at `t0` with depths `base`. A `limit` of
    /// infinity takes every remaining distance, `t = inf` included (nothing lies beyond it).
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn emit<E: Tracker>(
        &mut self,
        e: &E,
        s: &E::State<f32>,
        limit: f32,
        t0: f32,
        base: Depths<f32>,
        rate: f32,
        control: f32,
    ) {
        let all = limit == f32::INFINITY;
        while self.next < self.distances.len() && (all || self.distances[self.next] < limit) {
            let dt = (self.distances[self.next] - t0).max(0.0);
            let at = Depths {
                rate: base.rate + depth_of(rate, dt),
                control: base.control + depth_of(control, dt),
            };
            self.out[self.next] = e.value(s, at);
            self.next += 1;
        }
    }
}

/// Run one walk of tracker `e` over `[0, t_max]` of `ray`, optionally writing the curve.
#[inline(always)]
pub(crate) fn run<E: Tracker, M: Medium + ?Sized, R: Rng + ?Sized>(
    e: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    curve: Option<(&[f32], &mut [f32])>,
    rng: &mut R,
) -> Estimate {
    if let Err(e) = check_input(t_max, curve.as_ref().map(|(d, o)| (*d, o.len()))) {
        return Estimate::invalid(e);
    }
    let mut curve = curve.map(|(distances, out)| Curve {
        distances,
        out,
        next: 0,
    });

    let budget = e.max_collisions();
    let mut est = Estimate::empty();
    let mut state = e.start(1.0f32);
    let mut depths = Depths {
        rate: 0.0f32,
        control: 0.0f32,
    };
    let mut stopped = false;

    for piece in segments(medium, ray, t_max, e.segment_use()) {
        let Ok((seg, t0, t1)) = piece else {
            est.status = Status::InvalidMedium;
            break;
        };
        if let Some(seg) = sample::<E>(&seg, t0, t1, stopped) {
            let mut s = 0.0f32; // distance into the segment
            loop {
                s = flight(s, rng.next_u32(), seg.inv_rate);
                if !(s < seg.len) {
                    break;
                }
                if est.collisions >= budget {
                    est.status = Status::BudgetExhausted;
                    stopped = true;
                    break;
                }
                est.collisions += 1;
                if let Some(c) = curve.as_mut() {
                    c.emit(e, &state, t0 + s, t0, depths, seg.rate, seg.control);
                }
                let u = if E::DECIDES {
                    uniform(rng.next_u32())
                } else {
                    0.0
                };
                let hit = collide(e, &mut state, medium, ray, &seg, depths.rate, s, u, true);
                est.lookups += 1;
                est.invalid_densities += hit.invalid as u32;
                est.majorant_violations += hit.violated as u32;
                if hit.done {
                    stopped = true;
                    break;
                }
            }
        }

        let rate = E::RATE.rate(&seg);
        if let Some(c) = curve.as_mut() {
            c.emit(e, &state, t1, t0, depths, rate, seg.control);
        }
        depths = depths.across(rate, seg.control, t1 - t0);
        if stopped && curve.is_none() && !E::TAIL {
            break;
        }
    }

    if let Some(c) = curve.as_mut() {
        c.emit(e, &state, f32::INFINITY, f32::INFINITY, depths, 0.0, 0.0);
    }
    finish(&mut est, e.value(&state, depths));
    est
}
