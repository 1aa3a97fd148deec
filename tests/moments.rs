//! Second moments and costs against their exact values (Campbell's theorem; the closed forms
//! of `reference::homogeneous` and the quadratures of `reference`), and the closed forms
//! against each other and against the reference notes' numbers.
//!
//! A second moment is tested like a mean: the sample mean of `X^2` against the exact value,
//! with sigma from the sample variance of `X^2` (every estimator here has a finite fourth
//! moment). Also the exact moments of the power series and ray marching and the
//! distributions of their random orders (roulette survival, debiased levels) as
//! frequencies against probabilities. One Sidak family (`common::Family`, alpha 1e-3) per
//! `#[test]`.

mod common;
use common::marching::{
    Stats, bumpy_grid, check_frequency, check_mean, check_second_moment, check_survival,
    diagonal_ray, estimates, ray_x, sample as sample_marching, series_moments, steep_ramp, step,
    survival_tests,
};

use common::{ALPHA, CmfRoulette, Family, Moments, Path, Summary};
use nulltrack::TransmittanceEstimator;
use nulltrack::batch::{self, Stats as BatchStats};
use nulltrack::reference::{self, homogeneous as h};
use nulltrack::{
    Aabb, AnyEstimator, DebiasedRayMarching, DeltaTracking, Homogeneous, Loosened, Medium,
    NextFlightDeltaTracking, NextFlightRatioTracking, PowerSeriesCmf, PowerSeriesCumulative,
    Procedural, RatioDeltaTracking, RatioTracking, Ray, ResidualRatioTracking, Split, Status,
    UnbiasedRayMarching, Vec3, VoxelGrid,
};
use rand::{RngExt, SeedableRng};

/// Estimates per homogeneous case (cheap: a few lookups each).
const N_HOMOGENEOUS: usize = 1_000_000;
/// Estimates per heterogeneous case.
const N_HETEROGENEOUS: usize = 200_000;

/// z-tests of each test function (mean and second moment per case, plus lookups where
/// there is an exact expected cost), times the paths.
/// Ratio tracking: 5 homogeneous and 3 sin2 cases with lookups, the voxel grid without.
const Z_RATIO: usize = (5 * 3 + 3 * 3 + 2) * Path::ALL.len();
const Z_DELTA: usize = 3 * 3 * Path::ALL.len();
const Z_RESIDUAL: usize = 4 * 2 * Path::ALL.len();
const Z_NEXT_FLIGHT: usize = 6 * 2 * Path::ALL.len();
const Z_RATIO_DELTA: usize = 3 * 2 * Path::ALL.len();
const Z_BIASED: usize = 4 * Path::ALL.len();
const Z_LOOKUPS: usize = Path::ALL.len();
/// The p-series CMF: two definitions on three media, mean, second moment and lookups each.
const Z_POWER_SERIES_CMF: usize = 2 * 3 * 3 * Path::ALL.len();

/// What a case is tested against.
struct Exact {
    mean: f64,
    second: f64,
    lookups: Option<f64>,
}

/// Sample `est` on the case and z-test its mean, its second moment and, where given, its
/// mean lookups; failures are collected, the numbers printed.
#[allow(clippy::too_many_arguments)]
fn check<M: Medium>(
    family: &Family,
    failures: &mut Vec<String>,
    label: &str,
    est: AnyEstimator,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: usize,
    exact: Exact,
) -> Vec<Summary> {
    let mut out = Vec::new();
    for path in Path::ALL {
        let label = format!("{label} {} {}", common::label(&est), path.name());
        let s = common::sample(path, &est, medium, ray, t_max, n, common::seed_of(&label));
        assert_eq!(
            s.not_clean, 0,
            "{label}: first bad status {:?}",
            s.first_bad_status
        );
        let mut record = |r: Result<f64, String>| match r {
            Ok(z) => z,
            Err(e) => {
                failures.push(e);
                f64::NAN
            }
        };
        let zm = record(family.mean(&format!("{label} mean"), &s.value, exact.mean));
        let z2 = record(family.mean(&format!("{label} E[X^2]"), &s.square, exact.second));
        eprintln!(
            "{label}: E[X] {:.6} (exact {:.6}, z {zm:.2}); E[X^2] {:.6} (exact {:.6}, z {z2:.2}); n {n}",
            s.mean(),
            exact.mean,
            s.second_moment(),
            exact.second
        );
        if let Some(l) = exact.lookups {
            let zl = record(family.mean(&format!("{label} lookups"), &s.lookups, l));
            eprintln!(
                "{label}: lookups {:.5} (exact {l:.5}, z {zl:.2})",
                s.mean_lookups()
            );
        }
        out.push(s);
    }
    out
}

/// [`check`] on [`voxel_case`], whose exact second moment `second` gives by quadrature.
fn check_voxel(
    family: &Family,
    failures: &mut Vec<String>,
    est: AnyEstimator,
    second: fn(&VoxelGrid, &Ray, f32, f64) -> Result<f64, reference::ReferenceError>,
) {
    let (grid, ray, t_max) = voxel_case();
    let tol = common::quadrature_tol(&grid, &ray, t_max);
    let exact = Exact {
        mean: (-common::exact_depth(&grid, &ray, t_max)).exp(),
        second: second(&grid, &ray, t_max, tol).unwrap(),
        lookups: None,
    };
    let n = N_HETEROGENEOUS;
    check(
        family,
        failures,
        "voxel grid",
        est,
        &grid,
        &ray,
        t_max,
        n,
        exact,
    );
}

fn finish(family: &Family, failures: Vec<String>) {
    family.finish();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

fn x_axis() -> Ray {
    Ray::new(Vec3::ZERO, Vec3::X).unwrap()
}

/// A fixed random voxel grid over `[-1, 1]^3` with some empty voxels and a coarser majorant
/// grid, and a ray across it.
fn voxel_case() -> (VoxelGrid, Ray, f32) {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(common::seed_of("moments/voxel grid"));
    let res = [6, 5, 4];
    let data: Vec<f32> = (0..120)
        .map(|_| {
            if rng.random::<f32>() < 0.2 {
                0.0
            } else {
                2.0 * rng.random::<f32>()
            }
        })
        .collect();
    let bounds = Aabb::new(Vec3::splat(-1.0), Vec3::splat(1.0)).unwrap();
    let grid = VoxelGrid::new(res, bounds, data)
        .unwrap()
        .with_majorant_resolution([3, 2, 2])
        .unwrap();
    let ray = Ray::new(Vec3::new(-1.5, -0.8, -0.6), Vec3::new(1.0, 0.6, 0.45)).unwrap();
    (grid, ray, f32::INFINITY)
}

/// The sin2 medium of the reference notes, `0.5 + 2.5 sin^2(5 x)`, with majorant `majorant`.
fn sin2(majorant: f32) -> Procedural<nulltrack::medium::Sin2> {
    Procedural::sin2(0.5, 2.5, 5.0, majorant).unwrap()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn reference_formulas_agree_with_each_other() {
    // The reference notes' numbers, to their last printed digit (the notes truncate some:
    // 0.155857 is 0.1558577).
    let cases = [
        (h::ratio_second_moment(1.0, 2.0, 1.0), 0.223_130, 1e-6),
        (
            h::residual_second_moment(1.0, 0.5, 1.0, 1.0),
            0.173_774,
            1e-6,
        ),
        (
            h::next_flight_ratio_second_moment(1.0, 2.0, 1.0),
            0.155_857,
            1e-6,
        ),
        (
            h::next_flight_delta_second_moment(1.0, 2.0, 1.0),
            0.282_830,
            1e-6,
        ),
        (h::ratio_delta_moment(1.0, 2.0, 1.0, 0.1, 2), 0.223_18, 1e-5),
        (h::ratio_delta_moment(1.0, 2.0, 1.0, 0.3, 2), 0.227_31, 1e-5),
    ];
    for (got, want, tol) in cases {
        eprintln!("closed form {got:.8} vs the notes' {want}");
        assert!(close(got, want, tol), "{got} vs the notes' {want}");
    }
    for (mu, l) in [(1.0f64, 1.0f64), (0.3, 2.5), (2.0, 0.7)] {
        let t: f64 = (-mu * l).exp();
        // mubar = mu: ratio tracking is binary, E[X^2] = T.
        assert!(close(h::ratio_second_moment(mu, mu, l), t, 1e-15));
        // mubar = mu / 2: X = (-1)^N, E[X^2] = 1.
        assert!(close(h::ratio_second_moment(mu, mu / 2.0, l), 1.0, 1e-15));
        // Delta tracking: E[X^2] = T whatever the majorant.
        assert!(close(h::delta_second_moment(mu, 3.0 * mu, l), t, 1e-15));
        // Residual ratio tracking with control 0 is ratio tracking at the residual majorant.
        for mubar in [mu, 1.5 * mu, 4.0 * mu] {
            assert!(close(
                h::residual_second_moment(mu, 0.0, mubar, l),
                h::ratio_second_moment(mu, mubar, l),
                1e-15
            ));
        }
        // ... and with control mu it is exact: E[X^2] = T^2.
        assert!(close(
            h::residual_second_moment(mu, mu, 1.0, l),
            t * t,
            1e-15
        ));
        // With mubar = mu the first collision is real: both next-flight estimators are the
        // deterministic Tbar(a, b) = T, so E[X^2] = T^2.
        assert!(close(
            h::next_flight_ratio_second_moment(mu, mu, l),
            t * t,
            1e-12
        ));
        assert!(close(
            h::next_flight_delta_second_moment(mu, mu, l),
            t * t,
            1e-12
        ));
        // Next-flight ratio tracking in vacuum: 1.5 - 0.5 exp(-2 mubar L).
        for mubar in [0.5, 2.0, 7.0] {
            let want = 1.5 - 0.5 * (-2.0 * mubar * l).exp();
            assert!(close(
                h::next_flight_ratio_second_moment(0.0, mubar, l),
                want,
                1e-12
            ));
        }
        // Delta tracking's lookups: mubar L in vacuum, the majorant's depth times
        // (1 - T) / tau otherwise.
        assert!(close(h::delta_lookups(0.0, 2.0, l), 2.0 * l, 1e-15));
        assert!(close(h::delta_lookups(mu, mu, l), 1.0 - t, 1e-15));
        for mubar in [1.2 * mu, 2.0 * mu, 5.0 * mu] {
            // Ratio-then-delta is unbiased for every threshold: its first moment is T.
            for theta in [0.05, 0.1, 0.3, 0.9] {
                assert!(
                    close(h::ratio_delta_moment(mu, mubar, l, theta, 1), t, 1e-12),
                    "{mu} {mubar} {theta}"
                );
            }
            // A threshold above 1 switches at once: delta tracking, E[X^2] = T.
            assert!(close(h::ratio_delta_moment(mu, mubar, l, 1.5, 2), t, 1e-12));
            // A tiny threshold never matters more than theta^2: ratio tracking.
            assert!(close(
                h::ratio_delta_moment(mu, mubar, l, 1e-7, 2),
                h::ratio_second_moment(mu, mubar, l),
                1e-12
            ));
        }
    }
    // The general quadratures against the homogeneous closed forms.
    let ray = Ray::new(Vec3::new(0.3, -0.2, 0.1), Vec3::new(1.0, 1.0, 0.0)).unwrap();
    for (mu, k, l) in [(1.0f32, 2.0f32, 1.0f32), (0.4, 1.3, 3.0), (2.0, 0.5, 0.5)] {
        let m = Loosened::new(Homogeneous::new(mu).unwrap(), k).unwrap();
        let (mu, mubar) = (mu as f64, (mu * k) as f64);
        let q = reference::ratio_second_moment(&m, &ray, l, 1e-10).unwrap();
        assert!(
            close(q, h::ratio_second_moment(mu, mubar, l as f64), 1e-9),
            "{q}"
        );
        let split = Split::new(Homogeneous::new(mu as f32).unwrap(), 0.5, 1.0).unwrap();
        let q = reference::residual_second_moment(&split, &ray, l, 1e-10).unwrap();
        assert!(
            close(q, h::residual_second_moment(mu, 0.5, 1.0, l as f64), 1e-9),
            "{q}"
        );
    }
}

#[test]
fn ratio_tracking() {
    let family = Family::new("ratio tracking", ALPHA, Z_RATIO);
    let mut failures = Vec::new();
    let ray = x_axis();
    let est = AnyEstimator::Ratio(RatioTracking::default());
    let fog = Homogeneous::new(1.0).unwrap();
    // Homogeneous, mu = 1, L = 1: mubar = 2 is the notes' case; mubar = mu is binary;
    // mubar = mu / 2 gives X = (-1)^N and E[X^2] = 1; and looser majorants.
    for k in [2.0f32, 1.0, 0.5, 4.0, 16.0] {
        let m = Loosened::new(fog, k).unwrap();
        let mubar = k as f64;
        let exact = Exact {
            mean: (-1.0f64).exp(),
            second: h::ratio_second_moment(1.0, mubar, 1.0),
            // The walk stops at the first collision where mu == mubar.
            lookups: Some(if k == 1.0 {
                1.0 - (-1.0f64).exp()
            } else {
                mubar
            }),
        };
        let s = check(
            &family,
            &mut failures,
            &format!("homogeneous mu=1 mubar={mubar} L=1"),
            est,
            &m,
            &ray,
            1.0,
            N_HOMOGENEOUS,
            exact,
        );
        if k == 0.5 {
            // X = (-1)^N exactly.
            assert!(
                s.iter()
                    .all(|s| s.square.mean == 1.0 && s.square.variance == 0.0)
            );
        }
    }
    // sin2, bounded (majorant 3 and 4) and not bounded (majorant 0.7 * 3): Campbell's
    // theorem holds for any majorant.
    let t_sin2 = (-reference::optical_depth(&sin2(3.0), &ray, 1.0, 1e-10).unwrap()).exp();
    for (label, m) in [
        ("sin2 mubar=3", Loosened::new(sin2(3.0), 1.0).unwrap()),
        ("sin2 mubar=4", Loosened::new(sin2(4.0), 1.0).unwrap()),
        ("sin2 mubar=2.1", Loosened::new(sin2(3.0), 0.7).unwrap()),
    ] {
        let exact = Exact {
            mean: t_sin2,
            second: reference::ratio_second_moment(&m, &ray, 1.0, 1e-9).unwrap(),
            lookups: Some(common::majorant_depth(&m, &ray, 1.0)),
        };
        check(
            &family,
            &mut failures,
            label,
            est,
            &m,
            &ray,
            1.0,
            N_HETEROGENEOUS,
            exact,
        );
    }
    // A voxel grid: many majorant segments, vacuum cells.
    check_voxel(&family, &mut failures, est, reference::ratio_second_moment);
    finish(&family, failures);
}

#[test]
fn ratio_tracking_lookups_are_the_majorant_depth() {
    // Also z-tested above for the homogeneous and sin2 cases; here the voxel grid, whose
    // expected lookups are the majorant's optical depth summed over its segments. Its cells'
    // majorants are rounded up above their samples, so no collision zeroes the weight and
    // the walk never stops early: the lookups are Poisson(depth).
    let family = Family::new("ratio tracking lookups", ALPHA, Z_LOOKUPS);
    let (grid, ray, t_max) = voxel_case();
    let segments = grid.majorants(&ray, t_max).count();
    assert!(segments >= 4, "{segments} segments");
    let depth = common::majorant_depth(&grid, &ray, t_max);
    let mut failures = Vec::new();
    for path in Path::ALL {
        let label = format!("voxel grid ratio lookups {}", path.name());
        let est = AnyEstimator::Ratio(RatioTracking::default());
        let s = common::sample(
            path,
            &est,
            &grid,
            &ray,
            t_max,
            N_HETEROGENEOUS,
            common::seed_of(&label),
        );
        let z = family.mean(&label, &s.lookups, depth).unwrap_or_else(|e| {
            failures.push(e);
            f64::NAN
        });
        eprintln!(
            "{label}: lookups {:.4} (majorant depth {depth:.4} over {segments} segments, z {z:.2}), variance {:.4}",
            s.mean_lookups(),
            s.lookups.variance
        );
    }
    finish(&family, failures);
}

#[test]
fn delta_tracking() {
    let family = Family::new("delta tracking", ALPHA, Z_DELTA);
    let mut failures = Vec::new();
    let ray = x_axis();
    let est = AnyEstimator::Delta(DeltaTracking::default());
    for (mu, k, l) in [(1.0f32, 2.0f32, 1.0f32), (0.5, 8.0, 3.0), (2.0, 1.0, 0.6)] {
        let m = Loosened::new(Homogeneous::new(mu).unwrap(), k).unwrap();
        let (mu, mubar, l64) = (mu as f64, (mu * k) as f64, l as f64);
        let exact = Exact {
            mean: (-mu * l64).exp(),
            second: h::delta_second_moment(mu, mubar, l64),
            lookups: Some(h::delta_lookups(mu, mubar, l64)),
        };
        check(
            &family,
            &mut failures,
            &format!("homogeneous mu={mu} mubar={mubar} L={l}"),
            est,
            &m,
            &ray,
            l,
            N_HOMOGENEOUS,
            exact,
        );
    }
    finish(&family, failures);
}

#[test]
fn residual_ratio_tracking() {
    let family = Family::new("residual ratio tracking", ALPHA, Z_RESIDUAL);
    let mut failures = Vec::new();
    let ray = x_axis();
    let est = AnyEstimator::ResidualRatio(ResidualRatioTracking::default());
    // The notes' case: mu = 1, mu_c = 0.5, mubar_r = 1, L = 1.
    let split = Split::new(Homogeneous::new(1.0).unwrap(), 0.5, 1.0).unwrap();
    let exact = Exact {
        mean: (-1.0f64).exp(),
        second: h::residual_second_moment(1.0, 0.5, 1.0, 1.0),
        lookups: None,
    };
    check(
        &family,
        &mut failures,
        "homogeneous mu=1 mu_c=0.5 mubar_r=1 L=1",
        est,
        &split,
        &ray,
        1.0,
        N_HOMOGENEOUS,
        exact,
    );
    // A control above the density: factors 1 + 0.25/0.5 = 1.5 above 1, still unbiased.
    // (A residual majorant below |mu - mu_c| is unbiased too, see unbiased.rs, but its X^2
    // is too heavy-tailed for a z-test of the second moment.)
    let split = Split::new(Homogeneous::new(1.0).unwrap(), 1.25, 0.5).unwrap();
    let exact = Exact {
        mean: (-1.0f64).exp(),
        second: h::residual_second_moment(1.0, 1.25, 0.5, 1.0),
        lookups: None,
    };
    check(
        &family,
        &mut failures,
        "homogeneous mu=1 mu_c=1.25 mubar_r=0.5 L=1",
        est,
        &split,
        &ray,
        1.0,
        N_HOMOGENEOUS,
        exact,
    );
    // sin2 with its own control min(a, a + b) = 0.5, and a voxel grid with per-cell controls.
    let m = sin2(3.0);
    let exact = Exact {
        mean: (-reference::optical_depth(&m, &ray, 1.0, 1e-10).unwrap()).exp(),
        second: reference::residual_second_moment(&m, &ray, 1.0, 1e-9).unwrap(),
        lookups: None,
    };
    check(
        &family,
        &mut failures,
        "sin2",
        est,
        &m,
        &ray,
        1.0,
        N_HETEROGENEOUS,
        exact,
    );
    check_voxel(
        &family,
        &mut failures,
        est,
        reference::residual_second_moment,
    );
    finish(&family, failures);
}

#[test]
fn next_flight_tracking() {
    let family = Family::new("next-flight tracking", ALPHA, Z_NEXT_FLIGHT);
    let mut failures = Vec::new();
    let ray = x_axis();
    let ratio = AnyEstimator::NextFlightRatio(NextFlightRatioTracking::default());
    let delta = AnyEstimator::NextFlightDelta(NextFlightDeltaTracking::default());
    for (mu, k, l) in [(1.0f32, 2.0f32, 1.0f32), (0.5, 3.0, 2.0)] {
        let m = Loosened::new(Homogeneous::new(mu).unwrap(), k).unwrap();
        let (mu, mubar, l64) = (mu as f64, (mu * k) as f64, l as f64);
        let label = format!("homogeneous mu={mu} mubar={mubar} L={l}");
        let t = (-mu * l64).exp();
        let exact = Exact {
            mean: t,
            second: h::next_flight_ratio_second_moment(mu, mubar, l64),
            lookups: None,
        };
        check(
            &family,
            &mut failures,
            &label,
            ratio,
            &m,
            &ray,
            l,
            N_HOMOGENEOUS,
            exact,
        );
        let exact = Exact {
            mean: t,
            second: h::next_flight_delta_second_moment(mu, mubar, l64),
            lookups: None,
        };
        check(
            &family,
            &mut failures,
            &label,
            delta,
            &m,
            &ray,
            l,
            N_HOMOGENEOUS,
            exact,
        );
    }
    // Vacuum under a majorant of 2: not zero-variance, E[X^2] = 1.5 - 0.5 exp(-2 mubar L).
    let vacuum = Procedural::new(2.0, |_: Vec3| 0.0).unwrap();
    for (est, second) in [
        (ratio, 1.5 - 0.5 * (-4.0f64).exp()),
        (delta, 1.5 - 0.5 * (-4.0f64).exp()),
    ] {
        let exact = Exact {
            mean: 1.0,
            second,
            lookups: None,
        };
        check(
            &family,
            &mut failures,
            "vacuum mubar=2 L=1",
            est,
            &vacuum,
            &ray,
            1.0,
            N_HOMOGENEOUS,
            exact,
        );
    }
    finish(&family, failures);
}

#[test]
fn ratio_then_delta_tracking() {
    let family = Family::new("ratio-then-delta tracking", ALPHA, Z_RATIO_DELTA);
    let mut failures = Vec::new();
    let ray = x_axis();
    let m = Loosened::new(Homogeneous::new(1.0).unwrap(), 2.0).unwrap();
    // mu = 1, mubar = 2, L = 1 at the notes' thresholds, and mubar = 4 over L = 2.
    for (theta, k, l) in [(0.1f32, 2.0f32, 1.0f32), (0.3, 2.0, 1.0), (0.1, 4.0, 2.0)] {
        let m = if k == 2.0 {
            m
        } else {
            Loosened::new(Homogeneous::new(1.0).unwrap(), k).unwrap()
        };
        let est = AnyEstimator::RatioDelta(RatioDeltaTracking::new(theta).unwrap());
        let exact = Exact {
            mean: (-(l as f64)).exp(),
            second: h::ratio_delta_moment(1.0, k as f64, l as f64, theta as f64, 2),
            lookups: None,
        };
        check(
            &family,
            &mut failures,
            &format!("homogeneous mu=1 mubar={k} L={l}"),
            est,
            &m,
            &ray,
            l,
            N_HOMOGENEOUS,
            exact,
        );
    }
    finish(&family, failures);
}

#[test]
fn biased_variants_have_the_documented_means() {
    // Delta tracking and clamped ratio tracking under a majorant below the density have mean
    // exp(-integral min(mu, mubar)): the z-tests of this suite must see that bias.
    let family = Family::new("biased variants", ALPHA, Z_BIASED);
    let mut failures = Vec::new();
    let ray = x_axis();
    let m = Loosened::new(sin2(3.0), 0.6).unwrap();
    let tau = reference::optical_depth(&m, &ray, 1.0, 1e-10).unwrap();
    let clipped =
        reference::integrate_segments(&m, &ray, 1.0, 1e-8, |mu, s| mu.min(s.majorant as f64))
            .unwrap();
    for est in [
        AnyEstimator::Delta(DeltaTracking::default()),
        AnyEstimator::Ratio(RatioTracking::clamped()),
    ] {
        for (label, medium) in [
            ("homogeneous mu=1 mubar=0.5", None),
            ("sin2 mubar=1.8", Some(&m)),
        ] {
            for path in Path::ALL {
                let label = format!("{label} {} {}", common::label(&est), path.name());
                let (s, biased, exact) = match medium {
                    None => {
                        let fog = Loosened::new(Homogeneous::new(1.0).unwrap(), 0.5).unwrap();
                        let s = common::sample(
                            path,
                            &est,
                            &fog,
                            &ray,
                            1.0,
                            N_HETEROGENEOUS,
                            common::seed_of(&label),
                        );
                        (s, (-0.5f64).exp(), (-1.0f64).exp())
                    }
                    Some(m) => {
                        let s = common::sample(
                            path,
                            &est,
                            m,
                            &ray,
                            1.0,
                            N_HETEROGENEOUS,
                            common::seed_of(&label),
                        );
                        (s, (-clipped).exp(), (-tau).exp())
                    }
                };
                assert!(
                    s.majorant_violations > 0,
                    "{label}: the majorant does not bound the density"
                );
                if let Err(e) = family.mean(&label, &s.value, biased) {
                    failures.push(e);
                }
                // ... and far from the transmittance.
                let z = common::z_score(&s.value, exact);
                eprintln!(
                    "{label}: mean {:.5}, biased mean {biased:.5}, T {exact:.5}: z against T {z:.1}",
                    s.mean()
                );
                assert!(
                    z.abs() > 10.0 * family.threshold(),
                    "{label}: z against T is only {z}"
                );
            }
        }
    }
    finish(&family, failures);
}

/// The p-series CMF `e` (whose roulette `roulette` transcribes independently) on `medium`
/// over `[0, 1]` of `ray`: 1e6 estimates per path, mean, second moment and lookups z-tested
/// against the closed forms (`m1 = tau_c - tau`, `m2 = tau_c integral (mubar - mu)^2 / mubar`
/// by quadrature). Returns the closed-form variance and lookups and the scalar path's
/// measured ones.
fn check_cmf<M: Medium>(
    family: &Family,
    failures: &mut Vec<String>,
    label: &str,
    e: &PowerSeriesCmf,
    roulette: CmfRoulette,
    medium: &M,
    ray: &Ray,
) -> [f64; 4] {
    let tau_c = common::majorant_depth(medium, ray, 1.0);
    let tau = common::exact_depth(medium, ray, 1.0);
    let i2 = reference::integrate_segments(medium, ray, 1.0, 1e-10, |mu, s| {
        let m = s.majorant as f64;
        (m - mu).powi(2) / m
    })
    .unwrap();
    let (mean, second) = roulette.moments(tau_c, tau_c - tau, tau_c * i2);
    let lookups = roulette.lookups(tau_c);
    assert!(
        ((mean - (-tau).exp()) / mean).abs() < 1e-9,
        "{label}: the closed form sums to T"
    );
    let label = format!(
        "{label} power-series-cmf({}, +{})",
        e.quantile(),
        e.extra_sure_terms()
    );
    let mut measured = [0.0; 2];
    for path in Path::ALL {
        let label = format!("{label} {}", path.name());
        let s = common::sample(
            path,
            e,
            medium,
            ray,
            1.0,
            1_000_000,
            common::seed_of(&label),
        );
        assert_eq!(s.not_clean, 0, "{label}: {:?}", s.first_bad_status);
        for r in [
            family.mean(&format!("{label} mean"), &s.value, mean),
            family.mean(&format!("{label} E[X^2]"), &s.square, second),
            family.mean(&format!("{label} lookups"), &s.lookups, lookups),
        ] {
            if let Err(e) = r {
                failures.push(e);
            }
        }
        eprintln!(
            "{label}: variance {:.5e} (exact {:.5e}), lookups {:.4} (exact {lookups:.4})",
            s.variance(),
            second - mean * mean,
            s.mean_lookups()
        );
        if path == Path::Scalar {
            measured = [s.variance(), s.mean_lookups()];
        }
    }
    [second - mean * mean, lookups, measured[0], measured[1]]
}

/// Issue 15: the p-series CMF as the authors' harness defines it (the default, terms
/// `0..=Q+1` surely) against the literal reading of the paper's description (`0..=Q`, the
/// crate's former default), on a homogeneous medium (density 1, unit length) under
/// controls 4 and 16 times the density, where the sure terms are exact and all the
/// variance is the roulette's, and on a smooth ramp (2.5 to 7.5) under its maximum.
/// Both are z-tested against their closed forms; the ratios are printed
/// (`cargo test --release --test moments power_series_cmf -- --nocapture`).
#[test]
fn power_series_cmf_authors_and_literal_definitions() {
    let family = Family::new("p-series CMF", ALPHA, Z_POWER_SERIES_CMF);
    let mut failures = Vec::new();
    let ray = Ray::new(Vec3::new(0.0, 0.5, 0.5), Vec3::X).unwrap();
    let definitions = [
        (PowerSeriesCmf::default(), CmfRoulette::AUTHORS),
        (PowerSeriesCmf::new(0.99, 0).unwrap(), CmfRoulette::LITERAL),
    ];
    let fog = |k: f32| Loosened::new(Homogeneous::new(1.0).unwrap(), k).unwrap();
    let ramp = Procedural::ramp(2.5, Vec3::new(5.0, 0.0, 0.0), Aabb::unit()).unwrap();
    let mut rows = Vec::new();
    for (e, roulette) in definitions {
        rows.push([
            check_cmf(
                &family,
                &mut failures,
                "homogeneous 4x",
                &e,
                roulette,
                &fog(4.0),
                &ray,
            ),
            check_cmf(
                &family,
                &mut failures,
                "homogeneous 16x",
                &e,
                roulette,
                &fog(16.0),
                &ray,
            ),
            check_cmf(
                &family,
                &mut failures,
                "ramp 2.5..7.5",
                &e,
                roulette,
                &ramp,
                &ray,
            ),
        ]);
    }
    for (i, medium) in ["homogeneous 4x", "homogeneous 16x", "ramp 2.5..7.5"]
        .iter()
        .enumerate()
    {
        let (a, l) = (rows[0][i], rows[1][i]);
        eprintln!(
            "{medium}: literal / authors' variance {:.3} (measured {:.3}), lookups {:.4} (measured {:.4}), efficiency {:.3} (measured {:.3})",
            l[0] / a[0],
            l[2] / a[2],
            l[1] / a[1],
            l[3] / a[3],
            (a[0] * a[1]) / (l[0] * l[1]),
            (a[2] * a[3]) / (l[2] * l[3]),
        );
    }
    finish(&family, failures);
}

// ---------------------------------------------------------------------------------------
// Second moments through the batch API's own statistics (`batch::Stats::second_moment`
// and its variance), at the batch API's fixed media.

fn check_batch_second_moment(family: &Family, what: &str, s: &BatchStats, exact: f64) {
    let _ = family.mean(&format!("{what}: E[X^2]"), &square_moments(s), exact);
}

#[test]
fn second_moments_through_the_batch_api_statistics() {
    /// `N` estimates over `[0, t_max]` of `ray`, from the seed of the case `what`.
    fn stats<E: TransmittanceEstimator, M: Medium>(
        e: &E,
        m: &M,
        ray: &Ray,
        t_max: f32,
        what: &str,
    ) -> BatchStats {
        let m = common::Erased::new(m);
        batch::estimate_stats(e, &m, ray, t_max, N, common::seed_of(what)).unwrap()
    }
    const N: u64 = 200_000;
    let family = Family::new("second moments through the batch API", ALPHA, 9);
    let ray = x_axis();
    // mu = 1, mubar = 2, L = 1: the reference notes' closed forms.
    let fog = Loosened::new(Homogeneous::new(1.0).unwrap(), 2.0).unwrap();
    let cases: [(&str, f64, BatchStats); 5] = [
        (
            "ratio",
            h::ratio_second_moment(1.0, 2.0, 1.0),
            stats(&RatioTracking::default(), &fog, &ray, 1.0, "m2 ratio"),
        ),
        (
            "delta",
            h::delta_second_moment(1.0, 2.0, 1.0),
            stats(&DeltaTracking::default(), &fog, &ray, 1.0, "m2 delta"),
        ),
        (
            "next-flight ratio",
            h::next_flight_ratio_second_moment(1.0, 2.0, 1.0),
            stats(
                &NextFlightRatioTracking::default(),
                &fog,
                &ray,
                1.0,
                "m2 nfr",
            ),
        ),
        (
            "next-flight delta",
            h::next_flight_delta_second_moment(1.0, 2.0, 1.0),
            stats(
                &NextFlightDeltaTracking::default(),
                &fog,
                &ray,
                1.0,
                "m2 nfd",
            ),
        ),
        (
            "ratio-delta (0.1)",
            h::ratio_delta_moment(1.0, 2.0, 1.0, 0.1, 2),
            stats(&RatioDeltaTracking::default(), &fog, &ray, 1.0, "m2 rd"),
        ),
    ];
    for (name, exact, s) in &cases {
        check_batch_second_moment(
            &family,
            &format!("{name}, homogeneous mu 1 mubar 2"),
            s,
            *exact,
        );
    }
    // Residual ratio tracking with control 0.5 and residual majorant 1 (0.173774).
    let split = Split::new(Homogeneous::new(1.0).unwrap(), 0.5, 1.0).unwrap();
    check_batch_second_moment(
        &family,
        "residual, control 0.5, residual majorant 1",
        &stats(
            &ResidualRatioTracking::default(),
            &split,
            &ray,
            1.0,
            "m2 res",
        ),
        h::residual_second_moment(1.0, 0.5, 1.0, 1.0),
    );
    // Ratio tracking's second moment on inhomogeneous media, by quadrature.
    let m = Loosened::new(common::fixed_sin2(), 2.0).unwrap();
    check_batch_second_moment(
        &family,
        "ratio, sin2 k=2",
        &stats(&RatioTracking::default(), &m, &ray, 1.0, "m2 sin2"),
        reference::ratio_second_moment(&m, &ray, 1.0, 1e-8).unwrap(),
    );
    let (v, vr) = (common::fixed_voxel(), common::voxel_ray());
    check_batch_second_moment(
        &family,
        "ratio, voxel",
        &stats(&RatioTracking::default(), &v, &vr, 2.0, "m2 voxel"),
        reference::ratio_second_moment(&v, &vr, 2.0, 1e-8).unwrap(),
    );
    let sp = Split::new(common::fixed_sin2(), 1.5, 1.5).unwrap();
    check_batch_second_moment(
        &family,
        "residual, split sin2",
        &stats(
            &ResidualRatioTracking::default(),
            &sp,
            &ray,
            1.0,
            "m2 split",
        ),
        reference::residual_second_moment(&sp, &ray, 1.0, 1e-8).unwrap(),
    );
    family.finish();
}

/// `batch::Stats`' moments of the square of the value.
fn square_moments(s: &BatchStats) -> Moments {
    Moments {
        n: s.n,
        mean: s.second_moment,
        variance: s.second_moment_variance,
    }
}

// ---------------------------------------------------------------------------------------
// The power series and ray marching: exact moments (zero variance where the comb is
// exact, the CMF's closed-form second moment, the cumulative estimator's path, the debiased
// cut comb) and the distributions of their random orders (roulettes and levels).

/// Every estimate equals `T` to f32 precision when `mu / mubar` is constant along the ray.
#[test]
fn ray_marching_is_zero_variance_on_homogeneous_media() {
    let ray = ray_x();
    let plain = UnbiasedRayMarching::plain();
    let (urm, deb) = (
        UnbiasedRayMarching::default(),
        DebiasedRayMarching::default(),
    );
    let (urm_c, deb_c) = (urm.in_control_coordinate(), deb.in_control_coordinate());
    for path in Path::ALL {
        let mut seed = 500;
        for mu in [0.05f32, 1.0, 3.0, 12.0] {
            for t_max in [0.25f32, 1.0, 2.5] {
                for k in [1.0f32, 3.0, 0.5] {
                    let fog = Loosened::new(Homogeneous::new(mu).unwrap(), k).unwrap();
                    let exact = (-(mu as f64) * t_max as f64).exp();
                    seed += 1;
                    let all = [
                        estimates(path, &urm, &fog, &ray, t_max, 2000, seed),
                        estimates(path, &plain, &fog, &ray, t_max, 2000, seed),
                        estimates(path, &deb, &fog, &ray, t_max, 2000, seed),
                        estimates(path, &urm_c, &fog, &ray, t_max, 2000, seed),
                        estimates(path, &deb_c, &fog, &ray, t_max, 2000, seed),
                    ];
                    for (i, e) in all.iter().flatten().enumerate() {
                        assert!(
                            e.is_clean() && ((e.value as f64 - exact) / exact).abs() < 4e-6,
                            "mu {mu} t_max {t_max} k {k} #{i} ({}): {e:?} vs {exact}",
                            path.name()
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn power_series_cmf_second_moment_is_exact() {
    let ray = ray_x();
    type Case<'a> = (
        &'a str,
        Box<dyn Fn(Path, u64) -> (Stats, (f64, f64, f64)) + 'a>,
    );
    let cases: [Case; 4] = [
        (
            "steep ramp",
            Box::new(|path, seed| {
                let m = steep_ramp();
                (
                    sample_marching(
                        path,
                        &PowerSeriesCmf::default(),
                        &m,
                        &ray,
                        1.0,
                        200_000,
                        seed,
                    ),
                    series_moments(&m, &ray, 1.0),
                )
            }),
        ),
        (
            "ramp, control below",
            Box::new(|path, seed| {
                let m = Loosened::new(steep_ramp(), 0.5).unwrap();
                (
                    sample_marching(
                        path,
                        &PowerSeriesCmf::default(),
                        &m,
                        &ray,
                        1.0,
                        200_000,
                        seed,
                    ),
                    series_moments(&m, &ray, 1.0),
                )
            }),
        ),
        (
            "step",
            Box::new(|path, seed| {
                let m = step();
                (
                    sample_marching(
                        path,
                        &PowerSeriesCmf::default(),
                        &m,
                        &ray,
                        1.0,
                        200_000,
                        seed,
                    ),
                    series_moments(&m, &ray, 1.0),
                )
            }),
        ),
        (
            "bumpy grid, diagonal",
            Box::new(|path, seed| {
                // The grid's own 16^3 cells, explicitly: as read it gives the power series
                // those cells at 16 times their bounds (`SegmentUse::PowerSeries`), a control
                // depth of hundreds whose exact moments (`m1^k` to order 500) overflow `f64` in
                // `CmfRoulette::moments`; this case is about many segments along the ray.
                let m = bumpy_grid().with_majorant_resolution([16, 16, 16]).unwrap();
                let diag = diagonal_ray();
                (
                    sample_marching(
                        path,
                        &PowerSeriesCmf::default(),
                        &m,
                        &diag,
                        2.0,
                        40_000,
                        seed,
                    ),
                    series_moments(&m, &diag, 2.0),
                )
            }),
        ),
    ];
    let family = Family::new(
        "power series CMF second moment",
        ALPHA,
        Path::ALL.len() * cases.len() * 2,
    );
    for path in Path::ALL {
        for (i, (label, run)) in cases.iter().enumerate() {
            let (s, (tau_c, m1, m2)) = run(path, 600 + i as u64);
            let (mean, second) = CmfRoulette::AUTHORS.moments(tau_c, m1, m2);
            assert!(
                ((mean - (-(tau_c - m1)).exp()) / mean).abs() < 1e-9,
                "{label}: the series sums to T"
            );
            let label = format!("{label} [{}]", path.name());
            check_mean(&family, &label, &s, mean);
            check_second_moment(&family, &label, &s, second);
        }
    }
    family.finish();
    // The closed forms on the steep ramp: m1 = 5, m2 = 100/3.
    let (tau_c, m1, m2) = series_moments(&steep_ramp(), &ray, 1.0);
    assert!(
        (tau_c - 10.0).abs() < 1e-9 && (m1 - 5.0).abs() < 1e-9 && (m2 - 100.0 / 3.0).abs() < 1e-5
    );
}

/// The cumulative estimator on a homogeneous medium: `X` is a constant, so the path of
/// weights `W_k = W_{k-1} (X/k) / a_k` with `a_k = min(1, |W_{k-1} X / k|)` is deterministic
/// and only the stopping order `N` is random, `P(N >= k) = prod a_j`; lookups are `N + 1`.
/// Returns `(P(N >= k), V_k = e^-tau_c sum_{j<=k} W_j)` for `k = 0..`.
fn cumulative_path(tau_c: f64, x: f64) -> Vec<(f64, f64)> {
    let (mut w, mut surv, mut sum) = (1.0f64, 1.0f64, 1.0f64);
    let mut path = vec![(1.0, (-tau_c).exp())];
    for k in 1..2000 {
        let f = x / k as f64;
        let a = (w * f).abs().min(1.0);
        surv *= a;
        if surv < 1e-40 {
            break;
        }
        w *= f / a;
        sum += w;
        path.push((surv, sum * (-tau_c).exp()));
    }
    path
}

#[test]
fn power_series_cumulative_moments_and_roulette_are_exact_on_homogeneous_media() {
    let ray = ray_x();
    let n = 300_000u64;
    // Each case with its path of weights, and the orders whose P(N >= k) is tested: where
    // the probability is neither 0 nor 1 and enough draws reach it.
    let cases: Vec<_> = [
        (1.0f32, 2.0f32, 1.0f32),
        (1.0, 0.5, 1.0),
        (2.0, 1.2, 1.5),
        (0.4, 3.0, 1.0),
        (3.0, 0.8, 1.0),
    ]
    .into_iter()
    .map(|(mu, k, l)| {
        let fog = Loosened::new(Homogeneous::new(mu).unwrap(), k).unwrap();
        let seg = fog.majorants(&ray, l).next().unwrap();
        let tau_c = seg.majorant as f64 * l as f64;
        let x = tau_c * (1.0 - mu as f64 * (1.0 / seg.majorant as f64));
        let path = cumulative_path(tau_c, x);
        let tested: Vec<usize> = (1..path.len())
            .filter(|&kk| path[kk].0 < 1.0 && path[kk].0 * n as f64 > 20.0)
            .collect();
        ((mu, k, l), fog, path, tested)
    })
    .collect();
    let planned: usize = cases.iter().map(|c| 2 + c.3.len()).sum::<usize>() * Path::ALL.len();
    let family = Family::new("power series cumulative, homogeneous", ALPHA, planned);
    for (i, ((mu, k, l), fog, path, tested)) in cases.iter().enumerate() {
        let (mu, k, l) = (*mu, *k, *l);
        let p_eq = |n: usize| path[n].0 - path.get(n + 1).map_or(0.0, |p| p.0);
        let mean: f64 = (0..path.len()).map(|n| p_eq(n) * path[n].1).sum();
        let second: f64 = (0..path.len()).map(|n| p_eq(n) * path[n].1.powi(2)).sum();
        let exact = (-(mu as f64) * l as f64).exp();
        assert!(
            ((mean - exact) / exact).abs() < 1e-6,
            "case {i}: the path's mean is T"
        );

        for way in Path::ALL {
            let e = PowerSeriesCumulative::default();
            let (mut s, mut orders) = (Stats::default(), vec![0u64; path.len() + 2]);
            for e in estimates(way, &e, fog, &ray, l, n as usize, 700 + i as u64) {
                assert!(e.is_clean());
                s.push(e.value as f64, e.lookups);
                orders[(e.lookups as usize - 1).min(path.len() + 1)] += 1;
            }
            let label = format!("cumulative, mu {mu}, k {k}, l {l} [{}]", way.name());
            check_mean(&family, &label, &s, exact);
            check_second_moment(&family, &label, &s, second);
            // The roulette: P(N >= k) against the path's product of acceptances.
            for &kk in tested {
                let hits: u64 = orders[kk..].iter().sum();
                check_frequency(
                    &family,
                    &format!("{label}: P(N >= {kk})"),
                    hits,
                    n,
                    path[kk].0,
                );
            }
        }
    }
    family.finish();
}

/// Debiased ray marching's mean is exactly that of the finest comb of the cut,
/// `B_{2^L k} = T sinh(a)/a`, `a = beta l^2 / (2 * 2^L k)`, on a linear ramp; the biased
/// base estimator (`L = 0`) is told apart from `T`.
#[test]
fn debiased_ray_marching_mean_is_the_cut_comb_mean() {
    let (ray, ramp) = (ray_x(), steep_ramp());
    let exact = (-5.0f64).exp();
    let b = |n: f64| {
        let a = 10.0 / (2.0 * n);
        exact * a.sinh() / a
    };
    assert_eq!(DebiasedRayMarching::default().base_samples(10.0), 10);
    let cases = [
        (DebiasedRayMarching::new(0.1, 0).unwrap(), 10.0),
        (DebiasedRayMarching::new(0.1, 1).unwrap(), 20.0),
        (DebiasedRayMarching::new(0.1, 2).unwrap(), 40.0),
        (DebiasedRayMarching::default(), 160.0),
        (DebiasedRayMarching::new(0.5, 3).unwrap(), 80.0),
        (
            DebiasedRayMarching::new(0.3, 2)
                .unwrap()
                .with_base_samples(3)
                .unwrap(),
            12.0,
        ),
    ];
    // Each case's mean against its cut comb's, and the base estimator's against T.
    let family = Family::new(
        "debiased ray marching, cut comb means",
        ALPHA,
        Path::ALL.len() * (cases.len() + 1),
    );
    for path in Path::ALL {
        for (i, (e, finest)) in cases.iter().enumerate() {
            let s = sample_marching(path, e, &ramp, &ray, 1.0, 400_000, 800 + i as u64);
            check_mean(
                &family,
                &format!("debiased {e:?} [{}]", path.name()),
                &s,
                b(*finest),
            );
            if i == 0 {
                let z = (s.mean - exact) / s.se();
                let _ = family.check_significant(
                    &format!("plain ray marching's bias is visible [{}]", path.name()),
                    z.abs(),
                    || format!("z = {z}"),
                );
            }
        }
    }
    family.finish();
}

/// `N` of unbiased ray marching from its cost on a homogeneous medium with `M = 1`.
fn urm_orders(path: Path, e: &UnbiasedRayMarching, n: u64, seed: u64) -> Vec<u64> {
    let fog = Homogeneous::new(1.0).unwrap();
    let e = e.with_comb_size(1).unwrap();
    let mut counts = vec![0u64; 80];
    for est in estimates(path, &e, &fog, &ray_x(), 1.0, n as usize, seed) {
        assert_eq!(est.status, Status::Complete);
        counts[est.lookups as usize - 1] += 1;
    }
    counts
}

fn factorial(k: u32) -> f64 {
    (1..=k).map(|j| j as f64).product()
}

#[test]
fn unbiased_ray_marching_roulette_probabilities() {
    let n = 1_000_000;
    let aggressive = UnbiasedRayMarching::default();
    let plain = UnbiasedRayMarching::plain();
    // K = 0: the zero draw's 1 - p_z is the only p_z factor (it once applied twice).
    let no_sure = UnbiasedRayMarching::new(0.9, 0, 2.0).unwrap();
    type Formula = Box<dyn Fn(u32) -> f64>;
    let cases: [(&str, UnbiasedRayMarching, u64, Formula); 4] = [
        (
            "aggressive",
            aggressive,
            900,
            Box::new(|k| 0.1 * 2f64.powi(k as i32 - 1) / factorial(k)),
        ),
        (
            "plain",
            plain,
            901,
            Box::new(|k| {
                if k <= 2 {
                    1.0
                } else {
                    2f64.powi(k as i32 - 1) / factorial(k)
                }
            }),
        ),
        (
            "p_z 0.5, K 1, c 3",
            UnbiasedRayMarching::new(0.5, 1, 3.0).unwrap(),
            902,
            Box::new(|k| 0.5 * (2..=k).map(|j| (3.0 / j as f64).min(1.0)).product::<f64>()),
        ),
        (
            "p_z 0.9, K 0, c 2",
            no_sure,
            903,
            Box::new(|k| 0.1 * (1..=k).map(|j| (2.0 / j as f64).min(1.0)).product::<f64>()),
        ),
    ];
    // The estimator's own survival is the formula (p_z is an f32: 1 - 0.9f32 is 0.1 to 6e-8).
    for (label, e, _, formula) in &cases {
        for k in 1..20 {
            let (got, want) = (e.order_survival(k), formula(k));
            assert!(
                (got - want).abs() <= 1e-6 * want,
                "{label}: P(N >= {k}) = {got}, not {want}"
            );
        }
    }
    // `urm_orders` counts orders up to 80.
    let planned: usize = cases
        .iter()
        .map(|(_, _, _, f)| survival_tests(80, n, f))
        .sum::<usize>()
        * Path::ALL.len();
    let family = Family::new("unbiased ray marching roulette", ALPHA, planned);
    for (label, e, seed, formula) in &cases {
        for path in Path::ALL {
            let label = format!("{label} [{}]", path.name());
            check_survival(&family, &label, &urm_orders(path, e, n, *seed), n, formula);
        }
    }
    family.finish();

    // Expected orders and comb sizes against the reference's numbers.
    assert!((plain.expected_order() - 3.194_528).abs() < 1e-5);
    assert!((aggressive.expected_order() - 0.319_452_8).abs() < 1e-6);
    // N_CMF(5) = 13, M = round(13 / 1.3195) = 10; N_CMF(1) = 5, M = 4; N_CMF(0.01) = 1.
    assert_eq!(aggressive.comb_size(5.0), 10);
    assert_eq!(aggressive.comb_size(1.0), 4);
    assert_eq!(aggressive.comb_size(0.01), 1);
    assert_eq!(plain.comb_size(5.0), 3);
    assert_eq!(aggressive.comb_size(1e30), 1 << 16);
}

#[test]
fn power_series_cmf_roulette_probabilities() {
    let cmf = PowerSeriesCmf::default();
    let authors = CmfRoulette::AUTHORS;
    assert_eq!(cmf.order_survival(1e6, u64::MAX), 0.0);
    // Past 2e8 steps if the product had to reach 0 through the subnormals.
    assert_eq!(cmf.order_survival(1e8, u64::MAX), 0.0);
    assert_eq!(cmf.order_survival(f64::INFINITY, u64::MAX), 1.0);
    for bad in [0.0, -1.0, f64::NAN] {
        assert_eq!(cmf.order_survival(bad, 0), 1.0);
        assert_eq!(cmf.order_survival(bad, u64::MAX), 0.0);
    }
    let n = 400_000u64;
    let taus = [0.005f64, 0.7, 4.0, 10.0];
    // A control twice the density: X = tau_c / 2 is never 0, so the lookups are N.
    let fog = |tau: f64| Loosened::new(Homogeneous::new(tau as f32 / 2.0).unwrap(), 2.0).unwrap();
    let control = |tau: f64| fog(tau).majorants(&ray_x(), 1.0).next().unwrap().majorant as f64;
    // The counts below go up to 200 lookups.
    let planned: usize = taus
        .iter()
        .map(|&tau| survival_tests(200, n, |k| authors.survival(control(tau), k as u64)))
        .sum::<usize>()
        * Path::ALL.len();
    let family = Family::new("power series CMF roulette", ALPHA, planned);
    for (i, tau) in taus.into_iter().enumerate() {
        // The authors' sure terms: 0..=Q+1.
        assert_eq!(cmf.quantile_order(tau), authors.quantile_order(tau));
        assert_eq!(
            cmf.deterministic_order(tau),
            authors.quantile_order(tau) + 1
        );
        for k in 0..40 {
            let (a, b) = (cmf.order_survival(tau, k), authors.survival(tau, k));
            assert!((a - b).abs() <= 1e-14 * b, "tau {tau} k {k}");
        }
        // Far orders end at the product's underflow instead of iterating up to k.
        assert_eq!(cmf.order_survival(tau, u64::MAX), 0.0);
        let (fog, tau_c) = (fog(tau), control(tau));
        for path in Path::ALL {
            let mut counts = vec![0u64; 200];
            for e in estimates(path, &cmf, &fog, &ray_x(), 1.0, n as usize, 1000 + i as u64) {
                counts[e.lookups as usize] += 1;
            }
            let label = format!("CMF tau_c {tau} [{}]", path.name());
            check_survival(&family, &label, &counts, n, |k| {
                authors.survival(tau_c, k as u64)
            });
        }
    }
    family.finish();
    // Large depths use the normal approximation of the quantile, still near it.
    let k = cmf.quantile_order(10_000.0);
    assert!((10_232..=10_236).contains(&k), "{k}");
}

#[test]
fn debiased_ray_marching_level_probabilities() {
    let n = 1_000_000u64;
    let fog = Homogeneous::new(1.0).unwrap();
    let cases = [
        DebiasedRayMarching::default(),
        DebiasedRayMarching::new(0.4, 6).unwrap(),
    ];
    // P(J = j) for every level j up to the cut.
    let planned: usize = cases
        .iter()
        .map(|e| e.max_level() as usize + 1)
        .sum::<usize>()
        * Path::ALL.len();
    let family = Family::new("debiased ray marching levels", ALPHA, planned);
    for (i, e) in cases.into_iter().enumerate() {
        let e = e.with_base_samples(1).unwrap();
        for path in Path::ALL {
            let mut counts = [0u64; 17];
            for est in estimates(path, &e, &fog, &ray_x(), 1.0, n as usize, 1100 + i as u64) {
                assert!(est.lookups.is_power_of_two());
                counts[est.lookups.trailing_zeros() as usize] += 1;
            }
            let q = e.q() as f64;
            for j in 0..=e.max_level() {
                let p = if j < e.max_level() {
                    (1.0 - q) * q.powi(j as i32)
                } else {
                    q.powi(j as i32)
                };
                assert!((e.level_probability(j) - p).abs() < 1e-12);
                let label = format!("{e:?}: P(J = {j}) [{}]", path.name());
                check_frequency(&family, &label, counts[j as usize], n, p);
            }
            assert_eq!(counts[e.max_level() as usize + 1..].iter().sum::<u64>(), 0);
        }
    }
    family.finish();
    // Cycles' defaults: 0.9 * 0.1^j, the tail 1e-4 at the cut.
    let d = DebiasedRayMarching::default();
    assert!(
        (d.level_probability(0) - 0.9).abs() < 1e-7
            && (d.level_probability(4) - 1e-4).abs() < 1e-10
    );
    assert_eq!(
        (
            d.base_samples(0.2),
            d.base_samples(7.4),
            d.base_samples(1e9)
        ),
        (1, 7, 1024)
    );
}
