//! One 3-channel walk against three monochrome walks (issue 16's figures): per channel the
//! variance, and for all three channels together the cost (lookups and time) and the
//! efficiency, `1 / (variance * cost)`, as a ratio of the chromatic walk's to the three
//! monochrome walks'.
//!
//! ```text
//! taskset -c 1 cargo run --release --example chromatic            # 200000 estimates a row
//! taskset -c 1 cargo run --release --example chromatic -- --quick # 20000
//! taskset -c 1 cargo run --release --example chromatic -- --layouts          # 1000000
//! taskset -c 1 cargo run --release --example chromatic -- --layouts --quick  # 100000
//! taskset -c 1 cargo run --release --example chromatic -- --layouts --marching  # 1000000
//! taskset -c 1 cargo run --release --example chromatic -- --vdb   # 2^20 lookups
//! ```
//!
//! # The batch's two layouts (`--layouts`)
//!
//! A chromatic batch can put the SIMD lanes across estimates, (a) 16 walks of 3 channels
//! each (`Channels<3, f32x16>`, the batch API's default for the trackers), or leave one
//! walk with its 3 channels side by side in one `Channels<3>` per estimate, (b) (the scalar
//! engine, `Engine::Scalar`). Both run through `batch::estimate_channels_stats_with` on one
//! thread, on the same streams (so the means agree to the printed digits), best of 5
//! windows; the media as below, the fog 4 times as dense so that its walks are not empty.
//!
//! From `taskset -c 1 cargo run --release --example chromatic -- --layouts` (AVX2, an AMD
//! EPYC shared with other jobs; one run, ratios only), nanoseconds per 3-channel estimate:
//!
//! | medium | estimator | lookups | ns (a) lanes | ns (b) scalar | (b)/(a) |
//! | --- | --- | --- | --- | --- | --- |
//! | RGB fog x4 | Ratio | 8.0 | 245 | 369 | 1.51 |
//! | RGB fog x4 | Residual | 0.0 | 147 | 40 | 0.27 |
//! | RGB fog x4 | NextFlightRatio | 8.0 | 312 | 640 | 2.05 |
//! | RGB fog x4 | Delta | 3.4 | 141 | 147 | 1.04 |
//! | RGB fog x4 | Spectral | 2.1 | 130 | 143 | 1.10 |
//! | tinted sin2 | Ratio | 6.0 | 199 | 641 | 3.22 |
//! | tinted sin2 | Residual | 5.0 | 195 | 547 | 2.80 |
//! | tinted sin2 | NextFlightRatio | 6.0 | 259 | 736 | 2.84 |
//! | tinted sin2 | Delta | 4.0 | 220 | 566 | 2.57 |
//! | tinted sin2 | Spectral | 2.9 | 214 | 508 | 2.37 |
//! | chromatic cloud | Ratio | 161.4 | 25901 | 33900 | 1.31 |
//! | chromatic cloud | Residual | 107.6 | 20020 | 27271 | 1.36 |
//! | chromatic cloud | NextFlightRatio | 22.0 | 3797 | 4346 | 1.14 |
//! | chromatic cloud | Delta | 12.0 | 2032 | 2978 | 1.47 |
//! | chromatic cloud | Spectral | 10.0 | 1596 | 2442 | 1.53 |
//! | tinted cloud | Ratio | 138.7 | 7920 | 15747 | 1.99 |
//! | tinted cloud | Residual | 116.1 | 7760 | 17591 | 2.27 |
//! | tinted cloud | NextFlightRatio | 18.7 | 1420 | 2891 | 2.04 |
//! | tinted cloud | Delta | 10.2 | 719 | 1554 | 2.16 |
//! | tinted cloud | Spectral | 8.6 | 680 | 1478 | 2.17 |
//!
//! The lanes win from a few lookups per walk on (1.1 to 3.2 times here), most where a
//! lookup is cheap to vectorise (a tinted medium: one lane lookup for all channels); on
//! the 3-grid cloud each lane lookup is three gathered trilinear lookups and the gain is
//! smaller. Walks of one or two collisions in fog are a draw, and residual ratio tracking
//! in homogeneous fog, exact with no lookup at all, is 3.7 times faster on the scalar
//! engine: the lanes' per-estimate work (refilling a lane, the slow path's `N`-channel
//! bookkeeping) is all there is. The batch API's default is therefore the lanes for every
//! tracker and spectral tracking; `Engine::Scalar` remains for lookup-free walks.
//!
//! ## The power series and ray marching (`--layouts --marching`)
//!
//! Their lanes are across one estimate's lookups (a block of up to 16 comb points or sure
//! terms per `densities_lanes` call, every channel from that lookup, channel 0's draws and
//! lookups replayed to the others), against (b) their scalar chromatic estimate per job.
//! From `taskset -c 1 cargo run --release --example chromatic -- --layouts --marching
//! --quick` (100000 estimates a row, AVX2, the shared EPYC at a load of about 7 on its 2
//! cores; one run, ratios only):
//!
//! | medium | estimator | lookups | ns (a) lanes | ns (b) scalar | (b)/(a) |
//! | --- | --- | --- | --- | --- | --- |
//! | RGB fog x4 | SeriesCumulative | 16.6 | 1421 | 1419 | 1.00 |
//! | RGB fog x4 | SeriesCmf | 16.8 | 1255 | 1808 | 1.44 |
//! | RGB fog x4 | UnbiasedMarching | 17.2 | 796 | 989 | 1.24 |
//! | RGB fog x4 | DebiasedMarching | 9.0 | 401 | 654 | 1.63 |
//! | tinted sin2 | SeriesCumulative | 14.8 | 2310 | 2205 | 0.95 |
//! | tinted sin2 | SeriesCmf | 13.7 | 1421 | 1858 | 1.31 |
//! | tinted sin2 | UnbiasedMarching | 14.5 | 687 | 1419 | 2.07 |
//! | tinted sin2 | DebiasedMarching | 6.8 | 530 | 902 | 1.70 |
//! | chromatic cloud | SeriesCumulative | 1277.3 | 388866 | 499400 | 1.28 |
//! | chromatic cloud | SeriesCmf | 532.7 | 111741 | 172212 | 1.54 |
//! | chromatic cloud | UnbiasedMarching | 492.8 | 144048 | 138551 | 0.96 |
//! | chromatic cloud | DebiasedMarching | 532.4 | 122800 | 101127 | 0.82 |
//! | tinted cloud | SeriesCumulative | 642.0 | 138742 | 169800 | 1.22 |
//! | tinted cloud | SeriesCmf | 281.4 | 56840 | 59559 | 1.05 |
//! | tinted cloud | UnbiasedMarching | 257.6 | 28799 | 35032 | 1.22 |
//! | tinted cloud | DebiasedMarching | 268.4 | 25549 | 34953 | 1.37 |
//!
//! The cumulative power series runs the scalar estimate on both (its every lookup depends
//! on the one before): its rows measure the noise and the kept allocations, 0.95 to 1.28.
//! The lanes gain most where a lookup is cheap to vectorise (`sin2`, 1.3 to 2.1 times);
//! on the grids the AVX2 gathers of this CPU cost about what scalar loads do (the
//! monochrome ray marching's lanes on one channel of the cloud: 1.1 times its scalar
//! path), and the per-estimate work the lanes do not touch, `N` runs of the roulette and
//! pivoted series and the record's replay, bounds the gain (in a separate run the
//! chromatic lanes cost 5 to 9 times one monochrome lane estimate on `sin2`, for 3
//! channels' arithmetic: the replay's bookkeeping is the next thing to make cheaper).
//!
//! ## A Vec3 VDB grid's lookup (`--vdb`)
//!
//! From `taskset -c 1 cargo run --release --example chromatic -- --vdb` (2^20 points
//! uniform in `rgb_blosc.vdb`'s index box with a margin, one run, same machine and load),
//! nanoseconds per lookup of all 3 channels:
//!
//! | lookup | lanes (16 a call) | point by point |
//! | --- | --- | --- |
//! | ChromaticVdbGrid::densities(_lanes) | 79.5 | 36.8 |
//! | 3 x VdbGrid::density(_lanes) | 85.7 | 49.6 |
//! | densities_per_lane (no override) | 39.9 | |
//!
//! One descent for the three channels makes the grid's lane lookup 1.08 times as fast as
//! three monochrome lane lookups, and its scalar lookup 1.35 times. On this CPU (AMD EPYC,
//! AVX2, whose gathers are slow) the lane lookups of the VDB trees, monochrome or not, cost
//! about twice the scalar ones at scattered points, so the per-lane default is the faster
//! here; the override is bitwise the scalar densities, as `VdbGrid::density_lanes` is, and
//! gains where gathers are cheap.
//!
//! The monochrome walks are native monochrome media, each with its own channel's bounds
//! (its tighter majorant): `Homogeneous`, a closure `Procedural`, and the chromatic grid's
//! channel `VoxelGrid`s. The chromatic walk samples at the shared rate, the largest of the
//! channels' bounds, and looks all three channels up at each collision. The media: RGB fog
//! (densities 0.5, 1, 2 over length 1), sin2 (`Procedural::sin2(0.5, 2.5, 5.0, 3.0)`)
//! tinted by (0.5, 1, 2) over `[0, 1]`, and a chromatic cloud, a 48^3 grid of three
//! Gaussian puffs whose blue channel is denser in the core (16^3 majorant cells), along a
//! diagonal through it; and the tinted cloud, the cloud's green channel as one density grid
//! times (0.6, 1, 1.5) (`TintedMedium`: one lookup, one majorant walk), against three
//! grids of the scaled samples.
//!
//! The power series and ray marching run their chromatic form (one comb for every channel,
//! the shared majorant as every channel's control) against the monochrome ones with each
//! channel's own majorant as control.
//!
//! Columns: `var c/m` the chromatic over the monochrome variance per channel (R, G, B);
//! `lookups c/m` and `time c/m` the chromatic walk's cost over the sum of the three
//! monochrome walks'; `eff c/m (time)` per channel, `(var_m * time_m) / (var_c * time_c)`,
//! above 1 where one chromatic walk is the better buy for that channel. Times are one run's
//! on a shared machine: ratios only, pinned with `taskset -c 1`.

use nulltrack::batch::{self, Engine};
use nulltrack::medium::{
    ChromaticHomogeneous, ChromaticMedium, ChromaticProcedural, ChromaticVoxelGrid, TintedMedium,
};
use nulltrack::{
    Aabb, ChromaticEstimator, DebiasedRayMarching, DeltaTracking, Homogeneous, Medium,
    NextFlightRatioTracking, PowerSeriesCmf, PowerSeriesCumulative, Procedural, RatioTracking, Ray,
    ResidualRatioTracking, SpectralNorm, SpectralTracking, TransmittanceEstimator,
    UnbiasedRayMarching, Vec3, VoxelGrid,
};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::time::Instant;

/// Welford's running mean and variance, in f64.
#[derive(Clone, Copy, Default)]
struct Acc {
    n: f64,
    mean: f64,
    m2: f64,
}

impl Acc {
    fn push(&mut self, x: f32) {
        let x = x as f64;
        self.n += 1.0;
        let d = x - self.mean;
        self.mean += d / self.n;
        self.m2 += d * (x - self.mean);
    }
    fn mean(&self) -> f64 {
        self.mean
    }
    fn var(&self) -> f64 {
        self.m2 / (self.n - 1.0)
    }
}

/// What a set of walks gave: per channel the moments, and the lookups and the best
/// seconds per estimate (of all three channels).
struct Run {
    acc: [Acc; 3],
    lookups: u64,
    n: u64,
    best: f64,
}

impl Run {
    fn new() -> Run {
        Run {
            acc: [Acc::default(); 3],
            lookups: 0,
            n: 0,
            best: f64::INFINITY,
        }
    }
    fn lookups(&self) -> f64 {
        self.lookups as f64 / self.n as f64
    }
    /// Times one window of `n` estimates made by `one`, which returns the lookups and
    /// pushes the values.
    fn window(&mut self, n: u64, mut one: impl FnMut(&mut [Acc; 3]) -> u32) {
        let start = Instant::now();
        for _ in 0..n {
            self.lookups += one(&mut self.acc) as u64;
        }
        self.best = self.best.min(start.elapsed().as_secs_f64() / n as f64);
        self.n += n;
    }
}

#[derive(Clone, Copy, Debug)]
enum Which {
    Ratio,
    Residual,
    NextFlightRatio,
    Delta,
    Spectral,
    SpectralMax,
    UnbiasedMarching,
    DebiasedMarching,
    SeriesCmf,
    SeriesCumulative,
}

/// One chromatic estimate of `w`, its values pushed; returns its lookups.
fn chromatic_one<M: ChromaticMedium<3>>(
    w: Which,
    m: &M,
    ray: &Ray,
    t: f32,
    rng: &mut Pcg64,
    acc: &mut [Acc; 3],
) -> u32 {
    let e = match w {
        Which::Ratio => RatioTracking::new().estimate_channels(m, ray, t, rng),
        Which::Residual => ResidualRatioTracking::new().estimate_channels(m, ray, t, rng),
        Which::NextFlightRatio => NextFlightRatioTracking::new().estimate_channels(m, ray, t, rng),
        Which::Delta => DeltaTracking::new().estimate_channels(m, ray, t, rng),
        Which::Spectral => SpectralTracking::new().estimate_channels(m, ray, t, rng),
        Which::SpectralMax => SpectralTracking::new()
            .with_norm(SpectralNorm::Maximum)
            .estimate_channels(m, ray, t, rng),
        Which::UnbiasedMarching => UnbiasedRayMarching::default().estimate_channels(m, ray, t, rng),
        Which::DebiasedMarching => DebiasedRayMarching::default().estimate_channels(m, ray, t, rng),
        Which::SeriesCmf => PowerSeriesCmf::default().estimate_channels(m, ray, t, rng),
        Which::SeriesCumulative => PowerSeriesCumulative::new().estimate_channels(m, ray, t, rng),
    };
    for (a, v) in acc.iter_mut().zip(e.values) {
        a.push(v);
    }
    e.lookups
}

/// Three monochrome estimates of `w`'s monochrome counterpart (spectral tracking's is delta
/// tracking), one per channel, their values pushed; returns their lookups.
fn mono_one<M: Medium>(
    w: Which,
    channels: &[M; 3],
    ray: &Ray,
    t: f32,
    rng: &mut Pcg64,
    acc: &mut [Acc; 3],
) -> u32 {
    let mut lookups = 0;
    for (a, m) in acc.iter_mut().zip(channels) {
        let e = match w {
            Which::Ratio => RatioTracking::new().estimate(m, ray, t, rng),
            Which::Residual => ResidualRatioTracking::new().estimate(m, ray, t, rng),
            Which::NextFlightRatio => NextFlightRatioTracking::new().estimate(m, ray, t, rng),
            Which::Delta | Which::Spectral | Which::SpectralMax => {
                DeltaTracking::new().estimate(m, ray, t, rng)
            }
            Which::UnbiasedMarching => UnbiasedRayMarching::default().estimate(m, ray, t, rng),
            Which::DebiasedMarching => DebiasedRayMarching::default().estimate(m, ray, t, rng),
            Which::SeriesCmf => PowerSeriesCmf::default().estimate(m, ray, t, rng),
            Which::SeriesCumulative => PowerSeriesCumulative::new().estimate(m, ray, t, rng),
        };
        lookups += e.lookups;
        a.push(e.value);
    }
    lookups
}

/// Windows per configuration, taken in turn; the time is the best window's.
const WINDOWS: u64 = 5;

/// Both ways of `w` on one medium, `n` estimates each, and the table's row.
#[allow(clippy::too_many_arguments)]
fn compare<C: ChromaticMedium<3>, M: Medium>(
    name: &str,
    w: Which,
    chromatic: &C,
    mono: &[M; 3],
    ray: &Ray,
    t: f32,
    n: u64,
) {
    let (mut c, mut m) = (Run::new(), Run::new());
    let (mut rc, mut rm) = (Pcg64::seed_from_u64(1), Pcg64::seed_from_u64(2));
    for _ in 0..WINDOWS {
        c.window(n / WINDOWS, |acc| {
            chromatic_one(w, chromatic, ray, t, &mut rc, acc)
        });
        m.window(n / WINDOWS, |acc| mono_one(w, mono, ray, t, &mut rm, acc));
    }
    // Variances below 1e-12 are f32 rounding of an exact estimate: no ratio there.
    let exact = |v: f64| v <= 1e-12;
    let ratio = |i: usize, x: f64, y: f64| match (exact(c.acc[i].var()), exact(m.acc[i].var())) {
        (true, true) => "both exact".to_string(),
        (true, false) => "c exact".to_string(),
        (false, true) => "m exact".to_string(),
        (false, false) => format!("{:.3}", x / y),
    };
    let per = |f: &dyn Fn(usize) -> String| (0..3).map(f).collect::<Vec<_>>().join(", ");
    let var = per(&|i| ratio(i, c.acc[i].var(), m.acc[i].var()));
    let eff = |cost_c: f64, cost_m: f64| {
        per(&|i| ratio(i, m.acc[i].var() * cost_m, c.acc[i].var() * cost_c))
    };
    let (lookups, eff_lookups) = if m.lookups() > 0.0 {
        (
            format!(
                "{:.2} ({:.1} / {:.1})",
                c.lookups() / m.lookups(),
                c.lookups(),
                m.lookups()
            ),
            eff(c.lookups(), m.lookups()),
        )
    } else {
        ("none".to_string(), "-".to_string())
    };
    println!(
        "| {name} | {w:?} | {} | {var} | {lookups} | {:.2} | {eff_lookups} | {} |",
        per(&|i| format!("{:.4}", c.acc[i].mean())),
        c.best / m.best,
        eff(c.best, m.best),
    );
}

/// Three Gaussian puffs, the blue channel denser in the cores.
fn cloud() -> ChromaticVoxelGrid<3> {
    let puffs = [
        (Vec3::new(0.4, 0.45, 0.5), 0.18f32),
        (Vec3::new(0.62, 0.55, 0.45), 0.14),
        (Vec3::new(0.5, 0.35, 0.6), 0.1),
    ];
    ChromaticVoxelGrid::from_fn([48, 48, 48], Aabb::unit(), |p| {
        let d: f32 = puffs
            .iter()
            .map(|&(c, r)| 6.0 * (-(p - c).length_squared() / (r * r)).exp())
            .sum();
        [0.6 * d, d, 1.2 * d + 0.8 * d * d / 6.0]
    })
    .expect("a valid grid")
}

/// `batch::estimate_channels_stats_with` of `e`.
fn stats<E: ChromaticEstimator, M: ChromaticMedium<3>>(
    engine: Engine,
    e: &E,
    m: &M,
    ray: &Ray,
    t: f32,
    n: u64,
    seed: u64,
) -> Result<[batch::Stats; 3], batch::BatchError> {
    batch::estimate_channels_stats_with(engine, e, m, ray, t, n, seed)
}

/// `batch::estimate_channels_stats_with(engine, ...)` of `w`: per channel the means, the
/// mean lookups, and the best seconds per estimate over `WINDOWS` windows of `n / WINDOWS`.
fn layout_run<M: ChromaticMedium<3>>(
    w: Which,
    engine: Engine,
    m: &M,
    ray: &Ray,
    t: f32,
    n: u64,
) -> ([f64; 3], f64, f64) {
    let mut best = f64::INFINITY;
    let mut out = ([0.0; 3], 0.0);
    for k in 0..WINDOWS {
        let per = n / WINDOWS;
        let start = Instant::now();
        let s = match w {
            Which::Ratio => stats(engine, &RatioTracking::new(), m, ray, t, per, k),
            Which::Residual => stats(engine, &ResidualRatioTracking::new(), m, ray, t, per, k),
            Which::NextFlightRatio => {
                stats(engine, &NextFlightRatioTracking::new(), m, ray, t, per, k)
            }
            Which::Delta => stats(engine, &DeltaTracking::new(), m, ray, t, per, k),
            Which::Spectral => stats(engine, &SpectralTracking::new(), m, ray, t, per, k),
            Which::SpectralMax => stats(
                engine,
                &SpectralTracking::new().with_norm(SpectralNorm::Maximum),
                m,
                ray,
                t,
                per,
                k,
            ),
            Which::UnbiasedMarching => {
                stats(engine, &UnbiasedRayMarching::default(), m, ray, t, per, k)
            }
            Which::DebiasedMarching => {
                stats(engine, &DebiasedRayMarching::default(), m, ray, t, per, k)
            }
            Which::SeriesCmf => stats(engine, &PowerSeriesCmf::default(), m, ray, t, per, k),
            Which::SeriesCumulative => {
                stats(engine, &PowerSeriesCumulative::new(), m, ray, t, per, k)
            }
        }
        .expect("valid input");
        best = best.min(start.elapsed().as_secs_f64() / per as f64);
        out = (s.each_ref().map(|s| s.mean), s[0].mean_lookups);
    }
    (out.0, out.1, best)
}

/// The two layouts of a chromatic batch on one medium, and the table's row.
fn compare_layouts<M: ChromaticMedium<3>>(name: &str, w: Which, m: &M, ray: &Ray, t: f32, n: u64) {
    let (mean_a, lookups, a) = layout_run(w, Engine::lanes(), m, ray, t, n);
    let (mean_b, _, b) = layout_run(w, Engine::Scalar, m, ray, t, n);
    let means = |x: [f64; 3]| x.map(|v| format!("{v:.4}")).join(", ");
    println!(
        "| {name} | {w:?} | {lookups:.1} | {:.0} | {:.0} | {:.2} | {} / {} |",
        a * 1e9,
        b * 1e9,
        b / a,
        means(mean_a),
        means(mean_b)
    );
}

/// The `--layouts` section: (a) 16 walks of 3 channels on the SIMD lanes against (b) one
/// scalar walk with the channels side by side, both through the batch API.
///
/// With `marching`, only the power series and ray marching: (a) their chromatic lanes (a
/// block of comb points or sure terms per `densities_lanes` call, every channel from one
/// lookup) against (b) their scalar chromatic estimate per job.
fn layouts(n: u64, marching: bool) {
    let ray = Ray::new(Vec3::new(0.0, 0.5, 0.5), Vec3::X).expect("a unit direction");
    let sigma = [0.5f32, 1.0, 2.0];
    let fog = ChromaticHomogeneous::new(sigma.map(|s| 4.0 * s)).expect("valid densities");
    let tinted =
        ChromaticProcedural::tinted(Procedural::sin2(0.5, 2.5, 5.0, 3.0).expect("valid"), sigma)
            .expect("valid");
    let grid = cloud();
    let diag = Ray::new(Vec3::new(0.0, 0.1, 0.2), Vec3::new(1.0, 0.8, 0.6)).expect("a direction");
    let tinted_cloud = TintedMedium::new(grid.channel(1).clone(), [0.6f32, 1.0, 1.5]).expect("ok");
    println!("{n} estimates a row through batch::estimate_channels_stats_with, one thread\n");
    println!(
        "| medium | estimator | lookups | ns (a) lanes | ns (b) scalar | (b)/(a) | means (a) / (b) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    let trackers = [
        Which::Ratio,
        Which::Residual,
        Which::NextFlightRatio,
        Which::Delta,
        Which::Spectral,
    ];
    let marchers = [
        Which::SeriesCumulative,
        Which::SeriesCmf,
        Which::UnbiasedMarching,
        Which::DebiasedMarching,
    ];
    let rows: &[Which] = if marching { &marchers } else { &trackers };
    for &w in rows {
        compare_layouts("RGB fog x4", w, &fog, &ray, 1.0, n);
    }
    for &w in rows {
        compare_layouts("tinted sin2", w, &tinted, &ray, 1.0, n);
    }
    for &w in rows {
        compare_layouts("chromatic cloud", w, &grid, &diag, f32::INFINITY, n);
    }
    for &w in rows {
        compare_layouts("tinted cloud", w, &tinted_cloud, &diag, f32::INFINITY, n);
    }
}

/// `f` on `pts` 16 at a time, the best seconds per point over `WINDOWS` runs, and the sum
/// of the densities (so that no lookup is optimised away).
fn time_points(pts: &[Vec3], mut f: impl FnMut(&[Vec3]) -> f32) -> (f64, f32) {
    let mut best = f64::INFINITY;
    let mut sum = 0.0;
    for _ in 0..WINDOWS {
        let start = Instant::now();
        sum = pts.chunks(16).map(&mut f).sum();
        best = best.min(start.elapsed().as_secs_f64() / pts.len() as f64);
    }
    (best, sum)
}

/// [`time_points`] of a lane lookup of all 3 channels at `simd`'s level, every lane active.
#[inline(always)]
fn time_lanes<S: nulltrack::simd::fearless_simd::Simd>(
    simd: S,
    pts: &[Vec3],
    f: impl Fn(
        &nulltrack::simd::Vec3x16<S>,
        nulltrack::simd::fearless_simd::mask32x16<S>,
    ) -> [nulltrack::simd::fearless_simd::f32x16<S>; 3],
) -> (f64, f32) {
    use nulltrack::simd::fearless_simd::{SimdBase, SimdMask, f32x16, mask32x16};
    // The loop written here, not through `time_points`: everything must inline into the
    // code compiled for `simd`'s instruction set.
    let m = mask32x16::from_bitmask(simd, 0xffff);
    let mut best = f64::INFINITY;
    let mut sum = f32x16::splat(simd, 0.0);
    for _ in 0..WINDOWS {
        sum = f32x16::splat(simd, 0.0);
        let start = Instant::now();
        for q in pts.chunks_exact(16) {
            let xs: [f32; 16] = core::array::from_fn(|l| q[l].x);
            let ys: [f32; 16] = core::array::from_fn(|l| q[l].y);
            let zs: [f32; 16] = core::array::from_fn(|l| q[l].z);
            let p = nulltrack::simd::Vec3x16 {
                x: f32x16::from_slice(simd, &xs),
                y: f32x16::from_slice(simd, &ys),
                z: f32x16::from_slice(simd, &zs),
            };
            let [a, b, c] = f(&p, m);
            sum = sum + a + b + c;
        }
        best = best.min(start.elapsed().as_secs_f64() / pts.len() as f64);
    }
    let lanes: [f32; 16] = sum.into();
    (best, lanes.iter().sum())
}

/// The `--vdb` section: the cost of one lookup of every channel of a Vec3 grid
/// (`tests/data/vdb/rgb_blosc.vdb`), at points uniform in its index box with a margin, as
/// `ChromaticVdbGrid::densities_lanes` (one descent for the three channels) and as three
/// monochrome `VdbGrid::density_lanes` of its channels; on 16 lanes at the CPU's level and
/// point by point; and the per-lane default a `ChromaticMedium` without an override gets
/// (`densities_per_lane`, what the grid did before it had one).
fn vdb_lookups(n: usize) {
    use nulltrack::ChromaticVdbGrid;
    use nulltrack::medium::densities_per_lane;
    use nulltrack::simd::fearless_simd::{Level, dispatch};
    use rand::RngExt;
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/vdb/rgb_blosc.vdb");
    let g = ChromaticVdbGrid::open(path).expect("the fixture");
    let ch = [g.channel(0), g.channel(1), g.channel(2)];
    let ([a, b, c], [d, e, f]) = g.index_bounds().expect("a grid with content");
    let (s, t) = (g.voxel_size(), g.translation());
    let w = |i: i32, k: usize, pad: f64| (t[k] + s[k] * (i as f64 + pad)) as f32;
    let (lo, hi) = (
        Vec3::new(w(a, 0, -2.0), w(b, 1, -2.0), w(c, 2, -2.0)),
        Vec3::new(w(d, 0, 3.0), w(e, 1, 3.0), w(f, 2, 3.0)),
    );
    let mut rng = Pcg64::seed_from_u64(3);
    let pts: Vec<Vec3> = (0..n)
        .map(|_| lo + (hi - lo) * Vec3::new(rng.random(), rng.random(), rng.random()))
        .collect();
    let level = Level::new();
    let (chromatic_lanes, s1) = dispatch!(level, simd => time_lanes(simd, &pts, #[inline(always)] |p, m| {
        g.densities_lanes(p, m)
    }));
    let (mono_lanes, s2) = dispatch!(level, simd => time_lanes(simd, &pts, #[inline(always)] |p, m| {
        [ch[0].density_lanes(p, m), ch[1].density_lanes(p, m), ch[2].density_lanes(p, m)]
    }));
    let (per_lane, s3) = dispatch!(level, simd => time_lanes(simd, &pts, #[inline(always)] |p, m| {
        densities_per_lane(p, m, #[inline(always)] |x| g.densities(x))
    }));
    let (chromatic_scalar, s4) = time_points(&pts, |q| {
        q.iter().map(|&p| g.densities(p).iter().sum::<f32>()).sum()
    });
    let (mono_scalar, s5) = time_points(&pts, |q| {
        q.iter()
            .map(|&p| ch.iter().map(|c| c.density(p)).sum::<f32>())
            .sum()
    });
    let sums = [s1, s2, s3, s4, s5];
    println!(
        "{n} points in the index box of {path} (with a margin), ns per point, all 3 channels\n"
    );
    println!("| lookup | lanes (16 a call) | point by point |");
    println!("| --- | --- | --- |");
    let ns = |x: f64| x * 1e9;
    println!(
        "| ChromaticVdbGrid::densities(_lanes) | {:.1} | {:.1} |",
        ns(chromatic_lanes),
        ns(chromatic_scalar)
    );
    println!(
        "| 3 x VdbGrid::density(_lanes) | {:.1} | {:.1} |",
        ns(mono_lanes),
        ns(mono_scalar)
    );
    println!(
        "| densities_per_lane (no override) | {:.1} | |",
        ns(per_lane)
    );
    println!(
        "\nratios: 3 mono lanes / chromatic lanes {:.2}; per-lane default / chromatic lanes {:.2}; \
         chromatic scalar / chromatic lanes {:.2} (sums {sums:?})",
        mono_lanes / chromatic_lanes,
        per_lane / chromatic_lanes,
        chromatic_scalar / chromatic_lanes,
    );
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let n = if quick { 20_000 } else { 200_000 };
    if std::env::args().any(|a| a == "--vdb") {
        vdb_lookups(if quick { 1 << 16 } else { 1 << 20 });
        return;
    }
    if std::env::args().any(|a| a == "--layouts") {
        let marching = std::env::args().any(|a| a == "--marching");
        layouts(if quick { 100_000 } else { 1_000_000 }, marching);
        return;
    }
    let all = [
        Which::Ratio,
        Which::Residual,
        Which::NextFlightRatio,
        Which::Delta,
        Which::Spectral,
        Which::SpectralMax,
        Which::UnbiasedMarching,
        Which::DebiasedMarching,
        Which::SeriesCmf,
        Which::SeriesCumulative,
    ];
    println!("{n} estimates a row; c = one 3-channel walk, m = three monochrome walks\n");
    println!(
        "| medium | estimator | mean T (R, G, B) | var c/m (R, G, B) | lookups c/m (c / m) | time c/m | eff c/m by lookups (R, G, B) | eff c/m by time (R, G, B) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");

    let ray = Ray::new(Vec3::new(0.0, 0.5, 0.5), Vec3::X).expect("a unit direction");
    let sigma = [0.5f32, 1.0, 2.0];
    let fog = ChromaticHomogeneous::new(sigma).expect("valid densities");
    let fog_mono = sigma.map(|s| Homogeneous::new(s).expect("valid"));
    for w in all {
        compare("RGB fog", w, &fog, &fog_mono, &ray, 1.0, n);
    }

    let sine = Procedural::sin2(0.5, 2.5, 5.0, 3.0).expect("valid");
    let tinted = ChromaticProcedural::tinted(sine.clone(), sigma).expect("valid");
    let sine_mono = sigma.map(|s| {
        let f = *sine.field();
        Procedural::new(s * sine.majorant(), move |p: Vec3| {
            s * nulltrack::medium::DensityField::density(&f, p)
        })
        .expect("valid")
    });
    for w in all {
        compare("tinted sin2", w, &tinted, &sine_mono, &ray, 1.0, n);
    }

    let grid = cloud();
    let diag = Ray::new(Vec3::new(0.0, 0.1, 0.2), Vec3::new(1.0, 0.8, 0.6)).expect("a direction");
    let grid_mono = [
        grid.channel(0).clone(),
        grid.channel(1).clone(),
        grid.channel(2).clone(),
    ];
    for w in all {
        compare(
            "chromatic cloud",
            w,
            &grid,
            &grid_mono,
            &diag,
            f32::INFINITY,
            n,
        );
    }

    // The production form: one density grid times an RGB sigma_t (one lookup, one walk).
    let density = grid.channel(1).clone();
    let tint = [0.6f32, 1.0, 1.5];
    let tinted_cloud = TintedMedium::new(&density, tint).expect("valid");
    let tinted_mono = tint.map(|k| {
        let samples: Vec<f32> = density.samples().map(|d| k * d).collect();
        VoxelGrid::new(density.resolution(), density.bounds(), samples).expect("valid")
    });
    for w in all {
        compare(
            "tinted cloud",
            w,
            &tinted_cloud,
            &tinted_mono,
            &diag,
            f32::INFINITY,
            n,
        );
    }
}
