//! The chromatic rows (issue 16): one 3-channel walk (`ChromaticEstimator::estimate_channels`)
//! against three monochrome walks, one per channel, each with its own channel's bounds.
//!
//! For each medium x estimator: per channel (R, G, B) the mean against the exact answer and
//! the variance of both; for all three channels together the cost of both, lookups and
//! seconds per estimate (one thread, the best of [`WINDOWS`] interleaved windows); and per
//! channel the efficiency `1 / (variance x cost)` of both and its ratio, chromatic over
//! monochrome, `(var_m cost_m) / (var_c cost_c)`: above 1 where one 3-channel walk is the
//! better buy for that channel when all three channels are wanted.
//!
//! The media: the study's nine tinted by [`SIGMA`] (`TintedMedium`: one lookup and one
//! majorant walk for the three channels; each monochrome walk is that medium tinted by its
//! one channel's factor, `Channel::new(TintedMedium::new(m, [s])?, 0)`, the same densities
//! and bounds bit for bit, at a monochrome medium's cost), and a chromatic cloud whose
//! channels have different fields ([`chromatic_cloud`]: three grids, each channel bounded by
//! its own majorant cells, against those three grids). The estimators: every
//! [`AnyEstimator`] in its chromatic form, and spectral tracking (Kutz et al. 2017) with
//! the average and the maximum norm, against delta tracking. The chromatic walk samples at
//! the shared rate, the largest channel bound; ray marching and the power series use the
//! shared majorant as every channel's control, their monochrome forms each channel's own.
//!
//! The walks are scalar (the chromatic walks have no SIMD lanes yet) on the calling thread:
//! pin it (`taskset -c 1`) when comparing times. Everything but the times is deterministic
//! for the seed.

use nulltrack::medium::{Channel, ChromaticMedium, ChromaticVoxelGrid, TintedMedium};
use nulltrack::reference;
use nulltrack::{
    Aabb, AnyEstimator, ChromaticEstimate, ChromaticEstimator, Medium, Ray, SpectralNorm,
    SpectralTracking, TransmittanceEstimator,
};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use std::fmt::Write as _;
use std::time::Instant;

use crate::study::{self, Case, Field, StudyError, T_MAX};

/// The tint of the study's media, red, green, blue.
pub const SIGMA: [f32; 3] = [0.6, 1.0, 1.5];

/// The chromatic cloud's voxels per axis.
pub const CLOUD_RES: usize = 64;

/// Windows per row, chromatic and monochrome taken in turn; a row's time is its best
/// window's.
pub const WINDOWS: u64 = 4;

/// The channels' names.
pub const CHANNELS: [&str; 3] = ["R", "G", "B"];

/// A chromatic estimator of the rows and its monochrome counterpart.
#[derive(Clone, Copy, Debug)]
pub enum Walker {
    /// An estimator in its chromatic form, against itself.
    Any(AnyEstimator),
    /// Spectral tracking with a norm, against delta tracking.
    Spectral(SpectralNorm),
}

impl Walker {
    /// Every estimator: [`AnyEstimator::all`], spectral tracking (both norms) after delta
    /// tracking.
    pub fn all() -> Vec<Walker> {
        let mut out = Vec::new();
        for e in AnyEstimator::all() {
            out.push(Walker::Any(e));
            if matches!(e, AnyEstimator::Delta(_)) {
                out.push(Walker::Spectral(SpectralNorm::Average));
                out.push(Walker::Spectral(SpectralNorm::Maximum));
            }
        }
        out
    }

    /// The name in the tables.
    pub fn name(&self) -> &'static str {
        match self {
            Walker::Any(e) => e.name(),
            Walker::Spectral(SpectralNorm::Average) => "spectral",
            Walker::Spectral(SpectralNorm::Maximum) => "spectral-max",
        }
    }

    /// The monochrome estimator the chromatic walk replaces.
    pub fn mono(&self) -> AnyEstimator {
        match self {
            Walker::Any(e) => *e,
            Walker::Spectral(_) => AnyEstimator::Delta(Default::default()),
        }
    }

    fn channels<C: ChromaticMedium<3> + ?Sized>(
        &self,
        m: &C,
        ray: &Ray,
        t_max: f32,
        rng: &mut Pcg64,
    ) -> ChromaticEstimate<3> {
        match self {
            Walker::Any(e) => e.estimate_channels(m, ray, t_max, rng),
            Walker::Spectral(norm) => SpectralTracking::new()
                .with_norm(*norm)
                .estimate_channels(m, ray, t_max, rng),
        }
    }
}

/// Welford's running mean and second central moment, in `f64`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Acc {
    /// Samples.
    pub n: u64,
    /// Their mean.
    pub mean: f64,
    m2: f64,
    /// The sum of the squares, and the largest square.
    sum_sq: f64,
    max_sq: f64,
}

impl Acc {
    fn push(&mut self, x: f32) {
        let x = x as f64;
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
        self.sum_sq += x * x;
        self.max_sq = self.max_sq.max(x * x);
    }

    /// Whether the second moment is spread over at least [`study::MIN_EVENTS`] estimates'
    /// worth (the largest square at most `1 / MIN_EVENTS` of the sum): where a handful of
    /// estimates carry it, the sample variance is itself a rare-event estimate and the z
    /// of the mean is not normal (next-flight delta tracking at `T = 6e-6`: its standard
    /// error grew from 2.7e-7 at 2e5 estimates to 3.4e-7 at 2e6, a heavy tail's signature).
    pub fn spread(&self) -> bool {
        self.max_sq * study::MIN_EVENTS <= self.sum_sq
    }

    /// The sample variance.
    pub fn variance(&self) -> f64 {
        self.m2 / (self.n as f64 - 1.0)
    }

    /// The standard error of the mean.
    pub fn std_error(&self) -> f64 {
        (self.variance() / self.n as f64).sqrt()
    }

    /// Kish's effective sample size `n mean^2 / (s^2 + mean^2)`.
    pub fn effective(&self) -> f64 {
        let (m, v) = (self.mean, self.variance());
        let e = self.n as f64 * m * m / (v + m * m);
        if e.is_finite() { e } else { 0.0 }
    }
}

/// One way of estimating the three channels (one chromatic walk, or three monochrome
/// walks): per channel the moments, and the cost of all three channels.
#[derive(Clone, Copy, Debug, Default)]
pub struct Side {
    /// Per channel.
    pub acc: [Acc; 3],
    /// Lookups in all.
    pub lookups: u64,
    /// Estimates (of all three channels).
    pub n: u64,
    /// The best window's seconds per estimate.
    pub seconds: f64,
    /// Walks that did not end cleanly.
    pub failed: u64,
    /// Lookups above a bound the estimator relies on, over the channels.
    pub violations: u64,
}

impl Side {
    /// Lookups per estimate of the three channels.
    pub fn lookups_per(&self) -> f64 {
        self.lookups as f64 / self.n as f64
    }

    /// Times `n` estimates made by `one`.
    fn window(&mut self, n: u64, mut one: impl FnMut(&mut Side)) {
        let start = Instant::now();
        for _ in 0..n {
            one(self);
        }
        let per = start.elapsed().as_secs_f64() / n as f64;
        self.seconds = if self.n == 0 {
            per
        } else {
            self.seconds.min(per)
        };
        self.n += n;
    }
}

/// One row: a medium, an estimator, both sides.
#[derive(Clone, Debug)]
pub struct ChromaticRow {
    /// The medium's name.
    pub medium: String,
    /// The chromatic estimator's name.
    pub estimator: &'static str,
    /// The monochrome counterpart's name.
    pub mono: &'static str,
    /// Per channel, the exact transmittance.
    pub exact: [f64; 3],
    /// Per channel, the exact optical depth.
    pub tau: [f64; 3],
    /// The chromatic walk.
    pub c: Side,
    /// The three monochrome walks.
    pub m: Side,
}

/// Variances at or below this are `f32` rounding of an exact estimate: no ratio there.
const EXACT_VARIANCE: f64 = 1e-12;

impl ChromaticRow {
    /// Channel `i`'s efficiency by `cost` of side `s`, `1 / (variance x cost)`.
    fn efficiency(s: &Side, i: usize, cost: f64) -> f64 {
        1.0 / (s.acc[i].variance() * cost)
    }

    /// Channel `i`'s efficiency ratio, chromatic over monochrome, by lookups (`false`) or
    /// seconds (`true`); `None` where a variance is at rounding level or a cost is 0.
    pub fn ratio(&self, i: usize, by_time: bool) -> Option<f64> {
        let cost = |s: &Side| if by_time { s.seconds } else { s.lookups_per() };
        let (vc, vm) = (self.c.acc[i].variance(), self.m.acc[i].variance());
        if vc <= EXACT_VARIANCE || vm <= EXACT_VARIANCE || cost(&self.c) <= 0.0 {
            return None;
        }
        Some(
            Self::efficiency(&self.c, i, cost(&self.c))
                / Self::efficiency(&self.m, i, cost(&self.m)),
        )
    }

    /// Whether channel `i`'s mean of side `s` can be z-tested: 30 effective or expected
    /// samples, as the study asks, and a second moment not carried by a handful of
    /// estimates ([`Acc::spread`]).
    fn testable(&self, s: &Side, i: usize) -> bool {
        let a = &s.acc[i];
        a.variance() > EXACT_VARIANCE
            && a.spread()
            && (a.effective() >= study::MIN_EVENTS
                || a.n as f64 * self.exact[i] >= study::MIN_EVENTS)
    }
}

/// A chromatic medium of the rows and its three monochrome channels.
pub enum Media<'a> {
    /// A study medium tinted by [`SIGMA`].
    Tinted(&'a Case),
    /// The chromatic cloud and its three grids.
    Cloud(&'a ChromaticVoxelGrid<3>),
}

/// A medium of the rows, with its exact answers along `ray`.
pub struct Subject<'a> {
    /// Its name.
    pub name: String,
    /// In words.
    pub title: String,
    /// The media.
    pub media: Media<'a>,
    /// Per channel, the exact optical depth over `[0, T_MAX]`.
    pub tau: [f64; 3],
}

/// The chromatic cloud: the sweep's cloud field `d` (`examples/efficiency/cloud.rs`) as
/// three channels of different fields over the unit box, `R = 0.6 d(p + (0.03, 0.02, 0))`
/// (shifted), `G = d(p)`, `B = 0.6 d + 0.15 d^2` (far denser in the cores), each with its
/// own 16^3 majorant grid.
pub fn chromatic_cloud() -> Result<ChromaticVoxelGrid<3>, StudyError> {
    use crate::cloud::density;
    Ok(ChromaticVoxelGrid::from_fn(
        [CLOUD_RES; 3],
        Aabb::unit(),
        |p| {
            let d = density([p.x, p.y, p.z]);
            let r = density([p.x + 0.03, p.y + 0.02, p.z]);
            [0.6 * r, d, 0.6 * d + 0.15 * d * d]
        },
    )?)
}

/// The rows' media: `cases` tinted, then the cloud.
pub fn subjects<'a>(
    cases: &'a [Case],
    cloud: Option<&'a ChromaticVoxelGrid<3>>,
    ray: &Ray,
) -> Result<Vec<Subject<'a>>, StudyError> {
    let mut out: Vec<Subject> = cases
        .iter()
        .map(|c| Subject {
            name: format!("tinted {}", c.name),
            title: format!("{} x ({}, {}, {})", c.title, SIGMA[0], SIGMA[1], SIGMA[2]),
            media: Media::Tinted(c),
            tau: SIGMA.map(|s| s as f64 * c.tau),
        })
        .collect();
    if let Some(g) = cloud {
        let mut tau = [0.0; 3];
        for (c, t) in tau.iter_mut().enumerate() {
            *t = reference::voxel_optical_depth(g.channel(c), ray, T_MAX)?;
        }
        out.push(Subject {
            name: format!("chromatic cloud {CLOUD_RES}^3"),
            title: format!(
                "{CLOUD_RES}^3 cloud, R = 0.6 d(shifted), G = d, B = 0.6 d + 0.15 d^2, three 16^3 majorant grids"
            ),
            media: Media::Cloud(g),
            tau,
        });
    }
    Ok(out)
}

/// Both sides of `w` on one medium pair: `n` estimates each, in [`WINDOWS`] windows taken
/// in turn.
#[allow(clippy::too_many_arguments)]
fn compare<C: ChromaticMedium<3>, M: Medium>(
    w: Walker,
    chromatic: &C,
    mono: &[M; 3],
    ray: &Ray,
    n: u64,
    seeds: (u64, u64),
) -> (Side, Side) {
    let (mut c, mut m) = (Side::default(), Side::default());
    let (mut rc, mut rm) = (Pcg64::seed_from_u64(seeds.0), Pcg64::seed_from_u64(seeds.1));
    let mono_e = w.mono();
    let per = n.div_ceil(WINDOWS).max(2);
    for _ in 0..WINDOWS {
        c.window(per, |s| {
            let e = w.channels(chromatic, ray, T_MAX, &mut rc);
            for (a, v) in s.acc.iter_mut().zip(e.values) {
                a.push(v);
            }
            s.lookups += e.lookups as u64;
            s.failed += !e.is_clean() as u64;
            s.violations += e.majorant_violations.iter().map(|&v| v as u64).sum::<u64>();
        });
        m.window(per, |s| {
            for (a, medium) in s.acc.iter_mut().zip(mono) {
                let e = mono_e.estimate(medium, ray, T_MAX, &mut rm);
                a.push(e.value);
                s.lookups += e.lookups as u64;
                s.failed += !e.is_clean() as u64;
                s.violations += e.majorant_violations as u64;
            }
        });
    }
    (c, m)
}

/// Runs `$body` with `$m` bound to the monochrome medium `$field` holds, each medium type
/// compiled on its own.
macro_rules! on_field {
    ($field:expr, |$m:ident| $body:expr) => {
        match $field {
            Field::Ramp($m) => $body,
            Field::Sin2($m) => $body,
            Field::Grid($m) => $body,
        }
    };
}

/// Every row of `walkers` on `subjects`, `n` estimates a side; `progress` after each row.
pub fn run(
    subjects: &[Subject],
    walkers: &[Walker],
    ray: &Ray,
    n: u64,
    seed: u64,
    mut progress: impl FnMut(&str),
) -> Result<Vec<ChromaticRow>, StudyError> {
    let mut rows = Vec::new();
    for s in subjects {
        for &w in walkers {
            progress(&format!("{} / {}", s.name, w.name()));
            let base = study::row_seed(seed, &s.name, w.name(), 1.0);
            let seeds = (study::mix(base ^ 1), study::mix(base ^ 2));
            let (c, m) = match &s.media {
                Media::Tinted(case) => on_field!(&case.field, |inner| {
                    let tinted = TintedMedium::new(inner, SIGMA)?;
                    let mono = [
                        Channel::new(TintedMedium::new(inner, [SIGMA[0]])?, 0)?,
                        Channel::new(TintedMedium::new(inner, [SIGMA[1]])?, 0)?,
                        Channel::new(TintedMedium::new(inner, [SIGMA[2]])?, 0)?,
                    ];
                    compare(w, &tinted, &mono, ray, n, seeds)
                }),
                Media::Cloud(g) => {
                    let mono = [g.channel(0), g.channel(1), g.channel(2)];
                    compare(w, *g, &mono, ray, n, seeds)
                }
            };
            rows.push(ChromaticRow {
                medium: s.name.clone(),
                estimator: w.name(),
                mono: w.mono().name(),
                exact: s.tau.map(|t| (-t).exp()),
                tau: s.tau,
                c,
                m,
            });
        }
    }
    Ok(rows)
}

/// Every problem with the rows: a walk without a sample, a lookup above a bound, or a
/// channel's mean (either side) outside its Sidak-corrected threshold at family-wise level
/// `alpha` (over the channel means testable). Returns the problems, the threshold and the
/// number of channel means tested out of all.
pub fn check(rows: &[ChromaticRow], alpha: f64) -> (Vec<String>, f64, usize, usize) {
    let testable = rows
        .iter()
        .map(|r| {
            (0..3).filter(|&i| r.testable(&r.c, i)).count()
                + (0..3).filter(|&i| r.testable(&r.m, i)).count()
        })
        .sum();
    let z = study::sidak_z(alpha, testable);
    let mut problems = Vec::new();
    for r in rows {
        for (side, s) in [("chromatic", &r.c), ("monochrome", &r.m)] {
            let id = format!("{} / {} ({side})", r.medium, r.estimator);
            if s.failed > 0 {
                problems.push(format!("{id}: {} walks gave no sample", s.failed));
            }
            if s.violations > 0 {
                problems.push(format!("{id}: {} lookups above a bound", s.violations));
            }
            for (i, (a, name)) in s.acc.iter().zip(CHANNELS).enumerate() {
                if !(a.mean.is_finite() && a.variance().is_finite()) {
                    problems.push(format!("{id}, {name}: not finite"));
                    continue;
                }
                if !r.testable(s, i) {
                    continue;
                }
                let floor = study::F32_FLOOR * (1.0 + r.tau[i]) * r.exact[i];
                if (a.mean - r.exact[i]).abs() > z * a.std_error() + floor {
                    problems.push(format!(
                        "{id}, {name}: mean {:.6e} vs exact {:.6e}, z = {:.2} beyond {z:.2}",
                        a.mean,
                        r.exact[i],
                        (a.mean - r.exact[i]) / a.std_error()
                    ));
                }
            }
        }
    }
    (problems, z, testable, rows.len() * 6)
}

/// A ratio for the tables.
fn fmt(x: Option<f64>) -> String {
    match x {
        None => "-".to_string(),
        Some(x) if !x.is_finite() => "-".to_string(),
        Some(x) if !(0.01..1000.0).contains(&x) => format!("{x:.2e}"),
        Some(x) if x >= 100.0 => format!("{x:.0}"),
        Some(x) if x >= 10.0 => format!("{x:.1}"),
        Some(x) => format!("{x:.2}"),
    }
}

/// `a / b`, or `None` when `b` is 0.
fn over(a: f64, b: f64) -> Option<f64> {
    (b > 0.0).then(|| a / b)
}

/// The Markdown table of the rows: cost ratios, per-channel variance and efficiency ratios.
pub fn table(rows: &[ChromaticRow]) -> String {
    let mut out = String::from(
        "| medium | estimator (mono) | lookups c / m | time c / m | var c/m (R, G, B) | eff c/m per lookup (R, G, B) | eff c/m per second (R, G, B) |\n\
         |---|---|---:|---:|---|---|---|\n",
    );
    for r in rows {
        let per = |f: &dyn Fn(usize) -> String| (0..3).map(f).collect::<Vec<_>>().join(", ");
        let var = per(&|i| {
            let (vc, vm) = (r.c.acc[i].variance(), r.m.acc[i].variance());
            match (vc <= EXACT_VARIANCE, vm <= EXACT_VARIANCE) {
                (true, true) => "exact".to_string(),
                (true, false) => "c exact".to_string(),
                (false, true) => "m exact".to_string(),
                (false, false) => fmt(Some(vc / vm)),
            }
        });
        let mono = if r.mono == r.estimator {
            String::new()
        } else {
            format!(" ({})", r.mono)
        };
        let _ = writeln!(
            out,
            "| {} | {}{mono} | {:.1} / {:.1} | {} | {var} | {} | {} |",
            r.medium,
            r.estimator,
            r.c.lookups_per(),
            r.m.lookups_per(),
            fmt(over(r.c.seconds, r.m.seconds)),
            per(&|i| fmt(r.ratio(i, false))),
            per(&|i| fmt(r.ratio(i, true))),
        );
    }
    out
}

/// The rows as CSV, one line per row, every figure per channel.
pub fn csv(rows: &[ChromaticRow]) -> String {
    let mut head = vec![
        "medium".to_string(),
        "estimator".to_string(),
        "mono".to_string(),
        "estimates".to_string(),
    ];
    for ch in CHANNELS {
        for f in [
            "exact",
            "mean_c",
            "se_c",
            "var_c",
            "mean_m",
            "se_m",
            "var_m",
            "eff_lookup_ratio",
            "eff_second_ratio",
        ] {
            head.push(format!("{f}_{ch}"));
        }
    }
    head.extend(
        [
            "lookups_c",
            "lookups_m",
            "seconds_c",
            "seconds_m",
            "failed_c",
            "failed_m",
            "violations_c",
            "violations_m",
        ]
        .map(String::from),
    );
    let mut out = head.join(",") + "\n";
    let num = |x: Option<f64>| x.map_or(String::new(), |x| format!("{x:e}"));
    for r in rows {
        let mut v = vec![
            r.medium.clone(),
            r.estimator.to_string(),
            r.mono.to_string(),
            r.c.n.to_string(),
        ];
        for i in 0..3 {
            let (c, m) = (&r.c.acc[i], &r.m.acc[i]);
            v.extend([
                format!("{:e}", r.exact[i]),
                format!("{:e}", c.mean),
                format!("{:e}", c.std_error()),
                format!("{:e}", c.variance()),
                format!("{:e}", m.mean),
                format!("{:e}", m.std_error()),
                format!("{:e}", m.variance()),
                num(r.ratio(i, false)),
                num(r.ratio(i, true)),
            ]);
        }
        v.extend([
            format!("{:e}", r.c.lookups_per()),
            format!("{:e}", r.m.lookups_per()),
            format!("{:e}", r.c.seconds),
            format!("{:e}", r.m.seconds),
            r.c.failed.to_string(),
            r.m.failed.to_string(),
            r.c.violations.to_string(),
            r.m.violations.to_string(),
        ]);
        out += &(v.join(",") + "\n");
    }
    out
}
