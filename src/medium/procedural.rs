use super::{Aabb, MajorantSegment, Medium};
use crate::Ray;
use crate::error::{ParamError, finite, non_negative, positive};
use crate::simd::{Vec3x16, contains_lanes, density_per_lane, math};
use fearless_simd::{Select, Simd, SimdBase, f32x16, mask32x16};
use glam::Vec3;

/// A density function of position, with an optional closed-form optical depth.
///
/// Any `Fn(Vec3) -> f32 + Sync` closure is a `DensityField` without one; the analytic fields
/// of this module ([`Ramp`], [`Sin2`], [`Gaussian`], [`Step`]) know their optical depth
/// exactly, which the tests and [`reference`](crate::reference) use as ground truth.
pub trait DensityField: Sync {
    /// The density at `p`.
    fn density(&self, p: Vec3) -> f32;

    /// The density at 16 points at once, for the SIMD walk (see
    /// [`Medium::density_lanes`]); only the lanes of `active` are used. The default calls
    /// [`density`](Self::density) once per active lane, which is what closures get.
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        density_per_lane(p, active, |q| self.density(q))
    }

    /// The exact optical depth over `[t0, t1]` of `ray` (`t1` may be infinite), where known.
    fn optical_depth(&self, ray: &Ray, t0: f64, t1: f64) -> Option<f64> {
        let _ = (ray, t0, t1);
        None
    }
}

impl<F: Fn(Vec3) -> f32 + Sync> DensityField for F {
    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        self(p)
    }
}

/// A medium given by a density function and a user-declared majorant, optionally confined
/// to an axis-aligned box (density 0 outside).
///
/// The majorant is a promise the crate cannot check for a closure: where the density
/// exceeds it, every estimate's [`Estimate::majorant_violations`](crate::Estimate) counts
/// the lookups that saw it, and the delta-tracking family becomes biased.
///
/// ```
/// use nulltrack::{Procedural, Medium, Ray, Vec3, RatioTracking, TransmittanceEstimator};
/// use rand::SeedableRng;
/// let smoke = Procedural::new(2.0, |p: Vec3| 1.0 + p.x.sin()).unwrap();
/// let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
/// let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
/// let t = RatioTracking::default().estimate(&smoke, &ray, 1.0, &mut rng);
/// assert!(t.value >= 0.0 && t.value <= 1.0);
/// ```
#[derive(Clone, Debug)]
pub struct Procedural<F> {
    field: F,
    majorant: f32,
    control: f32,
    bounds: Option<Aabb>,
}

impl<F: DensityField> Procedural<F> {
    /// A medium of density `field` bounded by `majorant` (finite, `>= 0`) everywhere.
    pub fn new(majorant: f32, field: F) -> Result<Procedural<F>, ParamError> {
        Ok(Procedural {
            field,
            majorant: non_negative("majorant", majorant)?,
            control: 0.0,
            bounds: None,
        })
    }

    /// The same medium confined to `bounds`.
    pub fn within(self, bounds: Aabb) -> Procedural<F> {
        Procedural {
            bounds: Some(bounds),
            ..self
        }
    }

    /// The same medium with control density `control` (finite, `>= 0`; best a lower bound of
    /// the density), used by residual ratio tracking. The residual majorant becomes
    /// `max(majorant - control, control)`.
    pub fn with_control(self, control: f32) -> Result<Procedural<F>, ParamError> {
        Ok(Procedural {
            control: non_negative("control", control)?,
            ..self
        })
    }

    /// The declared majorant.
    pub fn majorant(&self) -> f32 {
        self.majorant
    }

    /// The control density.
    pub fn control(&self) -> f32 {
        self.control
    }

    /// The box the medium is confined to, if any.
    pub fn bounds(&self) -> Option<Aabb> {
        self.bounds
    }

    /// The density field.
    pub fn field(&self) -> &F {
        &self.field
    }

    #[inline(always)]
    fn clip(&self, ray: &Ray, t_max: f32) -> Option<(f32, f32)> {
        match &self.bounds {
            Some(b) => b.clip(ray, t_max),
            None => (t_max > 0.0).then_some((0.0, t_max)),
        }
    }
}

impl<F: DensityField> Medium for Procedural<F> {
    type Majorants<'a>
        = std::option::IntoIter<MajorantSegment>
    where
        Self: 'a;

    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        match &self.bounds {
            Some(b) if !b.contains(p) => 0.0,
            _ => self.field.density(p),
        }
    }

    /// The field's lane-wise density (see each field for its agreement with `density`),
    /// 0 outside the box.
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        match &self.bounds {
            Some(b) => {
                let inside = contains_lanes(b.min(), b.max(), p);
                let d = self.field.density_lanes(p, active & inside);
                inside.select(d, f32x16::splat(p.x.simd, 0.0))
            }
            None => self.field.density_lanes(p, active),
        }
    }

    #[inline(always)]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        self.clip(ray, t_max)
            .map(|(t0, t1)| MajorantSegment::new(t0, t1, self.majorant).with_control(self.control))
            .into_iter()
    }

    fn optical_depth(&self, ray: &Ray, t_max: f32) -> Option<f64> {
        match self.clip(ray, t_max) {
            Some((t0, t1)) => self.field.optical_depth(ray, t0 as f64, t1 as f64),
            None => Some(0.0),
        }
    }
}

/// Optical depth of a density `c` over `[t0, t1]`, with `0 * inf = 0` (vacuum stays
/// transparent however long).
#[inline]
fn constant_depth(c: f64, t0: f64, t1: f64) -> f64 {
    if c == 0.0 { 0.0 } else { c * (t1 - t0) }
}

/// The linear ramp `mu(p) = max(0, base + gradient . p)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ramp {
    /// The density at the origin.
    pub base: f32,
    /// The density's gradient.
    pub gradient: Vec3,
}

impl DensityField for Ramp {
    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        (self.base + self.gradient.dot(p)).max(0.0)
    }

    /// Bitwise the scalar `density` (the same products and sums in the same order; a
    /// negative zero may come out as a positive one).
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, _active: mask32x16<S>) -> f32x16<S> {
        let g = self.gradient;
        let dot = p.x * g.x + p.y * g.y + p.z * g.z;
        let v = f32x16::splat(p.x.simd, self.base) + dot;
        v.simd_gt(0.0).select(v, f32x16::splat(p.x.simd, 0.0))
    }

    fn optical_depth(&self, ray: &Ray, t0: f64, t1: f64) -> Option<f64> {
        // f(t) = alpha + beta t along the ray; integrate its positive part.
        let g = self.gradient.as_dvec3();
        let alpha = self.base as f64 + g.dot(ray.origin().as_dvec3());
        let beta = g.dot(ray.dir().as_dvec3());
        let prim = |t: f64| alpha * t + 0.5 * beta * t * t;
        if beta == 0.0 {
            return Some(constant_depth(alpha.max(0.0), t0, t1));
        }
        if !t1.is_finite() {
            return Some(if beta > 0.0 {
                f64::INFINITY
            } else {
                let root = -alpha / beta;
                if root <= t0 {
                    0.0
                } else {
                    prim(root) - prim(t0)
                }
            });
        }
        let root = -alpha / beta;
        // The interval where f > 0.
        let (lo, hi) = if beta > 0.0 {
            (root.max(t0), t1)
        } else {
            (t0, root.min(t1))
        };
        Some(if hi > lo { prim(hi) - prim(lo) } else { 0.0 })
    }
}

/// The periodic medium `mu(p) = a + b sin^2(c p.x)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sin2 {
    /// The constant part.
    pub a: f32,
    /// The amplitude.
    pub b: f32,
    /// The angular frequency along x.
    pub c: f32,
}

impl DensityField for Sin2 {
    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        let s = (self.c * p.x).sin();
        self.a + self.b * s * s
    }

    /// The scalar formula with [`math::sin`] for `f32::sin`: within 4 ulps of `density` on
    /// the probe points of `tests/simd.rs` (from `sin`'s 2.1 ulp, at most about 13 ulps
    /// anywhere), and never above `a + b` (`math::sin` stays in `[-1, 1]`).
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, _active: mask32x16<S>) -> f32x16<S> {
        let s = math::sin(p.x * self.c);
        f32x16::splat(p.x.simd, self.a) + s * self.b * s
    }

    fn optical_depth(&self, ray: &Ray, t0: f64, t1: f64) -> Option<f64> {
        let (a, b, c) = (self.a as f64, self.b as f64, self.c as f64);
        // sin^2 u = (1 - cos 2u) / 2 and x(t) = ox + dx t.
        let (ox, dx) = (ray.origin().x as f64, ray.dir().x as f64);
        let w = 2.0 * c * dx;
        if w == 0.0 {
            // Constant along the ray (across x, or c = 0): possibly 0, even over an
            // infinite segment.
            let s = (c * ox).sin();
            return Some(constant_depth(a + b * s * s, t0, t1));
        }
        if !t1.is_finite() {
            return Some(constant_depth(a + 0.5 * b, t0, t1));
        }
        // The integral of cos(2c x(t)), with sin A - sin B = 2 cos((A + B)/2) sin((A - B)/2)
        // so that a nearly constant phase (w (t1 - t0) tiny) does not cancel.
        let half = 0.5 * w * (t1 - t0);
        let cos_integral = 2.0 * (c * (2.0 * ox + dx * (t0 + t1))).cos() * half.sin() / w;
        Some((a + 0.5 * b) * (t1 - t0) - 0.5 * b * cos_integral)
    }
}

/// A Gaussian blob `mu(p) = peak exp(-|p - center|^2 / (2 sigma^2))`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gaussian {
    /// The centre.
    pub center: Vec3,
    /// The standard deviation.
    pub sigma: f32,
    /// The density at the centre.
    pub peak: f32,
}

impl DensityField for Gaussian {
    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        let r2 = (p - self.center).length_squared();
        self.peak * (-r2 / (2.0 * self.sigma * self.sigma)).exp()
    }

    /// The scalar formula with [`math::exp`] for `f32::exp`: within 1 ulp of `density` on
    /// the probe points of `tests/simd.rs` (from `exp`'s 1.02 ulp, at most 3 ulps
    /// anywhere).
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, _active: mask32x16<S>) -> f32x16<S> {
        let c = self.center;
        let (dx, dy, dz) = (p.x - c.x, p.y - c.y, p.z - c.z);
        let r2 = dx * dx + dy * dy + dz * dz;
        math::exp(-r2 / (2.0 * self.sigma * self.sigma)) * self.peak
    }

    fn optical_depth(&self, ray: &Ray, t0: f64, t1: f64) -> Option<f64> {
        let (s, peak) = (self.sigma as f64, self.peak as f64);
        let oc = (ray.origin() - self.center).as_dvec3();
        // The f32 direction is unit only to rounding; its own length squared `a` keeps the
        // closed form exact for the ray the trackers walk, tails included.
        let d = ray.dir().as_dvec3();
        let a = d.length_squared();
        // |p(t) - c|^2 = a (t - t_c)^2 + h^2 with t_c the closest approach.
        let tc = -oc.dot(d) / a;
        let h2 = (oc + d * tc).length_squared();
        let scale =
            peak * (-h2 / (2.0 * s * s)).exp() * s * (std::f64::consts::PI / (2.0 * a)).sqrt();
        let k = a.sqrt() / (s * std::f64::consts::SQRT_2);
        Some(scale * erf_diff((t0 - tc) * k, (t1 - tc) * k))
    }
}

/// A slab `x0 <= p.x < x1` of density `inside` in a medium of density `outside`: a step
/// when `inside > outside`, a hole when `inside < outside`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// The slab's lower x.
    pub x0: f32,
    /// The slab's upper x.
    pub x1: f32,
    /// The density inside the slab.
    pub inside: f32,
    /// The density outside the slab.
    pub outside: f32,
}

impl DensityField for Step {
    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        if p.x >= self.x0 && p.x < self.x1 {
            self.inside
        } else {
            self.outside
        }
    }

    /// Bitwise the scalar `density`.
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, _active: mask32x16<S>) -> f32x16<S> {
        let simd = p.x.simd;
        let slab = p.x.simd_ge(self.x0) & p.x.simd_lt(self.x1);
        slab.select(
            f32x16::splat(simd, self.inside),
            f32x16::splat(simd, self.outside),
        )
    }

    fn optical_depth(&self, ray: &Ray, t0: f64, t1: f64) -> Option<f64> {
        let (ox, dx) = (ray.origin().x as f64, ray.dir().x as f64);
        let (x0, x1) = (self.x0 as f64, self.x1 as f64);
        let (lo, hi) = if dx == 0.0 {
            if ox >= x0 && ox < x1 {
                (t0, t1)
            } else {
                (t0, t0)
            }
        } else {
            let (a, b) = ((x0 - ox) / dx, (x1 - ox) / dx);
            (a.min(b).max(t0), a.max(b).min(t1))
        };
        let inside_len = (hi - lo).max(0.0);
        let (inside, outside) = (self.inside as f64, self.outside as f64);
        let outside_depth = if inside_len.is_infinite() {
            0.0
        } else {
            constant_depth(outside, t0, t1) - constant_depth(outside, 0.0, inside_len)
        };
        Some(constant_depth(inside, 0.0, inside_len) + outside_depth)
    }
}

impl Procedural<Ramp> {
    /// The ramp `max(0, base + gradient . p)` confined to `bounds`, with the majorant its
    /// maximum over the box and the control its minimum.
    pub fn ramp(base: f32, gradient: Vec3, bounds: Aabb) -> Result<Procedural<Ramp>, ParamError> {
        finite("base", base)?;
        if !gradient.is_finite() {
            return Err(ParamError::NotFinite { name: "gradient" });
        }
        let field = Ramp { base, gradient };
        let (mut hi, mut lo) = (0.0f32, f32::INFINITY);
        for corner in 0..8 {
            let pick = |bit: u32, a: f32, b: f32| if corner & bit == 0 { a } else { b };
            let (min, max) = (bounds.min(), bounds.max());
            let p = Vec3::new(
                pick(1, min.x, max.x),
                pick(2, min.y, max.y),
                pick(4, min.z, max.z),
            );
            hi = hi.max(field.density(p));
            lo = lo.min(field.density(p));
        }
        Procedural::new(non_negative("ramp maximum", hi)?, field)?
            .within(bounds)
            .with_control(lo)
    }
}

impl Procedural<Sin2> {
    /// `mu(p) = a + b sin^2(c p.x)` filling all space, with control `min(a, a + b)`.
    ///
    /// Errors when the density can be negative or `majorant` is below `max(a, a + b)`.
    pub fn sin2(a: f32, b: f32, c: f32, majorant: f32) -> Result<Procedural<Sin2>, ParamError> {
        let (a, b, c) = (finite("a", a)?, finite("b", b)?, finite("c", c)?);
        let lo = non_negative("min(a, a + b)", a.min(a + b))?;
        let hi = a.max(a + b);
        if majorant < hi {
            return Err(ParamError::MajorantTooLow {
                majorant: majorant as f64,
                max_density: hi as f64,
            });
        }
        Procedural::new(majorant, Sin2 { a, b, c })?.with_control(lo)
    }
}

impl Procedural<Gaussian> {
    /// A Gaussian blob of density `peak` at `center` and width `sigma`, filling all space,
    /// with majorant `peak`.
    pub fn gaussian(
        center: Vec3,
        sigma: f32,
        peak: f32,
    ) -> Result<Procedural<Gaussian>, ParamError> {
        if !center.is_finite() {
            return Err(ParamError::NotFinite { name: "center" });
        }
        let field = Gaussian {
            center,
            sigma: positive("sigma", sigma)?,
            peak: non_negative("peak", peak)?,
        };
        Procedural::new(peak, field)
    }
}

impl Procedural<Step> {
    /// A slab `x0 <= p.x < x1` of density `inside` in density `outside`, with majorant
    /// `max(inside, outside)` and control `min(inside, outside)`.
    pub fn step(
        x0: f32,
        x1: f32,
        inside: f32,
        outside: f32,
    ) -> Result<Procedural<Step>, ParamError> {
        let (x0, x1) = (finite("x0", x0)?, finite("x1", x1)?);
        if !(x0 < x1) {
            return Err(ParamError::NotGreater {
                name: "x1",
                value: x1 as f64,
                than: "x0",
                bound: x0 as f64,
            });
        }
        let field = Step {
            x0,
            x1,
            inside: non_negative("inside", inside)?,
            outside: non_negative("outside", outside)?,
        };
        Procedural::new(inside.max(outside), field)?.with_control(inside.min(outside))
    }
}

/// `erf(b) - erf(a)` for `a <= b`, from whichever side keeps its digits: in a tail both
/// values are close to +-1 and their difference is taken from `erfc` instead.
pub(crate) fn erf_diff(a: f64, b: f64) -> f64 {
    if a >= 0.0 {
        erfc(a) - erfc(b)
    } else if b <= 0.0 {
        erfc(-b) - erfc(-a)
    } else {
        erf(b) - erf(a)
    }
}

/// The error function to within 1e-15: its Taylor series below 2.5, `1 - erfc` above.
pub(crate) fn erf(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    let z = x.abs();
    let v = if z < 2.5 {
        // erf z = 2/sqrt(pi) sum_n (-1)^n z^(2n+1) / (n! (2n+1)); the terms peak near
        // n = z^2 at about 2e2 for z = 2.5, so at most two digits are lost to cancellation.
        let z2 = z * z;
        let (mut term, mut sum) = (z, z);
        for n in 1..200 {
            term *= -z2 / n as f64;
            let add = term / (2 * n + 1) as f64;
            sum += add;
            if add.abs() < 1e-17 * sum.abs() {
                break;
            }
        }
        sum * std::f64::consts::FRAC_2_SQRT_PI
    } else {
        1.0 - erfc(z)
    };
    v.copysign(x)
}

/// The complementary error function, `1 - erf x`, to a relative 1e-12 all the way into the
/// far tail: below 2.5 from the series, above by its continued fraction (modified Lentz),
/// which converges quickly there.
pub(crate) fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return x;
    }
    if x < 2.5 {
        return 1.0 - erf(x);
    }
    if x > 27.0 {
        return 0.0;
    }
    // erfc x = exp(-x^2)/sqrt(pi) * 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + 2/(x + ...))))).
    let tiny = 1e-300;
    let (mut f, mut c, mut d) = (x, x, 0.0f64);
    for n in 1..500 {
        let an = n as f64 * 0.5;
        d = x + an * d;
        d = if d.abs() < tiny { tiny } else { d };
        c = x + an / c;
        c = if c.abs() < tiny { tiny } else { c };
        d = 1.0 / d;
        let delta = c * d;
        f *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
    }
    (-x * x).exp() / (f * std::f64::consts::PI.sqrt())
}

#[cfg(test)]
mod tests {
    use super::{erf, erf_diff, erfc};

    #[test]
    fn erf_and_erfc_match_reference_values() {
        // Values from a libm erf/erfc (CPython's math module).
        let table = [
            (0.1, 0.1124629160182849, 0.8875370839817152),
            (0.5, 0.5204998778130465, 0.4795001221869535),
            (1.0, 0.8427007929497149, 0.15729920705028513),
            (2.0, 0.9953222650189527, 0.004677734981047265),
            (2.49, 0.9995707121322661, 0.000429287867733913),
            (2.51, 0.9996142945182758, 0.0003857054817242798),
            (3.0, 0.9999779095030014, 2.2090496998585438e-05),
            (5.0, 0.9999999999984626, 1.5374597944280351e-12),
            (10.0, 1.0, 2.088487583762545e-45),
            (26.0, 1.0, 5.663192408856143e-296),
        ];
        for (x, e, c) in table {
            assert!((erf(x) - e).abs() < 2e-15, "erf({x}) = {} vs {e}", erf(x));
            assert!((erf(-x) + e).abs() < 2e-15, "erf(-{x})");
            assert!(
                ((erfc(x) - c) / c).abs() < 1e-12,
                "erfc({x}) = {} vs {c}",
                erfc(x)
            );
        }
        assert_eq!(erf(f64::INFINITY), 1.0);
        assert_eq!(erf(f64::NEG_INFINITY), -1.0);
        assert_eq!(erfc(f64::INFINITY), 0.0);
        let tail = erf_diff(5.0, 10.0);
        assert!(((tail - 1.5374597944280351e-12) / tail).abs() < 1e-12);
    }
}
