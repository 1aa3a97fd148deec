//! The jobs of a batch, as [`TransmittanceEstimator::estimate_jobs`] receives them (the
//! [`batch`](crate::batch) API builds them and re-exports these types), the scalar engine,
//! and the one dispatch of a batch onto its SIMD level.

use crate::simd::fearless_simd::{Level, Simd};
use crate::simd::{EstimateRng, ray_key, seed_key, stream_state};
use crate::{Estimate, Medium, Ray, TransmittanceEstimator};

/// A run of estimates for [`TransmittanceEstimator::estimate_jobs`]: job `i` (for `i` below
/// [`len`](Self::len)) is a ray, a `t_max` and the estimate's random stream.
#[derive(Clone, Copy, Debug)]
pub struct Jobs<'a> {
    source: Source<'a>,
    first: u64,
    len: usize,
    level: Level,
}

#[derive(Clone, Copy, Debug)]
enum Source<'a> {
    /// Job `i` is ray `first + i` of a wavefront, sample 0.
    Rays {
        rays: &'a [Ray],
        t_max: &'a [f32],
        seed_key: u64,
    },
    /// Job `i` is sample `first + i` of one segment (ray 0).
    Samples { ray: Ray, t_max: f32, ray_key: u64 },
}

/// One job of a [`Jobs`]: estimate the transmittance over `[0, t_max]` of `ray` with the
/// random stream [`rng`](Self::rng).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Job {
    /// The ray.
    pub ray: Ray,
    /// The end of the segment (may be NaN or negative: the estimate then reports
    /// `Status::InvalidInput`, as [`estimate`](TransmittanceEstimator::estimate) does).
    pub t_max: f32,
    stream: [u32; 4],
}

impl Job {
    /// The estimate's random stream (a fresh copy each call).
    pub fn rng(&self) -> EstimateRng {
        EstimateRng::from_state(self.stream)
    }

    #[inline(always)]
    pub(crate) fn stream(&self) -> [u32; 4] {
        self.stream
    }
}

impl<'a> Jobs<'a> {
    /// The jobs `first..first + rays.len()` of a wavefront, `rays[i]` over `[0, t_max[i]]`.
    pub(crate) fn rays(
        rays: &'a [Ray],
        t_max: &'a [f32],
        first: u64,
        seed: u64,
        level: Level,
    ) -> Jobs<'a> {
        Jobs {
            source: Source::Rays {
                rays,
                t_max,
                seed_key: seed_key(seed),
            },
            first,
            len: rays.len().min(t_max.len()),
            level,
        }
    }

    /// Samples `first..first + len` of one segment.
    pub(crate) fn samples(
        ray: Ray,
        t_max: f32,
        first: u64,
        len: usize,
        seed: u64,
        level: Level,
    ) -> Jobs<'a> {
        Jobs {
            source: Source::Samples {
                ray,
                t_max,
                ray_key: ray_key(seed_key(seed), 0),
            },
            first,
            len,
            level,
        }
    }

    /// The number of jobs.
    pub fn len(&self) -> usize {
        self.len
    }

    /// `true` when there is no job.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The SIMD level the batch runs at.
    pub fn level(&self) -> Level {
        self.level
    }

    /// The one segment every job estimates, when they all estimate the same
    /// ([`estimate_stats`](crate::batch::estimate_stats)'s jobs).
    pub fn common_segment(&self) -> Option<(Ray, f32)> {
        match self.source {
            Source::Samples { ray, t_max, .. } => Some((ray, t_max)),
            Source::Rays { .. } => None,
        }
    }

    /// Job `i`.
    ///
    /// # Panics
    ///
    /// When `i >= self.len()`.
    #[inline(always)]
    pub fn get(&self, i: usize) -> Job {
        assert!(i < self.len, "job {i} of a batch of {}", self.len);
        let index = self.first + i as u64;
        match self.source {
            Source::Rays {
                rays,
                t_max,
                seed_key,
            } => Job {
                ray: rays[i],
                t_max: t_max[i],
                stream: stream_state(ray_key(seed_key, index), 0),
            },
            Source::Samples {
                ray,
                t_max,
                ray_key,
            } => Job {
                ray,
                t_max,
                stream: stream_state(ray_key, index),
            },
        }
    }
}

/// The scalar engine: one [`estimate`](TransmittanceEstimator::estimate) per job, with the
/// job's own stream, into `out` (as long as `jobs`). The default of
/// [`TransmittanceEstimator::estimate_jobs`].
pub fn scalar_jobs<E: TransmittanceEstimator + ?Sized, M: Medium + ?Sized>(
    estimator: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [Estimate],
) {
    for (i, o) in out.iter_mut().enumerate().take(jobs.len()) {
        let job = jobs.get(i);
        *o = estimator.estimate(medium, &job.ray, job.t_max, &mut job.rng());
    }
}

/// An estimator whose batches run on 16 SIMD lanes: [`dispatch`] runs
/// [`lane_jobs`](Self::lane_jobs) at a batch's level.
pub(crate) trait LaneJobs: TransmittanceEstimator {
    /// One estimate per job of `jobs` into `out`, on the lanes of `simd`. Everything it
    /// calls must be `#[inline(always)]`, so that the code is compiled for the instruction
    /// set `dispatch` enables.
    fn lane_jobs<S: Simd, M: Medium + ?Sized>(
        &self,
        simd: S,
        medium: &M,
        jobs: &Jobs<'_>,
        out: &mut [Estimate],
    );
}

/// Run `e`'s [`LaneJobs::lane_jobs`] at the jobs' level: the one place a batch chooses its
/// instruction set, once per batch.
///
/// On x86-64 one monomorphisation per level that can run there, AVX-512, AVX2 and SSE2
/// (fearless_simd's `dispatch!` would also compile SSE4.2, which gains these walks nothing
/// over SSE2, and runs the SSE2 code); elsewhere fearless_simd's `dispatch!`.
#[inline(always)]
pub(crate) fn dispatch<E: LaneJobs + ?Sized, M: Medium + ?Sized>(
    e: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [Estimate],
) {
    let level = jobs.level();
    #[cfg(target_arch = "x86_64")]
    {
        if let Some(t) = level.as_avx512() {
            return t.vectorize(
                #[inline(always)]
                || e.lane_jobs(t, medium, jobs, out),
            );
        }
        if let Some(t) = level.as_avx2() {
            return t.vectorize(
                #[inline(always)]
                || e.lane_jobs(t, medium, jobs, out),
            );
        }
        match level.as_sse2().or(Level::baseline().as_sse2()) {
            Some(t) => t.vectorize(
                #[inline(always)]
                || e.lane_jobs(t, medium, jobs, out),
            ),
            // x86-64 always has SSE2; this is only for completeness.
            None => scalar_jobs(e, medium, jobs, out),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    fearless_simd::dispatch!(level, simd => e.lane_jobs(simd, medium, jobs, out))
}
