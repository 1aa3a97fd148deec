//! Mitsuba's `.vol` grid files (format version 3, as read and written by Mitsuba 3's
//! `VolumeGrid` and documented with its `gridvolume` plugin).
//!
//! All numbers are little endian:
//!
//! | bytes | content |
//! | --- | --- |
//! | 0..3 | `'V'`, `'O'`, `'L'` |
//! | 3 | the format version, 3 |
//! | 4..8 | the encoding, an `i32`: 1 for `f32` samples |
//! | 8..20 | the resolution `xres`, `yres`, `zres`, three `i32` |
//! | 20..24 | the number of channels, an `i32` (1 for [`VoxelGrid`], `N` for [`ChromaticVoxelGrid`]) |
//! | 24..48 | the bounding box, six `f32`: `xmin, ymin, zmin, xmax, ymax, zmax` |
//! | 48.. | `xres * yres * zres * channels` `f32` samples, channel fastest, then x, y, z |

use super::VoxelGrid;
use crate::error::ParamError;
use crate::medium::Aabb;
use crate::medium::ChromaticVoxelGrid;
use glam::Vec3;
use std::fmt;
use std::path::Path;

const MAGIC: [u8; 3] = *b"VOL";
const VERSION: u8 = 3;
/// The encoding of `f32` samples, the only one Mitsuba 3 reads.
const ENCODING_F32: i32 = 1;
/// The size of the header in bytes.
const HEADER_LEN: usize = 48;

/// An error reading or writing a Mitsuba `.vol` grid file.
#[derive(Debug)]
#[non_exhaustive]
pub enum VolError {
    /// Reading or writing the file failed.
    Io(std::io::Error),
    /// The file does not start with the bytes `VOL`.
    BadMagic,
    /// The format version is not 3.
    UnsupportedVersion(u8),
    /// The encoding is not 1 (`f32` samples).
    UnsupportedEncoding(i32),
    /// The number of channels is not 1 (only density grids are read).
    UnsupportedChannels(i32),
    /// The number of channels is not the chromatic grid's
    /// ([`ChromaticVoxelGrid`]`::<N>::from_vol_bytes`).
    ChannelCount {
        /// The grid's channel count `N`.
        expected: i32,
        /// The file's.
        got: i32,
    },
    /// A resolution is zero or negative.
    InvalidSize {
        /// The resolution along x.
        x: i32,
        /// The resolution along y.
        y: i32,
        /// The resolution along z.
        z: i32,
    },
    /// The number of samples, or their size in bytes, overflows `usize`.
    Overflow,
    /// The file is shorter than its header says.
    Truncated {
        /// The length in bytes the header calls for (the header's own length, 48, when the
        /// header itself is cut short).
        expected: usize,
        /// The file's length in bytes.
        got: usize,
    },
    /// The file is longer than its header says: its resolution or channel count is likely
    /// wrong.
    TrailingData {
        /// The length in bytes the header calls for.
        expected: usize,
        /// The file's length in bytes.
        got: usize,
    },
    /// The bounding box or a sample is invalid (inverted or NaN bounds, a NaN, infinite or
    /// negative density).
    InvalidGrid(ParamError),
}

impl fmt::Display for VolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            VolError::Io(e) => write!(f, "volume file i/o error: {e}"),
            VolError::BadMagic => f.write_str("not a volume file: it does not start with 'VOL'"),
            VolError::UnsupportedVersion(v) => {
                write!(
                    f,
                    "unsupported volume file version {v}, only {VERSION} is supported"
                )
            }
            VolError::UnsupportedEncoding(e) => write!(
                f,
                "unsupported volume encoding {e}, only {ENCODING_F32} (float32) is supported"
            ),
            VolError::UnsupportedChannels(c) => {
                write!(f, "unsupported channel count {c}, only 1 is supported")
            }
            VolError::ChannelCount { expected, got } => {
                write!(f, "the file has {got} channels, the grid {expected}")
            }
            VolError::InvalidSize { x, y, z } => {
                write!(
                    f,
                    "invalid volume resolution {x} x {y} x {z}, must be positive"
                )
            }
            VolError::Overflow => f.write_str("volume resolution overflows the address space"),
            VolError::Truncated { expected, got } => {
                write!(
                    f,
                    "truncated volume file: expected {expected} bytes, got {got}"
                )
            }
            VolError::TrailingData { expected, got } => write!(
                f,
                "volume file has trailing data: expected {expected} bytes, got {got}"
            ),
            VolError::InvalidGrid(e) => write!(f, "invalid volume data: {e}"),
        }
    }
}

impl std::error::Error for VolError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            VolError::Io(e) => Some(e),
            VolError::InvalidGrid(e) => Some(e),
            _ => None,
        }
    }
}

impl From<std::io::Error> for VolError {
    fn from(e: std::io::Error) -> VolError {
        VolError::Io(e)
    }
}

/// A cursor over the header; running out of bytes is a truncated header.
struct Header<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Header<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], VolError> {
        let field = self
            .bytes
            .get(self.at..self.at + N)
            .and_then(|s| <[u8; N]>::try_from(s).ok())
            .ok_or(VolError::Truncated {
                expected: HEADER_LEN,
                got: self.bytes.len(),
            })?;
        self.at += N;
        Ok(field)
    }

    fn i32(&mut self) -> Result<i32, VolError> {
        self.take().map(i32::from_le_bytes)
    }

    fn f32(&mut self) -> Result<f32, VolError> {
        self.take().map(f32::from_le_bytes)
    }

    fn vec3(&mut self) -> Result<Vec3, VolError> {
        Ok(Vec3::new(self.f32()?, self.f32()?, self.f32()?))
    }
}

impl VoxelGrid {
    /// The grid stored in the `.vol` file at `path` (see [`from_vol_bytes`](Self::from_vol_bytes)).
    pub fn read_vol(path: impl AsRef<Path>) -> Result<VoxelGrid, VolError> {
        VoxelGrid::from_vol_bytes(&std::fs::read(path)?)
    }

    /// Write the grid to `path` as a `.vol` file (see [`to_vol_bytes`](Self::to_vol_bytes)),
    /// replacing any file there.
    pub fn write_vol(&self, path: impl AsRef<Path>) -> Result<(), VolError> {
        Ok(std::fs::write(path, self.to_vol_bytes())?)
    }

    /// The grid stored in the bytes of a Mitsuba `.vol` file: version 3, float32 encoding,
    /// one channel, the samples x fastest. The majorant grid has the default resolution.
    ///
    /// The header is checked field by field, in file order, and the file's length against
    /// the resolution before anything is allocated; the grid is then validated as
    /// [`VoxelGrid::new`] does. Every malformed input is an error, never a panic. Unlike
    /// Mitsuba, which ignores them, bytes past the samples are an error
    /// ([`VolError::TrailingData`]): they mean the header does not describe the data.
    ///
    /// ```
    /// use nulltrack::{Aabb, VoxelGrid};
    /// let grid = VoxelGrid::new([2, 1, 1], Aabb::unit(), vec![0.5, 2.0]).unwrap();
    /// let bytes = grid.to_vol_bytes();
    /// assert_eq!(&bytes[..4], b"VOL\x03");
    /// assert_eq!(bytes.len(), 48 + 2 * 4);
    /// let back = VoxelGrid::from_vol_bytes(&bytes).unwrap();
    /// assert!(back.samples().eq(grid.samples()));
    /// assert!(VoxelGrid::from_vol_bytes(&bytes[..50]).is_err());
    /// ```
    pub fn from_vol_bytes(bytes: &[u8]) -> Result<VoxelGrid, VolError> {
        let parsed = parse(bytes, |c| {
            if c == 1 {
                Ok(())
            } else {
                Err(VolError::UnsupportedChannels(c))
            }
        })?;
        let data = parsed
            .samples
            .iter()
            .map(|&b| f32::from_le_bytes(b))
            .collect();
        VoxelGrid::new(parsed.resolution, parsed.bounds, data).map_err(VolError::InvalidGrid)
    }

    /// The grid as the bytes of a Mitsuba `.vol` file: version 3, float32 encoding, one
    /// channel, the bounds and the samples x fastest. Mitsuba 3 reads it as a `gridvolume`.
    pub fn to_vol_bytes(&self) -> Vec<u8> {
        let samples = self.samples();
        let len = samples.len();
        write(self.res, 1, self.bounds, len, samples)
    }
}

/// What a `.vol` file holds once its header is checked.
struct Parsed<'a> {
    resolution: [usize; 3],
    bounds: Aabb,
    /// The samples' bytes, `resolution` voxels of the channel count the caller accepted.
    samples: &'a [[u8; 4]],
}

/// The header of `bytes` checked field by field, in file order (`channels` judges the
/// channel count), and the file's length against it before anything is allocated.
fn parse(
    bytes: &[u8],
    channels: impl FnOnce(i32) -> Result<(), VolError>,
) -> Result<Parsed<'_>, VolError> {
    let mut header = Header { bytes, at: 0 };
    if header.take::<3>()? != MAGIC {
        return Err(VolError::BadMagic);
    }
    let [version] = header.take::<1>()?;
    if version != VERSION {
        return Err(VolError::UnsupportedVersion(version));
    }
    let encoding = header.i32()?;
    if encoding != ENCODING_F32 {
        return Err(VolError::UnsupportedEncoding(encoding));
    }
    let (x, y, z) = (header.i32()?, header.i32()?, header.i32()?);
    if x <= 0 || y <= 0 || z <= 0 {
        return Err(VolError::InvalidSize { x, y, z });
    }
    let count = header.i32()?;
    channels(count)?;
    let (min, max) = (header.vec3()?, header.vec3()?);
    debug_assert_eq!(header.at, HEADER_LEN);

    // Positive `i32`s convert to `usize` on every platform Rust supports (`usize` has
    // at least 32 bits there); the products may still overflow. The accepted channel
    // count is positive.
    let resolution = [x as usize, y as usize, z as usize];
    let expected = resolution[0]
        .checked_mul(resolution[1])
        .and_then(|n| n.checked_mul(resolution[2]))
        .and_then(|n| n.checked_mul(count as usize))
        .and_then(|n| n.checked_mul(size_of::<f32>()))
        .and_then(|n| n.checked_add(HEADER_LEN))
        .ok_or(VolError::Overflow)?;
    let got = bytes.len();
    if got < expected {
        return Err(VolError::Truncated { expected, got });
    }
    if got > expected {
        return Err(VolError::TrailingData { expected, got });
    }
    let bounds = Aabb::new(min, max).map_err(VolError::InvalidGrid)?;
    let (samples, rest) = bytes[HEADER_LEN..].as_chunks::<4>();
    debug_assert!(rest.is_empty());
    Ok(Parsed {
        resolution,
        bounds,
        samples,
    })
}

/// The bytes of a `.vol` file of resolution `res` (each within `1..=i32::MAX`) with
/// `channels` channels over `bounds`, from its `len` samples (channel fastest, then x, y, z).
fn write(
    res: [usize; 3],
    channels: i32,
    bounds: Aabb,
    len: usize,
    samples: impl Iterator<Item = f32>,
) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(HEADER_LEN + len * size_of::<f32>());
    bytes.extend_from_slice(&MAGIC);
    bytes.push(VERSION);
    bytes.extend_from_slice(&ENCODING_F32.to_le_bytes());
    for n in res {
        bytes.extend_from_slice(&(n as i32).to_le_bytes());
    }
    bytes.extend_from_slice(&channels.to_le_bytes());
    for v in bounds
        .min()
        .to_array()
        .into_iter()
        .chain(bounds.max().to_array())
    {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    for v in samples {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    bytes
}

impl<const N: usize> ChromaticVoxelGrid<N> {
    /// The grid stored in the `N`-channel `.vol` file at `path` (see
    /// [`from_vol_bytes`](Self::from_vol_bytes)).
    pub fn read_vol(path: impl AsRef<Path>) -> Result<ChromaticVoxelGrid<N>, VolError> {
        ChromaticVoxelGrid::from_vol_bytes(&std::fs::read(path)?)
    }

    /// Write the grid to `path` as an `N`-channel `.vol` file (see
    /// [`to_vol_bytes`](Self::to_vol_bytes)), replacing any file there.
    pub fn write_vol(&self, path: impl AsRef<Path>) -> Result<(), VolError> {
        Ok(std::fs::write(path, self.to_vol_bytes())?)
    }

    /// The grid stored in the bytes of a Mitsuba `.vol` file of `N` channels (version 3,
    /// float32), the samples channel fastest, then x, y, z, as Mitsuba 3's `VolumeGrid`
    /// reads them (a 3-channel file is the RGB `albedo` or `sigma_t` of its
    /// `gridvolume`). Checked as [`VoxelGrid::from_vol_bytes`] is; a file of another
    /// channel count is [`VolError::ChannelCount`].
    ///
    /// ```
    /// use nulltrack::medium::ChromaticVoxelGrid;
    /// use nulltrack::Aabb;
    /// let rgb = ChromaticVoxelGrid::new([2, 1, 1], Aabb::unit(), vec![[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]])
    ///     .unwrap();
    /// let bytes = rgb.to_vol_bytes();
    /// assert_eq!(i32::from_le_bytes(bytes[20..24].try_into().unwrap()), 3);
    /// assert_eq!(f32::from_le_bytes(bytes[48 + 4 * 4..48 + 5 * 4].try_into().unwrap()), 4.0);
    /// let back = ChromaticVoxelGrid::<3>::from_vol_bytes(&bytes).unwrap();
    /// assert!(back.samples().eq(rgb.samples()));
    /// assert!(ChromaticVoxelGrid::<1>::from_vol_bytes(&bytes).is_err());
    /// ```
    pub fn from_vol_bytes(bytes: &[u8]) -> Result<ChromaticVoxelGrid<N>, VolError> {
        let expected = i32::try_from(N).unwrap_or(i32::MAX);
        let parsed = parse(bytes, |got| {
            if got == expected && N > 0 {
                Ok(())
            } else {
                Err(VolError::ChannelCount { expected, got })
            }
        })?;
        let data = parsed
            .samples
            .chunks_exact(N)
            .map(|v| core::array::from_fn(|c| f32::from_le_bytes(v[c])))
            .collect();
        ChromaticVoxelGrid::new(parsed.resolution, parsed.bounds, data)
            .map_err(VolError::InvalidGrid)
    }

    /// The grid as the bytes of a Mitsuba `.vol` file of `N` channels: version 3, float32,
    /// the bounds, the samples channel fastest, then x, y, z.
    pub fn to_vol_bytes(&self) -> Vec<u8> {
        let [nx, ny, nz] = self.resolution();
        // `ChromaticVoxelGrid` has at least one channel, each within `VoxelGrid`'s limits;
        // a channel count above `i32::MAX` could not be written.
        let channels = i32::try_from(N).unwrap_or(i32::MAX);
        write(
            self.resolution(),
            channels,
            self.bounds(),
            nx * ny * nz * N,
            self.samples().flatten(),
        )
    }
}
