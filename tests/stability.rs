//! Where the methods themselves fail, and bad input: every case of the README's
//! "what happens when" table has a test here.
//!
//! Statistical checks are two-sided z-tests with sigma from the sample variance and a fixed
//! seed per case, in one Sidak family (`common::family::Family`, alpha 1e-3) per `#[test]`.

use nulltrack::reference::{self, integrate_segments};
use nulltrack::*;
use rand::SeedableRng;
use rand_pcg::Pcg64;

mod common;
use common::marching::{
    self, check_frequency, check_mean, estimates, marching_estimators, mild_ramp, ray_x, steep_ramp,
};

use common::family::Family;
use common::{ALPHA, Path};

fn x_ray() -> Ray {
    Ray::new(Vec3::ZERO, Vec3::X).unwrap()
}

struct Sample {
    mean: f64,
    se: f64,
    lookups: f64,
    estimates: Vec<Estimate>,
}

fn sample<E: TransmittanceEstimator, M: Medium>(
    e: &E,
    m: &M,
    ray: &Ray,
    t_max: f32,
    n: usize,
    seed: u64,
) -> Sample {
    let mut rng = Pcg64::seed_from_u64(seed);
    let estimates: Vec<Estimate> = (0..n)
        .map(|_| e.estimate(m, ray, t_max, &mut rng))
        .collect();
    let mean = estimates.iter().map(|x| x.value as f64).sum::<f64>() / n as f64;
    let var = estimates
        .iter()
        .map(|x| (x.value as f64 - mean).powi(2))
        .sum::<f64>()
        / (n - 1) as f64;
    let lookups = estimates.iter().map(|x| x.lookups as f64).sum::<f64>() / n as f64;
    Sample {
        mean,
        se: (var / n as f64).sqrt(),
        lookups,
        estimates,
    }
}

/// z-test of `s`'s mean against `exact` in `family` (a zero-variance sample must be within
/// 1e-6 of it).
fn assert_mean(family: &Family, s: &Sample, exact: f64, what: &str) {
    let z = if s.se > 0.0 {
        (s.mean - exact) / s.se
    } else if (s.mean - exact).abs() < 1e-6 {
        0.0
    } else {
        f64::INFINITY
    };
    let _ = family.check(what, z, || {
        format!("mean {} vs exact {exact}, se {:.2e}", s.mean, s.se)
    });
}

// ---- A majorant that does not bound the density ----

#[test]
fn non_bounding_majorant_biases_delta_family_and_not_ratio_family() {
    let family = Family::new(
        "non bounding majorant biases delta family and not ratio family",
        ALPHA,
        4,
    );
    // mu = 1 on [0, 1] with majorant 0.5: the delta family's mean is exp(-integral min(mu,
    // mubar)) = exp(-0.5); the ratio family stays at exp(-1).
    let m = Loosened::new(Homogeneous::new(1.0).unwrap(), 0.5).unwrap();
    let ray = x_ray();
    let n = 200_000;
    let biased = (-0.5f64).exp();
    let exact = (-1.0f64).exp();

    let delta = sample(&DeltaTracking::default(), &m, &ray, 1.0, n, 1);
    assert_mean(&family, &delta, biased, "delta, k = 0.5");
    assert!(
        delta
            .estimates
            .iter()
            .all(|e| e.majorant_violations == e.lookups)
    );
    assert!(delta.estimates.iter().any(|e| e.majorant_violations > 0));

    // Next-flight delta: every collision is real, so X = Tbar(0, 1) = exp(-0.5) exactly.
    let nfd = sample(&NextFlightDeltaTracking::default(), &m, &ray, 1.0, 1000, 2);
    assert!(
        nfd.estimates
            .iter()
            .all(|e| (e.value as f64 - biased).abs() < 1e-6)
    );

    let ratio = sample(&RatioTracking::default(), &m, &ray, 1.0, n, 3);
    assert_mean(&family, &ratio, exact, "ratio, k = 0.5");
    assert!(
        ratio.estimates.iter().any(|e| e.value < 0.0),
        "negative weights expected"
    );
    // Pure ratio tracking's rate need not bound (SegmentUse::AnyRate): a density above it
    // is no violation, and none is counted.
    let violations: u64 = ratio
        .estimates
        .iter()
        .map(|e| e.majorant_violations as u64)
        .sum();
    assert_eq!(violations, 0);

    let nfr = sample(&NextFlightRatioTracking::default(), &m, &ray, 1.0, n, 4);
    assert_mean(&family, &nfr, exact, "next-flight ratio, k = 0.5");

    // The explicit biased option: pbrt-v4's clamp of r at 0 gives exp(-integral min).
    let clamped = sample(&RatioTracking::clamped(), &m, &ray, 1.0, n, 5);
    assert_mean(&family, &clamped, biased, "clamped ratio, k = 0.5");
    family.finish();
}

#[test]
fn partly_violated_majorant_gives_the_closed_form_bias() {
    let family = Family::new(
        "partly violated majorant gives the closed form bias",
        ALPHA,
        3,
    );
    // sin2 with a = 0.5, b = 2.5 peaks at 3; a majorant of 2 is violated on part of the ray.
    let m = Procedural::new(2.0, |p: Vec3| 0.5 + 2.5 * (5.0 * p.x).sin().powi(2)).unwrap();
    let ray = x_ray();
    let min_depth =
        integrate_segments(&m, &ray, 1.0, 1e-10, |mu, s| mu.min(s.majorant as f64)).unwrap();
    let delta = sample(&DeltaTracking::default(), &m, &ray, 1.0, 200_000, 6);
    assert_mean(
        &family,
        &delta,
        (-min_depth).exp(),
        "delta, sin2 under majorant 2",
    );
    let exact = reference::transmittance(&m, &ray, 1.0, 1e-10).unwrap();
    let ratio = sample(&RatioTracking::default(), &m, &ray, 1.0, 200_000, 7);
    assert_mean(&family, &ratio, exact, "ratio, sin2 under majorant 2");
    let clamped = sample(&RatioTracking::clamped(), &m, &ray, 1.0, 200_000, 8);
    assert_mean(
        &family,
        &clamped,
        (-min_depth).exp(),
        "clamped ratio, sin2 under majorant 2",
    );
    family.finish();
}

// ---- Degenerate densities and majorants ----

#[test]
fn density_equal_to_majorant_makes_ratio_tracking_binary() {
    let family = Family::new(
        "density equal to majorant makes ratio tracking binary",
        ALPHA,
        1,
    );
    let m = Homogeneous::new(1.0).unwrap();
    let s = sample(&RatioTracking::default(), &m, &x_ray(), 1.0, 200_000, 9);
    assert!(s.estimates.iter().all(|e| e.value == 0.0 || e.value == 1.0));
    assert!(
        s.estimates.iter().all(|e| e.lookups <= 1),
        "the walk ends at w = 0"
    );
    assert_mean(&family, &s, (-1.0f64).exp(), "ratio, density = majorant");
    family.finish();
}

#[test]
fn zero_density_is_transparent_for_every_estimator() {
    let m = Procedural::new(3.0, |_: Vec3| 0.0).unwrap();
    let ray = x_ray();
    // The next-flight estimators and the power series are unbiased but not exact in vacuum
    // (a random number of terms of `X = tau_c` sums to 1 only in mean): their means are
    // tested; every other estimator gives exactly 1.
    let exact = |e: &AnyEstimator| {
        !matches!(
            e,
            AnyEstimator::NextFlightDelta(_)
                | AnyEstimator::NextFlightRatio(_)
                | AnyEstimator::PowerSeriesCumulative(_)
                | AnyEstimator::PowerSeriesCmf(_)
        )
    };
    let inexact = AnyEstimator::all().iter().filter(|e| !exact(e)).count();
    let family = Family::new("zero density is transparent", ALPHA, inexact);
    for (i, e) in AnyEstimator::all().into_iter().enumerate() {
        let one = e.estimate(&m, &ray, 2.0, &mut Pcg64::seed_from_u64(10));
        assert_eq!(one.status, Status::Complete, "{e}");
        if exact(&e) {
            assert_eq!(one.value, 1.0, "{e}");
        } else {
            let s = sample(&e, &m, &ray, 2.0, 100_000, 17 + i as u64);
            assert_mean(&family, &s, 1.0, &format!("{e} in vacuum"));
        }
    }
    family.finish();
}

#[test]
fn zero_majorant_segment_is_vacuum_with_no_lookup() {
    let m = Procedural::new(0.0, |_: Vec3| 0.0).unwrap();
    let ray = x_ray();
    for_each_estimator(|name, run| {
        for t_max in [1.0, 1e30, f32::INFINITY] {
            let e = run(&m, &ray, t_max, 11);
            assert_eq!(
                (e.value, e.lookups, e.collisions),
                (1.0, 0, 0),
                "{name} {t_max}"
            );
        }
    });
}

/// Runs `f` with every estimator of [`AnyEstimator::all`] and its name, behind one closure
/// signature: `run(medium, ray, t_max, seed)` is one estimate from `Pcg64` seeded with `seed`.
#[allow(clippy::type_complexity)]
fn for_each_estimator<M: Medium>(mut f: impl FnMut(&str, &dyn Fn(&M, &Ray, f32, u64) -> Estimate)) {
    for e in AnyEstimator::all() {
        f(e.name(), &|m, ray, t, seed| {
            e.estimate(m, ray, t, &mut Pcg64::seed_from_u64(seed))
        });
    }
}

// ---- Very thick media ----

#[test]
fn thick_media_give_finite_values_and_bounded_cost_where_expected() {
    let ray = x_ray();
    for tau in [50.0f32, 200.0, 1000.0] {
        let m = Loosened::new(Homogeneous::new(tau).unwrap(), 2.0).unwrap();
        let n = 2000;
        let mut lookups = Vec::new();
        for_each_estimator(|name, run| {
            let mut total = 0u64;
            for i in 0..n {
                let e = run(&m, &ray, 1.0, 1000 + i);
                assert!(e.value.is_finite(), "{name} tau {tau}");
                assert_eq!(e.status, Status::Complete, "{name} tau {tau}");
                total += e.lookups as u64;
            }
            lookups.push((name.to_string(), total as f64 / n as f64));
        });
        eprintln!("tau {tau}, k = 2: mean lookups {lookups:?}");
        let get = |n: &str| lookups.iter().find(|(m, _)| m == n).unwrap().1;
        // Delta tracking stops at the first real collision: 2 lookups on average at k = 2.
        assert!(get("delta") < 2.5, "delta {}", get("delta"));
        // Ratio-then-delta: 4 ratio steps (0.5^4 < 0.1), then 2 delta steps on average.
        assert!(
            get("ratio-delta") < 7.0,
            "ratio-delta {}",
            get("ratio-delta")
        );
        // Ratio tracking pays the majorant's optical depth (2 tau) until its weight 0.5^n
        // falls below f32::MIN_POSITIVE = 2^-126 at n = 127 and the walk ends.
        let ratio = get("ratio");
        let expected = (2.0 * tau as f64).min(127.0);
        assert!(
            (ratio - expected).abs() < 5.0,
            "ratio {ratio}, expected about {expected}"
        );
    }
}

// ---- Infinite t_max ----

#[test]
fn infinite_t_max_is_clipped_to_the_medium_bounds() {
    let family = Family::new("infinite t max is clipped to the medium bounds", ALPHA, 1);
    let bounds = Aabb::new(Vec3::new(1.0, -1.0, -1.0), Vec3::new(3.0, 1.0, 1.0)).unwrap();
    let m = Procedural::new(2.0, |p: Vec3| 0.5 + 0.25 * p.x)
        .unwrap()
        .within(bounds);
    let ray = x_ray();
    for_each_estimator(|name, run| {
        for seed in 0..200 {
            let a = run(&m, &ray, f32::INFINITY, seed);
            let b = run(&m, &ray, 3.0, seed);
            assert_eq!(a, b, "{name}: t_max = inf must equal the box exit");
        }
    });
    let exact = reference::transmittance(&m, &ray, f32::INFINITY, 1e-10).unwrap();
    let s = sample(
        &RatioTracking::default(),
        &m,
        &ray,
        f32::INFINITY,
        100_000,
        12,
    );
    assert_mean(&family, &s, exact, "ratio, t_max = inf through a box");
    family.finish();
}

#[test]
fn unbounded_homogeneous_medium_gives_zero_in_finite_time() {
    let ray = x_ray();
    // The trackers walk to T = 0 in finite time; the power series and ray marching sample
    // points uniformly over the ray, which an infinite ray does not allow: they report the
    // ray's t_max, at no cost.
    let marching: Vec<AnyEstimator> = marching_estimators().collect();
    for k in [1.0f32, 2.0, 16.0] {
        let m = Loosened::new(Homogeneous::new(0.3).unwrap(), k).unwrap();
        for e in AnyEstimator::all() {
            for seed in 0..100 {
                let x = e.estimate(&m, &ray, f32::INFINITY, &mut Pcg64::seed_from_u64(seed));
                if marching.contains(&e) {
                    assert_eq!(
                        (x.status, x.value, x.lookups),
                        (Status::InvalidInput(InputError::InvalidTMax), 0.0, 0),
                        "{e} k {k}"
                    );
                } else {
                    assert_eq!((x.status, x.value), (Status::Complete, 0.0), "{e} k {k}");
                }
            }
        }
    }
    let vacuum = Homogeneous::new(0.0).unwrap();
    for_each_estimator(|name, run| {
        assert_eq!(run(&vacuum, &ray, f32::INFINITY, 0).value, 1.0, "{name}")
    });
}

// ---- Long rays in f32 ----

#[test]
fn a_segment_far_along_the_ray_is_walked_at_its_own_resolution() {
    let family = Family::new(
        "a segment far along the ray is walked at its own resolution",
        ALPHA,
        1,
    );
    // The box starts at t = 1e7, where the spacing of f32 is 1: t += dt would round away
    // every step of a dense medium; the driver measures distances from the segment's start.
    let bounds = Aabb::new(Vec3::new(1e7, -1.0, -1.0), Vec3::new(1e7 + 1.0, 1.0, 1.0)).unwrap();
    let m = Loosened::new(
        Procedural::new(3.0, |_: Vec3| 3.0).unwrap().within(bounds),
        4.0,
    )
    .unwrap();
    let s = sample(
        &RatioTracking::default(),
        &m,
        &x_ray(),
        f32::INFINITY,
        100_000,
        13,
    );
    assert_mean(
        &family,
        &s,
        (-3.0f64).exp(),
        "ratio through a box at t = 1e7",
    );
    assert!((s.lookups - 12.0).abs() < 0.1, "lookups {}", s.lookups);
    family.finish();
}

/// A generator that draws the largest word every time: the longest flight there is.
struct Largest;

impl rand::TryRng for Largest {
    type Error = core::convert::Infallible;
    fn try_next_u32(&mut self) -> Result<u32, Self::Error> {
        Ok(u32::MAX)
    }
    fn try_next_u64(&mut self) -> Result<u64, Self::Error> {
        Ok(u64::MAX)
    }
    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Self::Error> {
        dst.fill(u8::MAX);
        Ok(())
    }
}

#[test]
fn the_longest_flight_crosses_a_segment_of_majorant_depth_20() {
    // With the flight's survival drawn from 24 bits alone, no flight exceeded 16.6 / rate,
    // so under a tight majorant of depth 20 delta and ratio tracking always returned 0
    // (T = 2e-9). The last cell's refinement reaches 22.2 / rate.
    let fog = Homogeneous::new(20.0).unwrap();
    for (name, e) in [
        (
            "delta",
            DeltaTracking::default().estimate(&fog, &x_ray(), 1.0, &mut Largest),
        ),
        (
            "ratio",
            RatioTracking::default().estimate(&fog, &x_ray(), 1.0, &mut Largest),
        ),
    ] {
        assert_eq!((e.value, e.collisions), (1.0, 0), "{name}: {e:?}");
    }
    // 23 is beyond it: the flight stops inside and, the density equal to the majorant,
    // the walk returns 0.
    let thick = Homogeneous::new(23.0).unwrap();
    let e = DeltaTracking::default().estimate(&thick, &x_ray(), 1.0, &mut Largest);
    assert_eq!((e.value, e.collisions), (0.0, 1), "{e:?}");
}

#[test]
fn a_walk_that_cannot_finish_reports_its_budget() {
    // 1e9 expected collisions over a segment whose f32 distances stall near 1e6: the walk
    // would never end; it stops at its budget and says so.
    let m = Procedural::new(1e3, |_: Vec3| 0.0).unwrap();
    let e = DeltaTracking::new()
        .with_max_collisions(100_000)
        .unwrap()
        .estimate(&m, &x_ray(), 1e6, &mut Pcg64::seed_from_u64(14));
    assert_eq!(e.status, Status::BudgetExhausted);
    assert_eq!(e.collisions, 100_000);
    assert!(!e.is_clean());
    let e = NextFlightRatioTracking::new()
        .with_max_collisions(1000)
        .unwrap()
        .estimate(&m, &x_ray(), 1e6, &mut Pcg64::seed_from_u64(15));
    assert_eq!(e.status, Status::BudgetExhausted);
}

#[test]
fn exploding_ratio_weights_report_overflow() {
    // Majorant 0.01 under density 1: r = -99 at each of about 100 collisions; 99^100
    // overflows f32. Reported as Overflow, never as a silent infinity.
    let m = Loosened::new(Homogeneous::new(1.0).unwrap(), 0.01).unwrap();
    let mut rng = Pcg64::seed_from_u64(16);
    let statuses: Vec<Status> = (0..50)
        .map(|_| {
            RatioTracking::default()
                .estimate(&m, &x_ray(), 1e4, &mut rng)
                .status
        })
        .collect();
    assert!(
        statuses.iter().all(|s| *s == Status::Overflow),
        "{statuses:?}"
    );
}

// ---- Bad input ----

#[test]
fn bad_rays_are_typed_errors() {
    let nan = f32::NAN;
    let inf = f32::INFINITY;
    let cases = [
        (
            Vec3::new(nan, 0.0, 0.0),
            Vec3::X,
            InputError::NonFiniteOrigin,
        ),
        (
            Vec3::new(0.0, inf, 0.0),
            Vec3::X,
            InputError::NonFiniteOrigin,
        ),
        (
            Vec3::ZERO,
            Vec3::new(0.0, 0.0, nan),
            InputError::NonFiniteDirection,
        ),
        (
            Vec3::ZERO,
            Vec3::new(-inf, 0.0, 0.0),
            InputError::NonFiniteDirection,
        ),
        (Vec3::ZERO, Vec3::ZERO, InputError::ZeroDirection),
    ];
    for (o, d, want) in cases {
        assert_eq!(Ray::new(o, d), Err(want), "Ray::new({o}, {d})");
    }
    // A usable direction is normalised, whatever its length.
    for d in [
        Vec3::splat(1e30),
        Vec3::splat(1e-30),
        Vec3::new(f32::from_bits(1), 0.0, 0.0),
        Vec3::new(0.0, 0.0, 2.0),
        Vec3::new(1e-3, -2e-3, 5e-4),
        Vec3::new(3.0, 4.0, 0.0),
    ] {
        let ray = Ray::new(Vec3::ONE, d).unwrap();
        assert!((ray.dir().length() - 1.0).abs() < 1e-6, "{d}");
        // Normalised in f64, where neither 1e30^2 overflows nor a subnormal^2 underflows.
        assert!(
            (ray.dir() - d.as_dvec3().normalize().as_vec3()).length() < 1e-6,
            "{d}"
        );
        assert_eq!(ray.origin(), Vec3::ONE);
    }
    // A direction too short to normalise in f32 is still normalised.
    let tiny = Ray::new(Vec3::ZERO, Vec3::new(1e-40, 0.0, 0.0)).unwrap();
    assert_eq!(tiny.dir(), Vec3::X);
    let r = Ray::new(Vec3::ZERO, Vec3::new(3.0, 4.0, 0.0)).unwrap();
    assert_eq!(r.at(5.0), Vec3::new(3.0, 4.0, 0.0));
}

#[test]
fn bad_t_max_and_curve_distances_are_reported_not_walked() {
    let m = Homogeneous::new(1.0).unwrap();
    let ray = x_ray();
    for_each_estimator(|name, run| {
        for t in [f32::NAN, -1.0, f32::NEG_INFINITY] {
            let e = run(&m, &ray, t, 0);
            assert_eq!(
                e.status,
                Status::InvalidInput(InputError::InvalidTMax),
                "{name}"
            );
            assert_eq!((e.value, e.lookups, e.collisions), (0.0, 0, 0), "{name}");
        }
    });
    // Unsorted, NaN, out-of-range or negative distances, or an output of another length.
    let mut out = [0.0f32; 3];
    let mut rng = Pcg64::seed_from_u64(0);
    let bad: [&[f32]; 5] = [
        &[0.5, 0.2, 0.9],
        &[0.1, f32::NAN, 0.9],
        &[0.1, 0.2, 1.5],
        &[-0.1, 0.2, 0.9],
        &[0.1, 0.2],
    ];
    for e in AnyEstimator::all() {
        for d in bad {
            let c = e.estimate_curve(&m, &ray, 1.0, d, &mut out[..3], &mut rng);
            assert_eq!(
                c.status,
                Status::InvalidInput(InputError::InvalidCurveDistances),
                "{e} {d:?}"
            );
            assert_eq!((c.value, c.lookups, c.collisions), (0.0, 0, 0), "{e} {d:?}");
        }
    }
    // The exact answers reject the same inputs.
    for t_max in [f32::NAN, -1.0] {
        assert_eq!(
            reference::transmittance(&m, &ray, t_max, 1e-9),
            Err(reference::ReferenceError::InvalidInput)
        );
    }
    for tol in [0.0, f64::NAN] {
        assert_eq!(
            reference::transmittance(&m, &ray, 1.0, tol),
            Err(reference::ReferenceError::InvalidInput)
        );
    }
}

#[test]
fn constructors_reject_bad_parameters() {
    for x in [f32::NAN, f32::INFINITY, -1.0] {
        assert!(Homogeneous::new(x).is_err(), "{x}");
        assert!(Procedural::new(x, |_: Vec3| 0.0).is_err(), "{x}");
        assert!(
            Procedural::new(1.0, |_: Vec3| 0.0)
                .unwrap()
                .with_control(x)
                .is_err(),
            "{x}"
        );
        assert!(
            Split::new(Homogeneous::new(1.0).unwrap(), x, 1.0).is_err(),
            "{x}"
        );
        assert!(
            Split::new(Homogeneous::new(1.0).unwrap(), 1.0, x).is_err(),
            "{x}"
        );
        assert!(
            Loosened::new(Homogeneous::new(1.0).unwrap(), x).is_err(),
            "{x}"
        );
        assert!(Procedural::gaussian(Vec3::ZERO, x, 1.0).is_err(), "{x}");
        assert!(Procedural::gaussian(Vec3::ZERO, 1.0, x).is_err(), "{x}");
        assert!(Procedural::step(0.0, 1.0, x, 1.0).is_err(), "{x}");
        assert!(RatioDeltaTracking::new(x).is_err(), "{x}");
    }
    assert!(Loosened::new(Homogeneous::new(1.0).unwrap(), 0.0).is_err());
    // A residual majorant of 0 would hide the density from residual ratio tracking.
    assert!(Split::new(Homogeneous::new(1.0).unwrap(), 0.5, 0.0).is_err());
    assert!(
        Procedural::sin2(-1.0, 0.5, 1.0, 10.0).is_err(),
        "negative density"
    );
    assert!(Procedural::sin2(1.0, -2.0, 1.0, 10.0).is_err(), "a + b < 0");
    assert!(matches!(
        Procedural::sin2(0.5, 2.5, 5.0, 2.0),
        Err(ParamError::MajorantTooLow { .. })
    ));
    assert!(Procedural::sin2(0.5, f32::NAN, 5.0, 3.0).is_err());
    assert_eq!(
        Procedural::step(1.0, 1.0, 1.0, 1.0).err(),
        Some(ParamError::NotGreater {
            name: "x1",
            value: 1.0,
            than: "x0",
            bound: 1.0
        }),
        "empty slab"
    );
    assert!(Procedural::ramp(f32::NAN, Vec3::X, Aabb::unit()).is_err());
    assert!(Procedural::ramp(0.0, Vec3::splat(f32::INFINITY), Aabb::unit()).is_err());
    assert_eq!(
        RatioDeltaTracking::new(1.5).err(),
        Some(ParamError::NotInUnitInterval {
            name: "threshold",
            value: 1.5,
            interval: nulltrack::error::UnitInterval::Closed
        })
    );
    let no_budget = Some(ParamError::CountTooSmall {
        name: "max_collisions",
        value: 0,
        min: 1,
    });
    assert_eq!(DeltaTracking::new().with_max_collisions(0).err(), no_budget);
    assert_eq!(RatioTracking::new().with_max_collisions(0).err(), no_budget);
    assert_eq!(
        RatioDeltaTracking::default().with_max_collisions(0).err(),
        no_budget
    );
    for (lo, hi) in [
        (Vec3::ONE, Vec3::ZERO),
        (Vec3::ZERO, Vec3::new(1.0, 0.0, 1.0)),
        (Vec3::NAN, Vec3::ONE),
        (Vec3::ZERO, Vec3::splat(f32::INFINITY)),
    ] {
        assert_eq!(
            Aabb::new(lo, hi),
            Err(ParamError::InvalidBounds),
            "{lo} {hi}"
        );
    }
}

#[test]
fn a_user_density_returning_nan_or_negative_is_reported_not_propagated() {
    let m = Procedural::new(2.0, |p: Vec3| {
        if p.x > 0.7 {
            f32::NAN
        } else if p.x > 0.5 {
            -1.0
        } else {
            1.0
        }
    })
    .unwrap();
    let ray = x_ray();
    let mut saw_invalid = 0;
    for_each_estimator(|name, run| {
        for seed in 0..500 {
            let e = run(&m, &ray, 1.0, seed);
            assert!(e.value.is_finite(), "{name}");
            if e.invalid_densities > 0 {
                saw_invalid += 1;
                assert!(!e.is_clean(), "{name}");
            }
        }
    });
    assert!(saw_invalid > 100);
}

#[test]
fn a_user_segment_that_is_invalid_ends_the_walk_with_a_status() {
    struct Broken(MajorantSegment);
    impl Medium for Broken {
        type Majorants<'a> = std::array::IntoIter<MajorantSegment, 2>;
        fn density(&self, _p: Vec3) -> f32 {
            0.5
        }
        fn majorants(&self, _ray: &Ray, _t_max: f32) -> Self::Majorants<'_> {
            [MajorantSegment::new(0.0, 0.5, 1.0), self.0].into_iter()
        }
    }
    let ray = x_ray();
    for seg in [
        MajorantSegment::new(0.5, 1.0, f32::NAN),
        MajorantSegment::new(0.5, 1.0, -1.0),
        MajorantSegment::new(0.5, 1.0, f32::INFINITY),
        MajorantSegment::new(0.2, 1.0, 1.0), // overlaps the first
        MajorantSegment::new(0.9, 0.6, 1.0), // inverted
        MajorantSegment::new(f32::NAN, 1.0, 1.0),
        MajorantSegment::new(0.5, 1.0, 1.0).with_control(f32::NAN),
    ] {
        for_each_estimator(|name, run| {
            let e = run(&Broken(seg), &ray, 1.0, 3);
            assert_eq!(e.status, Status::InvalidMedium, "{name} {seg:?}");
            assert!(e.value.is_finite());
        });
    }
}

// ---------------------------------------------------------------------------------------
// The power series and ray marching: lost precision, bad input, caps, parameters.

#[test]
fn power_series_cumulative_reports_lost_precision() {
    let family = Family::new(
        "power series cumulative reports lost precision",
        ALPHA,
        Path::ALL.len(),
    );
    // tau_c = 1 against tau = mu: X = 1 - mu, the sure terms (1 - mu)^k / k! alternate and
    // grow to about e^(mu - 1) / sqrt(2 pi mu). At mu = 30 and 40 their f64 sum loses T
    // entirely (the estimates were garbage of magnitude 0.01 to 0.1 with T = 1e-13 and
    // 4e-18); at mu = 10 it keeps it to 1e-11 and the estimator stays unbiased.
    let n = 20_000;
    let control = |mu: f32| Loosened::new(Homogeneous::new(mu).unwrap(), 1.0 / mu).unwrap();
    for path in Path::ALL {
        for mu in [30.0f32, 40.0] {
            let all = estimates(
                path,
                &PowerSeriesCumulative::default(),
                &control(mu),
                &ray_x(),
                1.0,
                n,
                1900,
            );
            let stats = batch::Stats::of(&all).unwrap();
            assert_eq!(
                (stats.precision_lost, stats.complete()),
                (n as u64, 0),
                "mu {mu} [{}]",
                path.name()
            );
            assert!(all.iter().all(|e| e.value.is_finite() && !e.is_clean()));
            // The CMF's terms grow to its last one, which dominates the sum: no cancellation.
            let cmf = estimates(
                path,
                &PowerSeriesCmf::default(),
                &control(mu),
                &ray_x(),
                1.0,
                n,
                1901,
            );
            assert!(
                cmf.iter().all(|e| e.status != Status::PrecisionLost),
                "CMF mu {mu} [{}]",
                path.name()
            );
        }
        // A thick control below the density: the CMF's sure terms (some 85) reach past
        // tau - tau_c = 16, peak near it and cancel; every estimate says so.
        let cmf = estimates(
            path,
            &PowerSeriesCmf::default(),
            &Loosened::new(Homogeneous::new(80.0).unwrap(), 0.8).unwrap(),
            &ray_x(),
            1.0,
            2000,
            1903,
        );
        let stats = batch::Stats::of(&cmf).unwrap();
        assert_eq!(
            stats.precision_lost,
            2000,
            "CMF control 64 [{}]",
            path.name()
        );
        let s = marching::sample(
            path,
            &PowerSeriesCumulative::default(),
            &control(10.0),
            &ray_x(),
            1.0,
            100_000,
            1902,
        );
        check_mean(
            &family,
            &format!("cumulative, control 1 under density 10 [{}]", path.name()),
            &s,
            (-10.0f64).exp(),
        );
    }
    family.finish();
}

/// A medium with an invalid segment.
struct Broken;
impl Medium for Broken {
    type Majorants<'a> = std::vec::IntoIter<MajorantSegment>;
    fn density(&self, _p: Vec3) -> f32 {
        1.0
    }
    fn majorants(&self, _ray: &Ray, _t_max: f32) -> Self::Majorants<'_> {
        vec![
            MajorantSegment::new(0.0, 0.5, 1.0),
            MajorantSegment::new(0.2, 1.0, f32::NAN),
        ]
        .into_iter()
    }
}

/// A medium whose density is NaN on half the ray.
struct Nan;
impl Medium for Nan {
    type Majorants<'a> = std::option::IntoIter<MajorantSegment>;
    fn density(&self, p: Vec3) -> f32 {
        if p.x < 0.5 { f32::NAN } else { 1.0 }
    }
    fn majorants(&self, _ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        Some(MajorantSegment::new(0.0, t_max, 2.0)).into_iter()
    }
}

/// One estimate of every estimator of `common::marching::marching_estimators`.
fn all_estimates<M: Medium>(medium: &M, ray: &Ray, t_max: f32, rng: &mut Pcg64) -> Vec<Estimate> {
    marching_estimators()
        .map(|e| e.estimate(medium, ray, t_max, rng))
        .collect()
}

#[test]
fn bad_input_is_reported_not_propagated() {
    let ray = ray_x();
    let mut rng = Pcg64::seed_from_u64(1400);
    let invalid = Estimate {
        value: 0.0,
        lookups: 0,
        collisions: 0,
        majorant_violations: 0,
        invalid_densities: 0,
        status: Status::InvalidInput(InputError::InvalidTMax),
    };
    for t_max in [f32::NAN, -1.0, f32::NEG_INFINITY] {
        for e in all_estimates(&steep_ramp(), &ray, t_max, &mut rng) {
            assert_eq!(e, invalid, "t_max {t_max}");
        }
    }
    // An unbounded medium over an infinite ray: no uniform sampling exists; reported, at
    // no cost, never a hang.
    for e in all_estimates(
        &Homogeneous::new(1.0).unwrap(),
        &ray,
        f32::INFINITY,
        &mut rng,
    ) {
        assert_eq!(e, invalid);
    }
    // Vacuum forever, or a ray of length 0: exactly 1 at no cost.
    for (m, t) in [
        (Homogeneous::new(0.0).unwrap(), f32::INFINITY),
        (Homogeneous::new(5.0).unwrap(), 0.0),
    ] {
        for e in all_estimates(&m, &ray, t, &mut rng) {
            assert_eq!((e.value, e.lookups, e.status), (1.0, 0, Status::Complete));
        }
    }
    // An invalid segment.
    for e in all_estimates(&Broken, &ray, 1.0, &mut rng) {
        assert_eq!((e.status, e.lookups), (Status::InvalidMedium, 0));
    }
    // NaN densities are counted and taken as 0.
    for e in all_estimates(&Nan, &ray, 1.0, &mut rng) {
        assert!(e.value.is_finite() && e.status == Status::Complete, "{e:?}");
        assert!(e.invalid_densities <= e.lookups);
    }
    let mut nan_seen = 0;
    for _ in 0..200 {
        nan_seen += all_estimates(&Nan, &ray, 1.0, &mut rng)
            .iter()
            .map(|e| e.invalid_densities)
            .sum::<u32>();
    }
    assert!(nan_seen > 0);
    // Curve distances: bad_t_max_and_curve_distances_are_reported_not_walked, for every
    // estimator.
}

#[test]
fn caps_are_reported_as_budget_exhausted() {
    let family = Family::new(
        "caps are reported as budget exhausted",
        ALPHA,
        Path::ALL.len(),
    );
    let ray = ray_x();
    let mut rng = Pcg64::seed_from_u64(1500);
    // URM: the plain roulette capped at its guaranteed order 2 goes past it with
    // probability P(N >= 3) = 2/3.
    let capped = UnbiasedRayMarching::plain()
        .with_max_order(2)
        .unwrap()
        .with_comb_size(1)
        .unwrap();
    let n = 30_000;
    for path in Path::ALL {
        let hits = estimates(path, &capped, &mild_ramp(), &ray, 1.0, n, 1500)
            .iter()
            .filter(|e| {
                assert!(e.lookups == 3 && e.value.is_finite());
                e.status == Status::BudgetExhausted
            })
            .count();
        let label = format!("URM cap 2 [{}]", path.name());
        check_frequency(&family, &label, hits as u64, n as u64, 2.0 / 3.0);
    }
    // The power series with a cap of 5 samples where both take more terms surely: a control
    // twice a homogeneous density 5, X = 5, W_k = 5^k / k! >= 1 up to k = 10, and a
    // Poisson(10) quantile of 18.
    let fog = Loosened::new(Homogeneous::new(5.0).unwrap(), 2.0).unwrap();
    for e in [
        PowerSeriesCumulative::new()
            .with_max_order(5)
            .unwrap()
            .estimate(&fog, &ray, 1.0, &mut rng),
        PowerSeriesCmf::default()
            .with_max_order(5)
            .unwrap()
            .estimate(&fog, &ray, 1.0, &mut rng),
    ] {
        assert_eq!((e.status, e.lookups), (Status::BudgetExhausted, 5));
    }
    // A huge control depth: the comb sizes are capped, the CMF's order hits its cap.
    let dense = Procedural::ramp(1e30, Vec3::ZERO, Aabb::unit()).unwrap();
    let e = UnbiasedRayMarching::default().estimate(&dense, &ray, 1.0, &mut rng);
    assert!(e.status == Status::Complete && e.value == 0.0 && e.lookups % (1 << 16) == 0);
    let e = DebiasedRayMarching::default().estimate(&dense, &ray, 1.0, &mut rng);
    assert!(e.status == Status::Complete && e.value == 0.0 && e.lookups <= 16 * 1024);
    // (With the density at the majorant the first sample ends the series, exactly.)
    let e = PowerSeriesCmf::default().estimate(&dense, &ray, 1.0, &mut rng);
    assert_eq!((e.status, e.lookups, e.value), (Status::Complete, 1, 0.0));
    let loose = Loosened::new(dense, 2.0).unwrap();
    let e = PowerSeriesCmf::default()
        .with_max_order(1000)
        .unwrap()
        .estimate(&loose, &ray, 1.0, &mut rng);
    assert_eq!((e.status, e.lookups), (Status::BudgetExhausted, 1000));
    family.finish();
}

#[test]
fn parameters_are_validated() {
    use nulltrack::error::UnitInterval;
    let unit = |name: &'static str, value: f64, interval| ParamError::NotInUnitInterval {
        name,
        value,
        interval,
    };
    let small =
        |name: &'static str, value: u64, min: u64| ParamError::CountTooSmall { name, value, min };
    let large =
        |name: &'static str, value: u64, max: u64| ParamError::CountTooLarge { name, value, max };
    let positive = |value: f64| ParamError::NotPositive { name: "c", value };
    let cases: Vec<(Result<(), ParamError>, ParamError)> = vec![
        (
            UnbiasedRayMarching::new(1.0, 2, 2.0).map(|_| ()),
            unit("p_z", 1.0, UnitInterval::RightOpen),
        ),
        (
            UnbiasedRayMarching::new(-0.1, 2, 2.0).map(|_| ()),
            unit("p_z", -0.1f32 as f64, UnitInterval::RightOpen),
        ),
        (
            UnbiasedRayMarching::new(0.9, 2, 0.0).map(|_| ()),
            positive(0.0),
        ),
        (
            UnbiasedRayMarching::new(0.9, 2, f32::INFINITY).map(|_| ()),
            positive(f64::INFINITY),
        ),
        (
            UnbiasedRayMarching::new(0.9, 40, 2.0).map(|_| ()),
            large("k", 40, 32),
        ),
        (
            UnbiasedRayMarching::default().with_comb_size(0).map(|_| ()),
            small("comb_size", 0, 1),
        ),
        (
            UnbiasedRayMarching::default()
                .with_max_comb_size((1 << 24) + 1)
                .map(|_| ()),
            large("max_comb_size", (1 << 24) + 1, 1 << 24),
        ),
        (
            UnbiasedRayMarching::default().with_max_order(1).map(|_| ()),
            small("max_order", 1, 2),
        ),
        (
            UnbiasedRayMarching::default()
                .with_max_order(65)
                .map(|_| ()),
            large("max_order", 65, 64),
        ),
        (
            DebiasedRayMarching::new(0.0, 4).map(|_| ()),
            unit("q", 0.0, UnitInterval::Open),
        ),
        (
            DebiasedRayMarching::new(1.0, 4).map(|_| ()),
            unit("q", 1.0, UnitInterval::Open),
        ),
        (
            DebiasedRayMarching::new(0.1, 17).map(|_| ()),
            large("max_level", 17, 16),
        ),
        (
            DebiasedRayMarching::default()
                .with_base_samples(0)
                .map(|_| ()),
            small("base_samples", 0, 1),
        ),
        (
            DebiasedRayMarching::default()
                .with_max_base_samples(1 << 15)
                .map(|_| ()),
            large("max_base_samples", 1 << 15, 1 << 14),
        ),
        (
            PowerSeriesCumulative::new().with_max_order(0).map(|_| ()),
            small("max_order", 0, 1),
        ),
        (
            PowerSeriesCmf::default().with_max_order(0).map(|_| ()),
            small("max_order", 0, 1),
        ),
        (
            PowerSeriesCmf::new(0.0, 1).map(|_| ()),
            unit("quantile", 0.0, UnitInterval::Open),
        ),
        (
            PowerSeriesCmf::new(1.0, 1).map(|_| ()),
            unit("quantile", 1.0, UnitInterval::Open),
        ),
        (
            PowerSeriesCmf::new(-0.5, 1).map(|_| ()),
            unit("quantile", -0.5, UnitInterval::Open),
        ),
    ];
    for (got, want) in cases {
        assert_eq!(got, Err(want));
    }
    // NaN is no probability (and compares unequal to itself, hence the match).
    assert!(matches!(
        UnbiasedRayMarching::new(f32::NAN, 2, 2.0),
        Err(ParamError::NotInUnitInterval { name: "p_z", .. })
    ));
    assert!(matches!(
        PowerSeriesCmf::new(f64::NAN, 1),
        Err(ParamError::NotInUnitInterval {
            name: "quantile",
            ..
        })
    ));
    let d = UnbiasedRayMarching::default();
    assert_eq!(
        (d.p_z(), d.k(), d.c(), d.max_order(), d.is_plain()),
        (0.9, 2, 2.0, 32, false)
    );
    assert!(UnbiasedRayMarching::plain().is_plain());
    assert_eq!(UnbiasedRayMarching::new(0.9, 2, 2.0).unwrap(), d);
    let d = DebiasedRayMarching::default();
    assert_eq!((d.q(), d.max_level()), (0.1, 4));
    assert_eq!(DebiasedRayMarching::new(0.1, 4).unwrap(), d);
    assert_eq!(PowerSeriesCumulative::default().max_order(), 1 << 24);
    assert_eq!(
        PowerSeriesCumulative::new(),
        PowerSeriesCumulative::default()
    );
    let d = PowerSeriesCmf::default();
    assert_eq!(
        (d.quantile(), d.extra_sure_terms(), d.max_order()),
        (0.99, 1, 1 << 24)
    );
    assert_eq!(PowerSeriesCmf::new(0.99, 1).unwrap(), d);
}
