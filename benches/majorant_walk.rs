//! The majorant walk's cost: estimates per second of delta and ratio tracking on the
//! efficiency study's spiky 32^3 voxel grid (`study::spiky_grid`: a smooth field, six voxels
//! at 40), scalar and on the lanes, one thread, along one ray
//! (`estimate_stats`) and on a wavefront of 1024 rays (`estimate_batch`, each ray its own
//! walk), under the structure the cost model chose (`as-read`), the grid's own 16^3
//! majorant grid (`cells16`, one segment per cell: the walk before the model) and one
//! global majorant (`global`).
//!
//! ```text
//! taskset -c 1 cargo bench --bench majorant_walk
//! ```
//!
//! `taskset -c 1 cargo run --release --example throughput -- --walk` prints the same
//! configurations with their lookups, segments and variance, and fits the cost of an
//! estimate, a lookup and a segment.

#[allow(dead_code)]
#[path = "../examples/efficiency/study.rs"]
mod study;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use nulltrack::{
    DeltaTracking, Medium, RatioTracking, Ray, TransmittanceEstimator, Vec3, VoxelGrid, batch,
};
use std::time::Duration;

/// The efficiency study's spiky grid (`examples/efficiency/study.rs`, included above): the
/// grid the cost model's choices and the sweep are measured on.
fn spiky() -> VoxelGrid {
    study::spiky_grid().expect("the study's grid is valid")
}

/// One call's work: one ray's `n` estimates or the wavefront's, scalar or on the lanes.
struct Work<'a> {
    ray: Ray,
    wave: &'a [Ray],
    t: &'a [f32],
    single: bool,
    scalar: bool,
    n: u64,
}

fn run<E: TransmittanceEstimator, M: Medium>(e: &E, m: &M, w: &Work<'_>) -> u64 {
    if w.single {
        let s = if w.scalar {
            batch::estimate_stats_scalar(e, m, &w.ray, 1.0, w.n, 1)
        } else {
            batch::estimate_stats(e, m, &w.ray, 1.0, w.n, 1)
        };
        s.unwrap().n
    } else {
        let out = if w.scalar {
            batch::estimate_batch_scalar(e, m, w.wave, w.t, 1)
        } else {
            batch::estimate_batch(e, m, w.wave, w.t, 1)
        };
        out.unwrap().len() as u64
    }
}

fn walk(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let grid = spiky();
    let ray = Ray::new(Vec3::new(0.0, 0.45, 0.55), Vec3::X).unwrap();
    let wave: Vec<Ray> = (0..1024)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / 1024.0;
            let phi = i as f32 * 2.399_963;
            let r = (1.0 - z * z).sqrt();
            let d = Vec3::new(r * phi.cos(), r * phi.sin(), z);
            Ray::new(Vec3::splat(0.5) - 0.9 * d, d).unwrap()
        })
        .collect();
    let t = vec![1.8f32; wave.len()];
    let cells16 = grid.clone().with_majorant_resolution([16; 3]).unwrap();
    let global = grid.clone().with_majorant_resolution([1; 3]).unwrap();
    let n = 4096u64;
    for single in [true, false] {
        let label = if single { "ray" } else { "wave" };
        let count = if single { n } else { wave.len() as u64 };
        for (est, delta) in [("delta", true), ("ratio", false)] {
            let mut group = c.benchmark_group(format!("walk/{est}/{label}"));
            group
                .sample_size(10)
                .warm_up_time(Duration::from_millis(200))
                .measurement_time(Duration::from_millis(800))
                .throughput(Throughput::Elements(count));
            for scalar in [true, false] {
                let path = if scalar { "scalar" } else { "lanes" };
                let work = Work {
                    ray,
                    wave: &wave,
                    t: &t,
                    single,
                    scalar,
                    n,
                };
                for (name, m) in [
                    ("as-read", &grid),
                    ("cells16", &cells16),
                    ("global", &global),
                ] {
                    group.bench_function(BenchmarkId::new(name, path), |b| {
                        b.iter(|| {
                            pool.install(|| {
                                if delta {
                                    run(&DeltaTracking::default(), m, &work)
                                } else {
                                    run(&RatioTracking::default(), m, &work)
                                }
                            })
                        })
                    });
                }
            }
            group.finish();
        }
    }
}

criterion_group!(benches, walk);
criterion_main!(benches);
