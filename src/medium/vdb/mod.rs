//! Sparse volumes from OpenVDB (`.vdb`) and NanoVDB (`.nvdb`) files: [`VdbGrid`], a
//! [`Medium`] that looks its densities up in a sparse tree and walks that tree's per-node
//! bounds as its majorants, and [`ChromaticVdbGrid`], a Vec3 grid as three such channels.

mod bytes;
mod chromatic;
mod codec;
mod depth;
mod error;
mod majorants;
mod nanovdb;
mod openvdb;
mod rate;
mod raw;
mod read;
mod transform;
mod tree;

pub use chromatic::ChromaticVdbGrid;
pub use error::VdbError;
pub use majorants::{VdbMajorantKind, VdbMajorants};
pub use rate::{VdbRate, VdbRateLevel};
#[doc(hidden)]
pub use read::{
    __vdb_grid_names_for_tests, __vdb_read_for_tests, __vdb_read_vec3_for_tests, VdbReadForTests,
};

use self::majorants::Hierarchy;
use self::raw::{IndexToWorld, RawGrid, RawLeaf, RawTile};
use self::tree::{BLOCK_LEN, CONST, EDGE, TABLE_LEN, Top, Tree, VALUE, padded};
use super::{Medium, SegmentUse};
use crate::Ray;
use crate::simd::{Vec3x16, density_per_lane, gather, gather_pairs};
use fearless_simd::{
    Bytes, Select, Simd, SimdBase, SimdFloat, SimdInt, f32x16, i32x16, mask32x16, u32x16,
};
use glam::Vec3;
use std::cell::Cell;
use std::fmt;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// The identity of the next tree built (0 is no tree): the key of the last-leaf caches.
static NEXT_TREE: AtomicU64 = AtomicU64::new(1);

thread_local! {
    /// The last stored block the cached lookups of this thread read: the tree's identity,
    /// the block's packed frame coordinates and its slot. Only a cache: the slot of a
    /// block is a function of the (immutable) tree, so a lookup returns the same bits hit
    /// or miss, whatever the thread and the order of lookups.
    static LAST_LEAF: Cell<(u64, u64, u32)> = const { Cell::new((0, 0, 0)) };
}

/// A sparse grid of densities from an OpenVDB or NanoVDB file, interpolated trilinearly.
///
/// # Convention (OpenVDB's)
///
/// Voxel `(i, j, k)` holds its value at index coordinate `(i, j, k)`; the density at a
/// point is the trilinear interpolation, in index space, of the eight voxels around it
/// (OpenVDB's `BoxSampler`, NanoVDB's `SampleFromVoxels<_, 1>`, pbrt-v4's
/// `NanoVDBMedium`). Every voxel the file does not store in a leaf reads its tile's value
/// (tiles at every level are values, active or not) or the grid's background, also outside
/// the grid's bounds; inactive voxels read their stored value. World space is the file's
/// index-to-world map, a scale and a translation per axis: `world = index * voxel_size +
/// translation`. Rays are mapped to index space and keep their `t`.
///
/// # Lookups
///
/// Through a sparse tree of padded leaves, region tables and a top table (see
/// [`heap_bytes`](Self::heap_bytes) and the [layout notes](self::tree)): one top slot, one
/// table slot and eight loads at fixed offsets for a point whose cell lies in a leaf, one
/// or two slots for a point in a constant region, eight voxel descents for the thin layers
/// where a constant region touches a different neighbour. The 16-lane
/// [`density_lanes`](Medium::density_lanes) performs the same descent with gathers and
/// returns, lane for lane, bitwise what [`density`](Medium::density) returns. Both take
/// the whole descent each time rather than caching the last leaf: a per-thread cache of
/// the last leaf (sound and deterministic: it only remembers which block a key maps to)
/// was measured on the `512^3` cloud of `examples/vdb_cloud.rs` and gained nothing, even
/// with 83 % of the lookups in the leaf of the one before (`taskset -c 1 cargo run
/// --release --example vdb_cloud -- --costs`): the flat top and the region table it skips
/// are in cache, and the voxels it cannot skip are the cost.
///
/// # Precision
///
/// A point's index coordinate is computed in `f32` relative to the corner `W` of the
/// tree's frame (a multiple of 128 voxels, at most 130 voxels below the content): `(p -
/// W) / voxel_size`, with an error of a few ulps of that frame coordinate (plus the ulps
/// of `W / voxel_size`). The interpolation of the eight voxels is then exact to the `f32`
/// lerps. [`optical_depth`](Medium::optical_depth) integrates the exact field in `f64`.
///
/// # Majorants
///
/// By default ([`VdbMajorantKind::Tree`]) the tree's nodes: every leaf, quad (`32^3`
/// voxels), region (lower internal node, `128^3`) and upper node (`4096^3`) carries the
/// largest and the smallest voxel its points can interpolate, and a hierarchical DDA walks
/// them, one segment per node (equal neighbours merged), descending into a node's
/// children only where a cost rule says the tighter bounds save more lookups than their
/// extra segments cost (see [`VdbMajorantKind::Tree`]). Those bounds serve the trackers
/// that sample free flights and the controls (delta, next-flight, residual ratio tracking,
/// the marching estimators). Ratio-then-delta tracking and the clamped ratio tracking
/// ([`SegmentUse::Rate`]) sample at one global bound over the content: their variance
/// falls as the rate rises while their cost grows with it, so a loose rate is never much
/// worse, while a tight one is (`T (1 - T)` at the density itself).
///
/// Pure ratio tracking ([`SegmentUse::AnyRate`]), unbiased at any positive rate, samples
/// at a rate that need not bound: per node of one level (the content, the regions, the
/// quads or the leaves), `max(k rms, M / 16)`, `rms` the node's RMS density from its
/// voxels and `M` its bound, the level and `k` chosen by a cost model (see
/// [`VdbRate`]; Cauchy–Schwarz puts the rate that minimises `variance x collisions` in
/// proportion to the RMS density, not the maximum). Measured on the `512^3` clouds of
/// `examples/vdb_cloud.rs` (`taskset -c 1 target/release/examples/vdb_cloud --rays 1024`
/// with `--core`, `--falloff`, `--falloff --core` and nothing): 1.3 to 6.0 times as
/// efficient per second as the global bound at `k = 1` (Mitsuba 3's), 3.6 to 6.1 times
/// the tree's bounds, 0.96 to 1.25 times the global bound at its best
/// [`Loosened`](crate::Loosened) `k`; the example's notes say why no rate can gain much
/// more there. A grid whose content spans more than `32^3` regions (or with a hashed top)
/// keeps the global bound for it. [`with_ratio_rate`](Self::with_ratio_rate) sets the
/// rate, [`ratio_rate`](Self::ratio_rate) reports it, and
/// [`with_majorants`](Self::with_majorants) chooses one kind for every use, this one
/// included: a fixed grid (pbrt-v4's `64^3`), one global bound (Mitsuba 3's), or the tree
/// itself.
///
/// ```
/// use nulltrack::{Medium, Ray, Vec3, VdbGrid};
/// // One leaf at the origin whose voxels hold their x index, unit voxels.
/// let values = Box::new(std::array::from_fn(|n| (n >> 6) as f32));
/// let grid = VdbGrid::from_leaves(0.0, [1.0; 3], [0.0; 3], vec![([0, 0, 0], values)], vec![])
///     .unwrap();
/// assert_eq!(grid.density(Vec3::new(2.5, 3.0, 4.0)), 2.5);
/// assert_eq!(grid.density(Vec3::new(-3.0, 3.0, 4.0)), 0.0); // the background
/// let ray = Ray::new(Vec3::new(-5.0, 3.5, 3.5), Vec3::X).unwrap();
/// let segments: Vec<_> = grid.majorants(&ray, f32::INFINITY).collect();
/// // Over the leaf (x in [0, 8), t in [5, 13)) the bound is its largest voxel, 7.
/// assert!(segments.iter().filter(|s| s.t_max > 5.0 && s.t_min < 13.0).all(|s| s.majorant >= 7.0));
/// // Beyond the blocks next to it, no segment: empty space is skipped.
/// assert!(segments.iter().all(|s| s.t_min >= 0.0 && s.t_max <= 21.0));
/// ```
#[derive(Clone)]
pub struct VdbGrid {
    name: String,
    background: f32,
    map: IndexToWorld,
    tree: Tree,
    /// The world position of the frame's first cell, and `1 / voxel_size`, in `f32`: a
    /// point's frame coordinate is `(p - frame_world) * inv_voxel`.
    frame_world: Vec3,
    inv_voxel: Vec3,
    /// The frame's extent in cells, as `f32` (exact: at most `2^24` in the flat layout).
    frame_extent: Vec3,
    /// Whether the lanes descend with gathers: a flat top, and every array addressable with
    /// 32-bit signed offsets.
    gathers: bool,
    majorants: Hierarchy,
    /// The bound ratio-type trackers sample at (`SegmentUse::Rate`) while the majorants
    /// are the default: one global bound ([`VdbMajorantKind::Global`]); `None` once
    /// [`with_majorants`](Self::with_majorants) chose a kind, which then serves every use.
    rate: Option<Hierarchy>,
    /// Pure ratio tracking's sampling rate (`SegmentUse::AnyRate`), which need not bound:
    /// the rate per node the cost model chose ([`rate`](self::rate)), or the one
    /// [`with_ratio_rate`](Self::with_ratio_rate) set; `None` once
    /// [`with_majorants`](Self::with_majorants) chose a kind, which then serves every use,
    /// and for grids the model does not cover (more than `32^3` regions, a hashed top),
    /// where the rate is [`rate`](Self::rate)'s global bound.
    any_rate: Option<(Hierarchy, VdbRate)>,
    /// The tree's identity for the last-leaf caches (clones share the tree, so share it).
    id: u64,
}

impl VdbGrid {
    /// The grid named `density` of the `.vdb` or `.nvdb` file at `path` (told apart by its
    /// content), or else the file's only float grid.
    ///
    /// A Vec3 grid is not one density and is never taken: a file whose only grids are Vec3
    /// grids gives [`VdbError::NoFloatGrid`] (its message names [`ChromaticVdbGrid`]), and
    /// [`open_grid`](Self::open_grid) of a Vec3 grid [`VdbError::Unsupported`]. Read it with
    /// [`ChromaticVdbGrid`], whose [`channel(c)`](ChromaticVdbGrid::channel) is component `c`
    /// as a `VdbGrid`.
    pub fn open(path: impl AsRef<Path>) -> Result<VdbGrid, VdbError> {
        let bytes = std::fs::read(path)?;
        VdbGrid::from_raw(read::read_grid(&bytes, None)?)
    }

    /// The float grid named `name` of the `.vdb` or `.nvdb` file at `path`.
    pub fn open_grid(path: impl AsRef<Path>, name: &str) -> Result<VdbGrid, VdbError> {
        let bytes = std::fs::read(path)?;
        VdbGrid::from_raw(read::read_grid(&bytes, Some(name))?)
    }

    /// The names and types (as the file spells them, e.g. `Tree_float_5_4_3`) of the grids of
    /// the file at `path`.
    pub fn grid_names(path: impl AsRef<Path>) -> Result<Vec<(String, String)>, VdbError> {
        let bytes = std::fs::read(path)?;
        read::grid_names(&bytes)
    }

    /// A grid built from its nodes, as a file would hold them: `background`, the
    /// index-to-world map (`world = index * voxel_size + translation` per axis), the leaves
    /// (each its first voxel, a multiple of 8, and its `8^3` values, voxel `origin + (x, y,
    /// z)` at `x << 6 | y << 3 | z`, OpenVDB's order) and the tiles (each its first voxel,
    /// `log2` of its edge, 3, 7 or 12, and its value).
    ///
    /// Errors with [`VdbError::InvalidGrid`] on a value that is NaN, infinite or negative,
    /// nodes that are misaligned, overlap or repeat, coordinates beyond `±2^30`, and a
    /// voxel size that is zero or not finite.
    pub fn from_leaves(
        background: f32,
        voxel_size: [f64; 3],
        translation: [f64; 3],
        leaves: Vec<([i32; 3], Box<[f32; 512]>)>,
        tiles: Vec<([i32; 3], u32, f32)>,
    ) -> Result<VdbGrid, VdbError> {
        VdbGrid::from_raw(RawGrid {
            name: "density".into(),
            background,
            index_to_world: IndexToWorld {
                scale: voxel_size,
                translation,
            },
            tiles: tiles
                .into_iter()
                .map(|(origin, log2_size, value)| RawTile {
                    origin,
                    log2_size,
                    value,
                    active: true,
                })
                .collect(),
            leaves: leaves
                .into_iter()
                .map(|(origin, values)| RawLeaf { origin, values })
                .collect(),
        })
    }

    /// The medium of a grid as a reader produced it, validated (see
    /// [`from_leaves`](Self::from_leaves) for the errors).
    pub(crate) fn from_raw(grid: RawGrid) -> Result<VdbGrid, VdbError> {
        let map = grid.index_to_world;
        let bad = |reason: String| VdbError::InvalidGrid {
            grid: grid.name.clone(),
            reason,
        };
        for a in 0..3 {
            let (s, t) = (map.scale[a], map.translation[a]);
            let inv = (1.0 / s) as f32;
            if !(s.is_finite() && s != 0.0 && t.is_finite() && inv.is_finite() && inv != 0.0) {
                return Err(bad(format!(
                    "the index-to-world map (voxel size {:?}, translation {:?}) is not finite and invertible in f32",
                    map.scale, map.translation
                )));
            }
        }
        let tree = Tree::build(&grid)?;
        let frame_world = Vec3::from(
            [0, 1, 2].map(|a| (tree.origin[a] as f64 * map.scale[a] + map.translation[a]) as f32),
        );
        let frame_corner = [0, 1, 2].map(|a| {
            ((tree.origin[a] + tree.extent[a]) as f64 * map.scale[a] + map.translation[a]) as f32
        });
        if !frame_world.is_finite() || frame_corner.iter().any(|c| !c.is_finite()) {
            return Err(bad("the grid's bounds overflow f32 in world space".into()));
        }
        let fits = |len: usize| len <= i32::MAX as usize;
        let gathers = matches!(tree.top, Top::Dense { .. })
            && fits(tree.blocks.len() + BLOCK_LEN)
            && fits(tree.tables.len())
            && fits(tree.consts.len());
        let mut vdb = VdbGrid {
            name: grid.name,
            background: tree.consts[(tree.background & VALUE) as usize],
            map,
            frame_world,
            inv_voxel: Vec3::from(map.scale.map(|s| (1.0 / s) as f32)),
            frame_extent: Vec3::from(tree.extent.map(|e| e as f32)),
            gathers,
            tree,
            majorants: Hierarchy::empty(),
            rate: None,
            any_rate: None,
            id: NEXT_TREE.fetch_add(1, Ordering::Relaxed),
        };
        vdb.majorants = Hierarchy::build(&vdb, VdbMajorantKind::Tree);
        vdb.rate = Some(Hierarchy::build(&vdb, VdbMajorantKind::Global));
        if let Some(stats) = rate::Statistics::of(&vdb) {
            let choice = stats.choose(vdb.mean_voxel_size());
            vdb.any_rate = Some((stats.hierarchy(&vdb, &choice), choice));
        }
        Ok(vdb)
    }

    /// The same grid with the majorants of `kind` (see [`VdbMajorantKind`]); errors with
    /// [`VdbError::InvalidGrid`] when a grid resolution is 0 or above 1024.
    pub fn with_majorants(mut self, kind: VdbMajorantKind) -> Result<VdbGrid, VdbError> {
        if let VdbMajorantKind::Grid(n) = kind
            && !(1..=1024).contains(&n)
        {
            return Err(VdbError::InvalidGrid {
                grid: self.name.clone(),
                reason: format!("a majorant grid of {n}^3 cells (must be 1 to 1024 per axis)"),
            });
        }
        self.majorants = Hierarchy::build(&self, kind);
        self.rate = None;
        self.any_rate = None;
        Ok(self)
    }

    /// The same grid with pure ratio tracking's sampling rate ([`SegmentUse::AnyRate`]) set
    /// to `rate` instead of the cost model's choice; every other use keeps its structure.
    ///
    /// Errors with [`VdbError::InvalidGrid`] when `rate.k` is not finite and positive,
    /// `rate.min_share` not in `[0, 1]`, or the grid is one the rate structure does not
    /// cover (content over more than `32^3` regions, a hashed top).
    pub fn with_ratio_rate(mut self, rate: VdbRate) -> Result<VdbGrid, VdbError> {
        let bad = |reason: String| VdbError::InvalidGrid {
            grid: self.name.clone(),
            reason,
        };
        if !(rate.k.is_finite() && rate.k > 0.0 && (0.0..=1.0).contains(&rate.min_share)) {
            return Err(bad(format!(
                "a ratio-tracking rate with k = {} and min_share = {} (k must be finite and positive, min_share in [0, 1])",
                rate.k, rate.min_share
            )));
        }
        let Some(stats) = rate::Statistics::of(&self) else {
            return Err(bad(
                "a per-node ratio-tracking rate on a grid over more than 32^3 regions or with a hashed top"
                    .into(),
            ));
        };
        self.any_rate = Some((stats.hierarchy(&self, &rate), rate));
        Ok(self)
    }

    /// Pure ratio tracking's sampling rate ([`SegmentUse::AnyRate`]): the cost model's
    /// choice, or the one [`with_ratio_rate`](Self::with_ratio_rate) set; `None` when the
    /// majorants serve it (after [`with_majorants`](Self::with_majorants), or on a grid the
    /// rate structure does not cover, where it is the global bound).
    pub fn ratio_rate(&self) -> Option<VdbRate> {
        self.any_rate.as_ref().map(|(_, r)| *r)
    }

    /// The geometric mean of the voxel sizes (world units per index unit).
    fn mean_voxel_size(&self) -> f64 {
        (self.map.scale.iter().map(|s| s.abs().ln()).sum::<f64>() / 3.0).exp()
    }

    /// The grid's name in its file.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The value of every voxel no leaf or tile holds, also outside the grid.
    pub fn background(&self) -> f32 {
        self.background
    }

    /// The voxel size along each axis (the index-to-world scale).
    pub fn voxel_size(&self) -> [f64; 3] {
        self.map.scale
    }

    /// Where index `(0, 0, 0)` lies in world space.
    pub fn translation(&self) -> [f64; 3] {
        self.map.translation
    }

    /// The value of voxel `index`, which is also the density at index coordinate `index`.
    pub fn voxel(&self, index: [i32; 3]) -> f32 {
        self.tree.voxel(index.map(i64::from))
    }

    /// The voxels the grid's leaves and tiles cover, `[min, max]` inclusive in index
    /// coordinates; `None` for a grid with neither. Outside it every voxel reads the
    /// background.
    pub fn index_bounds(&self) -> Option<([i32; 3], [i32; 3])> {
        self.tree
            .content
            .map(|(lo, hi)| (lo.map(|c| (c + 2) as i32), hi.map(|c| (c - 2) as i32)))
    }

    /// The stored leaves.
    pub fn leaf_count(&self) -> usize {
        self.tree.blocks.len() / BLOCK_LEN
    }

    /// The bytes the medium holds on the heap: the tree (padded leaves, region tables, the
    /// top, the constants) and the majorant nodes.
    pub fn heap_bytes(&self) -> usize {
        self.tree.heap_bytes()
            + self.majorants.heap_bytes()
            + self.rate.as_ref().map_or(0, Hierarchy::heap_bytes)
            + self.any_rate.as_ref().map_or(0, |(h, _)| h.heap_bytes())
            + self.name.capacity()
    }

    /// The kind of majorants the grid walks.
    pub fn majorant_kind(&self) -> VdbMajorantKind {
        self.majorants.kind
    }

    /// Index space, relative to the frame: `[0, extent)` inside, `None` outside (NaN too).
    #[inline(always)]
    fn locate(&self, p: Vec3) -> Option<([i64; 3], Vec3)> {
        if self.gathers || matches!(self.tree.top, Top::Dense { .. }) {
            let v = (p - self.frame_world) * self.inv_voxel;
            if !(v.cmpge(Vec3::ZERO).all() && v.cmplt(self.frame_extent).all()) {
                return None;
            }
            // `v >= 0`, so truncation is the floor.
            let c = [v.x as i64, v.y as i64, v.z as i64];
            let f = v - Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32);
            Some((c, f))
        } else {
            // The hashed top's frame can be too wide for f32 index coordinates.
            let mut c = [0i64; 3];
            let mut f = Vec3::ZERO;
            for a in 0..3 {
                let u = (p[a] as f64 - self.map.translation[a]) / self.map.scale[a]
                    - self.tree.origin[a] as f64;
                if !(u >= 0.0 && u < self.tree.extent[a] as f64) {
                    return None;
                }
                c[a] = u as i64;
                f[a] = (u - c[a] as f64) as f32;
            }
            Some((c, f))
        }
    }

    /// The density in frame cell `c` at fractions `f`: the whole descent.
    #[inline(always)]
    fn cell_density(&self, c: [i64; 3], f: Vec3) -> f32 {
        match self.descend(c, f) {
            Ok(s) => self.block_density(s, c, f),
            Err(v) => v,
        }
    }

    /// [`density`](Medium::density) as a plain function, for the measurement of
    /// `examples/vdb_cloud.rs` next to [`__density_cached`](Self::__density_cached).
    #[doc(hidden)]
    #[inline]
    pub fn __density_uncached(&self, p: Vec3) -> f32 {
        match self.locate(p) {
            Some((c, f)) => self.cell_density(c, f),
            None => self.background,
        }
    }

    /// The density at `p` through this thread's cache of the last stored block (leaf) a
    /// lookup of this tree read, on flat tops (whose frame coordinates pack into the key);
    /// bitwise [`density`](Medium::density). Kept for the measurement of
    /// `examples/vdb_cloud.rs` that decided against it: no faster, even where 83 % of the
    /// lookups hit (the flat top and the region tables it skips are in cache; the voxels
    /// it does not skip are the cost).
    #[doc(hidden)]
    #[inline]
    pub fn __density_cached(&self, p: Vec3) -> f32 {
        let Some((c, f)) = self.locate(p) else {
            return self.background;
        };
        if !matches!(self.tree.top, Top::Dense { .. }) {
            return self.cell_density(c, f);
        }
        // Flat top: every frame coordinate is below 2^24, a block's below 2^21.
        let key = ((c[0] >> 3) as u64) << 42 | ((c[1] >> 3) as u64) << 21 | (c[2] >> 3) as u64;
        let (id, last, slot) = LAST_LEAF.get();
        let s = if id == self.id && last == key {
            slot
        } else {
            match self.descend(c, f) {
                Ok(s) => {
                    LAST_LEAF.set((self.id, key, s));
                    s
                }
                Err(v) => return v,
            }
        };
        self.block_density(s, c, f)
    }

    /// The stored block of frame cell `c`, or (`Err`) its density where a constant holds
    /// it.
    #[inline(always)]
    fn descend(&self, c: [i64; 3], f: Vec3) -> Result<u32, f32> {
        let t = &self.tree;
        let on_edge = |m: i64| c.iter().any(|&x| x & m == m);
        let rs = match &t.top {
            Top::Dense { dims, slots } => {
                let r = c.map(|x| (x >> 7) as usize);
                slots[(r[0] * dims[1] + r[1]) * dims[2] + r[2]]
            }
            Top::Hashed { .. } => t.region_slot([0, 1, 2].map(|a| (c[a] + t.origin[a]) >> 7)),
        };
        let s = if rs & CONST != 0 {
            if rs & EDGE != 0 && on_edge(127) {
                return Err(self.slow(c, f));
            }
            return Err(t.consts[(rs & VALUE) as usize]);
        } else {
            let [x, y, z] = c.map(|x| ((x >> 3) & 15) as usize);
            t.tables[rs as usize * TABLE_LEN + (x << 8 | y << 4 | z)]
        };
        if s & CONST != 0 {
            if s & EDGE != 0 && on_edge(7) {
                return Err(self.slow(c, f));
            }
            return Err(t.consts[(s & VALUE) as usize]);
        }
        Ok(s)
    }

    /// The density in frame cell `c` at fractions `f`, which lies in stored block `s`.
    #[inline(always)]
    fn block_density(&self, s: u32, c: [i64; 3], f: Vec3) -> f32 {
        let [x, y, z] = c.map(|x| (x & 7) as usize);
        let q = s as usize * BLOCK_LEN + padded(x, y, z);
        let d = &self.tree.blocks[q..q + 92];
        trilinear([d[0], d[1], d[9], d[10], d[81], d[82], d[90], d[91]], f)
    }

    /// The density in frame cell `c` from its eight voxels, read one by one.
    #[cold]
    fn slow(&self, c: [i64; 3], f: Vec3) -> f32 {
        let o = [0, 1, 2].map(|a| c[a] + self.tree.origin[a]);
        let v = |dx: i64, dy: i64, dz: i64| self.tree.voxel([o[0] + dx, o[1] + dy, o[2] + dz]);
        trilinear(
            [
                v(0, 0, 0),
                v(0, 0, 1),
                v(0, 1, 0),
                v(0, 1, 1),
                v(1, 0, 0),
                v(1, 0, 1),
                v(1, 1, 0),
                v(1, 1, 1),
            ],
            f,
        )
    }

    /// The ray in index space: origin and direction, in `f64`, with the same `t`.
    pub(super) fn index_ray(&self, ray: &Ray) -> ([f64; 3], [f64; 3]) {
        let (o, d) = (ray.origin(), ray.dir());
        let m = &self.map;
        (
            [0, 1, 2].map(|a| (o[a] as f64 - m.translation[a]) / m.scale[a]),
            [0, 1, 2].map(|a| d[a] as f64 / m.scale[a]),
        )
    }
}

/// Interpolate the voxels `[v000, v001, v010, v011, v100, v101, v110, v111]` (`vxyz`) at
/// fractions `f`: along z, then y, then x. The lanes do exactly these operations.
#[inline(always)]
fn trilinear(v: [f32; 8], f: Vec3) -> f32 {
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let c00 = lerp(v[0], v[1], f.z);
    let c01 = lerp(v[2], v[3], f.z);
    let c10 = lerp(v[4], v[5], f.z);
    let c11 = lerp(v[6], v[7], f.z);
    lerp(lerp(c00, c01, f.y), lerp(c10, c11, f.y), f.x)
}

/// `data[idx]` per lane for a table of `u32`, through the `f32` gathers.
#[inline(always)]
fn gather_u32<S: Simd>(data: &[u32], idx: u32x16<S>) -> u32x16<S> {
    // SAFETY: `u32` and `f32` have the same size and alignment and every bit pattern is a
    // valid `f32`; the gathers and loads move the bits unchanged.
    let view = unsafe { std::slice::from_raw_parts(data.as_ptr().cast::<f32>(), data.len()) };
    gather(view, idx).bitcast()
}

/// The lane lookup of `grids`, `K` trees of one topology (the same frame, and the same
/// stored blocks in the same order, which the caller guarantees), as
/// [`VdbGrid::density_lanes`] computes it: the frame coordinates, the top slot, the table
/// slot and the block index found once from `grids[0]`, then each tree's eight voxels
/// gathered and interpolated. A cell in a constant region has each tree's own constant:
/// with `same_slots` (every tree's top slots and tables bitwise the first's) from the first
/// descent, otherwise, when any lane is in such a cell, from each tree's own top and table
/// slots. Bitwise each tree's scalar `density`, except in the lanes of the returned bitmask
/// (on the edge of a constant region next to a different neighbour, in any tree), which the
/// caller looks up one by one. `None` when a tree has no flat top or cannot be gathered
/// from.
#[inline(always)]
pub(super) fn lanes_of<S: Simd, const K: usize>(
    grids: [&VdbGrid; K],
    same_slots: bool,
    p: &Vec3x16<S>,
    active: mask32x16<S>,
) -> Option<([f32x16<S>; K], u32)> {
    let simd = p.x.simd;
    let first = grids[0];
    let Top::Dense { dims, slots } = &first.tree.top else {
        return None;
    };
    if !first.gathers {
        return None;
    }
    let t = &first.tree;
    let zero = f32x16::splat(simd, 0.0);
    let (w, s, e) = (first.frame_world, first.inv_voxel, first.frame_extent);
    let vx = (p.x - w.x) * s.x;
    let vy = (p.y - w.y) * s.y;
    let vz = (p.z - w.z) * s.z;
    let inside = vx.simd_ge(zero)
        & vy.simd_ge(zero)
        & vz.simd_ge(zero)
        & vx.simd_lt(e.x)
        & vy.simd_lt(e.y)
        & vz.simd_lt(e.z);
    let (vx, vy, vz) = (
        inside.select(vx, zero),
        inside.select(vy, zero),
        inside.select(vz, zero),
    );
    let (cx, cy, cz): (i32x16<S>, i32x16<S>, i32x16<S>) = (vx.to_int(), vy.to_int(), vz.to_int());
    let fx = vx - cx.to_float::<f32x16<S>>();
    let fy = vy - cy.to_float::<f32x16<S>>();
    let fz = vz - cz.to_float::<f32x16<S>>();
    let region = ((cx >> 7) * dims[1] as i32 + (cy >> 7)) * dims[2] as i32 + (cz >> 7);
    let rs = gather_u32(slots, region.bitcast());
    let konst = u32x16::splat(simd, CONST);
    let in_table = rs.simd_lt(konst);
    let table = in_table.select(rs, u32x16::splat(simd, 0));
    let local: i32x16<S> = ((cx >> 3) & 15) << 8 | ((cy >> 3) & 15) << 4 | ((cz >> 3) & 15);
    let bs = gather_u32(&t.tables, (table << 12) | local.bitcast::<u32x16<S>>());
    let slot = in_table.select(bs, rs);
    let is_block = slot.simd_lt(konst);
    let block = is_block.select(slot, u32x16::splat(simd, 0));
    let within: i32x16<S> = (cx & 7) * 81 + (cy & 7) * 9 + (cz & 7);
    let q = block * BLOCK_LEN as u32 + within.bitcast::<u32x16<S>>();
    #[inline(always)]
    fn lerp<S: Simd>(a: f32x16<S>, b: f32x16<S>, t: f32x16<S>) -> f32x16<S> {
        a + (b - a) * t
    }
    // The edges of constant regions next to a different neighbour.
    #[inline(always)]
    fn on_edge<S: Simd>(
        c: [i32x16<S>; 3],
        slot: u32x16<S>,
        in_table: mask32x16<S>,
        live: mask32x16<S>,
    ) -> mask32x16<S> {
        let simd = slot.simd;
        let m = in_table.select(i32x16::splat(simd, 7), i32x16::splat(simd, 127));
        let on_edge = (c[0] & m).simd_eq(m) | (c[1] & m).simd_eq(m) | (c[2] & m).simd_eq(m);
        let flagged = (slot & EDGE).simd_ne(u32x16::splat(simd, 0));
        flagged & on_edge & live
    }
    let live = inside & active;
    let mut slow = on_edge([cx, cy, cz], slot, in_table, live);
    // Every tree's descent is the first's where every lane is in a block or outside.
    let own = K > 1 && !same_slots && fearless_simd::SimdMask::any_true(!is_block & inside);
    let mut out = [zero; K];
    for (k, (o, g)) in out.iter_mut().zip(grids).enumerate() {
        let [(a000, a001), (a010, a011), (a100, a101), (a110, a111)] =
            gather_pairs(&g.tree.blocks, q, [0, 9, 81, 90]);
        let c00 = lerp(a000, a001, fz);
        let c01 = lerp(a010, a011, fz);
        let c10 = lerp(a100, a101, fz);
        let c11 = lerp(a110, a111, fz);
        let tri = lerp(lerp(c00, c01, fy), lerp(c10, c11, fy), fx);
        let slot = if own && k > 0 {
            let Top::Dense { slots, .. } = &g.tree.top else {
                return None;
            };
            let rs = gather_u32(slots, region.bitcast());
            let in_table = rs.simd_lt(konst);
            let table = in_table.select(rs, u32x16::splat(simd, 0));
            let bs = gather_u32(&g.tree.tables, (table << 12) | local.bitcast::<u32x16<S>>());
            let slot = in_table.select(bs, rs);
            slow |= on_edge([cx, cy, cz], slot, in_table, live);
            slot
        } else {
            slot
        };
        let value = gather(&g.tree.consts, slot & VALUE);
        let v = is_block.select(tri, value);
        *o = inside.select(v, f32x16::splat(simd, g.background));
    }
    Some((out, fearless_simd::SimdMask::to_bitmask(slow) as u32))
}

impl fmt::Debug for VdbGrid {
    /// The grid's shape, not its values.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("VdbGrid")
            .field("name", &self.name)
            .field("background", &self.background)
            .field("index_bounds", &self.index_bounds())
            .field("leaves", &self.leaf_count())
            .field("majorants", &self.majorants.kind)
            .finish_non_exhaustive()
    }
}

impl Medium for VdbGrid {
    type Majorants<'a> = VdbMajorants<'a>;

    #[inline(always)]
    fn density(&self, p: Vec3) -> f32 {
        match self.locate(p) {
            Some((c, f)) => self.cell_density(c, f),
            None => self.background,
        }
    }

    /// Bitwise the scalar `density`: the same frame coordinates and the same seven lerps,
    /// with the top slot, the table slot, the constant and the eight voxels gathered; the
    /// lanes whose cell lies on the edge of a constant region next to a different neighbour
    /// are looked up one by one.
    #[inline(always)]
    fn density_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> f32x16<S> {
        let Some(([out], bits)) = lanes_of([self], true, p, active) else {
            return density_per_lane(p, active, |q| self.density(q));
        };
        if bits == 0 {
            return out;
        }
        let mut lanes: [f32; 16] = out.into();
        for (l, x) in lanes.iter_mut().enumerate() {
            if bits >> l & 1 != 0 {
                *x = self.density(p.lane(l));
            }
        }
        f32x16::from_slice(p.x.simd, &lanes)
    }

    #[inline]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        VdbMajorants::new(&self.majorants, ray, t_max)
    }

    /// The tree's majorants for every use but ratio tracking's: pure ratio tracking
    /// (`SegmentUse::AnyRate`) samples at the per-node RMS rate, ratio-then-delta and the
    /// clamped ratio tracking (`SegmentUse::Rate`) at one global bound, while the majorants
    /// are the default: see "Majorants" above.
    #[inline]
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        match (use_, &self.rate, &self.any_rate) {
            (SegmentUse::AnyRate, _, Some((rate, _))) => VdbMajorants::new(rate, ray, t_max),
            (SegmentUse::Rate | SegmentUse::AnyRate, Some(rate), _) => {
                VdbMajorants::new(rate, ray, t_max)
            }
            _ => VdbMajorants::new(&self.majorants, ray, t_max),
        }
    }

    /// Exact up to `f64` rounding: the trilinear field integrated cell by cell (a cubic in
    /// `t` on each, 4-point Gauss–Legendre), constant nodes as value times length.
    fn optical_depth(&self, ray: &Ray, t_max: f32) -> Option<f64> {
        depth::optical_depth(self, ray, t_max)
    }
}
