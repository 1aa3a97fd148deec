//! Exact answers: optical depths, transmittance and estimators' second moments, in `f64`.
//!
//! [`optical_depth`] uses a medium's closed form where it has one
//! ([`Medium::optical_depth`]) and otherwise integrates the density over the majorant
//! segments by adaptive Gauss–Kronrod (7–15) quadrature, splitting until the error
//! estimate is below the tolerance. Like every adaptive rule it sees the density only at
//! its nodes: a feature narrower than the spacing of the nodes around it (a thin dense
//! shell inside one majorant segment) can fall between them on every level, and the
//! tolerance then does not hold (a spike of 100 over a width of `1e-4` in a unit segment
//! of density 1 comes out as 1.0 instead of 1.0099). Media with such features should
//! bound them with their majorant segments, where the quadrature splits. On a [`VoxelGrid`], [`voxel_optical_depth`],
//! [`voxel_ratio_second_moment`] and [`voxel_residual_second_moment`] are exact instead, by
//! Gauss–Legendre between the planes where the trilinear density has kinks, at a fixed cost
//! of a few lookups per voxel crossed. The [`homogeneous`] module has the closed forms of
//! the estimators' second moments in a homogeneous medium.

use crate::track::walk::{Invalid, check_t_max, segments};
use crate::{MajorantSegment, Medium, Ray, SegmentUse, VoxelGrid};
use glam::DVec3;
use std::fmt;

/// Why an exact answer could not be computed.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum ReferenceError {
    /// `t_max` is NaN or negative, or the tolerance is not finite and positive.
    InvalidInput,
    /// The medium yielded an invalid or out-of-order segment.
    InvalidMedium,
    /// The quadrature did not reach the tolerance (a singular or NaN density).
    NotConverged,
}

impl fmt::Display for ReferenceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ReferenceError::InvalidInput => "t_max must be >= 0 and the tolerance finite and > 0",
            ReferenceError::InvalidMedium => "the medium yielded an invalid majorant segment",
            ReferenceError::NotConverged => "quadrature did not converge to the tolerance",
        })
    }
}

impl std::error::Error for ReferenceError {}

/// The input checks: `t_max` as the estimators check it, and the tolerance finite and
/// positive.
fn check(t_max: f32, tol: Option<f64>) -> Result<(), ReferenceError> {
    match (check_t_max(t_max), tol) {
        (Err(_), _) => Err(ReferenceError::InvalidInput),
        (Ok(()), Some(tol)) if !(tol > 0.0 && tol.is_finite()) => Err(ReferenceError::InvalidInput),
        _ => Ok(()),
    }
}

/// The optical depth `integral_0^t_max density(ray(t)) dt`, to absolute tolerance `tol`
/// where it is computed by quadrature.
pub fn optical_depth<M: Medium + ?Sized>(
    medium: &M,
    ray: &Ray,
    t_max: f32,
    tol: f64,
) -> Result<f64, ReferenceError> {
    check(t_max, Some(tol))?;
    if let Some(tau) = medium.optical_depth(ray, t_max) {
        return Ok(tau);
    }
    // Split at the medium's own segments (its cells), not at a structure tuned for an
    // estimator: a grid as read gives the control one coalesced segment per ray, and
    // Gauss-Kronrod over many voxel kinks at once can misjudge its own error.
    integrate_segments(&OwnSegments(medium), ray, t_max, tol, |mu, _| mu)
}

/// `medium` with its own segments ([`Medium::majorants`]) for every use.
struct OwnSegments<'a, M: ?Sized>(&'a M);

impl<M: Medium + ?Sized> Medium for OwnSegments<'_, M> {
    type Majorants<'b>
        = M::Majorants<'b>
    where
        Self: 'b;

    fn density(&self, p: glam::Vec3) -> f32 {
        self.0.density(p)
    }

    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        self.0.majorants(ray, t_max)
    }
}

/// The transmittance `exp(-optical_depth)`.
///
/// ```
/// use nulltrack::{reference, Procedural, Ray, Vec3};
/// let m = Procedural::sin2(0.5, 2.5, 5.0, 3.0).unwrap();
/// let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
/// let t = reference::transmittance(&m, &ray, 1.0, 1e-10).unwrap();
/// assert!((t - 0.16235).abs() < 1e-4);
/// ```
pub fn transmittance<M: Medium + ?Sized>(
    medium: &M,
    ray: &Ray,
    t_max: f32,
    tol: f64,
) -> Result<f64, ReferenceError> {
    optical_depth(medium, ray, t_max, tol).map(|tau| (-tau).exp())
}

/// `integral f(density(ray(t)), segment at t) dt` over the majorant segments of
/// `[0, t_max]`, to absolute tolerance `tol`. Gaps between segments are vacuum and count 0.
pub fn integrate_segments<M: Medium + ?Sized>(
    medium: &M,
    ray: &Ray,
    t_max: f32,
    tol: f64,
    f: impl Fn(f64, &MajorantSegment) -> f64,
) -> Result<f64, ReferenceError> {
    integrate_segments_for(medium, ray, t_max, tol, SegmentUse::Control, f)
}

/// [`integrate_segments`] over the segments `medium` gives for `use_`
/// ([`Medium::majorants_for`]): those the estimator whose moment is computed walks.
fn integrate_segments_for<M: Medium + ?Sized>(
    medium: &M,
    ray: &Ray,
    t_max: f32,
    tol: f64,
    use_: SegmentUse,
    f: impl Fn(f64, &MajorantSegment) -> f64,
) -> Result<f64, ReferenceError> {
    check(t_max, Some(tol))?;
    over_segments(medium, ray, t_max, use_, |seg, t0, t1| {
        let g = |t: f64| f(medium.density(ray.at(t as f32)) as f64, seg);
        let mut budget = MAX_EVALUATIONS;
        Ok(if t1.is_finite() {
            adaptive(&g, t0 as f64, t1 as f64, tol, 0, FINITE, &mut budget)?
        } else {
            // t = t0 + s / (1 - s) maps [0, 1) onto [t0, inf).
            let h = |s: f64| {
                if s >= 1.0 {
                    return 0.0;
                }
                let w = 1.0 / (1.0 - s);
                g(t0 as f64 + s * w) * w * w
            };
            // No piece is accepted for being short here, and bisection stops while 1 - s is
            // still resolved in f64: next to s = 1 an integrand that does not decay never
            // converges, and must not be taken as finite.
            match adaptive(&h, 0.0, 1.0, tol, 0, MAPPED, &mut budget) {
                Ok(v) => v,
                // A density that does not decay has infinite depth over an infinite segment.
                Err(_) if g(t0 as f64 + 1e30) > 0.0 => f64::INFINITY,
                Err(e) => return Err(e),
            }
        })
    })
}

/// The sum of `piece(segment, t0, t1)` over the non-empty parts `[t0, t1]` of `medium`'s
/// majorant segments within `[0, t_max]`, in order (the estimators' walk,
/// [`segments`]); errors with [`ReferenceError::InvalidMedium`] on an invalid segment or
/// one that starts before the last ended.
fn over_segments<M: Medium + ?Sized>(
    medium: &M,
    ray: &Ray,
    t_max: f32,
    use_: SegmentUse,
    mut piece: impl FnMut(&MajorantSegment, f32, f32) -> Result<f64, ReferenceError>,
) -> Result<f64, ReferenceError> {
    let mut total = 0.0;
    for part in segments(medium, ray, t_max, use_) {
        let (seg, t0, t1) = part.map_err(|Invalid| ReferenceError::InvalidMedium)?;
        total += piece(&seg, t0, t1)?;
    }
    Ok(total)
}

const XGK: [f64; 8] = [
    0.991_455_371_120_812_6,
    0.949_107_912_342_758_5,
    0.864_864_423_359_769_1,
    0.741_531_185_599_394_4,
    0.586_087_235_467_691_1,
    0.405_845_151_377_397_2,
    0.207_784_955_007_898_5,
    0.0,
];
const WGK: [f64; 8] = [
    0.022_935_322_010_529_22,
    0.063_092_092_629_978_55,
    0.104_790_010_322_250_18,
    0.140_653_259_715_525_92,
    0.169_004_726_639_267_9,
    0.190_350_578_064_785_4,
    0.204_432_940_075_298_9,
    0.209_482_141_084_727_83,
];
const WG: [f64; 4] = [
    0.129_484_966_168_869_7,
    0.279_705_391_489_276_7,
    0.381_830_050_505_118_9,
    0.417_959_183_673_469_4,
];

/// The most density evaluations one segment's quadrature may take before it reports
/// [`ReferenceError::NotConverged`] instead of running on.
const MAX_EVALUATIONS: u64 = 50_000_000;

/// How far [`adaptive`] may bisect, and whether it accepts a piece for being too short to
/// split.
#[derive(Clone, Copy)]
struct Bisection {
    max_depth: u32,
    accept_short: bool,
}

/// A finite segment.
const FINITE: Bisection = Bisection {
    max_depth: 60,
    accept_short: true,
};

/// An infinite segment mapped onto `[0, 1)`: 40 halvings leave `1 - s >= 2^-41`.
const MAPPED: Bisection = Bisection {
    max_depth: 40,
    accept_short: false,
};

/// Gauss–Kronrod 7–15 on `[a, b]`, bisecting until each piece's `|K15 - G7|` is below its
/// share of `tol`, or below the rounding of `f32` densities (`4 eps_f32` of the piece's
/// `integral |f|`: the densities carry no more digits, and asking for more only bisects
/// noise), or (where `how` accepts it) the piece is too short to split in `f64`: a jump in
/// the density then contributes at most its height times that length.
fn adaptive(
    f: &impl Fn(f64) -> f64,
    a: f64,
    b: f64,
    tol: f64,
    depth: u32,
    how: Bisection,
    budget: &mut u64,
) -> Result<f64, ReferenceError> {
    if *budget < 15 {
        return Err(ReferenceError::NotConverged);
    }
    *budget -= 15;
    let (c, h) = (0.5 * (a + b), 0.5 * (b - a));
    let fc = f(c);
    let mut k = WGK[7] * fc;
    let mut g = WG[3] * fc;
    let mut abs = WGK[7] * fc.abs();
    for i in 0..7 {
        let (lo, hi) = (f(c - h * XGK[i]), f(c + h * XGK[i]));
        k += WGK[i] * (lo + hi);
        abs += WGK[i] * (lo.abs() + hi.abs());
        if i % 2 == 1 {
            g += WG[i / 2] * (lo + hi);
        }
    }
    let (k, g, abs) = (k * h, g * h, abs * h);
    if !k.is_finite() {
        return Err(ReferenceError::NotConverged);
    }
    let noise = 4.0 * f32::EPSILON as f64 * abs;
    let short = how.accept_short && h < 1e-12 * (1.0 + c.abs());
    if (k - g).abs() <= tol.max(noise) || short {
        return Ok(k);
    }
    if depth >= how.max_depth {
        return Err(ReferenceError::NotConverged);
    }
    let left = adaptive(f, a, c, 0.5 * tol, depth + 1, how, budget)?;
    Ok(left + adaptive(f, c, b, 0.5 * tol, depth + 1, how, budget)?)
}

/// Ratio tracking's exact second moment on any medium:
/// `E[X^2] = exp(-integral (2 mu - mu^2 / mubar))`, by quadrature, over the segments
/// [`RatioTracking::new`](crate::RatioTracking) walks ([`SegmentUse::AnyRate`]: a rate
/// `mubar` that need not bound the density).
pub fn ratio_second_moment<M: Medium + ?Sized>(
    medium: &M,
    ray: &Ray,
    t_max: f32,
    tol: f64,
) -> Result<f64, ReferenceError> {
    integrate_segments_for(medium, ray, t_max, tol, SegmentUse::AnyRate, ratio_exponent)
        .map(|x| (-x).exp())
}

/// Ratio tracking's exponent density, `2 mu - mu^2 / mubar` (0 where the majorant is 0:
/// there is no collision, and no density, to weigh).
fn ratio_exponent(mu: f64, s: &MajorantSegment) -> f64 {
    if s.majorant > 0.0 {
        2.0 * mu - mu * mu / s.majorant as f64
    } else {
        0.0
    }
}

/// Residual ratio tracking's exponent density, `2 mu_c + 2 mu_r - mu_r^2 / mubar_r`.
fn residual_exponent(mu: f64, s: &MajorantSegment) -> f64 {
    let (c, r) = (s.control as f64, s.residual as f64);
    let mr = mu - c;
    2.0 * c + if r > 0.0 { 2.0 * mr - mr * mr / r } else { 0.0 }
}

/// Residual ratio tracking's exact second moment on any medium:
/// `E[X^2] = exp(-2 tau_c) exp(-integral (2 mu_r - mu_r^2 / mubar_r))`, `mu_r = mu - mu_c`.
pub fn residual_second_moment<M: Medium + ?Sized>(
    medium: &M,
    ray: &Ray,
    t_max: f32,
    tol: f64,
) -> Result<f64, ReferenceError> {
    integrate_segments_for(
        medium,
        ray,
        t_max,
        tol,
        SegmentUse::Residual,
        residual_exponent,
    )
    .map(|x| (-x).exp())
}

/// The optical depth of a [`VoxelGrid`] along `ray` over `[0, t_max]`, exact up to `f64`
/// rounding, for a fixed cost of a few lookups per voxel crossed.
///
/// [`optical_depth`]'s adaptive quadrature converges slowly on a voxel grid, whose density
/// along a ray has a kink wherever the ray crosses a plane through the sample centres (and
/// jumps at the box's faces); at tight tolerances it costs thousands of lookups per voxel.
/// This rule uses the grid's structure instead. Between two consecutive crossings of those
/// planes (the planes `bounds.min + (i + 1/2) extent / res` on each axis, where the clamped
/// continuous index is an integer) and of the box's faces, the eight samples interpolated
/// are fixed and each of the three weights is linear in `t`, so the trilinear density is a
/// cubic in `t`; Gauss–Legendre with 4 points per piece (exact to degree 7) integrates it
/// exactly. The density is the grid's trilinear interpolant ([`VoxelGrid`]'s convention:
/// cell-centred samples, clamped at the borders, 0 outside the box) evaluated in `f64` at
/// the exact points `origin + t dir`; the `f32` [`density`](Medium::density) an estimator
/// looks up differs from it by a few `f32` ulps, so an estimator's expectation does too.
///
/// `t_max` may be infinite (the box is bounded). Errors with
/// [`ReferenceError::InvalidInput`] when `t_max` is NaN or negative.
///
/// ```
/// use nulltrack::{reference, Aabb, Ray, Vec3, VoxelGrid};
/// // 0 on the left voxel, 1 on the right: along x the density is 0 up to the left centre,
/// // rises linearly to 1 at the right centre and stays there, so the depth is 1/4 + 1/4.
/// let grid = VoxelGrid::new([2, 1, 1], Aabb::unit(), vec![0.0, 1.0]).unwrap();
/// let ray = Ray::new(Vec3::new(-1.0, 0.5, 0.5), Vec3::X).unwrap();
/// let tau = reference::voxel_optical_depth(&grid, &ray, f32::INFINITY).unwrap();
/// assert!((tau - 0.5).abs() < 1e-15);
/// ```
pub fn voxel_optical_depth(grid: &VoxelGrid, ray: &Ray, t_max: f32) -> Result<f64, ReferenceError> {
    check(t_max, None)?;
    Ok(VoxelPath::new(grid, ray).integrate(0.0, t_max as f64, |mu| mu))
}

/// Ratio tracking's exact second moment, as [`ratio_second_moment`], on a [`VoxelGrid`]:
/// `E[X^2] = exp(-integral (2 mu - mu^2 / mubar))`, with the density `mu` of `grid` and the
/// majorant segments of `medium`, exact up to `f64` rounding.
///
/// `medium` is the medium the estimator runs on: `grid` itself, or a wrapper with `grid`'s
/// density and other majorants, such as a [`Loosened`](crate::Loosened) grid. The integral
/// is cut at the segments' ends and at the crossings of [`voxel_optical_depth`]; on each
/// piece the integrand is a polynomial of degree 6 in `t`, which 4-point Gauss–Legendre
/// integrates exactly. Gaps between segments are vacuum and count 0.
///
/// Errors with [`ReferenceError::InvalidInput`] when `t_max` is NaN or negative, and
/// [`ReferenceError::InvalidMedium`] when `medium` yields an invalid or out-of-order
/// segment.
///
/// ```
/// use nulltrack::{reference, Aabb, Loosened, Ray, Vec3, VoxelGrid};
/// let grid = VoxelGrid::from_fn([4, 4, 4], Aabb::unit(), |p| 1.0 + p.x).unwrap();
/// let ray = Ray::new(Vec3::new(0.0, 0.3, 0.6), Vec3::X).unwrap();
/// let loose = Loosened::new(&grid, 2.0).unwrap();
/// let exact = reference::voxel_ratio_second_moment(&grid, &loose, &ray, 1.0).unwrap();
/// let adaptive = reference::ratio_second_moment(&loose, &ray, 1.0, 1e-10).unwrap();
/// assert!((exact - adaptive).abs() < 1e-6 * exact);
/// ```
pub fn voxel_ratio_second_moment<M: Medium + ?Sized>(
    grid: &VoxelGrid,
    medium: &M,
    ray: &Ray,
    t_max: f32,
) -> Result<f64, ReferenceError> {
    voxel_integrate_segments(
        grid,
        medium,
        ray,
        t_max,
        SegmentUse::AnyRate,
        ratio_exponent,
    )
    .map(|x| (-x).exp())
}

/// Residual ratio tracking's exact second moment, as [`residual_second_moment`], on a
/// [`VoxelGrid`]: `E[X^2] = exp(-2 tau_c) exp(-integral (2 mu_r - mu_r^2 / mubar_r))`,
/// `mu_r = mu - mu_c`, with the density of `grid` and the segments (control `mu_c`,
/// residual majorant `mubar_r`) of `medium`, exact up to `f64` rounding; `medium` and the
/// rule as in [`voxel_ratio_second_moment`], and the same errors.
pub fn voxel_residual_second_moment<M: Medium + ?Sized>(
    grid: &VoxelGrid,
    medium: &M,
    ray: &Ray,
    t_max: f32,
) -> Result<f64, ReferenceError> {
    voxel_integrate_segments(
        grid,
        medium,
        ray,
        t_max,
        SegmentUse::Residual,
        residual_exponent,
    )
    .map(|x| (-x).exp())
}

/// `integral f(mu(t), segment at t) dt` over `medium`'s segments of `[0, t_max]`, `mu` the
/// density of `grid` in `f64`, by 4-point Gauss–Legendre between the crossings of
/// [`VoxelPath`] and the segments' ends: exact when `f` is a polynomial of degree at most
/// 2 in `mu` on each segment.
fn voxel_integrate_segments<M: Medium + ?Sized>(
    grid: &VoxelGrid,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    use_: SegmentUse,
    f: impl Fn(f64, &MajorantSegment) -> f64,
) -> Result<f64, ReferenceError> {
    check(t_max, None)?;
    let path = VoxelPath::new(grid, ray);
    over_segments(medium, ray, t_max, use_, |seg, t0, t1| {
        let (t0, t1) = (t0 as f64, t1 as f64);
        let inside = path.integrate(t0, t1, |mu| f(mu, seg));
        // Outside the box the density is 0, but the integrand need not be (residual ratio
        // tracking's `2 mu_c - mu_c^2 / mubar_r` under a control that covers more of the
        // ray than the grid does): it is constant there, over the part of the segment that
        // the box does not cover.
        let outside = f(0.0, seg);
        if outside == 0.0 {
            return Ok(inside);
        }
        let covered = (t1.min(path.exit) - t0.max(path.enter)).max(0.0);
        Ok(inside + outside * ((t1 - t0) - covered))
    })
}

/// Nodes and weights of 4-point Gauss–Legendre on `[-1, 1]` (exact to degree 7), the
/// positive half.
const GL4: [(f64, f64); 2] = [
    (0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
];

/// A ray through a [`VoxelGrid`] in `f64`: its passage through the box and the distances
/// at which it crosses a plane of sample centres, between which the density is a cubic.
struct VoxelPath<'a> {
    grid: &'a VoxelGrid,
    origin: DVec3,
    dir: DVec3,
    lo: DVec3,
    /// `res / extent`: world units to continuous index.
    scale: DVec3,
    /// `res - 1`, the upper clamp of the continuous index.
    last: DVec3,
    /// The passage through the box, `[enter, exit]` (empty when `enter >= exit`).
    enter: f64,
    exit: f64,
    /// The crossings inside the passage, sorted.
    crossings: Vec<f64>,
}

impl<'a> VoxelPath<'a> {
    fn new(grid: &'a VoxelGrid, ray: &Ray) -> VoxelPath<'a> {
        let (origin, dir) = (ray.origin().as_dvec3(), ray.dir().as_dvec3());
        let (lo, hi) = (
            grid.bounds().min().as_dvec3(),
            grid.bounds().max().as_dvec3(),
        );
        let res = grid.resolution().map(|n| n as f64);
        let scale = DVec3::from(res) / (hi - lo);
        let (mut enter, mut exit) = (f64::NEG_INFINITY, f64::INFINITY);
        for a in 0..3 {
            if dir[a] == 0.0 {
                // Parallel to this axis's faces: all inside the slab, or none of it.
                if origin[a] < lo[a] || origin[a] > hi[a] {
                    exit = f64::NEG_INFINITY;
                }
                continue;
            }
            let (near, far) = ((lo[a] - origin[a]) / dir[a], (hi[a] - origin[a]) / dir[a]);
            enter = enter.max(near.min(far));
            exit = exit.min(near.max(far));
        }
        let mut crossings = Vec::new();
        if enter < exit {
            for a in (0..3).filter(|&a| dir[a] != 0.0) {
                for i in 0..grid.resolution()[a] {
                    let plane = lo[a] + (i as f64 + 0.5) / scale[a];
                    let t = (plane - origin[a]) / dir[a];
                    if t > enter && t < exit {
                        crossings.push(t);
                    }
                }
            }
            crossings.sort_by(f64::total_cmp);
        }
        VoxelPath {
            grid,
            origin,
            dir,
            lo,
            scale,
            last: DVec3::from(res) - DVec3::ONE,
            enter,
            exit,
            crossings,
        }
    }

    /// The trilinear density at `origin + t dir`, a point of the box.
    fn density(&self, t: f64) -> f64 {
        let p = self.origin + self.dir * t;
        let u = ((p - self.lo) * self.scale - DVec3::splat(0.5)).clamp(DVec3::ZERO, self.last);
        let base = u.floor();
        let w = u - base;
        let base = [base.x as usize, base.y as usize, base.z as usize];
        let res = self.grid.resolution();
        let mut sum = 0.0;
        for corner in 0..8usize {
            let mut weight = 1.0;
            let mut index = base;
            for a in 0..3 {
                if corner >> a & 1 == 1 {
                    weight *= w[a];
                    index[a] = (index[a] + 1).min(res[a] - 1);
                } else {
                    weight *= 1.0 - w[a];
                }
            }
            if weight != 0.0 {
                sum += weight * self.grid.density_at_index(index[0], index[1], index[2]) as f64;
            }
        }
        sum
    }

    /// `integral over [a, b] of g(density)`, by 4-point Gauss–Legendre on every piece of
    /// the passage through the box between consecutive crossings (0 outside the box).
    fn integrate(&self, a: f64, b: f64, g: impl Fn(f64) -> f64) -> f64 {
        let (a, b) = (a.max(self.enter), b.min(self.exit));
        if !(a < b) {
            return 0.0;
        }
        let first = self.crossings.partition_point(|&t| t <= a);
        let last = self.crossings.partition_point(|&t| t < b);
        let inner = self.crossings[first..last].iter().copied();
        let cuts: Vec<f64> = std::iter::once(a).chain(inner).chain([b]).collect();
        cuts.windows(2)
            .map(|w| {
                let (c, h) = (0.5 * (w[0] + w[1]), 0.5 * (w[1] - w[0]));
                h * GL4
                    .iter()
                    .map(|&(x, wt)| wt * (g(self.density(c - h * x)) + g(self.density(c + h * x))))
                    .sum::<f64>()
            })
            .sum()
    }
}

/// Closed forms of the estimators' moments in a homogeneous medium of density `mu` with a
/// constant majorant `mubar` over a length `l` (from Campbell's theorem; see the crate's
/// reference notes).
pub mod homogeneous {
    /// Ratio tracking: `E[X^2] = exp(-(2 mu - mu^2/mubar) l)`.
    pub fn ratio_second_moment(mu: f64, mubar: f64, l: f64) -> f64 {
        (-(2.0 * mu - mu * mu / mubar) * l).exp()
    }

    /// Delta tracking: `E[X^2] = T = exp(-mu l)`.
    pub fn delta_second_moment(mu: f64, _mubar: f64, l: f64) -> f64 {
        (-mu * l).exp()
    }

    /// Delta tracking's expected lookups: `(mubar/mu)(1 - exp(-mu l))` (`mubar l` in vacuum).
    pub fn delta_lookups(mu: f64, mubar: f64, l: f64) -> f64 {
        if mu == 0.0 {
            mubar * l
        } else {
            mubar / mu * (1.0 - (-mu * l).exp())
        }
    }

    /// Residual ratio tracking with control `mu_c` and residual majorant `mubar_r`:
    /// `E[X^2] = exp(-2 mu_c l) exp(-(2 mu_r - mu_r^2/mubar_r) l)`.
    pub fn residual_second_moment(mu: f64, mu_c: f64, mubar_r: f64, l: f64) -> f64 {
        let mr = mu - mu_c;
        (-2.0 * mu_c * l).exp() * (-(2.0 * mr - mr * mr / mubar_r) * l).exp()
    }

    /// Next-flight ratio tracking's second moment.
    pub fn next_flight_ratio_second_moment(mu: f64, mubar: f64, l: f64) -> f64 {
        let kappa = 2.0 * mu - mu * mu / mubar;
        let (a, b) = (mubar + mu, 2.0 * mubar);
        let r = 1.0 - mu / mubar;
        mubar * r * r * (-kappa * l).exp() * (2.0 / (a - kappa) - 1.0 / (b - kappa))
            + 2.0 * mu * (-a * l).exp() / (a - kappa)
            - mubar * (-b * l).exp() / (b - kappa)
    }

    /// Next-flight delta tracking's second moment.
    pub fn next_flight_delta_second_moment(mu: f64, mubar: f64, l: f64) -> f64 {
        2.0 * ((1.0 - mu / mubar) * (-mu * l).exp() + mu / mubar * (-(mubar + mu) * l).exp())
            - ((mubar - mu) * (-mu * l).exp() + mubar * (-2.0 * mubar * l).exp())
                / (2.0 * mubar - mu)
    }

    /// Ratio-then-delta tracking's moment of order `p` with threshold `theta`, for
    /// `0 < mu < mubar`: component 0 of `expm(mubar l (A - I)) v`, `v_j = r^(p j)` on the
    /// states `0..=J`, `J = min{j : r^j < theta}`, `A[j][j+1] = 1`, `A[J][J] = r`.
    pub fn ratio_delta_moment(mu: f64, mubar: f64, l: f64, theta: f64, p: i32) -> f64 {
        let r = 1.0 - mu / mubar;
        if !(theta > 0.0) || !(r < 1.0) {
            // The weight never falls below the threshold: pure ratio tracking.
            return (-mubar * l * (1.0 - r.powi(p))).exp();
        }
        let mut big_j = 0usize;
        while r.powi(big_j as i32) >= theta {
            big_j += 1;
        }
        let n = big_j + 1;
        let mut q = vec![vec![0.0f64; n]; n];
        for (j, row) in q.iter_mut().enumerate() {
            row[j] = -1.0;
            if j < big_j {
                row[j + 1] = 1.0;
            } else {
                row[j] += r;
            }
        }
        let v: Vec<f64> = (0..n).map(|j| r.powi(p * j as i32)).collect();
        expm_times(&q, mubar * l, &v)[0]
    }

    /// `expm(s Q) v` by scaling and squaring with a Taylor series (small dense matrices).
    fn expm_times(q: &[Vec<f64>], s: f64, v: &[f64]) -> Vec<f64> {
        let n = v.len();
        let norm = q
            .iter()
            .map(|row| row.iter().map(|x| x.abs()).sum::<f64>())
            .fold(0.0, f64::max)
            * s;
        let squarings = (norm.max(1.0).log2().ceil() as i32 + 4).max(0);
        let h = s / 2f64.powi(squarings);
        let matmul = |a: &[Vec<f64>], b: &[Vec<f64>]| {
            let mut c = vec![vec![0.0; n]; n];
            for i in 0..n {
                for k in 0..n {
                    for j in 0..n {
                        c[i][j] += a[i][k] * b[k][j];
                    }
                }
            }
            c
        };
        let hq: Vec<Vec<f64>> = q
            .iter()
            .map(|row| row.iter().map(|x| x * h).collect())
            .collect();
        let mut e: Vec<Vec<f64>> = (0..n)
            .map(|i| (0..n).map(|j| (i == j) as u8 as f64).collect())
            .collect();
        let mut term = e.clone();
        for k in 1..30 {
            term = matmul(&term, &hq);
            for row in term.iter_mut() {
                for x in row.iter_mut() {
                    *x /= k as f64;
                }
            }
            for i in 0..n {
                for j in 0..n {
                    e[i][j] += term[i][j];
                }
            }
        }
        for _ in 0..squarings {
            e = matmul(&e, &e);
        }
        (0..n)
            .map(|i| (0..n).map(|j| e[i][j] * v[j]).sum())
            .collect()
    }
}
