//! GEMM throughput counters for benchmarks: how many multiply-adds [`linear`](crate::linear)
//! and [`matmul`](crate::matmul) did and how long they took, and the same for the bf16
//! products other crates report through [`count_bf16`] and the sparse convolutions they
//! report through [`count_sparse_conv`].
//!
//! Off by default (one relaxed atomic load per call); `start` turns them on and clears them,
//! `take` reads them and turns them off. Calls given several threads are timed on the wall
//! clock; calls given one thread (the attention kernels' per-tile products, which run on
//! their own worker threads) are timed on the thread that made them, so their figure is a
//! per-thread rate. Without `std` there is no clock: the counters stay zero.

#[cfg(feature = "std")]
use core::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// What the counters saw between [`start`] and [`take`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GemmCounters {
    /// Floating-point operations (2 per multiply-add) of calls given more than one thread.
    pub parallel_flops: f64,
    /// Wall seconds spent in those calls.
    pub parallel_seconds: f64,
    /// Floating-point operations of calls given one thread.
    pub single_flops: f64,
    /// Seconds those calls took, summed over the threads that made them.
    pub single_seconds: f64,
    /// Floating-point operations of the bf16 products other crates report through
    /// [`count_bf16`] (the bf16 Linear layers).
    pub bf16_flops: f64,
    /// Wall seconds of those products, summed over calls.
    pub bf16_seconds: f64,
    /// Floating-point operations of the sparse convolutions other crates report through
    /// [`count_sparse_conv`] (every tap's products; their GEMMs are also counted above).
    pub sparse_conv_flops: f64,
    /// Wall seconds of those convolutions (gathers and scatters included), summed over calls.
    pub sparse_conv_seconds: f64,
}

impl GemmCounters {
    /// GFLOP/s of the multi-threaded calls (NaN when there were none).
    pub fn parallel_gflops(&self) -> f64 {
        self.parallel_flops / self.parallel_seconds / 1e9
    }

    /// GFLOP/s per thread of the single-threaded calls (NaN when there were none).
    pub fn single_gflops(&self) -> f64 {
        self.single_flops / self.single_seconds / 1e9
    }

    /// GFLOP/s of the bf16 products (NaN when there were none).
    pub fn bf16_gflops(&self) -> f64 {
        self.bf16_flops / self.bf16_seconds / 1e9
    }

    /// GFLOP/s of the sparse convolutions, gathers and scatters included (NaN when there
    /// were none).
    pub fn sparse_conv_gflops(&self) -> f64 {
        self.sparse_conv_flops / self.sparse_conv_seconds / 1e9
    }
}

#[cfg(feature = "std")]
static ON: AtomicBool = AtomicBool::new(false);
#[cfg(feature = "std")]
static COUNTS: [AtomicU64; 8] = [const { AtomicU64::new(0) }; 8];

/// Clears the counters and starts counting.
pub fn start() {
    #[cfg(feature = "std")]
    {
        for c in &COUNTS {
            c.store(0, Ordering::Relaxed);
        }
        ON.store(true, Ordering::Relaxed);
    }
}

/// Stops counting and returns what was counted since [`start`].
pub fn take() -> GemmCounters {
    #[cfg(feature = "std")]
    {
        ON.store(false, Ordering::Relaxed);
        let get = |i: usize| COUNTS[i].load(Ordering::Relaxed) as f64;
        GemmCounters {
            parallel_flops: get(0),
            parallel_seconds: get(1) * 1e-9,
            single_flops: get(2),
            single_seconds: get(3) * 1e-9,
            bf16_flops: get(4),
            bf16_seconds: get(5) * 1e-9,
            sparse_conv_flops: get(6),
            sparse_conv_seconds: get(7) * 1e-9,
        }
    }
    #[cfg(not(feature = "std"))]
    {
        GemmCounters::default()
    }
}

/// Runs `f`, a product of `multiply_adds` on `threads` threads, and counts it when on.
#[cfg_attr(
    not(feature = "std"),
    allow(dead_code, reason = "only the std GEMM paths are counted")
)]
pub(crate) fn timed<R>(multiply_adds: usize, threads: usize, f: impl FnOnce() -> R) -> R {
    let slot = if threads > 1 { 0 } else { 2 };
    counted(slot, multiply_adds, f)
}

/// Runs `f`, a bf16 product of `multiply_adds` made by another crate (`unicorrn-nn`'s bf16
/// Linear layers), and counts it under [`GemmCounters::bf16_flops`] when on.
pub fn count_bf16<R>(multiply_adds: usize, f: impl FnOnce() -> R) -> R {
    counted(4, multiply_adds, f)
}

/// Runs `f`, a whole sparse convolution of `multiply_adds` made by another crate
/// (`unicorrn-ptv3`), and counts it under [`GemmCounters::sparse_conv_flops`] when on.
pub fn count_sparse_conv<R>(multiply_adds: usize, f: impl FnOnce() -> R) -> R {
    counted(6, multiply_adds, f)
}

/// Adds the operations of `f` to counter `slot` and its wall time to `slot + 1`.
fn counted<R>(slot: usize, multiply_adds: usize, f: impl FnOnce() -> R) -> R {
    #[cfg(feature = "std")]
    {
        if !ON.load(Ordering::Relaxed) {
            return f();
        }
        let start = std::time::Instant::now();
        let r = f();
        let nanos = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let flops = u64::try_from(multiply_adds)
            .unwrap_or(u64::MAX)
            .saturating_mul(2);
        COUNTS[slot].fetch_add(flops, Ordering::Relaxed);
        COUNTS[slot + 1].fetch_add(nanos, Ordering::Relaxed);
        r
    }
    #[cfg(not(feature = "std"))]
    {
        let _ = (slot, multiply_adds);
        f()
    }
}
