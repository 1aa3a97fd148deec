use super::ChannelRule;
use crate::ParamError;
use crate::error::at_least_one;
use crate::simd::{ChannelMask, Channels, Real, settle};
use crate::track::DEFAULT_MAX_COLLISIONS;
use crate::track::null_collision::{Collision, Depths, RateKind};

/// How spectral tracking sums the channels into its real and null probabilities.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SpectralNorm {
    /// The channels' average (Kutz et al. 2017's history-aware average): with equal
    /// channels the probabilities are delta tracking's, bitwise.
    #[default]
    Average,
    /// The channels' maximum.
    Maximum,
}

/// Delta tracking as spectral tracking (Kutz, Habel, Li, Novák, "Spectral and
/// decomposition tracking for rendering heterogeneous volumes", SIGGRAPH 2017): one walk of
/// tentative collisions at the shared majorant `mubar`, one real-or-null decision for all
/// channels at each, and per-channel weights that keep every channel unbiased.
///
/// At a collision with densities `mu_c` and weights `w_c` (all 1 at the start), let
/// `a = ||w_c mu_c||` and `b = ||w_c (mubar - mu_c)||` (absolute values, the norm the
/// channels' average or maximum, [`SpectralNorm`]). The collision is real with probability
/// `P_r = a / (a + b)`, and the walk ends with every channel 0; otherwise every weight is
/// multiplied by `(1 - mu_c / mubar) / P_n`, `P_n = b / (a + b)`. At the end each channel
/// scores its weight. Since `P_n > 0` wherever some `w_c (mubar - mu_c) != 0`, each channel's
/// expected factor per collision is `1 - mu_c / mubar`, ratio tracking's: every channel is
/// unbiased for any `mubar > 0` (where `mubar` fails to bound a channel its weights change
/// sign and the variance grows, and the lookups are counted as violations). With the
/// average norm and `0 <= mu_c <= mubar`, `a + b = mubar * avg |w_c|`, which the walk uses
/// (it makes equal channels reproduce [`DeltaTracking`](crate::DeltaTracking) bitwise).
///
/// Cost: one walk that ends at the first real collision, as delta tracking's, of expected
/// length set by the channels together. Estimates leave `[0, 1]` (a thin channel's weight
/// grows when a null collision was likely only because of the others). With one channel it
/// is delta tracking.
///
/// ```
/// use nulltrack::medium::ChromaticHomogeneous;
/// use nulltrack::track::{ChromaticEstimator, SpectralTracking};
/// use nulltrack::{Ray, Vec3};
/// use rand::SeedableRng;
/// let fog = ChromaticHomogeneous::new([0.5, 1.0, 2.0]).unwrap();
/// let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
/// let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
/// let n = 40_000;
/// let mut sum = [0.0f64; 3];
/// for _ in 0..n {
///     let e = SpectralTracking::new().estimate_channels(&fog, &ray, 1.0, &mut rng);
///     for c in 0..3 {
///         sum[c] += e.values[c] as f64;
///     }
/// }
/// for (c, mu) in [0.5f64, 1.0, 2.0].into_iter().enumerate() {
///     assert!((sum[c] / n as f64 - (-mu).exp()).abs() < 0.02);
/// }
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpectralTracking {
    max_collisions: u32,
    norm: SpectralNorm,
}

impl SpectralTracking {
    /// Spectral tracking with the average norm and the default collision budget,
    /// [`DEFAULT_MAX_COLLISIONS`]. It has no defining parameter, so it cannot fail.
    pub fn new() -> SpectralTracking {
        SpectralTracking {
            max_collisions: DEFAULT_MAX_COLLISIONS,
            norm: SpectralNorm::Average,
        }
    }

    /// The same estimator with the channels summed by `norm`.
    pub fn with_norm(self, norm: SpectralNorm) -> SpectralTracking {
        SpectralTracking { norm, ..self }
    }

    /// The same estimator with a collision budget of `max_collisions` (at least 1) per walk.
    pub fn with_max_collisions(self, max_collisions: u32) -> Result<SpectralTracking, ParamError> {
        Ok(SpectralTracking {
            max_collisions: at_least_one("max_collisions", max_collisions)?,
            ..self
        })
    }

    /// The collision budget of one walk.
    pub fn max_collisions(&self) -> u32 {
        self.max_collisions
    }

    /// How the channels are summed.
    pub fn norm(&self) -> SpectralNorm {
        self.norm
    }

    /// `||xs||` per lane under the norm (`zero` is 0 in every lane); the average of equal
    /// values is that value exactly.
    #[inline(always)]
    fn norm_of<const N: usize, V: Real>(&self, xs: [V; N], zero: V) -> V {
        match self.norm {
            // `f32::max` of each: a NaN never wins.
            SpectralNorm::Maximum => {
                let mut m = zero;
                for x in xs {
                    m = V::select(m.lt(x), x, m);
                }
                m
            }
            SpectralNorm::Average => average(xs, zero),
        }
    }
}

/// The average of `xs` per lane, exactly `xs[0]` where they are all equal.
#[inline(always)]
fn average<const N: usize, V: Real>(xs: [V; N], zero: V) -> V {
    let Some(&first) = xs.first() else {
        return zero;
    };
    // Loops, not iterator adapters: on the lanes everything must inline.
    let mut equal = zero.mask_like(true);
    // From -0, as `f32`'s `Sum`: `-0 + x` is `x` for every `x`.
    let mut sum = zero.splat_like(-0.0);
    for y in xs {
        equal = equal & y.eq(first);
        sum = sum + y;
    }
    V::select(equal, first, sum / zero.splat_like(N as f32))
}

impl Default for SpectralTracking {
    /// [`new`](Self::new): the average norm, the default collision budget.
    fn default() -> Self {
        SpectralTracking::new()
    }
}

impl<const N: usize> ChannelRule<N> for SpectralTracking {
    /// The channels' weights.
    type State<V: Real> = Channels<N, V>;
    const RATE: RateKind = RateKind::Majorant;
    const DECIDES: bool = true;
    const TAIL: bool = false;

    #[inline(always)]
    fn max_collisions(&self) -> u32 {
        self.max_collisions
    }

    /// Its probabilities come from the densities under the shared bound, as delta
    /// tracking's.
    #[inline(always)]
    fn segment_use(&self) -> crate::SegmentUse {
        crate::SegmentUse::Bound
    }

    #[inline(always)]
    fn start<V: Real>(&self, one: Channels<N, V>) -> Channels<N, V> {
        one
    }

    /// Per lane, with masks where the scalar form branched: every branch is computed and
    /// the lane's own is selected, so each lane computes what the scalar rule computes.
    #[inline(always)]
    fn collide<V: Real>(
        &self,
        s: &mut Channels<N, V>,
        c: &Collision<Channels<N, V>>,
        active: ChannelMask<N, V::Mask>,
    ) -> ChannelMask<N, V::Mask> {
        // The shared majorant and the decision draw are in every channel.
        let (Some(&mubar), Some(&u)) = (c.majorant.0.first(), c.u.0.first()) else {
            return active;
        };
        let zero = mubar.splat_like(0.0);
        let (w, mu) = (s.0, c.density.0);
        // Loops, not `array::map`: on the lanes everything must inline.
        let (mut null, mut wmu, mut wnull, mut wabs) = (mu, mu, mu, w);
        for i in 0..N {
            null[i] = mubar - mu[i];
            wmu[i] = (w[i] * mu[i]).abs();
            wnull[i] = (w[i] * null[i]).abs();
            wabs[i] = w[i].abs();
        }
        let a = self.norm_of::<N, V>(wmu, zero);
        let b = self.norm_of::<N, V>(wnull, zero);
        // The total `a + b`, and `P_n` times it. With the average norm and every density
        // within the bound the total is `mubar * avg |w|` in exact arithmetic, which is what
        // makes equal channels delta tracking bitwise; rounding that leaves no null
        // probability where a null collision matters falls back to `a + b`.
        let (total, p_null) = if self.norm == SpectralNorm::Average {
            let mut bounded = zero.mask_like(true);
            for m in mu {
                bounded = bounded & (m.lt(mubar) | m.eq(mubar));
            }
            let tight_total = mubar * average(wabs, zero);
            let p = tight_total - a;
            let tight = bounded & (zero.lt(p) | !zero.lt(b));
            (V::select(tight, tight_total, a + b), V::select(tight, p, b))
        } else {
            (a + b, b)
        };
        // The lanes that collide, and those whose collision is real: every weight 0, every
        // active channel done.
        let lanes = active.any_channel(zero.mask_like(false));
        let real = lanes & (u * total).lt(a);
        // A null collision with no null probability happened only by rounding: the weights
        // stay, as delta tracking's state does.
        let scale = total / mubar;
        let has_null = zero.lt(p_null) & !real;
        let mut done = active;
        for i in 0..N {
            let (wi, end) = settle(w[i] * ((null[i] / p_null) * scale));
            let update = active.0[i] & has_null;
            s.0[i] = V::select(real, zero, V::select(update, wi, w[i]));
            done.0[i] = (real & active.0[i]) | (update & end);
        }
        done
    }

    #[inline(always)]
    fn value<V: Real>(&self, s: &Channels<N, V>, _at: Depths<Channels<N, V>>) -> Channels<N, V> {
        *s
    }
}
