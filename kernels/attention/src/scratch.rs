//! The caller-owned working memory of the streaming kernels.

use alloc::vec::Vec;

use unicorrn_bf16_gemm::{PackedBf16, PackedRows};
use unicorrn_tensor::{MatRef, PackedMat, TensorError};

use crate::{AttentionError, Bf16Backend};

/// Reusable working memory for [`gaussian_attention`](crate::gaussian_attention) and
/// [`sdpa`](crate::sdpa).
///
/// The caller owns it and passes it by `&mut`; it grows on first use and is then reused, so
/// repeated sequential calls of the same size allocate nothing. It holds, per thread, one
/// `block_q × block_k` tile of logits and one `block_q × Σ(stream width / heads)` tile of
/// accumulators (plus two `block_q` vectors for the running maximum and sum), and, for the
/// Gaussian kernel, `‖k‖²` for every key and head (`keys × heads` floats, computed once per
/// call). For the decoder (256 × 256 tiles, value streams 256 + 4, 12288 keys) that is
/// about 0.5 MB per thread, plus 48 kB of norms and 192 kB for the coordinate stream
/// transposed (narrow streams are summed in the softmax loop).
///
/// The blocks are 256 queries × 256 keys by default (all keys, up to 1024, in one block): a
/// query block streams all keys and values once and packs each key block for its products,
/// so larger query blocks cut memory traffic and packing (the decoder's attention ran 26 %
/// faster with 256 than with 128 on a 2 MB-L2 Xeon, and 7 % faster again with 512, which
/// would overflow the 512 kB L2 of the AVX2 EPYCs), while a 256 × 256 logit tile, a
/// 256-key slice of `k` and `V` and the accumulators stay within L2.
#[derive(Clone)]
pub struct AttentionScratch {
    query_block: usize,
    key_block: usize,
    /// Up to this many keys form one block whatever `key_block` says (the defaults only).
    one_block_up_to: usize,
    pub(crate) key_norms: Vec<f32>,
    pub(crate) workers: Vec<Worker>,
    /// Keys and values packed once per call for the GEMM kernel: per head `Kₕᵀ`, then per
    /// value stream and head `Vₕ` (see [`Packs`]).
    pub(crate) packed: Vec<PackedMat>,
    /// The same for bf16 products, rounded: per head `Kₕ`, then per value stream and head
    /// `Vₕᵀ` (see [`PacksBf16`]).
    pub(crate) packed_bf16: Vec<PackedBf16>,
    /// Narrow value streams (a few columns per head, as the decoder's coordinates),
    /// transposed once per call: per stream, head and column, that column for every key.
    pub(crate) narrow: Vec<f32>,
    /// The keys and values the buffers above were prepared from, if any.
    pub(crate) memory: Option<crate::stream::MemoryId>,
}

/// Runs `work(item, source)` for every pair of `items` and `sources`, on up to `threads`
/// threads: halves of about equal work (by element count), recursively.
fn pack_all<T: Send>(
    items: &mut [T],
    sources: &[(MatRef<'_>, bool)],
    threads: usize,
    work: &(impl Fn(&mut T, MatRef<'_>, bool) -> Result<(), AttentionError> + Sync),
) -> Result<(), AttentionError> {
    #[cfg(feature = "std")]
    if threads > 1 && items.len() > 1 {
        // Split where the running element count passes half.
        let total: usize = sources.iter().map(|(m, _)| m.rows() * m.cols()).sum();
        let mut sum = 0;
        let mid = sources
            .iter()
            .position(|(m, _)| {
                sum += m.rows() * m.cols();
                2 * sum >= total
            })
            .map_or(1, |i| (i + 1).clamp(1, items.len() - 1));
        let (left, right) = items.split_at_mut(mid);
        let first = threads / 2;
        let (a, b) = rayon::join(
            || pack_all(left, &sources[..mid], first, work),
            || pack_all(right, &sources[mid..], threads - first, work),
        );
        return a.and(b);
    }
    let _ = threads;
    for (item, (m, transposed)) in items.iter_mut().zip(sources) {
        work(item, *m, *transposed)?;
    }
    Ok(())
}

/// The sources of the packed keys and values: per head the keys' column block, then per
/// value stream and head the stream's column block (an empty placeholder for streams that
/// are not multiplied by a GEMM: zero-width, or narrow and summed in the softmax loop).
/// `true` marks the keys.
fn pack_sources<'a>(
    k: MatRef<'a>,
    values: &[MatRef<'a>],
    heads: usize,
    head_dim: usize,
    empty: MatRef<'a>,
) -> Result<Vec<(MatRef<'a>, bool)>, AttentionError> {
    let mut sources = Vec::with_capacity(heads * (1 + values.len()));
    for h in 0..heads {
        sources.push((k.columns(h * head_dim, head_dim)?, true));
    }
    for v in values {
        let width = v.cols() / heads;
        for h in 0..heads {
            let m = if width == 0 || crate::stream::is_narrow(width) {
                empty
            } else {
                v.columns(h * width, width)?
            };
            sources.push((m, false));
        }
    }
    Ok(sources)
}

/// The packed keys and values of one call, shared read-only by every worker.
#[derive(Clone, Copy)]
pub(crate) struct Packs<'a> {
    pub(crate) all: &'a [PackedMat],
    pub(crate) heads: usize,
}

impl<'a> Packs<'a> {
    /// `Kₕᵀ` (`head_dim × keys`).
    pub(crate) fn keys(&self, head: usize) -> &'a PackedMat {
        &self.all[head]
    }

    /// `Vₕ` of value stream `stream` (`keys × width`).
    pub(crate) fn values(&self, stream: usize, head: usize) -> &'a PackedMat {
        &self.all[self.heads * (1 + stream) + head]
    }
}

/// The keys and values of one call rounded to bf16 and packed, shared read-only by every
/// worker, with the backend that multiplies them.
#[derive(Clone, Copy)]
pub(crate) struct PacksBf16<'a> {
    pub(crate) all: &'a [PackedBf16],
    pub(crate) heads: usize,
    pub(crate) backend: Bf16Backend,
}

impl<'a> PacksBf16<'a> {
    /// `Kₕ` as a weight (`keys × head_dim`): `q · Kₕᵀ` gives the logits.
    pub(crate) fn keys(&self, head: usize) -> &'a PackedBf16 {
        &self.all[head]
    }

    /// `Vₕᵀ` of value stream `stream` as a weight (`width × keys`).
    pub(crate) fn values(&self, stream: usize, head: usize) -> &'a PackedBf16 {
        &self.all[self.heads * (1 + stream) + head]
    }
}

/// One thread's tiles.
#[derive(Clone, Debug, Default)]
pub(crate) struct Worker {
    /// `rows × keys` logits, then (in place) unnormalised softmax weights.
    pub(crate) logits: Vec<f32>,
    /// `rows × Σ widths`: `Σ_j exp(s_j − max) v_j`, one column block per stream.
    pub(crate) acc: Vec<f32>,
    /// Running maximum logit per query.
    pub(crate) max: Vec<f32>,
    /// Running `Σ_j exp(s_j − max)` per query.
    pub(crate) sum: Vec<f32>,
    /// bf16 products only: one head of the query block, rounded and packed.
    pub(crate) queries_bf16: PackedRows,
    /// bf16 products only: the softmax weights of one tile, rounded and packed.
    pub(crate) weights_bf16: PackedRows,
}

/// Tile sizes of one call: the scratch's blocks clipped to the problem.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Tiles {
    pub(crate) rows: usize,
    pub(crate) keys: usize,
    /// Σ over value streams of `width / heads`.
    pub(crate) acc_width: usize,
}

impl AttentionScratch {
    /// Default number of queries per block.
    pub const DEFAULT_QUERY_BLOCK: usize = 256;
    /// Default number of keys per block.
    pub const DEFAULT_KEY_BLOCK: usize = 256;
    /// With the default blocks, up to this many keys are one block: a self-attention over a
    /// ViT image (768 tokens) or a point patch (≤ 1024) then needs no online rescaling, and
    /// its `P · V` product runs over all keys at once (a 256 × 1024 logit tile is 1 MB).
    pub const DEFAULT_ONE_BLOCK_UP_TO: usize = 1024;

    /// An empty scratch with the default blocks (256 queries × 256 keys, or all keys up to
    /// [`DEFAULT_ONE_BLOCK_UP_TO`](Self::DEFAULT_ONE_BLOCK_UP_TO)).
    pub fn new() -> Self {
        Self {
            query_block: Self::DEFAULT_QUERY_BLOCK,
            key_block: Self::DEFAULT_KEY_BLOCK,
            one_block_up_to: Self::DEFAULT_ONE_BLOCK_UP_TO,
            key_norms: Vec::new(),
            workers: Vec::new(),
            packed: Vec::new(),
            packed_bf16: Vec::new(),
            narrow: Vec::new(),
            memory: None,
        }
    }

    /// An empty scratch with other block sizes (for tuning, and for tests that need many
    /// blocks on small inputs). Results do not depend on the blocks beyond rounding.
    ///
    /// # Errors
    /// [`AttentionError::ZeroBlock`] when either size is zero.
    pub fn with_block_sizes(query_block: usize, key_block: usize) -> Result<Self, AttentionError> {
        if query_block == 0 {
            return Err(AttentionError::ZeroBlock {
                which: "query_block",
            });
        }
        if key_block == 0 {
            return Err(AttentionError::ZeroBlock { which: "key_block" });
        }
        Ok(Self {
            query_block,
            key_block,
            one_block_up_to: 0,
            ..Self::new()
        })
    }

    /// Queries per block.
    pub fn query_block(&self) -> usize {
        self.query_block
    }

    /// Keys per block.
    pub fn key_block(&self) -> usize {
        self.key_block
    }

    /// Keys per block for a call over `keys` keys; with `bf16` products a multiple of 32
    /// (their blocks of `k` start on one) unless all keys are one block.
    pub(crate) fn key_block_for(&self, keys: usize, bf16: bool) -> usize {
        if keys <= self.one_block_up_to {
            keys.max(1)
        } else if bf16 {
            self.key_block.next_multiple_of(32).min(keys)
        } else {
            self.key_block.min(keys)
        }
    }

    /// Bytes currently held.
    pub fn allocated_bytes(&self) -> usize {
        let floats = self.key_norms.capacity()
            + self.narrow.capacity()
            + self
                .workers
                .iter()
                .map(|w| {
                    w.logits.capacity() + w.acc.capacity() + w.max.capacity() + w.sum.capacity()
                })
                .sum::<usize>();
        floats * core::mem::size_of::<f32>()
    }

    /// Grows the buffers to `threads` workers with `tiles`.
    pub(crate) fn prepare(&mut self, threads: usize, tiles: Tiles) -> Result<(), AttentionError> {
        let overflow = TensorError::Overflow {
            tensor: "attention scratch",
        };
        let logits = tiles.rows.checked_mul(tiles.keys).ok_or(overflow.clone())?;
        let acc = tiles.rows.checked_mul(tiles.acc_width).ok_or(overflow)?;
        if self.workers.len() < threads {
            self.workers.resize_with(threads, Worker::default);
        }
        for w in &mut self.workers[..threads] {
            grow(&mut w.logits, logits);
            grow(&mut w.acc, acc);
            grow(&mut w.max, tiles.rows);
            grow(&mut w.sum, tiles.rows);
        }
        Ok(())
    }

    /// Packs the keys and values for the products of every head, reusing the memory of
    /// earlier calls, shared out among `threads` threads: in f32, `Kₕᵀ` and `Vₕ` for the GEMM
    /// kernel; with `bf16`, `Kₕ` and `Vₕᵀ` rounded to bf16 for `product_bf16`.
    pub(crate) fn pack(
        &mut self,
        k: MatRef<'_>,
        values: &[MatRef<'_>],
        (heads, head_dim): (usize, usize),
        bf16: bool,
        threads: usize,
    ) -> Result<(), AttentionError> {
        let empty = unicorrn_tensor::Mat::zeros(0, 0);
        let sources = pack_sources(k, values, heads, head_dim, empty.as_ref())?;
        if bf16 {
            while self.packed_bf16.len() < sources.len() {
                self.packed_bf16.push(PackedBf16::from_f32(&[], 0, 0)?);
            }
            let work = |p: &mut PackedBf16, m: MatRef<'_>, keys: bool| {
                let view = crate::stream::bf16_view(m)?;
                if keys {
                    p.repack_rows(view)?;
                } else {
                    p.repack_columns(view)?;
                }
                Ok(())
            };
            return pack_all(
                &mut self.packed_bf16[..sources.len()],
                &sources,
                threads,
                &work,
            );
        }
        while self.packed.len() < sources.len() {
            self.packed.push(PackedMat::plain(empty.as_ref()));
        }
        let work = |p: &mut PackedMat, m: MatRef<'_>, keys: bool| {
            if keys {
                p.refill_transposed(m);
            } else {
                p.refill_plain(m);
            }
            Ok(())
        };
        pack_all(&mut self.packed[..sources.len()], &sources, threads, &work)
    }
}

impl core::fmt::Debug for AttentionScratch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        // The buffers' contents are stale working values; their sizes are what matters.
        f.debug_struct("AttentionScratch")
            .field("query_block", &self.query_block)
            .field("key_block", &self.key_block)
            .field("workers", &self.workers.len())
            .field("allocated_bytes", &self.allocated_bytes())
            .finish()
    }
}

impl Default for AttentionScratch {
    fn default() -> Self {
        Self::new()
    }
}

fn grow(v: &mut Vec<f32>, len: usize) {
    if v.len() < len {
        v.resize(len, 0.0);
    }
}

#[cfg(test)]
mod tests {
    use unicorrn_tensor::{Mat, MatRef, Par};

    use super::*;
    use crate::{GaussianParams, gaussian_attention};

    #[test]
    fn zero_blocks_are_refused() {
        assert_eq!(
            AttentionScratch::with_block_sizes(0, 4).unwrap_err(),
            AttentionError::ZeroBlock {
                which: "query_block"
            }
        );
        assert_eq!(
            AttentionScratch::with_block_sizes(4, 0).unwrap_err(),
            AttentionError::ZeroBlock { which: "key_block" }
        );
    }

    /// The default scratch takes up to 1024 keys as one block and blocks of 256 beyond; both
    /// give the reference's answer, and the block sizes it grows to say which was used.
    #[test]
    fn default_blocks_take_short_sequences_whole() {
        use crate::SdpaParams;
        use crate::sdpa::tests::both;
        let filled = Mat::pseudo_random;
        for (keys, block) in [(300, 300), (1024, 1024), (1025, 256), (2000, 256)] {
            let q = filled(40, 8, 1);
            let k = filled(keys, 8, 2);
            let v = filled(keys, 6, 3);
            let params = SdpaParams::for_head_dim(2, 4);
            let mut scratch = AttentionScratch::new();
            let (fast, slow) = both(&q, &k, &v, params, &mut scratch);
            for (a, b) in fast.data().iter().zip(slow.data()) {
                assert!((a - b).abs() < 1e-5, "{keys} keys: {a} vs {b}");
            }
            assert_eq!(scratch.key_block_for(keys, false), block);
            assert_eq!(scratch.workers[0].logits.len(), 40 * block, "{keys} keys");
        }
    }

    #[test]
    fn grows_once_then_stays() {
        let q = Mat::zeros(10, 4);
        let k = Mat::zeros(9, 4);
        let v = Mat::zeros(9, 6);
        let mut o = Mat::zeros(10, 6);
        let mut scratch = AttentionScratch::with_block_sizes(4, 5).unwrap();
        assert_eq!(scratch.allocated_bytes(), 0);
        let mut run = |scratch: &mut AttentionScratch, par| {
            gaussian_attention(
                q.as_ref(),
                k.as_ref(),
                &[v.as_ref()] as &[MatRef<'_>],
                &mut [o.as_mut()],
                GaussianParams::for_head_dim(2, 2),
                scratch,
                par,
            )
            .unwrap();
        };
        run(&mut scratch, Par::Seq);
        // One worker: 4 × 5 logits, 4 × 3 accumulators, 4 + 4 running stats; 9 × 2 norms;
        // the 3-column stream (narrow) transposed: 2 heads × 3 columns × 9 keys.
        let floats = 20 + 12 + 8 + 18 + 54;
        assert_eq!(scratch.allocated_bytes(), floats * 4);
        run(&mut scratch, Par::Seq);
        assert_eq!(scratch.allocated_bytes(), floats * 4);
    }
}
