//! What the example says of each estimator. The estimators are [`AnyEstimator::all`]: the
//! figures, the files, the plots, the equal-time images and the command line's
//! `--estimators` all follow it, and [`describe`]'s match, exhaustive on the enum, is where
//! a new estimator gets its words.

use nulltrack::AnyEstimator;
use std::sync::LazyLock;

/// One estimator of the example, with the words the plots and files use for it.
pub struct Spec {
    /// The estimator, with its default parameters.
    pub estimator: AnyEstimator,
    /// [`AnyEstimator::name`]: the name on the command line, the EXR channel's name and the
    /// files' stem (ASCII, no dot: a dot in an EXR channel name means a layer).
    pub name: &'static str,
    /// The estimator's name in words, for plots and attributes.
    pub title: &'static str,
    /// What one walk's curve looks like, for the plots' captions and the attributes.
    pub shape: &'static str,
}

impl Spec {
    /// Whether it is biased where the majorant does not bound the density (the
    /// delta-tracking family), rather than only noisier (the ratio-tracking family).
    pub fn needs_bound(&self) -> bool {
        self.estimator.needs_bounding_majorant()
    }
}

/// The title and the curve's shape of `e`.
fn describe(e: &AnyEstimator) -> (&'static str, &'static str) {
    match e {
        AnyEstimator::Delta(_) => (
            "delta tracking",
            "a step from 1 to 0 at the first real collision",
        ),
        AnyEstimator::Ratio(_) => (
            "ratio tracking",
            "piecewise constant, multiplied by 1 - mu/mubar at each collision",
        ),
        AnyEstimator::RatioDelta(_) => (
            "ratio tracking, then delta tracking below 0.1",
            "ratio tracking's steps until the weight drops below 0.1, then frozen until a real collision sets it to 0",
        ),
        AnyEstimator::ResidualRatio(_) => (
            "residual ratio tracking",
            "piecewise exponential: the control's exact exp(-mu_c t) times ratio tracking's steps on the residual",
        ),
        AnyEstimator::NextFlightDelta(_) => (
            "next-flight delta tracking",
            "a sum of exp(-mubar (t - x_i)) over the delta walk's start and null collisions: continuous, decaying",
        ),
        AnyEstimator::NextFlightRatio(_) => (
            "next-flight ratio tracking",
            "a sum of ratio weights times exp(-mubar (t - x_i)) over the start and every collision: continuous, decaying",
        ),
        AnyEstimator::PowerSeriesCumulative(_) => (
            "power series, cumulative (Georgiev et al. 2019)",
            "continuous: a randomly truncated Taylor series of exp(-tau) around the control, from one set of uniform samples",
        ),
        AnyEstimator::PowerSeriesCmf(_) => (
            "power series, p-series CMF (Georgiev et al. 2019)",
            "continuous: Poisson-CMF terms surely, then roulette; one set of samples for every distance",
        ),
        AnyEstimator::UnbiasedRayMarching(_) => (
            "unbiased ray marching (Kettunen et al. 2021)",
            "smooth: jittered combs debiased by Bhanot-Kennedy roulette; may leave [0, 1]",
        ),
        AnyEstimator::DebiasedRayMarching(_) => (
            "debiased ray marching (Misso et al. 2022)",
            "smooth: ray marching with a randomly truncated telescoping correction; may leave [0, 1]",
        ),
    }
}

/// Every estimator, in [`AnyEstimator::all`]'s order (the order the figures show them).
pub static ESTIMATORS: LazyLock<Vec<Spec>> = LazyLock::new(|| {
    AnyEstimator::all()
        .into_iter()
        .map(|estimator| {
            let (title, shape) = describe(&estimator);
            Spec {
                estimator,
                name: estimator.name(),
                title,
                shape,
            }
        })
        .collect()
});

impl std::fmt::Debug for Spec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name)
    }
}

/// The estimator named `name` ([`AnyEstimator`]'s `FromStr`; its error lists the names).
pub fn find(name: &str) -> Result<&'static Spec, String> {
    let e: AnyEstimator = name.parse().map_err(|e| format!("{e}"))?;
    Ok(ESTIMATORS
        .iter()
        .find(|s| s.estimator.name() == e.name())
        .expect("ESTIMATORS holds every estimator"))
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
