use super::{MajorantSegment, Medium};
use crate::Ray;
use crate::error::{ParamError, positive};
use crate::simd::Vec3x16;
use fearless_simd::{Simd, f32x16, mask32x16};
use glam::Vec3;

/// A medium whose majorants are those of another multiplied by `k`: the looseness knob of
/// the cost-against-variance studies.
///
/// `k > 1` adds fictitious material (more null collisions); `k < 1` makes the majorant
/// fail to bound the density, which biases the delta-tracking family and leaves the
/// ratio-tracking family unbiased with larger variance. The residual majorant is scaled
/// by `k` as well; the control is kept.
#[derive(Clone, Copy, Debug)]
pub struct Loosened<M> {
    inner: M,
    k: f32,
}

impl<M: Medium> Loosened<M> {
    /// `medium` with its majorants scaled by `k`, which must be finite and `> 0`.
    pub fn new(medium: M, k: f32) -> Result<Loosened<M>, ParamError> {
        Ok(Loosened {
            inner: medium,
            k: positive("k", k)?,
        })
    }

    /// The factor.
    pub fn k(&self) -> f32 {
        self.k
    }

    /// The medium inside.
    pub fn inner(&self) -> &M {
        &self.inner
    }
}

/// The iterator of [`Loosened`]'s segments.
pub struct LoosenedMajorants<I> {
    inner: I,
    k: f32,
}

impl<I: Iterator<Item = MajorantSegment>> Iterator for LoosenedMajorants<I> {
    type Item = MajorantSegment;
    #[inline(always)]
    fn next(&mut self) -> Option<MajorantSegment> {
        self.inner.next().map(|s| MajorantSegment {
            majorant: s.majorant * self.k,
            residual: s.residual * self.k,
            ..s
        })
    }
}

impl<M: Medium> Medium for Loosened<M> {
    type Majorants<'a>
        = LoosenedMajorants<M::Majorants<'a>>
    where
        Self: 'a;

    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        self.inner.density(p)
    }

    /// The inner medium's.
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        self.inner.density_lanes(p, active)
    }

    #[inline(always)]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        LoosenedMajorants {
            inner: self.inner.majorants(ray, t_max),
            k: self.k,
        }
    }

    fn optical_depth(&self, ray: &Ray, t_max: f32) -> Option<f64> {
        self.inner.optical_depth(ray, t_max)
    }
}
