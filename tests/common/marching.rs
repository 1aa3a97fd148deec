//! Fixtures of the tests of the power series and ray marching (the estimators of
//! `nulltrack::track::marching`): their sample statistics (which keep every value, for
//! fourth moments), their z-tests in a [`Family`], and the fixed media that exercise their
//! higher-order terms (linear ramps, a Gaussian blob, a step, a hole, voxel grids).

use super::Path;
use super::family::Family;
use nulltrack::{
    Aabb, AnyEstimator, DebiasedRayMarching, Estimate, Medium, PowerSeriesCmf,
    PowerSeriesCumulative, Procedural, Ray, TransmittanceEstimator, UnbiasedRayMarching, Vec3,
    VoxelGrid, batch, reference,
};
use rand::SeedableRng;
use rand_pcg::Pcg64;

// ---------------------------------------------------------------------------------------
// Statistics

/// Running moments of a sample and of its squares (Welford), and the mean cost.
#[derive(Default, Debug)]
pub struct Stats {
    pub n: f64,
    pub mean: f64,
    pub m2: f64,
    pub sq_mean: f64,
    pub sq_m2: f64,
    pub lookups: f64,
    pub values: Vec<f64>,
    /// Collisions and majorant violations reported (0 for the estimators of this file).
    pub collisions: u64,
}

impl Stats {
    pub fn push(&mut self, v: f64, lookups: u32) {
        self.n += 1.0;
        let d = v - self.mean;
        self.mean += d / self.n;
        self.m2 += d * (v - self.mean);
        let s = v * v;
        let d = s - self.sq_mean;
        self.sq_mean += d / self.n;
        self.sq_m2 += d * (s - self.sq_mean);
        self.lookups += (lookups as f64 - self.lookups) / self.n;
        self.values.push(v);
    }
    pub fn var(&self) -> f64 {
        self.m2 / (self.n - 1.0)
    }
    pub fn se(&self) -> f64 {
        (self.var() / self.n).sqrt()
    }
    pub fn sq_se(&self) -> f64 {
        (self.sq_m2 / (self.n - 1.0) / self.n).sqrt()
    }
}

/// `n` estimates on `path` with a fixed seed: on the scalar path from one `Pcg64` seeded
/// with `seed`, on the batched path from the batch API's streams of `seed`.
pub fn estimates<E: TransmittanceEstimator, M: Medium>(
    path: Path,
    e: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: usize,
    seed: u64,
) -> Vec<Estimate> {
    // Behind one type, so that the walks are compiled once per estimator (see `erased`).
    let medium = &super::Erased::new(medium);
    match path {
        Path::Scalar => {
            let mut rng = Pcg64::seed_from_u64(seed);
            (0..n)
                .map(|_| e.estimate(medium, ray, t_max, &mut rng))
                .collect()
        }
        Path::Batched => batch::estimate_batch(e, medium, &vec![*ray; n], &vec![t_max; n], seed)
            .expect("as many t_max as rays"),
    }
}

/// `n` estimates on `path` with a fixed seed; every one must be clean.
pub fn sample<E: TransmittanceEstimator, M: Medium>(
    path: Path,
    e: &E,
    medium: &M,
    ray: &Ray,
    t_max: f32,
    n: usize,
    seed: u64,
) -> Stats {
    let mut s = Stats::default();
    for est in estimates(path, e, medium, ray, t_max, n, seed) {
        assert!(
            est.is_clean() && est.value.is_finite(),
            "unclean estimate {est:?} ({})",
            path.name()
        );
        s.collisions += est.collisions as u64 + est.majorant_violations as u64;
        s.push(est.value as f64, est.lookups);
    }
    s
}

/// The resolution below which no mean can be judged: estimates are `f32` and densities are
/// evaluated in `f32` (and the closed-form references, such as the blob's `erf`, are good
/// to about 1e-7), so a few ulps of `x` per unit of optical depth. It matters only where an
/// estimator's standard error falls below it (ray marching on smooth media); it is added
/// in quadrature to the standard error.
pub fn f32_floor(x: f64, tau: f64) -> f64 {
    f32::EPSILON as f64 * x.abs() * (1.0 + tau.abs())
}

/// The z-test of a mean against its exact value, sigma from the sample variance with the
/// [`f32_floor`] in quadrature; these estimators report no collisions and no violations.
pub fn check_mean(family: &Family, label: &str, s: &Stats, exact: f64) {
    assert_eq!(s.collisions, 0, "{label}: no collisions, no violations");
    let se = s.se().hypot(f32_floor(exact, exact.ln()));
    let z = (s.mean - exact) / se;
    let _ = family.check(label, z, || {
        format!("mean {:.7e} vs exact {exact:.7e}, se {se:.2e}", s.mean)
    });
}

/// The z-test of a second moment against its exact value, sigma from the sample variance
/// of the squares.
pub fn check_second_moment(family: &Family, label: &str, s: &Stats, exact: f64) {
    let se = s.sq_se().hypot(f32_floor(exact, exact.ln()));
    let z = (s.sq_mean - exact) / se;
    let _ = family.check(&format!("{label}: E[V^2]"), z, || {
        format!("E[V^2] {:.7e} vs exact {exact:.7e}, se {se:.2e}", s.sq_mean)
    });
}

/// The z-test of a frequency against its probability (binomial standard error).
pub fn check_frequency(family: &Family, label: &str, hits: u64, n: u64, p: f64) {
    let f = hits as f64 / n as f64;
    let se = (p * (1.0 - p) / n as f64).sqrt();
    let _ = family.check(label, (f - p) / se, || {
        format!("frequency {f:.6e} vs probability {p:.6e}")
    });
}

/// The orders `k` at which [`check_survival`] tests `P(N >= k)` from `n` draws: where the
/// probability is neither 0 nor 1 and at least 20 draws are expected beyond.
pub fn survival_tests(len: usize, n: u64, p: impl Fn(u32) -> f64) -> usize {
    (1..len as u32)
        .filter(|&k| {
            let pk = p(k);
            pk > 0.0 && pk < 1.0 && pk * n as f64 > 20.0
        })
        .count()
}

/// `P(N >= k)` from the `counts` of each `N` against `p(k)`, for every `k` that
/// [`survival_tests`] counts; where `p(k) = 1`, no draw may fall below `k`.
pub fn check_survival(
    family: &Family,
    label: &str,
    counts: &[u64],
    n: u64,
    p: impl Fn(u32) -> f64,
) {
    for k in 1..counts.len() as u32 {
        let pk = p(k);
        if pk > 0.0 && pk < 1.0 && pk * n as f64 > 20.0 {
            let hits: u64 = counts[k as usize..].iter().sum();
            check_frequency(family, &format!("{label}: P(N >= {k})"), hits, n, pk);
        } else if pk == 1.0 {
            assert_eq!(
                counts[..k as usize].iter().sum::<u64>(),
                0,
                "{label}: N >= {k} surely"
            );
        }
    }
}

/// `tau_c`, `m1 = tau_c - tau` and `m2 = tau_c integral (mubar - mu)^2 / mubar` by quadrature.
pub fn series_moments<M: Medium>(medium: &M, ray: &Ray, t_max: f32) -> (f64, f64, f64) {
    let tau_c =
        reference::integrate_segments(medium, ray, t_max, 1e-9, |_, s| s.majorant as f64).unwrap();
    let tau = reference::optical_depth(medium, ray, t_max, 1e-8).unwrap();
    let i2 = reference::integrate_segments(medium, ray, t_max, 1e-7, |mu, s| {
        let m = s.majorant as f64;
        if m > 0.0 { (m - mu).powi(2) / m } else { 0.0 }
    })
    .unwrap();
    (tau_c, tau_c - tau, tau_c * i2)
}

// ---------------------------------------------------------------------------------------
// Media

pub fn ray_x() -> Ray {
    Ray::new(Vec3::new(0.0, 0.5, 0.5), Vec3::X).unwrap()
}

/// `mu = 1 + 3x` on the unit box: tau = 2.5 along `ray_x`.
pub fn mild_ramp() -> Procedural<nulltrack::medium::Ramp> {
    Procedural::ramp(1.0, Vec3::new(3.0, 0.0, 0.0), Aabb::unit()).unwrap()
}

/// `mu = 10x`: tau = 5, majorant 10 (the efficiency target's smooth thick ramp).
pub fn steep_ramp() -> Procedural<nulltrack::medium::Ramp> {
    Procedural::ramp(0.0, Vec3::new(10.0, 0.0, 0.0), Aabb::unit()).unwrap()
}

/// `mu = 24x`: tau = 12.
pub fn steeper_ramp() -> Procedural<nulltrack::medium::Ramp> {
    Procedural::ramp(0.0, Vec3::new(24.0, 0.0, 0.0), Aabb::unit()).unwrap()
}

/// A Gaussian blob of peak 16 and width 0.1 at the box's centre: tau = 4.01 along `ray_x`.
pub fn blob() -> Procedural<nulltrack::medium::Gaussian> {
    Procedural::gaussian(Vec3::splat(0.5), 0.1, 16.0).unwrap()
}

/// A dense slab 0.3 <= x < 0.55 of density 8 in density 0.5.
pub fn step() -> Procedural<nulltrack::medium::Step> {
    Procedural::step(0.3, 0.55, 8.0, 0.5).unwrap()
}

/// A hole 0.4 <= x < 0.6 of density 0 in density 3.
pub fn hole() -> Procedural<nulltrack::medium::Step> {
    Procedural::step(0.4, 0.6, 0.0, 3.0).unwrap()
}

/// A smooth, bumpy grid with per-cell majorants (many segments of different majorants).
pub fn bumpy_grid() -> VoxelGrid {
    VoxelGrid::from_fn([16, 16, 16], Aabb::unit(), |p| {
        1.0 + 6.0 * (4.0 * p.x).sin().powi(2) * (0.5 + p.y) + 2.0 * p.z
    })
    .unwrap()
}

/// A deterministic hash of a point, for spiky grids.
fn hash(p: Vec3) -> u32 {
    let q = (p * 4096.0).as_uvec3();
    (q.x.wrapping_mul(0x9E37_79B1) ^ q.y.wrapping_mul(0x85EB_CA77) ^ q.z.wrapping_mul(0xC2B2_AE3D))
        .wrapping_mul(0x27D4_EB2F)
        >> 8
}

/// A spiky grid: one voxel in 29 at density 100 in a background of 0.3.
pub fn spiky_grid() -> VoxelGrid {
    VoxelGrid::from_fn([32, 32, 32], Aabb::unit(), |p| {
        if hash(p).is_multiple_of(29) {
            100.0
        } else {
            0.3
        }
    })
    .unwrap()
}

/// One dense layer of voxels (density 200) in a thin background (0.05).
pub fn slab_grid() -> VoxelGrid {
    VoxelGrid::from_fn([32, 32, 32], Aabb::unit(), |p| {
        if (0.5..0.53).contains(&p.x) {
            200.0
        } else {
            0.05
        }
    })
    .unwrap()
}

/// A long box (100 along x, 64 voxels) of density 0.01 with one voxel of density 8, one
/// majorant cell per voxel: the dense part is short.
pub fn lone_voxel_grid() -> VoxelGrid {
    let bounds = Aabb::new(Vec3::ZERO, Vec3::new(100.0, 1.0, 1.0)).unwrap();
    VoxelGrid::from_fn([64, 1, 1], bounds, |p| {
        if (50.0..51.5).contains(&p.x) {
            8.0
        } else {
            0.01
        }
    })
    .unwrap()
}

pub fn diagonal_ray() -> Ray {
    Ray::new(Vec3::new(0.0, 0.1, 0.2), Vec3::new(1.0, 0.7, 0.5)).unwrap()
}

/// The exact transmittance: closed forms for the procedural media; for grids, quadrature
/// over the majorant cells to a tolerance above the `f32` noise of the density (a smaller
/// one would never converge).
pub fn exact_t<M: Medium>(medium: &M, ray: &Ray, t_max: f32) -> f64 {
    reference::transmittance(medium, ray, t_max, 1e-8).unwrap()
}

/// Deep enough that the cut's bias `T - B_{256 k}` is below 1e-6 relative on these media.
pub fn debiased_deep() -> DebiasedRayMarching {
    DebiasedRayMarching::new(0.1, 8).unwrap()
}

/// The variants every unbiasedness test of this family runs, with their labels: unbiased
/// ray marching (default, plain roulette, control coordinate), the power series
/// (cumulative, CMF), and debiased ray marching cut deep enough to be unbiased to the tests'
/// resolution (also in the control coordinate).
pub fn marching_variants() -> [(&'static str, AnyEstimator); 7] {
    let (urm, deb) = (UnbiasedRayMarching::default(), debiased_deep());
    [
        ("URM", urm.into()),
        ("URM plain", UnbiasedRayMarching::plain().into()),
        ("PS cumulative", PowerSeriesCumulative::default().into()),
        ("PS CMF", PowerSeriesCmf::default().into()),
        ("debiased (cut 8)", deb.into()),
        (
            "URM, control coordinate",
            urm.in_control_coordinate().into(),
        ),
        (
            "debiased (cut 8), control coordinate",
            deb.in_control_coordinate().into(),
        ),
    ]
}

/// The estimators of `nulltrack::track::marching` with their defaults: the power series and
/// ray marching, the estimators of [`AnyEstimator::all`] that walk no null collisions.
pub fn marching_estimators() -> impl Iterator<Item = AnyEstimator> {
    AnyEstimator::all().into_iter().filter(|e| {
        matches!(
            e,
            AnyEstimator::PowerSeriesCumulative(_)
                | AnyEstimator::PowerSeriesCmf(_)
                | AnyEstimator::UnbiasedRayMarching(_)
                | AnyEstimator::DebiasedRayMarching(_)
        )
    })
}
