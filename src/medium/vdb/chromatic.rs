//! [`ChromaticVdbGrid`]: a sparse Vec3 grid as a three-channel [`ChromaticMedium`].

use super::raw::{IndexToWorld, RawGrid, RawLeaf, RawTile};
use super::tree::Top;
use super::{VdbError, VdbGrid, VdbMajorantKind, VdbMajorants, lanes_of, read};
use crate::Ray;
use crate::medium::{ChannelStack, ChromaticMedium, Medium, SegmentUse, StackMajorants};
use crate::simd::Vec3x16;
use fearless_simd::{Simd, SimdBase, f32x16, mask32x16};
use glam::Vec3;
use std::fmt;
use std::path::Path;

/// A sparse grid of three densities per voxel from an OpenVDB or NanoVDB Vec3 grid (OpenVDB's
/// `Vec3SGrid`, `Tree_vec3s_5_4_3`, full or half floats; NanoVDB's `Vec3f`): component `c` of
/// a voxel's vector is channel `c`'s extinction density, as renderers read a Vec3 grid as RGB
/// extinction (`sigma_t`): Houdini's and Blender's coloured smoke, Mitsuba 3's RGB volumes.
///
/// # Convention
///
/// Every channel is exactly the [`VdbGrid`] of its component ([`channel`](Self::channel)):
/// OpenVDB's index convention (voxel `(i, j, k)` at index coordinate `(i, j, k)`), trilinear
/// interpolation in index space of the eight voxels around a point, tiles and background as
/// values, the file's scale-and-translate map to world space. Channel `c`'s density is
/// bitwise what the float grid of the same component values gives.
///
/// # Design: one tree per channel over a shared topology
///
/// The grid holds three float trees built from the same leaves and tiles with the component
/// values (so the same frame, and the same stored blocks in the leaves' order), rather than
/// one tree whose voxels hold vectors. This reuses, unchanged, everything the float grid
/// has and tests: its padded lookups, its per-node majorant hierarchy and its exact optical
/// depth. The cost is the topology held three times: memory is `3 x 2916` bytes per leaf
/// (the file's vectors take 6144) plus `3 x 16384` per region table. A lookup locates the
/// point once and, in a leaf's cell, descends one tree to the block that is the same in all
/// three and interpolates each channel's eight voxels; in a constant region's cell each
/// tree is descended. A tree generic over its value would share the tables too, at the
/// price of a generic majorant hierarchy.
///
/// # Majorants
///
/// Each channel's tree carries its own per-node maxima and minima
/// ([`VdbMajorantKind::Tree`] by default), so channel `c`'s bound on a segment is the
/// largest voxel of channel `c` the segment's node can interpolate; the shared sampling
/// rate is the largest channel bound ([`ChromaticSegment::from_channels`]). The channels'
/// walks are merged as [`ChannelStack`] merges them: each channel's hierarchy refines where
/// its own bounds pay, and a merged segment starts wherever a channel's does.
///
/// [`ChromaticSegment::from_channels`]: crate::medium::ChromaticSegment::from_channels
///
/// ```
/// use nulltrack::medium::{ChromaticMedium, ChromaticVdbGrid};
/// use nulltrack::{Ray, Vec3};
/// // One leaf at the origin, unit voxels: red is the x index, green 1, blue twice the x index.
/// let values = Box::new(std::array::from_fn(|n| {
///     let x = (n >> 6) as f32;
///     [x, 1.0, 2.0 * x]
/// }));
/// let grid = ChromaticVdbGrid::from_leaves([0.0; 3], [1.0; 3], [0.0; 3], vec![([0, 0, 0], values)], vec![])
///     .unwrap();
/// assert_eq!(grid.densities(Vec3::new(2.5, 3.0, 4.0)), [2.5, 1.0, 5.0]);
/// let ray = Ray::new(Vec3::new(-5.0, 3.5, 3.5), Vec3::X).unwrap();
/// // Where the ray crosses the leaf's last voxels (x = 7.5, t = 12.5) each channel is bounded
/// // by its own largest voxel, and the walk samples at the largest bound.
/// let s = grid.majorants(&ray, f32::INFINITY).find(|s| s.t_min <= 12.5 && s.t_max > 12.5).unwrap();
/// assert!(s.bounds[0] >= 7.0 && s.bounds[1] >= 1.0 && s.bounds[2] >= 14.0);
/// assert_eq!(s.majorant, s.bounds[2]);
/// ```
#[derive(Clone)]
pub struct ChromaticVdbGrid {
    stack: ChannelStack<VdbGrid, 3>,
    /// Whether the channels' frames and stored blocks are the same (they are, built from the
    /// same nodes and map): then a lookup locates the point and finds its block once.
    shared: bool,
    /// Whether, besides, the channels' top slots and region tables are bitwise the same
    /// (the same constant slots, edge flags included): then a lane lookup descends once for
    /// all three channels, in constant regions too.
    lanes_shared: bool,
}

/// Whether `a` and `b` have bitwise the same top slots and region tables.
fn same_slots(a: &VdbGrid, b: &VdbGrid) -> bool {
    let top = match (&a.tree.top, &b.tree.top) {
        (Top::Dense { dims, slots }, Top::Dense { dims: d, slots: s }) => dims == d && slots == s,
        _ => false,
    };
    top && a.tree.tables == b.tree.tables && a.gathers == b.gathers
}

/// Whether a point has the same frame coordinates in `a` as in `b`, and block `k` holds the
/// same leaf in both (the blocks are stored in the leaves' order, which the readers and
/// `from_leaves` give every channel alike).
fn same_frame(a: &VdbGrid, b: &VdbGrid) -> bool {
    a.frame_world == b.frame_world
        && a.inv_voxel == b.inv_voxel
        && a.frame_extent == b.frame_extent
        && a.gathers == b.gathers
        && a.map == b.map
        && a.tree.origin == b.tree.origin
        && a.tree.extent == b.tree.extent
        && std::mem::discriminant(&a.tree.top) == std::mem::discriminant(&b.tree.top)
        && a.tree.blocks.len() == b.tree.blocks.len()
}

impl ChromaticVdbGrid {
    fn of(channels: [VdbGrid; 3]) -> ChromaticVdbGrid {
        let shared =
            same_frame(&channels[0], &channels[1]) && same_frame(&channels[0], &channels[2]);
        let lanes_shared = shared
            && same_slots(&channels[0], &channels[1])
            && same_slots(&channels[0], &channels[2]);
        ChromaticVdbGrid {
            stack: ChannelStack::new(channels),
            shared,
            lanes_shared,
        }
    }
}

impl ChromaticVdbGrid {
    /// The Vec3 grid named `density` of the `.vdb` or `.nvdb` file at `path` (told apart by
    /// its content), or else the file's only Vec3 grid. Errors as [`VdbGrid::open`], with
    /// [`VdbError::NoVec3Grid`] and [`VdbError::AmbiguousVec3Grid`] for the choice; a
    /// component that is negative, NaN or infinite is [`VdbError::InvalidGrid`], naming it
    /// (velocity grids, whose components are signed, are not densities).
    pub fn open(path: impl AsRef<Path>) -> Result<ChromaticVdbGrid, VdbError> {
        let bytes = std::fs::read(path)?;
        ChromaticVdbGrid::from_raw(read::read_grid(&bytes, None)?)
    }

    /// The Vec3 grid named `name` of the `.vdb` or `.nvdb` file at `path`; a float grid of
    /// that name is [`VdbError::Unsupported`] (a [`VdbGrid`] reads it).
    pub fn open_grid(path: impl AsRef<Path>, name: &str) -> Result<ChromaticVdbGrid, VdbError> {
        let bytes = std::fs::read(path)?;
        ChromaticVdbGrid::from_raw(read::read_grid(&bytes, Some(name))?)
    }

    /// The names and types of the grids of the file at `path`, as [`VdbGrid::grid_names`]
    /// (Vec3 grids are `Tree_vec3s_5_4_3` in OpenVDB files, `Vec3f` in NanoVDB files).
    pub fn grid_names(path: impl AsRef<Path>) -> Result<Vec<(String, String)>, VdbError> {
        VdbGrid::grid_names(path)
    }

    /// A grid built from its nodes, as [`VdbGrid::from_leaves`] with a vector per voxel and
    /// per tile (component `c` for channel `c`). Errors as that does, naming the component.
    // The argument types are `VdbGrid::from_leaves`'s with a vector per value.
    #[allow(clippy::type_complexity)]
    pub fn from_leaves(
        background: [f32; 3],
        voxel_size: [f64; 3],
        translation: [f64; 3],
        leaves: Vec<([i32; 3], Box<[[f32; 3]; 512]>)>,
        tiles: Vec<([i32; 3], u32, [f32; 3])>,
    ) -> Result<ChromaticVdbGrid, VdbError> {
        ChromaticVdbGrid::from_raw(RawGrid {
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

    /// The medium of a Vec3 grid as a reader produced it: one float grid per component.
    fn from_raw(grid: RawGrid<[f32; 3]>) -> Result<ChromaticVdbGrid, VdbError> {
        let channel = |c: usize| {
            VdbGrid::from_raw(grid.component(c)).map_err(|e| match e {
                VdbError::InvalidGrid { grid, reason } => VdbError::InvalidGrid {
                    grid,
                    reason: format!("component {c} (channel {c}): {reason}"),
                },
                other => other,
            })
        };
        Ok(ChromaticVdbGrid::of([
            channel(0)?,
            channel(1)?,
            channel(2)?,
        ]))
    }

    /// The same grid with every channel's majorants of `kind` (see [`VdbMajorantKind`] and
    /// [`VdbGrid::with_majorants`] for the errors).
    pub fn with_majorants(self, kind: VdbMajorantKind) -> Result<ChromaticVdbGrid, VdbError> {
        let [a, b, c] = self.stack.channels().clone();
        Ok(ChromaticVdbGrid::of([
            a.with_majorants(kind)?,
            b.with_majorants(kind)?,
            c.with_majorants(kind)?,
        ]))
    }

    /// Channel `c` (component `c` of the vectors) as a monochrome grid: its densities,
    /// majorants and exact optical depth are this grid's channel `c`.
    ///
    /// # Panics
    ///
    /// When `c >= 3`.
    pub fn channel(&self, c: usize) -> &VdbGrid {
        &self.stack.channels()[c]
    }

    /// The grid's name in its file.
    pub fn name(&self) -> &str {
        self.channel(0).name()
    }

    /// The value of every voxel no leaf or tile holds, also outside the grid.
    pub fn background(&self) -> [f32; 3] {
        std::array::from_fn(|c| self.channel(c).background())
    }

    /// The voxel size along each axis (the index-to-world scale).
    pub fn voxel_size(&self) -> [f64; 3] {
        self.channel(0).voxel_size()
    }

    /// Where index `(0, 0, 0)` lies in world space.
    pub fn translation(&self) -> [f64; 3] {
        self.channel(0).translation()
    }

    /// The vector of voxel `index`, which is also the densities at index coordinate `index`.
    pub fn voxel(&self, index: [i32; 3]) -> [f32; 3] {
        std::array::from_fn(|c| self.channel(c).voxel(index))
    }

    /// The voxels the grid's leaves and tiles cover, as [`VdbGrid::index_bounds`].
    pub fn index_bounds(&self) -> Option<([i32; 3], [i32; 3])> {
        self.channel(0).index_bounds()
    }

    /// The stored leaves (each held once per channel).
    pub fn leaf_count(&self) -> usize {
        self.channel(0).leaf_count()
    }

    /// The bytes the medium holds on the heap: the three channels' trees and majorants.
    pub fn heap_bytes(&self) -> usize {
        self.stack.channels().iter().map(VdbGrid::heap_bytes).sum()
    }

    /// The kind of majorants the channels walk.
    pub fn majorant_kind(&self) -> VdbMajorantKind {
        self.channel(0).majorant_kind()
    }
}

impl fmt::Debug for ChromaticVdbGrid {
    /// The grid's shape, not its values.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ChromaticVdbGrid")
            .field("name", &self.name())
            .field("background", &self.background())
            .field("index_bounds", &self.index_bounds())
            .field("leaves", &self.leaf_count())
            .field("majorants", &self.majorant_kind())
            .finish_non_exhaustive()
    }
}

impl ChromaticMedium<3> for ChromaticVdbGrid {
    type Majorants<'a> = StackMajorants<VdbMajorants<'a>, 3>;

    /// The point located once in the shared frame and, in a leaf's cell, its stored block
    /// found once (the same block in every channel) and each channel's eight voxels
    /// interpolated; in a constant region each channel's tree descended: bitwise each
    /// channel's [`VdbGrid::density`].
    #[inline]
    fn densities(&self, p: Vec3) -> [f32; 3] {
        let [r, g, b] = self.stack.channels();
        if !self.shared {
            return [r.density(p), g.density(p), b.density(p)];
        }
        // The channels share their frame and blocks (the same nodes and map): one location
        // and one descent to a leaf's block serve all.
        match r.locate(p) {
            Some((c, f)) => match r.descend(c, f) {
                Ok(s) => [
                    r.block_density(s, c, f),
                    g.block_density(s, c, f),
                    b.block_density(s, c, f),
                ],
                Err(v) => [v, g.cell_density(c, f), b.cell_density(c, f)],
            },
            None => [r.background(), g.background(), b.background()],
        }
    }

    /// As [`densities`](Self::densities) on 16 lanes, bitwise: where the channels share
    /// their frame and blocks (grids read from one Vec3 grid do), one descent per lane (the
    /// frame coordinates, the top and table slots, the block) serves the three channels,
    /// each gathering and interpolating its own eight voxels ([`VdbGrid::density_lanes`]'s
    /// steps). A lane in a constant region takes each channel's constant from that descent
    /// when the channels' slots are bitwise the same, otherwise from each channel's own top
    /// and table slots (two more gathers per channel, only for the calls with such a lane);
    /// the lanes on the edge of a constant region next to a different neighbour, in any
    /// channel, are looked up one by one. Grids of other frames: each channel's own lane
    /// lookup.
    #[inline(always)]
    fn densities_lanes<S: Simd>(&self, p: &Vec3x16<S>, active: mask32x16<S>) -> [f32x16<S>; 3] {
        let [r, g, b] = self.stack.channels();
        if self.shared
            && let Some((out, bits)) = lanes_of([r, g, b], self.lanes_shared, p, active)
        {
            if bits == 0 {
                return out;
            }
            let mut lanes: [[f32; 16]; 3] = out.map(Into::into);
            for l in (0..16).filter(|l| bits >> l & 1 != 0) {
                let d = self.densities(p.lane(l));
                for (lane, d) in lanes.iter_mut().zip(d) {
                    lane[l] = d;
                }
            }
            return lanes.map(|x| f32x16::from_slice(p.x.simd, &x));
        }
        [
            r.density_lanes(p, active),
            g.density_lanes(p, active),
            b.density_lanes(p, active),
        ]
    }

    #[inline]
    fn majorants(&self, ray: &Ray, t_max: f32) -> Self::Majorants<'_> {
        self.stack.majorants(ray, t_max)
    }

    #[inline]
    fn majorants_for(&self, ray: &Ray, t_max: f32, use_: SegmentUse) -> Self::Majorants<'_> {
        self.stack.majorants_for(ray, t_max, use_)
    }

    /// Each channel's exact optical depth ([`VdbGrid`]'s: the trilinear field integrated
    /// cell by cell in `f64`).
    fn optical_depths(&self, ray: &Ray, t_max: f32) -> Option<[f64; 3]> {
        let mut out = [0.0; 3];
        for (o, g) in out.iter_mut().zip(self.stack.channels()) {
            *o = g.optical_depth(ray, t_max)?;
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    //! Which lane lookup a Vec3 grid takes.
    use super::ChromaticVdbGrid;

    /// A leaf at the origin and a tile beside it, every channel of its own values.
    fn grid(tile: [f32; 3]) -> ChromaticVdbGrid {
        let values = Box::new(std::array::from_fn(|n| {
            let x = (n >> 6) as f32;
            [x, 1.0, 2.0 * x]
        }));
        ChromaticVdbGrid::from_leaves(
            [0.0; 3],
            [1.0; 3],
            [0.0; 3],
            vec![([0, 0, 0], values)],
            vec![([128, 0, 0], 7, tile)],
        )
        .unwrap()
    }

    #[test]
    fn channels_of_one_topology_share_the_lane_descent() {
        // Tiles of distinct values in every channel: the same constant slots and edges.
        let g = grid([1.0, 2.0, 3.0]);
        assert!(g.shared && g.lanes_shared);
        // A tile equal to the background in one channel only: that channel's tree has no
        // edge where the others have one, so the lanes descend per channel.
        let g = grid([0.0, 2.0, 3.0]);
        assert!(g.shared);
        assert!(!g.lanes_shared);
    }
}
