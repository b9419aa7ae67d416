//! Finding the `k'` nearest points of every query: brute force, and the driver that spreads
//! queries over threads.

use alloc::vec;
use alloc::vec::Vec;

use unicorrn_tensor::Par;
use unicorrn_tensor::math::sqrt;

use crate::distance::{Distance, matrix_product, squared_direct, squared_norm};
use crate::select::{KBest, Neighbour};

/// Something that fills `out` with the `out.len()` nearest points of `y`, best first.
pub(crate) trait Searcher: Sync {
    fn search(&self, y: &[f32; 3], out: &mut [Neighbour]);
}

/// The reference twin: every point is a candidate, visited in index order.
pub(crate) struct BruteForce<'p> {
    pub(crate) points: &'p [[f32; 3]],
    pub(crate) distance: Distance,
}

impl Searcher for BruteForce<'_> {
    fn search(&self, y: &[f32; 3], out: &mut [Neighbour]) {
        brute_force(self.points, self.distance, y, out);
    }
}

pub(crate) fn brute_force(
    points: &[[f32; 3]],
    distance: Distance,
    y: &[f32; 3],
    out: &mut [Neighbour],
) {
    let mut best = KBest::new(out);
    let y_sq = squared_norm(y);
    // `points.len() ≤ u32::MAX` is checked where the point set is accepted.
    for (index, x) in (0u32..).zip(points) {
        let distance = match distance {
            Distance::Direct => sqrt(squared_direct(y, x)),
            Distance::MatrixProduct => matrix_product(y, y_sq, x, squared_norm(x)),
        };
        best.offer(Neighbour { distance, index });
    }
}

/// Below this many queries per thread, spawning costs more than it saves.
#[cfg(feature = "std")]
const MIN_QUERIES_PER_THREAD: usize = 256;

/// The `k` nearest neighbours of every query, row-major `queries.len() × k`.
pub(crate) fn search_all<S: Searcher>(
    searcher: &S,
    queries: &[[f32; 3]],
    k: usize,
    par: Par,
) -> Vec<Neighbour> {
    let empty = Neighbour {
        distance: 0.0,
        index: 0,
    };
    let mut all = vec![empty; queries.len() * k];
    if k == 0 {
        return all;
    }
    #[cfg(feature = "std")]
    {
        let threads = par
            .degree()
            .min(queries.len() / MIN_QUERIES_PER_THREAD)
            .max(1);
        if threads > 1 {
            let per_thread = queries.len().div_ceil(threads);
            std::thread::scope(|scope| {
                for (qs, out) in queries
                    .chunks(per_thread)
                    .zip(all.chunks_mut(per_thread * k))
                {
                    scope.spawn(move || search_chunk(searcher, qs, k, out));
                }
            });
            return all;
        }
    }
    #[cfg(not(feature = "std"))]
    let _ = par;
    search_chunk(searcher, queries, k, &mut all);
    all
}

fn search_chunk<S: Searcher>(searcher: &S, queries: &[[f32; 3]], k: usize, out: &mut [Neighbour]) {
    for (y, row) in queries.iter().zip(out.chunks_exact_mut(k)) {
        searcher.search(y, row);
    }
}
