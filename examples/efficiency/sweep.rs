//! The majorant sweep: every estimator's `Default` on a grid as read, against the
//! configurations a user could pick by hand (a majorant resolution and a looseness), on a
//! single ray and on a wavefront of different rays.
//!
//! For a [`VoxelGrid`] the hand-picked configurations are
//! `Loosened::new(grid.with_majorant_resolution([r; 3]), k)` for `r` in [`RESOLUTIONS`]
//! (clamped to the voxel resolution) and `k` in [`SWEEP_KS`]; for a [`VdbGrid`] its tree's
//! majorants and the fixed grids `VdbMajorantKind::Grid(r)` for the same `r` and 64
//! (pbrt-v4's), each loosened by the same `k`. The `Default` is the estimator's `Default`
//! (from [`AnyEstimator::all`]) on the medium as it was built or read, not loosened: what a
//! user gets with no settings at all. Both are measured the same way, and the efficiencies
//!
//! - `1 / (variance x seconds per estimate)` (CPU seconds of one core), and
//! - `1 / (variance x lookups per estimate)`,
//!
//! where on the wavefront the variance is the mean over the pixels of each pixel's sample
//! variance (the noise of one pixel's estimate) and the cost the mean over every estimate.
//! Each variance is first raised to the floor that `f32` estimates can resolve
//! ([`variance_floor`]), so that no configuration wins by a variance below its own rounding.
//! The summary gives, for each grid and estimator, the `Default`'s efficiency as a fraction
//! of the best hand-picked configuration's, and which configuration that was.

use indicatif::ProgressBar;
use nulltrack::medium::VdbMajorantKind;
use nulltrack::{Aabb, AnyEstimator, Loosened, Medium, Ray, VdbGrid, Vec3, VoxelGrid, batch};
use nulltrack::{reference, reference::ReferenceError};
use std::borrow::Cow;
use std::fmt::Write as _;
use std::time::Instant;

use crate::study::{
    self, Budget, Engine, MAX_RUNS, MIN_EVENTS, PILOT, Spec, Stats, StudyError, mix, name_hash,
};

/// The majorant resolutions of the sweep, per axis.
pub const RESOLUTIONS: [usize; 6] = [1, 2, 4, 8, 16, 32];

/// The loosenesses of the sweep.
pub const SWEEP_KS: [f32; 5] = [1.0, 2.0, 4.0, 8.0, 16.0];

/// A sparse grid's extra fixed majorant grid, pbrt-v4's.
pub const PBRT_RESOLUTION: usize = 64;

/// The direction of the wavefront's orthographic view (normalised): off the axes, so that
/// the rays cross majorant cells and voxels at every phase.
pub const VIEW_DIR: [f32; 3] = [0.23, 0.14, 1.0];

/// The direction of a user grid's single ray through the centre of its bounds.
pub const RAY_DIR: [f32; 3] = [1.0, 0.31, 0.17];

/// The smallest variance the sweep credits to `f32` estimates of mean `mean`: `(mean 2^-23)^2`.
///
/// Why: every estimate is an `f32`, so it carries a rounding error of up to half an ulp of
/// its value, and an ulp of a value near `T` is at most `T 2^-23` (`f32::EPSILON T`). The
/// rounding alone has a variance of about `ulp^2 / 12`; the estimators' own `f32` steps (the
/// points along the ray, the densities) add a few more ulps. Below `(T 2^-23)^2` a measured
/// variance says how the roundings happened to fall, not how noisy the estimator is, and
/// `1 / variance` would rank configurations by that: the sweep takes
/// `max(variance, (T 2^-23)^2)` (per pixel on the wavefront, with the pixel's mean as `T`).
pub fn variance_floor(mean: f64) -> f64 {
    let ulp = mean.abs() * f32::EPSILON as f64;
    ulp * ulp
}

/// A grid of the sweep.
#[derive(Clone)]
pub enum Grid {
    /// A dense grid.
    Voxel(Box<VoxelGrid>),
    /// A sparse grid (both boxed: the two differ in size several times over).
    Vdb(Box<VdbGrid>),
}

/// A majorant structure of the sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Structure {
    /// The grid's majorants as built or read.
    AsRead,
    /// A dense grid's majorant grid of this resolution per axis (clamped to the voxels), or
    /// a sparse grid's fixed `n^3` majorant grid.
    Resolution(usize),
    /// A sparse grid's tree majorants (its default), chosen by hand.
    Tree,
}

/// Runs `$body` with `$m` the medium `$grid` holds, loosened by `$k` when it is `Some`, each
/// medium type compiled on its own (no dynamic dispatch per lookup).
macro_rules! on_medium {
    ($grid:expr, $k:expr, |$m:ident| $body:expr) => {
        match ($grid, $k) {
            (Grid::Voxel(g), None) => {
                let $m = &**g;
                $body
            }
            (Grid::Voxel(g), Some(k)) => {
                let $m = &Loosened::new(&**g, k)?;
                $body
            }
            (Grid::Vdb(g), None) => {
                let $m = &**g;
                $body
            }
            (Grid::Vdb(g), Some(k)) => {
                let $m = &Loosened::new(&**g, k)?;
                $body
            }
        }
    };
}

impl Grid {
    /// The box the grid's content spans in world space (`None` for an empty sparse grid).
    pub fn bounds(&self) -> Option<Aabb> {
        match self {
            Grid::Voxel(g) => Some(g.bounds()),
            Grid::Vdb(g) => {
                let (lo, hi) = g.index_bounds()?;
                let (s, t) = (g.voxel_size(), g.translation());
                let w = |i: [i32; 3], a: usize| i[a] as f64 * s[a] + t[a];
                let (mut min, mut max) = (Vec3::ZERO, Vec3::ZERO);
                for a in 0..3 {
                    let (x, y) = (w(lo, a), w(hi, a));
                    min[a] = x.min(y) as f32;
                    max[a] = x.max(y) as f32;
                }
                Aabb::new(min, max).ok()
            }
        }
    }

    /// What the grid is, in words.
    pub fn describe(&self) -> String {
        match self {
            Grid::Voxel(g) => {
                let [a, b, c] = g.resolution();
                let [x, y, z] = g.majorant_resolution();
                format!("{a} x {b} x {c} voxels, majorant grid {x} x {y} x {z} as built")
            }
            Grid::Vdb(g) => format!(
                "sparse grid '{}', {} leaves, majorants {:?} as read",
                g.name(),
                g.leaf_count(),
                g.majorant_kind()
            ),
        }
    }

    /// The majorant structure the grid has as read, in words.
    pub fn as_read_label(&self) -> String {
        match self {
            Grid::Voxel(g) => label_resolution(g.majorant_resolution()),
            Grid::Vdb(g) => match g.majorant_kind() {
                VdbMajorantKind::Tree => "tree".to_string(),
                VdbMajorantKind::Grid(n) => format!("{n}^3"),
                VdbMajorantKind::Global => "global".to_string(),
            },
        }
    }

    /// The hand-picked structures, without repeats (a dense grid's resolutions are clamped
    /// to its voxels).
    pub fn structures(&self) -> Vec<Structure> {
        let mut out: Vec<Structure> = Vec::new();
        let mut seen: Vec<[usize; 3]> = Vec::new();
        match self {
            Grid::Voxel(g) => {
                for r in RESOLUTIONS {
                    let res = clamp(r, g.resolution());
                    if !seen.contains(&res) {
                        seen.push(res);
                        out.push(Structure::Resolution(r));
                    }
                }
            }
            Grid::Vdb(_) => {
                out.extend(RESOLUTIONS.iter().map(|&r| Structure::Resolution(r)));
                out.push(Structure::Resolution(PBRT_RESOLUTION));
                out.push(Structure::Tree);
            }
        }
        out
    }

    /// A structure's name for the tables: `4^3`, `[4, 4, 2]`, `tree`, `as read`.
    pub fn label(&self, s: Structure) -> String {
        match (self, s) {
            (_, Structure::AsRead) => format!("as read ({})", self.as_read_label()),
            (Grid::Voxel(g), Structure::Resolution(r)) => {
                label_resolution(clamp(r, g.resolution()))
            }
            (Grid::Vdb(_), Structure::Resolution(r)) => format!("{r}^3"),
            (_, Structure::Tree) => "tree".to_string(),
        }
    }

    /// The grid with the majorants of `s` (the grid itself when `s` is [`Structure::AsRead`]).
    pub fn build(&self, s: Structure) -> Result<Cow<'_, Grid>, StudyError> {
        Ok(match (self, s) {
            (_, Structure::AsRead) => Cow::Borrowed(self),
            (Grid::Voxel(g), Structure::Resolution(r)) => Cow::Owned(Grid::Voxel(Box::new(
                (**g)
                    .clone()
                    .with_majorant_resolution(clamp(r, g.resolution()))?,
            ))),
            (Grid::Vdb(g), Structure::Resolution(r)) => Cow::Owned(Grid::Vdb(Box::new(
                (**g).clone().with_majorants(VdbMajorantKind::Grid(r))?,
            ))),
            (Grid::Vdb(g), Structure::Tree) => Cow::Owned(Grid::Vdb(Box::new(
                (**g).clone().with_majorants(VdbMajorantKind::Tree)?,
            ))),
            (Grid::Voxel(_), Structure::Tree) => Cow::Borrowed(self),
        })
    }

    /// The exact optical depth over `[0, t_max]` of `ray`.
    pub fn exact_tau(&self, ray: &Ray, t_max: f32) -> Result<f64, StudyError> {
        Ok(match self {
            Grid::Voxel(g) => reference::voxel_optical_depth(g, ray, t_max)?,
            Grid::Vdb(g) => reference::optical_depth(&**g, ray, t_max, 1e-10)?,
        })
    }
}

/// `r` per axis, at most the voxel resolution.
fn clamp(r: usize, res: [usize; 3]) -> [usize; 3] {
    res.map(|n| r.min(n))
}

fn label_resolution(res: [usize; 3]) -> String {
    if res[0] == res[1] && res[1] == res[2] {
        format!("{}^3", res[0])
    } else {
        format!("{} x {} x {}", res[0], res[1], res[2])
    }
}

/// One configuration: a structure, loosened by `k` or (the `Default`) not at all.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    pub structure: Structure,
    pub k: Option<f32>,
}

impl Config {
    /// The estimator's `Default` on the grid as read.
    pub const DEFAULT: Config = Config {
        structure: Structure::AsRead,
        k: None,
    };

    pub fn is_default(&self) -> bool {
        *self == Config::DEFAULT
    }

    /// `8^3, k = 2`, or `Default (as read (16^3))`.
    pub fn label(&self, grid: &Grid) -> String {
        match self.k {
            None => format!("Default, {}", grid.label(self.structure)),
            Some(k) => format!("{}, k = {k}", grid.label(self.structure)),
        }
    }

    fn code(&self) -> u64 {
        let s = match self.structure {
            Structure::AsRead => 0,
            Structure::Resolution(r) => r as u64 + 1,
            Structure::Tree => 1 << 20,
        };
        mix(s ^ (self.k.map_or(0, f32::to_bits) as u64) << 24)
    }
}

/// The orthographic view of a wavefront: `side x side` parallel rays over the projection of
/// a box, each estimated `per_pixel` times.
#[derive(Clone)]
pub struct View {
    /// Every estimate's ray: each pixel's ray `per_pixel` times in a row.
    pub rays: Vec<Ray>,
    /// Every estimate's `t_max`.
    pub t_max: Vec<f32>,
    pub side: usize,
    pub per_pixel: usize,
}

impl View {
    /// The view of `bounds` along [`VIEW_DIR`], the rays starting a box diagonal before its
    /// centre and ending a diagonal past it.
    pub fn of(bounds: Aabb, side: usize, per_pixel: usize) -> Result<View, StudyError> {
        let d = Vec3::from(VIEW_DIR).normalize();
        let (u, v) = basis(d);
        let (lo, hi) = (bounds.min(), bounds.max());
        let centre = 0.5 * (lo + hi);
        let diag = (hi - lo).length();
        // The square of the corners' projections.
        let (mut a0, mut a1, mut b0, mut b1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        for c in 0..8 {
            let p = Vec3::new(
                if c & 1 == 0 { lo.x } else { hi.x },
                if c & 2 == 0 { lo.y } else { hi.y },
                if c & 4 == 0 { lo.z } else { hi.z },
            ) - centre;
            (a0, a1) = (a0.min(p.dot(u)), a1.max(p.dot(u)));
            (b0, b1) = (b0.min(p.dot(v)), b1.max(p.dot(v)));
        }
        let half = 0.5 * (a1 - a0).max(b1 - b0);
        let (ac, bc) = (0.5 * (a0 + a1), 0.5 * (b0 + b1));
        let mut pixels = Vec::with_capacity(side * side);
        for j in 0..side {
            for i in 0..side {
                let x = ac + half * (2.0 * (i as f32 + 0.5) / side as f32 - 1.0);
                let y = bc + half * (2.0 * (j as f32 + 0.5) / side as f32 - 1.0);
                pixels.push(Ray::new(centre + x * u + y * v - diag * d, d)?);
            }
        }
        let rays: Vec<Ray> = pixels
            .iter()
            .flat_map(|r| std::iter::repeat_n(*r, per_pixel))
            .collect();
        let t_max = vec![2.0 * diag; rays.len()];
        Ok(View {
            rays,
            t_max,
            side,
            per_pixel,
        })
    }
}

/// Two unit vectors perpendicular to `d` and to each other.
fn basis(d: Vec3) -> (Vec3, Vec3) {
    let helper = if d.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
    let u = d.cross(helper).normalize();
    (u, d.cross(u))
}

/// A grid of the sweep with its rays.
pub struct Subject {
    /// Short name: the CSV's `grid` column and the chart's file stem.
    pub name: String,
    /// In words.
    pub title: String,
    pub grid: Grid,
    /// The single ray and its length.
    pub ray: Ray,
    pub t_max: f32,
    /// The exact optical depth and transmittance along it.
    pub tau: f64,
    pub exact: f64,
    /// The wavefront.
    pub view: View,
    /// The single ray in words.
    pub ray_label: String,
}

impl Subject {
    /// `grid` with the single ray `ray` over `[0, t_max]` (or, when `None`, the ray along
    /// [`RAY_DIR`] through the centre of the grid's bounds) and the wavefront of its bounds.
    pub fn new(
        name: String,
        title: String,
        grid: Grid,
        ray: Option<(Ray, f32)>,
        side: usize,
        per_pixel: usize,
    ) -> Result<Subject, StudyError> {
        let bounds = grid
            .bounds()
            .ok_or(StudyError::Reference(ReferenceError::InvalidMedium))?;
        let (ray, t_max) = match ray {
            Some(r) => r,
            None => {
                let (lo, hi) = (bounds.min(), bounds.max());
                let diag = (hi - lo).length();
                let d = Vec3::from(RAY_DIR).normalize();
                (Ray::new(0.5 * (lo + hi) - diag * d, d)?, 2.0 * diag)
            }
        };
        let tau = grid.exact_tau(&ray, t_max)?;
        let o = ray.origin();
        let d = ray.dir();
        Ok(Subject {
            name,
            title,
            view: View::of(bounds, side, per_pixel)?,
            ray_label: format!(
                "origin ({:.4}, {:.4}, {:.4}), direction ({:.4}, {:.4}, {:.4}), t_max {t_max}",
                o.x, o.y, o.z, d.x, d.y, d.z
            ),
            grid,
            ray,
            t_max,
            tau,
            exact: (-tau).exp(),
        })
    }
}

/// Where a row's estimates go.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Every estimate along the subject's single ray.
    Single,
    /// The wavefront: `per_pixel` estimates along each pixel's ray.
    Wavefront,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Single => "single",
            Mode::Wavefront => "wavefront",
        }
    }
}

/// What a row's estimates add up to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured {
    pub estimates: u64,
    /// Estimates that gave no sample (not clean, or not finite).
    pub failed: u64,
    /// Lookups above the bound the estimator relies on.
    pub violations: u64,
    /// The mean (single ray) or the mean of the pixel means (wavefront).
    pub mean: f64,
    /// The standard error of the mean (single ray only; NaN on the wavefront).
    pub std_error: f64,
    /// The sample variance (single ray) or the mean over pixels of each pixel's.
    pub variance: f64,
    /// The same with each variance raised to its [`variance_floor`]: what the efficiencies
    /// use.
    pub resolved: f64,
    /// Kish's effective sample size of a single ray's estimates.
    pub effective: f64,
    pub lookups: f64,
    pub collisions: f64,
}

impl Measured {
    /// The same figures, bit for bit (NaNs included).
    fn same(&self, o: &Measured) -> bool {
        let bits = |m: &Measured| {
            [
                m.mean,
                m.std_error,
                m.variance,
                m.resolved,
                m.effective,
                m.lookups,
                m.collisions,
            ]
            .map(f64::to_bits)
        };
        (self.estimates, self.failed, self.violations) == (o.estimates, o.failed, o.violations)
            && bits(self) == bits(o)
    }

    fn of_stats(s: &Stats) -> Measured {
        let (m, v) = (s.mean, s.variance);
        let ess = s.clean as f64 * m * m / (v + m * m);
        Measured {
            estimates: s.walks,
            failed: s.failed,
            violations: s.violations,
            mean: m,
            std_error: s.std_error,
            variance: v,
            resolved: v.max(variance_floor(m)),
            effective: if ess.is_finite() { ess } else { 0.0 },
            lookups: s.mean_lookups,
            collisions: s.mean_collisions,
        }
    }

    /// The wavefront's figures from its estimates, `per_pixel` a pixel in a row.
    fn of_wavefront(estimates: &[nulltrack::Estimate], per_pixel: usize) -> Measured {
        let (mut failed, mut violations, mut lookups, mut collisions) = (0u64, 0u64, 0.0, 0.0);
        let (mut var_sum, mut resolved_sum, mut mean_sum, mut pixels) = (0.0f64, 0.0, 0.0, 0u64);
        for px in estimates.chunks(per_pixel) {
            let (mut n, mut mean, mut m2) = (0.0f64, 0.0f64, 0.0f64);
            for e in px {
                lookups += e.lookups as f64;
                collisions += e.collisions as f64;
                violations += e.majorant_violations as u64;
                if !(e.is_clean() && e.value.is_finite()) {
                    failed += 1;
                    continue;
                }
                // Welford.
                n += 1.0;
                let d = e.value as f64 - mean;
                mean += d / n;
                m2 += d * (e.value as f64 - mean);
            }
            if n >= 2.0 {
                var_sum += m2 / (n - 1.0);
                resolved_sum += (m2 / (n - 1.0)).max(variance_floor(mean));
                mean_sum += mean;
                pixels += 1;
            }
        }
        let count = estimates.len().max(1) as f64;
        Measured {
            estimates: estimates.len() as u64,
            failed,
            violations,
            mean: mean_sum / pixels.max(1) as f64,
            std_error: f64::NAN,
            variance: var_sum / pixels.max(1) as f64,
            resolved: resolved_sum / pixels.max(1) as f64,
            effective: f64::NAN,
            lookups: lookups / count,
            collisions: collisions / count,
        }
    }
}

/// One measured configuration.
#[derive(Clone, Debug)]
pub struct SweepRow {
    pub subject: String,
    pub mode: Mode,
    pub estimator: &'static str,
    pub config: Config,
    /// [`Config::label`].
    pub label: String,
    pub m: Measured,
    /// CPU time per estimate, seconds, of the process's threads (see [`cpu_seconds`]; the
    /// wall time where that is not available), the mean over `runs` identical runs.
    pub seconds: f64,
    /// Wall time per estimate, seconds.
    pub wall: f64,
    pub runs: u32,
}

impl SweepRow {
    /// `1 / (variance x seconds per estimate)`, the variance raised to its floor
    /// ([`variance_floor`]).
    pub fn efficiency_time(&self) -> f64 {
        1.0 / (self.m.resolved * self.seconds)
    }

    /// `1 / (variance x lookups per estimate)`, the variance raised to its floor.
    pub fn efficiency_lookups(&self) -> f64 {
        1.0 / (self.m.resolved * self.m.lookups)
    }

    /// Whether the row is usable: no failed walk, no violated bound, a positive variance
    /// after the floor (a mean of 0 has none).
    pub fn ok(&self) -> bool {
        self.m.failed == 0 && self.m.violations == 0 && self.m.resolved > 0.0
    }
}

/// How big a sweep is.
#[derive(Clone, Copy, Debug)]
pub struct Size {
    /// The single ray's estimates (as in the study).
    pub budget: Budget,
    /// The wavefront's side in pixels and estimates per pixel.
    pub side: usize,
    pub per_pixel: usize,
}

impl Size {
    pub fn new(quick: bool) -> Size {
        Size {
            budget: Budget {
                min_samples: if quick { 512 } else { 2048 },
                max_samples: if quick { 1 << 14 } else { 1 << 16 },
                lookups: if quick {
                    (1 << 17) as f64
                } else {
                    (1 << 20) as f64
                },
                events: if quick { 40.0 } else { 100.0 },
                events_cost: 8.0,
                min_seconds: if quick { 0.004 } else { 0.02 },
            },
            side: if quick { 16 } else { 32 },
            per_pixel: if quick { 8 } else { 16 },
        }
    }
}

/// How the sweep's rows are measured.
pub struct Sweeper<'a> {
    pub pool: &'a rayon::ThreadPool,
    pub engine: Engine,
    pub size: Size,
    pub seed: u64,
}

impl Sweeper<'_> {
    /// The number of rows [`run`](Self::run) measures.
    pub fn count(subjects: &[Subject], specs: &[&Spec]) -> usize {
        subjects
            .iter()
            .map(|s| (1 + s.grid.structures().len() * SWEEP_KS.len()) * specs.len() * 2)
            .sum()
    }

    /// Every configuration of every subject, for every estimator, on the single ray and the
    /// wavefront: the `Default` first, then each hand-picked structure (built once) at
    /// every k.
    pub fn run(
        &self,
        subjects: &[Subject],
        specs: &[&Spec],
        bar: &ProgressBar,
    ) -> Result<Vec<SweepRow>, StudyError> {
        let mut rows = Vec::new();
        for s in subjects {
            let mut plan = vec![(Structure::AsRead, vec![None])];
            plan.extend(
                s.grid
                    .structures()
                    .into_iter()
                    .map(|st| (st, SWEEP_KS.iter().map(|&k| Some(k)).collect())),
            );
            for (structure, ks) in plan {
                bar.set_message(format!("{}: building {}", s.name, s.grid.label(structure)));
                let built = s.grid.build(structure)?;
                for k in ks {
                    let config = Config { structure, k };
                    for spec in specs {
                        for mode in [Mode::Single, Mode::Wavefront] {
                            bar.set_message(format!(
                                "{} / {} / {} / {}",
                                s.name,
                                spec.name,
                                config.label(&s.grid),
                                mode.name()
                            ));
                            rows.push(self.row(s, &built, spec, config, mode)?);
                            bar.inc(1);
                        }
                    }
                }
            }
        }
        Ok(rows)
    }

    /// One row: `spec` on `built` (the subject's grid with `config`'s structure), loosened
    /// by `config.k`, in `mode`.
    pub fn row(
        &self,
        s: &Subject,
        built: &Grid,
        spec: &Spec,
        config: Config,
        mode: Mode,
    ) -> Result<SweepRow, StudyError> {
        let seed =
            mix(mix(mix(self.seed ^ name_hash(&s.name)) ^ name_hash(spec.name)) ^ config.code())
                ^ (mode as u64);
        let e = &spec.estimator;
        let (m, [seconds, wall], runs) = on_medium!(built, config.k, |medium| match mode {
            Mode::Single => self.single(e, medium, s, seed)?,
            Mode::Wavefront => self.wavefront(e, medium, s, seed)?,
        });
        Ok(SweepRow {
            subject: s.name.clone(),
            mode,
            estimator: spec.name,
            config,
            label: config.label(&s.grid),
            m,
            seconds,
            wall,
            runs,
        })
    }

    /// Runs `f` until its total CPU time reaches the budget's `min_seconds` (at most
    /// [`MAX_RUNS`] times), checking that every repeat gives the same figures; the figures,
    /// the mean CPU and wall times of a run, and the runs.
    fn timed(
        &self,
        what: &str,
        mut f: impl FnMut() -> Result<Measured, StudyError> + Send,
    ) -> Result<(Measured, [f64; 2], u32), StudyError> {
        let mut once = || -> Result<(Measured, [f64; 2]), StudyError> {
            let (cpu, wall) = (cpu_seconds(), Instant::now());
            let m = self.pool.install(&mut f)?;
            let wall = wall.elapsed().as_secs_f64();
            let cpu = cpu.map_or(wall, |c| cpu_seconds().map_or(wall, |d| d - c));
            Ok((m, [cpu, wall]))
        };
        let (first, mut total) = once()?;
        let mut runs = 1u32;
        while total[0] < self.size.budget.min_seconds && runs < MAX_RUNS {
            let (again, t) = once()?;
            if !again.same(&first) {
                return Err(StudyError::Nondeterministic(what.to_string()));
            }
            total = [total[0] + t[0], total[1] + t[1]];
            runs += 1;
        }
        Ok((first, total.map(|t| t / runs as f64), runs))
    }

    fn single<M: Medium + ?Sized>(
        &self,
        e: &AnyEstimator,
        m: &M,
        s: &Subject,
        seed: u64,
    ) -> Result<(Measured, [f64; 2], u32), StudyError> {
        let budget = self.size.budget;
        let pilot = self.pool.install(|| {
            study::measure(
                self.engine,
                e,
                m,
                &s.ray,
                s.t_max,
                PILOT,
                mix(seed ^ 0x9170),
            )
        })?;
        let n = budget.samples(&pilot, s.exact);
        let (m, t, runs) = self.timed(&format!("{} / {e} / single", s.name), || {
            Ok(Measured::of_stats(&study::measure(
                self.engine,
                e,
                m,
                &s.ray,
                s.t_max,
                n,
                seed,
            )?))
        })?;
        Ok((m, t.map(|t| t / m.estimates as f64), runs))
    }

    fn wavefront<M: Medium + ?Sized>(
        &self,
        e: &AnyEstimator,
        m: &M,
        s: &Subject,
        seed: u64,
    ) -> Result<(Measured, [f64; 2], u32), StudyError> {
        let v = &s.view;
        let (m, t, runs) = self.timed(&format!("{} / {e} / wavefront", s.name), || {
            let estimates = batch::estimate_batch_with(self.engine, e, m, &v.rays, &v.t_max, seed)?;
            Ok(Measured::of_wavefront(&estimates, v.per_pixel))
        })?;
        Ok((m, t.map(|t| t / m.estimates as f64), runs))
    }
}

/// CPU time of the process's threads so far, in seconds, from Linux's
/// `/proc/self/task/*/schedstat` (`None` elsewhere): on a machine shared with other jobs the
/// time the work took, not the time it waited for a core. The sweep's rows run on one rayon
/// thread while the main thread sleeps, so this is one core's time.
pub fn cpu_seconds() -> Option<f64> {
    let tasks = std::fs::read_dir("/proc/self/task").ok()?;
    let mut ns = 0u64;
    for t in tasks {
        let s = std::fs::read_to_string(t.ok()?.path().join("schedstat")).ok()?;
        ns += s.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(ns as f64 * 1e-9)
}

// ---------------------------------------------------------------------------------------
// Summaries
// ---------------------------------------------------------------------------------------

/// The `Default` against the best hand-picked configuration for one subject, estimator
/// and mode, by one efficiency.
#[derive(Clone, Debug)]
pub struct Verdict {
    /// The `Default`'s efficiency divided by the best hand-picked one's.
    pub fraction: f64,
    /// The best hand-picked configuration's label.
    pub winner: String,
}

/// The efficiency `eff` of the `Default` of `estimator` on `subject` in `mode`, against the
/// best usable hand-picked row; `None` when either is missing.
pub fn verdict(
    rows: &[SweepRow],
    subject: &str,
    estimator: &str,
    mode: Mode,
    eff: impl Fn(&SweepRow) -> f64,
) -> Option<Verdict> {
    let group = || {
        rows.iter()
            .filter(move |r| r.subject == subject && r.estimator == estimator && r.mode == mode)
    };
    let default = group().find(|r| r.config.is_default() && r.ok())?;
    let best = group()
        .filter(|r| !r.config.is_default() && r.ok() && eff(r).is_finite())
        .max_by(|a, b| eff(a).total_cmp(&eff(b)))?;
    Some(Verdict {
        fraction: eff(default) / eff(best),
        winner: best.label.clone(),
    })
}

/// The best usable row of `subject` in `mode` by `eff` (any estimator, any configuration,
/// the `Default`s included).
pub fn overall_best<'a>(
    rows: &'a [SweepRow],
    subject: &str,
    mode: Mode,
    eff: impl Fn(&SweepRow) -> f64,
) -> Option<&'a SweepRow> {
    rows.iter()
        .filter(|r| r.subject == subject && r.mode == mode && r.ok() && eff(r).is_finite())
        .max_by(|a, b| eff(a).total_cmp(&eff(b)))
}

/// `0.93`, `0.031`, `12.4`.
pub fn fmt_fraction(x: f64) -> String {
    if !x.is_finite() {
        "-".to_string()
    } else if x >= 10.0 {
        format!("{x:.1}")
    } else if x >= 0.1 {
        format!("{x:.2}")
    } else {
        format!("{x:.2e}")
    }
}

/// The Markdown table of the `Default`s against the sweep: one line per subject and
/// estimator; per mode, the fraction per second and per lookup with the winners. A
/// fraction below `target` is in bold.
pub fn verdict_table(
    rows: &[SweepRow],
    subjects: &[Subject],
    specs: &[&Spec],
    target: f64,
) -> String {
    let mut t = String::from(
        "| grid | estimator | single ray, per second | best by hand | per lookup | best by hand | wavefront, per second | best by hand | per lookup | best by hand |\n\
         |---|---|---:|---|---:|---|---:|---|---:|---|\n",
    );
    for s in subjects {
        for spec in specs {
            let _ = write!(t, "| {} | {} |", s.name, spec.name);
            for mode in [Mode::Single, Mode::Wavefront] {
                for eff in [SweepRow::efficiency_time, SweepRow::efficiency_lookups] {
                    match verdict(rows, &s.name, spec.name, mode, eff) {
                        Some(v) => {
                            let f = fmt_fraction(v.fraction);
                            let f = if v.fraction < target {
                                format!("**{f}**")
                            } else {
                                f
                            };
                            let _ = write!(t, " {f} | {} |", v.winner);
                        }
                        None => t.push_str(" - | - |"),
                    }
                }
            }
            t.push('\n');
        }
    }
    t
}

/// How many `(subject, estimator, mode, efficiency)` verdicts meet `target`, of how many.
pub fn verdict_count(
    rows: &[SweepRow],
    subjects: &[Subject],
    specs: &[&Spec],
    target: f64,
) -> (usize, usize) {
    let (mut met, mut all) = (0, 0);
    for s in subjects {
        for spec in specs {
            for mode in [Mode::Single, Mode::Wavefront] {
                for eff in [SweepRow::efficiency_time, SweepRow::efficiency_lookups] {
                    if let Some(v) = verdict(rows, &s.name, spec.name, mode, eff) {
                        all += 1;
                        met += usize::from(v.fraction >= target);
                    }
                }
            }
        }
    }
    (met, all)
}

/// The winners of each subject and mode over every estimator and configuration.
pub fn winners_table(rows: &[SweepRow], subjects: &[Subject]) -> String {
    let mut t = String::from(
        "| grid | rays | best per second | efficiency | best per lookup | efficiency |\n|---|---|---|---:|---|---:|\n",
    );
    for s in subjects {
        for mode in [Mode::Single, Mode::Wavefront] {
            let cell = |eff: fn(&SweepRow) -> f64| match overall_best(rows, &s.name, mode, eff) {
                Some(r) => format!("{} ({}) | {:.3e}", r.estimator, r.label, eff(r)),
                None => "- | -".to_string(),
            };
            let _ = writeln!(
                t,
                "| {} | {} | {} | {} |",
                s.name,
                mode.name(),
                cell(SweepRow::efficiency_time),
                cell(SweepRow::efficiency_lookups)
            );
        }
    }
    t
}

/// The `Default`s' own figures: one line per subject, estimator and mode.
pub fn defaults_table(rows: &[SweepRow]) -> String {
    let mut t = String::from(
        "| grid | rays | estimator | structure | estimates | variance | lookups | CPU ns per estimate | 1/(var x s) | 1/(var x lookups) |\n\
         |---|---|---|---|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows.iter().filter(|r| r.config.is_default()) {
        let _ = writeln!(
            t,
            "| {} | {} | {} | {} | {} | {:.3e} | {:.1} | {:.0} | {:.3e} | {:.3e} |",
            r.subject,
            r.mode.name(),
            r.estimator,
            r.label,
            r.m.estimates,
            r.m.variance,
            r.m.lookups,
            r.seconds * 1e9,
            r.efficiency_time(),
            r.efficiency_lookups()
        );
    }
    t
}

/// Every row as CSV.
pub fn csv(rows: &[SweepRow]) -> String {
    let mut t = String::from(
        "grid,rays,estimator,configuration,default,structure,k,estimates,failed,violations,mean,std_error,variance,lookups,collisions,cpu_seconds_per_estimate,wall_seconds_per_estimate,runs,efficiency_time,efficiency_lookups,resolved_variance\n",
    );
    for r in rows {
        let structure = match r.config.structure {
            Structure::AsRead => "as-read".to_string(),
            Structure::Resolution(n) => n.to_string(),
            Structure::Tree => "tree".to_string(),
        };
        let _ = writeln!(
            t,
            "{},{},{},\"{}\",{},{},{},{},{},{},{:.9e},{:.3e},{:.6e},{:.4},{:.4},{:.4e},{:.4e},{},{:.6e},{:.6e},{:.6e}",
            r.subject,
            r.mode.name(),
            r.estimator,
            r.label,
            r.config.is_default(),
            structure,
            r.config.k.map_or(String::new(), |k| k.to_string()),
            r.m.estimates,
            r.m.failed,
            r.m.violations,
            r.m.mean,
            r.m.std_error,
            r.m.variance,
            r.m.lookups,
            r.m.collisions,
            r.seconds,
            r.wall,
            r.runs,
            r.efficiency_time(),
            r.efficiency_lookups(),
            r.m.resolved
        );
    }
    t
}

/// Problems with the rows: walks that gave no sample, violated bounds, and single-ray means
/// beyond their Sidak-corrected z threshold (level `alpha` over the rows with at least
/// [`MIN_EVENTS`] effective or expected samples) of the exact answer; and the threshold.
pub fn check(rows: &[SweepRow], subjects: &[Subject], alpha: f64) -> (Vec<String>, f64) {
    let exact = |name: &str| {
        subjects
            .iter()
            .find(|s| s.name == name)
            .map(|s| (s.exact, s.tau))
    };
    let testable = |r: &SweepRow| {
        r.mode == Mode::Single
            && exact(&r.subject).is_some_and(|(t, _)| {
                r.m.effective >= MIN_EVENTS || (r.m.estimates - r.m.failed) as f64 * t >= MIN_EVENTS
            })
    };
    let z = study::sidak_z(alpha, rows.iter().filter(|r| testable(r)).count());
    let mut problems = Vec::new();
    for r in rows {
        let id = format!(
            "{} / {} / {} / {}",
            r.subject,
            r.estimator,
            r.label,
            r.mode.name()
        );
        if r.m.failed > 0 {
            problems.push(format!(
                "{id}: {} of {} walks gave no sample",
                r.m.failed, r.m.estimates
            ));
        }
        if r.m.violations > 0 {
            problems.push(format!("{id}: {} lookups above the bound", r.m.violations));
        }
        if !(r.m.variance.is_finite() && r.m.lookups.is_finite()) {
            problems.push(format!("{id}: variance {} not finite", r.m.variance));
        }
        if testable(r)
            && let Some((t, tau)) = exact(&r.subject)
        {
            let floor = study::F32_FLOOR * (1.0 + tau) * t;
            if !((r.m.mean - t).abs() <= z * r.m.std_error + floor) {
                problems.push(format!(
                    "{id}: mean {:.6e} vs exact {t:.6e}, z = {:.2} beyond {z:.2}",
                    r.m.mean,
                    (r.m.mean - t) / r.m.std_error
                ));
            }
        }
    }
    (problems, z)
}
