//! The batch API and its SIMD lanes, every estimator of `AnyEstimator::all`: determinism
//! (bitwise whatever the thread count, AVX2 and AVX-512 alike, each estimate from its own
//! stream), agreement of the scalar, batched and SSE2 paths, the lane-wise densities, long
//! segment lists, and the reporting of budgets, overflows and invalid input as on the
//! scalar path. (Unbiasedness through the batch API is tested in `unbiased.rs`, its second
//! moments in `moments.rs`, the vector math and the random streams in `simd.rs`.)
//!
//! Statistical checks are z-tests with sigma from the sample variance, in Sidak families
//! (`common::family::Family`) of alpha 1e-3, one per `#[test]`; every case has a fixed
//! seed, so a failure replays.

use common::family::Family;
use common::lanes::{density_lanes_at, levels};
use common::{ALPHA, Erased, Moments, fixed_sin2, fixed_voxel, voxel_ray, x_ray};
use nulltrack::batch::{self, Engine, Stats};
use nulltrack::simd::fearless_simd::{Level, SimdMask, dispatch, mask32x16};
use nulltrack::simd::{EstimateRng, Vec3x16};
use nulltrack::*;
use rand::Rng;
use std::sync::atomic::{AtomicU64, Ordering};

mod common;

/// `batch::Stats`' moments of the value.
fn value_moments(s: &Stats) -> Moments {
    Moments {
        n: s.n,
        mean: s.mean,
        variance: s.variance,
    }
}

/// `batch::Stats`' moments of the lookups.
fn lookup_moments(s: &Stats) -> Moments {
    Moments {
        n: s.n,
        mean: s.mean_lookups,
        variance: s.lookups_variance,
    }
}

// ---------------------------------------------------------------------------------------
// The media of the statistical tests.

// ---------------------------------------------------------------------------------------
// (d) The scalar path, the batched path and the instruction sets agree.

#[test]
fn scalar_and_batched_paths_agree() {
    let n = 60_000;
    let m = Loosened::new(fixed_sin2(), 4.0).unwrap();
    let m = Erased::new(&m);
    let (v, vr) = (fixed_voxel(), voxel_ray());
    let v = Erased::new(&v);
    let sse2 = Engine::Lanes(Level::baseline());
    let family = Family::new(
        "scalar, batched and SSE2 paths agree",
        ALPHA,
        4 * AnyEstimator::COUNT,
    );
    for e in AnyEstimator::all() {
        let ename = e.name();
        // Independent seeds, so that the two samples are independent.
        let what = format!("{ename} on sin2 k=4");
        let a =
            batch::estimate_stats_scalar(&e, &m, &x_ray(), 1.0, n, common::seed_of(&what)).unwrap();
        let b =
            batch::estimate_stats(&e, &m, &x_ray(), 1.0, n, common::seed_of(&what) ^ 1).unwrap();
        let _ = family.equal(
            &format!("{what}: scalar vs batched mean"),
            &value_moments(&a),
            &value_moments(&b),
        );
        let _ = family.equal(
            &format!("{what}: scalar vs batched lookups"),
            &lookup_moments(&a),
            &lookup_moments(&b),
        );
        let c =
            batch::estimate_stats_with(sse2, &e, &m, &x_ray(), 1.0, n, common::seed_of(&what) ^ 2)
                .unwrap();
        let _ = family.equal(
            &format!("{what}: SSE2 lanes vs best lanes mean"),
            &value_moments(&c),
            &value_moments(&b),
        );

        let what = format!("{ename} on voxel");
        let a = batch::estimate_stats_scalar(&e, &v, &vr, 2.0, n, common::seed_of(&what)).unwrap();
        let b = batch::estimate_stats(&e, &v, &vr, 2.0, n, common::seed_of(&what) ^ 1).unwrap();
        let _ = family.equal(
            &format!("{what}: scalar vs batched mean"),
            &value_moments(&a),
            &value_moments(&b),
        );
    }
    family.finish();
}

/// AVX2 and AVX-512 both fuse their multiply-adds and round every other operation the IEEE
/// way, so their lanes compute the same walks bit for bit.
#[test]
fn avx2_and_avx512_lanes_agree_bitwise() {
    let (Some(avx2), Some(_)) = (Level::new().as_avx2(), Level::new().as_avx512()) else {
        eprintln!("this CPU lacks AVX2 or AVX-512: nothing to compare");
        return;
    };
    let (avx2, best) = (
        Engine::Lanes(Level::Avx2(avx2)),
        Engine::Lanes(Level::new()),
    );
    let m = Loosened::new(fixed_sin2(), 4.0).unwrap();
    let m = Erased::new(&m);
    let (v, vr) = (fixed_voxel(), voxel_ray());
    let v = Erased::new(&v);
    let rays = vec![vr; 3000];
    let t = vec![2.0f32; rays.len()];
    for e in AnyEstimator::all() {
        let ename = e.name();
        let a = batch::estimate_stats_with(avx2, &e, &m, &x_ray(), 1.0, 20_000, 3).unwrap();
        let b = batch::estimate_stats_with(best, &e, &m, &x_ray(), 1.0, 20_000, 3).unwrap();
        assert_eq!(stats_bits(&a), stats_bits(&b), "{ename} on sin2");
        let a = batch::estimate_batch_with(avx2, &e, &v, &rays, &t, 4).unwrap();
        let b = batch::estimate_batch_with(best, &e, &v, &rays, &t, 4).unwrap();
        assert_eq!(
            estimate_bits(&a),
            estimate_bits(&b),
            "{ename} on the voxel grid"
        );
    }
}

/// The same streams give the same walks: with the same seed, the batched and scalar paths
/// agree estimate by estimate, up to the rounding of the vectorised `ln`: a flight within an
/// ulp of the segment's end could land on the other side. None does in these fixed cases
/// with fused multiply-adds (AVX2 and AVX-512 compute the same walks, see
/// `avx2_and_avx512_lanes_agree_bitwise`); on a CPU with SSE2 only the chance that one of
/// the 18000 walks does is about 1e-3.
#[test]
fn same_seed_same_walks() {
    let m = Loosened::new(Homogeneous::new(1.0).unwrap(), 4.0).unwrap();
    let m = Erased::new(&m);
    let rays = vec![x_ray(); 3000];
    let t = vec![1.0f32; rays.len()];
    for e in AnyEstimator::all() {
        let ename = e.name();
        let a = batch::estimate_batch_scalar(&e, &m, &rays, &t, 11).unwrap();
        let b = batch::estimate_batch(&e, &m, &rays, &t, 11).unwrap();
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(
                (x.collisions, x.lookups, x.status),
                (y.collisions, y.lookups, y.status),
                "{ename} #{i}"
            );
            let tol = 4e-6 * x.value.abs().max(1.0);
            assert!(
                (x.value - y.value).abs() <= tol,
                "{ename} #{i}: {} vs {}",
                x.value,
                y.value
            );
        }
    }
}

// ---------------------------------------------------------------------------------------
// (a) Determinism.

fn in_pool<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

fn stats_bits(s: &Stats) -> Vec<u64> {
    let f = [
        s.mean,
        s.variance,
        s.std_error,
        s.second_moment,
        s.second_moment_variance,
        s.mean_lookups,
        s.lookups_variance,
        s.mean_collisions,
        s.collisions_variance,
    ];
    let c = [
        s.n,
        s.collisions,
        s.with_violations,
        s.majorant_violations,
        s.with_invalid_densities,
        s.invalid_densities,
        s.budget_exhausted,
        s.overflow,
        s.invalid_input,
        s.invalid_medium,
        s.not_clean,
    ];
    f.iter().map(|x| x.to_bits()).chain(c).collect()
}

fn estimate_bits(e: &[Estimate]) -> Vec<(u32, u32, u32, u32, u32, Status)> {
    e.iter()
        .map(|x| {
            (
                x.value.to_bits(),
                x.lookups,
                x.collisions,
                x.majorant_violations,
                x.invalid_densities,
                x.status,
            )
        })
        .collect()
}

#[test]
fn bitwise_the_same_whatever_the_thread_count() {
    let m = Loosened::new(fixed_sin2(), 4.0).unwrap();
    let m = Erased::new(&m);
    let (v, vr) = (fixed_voxel(), voxel_ray());
    let v = Erased::new(&v);
    // Not a multiple of the batch size.
    let n = 3 * batch::BATCH as u64 + 123;
    for e in AnyEstimator::all() {
        let ename = e.name();
        for scalar in [false, true] {
            let run = || {
                if scalar {
                    batch::estimate_stats_scalar(&e, &m, &x_ray(), 1.0, n, 5).unwrap()
                } else {
                    batch::estimate_stats(&e, &m, &x_ray(), 1.0, n, 5).unwrap()
                }
            };
            let (one, two) = (in_pool(1, run), in_pool(2, run));
            assert_eq!(
                stats_bits(&one),
                stats_bits(&two),
                "{ename} stats, scalar = {scalar}"
            );
        }
        let rays: Vec<Ray> = (0..2 * batch::BATCH + 77)
            .map(|i| {
                Ray::new(
                    vr.origin(),
                    vr.dir() + Vec3::new(0.0, 0.0, (i % 97) as f32 * 1e-3),
                )
                .unwrap()
            })
            .collect();
        let t = vec![2.0f32; rays.len()];
        let one = in_pool(1, || batch::estimate_batch(&e, &v, &rays, &t, 9).unwrap());
        let two = in_pool(2, || batch::estimate_batch(&e, &v, &rays, &t, 9).unwrap());
        assert_eq!(estimate_bits(&one), estimate_bits(&two), "{ename} batch");
    }
    // More batches than one round of partial statistics holds (256 batches).
    let fog = Homogeneous::new(0.5).unwrap();
    let n = 300 * batch::BATCH as u64 + 1;
    let run =
        || batch::estimate_stats(&DeltaTracking::default(), &fog, &x_ray(), 1.0, n, 3).unwrap();
    let (one, two) = (in_pool(1, run), in_pool(2, run));
    assert_eq!(stats_bits(&one), stats_bits(&two));
    assert_eq!(one.n, n);
}

/// An estimate depends on its own stream only: changing one ray of a wavefront leaves
/// every other estimate bitwise unchanged, and the scalar twin's estimate `i` is the scalar
/// estimator's with `EstimateRng::new(seed, i, 0)`.
#[test]
fn estimates_depend_on_their_own_stream_only() {
    let (v, vr) = (fixed_voxel(), voxel_ray());
    let v = Erased::new(&v);
    let mut rays = vec![vr; 200];
    let t = vec![2.0f32; rays.len()];
    let e = NextFlightRatioTracking::default();
    let before = batch::estimate_batch(&e, &v, &rays, &t, 21).unwrap();
    rays[17] = Ray::new(Vec3::new(0.5, -1.0, 0.5), Vec3::Y).unwrap();
    let after = batch::estimate_batch(&e, &v, &rays, &t, 21).unwrap();
    for i in 0..rays.len() {
        if i != 17 {
            assert_eq!(
                estimate_bits(&before[i..=i]),
                estimate_bits(&after[i..=i]),
                "#{i}"
            );
        }
    }
    let scalar = batch::estimate_batch_scalar(&e, &v, &rays, &t, 21).unwrap();
    for (i, s) in scalar.iter().enumerate() {
        let replay = e.estimate(&v, &rays[i], t[i], &mut EstimateRng::new(21, i as u64, 0));
        assert_eq!(estimate_bits(&[*s]), estimate_bits(&[replay]), "#{i}");
    }
    let s = batch::estimate_stats_scalar(&e, &v, &vr, 2.0, 10, 4).unwrap();
    let replayed: Vec<Estimate> = (0..10)
        .map(|j| e.estimate(&v, &vr, 2.0, &mut EstimateRng::new(4, 0, j)))
        .collect();
    assert_eq!(stats_bits(&s), stats_bits(&Stats::of(&replayed).unwrap()));
}

// ---------------------------------------------------------------------------------------
// (e) The SIMD levels (the vector math and the random streams are tested in tests/simd.rs).

// ---------------------------------------------------------------------------------------
// (f) Lane-wise densities against the scalar `density`.

/// Points in and around the unit cube, on voxel centres and boundaries, and NaN.
fn probe_points() -> Vec<Vec3> {
    let mut r = EstimateRng::new(5, 5, 5);
    let mut u = move || r.next_u32() as f32 / 4_294_967_296.0;
    let mut pts: Vec<Vec3> = (0..20_000)
        .map(|_| Vec3::new(3.0 * u() - 1.0, 3.0 * u() - 1.0, 3.0 * u() - 1.0))
        .collect();
    pts.extend((0..20_000).map(|_| Vec3::new(u(), u(), u())));
    for i in 0..=32 {
        let x = i as f32 / 32.0;
        pts.extend([
            Vec3::new(x, 0.5, 0.5),
            Vec3::new(0.0, x, 1.0),
            Vec3::new(1.0, 1.0, x),
        ]);
    }
    pts.extend([
        Vec3::NAN,
        Vec3::new(f32::NAN, 0.5, 0.5),
        Vec3::INFINITY,
        Vec3::new(1e30, 0.5, 0.5),
    ]);
    pts
}

fn lanes_match<M: Medium>(name: &str, m: &M, max_ulps: u32) {
    let pts = probe_points();
    for level in levels() {
        let lanes = dispatch!(level, simd => density_lanes_at(simd, m, &pts, u16::MAX));
        let mut worst = 0u32;
        for (p, &d) in pts.iter().zip(&lanes) {
            let s = m.density(*p);
            let diff = if s == d || (s.is_nan() && d.is_nan()) {
                0
            } else {
                (s.to_bits() as i64 - d.to_bits() as i64).unsigned_abs() as u32
            };
            assert!(
                diff <= max_ulps,
                "{name} at {level:?}, {p}: lanes {d} scalar {s}"
            );
            worst = worst.max(diff);
        }
        eprintln!("{name} at {level:?}: lane density within {worst} ulp of density");
    }
}

#[test]
fn lane_densities_match_the_scalar_density() {
    lanes_match("homogeneous", &Homogeneous::new(0.7).unwrap(), 0);
    lanes_match("voxel", &fixed_voxel(), 0);
    let g = VoxelGrid::from_fn(
        [5, 3, 7],
        Aabb::new(Vec3::splat(-0.2), Vec3::new(1.1, 0.9, 1.3)).unwrap(),
        |p| (p.x * 3.0 + p.y * p.z).abs(),
    )
    .unwrap();
    lanes_match("voxel 5x3x7, offset box", &g, 0);
    // Past 2^24 padded samples the lanes compute the first sample's offset in integers
    // instead of exactly in f32: 257^3 padded samples (a 67 MB grid).
    let big = VoxelGrid::from_fn([256, 256, 256], Aabb::unit(), |p| {
        1.0 + p.x * p.y + (7.0 * p.z).sin()
    })
    .unwrap();
    lanes_match("voxel 256^3 (integer offsets)", &big, 0);
    drop(big);
    // Axes of one sample store no replica (their neighbour offset is 0): every shape of
    // thin grid.
    for res in [
        [1, 1, 1],
        [1, 4, 2],
        [2, 1, 1],
        [3, 1, 5],
        [7, 2, 1],
        [4, 4, 1],
    ] {
        let g = VoxelGrid::from_fn(res, Aabb::unit(), |p| 1.0 + p.x + 2.0 * p.y * p.z).unwrap();
        lanes_match(&format!("voxel {res:?}"), &g, 0);
    }
    lanes_match(
        "ramp in a box",
        &Procedural::ramp(0.2, Vec3::new(1.5, -0.5, 0.25), Aabb::unit()).unwrap(),
        0,
    );
    lanes_match("step", &Procedural::step(0.25, 0.5, 2.0, 0.5).unwrap(), 0);
    lanes_match(
        "split of a voxel grid",
        &Split::new(fixed_voxel(), 1.0, 2.0).unwrap(),
        0,
    );
    lanes_match(
        "loosened voxel grid",
        &Loosened::new(fixed_voxel(), 3.0).unwrap(),
        0,
    );
    lanes_match(
        "closure in a box",
        &Procedural::new(2.0, |p: Vec3| p.x * p.y)
            .unwrap()
            .within(Aabb::unit()),
        0,
    );
    // Through math::sin and math::exp: a few ulps of f32::sin and f32::exp.
    lanes_match("sin2", &fixed_sin2(), 4);
    lanes_match(
        "gaussian",
        &Procedural::gaussian(Vec3::splat(0.5), 0.3, 2.0).unwrap(),
        4,
    );
}

/// The default lane-wise density calls `density` for the active lanes only.
#[test]
fn default_lane_density_calls_active_lanes_only() {
    struct Counting(AtomicU64);
    impl Medium for Counting {
        type Majorants<'a> = std::option::IntoIter<MajorantSegment>;
        fn density(&self, p: Vec3) -> f32 {
            self.0.fetch_add(1, Ordering::Relaxed);
            p.x
        }
        fn majorants(&self, _ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
            Some(MajorantSegment::new(0.0, t_max, 1.0)).into_iter()
        }
    }
    let m = Counting(AtomicU64::new(0));
    let d: [f32; 16] = dispatch!(Level::new(), simd => {
        let p = Vec3x16::from_fn(simd, |l| Vec3::splat(l as f32));
        m.density_lanes(&p, mask32x16::from_bitmask(simd, 0b1010_0000_0000_0110)).into()
    });
    assert_eq!(m.0.load(Ordering::Relaxed), 4);
    assert_eq!((d[1], d[2], d[13], d[15]), (1.0, 2.0, 13.0, 15.0));
    // And a walk counts exactly one call per lookup.
    let m = Counting(AtomicU64::new(0));
    let s = batch::estimate_stats(&RatioTracking::default(), &m, &x_ray(), 0.5, 1000, 1).unwrap();
    assert_eq!(
        m.0.load(Ordering::Relaxed),
        (s.mean_lookups * 1000.0).round() as u64
    );
}

// ---------------------------------------------------------------------------------------
// (g) Budgets, overflows, invalid densities and invalid input on the batched path.

#[test]
fn budgets_overflows_and_invalid_values_are_reported_as_on_the_scalar_path() {
    let rays = vec![x_ray(); 1000];
    let t = vec![10.0f32; rays.len()];
    let same = |a: &[Estimate], b: &[Estimate], what: &str| {
        assert_eq!(estimate_bits(a), estimate_bits(b), "{what}");
    };
    // A majorant depth of 2000: every walk runs out of a budget of 5, with w = 0.5^5.
    let thick = Loosened::new(Homogeneous::new(100.0).unwrap(), 2.0).unwrap();
    let e = RatioTracking::new().with_max_collisions(5).unwrap();
    let b = batch::estimate_batch(&e, &thick, &rays, &t, 1).unwrap();
    same(
        &b,
        &batch::estimate_batch_scalar(&e, &thick, &rays, &t, 1).unwrap(),
        "ratio budget",
    );
    assert!(b.iter().all(|x| x.status == Status::BudgetExhausted
        && x.collisions == 5
        && x.lookups == 5
        && x.value == 0.03125));
    // Vacuum under a majorant of 10: delta tracking never stops before its budget.
    let vacuum = Procedural::new(10.0, |_: Vec3| 0.0).unwrap();
    let e = NextFlightDeltaTracking::new()
        .with_max_collisions(3)
        .unwrap();
    let b = batch::estimate_batch(&e, &vacuum, &rays, &t, 2).unwrap();
    assert!(
        b.iter()
            .all(|x| x.status == Status::BudgetExhausted && x.collisions == 3)
    );
    let s = batch::estimate_stats(&e, &vacuum, &x_ray(), 10.0, 5000, 2).unwrap();
    assert_eq!(
        (s.budget_exhausted, s.not_clean, s.first_bad_status),
        (5000, 5000, Some(Status::BudgetExhausted))
    );
    // A majorant 100 times below the density: factors of -99, |w| overflows at the 20th.
    let under = Loosened::new(Homogeneous::new(10.0).unwrap(), 0.01).unwrap();
    let long = vec![1000.0f32; rays.len()];
    for e in AnyEstimator::all() {
        let ename = e.name();
        let b = batch::estimate_batch(&e, &under, &rays, &long, 3).unwrap();
        let a = batch::estimate_batch_scalar(&e, &under, &rays, &long, 3).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(
                (x.status, x.majorant_violations > 0),
                (y.status, y.majorant_violations > 0),
                "{ename}"
            );
        }
        if ename == "ratio" {
            assert!(
                b.iter()
                    .all(|x| x.status == Status::Overflow && x.collisions == 20)
            );
        }
    }
    // NaN density everywhere: every lookup is invalid and counts as 0.
    let nan = Procedural::new(1.0, |_: Vec3| f32::NAN).unwrap();
    let s = batch::estimate_stats(&RatioTracking::default(), &nan, &x_ray(), 2.0, 5000, 4).unwrap();
    assert_eq!(s.invalid_densities as f64, s.mean_lookups * 5000.0);
    assert_eq!((s.mean, s.variance), (1.0, 0.0));
    assert_eq!(s.with_invalid_densities, s.not_clean);
    assert_eq!(s.first_bad_status, Some(Status::Complete));
    // An invalid segment: every walk ends with InvalidMedium, as on the scalar path.
    struct Broken;
    impl Medium for Broken {
        type Majorants<'a> = std::vec::IntoIter<MajorantSegment>;
        /// Vacuum, so that no walk stops before the invalid segment.
        fn density(&self, _p: Vec3) -> f32 {
            0.0
        }
        fn majorants(&self, _ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
            vec![
                MajorantSegment::new(0.0, 0.5, 1.0),
                MajorantSegment::new(0.25, t_max, 1.0),
            ]
            .into_iter()
        }
    }
    for e in AnyEstimator::all() {
        let ename = e.name();
        let s = batch::estimate_stats(&e, &Broken, &x_ray(), 1.0, 2000, 5).unwrap();
        let c = batch::estimate_stats_scalar(&e, &Broken, &x_ray(), 1.0, 2000, 5).unwrap();
        assert_eq!(
            (s.invalid_medium, c.invalid_medium),
            (2000, 2000),
            "{ename}"
        );
    }
    // Invalid t_max per ray: those estimates only, as `estimate` reports them.
    let mut t_bad = vec![1.0f32; 40];
    t_bad[3] = f32::NAN;
    t_bad[30] = -1.0;
    let e = RatioDeltaTracking::default();
    let fog = Homogeneous::new(1.0).unwrap();
    let b = batch::estimate_batch(&e, &fog, &rays[..40], &t_bad, 6).unwrap();
    same(
        &b,
        &batch::estimate_batch_scalar(&e, &fog, &rays[..40], &t_bad, 6).unwrap(),
        "t_max",
    );
    for (i, x) in b.iter().enumerate() {
        let bad = i == 3 || i == 30;
        assert_eq!(
            x.status == Status::InvalidInput(InputError::InvalidTMax),
            bad,
            "#{i}"
        );
    }
    // Refused calls.
    assert_eq!(
        batch::estimate_batch(&e, &fog, &rays[..3], &t_bad, 6),
        Err(batch::BatchError::LengthMismatch { rays: 3, t_max: 40 })
    );
    assert_eq!(
        batch::estimate_stats(&e, &fog, &x_ray(), 1.0, 0, 6),
        Err(batch::BatchError::NoSamples)
    );
    assert_eq!(
        batch::estimate_stats(&e, &fog, &x_ray(), f32::NAN, 10, 6),
        Err(batch::BatchError::Input(InputError::InvalidTMax))
    );
    assert_eq!(batch::estimate_batch(&e, &fog, &[], &[], 6), Ok(vec![]));
    // Infinite t_max through an unbounded medium: a finite walk for ratio tracking on
    // vacuum, as on the scalar path.
    let inf = vec![f32::INFINITY; 16];
    let z = Procedural::new(0.0, |_: Vec3| 0.0).unwrap();
    let b = batch::estimate_batch(&RatioTracking::default(), &z, &rays[..16], &inf, 7).unwrap();
    same(
        &b,
        &batch::estimate_batch_scalar(&RatioTracking::default(), &z, &rays[..16], &inf, 7).unwrap(),
        "inf",
    );
}

/// `estimate_stats` walks the shared segment list once per batch and, past its first 4096
/// segments, lets each lane walk on its own: a medium of 10000 segments (density 0.5 under
/// majorant 1 on `[0, 10]`) is estimated without bias at the majorant's cost, and the same
/// whatever the thread count.
#[test]
fn long_lists_of_segments() {
    struct Slices;
    impl Medium for Slices {
        type Majorants<'a> = std::iter::Map<std::ops::Range<u32>, fn(u32) -> MajorantSegment>;
        fn density(&self, _p: Vec3) -> f32 {
            0.5
        }
        fn majorants(&self, _ray: &Ray, _t_max: f32) -> Self::Majorants<'_> {
            (0..10_000).map(|i| MajorantSegment::new(i as f32 * 1e-3, (i + 1) as f32 * 1e-3, 1.0))
        }
    }
    let e = RatioTracking::default();
    let n = 2000;
    let s =
        batch::estimate_stats(&e, &Slices, &x_ray(), 10.0, n, common::seed_of("slices")).unwrap();
    assert_eq!(s.not_clean, 0, "{:?}", s.first_bad_status);
    let family = Family::new("10000 segments", ALPHA, 2);
    let _ = family.mean(
        "ratio on 10000 segments: mean",
        &value_moments(&s),
        (-5.0f64).exp(),
    );
    let _ = family.mean(
        "ratio on 10000 segments: lookups",
        &lookup_moments(&s),
        10.0,
    );
    family.finish();
    let two = in_pool(2, || {
        batch::estimate_stats(&e, &Slices, &x_ray(), 10.0, n, common::seed_of("slices")).unwrap()
    });
    assert_eq!(stats_bits(&s), stats_bits(&two));
}

// ---------------------------------------------------------------------------------------
// Estimators without lanes, and the reduction.

/// A user's estimator that does not override `estimate_jobs`: the batch API runs it one
/// scalar estimate per job, on the same streams, so both engines agree bitwise.
#[test]
fn estimators_without_lanes_run_on_the_scalar_fallback() {
    /// Ray marching with one jittered sample per unit length, `exp(-tau_hat)` (biased; the
    /// point is only the plumbing).
    struct March;
    impl TransmittanceEstimator for March {
        fn estimate<M: Medium + ?Sized, R: Rng + ?Sized>(
            &self,
            m: &M,
            ray: &Ray,
            t_max: f32,
            rng: &mut R,
        ) -> Estimate {
            let n = t_max.ceil().max(1.0) as u32;
            let h = t_max / n as f32;
            let u = (rng.next_u32() >> 8) as f32 / 16_777_216.0;
            let tau: f32 = (0..n)
                .map(|i| m.density(ray.at((i as f32 + u) * h)) * h)
                .sum();
            Estimate {
                value: (-tau).exp(),
                lookups: n,
                collisions: 0,
                majorant_violations: 0,
                invalid_densities: 0,
                status: Status::Complete,
            }
        }
        fn estimate_curve<M: Medium + ?Sized, R: Rng + ?Sized>(
            &self,
            m: &M,
            ray: &Ray,
            t_max: f32,
            _d: &[f32],
            _o: &mut [f32],
            rng: &mut R,
        ) -> Estimate {
            self.estimate(m, ray, t_max, rng)
        }
    }
    let m = fixed_sin2();
    let a = batch::estimate_stats(&March, &m, &x_ray(), 3.0, 5000, 8).unwrap();
    let b = batch::estimate_stats_scalar(&March, &m, &x_ray(), 3.0, 5000, 8).unwrap();
    assert_eq!(stats_bits(&a), stats_bits(&b));
    assert_eq!(a.mean_lookups, 3.0);
    let two = in_pool(2, || {
        batch::estimate_stats(&March, &m, &x_ray(), 3.0, 5000, 8).unwrap()
    });
    assert_eq!(stats_bits(&a), stats_bits(&two));
}

#[test]
fn stats_match_a_direct_computation() {
    let fog = Loosened::new(Homogeneous::new(1.0).unwrap(), 3.0).unwrap();
    let n = 2 * batch::BATCH + 500;
    let rays = vec![x_ray(); n];
    let t = vec![1.0f32; n];
    let est = batch::estimate_batch(&RatioTracking::default(), &fog, &rays, &t, 12).unwrap();
    let s = Stats::of(&est).unwrap();
    let x: Vec<f64> = est.iter().map(|e| e.value as f64).collect();
    let mean = x.iter().sum::<f64>() / n as f64;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let m2 = x.iter().map(|v| v * v).sum::<f64>() / n as f64;
    let lookups = est.iter().map(|e| e.lookups as f64).sum::<f64>() / n as f64;
    // Sums of n terms in another order differ by at most about n ulps.
    let close = |a: f64, b: f64| (a - b).abs() <= n as f64 * f64::EPSILON * b.abs();
    assert!(close(s.mean, mean), "{} {mean}", s.mean);
    assert!(close(s.variance, var), "{} {var}", s.variance);
    assert!(close(s.second_moment, m2), "{} {m2}", s.second_moment);
    assert!(
        close(s.mean_lookups, lookups),
        "{} {lookups}",
        s.mean_lookups
    );
    assert_eq!(
        s.collisions,
        est.iter().map(|e| e.collisions as u64).sum::<u64>()
    );
    assert_eq!(s.complete(), n as u64);
    assert!(Stats::of(&[]).is_none());
}

/// An axis of more than 2^24 samples, where `(n - 1) as f32` rounds up (to `n` here): the
/// clamped index must stay within the axis on both paths (it used to reach `n`, a read
/// past the end of the samples: a panic on the scalar path). `f32` cannot hold every
/// index of such an axis, so near the far face the density is that of the last sample or
/// its neighbour.
#[test]
fn a_long_axis_clamps_its_index_within_the_axis() {
    let nx = (1usize << 24) + 4;
    let mut data = vec![1.0f32; nx];
    data[nx - 1] = 2.0;
    let grid = VoxelGrid::new([nx, 1, 1], Aabb::unit(), data).unwrap();
    let pts: Vec<Vec3> = (0..64)
        .map(|i| Vec3::new(1.0 - i as f32 * f32::EPSILON / 2.0, 0.5, 0.5))
        .collect();
    for &p in &pts {
        let d = grid.density(p);
        assert!((1.0..=2.0).contains(&d), "scalar density {d} at {p}");
    }
    for level in levels() {
        let lanes = dispatch!(level, simd => density_lanes_at(simd, &grid, &pts, u16::MAX));
        for (p, &d) in pts.iter().zip(&lanes) {
            assert_eq!(d.to_bits(), grid.density(*p).to_bits(), "{level:?} at {p}");
        }
    }
}
