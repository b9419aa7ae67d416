//! Patch size and the official padding scheme of serialized attention (spec §3.4.1).

use alloc::vec::Vec;

use unicorrn_nn::ForwardError;

/// How the serialized points of one level are cut into attention patches of `K` points: the
/// official `pad`, `unpad` and `cu_seqlens` (cached in the Point as `pad`, `unpad`,
/// `cu_seqlens_key` by the first attention of the level and reused by every later one).
///
/// * `K = min(min_b n_b, patch_size)` — the smallest cloud of the batch sets it for all.
/// * Cloud `b` of `n` points is padded to `n_pad = ceil(n / K) · K` slots (`n_pad = n` when
///   `n ≤ K`); local slot `j ≥ n` re-uses the sorted position `j − K`, one patch earlier.
/// * `pad[t]` = the sorted position read by padded slot `t`; `unpad[s]` = the first padded slot
///   of sorted position `s`; `cu_seqlens` = the start slot of every patch, then the total.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Patches {
    size: usize,
    pad: Vec<usize>,
    unpad: Vec<usize>,
    cu_seqlens: Vec<usize>,
}

impl Patches {
    /// Bytes of its index tables.
    pub fn heap_bytes(&self) -> usize {
        size_of_val(&*self.pad) + size_of_val(&*self.unpad) + size_of_val(&*self.cu_seqlens)
    }

    /// The patches of a level with cumulative cloud ends `offsets`, for the module's
    /// maximum patch size `patch_size`.
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"offsets"`) for no clouds, an empty cloud, decreasing
    /// offsets; (`"patch size"`) for `patch_size == 0`.
    pub fn new(offsets: &[usize], patch_size: usize) -> Result<Self, ForwardError> {
        let bad = |input, problem| ForwardError::Input { input, problem };
        if patch_size == 0 {
            return Err(bad("patch size", "must be at least 1".into()));
        }
        let mut counts = Vec::with_capacity(offsets.len());
        let mut start = 0;
        for (cloud, &end) in offsets.iter().enumerate() {
            if end <= start {
                return Err(bad(
                    "offsets",
                    alloc::format!("cloud {cloud} is empty or offsets decrease"),
                ));
            }
            counts.push(end - start);
            start = end;
        }
        let k = counts
            .iter()
            .copied()
            .min()
            .ok_or_else(|| bad("offsets", "no clouds".into()))?
            .min(patch_size);
        let mut pad = Vec::new();
        let mut unpad = Vec::with_capacity(start);
        let mut cu_seqlens = Vec::new();
        let (mut off, mut off_pad) = (0, 0);
        for &n in &counts {
            let n_pad = if n > k { n.div_ceil(k) * k } else { n };
            unpad.extend((0..n).map(|s| off + s + (off_pad - off)));
            pad.extend((0..n_pad).map(|j| off + if j < n { j } else { j - k }));
            cu_seqlens.extend((0..n_pad).step_by(k).map(|j| off_pad + j));
            off += n;
            off_pad += n_pad;
        }
        cu_seqlens.push(off_pad);
        Ok(Self {
            size: k,
            pad,
            unpad,
            cu_seqlens,
        })
    }

    /// `K`, points per patch.
    pub fn size(&self) -> usize {
        self.size
    }

    /// Number of padded slots (a multiple of `K`).
    pub fn padded_len(&self) -> usize {
        self.pad.len()
    }

    /// Number of patches.
    pub fn count(&self) -> usize {
        self.pad.len() / self.size
    }

    /// `pad`: padded slot → sorted position.
    pub fn pad(&self) -> &[usize] {
        &self.pad
    }

    /// `unpad`: sorted position → its padded slot.
    pub fn unpad(&self) -> &[usize] {
        &self.unpad
    }

    /// `cu_seqlens`: first slot of every patch, then the number of slots.
    pub fn cu_seqlens(&self) -> &[usize] {
        &self.cu_seqlens
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    #[test]
    fn tail_repeats_the_previous_patch() {
        // 10 points, K = 4: 12 slots; slots 10, 11 re-use positions 6, 7.
        let p = Patches::new(&[10], 4).unwrap();
        assert_eq!(p.size(), 4);
        assert_eq!(p.pad(), &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 6, 7]);
        assert_eq!(p.unpad(), &(0..10).collect::<Vec<_>>()[..]);
        assert_eq!(p.cu_seqlens(), &[0, 4, 8, 12]);
    }

    #[test]
    fn the_smallest_cloud_sets_k() {
        // Spec §3.4.1: clouds of 100 and 40 points, patch size 64 → K = 40 for both.
        let p = Patches::new(&[100, 140], 64).unwrap();
        assert_eq!(p.size(), 40);
        assert_eq!(p.padded_len(), 120 + 40);
        assert_eq!(&p.pad()[100..120], &(60..80).collect::<Vec<_>>()[..]);
        assert_eq!(p.pad()[120], 100);
        assert_eq!(p.unpad()[100], 120);
        assert_eq!(p.cu_seqlens(), &[0, 40, 80, 120, 160]);
        assert!(Patches::new(&[3, 3], 4).is_err());
        assert!(Patches::new(&[], 4).is_err());
        assert!(Patches::new(&[3], 0).is_err());
        assert_eq!(Patches::new(&[3], 8).unwrap().pad(), &vec![0, 1, 2][..]);
    }
}
