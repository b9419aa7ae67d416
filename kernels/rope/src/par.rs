//! Splitting row-wise work over threads (only with `std`; otherwise everything runs on the
//! caller's thread).

use unicorrn_tensor::Par;

/// How many threads `work` units deserve when each thread should get at least
/// `min_per_thread` of them.
pub(crate) fn threads_for(par: Par, work: usize, min_per_thread: usize) -> usize {
    #[cfg(feature = "std")]
    {
        par.degree().min(work / min_per_thread.max(1)).max(1)
    }
    #[cfg(not(feature = "std"))]
    {
        let _ = (par, work, min_per_thread);
        1
    }
}

/// Runs `f` on every item, on up to `threads` threads (the caller's thread takes the last
/// item). Items are independent chunks, so the result does not depend on `threads`.
pub(crate) fn for_each<T: Send>(
    threads: usize,
    items: impl Iterator<Item = T>,
    f: impl Fn(T) + Sync,
) {
    #[cfg(feature = "std")]
    if threads > 1 {
        let f = &f;
        // Rayon's persistent pool: spawning fresh threads per table cost more than it saved.
        let items: alloc::vec::Vec<T> = items.collect();
        rayon::scope(|scope| {
            let mut items = items.into_iter().peekable();
            while let Some(item) = items.next() {
                if items.peek().is_some() {
                    scope.spawn(move |_| f(item));
                } else {
                    f(item);
                }
            }
        });
        return;
    }
    let _ = threads;
    items.for_each(f);
}
