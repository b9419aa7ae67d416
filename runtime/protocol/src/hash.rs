//! The content hash of a tagged input (version 2): BLAKE2b with an 8-byte digest (RFC 7693,
//! no key), read as a little-endian `u64`. Python has it in its standard library:
//! `int.from_bytes(hashlib.blake2b(data, digest_size=8).digest(), "little")`.
//!
//! What is hashed: an image's `width` and `height` as little-endian `u32`s, then its RGB8
//! bytes; a cloud's point count as a little-endian `u32`, then its `f32` bytes. The sizes
//! go first so that the same bytes in another shape hash differently.

/// BLAKE2b's initialisation vector (the SHA-512 one).
const IV: [u64; 8] = [
    0x6a09_e667_f3bc_c908,
    0xbb67_ae85_84ca_a73b,
    0x3c6e_f372_fe94_f82b,
    0xa54f_f53a_5f1d_36f1,
    0x510e_527f_ade6_82d1,
    0x9b05_688c_2b3e_6c1f,
    0x1f83_d9ab_fb41_bd6b,
    0x5be0_cd19_137e_2179,
];

/// The message word order of each round (rounds 10 and 11 repeat rounds 0 and 1).
const SIGMA: [[usize; 16]; 10] = [
    [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15],
    [14, 10, 4, 8, 9, 15, 13, 6, 1, 12, 0, 2, 11, 7, 5, 3],
    [11, 8, 12, 0, 5, 2, 15, 13, 10, 14, 3, 6, 7, 1, 9, 4],
    [7, 9, 3, 1, 13, 12, 11, 14, 2, 6, 5, 10, 4, 0, 15, 8],
    [9, 0, 5, 7, 2, 4, 10, 15, 14, 1, 11, 12, 6, 8, 3, 13],
    [2, 12, 6, 10, 0, 11, 8, 3, 4, 13, 7, 5, 15, 14, 1, 9],
    [12, 5, 1, 15, 14, 13, 4, 10, 0, 7, 6, 3, 9, 2, 8, 11],
    [13, 11, 7, 14, 12, 1, 3, 9, 5, 0, 15, 4, 8, 6, 2, 10],
    [6, 15, 14, 9, 11, 3, 0, 8, 12, 2, 13, 7, 1, 4, 10, 5],
    [10, 2, 8, 4, 7, 6, 1, 5, 15, 11, 9, 14, 3, 12, 13, 0],
];

const BLOCK: usize = 128;

/// Digest bytes: 8, one `u64`.
const DIGEST: u64 = 8;

/// A BLAKE2b-64 hash fed in pieces.
#[derive(Clone, Debug)]
pub struct ContentHasher {
    h: [u64; 8],
    /// Bytes compressed so far.
    counter: u128,
    buffer: [u8; BLOCK],
    filled: usize,
}

impl Default for ContentHasher {
    fn default() -> Self {
        Self::new()
    }
}

impl ContentHasher {
    /// An empty hash.
    pub fn new() -> Self {
        let mut h = IV;
        // Parameter block: digest length, no key, fan-out 1, depth 1.
        h[0] ^= 0x0101_0000 ^ DIGEST;
        Self {
            h,
            counter: 0,
            buffer: [0; BLOCK],
            filled: 0,
        }
    }

    /// Feeds `data`.
    pub fn update(&mut self, mut data: &[u8]) {
        while !data.is_empty() {
            // The last block is compressed by `finish` with the final flag: a full buffer
            // is compressed only once more data follows.
            if self.filled == BLOCK {
                self.counter += BLOCK as u128;
                let block = self.buffer;
                self.compress(&block, false);
                self.filled = 0;
            }
            let take = (BLOCK - self.filled).min(data.len());
            self.buffer[self.filled..self.filled + take].copy_from_slice(&data[..take]);
            self.filled += take;
            data = &data[take..];
        }
    }

    /// The digest, as a little-endian `u64`.
    pub fn finish(mut self) -> u64 {
        self.counter += self.filled as u128;
        self.buffer[self.filled..].fill(0);
        let block = self.buffer;
        self.compress(&block, true);
        self.h[0]
    }

    fn compress(&mut self, block: &[u8; BLOCK], last: bool) {
        let mut m = [0u64; 16];
        for (word, bytes) in m.iter_mut().zip(block.chunks_exact(8)) {
            let mut b = [0; 8];
            b.copy_from_slice(bytes);
            *word = u64::from_le_bytes(b);
        }
        let mut v = [0u64; 16];
        v[..8].copy_from_slice(&self.h);
        v[8..].copy_from_slice(&IV);
        // The counter's two halves: the casts keep 64 bits each on purpose.
        v[12] ^= self.counter as u64;
        v[13] ^= (self.counter >> 64) as u64;
        if last {
            v[14] = !v[14];
        }
        for round in 0..12 {
            let s = &SIGMA[round % 10];
            mix(&mut v, [0, 4, 8, 12], m[s[0]], m[s[1]]);
            mix(&mut v, [1, 5, 9, 13], m[s[2]], m[s[3]]);
            mix(&mut v, [2, 6, 10, 14], m[s[4]], m[s[5]]);
            mix(&mut v, [3, 7, 11, 15], m[s[6]], m[s[7]]);
            mix(&mut v, [0, 5, 10, 15], m[s[8]], m[s[9]]);
            mix(&mut v, [1, 6, 11, 12], m[s[10]], m[s[11]]);
            mix(&mut v, [2, 7, 8, 13], m[s[12]], m[s[13]]);
            mix(&mut v, [3, 4, 9, 14], m[s[14]], m[s[15]]);
        }
        for (i, h) in self.h.iter_mut().enumerate() {
            *h ^= v[i] ^ v[i + 8];
        }
    }
}

/// The mixing function G on four words of the state.
fn mix(v: &mut [u64; 16], [a, b, c, d]: [usize; 4], x: u64, y: u64) {
    v[a] = v[a].wrapping_add(v[b]).wrapping_add(x);
    v[d] = (v[d] ^ v[a]).rotate_right(32);
    v[c] = v[c].wrapping_add(v[d]);
    v[b] = (v[b] ^ v[c]).rotate_right(24);
    v[a] = v[a].wrapping_add(v[b]).wrapping_add(y);
    v[d] = (v[d] ^ v[a]).rotate_right(16);
    v[c] = v[c].wrapping_add(v[d]);
    v[b] = (v[b] ^ v[c]).rotate_right(63);
}

/// The BLAKE2b-64 of `data`.
pub fn blake2b_64(data: &[u8]) -> u64 {
    let mut hasher = ContentHasher::new();
    hasher.update(data);
    hasher.finish()
}

/// The content hash of an RGB8 image: its size, then its bytes.
pub fn image_hash(width: u32, height: u32, rgb: &[u8]) -> u64 {
    let mut hasher = ContentHasher::new();
    hasher.update(&width.to_le_bytes());
    hasher.update(&height.to_le_bytes());
    hasher.update(rgb);
    hasher.finish()
}

/// The content hash of a cloud of `points.len() / 12` points: the count, then the `f32`
/// bytes as they travel (`x, y, z` per point).
pub fn cloud_hash(points: &[u8]) -> u64 {
    let count = u32::try_from(points.len() / 12).unwrap_or(u32::MAX);
    let mut hasher = ContentHasher::new();
    hasher.update(&count.to_le_bytes());
    hasher.update(points);
    hasher.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `int.from_bytes(hashlib.blake2b(data, digest_size=8).digest(), "little")`, CPython
    /// 3.11, for the first `n` bytes of `(i·7 + 3) mod 256`.
    #[test]
    fn agrees_with_pythons_hashlib() {
        let data: [u8; 1000] = core::array::from_fn(|i| ((i * 7 + 3) & 0xff) as u8);
        assert_eq!(blake2b_64(b""), 0xb4b2_7974_57a0_a6e4);
        assert_eq!(blake2b_64(b"abc"), 0x5995_d533_d814_bbd8);
        for (n, want) in [
            (127, 0x2c06_ba5f_6495_7a5c),
            (128, 0xaeb2_ce70_a575_085a),
            (129, 0x93f9_e127_8eec_f779),
            (256, 0xa695_6b2e_3663_cc27),
            (1000, 0x7b9d_af69_3c9f_39d6),
        ] {
            assert_eq!(blake2b_64(&data[..n]), want, "{n} bytes");
        }
    }

    #[test]
    fn pieces_hash_as_the_whole() {
        let data: [u8; 1000] = core::array::from_fn(|i| (i % 251) as u8);
        for split in [0, 1, 127, 128, 129, 500, 999, 1000] {
            let mut hasher = ContentHasher::new();
            hasher.update(&data[..split]);
            hasher.update(&data[split..]);
            assert_eq!(hasher.finish(), blake2b_64(&data), "split at {split}");
        }
    }

    /// The same sizes and bytes hashed by Python:
    /// `blake2b(struct.pack('<II', 4, 3) + bytes(range(36)))` and
    /// `blake2b(struct.pack('<I', 2) + struct.pack('<6f', 0.5, -1, 2, 3.25, 0, 1e-3))`.
    #[test]
    fn image_and_cloud_hashes_agree_with_python() {
        let rgb: [u8; 36] = core::array::from_fn(|i| i as u8);
        assert_eq!(image_hash(4, 3, &rgb), 0xd44f_0f33_ab52_9dbe);
        let mut points = [0u8; 24];
        for (chunk, v) in points
            .chunks_exact_mut(4)
            .zip([0.5f32, -1.0, 2.0, 3.25, 0.0, 1e-3])
        {
            chunk.copy_from_slice(&v.to_le_bytes());
        }
        assert_eq!(cloud_hash(&points), 0x3393_432e_9a5d_be35);
        // The shape is hashed: the same bytes as a 3 × 4 image differ.
        assert_ne!(image_hash(3, 4, &rgb), image_hash(4, 3, &rgb));
    }
}
