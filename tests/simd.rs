//! The vector math and the random streams of `nulltrack::simd`: the error bounds of the
//! vectorised `ln`, `exp` and `sin` that `nulltrack::simd::math` documents, on every SIMD
//! level this CPU runs, and the uniformity of `EstimateRng`'s words.
//!
//! The error bounds are deterministic scans (a dense sample of each range here; every `f32`
//! of it in the ignored `exhaustive_math_bounds`). The uniformity tests are chi-square tests
//! of one Sidak family ([`common::family::Family`]) at alpha 1e-3, fixed seeds.

use common::ALPHA;
use common::family::Family;
use nulltrack::simd::fearless_simd::{Level, Simd, SimdFrom, dispatch, f32x16};
use nulltrack::simd::{EstimateRng, math};
use rand::Rng;

mod common;

/// The SIMD levels this CPU runs: the best, AVX2 where it is not the best, and SSE2 (no
/// fused multiply-add).
fn levels() -> Vec<Level> {
    let mut v = vec![Level::new()];
    if Level::new().as_avx512().is_some()
        && let Some(t) = Level::new().as_avx2()
    {
        v.push(Level::Avx2(t));
    }
    v.push(Level::baseline());
    v
}

/// `f` on 16 lanes of `x` at a time.
fn map_lanes<S: Simd>(simd: S, x: &[f32], f: fn(f32x16<S>) -> f32x16<S>) -> Vec<f32> {
    let mut out = Vec::with_capacity(x.len());
    for chunk in x.chunks(16) {
        let mut a = [1.0f32; 16];
        a[..chunk.len()].copy_from_slice(chunk);
        let y: [f32; 16] = f(f32x16::simd_from(simd, a)).into();
        out.extend_from_slice(&y[..chunk.len()]);
    }
    out
}

/// The error of `got` in ulps of the exact value (rounded to `f32`); subnormal results
/// count in units of the subnormal spacing.
fn ulps(got: f32, exact: f64) -> f64 {
    let e = exact as f32;
    let ulp = if e.abs() < f32::MIN_POSITIVE {
        f32::from_bits(1) as f64
    } else {
        (f32::from_bits(e.abs().to_bits() + 1) - e.abs()) as f64
    };
    (got as f64 - exact).abs() / ulp
}

fn max_ulps(x: &[f32], got: &[f32], exact: impl Fn(f64) -> f64) -> (f64, f32) {
    x.iter()
        .zip(got)
        .map(|(&x, &g)| (ulps(g, exact(x as f64)), x))
        .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
}

/// The bounds of `nulltrack::simd::math`'s documentation: the exhaustive maxima over every
/// `f32` of each range, rounded up.
const LN_ULPS: f64 = 0.9;
const EXP_ULPS: f64 = 1.02;
const SIN_ULPS: f64 = 2.1;
const SIN_ABS: f64 = 1.4e-7;

#[test]
fn ln_exp_sin_error_bounds() {
    // Every 1 - u the walk takes a logarithm of: u = k 2^-24.
    let unit: Vec<f32> = (0..1u32 << 24)
        .map(|k| 1.0 - k as f32 * (1.0 / 16_777_216.0))
        .collect();
    // Positive floats, normal and subnormal, by bit pattern.
    let positive: Vec<f32> = (1..1u32 << 20)
        .map(|i| f32::from_bits(i * 2039 % 0x7f80_0000))
        .filter(|x| *x > 0.0)
        .collect();
    let exp_in: Vec<f32> = (0..1u32 << 21)
        .map(|i| -103.9 + 192.6 * i as f32 / (1u32 << 21) as f32)
        .collect();
    let sin_small: Vec<f32> = (0..1u32 << 20)
        .map(|i| {
            -std::f32::consts::FRAC_PI_2 + std::f32::consts::PI * i as f32 / (1u32 << 20) as f32
        })
        .collect();
    let sin_wide: Vec<f32> = (0..1u32 << 21)
        .map(|i| -12860.0 + 25720.0 * i as f32 / (1u32 << 21) as f32)
        .collect();
    for level in levels() {
        let (ln_unit, ln_pos, ex, s_small, s_wide) = dispatch!(level, simd => (
            map_lanes(simd, &unit, math::ln),
            map_lanes(simd, &positive, math::ln),
            map_lanes(simd, &exp_in, math::exp),
            map_lanes(simd, &sin_small, math::sin),
            map_lanes(simd, &sin_wide, math::sin),
        ));
        let (u, at) = max_ulps(&unit, &ln_unit, f64::ln);
        eprintln!("{level:?}: ln on the walk's 2^24 inputs: {u:.3} ulp (at {at:e})");
        assert!(u <= LN_ULPS, "ln: {u} ulp at {at}");
        let (u, at) = max_ulps(&positive, &ln_pos, f64::ln);
        eprintln!("{level:?}: ln on positive floats: {u:.3} ulp (at {at:e})");
        assert!(u <= LN_ULPS, "ln: {u} ulp at {at}");
        let (u, at) = max_ulps(&exp_in, &ex, f64::exp);
        eprintln!("{level:?}: exp on [-103.9, 88.7]: {u:.3} ulp (at {at})");
        assert!(u <= EXP_ULPS, "exp: {u} ulp at {at}");
        let (u, at) = max_ulps(&sin_small, &s_small, f64::sin);
        eprintln!("{level:?}: sin on [-pi/2, pi/2]: {u:.3} ulp (at {at})");
        assert!(u <= SIN_ULPS, "sin: {u} ulp at {at}");
        let abs = sin_wide
            .iter()
            .zip(&s_wide)
            .map(|(&x, &y)| (y as f64 - (x as f64).sin()).abs())
            .fold(0.0, f64::max);
        eprintln!("{level:?}: sin on |x| <= 12860: absolute {abs:.3e}");
        assert!(abs <= SIN_ABS, "sin: absolute error {abs}");
        // Special values.
        let special = [
            0.0,
            -0.0,
            -1.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            89.0,
            -104.0,
            1e30,
            -1e30,
        ];
        let (l, e, s) = dispatch!(level, simd => (
            map_lanes(simd, &special, math::ln),
            map_lanes(simd, &special, math::exp),
            map_lanes(simd, &special, math::sin),
        ));
        for (i, &x) in special.iter().enumerate() {
            let same = |a: f32, b: f32| (a.is_nan() && b.is_nan()) || a == b;
            assert!(same(l[i], x.ln()), "ln({x}) = {} not {}", l[i], x.ln());
            assert!(same(e[i], x.exp()), "exp({x}) = {} not {}", e[i], x.exp());
            // Beyond the reduction's range sin is f32::sin itself.
            if !(x.abs() <= 12860.0) {
                assert!(same(s[i], x.sin()), "sin({x}) = {} not {}", s[i], x.sin());
            }
        }
    }
}

#[test]
fn random_streams_are_uniform() {
    // Words from many streams: 4096 streams of 256 words, top 8 bits in 256 bins.
    let mut bins = [0u64; 256];
    for j in 0..4096u64 {
        let mut r = EstimateRng::new(99, 3, j);
        for _ in 0..256 {
            bins[(r.next_u32() >> 24) as usize] += 1;
        }
    }
    let chi2 = |bins: &[u64]| {
        let n: u64 = bins.iter().sum();
        let e = n as f64 / bins.len() as f64;
        bins.iter()
            .map(|&b| (b as f64 - e).powi(2) / e)
            .sum::<f64>()
    };
    let family = Family::new("random streams", ALPHA, 2);
    let _ = family.chi2("words of 4096 streams, top 8 bits", chi2(&bins), 255.0);
    // The first word of consecutive keys, which tests the seeding hash: 2^16 keys, 64 bins.
    let mut bins = [0u64; 64];
    for i in 0..1u64 << 16 {
        bins[(EstimateRng::new(1, i, i / 3).next_u32() >> 26) as usize] += 1;
    }
    let _ = family.chi2(
        "first words of consecutive keys, top 6 bits",
        chi2(&bins),
        63.0,
    );
    family.finish();
}

/// The exhaustive scan behind the documented bounds: every `f32` of each range, at every
/// level (about three minutes; `cargo test --release --test simd -- --ignored`).
#[test]
#[ignore]
fn exhaustive_math_bounds() {
    fn scan<S: Simd>(
        simd: S,
        lo: f32,
        hi: f32,
        f: fn(f32x16<S>) -> f32x16<S>,
        g: fn(f64) -> f64,
    ) -> (f64, f64) {
        let (mut worst_ulp, mut worst_abs) = (0.0f64, 0.0f64);
        let next = |x: f32| {
            if x < 0.0 {
                if x.to_bits() == 0x8000_0001 {
                    0.0
                } else {
                    f32::from_bits(x.to_bits() - 1)
                }
            } else if x == 0.0 {
                f32::from_bits(1)
            } else {
                f32::from_bits(x.to_bits() + 1)
            }
        };
        let mut x = lo;
        let mut buf = Vec::with_capacity(1 << 16);
        while x <= hi {
            buf.push(x);
            x = next(x);
            if buf.len() == 1 << 16 || x > hi {
                for (&x, &y) in buf.iter().zip(&map_lanes(simd, &buf, f)) {
                    let e = g(x as f64);
                    worst_ulp = worst_ulp.max(ulps(y, e));
                    if e.is_finite() {
                        worst_abs = worst_abs.max((y as f64 - e).abs());
                    }
                }
                buf.clear();
            }
        }
        (worst_ulp, worst_abs)
    }
    for level in levels() {
        let (ln, _) =
            dispatch!(level, simd => scan(simd, f32::from_bits(1), f32::MAX, math::ln, f64::ln));
        let (exp, _) = dispatch!(level, simd => scan(simd, -104.0, 89.0, math::exp, f64::exp));
        let (sin, _) =
            dispatch!(level, simd => scan(simd, -1.570_796_4, 1.570_796_4, math::sin, f64::sin));
        let (_, abs) =
            dispatch!(level, simd => scan(simd, 1.570_796_4, 12860.0, math::sin, f64::sin));
        eprintln!(
            "{level:?}: ln {ln:.3} ulp, exp {exp:.3} ulp, sin {sin:.3} ulp, sin absolute {abs:.3e}"
        );
        assert!(ln <= LN_ULPS && exp <= EXP_ULPS && sin <= SIN_ULPS && abs <= SIN_ABS);
    }
}
