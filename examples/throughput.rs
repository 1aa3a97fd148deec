//! The batch API's throughput against the scalar path, measured in one run: tentative
//! collisions per second of ratio tracking, scalar and SIMD-batched, on one and two threads
//! (local rayon pools), for the targets' media at majorant looseness k = 1, 4, 16, 64.
//!
//! ```text
//! cargo run --release --example throughput            # the full table
//! cargo run --release --example throughput -- --quick # k = 16 only
//! taskset -c 1 cargo run --release --example throughput -- --walk  # the majorant walk's cost
//! ```
//!
//! Every medium has majorant optical depth about `3 k` along its segment (48 tentative
//! collisions per estimate at k = 16): homogeneous density 1 over `[0, 3]`;
//! `0.5 + 2.5 sin^2(5 x)` over `[0, 1]` of +x (`Procedural::sin2(0.5, 2.5, 5.0, 3.0)`); a
//! 64^3 trilinear voxel grid of densities in `[0, 3]` over the unit cube with one global
//! majorant (`with_majorant_resolution([1, 1, 1])`), along one ray through it
//! (`estimate_stats`, as the other two) and as a wavefront of 32768 rays in all directions
//! through its centre (`estimate_batch`, each ray its own majorant walk).
//!
//! Each figure is the best of five windows of about 0.2 s, the configurations of a row
//! taking their windows in turn, so that other work on a shared machine disturbs them as
//! little and as evenly as possible. Two rates are printed for one thread: per
//! second of wall-clock time, and per second of the thread's CPU time (from
//! `/proc/thread-self/schedstat`, Linux), which is what one core delivers. "batch/scalar"
//! and "2t/1t" are ratios of wall-clock rates measured in this run.

#[allow(dead_code)]
#[path = "efficiency/study.rs"]
mod study;

use nulltrack::simd::fearless_simd::Level;
use nulltrack::{
    Aabb, Homogeneous, Loosened, Medium, Procedural, RatioTracking, Ray, Vec3, VoxelGrid, batch,
};
use std::time::Instant;

/// CPU time of the calling thread so far, in seconds (Linux; 0 elsewhere).
fn thread_cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .next()
                .and_then(|x| x.parse::<u64>().ok())
        })
        .unwrap_or(0) as f64
        * 1e-9
}

/// CPU time of the pool's threads so far, in seconds.
fn pool_cpu_seconds(pool: &rayon::ThreadPool) -> f64 {
    pool.broadcast(|_| thread_cpu_seconds()).iter().sum()
}

/// The work of one measurement: `n` estimates over one segment, or a wavefront.
enum Work {
    Stats(Ray, f32, u64),
    Wave(Vec<Ray>, Vec<f32>),
}

/// The best rates of one configuration: collisions per wall second, collisions per CPU
/// second, estimates per wall second.
#[derive(Clone, Copy, Default)]
struct Rates {
    wall: f64,
    cpu: f64,
    estimates: f64,
}

/// A configuration being measured: the scalar or the batched path on a pool.
struct Config<'a, M> {
    medium: &'a M,
    work: &'a Work,
    scalar: bool,
    pool: rayon::ThreadPool,
    seed: u64,
    best: Rates,
}

impl<'a, M: Medium> Config<'a, M> {
    fn new(medium: &'a M, work: &'a Work, scalar: bool, threads: usize) -> Self {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut c = Config {
            medium,
            work,
            scalar,
            pool,
            seed: 0,
            best: Rates::default(),
        };
        c.run();
        c
    }

    /// One call: its collisions and estimates.
    fn run(&mut self) -> (u64, u64) {
        let e = RatioTracking::default();
        let (m, seed, scalar) = (self.medium, self.seed, self.scalar);
        self.seed += 1;
        let work = self.work;
        self.pool.install(|| match work {
            Work::Stats(ray, t, n) => {
                let n = if scalar { *n / 4 } else { *n };
                let s = if scalar {
                    batch::estimate_stats_scalar(&e, m, ray, *t, n, seed)
                } else {
                    batch::estimate_stats(&e, m, ray, *t, n, seed)
                }
                .unwrap();
                (s.collisions, s.n)
            }
            Work::Wave(rays, t) => {
                let out = if scalar {
                    batch::estimate_batch_scalar(&e, m, rays, t, seed)
                } else {
                    batch::estimate_batch(&e, m, rays, t, seed)
                }
                .unwrap();
                (
                    out.iter().map(|x| x.collisions as u64).sum(),
                    out.len() as u64,
                )
            }
        })
    }

    /// Calls for about 0.2 s; keep the best rates.
    fn window(&mut self) {
        let (t0, c0) = (Instant::now(), pool_cpu_seconds(&self.pool));
        let (mut coll, mut est) = (0u64, 0u64);
        while t0.elapsed().as_secs_f64() < 0.2 {
            let (c, n) = self.run();
            coll += c;
            est += n;
        }
        let wall = t0.elapsed().as_secs_f64();
        // The CPU time of all the pool's threads: collisions per CPU second is per core.
        let cpu = pool_cpu_seconds(&self.pool) - c0;
        let b = &mut self.best;
        b.wall = b.wall.max(coll as f64 / wall);
        b.cpu = b.cpu.max(coll as f64 / cpu);
        b.estimates = b.estimates.max(est as f64 / wall);
    }
}

/// The scalar path on one thread and the batched path on one and two, their windows taken
/// in turn so that a burst of other work on the machine does not fall on one of them only.
fn measure<M: Medium>(m: &M, work: &Work) -> [Rates; 3] {
    let mut configs = [
        Config::new(m, work, true, 1),
        Config::new(m, work, false, 1),
        Config::new(m, work, false, 2),
    ];
    for _ in 0..ROUNDS {
        for c in configs.iter_mut() {
            c.window();
        }
    }
    configs.map(|c| c.best)
}

/// Windows per configuration.
const ROUNDS: usize = 5;

fn main() {
    if std::env::args().any(|a| a == "--walk") {
        walk_cost::run();
        return;
    }
    let quick = std::env::args().any(|a| a == "--quick");
    let ks: &[f32] = if quick {
        &[16.0]
    } else {
        &[1.0, 4.0, 16.0, 64.0]
    };
    println!("SIMD level: {:?}", Level::new());
    let head = [
        [
            "medium",
            "k",
            "scalar 1t",
            "batch 1t",
            "batch 2t",
            "batch 1t",
            "batch 2t",
            "batch/",
            "2t/1t",
            "scalar 1t",
            "batch 1t",
        ],
        [
            "", "", "M coll/s", "M coll/s", "M coll/s", "M/cpu-s", "M/cpu-s", "scalar", "",
            "M est/s", "M est/s",
        ],
    ];
    for h in head {
        println!(
            "{:<13} {:>3} {:>10} {:>10} {:>10} {:>10} {:>10} {:>8} {:>6} {:>9} {:>9}",
            h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8], h[9], h[10]
        );
    }

    let x_ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
    let grid = VoxelGrid::from_fn([64, 64, 64], Aabb::unit(), |p| {
        1.5 + 1.5 * (7.0 * p.x).sin() * (5.0 * p.y + 1.0).sin() * (3.0 * p.z + 2.0).sin()
    })
    .unwrap()
    .with_majorant_resolution([1, 1, 1])
    .unwrap();
    let grid_ray = Ray::new(Vec3::new(0.0, 0.3, 0.6), Vec3::new(1.0, 0.2, 0.1)).unwrap();
    // Rays from just outside the cube through its centre, in a deterministic spread of
    // directions (a Fibonacci sphere).
    let wave: Vec<Ray> = (0..32768)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / 32768.0;
            let phi = i as f32 * 2.399_963;
            let r = (1.0 - z * z).sqrt();
            let d = Vec3::new(r * phi.cos(), r * phi.sin(), z);
            Ray::new(Vec3::splat(0.5) - 0.9 * d, d).unwrap()
        })
        .collect();
    let wave_t = vec![1.8f32; wave.len()];

    type Row = Box<dyn Fn() -> [Rates; 3]>;
    for &k in ks {
        let n = (4_000_000.0 / k) as u64;
        let rows: Vec<(&str, Row)> = vec![
            ("homogeneous", {
                let m = Loosened::new(Homogeneous::new(1.0).unwrap(), k).unwrap();
                let w = Work::Stats(x_ray, 3.0, n);
                Box::new(move || measure(&m, &w))
            }),
            ("sin2", {
                let m = Loosened::new(Procedural::sin2(0.5, 2.5, 5.0, 3.0).unwrap(), k).unwrap();
                let w = Work::Stats(x_ray, 1.0, n);
                Box::new(move || measure(&m, &w))
            }),
            ("voxel 64^3", {
                let m = Loosened::new(grid.clone(), k).unwrap();
                let w = Work::Stats(grid_ray, 2.0, n);
                Box::new(move || measure(&m, &w))
            }),
            ("voxel, wave", {
                let m = Loosened::new(grid.clone(), k).unwrap();
                let w = Work::Wave(wave.clone(), wave_t.clone());
                Box::new(move || measure(&m, &w))
            }),
        ];
        for (name, f) in rows {
            let [s1, b1, b2] = f();
            println!(
                "{:<13} {:>3} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>7.1}x {:>5.2}x {:>9.2} {:>9.2}",
                name,
                k,
                s1.wall * 1e-6,
                b1.wall * 1e-6,
                b2.wall * 1e-6,
                b1.cpu * 1e-6,
                b2.cpu * 1e-6,
                b1.wall / s1.wall,
                b2.wall / b1.wall,
                s1.estimates * 1e-6,
                b1.estimates * 1e-6
            );
        }
    }
}

/// `--walk`: the majorant walk's cost, scalar and lanes, one thread (per second of the
/// thread's CPU time): for each voxel grid,
/// majorant resolution and estimator, the time per estimate, lookups and segments per
/// estimate, and a least-squares fit `ns = a + b lookups + c segments` over the ratio
/// tracking rows of each path (`a` the cost of an estimate, `b` of a lookup, `c` of a
/// majorant cell crossed). Segments are counted by walking the medium's majorants
/// (`Medium::majorants_for` with the estimator's use).
mod walk_cost {
    use nulltrack::{
        Aabb, DeltaTracking, Loosened, Medium, RatioTracking, Ray, SegmentUse,
        TransmittanceEstimator, Vec3, VoxelGrid, batch,
    };

    /// The efficiency study's spiky grid (`examples/efficiency/study.rs`): smooth density in
    /// [0.1, 1.9] on 32^3 with six voxels at 40, one next to the ray below; the grid the
    /// sweep and the cost model's pinned choices use.
    fn spiky() -> VoxelGrid {
        crate::study::spiky_grid().expect("the study's grid is valid")
    }

    /// A cloud-like grid: a soft-edged blob of density up to 8 in a 40 x 24 x 16 box,
    /// nearly empty around it (the issue's grid's shape).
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

    /// The wavefront's rays, their `t_max` and their exact transmittances.
    fn wave(
        grid: &VoxelGrid,
        center: Vec3,
        radius: f32,
        n: usize,
    ) -> (Vec<Ray>, Vec<f32>, Vec<f64>) {
        let rays = (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
                let phi = i as f32 * 2.399_963;
                let r = (1.0 - z * z).sqrt();
                let d = Vec3::new(r * phi.cos(), r * phi.sin(), z);
                Ray::new(center - radius * d, d).unwrap()
            })
            .collect::<Vec<_>>();
        let t = vec![2.0 * radius; n];
        let exact = rays
            .iter()
            .map(|r| {
                (-nulltrack::reference::voxel_optical_depth(grid, r, 2.0 * radius).unwrap()).exp()
            })
            .collect();
        (rays, t, exact)
    }

    /// Segments the walk of `e` would use along `ray` (all of them: a delta walk stops
    /// earlier, so its figure is an upper bound).
    fn count<M: Medium>(m: &M, ray: &Ray, t: f32, use_: SegmentUse) -> usize {
        m.majorants_for(ray, t, use_)
            .filter(|s| s.t_max > s.t_min)
            .count()
    }

    struct Row {
        ns: f64,
        lookups: f64,
        segments: f64,
        /// The variance of an estimate: along the one ray, the sample variance; on the
        /// wavefront, the mean over rays of `(X - T_ray)^2` (`T_ray` exact).
        variance: f64,
    }

    fn time<E: TransmittanceEstimator, M: Medium>(
        e: &E,
        m: &M,
        use_: SegmentUse,
        single: Option<(Ray, f32)>,
        wave: &(Vec<Ray>, Vec<f32>, Vec<f64>),
        scalar: bool,
    ) -> Row {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let call = |seed: u64, n: u64| -> (f64, f64, f64) {
            pool.install(|| match single {
                Some((ray, t)) => {
                    let s = if scalar {
                        batch::estimate_stats_scalar(e, m, &ray, t, n, seed)
                    } else {
                        batch::estimate_stats(e, m, &ray, t, n, seed)
                    }
                    .unwrap();
                    (s.n as f64, s.mean_lookups * s.n as f64, s.variance)
                }
                None => {
                    let out = if scalar {
                        batch::estimate_batch_scalar(e, m, &wave.0, &wave.1, seed)
                    } else {
                        batch::estimate_batch(e, m, &wave.0, &wave.1, seed)
                    }
                    .unwrap();
                    let var = out
                        .iter()
                        .zip(&wave.2)
                        .map(|(x, &t)| (x.value as f64 - t).powi(2))
                        .sum::<f64>()
                        / out.len() as f64;
                    (
                        out.len() as f64,
                        out.iter().map(|x| x.lookups as f64).sum(),
                        var,
                    )
                }
            })
        };
        // Calls of about 20 ms of the pool thread's CPU time (a shared machine deschedules
        // the thread; its CPU time is what one core spends), the best of five.
        let cpu = || super::pool_cpu_seconds(&pool);
        let mut n = 2_000u64;
        loop {
            let c0 = cpu();
            call(99, n);
            if cpu() - c0 > 0.01 || n > 1 << 22 {
                break;
            }
            n *= 2;
        }
        let mut best = f64::INFINITY;
        let (mut estimates, mut lookups, mut variance) = (0.0, 0.0, 0.0);
        for seed in 0..5 {
            let c0 = cpu();
            let (k, l, v) = call(seed, n);
            let ns = (cpu() - c0) * 1e9 / k;
            best = best.min(ns);
            estimates += k;
            lookups += l;
            variance += v * k;
        }
        let segments = match single {
            Some((ray, t)) => count(m, &ray, t, use_) as f64,
            None => {
                wave.0
                    .iter()
                    .zip(&wave.1)
                    .map(|(r, &t)| count(m, r, t, use_))
                    .sum::<usize>() as f64
                    / wave.0.len() as f64
            }
        };
        Row {
            ns: best,
            lookups: lookups / estimates,
            segments,
            variance: variance / estimates,
        }
    }

    fn print_row(name: &str, label: &str, est: &str, work: &str, path: &str, r: &Row) {
        println!(
            "{:<14} {:>7} {:<10} {:<6} {:<6} {:>9.1} {:>8.1} {:>8.1} {:>9.2} {:>10.3e} {:>10.3e}",
            name,
            label,
            est,
            work,
            path,
            r.ns,
            r.lookups,
            r.segments,
            r.ns / r.lookups,
            r.variance,
            1e9 / (r.variance * r.ns)
        );
    }

    /// The DDA alone: walking every ray's segments (no estimator), ns per segment yielded
    /// and per majorant cell crossed, for the grid's explicit resolutions and the
    /// structures as read.
    fn dda_alone(name: &str, grid: &VoxelGrid, rays: &[Ray], t: &[f32]) {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let cpu = || super::pool_cpu_seconds(&pool);
        let walk = |m: &VoxelGrid, u: SegmentUse| -> (f64, f64) {
            pool.install(|| {
                let mut best = f64::INFINITY;
                let mut segs = 0usize;
                for _ in 0..5 {
                    let c0 = cpu();
                    segs = 0;
                    let mut acc = 0.0f32;
                    for _ in 0..8 {
                        for (r, &tm) in rays.iter().zip(t) {
                            for s in m.majorants_for(r, tm, u) {
                                acc += s.majorant;
                                segs += 1;
                            }
                        }
                    }
                    std::hint::black_box(acc);
                    best = best.min(cpu() - c0);
                }
                (
                    best * 1e9 / segs as f64,
                    segs as f64 / (8 * rays.len()) as f64,
                )
            })
        };
        for mres in [4usize, 16, 32] {
            let g = grid
                .clone()
                .with_majorant_resolution(grid.resolution().map(|n| n.min(mres)))
                .unwrap();
            let (ns, per_ray) = walk(&g, SegmentUse::Bound);
            println!("DDA alone {name} cells {mres}: {ns:.1} ns a cell, {per_ray:.1} cells a ray");
        }
        for u in [SegmentUse::Bound, SegmentUse::Rate] {
            let c = grid.majorant_choice(u);
            let cells = grid.clone().with_majorant_resolution(c.resolution).unwrap();
            let (_, cells_per_ray) = walk(&cells, SegmentUse::Bound);
            let (ns, per_ray) = walk(grid, u);
            println!(
                "DDA alone {name} as read {u:?} {:?} k {}: {ns:.1} ns a segment, {per_ray:.1} segments a ray ({cells_per_ray:.1} cells: {:.1} ns a cell)",
                c.resolution,
                c.k,
                ns * per_ray / cells_per_ray
            );
        }
    }

    /// Least squares `ns = a + b lookups + c segments`.
    fn fit(rows: &[&Row]) -> [f64; 3] {
        let mut ata = [[0.0f64; 3]; 3];
        let mut atb = [0.0f64; 3];
        for r in rows {
            let x = [1.0, r.lookups, r.segments];
            for i in 0..3 {
                for j in 0..3 {
                    ata[i][j] += x[i] * x[j];
                }
                atb[i] += x[i] * r.ns;
            }
        }
        // Gaussian elimination on the 3 x 3 normal equations.
        for c in 0..3 {
            let p = ata[c][c];
            for r in c + 1..3 {
                let f = ata[r][c] / p;
                let pivot_row = ata[c];
                for (a, b) in ata[r].iter_mut().zip(pivot_row).skip(c) {
                    *a -= f * b;
                }
                atb[r] -= f * atb[c];
            }
        }
        let mut x = [0.0; 3];
        for c in (0..3).rev() {
            let s: f64 = (c + 1..3).map(|k| ata[c][k] * x[k]).sum();
            x[c] = (atb[c] - s) / ata[c][c];
        }
        x
    }

    pub fn run() {
        let grids: [(&str, VoxelGrid, Ray, f32); 2] = [
            (
                "spiky 32^3",
                spiky(),
                Ray::new(Vec3::new(0.0, 0.45, 0.55), Vec3::X).unwrap(),
                1.0,
            ),
            (
                "blob 40x24x16",
                blob(),
                Ray::new(
                    Vec3::new(0.0, 0.75, 0.85),
                    Vec3::new(1.0, 0.05, 0.02).normalize(),
                )
                .unwrap(),
                2.6,
            ),
        ];
        println!(
            "{:<14} {:>7} {:<10} {:<6} {:<6} {:>9} {:>8} {:>8} {:>9} {:>10} {:>10}",
            "grid",
            "mres",
            "estimator",
            "work",
            "path",
            "ns/est",
            "lookups",
            "segs",
            "ns/lookup",
            "variance",
            "1/(var s)"
        );
        for (name, grid, ray, t) in grids {
            let b = grid.bounds();
            let c = 0.5 * (b.min() + b.max());
            let w = wave(&grid, c, 0.5 * (b.max() - b.min()).length(), 4096);
            let mut fits: Vec<(String, Vec<Row>)> = Vec::new();
            for single in [true, false] {
                for scalar in [true, false] {
                    let mut ratio_rows = Vec::new();
                    for mres in [0usize, 1, 4, 16, 32] {
                        let res = grid.resolution().map(|n| n.min(mres.max(1)));
                        let g = if mres == 0 {
                            grid.clone()
                        } else {
                            grid.clone().with_majorant_resolution(res).unwrap()
                        };
                        let label = if mres == 0 {
                            "as read".to_string()
                        } else {
                            format!("{}", mres)
                        };
                        let work = if single { Some((ray, t)) } else { None };
                        let (wk, path) = (
                            if single { "ray" } else { "wave" },
                            if scalar { "scalar" } else { "lanes" },
                        );
                        for k in [1.0f32, 4.0] {
                            let m = Loosened::new(&g, k).unwrap();
                            let r = time(
                                &RatioTracking::default(),
                                &m,
                                SegmentUse::Rate,
                                work,
                                &w,
                                scalar,
                            );
                            print_row(name, &label, &format!("ratio k{k}"), wk, path, &r);
                            ratio_rows.push(r);
                        }
                        let r = time(
                            &RatioTracking::default(),
                            &g,
                            SegmentUse::Rate,
                            work,
                            &w,
                            scalar,
                        );
                        print_row(name, &label, "ratio", wk, path, &r);
                        // The grid's own majorant grid as it is (`Loosened` with k = 1 is
                        // an explicit setting): the structure delta tracking walked before
                        // the cost model.
                        let r = time(
                            &DeltaTracking::default(),
                            &Loosened::new(&g, 1.0).unwrap(),
                            SegmentUse::Bound,
                            work,
                            &w,
                            scalar,
                        );
                        print_row(name, &label, "delta k1", wk, path, &r);
                        let r = time(
                            &DeltaTracking::default(),
                            &g,
                            SegmentUse::Bound,
                            work,
                            &w,
                            scalar,
                        );
                        print_row(name, &label, "delta", wk, path, &r);
                    }
                    fits.push((
                        format!(
                            "{name} {} {}",
                            if single { "ray" } else { "wave" },
                            if scalar { "scalar" } else { "lanes" }
                        ),
                        ratio_rows,
                    ));
                }
            }
            dda_alone(name, &grid, &w.0, &w.1);
            for (label, rows) in &fits {
                let rows: Vec<&Row> = rows.iter().collect();
                let [a, b, c] = fit(&rows);
                println!("fit {label}: ns/estimate {a:.1}, ns/lookup {b:.2}, ns/segment {c:.2}");
            }
        }
    }
}
