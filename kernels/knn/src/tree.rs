//! The fast path: kiddo's immutable k-d tree, made to return exactly the brute-force answer.

use core::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use unicorrn_tensor::math::sqrt;

use crate::Distance;
use crate::distance::squared_direct;
use crate::search::{Searcher, brute_force};
use crate::select::{KBest, Neighbour};

/// Relative widening of the radius query. kiddo prunes with node bounds it updates
/// incrementally in f32, which can overshoot the exact bound by a few ulps; this margin
/// (≈ 1e-3) dwarfs that and costs a negligible number of extra candidates.
const RADIUS_MARGIN: f32 = 1.0 / 1024.0;

/// kiddo's `nearest_n` finds *some* `k` nearest points, but which of several equidistant
/// points it keeps is unspecified. So it only supplies a radius: every point of the true
/// top `k` (by distance, then index) lies within the `k`-th distance it found. A radius
/// query then collects all points that close, and [`KBest`] picks the `k` best by
/// (distance, index), recomputing each distance with the brute force's own arithmetic.
pub(crate) struct TreeSearch<'t> {
    tree: &'t ImmutableKdTree<f32, 3>,
    points: &'t [[f32; 3]],
}

impl<'t> TreeSearch<'t> {
    pub(crate) fn new(tree: &'t ImmutableKdTree<f32, 3>, points: &'t [[f32; 3]]) -> Self {
        Self { tree, points }
    }
}

impl Searcher for TreeSearch<'_> {
    fn search(&self, y: &[f32; 3], out: &mut [Neighbour]) {
        let k = out.len();
        let Some(k_nonzero) = NonZeroUsize::new(k) else {
            return;
        };
        let first = self
            .tree
            .query(y)
            .nearest_n::<SquaredEuclidean<f32>>(k_nonzero)
            .execute();
        let mut radius_sq = 0.0f32;
        let mut complete = first.len() == k;
        for n in &first {
            match self.points.get(n.item as usize) {
                Some(x) => radius_sq = radius_sq.max(squared_direct(y, x)),
                None => complete = false,
            }
        }
        if complete {
            let radius = radius_sq + radius_sq * RADIUS_MARGIN + f32::MIN_POSITIVE;
            let mut best = KBest::new(out);
            self.tree
                .query(y)
                .within::<SquaredEuclidean<f32>>(radius)
                .unsorted()
                .visit(|found| {
                    if let Some(x) = self.points.get(found.item as usize) {
                        best.offer(Neighbour {
                            distance: sqrt(squared_direct(y, x)),
                            index: found.item,
                        });
                    }
                });
            if best.finish().len() == k {
                return;
            }
        }
        // Not reached with validated input; kept so that no answer is ever short.
        brute_force(self.points, Distance::Direct, y, out);
    }
}
