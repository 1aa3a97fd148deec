use super::{MajorantSegment, Medium};
use crate::Ray;
use crate::error::{ParamError, non_negative};
use crate::simd::Vec3x16;
use fearless_simd::{Simd, SimdBase, f32x16, mask32x16};
use glam::Vec3;

/// A medium of constant density filling all space.
///
/// Its majorant is the density itself and so is its control, with a residual majorant of
/// 0: residual ratio tracking is exact here, and ratio tracking is a binary estimator
/// (wrap it in [`Loosened`](super::Loosened) to study looser majorants).
///
/// ```
/// use nulltrack::{Homogeneous, Medium, Ray, Vec3};
/// let fog = Homogeneous::new(0.5).unwrap();
/// assert_eq!(fog.density(Vec3::ONE), 0.5);
/// assert!(Homogeneous::new(-1.0).is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Homogeneous {
    density: f32,
}

impl Homogeneous {
    /// A medium of density `density`, which must be finite and `>= 0`.
    pub fn new(density: f32) -> Result<Homogeneous, ParamError> {
        Ok(Homogeneous {
            density: non_negative("density", density)?,
        })
    }

    /// The density.
    pub fn density_value(&self) -> f32 {
        self.density
    }
}

impl Medium for Homogeneous {
    type Majorants<'a> = std::option::IntoIter<MajorantSegment>;

    #[inline(always)]
    fn density(&self, _p: Vec3) -> f32 {
        self.density
    }

    /// Bitwise the scalar `density`.
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, _active: mask32x16<S>) -> f32x16<S> {
        f32x16::splat(p.x.simd, self.density)
    }

    #[inline(always)]
    fn majorants(&self, _ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        let d = self.density;
        Some(MajorantSegment {
            t_min: 0.0,
            t_max,
            majorant: d,
            control: d,
            residual: 0.0,
        })
        .into_iter()
    }

    fn optical_depth(&self, _ray: &Ray, t_max: f32) -> Option<f64> {
        Some(if self.density == 0.0 {
            0.0
        } else {
            self.density as f64 * t_max as f64
        })
    }
}
