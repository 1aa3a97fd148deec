//! `cargo run --release --example efficiency`: cost against variance of every estimator on
//! thin, thick, smooth and spiky media, as the majorant is loosened by k = 1 ... 64.
//!
//! For each medium x estimator x k: the mean, the variance, the bias z-score against the
//! exact answer, the time and the lookups and tentative collisions per estimate, and the
//! efficiencies `1 / (variance x time)` and `1 / (variance x lookups)`. Written to a CSV and a
//! JSON file, Markdown summaries, and SVG charts (variance against cost, efficiency against
//! k). The figures are checked before the program exits: every row finite and clean, every
//! mean within its Sidak-corrected z threshold of the exact answer, every variance with a
//! closed form within its threshold of it; the exit status is non-zero otherwise.
//!
//! Times are wall times of one run on a single-thread pool (a per-core figure), measured
//! one row after another; they are noisy. Everything else is deterministic: the same seed
//! gives the same numbers whatever the thread count. See `examples/efficiency/README.md`.
//!
//! With `--sweep` (or `--vol FILE`, `--vdb FILE [--grid NAME]` for a grid of your own) it
//! runs the majorant sweep instead (see the `sweep` module): every estimator's `Default` on
//! a grid as built or read, against majorant resolutions x looseness chosen by hand, on a
//! single ray and on a wavefront, timed in CPU seconds of one thread.
//!
//! The chromatic rows (the `chromatic` module; `--chromatic` for them alone, and a small
//! version after the study in every run): one 3-channel walk against three monochrome
//! walks on the study's media tinted to three channels and a chromatic cloud, per channel.

mod chromatic;
mod cloud;
mod output;
mod plot;
mod sweep;
// The bench and the test include this file too and use parts the example does not.
#[allow(dead_code)]
mod study;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::output::{best_at, best_table, relative_table};
use crate::plot::Efficiency;
use crate::study::{Budget, Case, ESTIMATORS, Engine, Family, KS, Row, Spec, StudyError};

/// Family-wise level of the program's checks (Sidak over the rows checked).
const ALPHA: f64 = 0.01;

/// The looseness of the summary tables.
const SUMMARY_K: f32 = 16.0;
/// The looseness of the ratio tracker the power series and ray marching are measured against.
const BASELINE_K: f32 = 2.0;

/// Cost against variance of transmittance estimators under loose majorants.
///
/// With no arguments: 9 media (ramps and sin^2 media of optical depth 0.5, 2 and 8, a ramp
/// of optical depth 5, and a spiky voxel grid with a global majorant and with its majorant
/// grid), every estimator,
/// k = 1, 2, 4, 8, 16, 64; each row gets as many estimates as --lookups allows, between
/// 4096 and --samples, and more for rare-event rows (delta tracking at T = 3e-4) up to 200
/// effective samples; timed on one thread with the batch API's SIMD lanes; then the
/// chromatic rows (one 3-channel walk against three monochrome walks, 8192 estimates a
/// side; see --chromatic); everything is written to out/efficiency.
#[derive(Parser, Debug)]
#[command(name = "efficiency", version, about, long_about)]
struct Args {
    /// A small version for CI: k = 1, 16, 64, between 1024 and 65536 estimates and 2^19
    /// lookups per row; checks the rows as the full study does.
    #[arg(long)]
    quick: bool,

    /// Folder to write into (created if missing).
    #[arg(long, short, value_name = "DIR", default_value = "out/efficiency")]
    out: PathBuf,

    /// Also write the three overview charts of examples/efficiency/README.md
    /// (efficiency_variance_cost.svg, which the README shows too, efficiency_per_lookup.svg,
    /// efficiency_per_second.svg) into DIR, e.g. docs/img.
    #[arg(long, value_name = "DIR")]
    docs: Option<PathBuf>,

    /// Seed of every random number.
    #[arg(long, default_value_t = 1)]
    seed: u64,

    /// Most estimates per row [default: 131072, or 65536 with --quick].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(16..=1 << 30))]
    samples: Option<u64>,

    /// Density lookups per row the sample size aims at (never fewer than 4096 estimates, 1024
    /// with --quick)
    /// [default: 2^22, or 2^19 with --quick].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    lookups: Option<u64>,

    /// Media to run, comma-separated [default: all].
    #[arg(long, value_name = "NAMES", value_delimiter = ',')]
    media: Vec<String>,

    /// The engine: the batch API's SIMD lanes (16 estimates of a null-collision tracker at
    /// once, or 16 comb points or sure terms of one ray-marching or CMF estimate; the
    /// cumulative power series one scalar call each), or scalar calls for every estimator.
    #[arg(long, value_enum, default_value_t = EngineArg::Lanes)]
    engine: EngineArg,

    /// Estimators to run, comma-separated [default: all].
    #[arg(long, value_name = "NAMES", value_delimiter = ',')]
    estimators: Vec<String>,

    /// Run the majorant sweep instead of the k study: every estimator's `Default` on each
    /// voxel grid as built (the study's spiky grid and a procedural cloud), against majorant
    /// resolutions {1, 2, 4, 8, 16, 32}^3 x `Loosened` k in {1, 2, 4, 8, 16}, on a single
    /// ray and on a wavefront (an orthographic view of the grid's bounds); writes
    /// sweep.csv, sweep.md and the sweep_*.svg charts.
    #[arg(long)]
    sweep: bool,

    /// Run the sweep on this Mitsuba 3 `.vol` grid (instead of the study's grids).
    #[arg(long, value_name = "FILE", conflicts_with = "vdb")]
    vol: Option<PathBuf>,

    /// Run the sweep on this OpenVDB `.vdb` or NanoVDB `.nvdb` file's float grid (the one
    /// named `density`, or the only one; see --grid), its tree majorants as read against
    /// fixed majorant grids {1, ..., 32, 64}^3 and the tree, each loosened by k.
    #[arg(long, value_name = "FILE")]
    vdb: Option<PathBuf>,

    /// The grid of the --vdb file to read.
    #[arg(long, value_name = "NAME", requires = "vdb")]
    grid: Option<String>,

    /// The sweep's single ray on a --vol or --vdb grid, `ox,oy,oz,dx,dy,dz,t_max` in world
    /// units [default: through the centre of the grid's bounds along (1, 0.31, 0.17), from a
    /// diagonal before it to a diagonal past it].
    #[arg(
        long,
        value_name = "RAY",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    ray: Vec<f32>,

    /// The procedural cloud's resolution per axis in the sweep.
    #[arg(long, value_name = "N", default_value_t = 256, value_parser = clap::value_parser!(u64).range(8..=1024))]
    cloud: u64,

    /// The wavefront's side in pixels [default: 32, or 16 with --quick].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1024))]
    pixels: Option<u64>,

    /// Estimates per pixel of the wavefront [default: 16, or 8 with --quick].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(2..=4096))]
    per_pixel: Option<u64>,

    /// Also write the sweep's tables into this Markdown file, between the lines
    /// `<!-- sweep:begin -->` and `<!-- sweep:end -->` (e.g. examples/efficiency/README.md).
    #[arg(long, value_name = "FILE")]
    sweep_readme: Option<PathBuf>,

    /// Run only the chromatic rows, at full size: one 3-channel walk against three
    /// monochrome walks, for every chromatic estimator on the study's media tinted to RGB
    /// and a chromatic cloud (every run of the study ends with a smaller version of them).
    #[arg(long, conflicts_with_all = ["sweep", "vol", "vdb"])]
    chromatic: bool,

    /// Also write the chromatic rows into this Markdown file, between the lines
    /// `<!-- chromatic:begin -->` and `<!-- chromatic:end -->` (e.g.
    /// examples/efficiency/README.md).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["sweep", "vol", "vdb"])]
    chromatic_readme: Option<PathBuf>,
}

/// The `--engine` choices.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum EngineArg {
    /// SIMD lanes at the best level of this CPU.
    Lanes,
    /// One scalar call per estimate.
    Scalar,
}

/// "lanes (Avx512)" or "scalar".
fn engine_label(engine: Engine) -> String {
    match engine {
        Engine::Lanes(level) => {
            let name = format!("{level:?}");
            format!("lanes ({})", name.split('(').next().unwrap_or(&name))
        }
        Engine::Scalar => "scalar".to_string(),
    }
}

/// What went wrong, in words.
enum AppError {
    Study(StudyError),
    Read(PathBuf, String),
    Io(PathBuf, std::io::Error),
    Dir(PathBuf, std::io::Error),
    Plot(PathBuf, String),
    Usage(String),
    Check(Vec<String>),
}

impl fmt::Display for AppError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AppError::Study(e) => write!(f, "{e}"),
            AppError::Read(p, e) => write!(f, "cannot read {}: {e}", p.display()),
            AppError::Io(p, e) => write!(f, "cannot write {}: {e}", p.display()),
            AppError::Dir(p, e) => write!(f, "cannot create the folder {}: {e}", p.display()),
            AppError::Plot(p, e) => write!(f, "cannot draw {}: {e}", p.display()),
            AppError::Usage(e) => write!(f, "{e}"),
            AppError::Check(problems) => {
                writeln!(f, "{} check(s) failed:", problems.len())?;
                for p in problems {
                    writeln!(f, "  {p}")?;
                }
                Ok(())
            }
        }
    }
}

// `main` returning `Err` prints the `Debug` form: make it the message.
impl fmt::Debug for AppError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Display::fmt(self, f)
    }
}

impl From<StudyError> for AppError {
    fn from(e: StudyError) -> Self {
        AppError::Study(e)
    }
}

fn write(path: &Path, text: &str) -> Result<(), AppError> {
    fs::write(path, text).map_err(|e| AppError::Io(path.to_path_buf(), e))
}

fn make_dir(dir: &Path) -> Result<(), AppError> {
    fs::create_dir_all(dir).map_err(|e| AppError::Dir(dir.to_path_buf(), e))
}

fn draw(path: PathBuf, f: impl FnOnce(&Path) -> Result<(), String>) -> Result<(), AppError> {
    f(&path).map_err(|e| AppError::Plot(path.clone(), e))
}

/// The names in `wanted` that are not in `known`, as a usage error.
fn pick<'a, T>(
    all: &'a [T],
    name: impl Fn(&T) -> &str,
    wanted: &[String],
    what: &str,
) -> Result<Vec<&'a T>, AppError> {
    if wanted.is_empty() {
        return Ok(all.iter().collect());
    }
    let names: Vec<&str> = all.iter().map(&name).collect();
    wanted
        .iter()
        .map(|w| {
            all.iter().find(|x| name(x) == w).ok_or_else(|| {
                AppError::Usage(format!("unknown {what} '{w}'; known: {}", names.join(", ")))
            })
        })
        .collect()
}

/// The outcome of [`check`].
struct Checks {
    /// What failed.
    problems: Vec<String>,
    /// Rows whose mean had too few effective samples for a z-test.
    untested: Vec<String>,
    /// The |z| threshold of the means.
    z_mean: f64,
    /// The |z| threshold of the closed-form variances.
    z_var: f64,
}

/// Every problem with the rows: not finite, not clean, a bound violated, a mean or a
/// closed-form variance outside its Sidak-corrected threshold (over the rows z-tested).
fn check(rows: &[Row]) -> Checks {
    let testable = rows.iter().filter(|r| r.mean_testable()).count();
    let z_mean = study::sidak_z(ALPHA, testable);
    let with_closed = rows
        .iter()
        .filter(|r| r.mean_testable() && r.closed_variance.is_some())
        .count();
    let z_var = study::sidak_z(ALPHA, with_closed);
    let (mut problems, mut untested) = (Vec::new(), Vec::new());
    for r in rows {
        let s = &r.stats;
        let id = format!("{} / {} / k = {}", r.medium, r.estimator, r.k);
        let finite = [
            s.mean,
            s.variance,
            s.std_error,
            s.variance_se,
            s.mean_lookups,
            s.mean_collisions,
            r.seconds,
        ]
        .iter()
        .all(|x| x.is_finite());
        if !finite || s.variance < 0.0 || s.clean < 2 {
            problems.push(format!(
                "{id}: not finite (mean {}, variance {}, {} clean)",
                s.mean, s.variance, s.clean
            ));
            continue;
        }
        if s.failed > 0 {
            problems.push(format!(
                "{id}: {} of {} walks gave no sample",
                s.failed, s.walks
            ));
        }
        if s.violations > 0 {
            problems.push(format!(
                "{id}: {} lookups above the bound the estimator relies on",
                s.violations
            ));
        }
        if !r.mean_testable() {
            untested.push(format!(
                "{id} ({:.1} effective samples, {:.1} expected)",
                r.effective_samples(),
                s.clean as f64 * r.exact
            ));
            continue;
        }
        if !r.mean_agrees(z_mean) {
            problems.push(format!(
                "{id}: mean {:.9e} vs exact {:.9e}, z = {:.2} beyond {z_mean:.2} (+ numerical floor {:.2e})",
                s.mean,
                r.exact,
                r.z(),
                r.numerical_floor()
            ));
        }
        if let (Some(c), Some(z)) = (r.closed_variance, r.variance_z())
            && (z.is_nan() || z.abs() > z_var)
        {
            problems.push(format!(
                "{id}: variance {:.6e} vs closed form {c:.6e}, z = {z:.2} beyond {z_var:.2}",
                s.variance
            ));
        }
    }
    Checks {
        problems,
        untested,
        z_mean,
        z_var,
    }
}

fn main() -> Result<(), AppError> {
    let args = Args::parse();
    if args.sweep || args.vol.is_some() || args.vdb.is_some() {
        return run_sweep(&args);
    }
    if args.chromatic {
        return run_chromatic(&args, ChromaticSize::Full);
    }
    let started = Instant::now();
    let ks: Vec<f32> = if args.quick {
        vec![1.0, 16.0, 64.0]
    } else {
        KS.to_vec()
    };
    let budget = Budget {
        min_samples: if args.quick { 1024 } else { 4096 },
        max_samples: args
            .samples
            .unwrap_or(if args.quick { 1 << 16 } else { 1 << 17 }),
        lookups: args
            .lookups
            .unwrap_or(if args.quick { 1 << 19 } else { 1 << 22 }) as f64,
        events: if args.quick { 60.0 } else { 200.0 },
        events_cost: 16.0,
        min_seconds: if args.quick { 0.005 } else { 0.05 },
    };
    let budget = Budget {
        min_samples: budget.min_samples.min(budget.max_samples),
        ..budget
    };

    let ray = study::study_ray()?;
    let all_cases = study::cases(&ray)?;
    let cases: Vec<Case> = pick(&all_cases, |c| c.name, &args.media, "medium")?
        .into_iter()
        .cloned()
        .collect();
    let specs: Vec<&Spec> = pick(&ESTIMATORS, |s| s.name, &args.estimators, "estimator")?;
    make_dir(&args.out)?;
    if let Some(d) = &args.docs {
        make_dir(d)?;
    }

    let pool = study::single_thread_pool()?;
    let engine = match args.engine {
        EngineArg::Lanes => Engine::lanes(),
        EngineArg::Scalar => Engine::Scalar,
    };
    let runner = study::Runner {
        pool: &pool,
        engine,
        budget,
        seed: args.seed,
    };
    let total = cases.len() * specs.len() * ks.len();
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} rows  {elapsed_precise}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut rows = Vec::with_capacity(total);
    for case in &cases {
        for spec in &specs {
            for &k in &ks {
                bar.set_message(format!("{} / {} / k = {k}", case.name, spec.name));
                rows.push(runner.row(spec, case, k, &ray)?);
                bar.inc(1);
            }
        }
    }
    bar.finish_and_clear();
    let measured = started.elapsed().as_secs_f64();

    let settings = [
        ("seed", args.seed.to_string()),
        ("engine", format!("\"{}\"", engine_label(engine))),
        ("quick", args.quick.to_string()),
        ("min_samples", budget.min_samples.to_string()),
        ("max_samples", budget.max_samples.to_string()),
        ("lookup_budget", format!("{}", budget.lookups)),
        ("events", format!("{}", budget.events)),
        ("events_cost", format!("{}", budget.events_cost)),
        ("min_seconds", format!("{}", budget.min_seconds)),
        ("t_max", format!("{}", study::T_MAX)),
        (
            "ray",
            "\"origin (0, 0.45, 0.55), direction +x\"".to_string(),
        ),
        ("measure_seconds", format!("{measured:.3}")),
    ];
    write(&args.out.join("efficiency.csv"), &output::csv(&rows))?;
    write(
        &args.out.join("efficiency.json"),
        &output::json(&settings, &rows),
    )?;

    let checks = check(&rows);
    let (z_mean, z_var) = (checks.z_mean, checks.z_var);
    let ok = |r: &Row| {
        r.stats.failed == 0
            && r.stats.violations == 0
            && (!r.mean_testable() || r.mean_agrees(z_mean))
            && r.stats.variance > 0.0
    };
    let tracker = |r: &Row| {
        ESTIMATORS
            .iter()
            .any(|s| s.name == r.estimator && s.family == Family::Tracker)
    };
    let best_of = |k: f32, only_trackers: bool| {
        let pick = |r: &Row| ok(r) && (!only_trackers || tracker(r));
        let l = best_at(&cases, &rows, k, Row::efficiency_lookups, pick);
        let t = best_at(&cases, &rows, k, Row::efficiency_time, pick);
        (best_table(&l, &t, k), l.is_empty())
    };
    let (best, no_summary) = best_of(SUMMARY_K, false);
    let (best_trackers, _) = best_of(SUMMARY_K, true);
    let (best_tight, _) = best_of(1.0, false);
    let (best_tight_trackers, _) = best_of(1.0, true);
    let verdict = if checks.problems.is_empty() {
        "all passed".to_string()
    } else {
        format!(
            "{} failed:\n\n{}",
            checks.problems.len(),
            checks
                .problems
                .iter()
                .map(|p| format!("- {p}\n"))
                .collect::<String>()
        )
    };
    let untested = if checks.untested.is_empty() {
        String::new()
    } else {
        format!(
            "\n\nRows whose mean was not z-tested (fewer than {} effective and expected samples):\n\n{}",
            study::MIN_EVENTS,
            checks
                .untested
                .iter()
                .map(|p| format!("- {p}\n"))
                .collect::<String>()
        )
    };
    let summary = format!(
        "# Efficiency study: summary\n\nSeed {}, engine {}, {} rows, {:.1} s of measurement; samples per row between {} and {} \
         (aiming at {} lookups per row). Checks (alpha = {ALPHA}, Sidak over the rows z-tested): |z| of the mean <= \
         {z_mean:.2} (plus the f32 floor), |z| of the closed-form variances <= {z_var:.2}: {verdict}{untested}\n\n\
         ## Media along the study ray\n\n{}\n\
         ## The best estimator against delta tracking at k = {SUMMARY_K}\n\n{best}\n\
         ## The best null-collision tracker against delta tracking at k = {SUMMARY_K}\n\n{best_trackers}\n\
         ## The best estimator against delta tracking at k = 1\n\n{best_tight}\n\
         ## The best null-collision tracker against delta tracking at k = 1\n\n{best_tight_trackers}\n\
         ## Efficiency per lookup relative to delta tracking, k = {SUMMARY_K}\n\n{}\n\
         ## Efficiency per second relative to delta tracking, k = {SUMMARY_K}\n\n{}",
        args.seed,
        engine_label(engine),
        rows.len(),
        measured,
        budget.min_samples,
        budget.max_samples,
        budget.lookups,
        output::media_table(&cases),
        relative_table(&cases, &rows, SUMMARY_K, Row::efficiency_lookups),
        relative_table(&cases, &rows, SUMMARY_K, Row::efficiency_time),
    );
    // Issue 7's yardstick: each series estimator with its control the majorant (k = 1) and
    // twice it (k = 2), against ratio tracking with a majorant twice the maximum density.
    let against = output::against_ratio_table(
        &cases,
        &rows,
        BASELINE_K,
        &[1.0, BASELINE_K],
        Row::efficiency_lookups,
    )
    .unwrap_or_else(|| format!("(needs ratio tracking at k = {BASELINE_K} in the run)\n"));
    let summary = format!(
        "{summary}\n## Power series and ray marching per lookup, relative to ratio tracking at k = {BASELINE_K}\n\n{against}"
    );
    write(&args.out.join("summary.md"), &summary)?;

    for case in &cases {
        draw(
            args.out.join(format!("variance_cost_{}.svg", case.name)),
            |p| plot::variance_cost_chart(p, case, &rows),
        )?;
        draw(
            args.out.join(format!("efficiency_{}.svg", case.name)),
            |p| plot::efficiency_chart(p, case, &rows),
        )?;
    }
    let mut dirs = vec![args.out.clone()];
    dirs.extend(args.docs.iter().cloned());
    for dir in &dirs {
        draw(dir.join("efficiency_variance_cost.svg"), |p| {
            plot::variance_cost_overview(p, &cases, &rows)
        })?;
        draw(dir.join("efficiency_per_lookup.svg"), |p| {
            plot::efficiency_overview(p, &cases, &rows, Efficiency::Lookups)
        })?;
        draw(dir.join("efficiency_per_second.svg"), |p| {
            plot::efficiency_overview(p, &cases, &rows, Efficiency::Time)
        })?;
    }

    println!(
        "{} rows ({} media x {} estimators x {} k) in {measured:.1} s of measurement, {:.1} s in all; written to {}",
        rows.len(),
        cases.len(),
        specs.len(),
        ks.len(),
        started.elapsed().as_secs_f64(),
        args.out.display()
    );
    if no_summary {
        println!("(no summary: it needs delta tracking and k = {SUMMARY_K} in the run)");
    } else {
        println!("\nThe best estimator against delta tracking at k = {SUMMARY_K}:\n\n{best}");
        println!(
            "The best null-collision tracker against delta tracking at k = {SUMMARY_K}:\n\n{best_trackers}"
        );
    }
    if !checks.untested.is_empty() {
        println!(
            "{} row(s) had too few effective samples for a z-test of the mean (listed in summary.md)",
            checks.untested.len()
        );
    }
    if !checks.problems.is_empty() {
        return Err(AppError::Check(checks.problems));
    }
    println!(
        "checks passed: every row finite and clean, |z| of the mean <= {z_mean:.2}, closed-form variances |z| <= {z_var:.2}\n"
    );
    run_chromatic(
        &args,
        if args.quick {
            ChromaticSize::Quick
        } else {
            ChromaticSize::Study
        },
    )
}

// ---------------------------------------------------------------------------------------
// The chromatic rows (--chromatic, and after the study)
// ---------------------------------------------------------------------------------------

/// The lines around the chromatic rows in a Markdown file (`--chromatic-readme`).
const CHROMATIC_BEGIN: &str = "<!-- chromatic:begin -->";
const CHROMATIC_END: &str = "<!-- chromatic:end -->";

/// How many chromatic rows, how big.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ChromaticSize {
    /// `--quick`: three tinted media and the cloud, 4096 estimates a side.
    Quick,
    /// After the study: every medium, 8192 estimates a side.
    Study,
    /// `--chromatic`: every medium, 65536 estimates a side (or `--samples`).
    Full,
}

fn run_chromatic(args: &Args, size: ChromaticSize) -> Result<(), AppError> {
    let started = Instant::now();
    let n = match size {
        ChromaticSize::Quick => 4096,
        ChromaticSize::Study => 8192,
        ChromaticSize::Full => args.samples.unwrap_or(1 << 16),
    };
    let ray = study::study_ray()?;
    let all_cases = study::cases(&ray)?;
    let cases: Vec<Case> = if size == ChromaticSize::Quick && args.media.is_empty() {
        all_cases
            .into_iter()
            .filter(|c| ["ramp-2", "sin2-2", "spiky-grid"].contains(&c.name))
            .collect()
    } else {
        pick(&all_cases, |c| c.name, &args.media, "medium")?
            .into_iter()
            .cloned()
            .collect()
    };
    let cloud = chromatic::chromatic_cloud()?;
    let subjects = chromatic::subjects(&cases, Some(&cloud), &ray)?;
    let all = chromatic::Walker::all();
    let walkers: Vec<chromatic::Walker> = pick(&all, |w| w.name(), &args.estimators, "estimator")?
        .into_iter()
        .copied()
        .collect();
    make_dir(&args.out)?;
    let bar = ProgressBar::new((subjects.len() * walkers.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} chromatic rows  {elapsed_precise}  {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let rows = chromatic::run(&subjects, &walkers, &ray, n, args.seed, |m| {
        bar.set_message(m.to_string());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let measured = started.elapsed().as_secs_f64();
    let (problems, z, tested, means) = chromatic::check(&rows, ALPHA);
    let command = match size {
        ChromaticSize::Full => format!(
            "cargo run --release --example efficiency -- {}",
            std::env::args().skip(1).collect::<Vec<_>>().join(" ")
        ),
        _ => format!(
            "cargo run --release --example efficiency -- {} (the chromatic rows after the study)",
            std::env::args().skip(1).collect::<Vec<_>>().join(" ")
        ),
    };
    let media: String = subjects
        .iter()
        .map(|s| {
            format!(
                "- `{}`: {}; tau (R, G, B) = ({:.3}, {:.3}, {:.3})\n",
                s.name, s.title, s.tau[0], s.tau[1], s.tau[2]
            )
        })
        .collect();
    let verdict = if problems.is_empty() {
        format!(
            "all passed (no walk without a sample, no lookup above a bound, every channel's mean of both sides within |z| <= {z:.2} of the exact answer, alpha = {ALPHA} Sidak-corrected over the {tested} of {means} means with 30 effective or expected samples and a second moment not carried by fewer than 30 estimates)"
        )
    } else {
        format!(
            "{} failed:\n\n{}",
            problems.len(),
            problems
                .iter()
                .map(|p| format!("- {p}\n"))
                .collect::<String>()
        )
    };
    let block = format!(
        "Regenerate with `{command}` (seed {}, {n} estimates a side a row, {} rows in {measured:.0} s, scalar walks on one thread; \
         times are the best of {} interleaved windows of one run).\n\n{media}\n\
         c is one 3-channel walk, m three monochrome walks (one per channel, each with its channel's own bounds); \
         costs are of all three channels. `eff c/m` per channel is `(var_m cost_m) / (var_c cost_c)`: \
         above 1 the 3-channel walk is the better buy for that channel. `-`: a variance at rounding level.\n\n{}\n\
         Checks: {verdict}\n",
        args.seed,
        rows.len(),
        chromatic::WINDOWS,
        chromatic::table(&rows),
    );
    write(&args.out.join("chromatic.csv"), &chromatic::csv(&rows))?;
    write(
        &args.out.join("chromatic.md"),
        &format!("# The chromatic rows\n\n{block}"),
    )?;
    if let Some(path) = &args.chromatic_readme {
        replace_block(path, CHROMATIC_BEGIN, CHROMATIC_END, &block)?;
    }
    println!(
        "{} chromatic rows ({} media x {} estimators, {n} estimates a side) in {measured:.1} s; written to {}",
        rows.len(),
        subjects.len(),
        walkers.len(),
        args.out.join("chromatic.md").display()
    );
    if problems.is_empty() {
        println!("chromatic checks passed: {verdict}");
        Ok(())
    } else {
        Err(AppError::Check(problems))
    }
}

// ---------------------------------------------------------------------------------------
// The majorant sweep (--sweep, --vol, --vdb)
// ---------------------------------------------------------------------------------------

/// The Default's efficiency as a fraction of the best hand-picked configuration's that issue
/// 12 asks for.
const SWEEP_TARGET: f64 = 0.8;

/// The lines around the sweep's tables in a Markdown file (`--sweep-readme`).
const SWEEP_BEGIN: &str = "<!-- sweep:begin -->";
const SWEEP_END: &str = "<!-- sweep:end -->";

/// The file's stem, for a subject's name.
fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "grid".to_string())
}

/// The sweep's grids: the user's (`--vol`, `--vdb`), or the study's spiky grid along the
/// study ray and the procedural cloud along a ray through its centre.
fn sweep_subjects(args: &Args, size: &sweep::Size) -> Result<Vec<sweep::Subject>, AppError> {
    use sweep::{Grid, Subject};
    let (side, per_pixel) = (size.side, size.per_pixel);
    let ray = match args.ray.as_slice() {
        [] => None,
        &[ox, oy, oz, dx, dy, dz, t_max] => {
            let ray = nulltrack::Ray::new(
                nulltrack::Vec3::new(ox, oy, oz),
                nulltrack::Vec3::new(dx, dy, dz),
            )
            .map_err(|e| AppError::Usage(format!("--ray: {e}")))?;
            if !(t_max > 0.0 && t_max.is_finite()) {
                return Err(AppError::Usage(format!(
                    "--ray: t_max must be positive and finite, got {t_max}"
                )));
            }
            Some((ray, t_max))
        }
        other => {
            return Err(AppError::Usage(format!(
                "--ray takes 7 numbers, ox,oy,oz,dx,dy,dz,t_max; got {}",
                other.len()
            )));
        }
    };
    let user = |name: String, path: &Path, grid: Grid| -> Result<Vec<Subject>, AppError> {
        let title = format!("{}: {}", path.display(), grid.describe());
        Ok(vec![Subject::new(name, title, grid, ray, side, per_pixel)?])
    };
    if let Some(path) = &args.vol {
        let grid = nulltrack::VoxelGrid::read_vol(path)
            .map_err(|e| AppError::Read(path.clone(), e.to_string()))?;
        return user(stem(path), path, Grid::Voxel(Box::new(grid)));
    }
    if let Some(path) = &args.vdb {
        let grid = match &args.grid {
            Some(name) => nulltrack::VdbGrid::open_grid(path, name),
            None => nulltrack::VdbGrid::open(path),
        }
        .map_err(|e| AppError::Read(path.clone(), e.to_string()))?;
        let name = format!("{}-{}", stem(path), grid.name());
        return user(name, path, Grid::Vdb(Box::new(grid)));
    }
    if ray.is_some() {
        return Err(AppError::Usage(
            "--ray is for a grid of --vol or --vdb; the study's grids have their rays".into(),
        ));
    }
    let spiky = Grid::Voxel(Box::new(study::spiky_grid()?));
    let spiky_title = format!(
        "the study's spiky grid ({}), along the study ray",
        spiky.describe()
    );
    let n = args.cloud as usize;
    let cloud = Grid::Voxel(Box::new(cloud::cloud_grid(n).map_err(StudyError::from)?));
    let cloud_title = format!(
        "a procedural cloud ({}), along a ray through its centre",
        cloud.describe()
    );
    Ok(vec![
        Subject::new(
            "spiky".to_string(),
            spiky_title,
            spiky,
            Some((study::study_ray()?, study::T_MAX)),
            side,
            per_pixel,
        )?,
        Subject::new(
            format!("cloud-{n}"),
            cloud_title,
            cloud,
            None,
            side,
            per_pixel,
        )?,
    ])
}

/// Replaces the text between the lines `begin` and `end` (such as [`SWEEP_BEGIN`] and
/// [`SWEEP_END`]) in the file at `path`.
fn replace_block(path: &Path, begin: &str, end: &str, block: &str) -> Result<(), AppError> {
    let text =
        fs::read_to_string(path).map_err(|e| AppError::Read(path.to_path_buf(), e.to_string()))?;
    let (Some(a), Some(b)) = (text.find(begin), text.find(end)) else {
        return Err(AppError::Usage(format!(
            "{} has no lines {begin} and {end} to write the tables between",
            path.display()
        )));
    };
    if b < a {
        return Err(AppError::Usage(format!(
            "{}: {end} comes before {begin}",
            path.display()
        )));
    }
    let new = format!("{}{begin}\n{block}{}", &text[..a], &text[b..]);
    write(path, &new)
}

fn run_sweep(args: &Args) -> Result<(), AppError> {
    use sweep::{Mode, SweepRow, Sweeper};
    let started = Instant::now();
    let mut size = sweep::Size::new(args.quick);
    if let Some(p) = args.pixels {
        size.side = p as usize;
    }
    if let Some(p) = args.per_pixel {
        size.per_pixel = p as usize;
    }
    if let Some(n) = args.samples {
        size.budget.max_samples = n;
        size.budget.min_samples = size.budget.min_samples.min(n);
    }
    if let Some(l) = args.lookups {
        size.budget.lookups = l as f64;
    }
    eprintln!("building the grids ...");
    let subjects = sweep_subjects(args, &size)?;
    let build_seconds = started.elapsed().as_secs_f64();
    for s in &subjects {
        if !(s.exact > 1e-6 && s.exact < 1.0) {
            eprintln!(
                "warning: {}'s single ray has T = {:.3e} (optical depth {:.3e}): its rows will have no variance to compare; give a ray with --ray",
                s.name, s.exact, s.tau
            );
        }
    }
    let specs: Vec<&Spec> = pick(&ESTIMATORS, |s| s.name, &args.estimators, "estimator")?;
    make_dir(&args.out)?;
    let pool = study::single_thread_pool()?;
    let engine = match args.engine {
        EngineArg::Lanes => Engine::lanes(),
        EngineArg::Scalar => Engine::Scalar,
    };
    let sweeper = Sweeper {
        pool: &pool,
        engine,
        size,
        seed: args.seed,
    };
    let bar = ProgressBar::new(Sweeper::count(&subjects, &specs) as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} rows  {elapsed_precise} (eta {eta})  {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let measure_start = Instant::now();
    let rows = sweeper.run(&subjects, &specs, &bar)?;
    bar.finish_and_clear();
    let measured = measure_start.elapsed().as_secs_f64();

    let (problems, z) = sweep::check(&rows, &subjects, ALPHA);
    let (met, all) = sweep::verdict_count(&rows, &subjects, &specs, SWEEP_TARGET);
    let command = format!(
        "cargo run --release --example efficiency -- {}",
        std::env::args().skip(1).collect::<Vec<_>>().join(" ")
    );
    let grids: String = subjects
        .iter()
        .map(|s| {
            format!(
                "- `{}`: {}; single ray {} (optical depth {:.3}, T = {:.4}); wavefront {} x {} rays along ({}, {}, {}) over its bounds, {} estimates each\n",
                s.name,
                s.title,
                s.ray_label,
                s.tau,
                s.exact,
                s.view.side,
                s.view.side,
                sweep::VIEW_DIR[0],
                sweep::VIEW_DIR[1],
                sweep::VIEW_DIR[2],
                s.view.per_pixel
            )
        })
        .collect();
    let verdict = if problems.is_empty() {
        format!(
            "all passed (no walk without a sample, no lookup above a bound, every single-ray mean within |z| <= {z:.2} of the exact answer, alpha = {ALPHA} Sidak-corrected)"
        )
    } else {
        format!(
            "{} failed:\n\n{}",
            problems.len(),
            problems
                .iter()
                .map(|p| format!("- {p}\n"))
                .collect::<String>()
        )
    };
    let block = format!(
        "Regenerate with `{command}` (seed {}, engine {}, {} rows in {measured:.0} s of measurement after {build_seconds:.1} s building the grids; \
         single ray: between {} and {} estimates a row aiming at {} lookups; timed in CPU seconds of the one thread that runs them).\n\n{grids}\n\
         **{met} of {all}** fractions are at least {SWEEP_TARGET} (below it in bold). A fraction is the `Default`'s efficiency \
         (the estimator's `Default` on the grid as built, not loosened) divided by the best of the configurations by hand \
         (majorant resolution x `Loosened` k); above 1 the `Default` beats them all. Per second is one run's CPU times \
         (noisy, a factor of about 1.5 between runs on a shared machine); per lookup is deterministic for the seed. \
         The best of 30 noisy figures is biased up, so a `Default` as good as the best reads a little below 1.\n\n\
         {}\n### The best estimator and majorant structure per grid\n\n{}\n### Checks\n\n{verdict}\n",
        args.seed,
        engine_label(engine),
        rows.len(),
        size.budget.min_samples,
        size.budget.max_samples,
        size.budget.lookups,
        sweep::verdict_table(&rows, &subjects, &specs, SWEEP_TARGET),
        sweep::winners_table(&rows, &subjects),
    );
    let md = format!(
        "# The majorant sweep\n\n{block}\n## The Defaults' own figures\n\n{}",
        sweep::defaults_table(&rows)
    );
    write(&args.out.join("sweep.csv"), &sweep::csv(&rows))?;
    write(&args.out.join("sweep.md"), &md)?;
    if let Some(path) = &args.sweep_readme {
        replace_block(path, SWEEP_BEGIN, SWEEP_END, &block)?;
    }
    let mut charts = Vec::new();
    for s in &subjects {
        for mode in [Mode::Single, Mode::Wavefront] {
            for (which, eff) in [
                (
                    Efficiency::Time,
                    SweepRow::efficiency_time as fn(&SweepRow) -> f64,
                ),
                (Efficiency::Lookups, SweepRow::efficiency_lookups),
            ] {
                let tag = match which {
                    Efficiency::Time => "second",
                    Efficiency::Lookups => "lookup",
                };
                let path = args
                    .out
                    .join(format!("sweep_{}_{}_per_{tag}.svg", s.name, mode.name()));
                draw(path.clone(), |p| {
                    plot::sweep_chart(p, s, &rows, &specs, mode, which, eff)
                })?;
                charts.push(path);
            }
        }
    }

    println!(
        "{} rows in {measured:.1} s of measurement ({build_seconds:.1} s building the grids); written to {}\n",
        rows.len(),
        args.out.display()
    );
    println!("{grids}");
    println!(
        "The Defaults against the best configuration by hand ({met} of {all} fractions at least {SWEEP_TARGET}):\n\n{}",
        sweep::verdict_table(&rows, &subjects, &specs, SWEEP_TARGET)
    );
    println!(
        "The best estimator and majorant structure:\n\n{}",
        sweep::winners_table(&rows, &subjects)
    );
    println!("charts: {}", charts.len());
    if problems.is_empty() {
        println!("checks passed: {verdict}");
        Ok(())
    } else {
        Err(AppError::Check(problems))
    }
}
