use super::driver::uniform;
use super::ray_marching::{ControlTable, counts_for, finish, prepare, ratio_at, transparent};
use super::{Estimate, Status, TransmittanceEstimator};
use crate::{Medium, ParamError, Ray};
use rand::Rng;

/// The largest roulette cap [`UnbiasedRayMarching::with_max_order`] accepts.
const MAX_ORDER_LIMIT: u32 = 64;
/// The largest comb size [`UnbiasedRayMarching`] accepts.
const MAX_COMB_LIMIT: u32 = 1 << 24;

/// Unbiased ray marching (Kettunen, d'Eon, Pantaleoni, Novak, "An unbiased ray-marching
/// transmittance estimator", SIGGRAPH 2021): the Taylor series of `exp` around a pivot,
/// with jittered combs as unbiased estimates of the optical depth and a Bhanot–Kennedy
/// roulette on the order.
///
/// # The estimator
///
/// With the control optical depth `tau_c = sum majorant * length` of the majorant segments
/// (segments of majorant 0 are vacuum and skipped): the combs are uniform in the control
/// coordinate `s(t) = integral_0^t mubar`, which is uniform in `t` on a single segment and
/// puts the lookups where the majorant is high on a majorant grid; a point `s` maps back to
/// `t` inside its segment, and the integrand is `mu / mubar` there, since
/// `tau = integral_0^tau_c (mu / mubar)(t(s)) ds`:
///
/// 1. Draw the order `N` from the roulette. The default, *aggressive* Bhanot–Kennedy
///    roulette with `p_z = 0.9`, `K = 2`, `c = 2`, gives `N = 0` with probability `p_z`,
///    otherwise plain Bhanot–Kennedy: `N >= K` surely, and past `K` each further order `k`
///    with probability `min(1, c / k)`. Hence `P(N >= k) = (1 - p_z) prod_{j=K+1..k} min(1, c/j)`
///    for `k >= 1`; for the defaults `(1 - p_z) 2^(k-1) / k!` ([`order_survival`](Self::order_survival)).
///    [`plain`](Self::plain) is `p_z = 0`.
/// 2. Draw `N + 1` independent jittered combs of `M` points, `u_i` uniform:
///    `X_i = -(tau_c / M) sum_{j<M} (mu / mubar)(s = (u_i + j) tau_c / M)`,
///    an unbiased estimate of `-tau` (on one segment, `-(L/M) sum mu(a + (L/M)(u_i + j))`).
/// 3. For each pivot `j`, the elementary symmetric means `m_k` of `Y_i = X_i - X_j`
///    (`i != j`) by the stable recurrence `m_k += (k/n)(m_{k-1} Y_n - m_k)`
///    ([`esm_push`]), and
///    `estimate = 1/(N+1) sum_j exp(X_j) sum_{k<=N} m_k / (k! P(N >= k))`.
///
/// `E[m_k | X_j] = (-tau - X_j)^k`, so each pivot's series is the Taylor series of
/// `exp(-tau)` around `X_j`: unbiased with no majorant bound at all (the density only has
/// to vanish where no segment has a positive majorant), and zero-variance when `mu / mubar`
/// is constant along the ray (every `X_i = -tau` exactly). **Estimates may leave `[0, 1]`**
/// (and may be negative): the roulette's weights `1 / P(N >= k)` amplify the rare high
/// orders; only the mean is the transmittance. [`majorant_violations`](Estimate::majorant_violations)
/// is therefore always 0.
///
/// # Cost
///
/// `M (N + 1)` lookups and no collisions ([`Estimate::collisions`] is 0), with
/// `M = max(1, round(N_CMF(tau_c) / (E[N] + 1)))`,
/// `N_CMF(tau) = ceil(((0.015 + tau)(0.65 + tau)(60.3 + tau))^(1/3))` and
/// `E[N] = (1 - p_z) E_BK` ([`expected_order`](Self::expected_order); `E_BK = 3.1945` for
/// `K = c = 2`), so about `N_CMF(tau_c)` lookups on average: `tau_c` sets cost only.
/// [`with_comb_size`](Self::with_comb_size) fixes `M`; `M` is capped by
/// [`with_max_comb_size`](Self::with_max_comb_size) (default `2^16`). The order is capped at
/// [`with_max_order`](Self::with_max_order) (default 32; `P(N > 32) < 1e-28` for the
/// defaults): a walk whose roulette would go past the cap stops there with
/// [`Status::BudgetExhausted`]. The pivoted means cost `O(N^3)` arithmetic, negligible for
/// the small `N` the roulette yields.
///
/// The per-sample math is in small functions shared with the batched forms:
/// [`pivot_estimate`], [`esm_push`], the comb walk of the control table.
///
/// # Curve
///
/// [`estimate_curve`](TransmittanceEstimator::estimate_curve) reuses the same order `N` and
/// combs for every distance `d`: `X_i(d)` sums only the comb points before `d`, which is
/// still an unbiased estimate of `-tau(d)` (a jittered comb restricted to a sub-interval
/// estimates that interval's integral without bias), so each `out[i]` is unbiased for
/// `T(d_i)` at no extra lookup, and the value at `t_max` is the estimate itself. The comb
/// size is the one for `t_max`, so the curve's shorter distances are noisier than a
/// dedicated estimate would be.
///
/// ```
/// use nulltrack::{Aabb, Procedural, Ray, TransmittanceEstimator, UnbiasedRayMarching, Vec3};
/// use rand::SeedableRng;
/// let ramp = Procedural::ramp(0.0, Vec3::new(4.0, 0.0, 0.0), Aabb::unit()).unwrap();
/// let ray = Ray::new(Vec3::new(0.0, 0.5, 0.5), Vec3::X).unwrap();
/// let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
/// let urm = UnbiasedRayMarching::default();
/// let n = 20_000;
/// let mean = (0..n)
///     .map(|_| urm.estimate(&ramp, &ray, 1.0, &mut rng).value as f64)
///     .sum::<f64>() / n as f64;
/// assert!((mean - (-2.0f64).exp()).abs() < 0.005);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnbiasedRayMarching {
    p_z: f32,
    k: u32,
    c: f32,
    comb_size: Option<u32>,
    max_comb_size: u32,
    max_order: u32,
}

impl UnbiasedRayMarching {
    /// The aggressive Bhanot–Kennedy roulette with zero-order probability `p_z` (in
    /// `[0, 1)`; 0 is the plain roulette), `k` guaranteed orders past the zero draw (at most
    /// 32, the default cap) and continuation constant `c` (finite, `> 0`).
    pub fn new(p_z: f32, k: u32, c: f32) -> Result<UnbiasedRayMarching, ParamError> {
        if !(p_z >= 0.0 && p_z < 1.0) {
            return Err(ParamError::OutOfRange {
                name: "p_z",
                value: p_z as f64,
                range: "in [0, 1)",
            });
        }
        let defaults = UnbiasedRayMarching::default();
        if k > defaults.max_order {
            return Err(ParamError::OutOfRange {
                name: "k",
                value: k as f64,
                range: "at most the order cap (32 by default)",
            });
        }
        Ok(UnbiasedRayMarching {
            p_z,
            k,
            c: crate::error::positive("c", c)?,
            ..defaults
        })
    }

    /// The plain Bhanot–Kennedy roulette (`p_z = 0`, `K = 2`, `c = 2`): `N >= 2` always,
    /// `E[N] = 3.1945`, smaller combs.
    pub fn plain() -> UnbiasedRayMarching {
        UnbiasedRayMarching {
            p_z: 0.0,
            ..UnbiasedRayMarching::default()
        }
    }

    /// The same estimator with every comb of exactly `m` points (`1..=2^24`), whatever the
    /// control depth.
    pub fn with_comb_size(self, m: u32) -> Result<UnbiasedRayMarching, ParamError> {
        Ok(UnbiasedRayMarching {
            comb_size: Some(check_comb("comb_size", m)?),
            ..self
        })
    }

    /// The same estimator with the automatic comb size capped at `m` (`1..=2^24`).
    pub fn with_max_comb_size(self, m: u32) -> Result<UnbiasedRayMarching, ParamError> {
        Ok(UnbiasedRayMarching {
            max_comb_size: check_comb("max_comb_size", m)?,
            ..self
        })
    }

    /// The same estimator with the roulette's order capped at `n` (from `k` to 64).
    pub fn with_max_order(self, n: u32) -> Result<UnbiasedRayMarching, ParamError> {
        if n < self.k || n > MAX_ORDER_LIMIT {
            return Err(ParamError::OutOfRange {
                name: "max_order",
                value: n as f64,
                range: "between k and 64",
            });
        }
        Ok(UnbiasedRayMarching {
            max_order: n,
            ..self
        })
    }

    /// The zero-order probability `p_z` (0 for the plain roulette).
    pub fn p_z(&self) -> f32 {
        self.p_z
    }

    /// The number of guaranteed orders `K`.
    pub fn k(&self) -> u32 {
        self.k
    }

    /// The continuation constant `c`.
    pub fn c(&self) -> f32 {
        self.c
    }

    /// The cap on the order.
    pub fn max_order(&self) -> u32 {
        self.max_order
    }

    /// `true` for the plain roulette (`p_z = 0`).
    pub fn is_plain(&self) -> bool {
        self.p_z == 0.0
    }

    /// `P(N >= k | N >= k - 1)`, for `k >= 1`.
    #[inline]
    fn step(&self, k: u32) -> f64 {
        let bk = if k <= self.k { 1.0 } else { (self.c as f64 / k as f64).min(1.0) };
        if k == 1 { (1.0 - self.p_z as f64) * bk } else { bk }
    }

    /// The roulette's `P(N >= k)` (without the cap):
    /// `(1 - p_z) prod_{j=K+1..k} min(1, c/j)` for `k >= 1`, 1 for `k = 0`.
    pub fn order_survival(&self, k: u32) -> f64 {
        (1..=k).map(|j| self.step(j)).product()
    }

    /// The expected order `E[N] = sum_{k=1..cap} P(N >= k)`: `(1 - p_z) E_BK` with
    /// `E_BK = K + (e^c - sum_{k<=K} c^k/k!) / (c^K/K!)` for `c <= K + 1` (3.1945 for
    /// `K = c = 2`; 0.31945 for the defaults), up to the cap's negligible tail.
    pub fn expected_order(&self) -> f64 {
        let mut p = 1.0;
        (1..=self.max_order)
            .map(|k| {
                p *= self.step(k);
                p
            })
            .sum()
    }

    /// The comb size `M` for control optical depth `tau_c`:
    /// `max(1, round(N_CMF(tau_c) / (E[N] + 1)))`, capped, or the fixed size.
    pub fn comb_size(&self, tau_c: f64) -> u32 {
        if let Some(m) = self.comb_size {
            return m;
        }
        let m = (n_cmf(tau_c) / (self.expected_order() + 1.0)).round();
        if m.is_nan() { 1 } else { m.clamp(1.0, self.max_comb_size as f64) as u32 }
    }

    /// Draw the order: `(N, capped)`, `capped` when the roulette would have gone past the
    /// cap (then `N` is the cap).
    #[inline]
    pub(crate) fn sample_order<R: Rng + ?Sized>(&self, rng: &mut R) -> (u32, bool) {
        if self.p_z > 0.0 && uniform(rng) < self.p_z {
            return (0, false);
        }
        let mut n = self.k;
        loop {
            let go_on = (uniform(rng) as f64) < self.step(n + 1);
            if !go_on {
                return (n, false);
            }
            if n >= self.max_order {
                return (n, true);
            }
            n += 1;
        }
    }

    /// The series weights `1 / (k! P(N >= k))` for `k = 0..=n`.
    #[inline]
    pub(crate) fn weights(&self, n: u32, w: &mut [f64]) {
        w[0] = 1.0;
        for k in 1..=n as usize {
            w[k] = w[k - 1] / (k as f64 * self.step(k as u32));
        }
    }

    fn run<M: Medium + ?Sized, R: Rng + ?Sized>(
        &self,
        medium: &M,
        ray: &Ray,
        t_max: f32,
        mut curve: Option<(&[f32], &mut [f32])>,
        rng: &mut R,
    ) -> Estimate {
        let table = match prepare(medium, ray, t_max, curve.as_ref().map(|(d, o)| (*d, o.len())))
        {
            Ok(t) => t,
            Err(e) => return e,
        };
        let tau_c = table.depth();
        if tau_c == 0.0 {
            return transparent(curve.map(|(_, o)| o));
        }
        let mut est = Estimate::empty();
        let m = self.comb_size(tau_c);
        let (n, capped) = self.sample_order(rng);
        if capped {
            est.status = Status::BudgetExhausted;
        }
        let order = n as usize;
        let h = tau_c / m as f64;
        // The comb sums of each distance, row by row (curves only).
        let mut partial = match &curve {
            Some((d, _)) => vec![0.0f64; d.len() * (order + 1)],
            None => Vec::new(),
        };
        let distances = curve.as_ref().map_or(&[][..], |(d, _)| *d);
        let mut x = [0.0f64; MAX_ORDER_LIMIT as usize + 1];
        for (i, xi) in x.iter_mut().enumerate().take(order + 1) {
            let sum = comb_sum(&table, medium, ray, m, uniform(rng) as f64, &mut est, |q, s| {
                partial[q * (order + 1) + i] = s;
            }, distances, t_max);
            *xi = -sum * h;
        }
        let mut w = [0.0f64; MAX_ORDER_LIMIT as usize + 1];
        self.weights(n, &mut w);
        let value = pivot_estimate(&x[..=order], &w[..=order]);
        finish(&mut est, value);
        if let Some((distances, out)) = curve.as_mut() {
            for (q, (&d, o)) in distances.iter().zip(out.iter_mut()).enumerate() {
                *o = if d >= t_max {
                    est.value
                } else {
                    let row = &mut partial[q * (order + 1)..(q + 1) * (order + 1)];
                    row.iter_mut().for_each(|s| *s *= -h);
                    pivot_estimate(row, &w[..=order]) as f32
                };
            }
        }
        est
    }
}

/// Check a comb size.
fn check_comb(name: &'static str, m: u32) -> Result<u32, ParamError> {
    if (1..=MAX_COMB_LIMIT).contains(&m) {
        Ok(m)
    } else {
        Err(ParamError::OutOfRange {
            name,
            value: m as f64,
            range: "between 1 and 2^24",
        })
    }
}

impl Default for UnbiasedRayMarching {
    /// The aggressive roulette of Kettunen et al.: `p_z = 0.9`, `K = 2`, `c = 2`, automatic
    /// comb size capped at `2^16`, order capped at 32.
    fn default() -> Self {
        UnbiasedRayMarching {
            p_z: 0.9,
            k: 2,
            c: 2.0,
            comb_size: None,
            max_comb_size: 1 << 16,
            max_order: 32,
        }
    }
}

/// Kettunen et al.'s fit of the number of ray-marching steps the optimal estimator takes at
/// optical depth `tau`: `ceil(((0.015 + tau)(0.65 + tau)(60.3 + tau))^(1/3))`.
pub(crate) fn n_cmf(tau: f64) -> f64 {
    ((0.015 + tau) * (0.65 + tau) * (60.3 + tau)).cbrt().ceil()
}

/// The sum of `mu / mubar` over the `m` points of one jittered comb with offset `u`; for a
/// curve, `record(q, partial)` receives, for each distance `distances[q]`, the sum over the
/// points before it.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(crate) fn comb_sum<M: Medium + ?Sized>(
    table: &ControlTable,
    medium: &M,
    ray: &Ray,
    m: u32,
    u: f64,
    est: &mut Estimate,
    mut record: impl FnMut(usize, f64),
    distances: &[f32],
    t_max: f32,
) -> f64 {
    let mut sum = 0.0;
    let mut q = 0;
    table.comb(u, m, |_, t, c| {
        while q < distances.len() && !counts_for(t, distances[q], t_max) {
            record(q, sum);
            q += 1;
        }
        sum += ratio_at(medium, ray, c, t, est);
    });
    for q in q..distances.len() {
        record(q, sum);
    }
    sum
}

/// One step of the elementary symmetric means of a growing set of values: `m[k]` is the mean
/// of the products of all `k`-subsets of the first `count - 1` values; after the call, of
/// the first `count` values, the new one being `y`:
/// `m_k += (k / count) (m_{k-1} y - m_k)` for `k = count, ..., 1` (`m_0 = 1`; `m` has at least
/// `count + 1` entries and `m[count]` is 0 before the call).
///
/// This is `e_k^(n) = e_k^(n-1) + y e_{k-1}^(n-1)` divided by `C(n, k)`, which keeps the
/// means of the order of `y^k` instead of growing binomially.
#[inline(always)]
pub(crate) fn esm_push(m: &mut [f64], y: f64, count: usize) {
    let inv = 1.0 / count as f64;
    for k in (1..=count).rev() {
        m[k] += k as f64 * inv * (m[k - 1] * y - m[k]);
    }
}

/// The pivoted estimate of `exp(-tau)` from the `N + 1 = x.len()` optical-depth estimates
/// `x` (each an unbiased estimate of `-tau`) and the weights `w[k] = 1 / (k! P(N >= k))`:
/// `1/(N+1) sum_j exp(x_j) sum_{k<=N} m_k^(j) w_k`, with `m^(j)` the elementary symmetric
/// means of the `N` differences `x_i - x_j`, `i != j`.
pub(crate) fn pivot_estimate(x: &[f64], w: &[f64]) -> f64 {
    let order = x.len() - 1;
    if order == 0 {
        return x[0].exp();
    }
    let mut m = [0.0f64; MAX_ORDER_LIMIT as usize + 1];
    let mut total = 0.0;
    for (j, &pivot) in x.iter().enumerate() {
        m[..=order].fill(0.0);
        m[0] = 1.0;
        let mut count = 0;
        for (i, &xi) in x.iter().enumerate() {
            if i != j {
                count += 1;
                esm_push(&mut m, xi - pivot, count);
            }
        }
        let series: f64 = m[..=order].iter().zip(w).map(|(m, w)| m * w).sum();
        total += pivot.exp() * series;
    }
    total / x.len() as f64
}

impl TransmittanceEstimator for UnbiasedRayMarching {
    fn estimate<M: Medium + ?Sized, R: Rng + ?Sized>(
        &self,
        medium: &M,
        ray: &Ray,
        t_max: f32,
        rng: &mut R,
    ) -> Estimate {
        self.run(medium, ray, t_max, None, rng)
    }

    fn estimate_curve<M: Medium + ?Sized, R: Rng + ?Sized>(
        &self,
        medium: &M,
        ray: &Ray,
        t_max: f32,
        distances: &[f32],
        out: &mut [f32],
        rng: &mut R,
    ) -> Estimate {
        self.run(medium, ray, t_max, Some((distances, out)), rng)
    }
}
