//! A property harness over random media, rays and `t_max`, extremes included: no estimator
//! panics, returns NaN or hangs; every walk ends within its budget and says how it ended.
//!
//! CI runs the bounded default (`FUZZ_CASES` cases, fixed seed). The long run:
//! `NULLTRACK_FUZZ_CASES=200000 cargo test --release --test fuzz -- --nocapture`.

use nulltrack::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// Cases of the bounded run.
const FUZZ_CASES: u32 = 4_000;
/// The per-walk budget of the harness: small, so a case that would walk long hits it.
const BUDGET: u32 = 20_000;

fn cases() -> u32 {
    std::env::var("NULLTRACK_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(FUZZ_CASES)
}

/// A float that is sometimes extreme.
fn wild(lo: f32, hi: f32) -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => lo..hi,
        1 => Just(0.0f32),
        1 => prop::sample::select(vec![1e-30f32, 1e-7, 1e7, 1e30, f32::MAX, f32::MIN_POSITIVE]),
        1 => prop::sample::select(vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1.0]),
    ]
}

#[derive(Clone, Debug)]
enum MediumCase {
    Homogeneous(f32),
    Sin2(f32, f32, f32, f32),
    Gaussian(f32, f32),
    Step(f32, f32, f32),
    Ramp(f32, f32),
    /// A user closure that may return NaN, negative or infinite values.
    Hostile(f32, u8),
    Voxel(u64, usize, usize),
}

fn medium_case() -> impl Strategy<Value = MediumCase> {
    prop_oneof![
        wild(0.0, 1e3).prop_map(MediumCase::Homogeneous),
        (
            wild(0.0, 10.0),
            wild(-5.0, 10.0),
            wild(0.0, 50.0),
            wild(0.0, 40.0)
        )
            .prop_map(|(a, b, c, m)| MediumCase::Sin2(a, b, c, m)),
        (wild(0.01, 5.0), wild(0.0, 100.0)).prop_map(|(s, p)| MediumCase::Gaussian(s, p)),
        (wild(-2.0, 2.0), wild(0.0, 50.0), wild(0.0, 50.0))
            .prop_map(|(x, i, o)| MediumCase::Step(x, i, o)),
        (wild(-5.0, 5.0), wild(-20.0, 20.0)).prop_map(|(b, g)| MediumCase::Ramp(b, g)),
        (wild(0.0, 20.0), any::<u8>()).prop_map(|(m, k)| MediumCase::Hostile(m, k)),
        (any::<u64>(), 1usize..12, 1usize..5).prop_map(|(s, n, m)| MediumCase::Voxel(s, n, m)),
    ]
}

/// Run every estimator on `m` and check the invariants.
fn check_all<M: Medium>(m: &M, ray: &Ray, t_max: f32, seed: u64) -> Result<(), TestCaseError> {
    fn one<E: TransmittanceEstimator, M: Medium>(
        name: &str,
        e: &E,
        tracker: bool,
        m: &M,
        ray: &Ray,
        t_max: f32,
        seed: u64,
    ) -> Result<(), TestCaseError> {
        let mut rng = Pcg64::seed_from_u64(seed);
        let est = e.estimate(m, ray, t_max, &mut rng);
        if tracker {
            // A tracker looks the density up at tentative collisions only.
            prop_assert!(est.collisions <= BUDGET, "{name}: {est:?}");
            prop_assert!(est.lookups <= est.collisions, "{name}: {est:?}");
        }
        match est.status {
            Status::Overflow => prop_assert!(!est.value.is_finite(), "{name}: {est:?}"),
            _ => prop_assert!(est.value.is_finite(), "{name}: {est:?}"),
        }
        if tracker && est.status == Status::BudgetExhausted {
            prop_assert_eq!(est.collisions, BUDGET, "{}", name);
        }
        if !(t_max >= 0.0) {
            prop_assert_eq!(est.status, Status::InvalidInput(InputError::InvalidTMax));
        }
        // The curve from one walk: same walk, same final value.
        if t_max >= 0.0 && t_max.is_finite() {
            let d = [0.0, 0.25 * t_max, 0.5 * t_max, t_max];
            let mut out = [f32::NAN; 4];
            let mut rng = Pcg64::seed_from_u64(seed);
            let c = e.estimate_curve(m, ray, t_max, &d, &mut out, &mut rng);
            // Whatever the walk met, the curve is written whole (invalid input aside).
            if c.status != Status::Overflow {
                prop_assert!(out.iter().all(|x| x.is_finite()), "{name}: {out:?} {c:?}");
            }
            if c.status == Status::Complete {
                prop_assert_eq!(out[3].to_bits(), c.value.to_bits(), "{}", name);
            }
        }
        Ok(())
    }
    for e in AnyEstimator::all() {
        let (e, tracker) = with_budget(e);
        one(e.name(), &e, tracker, m, ray, t_max, seed)?;
    }
    Ok(())
}

/// `e` with the walk budget [`BUDGET`]: the trackers' collision budget (the second value
/// is `true` for them), the power series' order cap, ray marching's comb and order caps, so
/// that a case of extreme depth costs at most about `BUDGET` lookups per estimate (with the
/// defaults' caps a power series over a depth of 1e30 walks 2^20 terms, unbiased ray
/// marching up to 2^16 points per order).
fn with_budget(e: AnyEstimator) -> (AnyEstimator, bool) {
    let b = BUDGET;
    match e {
        AnyEstimator::Delta(x) => (x.with_max_collisions(b).unwrap().into(), true),
        AnyEstimator::Ratio(x) => (x.with_max_collisions(b).unwrap().into(), true),
        AnyEstimator::RatioDelta(x) => (x.with_max_collisions(b).unwrap().into(), true),
        AnyEstimator::ResidualRatio(x) => (x.with_max_collisions(b).unwrap().into(), true),
        AnyEstimator::NextFlightDelta(x) => (x.with_max_collisions(b).unwrap().into(), true),
        AnyEstimator::NextFlightRatio(x) => (x.with_max_collisions(b).unwrap().into(), true),
        AnyEstimator::PowerSeriesCumulative(x) => (x.with_max_order(b).unwrap().into(), false),
        AnyEstimator::PowerSeriesCmf(x) => (x.with_max_order(b).unwrap().into(), false),
        AnyEstimator::UnbiasedRayMarching(x) => (
            x.with_max_comb_size(1 << 10)
                .and_then(|x| x.with_max_order(16))
                .unwrap()
                .into(),
            false,
        ),
        AnyEstimator::DebiasedRayMarching(x) => {
            (x.with_max_base_samples(1 << 10).unwrap().into(), false)
        }
    }
}

fn with_k<M: Medium>(m: M, k: f32, ray: &Ray, t_max: f32, seed: u64) -> Result<(), TestCaseError> {
    match Loosened::new(m, k) {
        Ok(l) => check_all(&l, ray, t_max, seed),
        Err(_) => {
            prop_assert!(!(k > 0.0 && k.is_finite()));
            Ok(())
        }
    }
}

#[test]
fn no_estimator_panics_returns_nan_or_hangs() {
    let config = Config {
        cases: cases(),
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        ..Config::default()
    };
    let mut runner =
        TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]));
    let origin = (wild(-10.0, 10.0), wild(-10.0, 10.0), wild(-10.0, 10.0));
    let dir = (wild(-1.0, 1.0), wild(-1.0, 1.0), wild(-1.0, 1.0));
    let t_max = prop_oneof![4 => 0.0f32..10.0, 1 => wild(0.0, 1e3)];
    let k = prop_oneof![3 => 0.05f32..64.0, 1 => wild(0.0, 100.0)];
    let strategy = (medium_case(), origin, dir, t_max, k, any::<u64>());
    let start = std::time::Instant::now();
    runner
        .run(&strategy, |(mc, o, d, t_max, k, seed)| {
            let Ok(ray) = Ray::new(Vec3::new(o.0, o.1, o.2), Vec3::new(d.0, d.1, d.2)) else {
                return Ok(());
            };
            match mc {
                MediumCase::Homogeneous(x) => {
                    if let Ok(m) = Homogeneous::new(x) {
                        with_k(m, k, &ray, t_max, seed)?;
                    }
                }
                MediumCase::Sin2(a, b, c, maj) => {
                    if let Ok(m) = Procedural::sin2(a, b, c, maj) {
                        with_k(m, k, &ray, t_max, seed)?;
                    }
                }
                MediumCase::Gaussian(s, p) => {
                    if let Ok(m) = Procedural::gaussian(Vec3::ZERO, s, p) {
                        with_k(m, k, &ray, t_max, seed)?;
                    }
                }
                MediumCase::Step(x, i, o) => {
                    if let Ok(m) = Procedural::step(x, x + 1.0, i, o) {
                        with_k(m, k, &ray, t_max, seed)?;
                    }
                }
                MediumCase::Ramp(b, g) => {
                    let bounds = Aabb::new(Vec3::splat(-1.0), Vec3::splat(1.0)).unwrap();
                    if let Ok(m) = Procedural::ramp(b, Vec3::new(g, 0.5 * g, 0.0), bounds) {
                        with_k(m, k, &ray, t_max, seed)?;
                    }
                }
                MediumCase::Hostile(maj, kind) => {
                    let f = move |p: Vec3| match kind % 5 {
                        0 => f32::NAN,
                        1 => -p.x.abs() - 1.0,
                        2 => f32::INFINITY,
                        3 => 1e30 * p.y,
                        _ => p.x * p.y * 100.0,
                    };
                    if let Ok(m) = Procedural::new(maj, f) {
                        with_k(m, k, &ray, t_max, seed)?;
                    }
                }
                MediumCase::Voxel(s, n, mres) => {
                    let mut rng = Pcg64::seed_from_u64(s);
                    let data: Vec<f32> = (0..n * n * n)
                        .map(|_| {
                            let u = (rand::Rng::next_u32(&mut rng) >> 8) as f32 / 16_777_216.0;
                            if u > 0.9 { 50.0 * u } else { u }
                        })
                        .collect();
                    let bounds = Aabb::new(Vec3::splat(-2.0), Vec3::splat(2.0)).unwrap();
                    let m = VoxelGrid::new([n, n, n], bounds, data)
                        .unwrap()
                        .with_majorant_resolution([mres.min(n); 3])
                        .unwrap();
                    with_k(m, k, &ray, t_max, seed)?;
                }
            }
            Ok(())
        })
        .unwrap();
    eprintln!(
        "fuzz: {} cases in {:.1} s",
        cases(),
        start.elapsed().as_secs_f64()
    );
}
