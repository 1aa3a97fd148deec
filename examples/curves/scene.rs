//! The 1D scenes: a ray from the origin along +x through one of a few analytic media, each
//! with a closed-form optical depth, so that the exact curve is known to rounding.

use nulltrack::{
    Aabb, Homogeneous, InputError, MajorantSegment, Medium, ParamError, Procedural, Ray, Vec3,
    medium::{Gaussian, Ramp, Sin2, Step},
};

/// Which medium the segment runs through.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MediumKind {
    /// mu(x) = 0.5 + 2.5 sin^2(5x), majorant 3, control 0.5 (tau over [0, 1] about 1.82).
    Sin2,
    /// mu = 1.8 everywhere, majorant and control 1.8 (tau over [0, 1] = 1.8).
    Homogeneous,
    /// mu(x) = 0.2 + 4x inside the box 0 <= x <= 1, majorant 4.2, control 0.2 (tau = 2.2).
    Ramp,
    /// A Gaussian blob of peak 5 and width 0.15 at x = 0.5, majorant 5, control 0 (tau about 1.88).
    Gaussian,
    /// A slab 0.3 <= x < 0.6 of density 4 in density 0.5, majorant 4, control 0.5 (tau = 1.55).
    Step,
}

impl MediumKind {
    /// The name used on the command line and in the files.
    pub fn name(self) -> &'static str {
        match self {
            MediumKind::Sin2 => "sin2",
            MediumKind::Homogeneous => "homogeneous",
            MediumKind::Ramp => "ramp",
            MediumKind::Gaussian => "gaussian",
            MediumKind::Step => "step",
        }
    }

    /// The medium in words (ASCII: it goes into EXR attributes).
    pub fn description(self) -> &'static str {
        match self {
            MediumKind::Sin2 => {
                "Procedural::sin2(0.5, 2.5, 5.0, 3.0): mu(x) = 0.5 + 2.5 sin^2(5 x), \
                 majorant 3, control 0.5, residual majorant 2.5"
            }
            MediumKind::Homogeneous => {
                "Homogeneous::new(1.8): mu = 1.8, majorant 1.8, control 1.8, residual majorant 0"
            }
            MediumKind::Ramp => {
                "Procedural::ramp(0.2, (4, 0, 0), box [0, 1] x [-1, 1] x [-1, 1]): \
                 mu(x) = 0.2 + 4 x in the box, majorant 4.2, control 0.2, residual majorant 4.0"
            }
            MediumKind::Gaussian => {
                "Procedural::gaussian((0.5, 0, 0), 0.15, 5.0): mu = 5 exp(-|p - c|^2 / (2 0.15^2)), \
                 majorant 5, control 0, residual majorant 5"
            }
            MediumKind::Step => {
                "Procedural::step(0.3, 0.6, 4.0, 0.5): mu = 4 for 0.3 <= x < 0.6, else 0.5, \
                 majorant 4, control 0.5, residual majorant 3.5"
            }
        }
    }

    /// The medium itself.
    pub fn build(self) -> Result<Segment, ParamError> {
        Ok(match self {
            MediumKind::Sin2 => Segment::Sin2(Procedural::sin2(0.5, 2.5, 5.0, 3.0)?),
            MediumKind::Homogeneous => Segment::Homogeneous(Homogeneous::new(1.8)?),
            MediumKind::Ramp => Segment::Ramp(Procedural::ramp(
                0.2,
                Vec3::new(4.0, 0.0, 0.0),
                Aabb::new(Vec3::new(0.0, -1.0, -1.0), Vec3::new(1.0, 1.0, 1.0))?,
            )?),
            MediumKind::Gaussian => {
                Segment::Gaussian(Procedural::gaussian(Vec3::new(0.5, 0.0, 0.0), 0.15, 5.0)?)
            }
            MediumKind::Step => Segment::Step(Procedural::step(0.3, 0.6, 4.0, 0.5)?),
        })
    }
}

/// The ray every 1D figure follows: from the origin along +x, so that distance is x.
pub fn ray() -> Result<Ray, InputError> {
    Ray::new(Vec3::ZERO, Vec3::X)
}

/// One of the analytic media, as a single type the estimators can be monomorphised over.
#[derive(Clone, Debug)]
pub enum Segment {
    /// See [`MediumKind::Sin2`].
    Sin2(Procedural<Sin2>),
    /// See [`MediumKind::Homogeneous`].
    Homogeneous(Homogeneous),
    /// See [`MediumKind::Ramp`].
    Ramp(Procedural<Ramp>),
    /// See [`MediumKind::Gaussian`].
    Gaussian(Procedural<Gaussian>),
    /// See [`MediumKind::Step`].
    Step(Procedural<Step>),
}

/// Forward a call to whichever medium is inside.
macro_rules! each {
    ($self:expr, $m:ident => $body:expr) => {
        match $self {
            Segment::Sin2($m) => $body,
            Segment::Homogeneous($m) => $body,
            Segment::Ramp($m) => $body,
            Segment::Gaussian($m) => $body,
            Segment::Step($m) => $body,
        }
    };
}

impl Medium for Segment {
    // Every analytic medium yields at most one segment.
    type Majorants<'a> = std::option::IntoIter<MajorantSegment>;

    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        each!(self, m => m.density(p))
    }

    #[inline(always)]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        each!(self, m => m.majorants(ray, t_max))
    }

    fn optical_depth(&self, ray: &Ray, t_max: f32) -> Option<f64> {
        each!(self, m => m.optical_depth(ray, t_max))
    }
}
