//! Georgiev et al. 2019's power-series estimators of transmittance.

use super::{
    BLOCK, ControlTable, Densities, Marching, count_lookups, decision, marching_estimator, prepare,
};
use crate::error::{UnitInterval, at_least_one, in_unit_interval};
use crate::simd::uniform;
use crate::track::walk::finish;
use crate::track::{DEFAULT_MAX_COLLISIONS, Estimate, Status};
use crate::{Medium, ParamError, Ray, SegmentUse};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg32;

/// The standard normal quantile of [`PowerSeriesCmf::QUANTILE`], for the large-depth
/// approximation of the default's quantile order.
const Z_QUANTILE: f64 = 2.326_347_874_040_841;

/// Control depths up to which the Poisson quantile is found by summing the distribution.
const EXACT_QUANTILE_DEPTH: f64 = 200.0;

/// A power series `e^(scale) (1 + f_1 + f_1 f_2 + ...)` kept in `f64` with an exponent
/// offset, so that the terms `tau_c^k / k!` of a thick medium (up to `e^tau_c`) and the
/// prefactor `e^-tau_c` never overflow or underflow on their own. It also keeps the sum of
/// the terms' magnitudes and their number, which bound the sum's rounding error
/// ([`precise`](Self::precise)).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Series {
    term: f64,
    sum: f64,
    magnitude: f64,
    terms: u32,
    scale: f64,
}

impl Series {
    /// The largest magnitude kept before rescaling.
    const LIMIT: f64 = 1e200;
    /// The rescaling factor `1e-200` and its logarithm.
    const SHRINK: f64 = 1e-200;
    const LN_GROW: f64 = 200.0 * std::f64::consts::LN_10;

    /// The series `1` (the zeroth term).
    #[inline(always)]
    pub(crate) fn one() -> Series {
        Series {
            term: 1.0,
            sum: 1.0,
            magnitude: 1.0,
            terms: 1,
            scale: 0.0,
        }
    }

    /// `|current term * w|`, the magnitude the next term would have with factor `w`.
    #[inline(always)]
    pub(crate) fn next_magnitude(&self, w: f64) -> f64 {
        let m = (self.term * w).abs();
        if self.scale == 0.0 {
            m
        } else {
            (m.ln() + self.scale).exp()
        }
    }

    /// Append the term `current term * factor`.
    #[inline(always)]
    pub(crate) fn push(&mut self, factor: f64) {
        self.term *= factor;
        self.sum += self.term;
        self.magnitude += self.term.abs();
        self.terms = self.terms.saturating_add(1);
        // `magnitude` bounds `|sum|` and `|term|`.
        if !(self.magnitude < Self::LIMIT) {
            self.term *= Self::SHRINK;
            self.sum *= Self::SHRINK;
            self.magnitude *= Self::SHRINK;
            self.scale += Self::LN_GROW;
        }
    }

    /// `false` when the sum's rounding may exceed `2^-24` of `max(|sum|, 1)` (the zeroth
    /// term's scale): `n` terms, each from up to `n` roundings, summed in `n` more, err by
    /// at most about `2 n 2^-53` times the sum of their magnitudes. Terms of one sign never
    /// trip it; terms of alternating sign that grow far past the sum do (a control far
    /// below the density).
    #[inline(always)]
    pub(crate) fn precise(&self) -> bool {
        // 2 n 2^-53 = n f64::EPSILON.
        let bound = self.terms as f64 * f64::EPSILON * self.magnitude;
        let scale1 = if self.scale == 0.0 {
            1.0
        } else {
            (-self.scale).exp()
        };
        bound <= (1.0 / 16_777_216.0) * self.sum.abs().max(scale1)
    }

    /// `e^-tau * sum` (0 for a sum of exactly 0, whatever the scale).
    #[inline(always)]
    pub(crate) fn value(&self, tau: f64) -> f64 {
        if self.sum == 0.0 {
            return 0.0;
        }
        self.sum * (self.scale - tau).exp()
    }

    /// [`value`](Self::value), reporting `Status::PrecisionLost` in `est` (unless it already
    /// has another status) when the sum is not [`precise`](Self::precise).
    #[inline(always)]
    pub(crate) fn value_checked(&self, tau: f64, est: &mut Estimate) -> f64 {
        if est.status == Status::Complete && !self.precise() {
            est.status = Status::PrecisionLost;
        }
        self.value(tau)
    }
}

/// The factor `X = tau_c (1 - mu / mubar)` of a sample drawn with density `mubar / tau_c`,
/// an unbiased estimate of `tau_c - tau` = `integral (mubar - mu)`.
#[inline(always)]
pub(crate) fn sample_factor(tau_c: f64, ratio: f64) -> f64 {
    tau_c * (1.0 - ratio)
}

/// Draw one sample proportionally to the majorant and return its `X`.
#[inline(always)]
fn draw<D: Densities, R: Rng + ?Sized>(
    table: &ControlTable,
    dens: &D,
    rng: &mut R,
    est: &mut Estimate,
) -> f64 {
    let tau_c = table.depth();
    let (t, c) = table.locate(uniform(rng.next_u32()) as f64 * tau_c);
    let (d, invalid) = dens.one(t);
    count_lookups(est, 1, invalid as u32);
    sample_factor(tau_c, d as f64 * c.inv)
}

/// The shared shape of both estimators' calls, on the table of `[0, t_max]` (`t_max` and
/// the curve's distances checked).
///
/// Each call draws one `u64` from the caller's generator and runs the series on a `Pcg32`
/// seeded with it. A curve runs the same series afresh over `[0, d]` for every distance `d`
/// from that same seed: each `out[i]` is then exactly the estimator over `[0, d]` (unbiased,
/// with that estimator's own variance), the distances share their random numbers (so the
/// curve is smooth in `d`), and the value at `t_max` is the estimate itself, bitwise equal to
/// what [`TransmittanceEstimator::estimate`](crate::TransmittanceEstimator::estimate) gives
/// from the same generator state. Reusing the
/// samples over `[0, t_max]` for a shorter `d` instead would also be unbiased, but each
/// masked factor's second moment then grows with `tau_c(t_max) tau_c(d)` instead of
/// `tau_c(d)^2`: under a loose control the variance explodes (seen as a z of -13 on the
/// curves example's sin2 medium at k = 16).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn run<M: Medium + ?Sized, R: Rng + ?Sized>(
    medium: &M,
    ray: &Ray,
    t_max: f32,
    table: &ControlTable,
    rng: &mut R,
    curve: Option<(&[f32], &mut [f32])>,
    series: impl Fn(&ControlTable, &mut Pcg32, &mut Estimate) -> f64,
) -> Estimate {
    let seed = rng.next_u64();
    let one = |table: &ControlTable, est: &mut Estimate| -> f64 {
        if table.depth() > 0.0 {
            series(table, &mut Pcg32::seed_from_u64(seed), est)
        } else {
            1.0
        }
    };
    let mut est = Estimate::empty();
    let value = one(table, &mut est);
    finish(&mut est, value as f32);
    if let Some((distances, out)) = curve {
        for (&d, o) in distances.iter().zip(out.iter_mut()) {
            if d >= t_max {
                *o = est.value;
                continue;
            }
            let mut part = Estimate::empty();
            match prepare(medium, ray, d, None, false, SegmentUse::PowerSeries) {
                Ok(table) => {
                    let value = one(&table, &mut part);
                    finish(&mut part, value as f32);
                }
                Err(e) => part.status = e.status,
            };
            *o = part.value;
            est.lookups = est.lookups.saturating_add(part.lookups);
            est.invalid_densities = est.invalid_densities.saturating_add(part.invalid_densities);
            // The first point that did not complete gives the curve's status, except that a
            // value beyond f32 anywhere makes it Overflow (as `finish` does for the estimate,
            // over a lost precision or an exhausted budget too).
            let overflow = part.status == Status::Overflow
                && matches!(est.status, Status::PrecisionLost | Status::BudgetExhausted);
            if (est.status == Status::Complete && part.status != Status::Complete) || overflow {
                est.status = part.status;
            }
        }
    }
    est
}

/// Georgiev et al.'s cumulative power-series estimator ("Integral formulations of
/// volumetric transmittance", SIGGRAPH Asia 2019), with the control taken from the majorant
/// segments the medium gives the power series ([`SegmentUse::PowerSeries`]; a
/// [`VoxelGrid`](crate::VoxelGrid) as read chooses them for the p-series CMF's variance
/// and cost, its `cost_model`).
///
/// # The estimator
///
/// `T = exp(-tau_c) sum_k (tau_c - tau)^k / k!` for any control `mubar` with optical depth
/// `tau_c`; here `mubar` is the segments' majorant (a control with a known integral: it
/// **need not bound the density**). Samples `x_i` are drawn proportionally to `mubar`
/// (uniform in the control coordinate `s = integral mubar`, so none falls in vacuum), and
/// `X_i = (mubar - mu)(x_i) / pdf(x_i) = tau_c (1 - mu(x_i) / mubar(x_i))`
/// (`sample_factor`), i.i.d. with mean `tau_c - tau`. The estimate is
/// `exp(-tau_c) sum_{k<=N} W_k` with `W_0 = 1` and `W_k = W_{k-1} (X_k / k) / a_k`, where
/// the term `k` is kept with probability `a_k = min(1, |W_{k-1} X_k / k|)`, decided after
/// drawing `x_k` (the roulette of the authors' 1D harness, ZackMisso/TransmittanceEstimation):
/// terms are taken surely while they grow past 1 in magnitude, then survive in proportion
/// to their size. Unbiased whenever the density is 0 where no segment has a positive
/// majorant; **estimates may leave `[0, 1]`** (negative when the control is below the
/// density, above 1 after lucky survivals). No bound is relied on:
/// [`majorant_violations`](Estimate::majorant_violations) is always 0.
///
/// # Precision
///
/// Under a control far below the density the factors are large and negative, and the
/// terms, taken surely while their magnitude is above 1, alternate in sign and grow to
/// about `e^(tau - tau_c)` before they shrink: their `f64` sum then cancels, and its
/// rounding swamps `T` (with `tau_c = 1` and `tau = 40` the mean comes out at `-0.027`).
/// Such an estimate reports [`Status::PrecisionLost`]: the series keeps the sum of its
/// terms' magnitudes, and the status is set when the rounding bound `2 n 2^-53` times that
/// sum exceeds `2^-24 max(|sum|, 1)`. Terms of one sign (a bounding control) never set it.
/// What it guarantees is an absolute one: a clean estimate's rounding error is below
/// `2^-24 e^-tau_c` (the unit term's resolution). Under a control below the density the
/// value is smaller than that unit, `e^(tau_c - tau)` of it, so a clean estimate may still
/// carry a relative error up to `2^-24 e^(tau - tau_c)`; and as a worst-case bound it may
/// flag an estimate whose actual error is smaller (seen once in 300 000 on a steep ramp
/// under `k = 0.75`).
///
/// # Cost
///
/// One lookup per sample, no collisions ([`Estimate::collisions`] is 0): with a bounding
/// control, about the order where `tau_c^k / k!` falls below 1, some `e tau_c`. The number
/// of samples is capped at `max_order` (default `2^24`, as the trackers' collision budget);
/// a series that reaches it stops with [`Status::BudgetExhausted`].
///
/// # Curve
///
/// [`estimate_curve`](crate::TransmittanceEstimator::estimate_curve) runs the series afresh over
/// `[0, d]` for each distance `d`, from one seed drawn from the caller's generator (common
/// random numbers): each `out[i]` is the estimator over `[0, d]`, the value at `t_max` is the
/// estimate itself, and the returned `lookups` count every distance's samples.
///
/// # Batched form
///
/// Each continuation is decided by the sample just drawn (`a_k` needs `X_k`), so no lookup
/// can be made before the one before it is known, and none is made speculatively: the batch
/// API runs the scalar estimate per job, on the job's own stream.
///
/// # Input
///
/// As the trackers for `t_max` and the curve's distances; an infinite segment with a
/// positive majorant (an unbounded medium with `t_max = f32::INFINITY`) has no uniform
/// distribution and gives `Status::InvalidInput(InputError::InvalidTMax)` at no cost.
///
/// ```
/// use nulltrack::{Aabb, PowerSeriesCumulative, Procedural, Ray, TransmittanceEstimator, Vec3};
/// use rand::SeedableRng;
/// let ramp = Procedural::ramp(0.0, Vec3::new(4.0, 0.0, 0.0), Aabb::unit()).unwrap();
/// let ray = Ray::new(Vec3::new(0.0, 0.5, 0.5), Vec3::X).unwrap();
/// let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
/// let ps = PowerSeriesCumulative::default();
/// let n = 40_000;
/// let mean = (0..n)
///     .map(|_| ps.estimate(&ramp, &ray, 1.0, &mut rng).value as f64)
///     .sum::<f64>() / n as f64;
/// assert!((mean - (-2.0f64).exp()).abs() < 0.01);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PowerSeriesCumulative {
    max_order: u32,
}

impl PowerSeriesCumulative {
    /// The estimator with the default cap on its samples, [`DEFAULT_MAX_COLLISIONS`]. It
    /// has no defining parameter, so it cannot fail; [`with_max_order`](Self::with_max_order)
    /// sets the cap.
    pub fn new() -> PowerSeriesCumulative {
        PowerSeriesCumulative {
            max_order: DEFAULT_MAX_COLLISIONS,
        }
    }

    /// The same estimator with at most `max_order` (at least 1) samples per estimate.
    pub fn with_max_order(self, max_order: u32) -> Result<PowerSeriesCumulative, ParamError> {
        Ok(PowerSeriesCumulative {
            max_order: at_least_one("max_order", max_order)?,
        })
    }

    /// The cap on the number of samples.
    pub fn max_order(&self) -> u32 {
        self.max_order
    }

    #[inline(always)]
    fn series<D: Densities, R: Rng + ?Sized>(
        &self,
        table: &ControlTable,
        dens: &D,
        rng: &mut R,
        est: &mut Estimate,
    ) -> f64 {
        let mut series = Series::one();
        let mut k = 1u32;
        loop {
            if k > self.max_order {
                est.status = Status::BudgetExhausted;
                break;
            }
            let x = draw(table, dens, rng, est);
            let w = x / k as f64;
            let a = series.next_magnitude(w).min(1.0);
            if a < 1.0 && decision(rng) >= a {
                break;
            }
            let factor = w / a;
            series.push(factor);
            k += 1;
        }
        series.value_checked(table.depth(), est)
    }
}

impl Default for PowerSeriesCumulative {
    /// [`new`](Self::new): the default cap on the samples.
    fn default() -> Self {
        PowerSeriesCumulative::new()
    }
}

/// Georgiev et al.'s "p-series CMF" power-series estimator ("Integral formulations of
/// volumetric transmittance", SIGGRAPH Asia 2019), with the control taken from the majorant
/// segments the medium gives the power series ([`SegmentUse::PowerSeries`]), by default exactly as the authors' 1D harness defines it
/// (ZackMisso/TransmittanceEstimation, `canonical/estimators/pseries_cdf.cpp`), the code
/// the paper's figures come from.
///
/// # The estimator
///
/// The same series as [`PowerSeriesCumulative`],
/// `T = exp(-tau_c) sum_k (tau_c - tau)^k / k!`, with the same i.i.d. factors
/// `X_i = tau_c (1 - mu(x_i) / mubar(x_i))`, `x_i` drawn proportionally to the majorant
/// (which **need not bound the density**), but a roulette that ignores the samples: the
/// terms `k = 0..=K` are taken surely, with `K = Q + extra_sure_terms`
/// ([`deterministic_order`](Self::deterministic_order)), `Q` the smallest order at which
/// the `Poisson(tau_c)` CMF reaches the quantile ([`quantile_order`](Self::quantile_order)),
/// and each further order `k` with probability `min(1, tau_c / k)` (decided before drawing
/// `x_k`). So `P(N >= k) = prod_{j=K+1..k} min(1, tau_c / j)`
/// ([`order_survival`](Self::order_survival)) and the estimate is
/// `exp(-tau_c) sum_{k<=N} prod_{i<=k} X_i / (k! P(N >= k))`.
///
/// # Parameters, and the authors' definition
///
/// [`Default`] is the authors' code: quantile [`QUANTILE`](Self::QUANTILE) = 0.99 and
/// [`EXTRA_SURE_TERMS`](Self::EXTRA_SURE_TERMS) = 1, that is the terms `0..=Q+1` surely,
/// then term `i` with probability `tau_c / i` (which is below 1 there: `Q + 2 > tau_c`).
/// The harness's first loop adds the CMF of the term *before* the one it draws, so it
/// stops one term past the quantile. Read literally, the description "take terms
/// deterministically while the Poisson CMF is below 0.99, then continue with probability
/// `tau_c / i`" gives the terms `0..=Q` instead (`new(0.99, 0)`, this crate's definition
/// until it was compared with the authors' code). The extra term matters most where the
/// sure terms are exact and all the variance is the roulette's, a homogeneous medium
/// under a loose control: with density 1 over a unit length, at majorant 4x
/// `new(0.99, 0)` has 12.4 times the default's variance for 0.91 times its lookups
/// (efficiency 0.09x), at 16x 3.5 times for 0.97 times (0.29x). Where the samples
/// dominate the variance the extra term buys little: on a ramp from 2.5 to 7.5 under its
/// maximum the two variances agree to 0.1% and `new(0.99, 0)` saves one lookup in 16.7
/// (efficiency 1.06x). Closed forms and 1e6 estimates each on both paths, z-tested, in
/// `tests/moments.rs` (`cargo test --release --test moments power_series_cmf --
/// --nocapture`: measured ratios 12.44, 0.9125 and 3.52, 0.968); `tests/efficiency.rs`
/// checks from the closed forms that the default is as efficient as the authors'
/// definition, replayed from the harness, on homogeneous media of depth 0.1 to 8 at every
/// majorant factor from 1 to 16 in steps of 1/32 (`cargo test --release --test efficiency
/// power_series_cmf -- --nocapture` prints the literal reading's ratios: at depth 0.5 and
/// factor 16 it has 5.1 times the variance). Three differences from the harness remain,
/// none changing the estimator's distribution: the samples are drawn proportionally to
/// the majorant segments rather than uniformly in length (the same under one constant
/// majorant, which is all the harness has); the harness decides its whole roulette with
/// one uniform number, divided by each acceptance probability in turn, where each decision
/// here draws its own (the same probabilities); and a sample with `X = 0` (the density at
/// the majorant) ends the series, whose later terms are all 0, where the harness keeps
/// drawing (fewer lookups, the same values). The harness also sums the CMF
/// for any `tau_c`, which never ends once `exp(-tau_c)` underflows (`tau_c > 745`); here
/// the quantile order above `tau_c = 200` is the Cornish–Fisher approximation (below).
///
/// Unbiased for any quantile and any count of extra terms whenever the density is 0 where
/// no segment has a positive majorant; `K` only sets cost, so it may be approximate: above
/// `tau_c = 200`, `Q` is `ceil(tau_c + z sqrt(tau_c) + (z^2 - 1)/6)`, `z` the standard
/// normal quantile of the quantile (2.3263 for 0.99). Because `N` is independent of the
/// samples, the second moment is exact on any medium:
/// `E[V^2] = exp(-2 tau_c) sum_n P(N = n) sum_{k,l<=n} w_k w_l m_2^min(k,l) m_1^|k-l|`, with
/// `w_k = 1/(k! P(N >= k))`, `m_1 = tau_c - tau` and
/// `m_2 = E[X^2] = tau_c integral (mubar - mu)^2 / mubar`. **Estimates may leave `[0, 1]`**
/// (negative when the control is below the density). No bound is relied on:
/// [`majorant_violations`](Estimate::majorant_violations) is always 0. A sample with
/// `X = 0` zeroes every later term, so the series stops there, exactly. Its sum reports
/// [`Status::PrecisionLost`] as [`PowerSeriesCumulative`]'s does (see its "Precision"):
/// with a thick control below the density, when the sure terms reach past `tau - tau_c`,
/// they peak and cancel (a control of 64 against a density of 80: every estimate flagged,
/// relative error 5e-4).
///
/// # Cost
///
/// One lookup per term past the zeroth, no collisions ([`Estimate::collisions`] is 0):
/// `K` sure terms, about `tau_c + 2.33 sqrt(tau_c) + 1` with the defaults, plus `O(1)`
/// roulette terms. The number of samples is capped at `max_order` (default `2^24`,
/// [`with_max_order`](Self::with_max_order)); a series that reaches it stops with
/// [`Status::BudgetExhausted`].
///
/// # Batched form
///
/// The first `min(K, max_order)` samples are drawn before any decision, so they are drawn
/// and looked up 16 at a time ([`Medium::density_lanes`] in
/// the batch API, one by one in `estimate`) and consumed in order; the roulette's tail
/// decides before each sample and stays sequential. A sample with `X = 0` ends the series:
/// the lookups after it in its block of 16 were made but are not counted, so `lookups` is
/// the same on both paths. Where the medium's lane density is bitwise its scalar one
/// (homogeneous, ramp, voxel grid) the batched estimate is bitwise the scalar one; on the
/// others the lanes' few ulps can also move a density onto or off the majorant, and with
/// it the stop at `X = 0`.
///
/// # Curve and input
///
/// As [`PowerSeriesCumulative`]: each distance runs the series afresh over `[0, d]` from one
/// shared seed; an infinite segment with a positive majorant gives
/// `Status::InvalidInput(InputError::InvalidTMax)`.
///
/// ```
/// use nulltrack::{Aabb, PowerSeriesCmf, Procedural, Ray, TransmittanceEstimator, Vec3};
/// use rand::SeedableRng;
/// let ramp = Procedural::ramp(0.0, Vec3::new(4.0, 0.0, 0.0), Aabb::unit()).unwrap();
/// let ray = Ray::new(Vec3::new(0.0, 0.5, 0.5), Vec3::X).unwrap();
/// let mut rng = rand_pcg::Pcg64::seed_from_u64(13);
/// let ps = PowerSeriesCmf::default();
/// // P(Poisson(4) <= 9) = 0.9919 is the first CMF value at or above 0.99.
/// assert_eq!((ps.quantile_order(4.0), ps.deterministic_order(4.0)), (9, 10));
/// let n = 40_000;
/// let mean = (0..n)
///     .map(|_| ps.estimate(&ramp, &ray, 1.0, &mut rng).value as f64)
///     .sum::<f64>() / n as f64;
/// assert!((mean - (-2.0f64).exp()).abs() < 0.01);
/// // The literal reading of the paper's description: one sure term fewer.
/// let literal = PowerSeriesCmf::new(0.99, 0).unwrap();
/// assert_eq!(literal.deterministic_order(4.0), 9);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PowerSeriesCmf {
    quantile: f64,
    /// The standard normal quantile of `quantile`, for the large-depth approximation.
    z: f64,
    extra_sure_terms: u32,
    max_order: u32,
}

impl PowerSeriesCmf {
    /// The authors' quantile of `Poisson(tau_c)` past which the terms are rouletted: 0.99.
    pub const QUANTILE: f64 = 0.99;

    /// The authors' count of sure terms past the quantile order: 1 (the terms `0..=Q+1`).
    pub const EXTRA_SURE_TERMS: u32 = 1;

    /// The estimator with the terms `0..=Q + extra_sure_terms` taken surely, `Q` the
    /// smallest order with `P(Poisson(tau_c) <= Q) >= quantile`, and the default cap on
    /// the samples, [`DEFAULT_MAX_COLLISIONS`]. `new(0.99, 1)` is the [`Default`], the
    /// authors' definition; `new(0.99, 0)` the paper's text read literally. A `quantile`
    /// outside `(0, 1)` (or NaN) is [`ParamError::NotInUnitInterval`]; any count of extra
    /// terms is accepted (the sure terms stop at the cap, reported as
    /// [`Status::BudgetExhausted`]).
    pub fn new(quantile: f64, extra_sure_terms: u32) -> Result<PowerSeriesCmf, ParamError> {
        let quantile = in_unit_interval("quantile", quantile, UnitInterval::Open)?;
        let z = if quantile == Self::QUANTILE {
            Z_QUANTILE
        } else {
            normal_quantile(quantile)
        };
        Ok(PowerSeriesCmf {
            quantile,
            z,
            extra_sure_terms,
            max_order: DEFAULT_MAX_COLLISIONS,
        })
    }

    /// The same estimator with at most `max_order` (at least 1) samples per estimate.
    pub fn with_max_order(self, max_order: u32) -> Result<PowerSeriesCmf, ParamError> {
        Ok(PowerSeriesCmf {
            max_order: at_least_one("max_order", max_order)?,
            ..self
        })
    }

    /// The cap on the number of samples.
    pub fn max_order(&self) -> u32 {
        self.max_order
    }

    /// The quantile of `Poisson(tau_c)` that sets the quantile order `Q`.
    pub fn quantile(&self) -> f64 {
        self.quantile
    }

    /// The count of sure terms past the quantile order.
    pub fn extra_sure_terms(&self) -> u32 {
        self.extra_sure_terms
    }

    /// The quantile order `Q`: the smallest `Q` with `P(Poisson(tau_c) <= Q) >= quantile`
    /// (the CMF summed from 0 as the authors' harness sums it, capped at 10 000 where
    /// rounding keeps the sum below a quantile within an ulp of 1; approximated above
    /// `tau_c = 200`); 0 for a depth that is not positive.
    pub fn quantile_order(&self, tau_c: f64) -> u64 {
        if !(tau_c > 0.0) {
            return 0;
        }
        if tau_c > EXACT_QUANTILE_DEPTH {
            let z = self.z;
            let k = (tau_c + z * tau_c.sqrt() + (z * z - 1.0) / 6.0).ceil();
            return if k < u64::MAX as f64 {
                k.max(0.0) as u64
            } else {
                u64::MAX
            };
        }
        let (mut k, mut p) = (0u64, (-tau_c).exp());
        let mut cdf = p;
        // The bound guards against rounding keeping the sum just below the quantile.
        while cdf < self.quantile && k < 10_000 {
            k += 1;
            p *= tau_c / k as f64;
            cdf += p;
        }
        k
    }

    /// The order `K = Q + extra_sure_terms` up to which the terms are taken surely
    /// (0 for a depth that is not positive: no series).
    pub fn deterministic_order(&self, tau_c: f64) -> u64 {
        if !(tau_c > 0.0) {
            return 0;
        }
        self.quantile_order(tau_c)
            .saturating_add(self.extra_sure_terms as u64)
    }

    /// `P(N >= k) = prod_{j=K+1..k} min(1, tau_c / j)` for control depth `tau_c`, without
    /// the cap. The factors below `j = tau_c` are 1, and below `f64::MIN_POSITIVE` the
    /// product is taken as 0, so it costs about `38 sqrt(tau_c)` steps past `max(K, tau_c)`
    /// at most, whatever `k`.
    pub fn order_survival(&self, tau_c: f64, k: u64) -> f64 {
        if !(tau_c > 0.0) {
            // No series (a transparent segment), or a NaN depth: no term past the zeroth.
            return if k == 0 { 1.0 } else { 0.0 };
        }
        let big_k = self.deterministic_order(tau_c);
        let first = (big_k.saturating_add(1)).max(tau_c.floor() as u64);
        let mut p = 1.0f64;
        for j in first..=k {
            p *= (tau_c / j as f64).min(1.0);
            // A subnormal product times factors near 1 can round back to itself for ever.
            if p < f64::MIN_POSITIVE {
                return 0.0;
            }
        }
        p
    }

    #[inline(always)]
    fn series<D: Densities, R: Rng + ?Sized>(
        &self,
        table: &ControlTable,
        dens: &D,
        rng: &mut R,
        est: &mut Estimate,
    ) -> f64 {
        let tau_c = table.depth();
        let big_k = self.deterministic_order(tau_c);
        let mut series = Series::one();
        let mut k = 1u64;
        // The sure terms (up to the cap): their samples are drawn before any decision and
        // looked up BLOCK at a time; the series consumes them in order, as the loop below
        // would have drawn them, so only the lookups it uses are counted.
        let sure = big_k.min(self.max_order as u64);
        let (mut t, mut inv, mut d) = ([0.0f32; BLOCK], [0.0f64; BLOCK], [0.0f32; BLOCK]);
        while k <= sure {
            let n = (sure - k + 1).min(BLOCK as u64) as usize;
            for l in 0..n {
                let (tl, c) = table.locate(uniform(rng.next_u32()) as f64 * tau_c);
                t[l] = tl;
                inv[l] = c.inv;
            }
            let bad = dens.block(&t, n, &mut d);
            for l in 0..n {
                count_lookups(est, 1, bad >> l & 1);
                let x = sample_factor(tau_c, d[l] as f64 * inv[l]);
                series.push(x / k as f64);
                if x == 0.0 {
                    return series.value_checked(tau_c, est);
                }
                k += 1;
            }
        }
        // The roulette's tail: each decision comes before its sample, and ends the series
        // or not, so its lookups are made one at a time.
        loop {
            let p = if k <= big_k {
                1.0
            } else {
                (tau_c / k as f64).min(1.0)
            };
            if p < 1.0 && decision(rng) >= p {
                break;
            }
            if k > self.max_order as u64 {
                est.status = Status::BudgetExhausted;
                break;
            }
            let x = draw(table, dens, rng, est);
            let factor = x / (k as f64 * p);
            series.push(factor);
            if x == 0.0 {
                break;
            }
            k += 1;
        }
        series.value_checked(tau_c, est)
    }
}

impl Default for PowerSeriesCmf {
    /// The authors' definition: quantile 0.99, one sure term past it, at most `2^24`
    /// samples.
    fn default() -> Self {
        PowerSeriesCmf {
            quantile: Self::QUANTILE,
            z: Z_QUANTILE,
            extra_sure_terms: Self::EXTRA_SURE_TERMS,
            max_order: DEFAULT_MAX_COLLISIONS,
        }
    }
}

/// The standard normal quantile `Phi^-1(q)` for `q` in `(0, 1)`, by bisection on `Phi`
/// (its Maclaurin-type series `1/2 + phi(x) sum x^(2n+1) / (2n+1)!!`, all terms of one
/// sign) over `[-10, 10]`: within about `1e-12` in the body, and only the large-depth
/// approximation of the quantile order uses it, where it sets cost, never the mean.
fn normal_quantile(q: f64) -> f64 {
    let cdf = |x: f64| {
        let a = x.abs();
        let (mut term, mut sum) = (a, a);
        let mut n = 1.0;
        while term > 1e-17 * sum {
            term *= a * a / (2.0 * n + 1.0);
            sum += term;
            n += 1.0;
        }
        let half = sum * (-0.5 * a * a).exp() / (2.0 * std::f64::consts::PI).sqrt();
        if x < 0.0 { 0.5 - half } else { 0.5 + half }
    };
    let (mut lo, mut hi) = (-10.0f64, 10.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < q {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The [`Marching`] impl of a power series: the series over the control table, with or
/// without its sure terms on the lanes. The two estimators differ only in `series` and in
/// whether their lookups can be evaluated together.
macro_rules! power_series_marching {
    ($t:ty, $lanes:expr, $why:literal) => {
        impl Marching for $t {
            #[doc = $why]
            const LANES: bool = $lanes;

            const USE: SegmentUse = SegmentUse::PowerSeries;

            fn by_length(&self) -> bool {
                false
            }

            #[inline(always)]
            fn march<M: Medium + ?Sized, D: Densities, R: Rng + ?Sized>(
                &self,
                medium: &M,
                dens: &D,
                ray: &Ray,
                t_max: f32,
                table: &ControlTable,
                curve: Option<(&[f32], &mut [f32])>,
                rng: &mut R,
            ) -> Estimate {
                run(
                    medium,
                    ray,
                    t_max,
                    table,
                    rng,
                    curve,
                    #[inline(always)]
                    |table, g, est| self.series(table, dens, g, est),
                )
            }
        }
    };
}

power_series_marching!(
    PowerSeriesCumulative,
    false,
    "Every sample's lookup decides whether there is another."
);
power_series_marching!(
    PowerSeriesCmf,
    true,
    "The sure terms' samples are drawn up front and looked up together."
);

marching_estimator!(PowerSeriesCumulative);
marching_estimator!(PowerSeriesCmf);

#[cfg(test)]
mod tests {
    //! The power series kept with an exponent offset, and its rounding bound.
    use super::Series;

    /// `e^x` as the series `sum x^k / k!` of `terms` terms, kept in a [`Series`].
    fn exp_series(x: f64, terms: u32) -> Series {
        let mut s = Series::one();
        for k in 1..terms {
            s.push(x / k as f64);
        }
        s
    }

    #[test]
    fn the_zeroth_term_is_one_and_precise() {
        let s = Series::one();
        assert!(s.precise());
        assert_eq!(s.value(0.0), 1.0);
        assert_eq!(s.value(2.0), (-2.0f64).exp());
    }

    #[test]
    fn terms_of_one_sign_stay_precise() {
        // e^-tau * e^x = e^(x - tau).
        for x in [0.5, 5.0, 40.0] {
            let s = exp_series(x, 400);
            assert!(s.precise(), "x = {x}");
            let v = s.value(x + 1.0);
            assert!((v - (-1.0f64).exp()).abs() < 1e-13, "x = {x}: {v}");
        }
    }

    #[test]
    fn a_thick_series_is_rescaled_instead_of_overflowing() {
        // The terms of e^800 reach 800^800 / 800! ~ 1e346 > f64::MAX: without the exponent
        // offset the sum would be infinite; e^-800 e^800 = 1.
        let s = exp_series(800.0, 2000);
        assert!(s.precise());
        let v = s.value(800.0);
        assert!((v - 1.0).abs() < 1e-11, "{v}");
    }

    #[test]
    fn alternating_terms_far_above_the_sum_are_not_precise() {
        // e^-30 from terms (-30)^k / k!, the largest ~ 7.8e11: the sum ~ 1e-13 of the zeroth
        // term's scale is lost in their rounding, and `precise` says so.
        let s = exp_series(-30.0, 200);
        assert!(!s.precise());
        // A mild alternating series is fine: e^-2 from (-2)^k / k!.
        let s = exp_series(-2.0, 60);
        assert!(s.precise());
        assert!((s.value(0.0) - (-2.0f64).exp()).abs() < 1e-15);
    }
}
