//! The efficiency study's measurements: the media, the table of estimators, the one function
//! that measures a row, and the closed forms the figures are checked against.
//!
//! The criterion bench (`benches/estimators.rs`) and the test (`tests/efficiency.rs`)
//! include this file with `#[path]`, so that they bench and check the study's own media and
//! the study's own figures. It depends on nothing else in the example.

pub use nulltrack::batch::Engine;
use nulltrack::batch::{self, BatchError};
use nulltrack::medium::{Ramp, Sin2};
use nulltrack::reference::{self, ReferenceError};
use nulltrack::{
    Aabb, AnyEstimator, InputError, Loosened, MajorantSegment, Medium, ParamError, Procedural, Ray,
    TransmittanceEstimator, Vec3, VoxelGrid,
};
use rayon::prelude::*;
use std::fmt;
use std::sync::LazyLock;
use std::time::Instant;

/// The length of the study's segment: the ray crosses the unit box from `x = 0` to `x = 1`.
pub const T_MAX: f32 = 1.0;

/// The majorant loosenesses of the study: every majorant (and residual majorant) is
/// multiplied by `k`.
pub const KS: [f32; 6] = [1.0, 2.0, 4.0, 8.0, 16.0, 64.0];

/// Estimates per chunk of [`measure`]: each chunk has its own seed, hashed from its index,
/// so the figures do not depend on how chunks are spread over threads. The batch API's
/// task size, so that a chunk is one batch of SIMD lanes.
pub const CHUNK: u64 = batch::BATCH as u64;

/// Estimates of the pilot run that sizes a row (see [`Budget`]).
pub const PILOT: u64 = 512;

/// Effective (or expected) samples below which a row's mean is not z-tested
/// ([`Row::mean_testable`]).
pub const MIN_EVENTS: f64 = 30.0;

/// Gauss–Legendre panels per unit length of the study's quadrature (see [`integrate`]).
pub const PANELS_PER_UNIT: f64 = 128.0;

/// How closely an `f32` estimator can agree with the `f64` exact answer, relative to `T`,
/// per unit of `1 + tau`: the estimators evaluate `f32` densities and sum `f32` terms, so
/// their optical depth is that of the `f32` medium, a few ulps (`f32::EPSILON = 1.2e-7`)
/// from the exact one, which shifts `T` by that many ulps times `tau`. Only an estimator
/// whose variance is at rounding level sees it: ray marching on a density its comb
/// integrates exactly, such as a `sin^2` with a whole number of periods on the segment,
/// where every estimate is the same `f32` number, `1.2e-7 T` from the exact answer at
/// `tau = 8`. The default study has no such row, and no row whose check depends on this.
pub const F32_FLOOR: f64 = 4.0 * f32::EPSILON as f64;

/// Why a row could not be measured.
#[derive(Debug)]
pub enum StudyError {
    /// A medium, an estimator or a looseness was rejected by its constructor.
    Param(ParamError),
    /// A ray was rejected.
    Input(InputError),
    /// An exact answer could not be computed.
    Reference(ReferenceError),
    /// The batch API refused a run.
    Batch(BatchError),
    /// The same run, repeated for its timing, gave other figures (a determinism bug).
    Nondeterministic(String),
    /// The single-thread pool that times the rows could not be built.
    Pool(String),
    /// A sparse grid's majorants could not be built.
    Vdb(nulltrack::VdbError),
}

impl fmt::Display for StudyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StudyError::Param(e) => write!(f, "invalid parameter: {e}"),
            StudyError::Input(e) => write!(f, "invalid ray: {e}"),
            StudyError::Reference(e) => write!(f, "no exact answer: {e}"),
            StudyError::Batch(e) => write!(f, "batch refused: {e}"),
            StudyError::Nondeterministic(row) => {
                write!(f, "{row}: the same run repeated gave other figures")
            }
            StudyError::Pool(e) => write!(f, "cannot build the timing thread pool: {e}"),
            StudyError::Vdb(e) => write!(f, "sparse grid: {e}"),
        }
    }
}

impl std::error::Error for StudyError {}

impl From<ParamError> for StudyError {
    fn from(e: ParamError) -> Self {
        StudyError::Param(e)
    }
}

impl From<nulltrack::VdbError> for StudyError {
    fn from(e: nulltrack::VdbError) -> Self {
        StudyError::Vdb(e)
    }
}

impl From<InputError> for StudyError {
    fn from(e: InputError) -> Self {
        StudyError::Input(e)
    }
}

impl From<BatchError> for StudyError {
    fn from(e: BatchError) -> Self {
        StudyError::Batch(e)
    }
}

impl From<ReferenceError> for StudyError {
    fn from(e: ReferenceError) -> Self {
        StudyError::Reference(e)
    }
}

/// The study's ray: along +x through the unit box, off its centre lines so that the voxel
/// grid's trilinear interpolation mixes neighbouring samples unevenly.
pub fn study_ray() -> Result<Ray, StudyError> {
    Ok(Ray::new(Vec3::new(0.0, 0.45, 0.55), Vec3::X)?)
}

// ---------------------------------------------------------------------------------------
// Media
// ---------------------------------------------------------------------------------------

/// The density behind a [`Case`].
#[derive(Clone)]
pub enum Field {
    /// A linear ramp confined to the unit box (majorant its maximum, control its minimum).
    Ramp(Procedural<Ramp>),
    /// `a + b sin^2(c x)` (majorant `a + b`, control `a`).
    Sin2(Procedural<Sin2>),
    /// A voxel grid, with a global majorant or its majorant grid.
    Grid(VoxelGrid),
}

/// Runs `$body` with `$m` bound to `Loosened::new(&inner, $k)?` for whichever medium
/// `$field` holds, so that the body is compiled once per medium type (no dynamic dispatch
/// per lookup).
macro_rules! with_loosened {
    ($field:expr, $k:expr, |$m:ident| $body:expr) => {
        match $field {
            Field::Ramp(inner) => {
                let $m = Loosened::new(inner, $k)?;
                $body
            }
            Field::Sin2(inner) => {
                let $m = Loosened::new(inner, $k)?;
                $body
            }
            Field::Grid(inner) => {
                let $m = Loosened::new(inner, $k)?;
                $body
            }
        }
    };
}

/// One medium of the study, with its exact answer along [`study_ray`].
#[derive(Clone)]
pub struct Case {
    /// Short name: the CSV's `medium` column, file stems, the bench group.
    pub name: &'static str,
    /// Description for the charts.
    pub title: String,
    /// The density.
    pub field: Field,
    /// The exact optical depth over `[0, T_MAX]` (closed form or quadrature).
    pub tau: f64,
    /// The exact transmittance `exp(-tau)`.
    pub exact: f64,
    /// The majorant's optical depth at `k = 1`.
    pub majorant_depth: f64,
}

impl Case {
    /// `what` describes the density; the title adds the exact optical depth.
    fn new(name: &'static str, what: String, field: Field, ray: &Ray) -> Result<Case, StudyError> {
        let (tau, majorant_depth) = with_loosened!(&field, 1.0, |m| {
            let tau = match (m.optical_depth(ray, T_MAX), &field) {
                (Some(tau), _) => tau,
                (None, Field::Grid(grid)) => reference::voxel_optical_depth(grid, ray, T_MAX)?,
                (None, _) => integrate(&m, ray, T_MAX, |mu, _| mu)?,
            };
            (tau, integrate(&m, ray, T_MAX, |_, s| s.majorant as f64)?)
        });
        Ok(Case {
            name,
            title: format!("{what}, tau = {tau:.2}"),
            field,
            tau,
            exact: (-tau).exp(),
            majorant_depth,
        })
    }
}

/// Nodes and weights of 8-point Gauss–Legendre on `[-1, 1]` (exact for polynomials of
/// degree 15), the positive half.
const GL8: [(f64, f64); 4] = [
    (0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_5),
    (0.960_289_856_497_536_3, 0.101_228_536_290_376_3),
];

/// `integral over [0, t_max] of f(density, segment)` along `ray`, by 8-point Gauss–Legendre
/// on every piece between the majorant segments' ends and a uniform grid of
/// [`PANELS_PER_UNIT`] panels per unit length, for the study's smooth media (the voxel
/// grids have the crate's exact rules, [`reference::voxel_optical_depth`] and its
/// second-moment twins).
///
/// The smooth densities are polynomials between those points (the ramp) or smooth with a
/// period far above the panel width (`sin^2`), so the rule is exact up to the `f32`
/// rounding of the densities, at a fixed cost of about a thousand lookups; so are integrals
/// of the piecewise-constant majorant. [`reference::integrate_segments`] is adaptive with an
/// absolute tolerance instead, which the `f32` rounding of densities such as
/// `mu^2 / mubar` at `tau = 8` keeps it from reaching below about `1e-7`; the test checks
/// that the two agree.
pub fn integrate<M: Medium + ?Sized>(
    m: &M,
    ray: &Ray,
    t_max: f32,
    f: impl Fn(f64, &MajorantSegment) -> f64,
) -> Result<f64, StudyError> {
    if !(t_max >= 0.0 && t_max.is_finite()) {
        return Err(StudyError::Reference(ReferenceError::InvalidInput));
    }
    let mut total = 0.0;
    let mut covered = 0.0f32;
    for seg in m.majorants(ray, t_max) {
        if !seg.is_valid() || seg.t_min < covered || !seg.t_max.is_finite() {
            return Err(StudyError::Reference(ReferenceError::InvalidMedium));
        }
        let (a, b) = (seg.t_min as f64, seg.t_max.min(t_max) as f64);
        covered = seg.t_max.min(t_max);
        if b <= a {
            continue;
        }
        let mut cuts = vec![a];
        let panels = ((b - a) * PANELS_PER_UNIT).ceil().max(1.0) as usize;
        cuts.extend((1..panels).map(|i| a + (b - a) * i as f64 / panels as f64));
        cuts.push(b);
        for w in cuts.windows(2) {
            let (c, h) = (0.5 * (w[0] + w[1]), 0.5 * (w[1] - w[0]));
            let g = |t: f64| f(m.density(ray.at(t as f32)) as f64, &seg);
            total += h * GL8
                .iter()
                .map(|&(x, wt)| wt * (g(c - h * x) + g(c + h * x)))
                .sum::<f64>();
        }
    }
    Ok(total)
}

/// The dense voxels of the spiky grid, `(i, j, k)` in a 32^3 grid: the first sits next to
/// the study ray (the ray at `y = 0.45`, `z = 0.55` has continuous indices 13.9 and 17.1,
/// so sample `(20, 14, 17)` weighs 0.81 on it), the others are away from it and only make
/// the global majorant loose.
pub const SPIKES: [[usize; 3]; 6] = [
    [20, 14, 17],
    [5, 3, 28],
    [27, 25, 4],
    [10, 29, 12],
    [29, 6, 22],
    [2, 20, 2],
];

/// The density of the spiky grid's dense voxels.
pub const SPIKE_DENSITY: f32 = 40.0;

/// The spiky grid's resolution.
pub const SPIKY_RES: usize = 32;

/// A smooth, low density over the unit box (between 0.1 and 1.9) with [`SPIKES`] set to
/// [`SPIKE_DENSITY`].
pub fn spiky_grid() -> Result<VoxelGrid, StudyError> {
    let n = SPIKY_RES;
    let centre = |i: usize| (i as f32 + 0.5) / n as f32;
    let tau2 = std::f32::consts::TAU;
    let mut data = Vec::with_capacity(n * n * n);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let (x, y, z) = (centre(i), centre(j), centre(k));
                data.push(1.0 + 0.6 * (tau2 * x + 1.0).sin() + 0.3 * (tau2 * (y + z)).cos());
            }
        }
    }
    for [i, j, k] in SPIKES {
        data[(k * n + j) * n + i] = SPIKE_DENSITY;
    }
    Ok(VoxelGrid::new([n; 3], Aabb::unit(), data)?)
}

/// The study's media: ramps and `sin^2` media of optical depth about 0.5, 2 and 8 along the
/// study ray (smooth, thin to thick), a ramp of optical depth 5 (the medium of the
/// beyond-the-seed estimators' efficiency targets, also checked in `tests/efficiency.rs`), and
/// the spiky grid with its global majorant and with its majorant grid.
pub fn cases(ray: &Ray) -> Result<Vec<Case>, StudyError> {
    let mut out = Vec::new();
    for (tau, ramp_name, sin_name) in [
        (0.5f32, "ramp-0.5", Some("sin2-0.5")),
        (2.0, "ramp-2", Some("sin2-2")),
        (5.0, "ramp-5", None),
        (8.0, "ramp-8", Some("sin2-8")),
    ] {
        // From tau/2 to 3 tau/2 across the box: mean tau, majorant 1.5 tau, control tau/2.
        let ramp = Procedural::ramp(0.5 * tau, Vec3::new(tau, 0.0, 0.0), Aabb::unit())?;
        out.push(Case::new(
            ramp_name,
            format!("ramp {} to {}", 0.5 * tau, 1.5 * tau),
            Field::Ramp(ramp),
            ray,
        )?);
        let Some(sin_name) = sin_name else {
            continue;
        };
        // a + b sin^2(5 x) over 1.6 periods (a whole number of periods would let a jittered
        // comb of equally spaced points integrate it exactly, every time: ray marching's
        // variance would be rounding): optical depth a + b (1/2 - sin(10)/20) = tau.
        let a = 0.1 * tau;
        let b = 0.9 * tau / (0.5 - 10f32.sin() / 20.0);
        let sin2 = Procedural::sin2(a, b, 5.0, a + b)?;
        out.push(Case::new(
            sin_name,
            format!("{a} + {b:.3} sin^2(5 x)"),
            Field::Sin2(sin2),
            ray,
        )?);
    }
    let grid = spiky_grid()?;
    out.push(Case::new(
        "spiky-global",
        "spiky grid, global majorant".to_string(),
        Field::Grid(grid.clone().with_majorant_resolution([1, 1, 1])?),
        ray,
    )?);
    out.push(Case::new(
        "spiky-grid",
        "spiky grid, 16^3 majorant grid".to_string(),
        Field::Grid(grid),
        ray,
    )?);
    Ok(out)
}

// ---------------------------------------------------------------------------------------
// Estimators
// ---------------------------------------------------------------------------------------

/// Which closed form of the variance an estimator has on the study's media.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Closed {
    /// None known in general.
    Unknown,
    /// Delta tracking: `Var = T (1 - T)` whenever the majorant bounds the density.
    Delta,
    /// Ratio tracking: `Var = exp(-integral (2 mu - mu^2/mubar)) - T^2` (any majorant, piecewise constant).
    Ratio,
    /// Residual ratio tracking:
    /// `Var = exp(-2 tau_c) exp(-integral (2 mu_r - mu_r^2/mubar_r)) - T^2`.
    Residual,
}

/// How an estimator spends its lookups.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// A null-collision tracker: lookups at tentative collisions of a Poisson process whose
    /// rate is the majorant (the delta-tracking family needs it to bound the density).
    Tracker,
    /// A power-series or ray-marching estimator: lookups at points drawn along the ray, in
    /// numbers set by the majorant's optical depth used as a control; no bound needed.
    Series,
}

/// An estimator of the study, with what the study knows of it. The estimators are
/// [`AnyEstimator::all`], in the order of the charts' legends; [`describe`]'s match,
/// exhaustive on the enum, is where a new estimator gets its title, family and closed form.
pub struct Spec {
    /// The estimator, with its default parameters.
    pub estimator: AnyEstimator,
    /// [`AnyEstimator::name`]: the name in the CSV, on the command line and in the bench ids.
    pub name: &'static str,
    /// Name in words, for the charts.
    pub title: &'static str,
    /// How it spends its lookups.
    pub family: Family,
    /// The variance's closed form, if any.
    pub closed: Closed,
}

impl Spec {
    /// [`measure`] on `case` loosened by `k`, the medium's type known at compile time (one
    /// dispatch per call on the medium and one per batch on the estimator, none per
    /// estimate).
    pub fn measure(
        &self,
        engine: Engine,
        case: &Case,
        k: f32,
        ray: &Ray,
        n: u64,
        seed: u64,
    ) -> Result<Stats, StudyError> {
        with_loosened!(&case.field, k, |m| measure(
            engine,
            &self.estimator,
            &m,
            ray,
            T_MAX,
            n,
            seed
        ))
    }
}

/// The title, family and closed form of `e`.
#[rustfmt::skip]
fn describe(e: &AnyEstimator) -> (&'static str, Family, Closed) {
    use {Closed::*, Family::*};
    match e {
        AnyEstimator::Delta(_) => ("delta tracking", Tracker, Delta),
        AnyEstimator::Ratio(_) => ("ratio tracking", Tracker, Ratio),
        AnyEstimator::RatioDelta(_) => ("ratio, then delta below 0.1", Tracker, Unknown),
        AnyEstimator::ResidualRatio(_) => ("residual ratio tracking", Tracker, Residual),
        AnyEstimator::NextFlightDelta(_) => ("next-flight delta tracking", Tracker, Unknown),
        AnyEstimator::NextFlightRatio(_) => ("next-flight ratio tracking", Tracker, Unknown),
        AnyEstimator::PowerSeriesCumulative(_) => ("power series, cumulative", Series, Unknown),
        AnyEstimator::PowerSeriesCmf(_) => ("power series, CMF (terms to Q_0.99 + 1)", Series, Unknown),
        AnyEstimator::UnbiasedRayMarching(_) => ("unbiased ray marching", Series, Unknown),
        AnyEstimator::DebiasedRayMarching(_) => ("debiased ray marching", Series, Unknown),
    }
}

/// Every estimator of the study, in [`AnyEstimator::all`]'s order.
pub static ESTIMATORS: LazyLock<Vec<Spec>> = LazyLock::new(|| {
    AnyEstimator::all()
        .into_iter()
        .map(|estimator| {
            let (title, family, closed) = describe(&estimator);
            Spec {
                estimator,
                name: estimator.name(),
                title,
                family,
                closed,
            }
        })
        .collect()
});

/// The closed-form variance of `closed` on `case` loosened by `k`, where known.
pub fn closed_variance(
    closed: Closed,
    case: &Case,
    k: f32,
    ray: &Ray,
) -> Result<Option<f64>, StudyError> {
    let t2 = case.exact * case.exact;
    Ok(match closed {
        Closed::Unknown => None,
        // The looseness is >= 1 in the study, so the majorant bounds the density.
        Closed::Delta if k >= 1.0 => Some(case.exact * (1.0 - case.exact)),
        Closed::Delta => None,
        Closed::Ratio => Some(ratio_second_moment(case, k, ray)? - t2),
        Closed::Residual => Some(residual_second_moment(case, k, ray)? - t2),
    })
}

/// Ratio tracking's second moment on `case` loosened by `k` (Campbell's theorem):
/// `E[X^2] = exp(-integral (2 mu - mu^2 / mubar))`.
pub fn ratio_second_moment(case: &Case, k: f32, ray: &Ray) -> Result<f64, StudyError> {
    if let Field::Grid(grid) = &case.field {
        let m = Loosened::new(grid, k)?;
        return Ok(reference::voxel_ratio_second_moment(grid, &m, ray, T_MAX)?);
    }
    let x = with_loosened!(&case.field, k, |m| integrate(&m, ray, T_MAX, |mu, s| {
        if s.majorant > 0.0 {
            2.0 * mu - mu * mu / s.majorant as f64
        } else {
            0.0
        }
    })?);
    Ok((-x).exp())
}

/// Residual ratio tracking's second moment on `case` loosened by `k`:
/// `E[X^2] = exp(-2 tau_c) exp(-integral (2 mu_r - mu_r^2 / mubar_r))`, `mu_r = mu - mu_c`.
pub fn residual_second_moment(case: &Case, k: f32, ray: &Ray) -> Result<f64, StudyError> {
    if let Field::Grid(grid) = &case.field {
        let m = Loosened::new(grid, k)?;
        return Ok(reference::voxel_residual_second_moment(
            grid, &m, ray, T_MAX,
        )?);
    }
    let x = with_loosened!(&case.field, k, |m| integrate(&m, ray, T_MAX, |mu, s| {
        let (c, r) = (s.control as f64, s.residual as f64);
        let mr = mu - c;
        2.0 * c + if r > 0.0 { 2.0 * mr - mr * mr / r } else { 0.0 }
    })?);
    Ok((-x).exp())
}

// ---------------------------------------------------------------------------------------
// Measurement
// ---------------------------------------------------------------------------------------

/// Central moments of a sample, mergeable (Pébay 2008, "Formulas for robust, one-pass
/// parallel computation of covariances and arbitrary-order statistical moments").
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    /// Sample size.
    pub n: f64,
    /// Mean.
    pub mean: f64,
    /// Sum of squared deviations from the mean.
    pub m2: f64,
    /// Sum of cubed deviations.
    pub m3: f64,
    /// Sum of fourth powers of the deviations.
    pub m4: f64,
}

impl Moments {
    /// The moments of the two samples together.
    pub fn merge(a: Moments, b: Moments) -> Moments {
        if a.n == 0.0 {
            return b;
        }
        if b.n == 0.0 {
            return a;
        }
        let n = a.n + b.n;
        let d = b.mean - a.mean;
        let (d2, nab) = (d * d, a.n * b.n);
        Moments {
            n,
            mean: a.mean + d * b.n / n,
            m2: a.m2 + b.m2 + d2 * nab / n,
            m3: a.m3
                + b.m3
                + d2 * d * nab * (a.n - b.n) / (n * n)
                + 3.0 * d * (a.n * b.m2 - b.n * a.m2) / n,
            m4: a.m4
                + b.m4
                + d2 * d2 * nab * (a.n * a.n - nab + b.n * b.n) / (n * n * n)
                + 6.0 * d2 * (a.n * a.n * b.m2 + b.n * b.n * a.m2) / (n * n)
                + 4.0 * d * (a.n * b.m3 - b.n * a.m3) / n,
        }
    }

    /// The moments from power sums `s_p = sum (x - shift)^p` of `n` values.
    fn from_shifted_sums(n: f64, shift: f64, s: [f64; 4]) -> Moments {
        if n == 0.0 {
            return Moments::default();
        }
        let mu = s[0] / n;
        let mu2 = mu * mu;
        Moments {
            n,
            mean: shift + mu,
            m2: (s[1] - s[0] * mu).max(0.0),
            m3: s[2] - 3.0 * mu * s[1] + 2.0 * n * mu2 * mu,
            m4: (s[3] - 4.0 * mu * s[2] + 6.0 * mu2 * s[1] - 3.0 * n * mu2 * mu2).max(0.0),
        }
    }
}

/// What one chunk of estimates adds up to.
#[derive(Clone, Copy, Debug, Default)]
struct Part {
    values: Moments,
    lookups: Moments,
    collisions: u64,
    violations: u64,
    failed: u64,
    walks: u64,
}

impl Part {
    fn merge(a: Part, b: Part) -> Part {
        Part {
            values: Moments::merge(a.values, b.values),
            lookups: Moments::merge(a.lookups, b.lookups),
            collisions: a.collisions + b.collisions,
            violations: a.violations + b.violations,
            failed: a.failed + b.failed,
            walks: a.walks + b.walks,
        }
    }
}

/// The statistics of `n` estimates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    /// Walks run.
    pub walks: u64,
    /// Walks that gave a sample of the estimator ([`Estimate::is_clean`](nulltrack::Estimate::is_clean)
    /// and finite); the moments are over these.
    pub clean: u64,
    /// Sample mean.
    pub mean: f64,
    /// Unbiased sample variance `s^2`.
    pub variance: f64,
    /// Standard error of the mean, `sqrt(s^2 / n)`.
    pub std_error: f64,
    /// Fourth central moment `m4 = sum (x - mean)^4 / n`.
    pub m4: f64,
    /// Standard error of `s^2`, `sqrt((m4 - s^4) / n)`.
    pub variance_se: f64,
    /// Mean density lookups per walk.
    pub mean_lookups: f64,
    /// Standard error of `mean_lookups`.
    pub lookups_se: f64,
    /// Mean tentative collisions per walk.
    pub mean_collisions: f64,
    /// Lookups that found the density above the bound the estimator relies on, in total.
    pub violations: u64,
    /// Walks that did not give a sample (budget exhausted, overflow, invalid density).
    pub failed: u64,
}

/// The stream seed of chunk `index` of a run seeded `seed` (SplitMix64's finaliser, twice).
pub fn chunk_seed(seed: u64, index: u64) -> u64 {
    mix(mix(seed) ^ index)
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A stable 64-bit hash of a name (FNV-1a): a row's stream depends on its medium's and
/// estimator's names, not on their places in the tables.
pub fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The seed of one row.
pub fn row_seed(seed: u64, medium: &str, estimator: &str, k: f32) -> u64 {
    mix(mix(mix(seed ^ name_hash(medium)) ^ name_hash(estimator)) ^ k.to_bits() as u64)
}

/// `n` estimates of `estimator` on `medium` over `[0, t_max]` of `ray`, and their statistics.
///
/// The estimates run in chunks of [`CHUNK`] through the crate's batch API
/// ([`batch::estimate_batch_with`]: with [`Engine::lanes`] SIMD lanes for the
/// null-collision trackers, ray marching and the CMF power series, one scalar call per
/// estimate for the cumulative power series; with [`Engine::Scalar`] scalar calls for
/// all), chunk `i` seeded `chunk_seed(seed, i)`, the chunks spread by rayon
/// over the current pool and merged in order: the result is the same whatever the number
/// of threads. The batch API's own [`batch::estimate_stats`] would do the same work, but
/// its statistics stop at the variance of `X^2`, and the standard error of the variance
/// needs the fourth central moment. This is the one place the study runs estimators.
pub fn measure<E: TransmittanceEstimator, M: Medium + ?Sized>(
    engine: Engine,
    estimator: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: u64,
    seed: u64,
) -> Result<Stats, StudyError> {
    let chunks = n.div_ceil(CHUNK);
    let rays = vec![*ray; CHUNK.min(n) as usize];
    let t_maxs = vec![t_max; rays.len()];
    let parts: Vec<Part> = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let count = CHUNK.min(n - c * CHUNK) as usize;
            let estimates = batch::estimate_batch_with(
                engine,
                estimator,
                medium,
                &rays[..count],
                &t_maxs[..count],
                chunk_seed(seed, c),
            )?;
            // Power sums about the chunk's first value, which is within a few standard
            // deviations of the mean: cheap per estimate and free of cancellation.
            let (mut shift, mut s, mut clean) = (None, [0.0f64; 4], 0u64);
            let (mut l, mut l_shift) = ([0.0f64; 4], None);
            let mut part = Part {
                walks: count as u64,
                ..Part::default()
            };
            for e in &estimates {
                let lk = e.lookups as f64;
                let dl = lk - *l_shift.get_or_insert(lk);
                let dl2 = dl * dl;
                l[0] += dl;
                l[1] += dl2;
                l[2] += dl2 * dl;
                l[3] += dl2 * dl2;
                part.collisions += e.collisions as u64;
                part.violations += e.majorant_violations as u64;
                if !(e.is_clean() && e.value.is_finite()) {
                    part.failed += 1;
                    continue;
                }
                let x = e.value as f64;
                let d = x - *shift.get_or_insert(x);
                let d2 = d * d;
                s[0] += d;
                s[1] += d2;
                s[2] += d2 * d;
                s[3] += d2 * d2;
                clean += 1;
            }
            part.values = Moments::from_shifted_sums(clean as f64, shift.unwrap_or(0.0), s);
            part.lookups = Moments::from_shifted_sums(count as f64, l_shift.unwrap_or(0.0), l);
            Ok(part)
        })
        .collect::<Result<_, BatchError>>()?;
    let total = parts.into_iter().fold(Part::default(), Part::merge);
    let v = total.values;
    let variance = if v.n > 1.0 {
        v.m2 / (v.n - 1.0)
    } else {
        f64::NAN
    };
    let m4 = v.m4 / v.n;
    let lookups_var = if total.lookups.n > 1.0 {
        total.lookups.m2 / (total.lookups.n - 1.0)
    } else {
        0.0
    };
    Ok(Stats {
        walks: total.walks,
        clean: v.n as u64,
        mean: if v.n > 0.0 { v.mean } else { f64::NAN },
        variance,
        std_error: (variance / v.n).sqrt(),
        m4,
        variance_se: ((m4 - variance * variance).max(0.0) / v.n).sqrt(),
        mean_lookups: total.lookups.mean,
        lookups_se: (lookups_var / total.lookups.n).sqrt(),
        mean_collisions: total.collisions as f64 / total.walks.max(1) as f64,
        violations: total.violations,
        failed: total.failed,
    })
}

/// How many estimates a row gets.
///
/// First `lookups / (pilot's mean lookups per estimate)`, within `[min_samples,
/// max_samples]`: expensive rows get fewer estimates and the study a bounded cost. Then, so
/// that rare-event rows (delta tracking in a thick medium returns 1 with probability
/// `T = 3e-4`) carry enough to estimate a variance and to test the mean, at least `events`
/// effective samples: `events / f` estimates, `f` the pilot's effective-sample fraction
/// ([`Row::effective_samples`]), or `T` when the pilot saw fewer than 5 (for an estimator
/// in `[0, 1]`, `f >= T`), never above `events_cost` times the lookup budget nor
/// [`MAX_EVENT_SAMPLES`]. The pilot is deterministic (its own seed), so the sample size is.
#[derive(Clone, Copy, Debug)]
pub struct Budget {
    /// Fewest estimates per row.
    pub min_samples: u64,
    /// Most estimates per row, before the rare-event floor.
    pub max_samples: u64,
    /// Lookups per row the sample size aims at.
    pub lookups: f64,
    /// Effective samples per row the rare-event floor aims at.
    pub events: f64,
    /// The most the rare-event floor may spend, in units of `lookups`.
    pub events_cost: f64,
    /// A row whose run takes less is run again (the same run, up to [`MAX_RUNS`] times)
    /// until the total reaches this, and timed by the mean.
    pub min_seconds: f64,
}

/// The most times a row's run is repeated for its timing.
pub const MAX_RUNS: u32 = 64;

/// The most estimates the rare-event floor gives a row.
pub const MAX_EVENT_SAMPLES: u64 = 1 << 22;

impl Budget {
    /// Exactly `n` estimates per row.
    pub fn fixed(n: u64) -> Budget {
        Budget {
            min_samples: n,
            max_samples: n,
            lookups: f64::INFINITY,
            events: 0.0,
            events_cost: 0.0,
            min_seconds: 0.0,
        }
    }

    pub fn samples(&self, pilot: &Stats, exact: f64) -> u64 {
        let per = pilot.mean_lookups.max(1.0);
        let n = ((self.lookups / per).min(self.max_samples as f64) as u64)
            .clamp(self.min_samples, self.max_samples);
        let (m, v) = (pilot.mean, pilot.variance);
        let ess = pilot.clean as f64 * m * m / (v + m * m);
        let f = if ess >= 5.0 {
            ess / pilot.clean as f64
        } else {
            exact
        };
        let floor = (self.events / f)
            .min(self.events_cost * self.lookups / per)
            .min(MAX_EVENT_SAMPLES as f64);
        if floor.is_finite() {
            n.max(floor as u64)
        } else {
            n
        }
    }
}

/// One measured row: a medium, an estimator, a looseness.
#[derive(Clone, Debug)]
pub struct Row {
    /// The medium's [`Case::name`].
    pub medium: &'static str,
    /// The estimator's [`Spec::name`].
    pub estimator: &'static str,
    /// The looseness.
    pub k: f32,
    /// The statistics.
    pub stats: Stats,
    /// The exact transmittance.
    pub exact: f64,
    /// The exact optical depth.
    pub tau: f64,
    /// The closed-form variance, where known.
    pub closed_variance: Option<f64>,
    /// Wall time of the measured run (not the pilot), seconds, on one thread: the mean over
    /// `runs` identical runs.
    pub seconds: f64,
    /// How many times the run was timed (see [`Budget::min_seconds`]).
    pub runs: u32,
}

impl Row {
    /// Wall time per estimate, seconds.
    pub fn time_per_estimate(&self) -> f64 {
        self.seconds / self.stats.walks as f64
    }

    /// `(mean - exact) / standard error`.
    pub fn z(&self) -> f64 {
        (self.stats.mean - self.exact) / self.stats.std_error
    }

    /// The part of `|mean - exact|` that `f32` arithmetic accounts for:
    /// `F32_FLOOR (1 + tau) T`.
    pub fn numerical_floor(&self) -> f64 {
        F32_FLOOR * (1.0 + self.tau) * self.exact
    }

    /// Whether the mean agrees with the exact answer: `|mean - exact| <= z SE + floor`
    /// ([`numerical_floor`](Self::numerical_floor)).
    pub fn mean_agrees(&self, z: f64) -> bool {
        (self.stats.mean - self.exact).abs() <= z * self.stats.std_error + self.numerical_floor()
    }

    /// Kish's effective sample size `n mean^2 / (s^2 + mean^2)`: how many of the estimates
    /// carry the mean (for delta tracking, the number of walks that got through).
    pub fn effective_samples(&self) -> f64 {
        let (m, v) = (self.stats.mean, self.stats.variance);
        let ess = self.stats.clean as f64 * m * m / (v + m * m);
        if ess.is_finite() { ess } else { 0.0 }
    }

    /// Whether a z-test of the mean is meaningful: at least [`MIN_EVENTS`] effective samples,
    /// or at least that many expected, `n T` (so that a sample with too few is itself
    /// evidence). A thick medium's rare-event estimators (delta tracking at `T = 3e-4`
    /// with a few thousand walks) have neither, and their self-normalised z, whose
    /// standard error shrinks with the events it counts, is not normal.
    pub fn mean_testable(&self) -> bool {
        self.effective_samples() >= MIN_EVENTS || self.stats.clean as f64 * self.exact >= MIN_EVENTS
    }

    /// `(variance - closed form) / SE(variance)`, where the closed form is known.
    pub fn variance_z(&self) -> Option<f64> {
        self.closed_variance
            .map(|c| (self.stats.variance - c) / self.stats.variance_se)
    }

    /// `1 / (variance x time per estimate)`: estimates of unit variance per second.
    pub fn efficiency_time(&self) -> f64 {
        1.0 / (self.stats.variance * self.time_per_estimate())
    }

    /// `1 / (variance x lookups per estimate)`.
    pub fn efficiency_lookups(&self) -> f64 {
        1.0 / (self.stats.variance * self.stats.mean_lookups)
    }
}

/// How rows are measured: where, with which engine, how many estimates, from which seed.
pub struct Runner<'a> {
    /// The pool the rows run in (a single-thread pool for a per-core time).
    pub pool: &'a rayon::ThreadPool,
    /// The batch API's engine.
    pub engine: Engine,
    /// How many estimates a row gets.
    pub budget: Budget,
    /// The seed every row's seed is hashed from.
    pub seed: u64,
}

impl Runner<'_> {
    /// Measure one row: a pilot of [`PILOT`] estimates sizes the run (see [`Budget`]), then
    /// the run itself is timed on the pool.
    pub fn row(&self, spec: &Spec, case: &Case, k: f32, ray: &Ray) -> Result<Row, StudyError> {
        let (pool, engine, budget) = (self.pool, self.engine, self.budget);
        let seed = row_seed(self.seed, case.name, spec.name, k);
        let n = if budget.min_samples == budget.max_samples {
            budget.max_samples
        } else {
            let pilot =
                pool.install(|| spec.measure(engine, case, k, ray, PILOT, mix(seed ^ 0x9170)))?;
            budget.samples(&pilot, case.exact)
        };
        let timed = || -> Result<(Stats, f64), StudyError> {
            let start = Instant::now();
            let stats = pool.install(|| spec.measure(engine, case, k, ray, n, seed))?;
            Ok((stats, start.elapsed().as_secs_f64()))
        };
        let (stats, mut total) = timed()?;
        // A short run's wall time is at the mercy of one descheduling: repeat the same run
        // until the total is long enough, and take the mean. The repeats must agree exactly.
        let mut runs = 1u32;
        while total < budget.min_seconds && runs < MAX_RUNS {
            let (again, seconds) = timed()?;
            if again != stats {
                return Err(StudyError::Nondeterministic(format!(
                    "{} / {} / k = {k}",
                    case.name, spec.name
                )));
            }
            total += seconds;
            runs += 1;
        }
        Ok(Row {
            medium: case.name,
            estimator: spec.name,
            k,
            stats,
            exact: case.exact,
            tau: case.tau,
            closed_variance: closed_variance(spec.closed, case, k, ray)?,
            seconds: total / runs as f64,
            runs,
        })
    }
}

/// A pool of one thread, so that a row's wall time is its cost on one core.
pub fn single_thread_pool() -> Result<rayon::ThreadPool, StudyError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| StudyError::Pool(e.to_string()))
}

// ---------------------------------------------------------------------------------------
// Statistics helpers
// ---------------------------------------------------------------------------------------

/// The complementary error function (Numerical Recipes' `erfcc`, fractional error below
/// 1.2e-7 everywhere).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    // Horner's rule, innermost coefficient first: the same operations as the nested
    // expression, which took rustfmt seconds to lay out.
    const C: [f64; 9] = [
        1.000_023_68,
        0.374_091_96,
        0.096_784_18,
        -0.186_288_06,
        0.278_868_07,
        -1.135_203_98,
        1.488_515_87,
        -0.822_152_23,
        0.170_872_77,
    ];
    let mut h = C[8];
    for &c in C[..8].iter().rev() {
        h = c + t * h;
    }
    let poly = -z * z - 1.265_512_23 + t * h;
    let r = t * poly.exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// The `|z|` threshold of `m` two-sided tests at family-wise level `alpha`, Sidak-corrected:
/// each test at `1 - (1 - alpha)^(1/m)`.
pub fn sidak_z(alpha: f64, m: usize) -> f64 {
    let per_test = -((-alpha).ln_1p() / m.max(1) as f64).exp_m1();
    // Two-sided: P(|Z| > z) = erfc(z / sqrt 2); erfc is decreasing, so bisect.
    let (mut lo, mut hi) = (0.0f64, 40.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if erfc(mid / std::f64::consts::SQRT_2) > per_test {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}
