//! [`AnyEstimator`]: every estimator of the crate as one value, chosen at run time.

use super::walk::Jobs;
use super::{
    DebiasedRayMarching, DeltaTracking, Estimate, NextFlightDeltaTracking, NextFlightRatioTracking,
    PowerSeriesCmf, PowerSeriesCumulative, RatioDeltaTracking, RatioTracking,
    ResidualRatioTracking, TransmittanceEstimator, UnbiasedRayMarching,
};
use crate::{Medium, Ray};
use rand::Rng;
use std::fmt;
use std::str::FromStr;

/// Any estimator of the crate, as one value: for programs that choose the estimator at run
/// time (a command line, a configuration file, a loop over every estimator).
///
/// [`TransmittanceEstimator`] is generic over the medium and the generator, so it cannot be
/// a trait object; this enum takes that place. Each of its calls
/// ([`estimate`](TransmittanceEstimator::estimate),
/// [`estimate_curve`](TransmittanceEstimator::estimate_curve) and the batch API's
/// [`estimate_jobs`](TransmittanceEstimator::estimate_jobs)) matches on the variant once and
/// runs the concrete estimator's own implementation, monomorphic in the medium: a batch of
/// [`BATCH`](crate::batch::BATCH) estimates pays one branch, never one per estimate or per
/// step, and gives bitwise what the concrete estimator gives from the same seed.
///
/// Every estimator has a stable name ([`name`](Self::name), [`Display`](fmt::Display),
/// [`FromStr`]): `delta`, `ratio`, `ratio-delta`, `residual-ratio`, `next-flight-delta`,
/// `next-flight-ratio`, `power-series-cumulative`, `power-series-cmf`,
/// `unbiased-ray-marching`, `debiased-ray-marching`. Parsing a name gives the estimator's
/// [`Default`]; the name says which estimator, not its parameters (so a clamped
/// [`RatioTracking`] is still `ratio`). The enum is exhaustive on purpose: a program that
/// matches on it to attach its own data to each estimator is told by the compiler when one
/// is added.
///
/// ```
/// use nulltrack::{AnyEstimator, Procedural, Ray, Vec3, batch, reference};
/// let medium = Procedural::sin2(0.5, 2.5, 5.0, 3.0).unwrap();
/// let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
/// let exact = reference::transmittance(&medium, &ray, 1.0, 1e-9).unwrap();
/// let chosen: AnyEstimator = "next-flight-ratio".parse().unwrap();
/// assert_eq!(chosen.to_string(), "next-flight-ratio");
/// for e in AnyEstimator::all() {
///     let stats = batch::estimate_stats(&e, &medium, &ray, 1.0, 20_000, 7).unwrap();
///     assert!((stats.mean - exact).abs() < 5.0 * stats.std_error, "{e}");
/// }
/// assert!("ratio tracking".parse::<AnyEstimator>().is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AnyEstimator {
    /// [`DeltaTracking`], `delta`.
    Delta(DeltaTracking),
    /// [`RatioTracking`], `ratio`.
    Ratio(RatioTracking),
    /// [`RatioDeltaTracking`], `ratio-delta`.
    RatioDelta(RatioDeltaTracking),
    /// [`ResidualRatioTracking`], `residual-ratio`.
    ResidualRatio(ResidualRatioTracking),
    /// [`NextFlightDeltaTracking`], `next-flight-delta`.
    NextFlightDelta(NextFlightDeltaTracking),
    /// [`NextFlightRatioTracking`], `next-flight-ratio`.
    NextFlightRatio(NextFlightRatioTracking),
    /// [`PowerSeriesCumulative`], `power-series-cumulative`.
    PowerSeriesCumulative(PowerSeriesCumulative),
    /// [`PowerSeriesCmf`], `power-series-cmf`.
    PowerSeriesCmf(PowerSeriesCmf),
    /// [`UnbiasedRayMarching`], `unbiased-ray-marching`.
    UnbiasedRayMarching(UnbiasedRayMarching),
    /// [`DebiasedRayMarching`], `debiased-ray-marching`.
    DebiasedRayMarching(DebiasedRayMarching),
}

/// Runs `$body` with `$e` bound to the concrete estimator inside `$any`: the one match
/// every dispatching method makes.
macro_rules! dispatch {
    ($any:expr, $e:ident => $body:expr) => {
        match $any {
            AnyEstimator::Delta($e) => $body,
            AnyEstimator::Ratio($e) => $body,
            AnyEstimator::RatioDelta($e) => $body,
            AnyEstimator::ResidualRatio($e) => $body,
            AnyEstimator::NextFlightDelta($e) => $body,
            AnyEstimator::NextFlightRatio($e) => $body,
            AnyEstimator::PowerSeriesCumulative($e) => $body,
            AnyEstimator::PowerSeriesCmf($e) => $body,
            AnyEstimator::UnbiasedRayMarching($e) => $body,
            AnyEstimator::DebiasedRayMarching($e) => $body,
        }
    };
}

impl AnyEstimator {
    /// How many estimators there are: the length of [`all`](Self::all).
    pub const COUNT: usize = 10;

    /// Every estimator with its [`Default`] parameters, in the order of the crate's
    /// documentation: the null-collision trackers, then the power series and ray marching.
    pub fn all() -> [AnyEstimator; AnyEstimator::COUNT] {
        [
            DeltaTracking::default().into(),
            RatioTracking::default().into(),
            RatioDeltaTracking::default().into(),
            ResidualRatioTracking::default().into(),
            NextFlightDeltaTracking::default().into(),
            NextFlightRatioTracking::default().into(),
            PowerSeriesCumulative::default().into(),
            PowerSeriesCmf::default().into(),
            UnbiasedRayMarching::default().into(),
            DebiasedRayMarching::default().into(),
        ]
    }

    /// The estimator's stable name (see the type's documentation), which [`FromStr`] parses
    /// back.
    pub fn name(&self) -> &'static str {
        match self {
            AnyEstimator::Delta(_) => "delta",
            AnyEstimator::Ratio(_) => "ratio",
            AnyEstimator::RatioDelta(_) => "ratio-delta",
            AnyEstimator::ResidualRatio(_) => "residual-ratio",
            AnyEstimator::NextFlightDelta(_) => "next-flight-delta",
            AnyEstimator::NextFlightRatio(_) => "next-flight-ratio",
            AnyEstimator::PowerSeriesCumulative(_) => "power-series-cumulative",
            AnyEstimator::PowerSeriesCmf(_) => "power-series-cmf",
            AnyEstimator::UnbiasedRayMarching(_) => "unbiased-ray-marching",
            AnyEstimator::DebiasedRayMarching(_) => "debiased-ray-marching",
        }
    }

    /// `true` for the estimators that are biased where the majorant does not bound the
    /// density (the delta-tracking family: `delta`, `ratio-delta`, `next-flight-delta`,
    /// whose walks stop at a real collision decided with probability `mu / mubar`); the
    /// others stay unbiased for any majorant (or control) and only get noisier.
    pub fn needs_bounding_majorant(&self) -> bool {
        matches!(
            self,
            AnyEstimator::Delta(_) | AnyEstimator::RatioDelta(_) | AnyEstimator::NextFlightDelta(_)
        )
    }
}

impl TransmittanceEstimator for AnyEstimator {
    #[inline]
    fn estimate<M: Medium + ?Sized, R: Rng + ?Sized>(
        &self,
        medium: &M,
        ray: &Ray,
        t_max: f32,
        rng: &mut R,
    ) -> Estimate {
        dispatch!(self, e => e.estimate(medium, ray, t_max, rng))
    }

    #[inline]
    fn estimate_curve<M: Medium + ?Sized, R: Rng + ?Sized>(
        &self,
        medium: &M,
        ray: &Ray,
        t_max: f32,
        distances: &[f32],
        out: &mut [f32],
        rng: &mut R,
    ) -> Estimate {
        dispatch!(self, e => e.estimate_curve(medium, ray, t_max, distances, out, rng))
    }

    /// The concrete estimator's own batched form (SIMD lanes where it has them).
    #[inline]
    fn estimate_jobs<M: Medium + ?Sized>(&self, medium: &M, jobs: &Jobs<'_>, out: &mut [Estimate]) {
        dispatch!(self, e => e.estimate_jobs(medium, jobs, out))
    }
}

/// Every estimator of the enum is chromatic: the one it holds runs its chromatic form (see
/// [`ChromaticEstimator`](crate::track::ChromaticEstimator)). Spectral tracking is not in
/// the enum: it has no monochrome form other than delta tracking.
impl crate::track::ChromaticEstimator for AnyEstimator {
    #[inline]
    fn estimate_channels<
        const N: usize,
        M: crate::medium::ChromaticMedium<N> + ?Sized,
        R: Rng + ?Sized,
    >(
        &self,
        medium: &M,
        ray: &Ray,
        t_max: f32,
        rng: &mut R,
    ) -> crate::track::ChromaticEstimate<N> {
        dispatch!(self, e => e.estimate_channels(medium, ray, t_max, rng))
    }

    #[inline]
    fn estimate_channel_jobs<const N: usize, M: crate::medium::ChromaticMedium<N> + ?Sized>(
        &self,
        medium: &M,
        jobs: &Jobs<'_>,
        out: &mut [crate::track::ChromaticEstimate<N>],
    ) {
        dispatch!(self, e => e.estimate_channel_jobs(medium, jobs, out))
    }
}

impl fmt::Display for AnyEstimator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not one of [`AnyEstimator`]'s.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownEstimator {
    /// The name given.
    pub name: String,
}

impl fmt::Display for UnknownEstimator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown estimator {:?}; the estimators are", self.name)?;
        for (i, e) in AnyEstimator::all().iter().enumerate() {
            f.write_str(if i == 0 { " " } else { ", " })?;
            f.write_str(e.name())?;
        }
        Ok(())
    }
}

impl std::error::Error for UnknownEstimator {}

impl FromStr for AnyEstimator {
    type Err = UnknownEstimator;

    /// The estimator named `s` (exactly, see [`name`](AnyEstimator::name)), with its
    /// [`Default`] parameters.
    fn from_str(s: &str) -> Result<AnyEstimator, UnknownEstimator> {
        AnyEstimator::all()
            .into_iter()
            .find(|e| e.name() == s)
            .ok_or_else(|| UnknownEstimator { name: s.to_owned() })
    }
}

/// `From<Concrete> for AnyEstimator`, one per variant.
macro_rules! from_concrete {
    ($($variant:ident($t:ty)),* $(,)?) => {
        $(
            impl From<$t> for AnyEstimator {
                #[inline]
                fn from(e: $t) -> AnyEstimator {
                    AnyEstimator::$variant(e)
                }
            }
        )*
    };
}

from_concrete!(
    Delta(DeltaTracking),
    Ratio(RatioTracking),
    RatioDelta(RatioDeltaTracking),
    ResidualRatio(ResidualRatioTracking),
    NextFlightDelta(NextFlightDeltaTracking),
    NextFlightRatio(NextFlightRatioTracking),
    PowerSeriesCumulative(PowerSeriesCumulative),
    PowerSeriesCmf(PowerSeriesCmf),
    UnbiasedRayMarching(UnbiasedRayMarching),
    DebiasedRayMarching(DebiasedRayMarching),
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::fearless_simd::Level;
    use crate::{Aabb, Loosened, Procedural, Vec3, VoxelGrid};
    use rand::SeedableRng;
    use rand_pcg::Pcg64;
    use std::collections::HashSet;

    #[test]
    fn names_round_trip() {
        for e in AnyEstimator::all() {
            let parsed: AnyEstimator = e.to_string().parse().unwrap();
            assert_eq!(parsed, e);
            assert_eq!(e.to_string(), e.name());
        }
    }

    #[test]
    fn all_has_ten_distinct_estimators_under_the_issue_names() {
        let names: Vec<&str> = AnyEstimator::all().iter().map(|e| e.name()).collect();
        assert_eq!(
            names,
            [
                "delta",
                "ratio",
                "ratio-delta",
                "residual-ratio",
                "next-flight-delta",
                "next-flight-ratio",
                "power-series-cumulative",
                "power-series-cmf",
                "unbiased-ray-marching",
                "debiased-ray-marching",
            ]
        );
        assert_eq!(
            names.iter().collect::<HashSet<_>>().len(),
            AnyEstimator::COUNT
        );
        // Each entry is its own estimator's Default, under its own variant.
        let all = AnyEstimator::all();
        assert_eq!(all[0], AnyEstimator::Delta(DeltaTracking::default()));
        assert_eq!(
            all[9],
            AnyEstimator::DebiasedRayMarching(DebiasedRayMarching::default())
        );
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(std::mem::discriminant(a), std::mem::discriminant(b));
            }
        }
    }

    #[test]
    fn a_bad_name_is_a_typed_error() {
        for bad in [
            "",
            "Delta",
            "delta ",
            "ratio tracking",
            "residual",
            "power-series",
        ] {
            let err = bad.parse::<AnyEstimator>().unwrap_err();
            assert_eq!(
                err,
                UnknownEstimator {
                    name: bad.to_owned()
                }
            );
            let message = err.to_string();
            assert!(message.contains("debiased-ray-marching"), "{message}");
        }
    }

    #[test]
    fn the_delta_family_needs_a_bound() {
        let bound: Vec<&str> = AnyEstimator::all()
            .iter()
            .filter(|e| e.needs_bounding_majorant())
            .map(|e| e.name())
            .collect();
        assert_eq!(bound, ["delta", "ratio-delta", "next-flight-delta"]);
    }

    /// Two estimates are the same walk: every field bitwise.
    fn same(a: &Estimate, b: &Estimate) -> bool {
        a.value.to_bits() == b.value.to_bits()
            && (
                a.lookups,
                a.collisions,
                a.majorant_violations,
                a.invalid_densities,
                a.status,
            ) == (
                b.lookups,
                b.collisions,
                b.majorant_violations,
                b.invalid_densities,
                b.status,
            )
    }

    /// Asserts that `any`'s [`estimate_jobs`](TransmittanceEstimator::estimate_jobs) of
    /// `jobs` on `medium` is bitwise `concrete`'s.
    fn check_jobs<E: TransmittanceEstimator, M: Medium>(
        concrete: &E,
        any: &AnyEstimator,
        medium: &M,
        jobs: &Jobs,
    ) {
        let mut a = vec![Estimate::empty(); jobs.len()];
        let mut b = a.clone();
        concrete.estimate_jobs(medium, jobs, &mut a);
        any.estimate_jobs(medium, jobs, &mut b);
        for (i, (a, b)) in a.iter().zip(&b).enumerate() {
            assert!(same(a, b), "{any} job {i}: {a:?} against {b:?}");
        }
    }

    /// Asserts that `any` gives bitwise what `concrete` gives from the same seeds, on the
    /// scalar path, the curve and the batch API's jobs (a wavefront, and samples of one
    /// segment, at the best SIMD level), on a medium whose majorant is loose (every
    /// estimator walks several steps) and on a voxel grid under its majorant grid (many
    /// segments).
    fn check_same<E: TransmittanceEstimator>(concrete: E, any: AnyEstimator) {
        let ramp = Loosened::new(
            Procedural::ramp(0.5, Vec3::new(3.0, 0.0, 0.0), Aabb::unit()).unwrap(),
            2.0,
        )
        .unwrap();
        let grid = VoxelGrid::from_fn([8, 8, 8], Aabb::unit(), |p| 2.0 + 1.5 * (9.0 * p.x).sin())
            .unwrap()
            .with_majorant_resolution([4, 4, 4])
            .unwrap();
        let ray = Ray::new(Vec3::new(0.0, 0.4, 0.6), Vec3::new(1.0, 0.1, -0.2)).unwrap();
        let distances = [0.0, 0.25, 0.5, 1.0];
        let (mut out_c, mut out_a) = ([0.0f32; 4], [0.0f32; 4]);
        for seed in 0..200 {
            let (mut r1, mut r2) = (Pcg64::seed_from_u64(seed), Pcg64::seed_from_u64(seed));
            let a = concrete.estimate(&ramp, &ray, 1.0, &mut r1);
            let b = any.estimate(&ramp, &ray, 1.0, &mut r2);
            assert!(
                same(&a, &b),
                "{any} scalar seed {seed}: {a:?} against {b:?}"
            );
            let a = concrete.estimate(&grid, &ray, 1.0, &mut r1);
            let b = any.estimate(&grid, &ray, 1.0, &mut r2);
            assert!(
                same(&a, &b),
                "{any} scalar grid seed {seed}: {a:?} against {b:?}"
            );
            let a = concrete.estimate_curve(&ramp, &ray, 1.0, &distances, &mut out_c, &mut r1);
            let b = any.estimate_curve(&ramp, &ray, 1.0, &distances, &mut out_a, &mut r2);
            assert!(same(&a, &b), "{any} curve seed {seed}");
            assert_eq!(
                out_c.map(f32::to_bits),
                out_a.map(f32::to_bits),
                "{any} curve {seed}"
            );
        }
        // The batch API's jobs: lanes where the estimator has them.
        let rays: Vec<Ray> = (0..300)
            .map(|i| {
                let y = 0.05 + 0.9 * (i as f32 / 300.0);
                Ray::new(Vec3::new(0.0, y, 0.5), Vec3::new(1.0, 0.3 - y * 0.5, 0.1)).unwrap()
            })
            .collect();
        let t_max: Vec<f32> = (0..300).map(|i| 0.2 + (i % 7) as f32 * 0.15).collect();
        let wave = Jobs::rays(&rays, &t_max, 0, 11, Level::new());
        check_jobs(&concrete, &any, &grid, &wave);
        let samples = Jobs::samples(ray, 1.0, 0, 5000, 3, Level::new());
        check_jobs(&concrete, &any, &ramp, &samples);
    }

    #[test]
    fn dispatch_gives_bitwise_the_concrete_estimates() {
        let mut seen = HashSet::new();
        for any in AnyEstimator::all() {
            seen.insert(any.name());
            match any {
                AnyEstimator::Delta(e) => check_same(e, any),
                AnyEstimator::Ratio(e) => check_same(e, any),
                AnyEstimator::RatioDelta(e) => check_same(e, any),
                AnyEstimator::ResidualRatio(e) => check_same(e, any),
                AnyEstimator::NextFlightDelta(e) => check_same(e, any),
                AnyEstimator::NextFlightRatio(e) => check_same(e, any),
                AnyEstimator::PowerSeriesCumulative(e) => check_same(e, any),
                AnyEstimator::PowerSeriesCmf(e) => check_same(e, any),
                AnyEstimator::UnbiasedRayMarching(e) => check_same(e, any),
                AnyEstimator::DebiasedRayMarching(e) => check_same(e, any),
            }
        }
        assert_eq!(seen.len(), AnyEstimator::COUNT);
        // Parameters travel with the value: a non-default estimator through From.
        check_same(RatioTracking::clamped(), RatioTracking::clamped().into());
        check_same(
            UnbiasedRayMarching::plain(),
            AnyEstimator::from(UnbiasedRayMarching::plain()),
        );
    }
}
