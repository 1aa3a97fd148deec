//! A grid as a file holds it: the common form that the OpenVDB and NanoVDB readers
//! produce, for float grids (values `f32`, from which [`VdbGrid`](super::VdbGrid) builds
//! its tree) and Vec3 grids (values `[f32; 3]`, which
//! [`ChromaticVdbGrid`](super::ChromaticVdbGrid) splits into one float grid per
//! component).
//!
//! Index convention (OpenVDB's): voxel `(i, j, k)` holds its value at index coordinate
//! `(i, j, k)`. Everything a grid does not store (no leaf, no tile) reads `background`.
//! Tiles and leaves never overlap.

/// The index-to-world map of a grid: `world = index * scale + translation`, per axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct IndexToWorld {
    /// The voxel size along each axis (finite, non-zero).
    pub scale: [f64; 3],
    /// Where index `(0, 0, 0)` lies in world space.
    pub translation: [f64; 3],
}

/// The value of a voxel as the readers produce it: `f32` (float grids) or `[f32; 3]` (Vec3
/// grids), made of [`COMPONENTS`](Self::COMPONENTS) `f32`s in the order the files store
/// them.
pub(crate) trait Value: Copy + std::fmt::Debug + PartialEq + 'static {
    /// The `f32`s of one value.
    const COMPONENTS: usize;
    /// Every component 0.
    const ZERO: Self;
    /// The value of the first [`COMPONENTS`](Self::COMPONENTS) numbers of `c`.
    fn from_components(c: &[f32]) -> Self;
    /// Component `i`.
    fn component(self, i: usize) -> f32;
    /// Every component negated (OpenVDB's `math::negative`, for `-background`).
    fn negative(self) -> Self;
    /// Whether `self` and `other` are equal bit for bit.
    fn same_bits(self, other: Self) -> bool {
        (0..Self::COMPONENTS).all(|i| self.component(i).to_bits() == other.component(i).to_bits())
    }
}

impl Value for f32 {
    const COMPONENTS: usize = 1;
    const ZERO: f32 = 0.0;
    #[inline(always)]
    fn from_components(c: &[f32]) -> f32 {
        c[0]
    }
    #[inline(always)]
    fn component(self, _: usize) -> f32 {
        self
    }
    fn negative(self) -> f32 {
        -self
    }
}

impl Value for [f32; 3] {
    const COMPONENTS: usize = 3;
    const ZERO: [f32; 3] = [0.0; 3];
    #[inline(always)]
    fn from_components(c: &[f32]) -> [f32; 3] {
        [c[0], c[1], c[2]]
    }
    #[inline(always)]
    fn component(self, i: usize) -> f32 {
        self[i]
    }
    fn negative(self) -> [f32; 3] {
        self.map(|x| -x)
    }
}

/// A constant region of the tree (a tile): one value over a cube of voxels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct RawTile<V = f32> {
    /// The cube's first voxel (a multiple of its edge on every axis).
    pub origin: [i32; 3],
    /// log2 of the cube's edge in voxels: 3 (a tile of a lower internal node, 8^3 voxels),
    /// 7 (of an upper internal node, 128^3) or 12 (of the root, 4096^3).
    pub log2_size: u32,
    /// The value of every voxel of the cube.
    pub value: V,
    /// Whether the tile is active (informational: an inactive tile still reads `value`).
    pub active: bool,
}

/// A leaf: 8^3 voxels.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct RawLeaf<V = f32> {
    /// The leaf's first voxel (a multiple of 8 on every axis).
    pub origin: [i32; 3],
    /// The voxel values, voxel `origin + (x, y, z)` at `x << 6 | y << 3 | z` (OpenVDB's
    /// order); inactive voxels hold their stored value.
    pub values: Box<[V; 512]>,
}

/// One grid of a file.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct RawGrid<V = f32> {
    /// The grid's name in the file.
    pub name: String,
    /// The value of every voxel that neither a leaf nor a tile covers.
    pub background: V,
    /// Index space to world space.
    pub index_to_world: IndexToWorld,
    /// The tiles, at every level.
    pub tiles: Vec<RawTile<V>>,
    /// The leaves.
    pub leaves: Vec<RawLeaf<V>>,
}

impl<V: Value> RawGrid<V> {
    /// Component `c` of every value, as a float grid of the same name, map and nodes.
    pub fn component(&self, c: usize) -> RawGrid<f32> {
        RawGrid {
            name: self.name.clone(),
            background: self.background.component(c),
            index_to_world: self.index_to_world,
            tiles: self
                .tiles
                .iter()
                .map(|t| RawTile {
                    origin: t.origin,
                    log2_size: t.log2_size,
                    value: t.value.component(c),
                    active: t.active,
                })
                .collect(),
            leaves: self
                .leaves
                .iter()
                .map(|l| RawLeaf {
                    origin: l.origin,
                    values: Box::new(std::array::from_fn(|i| l.values[i].component(c))),
                })
                .collect(),
        }
    }
}
