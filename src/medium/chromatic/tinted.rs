use super::{ChromaticMedium, ChromaticSegment, non_negative_channels};
use crate::Ray;
use crate::error::ParamError;
use crate::medium::{MajorantSegment, Medium, SegmentUse};
use crate::simd::Vec3x16;
use fearless_simd::{Simd, SimdBase, f32x16, mask32x16};
use glam::Vec3;

/// Any monochrome medium times a per-channel extinction `sigma`: channel `c`'s density is
/// `sigma[c]` times the medium's, from one lookup, and its bound, control and residual are
/// `sigma[c]` times the medium's segment's, along the medium's own majorant walk.
///
/// This is how production volumes usually come (a density grid and an RGB `sigma_t`): a
/// [`VoxelGrid`](crate::VoxelGrid) or [`VdbGrid`](crate::VdbGrid) tinted this way costs one
/// lookup and one majorant walk for all channels. With `sigma` all 1 every channel is the
/// medium, bitwise (`1 * x == x`); scaling keeps every bound a bound (`s * d <= s * m` in
/// `f32` whenever `d <= m`, rounding being monotone).
///
/// ```
/// use nulltrack::medium::{ChromaticMedium, TintedMedium};
/// use nulltrack::{Aabb, Vec3, VoxelGrid};
/// let grid = VoxelGrid::from_fn([8, 8, 8], Aabb::unit(), |p| p.x).unwrap();
/// let smoke = TintedMedium::new(grid, [0.5, 1.0, 2.0]).unwrap();
/// let d = smoke.densities(Vec3::new(0.5, 0.5, 0.5));
/// assert_eq!((d[0] * 2.0, d[2]), (d[1], 2.0 * d[1]));
/// ```
#[derive(Clone, Debug)]
pub struct TintedMedium<M, const N: usize> {
    inner: M,
    sigma: [f32; N],
}

impl<M: Medium, const N: usize> TintedMedium<M, N> {
    /// `inner` times `sigma` (each finite and `>= 0`).
    pub fn new(inner: M, sigma: [f32; N]) -> Result<TintedMedium<M, N>, ParamError> {
        Ok(TintedMedium {
            inner,
            sigma: non_negative_channels("sigma", sigma)?,
        })
    }

    /// The monochrome medium.
    pub fn inner(&self) -> &M {
        &self.inner
    }

    /// The per-channel factors.
    pub fn sigma(&self) -> [f32; N] {
        self.sigma
    }
}

/// The iterator of [`TintedMedium`]'s segments.
#[derive(Clone, Debug)]
pub struct TintedMajorants<I, const N: usize> {
    inner: I,
    sigma: [f32; N],
}

impl<I: Iterator<Item = MajorantSegment>, const N: usize> Iterator for TintedMajorants<I, N> {
    type Item = ChromaticSegment<N>;
    #[inline(always)]
    fn next(&mut self) -> Option<ChromaticSegment<N>> {
        let sigma = self.sigma;
        self.inner.next().map(|s| {
            ChromaticSegment::from_channels(
                s.t_min,
                s.t_max,
                sigma.map(|k| MajorantSegment {
                    majorant: k * s.majorant,
                    control: k * s.control,
                    residual: k * s.residual,
                    ..s
                }),
            )
        })
    }
}

impl<M: Medium, const N: usize> ChromaticMedium<N> for TintedMedium<M, N> {
    type Majorants<'a>
        = TintedMajorants<M::Majorants<'a>, N>
    where
        Self: 'a;

    #[inline(always)]
    fn densities(&self, p: Vec3) -> [f32; N] {
        let d = self.inner.density(p);
        self.sigma.map(|k| k * d)
    }

    /// One lane lookup of the monochrome medium, times `sigma` per channel (the same
    /// products as [`densities`](Self::densities)).
    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; N] {
        let d = self.inner.density_lanes(p, active);
        // A loop, not `array::map`: it must inline into the walk.
        let mut out = [d; N];
        for (o, &k) in out.iter_mut().zip(&self.sigma) {
            *o = f32x16::splat(p.x.simd, k) * d;
        }
        out
    }

    #[inline(always)]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        TintedMajorants {
            inner: self.inner.majorants(ray, t_max),
            sigma: self.sigma,
        }
    }

    #[inline(always)]
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        TintedMajorants {
            inner: self.inner.majorants_for(ray, t_max, use_),
            sigma: self.sigma,
        }
    }

    fn optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; N]> {
        let tau = self.inner.optical_depth(ray, t_max)?;
        Some(
            self.sigma
                .map(|k| if k == 0.0 { 0.0 } else { k as f64 * tau }),
        )
    }
}
