//! The batch API's throughput against the scalar path, measured in one run: tentative
//! collisions per second of ratio tracking, scalar and SIMD-batched, on one and two threads
//! (local rayon pools), for the targets' media at majorant looseness k = 1, 4, 16, 64.
//!
//! ```text
//! cargo run --release --example throughput            # the full table
//! cargo run --release --example throughput -- --quick # k = 16 only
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
