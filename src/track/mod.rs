//! Transmittance estimators.
//!
//! The null-collision trackers (`DeltaTracking` … `NextFlightRatioTracking`) are small
//! collision rules on top of one driver, which walks the majorant segments, samples the
//! tentative collisions (restarting at every segment boundary, which is exact by
//! memorylessness), looks densities up, counts cost and violations and enforces the
//! collision budget. Each rule is written once, generic over [`Real`](crate::simd::Real),
//! so that the scalar path and the SIMD lanes share it.
//!
//! # Constructors
//!
//! As rand_distr's distributions: `new` takes an estimator's defining parameters
//! ([`RatioDeltaTracking::new`]`(threshold)`, [`UnbiasedRayMarching::new`]`(p_z, k, c)`,
//! [`DebiasedRayMarching::new`]`(q, max_level)`,
//! [`PowerSeriesCmf::new`]`(quantile, extra_sure_terms)`) and returns `Result<_, `[`ParamError`](crate::ParamError)`>`, the
//! error saying what is wrong and naming the parameter; an estimator with no defining
//! parameter ([`DeltaTracking`], [`RatioTracking`], [`ResidualRatioTracking`], the
//! next-flight trackers, [`PowerSeriesCumulative`]) has a `new()` that cannot fail and so
//! returns the estimator itself. Budgets and caps are `with_*` builders on the value, each
//! checked and returning `Result`: `with_max_collisions` on every tracker, `with_max_order`
//! on the power series and unbiased ray marching, the comb and base-sample sizes of ray
//! marching. [`Default`] is the recommended parameters, each documented on its `Default`
//! impl (and equal to `new()` where there is no defining parameter). [`AnyEstimator`] holds
//! any of them.
//!
//! # Provenance
//!
//! Each estimator against the public code or text it comes from, compared side by side
//! (issue 15). Delta, ratio and next-flight ratio tracking and the cumulative power series
//! were run against the 1D harness of Georgiev et al. 2019
//! (ZackMisso/TransmittanceEstimation) on eight media and majorant cases, 10^6 estimates
//! each, as issue 15 reports: the same variance in every case (`|z| <= 2.8`). The figures
//! for the others come from the closed forms
//! (`cargo test --release --test moments power_series_cmf -- --nocapture`,
//! `cargo test --release --test efficiency power_series_cmf -- --nocapture`) and from
//! `cargo run --release --example parity_measure` (10^6 estimates per row); each
//! estimator's docs give the details.
//!
//! | estimator | source | parameters as published | the crate's defaults, where they differ, and why |
//! | --- | --- | --- | --- |
//! | [`DeltaTracking`] | Woodcock et al. 1965; harness `track_length.cpp` | majorant only | none |
//! | [`RatioTracking`] | Cramer 1978, Novák et al. 2014; harness `ratio_tracking.cpp` | majorant only | stops once the weight is exactly 0 (a collision at `mu == mubar`) or below `f32::MIN_POSITIVE` (flushed to 0, a bias below `1.2e-38`), where the harness keeps walking: the same values for fewer lookups |
//! | [`NextFlightRatioTracking`] | Cramer 1978; harness `next_flight_ratio.cpp` | majorant only | a running product where the harness re-multiplies all ratios at each collision: the same values in `O(N)` |
//! | [`ResidualRatioTracking`] | Novák, Selle, Jarosz 2014 | control and residual majorant | taken from the [`MajorantSegment`](crate::MajorantSegment)s |
//! | [`NextFlightDeltaTracking`] | the seed course, as the project reference records it | a bounding majorant | none |
//! | [`RatioDeltaTracking`] | Fong et al. 2017, "Production Volume Rendering" (SIGGRAPH course), as the project reference records it | switch to delta tracking once the weight is below 0.1 | none; the other rule in public code (below 0.1 survive with probability `w` and reset `w = 1`) is not offered: as efficient in a thin medium, 2.7 to 4.8 times less in a thick one (see its docs) |
//! | [`PowerSeriesCumulative`] | Georgiev et al. 2019; harness `pseries_cumulative.cpp` | roulette `min(1, abs(W_k))` | samples proportional to the majorant segments (the harness: uniform in length, the same under its constant majorants) |
//! | [`PowerSeriesCmf`] | Georgiev et al. 2019; harness `pseries_cdf.cpp` | terms `0..=Q+1` surely, `Q` the 0.99 quantile of `Poisson(tau_c)`, then term `i` with probability `tau_c / i` | none (`new(0.99, 1)`); the paper's text read literally, `0..=Q` (`new(0.99, 0)`, this crate's former default), has 12.4 times the variance for 0.91 times the lookups on density 1 under control 4; a sample with `X = 0` ends the series (the same values, fewer lookups) |
//! | [`UnbiasedRayMarching`] | Kettunen et al. 2021 (pseudo-code and parameters); C. Peters' public GLSL implementation (2025) | `p_z = 0.9`, `K = 2`, `c = 2`; `M = max(1, round(N_CMF(tau_c) / (E[N] + 1)))`; jittered combs; every estimate a pivot | `tau_c` from the majorant (Peters: a mean-density grid; the crate's media provide no mean): a larger comb, 1.34 to 3.55 times as efficient on a ramp (see its docs); order capped at 32 and reported (`P(N > 32) < 1e-28`; Peters truncates at 8, silently) |
//! | [`DebiasedRayMarching`] | Misso et al. 2022; Blender Cycles `volume_transmittance` (`shade_volume.h`) | `P(J = j) = 0.9 * 0.1^j`, the tail lumped into `J = 4`; `k = clamp(round((max - min) L), 1, 1024)` per octree-node group | `k` from the majorant's depth over the whole ray (the crate's segments carry no minorant: their control need not bound the density from below, so a zero range would not mean a constant density): 1.9 to 8.0 times as efficient on a ramp, 4.5 times the lookups on a constant density, where both are exact (see its docs); the level drawn per estimate, where Cycles shares it across pixels |

mod any;
pub(crate) mod chromatic;
pub(crate) mod marching;
pub(crate) mod null_collision;
pub(crate) mod walk;

pub use any::{AnyEstimator, UnknownEstimator};
pub use chromatic::{ChromaticEstimate, ChromaticEstimator, SpectralNorm, SpectralTracking};
pub use marching::{
    DebiasedRayMarching, PowerSeriesCmf, PowerSeriesCumulative, UnbiasedRayMarching,
};
pub use null_collision::{
    DeltaTracking, NextFlightDeltaTracking, NextFlightRatioTracking, RatioDeltaTracking,
    RatioTracking, ResidualRatioTracking,
};

use crate::error::InputError;
use crate::{Medium, Ray};
use rand::Rng;

/// The default collision budget of one walk: `2^24` tentative collisions.
///
/// A walk that needs more (a majorant optical depth far above ten million, or a ray so
/// long that `t + dt` no longer moves in `f32`) stops there and says so in
/// [`Estimate::status`] instead of hanging.
pub const DEFAULT_MAX_COLLISIONS: u32 = 1 << 24;

/// How a walk ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Status {
    /// The walk ended normally: `value` is a sample of the estimator.
    Complete,
    /// The walk hit its collision budget; `value` is what the walk had when it stopped and
    /// is not a sample of the estimator.
    BudgetExhausted,
    /// The estimate overflowed `f32` (a ratio-family weight exploding under a majorant far
    /// below the density, or a power series whose terms grow to about `e^(tau - tau_c)`
    /// under a control far below it); `value` is not finite.
    Overflow,
    /// The input was rejected before any walk; `value` is 0 and the cost is 0.
    InvalidInput(InputError),
    /// The medium yielded a segment that is not [`MajorantSegment::is_valid`](crate::MajorantSegment::is_valid)
    /// or out of order; the walk stopped there.
    InvalidMedium,
    /// The estimate's arithmetic lost the precision of its `f32` value: the terms of a
    /// power series of alternating sign cancelled so far that their `f64` rounding may
    /// exceed the value's resolution (a control far below the density, where the terms
    /// grow to about `e^(tau - tau_c)`). `value` is finite but not a reliable sample.
    PrecisionLost,
}

/// One estimate of transmittance and what it cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// The estimated transmittance (a random variable whose mean is the transmittance).
    pub value: f32,
    /// Density evaluations.
    pub lookups: u32,
    /// Tentative (real or null) collisions sampled.
    pub collisions: u32,
    /// Lookups that found the density above the bound the estimator relies on (the
    /// majorant; for residual ratio tracking, `|density - control|` above the residual
    /// majorant). Non-zero means the delta-tracking family is biased on this ray.
    pub majorant_violations: u32,
    /// Lookups that returned a NaN, infinite or negative density, each taken as 0.
    pub invalid_densities: u32,
    /// How the walk ended.
    pub status: Status,
}

impl Estimate {
    pub(crate) fn empty() -> Estimate {
        Estimate {
            value: 0.0,
            lookups: 0,
            collisions: 0,
            majorant_violations: 0,
            invalid_densities: 0,
            status: Status::Complete,
        }
    }

    pub(crate) fn invalid(e: InputError) -> Estimate {
        Estimate {
            status: Status::InvalidInput(e),
            ..Estimate::empty()
        }
    }

    /// `true` when the walk ended normally and the medium answered only valid values:
    /// `value` is then a sample of the estimator.
    pub fn is_clean(&self) -> bool {
        self.status == Status::Complete && self.invalid_densities == 0
    }
}

/// A transmittance estimator: from one random walk, an estimate of
/// `T = exp(-integral of density)` over `[0, t_max]` of a ray.
///
/// The shape follows rand's distributions: the estimator is a small value holding its
/// parameters, and `estimate` borrows the medium and the generator.
pub trait TransmittanceEstimator: Sync {
    /// One estimate of the transmittance over `[0, t_max]` of `ray` (`t_max` may be
    /// `f32::INFINITY`). A `t_max` that is NaN or negative gives `Status::InvalidInput`.
    fn estimate<M: Medium + ?Sized, R: Rng + ?Sized>(
        &self,
        medium: &M,
        ray: &Ray,
        t_max: f32,
        rng: &mut R,
    ) -> Estimate;

    /// One walk over `[0, t_max]`, and the whole transmittance function it estimates,
    /// evaluated at `distances` (sorted, within `[0, t_max]`) into `out`. Each `out[i]` is an
    /// unbiased estimate of `T(distances[i])`, and the returned estimate is that of `t_max`.
    ///
    /// Every `out[i]` is written whatever the status, except `Status::InvalidInput`, which
    /// leaves `out` as it was; on `Status::InvalidMedium` the points past the invalid
    /// segment hold the estimate's value.
    fn estimate_curve<M: Medium + ?Sized, R: Rng + ?Sized>(
        &self,
        medium: &M,
        ray: &Ray,
        t_max: f32,
        distances: &[f32],
        out: &mut [f32],
        rng: &mut R,
    ) -> Estimate;

    /// One estimate per job of `jobs` into `out` (which is as long as `jobs`): the engine of
    /// the [`batch`](crate::batch) API, called once per batch of up to
    /// [`BATCH`](crate::batch::BATCH) estimates inside a rayon task.
    ///
    /// The default runs [`estimate`](Self::estimate) once per job with the job's own random
    /// stream ([`Job::rng`](crate::batch::Job::rng)), so any estimator works in the batch
    /// API. The null-collision trackers override it with 16 SIMD lanes across estimates at
    /// the jobs' [`level`](crate::batch::Jobs::level); the ray-marching estimators and
    /// [`PowerSeriesCmf`] with lanes across the lookups of one estimate (a comb's points,
    /// the sure terms); [`PowerSeriesCumulative`], whose every lookup depends on the one
    /// before, keeps the default. An override must give each job the estimate of its own
    /// stream, independent of the other jobs, so that the batch API's output does not depend
    /// on how the work is cut.
    fn estimate_jobs<M: Medium + ?Sized>(
        &self,
        medium: &M,
        jobs: &walk::Jobs<'_>,
        out: &mut [Estimate],
    ) {
        walk::scalar_jobs(self, medium, jobs, out)
    }
}

/// Implements [`TransmittanceEstimator`] and [`LaneJobs`](walk::LaneJobs) for `$t` from
/// its family's three functions: `$estimate(e, medium, ray, t_max, curve, rng)` (the scalar
/// estimate, with its curve when `curve` is `Some((distances, out))`),
/// `$jobs(e, medium, jobs, out)` (the batch, documented by `$jobs_doc`) and
/// `$lanes(simd, e, medium, jobs, out)` (the batch on the lanes of `simd`, which
/// [`walk::dispatch`] calls once per batch).
macro_rules! family_estimator {
    ($t:ty, $estimate:path, $jobs:path, $lanes:path, $jobs_doc:literal) => {
        impl $crate::TransmittanceEstimator for $t {
            #[inline]
            fn estimate<M: $crate::Medium + ?Sized, R: rand::Rng + ?Sized>(
                &self,
                medium: &M,
                ray: &$crate::Ray,
                t_max: f32,
                rng: &mut R,
            ) -> $crate::Estimate {
                $estimate(self, medium, ray, t_max, None, rng)
            }

            #[inline]
            fn estimate_curve<M: $crate::Medium + ?Sized, R: rand::Rng + ?Sized>(
                &self,
                medium: &M,
                ray: &$crate::Ray,
                t_max: f32,
                distances: &[f32],
                out: &mut [f32],
                rng: &mut R,
            ) -> $crate::Estimate {
                $estimate(self, medium, ray, t_max, Some((distances, out)), rng)
            }

            #[doc = $jobs_doc]
            #[inline]
            fn estimate_jobs<M: $crate::Medium + ?Sized>(
                &self,
                medium: &M,
                jobs: &$crate::track::walk::Jobs<'_>,
                out: &mut [$crate::Estimate],
            ) {
                $jobs(self, medium, jobs, out)
            }
        }

        impl $crate::track::walk::LaneJobs for $t {
            #[inline(always)]
            fn lane_jobs<S: $crate::simd::fearless_simd::Simd, M: $crate::Medium + ?Sized>(
                &self,
                simd: S,
                medium: &M,
                jobs: &$crate::track::walk::Jobs<'_>,
                out: &mut [$crate::Estimate],
            ) {
                $lanes(simd, self, medium, jobs, out)
            }
        }
    };
}
pub(crate) use family_estimator;

/// Implements [`TransmittanceEstimator`] and [`LaneJobs`](walk::LaneJobs) for a
/// null-collision tracker.
macro_rules! driven_estimator {
    ($t:ty) => {
        $crate::track::family_estimator!(
            $t,
            $crate::track::null_collision::scalar_walk::run,
            $crate::track::walk::dispatch,
            $crate::track::null_collision::lane_walk::run_lanes,
            "On 16 SIMD lanes (see [`batch`](crate::batch))."
        );
    };
}
pub(crate) use driven_estimator;
