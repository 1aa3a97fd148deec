//! Loads of lane-indexed data: the gathers of the voxel grid's trilinear lookups.

use fearless_simd::{Simd, SimdBase, SimdFrom, f32x16, u32x16};

/// `data[idx]` per lane, each index first clamped to `data.len() - 1` (and to `i32::MAX`),
/// so every load is in bounds; 0 in every lane when `data` is empty.
///
/// AVX-512 and AVX2 use the hardware gathers; the other levels load lane by lane.
#[inline(always)]
pub(crate) fn gather<S: Simd>(data: &[f32], idx: u32x16<S>) -> f32x16<S> {
    let simd = idx.simd;
    if data.is_empty() {
        return f32x16::splat(simd, 0.0);
    }
    let last = (data.len() - 1).min(i32::MAX as usize) as u32;
    let idx = idx.min(last);
    #[cfg(target_arch = "x86_64")]
    {
        // The kernels live in this generic function, as `fearless_simd`'s own operations'
        // do, so that they are instantiated (and inlined) with each walk.
        fearless_simd::kernel!(
            #[inline(always)]
            fn gather16(
                token: Avx512,
                data: &[f32],
                idx: core::arch::x86_64::__m512i,
            ) -> core::arch::x86_64::__m512 {
                // SAFETY: `gather` clamped every index to `data.len() - 1` (and below 2^31,
                // so the signed offsets are the indices); scale 4 is the size of an `f32`.
                unsafe { core::arch::x86_64::_mm512_i32gather_ps::<4>(idx, data.as_ptr()) }
            }
        );
        fearless_simd::kernel!(
            #[inline(always)]
            fn gather8(
                token: Avx2,
                data: &[f32],
                idx: core::arch::x86_64::__m256i,
            ) -> core::arch::x86_64::__m256 {
                // SAFETY: as in `gather16`.
                unsafe { core::arch::x86_64::_mm256_i32gather_ps::<4>(data.as_ptr(), idx) }
            }
        );
        if let Some(t) = simd.level().as_avx512() {
            return f32x16::simd_from(simd, gather16(t, data, idx.into()));
        }
        if let Some(t) = simd.level().as_avx2() {
            let (lo, hi) = fearless_simd::SimdSplit::split(idx);
            let lo = fearless_simd::f32x8::simd_from(simd, gather8(t, data, lo.into()));
            let hi = fearless_simd::f32x8::simd_from(simd, gather8(t, data, hi.into()));
            return fearless_simd::SimdCombine::combine(lo, hi);
        }
    }
    // A loop, not `f32x16::from_fn` and a closure: a closure that is not inlined into the
    // dispatched walk is compiled without its target features, and every vector operation
    // in it becomes a call.
    let i: [u32; 16] = idx.into();
    let mut out = [0.0f32; 16];
    for l in 0..16 {
        out[l] = data[i[l] as usize];
    }
    f32x16::simd_from(simd, out)
}

/// Per lane and per offset `o` of `offsets`, the pair `(data[q + o], data[q + o + 1])`,
/// each `q` first clamped to `data.len() - 2 - max(offsets)` (and below `i32::MAX`), so every
/// load is in bounds; zeros when `data` is too short for the largest offset's pair.
///
/// The rows of a trilinear lookup: one index vector for the lane's first pair, the other
/// pairs at fixed distances from it. On AVX-512 each pair is one 64-bit element of a gather
/// whose base address carries the offset, so the offsets cost no vector additions and the
/// index is split into its two halves once for all the rows. On AVX2 each pair is one
/// 8-byte load and two shuffles sort 8 lanes' pairs into their two rows: on a Zen 2 core
/// that is 1.5 to 1.6 times the rate of ratio tracking through a voxel grid with two
/// hardware gathers per row (`taskset -c 1 target/release/examples/throughput --quick`,
/// voxel rows). Elsewhere it is two lane-by-lane loads per offset.
#[inline(always)]
pub(crate) fn gather_pairs<S: Simd, const N: usize>(
    data: &[f32],
    q: u32x16<S>,
    offsets: [usize; N],
) -> [(f32x16<S>, f32x16<S>); N] {
    let simd = q.simd;
    let reach = offsets.iter().copied().max().unwrap_or(0).saturating_add(2);
    if data.len() < reach {
        let zero = f32x16::splat(simd, 0.0);
        return [(zero, zero); N];
    }
    let last = (data.len() - reach).min(i32::MAX as usize) as u32;
    let q = q.min(last);
    // Loops, not `offsets.map` and a closure: the closure was not inlined into the
    // dispatched walk, so it ran without the walk's target features and each of its vector
    // operations (the gathers, the index clamps) was a call; on an AVX2 machine (Zen 2)
    // that cost ratio tracking through a voxel grid most of its time.
    let zero = f32x16::splat(simd, 0.0);
    let mut rows = [(zero, zero); N];
    #[cfg(target_arch = "x86_64")]
    {
        fearless_simd::kernel!(
            #[inline(always)]
            fn halves(
                token: Avx512,
                q: core::arch::x86_64::__m512i,
            ) -> [core::arch::x86_64::__m256i; 2] {
                use core::arch::x86_64::*;
                [_mm512_castsi512_si256(q), _mm512_extracti64x4_epi64::<1>(q)]
            }
        );
        fearless_simd::kernel!(
            #[inline(always)]
            fn row16(
                token: Avx512,
                data: &[f32],
                o: usize,
                q: [core::arch::x86_64::__m256i; 2],
            ) -> [core::arch::x86_64::__m512; 2] {
                use core::arch::x86_64::*;
                // SAFETY: `gather_pairs` clamped every `q` to `data.len() - 2 - max(offsets)`
                // and `o` is one of the offsets, so `data[o..]` is in bounds and the 8 bytes
                // at byte offset `4 q` from it are `data[q + o]` and `data[q + o + 1]`; the
                // offsets are below 2^31, and a gather's 8-byte elements need no alignment.
                let (a, b) = unsafe {
                    let base = data.as_ptr().add(o).cast::<f64>();
                    (
                        _mm512_i32gather_pd::<4>(q[0], base),
                        _mm512_i32gather_pd::<4>(q[1], base),
                    )
                };
                let (a, b) = (_mm512_castpd_ps(a), _mm512_castpd_ps(b));
                let even =
                    _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
                let odd =
                    _mm512_set_epi32(31, 29, 27, 25, 23, 21, 19, 17, 15, 13, 11, 9, 7, 5, 3, 1);
                [
                    _mm512_permutex2var_ps(a, even, b),
                    _mm512_permutex2var_ps(a, odd, b),
                ]
            }
        );
        fearless_simd::kernel!(
            #[inline(always)]
            fn row8(
                token: Avx2,
                data: &[f32],
                o: usize,
                q: &[u32; 8],
            ) -> [core::arch::x86_64::__m256; 2] {
                use core::arch::x86_64::*;
                // SAFETY: as in `row16`: every `q[l] + o + 1` is below `data.len()`, so each
                // 8-byte load reads `data[q + o]` and `data[q + o + 1]` (unaligned loads).
                unsafe {
                    let base = data.as_ptr().add(o);
                    let at = |l: usize| base.add(q[l] as usize).cast::<f64>();
                    // Pairs 0, 1 and 4, 5 in one register, 2, 3 and 6, 7 in the other, so
                    // that the shuffles below leave lanes 0 to 7 in order within each half.
                    let p01 = _mm_loadh_pd(_mm_load_sd(at(0)), at(1));
                    let p23 = _mm_loadh_pd(_mm_load_sd(at(2)), at(3));
                    let p45 = _mm_loadh_pd(_mm_load_sd(at(4)), at(5));
                    let p67 = _mm_loadh_pd(_mm_load_sd(at(6)), at(7));
                    let lo = _mm256_castpd_ps(_mm256_insertf128_pd::<1>(
                        _mm256_castpd128_pd256(p01),
                        p45,
                    ));
                    let hi = _mm256_castpd_ps(_mm256_insertf128_pd::<1>(
                        _mm256_castpd128_pd256(p23),
                        p67,
                    ));
                    [
                        _mm256_shuffle_ps::<0b10_00_10_00>(lo, hi),
                        _mm256_shuffle_ps::<0b11_01_11_01>(lo, hi),
                    ]
                }
            }
        );
        if let Some(t) = simd.level().as_avx2() {
            let q: [u32; 16] = q.into();
            let (q0, q1) = q.split_at(8);
            let (q0, q1): (&[u32; 8], &[u32; 8]) = (q0.try_into().unwrap(), q1.try_into().unwrap());
            for r in 0..N {
                let [a0, b0] = row8(t, data, offsets[r], q0);
                let [a1, b1] = row8(t, data, offsets[r], q1);
                let (a0, a1, b0, b1) = (
                    fearless_simd::f32x8::simd_from(simd, a0),
                    fearless_simd::f32x8::simd_from(simd, a1),
                    fearless_simd::f32x8::simd_from(simd, b0),
                    fearless_simd::f32x8::simd_from(simd, b1),
                );
                rows[r] = (
                    fearless_simd::SimdCombine::combine(a0, a1),
                    fearless_simd::SimdCombine::combine(b0, b1),
                );
            }
            return rows;
        }
        if let Some(t) = simd.level().as_avx512() {
            let q = halves(t, q.into());
            for r in 0..N {
                let [a, b] = row16(t, data, offsets[r], q);
                rows[r] = (f32x16::simd_from(simd, a), f32x16::simd_from(simd, b));
            }
            return rows;
        }
    }
    for r in 0..N {
        let o = offsets[r];
        rows[r] = (gather(&data[o..], q), gather(&data[o + 1..], q));
    }
    rows
}
