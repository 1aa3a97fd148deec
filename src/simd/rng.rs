//! The per-estimate random streams of the batch API: xoshiro128++ (Blackman and Vigna 2018)
//! seeded from a hash of `(seed, ray index, sample index)`, one stream per estimate.
//!
//! A stream belongs to an estimate, not to a lane or a thread: the SIMD lanes run the same
//! generator on 16 streams at once ([`LaneRng`]), and [`EstimateRng`] is the same generator
//! one stream at a time, a [`rand::Rng`] for the scalar estimators. Both produce the same
//! `u32` sequence for the same key, so an estimate's random numbers do not depend on where
//! or with what it was computed.
//!
//! xoshiro128++ has 128 bits of state, period `2^128 - 1`, and uses only additions, shifts,
//! rotations and xors, which vectorise on every instruction set. Its state is seeded by
//! three rounds of SplitMix64's finaliser over the key, which is a bijection on each round's
//! input, so distinct keys give unrelated starting points.

use super::Real;
use core::convert::Infallible;
use fearless_simd::{Bytes, Select, Simd, SimdBase, SimdInt, f32x16, i32x16, mask32x16, u32x16};

/// SplitMix64's output function (Steele, Lea and Flood 2014): a bijective 64-bit mixer.
#[inline(always)]
const fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The hash of a seed that [`stream_state`] starts from; computed once per batch call.
#[inline(always)]
pub(crate) const fn seed_key(seed: u64) -> u64 {
    mix64(seed ^ 0x243f_6a88_85a3_08d3)
}

/// The hash of `(seed, ray)` from a seed's key; computed once per ray.
#[inline(always)]
pub(crate) const fn ray_key(seed_key: u64, ray: u64) -> u64 {
    mix64(seed_key ^ ray.wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// The xoshiro128++ state of the stream of `(seed, ray, sample)` from the ray's key.
#[inline(always)]
pub(crate) const fn stream_state(ray_key: u64, sample: u64) -> [u32; 4] {
    let a = mix64(ray_key ^ sample.wrapping_mul(0xd1b5_4a32_d192_ed03));
    let b = mix64(a ^ 0x1357_9bdf_2468_ace0);
    let s = [a as u32, (a >> 32) as u32, b as u32, (b >> 32) as u32];
    // The all-zero state is xoshiro's only fixed point.
    if s[0] == 0 && s[1] == 0 && s[2] == 0 && s[3] == 0 {
        [1, 0, 0, 0]
    } else {
        s
    }
}

/// The random stream of one estimate of the batch API: xoshiro128++ keyed by
/// `(seed, ray index, sample index)`.
///
/// [`batch::estimate_batch`](crate::batch::estimate_batch) gives ray `i` the stream
/// `EstimateRng::new(seed, i, 0)`; [`batch::estimate_stats`](crate::batch::estimate_stats)
/// gives sample `j` the stream `EstimateRng::new(seed, 0, j)`. Replaying an estimate with
/// the scalar API and this generator gives the same random numbers the batch used:
///
/// ```
/// use nulltrack::simd::EstimateRng;
/// use nulltrack::{batch, Homogeneous, Ray, RatioTracking, TransmittanceEstimator, Vec3};
/// let fog = Homogeneous::new(1.0).unwrap();
/// let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
/// let all = batch::estimate_batch_scalar(&RatioTracking::default(), &fog, &[ray; 3], &[1.0; 3], 7)
///     .unwrap();
/// let again = RatioTracking::default().estimate(&fog, &ray, 1.0, &mut EstimateRng::new(7, 2, 0));
/// assert_eq!(all[2], again);
/// ```
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EstimateRng {
    s: [u32; 4],
}

impl EstimateRng {
    /// The stream of sample `sample` of ray `ray` under `seed`.
    pub fn new(seed: u64, ray: u64, sample: u64) -> EstimateRng {
        EstimateRng::from_state(stream_state(ray_key(seed_key(seed), ray), sample))
    }

    #[inline(always)]
    pub(crate) fn from_state(s: [u32; 4]) -> EstimateRng {
        EstimateRng { s }
    }

    /// The next `u32` of the stream.
    #[inline(always)]
    pub fn next_word(&mut self) -> u32 {
        let [s0, s1, s2, s3] = self.s;
        let result = s0.wrapping_add(s3).rotate_left(7).wrapping_add(s0);
        let t = s1 << 9;
        let s2 = s2 ^ s0;
        let s3 = s3 ^ s1;
        let s1 = s1 ^ s2;
        let s0 = s0 ^ s3;
        let s2 = s2 ^ t;
        let s3 = s3.rotate_left(11);
        self.s = [s0, s1, s2, s3];
        result
    }
}

impl rand::TryRng for EstimateRng {
    type Error = Infallible;

    #[inline(always)]
    fn try_next_u32(&mut self) -> Result<u32, Infallible> {
        Ok(self.next_word())
    }

    /// Two words, the first in the low half.
    #[inline]
    fn try_next_u64(&mut self) -> Result<u64, Infallible> {
        let lo = self.next_word() as u64;
        Ok(lo | (self.next_word() as u64) << 32)
    }

    /// Little-endian words, the last one truncated.
    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Infallible> {
        for chunk in dst.chunks_mut(4) {
            let w = self.next_word().to_le_bytes();
            chunk.copy_from_slice(&w[..chunk.len()]);
        }
        Ok(())
    }
}

/// Sixteen xoshiro128++ streams, one per lane, in structure-of-arrays form.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LaneRng<S: Simd> {
    pub(crate) s: [u32x16<S>; 4],
}

#[inline(always)]
fn rotl<S: Simd>(x: u32x16<S>, k: u32) -> u32x16<S> {
    (x << k) | (x >> (32 - k))
}

impl<S: Simd> LaneRng<S> {
    /// The streams of the given states, one per lane.
    #[cfg(test)]
    pub(crate) fn from_states(simd: S, states: &[[u32; 4]; 16]) -> LaneRng<S> {
        use fearless_simd::SimdBase;
        LaneRng {
            s: core::array::from_fn(|w| u32x16::from_fn(simd, |l| states[l][w])),
        }
    }

    /// The next word of every lane's stream; every lane advances.
    #[inline(always)]
    pub(crate) fn next(&mut self) -> u32x16<S> {
        let (result, next) = self.step();
        self.s = next;
        result
    }

    /// The next word of every lane's stream; only the lanes of `m` advance.
    #[inline(always)]
    pub(crate) fn next_masked(&mut self, m: mask32x16<S>) -> u32x16<S> {
        let (result, next) = self.step();
        for (s, n) in self.s.iter_mut().zip(next) {
            *s = m.select(n, *s);
        }
        result
    }

    #[inline(always)]
    fn step(&self) -> (u32x16<S>, [u32x16<S>; 4]) {
        let [s0, s1, s2, s3] = self.s;
        let result = rotl(s0 + s3, 7) + s0;
        let t = s1 << 9;
        let s2 = s2 ^ s0;
        let s3 = s3 ^ s1;
        let s1 = s1 ^ s2;
        let s0 = s0 ^ s3;
        let s2 = s2 ^ t;
        let s3 = rotl(s3, 11);
        (result, [s0, s1, s2, s3])
    }
}

/// A random word per lane, `u32` for the scalar walks and `u32x16` for the lanes, so that
/// the walks' draws ([`uniform`], [`survival`]) are written once for both.
pub(crate) trait Word: Copy {
    /// The lanes' numbers.
    type Real: Real;
    /// `self >> 8` as a number (exact: below `2^24`).
    fn top24(self) -> Self::Real;
    /// `256 - (self & 255)` as a number (exact).
    fn low8_complement(self) -> Self::Real;
    /// Where `self >> 8` is [`LAST_CELL`].
    fn in_last_cell(self) -> <Self::Real as Real>::Mask;
    /// `ln v` of a [`survival`] draw `v` (a normal number in `(0, 1]`): `f32::ln`, and
    /// [`ln_normal`](super::math::ln_normal) on the lanes.
    fn ln(v: Self::Real) -> Self::Real;
}

/// The top 24 bits of the draw whose `1 - u` is `2^-24`.
pub(crate) const LAST_CELL: u32 = (1 << 24) - 1;

impl Word for u32 {
    type Real = f32;
    #[inline(always)]
    fn top24(self) -> f32 {
        (self >> 8) as f32
    }
    #[inline(always)]
    fn low8_complement(self) -> f32 {
        (256 - (self & 255)) as f32
    }
    #[inline(always)]
    fn in_last_cell(self) -> bool {
        self >> 8 == LAST_CELL
    }
    #[inline(always)]
    fn ln(v: f32) -> f32 {
        v.ln()
    }
}

impl<S: Simd> Word for u32x16<S> {
    type Real = f32x16<S>;
    #[inline(always)]
    fn top24(self) -> f32x16<S> {
        // Below 2^24, so the signed conversion (native on every instruction set) is exact.
        (self >> 8).bitcast::<i32x16<S>>().to_float::<f32x16<S>>()
    }
    #[inline(always)]
    fn low8_complement(self) -> f32x16<S> {
        let low = u32x16::splat(self.simd, 256) - (self & u32x16::splat(self.simd, 255));
        low.bitcast::<i32x16<S>>().to_float::<f32x16<S>>()
    }
    #[inline(always)]
    fn in_last_cell(self) -> mask32x16<S> {
        (self >> 8).simd_eq(u32x16::splat(self.simd, LAST_CELL))
    }
    #[inline(always)]
    fn ln(v: f32x16<S>) -> f32x16<S> {
        super::math::ln_normal(v)
    }
}

/// A uniform in `[0, 1)` from the top 24 bits of a word: every value is exact in `f32`, so
/// `1 - u` is in `(0, 1]` and its logarithm is finite.
#[inline(always)]
pub(crate) fn uniform<W: Word>(bits: W) -> W::Real {
    let top = bits.top24();
    top * top.splat_like(1.0 / 16_777_216.0)
}

/// The survival draw `v = 1 - u` in `(0, 1]` of a free flight `-ln(v) / rate`, from one
/// word: `1 - u` with `u` from its top 24 bits, except in the last cell (`u = 1 - 2^-24`,
/// probability `2^-24`), where the low 8 bits refine `v` to `(256 - low) 2^-32`. Without the
/// refinement no flight could exceed `16.6 / rate`, so a segment of majorant depth above
/// 16.6 could never be crossed without a tentative collision (with a tight majorant, delta
/// and ratio tracking would return 0 where `T` is up to `6e-8`); with it flights reach
/// `22.2 / rate` (`T` below `2.3e-10` per segment). Every other draw is the plain `1 - u`.
#[inline(always)]
pub(crate) fn survival<W: Word>(bits: W) -> W::Real {
    let u = uniform(bits);
    let coarse = u.splat_like(1.0) - u;
    let fine = bits.low8_complement() * u.splat_like(1.0 / 4_294_967_296.0);
    W::Real::select(bits.in_last_cell(), fine, coarse)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fearless_simd::{Level, SimdFrom, SimdMask, dispatch};

    /// 16 lanes of `LaneRng` draw, word for word, what 16 `EstimateRng`s draw, with and
    /// without masks, at every level this CPU runs.
    fn lanes_match_scalar<S: Simd>(simd: S) {
        let keys: [[u32; 4]; 16] =
            core::array::from_fn(|l| stream_state(ray_key(seed_key(42), l as u64 % 3), l as u64));
        let mut lanes = LaneRng::from_states(simd, &keys);
        let mut scalar: Vec<EstimateRng> =
            keys.iter().map(|k| EstimateRng::from_state(*k)).collect();
        for step in 0..200u64 {
            // Every third step only the odd lanes advance.
            let bits = if step % 3 == 0 { 0xaaaa } else { 0xffff };
            let w: [u32; 16] = lanes
                .next_masked(mask32x16::from_bitmask(simd, bits))
                .into();
            for (l, r) in scalar.iter_mut().enumerate() {
                if bits >> l & 1 == 1 {
                    assert_eq!(w[l], r.next_word(), "lane {l}, step {step}");
                }
            }
        }
        let w: [u32; 16] = lanes.next().into();
        for (l, r) in scalar.iter_mut().enumerate() {
            assert_eq!(w[l], r.next_word());
        }
    }

    #[test]
    fn lane_streams_are_the_scalar_streams() {
        dispatch!(Level::new(), simd => lanes_match_scalar(simd));
        dispatch!(Level::baseline(), simd => lanes_match_scalar(simd));
    }

    /// The lanes' survival draw is the scalar walk's, word for word, and the last cell's
    /// refinement reaches `2^-32`.
    fn survival_matches_scalar<S: Simd>(simd: S) {
        let edges = [
            0,
            1,
            255,
            256,
            0x8000_0000,
            0xFFFF_FE00,
            0xFFFF_FEFF,
            0xFFFF_FF00,
            0xFFFF_FF01,
            0xFFFF_FF7F,
            0xFFFF_FFFE,
            0xFFFF_FFFF,
        ];
        let mut r = EstimateRng::from_state([5, 6, 7, 8]);
        let words: Vec<u32> = edges
            .iter()
            .copied()
            .chain((0..4 * 16 - edges.len()).map(|_| r.next_word()))
            .collect();
        for chunk in words.chunks(16) {
            let bits = u32x16::simd_from(simd, <[u32; 16]>::try_from(chunk).unwrap());
            let v: [f32; 16] = survival(bits).into();
            for (l, &w) in chunk.iter().enumerate() {
                let s = survival(w);
                assert_eq!(v[l].to_bits(), s.to_bits(), "word {w:#x}");
                assert!(s > 0.0 && s <= 1.0, "word {w:#x}: {s}");
            }
        }
        let one = survival::<u32>;
        assert_eq!(one(0), 1.0);
        assert_eq!(one(0xFFFF_FEFF), 2.0 / 16_777_216.0);
        assert_eq!(one(0xFFFF_FF00), 1.0 / 16_777_216.0);
        assert_eq!(one(0xFFFF_FFFF), 1.0 / 4_294_967_296.0);
    }

    #[test]
    fn lane_survival_is_the_scalar_survival() {
        dispatch!(Level::new(), simd => survival_matches_scalar(simd));
        dispatch!(Level::baseline(), simd => survival_matches_scalar(simd));
    }

    /// The reference output of xoshiro128++ (Blackman and Vigna's `xoshiro128plusplus.c`)
    /// from the state `[1, 2, 3, 4]`.
    #[test]
    fn xoshiro128_plus_plus_reference() {
        let mut r = EstimateRng::from_state([1, 2, 3, 4]);
        let got: Vec<u32> = (0..4).map(|_| r.next_word()).collect();
        assert_eq!(got, [641, 1573767, 3222811527, 3517856514]);
    }
}
