//! Throughput counters of the bf16 Linear products, for benchmarks: how many multiply-adds
//! the bf16 layers did and how long they took (wall clock). The f32 products are counted by
//! `unicorrn_tensor::counters`; together they are every dense product of a forward.
//!
//! Off by default (one relaxed atomic load per call); [`start`] clears them and turns them
//! on, [`take`] reads them and turns them off. Without `std` there is no clock: they stay
//! zero.

#[cfg(feature = "std")]
use core::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// What the counters saw between [`start`] and [`take`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Bf16Counters {
    /// Floating-point operations (2 per multiply-add) of the bf16 products.
    pub flops: f64,
    /// Seconds spent in them, summed over calls (wall clock per call; calls made at the
    /// same time from several threads count each).
    pub seconds: f64,
}

impl Bf16Counters {
    /// GFLOP/s of the bf16 products (NaN when there were none).
    pub fn gflops(&self) -> f64 {
        self.flops / self.seconds / 1e9
    }
}

#[cfg(feature = "std")]
static ON: AtomicBool = AtomicBool::new(false);
#[cfg(feature = "std")]
static COUNTS: [AtomicU64; 2] = [const { AtomicU64::new(0) }; 2];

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
pub fn take() -> Bf16Counters {
    #[cfg(feature = "std")]
    {
        ON.store(false, Ordering::Relaxed);
        Bf16Counters {
            flops: COUNTS[0].load(Ordering::Relaxed) as f64,
            seconds: COUNTS[1].load(Ordering::Relaxed) as f64 * 1e-9,
        }
    }
    #[cfg(not(feature = "std"))]
    {
        Bf16Counters::default()
    }
}

/// Runs `f`, a product of `multiply_adds`, and counts it when on.
pub(crate) fn timed<R>(multiply_adds: usize, f: impl FnOnce() -> R) -> R {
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
        COUNTS[0].fetch_add(flops, Ordering::Relaxed);
        COUNTS[1].fetch_add(nanos, Ordering::Relaxed);
        r
    }
    #[cfg(not(feature = "std"))]
    {
        let _ = multiply_adds;
        f()
    }
}
