//! Rays and the distance convention.

use crate::error::InputError;
use glam::Vec3;

/// A ray `p(t) = origin + t * dir` with a unit-length direction.
///
/// [`Ray::new`] normalises the direction, so `t` is always a distance in the medium's units
/// of length and densities are per unit length: an estimate over `[0, t_max]` is the
/// transmittance over a path of length `t_max`.
///
/// ```
/// use nulltrack::{Ray, Vec3};
/// let ray = Ray::new(Vec3::ZERO, Vec3::new(0.0, 0.0, 2.0)).unwrap();
/// assert_eq!(ray.dir(), Vec3::Z);
/// assert!(Ray::new(Vec3::ZERO, Vec3::ZERO).is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    origin: Vec3,
    dir: Vec3,
}

impl Ray {
    /// A ray from `origin` along `dir`, which is normalised.
    ///
    /// Errors when a component of either vector is NaN or infinite, or when `dir` is zero.
    pub fn new(origin: Vec3, dir: Vec3) -> Result<Ray, InputError> {
        if !origin.is_finite() {
            return Err(InputError::NonFiniteOrigin);
        }
        if !dir.is_finite() {
            return Err(InputError::NonFiniteDirection);
        }
        // Scale by the largest component first, so that neither a huge nor a tiny direction
        // overflows or underflows while its length is taken.
        let big = dir.abs().max_element();
        if !(big > 0.0) {
            return Err(InputError::ZeroDirection);
        }
        let dir = (dir / big).normalize();
        Ok(Ray { origin, dir })
    }

    /// The origin.
    #[inline(always)]
    pub fn origin(&self) -> Vec3 {
        self.origin
    }

    /// The unit direction.
    #[inline(always)]
    pub fn dir(&self) -> Vec3 {
        self.dir
    }

    /// The point at distance `t`.
    #[inline(always)]
    pub fn at(&self, t: f32) -> Vec3 {
        self.origin + self.dir * t
    }
}
