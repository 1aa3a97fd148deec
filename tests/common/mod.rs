//! Shared statistics for the integration tests: accumulators, z-tests with a Sidak-corrected
//! threshold, per-case seeds, and the one sampling entry point every statistical test goes
//! through ([`sample`]), so that a new evaluation path (the SIMD batch) runs the same test
//! bodies by adding a [`Path`] variant.
//!
//! Conventions: every z-test compares a sample mean with an exact value, with sigma taken
//! from the sample variance; the family-wise false-alarm rate of a test file is [`ALPHA`],
//! split over the file's planned number of z-tests by Sidak's correction; every case draws
//! from its own generator, seeded by hashing a description of the case, so a failure
//! replays exactly.

// Each test binary compiles this module and uses a different part of it.
#![allow(dead_code)]

pub mod erased;
pub mod family;
pub mod lanes;
pub mod marching;

pub use erased::Erased;

#[allow(unused_imports)]
pub use family::Family;

use nulltrack::{AnyEstimator, Estimate, Medium, Ray, Status, TransmittanceEstimator};
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// The family-wise false-alarm probability of each test file.
pub const ALPHA: f64 = 1e-3;

/// The relative rounding error an `f32` walk may carry, as a floor under the standard error.
///
/// The trackers work in `f32`: segment depths are summed in `f32`, `exp` is evaluated in
/// `f32`, and the estimate is an `f32`. Over the few tens of segments and operations of a
/// test walk that is well below 1e-6 relative; 1e-5 (about 80 ulps) bounds it with room. It
/// only matters for estimators that are (nearly) deterministic on a case, such as residual
/// ratio tracking on a homogeneous medium, whose sample variance is 0; for every other test
/// it is orders of magnitude below the statistical standard error.
pub const ROUNDING: f64 = 1e-5;

// ---------------------------------------------------------------------------------------
// Accumulators.

/// Welford's running mean and variance in `f64`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Welford {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Welford {
    /// An empty accumulator.
    pub fn new() -> Welford {
        Welford::default()
    }

    /// Add one observation.
    #[inline]
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    /// The mean and the unbiased sample variance so far.
    pub fn moments(&self) -> Moments {
        Moments {
            n: self.n,
            mean: self.mean,
            variance: if self.n > 1 {
                self.m2 / (self.n - 1) as f64
            } else {
                0.0
            },
        }
    }
}

/// A sample's size, mean and unbiased variance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moments {
    /// The number of observations.
    pub n: u64,
    /// Their mean.
    pub mean: f64,
    /// Their unbiased sample variance.
    pub variance: f64,
}

impl Moments {
    /// The standard error of the mean.
    pub fn std_error(&self) -> f64 {
        (self.variance / self.n as f64).sqrt()
    }
}

/// What a batch of estimates says: the moments of the value, of its square, of the lookups
/// and of the collisions, and how many estimates were not clean samples.
#[derive(Clone, Copy, Debug)]
pub struct Summary {
    /// Of the estimated value `X`.
    pub value: Moments,
    /// Of `X^2` (its mean is the second moment).
    pub square: Moments,
    /// Of the density lookups per estimate.
    pub lookups: Moments,
    /// Of the tentative collisions per estimate.
    pub collisions: Moments,
    /// Estimates that were not [`Estimate::is_clean`].
    pub not_clean: u64,
    /// The status of the first estimate that was not clean.
    pub first_bad_status: Option<Status>,
    /// Lookups, over all estimates, that saw the density above the bound.
    pub majorant_violations: u64,
}

impl Summary {
    /// The sample mean of `X`.
    pub fn mean(&self) -> f64 {
        self.value.mean
    }
    /// The sample variance of `X`.
    pub fn variance(&self) -> f64 {
        self.value.variance
    }
    /// The sample mean of `X^2`.
    pub fn second_moment(&self) -> f64 {
        self.square.mean
    }
    /// The mean number of lookups.
    pub fn mean_lookups(&self) -> f64 {
        self.lookups.mean
    }
    /// The mean number of collisions.
    pub fn mean_collisions(&self) -> f64 {
        self.collisions.mean
    }
}

/// Accumulates [`Estimate`]s into a [`Summary`].
#[derive(Clone, Copy, Debug, Default)]
struct Accumulator {
    value: Welford,
    square: Welford,
    lookups: Welford,
    collisions: Welford,
    not_clean: u64,
    first_bad_status: Option<Status>,
    majorant_violations: u64,
}

impl Accumulator {
    #[inline]
    fn push(&mut self, e: &Estimate) {
        let x = e.value as f64;
        self.value.push(x);
        self.square.push(x * x);
        self.lookups.push(e.lookups as f64);
        self.collisions.push(e.collisions as f64);
        self.majorant_violations += e.majorant_violations as u64;
        if !e.is_clean() {
            self.not_clean += 1;
            self.first_bad_status.get_or_insert(e.status);
        }
    }

    fn summary(&self) -> Summary {
        Summary {
            value: self.value.moments(),
            square: self.square.moments(),
            lookups: self.lookups.moments(),
            collisions: self.collisions.moments(),
            not_clean: self.not_clean,
            first_bad_status: self.first_bad_status,
            majorant_violations: self.majorant_violations,
        }
    }
}

// ---------------------------------------------------------------------------------------
// The estimators and the one way to sample them.

/// How the estimates are computed. Every statistical test loops over [`Path::ALL`], so a
/// new path runs every test body.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Path {
    /// One `TransmittanceEstimator::estimate` call per estimate.
    Scalar,
    /// `batch::estimate_batch`: SIMD lanes (run-time dispatched) inside rayon tasks.
    Batched,
}

impl Path {
    /// Every path; the planned number of z-tests of each file is a multiple of its length.
    pub const ALL: [Path; 2] = [Path::Scalar, Path::Batched];

    /// The paths that draw curves: only the scalar one has `estimate_curve`.
    pub const CURVES: [Path; 1] = [Path::Scalar];

    /// A short name, part of each case's description (and so of its seed).
    pub fn name(self) -> &'static str {
        match self {
            Path::Scalar => "scalar",
            Path::Batched => "batched",
        }
    }
}

/// A case label for `e`: its stable name, with its parameters where they are not the
/// default ones (so that two variants of one estimator get two seeds).
pub fn label(e: &AnyEstimator) -> String {
    if AnyEstimator::all().contains(e) {
        e.name().to_string()
    } else {
        format!("{e:?}")
    }
}

/// `n` estimates of the transmittance over `[0, t_max]` of `ray`, from a generator seeded
/// with `seed`, summarised. The one function through which the statistical tests sample.
pub fn sample<E: TransmittanceEstimator, M: Medium>(
    path: Path,
    estimator: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: usize,
    seed: u64,
) -> Summary {
    // Behind one type, so that the walks are compiled once per estimator (see `erased`).
    let medium = &Erased::new(medium);
    match path {
        Path::Scalar => scalar(estimator, medium, ray, t_max, n, seed),
        Path::Batched => batched(estimator, medium, ray, t_max, n, seed),
    }
}

fn batched<E: TransmittanceEstimator, M: Medium + ?Sized>(
    e: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: usize,
    seed: u64,
) -> Summary {
    let rays = vec![*ray; n];
    let t_maxes = vec![t_max; n];
    let estimates = nulltrack::batch::estimate_batch(e, medium, &rays, &t_maxes, seed)
        .expect("rays and t_max have the same length");
    let mut acc = Accumulator::default();
    for x in &estimates {
        acc.push(x);
    }
    acc.summary()
}

fn scalar<E: TransmittanceEstimator, M: Medium + ?Sized>(
    e: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: usize,
    seed: u64,
) -> Summary {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut acc = Accumulator::default();
    for _ in 0..n {
        acc.push(&e.estimate(medium, ray, t_max, &mut rng));
    }
    acc.summary()
}

/// What a batch of transmittance curves says.
#[derive(Clone, Debug)]
pub struct CurveSummary {
    /// The moments of the curve's value at each distance.
    pub points: Vec<Moments>,
    /// The returned estimates (the value at `t_max`).
    pub estimate: Summary,
    /// Walks whose curve value at the last distance, when that distance is `t_max`, is not
    /// bitwise the returned estimate's value.
    pub last_mismatches: u64,
    /// Walks whose returned estimate differs from `estimate` with the same generator state:
    /// the curve must be a by-product of the very same walk.
    pub walk_mismatches: u64,
}

/// `n` curves of `estimator` at `distances` (sorted, in `[0, t_max]`), summarised.
// The arguments of `sample` plus the distances.
#[allow(clippy::too_many_arguments)]
pub fn sample_curve<E: TransmittanceEstimator, M: Medium>(
    path: Path,
    estimator: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    distances: &[f32],
    n: usize,
    seed: u64,
) -> CurveSummary {
    let medium = &Erased::new(medium);
    match path {
        Path::Scalar => scalar_curve(estimator, medium, ray, t_max, distances, n, seed),
        Path::Batched => unreachable!("curves have no batched path: loop over Path::CURVES"),
    }
}

fn scalar_curve<E: TransmittanceEstimator, M: Medium + ?Sized>(
    e: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    distances: &[f32],
    n: usize,
    seed: u64,
) -> CurveSummary {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut points = vec![Welford::new(); distances.len()];
    let mut out = vec![f32::NAN; distances.len()];
    let mut acc = Accumulator::default();
    let (mut last_mismatches, mut walk_mismatches) = (0, 0);
    let ends_at_t_max = distances.last() == Some(&t_max);
    for _ in 0..n {
        let replay = rng.clone();
        let est = e.estimate_curve(medium, ray, t_max, distances, &mut out, &mut rng);
        acc.push(&est);
        for (w, &x) in points.iter_mut().zip(&out) {
            w.push(x as f64);
        }
        if ends_at_t_max && out[out.len() - 1].to_bits() != est.value.to_bits() {
            last_mismatches += 1;
        }
        let plain = e.estimate(medium, ray, t_max, &mut replay.clone());
        if plain.value.to_bits() != est.value.to_bits() || plain.lookups != est.lookups {
            walk_mismatches += 1;
        }
    }
    CurveSummary {
        points: points.iter().map(Welford::moments).collect(),
        estimate: acc.summary(),
        last_mismatches,
        walk_mismatches,
    }
}

/// The optical depth of the majorant along `ray` over `[0, t_max]`: the expected number of
/// tentative collisions at the majorant's rate.
pub fn majorant_depth<M: Medium + ?Sized>(medium: &M, ray: &Ray, t_max: f32) -> f64 {
    medium
        .majorants(ray, t_max)
        .map(|s| {
            let len = (s.t_max.min(t_max) - s.t_min).max(0.0) as f64;
            if s.majorant == 0.0 {
                0.0
            } else {
                s.majorant as f64 * len
            }
        })
        .sum()
}

/// A quadrature tolerance for the exact answers on this ray: 1e-7 of the majorant's
/// optical depth (at least 1e-10). Well below any statistical error of the tests, and
/// above the f32 rounding noise of the density (about 1e-8 of the depth), below which the
/// adaptive quadrature splits down to f32 resolution and takes minutes.
pub fn quadrature_tol<M: Medium + ?Sized>(medium: &M, ray: &Ray, t_max: f32) -> f64 {
    let scale = majorant_depth(medium, ray, t_max);
    if scale.is_finite() {
        1e-7 * scale.max(1e-3)
    } else {
        1e-7
    }
}

/// The exact optical depth over `[0, t_max]`: the closed form where the medium has one,
/// quadrature at [`quadrature_tol`] otherwise.
pub fn exact_depth<M: Medium + ?Sized>(medium: &M, ray: &Ray, t_max: f32) -> f64 {
    let tol = quadrature_tol(medium, ray, t_max);
    nulltrack::reference::optical_depth(medium, ray, t_max, tol)
        .unwrap_or_else(|e| panic!("exact depth over [0, {t_max}] of {ray:?}: {e}"))
}

/// The sample size for a test whose estimates cost about `lookups_per_estimate` lookups:
/// `budget / lookups`, clamped to `[min, max]`.
pub fn sample_size(lookups_per_estimate: f64, budget: f64, min: usize, max: usize) -> usize {
    ((budget / lookups_per_estimate.max(1.0)) as usize).clamp(min, max)
}

// ---------------------------------------------------------------------------------------
// z-tests and the Sidak threshold.

/// The z-score of a sample mean against the exact value, with sigma from the sample variance
/// (and the [`ROUNDING`] floor).
pub fn z_score(m: &Moments, exact: f64) -> f64 {
    let floor = ROUNDING * exact.abs().max(m.mean.abs());
    let se2 = m.variance / m.n as f64 + floor * floor;
    let d = m.mean - exact;
    if d == 0.0 { 0.0 } else { d / se2.sqrt() }
}

/// The z-score of the difference of two independent sample means (expected 0).
pub fn z_score_two(a: &Moments, b: &Moments) -> f64 {
    let floor = ROUNDING * a.mean.abs().max(b.mean.abs());
    let se2 = a.variance / a.n as f64 + b.variance / b.n as f64 + floor * floor;
    let d = a.mean - b.mean;
    if d == 0.0 { 0.0 } else { d / se2.sqrt() }
}

/// The two-sided threshold of each of `m` z-tests so that all pass with probability
/// `1 - alpha` when every null hypothesis holds (Sidak): each test has level
/// `1 - (1 - alpha)^(1/m)`.
pub fn sidak_threshold(alpha: f64, m: usize) -> f64 {
    assert!(m >= 1 && alpha > 0.0 && alpha < 1.0);
    let per_test = -((-alpha).ln_1p() / m as f64).exp_m1();
    -inverse_normal_cdf(0.5 * per_test)
}

/// The inverse of the standard normal CDF: Acklam's rational approximation (relative error
/// below 1.15e-9), refined by one Halley step on [`normal_cdf`].
pub fn inverse_normal_cdf(p: f64) -> f64 {
    assert!(p > 0.0 && p < 1.0, "inverse_normal_cdf({p})");
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.024_25;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let x = if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p <= 1.0 - P_LOW {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -tail((-2.0 * (-p).ln_1p()).sqrt())
    };
    // Halley's step on e = Phi(x) - p; for x > 0 written as (1 - p) - Phi(-x), whose terms
    // keep their relative accuracy in the upper tail.
    let e = if x > 0.0 {
        (1.0 - p) - normal_cdf(-x)
    } else {
        normal_cdf(x) - p
    };
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (0.5 * x * x).exp();
    x - u / (1.0 + 0.5 * x * u)
}

/// The standard normal CDF, `erfc(-x / sqrt 2) / 2`.
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// The complementary error function to about 1e-14 relative: the Maclaurin series of `erf`
/// for `|x| < 2.5`, Lentz's continued fraction for `erfc` beyond.
pub fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    if x.abs() < 2.5 {
        // erf x = 2/sqrt(pi) sum_n (-1)^n x^(2n+1) / (n! (2n+1)).
        let (x2, mut term, mut sum) = (x * x, x, x);
        for n in 1..200 {
            term *= -x2 / n as f64;
            let add = term / (2 * n + 1) as f64;
            sum += add;
            if add.abs() < 1e-17 * sum.abs() {
                break;
            }
        }
        return 1.0 - sum * std::f64::consts::FRAC_2_SQRT_PI;
    }
    if x < 0.0 {
        return 2.0 - erfc(-x);
    }
    // erfc x = exp(-x^2)/sqrt(pi) * 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + 2/(x + ...))))).
    let tiny = 1e-300;
    let mut f = x;
    let (mut c, mut d) = (x, 0.0);
    for k in 1..500 {
        let a = 0.5 * k as f64;
        d = x + a * d;
        d = if d.abs() < tiny { 1.0 / tiny } else { 1.0 / d };
        c = x + a / c;
        if c.abs() < tiny {
            c = tiny;
        }
        let delta = c * d;
        f *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
    }
    (-x * x).exp() / (f * std::f64::consts::PI.sqrt())
}

// ---------------------------------------------------------------------------------------
// The p-series CMF's roulette and exact moments, computed here independently of the crate.

/// A p-series CMF roulette (Georgiev et al. 2019): the terms `0..=Q + extra` surely, `Q`
/// the smallest `k` with `P(Poisson(tau) <= k) >= quantile`, then order `j` with
/// probability `min(1, tau / j)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CmfRoulette {
    /// The Poisson quantile.
    pub quantile: f64,
    /// Sure terms past the quantile order.
    pub extra: u64,
}

impl CmfRoulette {
    /// The authors' definition (their harness's `pseries_cdf.cpp`): the terms `0..=Q+1`.
    pub const AUTHORS: CmfRoulette = CmfRoulette {
        quantile: 0.99,
        extra: 1,
    };
    /// The literal reading of "terms while the CMF is below 0.99": the terms `0..=Q`.
    pub const LITERAL: CmfRoulette = CmfRoulette {
        quantile: 0.99,
        extra: 0,
    };

    /// `Q`, the Poisson(`tau`) quantile order, by summing the distribution from 0.
    pub fn quantile_order(&self, tau: f64) -> u64 {
        let (mut k, mut p) = (0u64, (-tau).exp());
        let mut cdf = p;
        while cdf < self.quantile {
            k += 1;
            p *= tau / k as f64;
            cdf += p;
        }
        k
    }

    /// `P(N >= k)`: 1 up to `Q + extra`, then `prod min(1, tau / j)`.
    pub fn survival(&self, tau: f64, k: u64) -> f64 {
        let sure = self.quantile_order(tau) + self.extra;
        (sure + 1..=k).map(|j| (tau / j as f64).min(1.0)).product()
    }

    /// The expected lookups, `sum_{k >= 1} P(N >= k)` (one per term past the zeroth; the
    /// density never equals the control where this is used, so no series stops early).
    pub fn lookups(&self, tau: f64) -> f64 {
        let kmax = self.quantile_order(tau) + self.extra + 400;
        (1..=kmax).map(|k| self.survival(tau, k)).sum()
    }

    /// The estimator's exact mean and second moment from `m1 = E[X]`, `m2 = E[X^2]`:
    /// `E[V^2] = e^(-2 tau) sum_{k,l} w_k w_l m2^min(k,l) m1^|k-l| P(N >= max(k,l))`,
    /// `w_k = 1/(k! P(N >= k))`.
    pub fn moments(&self, tau: f64, m1: f64, m2: f64) -> (f64, f64) {
        let kmax = (self.quantile_order(tau) + self.extra) as usize + 80;
        let surv: Vec<f64> = (0..=kmax).map(|k| self.survival(tau, k as u64)).collect();
        let mut w = vec![1.0f64; kmax + 1];
        for k in 1..=kmax {
            w[k] = w[k - 1] / k as f64 / (surv[k] / surv[k - 1]);
        }
        let mean = (0..=kmax)
            .map(|k| surv[k] * w[k] * m1.powi(k as i32))
            .sum::<f64>()
            * (-tau).exp();
        let mut second = 0.0;
        for k in 0..=kmax {
            for l in 0..=kmax {
                let (lo, hi) = (k.min(l), k.max(l));
                second += w[k] * w[l] * m2.powi(lo as i32) * m1.powi((hi - lo) as i32) * surv[hi];
            }
        }
        (mean, second * (-2.0 * tau).exp())
    }
}

// ---------------------------------------------------------------------------------------
// Seeds.

/// FNV-1a (64-bit) of `s`, finished with SplitMix64's mixer: a seed per case description.
pub fn seed_of(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    splitmix64(h)
}

/// SplitMix64's output function applied to `x + golden`.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// 32 bytes for a ChaCha generator (proptest's), from a description.
pub fn seed_bytes(s: &str) -> [u8; 32] {
    let mut out = [0u8; 32];
    let mut h = seed_of(s);
    for chunk in out.chunks_mut(8) {
        chunk.copy_from_slice(&h.to_le_bytes());
        h = splitmix64(h);
    }
    out
}

// ---------------------------------------------------------------------------------------
// The fixed media and rays that several suites share.

/// The x axis from the origin.
pub fn x_ray() -> Ray {
    Ray::new(nulltrack::Vec3::ZERO, nulltrack::Vec3::X).unwrap()
}

/// `sin2` with a = 0.5, b = 2.5, c = 5 under majorant 3.
pub fn fixed_sin2() -> nulltrack::Procedural<nulltrack::medium::Sin2> {
    nulltrack::Procedural::sin2(0.5, 2.5, 5.0, 3.0).unwrap()
}

/// A 16^3 grid with a 4^3 majorant grid.
pub fn fixed_voxel() -> nulltrack::VoxelGrid {
    nulltrack::VoxelGrid::from_fn([16, 16, 16], nulltrack::Aabb::unit(), |p| {
        0.4 + 2.0 * p.x * p.y + 1.2 * (6.0 * p.z).sin().powi(2)
    })
    .unwrap()
    .with_majorant_resolution([4, 4, 4])
    .unwrap()
}

/// A ray across [`fixed_voxel`], oblique to its axes.
pub fn voxel_ray() -> Ray {
    Ray::new(
        nulltrack::Vec3::new(-0.2, 0.3, 0.4),
        nulltrack::Vec3::new(1.0, 0.35, 0.2),
    )
    .unwrap()
}
