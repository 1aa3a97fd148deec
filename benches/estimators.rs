//! `cargo bench --bench estimators`: the time of one estimate of every estimator on every
//! medium of the efficiency study, at every majorant looseness k.
//!
//! One criterion group per medium (the study's names: `ramp-0.5` ... `spiky-grid`), one
//! `BenchmarkId` per estimator and k (`delta/k=16`), throughput in estimates. The media, the
//! ray and the estimators are those of `examples/efficiency/study.rs`, included here, so the
//! bench times exactly what the study measures: the crate's batch API on one thread (SIMD
//! lanes across estimates for the null-collision trackers, across one estimate's lookups
//! for ray marching and the CMF power series, scalar calls for the cumulative power
//! series). 540 benchmarks at
//! about a second each: pick some with criterion's filter, e.g.
//! `cargo bench --bench estimators -- 'spiky-grid/ratio/'`.

#[allow(dead_code)]
#[path = "../examples/efficiency/study.rs"]
mod study;

use criterion::{BenchmarkId, Criterion, SamplingMode, Throughput, criterion_group};
use std::hint::black_box;
use std::time::Duration;
use study::Engine;

/// Estimates per iteration: enough that the per-iteration overhead (dispatch on the medium,
/// the loosened medium's construction, one rayon task) is small next to the walks (the
/// cheapest rows take some 30 ns an estimate), few enough that the dearest (the spiky grid
/// under its global majorant at k = 64: 2600 lookups an estimate) still fit many samples.
const BATCH: u64 = 256;

fn estimators(c: &mut Criterion) {
    let ray = study::study_ray().expect("the study's ray is valid");
    let cases = study::cases(&ray).expect("the study's media are valid");
    for case in &cases {
        let mut group = c.benchmark_group(case.name);
        group
            .throughput(Throughput::Elements(BATCH))
            .sampling_mode(SamplingMode::Flat)
            .warm_up_time(Duration::from_millis(300))
            .measurement_time(Duration::from_millis(700))
            .sample_size(20);
        for spec in study::ESTIMATORS.iter() {
            for k in study::KS {
                let mut seed = study::row_seed(1, case.name, spec.name, k);
                // A row the study could not run is a setup error, reported before timing.
                spec.measure(Engine::lanes(), case, k, &ray, BATCH, seed)
                    .expect("the study's rows are valid");
                group.bench_function(BenchmarkId::new(spec.name, format!("k={k}")), |b| {
                    b.iter(|| {
                        seed = seed.wrapping_add(1);
                        black_box(spec.measure(Engine::lanes(), case, k, &ray, BATCH, seed))
                    })
                });
            }
        }
        group.finish();
    }
}

criterion_group!(benches, estimators);

/// criterion_main!, inside a one-thread rayon pool: the figures are per core, as the study's,
/// and no iteration pays for entering the pool (criterion itself is not `Send`, so it is
/// built inside).
fn main() {
    let pool = study::single_thread_pool().expect("a one-thread pool");
    pool.install(|| {
        benches();
        Criterion::default().configure_from_args().final_summary();
    });
}
