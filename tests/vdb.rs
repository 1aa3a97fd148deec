//! The sparse VDB medium: trilinear lookups against a brute-force interpolation of the
//! stored voxels, the lanes against the scalar lookups (bitwise), the majorant segments
//! against the density along many rays, the exact optical depth against quadrature, and
//! every estimator unbiased against the exact transmittance, scalar and batched.
//!
//! Statistics: two-sided z-tests with fixed seeds, sigma from the sample variance, Sidak
//! over the file's planned z-tests at `common::ALPHA` (tests/common/mod.rs).

mod common;

use common::Family;
use common::lanes::{density_lanes_at, levels};
use fearless_simd::dispatch;
use nulltrack::medium::{VdbMajorantKind, VdbRate, VdbRateLevel};
use nulltrack::{AnyEstimator, Medium, Ray, VdbError, VdbGrid, Vec3, batch, reference};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use std::collections::HashMap;

// ---------------------------------------------------------------------------------------
// Grids and an independent oracle.

/// A grid's nodes as given, and the brute-force value of a voxel and trilinear density.
struct Nodes {
    background: f32,
    scale: [f64; 3],
    translation: [f64; 3],
    leaves: Vec<([i32; 3], Box<[f32; 512]>)>,
    tiles: Vec<([i32; 3], u32, f32)>,
}

impl Nodes {
    fn grid(&self) -> VdbGrid {
        VdbGrid::from_leaves(
            self.background,
            self.scale,
            self.translation,
            self.leaves.clone(),
            self.tiles.clone(),
        )
        .unwrap()
    }

    fn oracle(&self) -> Oracle {
        let mut leaves = HashMap::new();
        for (o, v) in &self.leaves {
            leaves.insert(o.map(|c| c >> 3), v.clone());
        }
        let mut tiles = Vec::new();
        for &(o, l, v) in &self.tiles {
            tiles.push((o, l, v));
        }
        Oracle {
            background: self.background,
            scale: self.scale,
            translation: self.translation,
            leaves,
            tiles,
        }
    }
}

struct Oracle {
    background: f32,
    scale: [f64; 3],
    translation: [f64; 3],
    leaves: HashMap<[i32; 3], Box<[f32; 512]>>,
    tiles: Vec<([i32; 3], u32, f32)>,
}

impl Oracle {
    fn voxel(&self, v: [i64; 3]) -> f32 {
        let key = v.map(|c| (c >> 3) as i32);
        if let Some(leaf) = self.leaves.get(&key) {
            let [x, y, z] = v.map(|c| (c & 7) as usize);
            return leaf[x << 6 | y << 3 | z];
        }
        for &(o, l, value) in &self.tiles {
            if (0..3).all(|a| v[a] >= o[a] as i64 && v[a] < o[a] as i64 + (1i64 << l)) {
                return value;
            }
        }
        self.background
    }

    fn index(&self, p: Vec3) -> [f64; 3] {
        [0, 1, 2].map(|a| (p[a] as f64 - self.translation[a]) / self.scale[a])
    }

    /// The trilinear density at `p`, in f64, and the largest voxel it reads.
    fn density(&self, p: Vec3) -> (f64, f64) {
        self.density_at_index(self.index(p))
    }

    /// The trilinear density at index point `u`, in f64, and the largest voxel it reads.
    fn density_at_index(&self, u: [f64; 3]) -> (f64, f64) {
        let b = u.map(|x| x.floor() as i64);
        let mut sum = 0.0;
        let mut big = 0.0f64;
        for corner in 0..8 {
            let mut w = 1.0;
            let mut v = b;
            for a in 0..3 {
                let f = u[a] - b[a] as f64;
                if corner >> a & 1 == 1 {
                    w *= f;
                    v[a] += 1;
                } else {
                    w *= 1.0 - f;
                }
            }
            let x = self.voxel(v) as f64;
            big = big.max(x);
            sum += w * x;
        }
        (sum, big)
    }

    /// The exact optical depth over `[t0, t1]` (finite) of the ray, in the grid's index
    /// space: between consecutive crossings of integer planes the eight voxels are fixed and
    /// the density is a cubic in `t`, which 3-point Gauss-Legendre (exact to degree 5)
    /// integrates exactly. Independent of the medium's own `optical_depth` (another rule,
    /// its own crossings, the voxels from the nodes as given).
    fn depth(&self, ray: &Ray, t0: f64, t1: f64) -> f64 {
        let (o, d) = (ray.origin(), ray.dir());
        let o = [0, 1, 2].map(|a| (o[a] as f64 - self.translation[a]) / self.scale[a]);
        let d = [0, 1, 2].map(|a| d[a] as f64 / self.scale[a]);
        let mut cuts = vec![t0, t1];
        for a in 0..3 {
            if d[a] == 0.0 {
                continue;
            }
            let (ua, ub) = (o[a] + t0 * d[a], o[a] + t1 * d[a]);
            for plane in ua.min(ub).ceil() as i64..=ua.max(ub).floor() as i64 {
                let t = (plane as f64 - o[a]) / d[a];
                if t > t0 && t < t1 {
                    cuts.push(t);
                }
            }
        }
        cuts.sort_by(f64::total_cmp);
        const GL3: [(f64, f64); 3] = [
            (0.0, 8.0 / 9.0),
            (0.774_596_669_241_483_4, 5.0 / 9.0),
            (-0.774_596_669_241_483_4, 5.0 / 9.0),
        ];
        let at = |t: f64| self.density_at_index([0, 1, 2].map(|a| o[a] + t * d[a])).0;
        cuts.windows(2)
            .map(|w| {
                let (c, h) = (0.5 * (w[0] + w[1]), 0.5 * (w[1] - w[0]));
                h * GL3.iter().map(|&(x, wt)| wt * at(c + h * x)).sum::<f64>()
            })
            .sum()
    }

    /// The exact optical depth over `[0, t_max]` of a grid whose background is 0: the ray
    /// clipped to the nodes' index box (grown by two voxels), then [`depth`](Self::depth).
    fn depth_to(&self, ray: &Ray, t_max: f32) -> f64 {
        assert_eq!(self.background, 0.0);
        let (mut lo, mut hi) = ([i64::MAX; 3], [i64::MIN; 3]);
        let nodes = self
            .leaves
            .keys()
            .map(|k| (k.map(|c| c as i64 * 8), 8i64))
            .chain(
                self.tiles
                    .iter()
                    .map(|&(o, l, _)| (o.map(i64::from), 1i64 << l)),
            );
        for (o, e) in nodes {
            for a in 0..3 {
                lo[a] = lo[a].min(o[a] - 2);
                hi[a] = hi[a].max(o[a] + e + 2);
            }
        }
        let (o, d) = (ray.origin(), ray.dir());
        let (mut t0, mut t1) = (0.0f64, t_max as f64);
        for a in 0..3 {
            let oi = (o[a] as f64 - self.translation[a]) / self.scale[a];
            let di = d[a] as f64 / self.scale[a];
            if di == 0.0 {
                if !(oi >= lo[a] as f64 && oi <= hi[a] as f64) {
                    return 0.0;
                }
                continue;
            }
            let (p, q) = ((lo[a] as f64 - oi) / di, (hi[a] as f64 - oi) / di);
            t0 = t0.max(p.min(q));
            t1 = t1.min(p.max(q));
        }
        if t0 < t1 {
            self.depth(ray, t0, t1)
        } else {
            0.0
        }
    }

    /// The f32 trilinear in the crate's order (z, then y, then x) at an index point whose
    /// coordinates are exact in f32.
    fn density_f32(&self, u: [f32; 3]) -> f32 {
        let b = u.map(|x| x.floor());
        let f = [0, 1, 2].map(|a| u[a] - b[a]);
        let c = b.map(|x| x as i64);
        let v = |dx: i64, dy: i64, dz: i64| self.voxel([c[0] + dx, c[1] + dy, c[2] + dz]);
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let c00 = lerp(v(0, 0, 0), v(0, 0, 1), f[2]);
        let c01 = lerp(v(0, 1, 0), v(0, 1, 1), f[2]);
        let c10 = lerp(v(1, 0, 0), v(1, 0, 1), f[2]);
        let c11 = lerp(v(1, 1, 0), v(1, 1, 1), f[2]);
        lerp(lerp(c00, c01, f[1]), lerp(c10, c11, f[1]), f[0])
    }
}

fn hash(x: i64, y: i64, z: i64) -> u32 {
    let h = (x as u32).wrapping_mul(0x9E37_79B1)
        ^ (y as u32).wrapping_mul(0x85EB_CA77)
        ^ (z as u32).wrapping_mul(0xC2B2_AE3D);
    (h ^ (h >> 15)).wrapping_mul(0x27D4_EB2F) >> 8
}

/// A small cloud: a ball of leaves of smooth density with noise and some empty voxels,
/// leaf-sized tiles beside it, a tile of a lower node (128^3) next to it, on a scaled and
/// translated grid with negative coordinates.
fn cloud_nodes(scale: [f64; 3], translation: [f64; 3]) -> Nodes {
    let mut leaves = Vec::new();
    let centre = [-4.0, 12.0, 20.0];
    for bx in -6..4 {
        for by in -3..6 {
            for bz in 0..6 {
                let o = [bx * 8, by * 8, bz * 8];
                let d = [0, 1, 2].map(|a| o[a] as f64 + 4.0 - centre[a]);
                if (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() > 30.0 {
                    continue;
                }
                let values = Box::new(std::array::from_fn(|n| {
                    let v = [
                        o[0] + (n >> 6) as i32,
                        o[1] + (n >> 3 & 7) as i32,
                        o[2] + (n & 7) as i32,
                    ];
                    let r = [0, 1, 2].map(|a| v[a] as f64 - centre[a]);
                    let r = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                    let noise =
                        (hash(v[0] as i64, v[1] as i64, v[2] as i64) % 1000) as f64 / 1000.0;
                    let base = (1.0 - r / 28.0).max(0.0) * 6.0;
                    if noise < 0.1 {
                        0.0
                    } else {
                        (base * (0.6 + 0.8 * noise)) as f32
                    }
                }));
                leaves.push((o, values));
            }
        }
    }
    let tiles = vec![
        ([32, 0, 0], 3, 2.5),
        ([32, 8, 0], 3, 0.5),
        ([-64, -8, 8], 3, 1.0),
        ([128, 0, 0], 7, 0.125),
    ];
    Nodes {
        background: 0.0,
        scale,
        translation,
        leaves,
        tiles,
    }
}

/// The cloud in the unit-ish box: voxels of about 0.02, a translation.
fn cloud() -> Nodes {
    cloud_nodes([0.02, 0.025, 0.0175], [0.9, -0.2, 0.1])
}

/// Leaves next to a root tile (4096^3) of another value, and a background above 0.
fn root_tile_nodes() -> Nodes {
    let mut leaves = Vec::new();
    for bx in 512..516 {
        for by in 0..2 {
            let o = [bx * 8, by * 8, 0];
            leaves.push((
                o,
                Box::new(std::array::from_fn(|n| {
                    (hash(o[0] as i64 + n as i64, o[1] as i64, 7) % 100) as f32 / 25.0
                })),
            ));
        }
    }
    Nodes {
        background: 0.05,
        scale: [1.0 / 1024.0; 3],
        translation: [0.0; 3],
        leaves,
        tiles: vec![([0, 0, 0], 12, 0.75)],
    }
}

fn rng(label: &str) -> Pcg64 {
    Pcg64::seed_from_u64(common::seed_of(label))
}

/// A point of the box `[lo, hi]`.
fn point_in(r: &mut Pcg64, lo: Vec3, hi: Vec3) -> Vec3 {
    Vec3::new(
        r.random_range(lo.x..hi.x),
        r.random_range(lo.y..hi.y),
        r.random_range(lo.z..hi.z),
    )
}

fn unit_dir(r: &mut Pcg64) -> Vec3 {
    loop {
        let d = point_in(r, Vec3::splat(-1.0), Vec3::splat(1.0));
        if d.length() > 0.1 && d.length() <= 1.0 {
            return d;
        }
    }
}

/// The world box of a grid's content, widened by `pad` voxels.
fn world_box(n: &Nodes, g: &VdbGrid, pad: f64) -> (Vec3, Vec3) {
    let (lo, hi) = g.index_bounds().unwrap();
    let w = |i: f64, a: usize| (i * n.scale[a] + n.translation[a]) as f32;
    let a = [0, 1, 2].map(|k| w(lo[k] as f64 - pad, k));
    let b = [0, 1, 2].map(|k| w(hi[k] as f64 + 1.0 + pad, k));
    (
        Vec3::from([0, 1, 2].map(|k| a[k].min(b[k]))),
        Vec3::from([0, 1, 2].map(|k| a[k].max(b[k]))),
    )
}

// ---------------------------------------------------------------------------------------
// Lookups.

#[test]
fn lookups_equal_the_trilinear_of_the_stored_voxels() {
    for (name, nodes) in [("cloud", cloud()), ("root tile", root_tile_nodes())] {
        let g = nodes.grid();
        let o = nodes.oracle();
        let (lo, hi) = world_box(&nodes, &g, 12.0);
        let mut r = rng(name);
        let mut worst = 0.0f64;
        let (first, _) = g.index_bounds().unwrap();
        for _ in 0..200_000 {
            let p = point_in(&mut r, lo, hi);
            let (exact, big) = o.density(p);
            let d = g.density(p) as f64;
            // The medium computes the index coordinate in f32 relative to its frame's corner
            // `W` (a multiple of 128 voxels, at most 130 below the first node): `v = (p -
            // fl(W)) * fl(1 / h)`, four roundings of at most `|W| / h`, `|v|`, `|v|`, `|v|`
            // half-ulps, with `|v| <= |u| + |first| + 130` and `|W| / h <= |first| + 130 +
            // |t / h|`. The density moves by at most the largest voxel read per voxel of
            // coordinate error on each axis (the bound doubled for second-order terms); the seven lerps
            // round by a few ulps of it.
            let u = o.index(p);
            let half_ulp = 0.5 * f32::EPSILON as f64;
            let coord: f64 = (0..3)
                .map(|a| {
                    let frame = first[a].abs() as f64 + 130.0;
                    let v = u[a].abs() + frame;
                    let w = frame + (nodes.translation[a] / nodes.scale[a]).abs();
                    (w + 3.0 * v + 2.0) * half_ulp * 2.0
                })
                .sum();
            let tol = big * (coord + 8.0 * f32::EPSILON as f64) + 1e-30;
            assert!(
                (d - exact).abs() <= tol,
                "{name}: density at {p} is {d}, brute force {exact} (tol {tol})"
            );
            worst = worst.max((d - exact).abs() / (big + 1e-30));
        }
        eprintln!("{name}: largest difference {worst:.2e} of the largest voxel read");
        // Voxel values read back.
        for (origin, values) in nodes.leaves.iter().take(20) {
            for n in [0, 7, 63, 64, 511] {
                let v = [
                    origin[0] + (n >> 6) as i32,
                    origin[1] + (n >> 3 & 7) as i32,
                    origin[2] + (n & 7) as i32,
                ];
                assert_eq!(g.voxel(v), values[n]);
            }
        }
    }
}

#[test]
fn lookups_at_exact_index_points_are_bitwise_the_f32_trilinear() {
    // Unit voxels, no translation: index coordinates are the points, exactly.
    let nodes = cloud_nodes([1.0; 3], [0.0; 3]);
    let g = nodes.grid();
    let o = nodes.oracle();
    let mut r = rng("exact points");
    for _ in 0..200_000 {
        // Multiples of 1/64 in [-80, 200) x [-40, 60) x [-16, 64).
        let u = [
            r.random_range(-80 * 64..200 * 64) as f32 / 64.0,
            r.random_range(-40 * 64..60 * 64) as f32 / 64.0,
            r.random_range(-16 * 64..64 * 64) as f32 / 64.0,
        ];
        let p = Vec3::from(u);
        let (d, e) = (g.density(p), o.density_f32(u));
        assert_eq!(d.to_bits(), e.to_bits(), "at {p}: {d} vs {e}");
    }
    assert_eq!(g.density(Vec3::NAN), 0.0);
    assert_eq!(g.density(Vec3::new(1e30, 0.0, 0.0)), 0.0);
    let root = root_tile_nodes().grid();
    assert_eq!(root.density(Vec3::new(-1e30, 0.0, 0.0)), 0.05);
    assert_eq!(root.density(Vec3::splat(0.5)), 0.75);
}

#[test]
fn lane_densities_are_bitwise_the_scalar_density() {
    for (name, nodes) in [("cloud", cloud()), ("root tile", root_tile_nodes())] {
        let g = nodes.grid();
        let (lo, hi) = world_box(&nodes, &g, 12.0);
        let mut r = rng(name);
        let mut pts: Vec<Vec3> = (0..100_000).map(|_| point_in(&mut r, lo, hi)).collect();
        // Points on the planes between leaves and regions, and NaN and far away.
        let h = Vec3::from(nodes.scale.map(|s| s as f32));
        let t = Vec3::from(nodes.translation.map(|s| s as f32));
        for i in -80..200 {
            for j in [-9, -1, 0, 7, 8, 15, 16, 127, 128] {
                let u = Vec3::new(i as f32 * 0.5, j as f32, (i % 8) as f32 + 0.25);
                pts.push(t + u * h);
                pts.push(t + Vec3::new(u.y, u.x, u.z) * h);
            }
        }
        pts.extend([Vec3::NAN, Vec3::INFINITY, Vec3::new(1e30, 0.0, 0.0)]);
        for level in levels() {
            for mask in [u16::MAX, 0b1010_0110_0101_1001] {
                let lanes = dispatch!(level, simd => density_lanes_at(simd, &g, &pts, mask));
                for (l, (p, d)) in pts.iter().zip(&lanes).enumerate() {
                    if mask >> (l % 16) & 1 == 0 {
                        continue;
                    }
                    let s = g.density(*p);
                    assert_eq!(
                        d.to_bits(),
                        s.to_bits(),
                        "{name} at {level:?}, {p}: lanes {d} scalar {s}"
                    );
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Majorants.

/// Rays of a grid: from outside through the box, from inside, along node planes (grazing
/// leaf and region faces exactly and a hair off), axis-aligned and oblique.
fn rays(nodes: &Nodes, g: &VdbGrid, n: usize, label: &str) -> Vec<(Ray, f32)> {
    let (lo, hi) = world_box(nodes, g, 3.0);
    let span = (hi - lo).length();
    let mut r = rng(label);
    let mut out = Vec::new();
    let h = Vec3::from(nodes.scale.map(|s| s as f32));
    let t = Vec3::from(nodes.translation.map(|s| s as f32));
    for k in 0..n {
        let ray = match k % 4 {
            0 => {
                let c = point_in(&mut r, lo, hi);
                let d = unit_dir(&mut r);
                Ray::new(c - d * span, d).unwrap()
            }
            1 => Ray::new(point_in(&mut r, lo, hi), unit_dir(&mut r)).unwrap(),
            _ => {
                // Along an axis, on a plane between leaves (or a hair off it).
                let axis = r.random_range(0..3usize);
                let mut u = (point_in(&mut r, lo, hi) - t) / h;
                let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
                u[a1] = (u[a1] / 8.0).round() * 8.0;
                if k % 4 == 3 {
                    u[a2] = (u[a2] / 8.0).round() * 8.0 + [-1e-3, 0.0, 1e-3][k % 3];
                }
                let mut d = Vec3::ZERO;
                d[axis] = if r.random_bool(0.5) { 1.0 } else { -1.0 };
                if k % 8 == 7 {
                    d[a1] = 1e-4;
                }
                let p = t + u * h;
                Ray::new(p - d * span, d).unwrap()
            }
        };
        let t_max = if k % 5 == 0 {
            f32::INFINITY
        } else {
            r.random_range(0.0..2.0 * span)
        };
        out.push((ray, t_max));
    }
    out
}

fn check_bounds(name: &str, nodes: &Nodes, g: &VdbGrid, rays: &[(Ray, f32)]) {
    let mut r = rng(name);
    let (mut points, mut violations, mut segments) = (0u64, 0u64, 0u64);
    for (ray, t_max) in rays {
        let segs: Vec<_> = g.majorants(ray, *t_max).collect();
        let mut last = 0.0f32;
        for s in &segs {
            assert!(
                s.is_valid() && s.t_min >= last && s.t_max <= *t_max,
                "{name}: {s:?} after {last}"
            );
            last = s.t_max;
            segments += 1;
            let len = s.t_max.min(1e3) - s.t_min;
            let mut ts: Vec<f32> = (0..24).map(|_| s.t_min + r.random::<f32>() * len).collect();
            ts.extend([
                s.t_min,
                s.t_max.min(1e3),
                s.t_min.next_up(),
                s.t_max.min(1e3).next_down(),
            ]);
            for t in ts {
                if !(t >= s.t_min && t <= s.t_max) {
                    continue;
                }
                let d = g.density(ray.at(t));
                points += 1;
                if d > s.majorant || (d - s.control).abs() > s.residual {
                    violations += 1;
                    eprintln!("{name}: density {d} at t = {t} of {ray:?} outside {s:?}");
                }
            }
        }
        // Outside the segments the density is 0 (the background of these grids).
        let end = t_max.min(10.0 * (segs.last().map_or(1.0, |s| s.t_max.min(1e3)) + 1.0));
        for _ in 0..64 {
            let t = r.random::<f32>() * end;
            if segs.iter().any(|s| t >= s.t_min && t <= s.t_max) {
                continue;
            }
            points += 1;
            let d = g.density(ray.at(t));
            if d != 0.0 {
                violations += 1;
                eprintln!("{name}: density {d} at t = {t} of {ray:?} between segments");
            }
        }
    }
    let _ = nodes;
    eprintln!("{name}: {segments} segments, {points} points, {violations} violations");
    assert_eq!(violations, 0, "{name}");
}

#[test]
fn majorant_segments_bound_the_density() {
    let nodes = cloud();
    let g = nodes.grid();
    let bound_rays = rays(&nodes, &g, 3000, "bound rays");
    for kind in [
        VdbMajorantKind::Tree,
        VdbMajorantKind::Grid(64),
        VdbMajorantKind::Grid(7),
        VdbMajorantKind::Global,
    ] {
        let m = g.clone().with_majorants(kind).unwrap();
        check_bounds(&format!("cloud {kind:?}"), &nodes, &m, &bound_rays);
    }
    // Its content spans more than 32^3 regions: the walk starts from the upper nodes.
    let root = root_tile_nodes();
    let gr = root.grid();
    check_bounds(
        "root tile",
        &root,
        &gr,
        &rays(&root, &gr, 1000, "root rays"),
    );
    let unit = cloud_nodes([1.0; 3], [0.0; 3]);
    let gu = unit.grid();
    check_bounds(
        "unit cloud",
        &unit,
        &gu,
        &rays(&unit, &gu, 3000, "unit rays"),
    );
}

#[test]
fn empty_space_is_skipped() {
    // Three leaves along x on unit voxels: two in one upper node (in regions 16 apart), one
    // three upper nodes further. The tree's segments lie within the leaves' footprints at
    // block granularity (a leaf's block, the block before it, whose last cells read the
    // leaf's first voxels, and the block after it, which a point rounded a hair back into
    // the leaf reads), so the blocks, regions and upper nodes between them, empty, give no
    // segment; the other kinds
    // cover the gaps with their coarser cells but never report a majorant of 0.
    let origins = [[0, 0, 0], [2048, 0, 0], [3 * 4096 + 64, 0, 0]];
    let leaves: Vec<_> = origins
        .iter()
        .map(|&o| (o, Box::new(std::array::from_fn(|n| 1.0 + (n % 7) as f32))))
        .collect();
    let g = VdbGrid::from_leaves(0.0, [1.0; 3], [0.0; 3], leaves, vec![]).unwrap();
    for (y, z) in [(4.5, 4.5), (0.25, 7.75), (-0.5, 3.0)] {
        let ray = Ray::new(Vec3::new(-100.0, y, z), Vec3::X).unwrap();
        let segs: Vec<_> = g.majorants(&ray, f32::INFINITY).collect();
        let near = |x: f32| {
            origins
                .iter()
                .any(|o| x >= o[0] as f32 - 8.0 && x <= o[0] as f32 + 16.0)
        };
        for s in &segs {
            let (a, b) = (ray.at(s.t_min).x, ray.at(s.t_max).x);
            assert!(
                near(a) && near(b) && b - a <= 24.0,
                "{s:?} at x in [{a}, {b}] of {segs:?}"
            );
            assert!(s.majorant > 0.0);
        }
        // One segment per leaf crossed (equal neighbours merged), none between.
        assert_eq!(segs.len(), 3, "{segs:?}");
        for kind in [VdbMajorantKind::Grid(64), VdbMajorantKind::Global] {
            let m = g.clone().with_majorants(kind).unwrap();
            let segs: Vec<_> = m.majorants(&ray, f32::INFINITY).collect();
            assert!(
                !segs.is_empty() && segs.iter().all(|s| s.majorant > 0.0),
                "{kind:?}"
            );
            for w in segs.windows(2) {
                assert!(w[0].t_max <= w[1].t_min, "{kind:?}: {w:?}");
            }
        }
    }
}

/// `8^3` leaves (`64^3` unit-cube voxels of `1/64`), every voxel `thin` or 1 % more by a
/// hash, and the leaf at block `(3, 3, 3)` all `core` if given.
fn slab(thin: f32, core: Option<f32>) -> VdbGrid {
    let mut leaves = Vec::new();
    for x in 0..8 {
        for y in 0..8 {
            for z in 0..8 {
                let o = [x * 8, y * 8, z * 8];
                let v = match core {
                    Some(c) if [x, y, z] == [3, 3, 3] => Box::new([c; 512]),
                    _ => Box::new(std::array::from_fn(|n| {
                        let h = hash(o[0] as i64 + n as i64, o[1] as i64, o[2] as i64);
                        if h.is_multiple_of(2) {
                            thin
                        } else {
                            thin * 1.01
                        }
                    })),
                };
                leaves.push((o, v));
            }
        }
    }
    VdbGrid::from_leaves(0.0, [1.0 / 64.0; 3], [0.0; 3], leaves, vec![]).unwrap()
}

/// The majorant optical depth of a ray's segments.
fn bound_depth(g: &VdbGrid, ray: &Ray) -> f64 {
    g.majorants(ray, f32::INFINITY)
        .map(|s| s.majorant as f64 * (s.t_max - s.t_min) as f64)
        .sum()
}

#[test]
fn the_tree_walks_one_bound_where_refinement_gains_nothing() {
    // Every node's bound within 1 % of the global one: refining, or cutting the ray into
    // segments, costs more than it saves, so the tree walks the global bound's one segment.
    let g = slab(2.0, None);
    assert_eq!(g.majorant_kind(), VdbMajorantKind::Tree);
    let global = g.clone().with_majorants(VdbMajorantKind::Global).unwrap();
    let mut r = rng("one bound");
    for _ in 0..200 {
        let o = point_in(&mut r, Vec3::splat(-0.5), Vec3::splat(1.5));
        let ray = Ray::new(o, unit_dir(&mut r)).unwrap();
        let segs: Vec<_> = g.majorants(&ray, f32::INFINITY).collect();
        let want: Vec<_> = global.majorants(&ray, f32::INFINITY).collect();
        assert_eq!(segs, want, "{ray:?}");
        assert!(segs.len() <= 1, "{segs:?}");
    }
    // A dense leaf in it: the tree refines around it, and a ray that misses it walks a
    // bound close to the thin voxels' while the global bound is the core's.
    let g = slab(2.0, Some(400.0));
    let global = g.clone().with_majorants(VdbMajorantKind::Global).unwrap();
    let ray = Ray::new(Vec3::new(-0.5, 0.8, 0.8), Vec3::X).unwrap();
    let (tree, glob) = (bound_depth(&g, &ray), bound_depth(&global, &ray));
    assert!(tree < 1.1 * 2.02 && glob > 399.0, "{tree} {glob}");
    // Through the core: more than one segment, the core's bound only near it.
    let ray = Ray::new(Vec3::new(-0.5, 0.43, 0.43), Vec3::X).unwrap();
    let segs: Vec<_> = g.majorants(&ray, f32::INFINITY).collect();
    assert!(segs.len() >= 3, "{segs:?}");
    let dense: f32 = segs
        .iter()
        .filter(|s| s.majorant >= 400.0)
        .map(|s| s.t_max - s.t_min)
        .sum();
    assert!(dense <= 48.0 / 64.0, "{segs:?}");
}

#[test]
fn ratio_tracking_samples_at_its_rate_until_a_kind_is_chosen() {
    // The default: the tree for every use but ratio tracking's: pure ratio tracking
    // (SegmentUse::AnyRate) walks the per-node RMS rate the model chose (the same as that
    // rate set explicitly), ratio-then-delta and the clamped variant (SegmentUse::Rate)
    // exactly the global bound's segments; `with_majorants` then serves every use with its
    // kind, the tree included.
    use nulltrack::SegmentUse;
    let g = slab(2.0, Some(400.0));
    let chosen = g.ratio_rate().expect("a per-node rate on the slab");
    let explicit = g.clone().with_ratio_rate(chosen).unwrap();
    let global = g.clone().with_majorants(VdbMajorantKind::Global).unwrap();
    let tree = g.clone().with_majorants(VdbMajorantKind::Tree).unwrap();
    assert_eq!((global.ratio_rate(), tree.ratio_rate()), (None, None));
    let mut r = rng("rate use");
    let uses = [
        SegmentUse::Bound,
        SegmentUse::Rate,
        SegmentUse::AnyRate,
        SegmentUse::Residual,
        SegmentUse::Control,
        SegmentUse::NextFlightBound,
        SegmentUse::NextFlightRate,
        SegmentUse::PowerSeries,
    ];
    let mut differs = 0;
    for _ in 0..100 {
        let o = point_in(&mut r, Vec3::splat(-0.5), Vec3::splat(1.5));
        let ray = Ray::new(o, unit_dir(&mut r)).unwrap();
        let t_max = if r.random::<bool>() {
            f32::INFINITY
        } else {
            r.random::<f32>() * 2.0
        };
        let of = |m: &VdbGrid, u: SegmentUse| m.majorants_for(&ray, t_max, u).collect::<Vec<_>>();
        let walked = g.majorants(&ray, t_max).collect::<Vec<_>>();
        for u in uses {
            let want = match u {
                SegmentUse::Rate => of(&global, u),
                SegmentUse::AnyRate => of(&explicit, u),
                _ => walked.clone(),
            };
            assert_eq!(of(&g, u), want, "{u:?} {ray:?}");
            assert_eq!(of(&tree, u), walked, "explicit tree, {u:?} {ray:?}");
            assert_eq!(
                of(&global, u),
                of(&global, SegmentUse::Bound),
                "explicit global"
            );
            // Setting the rate leaves every other use as it was.
            if u != SegmentUse::AnyRate {
                assert_eq!(of(&explicit, u), of(&g, u), "{u:?}");
            }
        }
        differs += (of(&g, SegmentUse::AnyRate) != of(&global, SegmentUse::Rate)) as u32;
    }
    assert!(differs > 0, "the rate never differs from the global bound");
}

#[test]
fn the_background_outside_has_segments_too() {
    let nodes = root_tile_nodes();
    let g = nodes.grid();
    let ray = Ray::new(Vec3::new(-1.0, 0.01, 0.01), Vec3::X).unwrap();
    let segs: Vec<_> = g.majorants(&ray, 10.0).collect();
    assert_eq!(segs[0].t_min, 0.0);
    assert_eq!(segs.last().unwrap().t_max, 10.0);
    for w in segs.windows(2) {
        assert_eq!(w[0].t_max, w[1].t_min, "{segs:?}");
    }
    assert!(segs.iter().all(|s| s.majorant >= 0.05));
    // The ray (index y = z = 10.24, unit voxels of 1/1024) reads the tile's 0.75 over
    // voxels 0 to 4095, the background elsewhere, and the two one-voxel ramps between them
    // (mean 0.4); the leaves lie below z = 8, out of its stencil. In closed form, index
    // units over 1024: background from x = -1024 to -1 and 4096 to 9216, the ramps, the
    // tile. (An adaptive quadrature of the density over the segments is no check here:
    // where the tree walks the content as one segment, the one-voxel ramps inside it
    // escape its error estimate.)
    let exact = (0.05 * 1023.0 + 0.4 + 0.75 * 4095.0 + 0.4 + 0.05 * 5120.0) / 1024.0;
    let tau = reference::optical_depth(&g, &ray, 10.0, 1e-9).unwrap();
    assert!((tau - exact).abs() < 1e-6 * exact, "{tau} vs {exact}");
    assert_eq!(g.optical_depth(&ray, f32::INFINITY), Some(f64::INFINITY));
}

#[test]
fn exact_depth_equals_the_oracles_piecewise_integral() {
    // The medium's `optical_depth` (4-point Gauss-Legendre per cell, constant nodes as value
    // times length, over its majorant segments) against the oracle's (3-point per cell, its
    // own crossings, the nodes as given): both exact for the cubic on each cell, so they
    // agree to f64 rounding.
    for (name, nodes) in [
        ("cloud", cloud()),
        ("unit cloud", cloud_nodes([1.0; 3], [0.0; 3])),
    ] {
        let g = nodes.grid();
        let o = nodes.oracle();
        for (k, (ray, t_max)) in rays(&nodes, &g, 200, "depth rays").iter().enumerate() {
            let exact = o.depth_to(ray, *t_max);
            let medium = g.optical_depth(ray, *t_max).unwrap();
            assert!(
                (exact - medium).abs() <= 1e-9 * exact.max(1.0),
                "{name}, ray {k} {ray:?} to {t_max}: oracle {exact} medium {medium}"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------
// Unbiasedness.

/// Rays of the unbiasedness tests, and how many.
const RAYS: usize = 3;
/// z-tests: every estimator (`AnyEstimator::all()`) on every ray and path.
const PLANNED: usize = RAYS * AnyEstimator::COUNT * 2;

/// Rays through the cloud (index coordinates, mapped to world space): along x through the
/// ball and on through the 128^3 tile; from the ball's centre out of it; from the centre
/// into the leaf-sized tiles, ending inside one.
fn test_rays(nodes: &Nodes) -> Vec<(Ray, f32)> {
    let world = |u: [f64; 3]| {
        Vec3::from([0, 1, 2].map(|a| (u[a] * nodes.scale[a] + nodes.translation[a]) as f32))
    };
    let centre = world([-4.0, 12.0, 20.0]);
    let end = world([39.5, 6.5, 2.5]);
    vec![
        (
            Ray::new(world([-80.0, 12.5, 20.5]), Vec3::X).unwrap(),
            f32::INFINITY,
        ),
        (Ray::new(centre, Vec3::new(0.3, -0.5, 0.8)).unwrap(), 0.7),
        (
            Ray::new(centre, end - centre).unwrap(),
            (end - centre).length(),
        ),
    ]
}

#[test]
fn every_estimator_is_unbiased() {
    let fam = Family::new("vdb unbiased", common::ALPHA, PLANNED);
    let nodes = cloud();
    let g = nodes.grid();
    let o = nodes.oracle();
    let n = 40_000;
    for (ray, t_max) in test_rays(&nodes) {
        let tau = o.depth_to(&ray, t_max);
        let exact = (-tau).exp();
        assert!(exact > 0.01 && exact < 0.99, "{ray:?}: T = {exact}");
        for est in AnyEstimator::all() {
            for (path, scalar) in [("scalar", true), ("batched", false)] {
                let label = format!("{est} on {ray:?} [{path}]");
                let seed = common::seed_of(&label);
                let s = if scalar {
                    batch::estimate_stats_scalar(&est, &g, &ray, t_max, n, seed)
                } else {
                    batch::estimate_stats(&est, &g, &ray, t_max, n, seed)
                }
                .unwrap();
                assert_eq!(s.with_violations, 0, "{label}: majorant violations");
                assert_eq!(s.not_clean, 0, "{label}: {:?}", s.first_bad_status);
                let m = common::Moments {
                    n: s.n,
                    mean: s.mean,
                    variance: s.variance,
                };
                fam.mean(&label, &m, exact).unwrap();
            }
        }
    }
    fam.finish();
}

// ---------------------------------------------------------------------------------------
// Ratio tracking's rate (`SegmentUse::AnyRate`): a rate per node that need not bound.

/// The candidate rates the tests walk: every level at `k` 1 (far below the bound in the
/// dense nodes) and 8, with the default floor and none.
fn rates() -> Vec<VdbRate> {
    let mut out = Vec::new();
    for level in [
        VdbRateLevel::Global,
        VdbRateLevel::Region,
        VdbRateLevel::Quad,
        VdbRateLevel::Leaf,
    ] {
        for k in [1.0, 8.0] {
            for min_share in [VdbRate::DEFAULT_MIN_SHARE, 0.0] {
                out.push(VdbRate {
                    level,
                    k,
                    min_share,
                });
            }
        }
    }
    out
}

/// The model's choice on the fixtures, pinned: a change to the statistics, the cost model
/// or its constants shows here (update the pins with the reason in the commit).
#[test]
fn the_rate_models_choice_is_pinned() {
    let pins = [
        ("cloud", cloud().grid(), PIN_CLOUD),
        ("slab", slab(2.0, None), PIN_SLAB),
        ("slab with a core", slab(2.0, Some(400.0)), PIN_CORE),
        (
            "two_floats.vdb b",
            VdbGrid::open_grid(fixture("two_floats.vdb"), "b").unwrap(),
            PIN_FILE,
        ),
    ];
    let got: Vec<_> = pins.iter().map(|(n, g, _)| (*n, g.ratio_rate())).collect();
    for (name, g, (level, k)) in &pins {
        let want = VdbRate {
            level: *level,
            k: *k,
            min_share: VdbRate::DEFAULT_MIN_SHARE,
        };
        assert_eq!(g.ratio_rate(), Some(want), "{name}: {got:?}");
        // An explicit kind serves every use, the rate included.
        let explicit = g.clone().with_majorants(VdbMajorantKind::Tree).unwrap();
        assert_eq!(explicit.ratio_rate(), None, "{name}");
    }
    // A grid whose content spans more than 32^3 regions (here a root tile of 4096^3) gets
    // no per-node rate: ratio tracking samples at the global bound, as before.
    let wide = VdbGrid::open(fixture("cloud_blosc.vdb")).unwrap();
    assert_eq!(wide.ratio_rate(), None);
    let ray = Ray::new(Vec3::new(-5000.0, 70.0, 3.0), Vec3::X).unwrap();
    let use_ = nulltrack::SegmentUse::AnyRate;
    assert_eq!(
        wide.majorants_for(&ray, 1e4, use_).collect::<Vec<_>>(),
        wide.majorants_for(&ray, 1e4, nulltrack::SegmentUse::Rate)
            .collect::<Vec<_>>()
    );
    // Deterministic: the same voxels, the same choice and the same segments.
    let (a, b) = (cloud().grid(), cloud().grid());
    assert_eq!(a.ratio_rate(), b.ratio_rate());
    for (ray, t_max) in rays(&cloud(), &a, 50, "rate determinism") {
        let use_ = nulltrack::SegmentUse::AnyRate;
        assert_eq!(
            a.majorants_for(&ray, t_max, use_).collect::<Vec<_>>(),
            b.majorants_for(&ray, t_max, use_).collect::<Vec<_>>()
        );
    }
}

// The efficiency rises with k towards a limit no factor reaches while C_E (48 collisions)
// is not amortised, so every fixture takes the largest factor the model has or one near it.
const PIN_CLOUD: (VdbRateLevel, f32) = (VdbRateLevel::Quad, 256.0);
const PIN_SLAB: (VdbRateLevel, f32) = (VdbRateLevel::Region, 256.0);
const PIN_CORE: (VdbRateLevel, f32) = (VdbRateLevel::Leaf, 256.0);
const PIN_FILE: (VdbRateLevel, f32) = (VdbRateLevel::Region, 256.0);

/// The rate's segments are valid, in order, inside `[0, t_max]`, positive, cover every
/// point of non-zero density (outside them it is 0: nothing is skipped, so ratio tracking
/// stays unbiased), and keep the floor: the density never exceeds `rate / min_share`, so
/// every weight `1 - mu / rate` is at least `1 - 1 / min_share`.
#[test]
fn rate_segments_cover_the_density_and_keep_the_floor() {
    use nulltrack::SegmentUse;
    let nodes = cloud();
    let base = nodes.grid();
    let test_rays = rays(&nodes, &base, 400, "rate rays");
    let mut below = 0u64;
    for rate in rates() {
        let g = base.clone().with_ratio_rate(rate).unwrap();
        let mut r = rng(&format!("{rate:?}"));
        for (ray, t_max) in &test_rays {
            let segs: Vec<_> = g.majorants_for(ray, *t_max, SegmentUse::AnyRate).collect();
            let mut last = 0.0f32;
            for s in &segs {
                assert!(
                    s.is_valid() && s.t_min >= last && s.t_max <= *t_max && s.majorant > 0.0,
                    "{rate:?}: {s:?} after {last}"
                );
                last = s.t_max;
                let len = s.t_max.min(1e3) - s.t_min;
                for _ in 0..16 {
                    let t = s.t_min + r.random::<f32>() * len;
                    let d = g.density(ray.at(t));
                    below += (d > s.majorant) as u64;
                    if rate.min_share > 0.0 {
                        // The floor is a share of the node's rounded-up bound: the f32
                        // product may round by an ulp.
                        assert!(
                            d * rate.min_share <= s.majorant * (1.0 + 1e-6),
                            "{rate:?}: density {d} at {t} above {s:?} / {}",
                            rate.min_share
                        );
                    }
                }
            }
            let end = t_max.min(10.0 * (segs.last().map_or(1.0, |s| s.t_max.min(1e3)) + 1.0));
            for _ in 0..32 {
                let t = r.random::<f32>() * end;
                if segs.iter().any(|s| t >= s.t_min && t <= s.t_max) {
                    continue;
                }
                let d = g.density(ray.at(t));
                assert_eq!(
                    d, 0.0,
                    "{rate:?}: density {d} at {t} of {ray:?} between segments"
                );
            }
        }
    }
    // The rates at k = 1 lie below the density in places: the case the tests are about.
    assert!(below > 0);
}

/// A case of the rate's unbiasedness test: its label, the grid, its rays, and whether the
/// clamped variant runs too.
type RateCase = (String, VdbGrid, Vec<(Ray, f32)>, bool);

/// Pure ratio tracking is unbiased at the rate, scalar and batched, and counts no
/// violation where the density is above it: on the cloud at every candidate rate, on the
/// slab whose dense leaf is above a low global rate, and on a file at the model's choice. The clamped variant, which needs a bound, walks the global bound (its mean is
/// right there too). The sample variance sets each z-score; Sidak over the family at
/// `common::ALPHA`.
#[test]
fn ratio_tracking_is_unbiased_at_a_rate_below_the_density() {
    use nulltrack::{RatioTracking, SegmentUse};
    let nodes = cloud();
    let o = nodes.oracle();
    let base = nodes.grid();
    let cloud_rays = test_rays(&nodes);
    // The dense leaf (6) is three times the global RMS (about 2.02): at k = 2 the weights
    // there are `1 - 6 / 4.04`, and `Var / T^2 = e^x - 1` with `x` about 2.85 stays
    // measurable.
    let core = slab(2.0, Some(6.0));
    let low = VdbRate {
        level: VdbRateLevel::Global,
        k: 2.0,
        min_share: VdbRate::DEFAULT_MIN_SHARE,
    };
    let core_low = core.clone().with_ratio_rate(low).unwrap();
    let core_ray = (
        Ray::new(Vec3::new(-0.5, 0.43, 0.43), Vec3::X).unwrap(),
        f32::INFINITY,
    );
    let file = VdbGrid::open_grid(fixture("two_floats.vdb"), "b").unwrap();
    let file_nodes = {
        let bytes = std::fs::read(fixture("two_floats.vdb")).unwrap();
        let raw = nulltrack::medium::__vdb_read_for_tests(&bytes, Some("b")).unwrap();
        Nodes {
            background: raw.background,
            scale: raw.scale,
            translation: raw.translation,
            leaves: raw.leaves,
            tiles: raw.tiles.iter().map(|&(o, l, v, _)| (o, l, v)).collect(),
        }
    };
    let file_rays: Vec<(Ray, f32)> = rays(&file_nodes, &file, 400, "file rate rays")
        .into_iter()
        .filter(|(ray, t_max)| {
            let t = (-file.optical_depth(ray, *t_max).unwrap()).exp();
            t > 0.01 && t < 0.99
        })
        .take(2)
        .collect();
    assert_eq!(file_rays.len(), 2);
    let mut cases: Vec<RateCase> = rates()
        .into_iter()
        .map(|rate| {
            (
                format!("cloud {rate:?}"),
                base.clone().with_ratio_rate(rate).unwrap(),
                cloud_rays.clone(),
                false,
            )
        })
        .collect();
    cases.push((
        "cloud, the model's rate".into(),
        base.clone(),
        cloud_rays.clone(),
        false,
    ));
    cases.push((
        "slab core, low global rate".into(),
        core_low,
        vec![core_ray],
        true,
    ));
    cases.push((
        "two_floats.vdb b, the model's rate".into(),
        file,
        file_rays,
        false,
    ));
    let planned: usize = cases
        .iter()
        .map(|c| c.2.len() * 2 * if c.3 { 2 } else { 1 })
        .sum();
    let fam = Family::new("vdb rate", common::ALPHA, planned);
    let n = 40_000;
    let mut above = 0u64;
    for (name, g, case_rays, clamped) in &cases {
        for (ray, t_max) in case_rays {
            let exact = if name.starts_with("cloud ") || name.starts_with("cloud,") {
                (-o.depth_to(ray, *t_max)).exp()
            } else {
                (-g.optical_depth(ray, *t_max).unwrap()).exp()
            };
            // Where the rate is below the density, the weights go negative.
            for s in g.majorants_for(ray, *t_max, SegmentUse::AnyRate) {
                let len = s.t_max.min(1e3) - s.t_min;
                above += (0..64)
                    .filter(|&i| {
                        g.density(ray.at(s.t_min + len * (i as f32 + 0.5) / 64.0)) > s.majorant
                    })
                    .count() as u64;
            }
            let estimators: Vec<(&str, RatioTracking)> = if *clamped {
                vec![
                    ("ratio", RatioTracking::new()),
                    ("clamped", RatioTracking::clamped()),
                ]
            } else {
                vec![("ratio", RatioTracking::new())]
            };
            for (est_name, est) in estimators {
                for (path, scalar) in [("scalar", true), ("batched", false)] {
                    let label = format!("{name}: {est_name} on {ray:?} [{path}]");
                    let seed = common::seed_of(&label);
                    let s = if scalar {
                        batch::estimate_stats_scalar(&est, g, ray, *t_max, n, seed)
                    } else {
                        batch::estimate_stats(&est, g, ray, *t_max, n, seed)
                    }
                    .unwrap();
                    assert_eq!(s.with_violations, 0, "{label}: violations counted");
                    assert_eq!(s.not_clean, 0, "{label}: {:?}", s.first_bad_status);
                    let m = common::Moments {
                        n: s.n,
                        mean: s.mean,
                        variance: s.variance,
                    };
                    let _ = fam.mean(&label, &m, exact);
                }
            }
        }
    }
    assert!(above > 0, "no rate below the density on these rays");
    fam.finish();
}

// ---------------------------------------------------------------------------------------
// Bad grids.

#[test]
fn invalid_grids_are_typed_errors() {
    let leaf = |v: f32| Box::new([v; 512]);
    let one_voxel = |v: f32| {
        let mut l = Box::new([1.0; 512]);
        l[300] = v;
        l
    };
    let cases: Vec<(&str, Result<VdbGrid, VdbError>)> = vec![
        (
            "nan voxel",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![([0; 3], leaf(f32::NAN))],
                vec![],
            ),
        ),
        (
            "negative voxel",
            VdbGrid::from_leaves(0.0, [1.0; 3], [0.0; 3], vec![([0; 3], leaf(-1.0))], vec![]),
        ),
        (
            "misaligned leaf",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![([1, 0, 0], leaf(1.0))],
                vec![],
            ),
        ),
        (
            "two leaves",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![([0; 3], leaf(1.0)), ([0; 3], leaf(2.0))],
                vec![],
            ),
        ),
        (
            "leaf in tile",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![([8, 0, 0], leaf(1.0))],
                vec![([0; 3], 7, 1.0)],
            ),
        ),
        (
            "tile in tile",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![],
                vec![([0; 3], 7, 1.0), ([8, 8, 8], 3, 1.0)],
            ),
        ),
        (
            "odd tile",
            VdbGrid::from_leaves(0.0, [1.0; 3], [0.0; 3], vec![], vec![([0; 3], 5, 1.0)]),
        ),
        (
            "far leaf",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![([i32::MAX - 7, 0, 0], leaf(1.0))],
                vec![],
            ),
        ),
        (
            "zero scale",
            VdbGrid::from_leaves(
                0.0,
                [0.0, 1.0, 1.0],
                [0.0; 3],
                vec![([0; 3], leaf(1.0))],
                vec![],
            ),
        ),
        (
            "nan background",
            VdbGrid::from_leaves(f32::NAN, [1.0; 3], [0.0; 3], vec![], vec![]),
        ),
        (
            "negative background",
            VdbGrid::from_leaves(-0.5, [1.0; 3], [0.0; 3], vec![], vec![]),
        ),
        (
            "infinite voxel",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![([0; 3], one_voxel(f32::INFINITY))],
                vec![],
            ),
        ),
        (
            "nan tile",
            VdbGrid::from_leaves(0.0, [1.0; 3], [0.0; 3], vec![], vec![([0; 3], 3, f32::NAN)]),
        ),
        (
            "negative root tile",
            VdbGrid::from_leaves(0.0, [1.0; 3], [0.0; 3], vec![], vec![([0; 3], 12, -1.0)]),
        ),
        (
            "leaf on a leaf tile",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![([8, 0, 0], leaf(1.0))],
                vec![([8, 0, 0], 3, 1.0)],
            ),
        ),
        (
            "tile in a root tile",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![],
                vec![([4096, 0, 0], 12, 1.0), ([4096 + 128, 0, 0], 7, 2.0)],
            ),
        ),
        (
            "two root tiles",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![],
                vec![([0; 3], 12, 1.0), ([0; 3], 12, 2.0)],
            ),
        ),
        (
            "misaligned tile",
            VdbGrid::from_leaves(0.0, [1.0; 3], [0.0; 3], vec![], vec![([64, 0, 0], 7, 1.0)]),
        ),
        (
            "most negative leaf",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![([i32::MIN, 0, 0], leaf(1.0))],
                vec![],
            ),
        ),
        (
            "root tile past 2^30",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0; 3],
                vec![],
                vec![([1 << 30, 0, 0], 12, 1.0)],
            ),
        ),
        (
            "infinite scale",
            VdbGrid::from_leaves(
                0.0,
                [f64::INFINITY, 1.0, 1.0],
                [0.0; 3],
                vec![([0; 3], leaf(1.0))],
                vec![],
            ),
        ),
        (
            "nan scale",
            VdbGrid::from_leaves(
                0.0,
                [1.0, f64::NAN, 1.0],
                [0.0; 3],
                vec![([0; 3], leaf(1.0))],
                vec![],
            ),
        ),
        (
            "scale whose inverse overflows f32",
            VdbGrid::from_leaves(
                0.0,
                [1.0, 1.0, 1e-300],
                [0.0; 3],
                vec![([0; 3], leaf(1.0))],
                vec![],
            ),
        ),
        (
            "nan translation",
            VdbGrid::from_leaves(
                0.0,
                [1.0; 3],
                [0.0, f64::NAN, 0.0],
                vec![([0; 3], leaf(1.0))],
                vec![],
            ),
        ),
        (
            "world beyond f32",
            VdbGrid::from_leaves(
                0.0,
                [1e36; 3],
                [0.0; 3],
                vec![([1 << 20, 0, 0], leaf(1.0))],
                vec![],
            ),
        ),
    ];
    for (name, r) in cases {
        match r {
            Err(VdbError::InvalidGrid { .. }) => {}
            other => panic!("{name}: {other:?}"),
        }
    }
    // An empty grid is vacuum.
    let empty = VdbGrid::from_leaves(0.0, [1.0; 3], [0.0; 3], vec![], vec![]).unwrap();
    let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
    assert_eq!(empty.majorants(&ray, f32::INFINITY).count(), 0);
    assert_eq!(empty.density(Vec3::ZERO), 0.0);
    assert!(VdbGrid::with_majorants(empty, VdbMajorantKind::Grid(0)).is_err());
}

// ---------------------------------------------------------------------------------------
// Files, end to end (the readers of `tests/vdb_files.rs` into the medium).

/// A fixture's path.
fn fixture(name: &str) -> String {
    format!("{}/tests/data/vdb/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// A file's grid as the reader gives it, as the nodes of the oracle.
fn nodes_of_file(name: &str) -> Nodes {
    let bytes = std::fs::read(fixture(name)).unwrap();
    let raw = nulltrack::medium::__vdb_read_for_tests(&bytes, None).unwrap();
    Nodes {
        background: raw.background,
        scale: raw.scale,
        translation: raw.translation,
        leaves: raw.leaves,
        tiles: raw.tiles.iter().map(|&(o, l, v, _)| (o, l, v)).collect(),
    }
}

#[test]
fn files_open_end_to_end() {
    for (vdb, nvdb) in [("cloud_blosc.vdb", "cloud_blosc.nvdb")] {
        let nodes = nodes_of_file(vdb);
        let g = VdbGrid::open(fixture(vdb)).unwrap();
        let n = VdbGrid::open(fixture(nvdb)).unwrap();
        assert_eq!(
            (g.voxel_size(), g.translation()),
            (nodes.scale, nodes.translation)
        );
        assert_eq!(
            (n.voxel_size(), n.translation(), n.index_bounds()),
            (g.voxel_size(), g.translation(), g.index_bounds())
        );
        let o = nodes.oracle();
        // Every stored voxel, and the density at random points, as the oracle's and the
        // NanoVDB file's.
        for (origin, values) in &nodes.leaves {
            for (i, &v) in values.iter().enumerate() {
                let ijk = [
                    origin[0] + (i >> 6) as i32,
                    origin[1] + (i >> 3 & 7) as i32,
                    origin[2] + (i & 7) as i32,
                ];
                assert_eq!((g.voxel(ijk), n.voxel(ijk)), (v, v), "{vdb} voxel {ijk:?}");
            }
        }
        let (lo, hi) = world_box(&nodes, &g, 4.0);
        let mut r = rng(vdb);
        for _ in 0..50_000 {
            let p = point_in(&mut r, lo, hi);
            let (exact, big) = o.density(p);
            let d = g.density(p);
            assert_eq!(
                d.to_bits(),
                n.density(p).to_bits(),
                "{vdb} and {nvdb} at {p}"
            );
            // As in the lookup test, with the frame's extent bounding the coordinate's ulps.
            let u = o.index(p);
            let (first, _) = g.index_bounds().unwrap();
            let coord: f64 = (0..3)
                .map(|a| {
                    let frame = first[a].abs() as f64 + 130.0;
                    let w = frame + (nodes.translation[a] / nodes.scale[a]).abs();
                    (w + 3.0 * (u[a].abs() + frame) + 2.0) * f32::EPSILON as f64
                })
                .sum();
            let tol = big * (coord + 8.0 * f32::EPSILON as f64) + 1e-30;
            assert!(
                (d as f64 - exact).abs() <= tol,
                "{vdb} at {p}: {d} vs {exact}"
            );
        }
        check_bounds(vdb, &nodes, &g, &rays(&nodes, &g, 500, "file rays"));
        if nodes.background == 0.0 {
            for (ray, t_max) in rays(&nodes, &g, 50, "file depth rays") {
                let (exact, medium) = (
                    o.depth_to(&ray, t_max),
                    g.optical_depth(&ray, t_max).unwrap(),
                );
                assert!(
                    (exact - medium).abs() <= 1e-9 * exact.max(1.0),
                    "{vdb} {ray:?}: {exact} vs {medium}"
                );
            }
        }
        assert!(matches!(
            VdbGrid::open_grid(fixture(vdb), "no such grid"),
            Err(VdbError::NoSuchGrid { .. })
        ));
    }
    assert!(matches!(
        VdbGrid::open(fixture("no such file.vdb")),
        Err(VdbError::Io(_))
    ));
    let names = VdbGrid::grid_names(fixture("two_floats.vdb")).unwrap();
    assert!(names.len() >= 2, "{names:?}");
    for (name, _) in &names {
        let g = VdbGrid::open_grid(fixture("two_floats.vdb"), name).unwrap();
        assert_eq!(g.name(), name);
    }
}

// ---------------------------------------------------------------------------------------
// The last-leaf cache that was measured (and not adopted) for the lookups.

/// The cached lookups (a per-thread cache of the last leaf, keyed by the tree) return
/// bitwise what `density` returns: along rays (where consecutive lookups share a leaf), at
/// random points, alternating between two grids and a clone, on two threads at once.
#[test]
fn cached_lookups_are_bitwise_the_density() {
    let (a, b) = (cloud(), cloud_nodes([1.0; 3], [0.0; 3]));
    let (ga, gb) = (a.grid(), b.grid());
    let gc = ga.clone().with_majorants(VdbMajorantKind::Global).unwrap();
    let points = |nodes: &Nodes, g: &VdbGrid, label: &str| -> Vec<Vec3> {
        let (lo, hi) = world_box(nodes, g, 4.0);
        let mut r = rng(label);
        let mut out = Vec::new();
        for _ in 0..200 {
            let p = point_in(&mut r, lo, hi);
            let d = unit_dir(&mut r).normalize() * (hi - lo).length() / 400.0;
            out.extend((0..200).map(|k| p + d * k as f32));
        }
        out.extend((0..20_000).map(|_| point_in(&mut r, lo, hi)));
        out
    };
    let (pa, pb) = (points(&a, &ga, "cache a"), points(&b, &gb, "cache b"));
    let check = |thread: usize| {
        let mut hits = 0;
        for (k, (p, q)) in pa.iter().zip(&pb).enumerate() {
            for (g, x) in [(&ga, p), (&gb, q), (&gc, p)] {
                let (cached, plain) = (g.__density_cached(*x), g.density(*x));
                assert_eq!(
                    cached.to_bits(),
                    plain.to_bits(),
                    "thread {thread}, point {k} {x}: cached {cached} density {plain}"
                );
                hits += (plain > 0.0) as usize;
            }
        }
        assert!(hits > 10_000, "too few points in the clouds: {hits}");
    };
    std::thread::scope(|s| {
        let t = s.spawn(|| check(1));
        check(0);
        t.join().unwrap();
    });
}

// ---------------------------------------------------------------------------------------
// Random rays (proptest): the majorants bound the density along any ray.

/// For random rays (origin anywhere around the grid, any direction, any `t_max`) and every
/// kind of majorants, at random distances and at both ends of every segment, the density
/// lies within the segment's bounds (`<= majorant`, `|density - control| <= residual`), and
/// outside the segments it is the background (0). Shrinking reports the smallest ray that
/// fails. Fixed seed (`common::seed_bytes`); 400 rays per grid and kind.
#[test]
fn majorants_bound_the_density_along_random_rays() {
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
    let grids = [("cloud", cloud()), ("root tile", root_tile_nodes())];
    for (name, nodes) in &grids {
        let base = nodes.grid();
        let (lo, hi) = world_box(nodes, &base, 6.0);
        let span = (hi - lo).length();
        for kind in [
            VdbMajorantKind::Tree,
            VdbMajorantKind::Grid(64),
            VdbMajorantKind::Global,
        ] {
            let g = base.clone().with_majorants(kind).unwrap();
            let label = format!("random rays {name} {kind:?}");
            let config = Config {
                cases: 400,
                failure_persistence: None,
                rng_algorithm: RngAlgorithm::ChaCha,
                ..Config::default()
            };
            let mut runner = TestRunner::new_with_rng(
                config,
                TestRng::from_seed(RngAlgorithm::ChaCha, &common::seed_bytes(&label)),
            );
            let strategy = (
                proptest::array::uniform3(-0.5f32..1.5),
                proptest::array::uniform3(-1.0f32..1.0),
                prop_oneof![Just(f32::INFINITY), 0.0f32..2.0],
                proptest::collection::vec(0.0f32..1.0, 16),
            );
            let result = runner.run(&strategy, |(o, d, t_frac, fracs)| {
                let origin = lo + (hi - lo) * Vec3::from(o);
                let Ok(ray) = Ray::new(origin, Vec3::from(d)) else {
                    return Ok(()); // a zero direction
                };
                let t_max = t_frac * span;
                let segs: Vec<_> = g.majorants(&ray, t_max).collect();
                let mut last = 0.0f32;
                for s in &segs {
                    prop_assert!(s.is_valid() && s.t_min >= last && s.t_max <= t_max);
                    last = s.t_max;
                    let end = s.t_max.min(2.0 * span);
                    let ts = fracs.iter().map(|f| s.t_min + f * (end - s.t_min)).chain([
                        s.t_min,
                        end,
                        s.t_min.next_up(),
                        end.next_down(),
                    ]);
                    for t in ts.filter(|t| *t >= s.t_min && *t <= end) {
                        let x = g.density(ray.at(t));
                        if x > s.majorant || (x - s.control).abs() > s.residual {
                            return Err(TestCaseError::fail(format!(
                                "density {x} at t = {t} outside {s:?}"
                            )));
                        }
                    }
                }
                for f in &fracs {
                    let t = f * t_max.min(2.0 * span);
                    if segs.iter().any(|s| t >= s.t_min && t <= s.t_max) {
                        continue;
                    }
                    let x = g.density(ray.at(t));
                    prop_assert!(
                        x == nodes.background,
                        "density {} at t = {} between the segments",
                        x,
                        t
                    );
                }
                Ok(())
            });
            if let Err(e) = result {
                panic!("{label}: {e}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Vec3 grids as three channels (`ChromaticVdbGrid`).

/// Component `c` of a Vec3 file's grid `grid`, as the reader gives it, as the nodes of an
/// oracle (and of a float grid).
fn component_nodes(file: &str, grid: &str) -> [Nodes; 3] {
    let bytes = std::fs::read(fixture(file)).unwrap();
    let raw = nulltrack::medium::__vdb_read_vec3_for_tests(&bytes, Some(grid)).unwrap();
    std::array::from_fn(|c| Nodes {
        background: raw.background[c],
        scale: raw.scale,
        translation: raw.translation,
        leaves: raw
            .leaves
            .iter()
            .map(|(o, v)| (*o, Box::new(std::array::from_fn(|i| v[i][c]))))
            .collect(),
        tiles: raw.tiles.iter().map(|&(o, l, v, _)| (o, l, v[c])).collect(),
    })
}

/// Whether `d`, a grid's density at `p`, is the oracle's within the rounding of the grid's
/// f32 frame coordinates (as `lookups_equal_the_trilinear_of_the_stored_voxels` derives).
fn near_oracle(nodes: &Nodes, g: &VdbGrid, o: &Oracle, p: Vec3, d: f32) -> bool {
    let (exact, big) = o.density(p);
    let u = o.index(p);
    let (first, _) = g.index_bounds().unwrap();
    let coord: f64 = (0..3)
        .map(|a| {
            let frame = first[a].abs() as f64 + 130.0;
            let w = frame + (nodes.translation[a] / nodes.scale[a]).abs();
            (w + 3.0 * (u[a].abs() + frame) + 2.0) * f32::EPSILON as f64
        })
        .sum();
    (d as f64 - exact).abs() <= big * (coord + 8.0 * f32::EPSILON as f64) + 1e-30
}

#[test]
fn vec3_files_are_three_channels_end_to_end() {
    use nulltrack::ChromaticVdbGrid;
    use nulltrack::medium::ChromaticMedium;
    for (vdb, nvdb) in [
        ("rgb_blosc.vdb", Some("rgb_blosc.nvdb")),
        ("rgb_half.vdb", None),
    ] {
        let g = ChromaticVdbGrid::open(fixture(vdb)).unwrap();
        assert_eq!(g.name(), "density");
        let n = nvdb.map(|f| ChromaticVdbGrid::open(fixture(f)).unwrap());
        let nodes = component_nodes(vdb, "density");
        let floats: Vec<VdbGrid> = nodes.iter().map(Nodes::grid).collect();
        let oracles: Vec<Oracle> = nodes.iter().map(Nodes::oracle).collect();
        assert_eq!(
            (g.voxel_size(), g.translation(), g.index_bounds()),
            (
                nodes[0].scale,
                nodes[0].translation,
                floats[0].index_bounds()
            )
        );
        // Every stored voxel is its components.
        for (origin, _) in &nodes[0].leaves {
            for i in 0..512usize {
                let ijk = [
                    origin[0] + (i >> 6) as i32,
                    origin[1] + (i >> 3 & 7) as i32,
                    origin[2] + (i & 7) as i32,
                ];
                let want: [f32; 3] = std::array::from_fn(|c| floats[c].voxel(ijk));
                assert_eq!(g.voxel(ijk), want, "{vdb} voxel {ijk:?}");
                if let Some(n) = &n {
                    assert_eq!(n.voxel(ijk), want, "{nvdb:?} voxel {ijk:?}");
                }
            }
        }
        // Each channel's density is bitwise the float grid's of its component (one shared
        // location, three descents), the NanoVDB file's, and the oracle's to rounding.
        let (lo, hi) = world_box(&nodes[0], &floats[0], 4.0);
        let mut r = rng(vdb);
        let mut differ = 0;
        for _ in 0..50_000 {
            let p = point_in(&mut r, lo, hi);
            let d = g.densities(p);
            for c in 0..3 {
                assert_eq!(
                    d[c].to_bits(),
                    floats[c].density(p).to_bits(),
                    "{vdb} {c} {p}"
                );
                assert_eq!(d[c].to_bits(), g.channel(c).density(p).to_bits());
                assert!(
                    near_oracle(&nodes[c], &floats[c], &oracles[c], p, d[c]),
                    "{vdb} channel {c} at {p}: {}",
                    d[c]
                );
            }
            if let Some(n) = &n {
                assert_eq!(d.map(f32::to_bits), n.densities(p).map(f32::to_bits), "{p}");
            }
            differ += (d[0] != d[1] && d[1] != d[2]) as usize;
        }
        assert!(
            differ > 1000,
            "{vdb}: the channels differ at {differ} points"
        );
        // OpenVDB's own trilinear values (expected_vec3.txt, index space): the oracle gives
        // them to f64 rounding, and the medium the oracle's at the point in world space.
        let expected = std::fs::read_to_string(fixture("expected_vec3.txt")).unwrap();
        let mut seen = 0;
        for line in expected.lines() {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() != 7 || f[0] != "trilinear" || f[1] != vdb || f[2] != "density" {
                continue;
            }
            let u: [f64; 3] = [0, 1, 2].map(|a| f[3 + a].parse().unwrap());
            let want: Vec<f64> = f[6].split(',').map(|x| x.parse().unwrap()).collect();
            let p = Vec3::from(
                [0, 1, 2].map(|a| (u[a] * nodes[0].scale[a] + nodes[0].translation[a]) as f32),
            );
            let d = g.densities(p);
            for c in 0..3 {
                let at_u = oracles[c].density_at_index(u).0;
                assert!(
                    (at_u - want[c]).abs() <= 1e-12 * want[c].abs().max(1.0),
                    "{line}"
                );
                assert!(
                    near_oracle(&nodes[c], &floats[c], &oracles[c], p, d[c]),
                    "{line}: {d:?}"
                );
            }
            seen += 1;
        }
        assert_eq!(seen, 60, "{vdb}");
        // The exact optical depths, per channel, against the oracles'.
        for (ray, t_max) in rays(&nodes[0], &floats[0], 60, "vec3 depth rays") {
            let medium = g.optical_depths(&ray, t_max).unwrap();
            for c in 0..3 {
                let exact = oracles[c].depth_to(&ray, t_max);
                assert!(
                    (exact - medium[c]).abs() <= 1e-9 * exact.max(1.0),
                    "{vdb} {ray:?} channel {c}: {exact} vs {}",
                    medium[c]
                );
            }
        }
    }
    // Choosing the grid, and the errors of choosing.
    let albedo = ChromaticVdbGrid::open_grid(fixture("rgb_blosc.vdb"), "albedo").unwrap();
    assert_eq!(albedo.name(), "albedo");
    assert_eq!(
        albedo.densities(Vec3::new(0.75, 1.25, 1.75)),
        [0.9, 0.5, 0.25]
    );
    let mixed = ChromaticVdbGrid::open(fixture("mixed.vdb")).unwrap();
    assert_eq!(
        (mixed.name(), mixed.voxel([1, 1, 1])),
        ("velocity", [1.0, 2.0, 3.0])
    );
    match VdbGrid::open(fixture("rgb_blosc.vdb")) {
        Err(e @ VdbError::NoFloatGrid { .. }) => {
            assert!(e.to_string().contains("ChromaticVdbGrid"), "{e}")
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        VdbGrid::open_grid(fixture("rgb_blosc.vdb"), "density"),
        Err(VdbError::Unsupported { .. })
    ));
    assert!(matches!(
        ChromaticVdbGrid::open(fixture("two_floats.vdb")),
        Err(VdbError::NoVec3Grid { .. })
    ));
    assert!(matches!(
        ChromaticVdbGrid::open_grid(fixture("rgb_blosc.vdb"), "nothing"),
        Err(VdbError::NoSuchGrid { .. })
    ));
    assert!(matches!(
        ChromaticVdbGrid::open(fixture("no such file.vdb")),
        Err(VdbError::Io(_))
    ));
}

/// A Vec3 grid of three channels of different shapes over the cloud's nodes: red the
/// cloud, green half of it in even blocks and twice in odd ones, blue the square of it
/// but nothing in the leaves below `y = 0`; tiles of different values per channel.
fn rgb_cloud() -> nulltrack::ChromaticVdbGrid {
    let n = cloud();
    let leaves = n
        .leaves
        .iter()
        .map(|(o, v)| {
            let odd = (o[0] >> 3) & 1 == 1;
            let vec = Box::new(std::array::from_fn(|i| {
                let x = v[i];
                [
                    x,
                    if odd { 2.0 * x } else { 0.5 * x },
                    if o[1] < 0 { 0.0 } else { x * x / 6.0 },
                ]
            }));
            (*o, vec)
        })
        .collect();
    let tiles = n
        .tiles
        .iter()
        .map(|&(o, l, v)| (o, l, [v, 0.5 * v, 3.0 - v]))
        .collect();
    nulltrack::ChromaticVdbGrid::from_leaves([0.0; 3], n.scale, n.translation, leaves, tiles)
        .unwrap()
}

/// `g.densities_lanes` at `pts`, 16 at a time on `simd`, with the lanes of `mask` active.
fn densities_lanes_at<S: fearless_simd::Simd>(
    simd: S,
    g: &nulltrack::ChromaticVdbGrid,
    pts: &[Vec3],
    mask: u16,
) -> Vec<[f32; 3]> {
    use fearless_simd::{SimdMask, mask32x16};
    use nulltrack::medium::ChromaticMedium;
    use nulltrack::simd::Vec3x16;
    let mut out = Vec::with_capacity(pts.len());
    for chunk in pts.chunks(16) {
        let p = Vec3x16::from_fn(simd, |l| chunk.get(l).copied().unwrap_or(Vec3::ZERO));
        let active = mask32x16::from_bitmask(simd, mask as u64 & ((1u64 << chunk.len()) - 1));
        let d = g.densities_lanes(&p, active);
        let d: [[f32; 16]; 3] = [d[0].into(), d[1].into(), d[2].into()];
        out.extend((0..chunk.len()).map(|l| [d[0][l], d[1][l], d[2][l]]));
    }
    out
}

/// The Vec3 grids' lane lookups (one descent for the three channels where their slots
/// agree, each channel's own lane lookup where they do not) are bitwise the scalar
/// `densities`, at every SIMD level, inside leaves, across node planes, in tiles and
/// background, at NaN and far away.
#[test]
fn vec3_lane_densities_are_bitwise_the_scalar_densities() {
    use nulltrack::ChromaticVdbGrid;
    use nulltrack::medium::ChromaticMedium;
    let cases = [
        (
            "rgb_blosc.vdb",
            ChromaticVdbGrid::open(fixture("rgb_blosc.vdb")).unwrap(),
        ),
        (
            "rgb_half.vdb",
            ChromaticVdbGrid::open(fixture("rgb_half.vdb")).unwrap(),
        ),
        ("rgb cloud", rgb_cloud()),
    ];
    for (name, g) in cases {
        let (lo, hi) = world_box(&cloud(), g.channel(0), 12.0);
        let (lo, hi) = if name == "rgb cloud" {
            (lo, hi)
        } else {
            let ([a, b, c], [d, e, f]) = g.index_bounds().unwrap();
            let (s, t) = (g.voxel_size(), g.translation());
            let w = |i: i32, k: usize| (t[k] + s[k] * i as f64) as f32;
            let pad = Vec3::from(s.map(|x| 4.0 * x as f32));
            (
                Vec3::new(w(a, 0), w(b, 1), w(c, 2)) - pad,
                Vec3::new(w(d, 0), w(e, 1), w(f, 2)) + pad,
            )
        };
        let mut r = rng(name);
        let mut pts: Vec<Vec3> = (0..60_000).map(|_| point_in(&mut r, lo, hi)).collect();
        // Points on the planes between voxels, leaves and regions.
        let h = Vec3::from(g.voxel_size().map(|s| s as f32));
        let t = Vec3::from(g.translation().map(|s| s as f32));
        for i in -80..200 {
            for j in [-9, -1, 0, 7, 8, 15, 16, 127, 128] {
                let u = Vec3::new(i as f32 * 0.5, j as f32, (i % 8) as f32 + 0.25);
                pts.push(t + u * h);
                pts.push(t + Vec3::new(u.y, u.x, u.z) * h);
            }
        }
        pts.extend([Vec3::NAN, Vec3::INFINITY, Vec3::new(1e30, 0.0, 0.0)]);
        let mut nonzero = 0;
        for level in levels() {
            for mask in [u16::MAX, 0b1010_0110_0101_1001] {
                let lanes = dispatch!(level, simd => densities_lanes_at(simd, &g, &pts, mask));
                for (l, (p, d)) in pts.iter().zip(&lanes).enumerate() {
                    if mask >> (l % 16) & 1 == 0 {
                        continue;
                    }
                    let s = g.densities(*p);
                    nonzero += s.iter().any(|&x| x > 0.0) as usize;
                    assert_eq!(
                        d.map(f32::to_bits),
                        s.map(f32::to_bits),
                        "{name} at {level:?}, {p}: lanes {d:?} scalar {s:?}"
                    );
                }
            }
        }
        assert!(
            nonzero > pts.len() / 10,
            "{name}: {nonzero} points with density"
        );
    }
}

/// For random rays and every kind of majorants, over a file's Vec3 grid and `rgb_cloud`: at
/// random distances and at both ends of every segment, every channel's density lies within
/// its own bounds (`<= bounds[c]`, `|density - controls[c]| <= residuals[c]`), the shared
/// rate is the largest bound, and outside the segments every channel is 0. Fixed seed; 300
/// rays per grid and kind.
#[test]
fn vec3_majorants_bound_every_channel_along_random_rays() {
    use nulltrack::ChromaticVdbGrid;
    use nulltrack::medium::ChromaticMedium;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};
    let grids = [
        (
            "rgb file",
            ChromaticVdbGrid::open(fixture("rgb_blosc.vdb")).unwrap(),
        ),
        ("rgb cloud", rgb_cloud()),
    ];
    for (name, base) in &grids {
        let (first, last) = base.index_bounds().unwrap();
        // The content box, capped where the file's 128^3 tile stretches it.
        let w = |i: i32, a: usize| (i as f64 * base.voxel_size()[a] + base.translation()[a]) as f32;
        let lo = Vec3::from([0, 1, 2].map(|a| w(first[a] - 6, a)));
        let hi = Vec3::from([0, 1, 2].map(|a| w(last[a].min(first[a] + 200) + 6, a)));
        let span = (hi - lo).length();
        for kind in [
            VdbMajorantKind::Tree,
            VdbMajorantKind::Grid(64),
            VdbMajorantKind::Global,
        ] {
            let g = base.clone().with_majorants(kind).unwrap();
            assert_eq!(g.majorant_kind(), kind);
            let label = format!("vec3 random rays {name} {kind:?}");
            let config = Config {
                cases: 300,
                failure_persistence: None,
                rng_algorithm: RngAlgorithm::ChaCha,
                ..Config::default()
            };
            let mut runner = TestRunner::new_with_rng(
                config,
                TestRng::from_seed(RngAlgorithm::ChaCha, &common::seed_bytes(&label)),
            );
            let strategy = (
                proptest::array::uniform3(-0.5f32..1.5),
                proptest::array::uniform3(-1.0f32..1.0),
                prop_oneof![Just(f32::INFINITY), 0.0f32..2.0],
                proptest::collection::vec(0.0f32..1.0, 16),
            );
            let result = runner.run(&strategy, |(o, d, t_frac, fracs)| {
                let origin = lo + (hi - lo) * Vec3::from(o);
                let Ok(ray) = Ray::new(origin, Vec3::from(d)) else {
                    return Ok(());
                };
                let t_max = t_frac * span;
                let segs: Vec<_> = g.majorants(&ray, t_max).collect();
                let mut last = 0.0f32;
                for s in &segs {
                    prop_assert!(s.is_valid() && s.t_min >= last && s.t_max <= t_max);
                    prop_assert!(s.majorant == s.bounds.iter().copied().fold(0.0, f32::max));
                    last = s.t_max;
                    let end = s.t_max.min(2.0 * span);
                    let ts = fracs.iter().map(|f| s.t_min + f * (end - s.t_min)).chain([
                        s.t_min,
                        end,
                        s.t_min.next_up(),
                        end.next_down(),
                    ]);
                    for t in ts.filter(|t| *t >= s.t_min && *t <= end) {
                        let x = g.densities(ray.at(t));
                        for c in 0..3 {
                            if x[c] > s.bounds[c] || (x[c] - s.controls[c]).abs() > s.residuals[c] {
                                return Err(TestCaseError::fail(format!(
                                    "channel {c}: density {x:?} at t = {t} outside {s:?}"
                                )));
                            }
                        }
                    }
                }
                for f in &fracs {
                    let t = f * t_max.min(2.0 * span);
                    if segs.iter().any(|s| t >= s.t_min && t <= s.t_max) {
                        continue;
                    }
                    let x = g.densities(ray.at(t));
                    prop_assert!(
                        x == [0.0; 3],
                        "densities {:?} at t = {} between segments",
                        x,
                        t
                    );
                }
                Ok(())
            });
            if let Err(e) = result {
                panic!("{label}: {e}");
            }
        }
    }
}

#[test]
fn invalid_vec3_grids_are_typed_errors_naming_the_component() {
    use nulltrack::ChromaticVdbGrid;
    let leaf = |c: usize, x: f32| {
        let mut l = Box::new([[1.0f32; 3]; 512]);
        l[77][c] = x;
        l
    };
    for (label, c, grid) in [
        (
            "negative voxel",
            1,
            ChromaticVdbGrid::from_leaves(
                [0.0; 3],
                [1.0; 3],
                [0.0; 3],
                vec![([0; 3], leaf(1, -0.5))],
                vec![],
            ),
        ),
        (
            "NaN voxel",
            2,
            ChromaticVdbGrid::from_leaves(
                [0.0; 3],
                [1.0; 3],
                [0.0; 3],
                vec![([0; 3], leaf(2, f32::NAN))],
                vec![],
            ),
        ),
        (
            "infinite tile",
            0,
            ChromaticVdbGrid::from_leaves(
                [0.0; 3],
                [1.0; 3],
                [0.0; 3],
                vec![],
                vec![([8, 0, 0], 3, [f32::INFINITY, 0.0, 0.0])],
            ),
        ),
        (
            "negative background",
            2,
            ChromaticVdbGrid::from_leaves([0.0, 0.0, -1.0], [1.0; 3], [0.0; 3], vec![], vec![]),
        ),
    ] {
        match grid {
            Err(VdbError::InvalidGrid { reason, .. }) => {
                assert!(
                    reason.contains(&format!("component {c}")),
                    "{label}: {reason}"
                )
            }
            other => panic!("{label}: {other:?}"),
        }
    }
    // Misaligned and overlapping nodes, and a degenerate map, as the float grid's.
    let ok = || Box::new([[1.0f32; 3]; 512]);
    assert!(
        ChromaticVdbGrid::from_leaves(
            [0.0; 3],
            [1.0; 3],
            [0.0; 3],
            vec![([4, 0, 0], ok())],
            vec![]
        )
        .is_err()
    );
    assert!(
        ChromaticVdbGrid::from_leaves(
            [0.0; 3],
            [1.0; 3],
            [0.0; 3],
            vec![([0; 3], ok()), ([0; 3], ok())],
            vec![]
        )
        .is_err()
    );
    assert!(
        ChromaticVdbGrid::from_leaves(
            [0.0; 3],
            [0.0, 1.0, 1.0],
            [0.0; 3],
            vec![([0; 3], ok())],
            vec![]
        )
        .is_err()
    );
    // An empty grid is vacuum in every channel.
    use nulltrack::medium::ChromaticMedium;
    let empty =
        ChromaticVdbGrid::from_leaves([0.0; 3], [1.0; 3], [0.0; 3], vec![], vec![]).unwrap();
    let ray = Ray::new(Vec3::ZERO, Vec3::X).unwrap();
    assert_eq!(empty.majorants(&ray, f32::INFINITY).count(), 0);
    assert_eq!(empty.densities(Vec3::ZERO), [0.0; 3]);
    assert!(empty.with_majorants(VdbMajorantKind::Grid(0)).is_err());
}
