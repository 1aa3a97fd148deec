//! Many estimates at once: SIMD lanes inside rayon tasks, with the same statistics as the
//! scalar path and the same numbers whatever the thread count.
//!
//! Two calls cover what renderers and researchers ask of an estimator:
//!
//! - [`estimate_batch`]: one estimate per ray of a wavefront (shadow rays), `rays[i]` over
//!   `[0, t_max[i]]`;
//! - [`estimate_stats`]: `n` estimates of one segment reduced to [`Stats`] (mean, variance,
//!   second moment, cost, and counts of every way an estimate can go wrong).
//!
//! and their chromatic forms for a [`ChromaticMedium`], every channel from one walk:
//! [`estimate_channels_batch`] (one [`ChromaticEstimate`] per ray) and
//! [`estimate_channels_stats`] (one [`Stats`] per channel), on the same batches, streams
//! and reduction. For the null-collision trackers and spectral tracking each SIMD lane runs
//! one walk of all `N` channels ([`ChromaticEstimator::estimate_channel_jobs`]), 1.1 to 3
//! times the speed of one scalar walk of `N` channels per estimate on walks of a few
//! collisions or more (`examples/chromatic.rs --layouts`). The power series and ray
//! marching put the lanes across one estimate's lookups, as their monochrome batches do: a
//! block of up to 16 comb points or sure terms per
//! [`ChromaticMedium::densities_lanes`] call, every channel from that one lookup (1.3 to 2
//! times their scalar chromatic estimate on a tinted `sin2`; the cumulative power series,
//! whose every lookup depends on the one before, runs its scalar estimate per job).
//!
//! # How they run
//!
//! The work is cut into fixed batches of [`BATCH`] estimates, one rayon task each, in the
//! caller's current rayon pool (install a `rayon::ThreadPool` to choose the threads; this
//! crate sets no global pool). Inside a task the estimator's
//! [`estimate_jobs`](crate::TransmittanceEstimator::estimate_jobs) computes the batch: for
//! the null-collision trackers, on 16 SIMD lanes (structure of arrays, AVX-512, AVX2 or
//! SSE2 chosen at run time by `fearless_simd`, each lane an estimate, a finished lane
//! refilled with the next); for the ray-marching estimators and the CMF power series, one
//! estimate at a time with the lookups it makes independently of one another (a comb's
//! points, the series' sure terms) on the 16 lanes; for the cumulative power series (each
//! lookup depends on the one before) and a user's estimator without an override, one
//! scalar call per estimate. The lanes look densities up with [`Medium::density_lanes`]
//! (the built-in media are vectorised; any other medium is called lane by lane) and the
//! trackers' lanes walk the majorant segments lane by lane; for [`estimate_stats`], whose
//! estimates all share one segment, the segments are walked once per batch and read by
//! every estimate (the [`Medium`] contract makes them the same every time).
//!
//! Walks of a handful of collisions (a majorant that bounds a homogeneous medium exactly,
//! say, where ratio tracking stops at its first collision) are dominated by the per-estimate
//! work of seeding, refilling and reducing, and run no faster than the scalar path; the
//! lanes pay off from a few tentative collisions per estimate on (`benches/throughput.rs`,
//! `examples/throughput.rs`).
//!
//! # Determinism
//!
//! Every estimate draws from its own random stream,
//! [`EstimateRng::new`](crate::simd::EstimateRng::new)`(seed, ray, sample)` (xoshiro128++
//! seeded from a hash of the three), never from a lane's or a thread's: ray
//! `i` of [`estimate_batch`] uses `(seed, i, 0)`, sample `j` of [`estimate_stats`] uses
//! `(seed, 0, j)`. Lanes do not interact, batches are fixed, and [`Stats`] are reduced in
//! index order within a batch and then over batches in order (Chan et al.'s pairwise
//! update), so for a seed the output is bitwise the same whatever the thread count. The
//! lanes' `ln` and `exp` are vectorised ([`math`](crate::simd::math)), so the SIMD path is
//! not bitwise the scalar one (nor one instruction set bitwise another), but the walks take
//! the same random numbers: the scalar twins ([`estimate_batch_scalar`],
//! [`estimate_stats_scalar`]) run the scalar estimators on the same streams, for
//! comparisons.
//!
//! ```
//! use nulltrack::{batch, reference, Procedural, RatioTracking, Ray, Vec3};
//! let medium = Procedural::sin2(0.5, 2.5, 5.0, 3.0).unwrap();
//! let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
//! let stats = batch::estimate_stats(&RatioTracking::default(), &medium, &ray, 1.0, 100_000, 1)
//!     .unwrap();
//! let exact = reference::transmittance(&medium, &ray, 1.0, 1e-9).unwrap();
//! assert!((stats.mean - exact).abs() < 5.0 * stats.std_error);
//! assert_eq!(stats.not_clean, 0);
//! ```

use crate::error::InputError;
use crate::simd::fearless_simd::Level;
use crate::{Estimate, Medium, Ray, Status, TransmittanceEstimator};
use rayon::prelude::*;

use crate::medium::ChromaticMedium;
pub use crate::track::chromatic::scalar_channel_jobs;
pub use crate::track::walk::{Job, Jobs, scalar_jobs};
use crate::track::{ChromaticEstimate, ChromaticEstimator};
use std::fmt;

/// Estimates per rayon task. Fixed, so that the work's cut, and with it the reduction's
/// order, does not depend on the number of threads.
pub const BATCH: usize = 4096;

/// Batches whose partial [`Stats`] are kept at once before being merged, which bounds the
/// memory of [`estimate_stats`] whatever `n`.
const BATCHES_PER_ROUND: u64 = 256;

/// Why a batch call was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BatchError {
    /// [`estimate_batch`]'s `rays` and `t_max` have different lengths.
    LengthMismatch {
        /// The number of rays.
        rays: usize,
        /// The number of `t_max` values.
        t_max: usize,
    },
    /// [`estimate_stats`] was asked for no estimate (`n == 0`): there are no statistics.
    NoSamples,
    /// [`estimate_stats`]'s one segment is invalid (`t_max` NaN or negative).
    Input(InputError),
}

impl fmt::Display for BatchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BatchError::LengthMismatch { rays, t_max } => {
                write!(f, "{rays} rays but {t_max} t_max values: one t_max per ray")
            }
            BatchError::NoSamples => f.write_str("statistics of no estimate (n = 0)"),
            BatchError::Input(e) => write!(f, "invalid segment: {e}"),
        }
    }
}

impl std::error::Error for BatchError {}

/// Which engine computes a batch.
#[derive(Clone, Copy, Debug)]
pub enum Engine {
    /// The estimator's [`estimate_jobs`](TransmittanceEstimator::estimate_jobs): SIMD lanes
    /// at this level (across estimates for the null-collision trackers, across one
    /// estimate's lookups for ray marching and the CMF power series), one scalar call per
    /// estimate for the others. A `Level` is itself the proof that the CPU has it: `Level::new()` is the best
    /// one, `Level::baseline()` SSE2 on x86-64 (for comparisons across instruction sets);
    /// on x86-64 the walk is compiled for AVX-512, AVX2 and SSE2, and SSE4.2 runs the SSE2
    /// walk.
    Lanes(Level),
    /// One scalar [`estimate`](TransmittanceEstimator::estimate) per estimate, on the same
    /// random streams.
    Scalar,
}

impl Engine {
    /// The SIMD lanes at the best level of this CPU (`fearless_simd::Level::new()`).
    pub fn lanes() -> Engine {
        Engine::Lanes(Level::new())
    }
}

impl Default for Engine {
    fn default() -> Engine {
        Engine::lanes()
    }
}

#[inline]
fn run_jobs<E: TransmittanceEstimator, M: Medium + ?Sized>(
    engine: Engine,
    estimator: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [Estimate],
) {
    match engine {
        Engine::Lanes(_) => estimator.estimate_jobs(medium, jobs, out),
        Engine::Scalar => scalar_jobs(estimator, medium, jobs, out),
    }
}

fn level_of(engine: Engine) -> Level {
    match engine {
        Engine::Lanes(level) => level,
        Engine::Scalar => Level::baseline(),
    }
}

/// One estimate per ray: `rays[i]` over `[0, t_max[i]]`, with the stream
/// `EstimateRng::new(seed, i, 0)`, on SIMD lanes in rayon tasks (see the
/// [module](self)). A `t_max` that is NaN or negative gives that estimate
/// `Status::InvalidInput`, as [`estimate`](TransmittanceEstimator::estimate) does.
///
/// Errors with [`BatchError::LengthMismatch`] when `t_max` is not as long as `rays`.
///
/// ```
/// use nulltrack::{batch, DeltaTracking, Homogeneous, Ray, Vec3};
/// let fog = Homogeneous::new(0.5).unwrap();
/// let rays: Vec<Ray> = (0..1000)
///     .map(|i| Ray::new(Vec3::ZERO, Vec3::new(1.0, i as f32 / 1000.0, 0.0)).unwrap())
///     .collect();
/// let t_max = vec![2.0; rays.len()];
/// let shadow = batch::estimate_batch(&DeltaTracking::default(), &fog, &rays, &t_max, 3).unwrap();
/// assert_eq!(shadow.len(), 1000);
/// assert!(shadow.iter().all(|e| e.value == 0.0 || e.value == 1.0));
/// assert!(batch::estimate_batch(&DeltaTracking::default(), &fog, &rays, &[1.0], 3).is_err());
/// ```
pub fn estimate_batch<E: TransmittanceEstimator, M: Medium + ?Sized>(
    estimator: &E,
    medium: &M,
    rays: &[Ray],
    t_max: &[f32],
    seed: u64,
) -> Result<Vec<Estimate>, BatchError> {
    estimate_batch_with(Engine::lanes(), estimator, medium, rays, t_max, seed)
}

/// [`estimate_batch`] on the scalar path: the same batches and the same random streams,
/// one scalar [`estimate`](TransmittanceEstimator::estimate) per ray.
pub fn estimate_batch_scalar<E: TransmittanceEstimator, M: Medium + ?Sized>(
    estimator: &E,
    medium: &M,
    rays: &[Ray],
    t_max: &[f32],
    seed: u64,
) -> Result<Vec<Estimate>, BatchError> {
    estimate_batch_with(Engine::Scalar, estimator, medium, rays, t_max, seed)
}

/// [`estimate_batch`] with a chosen [`Engine`] (a SIMD level, or the scalar path).
pub fn estimate_batch_with<E: TransmittanceEstimator, M: Medium + ?Sized>(
    engine: Engine,
    estimator: &E,
    medium: &M,
    rays: &[Ray],
    t_max: &[f32],
    seed: u64,
) -> Result<Vec<Estimate>, BatchError> {
    over_rays(
        rays,
        t_max,
        seed,
        level_of(engine),
        Estimate::empty(),
        |jobs, out| run_jobs(engine, estimator, medium, jobs, out),
    )
}

/// One output per ray, in fixed batches of [`BATCH`] rays, one rayon task a batch: `run`
/// fills a batch's outputs from its jobs (the streams follow the rays' indices, so the
/// output does not depend on the thread count).
fn over_rays<T: Clone + Send + Sync>(
    rays: &[Ray],
    t_max: &[f32],
    seed: u64,
    level: Level,
    empty: T,
    run: impl Fn(&Jobs<'_>, &mut [T]) + Sync,
) -> Result<Vec<T>, BatchError> {
    if rays.len() != t_max.len() {
        return Err(BatchError::LengthMismatch {
            rays: rays.len(),
            t_max: t_max.len(),
        });
    }
    let mut out = vec![empty; rays.len()];
    out.par_chunks_mut(BATCH)
        .enumerate()
        .for_each(|(b, chunk)| {
            let lo = b * BATCH;
            let hi = lo + chunk.len();
            let jobs = Jobs::rays(&rays[lo..hi], &t_max[lo..hi], lo as u64, seed, level);
            run(&jobs, chunk);
        });
    Ok(out)
}

/// `n` estimates over `[0, t_max]` of `ray`, sample `j` with the stream
/// `EstimateRng::new(seed, 0, j)`, on SIMD lanes in rayon tasks, reduced to [`Stats`]
/// (see the [module](self)).
///
/// Errors with [`BatchError::NoSamples`] when `n == 0` and [`BatchError::Input`] when
/// `t_max` is NaN or negative.
pub fn estimate_stats<E: TransmittanceEstimator, M: Medium + ?Sized>(
    estimator: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: u64,
    seed: u64,
) -> Result<Stats, BatchError> {
    estimate_stats_with(Engine::lanes(), estimator, medium, ray, t_max, n, seed)
}

/// [`estimate_stats`] on the scalar path: the same batches, streams and reduction, one
/// scalar [`estimate`](TransmittanceEstimator::estimate) per sample.
pub fn estimate_stats_scalar<E: TransmittanceEstimator, M: Medium + ?Sized>(
    estimator: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: u64,
    seed: u64,
) -> Result<Stats, BatchError> {
    estimate_stats_with(Engine::Scalar, estimator, medium, ray, t_max, n, seed)
}

/// [`estimate_stats`] with a chosen [`Engine`] (a SIMD level, or the scalar path).
pub fn estimate_stats_with<E: TransmittanceEstimator, M: Medium + ?Sized>(
    engine: Engine,
    estimator: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: u64,
    seed: u64,
) -> Result<Stats, BatchError> {
    let mut total = Accumulator::default();
    over_samples(
        ray,
        t_max,
        n,
        seed,
        level_of(engine),
        || vec![Estimate::empty(); BATCH],
        |buffer, jobs, len| {
            let out = &mut buffer[..len];
            run_jobs(engine, estimator, medium, jobs, out);
            Accumulator::of(out)
        },
        |part| total.merge(part),
    )?;
    Ok(total.stats())
}

/// `n` samples over `[0, t_max]` of `ray` in batches of [`BATCH`], rounds of
/// [`BATCHES_PER_ROUND`] batches in rayon tasks: `part` turns a batch's jobs (and its
/// length) into its partial result, with a scratch buffer per task from `scratch`;
/// `merge` folds the partial results in batch order, so the reduction does not depend on
/// the thread count.
#[allow(clippy::too_many_arguments)]
fn over_samples<S, A: Send>(
    ray: &Ray,
    t_max: f32,
    n: u64,
    seed: u64,
    level: Level,
    scratch: impl Fn() -> S + Sync + Send,
    part: impl Fn(&mut S, &Jobs<'_>, usize) -> A + Sync + Send,
    mut merge: impl FnMut(&A),
) -> Result<(), BatchError> {
    if n == 0 {
        return Err(BatchError::NoSamples);
    }
    if !(t_max >= 0.0) {
        return Err(BatchError::Input(InputError::InvalidTMax));
    }
    let batches = n.div_ceil(BATCH as u64);
    let mut start = 0;
    while start < batches {
        let end = (start + BATCHES_PER_ROUND).min(batches);
        let parts: Vec<A> = (start..end)
            .into_par_iter()
            .map_init(&scratch, |buffer, b| {
                let first = b * BATCH as u64;
                let len = (n - first).min(BATCH as u64) as usize;
                let jobs = Jobs::samples(*ray, t_max, first, len, seed, level);
                part(buffer, &jobs, len)
            })
            .collect();
        parts.iter().for_each(&mut merge);
        start = end;
    }
    Ok(())
}

#[inline]
fn run_channel_jobs<const N: usize, E: ChromaticEstimator, M: ChromaticMedium<N> + ?Sized>(
    engine: Engine,
    estimator: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [ChromaticEstimate<N>],
) {
    match engine {
        Engine::Lanes(_) => estimator.estimate_channel_jobs(medium, jobs, out),
        Engine::Scalar => scalar_channel_jobs(estimator, medium, jobs, out),
    }
}

/// Every channel's estimate per ray, from one chromatic walk each: `rays[i]` over
/// `[0, t_max[i]]`, with the stream `EstimateRng::new(seed, i, 0)`, in rayon tasks of
/// [`BATCH`] estimates, as [`estimate_batch`] does for one channel.
///
/// For the null-collision trackers and spectral tracking each SIMD lane runs one walk of
/// all `N` channels (16 walks at once, the densities from
/// [`ChromaticMedium::densities_lanes`]); the power series and ray marching put the lanes
/// across one estimate's lookups (blocks of comb points or sure terms, every channel from
/// one lane lookup). Same seed, same numbers, whatever the thread count; the trackers'
/// lanes are not bitwise the scalar path (the vectorised `ln` and `exp`), but draw the same
/// random numbers ([`estimate_channels_batch_scalar`]); the marching estimators' lanes are
/// bitwise the scalar path wherever the medium's lane lookups are bitwise its scalar ones.
///
/// Cost: per ray, one walk at the shared rate and one lookup of every channel per
/// tentative collision (see [`ChromaticEstimator`]).
///
/// Errors with [`BatchError::LengthMismatch`] when `t_max` is not as long as `rays`.
///
/// ```
/// use nulltrack::medium::ChromaticHomogeneous;
/// use nulltrack::{batch, RatioTracking, Ray, Vec3};
/// let fog = ChromaticHomogeneous::new([0.5, 1.0, 2.0]).unwrap();
/// let rays = vec![Ray::new(Vec3::ZERO, Vec3::X).unwrap(); 20_000];
/// let t_max = vec![1.0; rays.len()];
/// let rgb = batch::estimate_channels_batch(&RatioTracking::new(), &fog, &rays, &t_max, 3)
///     .unwrap();
/// for (c, mu) in [0.5f64, 1.0, 2.0].into_iter().enumerate() {
///     let mean = rgb.iter().map(|e| e.values[c] as f64).sum::<f64>() / rays.len() as f64;
///     assert!((mean - (-mu).exp()).abs() < 0.01);
/// }
/// assert!(batch::estimate_channels_batch(&RatioTracking::new(), &fog, &rays, &[1.0], 3).is_err());
/// ```
pub fn estimate_channels_batch<
    const N: usize,
    E: ChromaticEstimator,
    M: ChromaticMedium<N> + ?Sized,
>(
    estimator: &E,
    medium: &M,
    rays: &[Ray],
    t_max: &[f32],
    seed: u64,
) -> Result<Vec<ChromaticEstimate<N>>, BatchError> {
    estimate_channels_batch_with(Engine::lanes(), estimator, medium, rays, t_max, seed)
}

/// [`estimate_channels_batch`] on the scalar path: the same batches and streams, one scalar
/// [`estimate_channels`](ChromaticEstimator::estimate_channels) per ray (the channels side
/// by side in one walk).
pub fn estimate_channels_batch_scalar<
    const N: usize,
    E: ChromaticEstimator,
    M: ChromaticMedium<N> + ?Sized,
>(
    estimator: &E,
    medium: &M,
    rays: &[Ray],
    t_max: &[f32],
    seed: u64,
) -> Result<Vec<ChromaticEstimate<N>>, BatchError> {
    estimate_channels_batch_with(Engine::Scalar, estimator, medium, rays, t_max, seed)
}

/// [`estimate_channels_batch`] with a chosen [`Engine`] (a SIMD level, or the scalar path).
pub fn estimate_channels_batch_with<
    const N: usize,
    E: ChromaticEstimator,
    M: ChromaticMedium<N> + ?Sized,
>(
    engine: Engine,
    estimator: &E,
    medium: &M,
    rays: &[Ray],
    t_max: &[f32],
    seed: u64,
) -> Result<Vec<ChromaticEstimate<N>>, BatchError> {
    let empty = ChromaticEstimate::empty();
    over_rays(rays, t_max, seed, level_of(engine), empty, |jobs, out| {
        run_channel_jobs(engine, estimator, medium, jobs, out)
    })
}

/// `n` chromatic estimates over `[0, t_max]` of `ray`, sample `j` with the stream
/// `EstimateRng::new(seed, 0, j)`, reduced to one [`Stats`] per channel: channel `c`'s are
/// those of the estimates [`ChromaticEstimate::channel`]`(c)` (its values, violations,
/// invalid densities and status; the walk's lookups and collisions, which every channel
/// shares), reduced in the order and batches of [`estimate_stats`], so bitwise the same
/// whatever the thread count. Engines as [`estimate_channels_batch`].
///
/// Errors with [`BatchError::NoSamples`] when `n == 0` and [`BatchError::Input`] when
/// `t_max` is NaN or negative.
///
/// ```
/// use nulltrack::medium::ChromaticHomogeneous;
/// use nulltrack::{batch, RatioTracking, Ray, Vec3};
/// let fog = ChromaticHomogeneous::new([0.5, 1.0, 2.0]).unwrap();
/// let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
/// let rgb = batch::estimate_channels_stats(&RatioTracking::new(), &fog, &ray, 1.0, 100_000, 1)
///     .unwrap();
/// for (s, mu) in rgb.iter().zip([0.5f64, 1.0, 2.0]) {
///     assert!((s.mean - (-mu).exp()).abs() < 5.0 * s.std_error.max(1e-6));
///     assert_eq!(s.not_clean, 0);
/// }
/// // One walk for every channel: the same lookups.
/// assert_eq!(rgb[0].mean_lookups, rgb[2].mean_lookups);
/// ```
pub fn estimate_channels_stats<
    const N: usize,
    E: ChromaticEstimator,
    M: ChromaticMedium<N> + ?Sized,
>(
    estimator: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: u64,
    seed: u64,
) -> Result<[Stats; N], BatchError> {
    estimate_channels_stats_with(Engine::lanes(), estimator, medium, ray, t_max, n, seed)
}

/// [`estimate_channels_stats`] on the scalar path: the same batches, streams and reduction,
/// one scalar [`estimate_channels`](ChromaticEstimator::estimate_channels) per sample.
pub fn estimate_channels_stats_scalar<
    const N: usize,
    E: ChromaticEstimator,
    M: ChromaticMedium<N> + ?Sized,
>(
    estimator: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: u64,
    seed: u64,
) -> Result<[Stats; N], BatchError> {
    estimate_channels_stats_with(Engine::Scalar, estimator, medium, ray, t_max, n, seed)
}

/// [`estimate_channels_stats`] with a chosen [`Engine`] (a SIMD level, or the scalar path).
pub fn estimate_channels_stats_with<
    const N: usize,
    E: ChromaticEstimator,
    M: ChromaticMedium<N> + ?Sized,
>(
    engine: Engine,
    estimator: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: u64,
    seed: u64,
) -> Result<[Stats; N], BatchError> {
    let mut total = [Accumulator::default(); N];
    over_samples(
        ray,
        t_max,
        n,
        seed,
        level_of(engine),
        || {
            (
                vec![ChromaticEstimate::empty(); BATCH],
                vec![Estimate::empty(); BATCH],
            )
        },
        |(buffer, channel), jobs, len| {
            let out = &mut buffer[..len];
            run_channel_jobs(engine, estimator, medium, jobs, out);
            core::array::from_fn(|c| {
                for (o, e) in channel.iter_mut().zip(out.iter()) {
                    *o = e.channel(c);
                }
                Accumulator::of(&channel[..len])
            })
        },
        |part: &[Accumulator; N]| {
            for (t, p) in total.iter_mut().zip(part) {
                t.merge(p);
            }
        },
    )?;
    Ok(total.map(|t| t.stats()))
}

/// Statistics of a sample of estimates: the moments of the value, of its square and of the
/// cost, and how many estimates were not clean samples.
///
/// The moments are over all `n` estimates as they came: an estimate whose status is
/// `Overflow` has a non-finite value, so it makes `mean` non-finite too (see `overflow`).
/// Variances are the unbiased sample variances (`n - 1` in the denominator; 0 for `n = 1`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    /// The number of estimates.
    pub n: u64,
    /// The sample mean of the value `X`.
    pub mean: f64,
    /// The sample variance of `X`.
    pub variance: f64,
    /// The standard error of `mean`, `sqrt(variance / n)`.
    pub std_error: f64,
    /// The sample mean of `X^2`, an estimate of the second moment `E[X^2]`.
    pub second_moment: f64,
    /// The sample variance of `X^2` (for the standard error of `second_moment`).
    pub second_moment_variance: f64,
    /// The mean number of density lookups per estimate.
    pub mean_lookups: f64,
    /// The sample variance of the lookups.
    pub lookups_variance: f64,
    /// The mean number of tentative collisions per estimate.
    pub mean_collisions: f64,
    /// The sample variance of the collisions.
    pub collisions_variance: f64,
    /// The total number of tentative collisions.
    pub collisions: u64,
    /// Estimates with at least one majorant violation (a density above the bound the
    /// estimator relies on; the delta-tracking family is biased on them).
    pub with_violations: u64,
    /// Lookups, over all estimates, that found a majorant violation.
    pub majorant_violations: u64,
    /// Estimates that met at least one invalid (NaN, infinite or negative) density.
    pub with_invalid_densities: u64,
    /// Invalid densities over all estimates (each taken as 0).
    pub invalid_densities: u64,
    /// Estimates that ran out of their collision budget (`Status::BudgetExhausted`).
    pub budget_exhausted: u64,
    /// Estimates whose value overflowed (`Status::Overflow`).
    pub overflow: u64,
    /// Estimates rejected for their input (`Status::InvalidInput`).
    pub invalid_input: u64,
    /// Estimates stopped by an invalid majorant segment (`Status::InvalidMedium`).
    pub invalid_medium: u64,
    /// Estimates whose arithmetic lost the precision of their value
    /// (`Status::PrecisionLost`).
    pub precision_lost: u64,
    /// Estimates that were not [`Estimate::is_clean`] (a status other than `Complete`, or
    /// an invalid density).
    pub not_clean: u64,
    /// The status of the first estimate, in index order, that was not clean.
    pub first_bad_status: Option<Status>,
}

impl Stats {
    /// The statistics of `estimates`, reduced in order as the batch API does; `None` when
    /// there is no estimate.
    ///
    /// ```
    /// use nulltrack::batch::Stats;
    /// use nulltrack::{batch, DeltaTracking, Homogeneous, Ray, Vec3};
    /// let fog = Homogeneous::new(1.0).unwrap();
    /// let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
    /// let all = batch::estimate_batch(&DeltaTracking::default(), &fog, &[ray; 500], &[1.0; 500], 1)
    ///     .unwrap();
    /// let s = Stats::of(&all).unwrap();
    /// assert_eq!(s.n, 500);
    /// assert!(s.mean > 0.2 && s.mean < 0.55);
    /// ```
    pub fn of(estimates: &[Estimate]) -> Option<Stats> {
        let mut total = Accumulator::default();
        for chunk in estimates.chunks(BATCH) {
            total.merge(&Accumulator::of(chunk));
        }
        (total.n > 0).then(|| total.stats())
    }

    /// The number of estimates with status `Complete`.
    pub fn complete(&self) -> u64 {
        self.n
            - self.budget_exhausted
            - self.overflow
            - self.invalid_input
            - self.invalid_medium
            - self.precision_lost
    }
}

/// A mean and a sum of squared deviations (Welford's `M2`).
#[derive(Clone, Copy, Debug, Default)]
struct Moment {
    mean: f64,
    m2: f64,
}

impl Moment {
    /// Chan, Golub and LeVeque's pairwise update, `self` holding `na` values, `b` `nb`.
    fn merge(&mut self, na: u64, b: &Moment, nb: u64) {
        let n = (na + nb) as f64;
        let (fa, fb) = (na as f64, nb as f64);
        let delta = b.mean - self.mean;
        self.mean += delta * (fb / n);
        self.m2 += b.m2 + delta * delta * (fa * fb / n);
    }

    fn variance(&self, n: u64) -> f64 {
        if n > 1 { self.m2 / (n - 1) as f64 } else { 0.0 }
    }
}

/// Partial [`Stats`] of a run of estimates.
#[derive(Clone, Copy, Debug, Default)]
struct Accumulator {
    n: u64,
    value: Moment,
    square: Moment,
    lookups: Moment,
    collisions: Moment,
    total_collisions: u64,
    with_violations: u64,
    violations: u64,
    with_invalid: u64,
    invalid: u64,
    budget: u64,
    overflow: u64,
    invalid_input: u64,
    invalid_medium: u64,
    precision_lost: u64,
    not_clean: u64,
    first_bad: Option<Status>,
}

impl Accumulator {
    /// The partial statistics of one batch, in index order: for the value and its square
    /// two passes (the sums and counts, then the squared deviations from the means); the
    /// integer counts' sums of squares are exact, so theirs take one.
    fn of(est: &[Estimate]) -> Accumulator {
        let n = est.len();
        if n == 0 {
            return Accumulator::default();
        }
        let mut acc = Accumulator {
            n: n as u64,
            ..Accumulator::default()
        };
        let (mut sx, mut sxx, mut sl) = (0.0f64, 0.0f64, 0u64);
        let (mut sll, mut scc) = (0u128, 0u128);
        for e in est {
            let x = e.value as f64;
            sx += x;
            sxx += x * x;
            sl += e.lookups as u64;
            sll += (e.lookups as u64 * e.lookups as u64) as u128;
            scc += (e.collisions as u64 * e.collisions as u64) as u128;
            acc.total_collisions += e.collisions as u64;
            acc.with_violations += (e.majorant_violations > 0) as u64;
            acc.violations += e.majorant_violations as u64;
            acc.with_invalid += (e.invalid_densities > 0) as u64;
            acc.invalid += e.invalid_densities as u64;
            match e.status {
                Status::Complete => {}
                Status::BudgetExhausted => acc.budget += 1,
                Status::Overflow => acc.overflow += 1,
                Status::InvalidInput(_) => acc.invalid_input += 1,
                Status::InvalidMedium => acc.invalid_medium += 1,
                Status::PrecisionLost => acc.precision_lost += 1,
            }
            if !e.is_clean() {
                acc.not_clean += 1;
                acc.first_bad.get_or_insert(e.status);
            }
        }
        let nf = n as f64;
        let (mx, mxx) = (sx / nf, sxx / nf);
        let (mut dx, mut dxx) = (0.0f64, 0.0f64);
        for e in est {
            let x = e.value as f64;
            dx += (x - mx) * (x - mx);
            dxx += (x * x - mxx) * (x * x - mxx);
        }
        // sum (c - mean)^2 = (n sum c^2 - (sum c)^2) / n, with an exact numerator.
        let count = |sum: u64, squares: u128| Moment {
            mean: sum as f64 / nf,
            m2: (n as u128 * squares - sum as u128 * sum as u128) as f64 / nf,
        };
        acc.value = Moment { mean: mx, m2: dx };
        acc.square = Moment { mean: mxx, m2: dxx };
        acc.lookups = count(sl, sll);
        acc.collisions = count(acc.total_collisions, scc);
        acc
    }

    /// Append `b`, which follows `self` in index order.
    fn merge(&mut self, b: &Accumulator) {
        if b.n == 0 {
            return;
        }
        if self.n == 0 {
            *self = *b;
            return;
        }
        let (na, nb) = (self.n, b.n);
        self.value.merge(na, &b.value, nb);
        self.square.merge(na, &b.square, nb);
        self.lookups.merge(na, &b.lookups, nb);
        self.collisions.merge(na, &b.collisions, nb);
        self.n += b.n;
        self.total_collisions += b.total_collisions;
        self.with_violations += b.with_violations;
        self.violations += b.violations;
        self.with_invalid += b.with_invalid;
        self.invalid += b.invalid;
        self.budget += b.budget;
        self.overflow += b.overflow;
        self.invalid_input += b.invalid_input;
        self.invalid_medium += b.invalid_medium;
        self.precision_lost += b.precision_lost;
        self.not_clean += b.not_clean;
        self.first_bad = self.first_bad.or(b.first_bad);
    }

    /// The statistics (of at least one estimate).
    fn stats(&self) -> Stats {
        let n = self.n;
        let variance = self.value.variance(n);
        Stats {
            n,
            mean: self.value.mean,
            variance,
            std_error: (variance / n as f64).sqrt(),
            second_moment: self.square.mean,
            second_moment_variance: self.square.variance(n),
            mean_lookups: self.lookups.mean,
            lookups_variance: self.lookups.variance(n),
            mean_collisions: self.collisions.mean,
            collisions_variance: self.collisions.variance(n),
            collisions: self.total_collisions,
            with_violations: self.with_violations,
            majorant_violations: self.violations,
            with_invalid_densities: self.with_invalid,
            invalid_densities: self.invalid,
            budget_exhausted: self.budget,
            overflow: self.overflow,
            invalid_input: self.invalid_input,
            invalid_medium: self.invalid_medium,
            precision_lost: self.precision_lost,
            not_clean: self.not_clean,
            first_bad_status: self.first_bad,
        }
    }
}
