//! The sparse [`VdbGrid`] at scale, measured in one run: a procedural cloud of `512^3`
//! index extent (about 20 million active voxels) built in memory as leaves, never written
//! to disk.
//!
//! ```text
//! taskset -c 1 cargo run --release --example vdb_cloud            # the 512^3 cloud
//! taskset -c 1 cargo run --release --example vdb_cloud -- --quick # a 128^3 cloud, for CI
//! taskset -c 1 cargo run --release --example vdb_cloud -- --rays 1024 # fewer rays
//! taskset -c 1 cargo run --release --example vdb_cloud -- --core # with a dense core
//! taskset -c 1 cargo run --release --example vdb_cloud -- --costs # the costs only (2.)
//! taskset -c 1 cargo run --release --example vdb_cloud -- --scale 8 # densities x 8
//! taskset -c 1 cargo run --release --example vdb_cloud -- --wide # rays at the whole box
//! taskset -c 1 cargo run --release --example vdb_cloud -- --falloff # the production-like cloud
//! taskset -c 1 cargo run --release --example vdb_cloud -- --walk # the walks and bounds only
//! taskset -c 1 cargo run --release --example vdb_cloud -- --rate-sweep # the ratio rate's floor, level, k
//! ```
//!
//! The clouds: by default the union of five balls whose surface two octaves of noise
//! move, with a density inside of `16` times an edge ramp and billows (a factor of ten);
//! it comes near its peak in almost every `32^3` block (67 % of the occupied ones reach
//! above half the densest voxel; the mean active voxel is 0.29 of the densest).
//! `--falloff` (production-like) keeps the balls but lets the density fall off from dense
//! cores as `s^3` (`s` the depth below the surface, 1 at a ball's centre; peak 64, 56
//! reached), thins
//! it with height (full at the base, a third at the top) and adds wisps (at most 0.5) in
//! a shell outside the surfaces: 3 % of the occupied `32^3` blocks reach above half the
//! densest voxel, the mean active voxel is 0.041 of it. `--core` adds to either a small
//! core of twenty times the default peak.
//!
//! It prints:
//!
//! 1. the cloud: leaves, active voxels (non-zero voxels of the leaves), the time to build
//!    the [`VdbGrid`] from its leaves and each kind of majorants, and the medium's heap
//!    bytes per active voxel, next to the dense [`VoxelGrid`] of the same voxels; how
//!    uneven it is (the mean active voxel over the densest, the share of the occupied
//!    `32^3` blocks that reach above half the densest);
//! 2. the costs, each alone: the majorant walk of every kind (CPU ns per ray, the nodes its
//!    DDA visits, ns per node); each kind's majorant optical depth along the rays over the
//!    exact one (how loose the bound is: the tentative collisions of ratio tracking per
//!    unit of real optical depth); scalar and lane lookups along the rays, at ratio
//!    tracking's spacing and one voxel apart, with the share of lookups in the leaf of the
//!    one before and the time with a last-leaf cache; what one more segment costs the
//!    trackers (the global bound cut into 16 equal pieces);
//! 3. ratio tracking through the sparse tree against the dense grid of the same data, in
//!    nanoseconds per tentative collision, both with one global majorant (so the figure is
//!    the lookup's cost) and with a `64^3` majorant grid (each medium's own walk), on the
//!    scalar path and the SIMD-batched one;
//! 4. the efficiency `1 / (variance x time)` of delta and ratio tracking with the tree's
//!    majorants ([`VdbMajorantKind::Tree`]), pbrt-v4's `64^3` grid and Mitsuba 3's global
//!    bound, and the tree's ratio to the other two;
//! 5. ratio tracking at `k` times each bound ([`Loosened`], `k` of 1 to 32; a quarter of
//!    the rays but with `--quick`, batched): each structure at its best rate, and the
//!    default grid's pure ratio tracking at its own rate (`SegmentUse::AnyRate`, a rate per
//!    node of `max(k rms, M / 16)` chosen by [`VdbGrid`]'s cost model) on the same rays;
//!    with `--rate-sweep`, that rate's floor (the relative standard error of the sample
//!    variance, the largest `|X|`) and its level and `k` around the model's choice.
//!
//! Item 2 also prints the limit, as the rate grows by a factor, of ratio tracking's
//! `variance x collisions` for each rate's shape `r`, the mean over the rays of
//! `T^2 integral(mu^2 / r) integral(r)`, against its optimum `T^2 tau^2` (a rate in
//! proportion to the density).
//!
//! `--scale K` multiplies every density by `K` (the default cloud has `K = 1`): how the
//! comparison of the bounds moves with the cloud's optical thickness.
//!
//! Rays: from a sphere around the cloud towards random points of its core (with `--wide`,
//! of the whole ball the unit box holds, as a camera's rays spread over the cloud), through to
//! infinity, a fixed set from a fixed seed; each ray is estimated `n` times and the
//! variance is the mean over the rays of each ray's sample variance (the variance of one
//! pixel's estimate), the time the CPU time per estimate of the process's threads (from
//! `/proc/self/task/*/schedstat`, Linux: on a shared machine the time the work took, not
//! the time it waited; pin the process with `taskset -c 1`, so that the batch API runs on
//! one rayon thread). Every timing is the best of three repetitions in the run.
//!
//! # What it measured (one pinned run each, a shared machine of 2 cores, load 5 to 10)
//!
//! Efficiency ratios in the order delta batched, ratio batched, delta scalar, ratio
//! scalar; the bounds' majorant optical depth along the rays over the exact one.
//!
//! | cloud, rays | active voxels | bounds: Tree, Grid(64), Global | Tree / Grid(64) | Tree / Global |
//! | --- | --- | --- | --- | --- |
//! | default | 17.9 M | 4.68, 1.56, 4.68 | 4.90, 15.0, 2.02, 7.14 | 1.05, 0.98, 0.92, 1.02 |
//! | default `--wide` | 17.9 M | 7.71, 1.65, 7.71 | 3.67, 9.63, 1.99, 5.17 | 1.03, 1.03, 0.99, 0.96 |
//! | default `--scale 3` | 17.9 M | 3.86, 1.56, 4.68 | 2.05, 22.8, 1.21, 13.9 | 0.91, 0.98, 0.95, 1.03 |
//! | default `--core` | 17.9 M | 5.24, 1.63, 87.8 | 3.67, 13.4, 1.73, 7.23 | 5.42, 0.21, 4.60, 0.23 |
//! | `--falloff` | 19.3 M | 8.10, 1.45, 21.4 | 3.23, 17.3, 1.41, 9.55 | 1.75, 0.58, 1.37, 0.67 |
//! | `--falloff --wide` | 19.3 M | 12.8, 1.51, 55.0 | 3.16, 17.3, 1.81, 10.2 | 1.94, 0.71, 2.00, 0.79 |
//! | `--falloff --core` | 19.3 M | 7.76, 1.53, 119 | 3.04, 15.1, 1.57, 7.97 | 5.23, 0.29, 5.14, 0.33 |
//! | `--quick` (128^3, CI) | 0.28 M | 4.72, 2.07, 5.07 | 4.51, 12.1, 2.72, 6.97 | 0.88, 0.85, 0.94, 0.96 |
//!
//! Sparse / dense time per tentative collision (ratio tracking, item 3): 0.51 to 1.11 over
//! these runs. Ratio tracking at its best factor `k` on each structure's bounds (of 1, 2,
//! 4, 8: always 8, the efficiency still rising), Tree / Global: 1.06 (default), 0.99
//! (`--wide`), 1.08 (`--scale 3`), 0.57 (`--core`), 0.87 (`--falloff`), 1.21
//! (`--falloff --wide`), 0.64 (`--falloff --core`), 0.98 (`--quick`).
//!
//! ## Pure ratio tracking at the default's RMS rate
//!
//! `taskset -c 1 target/release/examples/vdb_cloud --rays 1024` with `--core`,
//! `--falloff` (with `--rate-sweep`), `--falloff --core` and nothing (1024 rays, not the
//! 4096 of the table above, for time; one pinned run each on the shared machine). The
//! default grid's ratio tracking (the model's rate: per quad at `k = 256` on the falloff
//! clouds, per leaf at `k = 256` on the others) over: Mitsuba 3's global bound at `k = 1`
//! (batched, scalar); the tree's bounds at `k = 1` (batched); the global bound and the
//! tree's bounds each at its best [`Loosened`] `k` of 1 to 32 (batched, a quarter of the
//! rays; always 32 or 16). And the limits of `variance x collisions` over the optimum.
//!
//! | cloud | / Global k 1 | / Tree k 1 | / Global best k | / Tree best k | limit: Global, Tree, RMS rate over the optimum |
//! | --- | --- | --- | --- | --- | --- |
//! | default | 5.63, 5.99 | 5.70 | 1.15 | 1.17 | 2.14, 2.14, 1.06 |
//! | `--core` | 1.36, 1.38 | 6.06 | 0.96 | 1.24 | 2.15, 2.04, 1.06 |
//! | `--falloff` | 2.58, 2.33 | 4.19 | 1.25 | 1.17 | 3.38, 2.43, 1.30 |
//! | `--falloff --core` | 1.36, 1.34 | 4.67 | 1.09 | 1.32 | 3.38, 2.58, 1.31 |
//!
//! - The 3x over Mitsuba 3's global bound is reached on the default cloud (5.6 to 6.0),
//!   not on the others (1.3 to 2.6): where the global bound is loose (the core's twenty
//!   times the cloud's peak) it is already a rate far above most of the cloud, near its
//!   own limit, and `k = 1` is its best `k` but for a factor 1.3.
//! - Over the global bound at its best `k` the RMS rate gains 0.96 to 1.25, and nothing
//!   could gain 3x: the limit of `variance x collisions` of the best rate there is, one in
//!   proportion to the density, is only 2.1 to 3.4 times below the global bound's on these
//!   rays (the density along them varies less than the bound's looseness suggests: the
//!   core is crossed by few rays, whose `T^2` is tiny, and the mean variance is the other
//!   rays'). The RMS rate comes within 1.06 to 1.31 of that optimum; what it loses on top
//!   is mostly its walk (13 to 37 segments and 27 to 91 nodes a ray, 0.7 to 2.9 us an
//!   estimate).
//! - The model's factor is always the largest it has, 256 (640 to 780 collisions an
//!   estimate): the efficiency rises with `k` until `k` times the RMS depth is well above
//!   the fixed cost of an estimate (`C_E` = 48 collisions, fitted on these runs; at the
//!   tree's 7 and `k <= 32` the model stopped at 32 and the RMS rate was 0.56 to 0.67 of
//!   the global bound at its best `k`). On `--falloff` (`--rate-sweep`) the levels at
//!   `k = 256` measured 1.51 (global RMS), 1.95 (regions), 2.03 (quads, the choice), 1.96
//!   (leaves) e8, and each level rose from `k = 16` to 64 to 256.
//! - The floor `r >= M / 16`: at the model's choice it never binds (the same variance with
//!   the floor at 1/4, 1/16, 1/64 and none). At a coarse, low rate (regions, `k = 2`, the
//!   first run of `--falloff --core --rate-sweep`, before the constants were fitted) the
//!   sample variance's relative standard error was 0.026, 0.084, 0.204 and 0.204 with the
//!   floor at 1/4, 1/16, 1/64 and none, the largest `|X|` 1.35, 6.99, 13.25 and 13.25, the
//!   efficiency 2.6, 1.7, 0.89 and 1.3 e7: without a floor one dense voxel under a region's
//!   rate decides the sample variance. 1/16 keeps the weights in `[-15, 1]`; 1/4 was
//!   steadier still there, at no cost where the model's choice lies.
//!
//! What the figures say:
//!
//! - On the default cloud the refinement rule of [`VdbMajorantKind::Tree`] now finds that
//!   nothing beats the root and walks one segment a ray, as the global bound does (1.0
//!   nodes and segments a ray, 117 and 116 ns a walk), so Tree / Global measures this
//!   machine's noise (0.92 to 1.05 for the same walk); it was 0.89 to 0.91 when the tree
//!   walked 6.2 nodes and 1.9 segments a ray for a bound 1.08 times tighter. The rule
//!   prices random (isotropic) chords, not these rays aimed at the core: on the `128^3`
//!   cloud of `--quick` it still refines (7.6 nodes a ray for a bound 1.07 times
//!   tighter) and the tree loses 4 to 15 % to the global bound on them; at `--scale 3`
//!   (11.9 nodes, 1.6 segments, a bound 1.21 times tighter) it breaks even (0.91 to
//!   1.03).
//! - The 10x (delta) and 3x (ratio) over the global bound are reached on none of these
//!   clouds. For delta tracking the ratio is at most about `(C_E + D_G) / (C_E + D_T +
//!   walk)`, `C_E` the fixed cost of an estimate (about 7 collisions), `D_G` and `D_T` the
//!   collisions under each bound: with the dense core the global bound takes 108
//!   collisions an estimate against the tree's 6.0 and the ratio is 4.6 to 5.4 (157
//!   against 8.7 and 5.1 to 5.2 with the core in the falloff cloud); on the falloff cloud
//!   27 against 9.2 and 1.4 to 1.8. A tenfold gain needs a global bound some hundred
//!   times the tree's along the rays.
//! - (Before the RMS rate above, which the default now walks for ratio tracking.) Ratio
//!   tracking under the tree's bounds loses to the global bound wherever these differ: its variance `exp(integral mu^2 / rate) - 1` falls as the rate rises, and
//!   the global rate, loose, is the better one at the trackers' `k = 1` (0.21 to 0.79).
//!   At its best `k` each structure nears the limit `T^2 integral(mu^2 / M) integral(M)`
//!   of `variance x collisions`, which a constant bound makes `L integral(mu^2)`; the
//!   tree's bounds come no closer than that to the optimum `(integral mu)^2` (a rate in
//!   proportion to the density), so the best-`k` ratio stays near 1 (0.57 to 1.21).
//! - Against the `64^3` grid (pbrt-v4's) the tree is 2.0 to 4.9 times as efficient for
//!   delta tracking batched, 5.2 to 23 for ratio tracking, but 1.2 to 2.7 for delta
//!   tracking on the scalar path, where the grid's 79 segments a ray are cheap (0.4 to
//!   0.6 collisions each) and its bound 2.3 to 8.5 times tighter than the tree's: the rule
//!   does not refine to the leaves at `C_V = 0.5` a visit, since a leaf's chord holds at
//!   most 0.6 tentative collisions on these clouds (`8 x 2 / 3` voxels of `1/512` at a
//!   density up to 56).
//! - The walks (item 2): the tree's 27 to 32 ns a node on the clouds where it refines
//!   (7 to 16 nodes a ray; 44.6 ns a node before this change's Amanatides–Woo steps,
//!   inverted index map and per-frame node slices, on 6.2 nodes a ray), a one-segment walk
//!   112 to 125 ns (116 before, under a lighter load; 12 % less in a micro-benchmark of
//!   the walk alone once its constructor was inlined).
//!
//! Which cloud stands for users' files: production clouds (Disney's cloud, Houdini and
//! EmberGen smoke) have dense cores or regions and wispy, far less dense extents around
//! them, which `--falloff` models (a model, not a measured file: its figures depend on the
//! falloff chosen); the default cloud, near its peak almost everywhere, is the case where
//! no bound can beat the global one by much, and `--core` the case of a small region far
//! denser than the rest, where the tree's gain is largest.
//!
//! Lookups: a per-thread last-leaf cache measured no faster than the plain descent: 102.7
//! against 102.0 ns at ratio tracking's spacing (10 % of the lookups in the leaf of the
//! one before), 54.1 against 51.1 ns one voxel apart (83 %); at `--scale 3` 68.4 against
//! 68.4 ns (27 %) and 41.5 against 41.2 ns. The flat top and the region table it skips are
//! in cache; the voxels it cannot skip are the cost. It is not used.
//!
//! The two media agree on the density: voxel `(i, j, k)` of the VDB grid sits at index
//! coordinate `(i, j, k)`, world `index / N`; the dense grid's sample `(i, j, k)` at its
//! cell centre, so its box starts half a voxel lower. The cloud is 0 near the box's faces,
//! where the two conventions differ.

use nulltrack::medium::{VdbMajorantKind, VdbRate, VdbRateLevel};
use nulltrack::simd::Vec3x16;
use nulltrack::simd::fearless_simd::{self, Level, Simd, SimdMask, f32x16, mask32x16};
use nulltrack::{
    Aabb, DeltaTracking, Estimate, Loosened, MajorantSegment, Medium, RatioTracking, Ray,
    SegmentUse, TransmittanceEstimator, VdbGrid, Vec3, VoxelGrid, batch,
};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;
use std::hint::black_box;
use std::time::Instant;

/// A ball of the cloud: centre and radius, in units of the extent.
const BALLS: [([f64; 3], f64); 5] = [
    ([0.50, 0.45, 0.50], 0.29),
    ([0.29, 0.39, 0.59], 0.18),
    ([0.70, 0.41, 0.39], 0.20),
    ([0.51, 0.62, 0.51], 0.17),
    ([0.40, 0.55, 0.33], 0.13),
];

/// How far the noise moves the surface, in units of a ball's radius.
const ROUGHNESS: f64 = 0.35;

/// The densest voxel, per world unit (the world is the unit cube).
const PEAK: f64 = 16.0;

/// With `--core`: a small dense core (centre, radius, peak density), twenty times the
/// cloud's peak, as clouds and smoke plumes often have; the global bound is then twenty
/// times looser over the rest of the cloud.
const CORE: ([f64; 3], f64, f64) = ([0.56, 0.47, 0.52], 0.04, 20.0 * PEAK);

/// With `--falloff`: the densest voxel of the production-like cloud, at the base of its
/// largest ball's centre.
const FALLOFF_PEAK: f64 = 64.0;

/// With `--falloff`: the wisps' densest voxel, outside the balls' surfaces.
const WISP_PEAK: f64 = 0.5;

/// With `--falloff`: how far outside a ball's surface (in the units of `s`) the wisps reach.
const WISP_REACH: f64 = 0.1;

/// Which cloud (see the module's notes).
#[derive(Clone, Copy, PartialEq)]
enum Shape {
    /// Near its peak in almost every `32^3` block: `PEAK` times an edge ramp and billows.
    Billows,
    /// A density that falls off from dense cores as `s^3` (`s` the depth below the
    /// surface), denser at the base, with wisps outside.
    Falloff,
}

fn hash(x: i64, y: i64, z: i64, seed: u32) -> f64 {
    let mut h = (x as u32).wrapping_mul(0x9E37_79B1)
        ^ (y as u32).wrapping_mul(0x85EB_CA77)
        ^ (z as u32).wrapping_mul(0xC2B2_AE3D)
        ^ seed.wrapping_mul(0x27D4_EB2F);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    (h >> 8) as f64 / (1u32 << 24) as f64
}

/// Value noise in `[0, 1]` on a lattice of spacing `cell`, smoothly interpolated.
fn value_noise(p: [f64; 3], cell: f64, seed: u32) -> f64 {
    let q = p.map(|x| x / cell);
    let b = q.map(|x| x.floor());
    let f = [0, 1, 2].map(|a| {
        let t = q[a] - b[a];
        t * t * (3.0 - 2.0 * t)
    });
    let b = b.map(|x| x as i64);
    let mut sum = 0.0;
    for c in 0..8 {
        let mut w = 1.0;
        let mut v = b;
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

/// The cloud's density at voxel `v` of an extent of `n` voxels: the union of the balls with
/// a surface moved by two octaves of noise, and a density inside that varies by a factor of
/// ten (billows), so that a global bound is loose.
fn cloud(v: [i64; 3], n: f64, shape_kind: Shape, core: bool, scale: f64) -> f32 {
    let p = v.map(|c| c as f64 / n);
    let dense = if core {
        let d = [0, 1, 2].map(|a| p[a] - CORE.0[a]);
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() / CORE.1;
        CORE.2 * (1.0 - r).max(0.0).powi(2)
    } else {
        0.0
    };
    let fine = value_noise(p, 1.0 / 40.0, 1);
    let coarse = value_noise(p, 1.0 / 12.0, 2);
    let noise = 0.65 * coarse + 0.35 * fine;
    let shape = BALLS
        .iter()
        .map(|(c, r)| {
            let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
            1.0 - d / r
        })
        .fold(f64::NEG_INFINITY, f64::max);
    let s = shape + ROUGHNESS * (noise - 0.5);
    if shape_kind == Shape::Falloff {
        // Height: full density up to y = 0.35 (the base), a third of it from y = 0.75 up.
        let height = 1.0 - (2.0 / 3.0) * ((p[1] - 0.35) / 0.4).clamp(0.0, 1.0);
        if s <= 0.0 {
            if s <= -WISP_REACH {
                return (scale * dense) as f32;
            }
            // Wisps: thin filaments where a third octave of noise is high.
            let wisp = value_noise(p, 1.0 / 64.0, 3);
            let w = ((wisp - 0.6) / 0.4).clamp(0.0, 1.0).powi(2) * (1.0 + s / WISP_REACH);
            return (scale * (WISP_PEAK * w + dense)) as f32;
        }
        let billow = 0.3 + 0.7 * noise;
        let body = s.min(1.0).powi(3);
        return (scale * (FALLOFF_PEAK * body * billow * height + dense)) as f32;
    }
    if s <= 0.0 {
        return (scale * dense) as f32;
    }
    let edge = (s * 6.0).min(1.0);
    let billow = 0.1 + 0.9 * ((noise - 0.3) / 0.5).clamp(0.0, 1.0).powi(2);
    (scale * (PEAK * edge * billow + dense)) as f32
}

/// The cloud's leaves over an extent of `n` voxels (a multiple of 8): every block within
/// reach of a ball that has a non-zero voxel.
fn leaves(n: usize, shape: Shape, core: bool, scale: f64) -> Vec<([i32; 3], Box<[f32; 512]>)> {
    let nb = (n / 8) as i64;
    let nf = n as f64;
    let margin = if shape == Shape::Falloff {
        WISP_REACH
    } else {
        0.0
    };
    let mut out = Vec::new();
    for bx in 0..nb {
        for by in 0..nb {
            for bz in 0..nb {
                let centre = [bx, by, bz].map(|b| (b as f64 * 8.0 + 4.0) / nf);
                let reach = BALLS.iter().any(|(c, r)| {
                    let d = [0, 1, 2].map(|a| centre[a] - c[a]);
                    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
                        < r * (1.0 + ROUGHNESS * 0.5 + margin) + 7.0 / nf
                });
                if !reach {
                    continue;
                }
                let o = [bx * 8, by * 8, bz * 8];
                let values: Box<[f32; 512]> = Box::new(std::array::from_fn(|i| {
                    cloud(
                        [
                            o[0] + (i >> 6) as i64,
                            o[1] + (i >> 3 & 7) as i64,
                            o[2] + (i & 7) as i64,
                        ],
                        nf,
                        shape,
                        core,
                        scale,
                    )
                }));
                if values.iter().any(|&v| v > 0.0) {
                    out.push((o.map(|c| c as i32), values));
                }
            }
        }
    }
    out
}

/// The dense samples of the same voxels, x fastest.
fn dense(n: usize, leaves: &[([i32; 3], Box<[f32; 512]>)]) -> Vec<f32> {
    let mut data = vec![0.0f32; n * n * n];
    for (o, values) in leaves {
        for (i, &v) in values.iter().enumerate() {
            let [x, y, z] = [
                o[0] as usize + (i >> 6),
                o[1] as usize + (i >> 3 & 7),
                o[2] as usize + (i & 7),
            ];
            data[(z * n + y) * n + x] = v;
        }
    }
    data
}

/// `rays` rays from a sphere of radius 1 around the cloud's centre towards random points
/// of the ball of radius `aim` about it (0.2, its core; 0.5 with `--wide`, the ball the
/// unit box holds), each repeated `reps` times (consecutively).
fn wavefront(rays: usize, reps: usize, aim: f32) -> (Vec<Ray>, Vec<f32>) {
    let mut rng = Pcg64::seed_from_u64(0x5EED_C10D);
    let centre = Vec3::new(0.5, 0.48, 0.5);
    let mut sphere = |r: f32| loop {
        let p = Vec3::new(
            rng.random_range(-1.0..1.0f32),
            rng.random_range(-1.0..1.0f32),
            rng.random_range(-1.0..1.0f32),
        );
        if p.length() <= 1.0 && p.length() > 0.05 {
            return p * r;
        }
    };
    let mut out = Vec::with_capacity(rays * reps);
    for _ in 0..rays {
        let from = centre + sphere(1.0).normalize();
        let to = centre + sphere(aim);
        let ray = Ray::new(from, to - from).unwrap();
        out.extend(std::iter::repeat_n(ray, reps));
    }
    let t_max = vec![f32::INFINITY; out.len()];
    (out, t_max)
}

/// What one configuration measured: the best wall-clock seconds of three runs, the mean
/// over the rays of the per-ray sample variance, the tentative collisions and lookups.
struct Run {
    seconds: f64,
    variance: f64,
    /// The relative standard error of `variance` (from each ray's fourth central moment):
    /// how stable the sample variance is.
    variance_rse: f64,
    /// The largest `|estimate|`.
    max_abs: f64,
    collisions: u64,
    estimates: usize,
}

impl Run {
    fn ns_per_collision(&self) -> f64 {
        self.seconds * 1e9 / self.collisions as f64
    }
    fn efficiency(&self) -> f64 {
        1.0 / (self.variance * self.seconds / self.estimates as f64)
    }
}

/// CPU time of the process's threads so far, in seconds (Linux's
/// `/proc/self/task/*/schedstat`; 0 elsewhere): on a shared machine the time the work
/// took, not the time it waited.
fn cpu_seconds() -> f64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0.0;
    };
    tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum::<u64>() as f64
        * 1e-9
}

/// The mean number of majorant segments for `use_` of the rays (each walked to its end).
fn segments<M: Medium>(m: &M, rays: &[Ray], reps: usize, use_: SegmentUse) -> f64 {
    let n = rays.len() / reps;
    rays.iter()
        .step_by(reps)
        .map(|r| m.majorants_for(r, f32::INFINITY, use_).count())
        .sum::<usize>() as f64
        / n as f64
}

/// A medium whose every majorant segment is cut into `pieces` equal segments of the same
/// bounds: the same collisions, `pieces` times the segments, to measure what a segment
/// costs a tracker.
struct Pieces<'a, M> {
    inner: &'a M,
    pieces: usize,
}

impl<M: Medium> Medium for Pieces<'_, M> {
    type Majorants<'b>
        = std::vec::IntoIter<MajorantSegment>
    where
        Self: 'b;

    fn density(&self, p: Vec3) -> f32 {
        self.inner.density(p)
    }

    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        self.inner.density_lanes(p, active)
    }

    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        let mut out = Vec::new();
        for s in self.inner.majorants(ray, t_max) {
            let len = (s.t_max - s.t_min) / self.pieces as f32;
            for k in 0..self.pieces {
                let a = s.t_min + k as f32 * len;
                let b = if k + 1 == self.pieces {
                    s.t_max
                } else {
                    s.t_min + (k + 1) as f32 * len
                };
                out.push(MajorantSegment {
                    t_min: a,
                    t_max: b,
                    ..s
                });
            }
        }
        out.into_iter()
    }
}

/// CPU seconds per call of `work`: repeated until a repetition takes at least 50 ms (the
/// scheduler's statistics advance in ticks), best of three such repetitions.
fn per_call(mut work: impl FnMut()) -> f64 {
    let mut calls = 1u32;
    loop {
        let start = cpu_seconds();
        for _ in 0..calls {
            work();
        }
        if cpu_seconds() - start >= 0.05 || calls >= 1 << 20 {
            break;
        }
        calls *= 2;
    }
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let start = cpu_seconds();
        for _ in 0..calls {
            work();
        }
        best = best.min((cpu_seconds() - start) / calls as f64);
    }
    best
}

/// The walk alone: CPU nanoseconds per ray to take every segment for `use_`, nodes the DDA
/// visits per ray and segments per ray, over the distinct rays.
fn walk_cost(g: &VdbGrid, rays: &[Ray], reps: usize, use_: SegmentUse) -> (f64, f64, f64) {
    let distinct: Vec<Ray> = rays.iter().step_by(reps).copied().collect();
    let (mut nodes, mut segs) = (0u64, 0u64);
    for r in &distinct {
        let mut w = g.majorants_for(r, f32::INFINITY, use_);
        segs += w.by_ref().count() as u64;
        nodes += w.__nodes_visited() as u64;
    }
    let seconds = per_call(|| {
        for r in &distinct {
            for s in g.majorants_for(black_box(r), f32::INFINITY, use_) {
                black_box(s);
            }
        }
    });
    let n = distinct.len() as f64;
    (seconds * 1e9 / n, nodes as f64 / n, segs as f64 / n)
}

/// Points along the distinct rays where a tracker would look the density up: from where
/// each ray enters the unit cube, exponential steps of mean `spacing` (world units) to
/// where it leaves.
fn lookup_points(rays: &[Ray], reps: usize, spacing: f32) -> Vec<Vec3> {
    let mut rng = Pcg64::seed_from_u64(0x0100_C0F5);
    let mut out = Vec::new();
    for r in rays.iter().step_by(reps) {
        let (o, d) = (r.origin(), r.dir());
        let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
        for a in 0..3 {
            let (p, q) = ((0.0 - o[a]) / d[a], (1.0 - o[a]) / d[a]);
            t0 = t0.max(p.min(q));
            t1 = t1.min(p.max(q));
        }
        let mut t = t0;
        loop {
            t -= spacing * (1.0 - rng.random::<f32>()).ln();
            if !(t < t1) {
                break;
            }
            out.push(r.at(t));
        }
    }
    out
}

/// CPU nanoseconds per scalar lookup at `points`, in their order, for two lookups `a` and
/// `b` measured in turn five times each (the best of each): on a shared machine the load
/// changes from one second to the next, and a comparison measured apart can err twofold.
fn lookup_costs(a: impl Fn(Vec3) -> f32, b: impl Fn(Vec3) -> f32, points: &[Vec3]) -> (f64, f64) {
    let (mut x, mut y) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..5 {
        x = x.min(lookup_cost(&a, points));
        y = y.min(lookup_cost(&b, points));
    }
    (x, y)
}

/// CPU nanoseconds per scalar lookup at `points`, in their order.
fn lookup_cost(density: impl Fn(Vec3) -> f32, points: &[Vec3]) -> f64 {
    let seconds = per_call(|| {
        let mut sum = 0.0f32;
        for &p in points {
            sum += density(black_box(p));
        }
        black_box(sum);
    });
    seconds * 1e9 / points.len() as f64
}

/// CPU nanoseconds per lane of `density_lanes` at `points`, 16 consecutive points per call
/// (best of three), at the machine's SIMD level.
fn lanes_cost<M: Medium>(m: &M, points: &[Vec3]) -> f64 {
    #[inline(always)]
    fn sweep<S: Simd, M: Medium>(simd: S, m: &M, points: &[Vec3]) -> f32 {
        let all = mask32x16::from_bitmask(simd, 0xFFFF);
        let mut sum = 0.0f32;
        for c in points.chunks_exact(16) {
            let p = Vec3x16::from_fn(simd, |l| c[l]);
            let d: [f32; 16] = m.density_lanes(&p, all).into();
            sum += d[0] + d[15];
        }
        sum
    }
    let level = Level::new();
    let seconds = per_call(|| {
        let sum = fearless_simd::dispatch!(level, simd => sweep(simd, m, black_box(points)));
        black_box(sum);
    });
    seconds * 1e9 / (points.len() / 16 * 16) as f64
}

fn run<E: TransmittanceEstimator, M: Medium>(
    e: &E,
    m: &M,
    rays: &[Ray],
    t_max: &[f32],
    reps: usize,
    scalar: bool,
) -> Run {
    let mut best = f64::INFINITY;
    let mut last: Vec<Estimate> = Vec::new();
    for _ in 0..3 {
        let start = cpu_seconds();
        let est = if scalar {
            batch::estimate_batch_scalar(e, m, rays, t_max, 17)
        } else {
            batch::estimate_batch(e, m, rays, t_max, 17)
        }
        .unwrap();
        best = best.min(cpu_seconds() - start);
        last = est;
    }
    let bad = last
        .iter()
        .filter(|x| !x.is_clean() || x.majorant_violations > 0)
        .count();
    assert_eq!(
        bad, 0,
        "estimates that are not clean or saw a majorant violation"
    );
    let mut variance = 0.0;
    // The variance of the mean of the rays' sample variances: per ray `(m4 - s^4) / reps`.
    let mut spread = 0.0;
    for group in last.chunks(reps) {
        let mean = group.iter().map(|x| x.value as f64).sum::<f64>() / reps as f64;
        let s2 = group
            .iter()
            .map(|x| (x.value as f64 - mean).powi(2))
            .sum::<f64>()
            / (reps - 1) as f64;
        let m4 = group
            .iter()
            .map(|x| (x.value as f64 - mean).powi(4))
            .sum::<f64>()
            / reps as f64;
        variance += s2;
        spread += (m4 - s2 * s2).max(0.0) / reps as f64;
    }
    let rays = (last.len() / reps) as f64;
    Run {
        seconds: best,
        variance: variance / rays,
        variance_rse: spread.sqrt() / variance,
        max_abs: last
            .iter()
            .map(|x| (x.value as f64).abs())
            .fold(0.0, f64::max),
        collisions: last.iter().map(|x| x.collisions as u64).sum(),
        estimates: last.len(),
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let core = std::env::args().any(|a| a == "--core");
    let costs_only = std::env::args().any(|a| a == "--costs");
    let wide = std::env::args().any(|a| a == "--wide");
    let walk_only = std::env::args().any(|a| a == "--walk");
    let falloff = std::env::args().any(|a| a == "--falloff");
    let rate_sweep = std::env::args().any(|a| a == "--rate-sweep");
    let args: Vec<String> = std::env::args().collect();
    let scale: f64 = match args.iter().position(|a| a == "--scale") {
        Some(i) => args
            .get(i + 1)
            .and_then(|x| x.parse().ok())
            .filter(|&x: &f64| x > 0.0 && x.is_finite())
            .expect("--scale K (a positive factor)"),
        None => 1.0,
    };
    let (n, mut rays, reps) = if quick {
        (128, 512, 16)
    } else {
        (512, 4096, 32)
    };
    if let Some(i) = args.iter().position(|a| a == "--rays") {
        rays = args
            .get(i + 1)
            .and_then(|x| x.parse().ok())
            .expect("--rays N");
    }
    println!(
        "vdb_cloud{}{}{}{}: a {n}^3 procedural cloud, densities x {scale}, {rays} rays x {reps} estimates, CPU time, best of 3",
        if quick { " --quick" } else { "" },
        if falloff { " --falloff" } else { "" },
        if core { " --core" } else { "" },
        if wide { " --wide" } else { "" }
    );

    let start = Instant::now();
    let shape = if falloff {
        Shape::Falloff
    } else {
        Shape::Billows
    };
    let leaves = leaves(n, shape, core, scale);
    let generated = start.elapsed().as_secs_f64();
    let active: usize = leaves
        .iter()
        .map(|(_, v)| v.iter().filter(|&&x| x > 0.0).count())
        .sum();
    let densest = leaves
        .iter()
        .flat_map(|(_, v)| v.iter())
        .fold(0.0f32, |a, &b| a.max(b));
    // How uneven the cloud is: the mean active voxel over the densest, and the share of the
    // occupied 32^3 blocks whose densest voxel is above half the cloud's.
    let mean_active = leaves
        .iter()
        .flat_map(|(_, v)| v.iter())
        .filter(|&&x| x > 0.0)
        .map(|&x| x as f64)
        .sum::<f64>()
        / active.max(1) as f64;
    let mut quads = std::collections::HashMap::new();
    for (o, v) in &leaves {
        let m = quads.entry(o.map(|c| c >> 5)).or_insert(0.0f32);
        *m = v.iter().fold(*m, |a, &b| a.max(b));
    }
    let dense_quads = quads.values().filter(|&&m| m > 0.5 * densest).count();
    let data = dense(n, &leaves);
    let leaf_count = leaves.len();

    let h = 1.0 / n as f64;
    let start = Instant::now();
    let tree = VdbGrid::from_leaves(0.0, [h; 3], [0.0; 3], leaves, vec![]).unwrap();
    let built = start.elapsed().as_secs_f64();
    let mut kinds = Vec::new();
    for kind in [
        VdbMajorantKind::Tree,
        VdbMajorantKind::Grid(64),
        VdbMajorantKind::Global,
    ] {
        let start = Instant::now();
        let g = tree.clone().with_majorants(kind).unwrap();
        kinds.push((kind, g, start.elapsed().as_secs_f64()));
    }

    println!(
        "cloud: {leaf_count} leaves, {active} active voxels ({:.1} % of the leaves' voxels), densest voxel {densest:.1}, generated in {generated:.2} s",
        100.0 * active as f64 / (leaf_count * 512) as f64
    );
    println!(
        "  the mean active voxel is {:.3} of the densest; {dense_quads} of {} occupied 32^3 blocks ({:.0} %) reach above half the densest",
        mean_active / densest as f64,
        quads.len(),
        100.0 * dense_quads as f64 / quads.len() as f64
    );
    println!(
        "VdbGrid::from_leaves (tree + its majorants): {built:.2} s; heap {:.1} MB = {:.2} bytes per active voxel ({:.2} per leaf voxel)",
        tree.heap_bytes() as f64 / 1e6,
        tree.heap_bytes() as f64 / active as f64,
        tree.heap_bytes() as f64 / (leaf_count * 512) as f64
    );
    for (kind, g, s) in &kinds {
        println!(
            "  with_majorants({kind:?}): {s:.2} s (tree and majorants: {:.1} MB)",
            g.heap_bytes() as f64 / 1e6
        );
    }
    let (rays, t_max) = wavefront(rays, reps, if wide { 0.5 } else { 0.2 });
    let ratio = RatioTracking::default();
    let delta = DeltaTracking::default();
    let by_kind = |k: VdbMajorantKind| &kinds.iter().find(|x| x.0 == k).unwrap().1;

    println!("\ncosts: the walk alone (every segment of the distinct rays) and lookups alone");
    for (kind, g, _) in &kinds {
        let (ns, nodes, segs) = walk_cost(g, &rays, reps, SegmentUse::Bound);
        println!(
            "  walk {:<9} {ns:7.1} ns/ray  {nodes:6.1} nodes visited/ray  {segs:5.1} segments/ray  {:5.1} ns/node",
            format!("{kind:?}"),
            ns / nodes.max(1.0)
        );
    }
    let chosen = tree.ratio_rate();
    {
        let (ns, nodes, segs) = walk_cost(&tree, &rays, reps, SegmentUse::AnyRate);
        println!(
            "  walk AnyRate   {ns:7.1} ns/ray  {nodes:6.1} nodes visited/ray  {segs:5.1} segments/ray  {:5.1} ns/node  (the default's ratio-tracking rate, {chosen:?})",
            ns / nodes.max(1.0)
        );
    }
    // How loose each kind's bound is along the rays: its optical depth (the tentative
    // collisions of ratio tracking, which walks the whole ray) over the exact one.
    let exact: f64 = rays
        .iter()
        .step_by(reps)
        .map(|r| tree.optical_depth(r, f32::INFINITY).unwrap())
        .sum::<f64>()
        / (rays.len() / reps) as f64;
    for (kind, g, _) in &kinds {
        let bound: f64 = rays
            .iter()
            .step_by(reps)
            .map(|r| {
                g.majorants(r, f32::INFINITY)
                    .map(|s| s.majorant as f64 * (s.t_max - s.t_min) as f64)
                    .sum::<f64>()
            })
            .sum::<f64>()
            / (rays.len() / reps) as f64;
        println!(
            "  bound {:<9} majorant optical depth {bound:7.2} per ray, {:.2} x the exact {exact:.2}",
            format!("{kind:?}"),
            bound / exact
        );
    }
    {
        let rate: f64 = rays
            .iter()
            .step_by(reps)
            .map(|r| {
                tree.majorants_for(r, f32::INFINITY, SegmentUse::AnyRate)
                    .map(|s| s.majorant as f64 * (s.t_max - s.t_min) as f64)
                    .sum::<f64>()
            })
            .sum::<f64>()
            / (rays.len() / reps) as f64;
        println!(
            "  rate  AnyRate   optical depth {rate:7.2} per ray, {:.2} x the exact (the default's ratio-tracking rate)",
            rate / exact
        );
        // The limit of ratio tracking's variance x collisions as the rate grows by a factor
        // k: `T^2 integral(mu^2 / r) integral(r)` for the rate's shape `r`, whatever k; its
        // optimum, a rate in proportion to the density, `T^2 tau^2`. Over the distinct rays,
        // midpoints half a voxel apart.
        let step = 0.5 * h as f32;
        let limit = |segs: Vec<MajorantSegment>, ray: &Ray| {
            let (mut i, mut r) = (0.0f64, 0.0f64);
            for s in segs {
                let len = s.t_max - s.t_min;
                let n = (len / step).ceil().max(1.0) as usize;
                let dt = len / n as f32;
                r += s.majorant as f64 * len as f64;
                for j in 0..n {
                    let mu = tree.density(ray.at(s.t_min + (j as f32 + 0.5) * dt)) as f64;
                    i += mu * mu / s.majorant as f64 * dt as f64;
                }
            }
            i * r
        };
        let (mut opt, mut glob, mut bounds, mut rms) = (0.0, 0.0, 0.0, 0.0);
        for ray in rays.iter().step_by(reps) {
            let tau = tree.optical_depth(ray, f32::INFINITY).unwrap();
            let t2 = (-2.0 * tau).exp();
            opt += t2 * tau * tau;
            let global = by_kind(VdbMajorantKind::Global);
            glob += t2 * limit(global.majorants(ray, f32::INFINITY).collect(), ray);
            let tree_bounds = by_kind(VdbMajorantKind::Tree);
            bounds += t2 * limit(tree_bounds.majorants(ray, f32::INFINITY).collect(), ray);
            let walked = tree.majorants_for(ray, f32::INFINITY, SegmentUse::AnyRate);
            rms += t2 * limit(walked.collect(), ray);
        }
        let distinct = (rays.len() / reps) as f64;
        let (opt, glob, bounds, rms) = (
            opt / distinct,
            glob / distinct,
            bounds / distinct,
            rms / distinct,
        );
        println!(
            "  limit of ratio tracking's variance x collisions, mean over the rays: optimum (rate in proportion to the density) {:.4}; global bound {:.4} ({:.2} x); tree bounds {:.4} ({:.2} x); the default's RMS rate {:.4} ({:.2} x)",
            opt,
            glob,
            glob / opt,
            bounds,
            bounds / opt,
            rms,
            rms / opt
        );
    }
    if walk_only {
        return;
    }
    let half = (0.5 * h) as f32;
    let bounds = Aabb::new(Vec3::splat(-half), Vec3::splat(1.0 - half)).unwrap();
    let start = Instant::now();
    let voxel = VoxelGrid::new([n; 3], bounds, data).unwrap();
    let voxel_built = start.elapsed().as_secs_f64();
    let voxel_global = voxel.clone().with_majorant_resolution([1; 3]).unwrap();
    let voxel_64 = voxel.with_majorant_resolution([64.min(n); 3]).unwrap();
    println!(
        "  dense VoxelGrid::new of the same voxels: {voxel_built:.2} s, {:.1} MB of samples ({:.2} bytes per active voxel)",
        ((n + 1) * (n + 1) * (n + 1) * 4) as f64 / 1e6,
        ((n + 1) * (n + 1) * (n + 1) * 4) as f64 / active as f64
    );
    for (label, spacing) in [
        (
            "ratio tracking's spacing under the global bound",
            1.0 / densest,
        ),
        ("one voxel apart", h as f32),
    ] {
        let points = lookup_points(&rays, reps, spacing);
        let sparse = by_kind(VdbMajorantKind::Tree);
        // Consecutive points in one leaf: the last-leaf cache's hits.
        let same = points
            .windows(2)
            .filter(|w| {
                let b = |p: Vec3| (p * n as f32).floor().as_ivec3() >> 3;
                b(w[0]) == b(w[1])
            })
            .count();
        let (plain, cached) = lookup_costs(
            |p| sparse.__density_uncached(p),
            |p| sparse.__density_cached(p),
            &points,
        );
        let (trait_call, _) = lookup_costs(|p| sparse.density(p), |_| 0.0, &points);
        println!(
            "  lookups along the rays, {label} ({} points, {:.0} % in the leaf of the one before):\n    VdbGrid scalar {:.1} ns (with a last-leaf cache {:.1} ns; through Medium::density {:.1} ns), lanes {:.1} ns/lane; VoxelGrid scalar {:.1} ns, lanes {:.1} ns/lane",
            points.len(),
            100.0 * same as f64 / points.len() as f64,
            plain,
            cached,
            trait_call,
            lanes_cost(sparse, &points),
            lookup_cost(|p| voxel_global.density(p), &points),
            lanes_cost(&voxel_global, &points),
        );
    }

    // What a segment costs the trackers: the global bound's one segment cut into pieces.
    {
        let global = by_kind(VdbMajorantKind::Global);
        for (name, scalar) in [("batched", false), ("scalar", true)] {
            let one = run(
                &ratio,
                &Pieces {
                    inner: global,
                    pieces: 1,
                },
                &rays,
                &t_max,
                reps,
                scalar,
            );
            let many = run(
                &ratio,
                &Pieces {
                    inner: global,
                    pieces: 16,
                },
                &rays,
                &t_max,
                reps,
                scalar,
            );
            let per_segment = (many.seconds - one.seconds) * 1e9 / (15 * one.estimates) as f64;
            let per_collision = one.seconds * 1e9 / one.collisions as f64;
            println!(
                "  ratio {name:<7} a segment costs {per_segment:.1} ns, a tentative collision at most {per_collision:.1} ns: {:.2} collisions a segment (global bound cut into 1 and 16 pieces)",
                per_segment / per_collision
            );
        }
    }
    if costs_only {
        return;
    }

    println!(
        "\nratio tracking, ns per tentative collision (sparse / dense: time ratio, target <= 2)"
    );
    for (label, sparse, scalar) in [
        (
            "global majorant, scalar",
            by_kind(VdbMajorantKind::Global),
            true,
        ),
        (
            "global majorant, batched",
            by_kind(VdbMajorantKind::Global),
            false,
        ),
        (
            "64^3 majorants, scalar",
            by_kind(VdbMajorantKind::Grid(64)),
            true,
        ),
        (
            "64^3 majorants, batched",
            by_kind(VdbMajorantKind::Grid(64)),
            false,
        ),
    ] {
        let dense = if label.starts_with("global") {
            &voxel_global
        } else {
            &voxel_64
        };
        let s = run(&ratio, sparse, &rays, &t_max, reps, scalar);
        let d = run(&ratio, dense, &rays, &t_max, reps, scalar);
        println!(
            "  {label:<26} VdbGrid {:6.2}  VoxelGrid {:6.2}  sparse/dense {:.2}  (collisions {} and {}, variances {:.5} and {:.5})",
            s.ns_per_collision(),
            d.ns_per_collision(),
            s.ns_per_collision() / d.ns_per_collision(),
            s.collisions,
            d.collisions,
            s.variance,
            d.variance,
        );
    }

    println!("\nefficiency 1 / (variance x seconds per estimate), batched and scalar");
    for (name, scalar) in [("batched", false), ("scalar", true)] {
        for est in ["delta", "ratio"] {
            let mut eff = Vec::new();
            for (kind, g, _) in &kinds {
                let r = if est == "delta" {
                    run(&delta, g, &rays, &t_max, reps, scalar)
                } else {
                    run(&ratio, g, &rays, &t_max, reps, scalar)
                };
                println!(
                    "  {est:<5} {name:<7} {:<9} variance {:.5}  {:7.1} ns/estimate  {:5.2} collisions/estimate  {:6.1} segments/ray  efficiency {:.3e}",
                    format!("{kind:?}"),
                    r.variance,
                    r.seconds * 1e9 / r.estimates as f64,
                    r.collisions as f64 / r.estimates as f64,
                    segments(g, &rays, reps, SegmentUse::Bound),
                    r.efficiency()
                );
                eff.push(r.efficiency());
            }
            println!(
                "  {est:<5} {name:<7} Tree / Grid(64) = {:.2} (target >= 2), Tree / Global = {:.2} (target >= {})",
                eff[0] / eff[1],
                eff[0] / eff[2],
                if est == "delta" { 10 } else { 3 }
            );
            if est == "ratio" {
                // The default grid: pure ratio tracking at its RMS rate (SegmentUse::AnyRate).
                let r = run(&ratio, &tree, &rays, &t_max, reps, scalar);
                println!(
                    "  ratio {name:<7} {:<9} variance {:.5} (rse {:.3}, max |X| {:.2})  {:7.1} ns/estimate  {:5.2} collisions/estimate  {:6.1} segments/ray  efficiency {:.3e}",
                    "default",
                    r.variance,
                    r.variance_rse,
                    r.max_abs,
                    r.seconds * 1e9 / r.estimates as f64,
                    r.collisions as f64 / r.estimates as f64,
                    segments(&tree, &rays, reps, SegmentUse::AnyRate),
                    r.efficiency()
                );
                println!(
                    "  ratio {name:<7} default (RMS rate) / Global k 1 = {:.2} (target >= 3), / Tree k 1 = {:.2}, / Grid(64) = {:.2}",
                    r.efficiency() / eff[2],
                    r.efficiency() / eff[0],
                    r.efficiency() / eff[1]
                );
            }
        }
    }

    // Ratio tracking is unbiased at any rate and its variance falls as the rate rises
    // (`exp(-integral (2 mu - mu^2 / rate))`): each structure at its best factor `k` on its
    // bounds, on a quarter of the rays (batched; all of them with --quick, whose batches
    // are otherwise too short for the scheduler's clock).
    let share = if quick { 1 } else { 4 };
    println!(
        "\nratio tracking at k x the bounds (Loosened), batched, {} rays x {reps}: the best k of each structure",
        rays.len() / reps / share
    );
    let quarter = rays.len() / share / reps * reps;
    let (few, few_t) = (&rays[..quarter], &t_max[..quarter]);
    let mut best = Vec::new();
    for kind in [VdbMajorantKind::Tree, VdbMajorantKind::Global] {
        let g = by_kind(kind);
        let mut top = (0.0f64, 0.0f32);
        for k in [1.0f32, 2.0, 4.0, 8.0, 16.0, 32.0] {
            let m = Loosened::new(g, k).unwrap();
            let r = run(&ratio, &m, few, few_t, reps, false);
            println!(
                "  ratio k {k:<2} {:<9} variance {:.5}  {:7.1} ns/estimate  {:6.2} collisions/estimate  efficiency {:.3e}",
                format!("{kind:?}"),
                r.variance,
                r.seconds * 1e9 / r.estimates as f64,
                r.collisions as f64 / r.estimates as f64,
                r.efficiency()
            );
            if r.efficiency() > top.0 {
                top = (r.efficiency(), k);
            }
        }
        best.push(top);
    }
    println!(
        "  ratio best k: Tree k = {}, Global k = {}: Tree / Global = {:.2} (target >= 3)",
        best[0].1,
        best[1].1,
        best[0].0 / best[1].0
    );
    let r = run(&ratio, &tree, few, few_t, reps, false);
    println!(
        "  ratio default   variance {:.5} (rse {:.3}, max |X| {:.2})  {:7.1} ns/estimate  {:6.2} collisions/estimate  efficiency {:.3e}  ({chosen:?})",
        r.variance,
        r.variance_rse,
        r.max_abs,
        r.seconds * 1e9 / r.estimates as f64,
        r.collisions as f64 / r.estimates as f64,
        r.efficiency()
    );
    println!(
        "  ratio default (RMS rate) / Global at its best k = {:.2} (target >= 3), / Tree at its best k = {:.2}",
        r.efficiency() / best[1].0,
        r.efficiency() / best[0].0
    );

    // With --rate-sweep: the rate's floor and its level and factor, around the model's
    // choice, on the same rays: what the floor does to the sample variance's stability
    // (its relative standard error) and the efficiency, and how far the model's choice is
    // from the best of the candidates.
    if !rate_sweep {
        return;
    }
    let Some(chosen) = chosen else {
        println!("  (no per-node rate on this grid)");
        return;
    };
    println!("\nthe ratio-tracking rate around the model's choice {chosen:?}, batched");
    // The floor at the choice, and at a coarse, low rate where nodes' spikes are far above it.
    let coarse = VdbRate {
        level: VdbRateLevel::Region,
        k: 2.0,
        ..chosen
    };
    for base in [chosen, coarse] {
        for share in [0.25f32, 1.0 / 16.0, 1.0 / 64.0, 0.0] {
            let g = tree
                .clone()
                .with_ratio_rate(VdbRate {
                    min_share: share,
                    ..base
                })
                .unwrap();
            let r = run(&ratio, &g, few, few_t, reps, false);
            println!(
                "  {:<7} k {:<2} floor {share:<8.5} variance {:.5} (rse {:.3}, max |X| {:8.2})  {:6.2} collisions/estimate  efficiency {:.3e}",
                format!("{:?}", base.level),
                base.k,
                r.variance,
                r.variance_rse,
                r.max_abs,
                r.collisions as f64 / r.estimates as f64,
                r.efficiency()
            );
        }
    }
    for level in [
        VdbRateLevel::Global,
        VdbRateLevel::Region,
        VdbRateLevel::Quad,
        VdbRateLevel::Leaf,
    ] {
        for k in [16.0f32, 64.0, 256.0] {
            let g = tree
                .clone()
                .with_ratio_rate(VdbRate { level, k, ..chosen })
                .unwrap();
            let r = run(&ratio, &g, few, few_t, reps, false);
            println!(
                "  {:<7} k {k:<2} variance {:.5} (rse {:.3})  {:7.1} ns/estimate  {:6.2} collisions/estimate  {:6.1} segments/ray  efficiency {:.3e}",
                format!("{level:?}"),
                r.variance,
                r.variance_rse,
                r.seconds * 1e9 / r.estimates as f64,
                r.collisions as f64 / r.estimates as f64,
                segments(&g, few, reps, SegmentUse::AnyRate),
                r.efficiency()
            );
        }
    }
}
