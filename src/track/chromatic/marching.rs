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
//!
//! # Lanes
//!
//! The chromatic batch API ([`jobs`]) runs the same algorithm with its lookups from
//! [`LaneLookups`]: the blocks the monochrome lanes evaluate together (a jittered comb's 16
//! points inside one segment, placed in `f64` lanes by [`comb_lanes`]; the power series'
//! sure terms; a block across segment boundaries) go to one
//! [`ChromaticMedium::densities_lanes`] call for every channel, recorded for the other
//! channels as a block. The points are the scalar path's (the same correctly rounded
//! operations) and each channel adds its integrands as the monochrome paths do, so a lane
//! estimate is the scalar chromatic estimate with lane lookups in place of scalar ones:
//! bitwise the same where the medium's lane lookups are bitwise its scalar ones (voxel
//! grids, ramps, tinted grids), and with equal channels, channel by channel, bitwise the
//! monochrome lanes' estimate. The record's allocations are kept from one job to the next,
//! and the table of a segment all jobs share is built once per batch.

use super::ChromaticEstimate;
use crate::Ray;
use crate::medium::{ChromaticMedium, MajorantSegment, Medium};
use crate::simd::Vec3x16;
use crate::track::marching::{
    BLOCK, Comb, ControlSegment, ControlTable, Densities, Marching, comb_lanes, comb_point,
    prepare_for,
};
use crate::track::walk::{Jobs, RayLanes, sanitise};
use crate::track::{Estimate, Status};
use core::convert::Infallible;
use fearless_simd::{Simd, SimdFrom, SimdMask, f32x16, mask32x16};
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

/// Where every channel's raw density at a point comes from: [`ScalarLookups`] one point
/// at a time ([`ChromaticMedium::densities`], the scalar chromatic estimate), or
/// [`LaneLookups`], a block of up to 16 points in one
/// [`ChromaticMedium::densities_lanes`] call (the chromatic batch API).
trait Lookups<const N: usize> {
    /// Every channel's density at distance `t`.
    fn one(&self, t: f32) -> [f32; N];

    /// Every channel's density at the distances `t[from..n]` into `out[from..n]`.
    fn block(&self, t: &[f32; BLOCK], from: usize, n: usize, out: &mut [[f32; N]; BLOCK]);

    /// Every channel's density at the comb points `j..j + n` (inside segment `c`) into
    /// `out[..n]`.
    fn comb(&self, c: &ControlSegment, comb: &Comb, j: u32, n: usize, out: &mut [[f32; N]; BLOCK]);
}

/// [`Lookups`] by [`ChromaticMedium::densities`], point by point, at [`Ray::at`].
struct ScalarLookups<'a, M: ?Sized> {
    medium: &'a M,
    ray: &'a Ray,
}

impl<M: ChromaticMedium<N> + ?Sized, const N: usize> Lookups<N> for ScalarLookups<'_, M> {
    #[inline(always)]
    fn one(&self, t: f32) -> [f32; N] {
        self.medium.densities(self.ray.at(t))
    }

    #[inline(always)]
    fn block(&self, t: &[f32; BLOCK], from: usize, n: usize, out: &mut [[f32; N]; BLOCK]) {
        for l in from..n {
            out[l] = self.one(t[l]);
        }
    }

    #[inline(always)]
    fn comb(&self, c: &ControlSegment, comb: &Comb, j: u32, n: usize, out: &mut [[f32; N]; BLOCK]) {
        for (l, o) in out.iter_mut().enumerate().take(n) {
            *o = self.one(comb_point(c, comb, j + l as u32));
        }
    }
}

/// [`Lookups`] by [`ChromaticMedium::densities_lanes`], a block of points in one call; the
/// points `origin + dir * t` computed in the lanes as [`Ray::at`] computes them, and a
/// comb's points as the monochrome lanes place them ([`comb_lanes`]), so the same points
/// as the scalar path. Single lookups call [`ChromaticMedium::densities`], as the
/// monochrome lanes do.
struct LaneLookups<'a, S: Simd, M: ?Sized> {
    medium: &'a M,
    ray: Ray,
    lanes: RayLanes<S>,
}

impl<S: Simd, M: ?Sized> LaneLookups<'_, S, M> {
    /// Every channel's density at the lanes `from..n` of `t`, into `out[from..n]`.
    #[inline(always)]
    fn lanes<const N: usize>(
        &self,
        t: f32x16<S>,
        from: usize,
        n: usize,
        out: &mut [[f32; N]; BLOCK],
    ) where
        M: ChromaticMedium<N>,
    {
        let simd = t.simd;
        let used = mask32x16::from_bitmask(simd, ((1u64 << n) - (1u64 << from)) as _);
        let (o, d) = (&self.lanes.origin, &self.lanes.dir);
        let p = Vec3x16 {
            x: o.x + d.x * t,
            y: o.y + d.y * t,
            z: o.z + d.z * t,
        };
        let raw = self.medium.densities_lanes(&p, used);
        for (c, r) in raw.iter().enumerate() {
            let r: [f32; BLOCK] = (*r).into();
            for l in from..n {
                out[l][c] = r[l];
            }
        }
    }
}

impl<S: Simd, M: ChromaticMedium<N> + ?Sized, const N: usize> Lookups<N> for LaneLookups<'_, S, M> {
    #[inline(always)]
    fn one(&self, t: f32) -> [f32; N] {
        self.medium.densities(self.ray.at(t))
    }

    #[inline(always)]
    fn block(&self, t: &[f32; BLOCK], from: usize, n: usize, out: &mut [[f32; N]; BLOCK]) {
        let simd = self.lanes.origin.x.simd;
        self.lanes(f32x16::simd_from(simd, *t), from, n, out);
    }

    #[inline(always)]
    fn comb(&self, c: &ControlSegment, comb: &Comb, j: u32, n: usize, out: &mut [[f32; N]; BLOCK]) {
        let simd = self.lanes.origin.x.simd;
        self.lanes(comb_lanes(simd, c, comb, j), 0, n, out);
    }
}

/// What channel 0's run asked for, in order: a point, or a block of a comb's points (the
/// comb's and its segment's numbers, which fix the points).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Key {
    Point(u32),
    Comb {
        segment: [u64; 3],
        comb: [u64; 2],
        j: u32,
        n: u32,
    },
}

impl Key {
    #[inline(always)]
    fn comb(c: &ControlSegment, comb: &Comb, j: u32, n: usize) -> Key {
        let t = (c.t0.to_bits() as u64) << 32 | c.t1.to_bits() as u64;
        Key::Comb {
            segment: [t, c.start.to_bits(), c.inv.to_bits()],
            comb: [comb.offset.to_bits(), comb.h.to_bits()],
            j,
            n: n as u32,
        }
    }
}

/// The lookups of channel 0's run (what it asked, and every channel's raw density at each
/// point, in order), and how far another channel's run has read them.
struct Cache<const N: usize> {
    keys: Vec<Key>,
    densities: Vec<[f32; N]>,
    at_key: usize,
    at_density: usize,
    recording: bool,
    /// Set at a channel's first lookup not in the cache: its later lookups are fresh.
    diverged: bool,
    /// Lookups made afresh by the channels after channel 0.
    extra: u32,
}

impl<const N: usize> Cache<N> {
    fn new() -> Cache<N> {
        Cache {
            keys: Vec::new(),
            densities: Vec::new(),
            at_key: 0,
            at_density: 0,
            recording: true,
            diverged: false,
            extra: 0,
        }
    }

    /// Empty, recording (the allocations kept for the next estimate).
    fn clear(&mut self) {
        self.keys.clear();
        self.densities.clear();
        self.recording = true;
        self.extra = 0;
        self.rewind();
    }

    /// Read from the start (the next channel's run).
    fn rewind(&mut self) {
        self.at_key = 0;
        self.at_density = 0;
        self.diverged = false;
    }

    /// Where the densities of `key` (of `n` points) start, when the next lookup of the
    /// record is `key`; otherwise the run has diverged, and the `n` fresh lookups are
    /// counted.
    #[inline(always)]
    fn read(&mut self, key: Key, n: usize) -> Option<usize> {
        if !self.diverged && self.keys.get(self.at_key) == Some(&key) {
            let at = self.at_density;
            self.at_key += 1;
            self.at_density += n;
            Some(at)
        } else {
            self.diverged = true;
            self.extra += n as u32;
            None
        }
    }
}

/// [`Densities`] of channel `c`, through the cache, its lookups from `K`.
struct Cached<'a, K, const N: usize> {
    lookups: &'a K,
    c: usize,
    cache: &'a RefCell<Cache<N>>,
}

impl<K: Lookups<N>, const N: usize> Cached<'_, K, N> {
    /// The raw densities at `t[..n]` into `raw[..n]`, from the record or afresh.
    #[inline(always)]
    fn raw_block(&self, t: &[f32; BLOCK], n: usize, raw: &mut [[f32; N]; BLOCK]) {
        let mut cache = self.cache.borrow_mut();
        let cache = &mut *cache;
        if cache.recording {
            self.lookups.block(t, 0, n, raw);
            cache
                .keys
                .extend(t[..n].iter().map(|t| Key::Point(t.to_bits())));
            cache.densities.extend_from_slice(&raw[..n]);
            return;
        }
        for l in 0..n {
            match cache.read(Key::Point(t[l].to_bits()), 1) {
                Some(at) => raw[l] = cache.densities[at],
                None => {
                    // Diverged: this point and the rest of the block afresh.
                    cache.extra += (n - l - 1) as u32;
                    self.lookups.block(t, l, n, raw);
                    return;
                }
            }
        }
    }
}

impl<K: Lookups<N>, const N: usize> Densities for Cached<'_, K, N> {
    #[inline(always)]
    fn block(&self, t: &[f32; BLOCK], n: usize, out: &mut [f32; BLOCK]) -> u32 {
        let mut raw = [[0.0f32; N]; BLOCK];
        self.raw_block(t, n, &mut raw);
        let mut bad = 0;
        for l in 0..n {
            let (d, invalid) = sanitise(raw[l][self.c]);
            out[l] = d;
            bad |= (invalid as u32) << l;
        }
        bad
    }

    #[inline(always)]
    fn one(&self, t: f32) -> (f32, bool) {
        let mut cache = self.cache.borrow_mut();
        let key = Key::Point(t.to_bits());
        let ds = if cache.recording {
            let ds = self.lookups.one(t);
            cache.keys.push(key);
            cache.densities.push(ds);
            ds
        } else {
            match cache.read(key, 1) {
                Some(at) => cache.densities[at],
                None => self.lookups.one(t),
            }
        };
        sanitise(ds[self.c])
    }

    /// The comb's block from the record (one key for its points) or afresh, each point's
    /// integrand added as the monochrome paths add it (`d as f64 * c.inv`, the same
    /// correctly rounded operations in lanes or not; the lanes past `n` would add `+0`).
    #[inline(always)]
    fn comb_add(
        &self,
        seg: &ControlSegment,
        comb: &Comb,
        j: u32,
        n: usize,
        acc: &mut [f64; BLOCK],
    ) -> u32 {
        let mut raw = [[0.0f32; N]; BLOCK];
        {
            let mut cache = self.cache.borrow_mut();
            let cache = &mut *cache;
            let key = Key::comb(seg, comb, j, n);
            if cache.recording {
                self.lookups.comb(seg, comb, j, n, &mut raw);
                cache.keys.push(key);
                cache.densities.extend_from_slice(&raw[..n]);
            } else {
                match cache.read(key, n) {
                    Some(at) => raw[..n].copy_from_slice(&cache.densities[at..at + n]),
                    None => self.lookups.comb(seg, comb, j, n, &mut raw),
                }
            }
        }
        let mut bad = 0;
        for l in 0..n {
            let (d, invalid) = sanitise(raw[l][self.c]);
            acc[l] += d as f64 * seg.inv;
            bad |= (invalid as u32) << l;
        }
        bad
    }
}

/// What one chromatic marching estimate needs besides the medium, kept from one estimate
/// to the next of a batch: the recorded draws and the lookups' record.
struct Scratch<const N: usize> {
    draws: Vec<Draw>,
    cache: RefCell<Cache<N>>,
}

impl<const N: usize> Scratch<N> {
    fn new() -> Scratch<N> {
        Scratch {
            draws: Vec::new(),
            cache: RefCell::new(Cache::new()),
        }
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
    if let Err(bad) = prepare_for(e, &mut table, &shared, ray, t_max, None) {
        return rejected(bad);
    }
    let lookups = ScalarLookups { medium, ray };
    run_channels(
        e,
        &shared,
        &lookups,
        ray,
        t_max,
        &table,
        &mut Scratch::new(),
        rng,
    )
}

/// The estimate of a ray that [`prepare_for`] rejected.
fn rejected<const N: usize>(bad: Estimate) -> ChromaticEstimate<N> {
    let mut est = ChromaticEstimate::empty();
    est.walk_status = bad.status;
    est.finish([bad.value; N]);
    est
}

/// The monochrome algorithm once per channel on `table` (prepared for `e`), channel 0's
/// draws replayed and its lookups (from `lookups`) read back by the others.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn run_channels<const N: usize, E, M, K, R>(
    e: &E,
    shared: &SharedRate<'_, M, N>,
    lookups: &K,
    ray: &Ray,
    t_max: f32,
    table: &ControlTable,
    scratch: &mut Scratch<N>,
    rng: &mut R,
) -> ChromaticEstimate<N>
where
    E: Marching,
    M: ChromaticMedium<N> + ?Sized,
    K: Lookups<N>,
    R: Rng + ?Sized,
{
    let mut est = ChromaticEstimate::empty();
    scratch.cache.get_mut().clear();
    let mut values = [0.0f32; N];
    let keep = |est: &mut ChromaticEstimate<N>, c: usize, one: Estimate| {
        est.invalid_densities[c] = one.invalid_densities;
        est.majorant_violations[c] = one.majorant_violations;
        if c == 0 {
            est.lookups = one.lookups;
            est.collisions = one.collisions;
        }
        if est.walk_status == Status::Complete && one.status != Status::Overflow {
            est.walk_status = one.status;
        }
        one.value
    };
    #[allow(clippy::needless_range_loop)] // `c` also picks the channel and the record's role
    for c in 0..N {
        let dens = Cached {
            lookups,
            c,
            cache: &scratch.cache,
        };
        let one = if c == 0 {
            let mut rec = Recording {
                rng: &mut *rng,
                draws: core::mem::take(&mut scratch.draws),
            };
            rec.draws.clear();
            let one = e.march(shared, &dens, ray, t_max, table, None, &mut rec);
            scratch.draws = rec.draws;
            scratch.cache.borrow_mut().recording = false;
            one
        } else {
            scratch.cache.borrow_mut().rewind();
            let mut rep = Replay {
                draws: &scratch.draws,
                at: 0,
                rng: &mut *rng,
            };
            e.march(shared, &dens, ray, t_max, table, None, &mut rep)
        };
        values[c] = keep(&mut est, c, one);
    }
    est.lookups = est.lookups.saturating_add(scratch.cache.borrow().extra);
    est.finish(values);
    est
}

/// The chromatic batch of a marching estimator: each job on its own stream, as
/// [`run`] computes it, with its lookups from [`LaneLookups`] at the jobs' SIMD level
/// (dispatched once per batch), the table of a segment all jobs share built once, and the
/// record's allocations kept from one job to the next. An estimator whose lookups each
/// depend on the one before ([`Marching::LANES`] `false`: the cumulative power series) runs
/// [`run`] per job, as its monochrome batch does.
pub(crate) fn jobs<const N: usize, E, M>(
    e: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [ChromaticEstimate<N>],
) where
    E: Marching + super::ChromaticEstimator,
    M: ChromaticMedium<N> + ?Sized,
{
    if !E::LANES {
        return super::scalar_channel_jobs(e, medium, jobs, out);
    }
    super::lanes::dispatch_level(
        jobs.level(),
        MarchingLanes {
            e,
            medium,
            jobs,
            out,
        },
    );
}

/// [`jobs`]'s lane work, run at a level by [`dispatch_level`](super::lanes::dispatch_level).
struct MarchingLanes<'a, 'j, E, M: ?Sized, const N: usize> {
    e: &'a E,
    medium: &'a M,
    jobs: &'a Jobs<'j>,
    out: &'a mut [ChromaticEstimate<N>],
}

impl<E, M, const N: usize> super::lanes::LaneTask for MarchingLanes<'_, '_, E, M, N>
where
    E: Marching + super::ChromaticEstimator,
    M: ChromaticMedium<N> + ?Sized,
{
    #[inline(always)]
    fn run<S: Simd>(self, simd: S) {
        let MarchingLanes {
            e,
            medium,
            jobs,
            out,
        } = self;
        let shared = SharedRate(medium);
        let common = jobs.common_segment().map(|(ray, t_max)| {
            let mut table = ControlTable::empty();
            prepare_for(e, &mut table, &shared, &ray, t_max, None).map(|()| table)
        });
        let mut own = ControlTable::empty();
        let mut scratch = Scratch::new();
        for (i, o) in out.iter_mut().enumerate().take(jobs.len()) {
            let job = jobs.get(i);
            let table = match &common {
                Some(table) => table.as_ref().map_err(|est| *est),
                None => {
                    own.clear();
                    prepare_for(e, &mut own, &shared, &job.ray, job.t_max, None).map(|()| &own)
                }
            };
            *o = match table {
                Ok(table) => {
                    let lookups = LaneLookups {
                        medium,
                        ray: job.ray,
                        lanes: RayLanes::splat(simd, &job.ray),
                    };
                    run_channels(
                        e,
                        &shared,
                        &lookups,
                        &job.ray,
                        job.t_max,
                        table,
                        &mut scratch,
                        &mut job.rng(),
                    )
                }
                Err(est) => rejected(est),
            };
        }
    }

    fn fallback(self) {
        super::scalar_channel_jobs(self.e, self.medium, self.jobs, self.out)
    }
}
