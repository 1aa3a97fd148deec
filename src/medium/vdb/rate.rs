//! Ratio tracking's sampling rate over a [`VdbGrid`] ([`SegmentUse::AnyRate`]): a rate in
//! proportion to each node's RMS density rather than a bound, the level of the tree it is
//! taken at and its factor chosen by a cost model.
//!
//! # Why the RMS density
//!
//! Ratio tracking at a rate `r` that need not bound the density `mu` is unbiased, with
//! `E[X^2] = T^2 exp(integral mu^2 / r)`, and costs `integral r` tentative collisions. As
//! the rate grows by a factor `k`, `variance x collisions` tends to
//! `T^2 integral (mu^2 / r) x integral r`, which over rates constant on pieces `i` of
//! lengths `l_i` and mean squares `ms_i = mean(mu^2)` is `sum l_i ms_i / r_i x sum l_i r_i`:
//! by Cauchy–Schwarz its minimum, `(sum l_i rms_i)^2`, is at `r_i` in proportion to the
//! RMS density `rms_i = sqrt(ms_i)`. A bound `r_i = M_i` gives `sum l_i ms_i / M_i x sum
//! l_i M_i`, a global bound `L integral mu^2`; the RMS rate comes within a node's variation
//! of the optimum `(integral mu)^2` (a rate in proportion to the density itself).
//!
//! # The weights' tail
//!
//! Where a node's rate is far below a local spike of its density, the weights `1 - mu / r`
//! reach large negative values: the mean and `E[X^2]` stay as above, but the higher moments
//! (`E[X^4]` holds `integral mu^4 / r^3`) grow with `(M / r)^3`, and the sample variance a
//! user measures becomes unstable. The rate is therefore never below a share of the node's
//! bound, `r_i = max(k rms_i, s M_i)` with [`VdbRate::DEFAULT_MIN_SHARE`] `s = 1/16`, which keeps
//! every weight in `[1 - 1/s, 1] = [-15, 1]` (measured in `examples/vdb_cloud.rs`, see
//! [`VdbRate::DEFAULT_MIN_SHARE`]). A node whose bound is 0 is vacuum and gets no segment; one
//! whose voxels are all 0 but whose bound is not (a layer next to a neighbour's voxels,
//! reached by rounding) keeps its bound as the rate.
//!
//! # The model
//!
//! The candidates: one rate over the grid's content (the global RMS), or a rate per node
//! at the level of the regions (`128^3` voxels), the quads (`32^3`) or the leaves (`8^3`),
//! times `k` in [`FACTORS`]. Time per estimate, in tentative collisions (the tree's own
//! units, [`VdbMajorantKind::Tree`](super::VdbMajorantKind::Tree)):
//! `cost = C_E + collisions + C_S segments + C_V visits`, `C_E` = [`ESTIMATE_COST`],
//! `C_S` = [`RATE_SEGMENT_COST`], `C_V` = [`RATE_VISIT_COST`], measured on the lanes. Over a random chord of the content
//! box `B` (isotropic, mean length `L = 4 V_B / S_B`, crossing a convex node `i` of
//! surface `S_i` with probability `S_i / S_B`, Cauchy–Crofton), with the node volumes
//! `V_i`:
//!
//! - collisions `L sum V_i r_i / V_B`;
//! - `Var / T^2 = e^x - 1`, `x = L sum V_i ms_i / r_i / V_B`;
//! - segments `sum_{i not vacuum} S_i / S_B`, visits the same sum over every node the
//!   walk steps through at the levels down to the chosen one.
//!
//! The efficiency `1 / (Var x cost)` rises with `k` towards the limit `1 / (T^2 (sum l_i
//! rms_i)^2)`; the model takes, as [`VoxelGrid`](crate::VoxelGrid)'s does, the cheapest
//! candidate within [`EFFICIENCY_SHARE`] of the best one, ties to the coarser level and
//! the smaller `k`. The choice is a function of the voxels alone: deterministic. Only
//! grids whose content spans at most `32^3` regions are modelled (the regions are the
//! top of the walk); wider ones, and hashed tops, keep the global bound as the rate.
//!
//! # Measured
//!
//! `examples/vdb_cloud.rs` (its notes have the table and the commands): on the `512^3`
//! clouds the model chose `k = 256` per quad or per leaf, 1.3 to 6.0 times as efficient
//! per second as the global bound at `k = 1`, 0.96 to 1.25 times the global bound at its
//! best factor, within 1.06 to 1.31 of the optimum rate's limit of `variance x
//! collisions`. At `k = 256` an estimate takes 640 to 780 collisions: the efficiency per
//! second, not the time of one estimate, is what the model maximises.

use super::VdbGrid;
use super::majorants::{Hierarchy, LEAF, Node, region_nodes};
use super::tree::{BLOCK_LEN, Slot, Top, Tree, padded};
#[cfg(doc)]
use crate::medium::SegmentUse;

/// The fixed cost of one estimate, in tentative collisions (`C_E`).
///
/// Fitted on the `512^3` clouds of `examples/vdb_cloud.rs` (`taskset -c 1
/// target/release/examples/vdb_cloud --falloff --rays 1024 --rate-sweep`, batched, commit
/// of this model's first version): `ns = a + b collisions` over the global bound at `k` 1
/// and 2 gave `a / b` = 39 (`--falloff`) and 59 (`--core`) at `b` = 28 to 32 ns; the
/// tree's own walk prices an estimate at about 7 collisions (its `C_E` in the majorants'
/// notes), which undervalued the large factors by a factor of 2 in efficiency.
pub(super) const ESTIMATE_COST: f64 = 48.0;

/// The cost of a segment of the rate, in tentative collisions (`C_S`): the same run, the
/// rate per quad (9.3 segments a ray) against the global RMS rate (1) at `k` 32, less the
/// walk's visits, 55 ns a segment.
pub(super) const RATE_SEGMENT_COST: f64 = 1.8;

/// The cost of a node the walk steps through, in tentative collisions (`C_V`): the walk
/// alone, 27.7 ns a node in the same run.
pub(super) const RATE_VISIT_COST: f64 = 0.9;

/// The factors on the RMS density the model considers. The efficiency rises with `k`
/// until `k` times the RMS depth is well above `C_E` (the measured plateau of the global
/// bound was at some 800 collisions an estimate on `--falloff`).
pub(super) const FACTORS: [f32; 9] = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0];

/// The share of the best modelled efficiency the chosen candidate keeps.
pub(super) const EFFICIENCY_SHARE: f64 = 0.9;

/// Where a [`VdbGrid`]'s ratio-tracking rate is constant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum VdbRateLevel {
    /// One rate over the grid's content (its RMS density).
    Global,
    /// A rate per region (a lower internal node, `128^3` voxels).
    Region,
    /// A rate per quad (`32^3` voxels).
    Quad,
    /// A rate per leaf (`8^3` voxels).
    Leaf,
}

/// Ratio tracking's sampling rate over a [`VdbGrid`] ([`SegmentUse::AnyRate`]): per node of
/// `level`, `max(k rms, min_share M)`, `rms` the node's RMS density (over its cells, from
/// its voxels) and `M` its bound. See [`VdbGrid::with_ratio_rate`] and [`VdbGrid::ratio_rate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VdbRate {
    /// Where the rate is constant.
    pub level: VdbRateLevel,
    /// The factor on the RMS density.
    pub k: f32,
    /// The floor, as a share of the node's bound (`0` none, `1` the bound itself).
    pub min_share: f32,
}

impl VdbRate {
    /// The rate's floor as a share of the node's bound: `r >= M / 16`, the weights in
    /// `[-15, 1]`.
    ///
    /// Measured on the `512^3` clouds of `examples/vdb_cloud.rs` (`taskset -c 1
    /// target/release/examples/vdb_cloud --falloff --core --rays 1024 --rate-sweep`): at a
    /// coarse, low rate (per region, `k = 2`) the relative standard error of the sample
    /// variance was 0.026, 0.084, 0.204 and 0.204 with the floor at `1/4`, `1/16`, `1/64`
    /// and none, the largest `|X|` 1.35, 6.99, 13.25 and 13.25: without a floor a few dense
    /// voxels under a region's rate decide the sample variance. At the model's choices
    /// (`k = 256`) the floor never binds (the same variance at every floor). `1/16` bounds
    /// the weights at `-15` and leaves the model's coarse candidates their low rates; `1/4`
    /// was steadier still at the coarse rate.
    pub const DEFAULT_MIN_SHARE: f32 = 1.0 / 16.0;
}

/// A node's bound and mean square.
#[derive(Clone, Copy, Debug)]
struct Stat {
    bound: Node,
    ms: f64,
}

/// A region's statistics: itself, and its quads and their blocks (quad by quad, `z`
/// fastest) unless it is uniform.
struct Region {
    stat: Stat,
    children: Option<(Vec<Stat>, Vec<Stat>)>,
}

/// The per-node statistics of a grid whose content spans at most `32^3` regions, and the
/// geometry the model prices them in.
pub(super) struct Statistics {
    /// The top grid of regions: first corner (index units) and cells per axis.
    origin: [f64; 3],
    dims: [usize; 3],
    regions: Vec<Region>,
    /// The content box, `[lo, hi)` in index units.
    lo: [f64; 3],
    hi: [f64; 3],
    /// The content's mean square over the box.
    global_ms: f64,
    /// The largest bound over the content.
    global_max: f32,
}

/// The mean over the cells of block `b` (global block coordinates) of the mean square of
/// the eight voxels each cell interpolates: the `9^3` voxels its cells read, weighted 1
/// inside, `1/2` per face layer, over `8^3`. It bounds the mean of the trilinear density's
/// square over the block from above (a square of a convex combination is at most the
/// combination of the squares), and is 0 exactly where the density is 0 in every cell.
fn block_mean_square(tree: &Tree, b: [i64; 3]) -> f64 {
    let weighted = |v: &dyn Fn(usize, usize, usize) -> f32| {
        let w = |i: usize| if i == 0 || i == 8 { 0.5 } else { 1.0 };
        let mut sum = 0.0f64;
        for x in 0..9 {
            for y in 0..9 {
                let wxy = w(x) * w(y);
                for z in 0..9 {
                    let d = v(x, y, z) as f64;
                    sum += wxy * w(z) * d * d;
                }
            }
        }
        sum / 512.0
    };
    match tree.block(b) {
        // Every voxel its cells read is `v` when the `+` neighbours hold `v` too.
        Slot::Const(v, _)
            if (1..8).all(|n| {
                let d = [n >> 2 & 1, n >> 1 & 1, n & 1];
                matches!(
                    tree.block([b[0] + d[0], b[1] + d[1], b[2] + d[2]]),
                    Slot::Const(w, _) if w.to_bits() == v.to_bits()
                )
            }) =>
        {
            (v as f64) * (v as f64)
        }
        Slot::Const(..) => {
            let o = b.map(|c| c << 3);
            weighted(&|x, y, z| tree.voxel([o[0] + x as i64, o[1] + y as i64, o[2] + z as i64]))
        }
        Slot::Block(k) => {
            let data = &tree.blocks[k * BLOCK_LEN..(k + 1) * BLOCK_LEN];
            weighted(&|x, y, z| data[padded(x, y, z)])
        }
    }
}

fn mean(stats: &[Stat]) -> f64 {
    stats.iter().map(|s| s.ms).sum::<f64>() / stats.len() as f64
}

fn surface(e: [f64; 3]) -> f64 {
    2.0 * (e[0] * e[1] + e[1] * e[2] + e[2] * e[0])
}

/// A node's rate under `k` and the floor `share`: `max(k rms, share M)`, 0 for vacuum (a
/// bound of 0), the bound where that would be 0 (a node of zero voxels next to a
/// neighbour's).
fn rate_of(s: &Stat, k: f32, share: f32) -> f32 {
    let m = s.bound.max;
    if !(m > 0.0) {
        return 0.0;
    }
    let r = (k * s.ms.sqrt() as f32).max(share * m);
    if r > 0.0 && r.is_finite() { r } else { m }
}

impl Statistics {
    /// The statistics of `grid`, or `None` when its content spans more than `32^3` regions
    /// or its top is hashed (the rate is then the global bound).
    pub(super) fn of(grid: &VdbGrid) -> Option<Statistics> {
        let tree = &grid.tree;
        let (lo, hi) = tree.content?;
        if !matches!(tree.top, Top::Dense { .. }) {
            return None;
        }
        let first = lo.map(|c| c.div_euclid(128));
        let dims = [0, 1, 2].map(|a| (hi[a].div_euclid(128) - first[a] + 1) as usize);
        if dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]) > 1 << 15 {
            return None;
        }
        let mut regions = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
        for x in 0..dims[0] as i64 {
            for y in 0..dims[1] as i64 {
                for z in 0..dims[2] as i64 {
                    let r = [first[0] + x, first[1] + y, first[2] + z];
                    let (node, children) = region_nodes(tree, r);
                    regions.push(match children {
                        None => Region {
                            stat: Stat {
                                bound: node,
                                ms: (node.max as f64) * (node.max as f64),
                            },
                            children: None,
                        },
                        Some((quads, blocks)) => {
                            let blocks: Vec<Stat> = blocks
                                .iter()
                                .enumerate()
                                .map(|(i, &bound)| {
                                    let (q, k) = (i as i64 >> 6, i as i64 & 63);
                                    let local = [
                                        (q >> 4) * 4 + (k >> 4),
                                        (q >> 2 & 3) * 4 + (k >> 2 & 3),
                                        (q & 3) * 4 + (k & 3),
                                    ];
                                    let b = [0, 1, 2].map(|a| (r[a] << 4) + local[a]);
                                    Stat {
                                        bound,
                                        ms: block_mean_square(tree, b),
                                    }
                                })
                                .collect();
                            let quads: Vec<Stat> = quads
                                .iter()
                                .zip(blocks.chunks(64))
                                .map(|(&bound, kids)| Stat {
                                    bound,
                                    ms: mean(kids),
                                })
                                .collect();
                            Region {
                                stat: Stat {
                                    bound: node,
                                    ms: mean(&quads),
                                },
                                children: Some((quads, blocks)),
                            }
                        }
                    });
                }
            }
        }
        let lo_f = lo.map(|c| c as f64);
        let hi_f = hi.map(|c| (c + 1) as f64);
        let v_box: f64 = (0..3).map(|a| hi_f[a] - lo_f[a]).product();
        let v_region = 128.0f64.powi(3);
        // The regions' cells outside the box read the background.
        let all: f64 = regions.iter().map(|r| r.stat.ms * v_region).sum::<f64>();
        let outside = (v_region * regions.len() as f64 - v_box).max(0.0);
        let bg = grid.background as f64;
        let global_ms = ((all - outside * bg * bg) / v_box).max(0.0);
        let global_max = regions
            .iter()
            .map(|r| r.stat.bound.max)
            .fold(0.0f32, f32::max);
        Some(Statistics {
            origin: first.map(|c| (c * 128) as f64),
            dims,
            regions,
            lo: lo_f,
            hi: hi_f,
            global_ms,
            global_max,
        })
    }

    /// The extents of the node of edge `edge` at `corner` clipped to the content box.
    fn clipped(&self, corner: [f64; 3], edge: f64) -> [f64; 3] {
        [0, 1, 2].map(|a| ((corner[a] + edge).min(self.hi[a]) - corner[a].max(self.lo[a])).max(0.0))
    }

    /// Every node the walk at `level` steps through, with its corner, edge, and whether it
    /// is walked as one rate (`true`) or stepped into (`false`).
    fn for_each(&self, level: VdbRateLevel, mut f: impl FnMut(&Stat, [f64; 3], f64, bool)) {
        let [_, dy, dz] = self.dims;
        for (i, region) in self.regions.iter().enumerate() {
            let c = [i / (dy * dz), i / dz % dy, i % dz];
            let corner = [0, 1, 2].map(|a| self.origin[a] + c[a] as f64 * 128.0);
            let children = match (&region.children, level) {
                (Some(ch), VdbRateLevel::Quad | VdbRateLevel::Leaf)
                    if region.stat.bound.max > 0.0 =>
                {
                    ch
                }
                _ => {
                    f(&region.stat, corner, 128.0, true);
                    continue;
                }
            };
            f(&region.stat, corner, 128.0, false);
            let (quads, blocks) = children;
            for (q, (quad, kids)) in quads.iter().zip(blocks.chunks(64)).enumerate() {
                let qc = [q >> 4, q >> 2 & 3, q & 3];
                let qcorner = [0, 1, 2].map(|a| corner[a] + qc[a] as f64 * 32.0);
                if level == VdbRateLevel::Quad || !(quad.bound.max > 0.0) {
                    f(quad, qcorner, 32.0, true);
                    continue;
                }
                f(quad, qcorner, 32.0, false);
                for (b, block) in kids.iter().enumerate() {
                    let bc = [b >> 4, b >> 2 & 3, b & 3];
                    let bcorner = [0, 1, 2].map(|a| qcorner[a] + bc[a] as f64 * 8.0);
                    f(block, bcorner, 8.0, true);
                }
            }
        }
    }

    /// The modelled cost of an estimate (tentative collisions) and `Var / T^2` at `rate`.
    pub(super) fn model(&self, rate: &VdbRate, h: f64) -> (f64, f64) {
        let extent = [0, 1, 2].map(|a| self.hi[a] - self.lo[a]);
        let (v_box, s_box) = (extent.iter().product::<f64>(), surface(extent));
        let chord = 4.0 * v_box / s_box;
        if rate.level == VdbRateLevel::Global {
            let s = Stat {
                bound: Node {
                    max: self.global_max,
                    min: 0.0,
                    child: LEAF,
                },
                ms: self.global_ms,
            };
            let r = rate_of(&s, rate.k, rate.min_share) as f64;
            let (x, collisions) = if r > 0.0 {
                (chord * h * s.ms / r, chord * h * r)
            } else {
                (0.0, 0.0)
            };
            return (
                ESTIMATE_COST + collisions + RATE_SEGMENT_COST + RATE_VISIT_COST,
                x.exp_m1(),
            );
        }
        let (mut x, mut collisions, mut segments, mut visits) = (0.0, 0.0, 0.0, 0.0);
        self.for_each(rate.level, |s, corner, edge, walked| {
            let e = self.clipped(corner, edge);
            let hit = surface(e) / s_box;
            if !(hit > 0.0) {
                return;
            }
            visits += hit;
            if !walked {
                return;
            }
            let r = rate_of(s, rate.k, rate.min_share) as f64;
            if r > 0.0 {
                let v = e[0] * e[1] * e[2] / v_box;
                x += v * s.ms / r;
                collisions += v * r;
                segments += hit;
            }
        });
        let l = chord * h;
        (
            ESTIMATE_COST
                + l * collisions
                + RATE_SEGMENT_COST * segments
                + RATE_VISIT_COST * visits,
            (l * x).exp_m1(),
        )
    }

    /// The model's choice (see the [module](self)): the cheapest candidate within
    /// [`EFFICIENCY_SHARE`] of the best efficiency, the floor [`VdbRate::DEFAULT_MIN_SHARE`].
    pub(super) fn choose(&self, h: f64) -> VdbRate {
        let mut candidates = Vec::new();
        for level in [
            VdbRateLevel::Global,
            VdbRateLevel::Region,
            VdbRateLevel::Quad,
            VdbRateLevel::Leaf,
        ] {
            for k in FACTORS {
                let rate = VdbRate {
                    level,
                    k,
                    min_share: VdbRate::DEFAULT_MIN_SHARE,
                };
                let (cost, var) = self.model(&rate, h);
                // A zero variance (vacuum) is the best there is.
                let efficiency = if var > 0.0 {
                    1.0 / (var * cost)
                } else {
                    f64::INFINITY
                };
                candidates.push((rate, cost, efficiency));
            }
        }
        let best = candidates.iter().map(|c| c.2).fold(0.0, f64::max);
        let mut pick = candidates[0];
        let mut found = false;
        for c in candidates {
            let good = if best.is_finite() {
                c.2 >= EFFICIENCY_SHARE * best
            } else {
                c.2 == best
            };
            if good && (!found || c.1 < pick.1) {
                pick = c;
                found = true;
            }
        }
        pick.0
    }

    /// The rate structure for `rate`, walked as the tree's bounds are (coalescing
    /// neighbours where the optical depth a merge adds is at most what the segments it
    /// removes cost: a merged rate is the larger, still a rate).
    pub(super) fn hierarchy(&self, grid: &VdbGrid, rate: &VdbRate) -> Hierarchy {
        let node = |s: &Stat, child: u32| Node {
            max: rate_of(s, rate.k, rate.min_share),
            min: 0.0,
            child,
        };
        if rate.level == VdbRateLevel::Global {
            let s = Stat {
                bound: Node {
                    max: self.global_max,
                    min: 0.0,
                    child: LEAF,
                },
                ms: self.global_ms,
            };
            return Hierarchy::single(grid, self.lo, self.hi, node(&s, LEAF));
        }
        let mut levels: [Vec<Node>; 3] = Default::default();
        for region in &self.regions {
            let children = match (&region.children, rate.level) {
                (Some(ch), VdbRateLevel::Quad | VdbRateLevel::Leaf)
                    if region.stat.bound.max > 0.0 =>
                {
                    ch
                }
                _ => {
                    levels[0].push(node(&region.stat, LEAF));
                    continue;
                }
            };
            levels[0].push(node(&region.stat, levels[1].len() as u32));
            let (quads, blocks) = children;
            for (quad, kids) in quads.iter().zip(blocks.chunks(64)) {
                if rate.level == VdbRateLevel::Quad || !(quad.bound.max > 0.0) {
                    levels[1].push(node(quad, LEAF));
                } else {
                    levels[1].push(node(quad, levels[2].len() as u32));
                    levels[2].extend(kids.iter().map(|b| node(b, LEAF)));
                }
            }
        }
        Hierarchy::regions(grid, self.lo, self.hi, self.origin, self.dims, levels)
    }
}
