//! The codecs of VDB files: zlib (miniz_oxide) and Blosc 1 frames (parsed here; their LZ4
//! blocks decoded by lz4_flex, their zlib blocks by miniz_oxide).
//!
//! No pure-Rust Blosc decoder is on the registry (the `blosc` crates bind the C library), so
//! the frame format is read here from its specification: a 16-byte header (format version,
//! codec version, flags, type size, uncompressed size, block size, compressed size), then,
//! unless the frame is a plain copy, one `i32` start offset per block; each block holds one
//! stream, or one per byte of the type size (split), each a `i32` size then the codec's
//! bytes (the size equal to the stream's length: stored); the streams of a byte-shuffled
//! block are unshuffled at the end. Blosc 1 (c-blosc 1.x, which OpenVDB and NanoVDB link)
//! has no run streams (a size of zero or less, Blosc 2's): they are refused, so every byte a
//! frame decodes to costs at least 1/1032 of a byte of it ([`MAX_EXPANSION`]).
//!
//! Every decoder is told the exact decompressed size (from the grid's topology or the file's
//! metadata) and fails with a typed error when the data decode to anything else.

use super::VdbError;
use super::error::{corrupt, unsupported};

/// The largest ratio of decoded to encoded bytes of the codecs read: deflate's (a length
/// code of at most 258 bytes in about 2 bits: 1032 to 1); LZ4's is 255 to 1.
pub(super) const MAX_EXPANSION: usize = 1032;

/// Decompress a zlib stream of exactly `expected` bytes.
pub(super) fn zlib(src: &[u8], expected: usize, offset: usize) -> Result<Vec<u8>, VdbError> {
    // The output grows with what the data decode to, never past `expected`.
    let out = miniz_oxide::inflate::decompress_to_vec_zlib_with_limit(src, expected)
        .map_err(|e| corrupt(format!("zlib data do not decode ({:?})", e.status), offset))?;
    if out.len() != expected {
        return Err(corrupt(
            format!(
                "zlib data decode to {} bytes, {expected} expected",
                out.len()
            ),
            offset,
        ));
    }
    Ok(out)
}

/// Blosc's header flags.
const DOSHUFFLE: u8 = 0x1;
const MEMCPYED: u8 = 0x2;
const DOBITSHUFFLE: u8 = 0x4;
const DONT_SPLIT: u8 = 0x10;
const HEADER: usize = 16;
/// c-blosc's split thresholds (a block is split into one stream per byte of the type when
/// the type has at most 16 bytes and the block at least 128 elements).
const MAX_SPLITS: usize = 16;
const MIN_BUFFERSIZE: usize = 128;

/// The codec named by a Blosc header's flags.
fn blosc_codec_name(code: u8) -> &'static str {
    match code {
        0 => "blosclz",
        1 => "lz4",
        2 => "snappy",
        3 => "zlib",
        4 => "zstd",
        _ => "unknown",
    }
}

/// Decompress one Blosc 1 frame of exactly `expected` bytes.
pub(super) fn blosc(src: &[u8], expected: usize, offset: usize) -> Result<Vec<u8>, VdbError> {
    let bad = |what: String| corrupt(format!("Blosc frame: {what}"), offset);
    if src.len() < HEADER {
        return Err(VdbError::Truncated {
            what: "a Blosc frame's header",
            offset,
        });
    }
    let version = src[0];
    let flags = src[2];
    let typesize = src[3] as usize;
    let word = |at: usize| u32::from_le_bytes([src[at], src[at + 1], src[at + 2], src[at + 3]]);
    let nbytes = word(4) as usize;
    let blocksize = word(8) as usize;
    let cbytes = word(12) as usize;
    if version == 0 || version > 2 {
        return Err(unsupported(format!(
            "Blosc frame format version {version} (Blosc 1 frames, versions 1 and 2, are read)"
        )));
    }
    if nbytes != expected {
        return Err(bad(format!("holds {nbytes} bytes, {expected} expected")));
    }
    if cbytes > src.len() || cbytes < HEADER {
        return Err(bad(format!(
            "says it has {cbytes} bytes, the chunk has {}",
            src.len()
        )));
    }
    let src = &src[..cbytes];
    let mut out = vec![0u8; nbytes];
    if flags & MEMCPYED != 0 {
        if cbytes != HEADER + nbytes {
            return Err(bad(format!(
                "a plain copy of {nbytes} bytes in {cbytes} bytes"
            )));
        }
        out.copy_from_slice(&src[HEADER..]);
        return Ok(out);
    }
    if nbytes == 0 {
        return Ok(out);
    }
    if flags & DOBITSHUFFLE != 0 && flags & DOSHUFFLE == 0 {
        return Err(unsupported("Blosc bit-shuffle"));
    }
    if flags & DOBITSHUFFLE != 0 {
        return Err(unsupported("Blosc 2 extended header"));
    }
    let code = flags >> 5;
    if !matches!(code, 1 | 3) {
        return Err(unsupported(format!(
            "Blosc codec {} (lz4 and zlib are read)",
            blosc_codec_name(code)
        )));
    }
    if typesize == 0 {
        return Err(bad("type size 0".into()));
    }
    if blocksize == 0 {
        return Err(bad("block size 0".into()));
    }
    let nblocks = nbytes.div_ceil(blocksize);
    // Each block start takes 4 bytes of the frame: a bound on the loop below.
    if nblocks > (cbytes - HEADER) / 4 {
        return Err(bad(format!("{nblocks} blocks in {cbytes} bytes")));
    }
    let shuffle = flags & DOSHUFFLE != 0 && typesize > 1;
    let mut tmp = vec![0u8; if shuffle { blocksize.min(nbytes) } else { 0 }];
    for b in 0..nblocks {
        let at = HEADER + 4 * b;
        let start = word(at) as usize;
        let bstart = b * blocksize;
        let bsize = blocksize.min(nbytes - bstart);
        let leftover = bsize < blocksize;
        let dest = &mut out[bstart..bstart + bsize];
        let streams = if flags & DONT_SPLIT == 0
            && typesize <= MAX_SPLITS
            && blocksize / typesize >= MIN_BUFFERSIZE
            && !leftover
        {
            typesize
        } else {
            1
        };
        let target: &mut [u8] = if shuffle { &mut tmp[..bsize] } else { dest };
        let neblock = bsize / streams;
        let mut pos = start;
        for s in 0..streams {
            if pos.checked_add(4).is_none_or(|e| e > src.len()) {
                return Err(bad(format!("block {b} starts past the frame")));
            }
            let csize = i32::from_le_bytes([src[pos], src[pos + 1], src[pos + 2], src[pos + 3]]);
            pos += 4;
            let part = &mut target[s * neblock..(s + 1) * neblock];
            if csize <= 0 {
                return Err(bad(format!(
                    "block {b} stream {s} of size {csize} (a Blosc 2 run)"
                )));
            }
            let csize = csize as usize;
            if csize > src.len() - pos {
                return Err(bad(format!("block {b} stream {s} ends past the frame")));
            }
            let data = &src[pos..pos + csize];
            pos += csize;
            if csize == neblock {
                part.copy_from_slice(data);
            } else if code == 1 {
                let n = lz4_flex::block::decompress_into(data, part)
                    .map_err(|e| bad(format!("block {b}: LZ4 data do not decode ({e})")))?;
                if n != neblock {
                    return Err(bad(format!(
                        "block {b}: LZ4 data decode to {n} bytes, {neblock} expected"
                    )));
                }
            } else {
                part.copy_from_slice(&zlib(data, neblock, offset)?);
            }
        }
        if shuffle {
            let dest = &mut out[bstart..bstart + bsize];
            let n = bsize / typesize;
            for (i, chunk) in dest[..n * typesize].chunks_exact_mut(typesize).enumerate() {
                for (j, byte) in chunk.iter_mut().enumerate() {
                    *byte = tmp[j * n + i];
                }
            }
            dest[n * typesize..].copy_from_slice(&tmp[n * typesize..bsize]);
        }
    }
    Ok(out)
}

/// The `f32` of an IEEE half float's bits.
pub(super) fn half_to_f32(bits: u16) -> f32 {
    half::f16::from_bits(bits).to_f32()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_floats() {
        assert_eq!(half_to_f32(0x3c00), 1.0);
        assert_eq!(half_to_f32(0xc000), -2.0);
        assert_eq!(half_to_f32(0x0001), 2f32.powi(-24));
        assert!(half_to_f32(0x7e00).is_nan());
    }

    #[test]
    fn blosc_plain_copy_and_errors() {
        let mut frame = vec![2, 1, MEMCPYED, 4];
        frame.extend_from_slice(&8u32.to_le_bytes());
        frame.extend_from_slice(&8u32.to_le_bytes());
        frame.extend_from_slice(&24u32.to_le_bytes());
        frame.extend_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(blosc(&frame, 8, 0).unwrap(), vec![1, 2, 3, 4, 5, 6, 7, 8]);
        assert!(matches!(blosc(&frame, 9, 0), Err(VdbError::Corrupt { .. })));
        assert!(matches!(
            blosc(&frame[..20], 8, 0),
            Err(VdbError::Corrupt { .. })
        ));
        // A zstd frame is refused by name.
        frame[2] = 4 << 5;
        match blosc(&frame, 8, 0) {
            Err(VdbError::Unsupported { feature }) => assert!(feature.contains("zstd")),
            other => panic!("{other:?}"),
        }
    }

    /// A Blosc 1 frame header: version 2, LZ4, `flags`, type size 4.
    fn header(flags: u8, nbytes: u32, blocksize: u32, cbytes: u32) -> Vec<u8> {
        let mut f = vec![2, 1, flags | 1 << 5, 4];
        for w in [nbytes, blocksize, cbytes] {
            f.extend_from_slice(&w.to_le_bytes());
        }
        f
    }

    #[test]
    fn blosc_streams_stored_and_hostile() {
        // One block of one stored stream (DONT_SPLIT), byte-shuffled: 2 floats.
        let values = [1.0f32, -2.5];
        let mut shuffled = vec![0u8; 8];
        for (i, v) in values.iter().enumerate() {
            for (j, b) in v.to_le_bytes().iter().enumerate() {
                shuffled[j * 2 + i] = *b;
            }
        }
        let mut f = header(DOSHUFFLE | DONT_SPLIT, 8, 8, 16 + 4 + 4 + 8);
        f.extend_from_slice(&20u32.to_le_bytes());
        f.extend_from_slice(&8i32.to_le_bytes());
        f.extend_from_slice(&shuffled);
        let out = blosc(&f, 8, 0).unwrap();
        let back: Vec<f32> = out
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        assert_eq!(back, values);
        // A run stream (Blosc 2's): refused, whatever it claims.
        let mut run = f.clone();
        run[20..24].copy_from_slice(&0i32.to_le_bytes());
        assert!(matches!(blosc(&run, 8, 0), Err(VdbError::Corrupt { .. })));
        // A block starting past the frame, a stream ending past it, more blocks than the
        // frame has offsets for: errors, no panic.
        for (at, v) in [(16, 1000u32), (20, 9), (8, 1)] {
            let mut bad = f.clone();
            bad[at..at + 4].copy_from_slice(&v.to_le_bytes());
            assert!(blosc(&bad, 8, 0).is_err(), "{at}");
        }
        // A huge claimed size is checked against the size expected before any allocation.
        let huge = header(0, u32::MAX, u32::MAX, 16);
        assert!(matches!(blosc(&huge, 8, 0), Err(VdbError::Corrupt { .. })));
    }

    #[test]
    fn zlib_size_is_checked() {
        // zlib of "abc" (stored block).
        let z = [
            0x78, 0x01, 0x01, 0x03, 0x00, 0xfc, 0xff, b'a', b'b', b'c', 0x02, 0x4d, 0x01, 0x27,
        ];
        assert_eq!(zlib(&z, 3, 0).unwrap(), b"abc");
        assert!(zlib(&z, 2, 0).is_err());
        assert!(zlib(&z, 4, 0).is_err());
        assert!(zlib(&z[..8], 3, 0).is_err());
    }
}
