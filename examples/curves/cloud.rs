//! The equal-time picture: the transmittance from a pinhole camera through a voxel cloud,
//! one image per estimator, each given the same wall time.

use nulltrack::{
    Aabb, AnyEstimator, Estimate, Medium, ParamError, Ray, TransmittanceEstimator, VdbGrid, Vec3,
    VoxelGrid, reference,
};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use rayon::prelude::*;
use std::time::Instant;

use crate::estimators::{Spec, stream_seed};

/// Keeps the images' random streams apart from the figures'.
pub const IMAGE_SALT: u64 = 2;

/// Far enough to leave any grid the camera frames (distances are in the grid's units; the
/// camera sits a few bounding radii away).
const FAR_FACTOR: f32 = 8.0;

/// The procedural cloud's voxel resolution.
pub const CLOUD_RESOLUTION: [usize; 3] = [96, 64, 64];

/// What the procedural cloud is, in words (ASCII, for the EXR attributes).
pub const CLOUD_DESCRIPTION: &str = "procedural cumulus: VoxelGrid::from_fn([96, 64, 64], \
    box [-1, 1] x [-0.6, 0.75] x [-0.7, 0.7]) of 4 soft spheres eroded by 5 octaves of value \
    noise, peak density 4; 16^3 majorant cells, control = cell minimum";

/// A value in `[0, 1)` from the lattice point `(i, j, k)`.
fn lattice(i: i32, j: i32, k: i32) -> f32 {
    use crate::estimators::mix;
    let h = mix(mix(mix(i as u32 as u64 ^ 0x5eed) ^ j as u32 as u64) ^ k as u32 as u64);
    (h >> 40) as f32 * (1.0 / 16_777_216.0)
}

/// Smoothly interpolated value noise in `[0, 1)`.
fn value_noise(p: Vec3) -> f32 {
    let f = p.floor();
    let (i, j, k) = (f.x as i32, f.y as i32, f.z as i32);
    let t = p - f;
    let s = t * t * (Vec3::splat(3.0) - 2.0 * t);
    let lerp = |a: f32, b: f32, u: f32| a + (b - a) * u;
    let x = |dj: i32, dk: i32| {
        lerp(
            lattice(i, j + dj, k + dk),
            lattice(i + 1, j + dj, k + dk),
            s.x,
        )
    };
    lerp(
        lerp(x(0, 0), x(1, 0), s.y),
        lerp(x(0, 1), x(1, 1), s.y),
        s.z,
    )
}

/// Fractal noise: five octaves, each half the amplitude of the last, in about `[0, 1)`.
fn fbm(p: Vec3) -> f32 {
    let (mut sum, mut amp, mut freq, mut norm) = (0.0, 1.0, 1.0, 0.0);
    for _ in 0..5 {
        sum += amp * value_noise(p * freq);
        norm += amp;
        amp *= 0.5;
        freq *= 2.03;
    }
    sum / norm
}

/// The procedural cloud's largest density.
pub const PEAK: f32 = 4.0;

/// The cloud's density at `p`: soft spheres, eroded at their edges by the noise.
pub fn cloud_density(p: Vec3) -> f32 {
    const BLOBS: [(Vec3, f32); 4] = [
        (Vec3::new(-0.45, -0.1, 0.0), 0.55),
        (Vec3::new(0.35, -0.05, 0.1), 0.55),
        (Vec3::new(-0.05, 0.2, -0.05), 0.5),
        (Vec3::new(0.7, -0.2, -0.2), 0.32),
    ];
    let shape = BLOBS
        .iter()
        .map(|&(c, r)| 1.0 - (p - c).length() / r)
        .fold(f32::NEG_INFINITY, f32::max);
    let noise = fbm(p * 3.1 + Vec3::new(1.7, 9.2, 4.4));
    let d = shape + 0.55 * (noise - 0.5);
    // The floor keeps the base flatter, as cumulus are.
    let base = ((p.y + 0.45) * 8.0).clamp(0.0, 1.0);
    PEAK * (d * 2.2).clamp(0.0, 1.0) * base
}

/// A medium the equal-time picture can be made through: a box for the camera to frame and
/// the exact optical depth of the reference image.
pub trait Scene: Medium {
    /// The world-space box the content spans.
    fn frame(&self) -> Result<Aabb, String>;
    /// The exact optical depth over `[0, t_max]` of `ray`.
    fn exact_depth(&self, ray: &Ray, t_max: f32) -> Result<f64, String>;
}

impl Scene for VoxelGrid {
    fn frame(&self) -> Result<Aabb, String> {
        Ok(self.bounds())
    }

    /// [`reference::voxel_optical_depth`]: Gauss–Legendre between the planes where the
    /// trilinear density has kinks.
    fn exact_depth(&self, ray: &Ray, t_max: f32) -> Result<f64, String> {
        reference::voxel_optical_depth(self, ray, t_max).map_err(|e| e.to_string())
    }
}

impl Scene for VdbGrid {
    /// The active voxels' index box, one voxel wider on each side (the trilinear density
    /// reaches the neighbours of the outermost voxels), through the file's transform.
    fn frame(&self) -> Result<Aabb, String> {
        let (lo, hi) = self
            .index_bounds()
            .ok_or_else(|| format!("the grid '{}' has no active voxel to look at", self.name()))?;
        let (s, t) = (self.voxel_size(), self.translation());
        let (mut min, mut max) = (Vec3::ZERO, Vec3::ZERO);
        for a in 0..3 {
            let w = |i: i32| i as f64 * s[a] + t[a];
            let (x, y) = (w(lo[a] - 1), w(hi[a] + 1));
            min[a] = x.min(y) as f32;
            max[a] = x.max(y) as f32;
        }
        Aabb::new(min, max).map_err(|e| format!("the grid's world bounds: {e}"))
    }

    /// The grid's own exact optical depth (`Medium::optical_depth`: Gauss–Legendre between
    /// its voxel planes, in `f64`).
    fn exact_depth(&self, ray: &Ray, t_max: f32) -> Result<f64, String> {
        self.optical_depth(ray, t_max)
            .ok_or_else(|| "the sparse grid gave no optical depth".to_string())
    }
}

/// The procedural cloud, baked into a voxel grid.
pub fn procedural_cloud() -> Result<VoxelGrid, ParamError> {
    VoxelGrid::from_fn(CLOUD_RESOLUTION, procedural_bounds()?, cloud_density)
}

/// The box of the procedural cloud.
pub fn procedural_bounds() -> Result<Aabb, ParamError> {
    Aabb::new(Vec3::new(-1.0, -0.6, -0.7), Vec3::new(1.0, 0.75, 0.7))
}

/// A pinhole camera framing a box.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    origin: Vec3,
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    /// `tan(fov / 2)`.
    half_height: f32,
    width: usize,
    height: usize,
    /// The distance past which nothing is left to see.
    pub far: f32,
}

impl Camera {
    /// A camera of `width x height` pixels with a 40-degree vertical field of view, above
    /// and in front of `bounds`, looking at its centre from as close as lets the whole box
    /// fit the frame.
    pub fn framing(bounds: Aabb, width: usize, height: usize) -> Camera {
        let (lo, hi) = (bounds.min(), bounds.max());
        let centre = 0.5 * (lo + hi);
        let radius = 0.5 * (hi - lo).length();
        let half_fov = 20f32.to_radians();
        let half_height = half_fov.tan();
        let aspect = width as f32 / height as f32;
        let forward = Vec3::new(0.0, -0.28, 1.0).normalize();
        let right = Vec3::Y.cross(forward).normalize();
        let up = forward.cross(right);
        // The box fits when every corner projects inside 95% of the frame; bisect the
        // distance between one that fits (the bounding sphere's) and one that does not.
        let fits = |distance: f32| {
            let eye = centre - forward * distance;
            (0..8).all(|c| {
                let pick = |bit: u32, a: f32, b: f32| if c & bit == 0 { a } else { b };
                let p = Vec3::new(
                    pick(1, lo.x, hi.x),
                    pick(2, lo.y, hi.y),
                    pick(4, lo.z, hi.z),
                );
                let q = p - eye;
                let z = q.dot(forward);
                z > 0.0
                    && (q.dot(right) / z).abs() <= 0.95 * half_height * aspect
                    && (q.dot(up) / z).abs() <= 0.95 * half_height
            })
        };
        let (mut near, mut far) = (
            0.0f32,
            radius / (half_height * aspect.min(1.0)).atan().sin() * 1.1,
        );
        for _ in 0..40 {
            let mid = 0.5 * (near + far);
            if fits(mid) { far = mid } else { near = mid }
        }
        Camera {
            origin: centre - forward * far,
            forward,
            right,
            up,
            half_height,
            width,
            height,
            far: far + FAR_FACTOR * radius,
        }
    }

    /// The image's width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The image's height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The ray through the centre of pixel `(x, y)`, `y` down from the top.
    pub fn ray(&self, x: usize, y: usize) -> Result<Ray, nulltrack::InputError> {
        let aspect = self.width as f32 / self.height as f32;
        let u = (2.0 * (x as f32 + 0.5) / self.width as f32 - 1.0) * self.half_height * aspect;
        let v = (1.0 - 2.0 * (y as f32 + 0.5) / self.height as f32) * self.half_height;
        Ray::new(self.origin, self.forward + u * self.right + v * self.up)
    }

    /// In words, for the EXR attributes.
    pub fn describe(&self) -> String {
        let o = self.origin;
        let f = self.forward;
        format!(
            "pinhole at ({:.3}, {:.3}, {:.3}) looking along ({:.3}, {:.3}, {:.3}), up +y, \
             vertical field of view 40 degrees, one ray through each pixel centre, t in [0, {:.3}]",
            o.x, o.y, o.z, f.x, f.y, f.z, self.far
        )
    }
}

/// The exact transmittance through every pixel, from [`Scene::exact_depth`] (for a voxel
/// grid [`reference::voxel_optical_depth`], Gauss–Legendre between the planes where the
/// trilinear density has kinks: exact, and about a thousand times faster than adaptive
/// quadrature at the same accuracy).
pub fn exact_image<M: Scene + ?Sized>(
    grid: &M,
    camera: &Camera,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Vec<f32>, String> {
    let (w, h) = (camera.width, camera.height);
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(w).enumerate().try_for_each(|(y, row)| {
        for (x, px) in row.iter_mut().enumerate() {
            let ray = camera.ray(x, y).map_err(|e| e.to_string())?;
            let tau = grid
                .exact_depth(&ray, camera.far)
                .map_err(|e| format!("exact optical depth of pixel ({x}, {y}): {e}"))?;
            *px = (-tau).exp() as f32;
        }
        progress(1);
        Ok::<(), String>(())
    })?;
    Ok(out)
}

/// What rendering one estimator's image took.
#[derive(Clone, Copy, Debug, Default)]
pub struct RenderStats {
    /// Density lookups in total.
    pub lookups: u64,
    /// Estimates that did not end normally.
    pub failed: u64,
    /// Lookups above the bound the estimator relies on.
    pub violations: u64,
}

impl RenderStats {
    /// `e`'s counts added: `lookups` the walk's, `violations` over every channel.
    pub fn add_counts(self, lookups: u32, clean: bool, violations: u64) -> RenderStats {
        RenderStats {
            lookups: self.lookups + lookups as u64,
            failed: self.failed + !clean as u64,
            violations: self.violations + violations,
        }
    }

    fn add(self, e: &Estimate) -> RenderStats {
        RenderStats {
            lookups: self.lookups + e.lookups as u64,
            failed: self.failed + !e.is_clean() as u64,
            violations: self.violations + e.majorant_violations as u64,
        }
    }

    pub fn merge(self, o: RenderStats) -> RenderStats {
        RenderStats {
            lookups: self.lookups + o.lookups,
            failed: self.failed + o.failed,
            violations: self.violations + o.violations,
        }
    }
}

/// The mean of `spp` estimates at pixel `index`, from the pixel's own generator.
fn pixel<M: Medium + ?Sized>(
    grid: &M,
    walker: &AnyEstimator,
    ray: &Ray,
    far: f32,
    spp: u32,
    seed: u64,
) -> (f32, RenderStats) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut stats = RenderStats::default();
    let mut sum = 0.0f64;
    for _ in 0..spp {
        let e = walker.estimate(grid, ray, far, &mut rng);
        sum += e.value as f64;
        stats = stats.add(&e);
    }
    ((sum / spp as f64) as f32, stats)
}

/// Render the pixels whose index is a multiple of `stride` (all of them for 1) with `spp`
/// samples each, rows in parallel. Each pixel's generator is seeded from the run's seed, the
/// estimator's name and the pixel's index, so the image does not depend on the threads.
/// Pixels left out are 0.
pub fn render<M: Medium + ?Sized>(
    grid: &M,
    camera: &Camera,
    spec: &Spec,
    spp: u32,
    seed: u64,
    stride: usize,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<(Vec<f32>, RenderStats), String> {
    let walker = &spec.estimator;
    let (w, h) = (camera.width, camera.height);
    let mut out = vec![0.0f32; w * h];
    let stats = out
        .par_chunks_mut(w)
        .enumerate()
        .map(|(y, row)| {
            let mut stats = RenderStats::default();
            for (x, px) in row.iter_mut().enumerate() {
                let index = y * w + x;
                if index % stride != 0 {
                    continue;
                }
                let ray = camera.ray(x, y).map_err(|e| e.to_string())?;
                let s = stream_seed(seed, spec.name, IMAGE_SALT, index as u64);
                let (v, st) = pixel(grid, walker, &ray, camera.far, spp, s);
                *px = v;
                stats = stats.merge(st);
            }
            progress(1);
            Ok::<RenderStats, String>(stats)
        })
        .try_reduce(RenderStats::default, |a, b| Ok(a.merge(b)))?;
    Ok((out, stats))
}

/// The samples per pixel that make `spec` take about `budget` seconds over the whole image:
/// time it on every `stride`-th pixel (about a thousand pixels), doubling the samples until
/// the measurement takes at least 0.1 s, and scale. Returns the samples per pixel and the
/// measured cost of one sample of one pixel, in seconds.
pub fn calibrate<M: Medium + ?Sized>(
    grid: &M,
    camera: &Camera,
    spec: &Spec,
    seed: u64,
    budget: f64,
) -> Result<(u32, f64), String> {
    let none = |_: u64| {};
    calibrate_with(camera, budget, |spp, stride| {
        render(grid, camera, spec, spp, seed, stride, &none).map(|_| ())
    })
}

/// [`calibrate`] for any renderer: `render(spp, stride)` renders every `stride`-th pixel
/// with `spp` samples each.
pub fn calibrate_with(
    camera: &Camera,
    budget: f64,
    render: impl Fn(u32, usize) -> Result<(), String>,
) -> Result<(u32, f64), String> {
    let pixels = camera.width * camera.height;
    let stride = (pixels / 1024).max(1);
    let timed = pixels.div_ceil(stride);
    let mut spp = 1u32;
    loop {
        let start = Instant::now();
        render(spp, stride)?;
        let seconds = start.elapsed().as_secs_f64();
        if seconds >= 0.1 || spp >= 1 << 20 {
            let cost = seconds / (timed as f64 * spp as f64);
            let spp = (budget / (cost * pixels as f64))
                .round()
                .clamp(1.0, (1u32 << 24) as f64);
            return Ok((spp as u32, cost));
        }
        spp *= 2;
    }
}

/// Root-mean-square difference between two images.
pub fn rmse(a: &[f32], b: &[f32]) -> f64 {
    let sum: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum();
    (sum / a.len().max(1) as f64).sqrt()
}

/// The sRGB encoding of a linear value clamped to `[0, 1]`, as 8 bits.
pub fn srgb8(v: f32) -> u8 {
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let s = if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0).round() as u8
}

/// A signed difference as 8 bits: mid-grey is 0, white is `+1 / gain`, black `-1 / gain`.
pub fn diff8(d: f32, gain: f32) -> u8 {
    let d = if d.is_finite() { d } else { 0.0 };
    ((0.5 + 0.5 * d * gain).clamp(0.0, 1.0) * 255.0).round() as u8
}
