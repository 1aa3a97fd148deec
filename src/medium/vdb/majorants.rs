//! The majorants of a [`VdbGrid`]: bounds per node of its tree (or of a fixed grid, or one
//! global bound), walked along a ray by a hierarchical DDA.

use super::VdbGrid;
use super::tree::{CONST, EDGE, Slot, TABLE_LEN, Tree};
use crate::Ray;
use crate::medium::MajorantSegment;
use std::fmt;
use std::iter::FusedIterator;

/// Which bounds a [`VdbGrid`] walks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VdbMajorantKind {
    /// The tree's nodes (the default): leaves (`8^3` voxels), quads (`32^3`, a level of the
    /// walk only, `4^3` leaves), regions (a lower internal node's `128^3`) and upper nodes
    /// (`4096^3`, also the root's tiles), each bounded by the largest and smallest voxel its
    /// points can interpolate: the node's voxels, the first layer of its `+` neighbours that
    /// the trilinear stencil reaches, and one more layer on every side, so that a point that
    /// rounding puts a hair outside the node is bounded too. Where the voxels of that
    /// footprint are all equal the segment's majorant equals its control (a constant
    /// region); elsewhere the maximum is rounded up by 16 ulps, as
    /// [`VoxelGrid`](crate::VoxelGrid)'s.
    ///
    /// The walk starts from the regions over the grid's content when they are at most
    /// `32^3` (an upper node's worth), from the upper nodes otherwise, and descends into a
    /// node's children only where that pays, by a rule on the expected cost of a walk in
    /// lookups: a random ray through a node of edge `E` (index units) crosses a chord of
    /// mean length `2 E / 3` and, on average, `E / e` children of edge `e` (Cauchy's
    /// formulas for isotropic chords of a cube), so refining saves `(mubar -
    /// mean(mubar_child)) 2 E h / 3` tentative collisions (`h` the voxel size) for `E / e -
    /// 1` extra segments; the node is refined when the saving exceeds their cost at
    /// `C = 2` tentative collisions a segment, as measured on the `512^3` cloud
    /// (`taskset -c 1 cargo run --release --example vdb_cloud -- --costs`): a segment
    /// costs the trackers 0.3 to 1.0 tentative collisions (the flight that overshoots
    /// it, the restart), a node of the walk 0.3 to 0.6 (about 40 ns against 65 to 150 ns a
    /// collision), and a segment takes 1.6 to 3 nodes. Empty and constant nodes are
    /// never refined, so empty space is crossed in one step per node. A grid spread over
    /// more than `2^21` upper nodes (or whose top is hashed) gets one global bound instead.
    Tree,
    /// A fixed grid of `n^3` cells over the grid's content (pbrt-v4's `NanoVDBMedium` uses
    /// 64), each bounded by the voxels its index box reaches, widened by one voxel on every
    /// side; walked by a 3D DDA.
    Grid(usize),
    /// One bound over the grid's content, the largest and smallest voxel (Mitsuba 3's
    /// `heterogeneous` medium).
    Global,
}

/// The cost of a segment, in tentative collisions, in the refinement rule of [`VdbMajorantKind::Tree`]
/// (see there for the measurement).
const SEGMENT_COST: f64 = 2.0;

/// The factor by which a non-constant node's maximum is rounded up (see
/// [`VoxelGrid`](crate::VoxelGrid)'s notes: the seven lerps can round past their operands).
const ROUND_UP: f32 = 1.0 + 16.0 * f32::EPSILON;

/// No children.
const LEAF: u32 = u32::MAX;

/// A node's bounds and its children.
#[derive(Clone, Copy, Debug)]
struct Node {
    max: f32,
    min: f32,
    /// The index of the first child in the next level, or [`LEAF`].
    child: u32,
}

impl Node {
    fn of((max, min): (f32, f32)) -> Node {
        let max = if max > min {
            (max * ROUND_UP).min(f32::MAX)
        } else {
            max
        };
        Node {
            max,
            min,
            child: LEAF,
        }
    }
}

fn combine(a: (f32, f32), b: (f32, f32)) -> (f32, f32) {
    (a.0.max(b.0), a.1.min(b.1))
}

/// The levels below the top: the children's grid per axis and edge in voxels.
const CHILDREN: [(u32, f64); 3] = [(32, 128.0), (4, 32.0), (4, 8.0)];

/// The levels: the top grid and [`CHILDREN`].
const DEPTH: usize = 4;

/// The bounds and the structure walked.
#[derive(Clone, Debug)]
pub(super) struct Hierarchy {
    pub kind: VdbMajorantKind,
    /// The walked box in index space, `[lo, hi)`: every point outside it reads the
    /// background.
    lo: [f64; 3],
    hi: [f64; 3],
    /// The top grid: its first corner, cell size and cells per axis.
    origin: [f64; 3],
    size: [f64; 3],
    dims: [usize; 3],
    /// The nodes, top level first, `z` fastest within each block of siblings.
    levels: [Vec<Node>; DEPTH],
    /// The levels of [`CHILDREN`] above the top grid: 0 when it is the upper nodes, 1 when
    /// it is the regions.
    skip: usize,
    background: f32,
}

impl Hierarchy {
    /// No nodes (a placeholder while the grid is built).
    pub fn empty() -> Hierarchy {
        Hierarchy {
            kind: VdbMajorantKind::Global,
            lo: [0.0; 3],
            hi: [0.0; 3],
            origin: [0.0; 3],
            size: [1.0; 3],
            dims: [0; 3],
            levels: Default::default(),
            skip: 0,
            background: 0.0,
        }
    }

    pub fn heap_bytes(&self) -> usize {
        self.levels
            .iter()
            .map(|l| l.capacity() * size_of::<Node>())
            .sum()
    }

    /// The bounds of `kind` over `grid`.
    pub fn build(grid: &VdbGrid, kind: VdbMajorantKind) -> Hierarchy {
        let tree = &grid.tree;
        let mut h = Hierarchy {
            kind,
            background: grid.background,
            ..Hierarchy::empty()
        };
        let Some((lo, hi)) = tree.content else {
            return h;
        };
        h.lo = lo.map(|c| c as f64);
        h.hi = hi.map(|c| (c + 1) as f64);
        let extent = [0, 1, 2].map(|a| h.hi[a] - h.lo[a]);
        let global = |h: &mut Hierarchy| {
            h.kind = VdbMajorantKind::Global;
            h.origin = h.lo;
            h.size = extent;
            h.dims = [1; 3];
            h.levels[0] = vec![Node::of(tree.box_bounds(lo, hi))];
        };
        match kind {
            VdbMajorantKind::Global => global(&mut h),
            VdbMajorantKind::Grid(n) => {
                h.origin = h.lo;
                h.size = extent.map(|e| e / n as f64);
                h.dims = [n; 3];
                let mut nodes = Vec::with_capacity(n * n * n);
                for x in 0..n {
                    for y in 0..n {
                        for z in 0..n {
                            let c = [x, y, z];
                            let a = [0, 1, 2].map(|a| {
                                (h.origin[a] + c[a] as f64 * h.size[a]).floor() as i64 - 1
                            });
                            let b = [0, 1, 2].map(|a| {
                                (h.origin[a] + (c[a] + 1) as f64 * h.size[a]).ceil() as i64 + 1
                            });
                            nodes.push(Node::of(tree.box_bounds(a, b)));
                        }
                    }
                }
                h.levels[0] = nodes;
            }
            VdbMajorantKind::Tree => {
                let voxel = grid.voxel_size().iter().map(|s| s.abs().ln()).sum::<f64>() / 3.0;
                let h_len = voxel.exp();
                let first = lo.map(|c| c.div_euclid(128));
                let dims = [0, 1, 2].map(|a| (hi[a].div_euclid(128) - first[a] + 1) as usize);
                if dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]) <= 1 << 15 {
                    h.origin = first.map(|c| (c * 128) as f64);
                    h.size = [128.0; 3];
                    h.dims = dims;
                    h.skip = 1;
                    build_regions(&mut h, tree, first, h_len);
                    return h;
                }
                let top = lo.map(|c| c.div_euclid(4096));
                let dims = [0, 1, 2].map(|a| (hi[a].div_euclid(4096) - top[a] + 1) as usize);
                let count = dims[0].saturating_mul(dims[1]).saturating_mul(dims[2]);
                if count > 1 << 21 || !matches!(tree.top, super::tree::Top::Dense { .. }) {
                    global(&mut h);
                    return h;
                }
                h.origin = top.map(|c| (c * 4096) as f64);
                h.size = [4096.0; 3];
                h.dims = dims;
                build_tree(&mut h, tree, top, h_len);
            }
        }
        h
    }
}

/// The refinement rule of [`VdbMajorantKind::Tree`]: refine a node of edge `edge` (index
/// units) into children of edge `child_edge` when the tentative collisions a random ray
/// saves, `(mubar - mean(mubar_child))` times the node's mean chord `2 edge h / 3`, exceed
/// the cost of the extra segments it crosses, `edge / child_edge - 1` on average (Cauchy's
/// formulas for isotropic chords of a cube), at [`SEGMENT_COST`] lookups each.
fn refine(node: &Node, children: &[Node], edge: f64, child_edge: f64, h: f64) -> bool {
    if !(node.max > node.min) {
        return false;
    }
    let mean = children.iter().map(|c| c.max as f64).sum::<f64>() / children.len() as f64;
    (node.max as f64 - mean) * (2.0 / 3.0) * edge * h > (edge / child_edge - 1.0) * SEGMENT_COST
}

/// The bounds of a node over its children's.
fn over(children: &[Node]) -> Node {
    let mut bounds = (f32::NEG_INFINITY, f32::INFINITY);
    for c in children {
        bounds = combine(bounds, (c.max, c.min));
    }
    // The children's maxima are already rounded up; the node's is their largest.
    Node {
        max: bounds.0,
        min: bounds.1,
        child: LEAF,
    }
}

/// The bounds of the blocks of region `r` (global region coordinates, slot `s`), in the
/// order of the walk: quad by quad (`4^3` blocks of 32 voxels), each quad's blocks `z`
/// fastest.
fn region_blocks(tree: &Tree, r: [i64; 3], s: u32) -> Vec<Node> {
    let mut blocks = Vec::with_capacity(TABLE_LEN);
    for q in 0..64i64 {
        for k in 0..64i64 {
            let local = [
                (q >> 4) * 4 + (k >> 4),
                (q >> 2 & 3) * 4 + (k >> 2 & 3),
                (q & 3) * 4 + (k & 3),
            ];
            let b = [0, 1, 2].map(|a| (r[a] << 4) + local[a]);
            // A constant block is bounded by its value alone when every neighbour holds the
            // same value: the `+` ones its cells' stencils reach, and the `-` ones that a
            // point rounded a hair outside the block reads.
            let inner = local.iter().all(|&c| (1..15).contains(&c));
            let bb = match tree.block(b) {
                // Inside a constant region every neighbour is the region's.
                Slot::Const(v, _) if s & CONST != 0 && inner => (v, v),
                Slot::Const(v, _)
                    if (0..27).all(|n| {
                        let d = [n / 9 - 1, n / 3 % 3 - 1, n % 3 - 1];
                        matches!(
                            tree.block([b[0] + d[0], b[1] + d[1], b[2] + d[2]]),
                            Slot::Const(w, _) if w.to_bits() == v.to_bits()
                        )
                    }) =>
                {
                    (v, v)
                }
                _ => tree.box_bounds(b.map(|c| (c << 3) - 1), b.map(|c| (c << 3) + 9)),
            };
            blocks.push(Node::of(bb));
        }
    }
    blocks
}

/// A region's bounds, with its quads and their blocks unless it is uniform.
type RegionNodes = (Node, Option<(Vec<Node>, Vec<Node>)>);

/// The bounds of region `r` (global region coordinates).
fn region_nodes(tree: &Tree, r: [i64; 3]) -> RegionNodes {
    let s = tree.region_slot(r);
    if s & CONST != 0 {
        let uniform = (0..27).all(|n| {
            let d = [n / 9 - 1, n / 3 % 3 - 1, n % 3 - 1];
            tree.region_slot([r[0] + d[0], r[1] + d[1], r[2] + d[2]]) & !EDGE == s & !EDGE
        });
        if uniform {
            let v = tree.consts[(s & !(CONST | EDGE)) as usize];
            return (Node::of((v, v)), None);
        }
        // A constant region next to a different neighbour: its blocks too, so that the
        // walk can refine it down to the layer the neighbour's voxels reach.
    }
    let blocks = region_blocks(tree, r, s);
    let quads: Vec<Node> = blocks.chunks(64).map(over).collect();
    (over(&quads), Some((quads, blocks)))
}

/// Append region `(node, children)` to the levels below the top, its quads and their
/// blocks where [`refine`] says so; `levels[0]` is the regions' level.
fn attach(levels: &mut [Vec<Node>], (mut r, children): RegionNodes, h_len: f64) {
    let (e_region, e_quad, e_block) = (CHILDREN[0].1, CHILDREN[1].1, CHILDREN[2].1);
    if let Some((mut quads, blocks)) = children
        && refine(&r, &quads, e_region, e_quad, h_len)
    {
        for (q, kids) in quads.iter_mut().zip(blocks.chunks(64)) {
            if refine(q, kids, e_quad, e_block, h_len) {
                q.child = levels[2].len() as u32;
                levels[2].extend_from_slice(kids);
            }
        }
        r.child = levels[1].len() as u32;
        levels[1].extend_from_slice(&quads);
    }
    levels[0].push(r);
}

/// The tree's nodes when the grid's content spans more regions than an upper node holds:
/// for every upper node of the top grid its regions, for every region that holds a table
/// (or is constant next to a different neighbour) its quads and their blocks, kept where
/// [`refine`] says so.
fn build_tree(h: &mut Hierarchy, tree: &Tree, top: [i64; 3], h_len: f64) {
    let [dx, dy, dz] = h.dims;
    let mut tops = Vec::with_capacity(dx * dy * dz);
    let mut below: [Vec<Node>; 3] = Default::default();
    for x in 0..dx as i64 {
        for y in 0..dy as i64 {
            for z in 0..dz as i64 {
                let u = [top[0] + x, top[1] + y, top[2] + z];
                let mut regions: Vec<RegionNodes> = Vec::with_capacity(32768);
                for rx in 0..32 {
                    for ry in 0..32 {
                        for rz in 0..32 {
                            regions.push(region_nodes(
                                tree,
                                [(u[0] << 5) + rx, (u[1] << 5) + ry, (u[2] << 5) + rz],
                            ));
                        }
                    }
                }
                let nodes: Vec<Node> = regions.iter().map(|r| r.0).collect();
                let mut node = over(&nodes);
                if refine(&node, &nodes, 4096.0, CHILDREN[0].1, h_len) {
                    node.child = below[0].len() as u32;
                    for r in regions {
                        attach(&mut below, r, h_len);
                    }
                }
                tops.push(node);
            }
        }
    }
    let [regions, quads, blocks] = below;
    h.levels = [tops, regions, quads, blocks];
}

/// The tree's nodes when the content spans at most an upper node's worth of regions: the
/// regions over the content are the top grid (no upper node to step through), each with
/// its quads and blocks where [`refine`] says so.
fn build_regions(h: &mut Hierarchy, tree: &Tree, first: [i64; 3], h_len: f64) {
    let [dx, dy, dz] = h.dims;
    let mut levels: [Vec<Node>; 3] = Default::default();
    for x in 0..dx as i64 {
        for y in 0..dy as i64 {
            for z in 0..dz as i64 {
                attach(
                    &mut levels,
                    region_nodes(tree, [first[0] + x, first[1] + y, first[2] + z]),
                    h_len,
                );
            }
        }
    }
    let [regions, quads, blocks] = levels;
    h.levels = [regions, quads, blocks, Vec::new()];
}

/// One level's DDA over a grid of cells.
#[derive(Clone, Copy, Debug, Default)]
struct Frame {
    level: u32,
    /// The index of the grid's first node in its level.
    base: u32,
    dims: [u32; 3],
    cell: [u32; 3],
    /// A bound on the steps left, independent of the arithmetic.
    steps: u32,
    origin: [f64; 3],
    size: [f64; 3],
    /// Where the ray leaves the current cell across each axis.
    next: [f64; 3],
    t: f64,
    end: f64,
}

/// What a frame's step stopped at: the node's index in its level, its cell in the frame,
/// and its stretch of `t`.
struct Stop {
    index: usize,
    cell: [u32; 3],
    t0: f64,
    t1: f64,
}

/// The majorant segments of a [`VdbGrid`] along a ray: one per node the hierarchical DDA
/// stops at (consecutive nodes of equal bounds merged, empty ones skipped), in increasing
/// `t`, over the ray's passage through the grid's content clipped to `[0, t_max]`, and the
/// background's segments before and after it when the background is not 0.
///
/// Each segment carries its node's largest voxel as `majorant`, its smallest as `control`,
/// and their difference as `residual`. The walk allocates nothing; each level's DDA ends
/// after at most as many steps as its grid has cells along the three axes.
#[derive(Clone)]
pub struct VdbMajorants<'a> {
    h: &'a Hierarchy,
    o: [f64; 3],
    d: [f64; 3],
    inv: [f64; 3],
    frames: [Frame; DEPTH],
    depth: usize,
    pending: Option<MajorantSegment>,
    tail: Option<MajorantSegment>,
    /// The nodes the DDA has stepped through so far (for the cost measurements).
    visited: u32,
}

impl<'a> VdbMajorants<'a> {
    pub(super) fn new(grid: &'a VdbGrid, ray: &Ray, t_max: f32) -> VdbMajorants<'a> {
        let h = &grid.majorants;
        let (o, d) = grid.index_ray(ray);
        let inv = d.map(|x| {
            if x != 0.0 && (1.0 / x).is_finite() {
                1.0 / x
            } else {
                0.0
            }
        });
        let mut walk = VdbMajorants {
            h,
            o,
            d,
            inv,
            frames: [Frame::default(); DEPTH],
            depth: 0,
            pending: None,
            tail: None,
            visited: 0,
        };
        if !(t_max >= 0.0) {
            return walk;
        }
        let bg = |a: f32, b: f32| {
            (h.background > 0.0 && b > a).then(|| {
                MajorantSegment::new(a, b, h.background)
                    .with_control(h.background)
                    .with_residual(0.0)
            })
        };
        // The slab test in index space.
        let (mut t0, mut t1) = (0.0f64, t_max as f64);
        for a in 0..3 {
            if inv[a] == 0.0 {
                if !(o[a] >= h.lo[a] && o[a] < h.hi[a]) {
                    t1 = -1.0;
                }
                continue;
            }
            let (p, q) = ((h.lo[a] - o[a]) * inv[a], (h.hi[a] - o[a]) * inv[a]);
            t0 = t0.max(p.min(q));
            t1 = t1.min(p.max(q));
        }
        if !(t0 < t1) || h.levels[0].is_empty() {
            walk.pending = bg(0.0, t_max);
            return walk;
        }
        let (s0, s1) = (t0 as f32, t1 as f32);
        walk.pending = bg(0.0, s0);
        walk.tail = bg(s1, t_max);
        walk.push(0, 0, h.dims.map(|n| n as u32), h.origin, h.size, t0, t1);
        walk
    }

    /// Start the DDA of a grid of `dims` cells of `size` from `origin` over `[t0, t1]`.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn push(
        &mut self,
        level: u32,
        base: u32,
        dims: [u32; 3],
        origin: [f64; 3],
        size: [f64; 3],
        t0: f64,
        t1: f64,
    ) {
        let mut f = Frame {
            level,
            base,
            dims,
            origin,
            size,
            t: t0,
            end: t1,
            steps: dims[0] + dims[1] + dims[2] + 3,
            ..Frame::default()
        };
        // The cell at the middle of the first step is safer than at its end, but the entry
        // point rounds into a neighbour by at most an ulp: clamp, and the first crossing
        // then comes at once. (For `c >= 0` truncation is the floor; NaN goes to 0.)
        for a in 0..3 {
            let p = self.o[a] + self.d[a] * t0;
            let c = (p - origin[a]) / size[a];
            f.cell[a] = if c >= 0.0 {
                (c as u32).min(dims[a] - 1)
            } else {
                0
            };
        }
        for a in 0..3 {
            f.next[a] = self.crossing(&f, a);
        }
        self.frames[self.depth] = f;
        self.depth += 1;
    }

    #[inline]
    fn crossing(&self, f: &Frame, a: usize) -> f64 {
        crossing(self.o[a], self.d[a], self.inv[a], f, a)
    }

    /// The next node of the innermost frame; `None` when the frame is done. Advances the
    /// frame in place.
    #[inline(always)]
    fn step(&mut self) -> Option<Stop> {
        let (o, d, inv) = (self.o, self.d, self.inv);
        let f = &mut self.frames[self.depth - 1];
        if !(f.t < f.end) || f.steps == 0 {
            return None;
        }
        self.visited += 1;
        let [x, y, z] = f.next;
        let axis = if x <= y && x <= z {
            0
        } else if y <= z {
            1
        } else {
            2
        };
        let cell = f.cell;
        let index = f.base as usize
            + (cell[0] as usize * f.dims[1] as usize + cell[1] as usize) * f.dims[2] as usize
            + cell[2] as usize;
        let t0 = f.t;
        f.steps -= 1;
        if f.next[axis] >= f.end {
            f.t = f.end;
        } else {
            f.t = f.next[axis];
            if d[axis] > 0.0 {
                f.cell[axis] += 1;
            } else {
                f.cell[axis] -= 1;
            }
            f.next[axis] = crossing(o[axis], d[axis], inv[axis], f, axis);
        }
        Some(Stop {
            index,
            cell,
            t0,
            t1: f.t,
        })
    }
}

/// Where a ray of origin `o`, direction `d` and `1 / d` = `inv` along axis `a` leaves frame
/// `f`'s current cell across that axis (never before `f.t`; infinity when it does not).
#[inline(always)]
fn crossing(o: f64, d: f64, inv: f64, f: &Frame, a: usize) -> f64 {
    let c = f.cell[a];
    let face = match (d > 0.0, inv == 0.0) {
        (_, true) => return f64::INFINITY,
        (true, false) if c + 1 == f.dims[a] => return f64::INFINITY,
        (false, false) if c == 0 => return f64::INFINITY,
        (true, false) => c + 1,
        (false, false) => c,
    };
    let plane = f.origin[a] + face as f64 * f.size[a];
    ((plane - o) * inv).max(f.t)
}

impl Iterator for VdbMajorants<'_> {
    type Item = MajorantSegment;

    fn next(&mut self) -> Option<MajorantSegment> {
        while self.depth > 0 {
            let Some(Stop {
                index,
                cell,
                t0,
                t1,
            }) = self.step()
            else {
                self.depth -= 1;
                continue;
            };
            if !(t1 > t0) {
                continue;
            }
            let f = &self.frames[self.depth - 1];
            let level = f.level as usize;
            let node = self.h.levels[level][index];
            if node.child != LEAF && self.depth + self.h.skip < DEPTH {
                let origin = [0, 1, 2].map(|k| f.origin[k] + cell[k] as f64 * f.size[k]);
                let (n, edge) = CHILDREN[level + self.h.skip];
                self.push(f.level + 1, node.child, [n; 3], origin, [edge; 3], t0, t1);
                continue;
            }
            if node.max == 0.0 {
                continue;
            }
            let seg = MajorantSegment {
                t_min: t0 as f32,
                t_max: t1 as f32,
                majorant: node.max,
                control: node.min,
                residual: node.max - node.min,
            };
            if let Some(out) = self.merge(seg) {
                return Some(out);
            }
        }
        if let Some(tail) = self.tail.take()
            && let Some(out) = self.merge(tail)
        {
            return Some(out);
        }
        self.pending.take()
    }
}

impl VdbMajorants<'_> {
    /// The nodes the DDA has stepped through so far, every level counted (empty nodes and
    /// nodes merged into a neighbour's segment too): the walk's cost, for the measurements
    /// of `examples/vdb_cloud.rs`.
    #[doc(hidden)]
    pub fn __nodes_visited(&self) -> u32 {
        self.visited
    }

    /// Extend the pending segment with `seg` where they touch with equal bounds; otherwise
    /// return the pending one and keep `seg`.
    #[inline]
    fn merge(&mut self, seg: MajorantSegment) -> Option<MajorantSegment> {
        if !(seg.t_max > seg.t_min) {
            return None;
        }
        match &mut self.pending {
            Some(p)
                if p.t_max == seg.t_min
                    && p.majorant == seg.majorant
                    && p.control == seg.control =>
            {
                p.t_max = seg.t_max;
                None
            }
            Some(p) => {
                let mut seg = seg;
                seg.t_min = seg.t_min.max(p.t_max);
                std::mem::replace(p, seg).into()
            }
            None => {
                self.pending = Some(seg);
                None
            }
        }
    }
}

impl FusedIterator for VdbMajorants<'_> {}

impl fmt::Debug for VdbMajorants<'_> {
    /// The walk's state, not the grid's bounds.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("VdbMajorants")
            .field("depth", &self.depth)
            .field("pending", &self.pending)
            .finish_non_exhaustive()
    }
}
