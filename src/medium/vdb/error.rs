//! What can go wrong reading a VDB file.

use std::fmt;

/// An error opening a `.vdb` or `.nvdb` file.
#[derive(Debug)]
#[non_exhaustive]
pub enum VdbError {
    /// The file could not be read.
    Io(std::io::Error),
    /// The file uses a feature this reader does not read (named).
    Unsupported {
        /// The feature, e.g. "point grid", "rotated transform", "Vec3 grid".
        feature: String,
    },
    /// The grid's content is not a density grid the medium can use: a value that is NaN,
    /// infinite or negative, nodes that overlap or are misaligned, coordinates beyond
    /// `±2^30`, a transform that is not finite and invertible.
    InvalidGrid {
        /// The grid's name.
        grid: String,
        /// What is wrong, naming the node or voxel.
        reason: String,
    },
    /// The file starts with neither OpenVDB's nor NanoVDB's magic number.
    NotVdb,
    /// The file ends inside a structure: it was cut short.
    Truncated {
        /// The structure being read, e.g. "a leaf's value mask".
        what: &'static str,
        /// The byte offset at which it starts (in the grid's buffer for a NanoVDB grid).
        offset: usize,
    },
    /// A structure holds a value that no valid file holds.
    Corrupt {
        /// What is wrong, e.g. "a root child at (3, 0, 0) is not aligned to 4096".
        what: String,
        /// The byte offset of the structure (in the grid's buffer for a NanoVDB grid).
        offset: usize,
    },
    /// The file has no grid of the name asked for.
    NoSuchGrid {
        /// The name asked for.
        name: String,
        /// The names of the file's grids.
        available: Vec<String>,
    },
    /// No grid name was given and the file has no float grid to take.
    NoFloatGrid {
        /// The file's grids, as (name, type).
        available: Vec<(String, String)>,
    },
    /// No grid name was given, no float grid is named `density` and there are several.
    AmbiguousGrid {
        /// The names of the float grids.
        float_grids: Vec<String>,
    },
    /// No grid name was given and the file has no Vec3 grid for a
    /// [`ChromaticVdbGrid`](crate::medium::ChromaticVdbGrid) to take.
    NoVec3Grid {
        /// The file's grids, as (name, type).
        available: Vec<(String, String)>,
    },
    /// No grid name was given, no Vec3 grid is named `density` and there are several.
    AmbiguousVec3Grid {
        /// The names of the Vec3 grids.
        vec3_grids: Vec<String>,
    },
}

impl fmt::Display for VdbError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            VdbError::Io(e) => write!(f, "cannot read the file: {e}"),
            VdbError::Unsupported { feature } => write!(f, "not supported: {feature}"),
            VdbError::InvalidGrid { grid, reason } => write!(f, "grid {grid:?}: {reason}"),
            VdbError::NotVdb => write!(f, "not an OpenVDB or NanoVDB file (no magic number)"),
            VdbError::Truncated { what, offset } => {
                write!(f, "the file ends inside {what} (at byte {offset})")
            }
            VdbError::Corrupt { what, offset } => {
                write!(f, "corrupt file: {what} (at byte {offset})")
            }
            VdbError::NoSuchGrid { name, available } => {
                write!(f, "no grid named {name:?}; the file has {available:?}")
            }
            VdbError::NoFloatGrid { available } => {
                write!(
                    f,
                    "no float grid in the file; it has (name, type) {available:?}"
                )?;
                let vec3 = |t: &str| {
                    let t = t.to_ascii_lowercase();
                    t.contains("vec3s") || t == "vec3f"
                };
                if available.iter().any(|(_, t)| vec3(t)) {
                    write!(
                        f,
                        " (ChromaticVdbGrid reads its Vec3 grids, one channel per component)"
                    )?;
                }
                Ok(())
            }
            VdbError::NoVec3Grid { available } => write!(
                f,
                "no Vec3 grid in the file; it has (name, type) {available:?}"
            ),
            VdbError::AmbiguousVec3Grid { vec3_grids } => write!(
                f,
                "no Vec3 grid named \"density\" and several Vec3 grids: {vec3_grids:?}; name one"
            ),
            VdbError::AmbiguousGrid { float_grids } => write!(
                f,
                "no float grid named \"density\" and several float grids: {float_grids:?}; name one"
            ),
        }
    }
}

impl std::error::Error for VdbError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            VdbError::Io(e) => Some(e),
            _ => None,
        }
    }
}

impl From<std::io::Error> for VdbError {
    fn from(e: std::io::Error) -> VdbError {
        VdbError::Io(e)
    }
}

/// A [`VdbError::Unsupported`] naming `feature`.
pub(super) fn unsupported(feature: impl Into<String>) -> VdbError {
    VdbError::Unsupported {
        feature: feature.into(),
    }
}

/// A [`VdbError::Corrupt`] at `offset`.
pub(super) fn corrupt(what: impl Into<String>, offset: usize) -> VdbError {
    VdbError::Corrupt {
        what: what.into(),
        offset,
    }
}
