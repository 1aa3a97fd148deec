//! Reading a `.vdb` or `.nvdb` file into a [`RawGrid`]: the format told apart by the file's
//! first bytes, the grid chosen by name (or `density`, or the only float grid).
//!
//! | Read | Refused with |
//! |---|---|
//! | OpenVDB files of format 222 to 224 (OpenVDB 3 to 12) | older or newer: `Unsupported` ("file version too old") |
//! | float grids, `Tree_float_5_4_3`, full or half floats | other trees (double, Vec3, bool, mask, integer, point grids): `Unsupported` naming the type |
//! | uncompressed, ZIP, Blosc (LZ4 or zlib), with or without active-mask compression (all seven mask codes) | other Blosc codecs, bit-shuffle: `Unsupported` |
//! | instanced grids (sharing another grid's tree) | |
//! | `UniformScaleMap`, `ScaleMap`, `UniformScaleTranslateMap`, `ScaleTranslateMap`, `TranslationMap`, diagonal `AffineMap`/`UnitaryMap` | rotated or sheared affine maps: `Unsupported("rotated transform")`; frustum and others: `Unsupported` |
//! | NanoVDB 32.x files: float grids, uncompressed, ZIP or Blosc, several segments | other NanoVDB types, other major versions: `Unsupported` |
//! | several grids per file, chosen by name | no such grid: `NoSuchGrid`; no name and no float grid: `NoFloatGrid`; no name, no `density` and several float grids: `AmbiguousGrid` |
//! | | neither magic number: `NotVdb`; cut short: `Truncated`; inconsistent: `Corrupt` |
//!
//! The grid's tiles and leaves come sorted by origin (tiles by origin, then size), so the
//! same grid gives the same [`RawGrid`] from either format. Tiles that are inactive and
//! hold the background (bit for bit) are left out: they read as the background anyway.

use super::VdbError;
use super::nanovdb;
use super::openvdb;
use super::raw::RawGrid;

/// A file, by format.
enum File<'a> {
    OpenVdb(openvdb::File<'a>),
    NanoVdb(&'a [u8], Vec<nanovdb::Entry>),
}

/// One grid's name, its type as the file spells it, and whether it is a float grid.
struct Listed {
    name: String,
    type_name: String,
    float: bool,
}

impl<'a> File<'a> {
    fn parse(bytes: &'a [u8]) -> Result<File<'a>, VdbError> {
        if bytes.starts_with(&openvdb::MAGIC) {
            Ok(File::OpenVdb(openvdb::parse(bytes)?))
        } else if nanovdb::is_magic(bytes) {
            Ok(File::NanoVdb(bytes, nanovdb::parse(bytes)?))
        } else {
            Err(VdbError::NotVdb)
        }
    }

    fn list(&self) -> Vec<Listed> {
        match self {
            File::OpenVdb(f) => f
                .descriptors
                .iter()
                .map(|d| Listed {
                    name: d.name.clone(),
                    type_name: d.type_name.clone(),
                    float: d.type_name == openvdb::FLOAT_TREE,
                })
                .collect(),
            File::NanoVdb(_, entries) => entries
                .iter()
                .map(|e| Listed {
                    name: e.name.clone(),
                    type_name: nanovdb::type_name(e.grid_type),
                    float: e.grid_type == 1,
                })
                .collect(),
        }
    }

    fn read(&self, index: usize) -> Result<RawGrid, VdbError> {
        match self {
            File::OpenVdb(f) => f.read(index),
            File::NanoVdb(bytes, entries) => nanovdb::read(bytes, &entries[index]),
        }
    }
}

/// The name and type (as the file spells it, e.g. `Tree_float_5_4_3`) of every grid in a file.
pub(crate) fn grid_names(bytes: &[u8]) -> Result<Vec<(String, String)>, VdbError> {
    Ok(File::parse(bytes)?
        .list()
        .into_iter()
        .map(|l| (l.name, l.type_name))
        .collect())
}

/// The float grid `name` of a file, or with `None` the grid named `density`, else the only
/// float grid.
pub(crate) fn read_grid(bytes: &[u8], name: Option<&str>) -> Result<RawGrid, VdbError> {
    let file = File::parse(bytes)?;
    let list = file.list();
    let index = match name {
        Some(name) => {
            list.iter()
                .position(|l| l.name == name)
                .ok_or_else(|| VdbError::NoSuchGrid {
                    name: name.to_string(),
                    available: list.iter().map(|l| l.name.clone()).collect(),
                })?
        }
        None => {
            let floats: Vec<usize> = (0..list.len()).filter(|&i| list[i].float).collect();
            match floats.iter().find(|&&i| list[i].name == "density") {
                Some(&i) => i,
                None => match floats[..] {
                    [i] => i,
                    [] => {
                        return Err(VdbError::NoFloatGrid {
                            available: list.into_iter().map(|l| (l.name, l.type_name)).collect(),
                        });
                    }
                    _ => {
                        return Err(VdbError::AmbiguousGrid {
                            float_grids: floats.iter().map(|&i| list[i].name.clone()).collect(),
                        });
                    }
                },
            }
        }
    };
    let mut grid = file.read(index)?;
    let map = grid.index_to_world;
    if map.scale.iter().any(|s| !s.is_finite() || *s == 0.0)
        || map.translation.iter().any(|t| !t.is_finite())
    {
        return Err(VdbError::InvalidGrid {
            grid: grid.name,
            reason: format!(
                "the transform (scale {:?}, translation {:?}) is not finite and invertible",
                map.scale, map.translation
            ),
        });
    }
    grid.tiles.sort_unstable_by_key(|t| (t.origin, t.log2_size));
    grid.leaves.sort_unstable_by_key(|l| l.origin);
    Ok(grid)
}

/// A grid as read, for the integration tests (`tests/vdb_files.rs`) only: not part of the
/// API.
#[doc(hidden)]
#[derive(Clone, Debug, PartialEq)]
pub struct VdbReadForTests {
    pub name: String,
    pub background: f32,
    pub scale: [f64; 3],
    pub translation: [f64; 3],
    /// (origin, log2 of the edge, value, active).
    pub tiles: Vec<([i32; 3], u32, f32, bool)>,
    /// (origin, values at `x << 6 | y << 3 | z`).
    pub leaves: Vec<([i32; 3], Box<[f32; 512]>)>,
}

impl VdbReadForTests {
    /// The value of voxel `ijk`: its leaf's, its tile's or the background.
    pub fn value(&self, ijk: [i32; 3]) -> f32 {
        let leaf = ijk.map(|c| c & !7);
        if let Ok(i) = self.leaves.binary_search_by_key(&leaf, |l| l.0) {
            let [x, y, z] = [0, 1, 2].map(|a| (ijk[a] & 7) as usize);
            return self.leaves[i].1[x << 6 | y << 3 | z];
        }
        self.tiles
            .iter()
            .find(|t| (0..3).all(|a| ijk[a] & !((1 << t.1) - 1) == t.0[a]))
            .map_or(self.background, |t| t.2)
    }
}

/// [`read_grid`] for the integration tests.
#[doc(hidden)]
pub fn __vdb_read_for_tests(bytes: &[u8], name: Option<&str>) -> Result<VdbReadForTests, VdbError> {
    let g = read_grid(bytes, name)?;
    Ok(VdbReadForTests {
        name: g.name,
        background: g.background,
        scale: g.index_to_world.scale,
        translation: g.index_to_world.translation,
        tiles: g
            .tiles
            .iter()
            .map(|t| (t.origin, t.log2_size, t.value, t.active))
            .collect(),
        leaves: g.leaves.into_iter().map(|l| (l.origin, l.values)).collect(),
    })
}

/// [`grid_names`] for the integration tests.
#[doc(hidden)]
pub fn __vdb_grid_names_for_tests(bytes: &[u8]) -> Result<Vec<(String, String)>, VdbError> {
    grid_names(bytes)
}
