//! The OpenVDB file format (`.vdb`, file format versions 222 to 224: OpenVDB 3 and later),
//! read for its float grids (`Tree_float_5_4_3`) and Vec3 grids (`Tree_vec3s_5_4_3`, whose
//! values are three `f32`s, or three `f16`s when saved as half floats, `x` first).
//!
//! A file is a header (magic number, format and library versions, a flag for grid offsets, a
//! UUID), the file's metadata, then one descriptor per grid (unique name, type name, the
//! unique name of the grid whose tree it shares, and the offsets of the grid's data and of
//! the next descriptor). A grid's data are its compression flags (`u32`: ZIP 1, active mask
//! 2, Blosc 4), its metadata, its transform, then, unless it shares another grid's tree, the
//! tree's topology and its leaves' buffers (OpenVDB's `Archive::readGrid`,
//! `RootNode::readTopology`, `InternalNode::readTopology`, `LeafNode::readBuffers`).
//!
//! Node values are written by `io::writeCompressedValues`: a code saying which inactive
//! values are left out (the seven mask-compression codes below), the left-out values, a
//! selection mask, then the values (all, or with active-mask compression only the active
//! ones), as `f32` or, for a grid saved as half floats, `f16`, in one chunk that is raw, ZIP
//! or Blosc. The reader rebuilds the inactive values the way `io::readCompressedValues`
//! does. A grid is saved as half floats when its descriptor's type ends in `_HalfFloat`
//! (what OpenVDB reads; the grid's `is_saved_as_half_float` metadata says the same); its
//! background, root tiles and left-out inactive values stay `f32`.
//!
//! Cost: one pass over the grid's bytes (and the descriptors); the decoded values of one
//! node at a time (at most 32768 values) besides the grid itself. Every count read from the
//! file is checked against the bytes left before anything is allocated for it, and every
//! decoded chunk has the size the topology gives it, so the memory is bounded by the file's
//! size: a 2 KiB leaf (6 KiB for a Vec3 grid) costs at least 129 bytes of the file (16
//! times; 48), a 24-byte tile (32 bytes) at least a bit of each of its node's two masks (at
//! most 96 times; 128, for a node whose every slot is a tile holding another value than
//! the background).

use super::VdbError;
use super::bytes::{Cursor, Mask};
use super::codec;
use super::error::{corrupt, unsupported};
use super::raw::{IndexToWorld, RawGrid, RawLeaf, RawTile, Value};
use super::transform;

/// The first 8 bytes of an OpenVDB file (the magic number `0x56444220` as an `i64`).
pub(super) const MAGIC: [u8; 8] = [0x20, 0x42, 0x44, 0x56, 0, 0, 0, 0];

/// The oldest format version read: per-grid compression flags and per-node mask compression
/// (`OPENVDB_FILE_VERSION_NODE_MASK_COMPRESSION`).
const OLDEST_VERSION: u32 = 222;
/// The newest format version known (`OPENVDB_FILE_VERSION_MULTIPASS_IO`, OpenVDB 6 to 12).
const NEWEST_VERSION: u32 = 224;

/// The type of the float grids read.
pub(super) const FLOAT_TREE: &str = "Tree_float_5_4_3";
/// The type of the Vec3 grids read (OpenVDB's `Vec3SGrid`, `Vec3fGrid`).
pub(super) const VEC3_TREE: &str = "Tree_vec3s_5_4_3";

/// The tree type whose values are `V`.
fn tree_type<V: Value>() -> &'static str {
    if V::COMPONENTS == 3 {
        VEC3_TREE
    } else {
        FLOAT_TREE
    }
}
/// The suffix of a type name whose grid is saved as half floats.
const HALF_SUFFIX: &str = "_HalfFloat";
/// The separator of a unique name's suffix (`GridDescriptor::SEP`).
const NAME_SEPARATOR: char = '\x1e';

const COMPRESS_ZIP: u32 = 0x1;
const COMPRESS_ACTIVE_MASK: u32 = 0x2;
const COMPRESS_BLOSC: u32 = 0x4;

/// The mask-compression codes of `io::writeCompressedValues`.
const NO_MASK_OR_INACTIVE_VALS: u8 = 0;
const NO_MASK_AND_MINUS_BG: u8 = 1;
const NO_MASK_AND_ONE_INACTIVE_VAL: u8 = 2;
const MASK_AND_NO_INACTIVE_VALS: u8 = 3;
const MASK_AND_ONE_INACTIVE_VAL: u8 = 4;
const MASK_AND_TWO_INACTIVE_VALS: u8 = 5;
const NO_MASK_AND_ALL_VALS: u8 = 6;

/// One grid's descriptor.
pub(super) struct Descriptor {
    /// The grid's name (the unique name without its `\x1e` suffix).
    pub name: String,
    /// The unique name.
    unique: String,
    /// The type name, without the half-float suffix.
    pub type_name: String,
    /// Whether the grid's values are saved as half floats.
    half: bool,
    /// The unique name of the grid whose tree this one shares, if any.
    parent: Option<String>,
    /// Where the grid's data start.
    grid_pos: usize,
}

/// A parsed file: its descriptors over its bytes.
pub(super) struct File<'a> {
    bytes: &'a [u8],
    pub descriptors: Vec<Descriptor>,
}

/// Parse the header, the file's metadata and the grid descriptors of an OpenVDB file (that
/// starts with [`MAGIC`]).
pub(super) fn parse(bytes: &[u8]) -> Result<File<'_>, VdbError> {
    let mut cur = Cursor::at(bytes, 0);
    if cur.array::<8>("the magic number")? != MAGIC {
        return Err(VdbError::NotVdb);
    }
    let version = cur.u32("the file format version")?;
    if version < OLDEST_VERSION {
        return Err(unsupported(format!(
            "OpenVDB file format version {version} (file version too old: versions \
             {OLDEST_VERSION} to {NEWEST_VERSION} are read)"
        )));
    }
    if version > NEWEST_VERSION {
        return Err(unsupported(format!(
            "OpenVDB file format version {version} (newer than {NEWEST_VERSION})"
        )));
    }
    cur.skip(8, "the library version")?;
    if cur.u8("the grid-offsets flag")? == 0 {
        return Err(unsupported("an OpenVDB stream without grid offsets"));
    }
    cur.skip(36, "the file's UUID")?;
    skip_metadata(&mut cur)?;
    let at = cur.pos();
    let count = cur.i32("the grid count")?;
    if count < 0 {
        return Err(corrupt(format!("a grid count of {count}"), at));
    }
    let mut descriptors = Vec::new();
    for _ in 0..count {
        // Each descriptor takes at least 36 bytes, and `end` lies past it: the loop ends
        // within the file's length.
        let unique = cur.string("a grid's name")?;
        let mut type_name = cur.string("a grid's type")?;
        let parent = cur.string("a grid's instance parent")?;
        let pos = cur.pos();
        let grid_pos = cur.i64("a grid's offset")?;
        let _block_pos = cur.i64("a grid's block offset")?;
        let end_pos = cur.i64("the offset past a grid")?;
        let after = cur.pos();
        let offset = |x: i64, lo: usize| -> Result<usize, VdbError> {
            match usize::try_from(x) {
                Ok(x) if x >= lo && x <= bytes.len() => Ok(x),
                _ => Err(corrupt(
                    format!("a grid offset {x} outside {lo}..={}", bytes.len()),
                    pos,
                )),
            }
        };
        let grid_pos = offset(grid_pos, after)?;
        let end_pos = offset(end_pos, grid_pos)?;
        let half = type_name.ends_with(HALF_SUFFIX);
        if half {
            type_name.truncate(type_name.len() - HALF_SUFFIX.len());
        }
        let name = match unique.find(NAME_SEPARATOR) {
            Some(n) => unique[..n].to_string(),
            None => unique.clone(),
        };
        descriptors.push(Descriptor {
            name,
            unique,
            type_name,
            half,
            parent: (!parent.is_empty()).then_some(parent),
            grid_pos,
        });
        cur = Cursor::at(bytes, end_pos);
    }
    Ok(File { bytes, descriptors })
}

/// Skip a metadata map: a `u32` count, then per entry a name, a type name and a
/// size-prefixed value (`MetaMap::readMeta`). Each entry takes at least 12 bytes, so the
/// loop ends within the bytes left.
fn skip_metadata(cur: &mut Cursor) -> Result<(), VdbError> {
    let count = cur.u32("a metadata count")?;
    for _ in 0..count {
        cur.string("a metadata name")?;
        cur.string("a metadata type")?;
        let size = cur.u32("a metadata size")? as usize;
        cur.skip(size, "a metadata value")?;
    }
    Ok(())
}

/// The name of what a grid of type `type_name` holds, for [`VdbError::Unsupported`].
pub(super) fn type_feature(type_name: &str) -> String {
    let t = type_name.to_ascii_lowercase();
    let kind = if t.contains("ptdataidx") {
        "point grid"
    } else if t.contains("ptidx") {
        "point index grid"
    } else if t.contains("vec3") {
        "Vec3 grid"
    } else if t.contains("double") {
        "double grid"
    } else if t.contains("bool") {
        "bool grid"
    } else if t.contains("mask") {
        "mask grid"
    } else if t.contains("int") {
        "integer grid"
    } else if t.starts_with("tree_float_") {
        "float grid with other node sizes than 5_4_3"
    } else {
        "grid"
    };
    format!("{kind} ({type_name})")
}

impl File<'_> {
    /// The grid of descriptor `index` (a float grid for `V = f32`, a Vec3 grid for `V =
    /// [f32; 3]`), its tree read from the grid it shares a tree with, if any.
    pub fn read<V: Value>(&self, index: usize) -> Result<RawGrid<V>, VdbError> {
        let d = &self.descriptors[index];
        let tree = tree_type::<V>();
        if d.type_name != tree {
            return Err(unsupported(type_feature(&d.type_name)));
        }
        let mut cur = Cursor::at(self.bytes, d.grid_pos);
        let _ = read_compression(&mut cur)?;
        skip_metadata(&mut cur)?;
        let index_to_world = read_transform(&mut cur)?;
        // An instance shares the tree of the grid written first with it, which holds the
        // tree (`Archive::connectInstance`): one step, one search.
        let tree_of = match &d.parent {
            None => index,
            Some(parent) => self
                .descriptors
                .iter()
                .position(|p| &p.unique == parent)
                .ok_or_else(|| {
                    corrupt(
                        format!(
                            "grid {:?} shares the tree of a missing grid {parent:?}",
                            d.name
                        ),
                        d.grid_pos,
                    )
                })?,
        };
        let t = &self.descriptors[tree_of];
        if t.parent.is_some() {
            return Err(corrupt(
                format!("grid {:?} shares the tree of an instance", d.name),
                d.grid_pos,
            ));
        }
        if t.type_name != tree {
            return Err(corrupt(
                format!("a {tree} grid sharing the tree of a {} grid", t.type_name),
                t.grid_pos,
            ));
        }
        let mut cur = Cursor::at(self.bytes, t.grid_pos);
        let compression = read_compression(&mut cur)?;
        skip_metadata(&mut cur)?;
        read_transform(&mut cur)?;
        let (background, tiles, leaves) = read_tree::<V>(&mut cur, compression, t.half)?;
        Ok(RawGrid {
            name: d.name.clone(),
            background,
            index_to_world,
            tiles,
            leaves,
        })
    }
}

fn read_compression(cur: &mut Cursor) -> Result<u32, VdbError> {
    let at = cur.pos();
    let c = cur.u32("a grid's compression flags")?;
    if c & !(COMPRESS_ZIP | COMPRESS_ACTIVE_MASK | COMPRESS_BLOSC) != 0 {
        return Err(corrupt(format!("compression flags {c:#x}"), at));
    }
    Ok(c)
}

/// A transform (`Transform::read`, `math/Maps.h`): the map's type name, then its fields.
fn read_transform(cur: &mut Cursor) -> Result<IndexToWorld, VdbError> {
    let kind = cur.string("a transform's type")?;
    let what = "a transform";
    match kind.as_str() {
        // mScaleValues, mVoxelSize, mScaleValuesInverse, mInvScaleSqr, mInvTwiceScale.
        "UniformScaleMap" | "ScaleMap" => {
            let scale = cur.vec3d(what)?;
            cur.skip(4 * 24, what)?;
            Ok(IndexToWorld {
                scale,
                translation: [0.0; 3],
            })
        }
        // mTranslation, then the scale map's fields.
        "UniformScaleTranslateMap" | "ScaleTranslateMap" => {
            let translation = cur.vec3d(what)?;
            let scale = cur.vec3d(what)?;
            cur.skip(4 * 24, what)?;
            Ok(IndexToWorld { scale, translation })
        }
        "TranslationMap" => Ok(IndexToWorld {
            scale: [1.0; 3],
            translation: cur.vec3d(what)?,
        }),
        // A Mat4d, row-major, row vectors.
        "AffineMap" | "UnitaryMap" => {
            let mut m = [[0.0; 4]; 4];
            for row in &mut m {
                for x in row.iter_mut() {
                    *x = cur.f64(what)?;
                }
            }
            transform::from_row_matrix(m)
        }
        "NonlinearFrustumMap" => Err(unsupported("frustum transform")),
        other => Err(unsupported(format!("transform {other:?}"))),
    }
}

/// One value of `V::COMPONENTS` full floats.
fn read_value<V: Value>(cur: &mut Cursor, what: &'static str) -> Result<V, VdbError> {
    let mut c = [0.0f32; 3];
    for x in &mut c[..V::COMPONENTS] {
        *x = cur.f32(what)?;
    }
    Ok(V::from_components(&c))
}

/// How a grid's values are stored.
struct Values<V> {
    compression: u32,
    half: bool,
    background: V,
    /// The decoded components of one node (reused).
    scratch: Vec<f32>,
}

impl<V: Value> Values<V> {
    /// `io::readCompressedValues` for a node of `out.len()` values whose value mask is
    /// `mask`.
    fn read(&mut self, cur: &mut Cursor, out: &mut [V], mask: &Mask) -> Result<(), VdbError> {
        let n = out.len();
        let at = cur.pos();
        let code = cur.u8("a node's mask-compression code")?;
        if code > NO_MASK_AND_ALL_VALS {
            return Err(corrupt(format!("mask-compression code {code}"), at));
        }
        let bg = self.background;
        let mut inactive = [
            if code == NO_MASK_OR_INACTIVE_VALS {
                bg
            } else {
                bg.negative()
            },
            bg,
        ];
        if matches!(
            code,
            NO_MASK_AND_ONE_INACTIVE_VAL | MASK_AND_ONE_INACTIVE_VAL | MASK_AND_TWO_INACTIVE_VALS
        ) {
            inactive[0] = read_value(cur, "a node's inactive value")?;
            if code == MASK_AND_TWO_INACTIVE_VALS {
                inactive[1] = read_value(cur, "a node's second inactive value")?;
            }
        }
        let selection = if matches!(
            code,
            MASK_AND_NO_INACTIVE_VALS | MASK_AND_ONE_INACTIVE_VAL | MASK_AND_TWO_INACTIVE_VALS
        ) {
            Some(Mask(cur.take(n / 8, "a node's selection mask")?))
        } else {
            None
        };
        let _ = NO_MASK_AND_MINUS_BG; // (inactive[0] = -background above)
        let masked = self.compression & COMPRESS_ACTIVE_MASK != 0 && code != NO_MASK_AND_ALL_VALS;
        let count = if masked { mask.count() } else { n };
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.clear();
        let read = self.read_data(cur, count, &mut scratch);
        if read.is_ok() {
            let k = V::COMPONENTS;
            if count == n {
                for (v, c) in out.iter_mut().zip(scratch.chunks_exact(k)) {
                    *v = V::from_components(c);
                }
            } else {
                let mut next = scratch.chunks_exact(k);
                for (i, v) in out.iter_mut().enumerate() {
                    *v = if mask.on(i) {
                        // `count` values for `count` bits on.
                        next.next().map_or(bg, V::from_components)
                    } else {
                        inactive[selection.as_ref().is_some_and(|s| s.on(i)) as usize]
                    };
                }
            }
        }
        self.scratch = scratch;
        read
    }

    /// `io::readData`: `count` values of `V::COMPONENTS` `f32` or `f16` each, raw or in a
    /// ZIP or Blosc chunk.
    fn read_data(
        &self,
        cur: &mut Cursor,
        count: usize,
        out: &mut Vec<f32>,
    ) -> Result<(), VdbError> {
        if self.half && count == 0 {
            // `HalfReader::read` reads nothing for no values (`readData` reads a chunk).
            return Ok(());
        }
        let size = if self.half { 2 } else { 4 };
        // `count` is at most a node's 32768 slots.
        let bytes = count * size * V::COMPONENTS;
        let decoded;
        let raw: &[u8] = if self.compression & (COMPRESS_BLOSC | COMPRESS_ZIP) != 0 {
            let at = cur.pos();
            let chunk = cur.i64("the size of a compressed chunk")?;
            if chunk <= 0 {
                // Stored uncompressed.
                if chunk.unsigned_abs() != bytes as u64 {
                    return Err(corrupt(
                        format!(
                            "an uncompressed chunk of {} bytes, {bytes} expected",
                            chunk.unsigned_abs()
                        ),
                        at,
                    ));
                }
                cur.take(bytes, "a node's values")?
            } else {
                let len = usize::try_from(chunk).unwrap_or(usize::MAX);
                let data = cur.take(len, "a compressed chunk")?;
                decoded = if self.compression & COMPRESS_BLOSC != 0 {
                    codec::blosc(data, bytes, at)?
                } else {
                    codec::zlib(data, bytes, at)?
                };
                &decoded
            }
        } else {
            cur.take(bytes, "a node's values")?
        };
        if self.half {
            out.extend(
                raw.chunks_exact(2)
                    .map(|b| codec::half_to_f32(u16::from_le_bytes([b[0], b[1]]))),
            );
        } else {
            out.extend(
                raw.chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            );
        }
        Ok(())
    }
}

/// The origin of slot `n` of a node of `2^log2_dim` slots a side, each `2^child_total`
/// voxels a side (OpenVDB's slot order: `x << 2 log2_dim | y << log2_dim | z`).
fn slot_origin(origin: [i32; 3], n: usize, log2_dim: u32, child_total: u32) -> [i32; 3] {
    let dim = (1usize << log2_dim) - 1;
    let local = [n >> (2 * log2_dim), (n >> log2_dim) & dim, n & dim];
    // Slots lie within the node (origin aligned to its size, checked at the root), so the
    // sums stay within i32.
    [0, 1, 2].map(|a| origin[a] + ((local[a] as i32) << child_total))
}

/// A tile kept in the grid: one that is active or does not hold the background.
fn keep<V: Value>(tiles: &mut Vec<RawTile<V>>, background: V, tile: RawTile<V>) {
    if tile.active || !tile.value.same_bits(background) {
        tiles.push(tile);
    }
}

/// A tree: its background, tiles and leaves (`Tree::readTopology`, then
/// `Tree::readBuffers`).
#[allow(clippy::type_complexity)]
fn read_tree<V: Value>(
    cur: &mut Cursor,
    compression: u32,
    half: bool,
) -> Result<(V, Vec<RawTile<V>>, Vec<RawLeaf<V>>), VdbError> {
    let at = cur.pos();
    let buffers = cur.i32("a tree's buffer count")?;
    if buffers != 1 {
        return Err(corrupt(format!("a tree with {buffers} buffers"), at));
    }
    // The root's background and tiles are full floats even in a half-float grid.
    let background: V = read_value(cur, "the background value")?;
    let num_tiles = cur.u32("the root's tile count")?;
    let num_children = cur.u32("the root's child count")?;
    let mut tiles = Vec::new();
    let mut roots = Vec::new();
    for _ in 0..num_tiles {
        let at = cur.pos();
        let origin = cur.coord("a root tile")?;
        let value = read_value(cur, "a root tile")?;
        let active = cur.u8("a root tile")? != 0;
        roots.push((origin, at));
        keep(
            &mut tiles,
            background,
            RawTile {
                origin,
                log2_size: 12,
                value,
                active,
            },
        );
    }
    let mut values = Values {
        compression,
        half,
        background,
        scratch: Vec::new(),
    };
    // Leaves in topology order: their origins, then their buffers in the same order.
    let mut leaf_origins = Vec::new();
    let mut node_values = vec![V::ZERO; 1 << 15];
    for _ in 0..num_children {
        let at = cur.pos();
        let origin = cur.coord("a root child's origin")?;
        roots.push((origin, at));
        if origin.iter().any(|c| c & 4095 != 0) {
            return Err(corrupt(
                format!("a root child at {origin:?} is not aligned to 4096"),
                at,
            ));
        }
        read_internal(
            cur,
            origin,
            Level::Upper,
            &mut values,
            &mut node_values,
            &mut tiles,
            &mut leaf_origins,
        )?;
    }
    for &(origin, at) in &roots {
        if origin.iter().any(|c| c & 4095 != 0) {
            return Err(corrupt(
                format!("a root tile at {origin:?} is not aligned to 4096"),
                at,
            ));
        }
    }
    roots.sort_unstable();
    if let Some(w) = roots.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(corrupt(format!("two root entries at {:?}", w[0].0), w[1].1));
    }
    // The buffers: per leaf its value mask again, then its values.
    let mut leaves = Vec::new();
    for origin in leaf_origins {
        let mask = Mask(cur.take(64, "a leaf's value mask")?);
        let mut leaf = RawLeaf {
            origin,
            values: Box::new([V::ZERO; 512]),
        };
        values.read(cur, &mut leaf.values[..], &mask)?;
        leaves.push(leaf);
    }
    Ok((background, tiles, leaves))
}

#[derive(Clone, Copy, PartialEq)]
enum Level {
    /// A node of 32^3 slots of 128^3 voxels.
    Upper,
    /// A node of 16^3 slots of 8^3 voxels.
    Lower,
}

/// An internal node's topology (`InternalNode::readTopology`): its child mask, its value
/// mask, the values of all its slots, then its children's topology.
fn read_internal<V: Value>(
    cur: &mut Cursor,
    origin: [i32; 3],
    level: Level,
    values: &mut Values<V>,
    node_values: &mut [V],
    tiles: &mut Vec<RawTile<V>>,
    leaf_origins: &mut Vec<[i32; 3]>,
) -> Result<(), VdbError> {
    let (log2_dim, child_total) = match level {
        Level::Upper => (5, 7),
        Level::Lower => (4, 3),
    };
    let slots = 1usize << (3 * log2_dim);
    let child_mask = Mask(cur.take(slots / 8, "an internal node's child mask")?);
    let value_mask = Mask(cur.take(slots / 8, "an internal node's value mask")?);
    values.read(cur, &mut node_values[..slots], &value_mask)?;
    for (n, &value) in node_values[..slots].iter().enumerate() {
        if !child_mask.on(n) {
            keep(
                tiles,
                values.background,
                RawTile {
                    origin: slot_origin(origin, n, log2_dim, child_total),
                    log2_size: child_total,
                    value,
                    active: value_mask.on(n),
                },
            );
        }
    }
    for n in 0..slots {
        if child_mask.on(n) {
            let child = slot_origin(origin, n, log2_dim, child_total);
            match level {
                Level::Upper => {
                    // The lower node's own values overwrite `node_values`: this node's
                    // are used up above.
                    read_internal(
                        cur,
                        child,
                        Level::Lower,
                        values,
                        node_values,
                        tiles,
                        leaf_origins,
                    )?;
                }
                Level::Lower => {
                    // A leaf's topology is its value mask (read again with its buffers).
                    cur.skip(64, "a leaf's value mask")?;
                    leaf_origins.push(child);
                }
            }
        }
    }
    Ok(())
}
