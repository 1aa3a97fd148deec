//! The figures of the method: for each estimator, `walks` independent walks through the 1D
//! scene, each giving a whole transmittance curve, and their running averages, beside the
//! exact curve.

use nulltrack::{Loosened, TransmittanceEstimator, reference};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use rayon::prelude::*;

use crate::estimators::{Spec, stream_seed};
use crate::layout::{Table, Value};
use crate::scene::{self, MediumKind};

/// Keeps the figures' random streams apart from the images'.
pub const CURVE_SALT: u64 = 1;

/// What one set of figures is computed from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// The medium along the segment.
    pub medium: MediumKind,
    /// The looseness: every majorant (and residual majorant) is multiplied by `k`.
    pub k: f32,
    /// The number of walks per estimator.
    pub walks: usize,
    /// The number of distance samples along the segment (at least 2).
    pub resolution: usize,
    /// The segment's length.
    pub t_max: f32,
    /// The run's seed.
    pub seed: u64,
}

/// One estimator's walks.
#[derive(Clone, Debug)]
pub struct EstimatorCurves {
    /// The estimator.
    pub spec: &'static Spec,
    /// `walks x resolution`: row `i` is walk `i`'s curve.
    pub walks: Vec<f32>,
    /// `walks x resolution`: row `i` is the mean of walks `0..=i`.
    pub averages: Vec<f32>,
    /// Density lookups per walk, on average.
    pub mean_lookups: f64,
    /// Lookups that found the density above the bound the estimator relies on, in total.
    pub violations: u64,
    /// Walks that did not end normally (budget, overflow, invalid density or medium).
    pub failed: u64,
}

/// The figures of one configuration.
#[derive(Clone, Debug)]
pub struct Figure {
    /// What they were computed from.
    pub config: Config,
    /// The distance samples `t_j = t_max j / (resolution - 1)`.
    pub distances: Vec<f32>,
    /// The exact transmittance at each distance.
    pub exact: Vec<f64>,
    /// One entry per estimator, in the order asked for.
    pub estimators: Vec<EstimatorCurves>,
}

/// `resolution` distances evenly spaced over `[0, t_max]`, both ends included exactly.
pub fn distances(resolution: usize, t_max: f32) -> Vec<f32> {
    let last = (resolution.max(2) - 1) as f32;
    (0..resolution)
        .map(|j| {
            if j + 1 == resolution {
                t_max
            } else {
                t_max * (j as f32 / last)
            }
        })
        .collect()
}

/// The exact transmittance at each distance, from the medium's closed-form optical depth
/// (quadrature where it has none).
pub fn exact_curve(kind: MediumKind, distances: &[f32]) -> Result<Vec<f64>, String> {
    let medium = kind
        .build()
        .map_err(|e| format!("medium {}: {e}", kind.name()))?;
    let ray = scene::ray().map_err(|e| e.to_string())?;
    distances
        .iter()
        .map(|&t| {
            reference::transmittance(&medium, &ray, t, 1e-12)
                .map_err(|e| format!("exact transmittance at distance {t}: {e}"))
        })
        .collect()
}

/// The mean of the first `i + 1` rows, for every row `i`, accumulated in `f64`.
pub fn running_average(rows: &[f32], width: usize) -> Vec<f32> {
    let mut sum = vec![0.0f64; width];
    let mut out = Vec::with_capacity(rows.len());
    for (i, row) in rows.chunks_exact(width).enumerate() {
        for (s, &x) in sum.iter_mut().zip(row) {
            *s += x as f64;
        }
        out.extend(sum.iter().map(|s| (s / (i + 1) as f64) as f32));
    }
    out
}

/// Run every estimator of `specs` for `config.walks` walks. `progress` is told how many
/// walks have just finished. Each walk has its own generator, seeded from the run's seed,
/// the estimator's name and the walk's index, so the result does not depend on the threads.
pub fn compute(
    config: &Config,
    specs: &[&'static Spec],
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Figure, String> {
    if config.resolution < 2 {
        return Err("the resolution must be at least 2 distance samples".into());
    }
    if config.walks == 0 {
        return Err("at least one walk is needed".into());
    }
    let kind = config.medium;
    let medium = Loosened::new(
        kind.build()
            .map_err(|e| format!("medium {}: {e}", kind.name()))?,
        config.k,
    )
    .map_err(|e| format!("k: {e}"))?;
    let ray = scene::ray().map_err(|e| e.to_string())?;
    let distances = distances(config.resolution, config.t_max);
    let exact = exact_curve(kind, &distances)?;
    let width = distances.len();

    let mut estimators = Vec::with_capacity(specs.len());
    for &spec in specs {
        let walker = spec.estimator;
        let mut walks = vec![0.0f32; config.walks * width];
        let (lookups, violations, failed) = walks
            .par_chunks_mut(width)
            .enumerate()
            .map(|(i, row)| {
                let seed = stream_seed(config.seed, spec.name, CURVE_SALT, i as u64);
                let mut rng = Pcg64::seed_from_u64(seed);
                let e =
                    walker.estimate_curve(&medium, &ray, config.t_max, &distances, row, &mut rng);
                progress(1);
                (
                    e.lookups as u64,
                    e.majorant_violations as u64,
                    !e.is_clean() as u64,
                )
            })
            .reduce(|| (0, 0, 0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2));
        let averages = running_average(&walks, width);
        estimators.push(EstimatorCurves {
            spec,
            walks,
            averages,
            mean_lookups: lookups as f64 / config.walks as f64,
            violations,
            failed,
        });
    }
    Ok(Figure {
        config: *config,
        distances,
        exact,
        estimators,
    })
}

/// The `k` as it appears in file names: `k1`, `k16`, `k0.5`.
pub fn k_label(k: f32) -> String {
    format!("k{k}")
}

/// What the rows of a curve file hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rows {
    /// Row `i` is walk `i`.
    Walks,
    /// Row `i` is the mean of walks `0..=i`.
    Averages,
}

impl Figure {
    /// The EXR table of the walks or of their running averages: one column per distance,
    /// one row per walk (or average), a channel per estimator plus `exact` and `distance`.
    pub fn table(&self, rows: Rows) -> Table {
        let c = &self.config;
        let (width, height) = (self.distances.len(), c.walks);
        let mut t = Table::new("curves", width, height);
        let repeat = |row: &[f32]| -> Vec<f32> {
            row.iter().copied().cycle().take(width * height).collect()
        };
        let exact: Vec<f32> = self.exact.iter().map(|&x| x as f32).collect();
        t.channels.insert("exact".into(), repeat(&exact));
        t.channels
            .insert("distance".into(), repeat(&self.distances));
        for e in &self.estimators {
            let data = match rows {
                Rows::Walks => e.walks.clone(),
                Rows::Averages => e.averages.clone(),
            };
            t.channels.insert(e.spec.name.into(), data);
            t.set(
                &format!("{}.lookups", e.spec.name),
                Value::F64(e.mean_lookups),
            );
            t.set(
                &format!("{}.violations", e.spec.name),
                Value::I32(e.violations.min(i32::MAX as u64) as i32),
            );
            t.set(
                &format!("{}.failed", e.spec.name),
                Value::I32(e.failed.min(i32::MAX as u64) as i32),
            );
        }
        let layout = match rows {
            Rows::Walks => {
                "column j: distance t_j = t_max * j / (width - 1); row i: walk i, one independent walk per row"
            }
            Rows::Averages => {
                "column j: distance t_j = t_max * j / (width - 1); row i: the mean of walks 0..i, that is of i + 1 walks"
            }
        };
        t.set("layout", Value::Text(layout.into()));
        t.set(
            "rows",
            Value::Text(match rows {
                Rows::Walks => "walks".into(),
                Rows::Averages => "running averages".into(),
            }),
        );
        t.set("medium", Value::Text(c.medium.name().into()));
        t.set(
            "medium_description",
            Value::Text(c.medium.description().into()),
        );
        t.set(
            "ray",
            Value::Text("origin (0, 0, 0), direction (1, 0, 0): distance t is x".into()),
        );
        t.set("t_max", Value::F32(c.t_max));
        t.set("k", Value::F32(c.k));
        t.set(
            "k_meaning",
            Value::Text(
                "nulltrack::Loosened: every majorant and residual majorant multiplied by k; \
                 controls kept"
                    .into(),
            ),
        );
        t.set("seed", Value::Text(c.seed.to_string()));
        t.set(
            "seeding",
            Value::Text(
                "walk i of estimator e: Pcg64::seed_from_u64(stream_seed(seed, e, 1, i)), \
                 see examples/curves/estimators.rs"
                    .into(),
            ),
        );
        t.set("walks", Value::I32(c.walks.min(i32::MAX as usize) as i32));
        t.set(
            "estimators",
            Value::TextList(
                self.estimators
                    .iter()
                    .map(|e| e.spec.name.to_string())
                    .collect(),
            ),
        );
        t.set(
            "estimator_titles",
            Value::TextList(
                self.estimators
                    .iter()
                    .map(|e| e.spec.title.to_string())
                    .collect(),
            ),
        );
        t.set(
            "exact",
            Value::Text(
                "channel exact: exp(-optical depth) from the medium's closed form (f64, rounded to f32)"
                    .into(),
            ),
        );
        t
    }
}
