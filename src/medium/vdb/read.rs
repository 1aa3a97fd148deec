//! Reading a `.vdb` or `.nvdb` file into a [`RawGrid`]: the format told apart by the file's
//! first bytes, the grid chosen by name (or `density`, or the only grid of the kind asked
//! for: float for [`VdbGrid`](super::VdbGrid), Vec3 for
//! [`ChromaticVdbGrid`](super::ChromaticVdbGrid)).
//!
//! | Read | Refused with |
//! |---|---|
//! | OpenVDB files of format 222 to 224 (OpenVDB 3 to 12) | older or newer: `Unsupported` ("file version too old") |
//! | float grids, `Tree_float_5_4_3`, full or half floats | other trees (double, Vec3d, bool, mask, integer, point grids): `Unsupported` naming the type |
//! | Vec3 grids, `Tree_vec3s_5_4_3`, full or half floats (as [`ChromaticVdbGrid`](super::ChromaticVdbGrid)) | as a float grid: `Unsupported` naming the type and `ChromaticVdbGrid` |
//! | uncompressed, ZIP, Blosc (LZ4 or zlib), with or without active-mask compression (all seven mask codes) | other Blosc codecs, bit-shuffle: `Unsupported` |
//! | instanced grids (sharing another grid's tree) | |
//! | `UniformScaleMap`, `ScaleMap`, `UniformScaleTranslateMap`, `ScaleTranslateMap`, `TranslationMap`, diagonal `AffineMap`/`UnitaryMap` | rotated or sheared affine maps: `Unsupported("rotated transform")`; frustum and others: `Unsupported` |
//! | NanoVDB 32.x files: float and Vec3f grids, uncompressed, ZIP or Blosc, several segments | other NanoVDB types, other major versions: `Unsupported` |
//! | several grids per file, chosen by name | no such grid: `NoSuchGrid`; no name and no float grid: `NoFloatGrid` (no Vec3 grid: `NoVec3Grid`); no name, no `density` and several float grids: `AmbiguousGrid` (Vec3: `AmbiguousVec3Grid`) |
//! | | neither magic number: `NotVdb`; cut short: `Truncated`; inconsistent: `Corrupt` |
//!
//! The grid's tiles and leaves come sorted by origin (tiles by origin, then size), so the
//! same grid gives the same [`RawGrid`] from either format. Tiles that are inactive and
//! hold the background (bit for bit) are left out: they read as the background anyway.

use super::VdbError;
use super::nanovdb;
use super::openvdb;
use super::raw::{RawGrid, Value};

/// A file, by format.
enum File<'a> {
    OpenVdb(openvdb::File<'a>),
    NanoVdb(&'a [u8], Vec<nanovdb::Entry>),
}

/// One grid's name, its type as the file spells it, and the number of `f32`s of its values
/// when it is a grid the medium reads (1: float, 3: Vec3), else 0.
struct Listed {
    name: String,
    type_name: String,
    components: usize,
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
                    components: match d.type_name.as_str() {
                        openvdb::FLOAT_TREE => 1,
                        openvdb::VEC3_TREE => 3,
                        _ => 0,
                    },
                })
                .collect(),
            File::NanoVdb(_, entries) => entries
                .iter()
                .map(|e| Listed {
                    name: e.name.clone(),
                    type_name: nanovdb::type_name(e.grid_type),
                    components: match e.grid_type {
                        nanovdb::FLOAT => 1,
                        nanovdb::VEC3F => 3,
                        _ => 0,
                    },
                })
                .collect(),
        }
    }

    fn read<V: Value>(&self, index: usize) -> Result<RawGrid<V>, VdbError> {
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

/// The grid `name` of a file, or with `None` the grid named `density`, else the only grid,
/// of values `V`: float grids for `f32`, Vec3 grids for `[f32; 3]`. A grid named of the
/// other kind is `Unsupported`, naming the medium that reads it.
pub(crate) fn read_grid<V: Value>(
    bytes: &[u8],
    name: Option<&str>,
) -> Result<RawGrid<V>, VdbError> {
    let file = File::parse(bytes)?;
    let list = file.list();
    let vec3 = V::COMPONENTS == 3;
    let index = match name {
        Some(name) => {
            let i =
                list.iter()
                    .position(|l| l.name == name)
                    .ok_or_else(|| VdbError::NoSuchGrid {
                        name: name.to_string(),
                        available: list.iter().map(|l| l.name.clone()).collect(),
                    })?;
            match (list[i].components, vec3) {
                (3, false) => {
                    return Err(VdbError::Unsupported {
                        feature: format!(
                            "Vec3 grid ({}) as one density: ChromaticVdbGrid reads it, one \
                             channel per component",
                            list[i].type_name
                        ),
                    });
                }
                (1, true) => {
                    return Err(VdbError::Unsupported {
                        feature: format!(
                            "float grid ({}) as a Vec3 grid: VdbGrid reads it",
                            list[i].type_name
                        ),
                    });
                }
                _ => i,
            }
        }
        None => {
            let wanted = V::COMPONENTS;
            let found: Vec<usize> = (0..list.len())
                .filter(|&i| list[i].components == wanted)
                .collect();
            match found.iter().find(|&&i| list[i].name == "density") {
                Some(&i) => i,
                None => match found[..] {
                    [i] => i,
                    [] => {
                        let available = list.into_iter().map(|l| (l.name, l.type_name)).collect();
                        return Err(if vec3 {
                            VdbError::NoVec3Grid { available }
                        } else {
                            VdbError::NoFloatGrid { available }
                        });
                    }
                    _ => {
                        let names = found.iter().map(|&i| list[i].name.clone()).collect();
                        return Err(if vec3 {
                            VdbError::AmbiguousVec3Grid { vec3_grids: names }
                        } else {
                            VdbError::AmbiguousGrid { float_grids: names }
                        });
                    }
                },
            }
        }
    };
    let mut grid = file.read::<V>(index)?;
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
/// API. `V` is `f32` for a float grid, `[f32; 3]` for a Vec3 grid.
#[doc(hidden)]
#[derive(Clone, Debug, PartialEq)]
pub struct VdbReadForTests<V = f32> {
    pub name: String,
    pub background: V,
    pub scale: [f64; 3],
    pub translation: [f64; 3],
    /// (origin, log2 of the edge, value, active).
    pub tiles: Vec<([i32; 3], u32, V, bool)>,
    /// (origin, values at `x << 6 | y << 3 | z`).
    pub leaves: Vec<([i32; 3], Box<[V; 512]>)>,
}

impl<V: Copy> VdbReadForTests<V> {
    /// The value of voxel `ijk`: its leaf's, its tile's or the background.
    pub fn value(&self, ijk: [i32; 3]) -> V {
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

/// [`read_grid`] of a float grid for the integration tests.
#[doc(hidden)]
pub fn __vdb_read_for_tests(bytes: &[u8], name: Option<&str>) -> Result<VdbReadForTests, VdbError> {
    for_tests(read_grid(bytes, name)?)
}

/// [`read_grid`] of a Vec3 grid for the integration tests.
#[doc(hidden)]
pub fn __vdb_read_vec3_for_tests(
    bytes: &[u8],
    name: Option<&str>,
) -> Result<VdbReadForTests<[f32; 3]>, VdbError> {
    for_tests(read_grid(bytes, name)?)
}

fn for_tests<V: Value>(g: RawGrid<V>) -> Result<VdbReadForTests<V>, VdbError> {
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
