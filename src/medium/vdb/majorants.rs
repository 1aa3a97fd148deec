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
    /// tentative collisions, decided bottom-up: a random ray through a node of edge `E`
    /// (index units) crosses a chord of mean length `2 E / 3`, so walked as one bound it
    /// costs `mubar 2 E h / 3` collisions (`h` the voxel size); walked through its `r^3`
    /// children it crosses `r` of them on average (each with probability `1 / r^2`,
    /// Cauchy's formulas for isotropic chords) and each internal face with probability
    /// `1 / (3 r^2)`, and costs a visit (`C_V = 0.5` collisions: one DDA step) and the
    /// child's own best cost per child, and a segment (`C_S = 1` collision: the flight that
    /// overshoots it, the restart) per face between children of different bounds. The
    /// root, the content's box as one bound, is priced the same way against the top grid
    /// (cells clipped to the box: `S_c / S_B`, `2 A / S_B`, chords `4 V_c / S_c`), and
    /// where the tree gains nothing the grid walks one segment, as
    /// [`Global`](Self::Global) does. Along the ray, neighbouring nodes of different bounds
    /// are coalesced into one segment (the larger bound, the smaller control) while the
    /// optical depth that adds is at most `C_S` per boundary removed. The costs were
    /// measured on the `512^3` clouds of `examples/vdb_cloud.rs` (`taskset -c 1 cargo run
    /// --release --example vdb_cloud -- --costs`): a node visit 27 to 32 ns in the tree's
    /// walk, a tentative collision 36 to 130 ns, a segment 0.4 to 2.5 collisions in the
    /// trackers. Empty and
    /// constant nodes are never refined, so empty space is crossed in one step per node. A
    /// grid spread over more than `2^21` upper nodes (or whose top is hashed) gets one
    /// global bound instead.
    Tree,
    /// A fixed grid of `n^3` cells over the grid's content (pbrt-v4's `NanoVDBMedium` uses
    /// 64), each bounded by the voxels its index box reaches, widened by one voxel on every
    /// side; walked by a 3D DDA.
    Grid(usize),
    /// One bound over the grid's content, the largest and smallest voxel (Mitsuba 3's
    /// `heterogeneous` medium).
    Global,
}

/// The cost of a majorant segment to the trackers, in tentative collisions (`C_S`): the
/// flight that overshoots a segment's end and the restart in the next one. Used by the
/// refinement rule of [`VdbMajorantKind::Tree`] and by its walk's coalescing of
/// neighbouring nodes.
pub(super) const SEGMENT_COST: f64 = 1.0;

/// The cost of a node the walk steps through, in tentative collisions (`C_V`): one DDA
/// step (an empty node or one merged into its neighbour's segment costs it too). Measured
/// at 27 to 32 ns a node against 58 to 100 ns a collision on the study's clouds
/// (`vdb_cloud -- --costs`); at 0.3 the `128^3` cloud of `vdb_cloud -- --quick` was
/// refined to 10.5 nodes a ray for a bound 1.15 times tighter than the global one, and
/// lost a quarter of its delta-tracking efficiency to it.
pub(super) const VISIT_COST: f64 = 0.5;

/// The factor by which a non-constant node's maximum is rounded up (see
/// [`VoxelGrid`](crate::VoxelGrid)'s notes: the seven lerps can round past their operands).
const ROUND_UP: f32 = 1.0 + 16.0 * f32::EPSILON;

/// No children.
pub(super) const LEAF: u32 = u32::MAX;

/// A node's bounds and its children.
#[derive(Clone, Copy, Debug)]
pub(super) struct Node {
    pub max: f32,
    pub min: f32,
    /// The index of the first child in the next level, or [`LEAF`].
    pub child: u32,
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
    /// Each level's cell edge per axis and its inverse (index units).
    sizes: [[f64; 3]; DEPTH],
    inv_sizes: [[f64; 3]; DEPTH],
    /// The index map, inverted: `index = (world - translation) * inv_scale`.
    translation: [f64; 3],
    inv_scale: [f64; 3],
    /// Whether the walk coalesces neighbouring nodes of different bounds where that pays
    /// ([`VdbMajorantKind::Tree`]; the fixed grid and the global bound walk as their
    /// anchors do).
    coalesce: bool,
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
            sizes: [[1.0; 3]; DEPTH],
            inv_sizes: [[1.0; 3]; DEPTH],
            translation: [0.0; 3],
            inv_scale: [1.0; 3],
            coalesce: false,
        }
    }

    /// Fill in what the walk derives from the levels: each level's cell size, and the
    /// index map.
    fn finish(mut self, grid: &VdbGrid) -> Hierarchy {
        self.sizes[0] = self.size;
        for l in 1..DEPTH {
            let e = CHILDREN[(l - 1 + self.skip).min(CHILDREN.len() - 1)].1;
            self.sizes[l] = [e; 3];
        }
        self.inv_sizes = self.sizes.map(|s| s.map(|x| 1.0 / x));
        self.translation = grid.translation();
        self.inv_scale = grid.voxel_size().map(|s| 1.0 / s);
        self.coalesce = self.kind == VdbMajorantKind::Tree;
        self
    }

    pub fn heap_bytes(&self) -> usize {
        self.levels
            .iter()
            .map(|l| l.capacity() * size_of::<Node>())
            .sum()
    }

    /// One node over the content box `[lo, hi)` (index units): a global bound or rate.
    pub fn single(grid: &VdbGrid, lo: [f64; 3], hi: [f64; 3], node: Node) -> Hierarchy {
        let mut h = Hierarchy {
            kind: VdbMajorantKind::Global,
            background: grid.background,
            lo,
            hi,
            origin: lo,
            size: [0, 1, 2].map(|a| hi[a] - lo[a]),
            dims: [1; 3],
            ..Hierarchy::empty()
        };
        h.levels[0] = vec![node];
        h.finish(grid)
    }

    /// The regions of a top grid of `dims` cells from `origin` over the content box `[lo,
    /// hi)`, with their quads and blocks (`levels`, as the tree's walk reads them),
    /// walked and coalesced as [`VdbMajorantKind::Tree`]'s.
    pub fn regions(
        grid: &VdbGrid,
        lo: [f64; 3],
        hi: [f64; 3],
        origin: [f64; 3],
        dims: [usize; 3],
        levels: [Vec<Node>; 3],
    ) -> Hierarchy {
        let [regions, quads, blocks] = levels;
        Hierarchy {
            kind: VdbMajorantKind::Tree,
            background: grid.background,
            lo,
            hi,
            origin,
            size: [128.0; 3],
            dims,
            skip: 1,
            levels: [regions, quads, blocks, Vec::new()],
            ..Hierarchy::empty()
        }
        .finish(grid)
    }

    /// The bounds of `kind` over `grid`.
    pub fn build(grid: &VdbGrid, kind: VdbMajorantKind) -> Hierarchy {
        Hierarchy::build_levels(grid, kind).finish(grid)
    }

    fn build_levels(grid: &VdbGrid, kind: VdbMajorantKind) -> Hierarchy {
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
            h.skip = 0;
            h.levels = Default::default();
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
                    let bests = build_regions(&mut h, tree, first, h_len);
                    if !h.root_pays(&bests, h_len) {
                        global(&mut h);
                        h.kind = VdbMajorantKind::Tree;
                    }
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
                let bests = build_tree(&mut h, tree, top, h_len);
                if !h.root_pays(&bests, h_len) {
                    global(&mut h);
                    h.kind = VdbMajorantKind::Tree;
                }
            }
        }
        h
    }
}

impl Hierarchy {
    /// Whether walking the top grid beats one bound over the whole content (the root, left
    /// unrefined) for a random chord of the content box `B`, by the costs of [`choose`]: a
    /// chord of `B` crosses top cell `c` (clipped to the box) with probability `S_c / S_B`
    /// and an internal face of area `A` with probability `2 A / S_B` (Cauchy–Crofton), and
    /// a cell's mean chord is `4 V_c / S_c`; a crossed cell costs a visit and its own best
    /// cost `bests[c]` (computed for the whole cell, scaled by the chord of its clipped
    /// part), a crossed face between cells of different bounds a segment.
    fn root_pays(&self, bests: &[f64], h: f64) -> bool {
        let nodes = &self.levels[0];
        let Some(root) = nodes.iter().copied().reduce(|a, b| Node {
            max: a.max.max(b.max),
            min: a.min.min(b.min),
            child: LEAF,
        }) else {
            return false;
        };
        let surface = |e: [f64; 3]| 2.0 * (e[0] * e[1] + e[1] * e[2] + e[2] * e[0]);
        let extent = [0, 1, 2].map(|a| self.hi[a] - self.lo[a]);
        let (s_box, v_box) = (surface(extent), extent[0] * extent[1] * extent[2]);
        if !(s_box > 0.0) || !(root.max > root.min) {
            return false;
        }
        let flat = flat_cost(&root, 4.0 * v_box / s_box * h);
        let [dx, dy, dz] = self.dims;
        let full = 2.0 * self.size[0].max(self.size[1]).max(self.size[2]) / 3.0 * h;
        // A cell's extents clipped to the box.
        let clipped = |c: [usize; 3]| {
            [0, 1, 2].map(|a| {
                let lo = self.origin[a] + c[a] as f64 * self.size[a];
                ((lo + self.size[a]).min(self.hi[a]) - lo.max(self.lo[a])).max(0.0)
            })
        };
        let stride = [dy * dz, dz, 1];
        let mut refined = 0.0;
        for x in 0..dx {
            for y in 0..dy {
                for z in 0..dz {
                    let c = [x, y, z];
                    let i = x * stride[0] + y * stride[1] + z;
                    let e = clipped(c);
                    let s = surface(e);
                    if !(s > 0.0) {
                        continue;
                    }
                    let chord = 4.0 * e[0] * e[1] * e[2] / s * h;
                    let own = flat_cost(&nodes[i], chord).min(bests[i] * chord / full);
                    refined += s / s_box * (VISIT_COST + own);
                    for a in 0..3 {
                        if c[a] + 1 < self.dims[a] && differ(&nodes[i], &nodes[i + stride[a]]) {
                            let area = e[(a + 1) % 3] * e[(a + 2) % 3];
                            refined += SEGMENT_COST * 2.0 * area / s_box;
                        }
                    }
                }
            }
        }
        refined < flat
    }
}

/// Whether the walk starts a new segment between two neighbouring nodes: their bounds
/// differ, or either is refined (its children's bounds may).
fn differ(a: &Node, b: &Node) -> bool {
    a.max != b.max || a.min != b.min || a.child != LEAF || b.child != LEAF
}

/// The internal faces of a grid of `n^3` children (`z` fastest) across which the walk
/// starts a new segment ([`differ`]).
fn differing_faces(children: &[Node], n: usize) -> f64 {
    let mut count = 0usize;
    for x in 0..n {
        for y in 0..n {
            for z in 0..n {
                let i = (x * n + y) * n + z;
                let c = [x, y, z];
                for (a, step) in [n * n, n, 1].into_iter().enumerate() {
                    if c[a] + 1 < n && differ(&children[i], &children[i + step]) {
                        count += 1;
                    }
                }
            }
        }
    }
    count as f64
}

/// The tentative collisions of a random chord of mean length `chord` (world units) through
/// a node walked at its bound.
fn flat_cost(node: &Node, chord: f64) -> f64 {
    chord * node.max as f64
}

/// The refinement rule of [`VdbMajorantKind::Tree`], bottom-up, in tentative collisions
/// per random chord through a node of edge `edge` (index units; `h` the voxel size, world
/// units): walked as one bound, [`flat_cost`] at its mean chord `2 edge h / 3`; walked
/// through its `ratio^3` children, a visit ([`VISIT_COST`]) and the child's own best cost
/// for each child the chord crosses (child `c` is hit with probability `S_c / S = 1 /
/// ratio^2`: `ratio` children on average, Cauchy's formulas for isotropic chords), and a
/// segment ([`SEGMENT_COST`]) for each internal face it crosses between children that
/// [`differ`] (each face with probability `2 A / S = 1 / (3 ratio^2)`; `faces` of them).
/// `mean_child` is the children's mean best cost. Returns the smaller cost and whether it
/// is the refined one; a constant node is never refined.
fn choose(node: &Node, edge: f64, h: f64, mean_child: f64, ratio: f64, faces: f64) -> (f64, bool) {
    let flat = flat_cost(node, 2.0 * edge / 3.0 * h);
    if !(node.max > node.min) {
        return (flat, false);
    }
    let refined = ratio * (VISIT_COST + mean_child) + SEGMENT_COST * faces / (3.0 * ratio * ratio);
    if refined < flat {
        (refined, true)
    } else {
        (flat, false)
    }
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
pub(super) type RegionNodes = (Node, Option<(Vec<Node>, Vec<Node>)>);

/// The bounds of region `r` (global region coordinates).
pub(super) fn region_nodes(tree: &Tree, r: [i64; 3]) -> RegionNodes {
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
/// blocks where [`choose`] says so; `levels[0]` is the regions' level. Returns the region's
/// best cost.
fn attach(levels: &mut [Vec<Node>], (mut r, children): RegionNodes, h: f64) -> f64 {
    let (e_region, e_quad, e_block) = (CHILDREN[0].1, CHILDREN[1].1, CHILDREN[2].1);
    let Some((mut quads, blocks)) = children else {
        levels[0].push(r);
        return flat_cost(&r, 2.0 * e_region / 3.0 * h);
    };
    let mut quad_best = [0.0; 64];
    let mut refined = [false; 64];
    for ((best, refine), (q, kids)) in quad_best
        .iter_mut()
        .zip(refined.iter_mut())
        .zip(quads.iter_mut().zip(blocks.chunks(64)))
    {
        let chord = 2.0 * e_block / 3.0 * h;
        let mean = kids.iter().map(|b| flat_cost(b, chord)).sum::<f64>() / kids.len() as f64;
        let faces = differing_faces(kids, 4);
        (*best, *refine) = choose(q, e_quad, h, mean, e_quad / e_block, faces);
        // Marked for the region's face count; the index is set below.
        if *refine {
            q.child = 0;
        }
    }
    let mean = quad_best.iter().sum::<f64>() / quad_best.len() as f64;
    let faces = differing_faces(&quads, 4);
    let (best, refine) = choose(&r, e_region, h, mean, e_region / e_quad, faces);
    if refine {
        for ((q, kids), refine) in quads.iter_mut().zip(blocks.chunks(64)).zip(refined) {
            if refine {
                q.child = levels[2].len() as u32;
                levels[2].extend_from_slice(kids);
            }
        }
        r.child = levels[1].len() as u32;
        levels[1].extend_from_slice(&quads);
    }
    levels[0].push(r);
    best
}

/// The tree's nodes when the grid's content spans more regions than an upper node holds:
/// for every upper node of the top grid its regions, for every region that holds a table
/// (or is constant next to a different neighbour) its quads and their blocks, kept where
/// [`choose`] says so. Returns each upper node's best cost.
fn build_tree(h: &mut Hierarchy, tree: &Tree, top: [i64; 3], h_len: f64) -> Vec<f64> {
    let [dx, dy, dz] = h.dims;
    let mut tops = Vec::with_capacity(dx * dy * dz);
    let mut bests = Vec::with_capacity(dx * dy * dz);
    let mut below: [Vec<Node>; 3] = Default::default();
    for x in 0..dx as i64 {
        for y in 0..dy as i64 {
            for z in 0..dz as i64 {
                let u = [top[0] + x, top[1] + y, top[2] + z];
                let lens = below.each_ref().map(Vec::len);
                let first = lens[0];
                let mut mean = 0.0;
                for rx in 0..32 {
                    for ry in 0..32 {
                        for rz in 0..32 {
                            let r = [(u[0] << 5) + rx, (u[1] << 5) + ry, (u[2] << 5) + rz];
                            mean += attach(&mut below, region_nodes(tree, r), h_len);
                        }
                    }
                }
                mean /= 32768.0;
                let mut node = over(&below[0][first..]);
                let faces = differing_faces(&below[0][first..], 32);
                let ratio = 4096.0 / CHILDREN[0].1;
                let (best, refine) = choose(&node, 4096.0, h_len, mean, ratio, faces);
                if refine {
                    node.child = first as u32;
                } else {
                    for (level, len) in below.iter_mut().zip(lens) {
                        level.truncate(len);
                    }
                }
                tops.push(node);
                bests.push(best);
            }
        }
    }
    let [regions, quads, blocks] = below;
    h.levels = [tops, regions, quads, blocks];
    bests
}

/// The tree's nodes when the content spans at most an upper node's worth of regions: the
/// regions over the content are the top grid (no upper node to step through), each with
/// its quads and blocks where [`choose`] says so. Returns each region's best cost.
fn build_regions(h: &mut Hierarchy, tree: &Tree, first: [i64; 3], h_len: f64) -> Vec<f64> {
    let [dx, dy, dz] = h.dims;
    let mut levels: [Vec<Node>; 3] = Default::default();
    let mut bests = Vec::with_capacity(dx * dy * dz);
    for x in 0..dx as i64 {
        for y in 0..dy as i64 {
            for z in 0..dz as i64 {
                bests.push(attach(
                    &mut levels,
                    region_nodes(tree, [first[0] + x, first[1] + y, first[2] + z]),
                    h_len,
                ));
            }
        }
    }
    let [regions, quads, blocks] = levels;
    h.levels = [regions, quads, blocks, Vec::new()];
    bests
}

/// One level's DDA over a grid of cells (Amanatides and Woo: the crossings advance by a
/// fixed step per axis).
#[derive(Clone, Copy, Debug, Default)]
struct Frame<'a> {
    /// The grid's nodes, `z` fastest.
    nodes: &'a [Node],
    dims: [u32; 3],
    cell: [u32; 3],
    /// The last cell along each axis in the ray's direction: the frame ends there.
    stop: [u32; 3],
    /// A bound on the steps left, independent of the arithmetic.
    steps: u32,
    /// The grid's first corner.
    origin: [f64; 3],
    /// Where the ray leaves the current cell across each axis.
    next: [f64; 3],
    /// The `t` the ray takes to cross a cell along each axis.
    delta: [f64; 3],
    t: f64,
    end: f64,
}

/// What a frame's step stopped at: the node's index in its level, its cell in the frame,
/// and its stretch of `t`.
struct Stop {
    node: Node,
    cell: [u32; 3],
    t0: f64,
    t1: f64,
}

/// The majorant segments of a [`VdbGrid`] along a ray: one per node the hierarchical DDA
/// stops at (consecutive nodes of equal bounds merged, empty ones skipped; with
/// [`VdbMajorantKind::Tree`], neighbours of different bounds coalesced where the optical
/// depth the merge adds is at most what the segments it removes cost), in increasing `t`,
/// over the ray's passage through the grid's content clipped to `[0, t_max]`, and the
/// background's segments before and after it when the background is not 0.
///
/// Each segment carries its nodes' largest voxel as `majorant`, their smallest as `control`
/// (0 where it spans an empty node), and their difference as `residual`. The walk
/// allocates nothing; each level's DDA ends after at most as many steps as its grid has
/// cells along the three axes.
#[derive(Clone)]
pub struct VdbMajorants<'a> {
    h: &'a Hierarchy,
    o: [f64; 3],
    d: [f64; 3],
    inv: [f64; 3],
    /// The cell step along each axis: 1, or `-1` as a wrapping `u32`.
    dir: [u32; 3],
    frames: [Frame<'a>; DEPTH],
    depth: usize,
    pending: Option<MajorantSegment>,
    /// The pending segment's own optical depth (its nodes' bounds over their stretches)
    /// and the boundaries its merges removed: a coalescing merge may add at most
    /// [`SEGMENT_COST`] per boundary removed.
    own: f64,
    removed: f64,
    tail: Option<MajorantSegment>,
    /// The nodes the DDA has stepped through so far (for the cost measurements).
    visited: u32,
}

impl<'a> VdbMajorants<'a> {
    #[inline]
    pub(super) fn new(h: &'a Hierarchy, ray: &Ray, t_max: f32) -> VdbMajorants<'a> {
        let (ro, rd) = (ray.origin(), ray.dir());
        let o = [0, 1, 2].map(|a| (ro[a] as f64 - h.translation[a]) * h.inv_scale[a]);
        let d = [0, 1, 2].map(|a| rd[a] as f64 * h.inv_scale[a]);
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
            dir: inv.map(|x| if x < 0.0 { u32::MAX } else { 1 }),
            frames: [Frame::default(); DEPTH],
            depth: 0,
            pending: None,
            own: 0.0,
            removed: 0.0,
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
        walk.own = walk.pending.map_or(0.0, |p| depth_of(&p));
        walk.tail = bg(s1, t_max);
        walk.push(&h.levels[0], h.dims.map(|n| n as u32), h.origin, t0, t1);
        walk
    }

    /// Start the DDA of the next level's grid of `dims` cells, `nodes`, from `origin` over
    /// `[t0, t1]`.
    #[inline]
    fn push(&mut self, nodes: &'a [Node], dims: [u32; 3], origin: [f64; 3], t0: f64, t1: f64) {
        let (size, inv_size) = (self.h.sizes[self.depth], self.h.inv_sizes[self.depth]);
        let mut f = Frame {
            nodes,
            dims,
            origin,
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
            let c = (p - origin[a]) * inv_size[a];
            let cell = if c >= 0.0 {
                (c as u32).min(dims[a] - 1)
            } else {
                0
            };
            f.cell[a] = cell;
            let inv = self.inv[a];
            f.stop[a] = if inv < 0.0 { 0 } else { dims[a] - 1 };
            if inv == 0.0 {
                f.next[a] = f64::INFINITY;
            } else {
                let face = if inv > 0.0 { cell + 1 } else { cell };
                let plane = origin[a] + face as f64 * size[a];
                f.next[a] = ((plane - self.o[a]) * inv).max(t0);
                f.delta[a] = size[a] * inv.abs();
            }
        }
        self.frames[self.depth] = f;
        self.depth += 1;
    }

    /// The next node of the innermost frame; `None` when the frame is done. Advances the
    /// frame in place.
    #[inline(always)]
    fn step(&mut self) -> Option<Stop> {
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
        let index = (cell[0] as usize * f.dims[1] as usize + cell[1] as usize) * f.dims[2] as usize
            + cell[2] as usize;
        let t0 = f.t;
        f.steps -= 1;
        let go = f.next[axis];
        // At the last cell along the axis the frame ends, whatever the rounding of the
        // accumulated crossings.
        if go >= f.end || cell[axis] == f.stop[axis] {
            f.t = f.end;
        } else {
            f.t = go;
            f.cell[axis] = cell[axis].wrapping_add(self.dir[axis]);
            f.next[axis] = go + f.delta[axis];
        }
        Some(Stop {
            node: f.nodes[index],
            cell,
            t0,
            t1: f.t,
        })
    }
}

/// A segment's majorant optical depth.
#[inline(always)]
fn depth_of(s: &MajorantSegment) -> f64 {
    s.majorant as f64 * (s.t_max - s.t_min) as f64
}

impl Iterator for VdbMajorants<'_> {
    type Item = MajorantSegment;

    fn next(&mut self) -> Option<MajorantSegment> {
        while self.depth > 0 {
            let Some(Stop { node, cell, t0, t1 }) = self.step() else {
                self.depth -= 1;
                continue;
            };
            if !(t1 > t0) {
                continue;
            }
            if node.child != LEAF && self.depth + self.h.skip < DEPTH {
                let level = self.depth - 1;
                let size = self.h.sizes[level];
                let origin = self.frames[level].origin;
                let origin = [0, 1, 2].map(|k| origin[k] + cell[k] as f64 * size[k]);
                let n = CHILDREN[level + self.h.skip].0;
                let (first, len) = (node.child as usize, (n * n * n) as usize);
                let nodes = &self.h.levels[level + 1][first..first + len];
                self.push(nodes, [n; 3], origin, t0, t1);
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

    /// Extend the pending segment with `seg` where they touch with equal bounds, or (when
    /// the walk coalesces) where the optical depth the merged bound adds over both, and
    /// over the empty gap between them, is at most [`SEGMENT_COST`] per boundary the
    /// merges removed; otherwise return the pending one and keep `seg`.
    #[inline]
    fn merge(&mut self, seg: MajorantSegment) -> Option<MajorantSegment> {
        if !(seg.t_max > seg.t_min) {
            return None;
        }
        let Some(p) = &mut self.pending else {
            self.pending = Some(seg);
            self.own = depth_of(&seg);
            self.removed = 0.0;
            return None;
        };
        let touching = p.t_max == seg.t_min;
        let with = self.own + depth_of(&seg);
        if touching && p.majorant == seg.majorant && p.control == seg.control {
            p.t_max = seg.t_max;
            self.own = with;
            self.removed += 1.0;
            return None;
        }
        if self.h.coalesce {
            let hi = p.majorant.max(seg.majorant);
            // The gap between them is empty nodes (density 0).
            let lo = if touching {
                p.control.min(seg.control)
            } else {
                0.0
            };
            let extra = hi as f64 * (seg.t_max - p.t_min) as f64 - with;
            // A NaN extra (an infinite segment) never merges.
            if extra <= SEGMENT_COST * (self.removed + 1.0) {
                *p = MajorantSegment {
                    t_min: p.t_min,
                    t_max: seg.t_max,
                    majorant: hi,
                    control: lo,
                    residual: hi - lo,
                };
                self.own = with;
                self.removed += 1.0;
                return None;
            }
        }
        let mut seg = seg;
        seg.t_min = seg.t_min.max(p.t_max);
        self.own = depth_of(&seg);
        self.removed = 0.0;
        std::mem::replace(p, seg).into()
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
