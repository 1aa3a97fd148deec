use super::{ChromaticMedium, ChromaticSegment, non_negative_channels};
use crate::Ray;
use crate::error::ParamError;
use crate::medium::{Aabb, DensityField, Procedural};
use crate::simd::{Vec3x16, contains_lanes};
use fearless_simd::{Select, Simd, SimdBase, f32x16, mask32x16};
use glam::Vec3;

/// `N` density functions of position evaluated together, with optional closed-form
/// optical depths.
///
/// Any `Fn(Vec3) -> [f32; N] + Sync` closure is a `ChromaticField<N>` without them;
/// [`Tinted`] (one [`DensityField`] times a colour) knows them when its field does.
pub trait ChromaticField<const N: usize>: Sync {
    /// Every channel's density at `p`.
    fn densities(&self, p: Vec3) -> [f32; N];

    /// Every channel's density at 16 points at once (see
    /// [`ChromaticMedium::densities_lanes`]); only the lanes of `active` are used. The
    /// default calls [`densities`](Self::densities) once per active lane, which is what
    /// closures get.
    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; N] {
        super::densities_per_lane(p, active, |q| self.densities(q))
    }

    /// Every channel's exact optical depth over `[t0, t1]` of `ray` (`t1` may be
    /// infinite), where known.
    fn optical_depths(&self, ray: &Ray, t0: f64, t1: f64) -> Option<[f64; N]> {
        let _ = (ray, t0, t1);
        None
    }
}

impl<const N: usize, F: Fn(Vec3) -> [f32; N] + Sync> ChromaticField<N> for F {
    #[inline(always)]
    fn densities(&self, p: Vec3) -> [f32; N] {
        self(p)
    }
}

/// A monochrome density field times a per-channel extinction `sigma`: channel `c` is
/// `sigma[c] * field(p)`, from one evaluation of the field. This is how production smoke is
/// usually given (a density grid and an RGB `sigma_t`).
#[derive(Clone, Debug)]
pub struct Tinted<F, const N: usize> {
    field: F,
    sigma: [f32; N],
}

impl<F: DensityField, const N: usize> Tinted<F, N> {
    /// `field` times `sigma` (each finite and `>= 0`).
    pub fn new(field: F, sigma: [f32; N]) -> Result<Tinted<F, N>, ParamError> {
        Ok(Tinted {
            field,
            sigma: non_negative_channels("sigma", sigma)?,
        })
    }

    /// The per-channel factors.
    pub fn sigma(&self) -> [f32; N] {
        self.sigma
    }
}

impl<F: DensityField, const N: usize> ChromaticField<N> for Tinted<F, N> {
    #[inline(always)]
    fn densities(&self, p: Vec3) -> [f32; N] {
        let d = self.field.density(p);
        self.sigma.map(|s| s * d)
    }

    /// The field's lane lookup times `sigma` per channel.
    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; N] {
        let d = self.field.density_lanes(p, active);
        // A loop, not `array::map`: it must inline into the walk.
        let mut out = [d; N];
        for (o, &s) in out.iter_mut().zip(&self.sigma) {
            *o = f32x16::splat(p.x.simd, s) * d;
        }
        out
    }

    fn optical_depths(&self, ray: &Ray, t0: f64, t1: f64) -> Option<[f64; N]> {
        let tau = self.field.optical_depth(ray, t0, t1)?;
        Some(
            self.sigma
                .map(|s| if s == 0.0 { 0.0 } else { s as f64 * tau }),
        )
    }
}

/// A chromatic medium given by a [`ChromaticField`] and user-declared per-channel bounds,
/// optionally confined to an axis-aligned box (density 0 outside): the chromatic
/// [`Procedural`].
///
/// One segment per ray (the box's), with channel `c` bounded by `bounds[c]` and controlled
/// by `controls[c]`; the shared rates are the largest bound and residual
/// ([`ChromaticSegment::new`], [`with_controls`](ChromaticSegment::with_controls)). As
/// with [`Procedural`], the bounds are a promise the crate cannot check for a closure:
/// lookups that break them are counted per channel.
///
/// ```
/// use nulltrack::medium::{ChromaticMedium, ChromaticProcedural};
/// use nulltrack::{Procedural, Vec3};
/// // A sine field, reddish: 0.5, 1 and 2 times it.
/// let red = ChromaticProcedural::tinted(Procedural::sin2(0.5, 2.5, 5.0, 3.0).unwrap(), [0.5, 1.0, 2.0])
///     .unwrap();
/// let d = red.densities(Vec3::new(0.3, 0.0, 0.0));
/// assert_eq!(d[2], 4.0 * d[0]);
/// // Or any closure with its bounds.
/// let rainbow = ChromaticProcedural::new([1.0, 2.0, 3.0], |p: Vec3| [1.0, 1.0 + p.x.sin(), 3.0]).unwrap();
/// assert_eq!(rainbow.densities(Vec3::ZERO), [1.0, 1.0, 3.0]);
/// ```
#[derive(Clone, Debug)]
pub struct ChromaticProcedural<F, const N: usize> {
    field: F,
    bounds: [f32; N],
    controls: [f32; N],
    aabb: Option<Aabb>,
}

impl<F: ChromaticField<N>, const N: usize> ChromaticProcedural<F, N> {
    /// The medium of densities `field`, channel `c` bounded by `bounds[c]` (finite, `>= 0`)
    /// everywhere.
    pub fn new(bounds: [f32; N], field: F) -> Result<ChromaticProcedural<F, N>, ParamError> {
        Ok(ChromaticProcedural {
            field,
            bounds: non_negative_channels("bound", bounds)?,
            controls: [0.0; N],
            aabb: None,
        })
    }

    /// The same medium confined to `aabb`.
    pub fn within(self, aabb: Aabb) -> ChromaticProcedural<F, N> {
        ChromaticProcedural {
            aabb: Some(aabb),
            ..self
        }
    }

    /// The same medium with per-channel controls `controls` (finite, `>= 0`), for residual
    /// ratio tracking.
    pub fn with_controls(
        self,
        controls: [f32; N],
    ) -> Result<ChromaticProcedural<F, N>, ParamError> {
        Ok(ChromaticProcedural {
            controls: non_negative_channels("control", controls)?,
            ..self
        })
    }

    /// The declared per-channel bounds.
    pub fn bounds(&self) -> [f32; N] {
        self.bounds
    }

    /// The per-channel controls.
    pub fn controls(&self) -> [f32; N] {
        self.controls
    }

    /// The box the medium is confined to, if any.
    pub fn aabb(&self) -> Option<Aabb> {
        self.aabb
    }

    /// The field.
    pub fn field(&self) -> &F {
        &self.field
    }

    #[inline(always)]
    fn clip(&self, ray: &Ray, t_max: f32) -> Option<(f32, f32)> {
        match &self.aabb {
            Some(b) => b.clip(ray, t_max),
            None => (t_max > 0.0).then_some((0.0, t_max)),
        }
    }
}

impl<G: DensityField + Clone, const N: usize> ChromaticProcedural<Tinted<G, N>, N> {
    /// The monochrome `medium` times `sigma` (each finite and `>= 0`): channel `c`'s density
    /// is `sigma[c]` times the medium's, its bound `sigma[c]` times the medium's majorant,
    /// its control `sigma[c]` times the medium's control, within the medium's box. With
    /// `sigma` all 1 every channel is the medium, bitwise.
    pub fn tinted(
        medium: Procedural<G>,
        sigma: [f32; N],
    ) -> Result<ChromaticProcedural<Tinted<G, N>, N>, ParamError> {
        let field = Tinted::new(medium.field().clone(), sigma)?;
        // `s * d <= s * m` in f32 whenever `d <= m` (rounding is monotone).
        let m = ChromaticProcedural::new(sigma.map(|s| s * medium.majorant()), field)?
            .with_controls(sigma.map(|s| s * medium.control()))?;
        Ok(match medium.bounds() {
            Some(b) => m.within(b),
            None => m,
        })
    }
}

impl<F: ChromaticField<N>, const N: usize> ChromaticMedium<N> for ChromaticProcedural<F, N> {
    type Majorants<'a>
        = std::option::IntoIter<ChromaticSegment<N>>
    where
        Self: 'a;

    #[inline(always)]
    fn densities(&self, p: Vec3) -> [f32; N] {
        match &self.aabb {
            Some(b) if !b.contains(p) => [0.0; N],
            _ => self.field.densities(p),
        }
    }

    /// The field's lane lookup, 0 outside the box.
    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; N] {
        match &self.aabb {
            Some(b) => {
                let inside = contains_lanes(b.min(), b.max(), p);
                let zero = f32x16::splat(p.x.simd, 0.0);
                let mut out = self.field.densities_lanes(p, active & inside);
                for d in &mut out {
                    *d = inside.select(*d, zero);
                }
                out
            }
            None => self.field.densities_lanes(p, active),
        }
    }

    #[inline(always)]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        self.clip(ray, t_max)
            .map(|(t0, t1)| ChromaticSegment::new(t0, t1, self.bounds).with_controls(self.controls))
            .into_iter()
    }

    fn optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; N]> {
        match self.clip(ray, t_max) {
            Some((t0, t1)) => self.field.optical_depths(ray, t0 as f64, t1 as f64),
            None => Some([0.0; N]),
        }
    }
}
