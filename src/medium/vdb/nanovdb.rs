//! The NanoVDB file format (`.nvdb`, NanoVDB 32.x as `nanovdb_convert` and
//! `nanovdb::io::writeGrid` write it), read for its float and Vec3f grids.
//!
//! A file is a sequence of segments (`nanovdb/io/IO.h`): a 16-byte header (magic number,
//! version, grid count, codec), one 176-byte `FileMetaData` per grid followed by the grid's
//! name, then each grid's buffer, raw, as one zlib stream after its `u64` size (ZIP), or as
//! Blosc frames of at most 2^30 bytes each after its `u64` size (BLOSC).
//!
//! A grid's buffer is the in-memory tree (`nanovdb/NanoVDB.h`; the offsets of a float grid,
//! [`FLOAT_LAYOUT`]; a Vec3f grid's, [`VEC3_LAYOUT`], differ where a value or a slot is
//! larger): `GridData`
//! (672 bytes: the map at 296, the grid type at 636), `TreeData` (64 bytes: the byte offsets
//! of the first leaf, lower node, upper node and the root from the tree, and the node
//! counts), the root (64 bytes; the table size at 24, the background at 28) and its 32-byte
//! tiles (key, signed child offset from the root, state, value), then the upper nodes
//! (270 400 bytes each: value mask at 32, child mask at 4128, a table of 32^3 8-byte slots at
//! 8256 holding a value or a child offset from the node), the lower nodes (33 856 bytes: masks
//! at 32 and 544, 16^3 slots at 1088) and the leaves (2144 bytes: value mask at 16, 512
//! values at 96).
//!
//! Every child offset must point at the start of a node of the right level, inside its
//! level's array, and each node is used once, so the tree read has at most the nodes the
//! buffer holds. A compressed buffer's size is at most [`MAX_EXPANSION`] times the bytes that
//! hold it (no codec expands more), checked before it is decoded; the memory is thus at most
//! about 1032 times the file's size for a compressed file (the grid as NanoVDB holds it in
//! memory, plus the leaves read), twice it for an uncompressed one.

use super::VdbError;
use super::bytes::{Cursor, Mask};
use super::codec;
use super::error::{corrupt, unsupported};
use super::raw::{RawGrid, RawLeaf, RawTile, Value};
use super::transform;

/// "NanoVDB" followed by '0' (files and grids of NanoVDB 32.0 to 32.6), '1' (grids) or '2'
/// (files) of later versions.
pub(super) fn is_magic(bytes: &[u8]) -> bool {
    bytes.len() >= 8 && &bytes[..7] == b"NanoVDB" && matches!(bytes[7], b'0' | b'1' | b'2')
}

/// The major version read.
const MAJOR: u32 = 32;
/// The size of one grid's `FileMetaData`.
const META: usize = 176;
/// The largest Blosc chunk of a buffer (`nanovdb::io::Internal::MAX_SIZE`).
const BLOSC_CHUNK: usize = 1 << 30;
/// The largest size of a compressed grid, as a multiple of the bytes that hold it, plus
/// [`SLACK`]: no larger grid decodes from them ([`codec::MAX_EXPANSION`]).
const MAX_EXPANSION: u64 = codec::MAX_EXPANSION as u64;
const SLACK: u64 = 1 << 16;

const GRID_DATA: usize = 672;
const TREE_DATA: usize = 64;
/// The smallest root (a float grid's).
const ROOT_DATA: usize = 64;
const ROOT_TILE: usize = 32;
/// Where a root tile's value lies in it (after its key, child offset and state).
const ROOT_TILE_VALUE: usize = 20;
const LEAF_MASK: usize = 16;

/// The layout of an internal node.
struct Node {
    log2_dim: u32,
    child_total: u32,
    size: usize,
    table: usize,
}

/// The sizes and offsets of a grid's nodes that depend on its value type (every structure
/// is aligned to 32 bytes).
struct Layout {
    /// The grid type (`GridType`).
    grid_type: u32,
    /// The root's size before its tiles (`RootData`: bounding box, table size, background,
    /// minimum, maximum, average, standard deviation).
    root: usize,
    upper: Node,
    lower: Node,
    /// An internal node's table slot (`union { ValueT value; int64_t child; }`).
    slot: usize,
    leaf_size: usize,
    /// Where a leaf's 512 values start (after its minimum, maximum, average and deviation).
    leaf_values: usize,
}

/// A float grid's layout.
const FLOAT_LAYOUT: Layout = Layout {
    grid_type: FLOAT,
    root: 64,
    upper: Node {
        log2_dim: 5,
        child_total: 7,
        size: 270_400,
        table: 8256,
    },
    lower: Node {
        log2_dim: 4,
        child_total: 3,
        size: 33_856,
        table: 1088,
    },
    slot: 8,
    leaf_size: 2144,
    leaf_values: 96,
};

/// A Vec3f grid's layout: 12-byte values, 16-byte table slots, statistics (average and
/// deviation) in `f32`.
const VEC3_LAYOUT: Layout = Layout {
    grid_type: VEC3F,
    root: 96,
    upper: Node {
        log2_dim: 5,
        child_total: 7,
        size: 532_544,
        table: 8256,
    },
    lower: Node {
        log2_dim: 4,
        child_total: 3,
        size: 66_624,
        table: 1088,
    },
    slot: 16,
    leaf_size: 6272,
    leaf_values: 128,
};

/// The layout of the grids whose values are `V`.
fn layout<V: Value>() -> &'static Layout {
    if V::COMPONENTS == 3 {
        &VEC3_LAYOUT
    } else {
        &FLOAT_LAYOUT
    }
}

/// The value of `V::COMPONENTS` little-endian `f32`s at the start of `b` (which holds them).
fn value_at<V: Value>(b: &[u8]) -> V {
    let mut c = [0.0f32; 3];
    for (i, x) in c[..V::COMPONENTS].iter_mut().enumerate() {
        *x = f32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]]);
    }
    V::from_components(&c)
}

/// NanoVDB's grid type names (`toStr(GridType)`).
const TYPE_NAMES: [&str; 27] = [
    "?",
    "float",
    "double",
    "int16",
    "int32",
    "int64",
    "Vec3f",
    "Vec3d",
    "Mask",
    "Half",
    "uint32",
    "bool",
    "RGBA8",
    "Float4",
    "Float8",
    "Float16",
    "FloatN",
    "Vec4f",
    "Vec4d",
    "Index",
    "OnIndex",
    "IndexMask",
    "OnIndexMask",
    "PointIndex",
    "Vec3u8",
    "Vec3u16",
    "UInt8",
];
pub(super) const FLOAT: u32 = 1;
pub(super) const VEC3F: u32 = 6;

/// The name of what a grid of NanoVDB type `t` holds, for [`VdbError::Unsupported`].
pub(super) fn type_feature(t: u32) -> String {
    let kind = match t {
        2 => "double grid",
        6 | 7 | 24 | 25 => "Vec3 grid",
        9 | 13..=16 => "quantized or half float grid",
        23 => "point grid",
        3 | 4 | 5 | 10 | 26 => "integer grid",
        8 | 11 => "mask or bool grid",
        _ => "grid",
    };
    format!("NanoVDB {kind} ({})", type_name(t))
}

/// The type name of NanoVDB grid type `t`.
pub(super) fn type_name(t: u32) -> String {
    TYPE_NAMES
        .get(t as usize)
        .map_or_else(|| format!("type {t}"), |s| s.to_string())
}

/// One grid of a file.
pub(super) struct Entry {
    pub name: String,
    pub grid_type: u32,
    grid_size: u64,
    file_size: u64,
    codec: u16,
    /// Where its (possibly compressed) buffer starts in the file.
    data: usize,
}

/// Every grid of a NanoVDB file (that starts with a NanoVDB magic number).
pub(super) fn parse(bytes: &[u8]) -> Result<Vec<Entry>, VdbError> {
    let mut entries = Vec::new();
    let mut cur = Cursor::at(bytes, 0);
    // Each segment takes at least its 16-byte header: the loop ends within the file.
    while cur.left() > 0 {
        let at = cur.pos();
        let magic = cur.take(8, "a segment's magic number")?;
        if !is_magic(magic) {
            return Err(if at == 0 {
                VdbError::NotVdb
            } else {
                corrupt("a segment without NanoVDB's magic number", at)
            });
        }
        let version = cur.u32("a segment's version")?;
        check_version(version)?;
        let count = u32::from(u16::from_le_bytes(cur.array("a segment's grid count")?));
        let codec = u16::from_le_bytes(cur.array("a segment's codec")?);
        let first = entries.len();
        for _ in 0..count {
            let m = cur.pos();
            let meta = cur.take(META, "a grid's file metadata")?;
            let u64_at = |o: usize| u64::from_le_bytes(meta[o..o + 8].try_into().unwrap());
            let u32_at = |o: usize| u32::from_le_bytes(meta[o..o + 4].try_into().unwrap());
            let grid_size = u64_at(0);
            let file_size = u64_at(8);
            let grid_type = u32_at(32);
            let name_size = u32_at(136) as usize;
            let name = cur.take(name_size, "a grid's name")?;
            let name = name.strip_suffix(&[0]).unwrap_or(name);
            let name = String::from_utf8(name.to_vec())
                .map_err(|_| corrupt("a grid name that is not UTF-8", m))?;
            entries.push(Entry {
                name,
                grid_type,
                grid_size,
                file_size,
                codec,
                data: 0,
            });
        }
        for e in &mut entries[first..] {
            e.data = cur.pos();
            let size = usize::try_from(e.file_size).unwrap_or(usize::MAX);
            cur.skip(size, "a grid's buffer")?;
        }
    }
    if entries.is_empty() {
        return Err(VdbError::Truncated {
            what: "a NanoVDB segment",
            offset: 0,
        });
    }
    Ok(entries)
}

fn check_version(v: u32) -> Result<(), VdbError> {
    let (major, minor, patch) = (v >> 21, (v >> 10) & 0x7ff, v & 0x3ff);
    if major != MAJOR {
        return Err(unsupported(format!(
            "NanoVDB version {major}.{minor}.{patch} (version {MAJOR}.x is read)"
        )));
    }
    Ok(())
}

/// The grid of `e` in `bytes`: a float grid for `V = f32`, a Vec3f grid for `V = [f32; 3]`.
pub(super) fn read<V: Value>(bytes: &[u8], e: &Entry) -> Result<RawGrid<V>, VdbError> {
    if e.grid_type != layout::<V>().grid_type {
        return Err(unsupported(type_feature(e.grid_type)));
    }
    let at = e.data;
    // The grid's stored bytes (they lie in the file: checked by `parse`); cursors over them
    // report offsets in the file.
    let held = &bytes[..e.data + e.file_size as usize];
    let stored = &held[e.data..];
    let size = e.grid_size;
    if size < (GRID_DATA + TREE_DATA + ROOT_DATA) as u64 {
        return Err(corrupt(format!("a grid of {size} bytes"), at));
    }
    let most = match e.codec {
        0 => e.file_size,
        _ => MAX_EXPANSION
            .saturating_mul(e.file_size)
            .saturating_add(SLACK),
    };
    if size > most {
        return Err(corrupt(
            format!(
                "a grid of {size} bytes held in {} bytes (no codec expands more than \
                 {MAX_EXPANSION} times)",
                e.file_size
            ),
            at,
        ));
    }
    let size = usize::try_from(size).map_err(|_| corrupt("a grid too large", at))?;
    let decoded;
    let buffer: &[u8] = match e.codec {
        0 => {
            if stored.len() != size {
                return Err(corrupt(
                    format!("a raw grid of {size} bytes held in {}", stored.len()),
                    at,
                ));
            }
            stored
        }
        1 => {
            let mut cur = Cursor::at(held, at);
            let n = cur.i64("a ZIP chunk's size")?;
            let n = usize::try_from(n).map_err(|_| corrupt("a ZIP chunk's size", at))?;
            let data = cur.take(n, "a ZIP chunk")?;
            decoded = codec::zlib(data, size, at)?;
            &decoded
        }
        2 => {
            let mut out = Vec::new();
            let mut cur = Cursor::at(held, at);
            while out.len() < size {
                let n = cur.i64("a Blosc chunk's size")?;
                let n = usize::try_from(n).map_err(|_| corrupt("a Blosc chunk's size", at))?;
                let data = cur.take(n, "a Blosc chunk")?;
                let chunk = (size - out.len()).min(BLOSC_CHUNK);
                out.extend_from_slice(&codec::blosc(data, chunk, at)?);
            }
            decoded = out;
            &decoded
        }
        c => return Err(unsupported(format!("NanoVDB codec {c}"))),
    };
    read_buffer(buffer, &e.name)
}

/// `V::COMPONENTS` `f32`s at `pos`.
fn read_value_at<V: Value>(b: &[u8], pos: usize, what: &'static str) -> Result<V, VdbError> {
    let mut cur = Cursor::at(b, pos);
    let mut c = [0.0f32; 3];
    for x in &mut c[..V::COMPONENTS] {
        *x = cur.f32(what)?;
    }
    Ok(V::from_components(&c))
}

/// The cursor's bytes at `pos` as a little-endian number.
fn u32_at(b: &[u8], pos: usize, what: &'static str) -> Result<u32, VdbError> {
    Ok(u32::from_le_bytes(Cursor::at(b, pos).array(what)?))
}

/// The tree of a grid's buffer.
fn read_buffer<V: Value>(b: &[u8], name: &str) -> Result<RawGrid<V>, VdbError> {
    let lay = layout::<V>();
    let magic = Cursor::at(b, 0).take(8, "a grid's magic number")?;
    if !is_magic(magic) {
        return Err(corrupt("a grid without NanoVDB's magic number", 0));
    }
    check_version(u32_at(b, 16, "a grid's version")?)?;
    let grid_type = u32_at(b, 636, "a grid's type")?;
    if grid_type != lay.grid_type {
        return Err(corrupt(
            format!(
                "a {} grid whose buffer holds a {} grid",
                type_name(lay.grid_type),
                type_name(grid_type)
            ),
            636,
        ));
    }
    // The map: mMatD (row-major, column vectors) at 384 and mVecD at 528.
    let mut cur = Cursor::at(b, 384);
    let mut m = [0.0; 9];
    for x in &mut m {
        *x = cur.f64("a grid's map")?;
    }
    let mut cur = Cursor::at(b, 528);
    let t = cur.vec3d("a grid's map")?;
    let index_to_world = transform::from_column_matrix(m, t)?;

    let tree = GRID_DATA;
    let mut cur = Cursor::at(b, tree);
    let mut offsets = [0u64; 4];
    for o in &mut offsets {
        *o = cur.i64("a tree's node offsets")? as u64;
    }
    let mut counts = [0u32; 3];
    for c in &mut counts {
        *c = cur.u32("a tree's node counts")?;
    }
    // The node arrays, checked to lie in the buffer.
    let array = |level: usize, size: usize| -> Result<(usize, usize), VdbError> {
        let count = counts[level] as usize;
        if count == 0 {
            return Ok((0, 0));
        }
        let start = (tree as u64).checked_add(offsets[level]);
        let end = start.and_then(|s| s.checked_add(count as u64 * size as u64));
        match (start, end) {
            (Some(s), Some(e)) if e <= b.len() as u64 => Ok((s as usize, count)),
            _ => Err(corrupt(
                format!("{count} nodes of level {level} past the grid's end"),
                tree,
            )),
        }
    };
    let leaves_at = array(0, lay.leaf_size)?;
    let lowers_at = array(1, lay.lower.size)?;
    let uppers_at = array(2, lay.upper.size)?;
    let root = (tree as u64)
        .checked_add(offsets[3])
        .filter(|&r| r + (lay.root as u64) <= b.len() as u64)
        .ok_or_else(|| corrupt("a root past the grid's end", tree))? as usize;
    let table_size = u32_at(b, root + 24, "the root's table size")? as usize;
    let background: V = read_value_at(b, root + 28, "the background")?;
    if table_size > (b.len() - root - lay.root) / ROOT_TILE {
        return Err(corrupt(
            format!("a root table of {table_size} tiles past the grid's end"),
            root,
        ));
    }
    let mut walk = Walk {
        b,
        lay,
        background,
        tiles: Vec::new(),
        leaves: Vec::new(),
        used: [
            vec![false; leaves_at.1],
            vec![false; lowers_at.1],
            vec![false; uppers_at.1],
        ],
        arrays: [leaves_at, lowers_at, uppers_at],
    };
    let mut origins = Vec::new();
    for n in 0..table_size {
        let tile = root + lay.root + n * ROOT_TILE;
        let mut cur = Cursor::at(b, tile);
        let key = cur.i64("a root tile")? as u64;
        let child = cur.i64("a root tile")?;
        let state = cur.u32("a root tile")?;
        // The tile lies in the buffer (checked with the table size).
        let value = value_at::<V>(&b[tile + ROOT_TILE_VALUE..tile + ROOT_TILE]);
        // Keys hold 21 bits per axis of the coordinates' top 20 bits.
        let field = |s: u32| (key >> s) & ((1 << 21) - 1);
        if [0, 21, 42].iter().any(|&s| field(s) >= 1 << 20) || key >> 63 != 0 {
            return Err(corrupt(format!("a root key {key:#x}"), tile));
        }
        let origin = [42, 21, 0].map(|s| ((field(s) as u32) << 12) as i32);
        origins.push((origin, tile));
        if child == 0 {
            keep(
                &mut walk.tiles,
                background,
                RawTile {
                    origin,
                    log2_size: 12,
                    value,
                    active: state != 0,
                },
            );
        } else {
            let node = walk.child(root, child, 2, lay.upper.size, tile)?;
            walk.internal(node, origin, &lay.upper)?;
        }
    }
    origins.sort_unstable();
    if let Some(w) = origins.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(corrupt(format!("two root tiles at {:?}", w[0].0), w[1].1));
    }
    Ok(RawGrid {
        name: name.to_string(),
        background,
        index_to_world,
        tiles: walk.tiles,
        leaves: walk.leaves,
    })
}

/// A tile kept in the grid: one that is active or does not hold the background.
fn keep<V: Value>(tiles: &mut Vec<RawTile<V>>, background: V, tile: RawTile<V>) {
    if tile.active || !tile.value.same_bits(background) {
        tiles.push(tile);
    }
}

/// The walk down a grid's tree.
struct Walk<'a, V> {
    b: &'a [u8],
    lay: &'static Layout,
    background: V,
    tiles: Vec<RawTile<V>>,
    leaves: Vec<RawLeaf<V>>,
    /// Per level (leaf, lower, upper): the array's start and node count.
    arrays: [(usize, usize); 3],
    /// Per level: which nodes the walk has reached.
    used: [Vec<bool>; 3],
}

impl<V: Value> Walk<'_, V> {
    /// The node a child offset `offset` from `from` points at: the start of an unused node
    /// of `level`'s array.
    fn child(
        &mut self,
        from: usize,
        offset: i64,
        level: usize,
        size: usize,
        at: usize,
    ) -> Result<usize, VdbError> {
        let (start, count) = self.arrays[level];
        let target = (from as i64)
            .checked_add(offset)
            .and_then(|t| usize::try_from(t).ok());
        let index = target
            .filter(|&t| t >= start && (t - start) % size == 0 && (t - start) / size < count)
            .map(|t| (t - start) / size);
        let Some(i) = index else {
            return Err(corrupt(
                format!("a child offset {offset} that points at no node of level {level}"),
                at,
            ));
        };
        if std::mem::replace(&mut self.used[level][i], true) {
            return Err(corrupt(
                format!("node {i} of level {level} is the child of two nodes"),
                at,
            ));
        }
        Ok(start + i * size)
    }

    /// An internal node at `node` whose first voxel is `origin`.
    fn internal(&mut self, node: usize, origin: [i32; 3], n: &Node) -> Result<(), VdbError> {
        let slots = 1usize << (3 * n.log2_dim);
        let (b, lay) = (self.b, self.lay);
        // The node lies in the buffer (checked with its array).
        let value_mask = Mask(&b[node + 32..node + 32 + slots / 8]);
        let child_mask = Mask(&b[node + 32 + slots / 8..node + 32 + slots / 4]);
        let dim = (1usize << n.log2_dim) - 1;
        for s in 0..slots {
            let local = [s >> (2 * n.log2_dim), (s >> n.log2_dim) & dim, s & dim];
            let o = [0, 1, 2].map(|a| origin[a] + ((local[a] as i32) << n.child_total));
            let slot = node + n.table + lay.slot * s;
            let word = &b[slot..slot + lay.slot];
            if child_mask.on(s) {
                let offset = i64::from_le_bytes(word[..8].try_into().unwrap());
                if n.log2_dim == lay.upper.log2_dim {
                    let child = self.child(node, offset, 1, lay.lower.size, slot)?;
                    self.internal(child, o, &lay.lower)?;
                } else {
                    let leaf = self.child(node, offset, 0, lay.leaf_size, slot)?;
                    let _ = LEAF_MASK; // (the leaf's value mask: values suffice)
                    let mut values = Box::new([V::ZERO; 512]);
                    let width = 4 * V::COMPONENTS;
                    let at = leaf + lay.leaf_values;
                    let src = &b[at..at + 512 * width];
                    for (v, w) in values.iter_mut().zip(src.chunks_exact(width)) {
                        *v = value_at(w);
                    }
                    self.leaves.push(RawLeaf { origin: o, values });
                }
            } else {
                keep(
                    &mut self.tiles,
                    self.background,
                    RawTile {
                        origin: o,
                        log2_size: n.child_total,
                        value: value_at(word),
                        active: value_mask.on(s),
                    },
                );
            }
        }
        Ok(())
    }
}
