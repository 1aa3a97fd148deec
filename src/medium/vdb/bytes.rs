//! A bounds-checked little-endian reader over a file's bytes: every read checks the bytes
//! left and fails with [`VdbError::Truncated`] naming what it was reading.

use super::VdbError;
use super::error::corrupt;

/// A position in a byte slice.
#[derive(Clone)]
pub(super) struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    /// A cursor at `pos` (which may lie past the end: the first read then fails).
    pub fn at(bytes: &'a [u8], pos: usize) -> Cursor<'a> {
        Cursor { bytes, pos }
    }

    /// The current offset.
    pub fn pos(&self) -> usize {
        self.pos
    }

    /// The bytes left after the current offset.
    pub fn left(&self) -> usize {
        self.bytes.len().saturating_sub(self.pos)
    }

    /// The next `n` bytes.
    pub fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], VdbError> {
        if n > self.left() {
            return Err(VdbError::Truncated {
                what,
                offset: self.pos,
            });
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// The next `N` bytes as an array.
    pub fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], VdbError> {
        let s = self.take(N, what)?;
        let mut a = [0; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub fn u8(&mut self, what: &'static str) -> Result<u8, VdbError> {
        Ok(self.array::<1>(what)?[0])
    }

    pub fn u32(&mut self, what: &'static str) -> Result<u32, VdbError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    pub fn i32(&mut self, what: &'static str) -> Result<i32, VdbError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    pub fn i64(&mut self, what: &'static str) -> Result<i64, VdbError> {
        Ok(i64::from_le_bytes(self.array(what)?))
    }

    pub fn f32(&mut self, what: &'static str) -> Result<f32, VdbError> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }

    pub fn f64(&mut self, what: &'static str) -> Result<f64, VdbError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    pub fn vec3d(&mut self, what: &'static str) -> Result<[f64; 3], VdbError> {
        Ok([self.f64(what)?, self.f64(what)?, self.f64(what)?])
    }

    pub fn coord(&mut self, what: &'static str) -> Result<[i32; 3], VdbError> {
        Ok([self.i32(what)?, self.i32(what)?, self.i32(what)?])
    }

    /// An OpenVDB string: a `u32` length, then that many bytes (UTF-8 expected).
    pub fn string(&mut self, what: &'static str) -> Result<String, VdbError> {
        let start = self.pos;
        let n = self.u32(what)? as usize;
        let s = self.take(n, what)?;
        String::from_utf8(s.to_vec()).map_err(|_| corrupt(format!("{what} is not UTF-8"), start))
    }

    /// Skip `n` bytes.
    pub fn skip(&mut self, n: usize, what: &'static str) -> Result<(), VdbError> {
        self.take(n, what).map(|_| ())
    }
}

/// A node mask: bit `n` of the node's slots, in 64-bit words (OpenVDB's and NanoVDB's
/// layout, little-endian).
pub(super) struct Mask<'a>(pub &'a [u8]);

impl Mask<'_> {
    /// Whether bit `n` is on (`n` below the mask's size).
    pub fn on(&self, n: usize) -> bool {
        self.0[n >> 3] >> (n & 7) & 1 == 1
    }

    /// The number of bits on.
    pub fn count(&self) -> usize {
        self.0.iter().map(|b| b.count_ones() as usize).sum()
    }
}
