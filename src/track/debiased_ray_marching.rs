use super::Estimate;
use super::driver::uniform;
use super::ray_marching::{
    ControlTable, Densities, Marching, comb_ratios, counts_for, decision, finish,
    marching_estimator, transparent,
};
use crate::{Medium, ParamError, Ray};
use rand::Rng;

/// The largest level cut [`DebiasedRayMarching::new`] accepts.
const MAX_LEVEL_LIMIT: u32 = 16;
/// The largest base sample count [`DebiasedRayMarching`] accepts.
const MAX_BASE_LIMIT: u32 = 1 << 14;
/// Sub-comb sums kept on the stack (levels up to 4, Cycles' cut).
const INLINE_SUBS: usize = 16;

/// Debiased ray marching (Misso, Bitterli, Georgiev, Jarosz, "Unbiased and consistent
/// rendering using biased estimators", SIGGRAPH 2022), as Blender Cycles uses it for shadow
/// rays (`intern/cycles/kernel/integrator/shade_volume.h`): a biased ray-marching estimate
/// `exp(-tau_hat_k)` plus one randomly chosen term of the telescoping series over doubling
/// sample counts, which removes the bias.
///
/// # The estimator
///
/// With the control optical depth `tau_c = sum majorant * length` of the majorant segments
/// (which sets the cost only) and the length `L` they cover (segments of majorant 0 are
/// vacuum and skipped; [`in_control_coordinate`](Self::in_control_coordinate) places the
/// points uniformly in `s = integral mubar` instead, with integrand `mu / mubar`):
///
/// 1. `k = clamp(round(tau_c), 1, 1024)` base samples ([`base_samples`](Self::base_samples)).
/// 2. A level `J` with `P(J = j) = (1 - q) q^j` for `j < L` and `P(J = L) = q^L` (the tail
///    lumped into the cut): Cycles' `q = 0.1`, `L = 4`, so `P(J = j) = 0.9 * 0.1^j`.
/// 3. `N = 2^J`; one jittered comb of `N k` points at covered lengths
///    `l_i = (u + i) L / (N k)`; `tau_hat` of a comb of `n` points is `(L/n) sum mu`.
/// 4. `J = 0`: the estimate is `exp(-tau_hat)` of the `k`-point comb. `J >= 1`: with
///    `T_k` the mean over `n < N` of `exp(-tau_hat)` of the interleaved `k`-point sub-combs
///    `i = n mod N`, `T_2N` that of the whole comb and `T_N` the mean of its even and odd
///    halves', the estimate is `T_k + (T_2N - T_N) / P(J)`.
///
/// Each sub-comb is a jittered comb whose offset averages to a uniform one, so
/// `E[estimate] = B_k + sum_{j=1..L} (B_{2^j k} - B_{2^(j-1) k}) = B_{2^L k}`, where `B_n` is
/// the mean of `exp(-tau_hat)` of a jittered `n`-point comb: **unbiased apart from the cut**,
/// whose bias `T - B_{2^L k}` is `O((2^L k)^-2)` on smooth media (on a linear ramp of slope
/// `beta` along one segment of length `l`, `B_n = T sinh(a) / a` with `a = |beta| l^2 / (2n)`;
/// with the defaults, on the ramp from 0 to 10 over a unit length, `k = 10` and the
/// relative bias is `1.6e-4`). A deeper cut
/// ([`new`](Self::new) with a larger `max_level`) makes it as small as wanted for a
/// geometrically rarer cost. **Estimates may leave `[0, 1]`**: the correction is divided
/// by `P(J)` (down to `1e-4`). No majorant bound is relied on:
/// [`majorant_violations`](Estimate::majorant_violations) is always 0.
///
/// # Cost
///
/// `2^J k` lookups and no collisions ([`Estimate::collisions`] is 0): `1.1246 k` on
/// average with the defaults, at most `16 k`. Cycles computes `k` from the range
/// `(max - min) * length` of each octree node and multiplies per-node estimates; here `k`
/// comes from the whole ray's control depth and the comb spans the whole ray.
///
/// # Curve
///
/// [`estimate_curve`](crate::TransmittanceEstimator::estimate_curve) reuses the level and the comb
/// for every distance `d`, with each (sub-)comb restricted to its points before `d`, which
/// keeps every piece an unbiased estimate of `tau(d)` and the telescoping identity intact:
/// `out[i]` has mean `B(d_i)` of the restricted finest comb (the same cut bias), at no extra
/// lookup; the value at `t_max` is the estimate itself.
///
/// # Batched form
///
/// As [`UnbiasedRayMarching`](crate::UnbiasedRayMarching)'s: each estimate on its own
/// stream, the comb's points looked up 16 at a time on SIMD lanes, summed in the scalar
/// order; bitwise the scalar estimate where the medium's lane density is bitwise its scalar
/// one (homogeneous, ramp, voxel grid).
///
/// # Input
///
/// As the other estimators for `t_max` and the curve's distances; an infinite segment with
/// a positive majorant (an unbounded medium with `t_max = f32::INFINITY`) cannot be
/// marched and gives `Status::InvalidInput(InputError::InvalidTMax)` at no cost.
///
/// ```
/// use nulltrack::{Aabb, DebiasedRayMarching, Procedural, Ray, TransmittanceEstimator, Vec3};
/// use rand::SeedableRng;
/// let ramp = Procedural::ramp(0.0, Vec3::new(4.0, 0.0, 0.0), Aabb::unit()).unwrap();
/// let ray = Ray::new(Vec3::new(0.0, 0.5, 0.5), Vec3::X).unwrap();
/// let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
/// let dm = DebiasedRayMarching::default();
/// let n = 20_000;
/// let mean = (0..n)
///     .map(|_| dm.estimate(&ramp, &ray, 1.0, &mut rng).value as f64)
///     .sum::<f64>() / n as f64;
/// assert!((mean - (-2.0f64).exp()).abs() < 0.005);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DebiasedRayMarching {
    q: f32,
    max_level: u32,
    base_samples: Option<u32>,
    max_base_samples: u32,
    by_length: bool,
}

impl DebiasedRayMarching {
    /// Levels with continuation probability `q` (in `(0, 1)`: `P(J >= j + 1 | J >= j) = q`)
    /// cut at `max_level` (`0..=16`; 0 is plain jittered ray marching with `k` samples,
    /// biased).
    pub fn new(q: f32, max_level: u32) -> Result<DebiasedRayMarching, ParamError> {
        if !(q > 0.0 && q < 1.0) {
            return Err(ParamError::OutOfRange {
                name: "q",
                value: q as f64,
                range: "in (0, 1)",
            });
        }
        if max_level > MAX_LEVEL_LIMIT {
            return Err(ParamError::OutOfRange {
                name: "max_level",
                value: max_level as f64,
                range: "at most 16",
            });
        }
        Ok(DebiasedRayMarching {
            q,
            max_level,
            ..DebiasedRayMarching::default()
        })
    }

    /// The same estimator with exactly `k` base samples (`1..=2^14`), whatever the control
    /// depth.
    pub fn with_base_samples(self, k: u32) -> Result<DebiasedRayMarching, ParamError> {
        Ok(DebiasedRayMarching {
            base_samples: Some(check_base("base_samples", k)?),
            ..self
        })
    }

    /// The same estimator with the automatic base sample count capped at `k` (`1..=2^14`;
    /// Cycles' 1024 by default).
    pub fn with_max_base_samples(self, k: u32) -> Result<DebiasedRayMarching, ParamError> {
        Ok(DebiasedRayMarching {
            max_base_samples: check_base("max_base_samples", k)?,
            ..self
        })
    }

    /// The same estimator with its comb uniform in the control coordinate
    /// `s(t) = integral_0^t mubar` instead of in length (the integrand becomes `mu / mubar`);
    /// see [`UnbiasedRayMarching::in_control_coordinate`](crate::UnbiasedRayMarching::in_control_coordinate)
    /// for when that wins.
    pub fn in_control_coordinate(self) -> DebiasedRayMarching {
        DebiasedRayMarching {
            by_length: false,
            ..self
        }
    }

    /// `true` when the comb is uniform in the control coordinate rather than in length.
    pub fn is_in_control_coordinate(&self) -> bool {
        !self.by_length
    }

    /// The level continuation probability `q`.
    pub fn q(&self) -> f32 {
        self.q
    }

    /// The level cut `L`.
    pub fn max_level(&self) -> u32 {
        self.max_level
    }

    /// The base sample count `k` for control depth `tau_c`: `clamp(round(tau_c), 1, cap)`,
    /// or the fixed count.
    pub fn base_samples(&self, tau_c: f64) -> u32 {
        if let Some(k) = self.base_samples {
            return k;
        }
        let k = tau_c.round();
        if k.is_nan() {
            1
        } else {
            k.clamp(1.0, self.max_base_samples as f64) as u32
        }
    }

    /// `P(J = j)`: `(1 - q) q^j` below the cut, `q^L` at it.
    pub fn level_probability(&self, j: u32) -> f64 {
        let q = self.q as f64;
        match j.cmp(&self.max_level) {
            std::cmp::Ordering::Less => (1.0 - q) * q.powi(j as i32),
            std::cmp::Ordering::Equal => q.powi(j as i32),
            std::cmp::Ordering::Greater => 0.0,
        }
    }

    /// Draw the level `J`.
    #[inline]
    pub(crate) fn sample_level<R: Rng + ?Sized>(&self, rng: &mut R) -> u32 {
        let mut j = 0;
        while j < self.max_level && decision(rng) < self.q as f64 {
            j += 1;
        }
        j
    }
}

/// One level's shape: `n = 2^J` sub-combs, point spacing `h` in the comb's coordinate,
/// and `P(J)`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Level {
    pub n: usize,
    pub h: f64,
    pub pmf: f64,
}

impl Level {
    /// The estimate from the comb's sums of `mu / mubar`: over all points (`all`), over the
    /// even and odd points (`halves`) and over each sub-comb `i mod n` (`subs`).
    #[inline]
    pub(crate) fn value(&self, all: f64, halves: [f64; 2], subs: &[f64]) -> f64 {
        let full = (-all * self.h).exp();
        if self.n == 1 {
            return full;
        }
        let sub_h = self.h * self.n as f64;
        let t_k = subs.iter().map(|s| (-s * sub_h).exp()).sum::<f64>() / self.n as f64;
        let half_h = 2.0 * self.h;
        let t_half = 0.5 * ((-halves[0] * half_h).exp() + (-halves[1] * half_h).exp());
        t_k + (full - t_half) / self.pmf
    }
}

/// March the comb of `level.n * k` points with offset `u`, accumulating the sums `Level`
/// needs (`subs` zeroed, `level.n` long); for a curve, write `T(d)` of every distance below
/// `t_max` from the points before it. Returns the estimate of `T(t_max)`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn march_comb<D: Densities>(
    table: &ControlTable,
    dens: &D,
    level: &Level,
    k: u32,
    u: f64,
    subs: &mut [f64],
    est: &mut Estimate,
    mut curve: Option<(&[f32], &mut [f32])>,
    t_max: f32,
) -> f64 {
    let mask = level.n - 1;
    let (mut all, mut halves) = (0.0f64, [0.0f64; 2]);
    let mut q = 0;
    comb_ratios(
        table,
        dens,
        u,
        level.n as u32 * k,
        est,
        #[inline(always)]
        |i, t, r| {
            if let Some((distances, out)) = curve.as_mut() {
                while q < distances.len() && !counts_for(t, distances[q], t_max) {
                    out[q] = level.value(all, halves, subs) as f32;
                    q += 1;
                }
            }
            all += r;
            halves[(i & 1) as usize] += r;
            subs[i as usize & mask] += r;
        },
    );
    let value = level.value(all, halves, subs);
    if let Some((_, out)) = curve {
        out[q..].fill(value as f32);
    }
    value
}

/// Check a base sample count.
fn check_base(name: &'static str, k: u32) -> Result<u32, ParamError> {
    if (1..=MAX_BASE_LIMIT).contains(&k) {
        Ok(k)
    } else {
        Err(ParamError::OutOfRange {
            name,
            value: k as f64,
            range: "between 1 and 2^14",
        })
    }
}

impl Default for DebiasedRayMarching {
    /// Cycles' choices: `q = 0.1`, cut at level 4, `k = clamp(round(tau_c), 1, 1024)`.
    fn default() -> Self {
        DebiasedRayMarching {
            q: 0.1,
            max_level: 4,
            base_samples: None,
            max_base_samples: 1024,
            by_length: true,
        }
    }
}

impl Marching for DebiasedRayMarching {
    const LANES: bool = true;

    fn by_length(&self) -> bool {
        self.by_length
    }

    #[inline(always)]
    fn march<M: Medium + ?Sized, D: Densities, R: Rng + ?Sized>(
        &self,
        _medium: &M,
        dens: &D,
        _ray: &Ray,
        t_max: f32,
        table: &ControlTable,
        mut curve: Option<(&[f32], &mut [f32])>,
        rng: &mut R,
    ) -> Estimate {
        let tau_c = table.depth();
        if tau_c == 0.0 {
            return transparent(curve.map(|(_, o)| o));
        }
        let mut est = Estimate::empty();
        let k = self.base_samples(tau_c);
        let level = self.sample_level(rng);
        let sums = Level {
            n: 1 << level,
            h: table.extent() / ((k as u64) << level) as f64,
            pmf: self.level_probability(level),
        };
        let mut inline = [0.0f64; INLINE_SUBS];
        let mut heap = Vec::new();
        let subs: &mut [f64] = if sums.n <= INLINE_SUBS {
            &mut inline[..sums.n]
        } else {
            heap.resize(sums.n, 0.0);
            &mut heap
        };
        let value = march_comb(
            table,
            dens,
            &sums,
            k,
            uniform(rng) as f64,
            subs,
            &mut est,
            curve.as_mut().map(|(d, o)| (*d, &mut **o)),
            t_max,
        );
        finish(&mut est, value);
        est
    }
}

marching_estimator!(DebiasedRayMarching);
