//! The table of estimators the example runs. Adding an estimator is adding one entry to
//! [`ESTIMATORS`]: the figures, the files, the plots, the equal-time images and the command
//! line's `--estimators` all follow the table.

use nulltrack::{
    DebiasedRayMarching, DeltaTracking, Estimate, Loosened, NextFlightDeltaTracking,
    NextFlightRatioTracking, PowerSeriesCmf, PowerSeriesCumulative, RatioDeltaTracking,
    RatioTracking, Ray, ResidualRatioTracking, TransmittanceEstimator, UnbiasedRayMarching,
    VoxelGrid,
};
use rand_pcg::Pcg64;

use crate::scene::Segment;

/// An estimator on the example's two media. [`TransmittanceEstimator`] is generic over the
/// medium and the generator, hence not object-safe; this trait fixes both so that the table
/// can hold any estimator.
pub trait Walk: Sync + Send {
    /// One walk's whole curve through the 1D scene (see
    /// [`TransmittanceEstimator::estimate_curve`]).
    fn curve(
        &self,
        medium: &Loosened<Segment>,
        ray: &Ray,
        t_max: f32,
        distances: &[f32],
        out: &mut [f32],
        rng: &mut Pcg64,
    ) -> Estimate;

    /// One estimate through the voxel cloud.
    fn estimate(&self, medium: &VoxelGrid, ray: &Ray, t_max: f32, rng: &mut Pcg64) -> Estimate;
}

impl<E: TransmittanceEstimator + Send> Walk for E {
    fn curve(
        &self,
        medium: &Loosened<Segment>,
        ray: &Ray,
        t_max: f32,
        distances: &[f32],
        out: &mut [f32],
        rng: &mut Pcg64,
    ) -> Estimate {
        self.estimate_curve(medium, ray, t_max, distances, out, rng)
    }

    fn estimate(&self, medium: &VoxelGrid, ray: &Ray, t_max: f32, rng: &mut Pcg64) -> Estimate {
        TransmittanceEstimator::estimate(self, medium, ray, t_max, rng)
    }
}

/// One row of the table.
pub struct Spec {
    /// The name on the command line, the EXR channel's name and the files' stem (ASCII,
    /// no dot: a dot in an EXR channel name means a layer).
    pub name: &'static str,
    /// The estimator's name in words, for plots and attributes.
    pub title: &'static str,
    /// What one walk's curve looks like, for the plots' captions and the attributes.
    pub shape: &'static str,
    /// Whether it is biased where the majorant does not bound the density (the
    /// delta-tracking family), rather than only noisier (the ratio-tracking family).
    pub needs_bound: bool,
    /// The estimator, with its parameters.
    pub make: fn() -> Box<dyn Walk>,
}

/// Every estimator the example knows, in the order the figures show them.
pub static ESTIMATORS: &[Spec] = &[
    Spec {
        name: "delta",
        title: "delta tracking",
        shape: "a step from 1 to 0 at the first real collision",
        needs_bound: true,
        make: || Box::new(DeltaTracking::default()),
    },
    Spec {
        name: "ratio",
        title: "ratio tracking",
        shape: "piecewise constant, multiplied by 1 - mu/mubar at each collision",
        needs_bound: false,
        make: || Box::new(RatioTracking::default()),
    },
    Spec {
        name: "ratio-delta",
        title: "ratio tracking, then delta tracking below 0.1",
        shape: "ratio tracking's steps until the weight drops below 0.1, then frozen until a real collision sets it to 0",
        needs_bound: true,
        make: || Box::new(RatioDeltaTracking::default()),
    },
    Spec {
        name: "residual-ratio",
        title: "residual ratio tracking",
        shape: "piecewise exponential: the control's exact exp(-mu_c t) times ratio tracking's steps on the residual",
        needs_bound: false,
        make: || Box::new(ResidualRatioTracking::default()),
    },
    Spec {
        name: "next-flight-delta",
        title: "next-flight delta tracking",
        shape: "a sum of exp(-mubar (t - x_i)) over the delta walk's start and null collisions: continuous, decaying",
        needs_bound: true,
        make: || Box::new(NextFlightDeltaTracking::default()),
    },
    Spec {
        name: "next-flight-ratio",
        title: "next-flight ratio tracking",
        shape: "a sum of ratio weights times exp(-mubar (t - x_i)) over the start and every collision: continuous, decaying",
        needs_bound: false,
        make: || Box::new(NextFlightRatioTracking::default()),
    },
    Spec {
        name: "power-series-cumulative",
        title: "power series, cumulative (Georgiev et al. 2019)",
        shape: "continuous: a randomly truncated Taylor series of exp(-tau) around the control, from one set of uniform samples",
        needs_bound: false,
        make: || Box::new(PowerSeriesCumulative::default()),
    },
    Spec {
        name: "power-series-cmf",
        title: "power series, p-series CMF (Georgiev et al. 2019)",
        shape: "continuous: Poisson-CMF terms surely, then roulette; one set of samples for every distance",
        needs_bound: false,
        make: || Box::new(PowerSeriesCmf::default()),
    },
    Spec {
        name: "unbiased-ray-marching",
        title: "unbiased ray marching (Kettunen et al. 2021)",
        shape: "smooth: jittered combs debiased by Bhanot-Kennedy roulette; may leave [0, 1]",
        needs_bound: false,
        make: || Box::new(UnbiasedRayMarching::default()),
    },
    Spec {
        name: "debiased-ray-marching",
        title: "debiased ray marching (Misso et al. 2022)",
        shape: "smooth: ray marching with a randomly truncated telescoping correction; may leave [0, 1]",
        needs_bound: false,
        make: || Box::new(DebiasedRayMarching::default()),
    },
];

impl std::fmt::Debug for Spec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name)
    }
}

/// The row named `name`.
pub fn find(name: &str) -> Option<&'static Spec> {
    ESTIMATORS.iter().find(|s| s.name == name)
}

/// The names in the table, for messages.
pub fn names() -> Vec<&'static str> {
    ESTIMATORS.iter().map(|s| s.name).collect()
}

/// A stable 64-bit hash of a name (FNV-1a), so that an estimator's random numbers depend on
/// its name and not on its place in the table: adding an estimator changes nobody's output.
pub fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
pub fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of one stream: a hash of the run's seed, the estimator's name and an index
/// (a walk's, or a pixel's), plus a salt that keeps the figures' and the images' streams apart.
pub fn stream_seed(seed: u64, estimator: &str, salt: u64, index: u64) -> u64 {
    mix(mix(mix(seed ^ name_hash(estimator)) ^ salt) ^ index)
}
