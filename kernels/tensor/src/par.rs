use core::num::NonZeroUsize;

/// How many threads an operation may use.
///
/// Parallelism is an argument, never a global: the model passes the `Par` of the request
/// it is serving. Without the `std` feature every op runs sequentially whatever it is given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Par {
    /// One thread, the caller's.
    #[default]
    Seq,
    /// Up to this many threads.
    Threads(NonZeroUsize),
}

impl Par {
    /// `Par::Threads(n)`, or `Par::Seq` for `n ≤ 1`.
    pub fn threads(n: usize) -> Self {
        match NonZeroUsize::new(n) {
            Some(n) if n.get() > 1 => Self::Threads(n),
            _ => Self::Seq,
        }
    }

    /// The number of threads (1 for `Seq`).
    pub fn degree(self) -> usize {
        match self {
            Self::Seq => 1,
            Self::Threads(n) => n.get(),
        }
    }

    /// These threads split in two (`n/2` and `n − n/2`) for two pieces of work run side by
    /// side, or `None` for one thread (nothing to split).
    pub fn halves(self) -> Option<(Self, Self)> {
        let n = self.degree();
        (n >= 2).then(|| (Self::threads(n / 2), Self::threads(n - n / 2)))
    }
}

/// Whether two pieces of work of sizes `a` and `b` are close enough to run side by side on
/// [`Par::halves`] (the smaller at least 4/5 of the larger): otherwise the half with the
/// smaller piece would wait for the other.
pub fn about_equal(a: usize, b: usize) -> bool {
    5 * a.min(b) >= 4 * a.max(b)
}
