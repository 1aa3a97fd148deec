//! The colour picture: the transmittance through a 3-channel medium from the same pinhole
//! camera, every estimate of all three channels from one walk
//! ([`ChromaticEstimator::estimate_channels`]), one RGB image per estimator and the exact
//! RGB image (each channel's exact transmittance).
//!
//! The medium is the example's chromatic cloud ([`rgb_cloud`]: the cumulus's three channels
//! with different fields), or, with `--vol` or `--vdb`, the user's grid tinted by
//! [`SIGMA`] ([`TintedMedium`]: one lookup per collision for the three channels).

use nulltrack::medium::{ChromaticMedium, ChromaticVoxelGrid, TintedMedium};
use nulltrack::{Aabb, ChromaticEstimator, ParamError, reference};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use rayon::prelude::*;

use crate::cloud::{CLOUD_RESOLUTION, Camera, RenderStats, Scene, cloud_density};
use crate::estimators::{Spec, stream_seed};

/// Keeps the colour images' random streams apart from the grey images' and the figures'.
pub const RGB_SALT: u64 = 3;

/// The extinction per unit density of a user's grid, red, green, blue: blue is absorbed
/// most, so thin smoke looks orange against white.
pub const SIGMA: [f32; 3] = [0.5, 1.0, 1.6];

/// What the chromatic cloud is, in words (ASCII, for the EXR attributes).
pub const RGB_CLOUD_DESCRIPTION: &str = "chromatic cumulus: ChromaticVoxelGrid::from_fn([96, 64, 64], \
    the grey cloud's box) of the grey cloud's density d: R = 0.5 d, G = d, B = 0.5 d + d^2 / 4 \
    (peak 2, 4, 6: blue far denser in the cores); 16^3 majorant cells per channel, each \
    channel bounded by its own cells, the walk sampling at the largest";

/// The chromatic cloud: the grey cloud's density `d` as three channels of different
/// fields, `R = 0.5 d`, `G = d`, `B = 0.5 d + d^2 / 4`.
pub fn rgb_cloud() -> Result<ChromaticVoxelGrid<3>, ParamError> {
    let bounds = crate::cloud::procedural_bounds()?;
    ChromaticVoxelGrid::from_fn(CLOUD_RESOLUTION, bounds, |p| {
        let d = cloud_density(p);
        [0.5 * d, d, 0.5 * d + 0.25 * d * d]
    })
}

/// A 3-channel medium the colour picture can be made through: a box to frame and every
/// channel's exact optical depth.
pub trait RgbScene: ChromaticMedium<3> {
    /// The world-space box the content spans.
    fn frame(&self) -> Result<Aabb, String>;
    /// Every channel's exact optical depth over `[0, t_max]` of `ray`.
    fn exact_depths(&self, ray: &nulltrack::Ray, t_max: f32) -> Result<[f64; 3], String>;
}

impl RgbScene for ChromaticVoxelGrid<3> {
    fn frame(&self) -> Result<Aabb, String> {
        Ok(self.bounds())
    }

    /// Each channel's grid through [`reference::voxel_optical_depth`].
    fn exact_depths(&self, ray: &nulltrack::Ray, t_max: f32) -> Result<[f64; 3], String> {
        let mut out = [0.0; 3];
        for (c, tau) in out.iter_mut().enumerate() {
            *tau = reference::voxel_optical_depth(self.channel(c), ray, t_max)
                .map_err(|e| e.to_string())?;
        }
        Ok(out)
    }
}

impl<M: Scene> RgbScene for TintedMedium<&M, 3> {
    fn frame(&self) -> Result<Aabb, String> {
        self.inner().frame()
    }

    /// `sigma[c]` times the grid's exact optical depth.
    fn exact_depths(&self, ray: &nulltrack::Ray, t_max: f32) -> Result<[f64; 3], String> {
        let tau = self.inner().exact_depth(ray, t_max)?;
        Ok(self.sigma().map(|k| k as f64 * tau))
    }
}

/// An image of three planes (R, G, B), each row-major from the top.
pub type Planes = [Vec<f32>; 3];

/// `w x h` pixels of three channels, split into planes.
fn planes(pixels: &[[f32; 3]]) -> Planes {
    [0, 1, 2].map(|c| pixels.iter().map(|p| p[c]).collect())
}

/// Every channel's exact transmittance through every pixel.
pub fn exact_rgb<C: RgbScene + ?Sized>(
    scene: &C,
    camera: &Camera,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<Planes, String> {
    let (w, h) = (camera.width(), camera.height());
    let mut out = vec![[0.0f32; 3]; w * h];
    out.par_chunks_mut(w).enumerate().try_for_each(|(y, row)| {
        for (x, px) in row.iter_mut().enumerate() {
            let ray = camera.ray(x, y).map_err(|e| e.to_string())?;
            let tau = scene
                .exact_depths(&ray, camera.far)
                .map_err(|e| format!("exact optical depths of pixel ({x}, {y}): {e}"))?;
            *px = tau.map(|t| (-t).exp() as f32);
        }
        progress(1);
        Ok::<(), String>(())
    })?;
    Ok(planes(&out))
}

/// Render the pixels whose index is a multiple of `stride` with `spp` 3-channel estimates
/// each (the mean per channel), rows in parallel, each pixel's generator seeded from the
/// run's seed, the estimator's name and the pixel's index ([`RGB_SALT`]). Pixels left out
/// are 0. The stats' violations are summed over the channels.
pub fn render_rgb<C: ChromaticMedium<3> + ?Sized>(
    medium: &C,
    camera: &Camera,
    spec: &Spec,
    spp: u32,
    seed: u64,
    stride: usize,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<(Planes, RenderStats), String> {
    let walker = &spec.estimator;
    let w = camera.width();
    let mut out = vec![[0.0f32; 3]; w * camera.height()];
    let stats = out
        .par_chunks_mut(w)
        .enumerate()
        .map(|(y, row)| {
            let mut stats = RenderStats::default();
            for (x, px) in row.iter_mut().enumerate() {
                let index = y * w + x;
                if !index.is_multiple_of(stride) {
                    continue;
                }
                let ray = camera.ray(x, y).map_err(|e| e.to_string())?;
                let mut rng =
                    Pcg64::seed_from_u64(stream_seed(seed, spec.name, RGB_SALT, index as u64));
                let mut sum = [0.0f64; 3];
                for _ in 0..spp {
                    let e = walker.estimate_channels(medium, &ray, camera.far, &mut rng);
                    for (s, v) in sum.iter_mut().zip(e.values) {
                        *s += v as f64;
                    }
                    let violations = e.majorant_violations.iter().map(|&v| v as u64).sum();
                    stats = stats.add_counts(e.lookups, e.is_clean(), violations);
                }
                *px = sum.map(|s| (s / spp as f64) as f32);
            }
            progress(1);
            Ok::<RenderStats, String>(stats)
        })
        .try_reduce(RenderStats::default, |a, b| Ok(a.merge(b)))?;
    Ok((planes(&out), stats))
}

/// The planes as interleaved 8-bit sRGB.
pub fn srgb_bytes(img: &Planes) -> Vec<u8> {
    (0..img[0].len())
        .flat_map(|i| img.iter().map(move |p| crate::cloud::srgb8(p[i])))
        .collect()
}

/// The images side by side, `per_row` to a row, with `gap` white pixels between them and
/// around them, as interleaved 8-bit RGB: returns the montage's width, height and bytes.
pub fn montage(
    images: &[Vec<u8>],
    w: usize,
    h: usize,
    per_row: usize,
    gap: usize,
) -> (usize, usize, Vec<u8>) {
    let cols = images.len().clamp(1, per_row.max(1));
    let rows = images.len().div_ceil(cols).max(1);
    let (mw, mh) = (gap + cols * (w + gap), gap + rows * (h + gap));
    let mut out = vec![255u8; mw * mh * 3];
    for (i, img) in images.iter().enumerate() {
        let (x0, y0) = (gap + (i % cols) * (w + gap), gap + (i / cols) * (h + gap));
        for y in 0..h {
            let dst = ((y0 + y) * mw + x0) * 3;
            out[dst..dst + w * 3].copy_from_slice(&img[y * w * 3..(y + 1) * w * 3]);
        }
    }
    (mw, mh, out)
}
