//! Unbiasedness of every estimator on random media and random rays: the sample mean of the
//! estimates against the exact transmittance, by z-test with sigma from the sample variance,
//! in Sidak families (`common::family::Family`) of alpha 1e-3: one per medium kind and one
//! per fixed-media test. Also every estimator through the batch API on fixed media, and
//! the power series and ray marching (with their variants) on media that exercise their
//! higher-order terms.
//!
//! Each medium kind is a property test over random parameters and rays. Every case runs
//! every estimator under majorants loosened by each `k` in [`KS`], and the estimators that
//! need no bounding majorant (all but the delta-tracking family) also under the
//! non-bounding factors [`KS_NON_BOUNDING`], over a ray shortened to optical depth at most
//! [`TAU_NON_BOUNDING`] so that their variance stays moderate (ratio tracking's
//! `Var = T^2 (exp(integral mu^2/mubar) - 1)` is at most `T^2 (e^(tau/k) - 1)`).
//! The whole run is deterministic: the property tests draw from ChaCha generators seeded
//! from the test's name, and every z-test from a generator seeded from its case's
//! description.

mod common;
use common::marching::{
    self, blob, bumpy_grid, check_mean, diagonal_ray, estimates, exact_t, hole, marching_variants,
    mild_ramp, ray_x, sample as sample_marching, spiky_grid, steep_ramp, steeper_ramp,
};

use common::family::Family;
use common::{ALPHA, Moments, Path};
use nulltrack::batch::{self, Stats};
use nulltrack::{
    Aabb, AnyEstimator, Homogeneous, Loosened, MajorantSegment, Medium, Procedural, Ray, Split,
    UnbiasedRayMarching, Vec3, VoxelGrid, reference,
};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
use rand::{RngExt, SeedableRng};
use std::fmt::Debug;

/// Random cases per medium kind.
const CASES: u32 = 8;
/// Majorant looseness factors at which every estimator is unbiased.
const KS: [f32; 5] = [1.0, 2.0, 4.0, 16.0, 64.0];
/// Non-bounding factors, for the estimators that stay unbiased under them.
const KS_NON_BOUNDING: [f32; 2] = [0.5, 0.8];
/// The estimators that stay unbiased under a majorant (control) that does not bound the
/// density: every estimator but the delta-tracking family.
fn any_majorant() -> impl Iterator<Item = AnyEstimator> {
    AnyEstimator::all()
        .into_iter()
        .filter(|e| !e.needs_bounding_majorant())
}

/// z-tests per case.
fn per_case() -> usize {
    (AnyEstimator::COUNT * KS.len() + any_majorant().count() * KS_NON_BOUNDING.len())
        * Path::ALL.len()
}

/// The optical depths of the cases: thin enough that `T` is not tiny, thick enough that the
/// estimators have work to do (and that a Bernoulli estimate has both outcomes often).
const TAU_MIN: f64 = 0.1;
const TAU_MAX: f64 = 4.0;
/// The largest optical depth of the non-bounding cases.
const TAU_NON_BOUNDING: f64 = 1.0;

/// Density lookups one z-test may spend, and the bounds on its sample size.
const LOOKUP_BUDGET: f64 = 1.5e6;
const N_MIN: usize = 8_000;
const N_MAX: usize = 40_000;

fn runner(name: &str) -> TestRunner {
    let config = Config {
        cases: CASES,
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        // A failing case replays from its seed; shrinking it would rerun whole cases.
        max_shrink_iters: 8,
        max_local_rejects: 100_000,
        fork: false,
        timeout: 0,
        ..Config::default()
    };
    let rng = TestRng::from_seed(RngAlgorithm::ChaCha, &common::seed_bytes(name));
    TestRunner::new_with_rng(config, rng)
}

/// Run the property test `name` over `strategy`, each case building its medium and ray
/// with `case` and testing every estimator on them.
fn property<S, M>(name: &'static str, strategy: S, case: impl Fn(&S::Value) -> (M, Ray, f32))
where
    S: Strategy,
    S::Value: Debug,
    M: Medium,
{
    let family = Family::new(name, common::ALPHA, CASES as usize * per_case());
    let mut runner = runner(name);
    let result = runner.run(&strategy, |params| {
        let (medium, ray, t_max) = case(&params);
        check_case(&family, &format!("{name} {params:?}"), &medium, &ray, t_max)
    });
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
    family.finish();
}

/// Every estimator on `medium` along `ray` over `[0, t_max]`, at every looseness.
fn check_case<M: Medium>(
    family: &Family,
    desc: &str,
    medium: &M,
    ray: &Ray,
    t_max: f32,
) -> Result<(), TestCaseError> {
    let tau = common::exact_depth(medium, ray, t_max);
    prop_assume!((TAU_MIN..=TAU_MAX).contains(&tau));
    let depth = common::majorant_depth(medium, ray, t_max);
    for path in Path::ALL {
        for est in AnyEstimator::all() {
            for k in KS {
                let loose = Loosened::new(medium, k).unwrap();
                let label = format!(
                    "{desc} t_max={t_max} {} k={k} {}",
                    common::label(&est),
                    path.name()
                );
                let n = common::sample_size(1.0 + k as f64 * depth, LOOKUP_BUDGET, N_MIN, N_MAX);
                let s = common::sample(path, &est, &loose, ray, t_max, n, common::seed_of(&label));
                prop_assert!(
                    s.not_clean == 0,
                    "{label}: {} estimates not clean, first {:?}",
                    s.not_clean,
                    s.first_bad_status
                );
                // The built-in media's majorants bound their densities.
                prop_assert!(
                    s.majorant_violations == 0,
                    "{label}: {} majorant violations",
                    s.majorant_violations
                );
                family
                    .mean(&label, &s.value, (-tau).exp())
                    .map_err(TestCaseError::fail)?;
            }
        }
    }

    // Non-bounding majorants, over a ray short enough that the variance stays moderate.
    let t_short = shorten(medium, ray, t_max, TAU_NON_BOUNDING);
    let tau_short = common::exact_depth(medium, ray, t_short);
    let depth_short = common::majorant_depth(medium, ray, t_short);
    for path in Path::ALL {
        for est in any_majorant() {
            for k in KS_NON_BOUNDING {
                let loose = Loosened::new(medium, k).unwrap();
                let label = format!(
                    "{desc} t_max={t_short} {} k={k} {}",
                    common::label(&est),
                    path.name()
                );
                let n =
                    common::sample_size(1.0 + k as f64 * depth_short, LOOKUP_BUDGET, N_MAX, N_MAX);
                let s =
                    common::sample(path, &est, &loose, ray, t_short, n, common::seed_of(&label));
                prop_assert!(
                    s.not_clean == 0,
                    "{label}: {} estimates not clean, first {:?}",
                    s.not_clean,
                    s.first_bad_status
                );
                family
                    .mean(&label, &s.value, (-tau_short).exp())
                    .map_err(TestCaseError::fail)?;
            }
        }
    }
    Ok(())
}

/// The largest `t <= t_max` with optical depth at most `tau_max` (to bisection accuracy).
fn shorten<M: Medium>(medium: &M, ray: &Ray, t_max: f32, tau_max: f64) -> f32 {
    if common::exact_depth(medium, ray, t_max) <= tau_max {
        return t_max;
    }
    // An infinite ray through a bounded medium: search up to where its segments end.
    let (mut lo, mut hi) = (
        0.0f32,
        if t_max.is_finite() {
            t_max
        } else {
            medium
                .majorants(ray, t_max)
                .map(|s| s.t_max)
                .fold(0.0, f32::max)
        },
    );
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if common::exact_depth(medium, ray, mid) <= tau_max {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

// ---------------------------------------------------------------------------------------
// Strategies.

/// A unit direction, uniform on the sphere.
fn direction() -> impl Strategy<Value = [f32; 2]> {
    [-1.0f32..1.0, 0.0f32..std::f32::consts::TAU]
}

fn unit(d: [f32; 2]) -> Vec3 {
    let s = (1.0 - d[0] * d[0]).max(0.0).sqrt();
    Vec3::new(s * d[1].cos(), s * d[1].sin(), d[0])
}

fn point(r: f32) -> impl Strategy<Value = [f32; 3]> {
    [-r..r, -r..r, -r..r]
}

/// A box: a lower corner in `[-1, 0]^3` and a size in `[0.3, 2]^3`.
fn aabb() -> impl Strategy<Value = ([f32; 3], [f32; 3])> {
    (
        [-1.0f32..0.0, -1.0f32..0.0, -1.0f32..0.0],
        [0.3f32..2.0, 0.3f32..2.0, 0.3f32..2.0],
    )
}

fn make_box(b: &([f32; 3], [f32; 3])) -> Aabb {
    let min = Vec3::from(b.0);
    Aabb::new(min, min + Vec3::from(b.1)).unwrap()
}

/// A ray through `p` along `dir`, starting `back` before it, over `[0, back + forward]`, or
/// to infinity.
fn ray_through(p: Vec3, dir: [f32; 2], back: f32, forward: f32, infinite: bool) -> (Ray, f32) {
    let d = unit(dir);
    let ray = Ray::new(p - d * back, d).unwrap();
    (
        ray,
        if infinite {
            f32::INFINITY
        } else {
            back + forward
        },
    )
}

/// Where along the box a point sits, per axis, in `[0, 1]`.
fn in_box(b: &Aabb, u: [f32; 3]) -> Vec3 {
    b.min() + Vec3::from(u) * (b.max() - b.min())
}

// ---------------------------------------------------------------------------------------
// The property tests, one per medium kind.

#[test]
fn homogeneous() {
    let strategy = (0.05f32..3.0, point(2.0), direction(), 0.05f32..4.0);
    property("homogeneous", strategy, |(mu, o, d, t_max)| {
        let ray = Ray::new(Vec3::from(*o), unit(*d)).unwrap();
        (Homogeneous::new(*mu).unwrap(), ray, *t_max)
    });
}

#[test]
fn ramp() {
    let strategy = (
        -1.0f32..2.0,
        point(2.0),
        aabb(),
        (
            [0.0f32..1.0, 0.0f32..1.0, 0.0f32..1.0],
            direction(),
            0.0f32..2.0,
            0.05f32..3.0,
        ),
        prop::bool::weighted(0.3),
    );
    property(
        "ramp",
        strategy,
        |(base, g, b, (u, d, back, fwd), infinite)| {
            let bounds = make_box(b);
            let medium = Procedural::ramp(*base, Vec3::from(*g), bounds).unwrap();
            let (ray, t_max) = ray_through(in_box(&bounds, *u), *d, *back, *fwd, *infinite);
            (medium, ray, t_max)
        },
    );
}

#[test]
fn sin2() {
    let strategy = (
        (
            0.0f32..2.0,
            -1.0f32..1.0,
            0.5f32..8.0,
            prop_oneof![Just(1.0f32), 1.0f32..1.5],
        ),
        point(2.0),
        direction(),
        0.05f32..3.0,
    );
    property("sin2", strategy, |((a, b, c, loose), o, d, t_max)| {
        // b in [-a, 2], so that a + b >= 0.
        let b = if *b < 0.0 { b * a } else { 2.0 * b };
        let medium = Procedural::sin2(*a, b, *c, a.max(a + b) * loose).unwrap();
        (medium, Ray::new(Vec3::from(*o), unit(*d)).unwrap(), *t_max)
    });
}

#[test]
fn gaussian() {
    let strategy = (
        point(1.0),
        0.2f32..1.2,
        0.2f32..4.0,
        (point(1.0), direction(), 0.0f32..2.0, 0.05f32..3.0),
    );
    property(
        "gaussian",
        strategy,
        |(c, sigma, peak, (off, d, back, fwd))| {
            let center = Vec3::from(*c);
            let medium = Procedural::gaussian(center, *sigma, *peak).unwrap();
            // Through a point within a sigma of the centre.
            let (ray, t_max) =
                ray_through(center + Vec3::from(*off) * *sigma, *d, *back, *fwd, false);
            (medium, ray, t_max)
        },
    );
}

#[test]
fn step() {
    let strategy = (
        (
            -1.0f32..1.0,
            0.1f32..1.5,
            0.0f32..3.0,
            prop_oneof![Just(0.0f32), 0.0f32..3.0],
        ),
        (
            [0.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0],
            direction(),
            0.0f32..2.0,
            0.05f32..3.0,
        ),
    );
    property(
        "step",
        strategy,
        |((x0, width, inside, outside), (u, d, back, fwd))| {
            let medium = Procedural::step(*x0, x0 + width, *inside, *outside).unwrap();
            // Through a point of the slab.
            let p = Vec3::new(x0 + u[0] * width, u[1], u[2]);
            let (ray, t_max) = ray_through(p, *d, *back, *fwd, false);
            (medium, ray, t_max)
        },
    );
}

#[test]
fn voxel_grid() {
    let strategy = (
        (
            [1usize..=5, 1usize..=5, 1usize..=5],
            [0.0f32..1.0, 0.0f32..1.0, 0.0f32..1.0],
        ),
        (any::<u64>(), 0.5f32..3.0, 0.0f32..0.5),
        aabb(),
        (
            [0.0f32..1.0, 0.0f32..1.0, 0.0f32..1.0],
            direction(),
            0.0f32..2.0,
            0.05f32..3.0,
        ),
        prop::bool::weighted(0.3),
    );
    property(
        "voxel_grid",
        strategy,
        |((res, mres), (seed, dmax, empty), b, (u, d, back, fwd), infinite)| {
            let bounds = make_box(b);
            // The samples: a fraction `empty` of vacuum voxels, the rest uniform in [0, dmax].
            let mut rng = rand_pcg::Pcg64::seed_from_u64(*seed);
            let len = res.iter().product();
            let data: Vec<f32> = (0..len)
                .map(|_| {
                    let (v, w): (f32, f32) = (rng.random(), rng.random());
                    if v < *empty { 0.0 } else { w * dmax }
                })
                .collect();
            // A majorant resolution between 1 and the voxel resolution on each axis.
            let mres = [0, 1, 2].map(|a| 1 + ((mres[a] * res[a] as f32) as usize).min(res[a] - 1));
            let grid = VoxelGrid::new(*res, bounds, data)
                .unwrap()
                .with_majorant_resolution(mres)
                .unwrap();
            let (ray, t_max) = ray_through(in_box(&bounds, *u), *d, *back, *fwd, *infinite);
            (grid, ray, t_max)
        },
    );
}

// ---------------------------------------------------------------------------------------
// Every estimator through the batch API, on one medium of each kind.

/// A medium without a lane-wise density: the batch path calls `density` lane by lane.
/// `1 + 0.8 cos(3x + y)` under two majorant segments (2 then 1.9).
struct Swirl;

impl Medium for Swirl {
    type Majorants<'a> = std::vec::IntoIter<MajorantSegment>;
    fn density(&self, p: Vec3) -> f32 {
        1.0 + 0.8 * (3.0 * p.x + p.y).cos()
    }
    fn majorants(&self, _ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        let mid = 0.5 * t_max;
        vec![
            MajorantSegment::new(0.0, mid, 2.0),
            MajorantSegment::new(mid, t_max, 1.9),
        ]
        .into_iter()
    }
}

/// The media of [`for_each_medium`].
const FIXED_MEDIA: usize = 5;

/// Calls `$body` once per medium of the statistical tests, with `$m` the medium, `$ray` and
/// `$t` the segment and `$name` its name.
macro_rules! for_each_medium {
    (|$name:ident, $m:ident, $ray:ident, $t:ident| $body:block) => {{
        {
            let ($name, $m, $ray, $t) = (
                "homogeneous k=2",
                Loosened::new(Homogeneous::new(1.0).unwrap(), 2.0).unwrap(),
                common::x_ray(),
                1.5f32,
            );
            $body
        }
        {
            let ($name, $m, $ray, $t) = ("sin2", common::fixed_sin2(), common::x_ray(), 1.0f32);
            $body
        }
        {
            let ($name, $m, $ray, $t) = (
                "voxel 16^3, majorant grid 4^3",
                common::fixed_voxel(),
                common::voxel_ray(),
                2.0f32,
            );
            $body
        }
        {
            let ($name, $m, $ray, $t) = (
                "split sin2 (control 1.5, residual 1.5)",
                Split::new(common::fixed_sin2(), 1.5, 1.5).unwrap(),
                common::x_ray(),
                1.0f32,
            );
            $body
        }
        {
            let ($name, $m, $ray, $t) = (
                "user medium, no lane override",
                Swirl,
                common::x_ray(),
                1.2f32,
            );
            $body
        }
    }};
}

/// `batch::estimate_stats`' summary as the moments of the value.
fn value_moments(s: &Stats) -> Moments {
    Moments {
        n: s.n,
        mean: s.mean,
        variance: s.variance,
    }
}

/// Every estimator of [`AnyEstimator::all`] through `batch::estimate_stats` (SIMD lanes
/// where the estimator has them) on one medium of each kind: a loosened homogeneous medium,
/// a procedural one, a voxel grid walked through its majorant grid, a split medium and a
/// user's medium without a lane-wise density.
#[test]
fn every_estimator_is_unbiased_through_the_batch_api() {
    let n = 100_000;
    let family = Family::new(
        "every estimator, batch API, fixed media",
        common::ALPHA,
        FIXED_MEDIA * AnyEstimator::COUNT,
    );
    for_each_medium!(|mname, m, ray, t| {
        let exact = reference::transmittance(&m, &ray, t, 1e-8).unwrap();
        let m = common::Erased::new(&m);
        for e in AnyEstimator::all() {
            let what = format!("{e} on {mname}");
            let s = batch::estimate_stats(&e, &m, &ray, t, n, common::seed_of(&what)).unwrap();
            assert_eq!(s.not_clean, 0, "{what}: {:?}", s.first_bad_status);
            assert_eq!(s.with_violations, 0, "{what}");
            let _ = family.mean(&what, &value_moments(&s), exact);
        }
    });
    family.finish();
}

/// `estimate_batch` walks each ray's segments in its own lane (the voxel grid's DDA through
/// its majorant grid), and is unbiased too.
#[test]
fn wavefronts_are_unbiased() {
    let (v, vr) = (common::fixed_voxel(), common::voxel_ray());
    let exact = reference::transmittance(&v, &vr, 2.0, 1e-8).unwrap();
    let v = common::Erased::new(&v);
    let rays = vec![vr; 100_000];
    let t = vec![2.0f32; rays.len()];
    let family = Family::new("wavefronts", common::ALPHA, AnyEstimator::COUNT);
    for e in AnyEstimator::all() {
        let what = format!("{e} wavefront through the voxel grid");
        let est = batch::estimate_batch(&e, &v, &rays, &t, common::seed_of(&what)).unwrap();
        let s = Stats::of(&est).unwrap();
        assert_eq!(s.not_clean, 0, "{what}: {:?}", s.first_bad_status);
        let _ = family.mean(&what, &value_moments(&s), exact);
    }
    family.finish();
}

// ---------------------------------------------------------------------------------------
// The power series and ray marching on fixed media that exercise their higher-order
// terms (linear ramps, one-point combs, a blob, a step, a hole, a control below the density,
// voxel grids), every variant of `common::marching::marching_variants` on both paths.

fn check_all_estimators<M: Medium>(
    family: &Family,
    label: &str,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: usize,
    seed: u64,
) {
    let exact = exact_t(medium, ray, t_max);
    check_all_estimators_against(family, label, medium, ray, t_max, n, seed, exact);
}

#[allow(clippy::too_many_arguments)]
/// Every variant of [`marching_variants`] on both paths against `exact`: one z-test each.
fn check_all_estimators_against<M: Medium>(
    family: &Family,
    label: &str,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: usize,
    seed: u64,
    exact: f64,
) {
    for path in Path::ALL {
        for (i, (name, e)) in marching_variants().into_iter().enumerate() {
            let s = sample_marching(path, &e, medium, ray, t_max, n, seed + i as u64);
            check_mean(
                family,
                &format!("{label}: {name} [{}]", path.name()),
                &s,
                exact,
            );
        }
    }
}

#[test]
fn unbiased_on_ramps() {
    let family = Family::new(
        "unbiased on ramps",
        ALPHA,
        5 * marching_variants().len() * Path::ALL.len(),
    );
    let ray = ray_x();
    check_all_estimators(&family, "mild ramp", &mild_ramp(), &ray, 1.0, 100_000, 10);
    check_all_estimators(&family, "steep ramp", &steep_ramp(), &ray, 1.0, 100_000, 20);
    check_all_estimators(
        &family,
        "steeper ramp",
        &steeper_ramp(),
        &ray,
        1.0,
        100_000,
        30,
    );
    // Past the box: the segments are clipped to it, so t_max = infinity is fine.
    check_all_estimators(
        &family,
        "steep ramp, t_max = inf",
        &steep_ramp(),
        &ray,
        f32::INFINITY,
        50_000,
        40,
    );
    // Half-way: the estimate over a part of the box.
    check_all_estimators(
        &family,
        "steep ramp, t_max = 0.6",
        &steep_ramp(),
        &ray,
        0.6,
        50_000,
        50,
    );
    family.finish();
}

#[test]
fn unbiased_on_blob_step_hole() {
    let family = Family::new(
        "unbiased on blob step hole",
        ALPHA,
        3 * marching_variants().len() * Path::ALL.len(),
    );
    let ray = ray_x();
    check_all_estimators(&family, "Gaussian blob", &blob(), &ray, 1.0, 100_000, 200);
    check_all_estimators(&family, "step", &marching::step(), &ray, 1.0, 100_000, 210);
    check_all_estimators(&family, "hole", &hole(), &ray, 1.0, 100_000, 220);
    family.finish();
}

/// A control (the majorant) that does not bound the density: the power series and ray
/// marching stay unbiased.
#[test]
fn unbiased_with_a_control_below_the_density() {
    let family = Family::new(
        "unbiased with a control below the density",
        ALPHA,
        2 * marching_variants().len() * Path::ALL.len(),
    );
    let ray = ray_x();
    let low = Loosened::new(steep_ramp(), 0.5).unwrap();
    check_all_estimators(
        &family,
        "ramp, control half its max",
        &low,
        &ray,
        1.0,
        100_000,
        300,
    );
    let low_blob = Loosened::new(blob(), 0.3).unwrap();
    check_all_estimators(
        &family,
        "blob, control 0.3 of its peak",
        &low_blob,
        &ray,
        1.0,
        100_000,
        310,
    );
    family.finish();
}

#[test]
fn unbiased_on_voxel_grids() {
    let family = Family::new(
        "unbiased on voxel grids",
        ALPHA,
        4 * marching_variants().len() * Path::ALL.len(),
    );
    let (ray, diag) = (ray_x(), diagonal_ray());
    let bumpy = bumpy_grid();
    assert!(
        bumpy.majorants(&diag, 2.0).count() > 16,
        "the diagonal ray crosses many cells"
    );
    // The piecewise-cubic reference agrees with adaptive quadrature on the smooth grid.
    let tau = reference::voxel_optical_depth(&bumpy, &diag, 2.0).unwrap();
    let quad = reference::optical_depth(&bumpy, &diag, 2.0, 1e-8).unwrap();
    assert!((tau - quad).abs() < 1e-6 * tau, "{tau} vs {quad}");
    check_all_estimators(&family, "bumpy grid", &bumpy, &ray, 1.0, 40_000, 400);
    check_all_estimators(
        &family,
        "bumpy grid, diagonal",
        &bumpy,
        &diag,
        2.0,
        40_000,
        410,
    );
    let spiky = spiky_grid();
    let exact = (-reference::voxel_optical_depth(&spiky, &ray, 1.0).unwrap()).exp();
    check_all_estimators_against(&family, "spiky grid", &spiky, &ray, 1.0, 30_000, 420, exact);
    let exact = (-reference::voxel_optical_depth(&spiky, &diag, 2.0).unwrap()).exp();
    let global = spiky.with_majorant_resolution([1, 1, 1]).unwrap();
    check_all_estimators_against(
        &family,
        "spiky grid, global majorant",
        &global,
        &diag,
        2.0,
        30_000,
        430,
        exact,
    );
    family.finish();
}

/// One-point combs (`M = 1`) on linear ramps: every `X_i` is a single uniform sample, so the
/// pivoted means of every order carry weight; the plain roulette takes `N >= 2` always.
/// A recurrence that skips a sample or divides by the roulette weight fails here.
#[test]
fn unbiased_ray_marching_with_one_point_combs() {
    let family = Family::new(
        "unbiased ray marching with one point combs",
        ALPHA,
        Path::ALL.len() * 3 * 2,
    );
    let ray = ray_x();
    let thin = Procedural::ramp(0.0, Vec3::new(4.0, 0.0, 0.0), Aabb::unit()).unwrap();
    for path in Path::ALL {
        // The third, with no sure order (K = 0), was biased (z = 565 on the ramp 0..4).
        for (i, e) in [
            UnbiasedRayMarching::default(),
            UnbiasedRayMarching::plain(),
            UnbiasedRayMarching::new(0.9, 0, 2.0).unwrap(),
        ]
        .into_iter()
        .enumerate()
        {
            let e = e.with_comb_size(1).unwrap();
            let seed = 100 + 10 * i as u64;
            let p = path.name();
            check_mean(
                &family,
                &format!("mild ramp M = 1 ({i}) [{p}]"),
                &sample_marching(path, &e, &mild_ramp(), &ray, 1.0, 400_000, seed),
                exact_t(&mild_ramp(), &ray, 1.0),
            );
            check_mean(
                &family,
                &format!("ramp 0..4 M = 1 ({i}) [{p}]"),
                &sample_marching(path, &e, &thin, &ray, 1.0, 400_000, seed + 1),
                exact_t(&thin, &ray, 1.0),
            );
        }
        // The plain roulette with M = 1 has exact lookups N + 1 >= 3.
        let e = UnbiasedRayMarching::plain().with_comb_size(1).unwrap();
        for est in estimates(path, &e, &mild_ramp(), &ray, 1.0, 1000, 7) {
            assert!(est.lookups >= 3, "{est:?} ({})", path.name());
        }
    }
    family.finish();
}
