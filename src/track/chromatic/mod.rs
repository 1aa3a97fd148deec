//! Chromatic estimators: every channel's transmittance from one walk; see
//! [`ChromaticEstimator`].

mod lanes;
mod marching;
mod spectral;
mod walk;

pub use spectral::{SpectralNorm, SpectralTracking};

use super::null_collision::{Collision, Depths, RateKind, Tracker};
use super::walk::{Jobs, finish};
use super::{
    DebiasedRayMarching, DeltaTracking, Estimate, NextFlightDeltaTracking, NextFlightRatioTracking,
    PowerSeriesCmf, PowerSeriesCumulative, RatioDeltaTracking, RatioTracking,
    ResidualRatioTracking, Status, UnbiasedRayMarching,
};
use crate::Ray;
use crate::error::InputError;
use crate::medium::ChromaticMedium;
use crate::simd::{ChannelMask, Channels, Lanewise, Real};
use rand::Rng;

/// One chromatic estimate: every channel's transmittance from one walk, and what the walk
/// cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChromaticEstimate<const N: usize> {
    /// Per channel, the estimated transmittance.
    pub values: [f32; N],
    /// Lookups (each one evaluates every channel).
    pub lookups: u32,
    /// Tentative collisions sampled.
    pub collisions: u32,
    /// Per channel, the lookups that found its density above the bound the estimator
    /// relies on (the shared majorant; for residual ratio tracking `|density - control|`
    /// above the shared residual rate), counted while the channel's walk went on.
    pub majorant_violations: [u32; N],
    /// Per channel, the lookups that returned a NaN, infinite or negative density, each
    /// taken as 0, counted while the channel's walk went on.
    pub invalid_densities: [u32; N],
    /// How the walk ended: as [`Estimate::status`], with [`Status::Overflow`] when any
    /// channel's value is not finite ([`channel`](Self::channel) tells which).
    pub status: Status,
    /// How the walk ended before any channel's overflow was recorded.
    walk_status: Status,
}

impl<const N: usize> ChromaticEstimate<N> {
    pub(crate) fn empty() -> ChromaticEstimate<N> {
        ChromaticEstimate {
            values: [0.0; N],
            lookups: 0,
            collisions: 0,
            majorant_violations: [0; N],
            invalid_densities: [0; N],
            status: Status::Complete,
            walk_status: Status::Complete,
        }
    }

    fn invalid(e: InputError) -> ChromaticEstimate<N> {
        let mut est = ChromaticEstimate::empty();
        est.walk_status = Status::InvalidInput(e);
        est.status = est.walk_status;
        est
    }

    /// Store the values and the status they give.
    fn finish(&mut self, values: [f32; N]) {
        self.values = values;
        self.status = self.walk_status;
        for v in values {
            let mut e = Estimate::empty();
            e.status = self.status;
            finish(&mut e, v);
            self.status = e.status;
        }
    }

    /// Channel `c` as a monochrome estimate: its value and counts, the walk's cost, and the
    /// walk's status ([`Status::Overflow`] only where this channel's value is not finite).
    ///
    /// # Panics
    ///
    /// When `c >= N`.
    pub fn channel(&self, c: usize) -> Estimate {
        let mut e = Estimate {
            value: 0.0,
            lookups: self.lookups,
            collisions: self.collisions,
            majorant_violations: self.majorant_violations[c],
            invalid_densities: self.invalid_densities[c],
            status: self.walk_status,
        };
        finish(&mut e, self.values[c]);
        e
    }

    /// `true` when the walk ended normally, every value is finite and the medium answered
    /// only valid values: every channel's value is then a sample of the estimator.
    pub fn is_clean(&self) -> bool {
        self.status == Status::Complete && self.invalid_densities.iter().all(|&n| n == 0)
    }
}

/// A chromatic transmittance estimator: from one walk, an estimate of every channel's
/// `T_c = exp(-integral of density_c)` over `[0, t_max]` of a ray.
///
/// A [`ChromaticEstimator`] walks a [`ChromaticMedium<N>`]'s segments once, at each
/// segment's shared rate, looks every channel up once per tentative collision, and runs the
/// collision rule on every channel. Each channel's estimate is unbiased on its own.
///
/// | estimator | chromatic form | each channel |
/// | --- | --- | --- |
/// | [`RatioTracking`] | per-channel weights `prod (1 - mu_c / mubar)` at the shared rate | unbiased for any shared rate `> 0` |
/// | [`ResidualRatioTracking`] | per-channel controls, shared residual rate, per-channel weights and `exp(-tau_c)` | unbiased for any shared residual rate `> 0` |
/// | [`NextFlightRatioTracking`] | per-channel running products and sums, shared `Tbar` | unbiased for any shared rate `> 0` |
/// | [`SpectralTracking`] | delta tracking as spectral tracking (Kutz et al. 2017): one real/null decision from all channels, per-channel weights | unbiased for any shared rate `> 0` |
/// | [`DeltaTracking`] | each channel its own delta tracking on the shared walk and draws: a channel ends at its own real collision, the walk at the last | unbiased when the shared rate bounds the channel |
/// | [`RatioDeltaTracking`], [`NextFlightDeltaTracking`] | as delta tracking: each channel its own rule on the shared walk and draws | as their monochrome forms |
/// | [`UnbiasedRayMarching`], [`DebiasedRayMarching`] | one comb (the same points and draws) for every channel, per-channel sums and estimates | as their monochrome forms, with the shared majorant as control |
/// | [`PowerSeriesCmf`], [`PowerSeriesCumulative`] | the same draws and points for every channel while their roulettes agree, then the channel's own | as their monochrome forms, with the shared majorant as control |
///
/// Each channel of the per-channel forms computes what its monochrome estimator computes on
/// the same walk; the walk goes on while any channel's does, so it costs the largest of the
/// channels' walks at the shared rate, not their sum. Spectral tracking instead ends the
/// walk for every channel at once, at a real collision chosen from all channels, and makes
/// up for the others with weights: its cost is one walk to the first real collision, its
/// variance above delta tracking's in the thinner channels and below it in the denser ones
/// (see the figures).
///
/// The power series and ray marching are written once over a density per point and a
/// random stream; their chromatic form runs that algorithm once per channel on the shared
/// majorant's segments, with channel 0's random draws replayed to the other channels
/// (falling back to the caller's stream at the first draw channel 0 did not make) and
/// channel 0's lookups (point and every channel's density) read back while a channel asks
/// for the same points in the same order; a point not in that record is looked up afresh
/// and counted. Each channel is then exactly its monochrome estimator with the shared
/// majorant as control, on independent uniform draws: unbiased as that estimator is. Ray
/// marching asks the same points whatever the densities and shares every lookup; the power
/// series share theirs until a roulette differs. Cost: one walk of lookups, `N` times the
/// arithmetic, two small allocations per estimate.
///
/// No estimator is left out: delta tracking is chromatic in two ways, each channel its own
/// delta tracking on the shared walk ([`DeltaTracking`], what the monochrome estimator is)
/// or [`SpectralTracking`] (one termination for all channels, which changes it into a
/// weighted estimator).
///
/// # Batches
///
/// [`batch::estimate_channels_batch`](crate::batch::estimate_channels_batch) and
/// [`batch::estimate_channels_stats`](crate::batch::estimate_channels_stats) run many
/// chromatic estimates ([`estimate_channel_jobs`](ChromaticEstimator::estimate_channel_jobs)).
/// The null-collision trackers and spectral tracking run on 16 SIMD lanes, each lane one
/// walk of all `N` channels (the rules and the collision step written once over the
/// channels' number type: `f32` for one walk, `f32x16` for 16; the densities from
/// [`ChromaticMedium::densities_lanes`]); with equal channels each channel is bitwise the
/// monochrome lane walk's estimate. The power series and ray marching put the lanes across
/// one estimate's lookups, as their monochrome batches do: channel 0's run looks a block of
/// up to 16 comb points (or sure terms) up in one [`ChromaticMedium::densities_lanes`]
/// call, recording every channel's densities, and the other channels read them back; with
/// equal channels each channel is bitwise the monochrome lanes' estimate, and wherever the
/// medium's lane lookups are bitwise its scalar ones the lanes are bitwise the scalar
/// chromatic path (elsewhere they agree in distribution). The cumulative power series,
/// whose every lookup depends on the one before, runs its scalar estimate per job.
///
/// # Figures
///
/// One 3-channel walk against three monochrome walks (each with its own channel's bounds),
/// from `taskset -c 1 cargo run --release --example chromatic` (200000 estimates a row,
/// one run on a shared machine; the example's docs explain the columns). Efficiency is
/// `1 / (variance * cost)` of the chromatic walk over that of the three monochrome walks,
/// per channel (R, G, B, the densest last), by lookups and by time:
///
/// | medium | estimator | lookups c/m | var c/m | eff by lookups | eff by time |
/// | --- | --- | --- | --- | --- | --- |
/// | tinted sin2 | ratio | 0.57 | 0.19, 0.33, 1.00 | 9.2, 5.3, 1.7 | 7.5, 4.3, 1.4 |
/// | tinted sin2 | residual ratio | 0.48 | 0.14, 0.23, 0.47 | 15.1, 9.3, 4.5 | 11.3, 7.0, 3.4 |
/// | chromatic cloud (48^3, 3 grids) | ratio | 0.55 | 0.18, 0.26, 1.07 | 10.1, 7.1, 1.7 | 4.3, 3.0, 0.74 |
/// | tinted cloud (1 grid x RGB) | ratio | 0.48 | 0.26, 0.44, 1.04 | 7.9, 4.8, 2.0 | 7.0, 4.2, 1.8 |
/// | tinted cloud | delta (per channel) | 0.70 | 1.00, 0.98, 1.00 | 1.4, 1.5, 1.4 | 1.5, 1.6, 1.5 |
/// | tinted cloud | spectral (average) | 0.53 | 2.51, 0.78, 0.55 | 0.75, 2.4, 3.5 | 0.68, 2.2, 3.1 |
/// | tinted cloud | unbiased ray marching | 0.44 | 0.001, 0.06, 1.00 | 2083, 40, 2.3 | 1412, 27, 1.5 |
/// | tinted cloud | power series (cumulative) | 1.62 | 0.16, 0.39, 0.99 | 3.9, 1.6, 0.62 | 7.7, 3.2, 1.2 |
///
/// Ratio tracking weighs a thin channel by factors near 1 at the dense channel's rate: far
/// less variance for the thin channels, the dense channel's as before, about half the
/// lookups of three walks. Spectral tracking costs one walk that ends at the first real
/// collision: the dense channels gain, the thinnest loses (its weight grows at nulls the
/// others made likely). The marching estimators size their comb for the densest channel,
/// which resolves the thinner ones nearly exactly; the cumulative power series' roulettes
/// differ between channels, so they share few lookups. On the 3-grid cloud each lookup
/// interpolates three grids: twice the time per lookup of a monochrome one, which the
/// tinted form avoids. Homogeneous fog (1 to 2 lookups a walk) is too short to time.
///
/// # Monochrome equivalence
///
/// With every channel equal ([`Gray`](crate::medium::Gray)), every chromatic estimator
/// gives in every channel bitwise the estimate of its monochrome counterpart with the same
/// generator, values and counts alike (`tests/chromatic.rs`). Spectral tracking's
/// counterpart is [`DeltaTracking`], with the average norm and where the majorant bounds
/// the density: above it delta tracking is biased (`exp(-integral min(mu, mubar))`) and
/// spectral tracking is not, and the maximum norm's probability is formed from a sum, equal
/// to delta tracking's up to rounding only.
///
///
/// ```
/// use nulltrack::medium::ChromaticHomogeneous;
/// use nulltrack::track::ChromaticEstimator;
/// use nulltrack::{RatioTracking, Ray, Vec3};
/// use rand::SeedableRng;
/// let fog = ChromaticHomogeneous::new([0.5, 1.0, 2.0]).unwrap();
/// let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
/// let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
/// let n = 20_000;
/// let mut sum = [0.0f64; 3];
/// for _ in 0..n {
///     let e = RatioTracking::new().estimate_channels(&fog, &ray, 1.0, &mut rng);
///     for c in 0..3 {
///         sum[c] += e.values[c] as f64;
///     }
/// }
/// for (c, mu) in [0.5f64, 1.0, 2.0].into_iter().enumerate() {
///     assert!((sum[c] / n as f64 - (-mu).exp()).abs() < 0.01);
/// }
/// ```
pub trait ChromaticEstimator: Sync {
    /// One estimate of every channel's transmittance over `[0, t_max]` of `ray` (`t_max`
    /// may be `f32::INFINITY`; NaN or negative gives `Status::InvalidInput`).
    fn estimate_channels<const N: usize, M: ChromaticMedium<N> + ?Sized, R: Rng + ?Sized>(
        &self,
        medium: &M,
        ray: &Ray,
        t_max: f32,
        rng: &mut R,
    ) -> ChromaticEstimate<N>;

    /// One estimate per job of `jobs` into `out` (which is as long as `jobs`): the engine of
    /// the chromatic batch API ([`batch::estimate_channels_batch`](crate::batch) and
    /// [`batch::estimate_channels_stats`](crate::batch)), called once per batch of up to
    /// [`BATCH`](crate::batch::BATCH) estimates inside a rayon task.
    ///
    /// The default runs [`estimate_channels`](Self::estimate_channels) once per job with the
    /// job's own stream ([`Job::rng`](crate::batch::Job::rng)), [`scalar_channel_jobs`]: the
    /// channels side by side in one walk's numbers. The null-collision trackers and
    /// [`SpectralTracking`] override it with 16 SIMD lanes at the jobs'
    /// [`level`](crate::batch::Jobs::level), each lane one walk of all `N` channels (the
    /// faster of the two layouts on walks of more than a couple of collisions; see the
    /// figures in `examples/chromatic.rs`); the power series and ray marching override it
    /// with their lanes across one estimate's lookups (the cumulative power series keeps the
    /// default, as its monochrome batch does). An override must give each job the estimate of its own stream, independent
    /// of the other jobs.
    fn estimate_channel_jobs<const N: usize, M: ChromaticMedium<N> + ?Sized>(
        &self,
        medium: &M,
        jobs: &Jobs<'_>,
        out: &mut [ChromaticEstimate<N>],
    ) {
        scalar_channel_jobs(self, medium, jobs, out)
    }
}

/// The scalar chromatic engine: one [`estimate_channels`](ChromaticEstimator::estimate_channels)
/// per job, with the job's own stream, into `out` (as long as `jobs`). The default of
/// [`ChromaticEstimator::estimate_channel_jobs`].
pub fn scalar_channel_jobs<
    const N: usize,
    E: ChromaticEstimator + ?Sized,
    M: ChromaticMedium<N> + ?Sized,
>(
    estimator: &E,
    medium: &M,
    jobs: &Jobs<'_>,
    out: &mut [ChromaticEstimate<N>],
) {
    for (i, o) in out.iter_mut().enumerate().take(jobs.len()) {
        let job = jobs.get(i);
        *o = estimator.estimate_channels(medium, &job.ray, job.t_max, &mut job.rng());
    }
}

/// A collision rule of the chromatic walks: the monochrome trackers' rules run on
/// [`Channels`], and spectral tracking's, which looks at every channel at once.
///
/// Written once over the channels' number type `V`: `f32` for the scalar chromatic walk
/// ([`walk`]), `f32x16` for the lane walk ([`lanes`]: 16 walks of `N` channels).
pub(crate) trait ChannelRule<const N: usize>: Sync {
    /// The walk's state, per lane.
    type State<V: Real>: Lanewise<Channels<N, V>>;
    /// Which shared rate the walk samples at.
    const RATE: RateKind;
    /// Whether the rule draws a uniform at each collision.
    const DECIDES: bool;
    /// Whether the estimate still depends on the rate's depth after the walk stopped.
    const TAIL: bool;
    /// The collision budget of one walk.
    fn max_collisions(&self) -> u32;
    /// What the walk uses the segments for ([`Medium::majorants_for`](crate::Medium)), and
    /// whether a density above the rate is a violation ([`crate::SegmentUse::bounds`]).
    fn segment_use(&self) -> crate::SegmentUse;
    /// The state of a fresh walk; `one` is 1 in every channel and lane.
    fn start<V: Real>(&self, one: Channels<N, V>) -> Self::State<V>;
    /// Process a collision in the `active` channels (of the lanes that collide); returns
    /// the channels whose walk ends there.
    fn collide<V: Real>(
        &self,
        s: &mut Self::State<V>,
        c: &Collision<Channels<N, V>>,
        active: ChannelMask<N, V::Mask>,
    ) -> ChannelMask<N, V::Mask>;
    /// The estimate of every channel's `T(t)` past every collision, given the depths at `t`.
    fn value<V: Real>(&self, s: &Self::State<V>, at: Depths<Channels<N, V>>) -> Channels<N, V>;
}

impl<E: Tracker, const N: usize> ChannelRule<N> for E {
    type State<V: Real> = E::State<Channels<N, V>>;
    const RATE: RateKind = E::RATE;
    const DECIDES: bool = E::DECIDES;
    const TAIL: bool = E::TAIL;

    #[inline(always)]
    fn max_collisions(&self) -> u32 {
        Tracker::max_collisions(self)
    }

    #[inline(always)]
    fn segment_use(&self) -> crate::SegmentUse {
        Tracker::segment_use(self)
    }

    #[inline(always)]
    fn start<V: Real>(&self, one: Channels<N, V>) -> Self::State<V> {
        Tracker::start(self, one)
    }

    #[inline(always)]
    fn collide<V: Real>(
        &self,
        s: &mut Self::State<V>,
        c: &Collision<Channels<N, V>>,
        active: ChannelMask<N, V::Mask>,
    ) -> ChannelMask<N, V::Mask> {
        Tracker::collide(self, s, c, active)
    }

    #[inline(always)]
    fn value<V: Real>(&self, s: &Self::State<V>, at: Depths<Channels<N, V>>) -> Channels<N, V> {
        Tracker::value(self, s, at)
    }
}

/// Implements [`ChromaticEstimator`] by `$run` (the chromatic walk of the type's rule, or
/// the marching estimators' runs per channel) and its batches by `$jobs` (the lane walk's
/// dispatch, or the scalar engine).
macro_rules! chromatic_estimator {
    ($run:path, $jobs:path: $($t:ty),+) => {$(
        impl ChromaticEstimator for $t {
            #[inline]
            fn estimate_channels<const N: usize, M: ChromaticMedium<N> + ?Sized, R: Rng + ?Sized>(
                &self,
                medium: &M,
                ray: &Ray,
                t_max: f32,
                rng: &mut R,
            ) -> ChromaticEstimate<N> {
                $run(self, medium, ray, t_max, rng)
            }

            #[inline]
            fn estimate_channel_jobs<const N: usize, M: ChromaticMedium<N> + ?Sized>(
                &self,
                medium: &M,
                jobs: &Jobs<'_>,
                out: &mut [ChromaticEstimate<N>],
            ) {
                $jobs(self, medium, jobs, out)
            }
        }
    )+};
}
chromatic_estimator!(
    walk::run, lanes::dispatch: RatioTracking,
    ResidualRatioTracking,
    NextFlightRatioTracking,
    DeltaTracking,
    RatioDeltaTracking,
    NextFlightDeltaTracking,
    SpectralTracking
);
chromatic_estimator!(
    marching::run, marching::jobs: UnbiasedRayMarching,
    DebiasedRayMarching,
    PowerSeriesCmf,
    PowerSeriesCumulative
);
