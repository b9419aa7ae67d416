//! The streaming kernel shared by both kinds of attention.
//!
//! For each block of queries and each head, the keys are visited in blocks. A block of
//! logits comes from one GEMM (`q_block · k_blockᵀ`), is finished by the [`Logits`] formula,
//! and enters an online softmax: a running maximum `m` and sum `l` per query, with the
//! accumulators rescaled by `exp(m_old − m_new)` whenever the maximum grows. The weights
//! then go through one GEMM per value stream (`P · V_block`) into that stream's columns of
//! the accumulator tile. At the end each accumulator row is divided by its `l`. Nothing of
//! size `queries × keys` is ever allocated.

use alloc::vec::Vec;

use core::sync::atomic::{AtomicUsize, Ordering};

use unicorrn_bf16_gemm::{F32View, F32ViewMut, product_bf16, round_to_bf16};
use unicorrn_tensor::{MatMut, MatRef, Par, Store, linear, math, matmul, matmul_packed};

use crate::check::{self, Plan};
use crate::logits::Logits;
use crate::rows::{iter_rows, row_mut};
use crate::scratch::{Packs, PacksBf16, Tiles, Worker};
use crate::{AttentionError, AttentionScratch, Bf16Backend};

/// One validated attention call.
pub(crate) struct Problem<'a> {
    pub(crate) q: MatRef<'a>,
    pub(crate) k: MatRef<'a>,
    pub(crate) values: &'a [MatRef<'a>],
    pub(crate) plan: Plan,
    pub(crate) logits: Logits,
    /// The backend of the bf16 products, if they are asked for (checked to run here).
    pub(crate) bf16: Option<Bf16Backend>,
}

impl<'a> Problem<'a> {
    /// One whole call, validated ([`check::check`]).
    pub(crate) fn checked(
        q: MatRef<'a>,
        k: MatRef<'a>,
        values: &'a [MatRef<'a>],
        outputs: &[MatMut<'_>],
        params: check::Params,
    ) -> Result<Self, AttentionError> {
        let plan = check::check(q, k, values, outputs, params.heads)?;
        Ok(Self {
            q,
            k,
            values,
            plan,
            logits: params.logits,
            bf16: params.bf16,
        })
    }

    /// The part that does not depend on the queries.
    pub(crate) fn memory(&self) -> Memory<'a> {
        Memory {
            k: self.k,
            values: self.values,
            plan: self.plan,
            logits: self.logits,
            bf16: self.bf16,
        }
    }
}

/// The keys and values of a call, validated, with how logits are formed from them.
#[derive(Clone, Copy)]
pub(crate) struct Memory<'a> {
    pub(crate) k: MatRef<'a>,
    pub(crate) values: &'a [MatRef<'a>],
    pub(crate) plan: Plan,
    pub(crate) logits: Logits,
    pub(crate) bf16: Option<Bf16Backend>,
}

/// Runs `problem` into `outputs` (one per value stream, shapes validated): prepares its
/// keys and values in `scratch`, then attends.
pub(crate) fn attend(
    problem: &Problem<'_>,
    outputs: &mut [MatMut<'_>],
    scratch: &mut AttentionScratch,
    par: Par,
) -> Result<(), AttentionError> {
    if problem.plan.queries == 0 || outputs.is_empty() {
        return Ok(());
    }
    let memory = prepare_memory(&problem.memory(), scratch, par)?;
    attend_prepared(problem, outputs, scratch, memory, par)
}

/// Which preparation of the keys and values a scratch holds: every [`prepare_memory`]
/// takes a new number, so a prepared memory can tell whether the scratch still holds its
/// packing.
static NEXT_MEMORY: AtomicUsize = AtomicUsize::new(1);

/// What [`prepare_memory`] left in a scratch for one set of keys and values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct MemoryId {
    id: usize,
    /// Whether the keys and values were packed for the GEMM kernel (f32), or in bf16.
    packable: bool,
    bf16: Option<Bf16Backend>,
}

/// The work of a call that depends only on the keys and values — `‖k‖²`, the packed
/// `Kₕᵀ` and `Vₕ` (f32 or bf16), the narrow streams transposed — done once into `scratch`,
/// for any number of query sets.
pub(crate) fn prepare_memory(
    memory: &Memory<'_>,
    scratch: &mut AttentionScratch,
    par: Par,
) -> Result<MemoryId, AttentionError> {
    let Plan {
        keys,
        heads,
        head_dim,
        ..
    } = memory.plan;
    scratch.memory = None;
    let key_block = scratch.key_block_for(keys, memory.bf16.is_some());
    // Every query block multiplies the same keys and values: packed once here for the GEMM
    // kernel (key blocks of 256 fall on its slice boundaries), not once per block. The bf16
    // products take any key block (a multiple of 32, see `key_block_for`).
    let packable = key_block == keys || key_block.is_multiple_of(PACK_SLICE);
    let bf16 = memory.bf16.is_some();
    if bf16 || packable {
        let shape = (heads, head_dim);
        scratch.pack(memory.k, memory.values, shape, bf16, thread_budget(par))?;
    }
    transpose_narrow(memory, &mut scratch.narrow);
    scratch.key_norms.clear();
    if memory.logits.uses_key_norms() {
        scratch.key_norms.resize(keys * heads, 0.0);
        fill_key_norms(memory, &mut scratch.key_norms);
    }
    let id = MemoryId {
        id: NEXT_MEMORY.fetch_add(1, Ordering::Relaxed),
        packable,
        bf16: memory.bf16,
    };
    scratch.memory = Some(id);
    Ok(id)
}

/// Attention of `problem`'s queries over keys and values that [`prepare_memory`] put in
/// `scratch` as `memory`.
pub(crate) fn attend_prepared(
    problem: &Problem<'_>,
    outputs: &mut [MatMut<'_>],
    scratch: &mut AttentionScratch,
    memory: MemoryId,
    par: Par,
) -> Result<(), AttentionError> {
    if scratch.memory != Some(memory) {
        return Err(AttentionError::StaleMemory);
    }
    let Plan { queries, heads, .. } = problem.plan;
    if queries == 0 || outputs.is_empty() {
        return Ok(());
    }
    // The bf16 kernels multiply 32-row blocks (AMX: two 16-row tiles).
    let tile_rows = if memory.bf16.is_some() { 32 } else { 12 };
    let (rows, rows_per_thread) = split_queries(
        queries,
        thread_budget(par),
        scratch.query_block(),
        tile_rows,
    );
    let threads = queries.div_ceil(rows_per_thread);
    let tiles = Tiles {
        rows,
        keys: scratch.key_block_for(problem.plan.keys, memory.bf16.is_some()),
        acc_width: problem.values.iter().map(|v| v.cols() / heads).sum(),
    };
    scratch.prepare(threads, tiles)?;
    let AttentionScratch {
        key_norms,
        workers,
        packed,
        packed_bf16,
        narrow,
        ..
    } = scratch;
    let (packs, packs_bf16) = match memory.bf16 {
        Some(backend) => (
            None,
            Some(PacksBf16 {
                all: packed_bf16,
                heads,
                backend,
            }),
        ),
        None => (
            memory.packable.then_some(Packs { all: packed, heads }),
            None,
        ),
    };
    let workers = &mut workers[..threads];
    let shared = Shared {
        key_norms,
        narrow,
        tiles,
        packs,
        packs_bf16,
    };
    match workers {
        #[cfg(feature = "std")]
        [_, _, ..] => attend_threaded(problem, outputs, workers, shared, rows_per_thread),
        // One thread (always so without `std`).
        [worker, ..] => attend_rows(problem, 0, queries, outputs, worker, shared),
        [] => Ok(()),
    }
}

/// Query rows per block and per thread for `queries` queries on up to `threads` threads
/// with blocks of at most `max_block` rows: every thread gets the same number of blocks of
/// one size, a multiple of the GEMM tile's `tile_rows` where possible. (Whole blocks of
/// `max_block` would leave a thread idle: 768 queries in blocks of 256 split 512 / 256.)
/// The blocking of the queries does not change any result: each query row is computed
/// alone.
fn split_queries(
    queries: usize,
    threads: usize,
    max_block: usize,
    tile_rows: usize,
) -> (usize, usize) {
    let threads = threads.clamp(1, queries.max(1));
    let per_thread = queries.div_ceil(threads);
    let blocks = per_thread.div_ceil(max_block.max(1));
    let rows = per_thread.div_ceil(blocks);
    // Blocks after the first start on a tile boundary; a lone block needs no rounding.
    let rows = if blocks > 1 && rows.next_multiple_of(tile_rows) <= max_block {
        rows.next_multiple_of(tile_rows)
    } else {
        rows
    };
    (rows, rows * blocks)
}

/// Depth of the GEMM kernel's packed slices: key blocks that are a multiple of it can be
/// multiplied from keys and values packed once per call.
const PACK_SLICE: usize = 256;

/// What every worker of one call reads.
#[derive(Clone, Copy)]
struct Shared<'a> {
    key_norms: &'a [f32],
    /// The narrow value streams, transposed (see [`transpose_narrow`]).
    narrow: &'a [f32],
    tiles: Tiles,
    packs: Option<Packs<'a>>,
    packs_bf16: Option<PacksBf16<'a>>,
}

/// How many threads `par` allows here: one without `std`.
fn thread_budget(par: Par) -> usize {
    #[cfg(feature = "std")]
    {
        par.degree()
    }
    #[cfg(not(feature = "std"))]
    {
        let _ = par;
        1
    }
}

/// Value streams at most this many columns wide per head (the decoder's 2–4 coordinates)
/// are summed in the softmax loop, `Σ_j w_ij v_jc` as one dot product per column, instead
/// of by a GEMM whose 32-column register tile would be mostly padding.
const NARROW_MAX: usize = 8;

/// Whether a value stream of `width` columns per head is summed in the softmax loop.
pub(crate) fn is_narrow(width: usize) -> bool {
    (1..=NARROW_MAX).contains(&width)
}

/// Fills `narrow` with every narrow value stream transposed: stream by stream (in order),
/// head by head, column by column, the column's value for every key — so that the softmax
/// loop reads a column as a contiguous run of keys.
fn transpose_narrow(memory: &Memory<'_>, narrow: &mut Vec<f32>) {
    let Plan { keys, heads, .. } = memory.plan;
    let total: usize = memory
        .values
        .iter()
        .map(|v| v.cols() / heads)
        .filter(|&w| is_narrow(w))
        .map(|w| w * heads * keys)
        .sum();
    narrow.clear();
    narrow.reserve_exact(total);
    for v in memory.values {
        let width = v.cols() / heads;
        if !is_narrow(width) {
            continue;
        }
        for h in 0..heads {
            for c in 0..width {
                narrow.extend(iter_rows(*v).map(|row| row[h * width + c]));
            }
        }
    }
    debug_assert_eq!(narrow.len(), total);
}

/// `Σ a_i b_i` over equal-length slices in 16 running sums, added in a fixed order at the
/// end: the same result on every CPU (no fused multiply-add, which only some have), and
/// vectorised by the compiler.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; LANES];
    let (mut ca, mut cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    for (x, y) in (&mut ca).zip(&mut cb) {
        for ((s, &x), &y) in lanes.iter_mut().zip(x).zip(y) {
            *s += x * y;
        }
    }
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    lanes.iter().sum::<f32>() + tail
}

/// `key_norms[h · keys + j] = ‖k_j‖²` restricted to head `h`: once per key, not per block.
/// With bf16 products, the norms of the keys rounded to bf16, so that each logit is
/// `−‖q̃ − k̃‖²` of the rounded vectors up to the dropped constant.
fn fill_key_norms(memory: &Memory<'_>, key_norms: &mut [f32]) {
    let Plan { keys, head_dim, .. } = memory.plan;
    let bf16 = memory.bf16.is_some();
    for (j, row) in iter_rows(memory.k).enumerate() {
        // `row` has exactly `heads · head_dim` entries (validated).
        for (h, head) in row.chunks_exact(head_dim).enumerate() {
            key_norms[h * keys + j] = if bf16 {
                head.iter()
                    .map(|&x| round_to_bf16(x).to_f32())
                    .map(|x| x * x)
                    .sum()
            } else {
                head.iter().map(|x| x * x).sum()
            };
        }
    }
}

/// Splits the query rows into `rows_per_thread` chunks, one per worker, and runs them on
/// rayon's thread pool.
#[cfg(feature = "std")]
fn attend_threaded(
    problem: &Problem<'_>,
    outputs: &mut [MatMut<'_>],
    workers: &mut [Worker],
    shared: Shared<'_>,
    rows_per_thread: usize,
) -> Result<(), AttentionError> {
    let queries = problem.plan.queries;
    let mut parts: Vec<Vec<MatMut<'_>>> = workers
        .iter()
        .map(|_| Vec::with_capacity(outputs.len()))
        .collect();
    for out in outputs.iter_mut() {
        let mut rest = out.reborrow();
        for part in &mut parts {
            let take = rows_per_thread.min(rest.rows());
            let (mine, others) = rest.split_rows_at(take);
            part.push(mine);
            rest = others;
        }
    }
    // Rayon's pool, not fresh threads: its workers live for the process, so faer's per-thread
    // packing buffers are allocated once, not once per call.
    let mut results: Vec<Result<(), AttentionError>> = parts.iter().map(|_| Ok(())).collect();
    rayon::scope(|scope| {
        for (t, ((outs, worker), slot)) in parts
            .into_iter()
            .zip(workers.iter_mut())
            .zip(results.iter_mut())
            .enumerate()
        {
            let row0 = t * rows_per_thread;
            let rows = rows_per_thread.min(queries - row0);
            scope.spawn(move |_| {
                let mut outs = outs;
                *slot = attend_rows(problem, row0, rows, &mut outs, worker, shared);
            });
        }
    });
    results.into_iter().collect()
}

/// Attention for queries `row0 .. row0 + rows`; `outputs[s]` holds exactly those rows.
fn attend_rows(
    problem: &Problem<'_>,
    row0: usize,
    rows: usize,
    outputs: &mut [MatMut<'_>],
    worker: &mut Worker,
    shared: Shared<'_>,
) -> Result<(), AttentionError> {
    let Shared {
        key_norms,
        narrow,
        tiles,
        packs,
        packs_bf16,
    } = shared;
    let Plan {
        keys,
        heads,
        head_dim,
        ..
    } = problem.plan;
    let Worker {
        logits: logit_buf,
        acc: acc_buf,
        max: max_buf,
        sum: sum_buf,
        queries_bf16,
        weights_bf16,
    } = worker;
    let streams = Streams::of(problem.values, heads);
    let mut i0 = 0;
    while i0 < rows {
        let n = tiles.rows.min(rows - i0);
        for h in 0..heads {
            let q = problem
                .q
                .row_block(row0 + i0, n)?
                .columns(h * head_dim, head_dim)?;
            if let Some(p) = packs_bf16 {
                // Rounded and packed once for every key block.
                queries_bf16.pack(bf16_view(q)?, p.backend)?;
            }
            let mut acc = MatMut::new(&mut acc_buf[..n * tiles.acc_width], n, tiles.acc_width)?;
            acc.fill(0.0);
            let (max, sum) = (&mut max_buf[..n], &mut sum_buf[..n]);
            max.fill(f32::NEG_INFINITY);
            sum.fill(0.0);
            let mut j0 = 0;
            while j0 < keys {
                let m = tiles.keys.min(keys - j0);
                let mut weights = MatMut::new(&mut logit_buf[..n * m], n, m)?;
                let packed_keys = packs
                    .map(|p| p.keys(h))
                    .filter(|p| p.fits(&(0..head_dim), &(j0..j0 + m)));
                match (packs_bf16, packed_keys) {
                    (Some(p), _) => product_bf16(
                        queries_bf16,
                        p.keys(h),
                        j0..j0 + m,
                        0..head_dim,
                        None,
                        bf16_view_mut(&mut weights)?,
                        false,
                        p.backend,
                    )?,
                    (None, Some(p)) => matmul_packed(
                        q,
                        p,
                        0..head_dim,
                        j0..j0 + m,
                        weights.reborrow(),
                        Store::Overwrite,
                    )?,
                    (None, None) => {
                        let k = problem
                            .k
                            .row_block(j0, m)?
                            .columns(h * head_dim, head_dim)?;
                        linear(q, k, None, weights.reborrow(), Par::Seq)?
                    }
                }
                let norms: &[f32] = if key_norms.is_empty() {
                    &[]
                } else {
                    &key_norms[h * keys + j0..h * keys + j0 + m]
                };
                // The row loop is element-wise work on the whole tile: compiled for the
                // widest SIMD the CPU has.
                math::vectorize(SoftmaxRows {
                    weights: weights.reborrow(),
                    acc: acc.reborrow(),
                    max: &mut max[..],
                    sum: &mut sum[..],
                    logits: problem.logits,
                    norms,
                    narrow_streams: &streams.narrow,
                    narrow,
                    head: h,
                    keys,
                    j0,
                });
                if let (Some(p), false) = (packs_bf16, streams.wide.is_empty()) {
                    // The weights, rounded and packed once for every wide stream.
                    weights_bf16.pack(bf16_view(weights.as_ref())?, p.backend)?;
                }
                for stream in &streams.wide {
                    let (s, width) = (stream.index, stream.width);
                    let mut dst = acc.columns_mut(stream.offset, width)?;
                    let packed_values = packs
                        .map(|p| p.values(s, h))
                        .filter(|p| p.fits(&(j0..j0 + m), &(0..width)));
                    match (packs_bf16, packed_values) {
                        (Some(p), _) => product_bf16(
                            weights_bf16,
                            p.values(s, h),
                            0..width,
                            j0..j0 + m,
                            None,
                            bf16_view_mut(&mut dst)?,
                            true,
                            p.backend,
                        )?,
                        (None, Some(p)) => {
                            let w = weights.as_ref();
                            matmul_packed(w, p, j0..j0 + m, 0..width, dst, Store::Add)?;
                        }
                        (None, None) => {
                            let v = problem.values[s]
                                .row_block(j0, m)?
                                .columns(h * width, width)?;
                            matmul(weights.as_ref(), v, dst, Store::Add, Par::Seq)?;
                        }
                    }
                }
                j0 += m;
            }
            let mut offset = 0;
            for (v, out) in problem.values.iter().zip(outputs.iter_mut()) {
                let width = v.cols() / heads;
                for (i, l) in sum.iter().enumerate() {
                    // `l ≥ 1`: the largest logit so far contributes `exp(0)`.
                    let inv = 1.0 / l;
                    let src = &acc.row(i)[offset..offset + width];
                    let dst = &mut row_mut(out, i0 + i)[h * width..(h + 1) * width];
                    for (d, a) in dst.iter_mut().zip(src) {
                        *d = a * inv;
                    }
                }
                offset += width;
            }
        }
        i0 += n;
    }
    Ok(())
}

/// One key block of the online softmax, row by row: logits finished, the running maximum
/// and sum updated, the accumulators rescaled, the narrow streams summed.
struct SoftmaxRows<'t, 'b> {
    /// `n × m`: the block's dot products in, its unnormalised weights out.
    weights: MatMut<'t>,
    /// `n × Σ widths`.
    acc: MatMut<'t>,
    max: &'b mut [f32],
    sum: &'b mut [f32],
    logits: Logits,
    /// `‖k‖²` of the block's keys (empty for SDPA).
    norms: &'b [f32],
    narrow_streams: &'b [StreamColumns],
    /// The narrow streams transposed (see [`transpose_narrow`]).
    narrow: &'b [f32],
    head: usize,
    keys: usize,
    /// The block's first key.
    j0: usize,
}

impl math::SimdLoop for SoftmaxRows<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn run<const FMA: bool>(mut self) {
        let m = self.weights.cols();
        for i in 0..self.weights.rows() {
            let row = self.weights.row_mut(i);
            self.logits.finish_row(row, self.norms);
            let (max, sum) = (&mut self.max[i], &mut self.sum[i]);
            let new_max = max.max(lane_max(row));
            let rescale = math::exp(*max - new_max);
            *max = new_max;
            *sum = *sum * rescale + math::exp_shifted_sum_in::<FMA>(row, new_max, FLUSH_BELOW);
            let acc_row = self.acc.row_mut(i);
            if rescale < 1.0 {
                acc_row.iter_mut().for_each(|a| *a *= rescale);
            }
            // The narrow streams' columns: one dot product each over this block.
            for stream in self.narrow_streams {
                for c in 0..stream.width {
                    let column = stream.column + self.head * stream.width + c;
                    let start = column * self.keys + self.j0;
                    acc_row[stream.offset + c] += dot(row, &self.narrow[start..start + m]);
                }
            }
        }
    }
}

/// The largest value (`−∞` for none), kept in `LANES` running maxima so that the compiler
/// can vectorise it (the maximum does not depend on the order).
#[inline(always)]
fn lane_max(values: &[f32]) -> f32 {
    let mut lanes = [f32::NEG_INFINITY; LANES];
    let mut chunks = values.chunks_exact(LANES);
    for chunk in &mut chunks {
        for (m, &v) in lanes.iter_mut().zip(chunk) {
            *m = if v > *m { v } else { *m };
        }
    }
    let tail = chunks
        .remainder()
        .iter()
        .copied()
        .fold(f32::NEG_INFINITY, f32::max);
    lanes.iter().copied().fold(tail, f32::max)
}

/// Where each value stream's columns are, worked out once per call.
struct Streams {
    /// Streams summed in the softmax loop.
    narrow: Vec<StreamColumns>,
    /// Streams multiplied by a GEMM per key block (zero-width streams are in neither).
    wide: Vec<StreamColumns>,
}

#[derive(Clone, Copy)]
struct StreamColumns {
    /// Index into the call's value streams.
    index: usize,
    /// Columns per head.
    width: usize,
    /// First column in the accumulator tile.
    offset: usize,
    /// For a narrow stream: its first column in the transposed narrow streams (see
    /// [`transpose_narrow`]); head `h`'s column `c` is column `column + h·width + c`.
    column: usize,
}

impl Streams {
    fn of(values: &[MatRef<'_>], heads: usize) -> Self {
        let (mut narrow, mut wide) = (Vec::new(), Vec::new());
        let (mut offset, mut column) = (0, 0);
        for (index, v) in values.iter().enumerate() {
            let width = v.cols() / heads;
            let stream = StreamColumns {
                index,
                width,
                offset,
                column,
            };
            if is_narrow(width) {
                narrow.push(stream);
                column += heads * width;
            } else if width > 0 {
                wide.push(stream);
            }
            offset += width;
        }
        Self { narrow, wide }
    }
}

/// `m` as the bf16 kernels' view (same buffer, same stride).
pub(crate) fn bf16_view(m: MatRef<'_>) -> Result<F32View<'_>, AttentionError> {
    let (data, stride) = m.raw_parts();
    Ok(F32View::with_row_stride(
        data,
        m.rows(),
        m.cols(),
        stride.max(m.cols()),
    )?)
}

/// `m` as the bf16 kernels' output view.
fn bf16_view_mut<'b>(m: &'b mut MatMut<'_>) -> Result<F32ViewMut<'b>, AttentionError> {
    let (rows, cols) = (m.rows(), m.cols());
    let (data, stride) = m.raw_parts_mut();
    Ok(F32ViewMut::with_row_stride(
        data,
        rows,
        cols,
        stride.max(cols),
    )?)
}

/// Weights below e^-64 (1.6e-28 of the largest) are dropped: they cannot change an f32
/// result, and as subnormal numbers they would slow every later multiply.
const FLUSH_BELOW: f32 = -64.0;

/// Lanes of the running sums: one AVX-512 register of f32.
const LANES: usize = 16;

#[cfg(test)]
mod tests {
    use super::split_queries;

    #[test]
    fn query_split_balances_the_threads() {
        // 768 ViT queries on 2 threads: 384 each, in two blocks of 192 (not 512 / 256).
        assert_eq!(split_queries(768, 2, 256, 12), (192, 384));
        // 5000 decoder queries: 10 blocks of 252 per thread (2520 + 2480).
        assert_eq!(split_queries(5000, 2, 256, 12), (252, 2520));
        // One thread keeps the largest blocks that split the rows evenly.
        assert_eq!(split_queries(768, 1, 256, 12), (256, 768));
        // Few queries: one small block per thread.
        assert_eq!(split_queries(5, 2, 256, 12), (3, 3));
        assert_eq!(split_queries(1, 8, 256, 12), (1, 1));
    }

    #[test]
    fn query_split_covers_every_query_within_the_block_limit() {
        for queries in 1..700 {
            for threads in 1..5 {
                for max_block in [1, 7, 12, 64, 256] {
                    let (rows, per_thread) = split_queries(queries, threads, max_block, 12);
                    assert!(
                        rows >= 1 && rows <= max_block,
                        "{queries} {threads} {max_block}"
                    );
                    assert_eq!(per_thread % rows, 0);
                    let used = queries.div_ceil(per_thread);
                    assert!(used <= threads, "{queries} {threads} {max_block}: {used}");
                    assert!(used * per_thread >= queries);
                }
            }
        }
    }
}
