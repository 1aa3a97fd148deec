use super::{ChromaticMedium, ChromaticSegment, non_negative_channels};
use crate::Ray;
use crate::error::ParamError;
use crate::simd::Vec3x16;
use fearless_simd::{Simd, SimdBase, f32x16, mask32x16};
use glam::Vec3;

/// A medium of constant densities filling all space, one per channel (an RGB `sigma_t`).
///
/// Each channel's bound and control is its density, with a residual bound of 0, as
/// [`Homogeneous`](crate::Homogeneous)'s: residual ratio tracking is exact in every channel
/// (its shared residual rate is 0, so it looks nothing up). The shared majorant is the
/// largest density: ratio tracking is exact in the densest channel and weighs the others by
/// `1 - mu_c / mu_max` per collision.
///
/// ```
/// use nulltrack::medium::{ChromaticHomogeneous, ChromaticMedium};
/// use nulltrack::Vec3;
/// let fog = ChromaticHomogeneous::new([0.2, 0.5, 1.0]).unwrap();
/// assert_eq!(fog.densities(Vec3::ONE), [0.2, 0.5, 1.0]);
/// assert!(ChromaticHomogeneous::new([0.2, -0.5, 1.0]).is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChromaticHomogeneous<const N: usize> {
    densities: [f32; N],
}

impl<const N: usize> ChromaticHomogeneous<N> {
    /// The medium of densities `densities` (each finite and `>= 0`).
    pub fn new(densities: [f32; N]) -> Result<ChromaticHomogeneous<N>, ParamError> {
        Ok(ChromaticHomogeneous {
            densities: non_negative_channels("density", densities)?,
        })
    }

    /// The densities.
    pub fn density_values(&self) -> [f32; N] {
        self.densities
    }
}

impl<const N: usize> ChromaticMedium<N> for ChromaticHomogeneous<N> {
    type Majorants<'a> = std::option::IntoIter<ChromaticSegment<N>>;

    #[inline(always)]
    fn densities(&self, _p: Vec3) -> [f32; N] {
        self.densities
    }

    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, _: mask32x16<S>) -> [f32x16<S>; N] {
        // A loop, not `array::map`: it must inline into the walk (see `densities_lanes`).
        let mut out = [f32x16::splat(p.x.simd, 0.0); N];
        for (o, &d) in out.iter_mut().zip(&self.densities) {
            *o = f32x16::splat(p.x.simd, d);
        }
        out
    }

    #[inline(always)]
    fn majorants(&self, _ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        let d = self.densities;
        Some(ChromaticSegment {
            residual: 0.0,
            controls: d,
            residuals: [0.0; N],
            ..ChromaticSegment::new(0.0, t_max, d)
        })
        .into_iter()
    }

    fn optical_depths(&self, _ray: &Ray, t_max: f32) -> Option<[f64; N]> {
        Some(self.densities.map(|d| {
            if d == 0.0 {
                0.0
            } else {
                d as f64 * t_max as f64
            }
        }))
    }
}
