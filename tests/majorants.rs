//! The majorant structures a grid as read gives each estimator ([`VoxelGrid::majorant_choice`],
//! [`Medium::majorants_for`]): the cost model's choice pinned for a few grids, coalesced
//! segments that still bound the density, and the trackers unbiased on the chosen
//! structures with no majorant violation.

mod common;

#[allow(dead_code)]
#[path = "../examples/efficiency/study.rs"]
mod study;

use common::Family;
use nulltrack::{
    Aabb, DebiasedRayMarching, DeltaTracking, MajorantSegment, Medium, NextFlightDeltaTracking,
    NextFlightRatioTracking, PowerSeriesCmf, PowerSeriesCumulative, RatioDeltaTracking,
    RatioTracking, Ray, ResidualRatioTracking, SegmentUse, TransmittanceEstimator,
    UnbiasedRayMarching, Vec3, VoxelGrid, batch, reference,
};
use proptest::prelude::*;

/// The efficiency study's spiky grid (`examples/efficiency/study.rs`, included here as the
/// criterion benches include it): smooth density in [0.1, 1.9] on 32^3 with six voxels at
/// 40, one next to the study ray; the grid whose sweep the choices are measured against.
fn study_spiky() -> VoxelGrid {
    study::spiky_grid().unwrap()
}

/// A cloud: a soft-edged blob of density up to 8 in a 40 x 24 x 16 box (the shape).
fn blob() -> VoxelGrid {
    let b = Aabb::new(Vec3::ZERO, Vec3::new(2.5, 1.5, 1.0)).unwrap();
    VoxelGrid::from_fn([40, 24, 16], b, |p| {
        let q = (p - Vec3::new(1.25, 0.75, 0.5)) * Vec3::new(1.0 / 1.1, 1.0 / 0.65, 1.0 / 0.42);
        let r = q.length();
        let wobble = 1.0 + 0.3 * (9.0 * p.x).sin() * (7.0 * p.y).cos();
        (8.0 * (1.0 - r * r).max(0.0) * wobble).max(0.0)
    })
    .unwrap()
}

/// A smooth grid: `1 + 6 sin^2(4x)(0.5 + y) + 2z` on 16^3.
fn bumpy() -> VoxelGrid {
    VoxelGrid::from_fn([16, 16, 16], Aabb::unit(), |p| {
        1.0 + 6.0 * (4.0 * p.x).sin().powi(2) * (0.5 + p.y) + 2.0 * p.z
    })
    .unwrap()
}

/// Every use a grid as read answers. All but `AnyRate` must bound the density
/// ([`SegmentUse::bounds`]); `AnyRate` is ratio tracking's sampling rate, which need not.
const USES: [SegmentUse; 8] = [
    SegmentUse::Bound,
    SegmentUse::Rate,
    SegmentUse::AnyRate,
    SegmentUse::Residual,
    SegmentUse::Control,
    SegmentUse::NextFlightBound,
    SegmentUse::NextFlightRate,
    SegmentUse::PowerSeries,
];

fn choices(g: &VoxelGrid) -> Vec<String> {
    USES.iter()
        .map(|&u| {
            let c = g.majorant_choice(u);
            format!("{u:?} {:?} k {} merge {}", c.resolution, c.k, c.merge)
        })
        .collect()
}

/// The grids and a ray through each: `(name, grid, ray, t_max)`.
fn cases() -> Vec<(&'static str, VoxelGrid, Ray, f32)> {
    vec![
        (
            "spiky",
            study_spiky(),
            Ray::new(Vec3::new(0.0, 0.45, 0.55), Vec3::X).unwrap(),
            1.0,
        ),
        (
            "blob",
            blob(),
            Ray::new(
                Vec3::new(0.0, 0.75, 0.85),
                Vec3::new(1.0, 0.05, 0.02).normalize(),
            )
            .unwrap(),
            2.6,
        ),
        (
            "bumpy",
            bumpy(),
            Ray::new(
                Vec3::new(0.0, 0.1, 0.2),
                Vec3::new(1.0, 0.7, 0.5).normalize(),
            )
            .unwrap(),
            2.0,
        ),
    ]
}

/// The cost model's choice on each grid, pinned: a change to the model, its constants or
/// the grids' moments shows here (update the pins with the reason in the commit).
#[test]
fn the_cost_models_choice_is_pinned() {
    let pinned = [
        (
            "spiky",
            [
                "Bound [4, 4, 4] k 1 merge 1.9",
                "Rate [1, 1, 1] k 4 merge 1.9",
                "AnyRate [1, 1, 1] k 4 merge 1.9",
                "Residual [16, 16, 16] k 16 merge 0",
                "Control [1, 1, 1] k 16 merge 1.9",
                "NextFlightBound [8, 8, 8] k 1 merge 0",
                "NextFlightRate [16, 16, 16] k 1 merge 0",
                "PowerSeries [1, 1, 1] k 2 merge 0",
            ],
        ),
        (
            "blob",
            [
                "Bound [1, 1, 1] k 1 merge 1.9",
                "Rate [8, 8, 8] k 16 merge 1.9",
                "AnyRate [8, 8, 8] k 16 merge 1.9",
                "Residual [32, 24, 16] k 16 merge 0",
                "Control [1, 1, 1] k 16 merge 1.9",
                "NextFlightBound [8, 8, 8] k 1 merge 0",
                "NextFlightRate [32, 24, 16] k 1 merge 0",
                "PowerSeries [32, 24, 16] k 16 merge 0",
            ],
        ),
        (
            "bumpy",
            [
                "Bound [1, 1, 1] k 1 merge 1.9",
                "Rate [8, 8, 8] k 16 merge 1.9",
                "AnyRate [8, 8, 8] k 16 merge 1.9",
                "Residual [16, 16, 16] k 16 merge 0",
                "Control [1, 1, 1] k 16 merge 1.9",
                "NextFlightBound [2, 2, 2] k 1 merge 0",
                "NextFlightRate [8, 8, 8] k 1 merge 0",
                "PowerSeries [16, 16, 16] k 16 merge 0",
            ],
        ),
    ];
    for ((name, grid, _, _), (pinned_name, pins)) in cases().iter().zip(pinned) {
        assert_eq!(*name, pinned_name);
        assert_eq!(choices(grid), pins, "{name}");
        // Deterministic: the same samples, the same choice.
        let again =
            VoxelGrid::new(grid.resolution(), grid.bounds(), grid.samples().collect()).unwrap();
        assert_eq!(choices(&again), pins, "{name}, rebuilt");
    }
}

/// Explicit settings win: after `with_majorant_resolution` every use walks that grid as
/// it is, the segments of `majorants`.
#[test]
fn an_explicit_resolution_is_used_as_given() {
    for (name, grid, ray, t_max) in cases() {
        let explicit = grid.with_majorant_resolution([2, 3, 4]).unwrap();
        let base: Vec<MajorantSegment> = explicit.majorants(&ray, t_max).collect();
        for u in USES {
            let c = explicit.majorant_choice(u);
            assert_eq!(
                (c.resolution, c.k, c.merge),
                ([2, 3, 4], 1.0, 0.0),
                "{name} {u:?}"
            );
            let segs: Vec<MajorantSegment> = explicit.majorants_for(&ray, t_max, u).collect();
            assert_eq!(segs, base, "{name} {u:?}");
        }
    }
}

/// Every segment a grid as read gives any use is valid, in order, contiguous where the
/// cells are, inside `[0, t_max]`, covers the same stretch of the ray as the cells, and
/// bounds the density at points throughout it: `control <= density <= majorant` and
/// `|density - control| <= residual` (inside the box, where the control is a lower bound).
fn check_segments(grid: &VoxelGrid, ray: &Ray, t_max: f32, u: SegmentUse, probes: &[f32]) {
    let cells: Vec<MajorantSegment> = grid.majorants(ray, t_max).collect();
    let segs: Vec<MajorantSegment> = grid.majorants_for(ray, t_max, u).collect();
    assert_eq!(
        cells.is_empty(),
        segs.is_empty(),
        "{u:?}: {segs:?} vs {cells:?}"
    );
    if let (Some(a), Some(b)) = (cells.first(), segs.first()) {
        assert_eq!(a.t_min, b.t_min, "{u:?}: start");
    }
    if let (Some(a), Some(b)) = (cells.last(), segs.last()) {
        assert_eq!(a.t_max, b.t_max, "{u:?}: end");
    }
    for w in segs.windows(2) {
        assert_eq!(w[0].t_max, w[1].t_min, "{u:?}: not contiguous {w:?}");
    }
    assert!(
        segs.len() <= cells.len().max(1) + 32,
        "{u:?}: {} segments",
        segs.len()
    );
    let tol = 1e-5 * grid.max_density().max(1.0);
    for s in &segs {
        assert!(s.is_valid() && s.t_min < s.t_max, "{u:?}: {s:?}");
        assert!(s.t_min >= 0.0 && s.t_max <= t_max, "{u:?}: {s:?}");
        assert!(s.majorant >= s.control, "{u:?}: {s:?}");
        for &r in probes {
            let t = (s.t_min + (s.t_max - s.t_min) * r).min(s.t_max);
            let d = grid.density(ray.at(t));
            assert!(d <= s.majorant, "{u:?}: density {d} above {s:?} at t = {t}");
            if grid.bounds().contains(ray.at(t)) {
                assert!(
                    d >= s.control - tol,
                    "{u:?}: density {d} below the control of {s:?}"
                );
                assert!(
                    (d - s.control).abs() <= s.residual + tol,
                    "{u:?}: {d} vs {s:?}"
                );
            }
        }
    }
}

#[test]
fn the_chosen_segments_bound_the_density_on_the_study_grids() {
    let probes: Vec<f32> = (0..=16).map(|i| i as f32 / 16.0).collect();
    for (_, grid, ray, t_max) in cases() {
        // Every use whose segments must bound; `AnyRate` (a sampling rate) is excluded
        // explicitly, and a grid as read serves it with ratio tracking's bounds, checked
        // as `Rate`'s.
        for u in USES.into_iter().filter(|u| u.bounds()) {
            check_segments(&grid, &ray, t_max, u, &probes);
        }
        assert!(!SegmentUse::AnyRate.bounds());
        assert_eq!(
            grid.majorants_for(&ray, t_max, SegmentUse::AnyRate)
                .collect::<Vec<_>>(),
            grid.majorants_for(&ray, t_max, SegmentUse::Rate)
                .collect::<Vec<_>>()
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Coalesced segments still bound the density: random grids (sparse, spiky, smooth),
    /// constant; random rays through and around their box, every use.
    #[test]
    fn coalesced_segments_bound_the_density(
        res in prop::array::uniform3(1usize..12),
        seed in any::<u64>(),
        spikes in 0u32..4,
        origin in prop::array::uniform3(-0.5f32..1.5),
        dir in prop::array::uniform3(-1.0f32..1.0),
        t_max in 0.1f32..4.0,
    ) {
        let n = res[0] * res[1] * res[2];
        let mut h = seed | 1;
        let mut next = || {
            h ^= h << 13;
            h ^= h >> 7;
            h ^= h << 17;
            (h >> 40) as f32 / (1u64 << 24) as f32
        };
        let data: Vec<f32> = (0..n)
            .map(|_| {
                let u = next();
                match spikes {
                    0 => 2.0 * u,
                    1 => if u < 0.1 { 50.0 * next() } else { 0.2 * next() },
                    2 => if u < 0.5 { 0.0 } else { 5.0 * next() },
                    _ => 1.0,
                }
            })
            .collect();
        let grid = VoxelGrid::new(res, Aabb::unit(), data).unwrap();
        let d = Vec3::from(dir);
        prop_assume!(d.length() > 0.1);
        let ray = Ray::new(Vec3::from(origin) - d.normalize(), d.normalize()).unwrap();
        let probes: Vec<f32> = (0..=8).map(|i| i as f32 / 8.0).chain([0.37, 0.91]).collect();
        // The bounding uses only: `AnyRate`'s segments are a sampling rate.
        for u in USES.into_iter().filter(|u| u.bounds()) {
            check_segments(&grid, &ray, t_max + 1.0, u, &probes);
        }
    }
}

const ALPHA: f64 = 1e-3;

/// Every tracker's default on every grid as read, scalar and lanes, and the power series'
/// and ray marching's on the control structure: the mean agrees with the exact
/// transmittance, no lookup finds the density above the bound the tracker relies on, and
/// every estimate completes. Ratio tracking's second moment agrees with its closed
/// form on the segments it walks (`reference::voxel_ratio_second_moment`, which asks the
/// medium for the same structure).
#[test]
fn the_trackers_are_unbiased_on_the_chosen_structures() {
    let cases = cases();
    let family = Family::new("chosen structures", ALPHA, cases.len() * (10 * 2 + 2));
    let n = 40_000u64;
    for (ci, (name, grid, ray, t_max)) in cases.iter().enumerate() {
        let exact = (-reference::voxel_optical_depth(grid, ray, *t_max).unwrap()).exp();
        let ratio_m2 = reference::voxel_ratio_second_moment(grid, grid, ray, *t_max).unwrap();
        let run = |label: &str, scalar: bool, stats: batch::Stats, m2: Option<f64>| {
            assert_eq!(stats.majorant_violations, 0, "{name} {label}: {stats:?}");
            assert_eq!(
                stats.budget_exhausted + stats.overflow + stats.invalid_medium,
                0,
                "{name} {label}"
            );
            let se = stats.std_error.max(common::ROUNDING * exact);
            let z = (stats.mean - exact) / se;
            let path = if scalar { "scalar" } else { "lanes" };
            let _ = family.check(&format!("{name} {label} {path}"), z, || {
                format!("mean {} vs {exact}, se {se}", stats.mean)
            });
            if let Some(m2) = m2 {
                let se2 = (stats.second_moment_variance / stats.n as f64)
                    .sqrt()
                    .max(common::ROUNDING * m2);
                let z = (stats.second_moment - m2) / se2;
                let _ = family.check(&format!("{name} {label} {path} E[X^2]"), z, || {
                    format!("E[X^2] {} vs {m2}, se {se2}", stats.second_moment)
                });
            }
        };
        fn stats<E: TransmittanceEstimator>(
            e: &E,
            g: &VoxelGrid,
            ray: &Ray,
            t: f32,
            n: u64,
            seed: u64,
            scalar: bool,
        ) -> batch::Stats {
            if scalar {
                batch::estimate_stats_scalar(e, g, ray, t, n / 4, seed)
            } else {
                batch::estimate_stats(e, g, ray, t, n, seed)
            }
            .unwrap()
        }
        for scalar in [false, true] {
            let seed = 1000 * ci as u64 + scalar as u64;
            run(
                "delta",
                scalar,
                stats(
                    &DeltaTracking::default(),
                    grid,
                    ray,
                    *t_max,
                    n,
                    seed,
                    scalar,
                ),
                None,
            );
            run(
                "ratio",
                scalar,
                stats(
                    &RatioTracking::default(),
                    grid,
                    ray,
                    *t_max,
                    n,
                    seed + 10,
                    scalar,
                ),
                Some(ratio_m2),
            );
            run(
                "next-flight ratio",
                scalar,
                stats(
                    &NextFlightRatioTracking::default(),
                    grid,
                    ray,
                    *t_max,
                    n,
                    seed + 20,
                    scalar,
                ),
                None,
            );
            run(
                "ratio-delta",
                scalar,
                stats(
                    &RatioDeltaTracking::default(),
                    grid,
                    ray,
                    *t_max,
                    n,
                    seed + 30,
                    scalar,
                ),
                None,
            );
            run(
                "residual",
                scalar,
                stats(
                    &ResidualRatioTracking::default(),
                    grid,
                    ray,
                    *t_max,
                    n,
                    seed + 40,
                    scalar,
                ),
                None,
            );
            run(
                "next-flight delta",
                scalar,
                stats(
                    &NextFlightDeltaTracking::default(),
                    grid,
                    ray,
                    *t_max,
                    n,
                    seed + 50,
                    scalar,
                ),
                None,
            );
            // The power series walk their own structure, ray marching the control's.
            run(
                "power series (cumulative)",
                scalar,
                stats(
                    &PowerSeriesCumulative::default(),
                    grid,
                    ray,
                    *t_max,
                    n,
                    seed + 60,
                    scalar,
                ),
                None,
            );
            run(
                "power series (CMF)",
                scalar,
                stats(
                    &PowerSeriesCmf::default(),
                    grid,
                    ray,
                    *t_max,
                    n,
                    seed + 70,
                    scalar,
                ),
                None,
            );
            run(
                "unbiased ray marching",
                scalar,
                stats(
                    &UnbiasedRayMarching::default(),
                    grid,
                    ray,
                    *t_max,
                    n,
                    seed + 80,
                    scalar,
                ),
                None,
            );
            run(
                "debiased ray marching",
                scalar,
                stats(
                    &DebiasedRayMarching::default(),
                    grid,
                    ray,
                    *t_max,
                    n,
                    seed + 90,
                    scalar,
                ),
                None,
            );
        }
    }
    family.finish();
}
