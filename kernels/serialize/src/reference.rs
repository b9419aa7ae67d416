//! Slow, literal versions of the two encoders, written from the spec's description (arrays
//! of single bits, one step at a time). They exist to test the fast encoders against.

use crate::curve::{Curve, MAX_DEPTH};

/// [`Curve::encode`] computed bit by bit; `None` if `depth > MAX_DEPTH`.
#[must_use]
pub fn encode(curve: Curve, grid: [u32; 3], depth: u32) -> Option<u64> {
    if depth > MAX_DEPTH {
        return None;
    }
    let [x, y, z] = grid;
    Some(match curve {
        Curve::Z => morton([x, y, z], depth),
        Curve::ZTrans => morton([y, x, z], depth),
        Curve::Hilbert => hilbert([x, y, z], depth),
        Curve::HilbertTrans => hilbert([y, x, z], depth),
    })
}

/// Bit `i` of x → bit `3i+2`, of y → `3i+1`, of z → `3i`, for `i < depth`.
fn morton(c: [u32; 3], depth: u32) -> u64 {
    let mut code = 0u64;
    for i in 0..depth {
        for (axis, &v) in c.iter().enumerate() {
            let bit = u64::from(v >> i & 1);
            code |= bit << (3 * i + 2 - axis as u32);
        }
    }
    code
}

/// Spec §3.2 item 4, step by step on arrays of bits (`b = 0` is the most significant).
fn hilbert(c: [u32; 3], depth: u32) -> u64 {
    let d = depth as usize;
    // bits[dim][b] = bit (d - 1 - b) of c[dim].
    let mut bits = [[false; MAX_DEPTH as usize]; 3];
    for (dim, &v) in c.iter().enumerate() {
        for (b, bit) in bits[dim][..d].iter_mut().enumerate() {
            *bit = v >> (d - 1 - b) & 1 == 1;
        }
    }
    for b in 0..d {
        for dim in 0..3 {
            for t in b + 1..d {
                if bits[dim][b] {
                    bits[0][t] = !bits[0][t];
                } else {
                    let tmp = bits[0][t];
                    bits[0][t] = bits[dim][t];
                    bits[dim][t] = tmp;
                }
            }
        }
    }
    // Interleave bit-major (G[3b + dim] = bits[dim][b], G[0] most significant), then Gray
    // decode by prefix XOR and read the bits most significant first.
    let mut code = 0u64;
    let mut h = false;
    for b in 0..d {
        for dim_bits in &bits {
            h ^= dim_bits[b];
            code = code << 1 | u64::from(h);
        }
    }
    code
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::CURVES;

    #[test]
    fn reference_reproduces_the_official_vectors() {
        let want = [
            ([5, 3, 6], [350, 238, 400, 176]),
            ([7, 0, 2], [300, 154, 451, 213]),
            ([2, 7, 4], [242, 372, 163, 387]),
        ];
        for (g, codes) in want {
            for (curve, code) in CURVES.into_iter().zip(codes) {
                assert_eq!(encode(curve, g, 3), Some(code), "{curve} {g:?}");
            }
        }
    }
}
