//! Chromatic media and estimators (issue 16): every channel's transmittance from one walk.
//!
//! - With every channel equal (`Gray`, and the chromatic media built from equal channels)
//!   every chromatic estimator reproduces its monochrome counterpart bitwise in every
//!   channel, values and counts, with the same seed.
//! - Each channel is unbiased against its exact reference (`reference` on `Channel`, or the
//!   voxel grid's exact depth), by z-test with sigma from the sample variance, Sidak over
//!   channels, media and estimators (`common::Family`, alpha 1e-3 per family).
//! - A channel of zero density gives `T = 1` exactly where the monochrome estimator does.
//! - A channel denser than the shared sampling rate is counted as a violation in that
//!   channel only; ratio tracking stays unbiased there.
//! - Mitsuba 3's 3-channel `.vol` files are read and written.
//! - The chromatic batch API (16 SIMD lanes, each one walk of every channel): with equal
//!   channels every channel is bitwise the monochrome lane walk's estimate; lanes and
//!   scalar path take the same walks and agree in distribution (Sidak family); the output is
//!   bitwise the same whatever the thread count; every channel is unbiased on the lanes;
//!   the media's lane lookups are their scalar lookups.

mod common;
use common::lanes::{density_lanes_at, levels};
use common::marching::{debiased_deep, diagonal_ray, mild_ramp, ray_x, steep_ramp, steeper_ramp};
use common::{ALPHA, Erased, Family, Moments, Welford};
use nulltrack::batch::{self, Engine, Stats};
use nulltrack::medium::{
    Channel, ChannelStack, ChromaticHomogeneous, ChromaticMedium, ChromaticProcedural,
    ChromaticSegment, ChromaticVoxelGrid, Gray, TintedMedium,
};
use nulltrack::simd::Vec3x16;
use nulltrack::simd::fearless_simd::{
    Level, Simd, SimdBase, SimdFrom, dispatch, f32x16, mask32x16,
};
use nulltrack::{
    Aabb, AnyEstimator, ChromaticEstimate, ChromaticEstimator, DeltaTracking, Estimate,
    Homogeneous, Loosened, Medium, NextFlightDeltaTracking, NextFlightRatioTracking,
    PowerSeriesCmf, PowerSeriesCumulative, Procedural, RatioDeltaTracking, RatioTracking, Ray,
    ResidualRatioTracking, SegmentUse, SpectralNorm, SpectralTracking, Status,
    TransmittanceEstimator, UnbiasedRayMarching, Vec3, VolError, VoxelGrid, reference,
};
use rand::SeedableRng;
use rand_pcg::Pcg64;

/// Every chromatic estimator, chosen at run time.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Est {
    Ratio,
    Residual,
    NextFlightRatio,
    Delta,
    RatioDelta,
    NextFlightDelta,
    Spectral,
    SpectralMax,
    UnbiasedMarching,
    DebiasedMarching,
    SeriesCmf,
    SeriesCumulative,
}

impl Est {
    const ALL: [Est; 12] = [
        Est::Ratio,
        Est::Residual,
        Est::NextFlightRatio,
        Est::Delta,
        Est::RatioDelta,
        Est::NextFlightDelta,
        Est::Spectral,
        Est::SpectralMax,
        Est::UnbiasedMarching,
        Est::DebiasedMarching,
        Est::SeriesCmf,
        Est::SeriesCumulative,
    ];

    /// Counts lookups above the shared majorant (the null-collision trackers; the power
    /// series and ray marching need no bound and count none, as their monochrome forms, and
    /// pure ratio tracking samples at a rate that need not bound, `SegmentUse::AnyRate`).
    fn counts_violations(self) -> bool {
        !matches!(
            self,
            Est::UnbiasedMarching
                | Est::DebiasedMarching
                | Est::SeriesCmf
                | Est::SeriesCumulative
                | Est::Ratio
        )
    }

    /// Needs the shared rate to bound every channel.
    fn needs_bound(self) -> bool {
        matches!(self, Est::Delta | Est::RatioDelta | Est::NextFlightDelta)
    }

    fn run<const N: usize, M: ChromaticMedium<N>>(
        self,
        m: &M,
        ray: &Ray,
        t_max: f32,
        rng: &mut Pcg64,
    ) -> ChromaticEstimate<N> {
        match self {
            Est::Ratio => RatioTracking::new().estimate_channels(m, ray, t_max, rng),
            Est::Residual => ResidualRatioTracking::new().estimate_channels(m, ray, t_max, rng),
            Est::NextFlightRatio => {
                NextFlightRatioTracking::new().estimate_channels(m, ray, t_max, rng)
            }
            Est::Delta => DeltaTracking::new().estimate_channels(m, ray, t_max, rng),
            Est::RatioDelta => RatioDeltaTracking::default().estimate_channels(m, ray, t_max, rng),
            Est::NextFlightDelta => {
                NextFlightDeltaTracking::new().estimate_channels(m, ray, t_max, rng)
            }
            Est::Spectral => SpectralTracking::new().estimate_channels(m, ray, t_max, rng),
            Est::SpectralMax => SpectralTracking::new()
                .with_norm(SpectralNorm::Maximum)
                .estimate_channels(m, ray, t_max, rng),
            Est::UnbiasedMarching => {
                UnbiasedRayMarching::default().estimate_channels(m, ray, t_max, rng)
            }
            Est::DebiasedMarching => debiased_deep().estimate_channels(m, ray, t_max, rng),
            Est::SeriesCmf => PowerSeriesCmf::default().estimate_channels(m, ray, t_max, rng),
            Est::SeriesCumulative => {
                PowerSeriesCumulative::new().estimate_channels(m, ray, t_max, rng)
            }
        }
    }

    /// The monochrome counterpart's estimate, where it is bitwise the same on equal
    /// channels (spectral tracking with the maximum norm forms its probability from a sum,
    /// so it is delta tracking only up to rounding).
    fn mono<M: Medium>(self, m: &M, ray: &Ray, t_max: f32, rng: &mut Pcg64) -> Option<Estimate> {
        Some(match self {
            Est::Ratio => RatioTracking::new().estimate(m, ray, t_max, rng),
            Est::Residual => ResidualRatioTracking::new().estimate(m, ray, t_max, rng),
            Est::NextFlightRatio => NextFlightRatioTracking::new().estimate(m, ray, t_max, rng),
            Est::Delta | Est::Spectral => DeltaTracking::new().estimate(m, ray, t_max, rng),
            Est::RatioDelta => RatioDeltaTracking::default().estimate(m, ray, t_max, rng),
            Est::NextFlightDelta => NextFlightDeltaTracking::new().estimate(m, ray, t_max, rng),
            Est::SpectralMax => return None,
            Est::UnbiasedMarching => UnbiasedRayMarching::default().estimate(m, ray, t_max, rng),
            Est::DebiasedMarching => debiased_deep().estimate(m, ray, t_max, rng),
            Est::SeriesCmf => PowerSeriesCmf::default().estimate(m, ray, t_max, rng),
            Est::SeriesCumulative => PowerSeriesCumulative::new().estimate(m, ray, t_max, rng),
        })
    }
}

/// Runs `$body` with `$e` the estimator of `$est`.
macro_rules! with_est {
    ($est:expr, $e:ident => $body:expr) => {
        match $est {
            Est::Ratio => {
                let $e = RatioTracking::new();
                $body
            }
            Est::Residual => {
                let $e = ResidualRatioTracking::new();
                $body
            }
            Est::NextFlightRatio => {
                let $e = NextFlightRatioTracking::new();
                $body
            }
            Est::Delta => {
                let $e = DeltaTracking::new();
                $body
            }
            Est::RatioDelta => {
                let $e = RatioDeltaTracking::default();
                $body
            }
            Est::NextFlightDelta => {
                let $e = NextFlightDeltaTracking::new();
                $body
            }
            Est::Spectral => {
                let $e = SpectralTracking::new();
                $body
            }
            Est::SpectralMax => {
                let $e = SpectralTracking::new().with_norm(SpectralNorm::Maximum);
                $body
            }
            Est::UnbiasedMarching => {
                let $e = UnbiasedRayMarching::default();
                $body
            }
            Est::DebiasedMarching => {
                let $e = debiased_deep();
                $body
            }
            Est::SeriesCmf => {
                let $e = PowerSeriesCmf::default();
                $body
            }
            Est::SeriesCumulative => {
                let $e = PowerSeriesCumulative::new();
                $body
            }
        }
    };
}

impl Est {
    /// Runs on the SIMD lanes in the chromatic batch API: every estimator (the cumulative
    /// power series, whose every lookup depends on the one before, runs its scalar
    /// estimate per job there, as its monochrome batch does).
    fn has_lanes(self) -> bool {
        true
    }

    fn batch<const K: usize, M: ChromaticMedium<K>>(
        self,
        engine: Engine,
        m: &M,
        rays: &[Ray],
        t: &[f32],
        seed: u64,
    ) -> Vec<ChromaticEstimate<K>> {
        with_est!(self, e => batch::estimate_channels_batch_with(engine, &e, m, rays, t, seed))
            .unwrap()
    }

    fn stats<const K: usize, M: ChromaticMedium<K>>(
        self,
        engine: Engine,
        m: &M,
        ray: &Ray,
        t_max: f32,
        n: u64,
        seed: u64,
    ) -> [Stats; K] {
        with_est!(self, e => batch::estimate_channels_stats_with(engine, &e, m, ray, t_max, n, seed))
            .unwrap()
    }

    /// The monochrome counterpart's batch where it is bitwise the same on equal channels
    /// ([`Est::mono`]).
    fn mono_batch<M: Medium>(
        self,
        engine: Engine,
        m: &M,
        rays: &[Ray],
        t: &[f32],
        seed: u64,
    ) -> Option<Vec<Estimate>> {
        Some(batch::estimate_batch_with(engine, &self.any()?, m, rays, t, seed).unwrap())
    }

    /// The monochrome counterpart ([`Est::mono`]) as an `AnyEstimator`.
    fn any(self) -> Option<AnyEstimator> {
        Some(match self {
            Est::Ratio => AnyEstimator::Ratio(RatioTracking::new()),
            Est::Residual => AnyEstimator::ResidualRatio(ResidualRatioTracking::new()),
            Est::NextFlightRatio => AnyEstimator::NextFlightRatio(NextFlightRatioTracking::new()),
            Est::Delta | Est::Spectral => AnyEstimator::Delta(DeltaTracking::new()),
            Est::RatioDelta => AnyEstimator::RatioDelta(RatioDeltaTracking::default()),
            Est::NextFlightDelta => AnyEstimator::NextFlightDelta(NextFlightDeltaTracking::new()),
            Est::SpectralMax => return None,
            Est::UnbiasedMarching => {
                AnyEstimator::UnbiasedRayMarching(UnbiasedRayMarching::default())
            }
            Est::DebiasedMarching => AnyEstimator::DebiasedRayMarching(debiased_deep()),
            Est::SeriesCmf => AnyEstimator::PowerSeriesCmf(PowerSeriesCmf::default()),
            Est::SeriesCumulative => {
                AnyEstimator::PowerSeriesCumulative(PowerSeriesCumulative::new())
            }
        })
    }
}

/// Every channel of `chromatic` against `mono`, bitwise.
fn same<const K: usize>(chromatic: &ChromaticEstimate<K>, mono: &Estimate) -> Result<(), String> {
    for c in 0..K {
        let e = chromatic.channel(c);
        let bits = |x: &Estimate| {
            (
                x.value.to_bits(),
                x.lookups,
                x.collisions,
                x.majorant_violations,
                x.invalid_densities,
                x.status,
            )
        };
        if bits(&e) != bits(mono) {
            return Err(format!("channel {c}: {e:?}, monochrome {mono:?}"));
        }
    }
    Ok(())
}

/// Over `seeds` seeds, every estimator on the chromatic medium against its monochrome
/// counterpart on the monochrome one.
fn check_equal<C: ChromaticMedium<3>, M: Medium>(
    name: &str,
    chromatic: &C,
    mono: &M,
    ray: &Ray,
    t_max: f32,
) {
    for est in Est::ALL {
        for seed in 0..300u64 {
            let Some(m) = est.mono(mono, ray, t_max, &mut Pcg64::seed_from_u64(seed)) else {
                continue;
            };
            // Above the majorant delta tracking is biased (it gives exp(-integral
            // min(mu, mubar))) and spectral tracking is not: there they differ by design.
            if est == Est::Spectral && m.majorant_violations > 0 {
                continue;
            }
            let c = est.run(chromatic, ray, t_max, &mut Pcg64::seed_from_u64(seed));
            if let Err(e) = same(&c, &m) {
                panic!("{name}, {est:?}, seed {seed}: {e}");
            }
        }
    }
}

#[test]
fn equal_channels_reproduce_monochrome_bitwise() {
    let ray = ray_x();
    let fog = Homogeneous::new(1.5).unwrap();
    check_equal("homogeneous", &Gray::new(fog), &fog, &ray, 1.0);
    let loose = Loosened::new(fog, 3.0).unwrap();
    check_equal("loosened", &Gray::new(loose), &loose, &ray, 1.0);
    // A majorant below the density: violations and negative weights.
    let tight = Loosened::new(mild_ramp(), 0.6).unwrap();
    check_equal("non-bounding", &Gray::new(&tight), &tight, &ray, 1.0);
    let sine = Procedural::sin2(0.5, 2.5, 5.0, 3.0)
        .unwrap()
        .with_control(1.0)
        .unwrap();
    check_equal("sin2", &Gray::new(&sine), &sine, &ray, 2.0);
    let tinted = ChromaticProcedural::tinted(sine.clone(), [1.0; 3]).unwrap();
    check_equal("tinted sin2", &tinted, &sine, &ray, 2.0);
    let grid = VoxelGrid::from_fn([8, 8, 8], Aabb::unit(), |p| {
        1.0 + 4.0 * p.x * p.y + (6.0 * p.z).sin().abs()
    })
    .unwrap();
    let rgb =
        ChromaticVoxelGrid::from_channels([grid.clone(), grid.clone(), grid.clone()]).unwrap();
    check_equal("voxel grid", &rgb, &grid, &diagonal_ray(), f32::INFINITY);
    check_equal(
        "gray voxel grid",
        &Gray::new(&grid),
        &grid,
        &diagonal_ray(),
        f32::INFINITY,
    );
    let tinted_grid = TintedMedium::new(&grid, [1.0; 3]).unwrap();
    check_equal(
        "tinted voxel grid",
        &tinted_grid,
        &grid,
        &diagonal_ray(),
        f32::INFINITY,
    );
    let stack = ChannelStack::new([steep_ramp(), steep_ramp(), steep_ramp()]);
    check_equal("stack", &stack, &steep_ramp(), &ray, 1.0);
    // A sparse Vec3 grid of three equal components and the float grid of the same values:
    // the same trees, so the same segments and densities.
    let leaves: Vec<([i32; 3], Box<[f32; 512]>)> = [[0, 0, 0], [8, 0, 0], [8, 8, 0], [16, 0, 8]]
        .into_iter()
        .map(|o| {
            let v = Box::new(std::array::from_fn(|n| {
                let x = (o[0] as usize + (n >> 6)) as f32;
                0.5 + 0.1 * x + ((n * 37 + o[1] as usize) % 11) as f32 * 0.07
            }));
            (o, v)
        })
        .collect();
    let tiles = vec![([0, 8, 8], 3, 0.8f32)];
    let (h, t) = ([0.125; 3], [-0.5, -0.25, 0.0]);
    let mono = nulltrack::VdbGrid::from_leaves(0.0, h, t, leaves.clone(), tiles.clone()).unwrap();
    let rgb = nulltrack::ChromaticVdbGrid::from_leaves(
        [0.0; 3],
        h,
        t,
        leaves
            .iter()
            .map(|(o, v)| (*o, Box::new(v.map(|x| [x; 3]))))
            .collect(),
        tiles.iter().map(|&(o, l, v)| (o, l, [v; 3])).collect(),
    )
    .unwrap();
    let vray = Ray::new(Vec3::new(-1.0, 0.3, 0.4), Vec3::new(1.0, 0.2, 0.3)).unwrap();
    check_equal("vdb grid", &rgb, &mono, &vray, f32::INFINITY);
}

/// A chromatic medium whose shared rates are the channels' average bound and residual
/// (below the densest channel's): ratio-family and spectral tracking stay unbiased.
struct AverageRate<M>(M);

impl<M: ChromaticMedium<3>> ChromaticMedium<3> for AverageRate<M> {
    type Majorants<'a>
        = std::iter::Map<M::Majorants<'a>, fn(ChromaticSegment<3>) -> ChromaticSegment<3>>
    where
        Self: 'a;
    fn densities(&self, p: Vec3) -> [f32; 3] {
        self.0.densities(p)
    }
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        fn average(s: ChromaticSegment<3>) -> ChromaticSegment<3> {
            let avg = |x: [f32; 3]| x.iter().sum::<f32>() / 3.0;
            s.with_majorant(avg(s.bounds))
                .with_residual(avg(s.residuals).max(1e-3))
        }
        self.0.majorants(ray, t_max).map(average as fn(_) -> _)
    }
    fn optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; 3]> {
        self.0.optical_depths(ray, t_max)
    }
}

/// Estimates per z-test.
const N: u64 = 40_000;

/// Per channel, the sample moments of `N` estimates.
fn channel_moments<M: ChromaticMedium<3>>(
    est: Est,
    m: &M,
    ray: &Ray,
    t_max: f32,
    seed: u64,
) -> ([Welford; 3], ChromaticEstimate<3>) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut acc = [Welford::new(); 3];
    let mut last = None;
    for _ in 0..N {
        let e = est.run(m, ray, t_max, &mut rng);
        assert!(e.is_clean(), "{est:?}: {e:?}");
        for (a, v) in acc.iter_mut().zip(e.values) {
            a.push(v as f64);
        }
        last = Some(e);
    }
    (acc, last.unwrap())
}

/// The exact transmittance of every channel, from the channel as a monochrome medium.
fn exact<M: ChromaticMedium<3>>(m: &M, ray: &Ray, t_max: f32) -> [f64; 3] {
    core::array::from_fn(|c| {
        reference::transmittance(&Channel::new(m, c).unwrap(), ray, t_max, 1e-9).unwrap()
    })
}

fn voxel_exact(g: &ChromaticVoxelGrid<3>, ray: &Ray, t_max: f32) -> [f64; 3] {
    core::array::from_fn(|c| {
        (-reference::voxel_optical_depth(g.channel(c), ray, t_max).unwrap()).exp()
    })
}

#[test]
fn every_channel_is_unbiased() {
    let ray = ray_x();
    let fog = ChromaticHomogeneous::new([0.3, 1.0, 2.5]).unwrap();
    let sine = ChromaticProcedural::tinted(
        Procedural::sin2(0.5, 2.5, 5.0, 3.0)
            .unwrap()
            .with_control(0.5)
            .unwrap(),
        [0.25, 1.0, 1.5],
    )
    .unwrap();
    let ramps = ChannelStack::new([
        mild_ramp(),
        steep_ramp(),
        steeper_ramp()
            .within(Aabb::new(Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.3, 1.0, 1.0)).unwrap()),
    ]);
    let grid = ChromaticVoxelGrid::from_fn([12, 12, 12], Aabb::unit(), |p| {
        [
            1.0 + 3.0 * p.x,
            0.2 + 5.0 * (5.0 * p.y).sin().powi(2),
            if p.z > 0.5 { 4.0 } else { 0.1 },
        ]
    })
    .unwrap();
    let dray = diagonal_ray();
    let mono_grid = VoxelGrid::from_fn([12, 12, 12], Aabb::unit(), |p| {
        0.5 + 3.0 * (4.0 * p.x).sin().powi(2) * (0.5 + p.y) + 2.0 * p.z
    })
    .unwrap();
    let sigma = [0.3f32, 1.0, 1.7];
    let tinted_grid = TintedMedium::new(&mono_grid, sigma).unwrap();
    let tau = reference::voxel_optical_depth(&mono_grid, &dray, 2.0).unwrap();
    let tinted_exact = sigma.map(|s| (-(s as f64) * tau).exp());
    // The Vec3 cloud written by OpenVDB (three different fields), along its diagonal: the
    // exact reference per channel is its channel's exact optical depth, through `Channel`.
    let rgb = nulltrack::ChromaticVdbGrid::open(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/vdb/rgb_blosc.vdb"
    ))
    .unwrap();
    let vray = Ray::new(Vec3::new(0.75, -2.75, 2.375), Vec3::ONE).unwrap();
    let rgb_exact = exact(&rgb, &vray, 6.0);
    assert!(
        rgb_exact.iter().all(|t| *t > 0.02 && *t < 0.9) && rgb_exact[0] != rgb_exact[2],
        "{rgb_exact:?}"
    );

    // (label, exact T per channel, a closure running the estimator on the medium)
    type Run<'a> = Box<dyn Fn(Est, u64) -> ([Welford; 3], ChromaticEstimate<3>) + 'a>;
    let cases: Vec<(&str, [f64; 3], bool, Run)> = vec![
        (
            "homogeneous",
            exact(&fog, &ray, 1.0),
            true,
            Box::new(|e, s| channel_moments(e, &fog, &ray, 1.0, s)),
        ),
        (
            "tinted sin2",
            exact(&sine, &ray, 2.0),
            true,
            Box::new(|e, s| channel_moments(e, &sine, &ray, 2.0, s)),
        ),
        (
            "ramp stack",
            exact(&ramps, &ray, 1.0),
            true,
            Box::new(|e, s| channel_moments(e, &ramps, &ray, 1.0, s)),
        ),
        (
            "voxel grid",
            voxel_exact(&grid, &dray, 2.0),
            true,
            Box::new(|e, s| channel_moments(e, &grid, &dray, 2.0, s)),
        ),
        (
            "tinted voxel grid",
            tinted_exact,
            true,
            Box::new(|e, s| channel_moments(e, &tinted_grid, &dray, 2.0, s)),
        ),
        (
            "homogeneous, average rate",
            exact(&fog, &ray, 1.0),
            false,
            Box::new(|e, s| channel_moments(e, &AverageRate(&fog), &ray, 1.0, s)),
        ),
        (
            "tinted sin2, average rate",
            exact(&sine, &ray, 2.0),
            false,
            Box::new(|e, s| channel_moments(e, &AverageRate(&sine), &ray, 2.0, s)),
        ),
        (
            "voxel grid, average rate",
            voxel_exact(&grid, &dray, 2.0),
            false,
            Box::new(|e, s| channel_moments(e, &AverageRate(&grid), &dray, 2.0, s)),
        ),
    ];
    let runs = |bounding: bool| {
        Est::ALL
            .iter()
            .filter(move |e| bounding || !e.needs_bound())
    };
    // The VDB cloud with the main families (its lookups cost several times the others'):
    // ratio, residual ratio, delta and spectral tracking, and ratio tracking at the average
    // rate.
    let vdb_runs: [(Est, bool); 5] = [
        (Est::Ratio, true),
        (Est::Residual, true),
        (Est::Delta, true),
        (Est::Spectral, true),
        (Est::Ratio, false),
    ];
    let n_tests: usize =
        cases.iter().map(|c| runs(c.2).count() * 3).sum::<usize>() + vdb_runs.len() * 3;
    let family = Family::new("every_channel_is_unbiased", ALPHA, n_tests);
    for (j, &(est, bounding)) in vdb_runs.iter().enumerate() {
        let seed = 10_000 + j as u64;
        let (m, _) = if bounding {
            channel_moments(est, &rgb, &vray, 6.0, seed)
        } else {
            channel_moments(est, &AverageRate(&rgb), &vray, 6.0, seed)
        };
        for c in 0..3 {
            let rate = if bounding { "" } else { ", average rate" };
            let _ = family.mean(
                &format!("vdb rgb cloud{rate}, {est:?}, channel {c}"),
                &m[c].moments(),
                rgb_exact[c],
            );
        }
    }
    for (i, (label, t, bounding, run)) in cases.iter().enumerate() {
        for (j, &est) in runs(*bounding).enumerate() {
            let (m, _) = run(est, (i * 100 + j) as u64);
            for c in 0..3 {
                let _ = family.mean(
                    &format!("{label}, {est:?}, channel {c}"),
                    &m[c].moments(),
                    t[c],
                );
            }
        }
    }
    family.finish();
}

#[test]
fn a_channel_of_zero_density_is_exactly_transparent() {
    let ray = ray_x();
    let fog = ChromaticHomogeneous::new([0.0, 1.0, 2.5]).unwrap();
    let sine = ChromaticProcedural::tinted(
        Procedural::sin2(0.5, 2.5, 5.0, 3.0).unwrap(),
        [0.0, 1.0, 2.0],
    )
    .unwrap();
    // The monochrome estimators that give exactly 1 in vacuum under a positive rate; the
    // next-flight ones do not (their vacuum estimate is a sum of majorant transmittances),
    // nor does spectral tracking, which ends every channel's walk at a real collision of the
    // others and weighs the null ones (unbiased, tested above, but not exact).
    let exact_ones = [
        Est::Ratio,
        Est::Residual,
        Est::Delta,
        Est::RatioDelta,
        Est::UnbiasedMarching,
        Est::DebiasedMarching,
    ];
    for est in exact_ones {
        let mut rng = Pcg64::seed_from_u64(5);
        for i in 0..2000 {
            let a = est.run(&fog, &ray, 1.0, &mut rng);
            let b = est.run(&sine, &ray, 2.0, &mut rng);
            assert_eq!(
                a.values[0], 1.0,
                "{est:?}, homogeneous, estimate {i}: {a:?}"
            );
            assert_eq!(b.values[0], 1.0, "{est:?}, sin2, estimate {i}: {b:?}");
        }
        // The monochrome estimator agrees.
        let m = est
            .mono(&Homogeneous::new(0.0).unwrap(), &ray, 1.0, &mut rng)
            .unwrap();
        assert_eq!(m.value, 1.0);
    }
}

/// A closure field whose blue channel is 3 where every bound says 1.
fn overdense() -> ChromaticProcedural<impl Fn(Vec3) -> [f32; 3] + Clone, 3> {
    ChromaticProcedural::new([1.0, 1.0, 1.0], |_p: Vec3| [0.5, 1.0, 3.0])
        .unwrap()
        .within(Aabb::unit())
}

#[test]
fn a_channel_above_the_sampling_rate_is_counted_never_silent() {
    let ray = ray_x();
    let m = overdense();
    // Every lookup of a live blue channel is a violation, in blue only.
    for est in Est::ALL.into_iter().filter(|e| e.counts_violations()) {
        let mut rng = Pcg64::seed_from_u64(9);
        let mut blue = 0u64;
        for _ in 0..2000 {
            let e = est.run(&m, &ray, 1.0, &mut rng);
            assert_eq!(e.majorant_violations[..2], [0, 0], "{est:?}: {e:?}");
            if est == Est::NextFlightRatio {
                // Ratio weights stay non-zero in blue (1 - 3 = -2): every lookup is live.
                assert_eq!(e.majorant_violations[2], e.lookups, "{est:?}: {e:?}");
            }
            blue += e.majorant_violations[2] as u64;
        }
        assert!(blue > 0, "{est:?}: no violation counted");
    }
    // Pure ratio tracking counts nothing there (its rate need not bound, SegmentUse::AnyRate)
    // and stays unbiased in the channel above it (E[X] = T at any rate).
    let mut rng = Pcg64::seed_from_u64(9);
    for _ in 0..200 {
        let e = Est::Ratio.run(&m, &ray, 1.0, &mut rng);
        assert_eq!(e.majorant_violations, [0, 0, 0], "{e:?}");
    }
    let family = Family::new("violating channel, ratio tracking", ALPHA, 3);
    let (acc, _) = channel_moments(Est::Ratio, &m, &ray, 1.0, 11);
    for (c, mu) in [0.5f64, 1.0, 3.0].into_iter().enumerate() {
        let _ = family.mean(&format!("channel {c}"), &acc[c].moments(), (-mu).exp());
    }
    family.finish();
}

#[test]
fn invalid_densities_and_bad_input_are_reported_per_channel() {
    let ray = ray_x();
    let nan = ChromaticProcedural::new([2.0; 3], |p: Vec3| {
        [1.0, if p.x > 0.5 { f32::NAN } else { 1.0 }, 1.0]
    })
    .unwrap()
    .within(Aabb::unit());
    let mut rng = Pcg64::seed_from_u64(1);
    let mut seen = 0;
    for _ in 0..200 {
        let e = Est::Ratio.run(&nan, &ray, 1.0, &mut rng);
        assert_eq!((e.invalid_densities[0], e.invalid_densities[2]), (0, 0));
        seen += e.invalid_densities[1];
        assert!(e.channel(0).is_clean());
        assert_eq!(e.is_clean(), e.invalid_densities[1] == 0);
    }
    assert!(seen > 0);
    for est in Est::ALL {
        let e = est.run(&nan, &ray, f32::NAN, &mut rng);
        assert!(
            matches!(e.status, Status::InvalidInput(_)),
            "{est:?}: {e:?}"
        );
        assert_eq!((e.lookups, e.values), (0, [0.0; 3]));
    }
    // An invalid segment stops the walk.
    struct Broken;
    impl ChromaticMedium<3> for Broken {
        type Majorants<'a> = std::option::IntoIter<ChromaticSegment<3>>;
        fn densities(&self, _p: Vec3) -> [f32; 3] {
            [1.0; 3]
        }
        fn majorants(&self, _ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
            Some(ChromaticSegment::new(0.0, t_max, [1.0, f32::NAN, 1.0])).into_iter()
        }
    }
    for est in Est::ALL {
        let e = est.run(&Broken, &ray, 1.0, &mut rng);
        assert_eq!(e.status, Status::InvalidMedium, "{est:?}");
    }
    // The budget is reported.
    let e = RatioTracking::new()
        .with_max_collisions(3)
        .unwrap()
        .estimate_channels(
            &ChromaticHomogeneous::new([100.0, 50.0, 1.0]).unwrap(),
            &ray,
            1.0,
            &mut rng,
        );
    assert_eq!((e.status, e.collisions), (Status::BudgetExhausted, 3));
}

#[test]
fn three_channel_vol_files_round_trip_as_mitsuba_lays_them_out() {
    // A file written field by field as Mitsuba 3's VolumeGrid::write does: channel fastest.
    let (nx, ny, nz) = (3usize, 2usize, 2usize);
    let value =
        |i: usize, j: usize, k: usize, c: usize| (100 * c + 9 * k + 3 * j + i) as f32 * 0.01;
    let mut bytes = b"VOL\x03".to_vec();
    bytes.extend(1i32.to_le_bytes());
    for n in [nx, ny, nz] {
        bytes.extend((n as i32).to_le_bytes());
    }
    bytes.extend(3i32.to_le_bytes());
    for v in [0.0f32, 0.0, 0.0, 3.0, 2.0, 2.0] {
        bytes.extend(v.to_le_bytes());
    }
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                for c in 0..3 {
                    bytes.extend(value(i, j, k, c).to_le_bytes());
                }
            }
        }
    }
    let grid = ChromaticVoxelGrid::<3>::from_vol_bytes(&bytes).unwrap();
    assert_eq!(grid.resolution(), [nx, ny, nz]);
    for (k, j, i) in [(0, 0, 0), (1, 1, 2), (0, 1, 1)] {
        let centre = Vec3::new(i as f32 + 0.5, j as f32 + 0.5, k as f32 + 0.5);
        let d = grid.densities(centre);
        for (c, &dc) in d.iter().enumerate() {
            assert_eq!(dc, value(i, j, k, c), "voxel ({i}, {j}, {k}) channel {c}");
            assert_eq!(grid.channel(c).density_at_index(i, j, k), value(i, j, k, c));
        }
    }
    assert_eq!(grid.to_vol_bytes(), bytes);
    let path = std::env::temp_dir().join(format!("nulltrack-chromatic-{}.vol", std::process::id()));
    grid.write_vol(&path).unwrap();
    let back = ChromaticVoxelGrid::<3>::read_vol(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert!(back.samples().eq(grid.samples()));

    // The channel count must match, the length must match the header.
    assert!(matches!(
        ChromaticVoxelGrid::<2>::from_vol_bytes(&bytes),
        Err(VolError::ChannelCount {
            expected: 2,
            got: 3
        })
    ));
    assert!(matches!(
        VoxelGrid::from_vol_bytes(&bytes),
        Err(VolError::UnsupportedChannels(3))
    ));
    assert!(matches!(
        ChromaticVoxelGrid::<3>::from_vol_bytes(&bytes[..bytes.len() - 4]),
        Err(VolError::Truncated { .. })
    ));
    let mut long = bytes.clone();
    long.extend(0f32.to_le_bytes());
    assert!(matches!(
        ChromaticVoxelGrid::<3>::from_vol_bytes(&long),
        Err(VolError::TrailingData { .. })
    ));
    let mut negative = bytes.clone();
    negative[48 + 4..48 + 8].copy_from_slice(&(-1.0f32).to_le_bytes());
    assert!(matches!(
        ChromaticVoxelGrid::<3>::from_vol_bytes(&negative),
        Err(VolError::InvalidGrid(_))
    ));
    let mut huge = bytes.clone();
    huge[20..24].copy_from_slice(&i32::MAX.to_le_bytes());
    assert!(ChromaticVoxelGrid::<3>::from_vol_bytes(&huge).is_err());
    // A monochrome file is a 1-channel chromatic file.
    let mono = VoxelGrid::new([2, 1, 1], Aabb::unit(), vec![0.5, 2.0]).unwrap();
    let one = ChromaticVoxelGrid::<1>::from_vol_bytes(&mono.to_vol_bytes()).unwrap();
    assert_eq!(one.to_vol_bytes(), mono.to_vol_bytes());
}

#[test]
fn stacked_channels_merge_their_segments_exactly() {
    // Channel boxes [0, 1], [0.5, 2] and [3, 4] along x; the ray from x = -1.
    let boxed = |lo: f32, hi: f32, d: f32| {
        Procedural::new(d, move |_p: Vec3| d)
            .unwrap()
            .within(Aabb::new(Vec3::new(lo, 0.0, 0.0), Vec3::new(hi, 1.0, 1.0)).unwrap())
    };
    let stack = ChannelStack::new([
        boxed(0.0, 1.0, 1.0),
        boxed(0.5, 2.0, 2.0),
        boxed(3.0, 4.0, 4.0),
    ]);
    let ray = Ray::new(Vec3::new(-1.0, 0.5, 0.5), Vec3::X).unwrap();
    let segs: Vec<_> = stack.majorants(&ray, 10.0).collect();
    let pieces: Vec<_> = segs
        .iter()
        .map(|s| (s.t_min, s.t_max, s.bounds, s.majorant))
        .collect();
    assert_eq!(
        pieces,
        [
            (1.0, 1.5, [1.0, 0.0, 0.0], 1.0),
            (1.5, 2.0, [1.0, 2.0, 0.0], 2.0),
            (2.0, 3.0, [0.0, 2.0, 0.0], 2.0),
            (4.0, 5.0, [0.0, 0.0, 4.0], 4.0),
        ]
    );
    // Each channel's depth over the merged segments is its own (quadrature over them).
    for (c, tau) in [1.0, 3.0, 4.0].into_iter().enumerate() {
        let d =
            reference::optical_depth(&Channel::new(&stack, c).unwrap(), &ray, 10.0, 1e-9).unwrap();
        assert!((d - tau).abs() < 1e-6, "channel {c}: {d}");
    }
    // An invalid channel segment ends the merged walk with an invalid segment.
    let bad = ChannelStack::new([
        Loosened::new(Homogeneous::new(1.0).unwrap(), 1.0).unwrap(),
        Loosened::new(Homogeneous::new(f32::MAX).unwrap(), 4.0).unwrap(),
    ]);
    let segs: Vec<_> = bad.majorants(&ray, 1.0).collect();
    assert_eq!(segs.len(), 1);
    assert!(!segs[0].is_valid());
}

#[test]
fn any_estimator_is_chromatic() {
    // Each of AnyEstimator's estimators, chosen at run time, on equal channels: the
    // monochrome estimate bitwise in every channel.
    let ray = ray_x();
    let ramp = mild_ramp();
    for any in AnyEstimator::all() {
        for seed in 0..50u64 {
            let m = any.estimate(&ramp, &ray, 1.0, &mut Pcg64::seed_from_u64(seed));
            // One channel and four, as well as the three of the other tests.
            let one = any.estimate_channels(
                &Gray::<_, 1>::new(&ramp),
                &ray,
                1.0,
                &mut Pcg64::seed_from_u64(seed),
            );
            let four = any.estimate_channels(
                &Gray::<_, 4>::new(&ramp),
                &ray,
                1.0,
                &mut Pcg64::seed_from_u64(seed),
            );
            if let Err(e) = same(&one, &m).and(same(&four, &m)) {
                panic!("{any}, seed {seed}: {e}");
            }
            let c = any.estimate_channels(
                &Gray::<_, 3>::new(&ramp),
                &ray,
                1.0,
                &mut Pcg64::seed_from_u64(seed),
            );
            if let Err(e) = same(&c, &m) {
                panic!("{any}, seed {seed}: {e}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// The chromatic batch API and its lanes.

/// What [`Erased3`] needs of a 3-channel medium, as an object-safe trait.
trait DynChromatic: Sync {
    fn dyn_densities(&self, p: Vec3) -> [f32; 3];
    fn dyn_majorants<'a>(
        &'a self,
        ray: &Ray,
        t_max: f32,
    ) -> Box<dyn Iterator<Item = ChromaticSegment<3>> + 'a>;
    fn dyn_majorants_for<'a>(
        &'a self,
        ray: &Ray,
        t_max: f32,
        use_: SegmentUse,
    ) -> Box<dyn Iterator<Item = ChromaticSegment<3>> + 'a>;
    fn dyn_densities_lanes(
        &self,
        level: Level,
        p: &[[f32; 16]; 3],
        active: &[i32; 16],
    ) -> [[f32; 16]; 3];
    fn dyn_optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; 3]>;
}

impl<M: ChromaticMedium<3>> DynChromatic for M {
    fn dyn_densities(&self, p: Vec3) -> [f32; 3] {
        self.densities(p)
    }
    fn dyn_majorants<'a>(
        &'a self,
        ray: &Ray,
        t_max: f32,
    ) -> Box<dyn Iterator<Item = ChromaticSegment<3>> + 'a> {
        Box::new(self.majorants(ray, t_max))
    }
    fn dyn_majorants_for<'a>(
        &'a self,
        ray: &Ray,
        t_max: f32,
        use_: SegmentUse,
    ) -> Box<dyn Iterator<Item = ChromaticSegment<3>> + 'a> {
        Box::new(self.majorants_for(ray, t_max, use_))
    }
    fn dyn_densities_lanes(
        &self,
        level: Level,
        p: &[[f32; 16]; 3],
        active: &[i32; 16],
    ) -> [[f32; 16]; 3] {
        dispatch!(level, simd => lanes3(simd, self, p, active))
    }
    fn dyn_optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; 3]> {
        self.optical_depths(ray, t_max)
    }
}

/// `medium`'s `densities_lanes` on `simd`, from and to arrays.
#[inline(always)]
fn lanes3<S: Simd, M: ChromaticMedium<3>>(
    simd: S,
    medium: &M,
    p: &[[f32; 16]; 3],
    active: &[i32; 16],
) -> [[f32; 16]; 3] {
    let q = Vec3x16 {
        x: f32x16::simd_from(simd, p[0]),
        y: f32x16::simd_from(simd, p[1]),
        z: f32x16::simd_from(simd, p[2]),
    };
    let d = medium.densities_lanes(&q, mask32x16::simd_from(simd, *active));
    [*d[0].as_array(), *d[1].as_array(), *d[2].as_array()]
}

/// A 3-channel medium behind a trait object, as `common::Erased` for monochrome media: the
/// lane walks are compiled once per estimator and SIMD level whatever the medium (each
/// medium's lane lookup still runs at the walk's level; `lane_densities_match_the_scalar_
/// densities` checks those per concrete type).
#[derive(Clone, Copy)]
struct Erased3<'a>(&'a dyn DynChromatic);

impl ChromaticMedium<3> for Erased3<'_> {
    type Majorants<'b>
        = Box<dyn Iterator<Item = ChromaticSegment<3>> + 'b>
    where
        Self: 'b;

    fn densities(&self, p: Vec3) -> [f32; 3] {
        self.0.dyn_densities(p)
    }

    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; 3] {
        let simd = p.x.simd;
        let q = [*p.x.as_array(), *p.y.as_array(), *p.z.as_array()];
        let d = self
            .0
            .dyn_densities_lanes(simd.level(), &q, &<[i32; 16]>::from(active));
        [
            f32x16::simd_from(simd, d[0]),
            f32x16::simd_from(simd, d[1]),
            f32x16::simd_from(simd, d[2]),
        ]
    }

    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        self.0.dyn_majorants(ray, t_max)
    }

    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        self.0.dyn_majorants_for(ray, t_max, use_)
    }

    fn optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; 3]> {
        self.0.dyn_optical_depths(ray, t_max)
    }
}

/// `batch::Stats`' moments of the value.
fn value_moments(s: &Stats) -> Moments {
    Moments {
        n: s.n,
        mean: s.mean,
        variance: s.variance,
    }
}

/// `batch::Stats`' moments of the lookups.
fn lookup_moments(s: &Stats) -> Moments {
    Moments {
        n: s.n,
        mean: s.mean_lookups,
        variance: s.lookups_variance,
    }
}

/// `n` rays from `ray`'s origin, their directions fanned out a little.
fn fan(ray: &Ray, n: usize) -> Vec<Ray> {
    (0..n)
        .map(|i| {
            let d = ray.dir() + Vec3::new(0.0, (i % 13) as f32 * 4e-3, (i % 7) as f32 * 3e-3);
            Ray::new(ray.origin(), d).unwrap()
        })
        .collect()
}

/// Over a fan of rays and the shared segment of `estimate_channels_stats`, at every SIMD
/// level, each lane estimator's chromatic lanes against its monochrome lanes, bitwise.
fn check_equal_lanes(name: &str, chromatic: Erased3, mono: Erased, ray: &Ray, t_max: f32) {
    let (chromatic, mono) = (&chromatic, &mono);
    let rays = fan(ray, 700);
    let t = vec![t_max; rays.len()];
    for level in levels() {
        let engine = Engine::Lanes(level);
        for est in Est::ALL.into_iter().filter(|e| e.has_lanes()) {
            let Some(m) = est.mono_batch(engine, mono, &rays, &t, 7) else {
                continue;
            };
            let c = est.batch(engine, chromatic, &rays, &t, 7);
            let mut compared = 0;
            for (i, (c, m)) in c.iter().zip(&m).enumerate() {
                // Spectral tracking is unbiased above the majorant, delta tracking is not.
                if est == Est::Spectral && m.majorant_violations > 0 {
                    continue;
                }
                compared += 1;
                if let Err(e) = same(c, m) {
                    panic!("{name}, {est:?}, {level:?}, ray {i}: {e}");
                }
            }
            assert!(compared > rays.len() / 2, "{name}, {est:?}: {compared}");
        }
        // The shared segment's walk, kept once per batch: per channel, the monochrome
        // statistics bitwise (where spectral tracking never meets a violation).
        for est in Est::ALL.into_iter().filter(|e| e.has_lanes()) {
            let n = batch::BATCH as u64 + 300;
            let Some(any) = est.any() else {
                continue;
            };
            let m = batch::estimate_stats_with(engine, &any, mono, ray, t_max, n, 3).unwrap();
            if est == Est::Spectral && m.majorant_violations > 0 {
                continue;
            }
            let c = est.stats(engine, chromatic, ray, t_max, n, 3);
            for (ch, s) in c.iter().enumerate() {
                assert_eq!(
                    stats_bits(s),
                    stats_bits(&m),
                    "{name}, {est:?}, {level:?}, channel {ch}"
                );
            }
        }
    }
}

#[test]
fn equal_channels_on_the_lanes_reproduce_the_monochrome_lanes_bitwise() {
    let ray = ray_x();
    let loose = Loosened::new(Homogeneous::new(1.5).unwrap(), 3.0).unwrap();
    check_equal_lanes(
        "loosened",
        Erased3(&Gray::new(loose)),
        Erased::new(&loose),
        &ray,
        1.0,
    );
    // A majorant below the density: violations and negative weights.
    let tight = Loosened::new(mild_ramp(), 0.6).unwrap();
    check_equal_lanes(
        "non-bounding",
        Erased3(&Gray::new(&tight)),
        Erased::new(&tight),
        &ray,
        1.0,
    );
    let sine = Procedural::sin2(0.5, 2.5, 5.0, 3.0)
        .unwrap()
        .with_control(1.0)
        .unwrap();
    check_equal_lanes(
        "sin2",
        Erased3(&Gray::new(&sine)),
        Erased::new(&sine),
        &ray,
        2.0,
    );
    let tinted = ChromaticProcedural::tinted(sine.clone(), [1.0; 3]).unwrap();
    check_equal_lanes(
        "tinted sin2",
        Erased3(&tinted),
        Erased::new(&sine),
        &ray,
        2.0,
    );
    let grid = VoxelGrid::from_fn([8, 8, 8], Aabb::unit(), |p| {
        1.0 + 4.0 * p.x * p.y + (6.0 * p.z).sin().abs()
    })
    .unwrap();
    let rgb =
        ChromaticVoxelGrid::from_channels([grid.clone(), grid.clone(), grid.clone()]).unwrap();
    let (dray, inf) = (diagonal_ray(), f32::INFINITY);
    check_equal_lanes("voxel grid", Erased3(&rgb), Erased::new(&grid), &dray, inf);
    let tinted_grid = TintedMedium::new(&grid, [1.0; 3]).unwrap();
    let tinted_grid = Erased3(&tinted_grid);
    check_equal_lanes(
        "tinted voxel grid",
        tinted_grid,
        Erased::new(&grid),
        &dray,
        inf,
    );
    let stack = ChannelStack::new([steep_ramp(), steep_ramp(), steep_ramp()]);
    let ramp = steep_ramp();
    check_equal_lanes("stack", Erased3(&stack), Erased::new(&ramp), &ray, 1.0);
}

/// The same streams give the same walks: on a medium of constant densities (whose lookups
/// do not depend on where the flights land) the lanes and the scalar path agree estimate by
/// estimate in every count, and in value up to the vectorised `exp`; a flight within an ulp
/// of the segment's end could cross it on one path only (none does in this fixed case with
/// fused multiply-adds, see `tests/batch.rs`'s `same_seed_same_walks`).
#[test]
fn lanes_and_scalar_path_take_the_same_walks() {
    let m = ChromaticProcedural::new([1.0, 2.0, 4.0], |_p: Vec3| [0.5, 1.0, 2.0])
        .unwrap()
        .with_controls([0.25, 1.0, 1.5])
        .unwrap()
        .within(Aabb::unit());
    let m = Erased3(&m);
    let rays = vec![ray_x(); 2000];
    let t = vec![1.0f32; rays.len()];
    for est in Est::ALL.into_iter().filter(|e| e.has_lanes()) {
        let a = est.batch(Engine::Scalar, &m, &rays, &t, 11);
        let b = est.batch(Engine::lanes(), &m, &rays, &t, 11);
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            let counts = |e: &ChromaticEstimate<3>| {
                (
                    e.collisions,
                    e.lookups,
                    e.majorant_violations,
                    e.invalid_densities,
                    e.status,
                )
            };
            assert_eq!(counts(x), counts(y), "{est:?} #{i}");
            for c in 0..3 {
                let tol = 4e-6 * x.values[c].abs().max(1.0);
                assert!(
                    (x.values[c] - y.values[c]).abs() <= tol,
                    "{est:?} #{i} channel {c}: {x:?} vs {y:?}"
                );
            }
        }
    }
}

/// The power series and ray marching on the lanes compute what their scalar chromatic
/// path computes: the same draws, the same points (the lanes place a comb's points with the
/// scalar path's correctly rounded operations) and the same sums, so wherever the medium's
/// lane lookups are bitwise its scalar ones (voxel grids, ramps, tinted grids) the lanes
/// give bitwise the scalar estimates, values and counts, per ray and for the shared segment
/// of `estimate_channels_stats`. (Where the lane lookups differ by a few ulps, as `sin2`'s,
/// the two paths agree in distribution: `lanes_and_scalar_path_agree_in_distribution`.)
#[test]
fn marching_lanes_are_the_scalar_path_bitwise_where_lookups_are() {
    let grid = ChromaticVoxelGrid::from_fn([12, 12, 12], Aabb::unit(), |p| {
        [
            1.0 + 3.0 * p.x,
            0.2 + 5.0 * (5.0 * p.y).sin().powi(2),
            if p.z > 0.5 { 4.0 } else { 0.1 },
        ]
    })
    .unwrap();
    let mono = VoxelGrid::from_fn([12, 12, 12], Aabb::unit(), |p| {
        0.5 + 3.0 * (4.0 * p.x).sin().powi(2) * (0.5 + p.y) + 2.0 * p.z
    })
    .unwrap();
    let tinted = TintedMedium::new(&mono, [0.3, 1.0, 1.7]).unwrap();
    let ramps = ChannelStack::new([mild_ramp(), steep_ramp(), steeper_ramp()]);
    let marching = [
        Est::UnbiasedMarching,
        Est::DebiasedMarching,
        Est::SeriesCmf,
        Est::SeriesCumulative,
    ];
    let (grid, tinted, ramps) = (Erased3(&grid), Erased3(&tinted), Erased3(&ramps));
    let cases: [(&str, &Erased3, Ray, f32); 3] = [
        ("voxel grid", &grid, diagonal_ray(), 2.0),
        ("tinted voxel grid", &tinted, diagonal_ray(), f32::INFINITY),
        ("ramp stack", &ramps, ray_x(), 1.0),
    ];
    for (name, m, ray, t_max) in cases {
        let rays = fan(&ray, 600);
        let t = vec![t_max; rays.len()];
        for est in marching {
            for level in levels() {
                let lanes = Engine::Lanes(level);
                let a = est.batch(Engine::Scalar, m, &rays, &t, 21);
                let b = est.batch(lanes, m, &rays, &t, 21);
                assert_eq!(
                    chromatic_bits(&a),
                    chromatic_bits(&b),
                    "{name}, {est:?}, {level:?}"
                );
                assert!(
                    a.iter().all(|e| e.lookups > 0),
                    "{name}, {est:?}: no lookup"
                );
                let n = batch::BATCH as u64 + 200;
                let a = est.stats(Engine::Scalar, m, &ray, t_max, n, 4);
                let b = est.stats(lanes, m, &ray, t_max, n, 4);
                for c in 0..3 {
                    assert_eq!(
                        stats_bits(&a[c]),
                        stats_bits(&b[c]),
                        "{name}, {est:?}, {level:?}, channel {c}"
                    );
                }
            }
        }
    }
}

#[test]
fn lanes_and_scalar_path_agree_in_distribution() {
    let n = 20_000;
    let sine = ChromaticProcedural::tinted(
        Procedural::sin2(0.5, 2.5, 5.0, 3.0)
            .unwrap()
            .with_control(0.5)
            .unwrap(),
        [0.25, 1.0, 1.5],
    )
    .unwrap();
    let grid = ChromaticVoxelGrid::from_fn([12, 12, 12], Aabb::unit(), |p| {
        [
            1.0 + 3.0 * p.x,
            0.2 + 5.0 * (5.0 * p.y).sin().powi(2),
            2.0 * p.z,
        ]
    })
    .unwrap();
    let (sine, grid) = (Erased3(&sine), Erased3(&grid));
    let (ray, dray) = (ray_x(), diagonal_ray());
    let ests: Vec<Est> = Est::ALL.into_iter().filter(|e| e.has_lanes()).collect();
    let family = Family::new(
        "chromatic lanes and scalar path agree",
        ALPHA,
        ests.len() * 2 * 4,
    );
    for &est in &ests {
        let what = format!("{est:?}");
        let seed = common::seed_of(&what);
        let cases: [(&str, [Stats; 3], [Stats; 3]); 2] = [
            (
                "tinted sin2",
                est.stats(Engine::Scalar, &sine, &ray, 2.0, n, seed),
                est.stats(Engine::lanes(), &sine, &ray, 2.0, n, seed ^ 1),
            ),
            (
                "voxel grid",
                est.stats(Engine::Scalar, &grid, &dray, 2.0, n, seed),
                est.stats(Engine::lanes(), &grid, &dray, 2.0, n, seed ^ 1),
            ),
        ];
        for (label, a, b) in &cases {
            for c in 0..3 {
                let _ = family.equal(
                    &format!("{what} on {label}, channel {c}: mean"),
                    &value_moments(&a[c]),
                    &value_moments(&b[c]),
                );
            }
            let _ = family.equal(
                &format!("{what} on {label}: lookups"),
                &lookup_moments(&a[0]),
                &lookup_moments(&b[0]),
            );
        }
    }
    family.finish();
}

fn in_pool<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

fn stats_bits(s: &Stats) -> Vec<u64> {
    let f = [
        s.mean,
        s.variance,
        s.std_error,
        s.second_moment,
        s.second_moment_variance,
        s.mean_lookups,
        s.lookups_variance,
        s.mean_collisions,
        s.collisions_variance,
    ];
    let c = [
        s.n,
        s.collisions,
        s.with_violations,
        s.majorant_violations,
        s.with_invalid_densities,
        s.invalid_densities,
        s.budget_exhausted,
        s.overflow,
        s.invalid_input,
        s.invalid_medium,
        s.not_clean,
    ];
    f.iter().map(|x| x.to_bits()).chain(c).collect()
}

/// An estimate's values' bits, lookups, collisions, violations, invalid densities, status.
type Bits = ([u32; 3], u32, u32, [u32; 3], [u32; 3], Status);

fn chromatic_bits(e: &[ChromaticEstimate<3>]) -> Vec<Bits> {
    e.iter()
        .map(|x| {
            (
                x.values.map(f32::to_bits),
                x.lookups,
                x.collisions,
                x.majorant_violations,
                x.invalid_densities,
                x.status,
            )
        })
        .collect()
}

#[test]
fn chromatic_batches_are_bitwise_the_same_whatever_the_thread_count() {
    let grid = ChromaticVoxelGrid::from_fn([10, 10, 10], Aabb::unit(), |p| {
        [0.5 + p.x, 1.0 + 2.0 * p.y * p.z, 3.0 * p.z]
    })
    .unwrap();
    let grid = Erased3(&grid);
    let ray = diagonal_ray();
    // Not a multiple of the batch size; a NaN t_max among the rays.
    let n = 2 * batch::BATCH as u64 + 123;
    let rays = fan(&ray, batch::BATCH + 77);
    let mut t = vec![2.0f32; rays.len()];
    t[100] = f32::NAN;
    for est in Est::ALL {
        for engine in [Engine::lanes(), Engine::Scalar] {
            let run = || est.stats(engine, &grid, &ray, 2.0, n, 5);
            let (one, two) = (in_pool(1, run), in_pool(2, run));
            for c in 0..3 {
                assert_eq!(
                    stats_bits(&one[c]),
                    stats_bits(&two[c]),
                    "{est:?}, {engine:?}"
                );
            }
            let run = || est.batch(engine, &grid, &rays, &t, 9);
            let (one, two) = (in_pool(1, run), in_pool(2, run));
            assert_eq!(
                chromatic_bits(&one),
                chromatic_bits(&two),
                "{est:?}, {engine:?}"
            );
            assert!(matches!(one[100].status, Status::InvalidInput(_)));
        }
    }
    // The batch API's errors.
    let e = RatioTracking::new();
    assert_eq!(
        batch::estimate_channels_batch(&e, &grid, &rays, &[1.0], 1).unwrap_err(),
        batch::BatchError::LengthMismatch {
            rays: rays.len(),
            t_max: 1
        }
    );
    assert_eq!(
        batch::estimate_channels_stats(&e, &grid, &ray, 1.0, 0, 1).unwrap_err(),
        batch::BatchError::NoSamples
    );
    assert!(batch::estimate_channels_stats(&e, &grid, &ray, f32::NAN, 10, 1).is_err());
}

#[test]
fn every_channel_is_unbiased_on_the_lanes() {
    let ray = ray_x();
    let fog = ChromaticHomogeneous::new([0.3, 1.0, 2.5]).unwrap();
    let sine = ChromaticProcedural::tinted(
        Procedural::sin2(0.5, 2.5, 5.0, 3.0)
            .unwrap()
            .with_control(0.5)
            .unwrap(),
        [0.25, 1.0, 1.5],
    )
    .unwrap();
    let ramps = ChannelStack::new([
        mild_ramp(),
        steep_ramp(),
        steeper_ramp()
            .within(Aabb::new(Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.3, 1.0, 1.0)).unwrap()),
    ]);
    let grid = ChromaticVoxelGrid::from_fn([12, 12, 12], Aabb::unit(), |p| {
        [
            1.0 + 3.0 * p.x,
            0.2 + 5.0 * (5.0 * p.y).sin().powi(2),
            if p.z > 0.5 { 4.0 } else { 0.1 },
        ]
    })
    .unwrap();
    let dray = diagonal_ray();
    let mono_grid = VoxelGrid::from_fn([12, 12, 12], Aabb::unit(), |p| {
        0.5 + 3.0 * (4.0 * p.x).sin().powi(2) * (0.5 + p.y) + 2.0 * p.z
    })
    .unwrap();
    let sigma = [0.3f32, 1.0, 1.7];
    let tinted_grid = TintedMedium::new(&mono_grid, sigma).unwrap();
    let tau = reference::voxel_optical_depth(&mono_grid, &dray, 2.0).unwrap();
    let tinted_exact = sigma.map(|s| (-(s as f64) * tau).exp());

    type Run<'a> = Box<dyn Fn(Est, u64) -> [Stats; 3] + 'a>;
    let lanes = Engine::lanes();
    let (avg_sine, avg_grid) = (AverageRate(&sine), AverageRate(&grid));
    let grid_exact = voxel_exact(&grid, &dray, 2.0);
    let (fog, sine, ramps, grid) = (
        Erased3(&fog),
        Erased3(&sine),
        Erased3(&ramps),
        Erased3(&grid),
    );
    let (avg_sine, avg_grid) = (Erased3(&avg_sine), Erased3(&avg_grid));
    let tinted_grid = Erased3(&tinted_grid);
    let cases: Vec<(&str, [f64; 3], bool, Run)> = vec![
        (
            "homogeneous",
            exact(&fog, &ray, 1.0),
            true,
            Box::new(|e, s| e.stats(lanes, &fog, &ray, 1.0, N, s)),
        ),
        (
            "tinted sin2",
            exact(&sine, &ray, 2.0),
            true,
            Box::new(|e, s| e.stats(lanes, &sine, &ray, 2.0, N, s)),
        ),
        (
            "ramp stack",
            exact(&ramps, &ray, 1.0),
            true,
            Box::new(|e, s| e.stats(lanes, &ramps, &ray, 1.0, N, s)),
        ),
        (
            "voxel grid",
            grid_exact,
            true,
            Box::new(|e, s| e.stats(lanes, &grid, &dray, 2.0, N, s)),
        ),
        (
            "tinted voxel grid",
            tinted_exact,
            true,
            Box::new(|e, s| e.stats(lanes, &tinted_grid, &dray, 2.0, N, s)),
        ),
        // A user medium without lane lookups (the per-lane default), below the densest
        // channel's bound.
        (
            "tinted sin2, average rate",
            exact(&sine, &ray, 2.0),
            false,
            Box::new(|e, s| e.stats(lanes, &avg_sine, &ray, 2.0, N, s)),
        ),
        (
            "voxel grid, average rate",
            grid_exact,
            false,
            Box::new(|e, s| e.stats(lanes, &avg_grid, &dray, 2.0, N, s)),
        ),
    ];
    let runs = |bounding: bool| {
        Est::ALL
            .iter()
            .filter(move |e| e.has_lanes() && (bounding || !e.needs_bound()))
    };
    let n_tests: usize = cases.iter().map(|c| runs(c.2).count() * 3).sum();
    let family = Family::new("every_channel_is_unbiased_on_the_lanes", ALPHA, n_tests);
    for (i, (label, t, bounding, run)) in cases.iter().enumerate() {
        for (j, &est) in runs(*bounding).enumerate() {
            let stats = run(est, 7000 + (i * 100 + j) as u64);
            for c in 0..3 {
                assert_eq!(stats[c].not_clean, 0, "{label}, {est:?}: {:?}", stats[c]);
                let _ = family.mean(
                    &format!("{label}, {est:?}, channel {c}"),
                    &value_moments(&stats[c]),
                    t[c],
                );
            }
        }
    }
    family.finish();
}

/// Each channel's lane lookup (through `Channel`, whose `density_lanes` is the medium's
/// `densities_lanes`) against its scalar lookup, at every SIMD level, within `max_ulps`.
fn lane_densities_match<M: ChromaticMedium<3>>(name: &str, m: &M, max_ulps: u32) {
    let mut r = nulltrack::simd::EstimateRng::new(5, 5, 5);
    let mut u = move || r.next_word() as f32 / 4_294_967_296.0;
    let mut pts: Vec<Vec3> = (0..4000)
        .map(|_| Vec3::new(3.0 * u() - 1.0, 3.0 * u() - 1.0, 3.0 * u() - 1.0))
        .collect();
    pts.extend([Vec3::NAN, Vec3::ZERO, Vec3::ONE, Vec3::splat(0.5)]);
    for c in 0..3 {
        let ch = Channel::new(m, c).unwrap();
        for level in levels() {
            let lanes = dispatch!(level, simd => density_lanes_at(simd, &ch, &pts, u16::MAX));
            for (p, &d) in pts.iter().zip(&lanes) {
                let s = m.densities(*p)[c];
                let diff = if s == d || (s.is_nan() && d.is_nan()) {
                    0
                } else {
                    (s.to_bits() as i64 - d.to_bits() as i64).unsigned_abs()
                };
                assert!(
                    diff <= max_ulps as u64,
                    "{name}, channel {c}, {level:?}, at {p}: lanes {d}, scalar {s}"
                );
            }
        }
    }
}

#[test]
fn lane_densities_match_the_scalar_densities() {
    let _: Level = Level::baseline();
    lane_densities_match(
        "homogeneous",
        &ChromaticHomogeneous::new([0.3, 1.0, 2.5]).unwrap(),
        0,
    );
    let grid = ChromaticVoxelGrid::from_fn([7, 5, 6], Aabb::unit(), |p| {
        [1.0 + 3.0 * p.x, 0.2 + p.y * p.z, 2.0 * p.z]
    })
    .unwrap();
    lane_densities_match("voxel grid", &grid, 0);
    lane_densities_match(
        "tinted voxel grid",
        &TintedMedium::new(grid.channel(1).clone(), [0.3, 1.0, 1.7]).unwrap(),
        0,
    );
    lane_densities_match("gray voxel grid", &Gray::new(grid.channel(0).clone()), 0);
    lane_densities_match(
        "stack",
        &ChannelStack::new([mild_ramp(), steep_ramp(), steeper_ramp()]),
        0,
    );
    lane_densities_match("closure in a box (per-lane default)", &overdense(), 0);
    // Through math::sin: a few ulps of f32::sin, times sigma.
    let sine = ChromaticProcedural::tinted(
        Procedural::sin2(0.5, 2.5, 5.0, 3.0)
            .unwrap()
            .within(Aabb::unit()),
        [0.25, 1.0, 1.5],
    )
    .unwrap();
    lane_densities_match("tinted sin2 in a box", &sine, 4);
}
