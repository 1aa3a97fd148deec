//! The media against each other and against their exact answers: a constant voxel grid is
//! a homogeneous medium; the procedural media's closed-form optical depths agree with
//! quadrature. (Bad input, rays' and estimators', is tested in `stability.rs`; the test
//! statistics themselves in `statistics.rs`.)

mod common;

use common::{ALPHA, Family, Path, sample};
use nulltrack::reference;
use nulltrack::{
    Aabb, AnyEstimator, Homogeneous, Loosened, MajorantSegment, Medium, Procedural, Ray, Vec3,
    VoxelGrid,
};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

/// The rays of the statistical comparison of a constant grid with a homogeneous medium.
const GRID_RAYS: usize = 3;
/// The majorant looseness factors of that comparison.
const GRID_KS: [f32; 2] = [1.0, 2.0];
/// Per (ray, estimator, k, path): grid vs exact, homogeneous vs exact, grid vs homogeneous.
const Z_GRID: usize = GRID_RAYS * AnyEstimator::COUNT * GRID_KS.len() * Path::ALL.len() * 3;

/// Estimates per sample in the grid comparison.
const N_GRID: usize = 20_000;

fn random_unit(rng: &mut Pcg64) -> Vec3 {
    let z: f32 = rng.random_range(-1.0..1.0);
    let phi: f32 = rng.random_range(0.0..std::f32::consts::TAU);
    let s = (1.0 - z * z).max(0.0).sqrt();
    Vec3::new(s * phi.cos(), s * phi.sin(), z)
}

fn random_in(rng: &mut Pcg64, b: &Aabb) -> Vec3 {
    let u = Vec3::new(
        rng.random_range(0.0..1.0),
        rng.random_range(0.0..1.0),
        rng.random_range(0.0..1.0),
    );
    b.min() + u * (b.max() - b.min())
}

fn random_box(rng: &mut Pcg64) -> Aabb {
    let min = Vec3::new(
        rng.random_range(-1.0..0.0),
        rng.random_range(-1.0..0.0),
        rng.random_range(-1.0..0.0),
    );
    let size = Vec3::new(
        rng.random_range(0.3..2.0),
        rng.random_range(0.3..2.0),
        rng.random_range(0.3..2.0),
    );
    Aabb::new(min, min + size).unwrap()
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    a == b || (a - b).abs() <= rel * a.abs().max(b.abs())
}

#[test]
fn constant_grid_densities_and_depths_are_homogeneous() {
    let mut rng = Pcg64::seed_from_u64(common::seed_of("media/constant grid exact"));
    for case in 0..20 {
        let c: f32 = rng.random_range(0.1..3.0);
        let bounds = random_box(&mut rng);
        let res = [0, 1, 2].map(|_| rng.random_range(1..=7usize));
        let mres = res.map(|n| rng.random_range(1..=n));
        let grid = VoxelGrid::from_fn(res, bounds, |_| c)
            .unwrap()
            .with_majorant_resolution(mres)
            .unwrap();
        let fog = Homogeneous::new(c).unwrap();
        for _ in 0..200 {
            let p = random_in(&mut rng, &bounds);
            assert_eq!(grid.density(p), c, "case {case}: density at {p}");
            assert_eq!(grid.density(p), fog.density(p));
        }
        for _ in 0..20 {
            let p = random_in(&mut rng, &bounds);
            let ray = Ray::new(p, random_unit(&mut rng)).unwrap();
            let (_, exit) = bounds.clip(&ray, f32::INFINITY).unwrap();
            // Inside the box, the grid is the homogeneous medium.
            let t_max = exit * rng.random_range(0.0..1.0f32);
            let exact = (-(c as f64) * t_max as f64).exp();
            let t_grid = reference::transmittance(&grid, &ray, t_max, 1e-12).unwrap();
            let t_fog = reference::transmittance(&fog, &ray, t_max, 1e-12).unwrap();
            assert!(
                close(t_grid, exact, 1e-12),
                "case {case}: grid T {t_grid} vs {exact}"
            );
            assert!(
                close(t_fog, exact, 1e-15),
                "case {case}: homogeneous T {t_fog} vs {exact}"
            );
            // Every cell's bounds are the constant itself: no null collisions, exact residual.
            for s in grid.majorants(&ray, t_max) {
                assert_eq!(
                    (s.majorant, s.control, s.residual),
                    (c, c, 0.0),
                    "case {case}"
                );
            }
            // From outside, the grid is the homogeneous medium over the chord.
            let back = rng.random_range(0.5..2.0f32);
            let dir = random_unit(&mut rng);
            let outer = Ray::new(p - dir * (back + 3.0), dir).unwrap();
            if let Some((t0, t1)) = bounds.clip(&outer, f32::INFINITY) {
                let chord = t1 as f64 - t0 as f64;
                let t_grid = reference::transmittance(&grid, &outer, f32::INFINITY, 1e-12).unwrap();
                let want = (-(c as f64) * chord).exp();
                assert!(
                    close(t_grid, want, 1e-12),
                    "case {case}: chord T {t_grid} vs {want}"
                );
            }
        }
    }
}

#[test]
fn constant_grid_estimates_equal_homogeneous() {
    let family = Family::new("constant grid vs homogeneous", ALPHA, Z_GRID);
    let mut rng = Pcg64::seed_from_u64(common::seed_of("media/constant grid estimates"));
    let mut failures = Vec::new();
    for r in 0..GRID_RAYS {
        let c: f32 = rng.random_range(0.3..2.0);
        let bounds = random_box(&mut rng);
        let res = [0, 1, 2].map(|_| rng.random_range(2..=6usize));
        let grid = VoxelGrid::from_fn(res, bounds, |_| c).unwrap();
        let fog = Homogeneous::new(c).unwrap();
        let p = random_in(&mut rng, &bounds);
        let ray = Ray::new(p, random_unit(&mut rng)).unwrap();
        let (_, exit) = bounds.clip(&ray, f32::INFINITY).unwrap();
        // Long enough for a few collisions, short enough to stay inside the box.
        let t_max = exit.min(2.0 / c) * rng.random_range(0.5..1.0f32);
        let exact = (-(c as f64) * t_max as f64).exp();
        for path in Path::ALL {
            for est in AnyEstimator::all() {
                for k in GRID_KS {
                    let label = format!(
                        "ray {r} c={c} t={t_max} {} k={k} {}",
                        est.name(),
                        path.name()
                    );
                    let g = Loosened::new(&grid, k).unwrap();
                    let h = Loosened::new(&fog, k).unwrap();
                    let sg = sample(
                        path,
                        &est,
                        &g,
                        &ray,
                        t_max,
                        N_GRID,
                        common::seed_of(&format!("grid {label}")),
                    );
                    let sh = sample(
                        path,
                        &est,
                        &h,
                        &ray,
                        t_max,
                        N_GRID,
                        common::seed_of(&format!("fog {label}")),
                    );
                    assert_eq!((sg.not_clean, sh.not_clean), (0, 0), "{label}");
                    assert_eq!(
                        (sg.majorant_violations, sh.majorant_violations),
                        (0, 0),
                        "{label}"
                    );
                    for res in [
                        family.mean(&format!("grid {label}"), &sg.value, exact),
                        family.mean(&format!("homogeneous {label}"), &sh.value, exact),
                        family.equal(&format!("grid = homogeneous {label}"), &sg.value, &sh.value),
                    ] {
                        if let Err(e) = res {
                            failures.push(e);
                        }
                    }
                }
            }
        }
    }
    family.finish();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// A medium seen with its majorant segments cut at given distances along one ray, so that
/// the quadrature, which integrates each segment separately, never straddles a
/// discontinuity or a narrow feature that its first nodes could miss.
struct CutAt<'a, M> {
    inner: &'a M,
    /// Sorted distances along the ray.
    cuts: Vec<f32>,
}

impl<M: Medium> Medium for CutAt<'_, M> {
    type Majorants<'b>
        = std::vec::IntoIter<MajorantSegment>
    where
        Self: 'b;

    fn density(&self, p: Vec3) -> f32 {
        self.inner.density(p)
    }

    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        let mut out = Vec::new();
        for s in self.inner.majorants(ray, t_max) {
            let mut t0 = s.t_min;
            for &c in self.cuts.iter().filter(|&&c| c > s.t_min && c < s.t_max) {
                out.push(MajorantSegment {
                    t_min: t0,
                    t_max: c,
                    ..s
                });
                t0 = c;
            }
            out.push(MajorantSegment { t_min: t0, ..s });
        }
        out.into_iter()
    }
}

/// Compare the medium's closed-form optical depth with quadrature on `rays` random rays,
/// the quadrature's pieces cut at `cuts(ray)`; returns the failures and the largest
/// relative difference.
fn closed_form_vs_quadrature<M: Medium + std::fmt::Debug>(
    name: &str,
    medium: &M,
    rng: &mut Pcg64,
    rays: usize,
    infinite_ok: bool,
    cuts: &impl Fn(&M, &Ray) -> Vec<f32>,
    resolution: &impl Fn(&M, &Ray, f32) -> f64,
) -> (Vec<String>, f64) {
    let (mut failures, mut worst) = (Vec::new(), 0.0f64);
    for i in 0..rays {
        let origin = Vec3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
        );
        let ray = Ray::new(origin, random_unit(rng)).unwrap();
        let t_max = if infinite_ok && i % 4 == 0 {
            f32::INFINITY
        } else {
            rng.random_range(0.0..4.0f32)
        };
        let closed = medium.optical_depth(&ray, t_max).expect("a closed form");
        // The quadrature integrates the f32 density, whose rounding noise (~1e-8 of the
        // depth) is the floor of any tolerance: ask for 1e-7 of the depth, well below the
        // 1e-6 compared and above that floor (below it the adaptive rule splits down to f32
        // resolution and takes minutes; see the report).
        let tol = 1e-7 * closed.max(1e-6);
        let mut at: Vec<f32> = cuts(medium, &ray)
            .into_iter()
            .filter(|t| *t > 0.0)
            .collect();
        at.sort_by(f32::total_cmp);
        let cut = CutAt {
            inner: medium,
            cuts: at,
        };
        let quad = reference::integrate_segments(&cut, &ray, t_max, tol, |mu, _| mu).unwrap();
        let rel = if closed == quad {
            0.0
        } else {
            (closed - quad).abs() / closed.abs().max(quad.abs())
        };
        if (closed - quad).abs() >= 1e-12 {
            worst = worst.max(rel);
        }
        if !(rel <= 1e-6 || (closed - quad).abs() < 1e-12 + resolution(medium, &ray, t_max)) {
            failures.push(format!(
                "{name} {medium:?}, ray {i} ({ray:?}, t_max {t_max}): closed form {closed} vs quadrature {quad}, rel {rel:.3e}"
            ));
        }
    }
    (failures, worst)
}

/// Ten random media of one kind, 40 random rays each.
fn check_closed_forms<M: Medium + std::fmt::Debug>(
    kind: &str,
    make: impl Fn(&mut Pcg64) -> (M, bool),
    cuts: impl Fn(&M, &Ray) -> Vec<f32>,
    resolution: impl Fn(&M, &Ray, f32) -> f64,
) {
    let mut rng = Pcg64::seed_from_u64(common::seed_of(&format!("media/closed forms/{kind}")));
    let (mut failures, mut worst) = (Vec::new(), 0.0f64);
    for case in 0..10 {
        let (medium, infinite_ok) = make(&mut rng);
        let (f, w) = closed_form_vs_quadrature(
            &format!("{kind} {case}"),
            &medium,
            &mut rng,
            40,
            infinite_ok,
            &cuts,
            &resolution,
        );
        failures.extend(f);
        worst = worst.max(w);
    }
    eprintln!("{kind}: closed form vs quadrature on 400 rays, max relative difference {worst:.3e}");
    assert!(
        failures.is_empty(),
        "{} of 400 rays:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn ramp_closed_form_matches_quadrature() {
    check_closed_forms(
        "ramp",
        |rng| {
            let bounds = random_box(rng);
            let base = rng.random_range(-1.0..2.0f32);
            let gradient = Vec3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
            );
            (Procedural::ramp(base, gradient, bounds).unwrap(), true)
        },
        |m, ray| {
            // Where base + gradient . p(t) crosses 0 (the kink of the clamp).
            let f = m.field();
            let beta = f.gradient.dot(ray.dir());
            vec![-(f.base + f.gradient.dot(ray.origin())) / beta]
        },
        |_, _, _| 0.0,
    );
}

#[test]
fn sin2_closed_form_matches_quadrature() {
    check_closed_forms(
        "sin2",
        |rng| {
            let a = rng.random_range(0.0..2.0f32);
            let b = rng.random_range(-a..2.0f32);
            let c = rng.random_range(0.3..8.0f32);
            (Procedural::sin2(a, b, c, a.max(a + b)).unwrap(), false)
        },
        |_, _| Vec::new(),
        |_, _, _| 0.0,
    );
}

#[test]
fn gaussian_closed_form_matches_quadrature() {
    check_closed_forms(
        "gaussian",
        |rng| {
            let center = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let sigma = rng.random_range(0.1..1.5f32);
            let peak = rng.random_range(0.1..4.0f32);
            (Procedural::gaussian(center, sigma, peak).unwrap(), true)
        },
        |m, ray| {
            // Around the closest approach, so that infinite rays cannot miss the blob.
            let f = m.field();
            let tc = (f.center - ray.origin()).dot(ray.dir());
            [-6.0, -3.0, 0.0, 3.0, 6.0]
                .map(|k| tc + k * f.sigma)
                .to_vec()
        },
        |_, _, _| 0.0,
    );
}

#[test]
fn step_closed_form_matches_quadrature() {
    check_closed_forms(
        "step",
        |rng| {
            let x0 = rng.random_range(-1.5..1.0f32);
            let x1 = x0 + rng.random_range(0.05..2.0f32);
            let inside = rng.random_range(0.0..3.0f32);
            // A vacuum outside in half the cases, where infinite rays have a finite depth.
            let outside = if rng.random_range(0.0..1.0f32) < 0.5 {
                0.0
            } else {
                rng.random_range(0.0..3.0f32)
            };
            (
                Procedural::step(x0, x1, inside, outside).unwrap(),
                outside == 0.0,
            )
        },
        |m, ray| {
            // Where the ray crosses the slab's faces.
            let f = m.field();
            [f.x0, f.x1]
                .map(|x| (x - ray.origin().x) / ray.dir().x)
                .to_vec()
        },
        |m, ray, t_max| {
            // The trackers and the quadrature see the slab through f32 points: p.x = ox + dx t
            // is rounded by about 2 eps (|ox| + |dx| t), and t itself by eps t, so each face
            // crossed sits where f32 puts it, within dt = eps (t + 2 (|ox| + |dx| t) / |dx|) of
            // the exact crossing the closed form uses. Allow twice the jump times dt per face.
            let f = m.field();
            let (ox, dx) = (ray.origin().x as f64, ray.dir().x as f64);
            let eps = f32::EPSILON as f64;
            let jump = (f.inside as f64 - f.outside as f64).abs();
            [f.x0, f.x1]
                .iter()
                .map(|&x| (x as f64 - ox) / dx)
                .filter(|&t| t > 0.0 && t < t_max as f64)
                .map(|t| 2.0 * jump * eps * (t + 2.0 * (ox.abs() + dx.abs() * t) / dx.abs()))
                .sum()
        },
    );
}

#[test]
fn infinite_rays() {
    let ray = Ray::new(Vec3::ZERO, Vec3::new(1.0, 2.0, -0.5)).unwrap();
    let fog = Homogeneous::new(0.25).unwrap();
    assert_eq!(
        reference::optical_depth(&fog, &ray, f32::INFINITY, 1e-9),
        Ok(f64::INFINITY)
    );
    assert_eq!(
        reference::transmittance(&fog, &ray, f32::INFINITY, 1e-9),
        Ok(0.0)
    );
    // Vacuum stays transparent however long.
    let vacuum = Homogeneous::new(0.0).unwrap();
    assert_eq!(
        reference::optical_depth(&vacuum, &ray, f32::INFINITY, 1e-9),
        Ok(0.0)
    );
    assert_eq!(
        reference::transmittance(&vacuum, &ray, f32::INFINITY, 1e-9),
        Ok(1.0)
    );
    // A Gaussian blob has a finite depth along an infinite ray: the closed form is the
    // whole erf range, sigma sqrt(2 pi) peak for a ray through the centre from far away.
    let blob = Procedural::gaussian(Vec3::new(10.0, 0.0, 0.0), 0.5, 2.0).unwrap();
    let axis = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
    let tau = reference::optical_depth(&blob, &axis, f32::INFINITY, 1e-12).unwrap();
    let want = 2.0 * 0.5 * (2.0 * std::f64::consts::PI).sqrt();
    assert!(close(tau, want, 1e-6), "{tau} vs {want}");
    // sin^2 is constant along a ray across x (or with c = 0): here 0 from the origin, so
    // an infinite ray stays transparent; at x = 0.1, sin^2(0.5) of it, so its depth is
    // infinite only because that constant is positive.
    let across = Ray::new(Vec3::ZERO, Vec3::Y).unwrap();
    for m in [
        Procedural::sin2(0.0, 1.0, 5.0, 1.0).unwrap(),
        Procedural::sin2(0.0, 1.0, 0.0, 1.0).unwrap(),
    ] {
        assert_eq!(m.optical_depth(&across, f32::INFINITY), Some(0.0));
        assert_eq!(
            reference::transmittance(&m, &across, f32::INFINITY, 1e-9),
            Ok(1.0)
        );
    }
    let sin2 = Procedural::sin2(0.0, 1.0, 5.0, 1.0).unwrap();
    let off = Ray::new(Vec3::new(0.1, 0.0, 0.0), Vec3::Y).unwrap();
    assert_eq!(sin2.optical_depth(&off, f32::INFINITY), Some(f64::INFINITY));
    let tau = sin2.optical_depth(&off, 2.0).unwrap();
    let want = 2.0 * 0.5f64.sin().powi(2);
    assert!(close(tau, want, 1e-6), "{tau} vs {want}");
    // Barely along x: the phase drifts, so the infinite depth is the mean's, and a finite
    // one has no cancellation (sin^2(5 x) ~ 25 x^2 over x in [0, 1e-14 t]).
    let drift = Ray::new(Vec3::ZERO, Vec3::new(1e-14, 1.0, 0.0)).unwrap();
    assert_eq!(
        sin2.optical_depth(&drift, f32::INFINITY),
        Some(f64::INFINITY)
    );
    // A slow drift of the phase (w L = 1e-3) from x = 0.1: against Simpson's rule in f64.
    let slow = Ray::new(Vec3::new(0.1, 0.0, 0.0), Vec3::new(1e-7, 1.0, 0.0)).unwrap();
    let (ox, dx) = (slow.origin().x as f64, slow.dir().x as f64);
    let f = |t: f64| (5.0 * (ox + dx * t)).sin().powi(2);
    let (len, steps) = (1000.0f64, 10_000);
    let h = len / steps as f64;
    let simpson = (0..=steps)
        .map(|i| {
            let w = if i == 0 || i == steps {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            w * f(i as f64 * h)
        })
        .sum::<f64>()
        * h
        / 3.0;
    let tau = sin2.optical_depth(&slow, len as f32).unwrap();
    assert!(close(tau, simpson, 1e-9), "{tau} vs {simpson}");
}

#[test]
fn quadrature_of_a_divergent_depth_is_infinite() {
    // integrate_segments maps an infinite segment onto [0, 1) and reports an infinite
    // depth when the density does not decay: the quadrature must not return a finite
    // number for a constant density over [0, inf).
    let ray = Ray::new(Vec3::ZERO, Vec3::new(1.0, 2.0, -0.5)).unwrap();
    let fog = Homogeneous::new(0.25).unwrap();
    let quad = reference::integrate_segments(&fog, &ray, f32::INFINITY, 1e-9, |mu, _| mu);
    assert_eq!(quad, Ok(f64::INFINITY));
}
