use crate::Ray;
use crate::error::ParamError;
use glam::Vec3;

/// An axis-aligned box with `min < max` on every axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    min: Vec3,
    max: Vec3,
}

impl Aabb {
    /// The box from `min` to `max`. Errors when a corner is not finite or the box is empty
    /// or inverted on some axis.
    pub fn new(min: Vec3, max: Vec3) -> Result<Aabb, ParamError> {
        if !(min.is_finite() && max.is_finite() && min.cmplt(max).all()) {
            return Err(ParamError::InvalidBounds);
        }
        Ok(Aabb { min, max })
    }

    /// The unit cube `[0, 1]^3`.
    pub fn unit() -> Aabb {
        Aabb {
            min: Vec3::ZERO,
            max: Vec3::ONE,
        }
    }

    /// The lower corner.
    pub fn min(&self) -> Vec3 {
        self.min
    }

    /// The upper corner.
    pub fn max(&self) -> Vec3 {
        self.max
    }

    /// `true` when `p` is inside or on the boundary.
    #[inline(always)]
    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }

    /// The overlap of `[0, t_max]` with the ray's passage through the box, if not empty.
    ///
    /// Slab test; an axis along which the ray does not move keeps or rejects the whole ray.
    #[inline]
    pub fn clip(&self, ray: &Ray, t_max: f32) -> Option<(f32, f32)> {
        let (o, d) = (ray.origin(), ray.dir());
        let mut t0 = 0.0f32;
        let mut t1 = t_max;
        for a in 0..3 {
            if d[a] == 0.0 {
                if o[a] < self.min[a] || o[a] > self.max[a] {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / d[a];
            let (mut near, mut far) = ((self.min[a] - o[a]) * inv, (self.max[a] - o[a]) * inv);
            if near > far {
                std::mem::swap(&mut near, &mut far);
            }
            t0 = t0.max(near);
            t1 = t1.min(far);
        }
        (t0 < t1).then_some((t0, t1))
    }
}
