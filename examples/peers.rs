//! The crate's side of the comparison with Mitsuba 3 (issue 12's table), driven by
//! `scripts/mitsuba_compare.py`, which runs Mitsuba 3 on the same grid and rays and prints
//! the table (see `docs/mitsuba.md`).
//!
//! ```text
//! cargo run --release --example peers -- write-vol blob.vol     # the 40 x 24 x 16 blob
//! taskset -c 1 target/release/examples/peers single blob.vol     # one ray, T = 0.0393
//! taskset -c 1 target/release/examples/peers wave blob.vol --images images.bin
//! cargo run --release --example peers -- single blob.vol --quick # a smoke run
//! ```
//!
//! Every mode reads the grid back with `VoxelGrid::read_vol`, so the crate sees the file
//! Mitsuba reads. Each row is one line of JSON on stdout: the configuration, estimates per
//! second of wall-clock time and per CPU second of the pool's thread (from
//! `/proc/thread-self/schedstat`, Linux; each the best of `--reps` runs on a one-thread rayon
//! pool; pin the process to one core), density lookups per estimate, the variance of an estimate, its mean and
//! standard error, and the exact transmittance (`reference::voxel_optical_depth`).
//!
//! `single`: `batch::estimate_stats` along [`single_ray`], for `RatioTracking::default()`
//! as read, under the global majorant (`with_majorant_resolution([1, 1, 1])`), the global
//! majorant `Loosened` by k = 16, `DeltaTracking::default()` as read and at majorant
//! resolution 2^3. The first line gives the ray, its exact transmittance and a few probe
//! densities, which the script compares with Mitsuba's lookups of the same points.
//!
//! `wave`: an orthographic view of the grid along +z, `--pixels` squared pixels over its x-y
//! extent, `--spp` estimates a pixel, each estimate one ray of `batch::estimate_batch` (its
//! own majorant walk), for the defaults of ratio, delta and residual ratio tracking, unbiased
//! and debiased ray marching, and ratio tracking under the global majorant. The per-pixel
//! mean and sample variance of each image, and the exact image, go to `--images` (little
//! endian: `u32` count of images, `u32` pixels; then per image a `u32` name length, the name,
//! and `pixels` pairs of `f64` mean, `f64` variance; the exact image has variance 0).

use clap::{Parser, Subcommand};
use nulltrack::{
    DebiasedRayMarching, DeltaTracking, Loosened, Medium, RatioTracking, Ray,
    ResidualRatioTracking, SegmentUse, TransmittanceEstimator, UnbiasedRayMarching, Vec3,
    VoxelGrid, batch, reference,
};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
#[command(about = "The crate's side of the Mitsuba 3 comparison (scripts/mitsuba_compare.py)")]
struct Args {
    #[command(subcommand)]
    mode: Mode,
}

#[derive(Subcommand)]
enum Mode {
    /// Write the 40 x 24 x 16 blob of `examples/throughput.rs` as a Mitsuba `.vol` file.
    WriteVol { path: PathBuf },
    /// One ray, `batch::estimate_stats`: the rows of the single-ray table.
    Single {
        vol: PathBuf,
        /// Estimates per run (the loosened row gets a sixteenth).
        #[arg(long, default_value_t = 1 << 20)]
        n: u64,
        /// Timed runs; the best is reported.
        #[arg(long, default_value_t = 3)]
        reps: usize,
        /// A smoke run: 4096 estimates, one run.
        #[arg(long)]
        quick: bool,
    },
    /// An orthographic view, `batch::estimate_batch`: the rows of the wavefront table.
    Wave {
        vol: PathBuf,
        #[arg(long, default_value_t = 256)]
        pixels: usize,
        #[arg(long, default_value_t = 16)]
        spp: usize,
        #[arg(long, default_value_t = 3)]
        reps: usize,
        /// Where the per-pixel means and variances go.
        #[arg(long)]
        images: Option<PathBuf>,
    },
}

/// The blob of `examples/throughput.rs` (`walk_cost::blob`): 40 x 24 x 16 voxels over
/// `[0, 2.5] x [0, 1.5] x [0, 1]`, densities up to about 10.
fn blob() -> VoxelGrid {
    let b = nulltrack::Aabb::new(Vec3::ZERO, Vec3::new(2.5, 1.5, 1.0)).unwrap();
    VoxelGrid::from_fn([40, 24, 16], b, |p| {
        let q = (p - Vec3::new(1.25, 0.75, 0.5)) * Vec3::new(1.0 / 1.1, 1.0 / 0.65, 1.0 / 0.42);
        let r = q.length();
        let wobble = 1.0 + 0.3 * (9.0 * p.x).sin() * (7.0 * p.y).cos();
        (8.0 * (1.0 - r * r).max(0.0) * wobble).max(0.0)
    })
    .unwrap()
}

/// The single ray: from outside the box, slightly oblique to x, through the blob's upper
/// flank, and its `t_max` (past the box). Its exact transmittance is 0.0393.
fn single_ray() -> (Ray, f32) {
    let ray = Ray::new(Vec3::new(-0.25, 1.21, 0.45), Vec3::new(1.0, 0.02, 0.03)).unwrap();
    (ray, 3.5)
}

/// Points where the script compares Mitsuba's density with the crate's: inside, near the
/// faces (where `clamp` matters) and between cell centres.
const PROBES: [[f32; 3]; 6] = [
    [1.25, 0.75, 0.5],
    [0.9, 0.6, 0.31],
    [1.7, 1.01, 0.62],
    [0.4, 0.75, 0.5],
    [1.25, 0.75, 0.13],
    [2.11, 0.33, 0.77],
];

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

/// The best times of a configuration's runs: wall-clock seconds and CPU seconds of the
/// pool's thread (what one core delivers, whatever else runs on it).
#[derive(Clone, Copy)]
struct Times {
    wall: f64,
    cpu: f64,
}

/// Runs `f` `reps` times on a one-thread pool; the best wall and CPU times and the first
/// result.
fn timed<T>(pool: &rayon::ThreadPool, reps: usize, f: impl Fn() -> T + Sync) -> (Times, T)
where
    T: Send,
{
    let mut best = Times {
        wall: f64::INFINITY,
        cpu: f64::INFINITY,
    };
    let mut first = None;
    for _ in 0..reps.max(1) {
        let cpu = pool.install(thread_cpu_seconds);
        let start = Instant::now();
        let out = pool.install(&f);
        best.wall = best.wall.min(start.elapsed().as_secs_f64());
        best.cpu = best.cpu.min(pool.install(thread_cpu_seconds) - cpu);
        first.get_or_insert(out);
    }
    (best, first.unwrap())
}

fn json_row(fields: &[(&str, String)]) -> String {
    let mut s = String::from("{");
    for (i, (k, v)) in fields.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        let _ = write!(s, "\"{k}\": {v}");
    }
    s.push('}');
    s
}

fn quoted(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// A finite figure as JSON (`null` otherwise).
fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:e}")
    } else {
        "null".into()
    }
}

/// The structure the grid's cost model chose for one use, as text.
fn choice_of(grid: &VoxelGrid, use_: SegmentUse) -> String {
    let c = grid.majorant_choice(use_);
    quoted(&format!(
        "{:?} grid {}x{}x{} k {} merge {}",
        use_, c.resolution[0], c.resolution[1], c.resolution[2], c.k, c.merge
    ))
}

#[allow(clippy::too_many_arguments)]
fn single_row<E: TransmittanceEstimator + Sync, M: Medium + Sync>(
    pool: &rayon::ThreadPool,
    name: &str,
    structure: String,
    e: &E,
    m: &M,
    n: u64,
    reps: usize,
    exact: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    let (ray, t_max) = single_ray();
    let (secs, stats) = timed(pool, reps, || {
        batch::estimate_stats(e, m, &ray, t_max, n, 1)
    });
    let s = stats?;
    if s.not_clean != 0 || s.with_violations != 0 {
        return Err(format!(
            "{name}: {} estimates not clean, {} with violations",
            s.not_clean, s.with_violations
        )
        .into());
    }
    println!(
        "{}",
        json_row(&[
            ("side", quoted("crate")),
            ("row", quoted(name)),
            ("structure", structure),
            ("n", n.to_string()),
            ("est_per_s", num(n as f64 / secs.wall)),
            ("est_per_cpu_s", num(n as f64 / secs.cpu)),
            ("lookups", num(s.mean_lookups)),
            ("collisions", num(s.mean_collisions)),
            ("variance", num(s.variance)),
            ("mean", num(s.mean)),
            ("se", num(s.std_error)),
            ("exact", num(exact)),
        ])
    );
    Ok(())
}

fn single(vol: &PathBuf, n: u64, reps: usize) -> Result<(), Box<dyn std::error::Error>> {
    let grid = VoxelGrid::read_vol(vol)?;
    let (ray, t_max) = single_ray();
    let exact = (-reference::voxel_optical_depth(&grid, &ray, t_max)?).exp();
    let probes: Vec<String> = PROBES
        .iter()
        .map(|p| num(grid.density(Vec3::from_array(*p)) as f64))
        .collect();
    let points: Vec<String> = PROBES
        .iter()
        .map(|p| format!("[{}, {}, {}]", p[0], p[1], p[2]))
        .collect();
    let (o, d) = (ray.origin(), ray.dir());
    println!(
        "{}",
        json_row(&[
            ("side", quoted("crate")),
            ("row", quoted("setup")),
            ("origin", format!("[{:e}, {:e}, {:e}]", o.x, o.y, o.z)),
            ("dir", format!("[{:e}, {:e}, {:e}]", d.x, d.y, d.z)),
            ("t_max", num(t_max as f64)),
            ("exact", num(exact)),
            (
                "bounds_min",
                format!("{:?}", grid.bounds().min().to_array())
            ),
            (
                "bounds_max",
                format!("{:?}", grid.bounds().max().to_array())
            ),
            ("probe_points", format!("[{}]", points.join(", "))),
            ("probe_density", format!("[{}]", probes.join(", "))),
        ])
    );
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let ratio = RatioTracking::default();
    let delta = DeltaTracking::default();
    single_row(
        &pool,
        "RatioTracking::default(), as read",
        choice_of(&grid, SegmentUse::Rate),
        &ratio,
        &grid,
        n,
        reps,
        exact,
    )?;
    let global = grid.clone().with_majorant_resolution([1, 1, 1])?;
    single_row(
        &pool,
        "RatioTracking, with_majorant_resolution([1, 1, 1])",
        quoted("global"),
        &ratio,
        &global,
        n,
        reps,
        exact,
    )?;
    let loose = Loosened::new(global, 16.0)?;
    single_row(
        &pool,
        "RatioTracking, global, Loosened k = 16",
        quoted("global k 16"),
        &ratio,
        &loose,
        (n / 16).max(2),
        reps,
        exact,
    )?;
    single_row(
        &pool,
        "DeltaTracking::default(), as read",
        choice_of(&grid, SegmentUse::Bound),
        &delta,
        &grid,
        n,
        reps,
        exact,
    )?;
    let two = grid.clone().with_majorant_resolution([2, 2, 2])?;
    single_row(
        &pool,
        "DeltaTracking, majorant resolution 2^3",
        quoted("grid 2x2x2"),
        &delta,
        &two,
        n,
        reps,
        exact,
    )?;
    Ok(())
}

/// The wavefront's rays: pixel `(i, j)` (i along x, fastest) looks along +z from below the
/// box at the centre of its footprint; each pixel's `spp` rays are consecutive.
fn wave_rays(grid: &VoxelGrid, pixels: usize, spp: usize) -> (Vec<Ray>, Vec<f32>, Vec<Ray>) {
    let (lo, hi) = (grid.bounds().min(), grid.bounds().max());
    let ext = hi - lo;
    let z0 = lo.z - 0.5;
    let t_max = ext.z + 1.0;
    let mut per_pixel = Vec::with_capacity(pixels * pixels);
    for j in 0..pixels {
        for i in 0..pixels {
            let x = lo.x + (i as f32 + 0.5) / pixels as f32 * ext.x;
            let y = lo.y + (j as f32 + 0.5) / pixels as f32 * ext.y;
            per_pixel.push(Ray::new(Vec3::new(x, y, z0), Vec3::Z).unwrap());
        }
    }
    let rays: Vec<Ray> = per_pixel
        .iter()
        .flat_map(|r| std::iter::repeat_n(*r, spp))
        .collect();
    let t = vec![t_max; rays.len()];
    (rays, t, per_pixel)
}

struct Image {
    name: String,
    mean: Vec<f64>,
    variance: Vec<f64>,
}

/// The wavefront's work and the images measured so far.
struct Wave<'a> {
    pool: &'a rayon::ThreadPool,
    rays: &'a [Ray],
    t: &'a [f32],
    spp: usize,
    reps: usize,
    images: Vec<Image>,
}

impl Wave<'_> {
    /// Times `e` on `m` over the wavefront, prints its row and keeps its image.
    fn row<E: TransmittanceEstimator + Sync, M: Medium + Sync>(
        &mut self,
        name: &str,
        structure: String,
        e: &E,
        m: &M,
    ) -> Result<(), Box<dyn std::error::Error>> {
        let (rays, t, spp) = (self.rays, self.t, self.spp);
        let (secs, out) = timed(self.pool, self.reps, || {
            batch::estimate_batch(e, m, rays, t, 2)
        });
        let out = out?;
        let bad = out
            .iter()
            .filter(|x| !x.is_clean() || x.majorant_violations > 0)
            .count();
        if bad != 0 {
            return Err(format!("{name}: {bad} estimates not clean or with violations").into());
        }
        let mut mean = Vec::with_capacity(out.len() / spp);
        let mut variance = Vec::with_capacity(out.len() / spp);
        for px in out.chunks(spp) {
            let m = px.iter().map(|x| x.value as f64).sum::<f64>() / spp as f64;
            let v =
                px.iter().map(|x| (x.value as f64 - m).powi(2)).sum::<f64>() / (spp as f64 - 1.0);
            mean.push(m);
            variance.push(v);
        }
        let lookups = out.iter().map(|x| x.lookups as f64).sum::<f64>() / out.len() as f64;
        let mean_var = variance.iter().sum::<f64>() / variance.len() as f64;
        println!(
            "{}",
            json_row(&[
                ("side", quoted("crate")),
                ("row", quoted(name)),
                ("structure", structure),
                ("n", out.len().to_string()),
                ("est_per_s", num(out.len() as f64 / secs.wall)),
                ("est_per_cpu_s", num(out.len() as f64 / secs.cpu)),
                ("lookups", num(lookups)),
                ("variance", num(mean_var)),
            ])
        );
        self.images.push(Image {
            name: name.into(),
            mean,
            variance,
        });
        Ok(())
    }
}

fn wave(
    vol: &PathBuf,
    pixels: usize,
    spp: usize,
    reps: usize,
    path: Option<&PathBuf>,
) -> Result<(), Box<dyn std::error::Error>> {
    if pixels == 0 || spp < 2 {
        return Err("--pixels must be positive and --spp at least 2".into());
    }
    let grid = VoxelGrid::read_vol(vol)?;
    let (rays, t, per_pixel) = wave_rays(&grid, pixels, spp);
    let exact = per_pixel
        .iter()
        .map(|r| reference::voxel_optical_depth(&grid, r, t[0]).map(|tau| (-tau).exp()))
        .collect::<Result<Vec<f64>, _>>()?;
    let o = per_pixel[0].origin();
    println!(
        "{}",
        json_row(&[
            ("side", quoted("crate")),
            ("row", quoted("setup")),
            ("pixels", pixels.to_string()),
            ("spp", spp.to_string()),
            ("z0", num(o.z as f64)),
            ("t_max", num(t[0] as f64)),
            (
                "mean_exact",
                num(exact.iter().sum::<f64>() / exact.len() as f64)
            ),
        ])
    );
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let images = vec![Image {
        name: "exact".into(),
        variance: vec![0.0; exact.len()],
        mean: exact,
    }];
    let mut w = Wave {
        pool: &pool,
        rays: &rays,
        t: &t,
        spp,
        reps,
        images,
    };
    let g = &grid;
    w.row(
        "RatioTracking::default()",
        choice_of(g, SegmentUse::Rate),
        &RatioTracking::default(),
        g,
    )?;
    w.row(
        "DeltaTracking::default()",
        choice_of(g, SegmentUse::Bound),
        &DeltaTracking::default(),
        g,
    )?;
    w.row(
        "ResidualRatioTracking::default()",
        choice_of(g, SegmentUse::Residual),
        &ResidualRatioTracking::default(),
        g,
    )?;
    w.row(
        "UnbiasedRayMarching::default()",
        choice_of(g, SegmentUse::Control),
        &UnbiasedRayMarching::default(),
        g,
    )?;
    w.row(
        "DebiasedRayMarching::default()",
        choice_of(g, SegmentUse::Control),
        &DebiasedRayMarching::default(),
        g,
    )?;
    let global = grid.clone().with_majorant_resolution([1, 1, 1])?;
    w.row(
        "RatioTracking, global majorant",
        quoted("global"),
        &RatioTracking::default(),
        &global,
    )?;
    let images = w.images;
    if let Some(path) = path {
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&(images.len() as u32).to_le_bytes());
        bytes.extend_from_slice(&((pixels * pixels) as u32).to_le_bytes());
        for im in &images {
            bytes.extend_from_slice(&(im.name.len() as u32).to_le_bytes());
            bytes.extend_from_slice(im.name.as_bytes());
            for (m, v) in im.mean.iter().zip(&im.variance) {
                bytes.extend_from_slice(&m.to_le_bytes());
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        std::fs::File::create(path)?.write_all(&bytes)?;
    }
    Ok(())
}

fn main() {
    let args = Args::parse();
    let result = match &args.mode {
        Mode::WriteVol { path } => blob().write_vol(path).map_err(Into::into),
        Mode::Single {
            vol,
            n,
            reps,
            quick,
        } => {
            let (n, reps) = if *quick { (4096, 1) } else { (*n, *reps) };
            single(vol, n.max(2), reps)
        }
        Mode::Wave {
            vol,
            pixels,
            spp,
            reps,
            images,
        } => wave(vol, *pixels, *spp, *reps, images.as_ref()),
    };
    if let Err(e) = result {
        eprintln!("peers: {e}");
        std::process::exit(1);
    }
}
