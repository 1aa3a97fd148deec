//! The sweep's procedural cloud: a dense [`VoxelGrid`] of `n^3` voxels over the unit box,
//! built from a procedural field with [`VoxelGrid::from_fn`], as a user's grid would be read.
//!
//! The field is a union of five balls whose surface is displaced by two octaves of value
//! noise, with a density inside that varies by a factor of ten (billows) and a thin fringe
//! at the surface: about 20 % of the box is non-empty, so a global bound is loose twice
//! over (empty space, and billows ten times below the peak).

use nulltrack::{Aabb, ParamError, VoxelGrid};

/// A ball: centre and radius, in units of the box.
const BALLS: [([f32; 3], f32); 5] = [
    ([0.50, 0.46, 0.50], 0.27),
    ([0.28, 0.40, 0.58], 0.17),
    ([0.71, 0.42, 0.40], 0.19),
    ([0.52, 0.63, 0.52], 0.16),
    ([0.39, 0.55, 0.32], 0.12),
];

/// How far the noise moves the surface, in units of a ball's radius.
const ROUGHNESS: f32 = 0.35;

/// The densest voxel (the box is the unit cube): a ray through the middle sees an optical
/// depth of a few.
pub const PEAK: f32 = 8.0;

/// A hash of a lattice point to `[0, 1)`.
fn hash(x: i32, y: i32, z: i32, seed: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x9E37_79B1)
        ^ (y as u32).wrapping_mul(0x85EB_CA77)
        ^ (z as u32).wrapping_mul(0xC2B2_AE3D)
        ^ seed.wrapping_mul(0x27D4_EB2F);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    (h >> 8) as f32 / (1u32 << 24) as f32
}

/// Value noise in `[0, 1]` on a lattice of spacing `1 / freq`, smoothstep-interpolated.
fn value_noise(p: [f32; 3], freq: f32, seed: u32) -> f32 {
    let q = p.map(|x| x * freq);
    let b = q.map(f32::floor);
    let f = [0, 1, 2].map(|a| {
        let t = q[a] - b[a];
        t * t * (3.0 - 2.0 * t)
    });
    let b = b.map(|x| x as i32);
    let mut sum = 0.0;
    for c in 0..8 {
        let (mut w, mut v) = (1.0, b);
        for a in 0..3 {
            if c >> a & 1 == 1 {
                w *= f[a];
                v[a] += 1;
            } else {
                w *= 1.0 - f[a];
            }
        }
        sum += w * hash(v[0], v[1], v[2], seed);
    }
    sum
}

/// The cloud's density at `p` in the unit box.
pub fn density(p: [f32; 3]) -> f32 {
    let shape = BALLS
        .iter()
        .map(|(c, r)| {
            let d = [0, 1, 2].map(|a| p[a] - c[a]);
            1.0 - (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() / r
        })
        .fold(f32::NEG_INFINITY, f32::max);
    // Outside every ball's reach the noise cannot bring the surface back: skip it.
    if shape <= -0.5 * ROUGHNESS {
        return 0.0;
    }
    let noise = 0.65 * value_noise(p, 12.0, 2) + 0.35 * value_noise(p, 40.0, 1);
    let s = shape + ROUGHNESS * (noise - 0.5);
    if s <= 0.0 {
        return 0.0;
    }
    let edge = (s * 6.0).min(1.0);
    let billow = 0.1 + 0.9 * ((noise - 0.3) / 0.5).clamp(0.0, 1.0).powi(2);
    PEAK * edge * billow
}

/// The cloud as an `n^3` voxel grid over the unit box, with the grid's default majorants.
pub fn cloud_grid(n: usize) -> Result<VoxelGrid, ParamError> {
    VoxelGrid::from_fn([n; 3], Aabb::unit(), |p| density([p.x, p.y, p.z]))
}
