//! Throughput of the batch API: tentative collisions per second of ratio tracking, scalar
//! against SIMD-batched, on one and two threads (local rayon pools), for a homogeneous
//! medium, `0.5 + 2.5 sin^2(5x)` and a 64^3 trilinear voxel grid with a global majorant, at
//! majorant looseness k = 1, 4, 16, 64; and estimates per second at k = 16.
//!
//! ```text
//! cargo bench --bench throughput                 # everything, about three minutes
//! cargo bench --bench throughput -- 'k16'        # one looseness
//! ```
//!
//! The `collisions` group's throughput is in tentative collisions ("elem/s" is collisions
//! per second); the `estimates` group's in estimates. Every medium has majorant optical
//! depth `3 k` along its segment (48 tentative collisions per estimate at k = 16):
//! homogeneous density 1 over `[0, 3]`; sin2 over `[0, 1]` of +x; the voxel grid over its
//! ray through the unit cube. `examples/throughput.rs` prints the same figures as a table.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use nulltrack::{
    Aabb, Homogeneous, Loosened, Medium, Procedural, RatioTracking, Ray, Vec3, VoxelGrid, batch,
};
use std::time::Duration;

/// Tentative collisions per iteration of each benchmark, roughly.
const COLLISIONS_PER_ITERATION: f64 = 2.0e6;

struct Case<M> {
    name: &'static str,
    medium: M,
    ray: Ray,
    t_max: f32,
}

fn grid() -> VoxelGrid {
    VoxelGrid::from_fn([64, 64, 64], Aabb::unit(), |p| {
        1.5 + 1.5 * (7.0 * p.x).sin() * (5.0 * p.y + 1.0).sin() * (3.0 * p.z + 2.0).sin()
    })
    .unwrap()
    .with_majorant_resolution([1, 1, 1])
    .unwrap()
}

fn pools() -> [(usize, rayon::ThreadPool); 2] {
    [1, 2].map(|t| {
        (
            t,
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap(),
        )
    })
}

fn stats<M: Medium>(c: &Case<M>, n: u64, seed: u64, scalar: bool) -> batch::Stats {
    let e = RatioTracking::default();
    if scalar {
        batch::estimate_stats_scalar(&e, &c.medium, &c.ray, c.t_max, n, seed)
    } else {
        batch::estimate_stats(&e, &c.medium, &c.ray, c.t_max, n, seed)
    }
    .unwrap()
}

fn bench_case<M: Medium>(crit: &mut Criterion, k: f32, case: &Case<M>) {
    let pools = pools();
    // Estimates per iteration, and the exact collisions they take (deterministic per seed).
    let probe = stats(case, 20_000, 0, false);
    let n = (COLLISIONS_PER_ITERATION / probe.mean_collisions.max(1.0)).ceil() as u64;
    let collisions = stats(case, n, 1, false).collisions;

    let mut group = crit.benchmark_group(format!("collisions/{}/k{k}", case.name));
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(200))
        .measurement_time(Duration::from_millis(1000))
        .throughput(Throughput::Elements(collisions));
    for (threads, pool) in &pools {
        for scalar in [true, false] {
            if scalar && *threads == 2 {
                continue;
            }
            let id = BenchmarkId::new(
                if scalar { "scalar" } else { "batched" },
                format!("{threads}t"),
            );
            group.bench_function(id, |b| {
                b.iter(|| pool.install(|| stats(case, n, 1, scalar)))
            });
        }
    }
    group.finish();

    if k == 16.0 {
        let mut group = crit.benchmark_group(format!("estimates/{}/k{k}", case.name));
        group
            .sample_size(10)
            .warm_up_time(Duration::from_millis(200))
            .measurement_time(Duration::from_millis(1000))
            .throughput(Throughput::Elements(n));
        let (_, one) = &pools[0];
        for scalar in [true, false] {
            let id = BenchmarkId::new(if scalar { "scalar" } else { "batched" }, "1t");
            group.bench_function(id, |b| b.iter(|| one.install(|| stats(case, n, 1, scalar))));
        }
        group.finish();
    }
}

fn throughput(c: &mut Criterion) {
    let x = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
    let grid = grid();
    let grid_ray = Ray::new(Vec3::new(0.0, 0.3, 0.6), Vec3::new(1.0, 0.2, 0.1)).unwrap();
    for k in [1.0f32, 4.0, 16.0, 64.0] {
        bench_case(
            c,
            k,
            &Case {
                name: "homogeneous",
                medium: Loosened::new(Homogeneous::new(1.0).unwrap(), k).unwrap(),
                ray: x,
                t_max: 3.0,
            },
        );
        bench_case(
            c,
            k,
            &Case {
                name: "sin2",
                medium: Loosened::new(Procedural::sin2(0.5, 2.5, 5.0, 3.0).unwrap(), k).unwrap(),
                ray: x,
                t_max: 1.0,
            },
        );
        bench_case(
            c,
            k,
            &Case {
                name: "voxel64",
                medium: Loosened::new(grid.clone(), k).unwrap(),
                ray: grid_ray,
                t_max: 2.0,
            },
        );
    }
}

criterion_group!(benches, throughput);
criterion_main!(benches);
