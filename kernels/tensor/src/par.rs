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
}
