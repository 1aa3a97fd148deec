//! The cost model that picks, for a grid as read, the majorant structure each estimator
//! family walks: the majorant grid's resolution, the factor `k` on its bounds (ratio-type
//! estimators' rate) and the coalescing of cells along the ray.
//!
//! # Where the choice lives, and why
//!
//! In the medium, keyed by the estimator's [`SegmentUse`]: the medium is the only place
//! that knows its samples (the model's inputs are reductions over them, computed once at
//! construction), and the estimator is the only place that knows how its variance and
//! cost depend on the bound. The estimator declares its use; the medium answers with the
//! structure the model chose for that use ([`Medium::majorants_for`](crate::Medium)). No
//! per-ray work is added, the choice is a function of the samples alone (deterministic),
//! and wrappers that set the segments explicitly ([`Loosened`](crate::Loosened),
//! [`Split`](crate::Split), [`VoxelGrid::with_majorant_resolution`]) bypass it.
//!
//! # The model
//!
//! Time per estimate, in units of one density lookup:
//! `cost = C_E + lookups + C_S segments`, with [`COST_ESTIMATE`] (`C_E`) and [`COST_SEGMENT`]
//! (`C_S`) measured once (`taskset -c 1 cargo run --release --example throughput -- --walk`
//! fits `ns = a + b lookups + c segments` on the lanes; `C_E = a / b`, `C_S = c / b`).
//! The ray is the box's mean chord, `L = 4 V / S` (Cauchy), crossing
//! `n = 1 + sum_axis m_axis L / (2 E_axis)` majorant cells of a grid of `m` cells per axis
//! over extents `E` (isotropic directions, `E|d_axis| = 1/2`). Densities along it are the
//! volume averages over the samples, each sample `v` in majorant cell `c` of maximum `M_c`
//! and minimum `m_c`:
//!
//! - delta tracking ([`SegmentUse::Bound`]): variance `T (1 - T)` whatever the bound, so
//!   the model minimises cost: lookups `mean(M) L (1 - e^-tau) / tau` and segments
//!   `n (1 - e^-tau) / tau` (the walk stops at the first real collision; `tau = mean(v) L`);
//! - ratio tracking ([`SegmentUse::Rate`]) at rate `k M_c`: `Var / T^2 = e^x - 1` with
//!   `x = mean(v^2 / M) L / k` (the closed form `E[X^2] = exp(-integral (2 mu - mu^2 / rate))`),
//!   lookups `k mean(M) L`, all `n` segments;
//! - residual ratio tracking ([`SegmentUse::Residual`]) at rate `k (M_c - m_c)` around the
//!   control `m_c`: `x = mean((v - m)^2 / (M - m)) L / k`, lookups `k mean(M - m) L`;
//! - next-flight delta and ratio tracking ([`SegmentUse::NextFlightBound`],
//!   [`SegmentUse::NextFlightRate`]), whose variance grows as the bound loosens (0 under a
//!   homogeneous medium's own density): the homogeneous closed forms of `E[X^2]`
//!   (estimators.md) at the mean density `mu = mean(v)` under the rate `mu / q`, with
//!   `q = mean(v / M_c) / k` the bound's mean tightness, over `L`; cost delta tracking's
//!   walk plus every segment (the tail to the end) for the delta form, ratio tracking's
//!   for the ratio form;
//! - ray marching ([`SegmentUse::Control`]), whose control depth `tau_c` sizes the comb
//!   (about `tau_c` points): no closed form in these moments gives a comb's variance,
//!   which depends on how the density varies at the comb's spacing, so the model measures
//!   it with a deterministic pilot ([`choose_control`]): debiased ray marching's base
//!   estimate `exp(-tau_hat_M)`, `M = round(tau_c)`, at 8 fixed comb offsets along 8 fixed
//!   rays, cost `C_E + 1.1246 M + C_S segments`;
//! - the power series ([`SegmentUse::PowerSeries`]), whose samples
//!   `X = tau_c (1 - mu / mubar)` (drawn in proportion to `mubar`) have moments
//!   `m1 = tau_c - tau` and `m2 = tau_c integral (mubar - mu)^2 / mubar` per ray: the
//!   p-series CMF's roulette ignores the samples, so its second moment is exact in
//!   `(tau_c, m1, m2)`, `E[V^2] = e^-2tau_c sum_l P(N >= l) (w_l^2 m2^l + 2 w_l A_l)` with
//!   `w_l = 1 / (l! P(N >= l))`, `A_l = sum_{k<l} w_k m2^k m1^(l-k)`, and its lookups are
//!   `E[N] = sum_{l>=1} P(N >= l)` ([`cmf_moments`]). A deterministic pilot
//!   ([`choose_series`]) integrates `tau`, `tau_c` and `integral mu^2 / mubar` along the
//!   same 8 fixed rays over each candidate's cells (the midpoint rule at half the voxel
//!   spacing) and takes `Var = E[V^2] - T^2` at every `k`, cost
//!   `C_E + E[N] + C_P segments` ([`COST_SERIES_SEGMENT`], `C_P = 0.7`: the power series
//!   walk the segments once into a table). The cumulative estimator, whose roulette
//!   depends on the samples, is given the same structure.
//!
//! For delta tracking the cheapest resolution wins. For the others the model weighs
//! efficiency `1 / (Var cost)` (for the ratio types it rises with `k` towards a limit,
//! `1 / (T^2 x k mean(M) L)`, that no factor passes, as `Var` falls as `1 / k` and lookups
//! rise as `k`; for the next-flight trackers it falls with `k`): it takes, over resolutions
//! `{1, 2, 4, 8, 16, 32}` and `k` in `{1, 2, 4, 8, 16}` (the space of the efficiency
//! study's sweep by hand), the cheapest estimate whose efficiency is within
//! [`EFFICIENCY_SHARE`] of the best pair's. Ties go to the coarser grid and the smaller `k`.
//! Delta tracking, ratio tracking and the control coalesce cells at `merge = C_S`: along
//! the ray a cell joins the segment before it when the rate's optical depth it adds is at
//! most `C_S` per boundary removed (for the control, the comb points it adds). Residual
//! ratio tracking, the next-flight trackers and the power series do not coalesce
//! (`merge = 0`): a merge loosens their residual, bound or control, which raises their
//! variance, and the model's segment count assumes the cells as they are.
//!
//! The choice is per grid: where one ray and the grid's other rays want different
//! structures, the pilot's rays decide. On the study's spiky grid the power series get a
//! global control at `k = 2` (what a wavefront of rays across the grid wants), while the
//! study ray, along x next to a spike, is served best by 32^3 cells at `k = 16`.

//!
//! # Measured
//!
//! `taskset -c 1 cargo run --release --example throughput -- --walk` (one thread, its CPU
//! time, the lanes), efficiency `1 / (Var x seconds)` of the trackers' defaults on grids as
//! read, against the grid's own 16^3 majorant grid (what every estimator walked before
//! this model) and against the best explicit setting of the same run (resolutions 1, 4,
//! 16, 32 x `Loosened` k 1, 4):
//!
//! | grid, rays | ratio tracking | delta tracking |
//! | --- | --- | --- |
//! | the study's spiky 32^3 (`study::spiky_grid`), the study ray | 5.2x (0.94x the best) | 2.0x (1.15x) |
//! | spiky, wavefront of 4096 rays | 85x (1.00x) | 3.0x (1.22x) |
//! | blob 40 x 24 x 16, one ray | 4.9x (1.25x) | 1.04x (0.80x) |
//! | blob, wavefront | 39x (1.44x) | 2.5x (1.00x) |
//!
//! The choice is per grid, not per ray: on the blob's one ray a 4^3 bound beats the global
//! bound the model picks for the grid's mean chord.

use super::dda::VoxelMajorants;
use super::{MajorantGrid, VoxelGrid};
use crate::{Aabb, Medium, Ray, SegmentUse};
use glam::Vec3;

/// The fixed cost of one estimate, in lookups (lanes: set-up, refill, finish).
///
/// Measured before this model existed, on one core (`taskset -c 1 cargo run --release
/// --example throughput -- --walk`, commit 14a8bfa, thread CPU time, a spiky
/// 32^3 grid): the fit `ns = a + b lookups + c segments` over ratio tracking at majorant
/// resolutions 1 to 32 and k = 1, 4 gave, on the lanes, `a = 101 ns`, `b = 24.5 ns`,
/// `c = 34.6 ns` along one ray (`estimate_stats`) and `a = 173 ns`, `b = 25.5 ns`,
/// `c = 49.5 ns` on a wavefront of 4096 rays (`estimate_batch`, each ray its own walk);
/// on the scalar path `a = 144 / 241 ns`, `b = 38 ns`, `c = 28 / 29 ns`. The wavefront's
/// lanes, the common case, give `C_E = 173 / 25.5 = 6.8` and `C_S = 49.5 / 25.5 = 1.9`.
pub(super) const COST_ESTIMATE: f64 = 6.8;

/// The cost of one majorant segment crossed, in lookups (lanes: the slow path to the next
/// segment and back, the DDA step), measured with [`COST_ESTIMATE`].
pub(super) const COST_SEGMENT: f64 = 1.9;

/// The cost of one majorant segment to the power series, in their lookups: the segments
/// are walked once into the control table, each lookup then a search in it, so a segment
/// costs less than on the trackers' lanes ([`COST_SEGMENT`]).
///
/// From the efficiency sweep's rows of commit 6309c45 (`taskset -c 1 cargo run --release
/// --example efficiency -- --sweep`, one thread's CPU time): fitting
/// `ns = a_r + b lookups` over `k` per majorant resolution `r`, the p-series CMF on the
/// spiky grid's single ray (along x, so `r` segments) gave `b = 30` to `46 ns` and `a_r`
/// rising from 173 ns at `r = 1` to 975 ns at 32 (26 ns a segment), on the cloud's single
/// ray (about 45 cells at 32^3) from 442 to 1361 ns (20 ns a segment): 0.55 to 0.75 of a
/// lookup at about 35 ns.
pub(super) const COST_SERIES_SEGMENT: f64 = 0.7;

/// The share of the best modelled efficiency the chosen ratio-type structure keeps.
pub(super) const EFFICIENCY_SHARE: f64 = 0.9;

/// The samples per axis the model's averages read at most ([`Moments::of`]).
const MOMENT_SAMPLES: usize = 128;

/// The majorant resolutions per axis the model considers (clamped to the voxel resolution).
pub(super) const RESOLUTIONS: [usize; 6] = [1, 2, 4, 8, 16, 32];

/// The factors on the ratio-type rates the model considers.
const FACTORS: [f32; 5] = [1.0, 2.0, 4.0, 8.0, 16.0];

/// The structure chosen for one use: which candidate grid, the factor on its bounds and the
/// coalescing tolerance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MajorantChoice {
    /// The majorant grid's resolution.
    pub resolution: [usize; 3],
    /// The factor on the bounds (the rate of ratio-type estimators, the control of the
    /// power series and ray marching; 1 for delta tracking).
    pub k: f32,
    /// The rate's optical depth a merge of two cells may add per boundary it removes.
    pub merge: f32,
}

/// What the model needs of one candidate grid: volume averages over the samples.
#[derive(Clone, Copy, Debug)]
pub(super) struct Moments {
    /// `mean(M_c)`.
    pub max: f64,
    /// `mean(v^2 / M_c)` (0 where `M_c = 0`).
    pub ratio: f64,
    /// `mean(M_c - m_c)`.
    pub residual: f64,
    /// `mean((v - m_c)^2 / (M_c - m_c))` (0 where `M_c = m_c`).
    pub residual_ratio: f64,
    /// `mean(v / M_c)` (1 where `M_c = 0`: no collision is sampled there).
    pub tightness: f64,
}

impl Moments {
    /// The averages over the samples `data` (resolution `voxel_res`) of `grid`: over every
    /// sample up to [`MOMENT_SAMPLES`] per axis, above that over every `n / MOMENT_SAMPLES`-th
    /// sample along the axis (rounded up), so that the model costs at most about
    /// `MOMENT_SAMPLES^3` steps per candidate whatever the grid's size.
    pub(super) fn of(voxel_res: [usize; 3], data: &[f32], grid: &MajorantGrid) -> Moments {
        let [nx, ny, nz] = voxel_res;
        let step = voxel_res.map(|n| n.div_ceil(MOMENT_SAMPLES));
        let cells = |n: usize, m: usize| -> Vec<usize> {
            (0..n)
                .map(|i| ((2 * i + 1) * m / (2 * n)).min(m - 1))
                .collect()
        };
        let (cx, cy, cz) = (
            cells(nx, grid.res[0]),
            cells(ny, grid.res[1]),
            cells(nz, grid.res[2]),
        );
        let (mut max, mut ratio, mut residual, mut residual_ratio) = (0.0, 0.0, 0.0, 0.0);
        let mut tightness = 0.0;
        let mut n = 0usize;
        for k in (0..nz).step_by(step[2]) {
            for j in (0..ny).step_by(step[1]) {
                let row = (cz[k] * grid.res[1] + cy[j]) * grid.res[0];
                for i in (0..nx).step_by(step[0]) {
                    let c = row + cx[i];
                    let v = data[(k * ny + j) * nx + i] as f64;
                    n += 1;
                    let (hi, lo) = (grid.max[c] as f64, grid.min[c] as f64);
                    max += hi;
                    residual += hi - lo;
                    if hi > 0.0 {
                        ratio += v * v / hi;
                        tightness += v / hi;
                    } else {
                        tightness += 1.0;
                    }
                    if hi > lo {
                        residual_ratio += (v - lo) * (v - lo) / (hi - lo);
                    }
                }
            }
        }
        let n = n.max(1) as f64;
        Moments {
            max: max / n,
            ratio: ratio / n,
            residual: residual / n,
            residual_ratio: residual_ratio / n,
            tightness: tightness / n,
        }
    }
}

/// The box's mean chord and the cells the mean chord crosses at each candidate.
pub(super) struct Geometry {
    /// `4 V / S`.
    pub chord: f64,
    /// The extents.
    pub extent: [f64; 3],
}

impl Geometry {
    /// The majorant cells a chord crosses in a grid of resolution `res`.
    fn segments(&self, res: [usize; 3]) -> f64 {
        1.0 + (0..3)
            .map(|a| res[a] as f64 * self.chord / (2.0 * self.extent[a]))
            .sum::<f64>()
    }
}

/// The modelled cost of an estimate (in lookups) and its variance relative to `T^2` for
/// the ratio types and the next-flight trackers (or `1` for delta tracking, whose variance
/// does not depend on the bound).
fn modelled(
    use_: SegmentUse,
    g: &Geometry,
    mean: f64,
    m: &Moments,
    res: [usize; 3],
    k: f32,
) -> (f64, f64) {
    let l = g.chord;
    let segments = g.segments(res);
    let k = k as f64;
    match use_ {
        SegmentUse::Bound => {
            let tau = mean * l;
            let walked = if tau > 1e-9 {
                -(-tau).exp_m1() / tau
            } else {
                1.0
            };
            let lookups = m.max * l * walked;
            (
                COST_ESTIMATE + lookups + COST_SEGMENT * segments * walked,
                1.0,
            )
        }
        SegmentUse::NextFlightBound | SegmentUse::NextFlightRate => {
            // The homogeneous closed forms at the grid's mean density `mu` under the rate
            // `mu / q`, `q = mean(v / M_c) / k` the mean tightness of the bound: the loss of
            // a loose bound (variance 0 at `q = 1`, up to `(1 - e^-2 mubar L) / 2` in vacuum)
            // is what these trackers pay, and the averaged ratio is what the grid's cells
            // buy back.
            let q = (m.tightness / k).clamp(1e-9, 1.0);
            let mu = mean;
            let mubar = if mu > 0.0 { mu / q } else { m.max * k };
            let second = if !(mubar > 0.0) {
                (-2.0 * mu * l).exp()
            } else if use_ == SegmentUse::NextFlightBound {
                next_flight_delta_m2(mu, mubar, l)
            } else {
                next_flight_ratio_m2(mu, mubar, l)
            };
            let t2 = (-2.0 * mu * l).exp();
            let var = (second / t2 - 1.0).max(0.0);
            let cost = if use_ == SegmentUse::NextFlightBound {
                // Delta tracking's walk, then the tail's segments to the end.
                let tau = mu * l;
                let walked = if tau > 1e-9 {
                    -(-tau).exp_m1() / tau
                } else {
                    1.0
                };
                COST_ESTIMATE + m.max * k * l * walked + COST_SEGMENT * segments
            } else {
                COST_ESTIMATE + k * m.max * l + COST_SEGMENT * segments
            };
            (cost, var)
        }
        SegmentUse::Residual => {
            let x = m.residual_ratio * l / k;
            (
                COST_ESTIMATE + k * m.residual * l + COST_SEGMENT * segments,
                x.exp_m1(),
            )
        }
        _ => {
            let x = m.ratio * l / k;
            (
                COST_ESTIMATE + k * m.max * l + COST_SEGMENT * segments,
                x.exp_m1(),
            )
        }
    }
}

/// `E[X^2]` of next-flight delta tracking in a homogeneous medium of density `mu` under the
/// majorant `mubar >= mu` over a length `l` (estimators.md):
/// `2 [(1 - mu/mubar) e^-mu l + (mu/mubar) e^-(mubar + mu) l]
/// - [(mubar - mu) e^-mu l + mubar e^-2 mubar l] / (2 mubar - mu)`.
fn next_flight_delta_m2(mu: f64, mubar: f64, l: f64) -> f64 {
    let q = mu / mubar;
    2.0 * ((1.0 - q) * (-mu * l).exp() + q * (-(mubar + mu) * l).exp())
        - ((mubar - mu) * (-mu * l).exp() + mubar * (-2.0 * mubar * l).exp()) / (2.0 * mubar - mu)
}

/// `E[X^2]` of next-flight ratio tracking in a homogeneous medium (estimators.md): with
/// `kappa = 2 mu - mu^2 / mubar`, `A = mubar + mu`, `B = 2 mubar`, `r = 1 - mu / mubar`,
/// `mubar r^2 e^-kappa l [2 / (A - kappa) - 1 / (B - kappa)] + 2 mu e^-A l / (A - kappa)
/// - mubar e^-B l / (B - kappa)`.
fn next_flight_ratio_m2(mu: f64, mubar: f64, l: f64) -> f64 {
    let kappa = 2.0 * mu - mu * mu / mubar;
    let (a, b, r) = (mubar + mu, 2.0 * mubar, 1.0 - mu / mubar);
    mubar * r * r * (-kappa * l).exp() * (2.0 / (a - kappa) - 1.0 / (b - kappa))
        + 2.0 * mu * (-a * l).exp() / (a - kappa)
        - mubar * (-b * l).exp() / (b - kappa)
}

/// The choice for `use_` among the candidates `(resolution, moments)`, in increasing
/// resolution; returns the index of the candidate and the choice.
pub(super) fn choose(
    use_: SegmentUse,
    g: &Geometry,
    mean: f64,
    candidates: &[([usize; 3], Moments)],
) -> (usize, MajorantChoice) {
    // A merge loosens the bound (the merged maximum) and, for the residual, the control
    // (the merged minimum): it saves segments at a cost in lookups that the merge rule
    // counts, and for delta and ratio tracking that is all it costs. Residual ratio
    // tracking's variance grows with the residual, the next-flight trackers' with the
    // bound's looseness, which the rule does not see: they walk their cells as they are
    // (the efficiency sweep: residual ratio tracking on the spiky grid's 16^3 cells at
    // k = 16 lost 0.33 to 0.44 of its efficiency to the merge, next-flight ratio tracking
    // on the cloud's 32^3 cells 0.40).
    let merge = match use_ {
        SegmentUse::Residual | SegmentUse::NextFlightBound | SegmentUse::NextFlightRate => 0.0,
        _ => COST_SEGMENT as f32,
    };
    let pick = |i: usize, k: f32| {
        (
            i,
            MajorantChoice {
                resolution: candidates[i].0,
                k,
                merge,
            },
        )
    };
    if use_ == SegmentUse::Bound {
        let mut best = (f64::INFINITY, 0);
        for (i, (res, m)) in candidates.iter().enumerate() {
            let (cost, _) = modelled(use_, g, mean, m, *res, 1.0);
            if cost < best.0 {
                best = (cost, i);
            }
        }
        return pick(best.1, 1.0);
    }
    // Efficiency rises with `k` towards a limit no factor reaches, so the best pair is at
    // or near the largest factor; the cheapest pair within `EFFICIENCY_SHARE` of it is
    // chosen. A zero variance (vacuum, or a constant grid under its residual) is the best
    // there is, at the cheapest pair.
    let efficiency = |cost: f64, var: f64| {
        if var > 0.0 {
            1.0 / (var * cost)
        } else {
            f64::INFINITY
        }
    };
    let limit = candidates
        .iter()
        .flat_map(|(res, m)| {
            FACTORS.iter().map(move |&k| {
                let (cost, var) = modelled(use_, g, mean, m, *res, k);
                efficiency(cost, var)
            })
        })
        .fold(0.0f64, f64::max);
    let mut chosen: Option<(f64, usize, f32)> = None;
    let mut best = (0.0f64, 0, 1.0f32);
    for (i, (res, m)) in candidates.iter().enumerate() {
        for &k in &FACTORS {
            let (cost, var) = modelled(use_, g, mean, m, *res, k);
            let e = efficiency(cost, var);
            if e > best.0 {
                best = (e, i, k);
            }
            let good = if limit.is_infinite() {
                e.is_infinite()
            } else {
                e >= EFFICIENCY_SHARE * limit
            };
            if good && chosen.is_none_or(|(c, _, _)| cost < c) {
                chosen = Some((cost, i, k));
            }
        }
    }
    let (i, k) = chosen.map_or((best.1, best.2), |(_, i, k)| (i, k));
    pick(i, k)
}

/// The pilot rays of the control's model ([`choose_control`]).
const PILOT_RAYS: usize = 8;

/// The comb offsets the control's model evaluates per pilot ray and candidate.
const PILOT_PHASES: usize = 8;

/// The largest comb the control's model considers: debiased ray marching's cap on its base
/// samples.
const MAX_COMB: f64 = 1024.0;

/// Lookups per base comb point of debiased ray marching, `sum_j P(J = j) 2^j` for Cycles'
/// levels (`0.9 * 0.1^j`, cut at 4): unbiased ray marching's `N_CMF(tau_c)` is within a few
/// points of the same for the control depths that matter.
const LOOKUPS_PER_POINT: f64 = 1.1246;

/// The pilot rays: [`PILOT_RAYS`] fixed directions off the axes, each through a fixed point
/// of the box's central 60 % (a golden-ratio sequence per axis), over a box diagonal on
/// either side. The same for every grid of the same box.
fn pilot_rays(bounds: Aabb) -> Vec<(Ray, f32)> {
    const DIRS: [[f32; 3]; PILOT_RAYS] = [
        [1.0, 0.31, 0.17],
        [0.23, 0.14, 1.0],
        [-0.4, 1.0, 0.29],
        [0.7, -0.6, 0.38],
        [0.35, 0.8, -0.49],
        [-0.9, -0.2, 0.4],
        [0.15, -0.45, -0.88],
        [0.6, 0.55, 0.58],
    ];
    let (lo, hi) = (bounds.min(), bounds.max());
    let (centre, extent) = (0.5 * (lo + hi), hi - lo);
    let diag = extent.length();
    let frac = |x: f32| x - x.floor();
    DIRS.iter()
        .enumerate()
        .filter_map(|(r, d)| {
            let r = r as f32;
            let offset = Vec3::new(
                frac(0.618_034 * r + 0.1) - 0.5,
                frac(0.381_966 * r + 0.3) - 0.5,
                frac(0.754_878 * r + 0.5) - 0.5,
            );
            let dir = Vec3::from(*d).normalize();
            let through = centre + 0.6 * offset * extent;
            Ray::new(through - diag * dir, dir)
                .ok()
                .map(|ray| (ray, 2.0 * diag))
        })
        .collect()
}

/// The modelled cost (in lookups) and variance of a ray-marching estimate along `ray` over
/// the control structure `majorants` of `grid` at factor `k`, coalesced at `merge`: the
/// comb of `M = clamp(round(tau_c), 1, 1024)` points uniform in the covered length
/// (debiased ray marching's base comb), its variance that of `exp(-tau_hat)` over
/// [`PILOT_PHASES`] evenly spread offsets (midpoints of `[0, 1)`), at least the `f32` floor
/// `(T 2^-23)^2`; the cost `C_E + 1.1246 M + C_S segments`.
fn pilot(
    grid: &VoxelGrid,
    majorants: &MajorantGrid,
    ray: &Ray,
    t_max: f32,
    k: f32,
    merge: f32,
) -> (f64, f64) {
    // `(t_min, t_max, covered length before it)` of the positive-majorant segments.
    let mut pieces: Vec<(f32, f32, f64)> = Vec::new();
    let (mut segments, mut covered, mut tau_c) = (0usize, 0.0f64, 0.0f64);
    for s in VoxelMajorants::with(grid, majorants, ray, t_max, k, merge, false) {
        segments += 1;
        let len = s.t_max as f64 - s.t_min as f64;
        if s.majorant > 0.0 && len > 0.0 {
            pieces.push((s.t_min, s.t_max, covered));
            covered += len;
            tau_c += s.majorant as f64 * len;
        }
    }
    let fixed = COST_ESTIMATE + COST_SEGMENT * segments as f64;
    if pieces.is_empty() {
        return (fixed, 0.0);
    }
    let m = tau_c.round().clamp(1.0, MAX_COMB);
    let h = covered / m;
    let mut values = [0.0f64; PILOT_PHASES];
    for (p, value) in values.iter_mut().enumerate() {
        let u = (p as f64 + 0.5) / PILOT_PHASES as f64;
        let (mut piece, mut sum) = (0usize, 0.0f64);
        for j in 0..m as usize {
            let l = (u + j as f64) * h;
            while piece + 1 < pieces.len() && pieces[piece + 1].2 <= l {
                piece += 1;
            }
            let (t0, t1, start) = pieces[piece];
            let t = ((t0 as f64 + (l - start)) as f32).clamp(t0, t1);
            sum += grid.density(ray.at(t)) as f64;
        }
        *value = (-h * sum).exp();
    }
    let n = PILOT_PHASES as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    let floor = (mean * f32::EPSILON as f64).powi(2);
    (fixed + LOOKUPS_PER_POINT * m, var.max(floor))
}

/// The control structure ([`SegmentUse::Control`]) among `grids` (in increasing
/// resolution): the index of the grid and the choice.
///
/// The power series and ray marching use the segments' optical depth `tau_c` as a control:
/// it sizes ray marching's comb (`M` about `tau_c` points) and the power series' number of
/// terms, and a looser or coarser one buys more points for the same density. Their
/// variance depends on how the density varies along the ray at the comb's spacing, which
/// no closed form in the grid's moments gives, so the model measures it: along
/// [`PILOT_RAYS`] fixed rays it evaluates debiased ray marching's base estimate
/// `exp(-tau_hat_M)` at [`PILOT_PHASES`] fixed comb offsets for every resolution and `k` in
/// the space of the other uses ([`pilot`]), and takes the cheapest pair whose efficiency
/// `1 / (mean variance x mean cost)` is within [`EFFICIENCY_SHARE`] of the best pair's (ties
/// to the coarser grid and the smaller `k`). Deterministic: fixed rays, fixed offsets, the
/// grid's own lookups. It costs at most `8 x 8 x 1024` lookups per candidate, nothing per
/// ray afterwards.
pub(super) fn choose_control(grid: &VoxelGrid, grids: &[MajorantGrid]) -> (usize, MajorantChoice) {
    let merge = COST_SEGMENT as f32;
    let rays = pilot_rays(grid.bounds);
    let n = rays.len().max(1) as f64;
    let mut evals: Vec<(f64, f64, usize, f32)> = Vec::new();
    for (i, g) in grids.iter().enumerate() {
        for &k in &FACTORS {
            let (mut cost, mut var) = (0.0, 0.0);
            for (ray, t_max) in &rays {
                let (c, v) = pilot(grid, g, ray, *t_max, k, merge);
                cost += c;
                var += v;
            }
            evals.push((cost / n, var / n, i, k));
        }
    }
    let (i, k) = cheapest_within_share(&evals);
    (
        i,
        MajorantChoice {
            resolution: grids[i].res,
            k,
            merge,
        },
    )
}

/// The power series' pilot along one ray and one candidate grid at `k = 1`, uncoalesced:
/// `(tau_c, tau, integral mu^2 / mubar, segments)` over the positive-majorant segments, the
/// integrals by the midpoint rule at a spacing of at most `h` (at least one point a
/// segment). Every point lies under its segment's bound, so `tau <= tau_c` exactly as
/// summed here, whatever the rounding of the rule.
fn series_pilot(
    grid: &VoxelGrid,
    majorants: &MajorantGrid,
    ray: &Ray,
    t_max: f32,
    h: f64,
) -> (f64, f64, f64, usize) {
    let (mut tau_c, mut tau, mut ratio, mut segments) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for s in VoxelMajorants::with(grid, majorants, ray, t_max, 1.0, 0.0, false) {
        segments += 1;
        let len = s.t_max as f64 - s.t_min as f64;
        if !(s.majorant > 0.0 && len > 0.0) {
            continue;
        }
        let bound = s.majorant as f64;
        let n = (len / h).ceil().clamp(1.0, 1e6) as usize;
        let step = len / n as f64;
        for j in 0..n {
            let t = (s.t_min as f64 + (j as f64 + 0.5) * step) as f32;
            let mu = (grid.density(ray.at(t.clamp(s.t_min, s.t_max))) as f64).min(bound);
            tau += mu * step;
            ratio += mu * mu / bound * step;
        }
        tau_c += bound * len;
    }
    (tau_c, tau.min(tau_c), ratio, segments)
}

/// The largest control depth along a pilot ray at which the power series' model sums the
/// CMF's moments ([`cmf_moments`], about `tau_c` steps); a candidate deeper than that on any
/// pilot ray (as many lookups an estimate) is taken as of efficiency 0, and if every
/// candidate is, the cheapest wins.
const MAX_SERIES_DEPTH: f64 = 8192.0;

/// `E[V^2]` and `E[N]` of the p-series CMF ([`PowerSeriesCmf`](crate::PowerSeriesCmf)'s
/// [`Default`]) at control depth `tau_c` with sample moments `m1 = E[X] = tau_c - tau` and
/// `m2 = E[X^2]`: its roulette ignores the samples, so (its docs)
/// `E[V^2] = e^-2tau_c sum_l P(N >= l) (w_l^2 m2^l + 2 w_l A_l)`, `w_l = 1 / (l! P(N >= l))`,
/// `A_l = sum_{k<l} w_k m2^k m1^(l-k)` (the double sum over `k, l <= N` by the larger
/// index), `E[N] = sum_{l>=1} P(N >= l)`; all in logarithms (every term is positive under a
/// bounding control), stopped where the terms fall below `2^-60` of the sum.
fn cmf_moments(tau_c: f64, m1: f64, m2: f64) -> (f64, f64) {
    let cmf = crate::PowerSeriesCmf::default();
    let sure = cmf.deterministic_order(tau_c) as f64;
    let (ln_m1, ln_m2) = (m1.max(0.0).ln(), m2.max(0.0).ln());
    let lse = |a: f64, b: f64| {
        let hi = a.max(b);
        if hi == f64::NEG_INFINITY {
            hi
        } else {
            hi + ((a - hi).exp() + (b - hi).exp()).ln()
        }
    };
    // l = 0: w_0 = 1, P = 1, A_0 = 0.
    let (mut ln_sum, mut ln_a, mut ln_p, mut ln_fact) = (0.0f64, f64::NEG_INFINITY, 0.0f64, 0.0);
    let mut ln_w_prev_m2 = 0.0f64; // ln(w_{l-1} m2^(l-1))
    let mut orders = 0.0f64;
    let mut l = 0.0f64;
    while l < 1e6 {
        l += 1.0;
        ln_fact += l.ln();
        if l > sure {
            ln_p += (tau_c / l).min(1.0).ln();
        }
        orders += ln_p.exp();
        let ln_w = -ln_fact - ln_p;
        ln_a = ln_m1 + lse(ln_a, ln_w_prev_m2);
        let term = ln_p + lse(2.0 * ln_w + l * ln_m2, std::f64::consts::LN_2 + ln_w + ln_a);
        ln_sum = lse(ln_sum, term);
        ln_w_prev_m2 = ln_w + l * ln_m2;
        if l > sure.max(tau_c) && (term < ln_sum - 41.6 || term == f64::NEG_INFINITY) {
            break;
        }
    }
    ((ln_sum - 2.0 * tau_c).exp(), orders)
}

/// The power series' structure ([`SegmentUse::PowerSeries`]) among `grids` (in increasing
/// resolution): the index of the grid and the choice.
///
/// Any control is unbiased; the variance depends on the control depth `tau_c` (the sure
/// terms and the roulette) and on how the density varies about the control, through the
/// samples' moments `m1 = E[X] = tau_c - tau` and `m2 = E[X^2] = tau_c integral
/// (mubar - mu)^2 / mubar` (`X = tau_c (1 - mu / mubar)` at a point drawn in proportion to
/// `mubar`). Along the [`PILOT_RAYS`] of the control's model the pilot integrates `tau`,
/// `tau_c` and `integral mu^2 / mubar` over each candidate grid's cells (the midpoint rule
/// at half the voxel spacing, [`series_pilot`]: the integrals at `k` follow from those at 1,
/// `tau_c k`, `integral mu^2 / mubar / k`), and takes the p-series CMF's exact second moment
/// and expected order at each `k` ([`cmf_moments`]), cost `C_E + E[N] + C_P segments`
/// ([`COST_SERIES_SEGMENT`]). The
/// cumulative estimator's roulette depends on the samples, so it has no such closed form;
/// it is given the same structure (in the efficiency sweep the two power series ranked the
/// structures alike). The cheapest pair within [`EFFICIENCY_SHARE`] of the best
/// `1 / (mean variance x mean cost)` wins (ties to the coarser grid and the smaller `k`).
/// The cells are walked as they are (`merge = 0`): a merge loosens the control, and the
/// variance depends on it. Deterministic; it costs about two lookups per voxel a pilot
/// ray crosses, per candidate grid, and at most about [`MAX_SERIES_DEPTH`] steps of the sum
/// per ray, candidate and `k`.
pub(super) fn choose_series(grid: &VoxelGrid, grids: &[MajorantGrid]) -> (usize, MajorantChoice) {
    let rays = pilot_rays(grid.bounds);
    let n = rays.len().max(1) as f64;
    let extent = grid.bounds.max() - grid.bounds.min();
    let voxel = (0..3)
        .map(|a| extent[a] as f64 / grid.res[a] as f64)
        .fold(f64::INFINITY, f64::min);
    let h = 0.5 * voxel;
    let mut evals: Vec<(f64, f64, usize, f32)> = Vec::new();
    for (i, g) in grids.iter().enumerate() {
        let pilots: Vec<_> = rays
            .iter()
            .map(|(ray, t_max)| series_pilot(grid, g, ray, *t_max, h))
            .collect();
        for &k in &FACTORS {
            let (mut cost, mut var) = (0.0, 0.0);
            for &(tau_c1, tau, ratio, segments) in &pilots {
                let kf = k as f64;
                let tau_c = kf * tau_c1;
                cost += COST_ESTIMATE + COST_SERIES_SEGMENT * segments as f64;
                if tau_c > MAX_SERIES_DEPTH {
                    // At least that many lookups an estimate: not worth the sum.
                    cost += tau_c;
                    var = f64::INFINITY;
                } else if tau_c > 0.0 {
                    let m1 = (tau_c - tau).max(0.0);
                    let m2 = tau_c * (tau_c - 2.0 * tau + ratio / kf).max(0.0);
                    let (second, orders) = cmf_moments(tau_c, m1, m2);
                    let t = (-tau).exp();
                    let floor = (t * f32::EPSILON as f64).powi(2);
                    cost += orders;
                    var += (second - t * t).max(floor);
                }
            }
            evals.push((cost / n, var / n, i, k));
        }
    }
    let (i, k) = cheapest_within_share(&evals);
    (
        i,
        MajorantChoice {
            resolution: grids[i].res,
            k,
            merge: 0.0,
        },
    )
}

/// Among `(mean cost, mean variance, grid, k)`, the cheapest whose efficiency
/// `1 / (variance x cost)` is within [`EFFICIENCY_SHARE`] of the best (a zero variance is
/// the best there is); `(0, 1)` for none.
fn cheapest_within_share(evals: &[(f64, f64, usize, f32)]) -> (usize, f32) {
    let efficiency = |cost: f64, var: f64| {
        if var > 0.0 {
            1.0 / (var * cost)
        } else {
            f64::INFINITY
        }
    };
    let best = evals
        .iter()
        .map(|&(c, v, _, _)| efficiency(c, v))
        .fold(0.0f64, f64::max);
    let mut chosen: Option<(f64, usize, f32)> = None;
    for &(cost, var, i, k) in evals {
        let e = efficiency(cost, var);
        let good = if best.is_infinite() {
            e.is_infinite()
        } else {
            e >= EFFICIENCY_SHARE * best
        };
        if good && chosen.is_none_or(|(c, _, _)| cost < c) {
            chosen = Some((cost, i, k));
        }
    }
    chosen.map_or((0, 1.0), |(_, i, k)| (i, k))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The logarithmic recursion of [`cmf_moments`] against the double sum of the CMF's
    /// docs, `E[V^2] = e^-2tau_c sum_n P(N = n) sum_{k,l<=n} w_k w_l m2^min(k,l) m1^|k-l|`,
    /// summed directly with the estimator's own `P(N >= k)`, and `E[N]` against
    /// `sum_{l>=1} P(N >= l)`; and under the medium's own density (`m1 = m2 = 0`) exactly
    /// `e^-2tau_c`.
    #[test]
    fn the_cmf_moments_match_the_double_sum() {
        let cmf = crate::PowerSeriesCmf::default();
        for &(tau_c, m1, m2) in &[(4.0f64, 1.5f64, 3.0f64), (0.7, 0.2, 0.1), (12.0, 9.0, 90.0)] {
            let p = |k: u64| cmf.order_survival(tau_c, k);
            let w = |k: u64| 1.0 / ((1..=k).map(|i| i as f64).product::<f64>() * p(k));
            let top = 120u64;
            let mut second = 0.0;
            for n in 0..top {
                let pn = p(n) - p(n + 1);
                let mut inner = 0.0;
                for k in 0..=n {
                    for l in 0..=n {
                        let (lo, d) = (k.min(l), k.abs_diff(l));
                        inner += w(k) * w(l) * m2.powi(lo as i32) * m1.powi(d as i32);
                    }
                }
                second += pn * inner;
            }
            second *= (-2.0 * tau_c).exp();
            let orders: f64 = (1..top).map(p).sum();
            let (got, got_orders) = cmf_moments(tau_c, m1, m2);
            assert!(
                (got / second - 1.0).abs() < 1e-9,
                "{tau_c}: {got} vs {second}"
            );
            assert!(
                (got_orders / orders - 1.0).abs() < 1e-9,
                "{got_orders} vs {orders}"
            );
        }
        let (exact, _) = cmf_moments(3.0, 0.0, 0.0);
        assert!((exact / (-6.0f64).exp() - 1.0).abs() < 1e-12);
    }

    /// A grid far too dense for the power series (`tau_c` beyond [`MAX_SERIES_DEPTH`] on every
    /// candidate) still gets a choice, the cheapest (the tightest grid, `k = 1`), without
    /// summing millions of terms.
    #[test]
    fn a_grid_too_dense_for_the_series_gets_the_cheapest_structure() {
        let grid =
            crate::VoxelGrid::from_fn([32, 32, 32], crate::Aabb::unit(), |p| 1e7 * (1.0 + p.x))
                .unwrap();
        let c = grid.majorant_choice(SegmentUse::PowerSeries);
        assert_eq!((c.k, c.merge), (1.0, 0.0), "{c:?}");
    }

    /// The reference's values (estimators.md): `mu = 1, L = 1, mubar = 2`.
    #[test]
    fn the_next_flight_moments_match_the_reference() {
        assert!((next_flight_delta_m2(1.0, 2.0, 1.0) - 0.282830).abs() < 1e-6);
        assert!((next_flight_ratio_m2(1.0, 2.0, 1.0) - 0.155857).abs() < 1e-6);
        // Under its own density both are exact: `E[X^2] = T^2`.
        let t2 = (-2.0f64).exp();
        assert!((next_flight_delta_m2(1.0, 1.0, 1.0) - t2).abs() < 1e-12);
        assert!((next_flight_ratio_m2(1.0, 1.0, 1.0) - t2).abs() < 1e-12);
        // In vacuum: `1.5 - 0.5 e^(-2 mubar L)`.
        let v = 1.5 - 0.5 * (-4.0f64).exp();
        assert!((next_flight_delta_m2(0.0, 2.0, 1.0) - v).abs() < 1e-12);
        assert!((next_flight_ratio_m2(0.0, 2.0, 1.0) - v).abs() < 1e-12);
    }
}
