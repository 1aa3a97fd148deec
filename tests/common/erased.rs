//! One medium type for every medium a test samples: [`Erased`].
//!
//! Every estimator is generic over its medium, and the batch path compiles each walk once per
//! SIMD level (AVX-512, AVX2, SSE2 on x86-64). A test file that loops every estimator of
//! `AnyEstimator::all()` over a dozen medium types compiled all of that a dozen times: the
//! test binaries took far longer to build than to run. [`Erased`] puts a medium behind a
//! trait object, so the walks are compiled once per estimator, whatever the medium.
//!
//! Nothing of the medium is lost on the way: `density` and `optical_depth` are forwarded,
//! the majorant segments (for every `SegmentUse`) are the medium's own iterator (boxed, still lazy), and
//! `density_lanes` runs the medium's own lane lookup at the level of the walk that calls it
//! (the sixteen points cross the trait object as arrays). Only the inlining of the medium
//! into the walk differs, which changes no value: the lanes' densities are the medium's
//! (`tests/batch.rs` checks those against `density`, per medium type), and the suites that
//! pin bitwise values or speeds (value_stability, the benches) use the concrete types.

use nulltrack::simd::Vec3x16;
use nulltrack::simd::fearless_simd::{self, Level, Simd, SimdBase, SimdFrom, f32x16, mask32x16};
use nulltrack::{MajorantSegment, Medium, Ray, SegmentUse, Vec3};

/// What [`Erased`] needs of a medium, as an object-safe trait (implemented for every
/// [`Medium`]).
pub trait DynMedium: Sync {
    fn dyn_density(&self, p: Vec3) -> f32;
    fn dyn_majorants<'a>(
        &'a self,
        ray: &Ray,
        t_max: f32,
    ) -> Box<dyn Iterator<Item = MajorantSegment> + 'a>;
    fn dyn_majorants_for<'a>(
        &'a self,
        ray: &Ray,
        t_max: f32,
        use_: SegmentUse,
    ) -> Box<dyn Iterator<Item = MajorantSegment> + 'a>;
    fn dyn_density_lanes(&self, level: Level, p: &[[f32; 16]; 3], active: &[i32; 16]) -> [f32; 16];
    fn dyn_optical_depth(&self, ray: &Ray, t_max: f32) -> Option<f64>;
}

impl<M: Medium> DynMedium for M {
    fn dyn_density(&self, p: Vec3) -> f32 {
        self.density(p)
    }

    fn dyn_majorants<'a>(
        &'a self,
        ray: &Ray,
        t_max: f32,
    ) -> Box<dyn Iterator<Item = MajorantSegment> + 'a> {
        Box::new(self.majorants(ray, t_max))
    }

    fn dyn_majorants_for<'a>(
        &'a self,
        ray: &Ray,
        t_max: f32,
        use_: SegmentUse,
    ) -> Box<dyn Iterator<Item = MajorantSegment> + 'a> {
        Box::new(self.majorants_for(ray, t_max, use_))
    }

    fn dyn_density_lanes(&self, level: Level, p: &[[f32; 16]; 3], active: &[i32; 16]) -> [f32; 16] {
        fearless_simd::dispatch!(level, simd => lanes(simd, self, p, active))
    }

    fn dyn_optical_depth(&self, ray: &Ray, t_max: f32) -> Option<f64> {
        self.optical_depth(ray, t_max)
    }
}

/// `medium`'s `density_lanes` on `simd`, from and to arrays.
#[inline(always)]
fn lanes<S: Simd, M: Medium>(
    simd: S,
    medium: &M,
    p: &[[f32; 16]; 3],
    active: &[i32; 16],
) -> [f32; 16] {
    let q = Vec3x16 {
        x: f32x16::simd_from(simd, p[0]),
        y: f32x16::simd_from(simd, p[1]),
        z: f32x16::simd_from(simd, p[2]),
    };
    let m = mask32x16::simd_from(simd, *active);
    *medium.density_lanes(&q, m).as_array()
}

/// A medium behind a trait object: see the module docs.
#[derive(Clone, Copy)]
pub struct Erased<'a>(&'a dyn DynMedium);

impl<'a> Erased<'a> {
    pub fn new<M: Medium>(medium: &'a M) -> Erased<'a> {
        Erased(medium)
    }
}

impl Medium for Erased<'_> {
    type Majorants<'b>
        = Box<dyn Iterator<Item = MajorantSegment> + 'b>
    where
        Self: 'b;

    fn density(&self, p: Vec3) -> f32 {
        self.0.dyn_density(p)
    }

    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        self.0.dyn_majorants(ray, t_max)
    }

    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        self.0.dyn_majorants_for(ray, t_max, use_)
    }

    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        let simd = p.x.simd;
        let q = [*p.x.as_array(), *p.y.as_array(), *p.z.as_array()];
        let d = self
            .0
            .dyn_density_lanes(simd.level(), &q, &<[i32; 16]>::from(active));
        f32x16::simd_from(simd, d)
    }

    fn optical_depth(&self, ray: &Ray, t_max: f32) -> Option<f64> {
        self.0.dyn_optical_depth(ray, t_max)
    }
}
