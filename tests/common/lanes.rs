//! The SIMD levels a test runs lane code at, and lane-wise densities gathered into a `Vec`.

use nulltrack::Medium;
use nulltrack::Vec3;
use nulltrack::simd::Vec3x16;
use nulltrack::simd::fearless_simd::{Level, Simd, SimdMask, mask32x16};

/// The SIMD levels this CPU runs: the best, AVX2 where it is not the best, and SSE2 (no
/// fused multiply-add).
pub fn levels() -> Vec<Level> {
    let mut v = vec![Level::new()];
    if Level::new().as_avx512().is_some()
        && let Some(t) = Level::new().as_avx2()
    {
        v.push(Level::Avx2(t));
    }
    v.push(Level::baseline());
    v
}

/// `m.density_lanes` at `pts`, 16 at a time on `simd`, with the lanes of `mask` active (the
/// others' values are whatever the medium returns there).
pub fn density_lanes_at<S: Simd, M: Medium>(simd: S, m: &M, pts: &[Vec3], mask: u16) -> Vec<f32> {
    let mut out = Vec::with_capacity(pts.len());
    for chunk in pts.chunks(16) {
        let p = Vec3x16::from_fn(simd, |l| chunk.get(l).copied().unwrap_or(Vec3::ZERO));
        let active = mask32x16::from_bitmask(simd, mask as u64 & ((1u64 << chunk.len()) - 1));
        let d: [f32; 16] = m.density_lanes(&p, active).into();
        out.extend_from_slice(&d[..chunk.len()]);
    }
    out
}
