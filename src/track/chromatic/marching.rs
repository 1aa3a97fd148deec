//! The power series and ray marching on a chromatic medium: one comb (one set of sample
//! points and random draws), every channel's sums.
//!
//! These estimators are written once over [`Densities`] (one density per point) and a
//! random stream; their chromatic form runs that one algorithm once per channel, on the
//! shared majorant's segments (one [`ControlTable`]), with:
//!
//! - the random draws of channel 0's run replayed to every other channel (a
//!   [`Recording`] of the caller's stream, read back by a [`Replay`] that falls back to
//!   the caller's stream at the first draw channel 0 did not make), so that every channel
//!   places the same comb and draws the same order;
//! - the lookups of channel 0's run cached (point and every channel's density) and read
//!   back by the other channels while they ask for the same points in the same order;
//!   a channel whose run asks for another point (the power series, whose roulettes depend
//!   on the densities) looks it up afresh, and that lookup is counted.
//!
//! Each channel's run is then exactly the monochrome estimator on that channel with the
//! shared majorant as its control, on a stream of independent uniform draws (the replayed
//! prefix, then fresh ones): every channel is unbiased as the monochrome estimator is, and
//! with equal channels every channel is bitwise the monochrome estimate with the same
//! generator. Ray marching (unbiased and debiased) asks the same points whatever the
//! densities, so its lookups are shared in full; the power series share theirs until a
//! roulette or an early end differs. Cost: one walk of lookups, `N` times the arithmetic,
//! and two small allocations (the recorded draws and lookups) per estimate.

use super::ChromaticEstimate;
use crate::Ray;
use crate::medium::{ChromaticMedium, MajorantSegment, Medium};
use crate::simd::Vec3x16;
use crate::track::marching::{BLOCK, ControlTable, Densities, Marching, prepare_for};
use crate::track::walk::sanitise;
use crate::track::{Estimate, Status};
use core::convert::Infallible;
use fearless_simd::{Simd, f32x16, mask32x16};
use glam::Vec3;
use rand::Rng;
use std::cell::RefCell;

/// A chromatic medium as the monochrome medium of its shared majorant: the segments are
/// [`ChromaticSegment::shared`](crate::medium::ChromaticSegment), an invalid chromatic
/// segment an invalid one. Only its segments are used (the densities come from the cache).
struct SharedRate<'a, M: ?Sized, const N: usize>(&'a M);

impl<M: ChromaticMedium<N> + ?Sized, const N: usize> Medium for SharedRate<'_, M, N> {
    type Majorants<'b>
        =
        core::iter::Map<M::Majorants<'b>, fn(crate::medium::ChromaticSegment<N>) -> MajorantSegment>
    where
        Self: 'b;

    /// Channel 0's density (not used by the estimators, which ask [`Cached`]).
    fn density(&self, p: Vec3) -> f32 {
        self.0.densities(p).first().copied().unwrap_or(0.0)
    }

    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        crate::simd::density_per_lane(p, active, |q| self.density(q))
    }

    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        fn shared<const N: usize>(s: crate::medium::ChromaticSegment<N>) -> MajorantSegment {
            if s.is_valid() {
                s.shared()
            } else {
                MajorantSegment::new(s.t_min, s.t_max, f32::NAN)
            }
        }
        self.0.majorants(ray, t_max).map(shared::<N> as fn(_) -> _)
    }

    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: crate::SegmentUse) -> Self::Majorants<'_> {
        fn shared<const N: usize>(s: crate::medium::ChromaticSegment<N>) -> MajorantSegment {
            if s.is_valid() {
                s.shared()
            } else {
                MajorantSegment::new(s.t_min, s.t_max, f32::NAN)
            }
        }
        self.0
            .majorants_for(ray, t_max, use_)
            .map(shared::<N> as fn(_) -> _)
    }
}

/// One draw of the caller's stream.
#[derive(Clone, Copy, Debug)]
enum Draw {
    U32(u32),
    U64(u64),
}

/// The caller's stream, passed through and recorded (channel 0's run).
struct Recording<'a, R: ?Sized> {
    rng: &'a mut R,
    draws: Vec<Draw>,
}

impl<R: Rng + ?Sized> rand::TryRng for Recording<'_, R> {
    type Error = Infallible;
    fn try_next_u32(&mut self) -> Result<u32, Infallible> {
        let x = self.rng.next_u32();
        self.draws.push(Draw::U32(x));
        Ok(x)
    }
    fn try_next_u64(&mut self) -> Result<u64, Infallible> {
        let x = self.rng.next_u64();
        self.draws.push(Draw::U64(x));
        Ok(x)
    }
    /// Not recorded: the replay stops here.
    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Infallible> {
        self.rng.fill_bytes(dst);
        self.draws.push(Draw::U32(0));
        self.draws.push(Draw::U64(0));
        Ok(())
    }
}

/// Channel 0's draws, in order, then the caller's stream from the first draw that differs
/// in kind or runs past them (another channel's run).
struct Replay<'a, R: ?Sized> {
    draws: &'a [Draw],
    at: usize,
    rng: &'a mut R,
}

impl<R: Rng + ?Sized> Replay<'_, R> {
    fn next(&mut self) -> Option<Draw> {
        let d = self.draws.get(self.at).copied();
        self.at = self.draws.len().min(self.at + 1);
        d
    }
}

impl<R: Rng + ?Sized> rand::TryRng for Replay<'_, R> {
    type Error = Infallible;
    fn try_next_u32(&mut self) -> Result<u32, Infallible> {
        Ok(match self.next() {
            Some(Draw::U32(x)) => x,
            _ => {
                self.at = self.draws.len();
                self.rng.next_u32()
            }
        })
    }
    fn try_next_u64(&mut self) -> Result<u64, Infallible> {
        Ok(match self.next() {
            Some(Draw::U64(x)) => x,
            _ => {
                self.at = self.draws.len();
                self.rng.next_u64()
            }
        })
    }
    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Infallible> {
        self.at = self.draws.len();
        self.rng.fill_bytes(dst);
        Ok(())
    }
}

/// The lookups of channel 0's run, and how far another channel's run has read them.
struct Cache<const N: usize> {
    points: Vec<(u32, [f32; N])>,
    at: usize,
    recording: bool,
    /// Set at a channel's first point not in the cache: its later points are fresh.
    diverged: bool,
    /// Lookups made afresh by the channels after channel 0.
    extra: u32,
}

/// [`Densities`] of channel `c`, through the cache.
struct Cached<'a, M: ?Sized, const N: usize> {
    medium: &'a M,
    ray: &'a Ray,
    c: usize,
    cache: &'a RefCell<Cache<N>>,
}

impl<M: ChromaticMedium<N> + ?Sized, const N: usize> Densities for Cached<'_, M, N> {
    #[inline(always)]
    fn block(&self, t: &[f32; BLOCK], n: usize, out: &mut [f32; BLOCK]) -> u32 {
        let mut bad = 0;
        for l in 0..n {
            let (d, invalid) = self.one(t[l]);
            out[l] = d;
            bad |= (invalid as u32) << l;
        }
        bad
    }

    #[inline(always)]
    fn one(&self, t: f32) -> (f32, bool) {
        let mut cache = self.cache.borrow_mut();
        let key = t.to_bits();
        let ds = if cache.recording {
            let ds = self.medium.densities(self.ray.at(t));
            cache.points.push((key, ds));
            ds
        } else {
            let hit = match cache.points.get(cache.at) {
                Some(&(k, ds)) if !cache.diverged && k == key => Some(ds),
                _ => None,
            };
            match hit {
                Some(ds) => {
                    cache.at += 1;
                    ds
                }
                None => {
                    cache.diverged = true;
                    cache.extra += 1;
                    self.medium.densities(self.ray.at(t))
                }
            }
        };
        sanitise(ds[self.c])
    }
}

/// One chromatic estimate of the marching estimator `e`.
pub(crate) fn run<const N: usize, E, M, R>(
    e: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    rng: &mut R,
) -> ChromaticEstimate<N>
where
    E: Marching,
    M: ChromaticMedium<N> + ?Sized,
    R: Rng + ?Sized,
{
    let shared = SharedRate(medium);
    let mut table = ControlTable::empty();
    let mut est = ChromaticEstimate::empty();
    if let Err(bad) = prepare_for(e, &mut table, &shared, ray, t_max, None) {
        est.walk_status = bad.status;
        est.finish([bad.value; N]);
        return est;
    }
    let cache = RefCell::new(Cache {
        points: Vec::new(),
        at: 0,
        recording: true,
        diverged: false,
        extra: 0,
    });
    let mut values = [0.0f32; N];
    let mut draws = Vec::new();
    let mut keep = |est: &mut ChromaticEstimate<N>, c: usize, one: Estimate| {
        values[c] = one.value;
        est.invalid_densities[c] = one.invalid_densities;
        est.majorant_violations[c] = one.majorant_violations;
        if c == 0 {
            est.lookups = one.lookups;
            est.collisions = one.collisions;
        }
        if est.walk_status == Status::Complete && one.status != Status::Overflow {
            est.walk_status = one.status;
        }
    };
    for c in 0..N {
        let dens = Cached {
            medium,
            ray,
            c,
            cache: &cache,
        };
        let one = if c == 0 {
            let mut rec = Recording {
                rng: &mut *rng,
                draws: Vec::new(),
            };
            let one = e.march(&shared, &dens, ray, t_max, &table, None, &mut rec);
            draws = rec.draws;
            let mut k = cache.borrow_mut();
            k.recording = false;
            one
        } else {
            {
                let mut k = cache.borrow_mut();
                k.at = 0;
                k.diverged = false;
            }
            let mut rep = Replay {
                draws: &draws,
                at: 0,
                rng: &mut *rng,
            };
            e.march(&shared, &dens, ray, t_max, &table, None, &mut rep)
        };
        keep(&mut est, c, one);
    }
    est.lookups += cache.borrow().extra;
    est.finish(values);
    est
}
