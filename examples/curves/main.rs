//! `cargo run --release --example curves`: the figures of null-collision tracking, as data
//! (EXR) and as pictures (SVG, PNG), written into one folder.
//!
//! 1. For each estimator and each looseness `k`, `--walks` independent walks through a 1D
//!    segment, each giving a whole transmittance curve (`estimate_curve`), and their running
//!    averages converging on the exact curve: `curves_k*_walks.exr`,
//!    `curves_k*_averages.exr`, one SVG per estimator and an overview SVG per `k`.
//! 2. An equal-time picture: the transmittance through a voxel cloud from a pinhole camera,
//!    one image per estimator, each estimator given the same wall time: `cloud.exr`,
//!    `cloud.svg` (side by side, with the differences from the exact image) and PNGs.
//! 3. A colour picture from the same camera through a 3-channel medium (the chromatic cloud,
//!    or the user's grid tinted by an RGB sigma), every estimate of the three channels from
//!    one walk (`estimate_channels`): an RGB EXR and PNG per estimator, the exact RGB image,
//!    and `cloud_rgb.png` with them side by side.
//!
//! The layout of the files is described in `examples/curves/README.md` and in each file's
//! attributes.

mod cloud;
mod curves;
mod estimators;
// The reader half of the layout is for tests/curves.rs, which includes this module.
#[allow(dead_code)]
mod layout;
mod plot;
mod png;
mod rgb;
mod scene;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use nulltrack::medium::TintedMedium;
use nulltrack::{VdbGrid, VoxelGrid};
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use crate::cloud::Scene;
use crate::curves::{Config, Figure, Rows, k_label};
use crate::estimators::{ESTIMATORS, Spec};
use crate::layout::{Table, Value};
use crate::rgb::RgbScene;
use crate::scene::MediumKind;

/// The most distance samples times walks per estimator: 16 Mi values, 64 MiB per channel.
const MAX_VALUES: u64 = 1 << 24;

/// The figures of null-collision transmittance estimation, as EXR data and SVG/PNG pictures.
///
/// With no arguments: the sin2 medium over [0, 1], every estimator, k = 1 and 16, 256 walks
/// of 512 distance samples, and a 256x192 equal-time image of a procedural cloud with 2
/// seconds per estimator, all written to out/curves. The file layout is documented in
/// examples/curves/README.md and in each EXR file's attributes.
#[derive(Parser, Debug)]
#[command(name = "curves", version, about, long_about)]
struct Args {
    /// Folder to write into (created if missing).
    #[arg(long, short, value_name = "DIR", default_value = "out/curves")]
    out: PathBuf,

    /// Medium along the 1D segment (a ray from the origin along +x).
    #[arg(long, value_enum, default_value_t = MediumKind::Sin2)]
    medium: MediumKind,

    /// Estimators to run, comma-separated [default: all of delta, ratio, ratio-delta,
    /// residual-ratio, next-flight-delta, next-flight-ratio, power-series-cumulative,
    /// power-series-cmf, unbiased-ray-marching, debiased-ray-marching].
    #[arg(long, value_name = "NAMES", value_delimiter = ',', value_parser = parse_estimator)]
    estimators: Vec<&'static Spec>,

    /// Majorant factors, comma-separated: every majorant (and residual majorant) is
    /// multiplied by k. k > 1 adds fictitious material; k < 1 no longer bounds the density
    /// (delta-tracking family biased, ratio family unbiased but noisier).
    #[arg(long, value_name = "LIST", value_delimiter = ',', default_value = "1,16", allow_negative_numbers = true, value_parser = parse_k)]
    k: Vec<f32>,

    /// Walks per estimator and k (rows of the EXR files).
    #[arg(long, value_name = "N", default_value_t = 256, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    walks: u32,

    /// Distance samples along the segment (columns of the EXR files).
    #[arg(long, value_name = "N", default_value_t = 512, value_parser = clap::value_parser!(u32).range(2..=65_536))]
    resolution: u32,

    /// Length of the segment.
    #[arg(long, value_name = "L", default_value_t = 1.0, value_parser = parse_length)]
    length: f32,

    /// Seed of every random number (same seed, same values, whatever the thread count;
    /// the image's samples per pixel come from timing unless --spp is given).
    #[arg(long, default_value_t = 1)]
    seed: u64,

    /// Size of the equal-time image, WIDTHxHEIGHT or N for a square.
    #[arg(long, value_name = "WxH", default_value = "256x192", value_parser = parse_size)]
    image: (usize, usize),

    /// Wall time each estimator gets for the image, in seconds.
    #[arg(long, value_name = "S", default_value_t = 2.0, value_parser = parse_seconds)]
    seconds: f64,

    /// Fixed samples per pixel for every estimator instead of equal time (makes the image's
    /// values reproducible).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    spp: Option<u32>,

    /// Render the image through this Mitsuba .vol grid instead of the procedural cloud.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["no_image", "vdb"])]
    vol: Option<PathBuf>,

    /// Render the image through this OpenVDB .vdb or NanoVDB .nvdb file's float grid (the
    /// one named density, or the only one; see --grid), framed by its active voxels.
    #[arg(long, value_name = "FILE", conflicts_with = "no_image")]
    vdb: Option<PathBuf>,

    /// The grid of the --vdb file to read.
    #[arg(long, value_name = "NAME", requires = "vdb")]
    grid: Option<String>,

    /// Skip the images (grey and colour).
    #[arg(long)]
    no_image: bool,

    /// Skip the colour image (the chromatic cloud, or the --vol/--vdb grid tinted by an
    /// RGB sigma, 3 channels from one walk).
    #[arg(long)]
    no_rgb: bool,

    /// Wall time each estimator gets for the colour image, in seconds.
    #[arg(long, value_name = "S", default_value_t = 0.5, value_parser = parse_seconds)]
    rgb_seconds: f64,
}

/// The grid the images look through (boxed: their sizes differ several-fold).
enum Subject {
    Voxel(Box<VoxelGrid>),
    Vdb(Box<VdbGrid>),
}

fn parse_estimator(s: &str) -> Result<&'static Spec, String> {
    estimators::find(s.trim())
}

fn parse_positive(s: &str, what: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{what} must be a number, got {s:?}"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("{what} must be finite and > 0, got {s}"));
    }
    Ok(v)
}

fn parse_k(s: &str) -> Result<f32, String> {
    let k = parse_positive(s, "k")?;
    if !(1e-3..=1e4).contains(&k) {
        return Err(format!("k must be between 0.001 and 10000, got {s}"));
    }
    Ok(k as f32)
}

fn parse_length(s: &str) -> Result<f32, String> {
    let l = parse_positive(s, "the length")?;
    if l > 1e4 {
        return Err(format!("the length must be at most 10000, got {s}"));
    }
    Ok(l as f32)
}

fn parse_seconds(s: &str) -> Result<f64, String> {
    let t = parse_positive(s, "the time budget")?;
    if t > 3600.0 {
        return Err(format!(
            "the time budget must be at most 3600 s per estimator, got {s}"
        ));
    }
    Ok(t)
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("the image size must be WIDTHxHEIGHT or N, each 1 to 4096, got {s:?}");
    let (w, h) = match s.trim().split_once(['x', 'X']) {
        Some((w, h)) => (w.trim(), h.trim()),
        None => (s.trim(), s.trim()),
    };
    let (w, h): (usize, usize) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    if !(1..=4096).contains(&w) || !(1..=4096).contains(&h) {
        return Err(bad());
    }
    Ok((w, h))
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}

/// A progress bar on standard error (hidden when it is not a terminal).
fn bar(len: u64, prefix: &str) -> ProgressBar {
    let style = ProgressStyle::with_template("{prefix:>18} [{bar:36}] {pos}/{len} {elapsed}")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    ProgressBar::new(len)
        .with_style(style)
        .with_prefix(prefix.to_string())
}

/// The files written, and what each is, for the summary and `index.txt`.
struct Written {
    dir: PathBuf,
    files: Vec<(String, String)>,
}

impl Written {
    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    fn add(&mut self, name: &str, what: impl Into<String>) {
        self.files.push((name.to_string(), what.into()));
    }

    fn table(&mut self, name: &str, table: &Table, what: impl Into<String>) -> Result<(), String> {
        table.write(&self.path(name)).map_err(|e| e.to_string())?;
        self.add(name, what);
        Ok(())
    }

    fn bytes(&mut self, name: &str, bytes: &[u8], what: impl Into<String>) -> Result<(), String> {
        let path = self.path(name);
        fs::write(&path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        self.add(name, what);
        Ok(())
    }
}

/// Create the folder and check that a file can be written there, before any work.
fn prepare(dir: &Path) -> Result<PathBuf, String> {
    if dir.exists() && !dir.is_dir() {
        return Err(format!(
            "the output folder {} exists and is not a folder",
            dir.display()
        ));
    }
    fs::create_dir_all(dir)
        .map_err(|e| format!("cannot create the output folder {}: {e}", dir.display()))?;
    let probe = dir.join(".curves-write-test");
    fs::write(&probe, b"")
        .map_err(|e| format!("cannot write into the output folder {}: {e}", dir.display()))?;
    let _ = fs::remove_file(&probe);
    fs::canonicalize(dir).map_err(|e| format!("cannot resolve {}: {e}", dir.display()))
}

fn run(args: &Args) -> Result<(), String> {
    let start = Instant::now();
    let specs: Vec<&'static Spec> = if args.estimators.is_empty() {
        ESTIMATORS.iter().collect()
    } else {
        let mut v: Vec<&'static Spec> = Vec::new();
        for &s in &args.estimators {
            if !v.iter().any(|t| t.name == s.name) {
                v.push(s);
            }
        }
        v
    };
    let mut ks: Vec<f32> = Vec::new();
    for &k in &args.k {
        if !ks.contains(&k) {
            ks.push(k);
        }
    }
    if ks.is_empty() {
        return Err("--k needs at least one value".into());
    }
    if args.walks as u64 * args.resolution as u64 > MAX_VALUES {
        return Err(format!(
            "--walks x --resolution is {} values per estimator, more than the {MAX_VALUES} \
             this example keeps in memory; lower one of them",
            args.walks as u64 * args.resolution as u64
        ));
    }
    // Read the grid before any work, so that a bad file fails at once.
    let grid = match (&args.vol, &args.vdb, args.no_image) {
        (_, _, true) => None,
        (Some(path), _, false) => Some((
            Subject::Voxel(Box::new(
                VoxelGrid::read_vol(path)
                    .map_err(|e| format!("cannot read {}: {e}", path.display()))?,
            )),
            format!("Mitsuba .vol grid {}", path.display()),
        )),
        (None, Some(path), false) => {
            let g = match &args.grid {
                Some(name) => VdbGrid::open_grid(path, name),
                None => VdbGrid::open(path),
            }
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            // Fail now on a grid with nothing to look at, not after the figures.
            g.frame()
                .map_err(|e| format!("cannot frame {}: {e}", path.display()))?;
            let what = format!(
                "VDB grid '{}' of {} ({} leaves, {:?} majorants)",
                g.name(),
                path.display(),
                g.leaf_count(),
                g.majorant_kind()
            );
            Some((Subject::Vdb(Box::new(g)), what))
        }
        (None, None, false) => Some((
            Subject::Voxel(Box::new(
                cloud::procedural_cloud().map_err(|e| format!("procedural cloud: {e}"))?,
            )),
            cloud::CLOUD_DESCRIPTION.to_string(),
        )),
    };

    let dir = prepare(&args.out)?;
    let mut out = Written {
        dir: dir.clone(),
        files: Vec::new(),
    };
    println!("writing into {}", dir.display());

    let tau = curves::exact_curve(args.medium, &[args.length])?[0]
        .ln()
        .abs();
    println!(
        "figures: {} medium over [0, {}] (optical depth {tau:.4}), {} estimators, k = {}, \
         {} walks of {} distances, seed {}",
        args.medium.name(),
        args.length,
        specs.len(),
        ks.iter()
            .map(|k| k.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        args.walks,
        args.resolution,
        args.seed
    );
    let figures = figures(args, &specs, &ks, &mut out)?;
    for (i, spec) in specs.iter().enumerate() {
        let name = format!("{}.svg", spec.name);
        let path = out.path(&name);
        plot::estimator_svg(&path, &figures, i).map_err(|e| format!("{}: {e}", path.display()))?;
        out.add(
            &name,
            format!(
                "plots of {}: single walks and running averages, a row per k",
                spec.title
            ),
        );
    }
    for figure in &figures {
        let name = format!("overview_{}.svg", k_label(figure.config.k));
        let path = out.path(&name);
        plot::overview_svg(&path, figure).map_err(|e| format!("{}: {e}", path.display()))?;
        out.add(
            &name,
            format!(
                "every estimator's first walk and mean at k = {}",
                figure.config.k
            ),
        );
    }

    if let Some((grid, description)) = &grid {
        let own = args.vol.is_none() && args.vdb.is_none();
        match grid {
            Subject::Voxel(g) => image(args, &specs, &**g, description, &mut out)?,
            Subject::Vdb(g) => image(args, &specs, &**g, description, &mut out)?,
        }
        if !args.no_rgb {
            let tinted = |what: &str| {
                format!(
                    "{what}, tinted by sigma = ({}, {}, {}) (TintedMedium: one lookup for the three channels)",
                    rgb::SIGMA[0],
                    rgb::SIGMA[1],
                    rgb::SIGMA[2]
                )
            };
            match grid {
                Subject::Voxel(_) if own => {
                    let c = rgb::rgb_cloud().map_err(|e| format!("chromatic cloud: {e}"))?;
                    rgb_image(args, &specs, &c, rgb::RGB_CLOUD_DESCRIPTION, &mut out)?
                }
                Subject::Voxel(g) => {
                    let t = TintedMedium::new(&**g, rgb::SIGMA).map_err(|e| e.to_string())?;
                    rgb_image(args, &specs, &t, &tinted(description), &mut out)?
                }
                Subject::Vdb(g) => {
                    let t = TintedMedium::new(&**g, rgb::SIGMA).map_err(|e| e.to_string())?;
                    rgb_image(args, &specs, &t, &tinted(description), &mut out)?
                }
            }
        }
    }

    let mut index = String::from(
        "Files written by `cargo run --release --example curves` (nulltrack).\n\
         The EXR layout is described in examples/curves/README.md and in each file's attributes.\n\n",
    );
    for (name, what) in &out.files {
        let _ = writeln!(index, "{name:<34} {what}");
    }
    out.bytes("index.txt", index.as_bytes(), "this list")?;

    println!(
        "wrote {} files into {} in {:.1} s; start with overview_{}.svg{}",
        out.files.len(),
        dir.display(),
        start.elapsed().as_secs_f64(),
        k_label(ks[0]),
        match (&grid, args.no_rgb) {
            (Some(_), false) => ", cloud.svg and cloud_rgb.png",
            (Some(_), true) => " and cloud.svg",
            (None, _) => "",
        }
    );
    Ok(())
}

/// The 1D figures of every k, written as EXR files.
fn figures(
    args: &Args,
    specs: &[&'static Spec],
    ks: &[f32],
    out: &mut Written,
) -> Result<Vec<Figure>, String> {
    let total = args.walks as u64 * specs.len() as u64 * ks.len() as u64;
    let pb = bar(total, "walks");
    let mut figures = Vec::new();
    for &k in ks {
        let config = Config {
            medium: args.medium,
            k,
            walks: args.walks as usize,
            resolution: args.resolution as usize,
            t_max: args.length,
            seed: args.seed,
        };
        let figure = curves::compute(&config, specs, &|n| pb.inc(n))?;
        for e in &figure.estimators {
            if e.failed > 0 {
                pb.suspend(|| {
                    eprintln!(
                        "warning: {} at k = {k}: {} walks did not end normally (collision budget, \
                     overflow or invalid density); their values are what the walk had",
                        e.spec.name, e.failed
                    )
                });
            }
            if e.violations > 0 {
                let consequence = if e.spec.needs_bound() {
                    "it is biased there (too bright)"
                } else {
                    "it stays unbiased there, with more variance"
                };
                pb.suspend(|| {
                    eprintln!(
                        "note: {} at k = {k}: {} lookups found the density above the \
                         majorant; {consequence}",
                        e.spec.name, e.violations
                    )
                });
            }
        }
        let label = k_label(k);
        out.table(
            &format!("curves_{label}_walks.exr"),
            &figure.table(Rows::Walks),
            format!(
                "k = {k}: row i is walk i's curve, a channel per estimator, plus exact and distance"
            ),
        )?;
        out.table(
            &format!("curves_{label}_averages.exr"),
            &figure.table(Rows::Averages),
            format!("k = {k}: row i is the mean of walks 0..i, a channel per estimator, plus exact and distance"),
        )?;
        figures.push(figure);
    }
    pb.finish_and_clear();
    Ok(figures)
}

/// The equal-time images through the cloud.
fn image<M: Scene>(
    args: &Args,
    specs: &[&'static Spec],
    grid: &M,
    description: &str,
    out: &mut Written,
) -> Result<(), String> {
    let (w, h) = args.image;
    let camera = cloud::Camera::framing(grid.frame()?, w, h);
    let pb = bar(h as u64, "exact image");
    let exact = cloud::exact_image(grid, &camera, &|n| pb.inc(n))?;
    pb.finish_and_clear();
    match args.spp {
        Some(spp) => println!("image: {w}x{h} through the grid, {spp} samples per pixel each"),
        None => println!(
            "image: {w}x{h} through the grid, {:.1} s per estimator (equal time)",
            args.seconds
        ),
    }

    let mut table = Table::new("image", w, h);
    table.channels.insert("exact".into(), exact.clone());
    let mut panels = Vec::new();
    for &spec in specs {
        let (spp, cost) = match args.spp {
            Some(spp) => (spp, None),
            None => {
                let (spp, cost) = cloud::calibrate(grid, &camera, spec, args.seed, args.seconds)?;
                (spp, Some(cost))
            }
        };
        let pb = bar(h as u64, spec.name);
        let t0 = Instant::now();
        let (img, stats) = cloud::render(grid, &camera, spec, spp, args.seed, 1, &|n| pb.inc(n))?;
        let seconds = t0.elapsed().as_secs_f64();
        pb.finish_and_clear();
        let rmse = cloud::rmse(&img, &exact);
        let lookups = stats.lookups as f64 / (w * h) as f64 / spp as f64;
        println!(
            "  {:<18} {spp:>6} spp  {seconds:>6.2} s  {lookups:>7.1} lookups/sample  rmse {rmse:.5}",
            spec.name
        );
        if stats.failed > 0 {
            println!("  warning: {} estimates did not end normally", stats.failed);
        }
        let n = spec.name;
        table.set(&format!("{n}.spp"), Value::I32(spp as i32));
        table.set(&format!("{n}.seconds"), Value::F64(seconds));
        if let Some(cost) = cost {
            table.set(&format!("{n}.sample_cost"), Value::F64(cost));
        }
        table.set(&format!("{n}.rmse"), Value::F64(rmse));
        table.set(&format!("{n}.lookups"), Value::F64(lookups));
        table.set(
            &format!("{n}.failed"),
            Value::I32(stats.failed.min(i32::MAX as u64) as i32),
        );
        table.set(
            &format!("{n}.violations"),
            Value::I32(stats.violations.min(i32::MAX as u64) as i32),
        );
        table.channels.insert(n.into(), img.clone());
        panels.push(Panel {
            name: n,
            title: spec.title,
            image: img,
            caption: format!("{spp} spp, {seconds:.2} s, RMSE {rmse:.4}"),
        });
    }
    table.set(
        "layout",
        Value::Text(
            "pixel (x, y), y down from the top: channel e is the mean of e.spp estimates by \
             estimator e of the transmittance along the camera ray through the pixel centre; \
             channel exact is that transmittance, exp(-optical depth) integrated exactly piece by piece of the trilinear density (nulltrack::reference::voxel_optical_depth for a voxel grid, VdbGrid's optical_depth for a sparse grid)"
                .into(),
        ),
    );
    table.set("medium", Value::Text(description.into()));
    table.set("camera", Value::Text(camera.describe()));
    table.set("seed", Value::Text(args.seed.to_string()));
    table.set(
        "seeding",
        Value::Text(
            "pixel p = y * width + x of estimator e: Pcg64::seed_from_u64(stream_seed(seed, e, 2, p)), \
             see examples/curves/estimators.rs"
                .into(),
        ),
    );
    table.set(
        "timing",
        Value::Text(match args.spp {
            Some(_) => "fixed samples per pixel (--spp)".to_string(),
            None => format!(
                "equal time: each estimator's spp = budget / (sample_cost * pixels), sample_cost \
                 measured on every 1024th pixel; budget {} s; e.seconds is the measured time",
                args.seconds
            ),
        }),
    );
    table.set("budget_seconds", Value::F64(args.seconds));
    table.set(
        "estimators",
        Value::TextList(specs.iter().map(|s| s.name.to_string()).collect()),
    );
    table.set("k", Value::F32(1.0));
    out.table(
        "cloud.exr",
        &table,
        "equal-time transmittance images through the cloud, a channel per estimator, plus exact",
    )?;
    cloud_pictures(&exact, &panels, w, h, args, out)
}

/// The colour images: per estimator the mean of 3-channel estimates from one walk each,
/// each estimator given `--rgb-seconds` (or `--spp`), as an RGB EXR and PNG; the exact RGB
/// image; and `cloud_rgb.png`, the exact image and then every estimator's, side by side.
fn rgb_image<C: RgbScene>(
    args: &Args,
    specs: &[&'static Spec],
    scene: &C,
    description: &str,
    out: &mut Written,
) -> Result<(), String> {
    let (w, h) = args.image;
    let camera = cloud::Camera::framing(scene.frame()?, w, h);
    let pb = bar(h as u64, "exact RGB image");
    let exact = rgb::exact_rgb(scene, &camera, &|n| pb.inc(n))?;
    pb.finish_and_clear();
    match args.spp {
        Some(spp) => println!(
            "colour image: {w}x{h}, 3 channels from one walk, {spp} samples per pixel each"
        ),
        None => println!(
            "colour image: {w}x{h}, 3 channels from one walk, {:.1} s per estimator (equal time)",
            args.rgb_seconds
        ),
    }
    let common = |table: &mut Table| {
        table.set(
            "layout",
            Value::Text(
                "pixel (x, y), y down from the top; channels R, G, B: the transmittance of each colour                  channel of the medium along the camera ray through the pixel centre"
                    .into(),
            ),
        );
        table.set("medium", Value::Text(description.into()));
        table.set("camera", Value::Text(camera.describe()));
        table.set("seed", Value::Text(args.seed.to_string()));
    };
    let mut exact_table = Table::new("image", w, h);
    for (name, plane) in ["R", "G", "B"].iter().zip(&exact) {
        exact_table.channels.insert(name.to_string(), plane.clone());
    }
    common(&mut exact_table);
    exact_table.set(
        "exact",
        Value::Text(
            "exp(-optical depth) of each channel, integrated exactly piece by piece of its trilinear              density (reference::voxel_optical_depth per channel grid; a tinted grid: sigma times the              grid's exact depth)"
                .into(),
        ),
    );
    out.table(
        "cloud_rgb_exact.exr",
        &exact_table,
        "the exact colour image: channels R, G, B, each channel's exact transmittance",
    )?;
    let exact_png = rgb::srgb_bytes(&exact);
    out.bytes(
        "cloud_rgb_exact.png",
        &png::encode(w as u32, h as u32, 3, &exact_png)?,
        "the exact colour image (sRGB, 8 bits a channel)",
    )?;
    let mut montage = vec![exact_png];
    for &spec in specs {
        let n = spec.name;
        let none = |_: u64| {};
        let (spp, cost) = match args.spp {
            Some(spp) => (spp, None),
            None => {
                let (spp, cost) =
                    cloud::calibrate_with(&camera, args.rgb_seconds, |spp, stride| {
                        rgb::render_rgb(scene, &camera, spec, spp, args.seed, stride, &none)
                            .map(|_| ())
                    })?;
                (spp, Some(cost))
            }
        };
        let pb = bar(h as u64, n);
        let t0 = Instant::now();
        let (img, stats) =
            rgb::render_rgb(scene, &camera, spec, spp, args.seed, 1, &|k| pb.inc(k))?;
        let seconds = t0.elapsed().as_secs_f64();
        pb.finish_and_clear();
        let rmse: Vec<f64> = (0..3).map(|c| cloud::rmse(&img[c], &exact[c])).collect();
        let lookups = stats.lookups as f64 / (w * h) as f64 / spp as f64;
        println!(
            "  {n:<18} {spp:>6} spp  {seconds:>6.2} s  {lookups:>7.1} lookups/sample  rmse R {:.5} G {:.5} B {:.5}",
            rmse[0], rmse[1], rmse[2]
        );
        if stats.failed > 0 {
            println!("  warning: {} estimates did not end normally", stats.failed);
        }
        let mut table = Table::new("image", w, h);
        for (name, plane) in ["R", "G", "B"].iter().zip(&img) {
            table.channels.insert(name.to_string(), plane.clone());
        }
        common(&mut table);
        table.set("estimator", Value::Text(n.into()));
        table.set(
            "seeding",
            Value::Text(format!(
                "pixel p = y * width + x: Pcg64::seed_from_u64(stream_seed(seed, \"{n}\", {}, p)), \
                 see examples/curves/estimators.rs; each sample is one estimate_channels walk",
                rgb::RGB_SALT
            )),
        );
        table.set("spp", Value::I32(spp as i32));
        table.set("seconds", Value::F64(seconds));
        if let Some(cost) = cost {
            table.set("sample_cost", Value::F64(cost));
        }
        table.set("budget_seconds", Value::F64(args.rgb_seconds));
        for (c, name) in ["R", "G", "B"].iter().enumerate() {
            table.set(&format!("rmse_{name}"), Value::F64(rmse[c]));
        }
        table.set("lookups", Value::F64(lookups));
        table.set(
            "failed",
            Value::I32(stats.failed.min(i32::MAX as u64) as i32),
        );
        table.set(
            "violations",
            Value::I32(stats.violations.min(i32::MAX as u64) as i32),
        );
        out.table(
            &format!("cloud_rgb_{n}.exr"),
            &table,
            format!(
                "{}: the colour image, channels R, G, B from one walk per sample",
                spec.title
            ),
        )?;
        let bytes = rgb::srgb_bytes(&img);
        out.bytes(
            &format!("cloud_rgb_{n}.png"),
            &png::encode(w as u32, h as u32, 3, &bytes)?,
            format!(
                "{}: {spp} spp, {seconds:.2} s (sRGB, 8 bits a channel)",
                spec.title
            ),
        )?;
        montage.push(bytes);
    }
    let (mw, mh, bytes) = rgb::montage(&montage, w, h, PANELS_PER_ROW, 4);
    out.bytes(
        "cloud_rgb.png",
        &png::encode(mw as u32, mh as u32, 3, &bytes)?,
        format!(
            "the exact colour image, then each estimator's ({}), {PANELS_PER_ROW} to a row",
            specs.iter().map(|s| s.name).collect::<Vec<_>>().join(", ")
        ),
    )
}

/// One estimator's image and what to write under it.
struct Panel {
    name: &'static str,
    title: &'static str,
    image: Vec<f32>,
    caption: String,
}

/// The most images side by side in `cloud.svg`; more wrap onto further rows.
const PANELS_PER_ROW: usize = 6;

/// How much the difference images amplify the error.
const DIFF_GAIN: f32 = 4.0;

/// The PNGs, and an SVG showing them side by side with captions (PNGs embedded, so the SVG
/// is one self-contained file).
fn cloud_pictures(
    exact: &[f32],
    panels: &[Panel],
    w: usize,
    h: usize,
    args: &Args,
    out: &mut Written,
) -> Result<(), String> {
    let png = |v: Vec<u8>| png::encode_grey(w as u32, h as u32, &v);
    let exact_png = png(exact.iter().map(|&v| cloud::srgb8(v)).collect())?;
    out.bytes(
        "cloud_exact.png",
        &exact_png,
        "the exact transmittance image (sRGB, 8 bits)",
    )?;
    let mut row1 = vec![(
        "exact".to_string(),
        "piecewise Gauss-Legendre".to_string(),
        exact_png,
    )];
    let mut row2 = Vec::new();
    for p in panels {
        let img = png(p.image.iter().map(|&v| cloud::srgb8(v)).collect())?;
        let diff = png(p
            .image
            .iter()
            .zip(exact)
            .map(|(&v, &e)| cloud::diff8(v - e, DIFF_GAIN))
            .collect())?;
        out.bytes(
            &format!("cloud_{}.png", p.name),
            &img,
            format!("{}: {} (sRGB, 8 bits)", p.title, p.caption),
        )?;
        out.bytes(
            &format!("cloud_{}_error.png", p.name),
            &diff,
            format!(
                "{}: (estimate - exact) x {DIFF_GAIN}, mid-grey = 0",
                p.title
            ),
        )?;
        row1.push((p.title.to_string(), p.caption.clone(), img));
        row2.push(diff);
    }

    // The SVG: each image with its caption and its error under it, at most PANELS_PER_ROW
    // such panels side by side (so that ten estimators still fit a page's width).
    let scale = (300.0 / w as f64).min(1.5);
    let (cw, ch) = ((w as f64 * scale).round(), (h as f64 * scale).round());
    let (gap, head, label) = (16.0, 64.0, 60.0);
    let cols = row1.len().min(PANELS_PER_ROW);
    let rows = row1.len().div_ceil(PANELS_PER_ROW);
    let panel_height = 2.0 * ch + label + gap;
    let width = gap + cols as f64 * (cw + gap);
    let height = head + rows as f64 * panel_height;
    let mut svg = String::new();
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif">"#
    );
    let _ = writeln!(svg, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let budget = match args.spp {
        Some(spp) => format!("{spp} samples per pixel each"),
        None => format!("equal time: about {} s per estimator", args.seconds),
    };
    let _ = writeln!(
        svg,
        r#"<text x="{gap}" y="28" font-size="20" font-weight="bold">Transmittance through {}, {budget}</text>"#,
        xml(&match (&args.vol, &args.vdb) {
            (Some(p), _) | (None, Some(p)) => p.display().to_string(),
            (None, None) => "the procedural cloud".to_string(),
        })
    );
    let _ = writeln!(
        svg,
        r#"<text x="{gap}" y="50" font-size="13">each image: transmittance (white = 1), and under it estimate minus exact, x{DIFF_GAIN}, mid-grey = 0. {w}x{h} pixels, seed {}.</text>"#,
        args.seed
    );
    let image = |svg: &mut String, x: f64, y: f64, bytes: &[u8]| {
        let data = png::base64(bytes);
        let _ = writeln!(
            svg,
            r#"<image x="{x}" y="{y}" width="{cw}" height="{ch}" style="image-rendering:pixelated" href="data:image/png;base64,{data}" xlink:href="data:image/png;base64,{data}"/>"#
        );
    };
    for (i, (title, caption, bytes)) in row1.iter().enumerate() {
        let x = gap + (i % PANELS_PER_ROW) as f64 * (cw + gap);
        let top = head + (i / PANELS_PER_ROW) as f64 * panel_height;
        image(&mut svg, x, top, bytes);
        let lines = wrap(title, (cw / 7.5) as usize);
        for (l, line) in lines.iter().enumerate() {
            let _ = writeln!(
                svg,
                r#"<text x="{x}" y="{}" font-size="13" font-weight="bold">{}</text>"#,
                top + ch + 17.0 + 15.0 * l as f64,
                xml(line)
            );
        }
        let _ = writeln!(
            svg,
            r#"<text x="{x}" y="{}" font-size="12">{}</text>"#,
            top + ch + 17.0 + 15.0 * lines.len() as f64,
            xml(caption)
        );
        if i > 0 {
            let y = top + ch + label;
            image(&mut svg, x, y, &row2[i - 1]);
        }
    }
    let _ = writeln!(
        svg,
        r#"<text x="{gap}" y="{}" font-size="13">error x{DIFF_GAIN}</text>"#,
        head + ch + label + ch / 2.0
    );
    svg.push_str("</svg>\n");
    out.bytes(
        "cloud.svg",
        svg.as_bytes(),
        "the images side by side with their errors (open in a browser)",
    )
}

/// `s` broken into lines of at most `width` characters at spaces (a longer word stays whole).
fn wrap(s: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in s.split_whitespace() {
        match lines.last_mut() {
            Some(line) if line.len() + 1 + word.len() <= width => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    lines
}

/// `s` escaped for XML text.
fn xml(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}
