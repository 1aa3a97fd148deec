//! A medium written as an outside user would write one: its own type, its own segment
//! iterator, several majorant segments along a ray with vacuum gaps between them. Every
//! estimator must be unbiased on it, and every estimator's transmittance curve must be
//! unbiased at every distance, its value at `t_max` bitwise the returned estimate.

mod common;

use common::{ALPHA, Family, Path};
use nulltrack::{AnyEstimator, MajorantSegment, Medium, Ray, TransmittanceEstimator, Vec3};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// Random rays of the unbiasedness test.
const RAYS: usize = 6;
/// Random rays of the curve test, and distances per curve.
const CURVE_RAYS: usize = 4;
const DISTANCES: usize = 7;
const Z_UNBIASED: usize = RAYS * AnyEstimator::COUNT * Path::ALL.len();
const Z_CURVES: usize = CURVE_RAYS * AnyEstimator::COUNT * DISTANCES * Path::CURVES.len();
/// Estimates per z-test.
const N: usize = 100_000;

/// One layer of the stack: the slab `x0 <= x < x1`, where the density is
/// `base + amplitude * (0.5 + 0.5 sin(5 x + 3 y + 2 z))`.
#[derive(Clone, Copy, Debug)]
struct Layer {
    x0: f32,
    x1: f32,
    base: f32,
    amplitude: f32,
    /// The majorant is `looseness * (base + amplitude)`.
    looseness: f32,
}

/// Layers of smoke perpendicular to x, with vacuum between them.
#[derive(Clone, Debug)]
struct Layers {
    /// Sorted by `x0`, not overlapping.
    layers: Vec<Layer>,
}

impl Layers {
    fn new() -> Layers {
        let layer = |x0, x1, base, amplitude, looseness| Layer {
            x0,
            x1,
            base,
            amplitude,
            looseness,
        };
        Layers {
            layers: vec![
                layer(0.0, 0.5, 0.4, 1.2, 1.0),
                layer(0.8, 1.1, 0.0, 2.0, 1.5),
                layer(1.5, 2.3, 1.0, 0.5, 1.0),
                // Constant: residual ratio tracking is exact here.
                layer(2.6, 2.8, 2.5, 0.0, 2.0),
            ],
        }
    }

    /// The segment of `layer` along a ray with `x(t) = ox + dx t`, clipped to `[0, t_max]`.
    fn segment(layer: &Layer, ox: f32, dx: f32, t_max: f32) -> Option<MajorantSegment> {
        let (t0, t1) = if dx == 0.0 {
            if ox >= layer.x0 && ox < layer.x1 {
                (0.0, t_max)
            } else {
                return None;
            }
        } else {
            let (a, b) = ((layer.x0 - ox) / dx, (layer.x1 - ox) / dx);
            (a.min(b).max(0.0), a.max(b).min(t_max))
        };
        (t0 < t1).then(|| {
            let majorant = layer.looseness * (layer.base + layer.amplitude);
            // |density - base| <= amplitude; 0 where the layer is constant.
            MajorantSegment::new(t0, t1, majorant)
                .with_control(layer.base)
                .with_residual(layer.looseness * layer.amplitude)
        })
    }
}

/// The segments of [`Layers`] along one ray, front to back.
struct LayerSegments<'a> {
    layers: &'a [Layer],
    ox: f32,
    dx: f32,
    t_max: f32,
    /// The layers not yet visited, in the order the ray meets them.
    next: usize,
}

impl Iterator for LayerSegments<'_> {
    type Item = MajorantSegment;

    fn next(&mut self) -> Option<MajorantSegment> {
        while self.next < self.layers.len() {
            // A ray towards -x meets the layers from the last one.
            let i = if self.dx < 0.0 {
                self.layers.len() - 1 - self.next
            } else {
                self.next
            };
            self.next += 1;
            if let Some(s) = Layers::segment(&self.layers[i], self.ox, self.dx, self.t_max) {
                return Some(s);
            }
        }
        None
    }
}

impl Medium for Layers {
    type Majorants<'a> = LayerSegments<'a>;

    fn density(&self, p: Vec3) -> f32 {
        match self.layers.iter().find(|l| p.x >= l.x0 && p.x < l.x1) {
            Some(l) => {
                l.base + l.amplitude * (0.5 + 0.5 * (5.0 * p.x + 3.0 * p.y + 2.0 * p.z).sin())
            }
            None => 0.0,
        }
    }

    fn majorants(&self, ray: &Ray, t_max: f32) -> LayerSegments<'_> {
        LayerSegments {
            layers: &self.layers,
            ox: ray.origin().x,
            dx: ray.dir().x,
            t_max,
            next: 0,
        }
    }
}

/// A random ray through the stack, from either side; every third over an infinite range
/// unless `finite`.
fn random_ray(rng: &mut Pcg64, i: usize, finite: bool) -> (Ray, f32) {
    let from_left = rng.random_range(0.0..1.0f32) < 0.5;
    let (x, sign) = if from_left {
        (rng.random_range(-1.0..-0.1f32), 1.0)
    } else {
        (rng.random_range(2.9..3.8f32), -1.0)
    };
    let origin = Vec3::new(x, rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
    let dir = Vec3::new(
        sign,
        rng.random_range(-0.8..0.8),
        rng.random_range(-0.8..0.8),
    );
    let t_max = if i % 3 == 2 && !finite {
        f32::INFINITY
    } else {
        rng.random_range(1.5..6.0)
    };
    (Ray::new(origin, dir).unwrap(), t_max)
}

fn exact_t(m: &Layers, ray: &Ray, t: f32) -> f64 {
    (-common::exact_depth(m, ray, t)).exp()
}

#[test]
fn the_segments_have_gaps() {
    let m = Layers::new();
    let mut rng = Pcg64::seed_from_u64(common::seed_of("user medium/segments"));
    for i in 0..50 {
        let (ray, _) = random_ray(&mut rng, i, false);
        let segments: Vec<_> = m.majorants(&ray, f32::INFINITY).collect();
        assert_eq!(segments.len(), 4, "{ray:?}: {segments:?}");
        assert!(segments.iter().all(MajorantSegment::is_valid));
        for w in segments.windows(2) {
            assert!(w[1].t_min > w[0].t_max, "no gap: {w:?}");
        }
    }
}

#[test]
fn every_estimator_is_unbiased() {
    let m = Layers::new();
    let family = Family::new("user medium", ALPHA, Z_UNBIASED);
    let mut failures = Vec::new();
    let mut rng = Pcg64::seed_from_u64(common::seed_of("user medium/unbiased"));
    for r in 0..RAYS {
        let (ray, t_max) = random_ray(&mut rng, r, false);
        let exact = exact_t(&m, &ray, t_max);
        for path in Path::ALL {
            for est in AnyEstimator::all() {
                let label = format!(
                    "ray {r} {ray:?} t_max {t_max} {} {}",
                    est.name(),
                    path.name()
                );
                let s = common::sample(path, &est, &m, &ray, t_max, N, common::seed_of(&label));
                assert_eq!(s.not_clean, 0, "{label}: {:?}", s.first_bad_status);
                assert_eq!(s.majorant_violations, 0, "{label}");
                if let Err(e) = family.mean(&label, &s.value, exact) {
                    failures.push(e);
                }
            }
        }
    }
    family.finish();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn every_curve_is_unbiased_and_ends_at_the_estimate() {
    let m = Layers::new();
    let family = Family::new("user medium curves", ALPHA, Z_CURVES);
    let mut failures = Vec::new();
    let mut rng = Pcg64::seed_from_u64(common::seed_of("user medium/curves"));
    for r in 0..CURVE_RAYS {
        // Finite ranges: see curve_reaches_an_infinite_t_max for the infinite one.
        let (ray, t_max) = random_ray(&mut rng, r, true);
        // Where the ray leaves the stack, for spreading the distances over the medium.
        let end = m
            .majorants(&ray, t_max)
            .last()
            .map_or(1.0, |s| s.t_max.min(t_max));
        // 0, points in segments and in gaps (one repeated), the end of the medium, and t_max.
        let mut distances: Vec<f32> = (0..DISTANCES - 3)
            .map(|_| rng.random_range(0.0..end))
            .collect();
        distances.push(distances[1]);
        distances.push(0.0);
        distances.sort_by(f32::total_cmp);
        distances.push(t_max);
        assert_eq!(distances.len(), DISTANCES);
        let exact: Vec<f64> = distances.iter().map(|&d| exact_t(&m, &ray, d)).collect();
        for path in Path::CURVES {
            for est in AnyEstimator::all() {
                let label = format!(
                    "ray {r} {ray:?} t_max {t_max} {} {}",
                    est.name(),
                    path.name()
                );
                let c = common::sample_curve(
                    path,
                    &est,
                    &m,
                    &ray,
                    t_max,
                    &distances,
                    N,
                    common::seed_of(&label),
                );
                assert_eq!(
                    c.estimate.not_clean, 0,
                    "{label}: {:?}",
                    c.estimate.first_bad_status
                );
                assert_eq!(
                    c.last_mismatches, 0,
                    "{label}: the curve at t_max is not the estimate"
                );
                if curve_costs_more(&est) {
                    same_value_as_the_walk(&est, &m, &ray, t_max, &distances, &label);
                } else {
                    assert_eq!(
                        c.walk_mismatches, 0,
                        "{label}: the curve's walk is not estimate's walk"
                    );
                }
                for ((d, p), e) in distances.iter().zip(&c.points).zip(&exact) {
                    if let Err(err) = family.mean(&format!("{label} at {d}"), p, *e) {
                        failures.push(err);
                    }
                }
            }
        }
    }
    family.finish();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn curve_reaches_an_infinite_t_max() {
    // Distances may be anything in [0, t_max], so with t_max = inf the last may be inf: the
    // curve there must be written, and be the returned estimate, as at a finite t_max.
    let m = Layers::new();
    let ray = Ray::new(Vec3::new(-0.5, 0.1, 0.2), Vec3::new(1.0, 0.2, -0.1)).unwrap();
    let distances = [0.0, 1.0, f32::INFINITY];
    let mut broken = Vec::new();
    for est in AnyEstimator::all() {
        let c = common::sample_curve(
            Path::Scalar,
            &est,
            &m,
            &ray,
            f32::INFINITY,
            &distances,
            100,
            common::seed_of("user medium/infinite curve"),
        );
        assert_eq!(c.estimate.not_clean, 0);
        if curve_costs_more(&est) {
            same_value_as_the_walk(&est, &m, &ray, f32::INFINITY, &distances, est.name());
        } else {
            assert_eq!(c.walk_mismatches, 0, "{}", est.name());
        }
        if c.last_mismatches != 0 {
            broken.push(format!(
                "{}: {} of 100 curves not written at inf",
                est.name(),
                c.last_mismatches
            ));
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

/// `true` for the estimators whose curve runs more than the estimate's walk: the power
/// series run their series afresh over `[0, d]` for each distance and count those lookups
/// too, as they document, so only the value at `t_max` is the walk's.
fn curve_costs_more(e: &AnyEstimator) -> bool {
    matches!(
        e,
        AnyEstimator::PowerSeriesCumulative(_) | AnyEstimator::PowerSeriesCmf(_)
    )
}

/// For such an estimator: the curve's returned value is bitwise the estimate's from the same
/// generator state, and its lookups are at least the walk's, on 200 walks.
fn same_value_as_the_walk<M: Medium>(
    e: &AnyEstimator,
    m: &M,
    ray: &Ray,
    t_max: f32,
    distances: &[f32],
    label: &str,
) {
    let mut rng = Pcg64::seed_from_u64(common::seed_of(label));
    let mut out = vec![0.0f32; distances.len()];
    for i in 0..200 {
        let plain = e.estimate(m, ray, t_max, &mut rng.clone());
        let c = e.estimate_curve(m, ray, t_max, distances, &mut out, &mut rng);
        assert_eq!(plain.value.to_bits(), c.value.to_bits(), "{label} #{i}");
        assert!(
            c.lookups >= plain.lookups,
            "{label} #{i}: {c:?} vs {plain:?}"
        );
    }
}
