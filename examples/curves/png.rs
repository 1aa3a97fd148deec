//! A minimal PNG encoder: 8-bit greyscale or RGB, no filtering, and a zlib stream of stored
//! (uncompressed) deflate blocks, so it needs no compression library. Files are about the
//! size of the raw pixels, which for the example's images is a few hundred kilobytes.
//! Follows the PNG specification (ISO/IEC 15948) and RFC 1950/1951.

/// The CRC-32 of PNG chunks (ISO 3309, polynomial 0xEDB88320 reflected), bitwise.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = (crc >> 1) ^ (0xedb8_8320 & (crc & 1).wrapping_neg());
        }
    }
    !crc
}

/// The Adler-32 checksum that ends a zlib stream.
pub fn adler32(bytes: &[u8]) -> u32 {
    const MOD: u32 = 65_521;
    let (mut a, mut b) = (1u32, 0u32);
    // 5552 bytes is the most that can be summed before `b` may overflow (RFC 1950's NMAX).
    for chunk in bytes.chunks(5552) {
        for &x in chunk {
            a += x as u32;
            b += a;
        }
        a %= MOD;
        b %= MOD;
    }
    (b << 16) | a
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let start = out.len();
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    let crc = crc32(&out[start..]);
    out.extend_from_slice(&crc.to_be_bytes());
}

/// `data` as a zlib stream of stored deflate blocks.
pub fn zlib_stored(data: &[u8]) -> Vec<u8> {
    const MAX_BLOCK: usize = 65_535;
    let mut out = Vec::with_capacity(data.len() + data.len() / MAX_BLOCK * 5 + 16);
    // CMF: deflate with a 32 KiB window; FLG: no dictionary, check bits making 0x7801 % 31 == 0.
    out.extend_from_slice(&[0x78, 0x01]);
    let mut blocks = data.chunks(MAX_BLOCK).peekable();
    if blocks.peek().is_none() {
        out.extend_from_slice(&[0x01, 0x00, 0x00, 0xff, 0xff]);
    }
    while let Some(block) = blocks.next() {
        let last = blocks.peek().is_none();
        out.push(last as u8); // BFINAL, BTYPE = 00 (stored)
        let len = block.len() as u16;
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&(!len).to_le_bytes());
        out.extend_from_slice(block);
    }
    out.extend_from_slice(&adler32(data).to_be_bytes());
    out
}

/// An 8-bit greyscale PNG of `width x height` pixels, row-major from the top.
pub fn encode_grey(width: u32, height: u32, pixels: &[u8]) -> Result<Vec<u8>, String> {
    encode(width, height, 1, pixels)
}

/// An 8-bit PNG of `width x height` pixels of `channels` bytes each, row-major from the
/// top: 1 is greyscale (colour type 0), 3 is RGB (colour type 2).
pub fn encode(width: u32, height: u32, channels: usize, pixels: &[u8]) -> Result<Vec<u8>, String> {
    let colour_type = match channels {
        1 => 0u8,
        3 => 2,
        _ => {
            return Err(format!(
                "a PNG pixel has 1 or 3 channels here, not {channels}"
            ));
        }
    };
    let (w, h) = (width as usize * channels, height as usize);
    if width == 0 || height == 0 || pixels.len() != w * h {
        return Err(format!(
            "a {width} x {height} PNG of {channels} channels needs {} bytes, got {}",
            w * h,
            pixels.len()
        ));
    }
    let mut raw = Vec::with_capacity((w + 1) * h);
    for row in pixels.chunks_exact(w) {
        raw.push(0); // filter type None
        raw.extend_from_slice(row);
    }
    let mut out = Vec::with_capacity(raw.len() + 128);
    out.extend_from_slice(b"\x89PNG\r\n\x1a\n");
    let mut ihdr = Vec::with_capacity(13);
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    // Bit depth 8, the colour type, deflate, adaptive filtering, no interlace.
    ihdr.extend_from_slice(&[8, colour_type, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &zlib_stored(&raw));
    chunk(&mut out, b"IEND", &[]);
    Ok(out)
}

/// Standard base64 (RFC 4648, with padding), for embedding a PNG in an SVG.
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for group in bytes.chunks(3) {
        let b = [
            group[0],
            *group.get(1).unwrap_or(&0),
            *group.get(2).unwrap_or(&0),
        ];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for i in 0..4 {
            if i <= group.len() {
                out.push(ALPHABET[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}
