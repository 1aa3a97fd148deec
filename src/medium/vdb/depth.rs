//! The exact optical depth of a [`VdbGrid`] along a ray.
//!
//! Between two consecutive crossings of integer planes of index space the eight voxels a
//! point interpolates are fixed and each of the three weights is linear in `t`, so the
//! trilinear density is a cubic in `t`: 4-point Gauss–Legendre (exact to degree 7)
//! integrates it exactly, cell by cell, in `f64`. The majorant segments partition the ray:
//! a segment whose bound equals its control covers voxels of one value and contributes that
//! value times its length; the gaps between segments are vacuum.

use super::VdbGrid;
use crate::{Medium, Ray};

/// Nodes and weights of 4-point Gauss–Legendre on `[-1, 1]`, the positive half.
const GL4: [(f64, f64); 2] = [
    (0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
];

/// The trilinear density of `grid` at index-space point `u`, in `f64`.
pub(super) fn density_f64(grid: &VdbGrid, u: [f64; 3]) -> f64 {
    let base = u.map(f64::floor);
    let w = [0, 1, 2].map(|a| u[a] - base[a]);
    let b = base.map(|x| x as i64);
    let mut sum = 0.0;
    for corner in 0..8usize {
        let mut weight = 1.0;
        let mut v = b;
        for a in 0..3 {
            if corner >> (2 - a) & 1 == 1 {
                weight *= w[a];
                v[a] += 1;
            } else {
                weight *= 1.0 - w[a];
            }
        }
        if weight != 0.0 {
            sum += weight * grid.tree.voxel(v) as f64;
        }
    }
    sum
}

/// `integral_a^b density(o + t d) dt`, cell by cell.
fn integrate(grid: &VdbGrid, o: [f64; 3], d: [f64; 3], a: f64, b: f64) -> f64 {
    let mut cuts = vec![a, b];
    for k in 0..3 {
        if d[k] == 0.0 {
            continue;
        }
        let (ua, ub) = (o[k] + a * d[k], o[k] + b * d[k]);
        let (lo, hi) = (ua.min(ub).ceil() as i64, ua.max(ub).floor() as i64);
        for plane in lo..=hi {
            let t = (plane as f64 - o[k]) / d[k];
            if t > a && t < b {
                cuts.push(t);
            }
        }
    }
    cuts.sort_by(f64::total_cmp);
    cuts.dedup();
    let at = |t: f64| density_f64(grid, [0, 1, 2].map(|k| o[k] + t * d[k]));
    cuts.windows(2)
        .map(|w| {
            let (c, h) = (0.5 * (w[0] + w[1]), 0.5 * (w[1] - w[0]));
            h * GL4
                .iter()
                .map(|&(x, wt)| wt * (at(c - h * x) + at(c + h * x)))
                .sum::<f64>()
        })
        .sum()
}

/// The optical depth over `[0, t_max]`; `None` when `t_max` is NaN or negative.
pub(super) fn optical_depth(grid: &VdbGrid, ray: &Ray, t_max: f32) -> Option<f64> {
    if !(t_max >= 0.0) {
        return None;
    }
    let (o, d) = grid.index_ray(ray);
    let mut total = 0.0;
    for seg in grid.majorants(ray, t_max) {
        let (a, b) = (seg.t_min as f64, seg.t_max.min(t_max) as f64);
        if !(b > a) {
            continue;
        }
        total += if seg.majorant == seg.control {
            seg.majorant as f64 * (b - a)
        } else {
            integrate(grid, o, d, a, b)
        };
    }
    Some(total)
}
