//! Vectorised `ln`, `exp` and `sin` on 16 lanes, for the SIMD walk and lane-wise densities.
//!
//! `fearless_simd` has no transcendental functions; these are the classic range reduction
//! plus polynomial of Cephes' `logf` (evaluated by Estrin's scheme, for a shorter dependency
//! chain in the walk) and `expf`, and for `sin` a reduction by `pi` with the odd minimax
//! polynomial of Abramowitz and Stegun 4.3.97. Polynomials are evaluated with
//! `mul_add`, which is fused on AVX2 and AVX-512 and a multiply then an add on SSE2, so the
//! last bit can differ between instruction sets; the bounds below hold for both.
//!
//! # Accuracy
//!
//! Errors against the exact value (the `f64` function of the same `f32` input), in units in
//! the last place of the exact result rounded to `f32` (subnormal results: in units of the
//! subnormal spacing), measured over **every** `f32` of each range, on AVX-512 (fused
//! multiply-add) and on SSE2 (not fused). `tests/simd.rs` re-checks the bounds on samples
//! of each range at every level on every run (`exhaustive_math_bounds`, ignored by default,
//! repeats the exhaustive scan):
//!
//! | function | inputs | max error, FMA / no FMA | bound |
//! |---|---|---|---|
//! | [`ln`] | every positive `f32`, subnormals included (so every `1 - u` the walk takes) | 0.879 / 0.862 ulp | 0.9 ulp |
//! | [`exp`] | `[-104, 89]` (normal, subnormal, zero and infinite results) | 1.010 / 0.990 ulp | 1.02 ulp |
//! | [`sin`] | `[-pi/2, pi/2]` | 1.953 / 2.079 ulp | 2.1 ulp |
//! | [`sin`] | `[pi/2, 12860]` (odd: the same below `-pi/2`) | absolute 1.19e-7 / 1.35e-7 | absolute 1.4e-7 |
//!
//! The coefficients are written as published, with more digits than an `f32` holds.
//!
//! Relative errors are thus below `1.2e-7` for `ln` and `exp` and `2.5e-7` for `sin` on
//! `[-pi/2, pi/2]`; beyond, `sin`'s error is absolute (its relative error grows near the
//! zeros `k pi`, as the reduction's `pi` is a three-part `f32` constant). A density
//! `a + b sin^2(c x)` computed with it is within a few ulps of the scalar one.
//!
//! Special values follow `f32`'s functions: `ln(0) = -inf`, `ln(x < 0) = NaN`,
//! `ln(inf) = inf`; `exp(-inf) = 0`, `exp(x > 88.73) = inf`; NaN in, NaN out; `sin` of a
//! value beyond `|x| = 4096 pi` (where the three-part reduction would lose its exactness),
//! infinite or NaN is computed lane by lane with `f32::sin`.

#![allow(clippy::excessive_precision)]

use fearless_simd::Bytes;
use fearless_simd::{Select, Simd, SimdBase, SimdFloat, SimdInt, SimdMask, f32x16, i32x16, u32x16};

/// Horner's rule with `mul_add`, highest coefficient first.
#[inline(always)]
fn horner<S: Simd, const N: usize>(x: f32x16<S>, c: [f32; N]) -> f32x16<S> {
    let mut p = f32x16::splat(x.simd, c[0]);
    let mut i = 1;
    while i < N {
        p = p.mul_add(x, c[i]);
        i += 1;
    }
    p
}

/// Cephes `logf`'s polynomial: `ln(1 + f) = f - f^2/2 + f^3 P(f)` for `f` in
/// `[sqrt(1/2) - 1, sqrt(2) - 1]`.
const LN_P: [f32; 9] = [
    7.037_683_6e-2,
    -1.151_461_0e-1,
    1.167_699_9e-1,
    -1.242_014_1e-1,
    1.424_932_3e-1,
    -1.666_805_8e-1,
    2.000_071_5e-1,
    -2.499_999_4e-1,
    3.333_333_1e-1,
];
/// `ln 2 = LN2_HI + LN2_LO`, `LN2_HI` with 9 significant bits so that `e * LN2_HI` is exact.
const LN2_HI: f32 = 0.693_359_375;
const LN2_LO: f32 = -2.121_944_4e-4;

/// `ln` of positive normal `x` (NaN-free, non-zero, finite): the walk's `ln(1 - u)`.
///
/// `x = 2^e m` with `m` in `[sqrt(1/2), sqrt(2))`, found by subtracting the bits of
/// `sqrt(1/2)`; then `ln x = e ln 2 + ln m` with Cephes' polynomial in `f = m - 1`, which is
/// exact for `x` in `[sqrt(1/2), 1]` (Sterbenz), so `ln(1 - u)` keeps full relative accuracy
/// for small `u`.
#[inline(always)]
pub(crate) fn ln_normal<S: Simd>(x: f32x16<S>) -> f32x16<S> {
    let bits = x.to_bits();
    let t = bits - 0x3f35_04f3u32;
    let e: i32x16<S> = t.bitcast::<i32x16<S>>() >> 23;
    let m = f32x16::from_bits(bits - (t & 0xff80_0000u32));
    finish_ln(m - 1.0, e.to_float())
}

/// `e ln 2 + ln(1 + f)`, in Cephes' order of summation; the polynomial by Estrin's scheme,
/// whose dependency chain is half Horner's (the walk's steps are latency-bound).
#[inline(always)]
fn finish_ln<S: Simd>(f: f32x16<S>, e: f32x16<S>) -> f32x16<S> {
    let z = f * f;
    let c = LN_P;
    // c[8] + c[7] f + ... + c[0] f^8.
    let q0 = f.mul_add(c[7], c[8]);
    let q1 = f.mul_add(c[5], c[6]);
    let q2 = f.mul_add(c[3], c[4]);
    let q3 = f.mul_add(c[1], c[2]);
    let z2 = z * z;
    let r0 = z.mul_add(q1, q0);
    let r1 = z.mul_add(q3, q2);
    let p = z2.mul_add(r1, r0);
    let p = (z2 * z2).mul_add(c[0], p);
    let y = f * z * p;
    let y = e.mul_add(LN2_LO, y);
    let y = z.mul_add(-0.5, y);
    e.mul_add(LN2_HI, f + y)
}

/// The natural logarithm per lane (error below 0.9 ulp; see the [module](self) table).
///
/// ```
/// use nulltrack::simd::{fearless_simd::{Level, dispatch, f32x16, SimdBase}, math};
/// let y = dispatch!(Level::new(), simd => {
///     math::ln(f32x16::splat(simd, std::f32::consts::E))[0]
/// });
/// assert!((y - 1.0).abs() <= f32::EPSILON);
/// ```
#[inline(always)]
pub fn ln<S: Simd>(x: f32x16<S>) -> f32x16<S> {
    let simd = x.simd;
    // Subnormals are scaled into the normal range first and their exponent corrected.
    let sub = x.simd_lt(f32::MIN_POSITIVE) & x.simd_gt(0.0);
    let xs = sub.select(x * 8_388_608.0, x);
    let bits = xs.to_bits();
    let t = bits - 0x3f35_04f3u32;
    let e: i32x16<S> = t.bitcast::<i32x16<S>>() >> 23;
    let e = e - sub.select(i32x16::splat(simd, 23), i32x16::splat(simd, 0));
    let m = f32x16::from_bits(bits - (t & 0xff80_0000u32));
    let y = finish_ln(m - 1.0, e.to_float());
    let y = x
        .simd_eq(0.0)
        .select(f32x16::splat(simd, f32::NEG_INFINITY), y);
    let y = x.simd_eq(f32::INFINITY).select(x, y);
    // x < 0 and NaN.
    let bad = !(x.simd_ge(0.0));
    bad.select(f32x16::splat(simd, f32::NAN), y)
}

/// Cephes `expf`'s polynomial: `exp(r) = 1 + r + r^2 P(r)` for `|r| <= ln(2) / 2`.
const EXP_P: [f32; 6] = [
    1.987_569_1e-4,
    1.398_199_9e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    1.666_666_5e-1,
    5.000_000_1e-1,
];

/// `e^x` per lane (error below 1.02 ulp; see the [module](self) table), with gradual
/// underflow: results below `f32::MIN_POSITIVE` are rounded once to the subnormal spacing.
///
/// `x = k ln 2 + r` with `k = round(x / ln 2)` (Cody and Waite's two-part `ln 2`), then
/// `e^x = 2^k e^r` with the scale applied as `2^(k/2) 2^(k - k/2)` so that both factors are
/// normal over the whole range and the product rounds once.
///
/// ```
/// use nulltrack::simd::{fearless_simd::{Level, dispatch, f32x16, SimdBase}, math};
/// let y = dispatch!(Level::new(), simd => math::exp(f32x16::splat(simd, -1.0))[0]);
/// assert!((y - (-1.0f32).exp()).abs() <= f32::EPSILON * y);
/// ```
#[inline(always)]
pub fn exp<S: Simd>(x: f32x16<S>) -> f32x16<S> {
    let simd = x.simd;
    // Clamp with comparisons so that NaN maps to a finite value here and is restored at
    // the end; e^-104 rounds to 0 and e^89 overflows, as the unclamped values would.
    let lo = f32x16::splat(simd, -104.0);
    let hi = f32x16::splat(simd, 89.0);
    let xc = x.simd_gt(lo).select(x, lo);
    let xc = xc.simd_lt(hi).select(xc, hi);
    let k = (xc * std::f32::consts::LOG2_E).round_ties_even();
    let r = k.mul_add(-LN2_HI, xc);
    let r = k.mul_add(-LN2_LO, r);
    let z = r * r;
    let y = horner(r, EXP_P).mul_add(z, r) + 1.0;
    let ki: i32x16<S> = k.to_int();
    let k1 = ki >> 1;
    let k2 = ki - k1;
    let y = y * pow2(k1) * pow2(k2);
    x.is_nan().select(x, y)
}

/// `2^k` for `k` in `[-126, 127]`.
#[inline(always)]
fn pow2<S: Simd>(k: i32x16<S>) -> f32x16<S> {
    f32x16::from_bits(((k + 127) << 23).bitcast::<u32x16<S>>())
}

/// `pi = PI_1 + PI_2 + PI_3`; `PI_1` and `PI_2` have 12 significant bits, so `k * PI_1` and
/// `k * PI_2` are exact for `|k| < 4096`.
const PI_1: f32 = 3.141_601_562_5;
const PI_2: f32 = -8.907_169_103_622_437e-6;
const PI_3: f32 = -1.741_103_3e-9;
/// Beyond this `|x|` the reduction's `k` can reach 4096 and `sin` goes lane by lane.
const SIN_REDUCED_MAX: f32 = 4095.0 * std::f32::consts::PI;
/// Abramowitz and Stegun 4.3.97: `sin x = x (1 + a2 x^2 + ... + a10 x^10)` on
/// `[0, pi/2]` with an absolute error below `2e-9`: `a10 ... a2`, highest first.
const SIN_P: [f32; 5] = [
    -0.000_000_023_9,
    0.000_002_752_6,
    -0.000_198_409,
    0.008_333_331_5,
    -0.166_666_666_4,
];

/// `sin x` per lane (see the [module](self) table): `x = k pi + r` with `|r| <= pi/2`,
/// `sin x = (-1)^k sin r`, `sin r = r + r^3 (a2 + a4 r^2 + ...)`, clamped to `[-1, 1]` as
/// the true sine is (so that a density `a + b sin^2` never exceeds `a + b`).
///
/// ```
/// use nulltrack::simd::{fearless_simd::{Level, dispatch, f32x16, SimdBase}, math};
/// let y = dispatch!(Level::new(), simd => math::sin(f32x16::splat(simd, 1.0))[0]);
/// assert!((y - 1.0f32.sin()).abs() <= 1e-7);
/// ```
#[inline(always)]
pub fn sin<S: Simd>(x: f32x16<S>) -> f32x16<S> {
    let k = (x * std::f32::consts::FRAC_1_PI).round_ties_even();
    // Plain products and differences: the first two are exact, whatever the instruction set.
    let r = ((x - k * PI_1) - k * PI_2) - k * PI_3;
    let r2 = r * r;
    // The exact r plus a correction: the polynomial's rounding only touches the smaller term.
    let s = (r * r2).mul_add(horner(r2, SIN_P), r);
    let s = s.simd_lt(1.0).select(s, f32x16::splat(x.simd, 1.0));
    let s = s.simd_gt(-1.0).select(s, f32x16::splat(x.simd, -1.0));
    let ki: i32x16<S> = k.to_int();
    let sign = (ki << 31).bitcast::<u32x16<S>>();
    let s = f32x16::from_bits(s.to_bits() ^ sign);
    let far = !(x.abs().simd_le(SIN_REDUCED_MAX));
    if far.any_true() {
        let mut out = s;
        for l in 0..16 {
            if far.test(l) {
                out[l] = x[l].sin();
            }
        }
        out
    } else {
        s
    }
}
