//! A static 3-D k-d tree for bounded nearest-neighbour queries.
//!
//! Open3D scores each RANSAC hypothesis by searching, for every transformed source point, the
//! nearest target point within the inlier distance (a KD-tree hybrid search with one
//! neighbour). Doing that by brute force would cost `n²` per hypothesis, 50 000 times over;
//! the tree makes it `n log n`.

use alloc::vec::Vec;
use glam::DVec3;

/// Ranges at most this long are scanned linearly instead of split further.
const LEAF: usize = 8;

/// A balanced k-d tree over a fixed point set, stored implicitly: the points are permuted so
/// that every range `lo..hi` has its splitting point at `(lo + hi) / 2`, with smaller
/// coordinates (on that node's axis) before it and larger ones after.
pub(crate) struct KdTree {
    points: Vec<DVec3>,
    /// `index[k]` is the caller's index of `points[k]`.
    index: Vec<usize>,
    /// Splitting axis (0, 1, 2) of the node at each position; unused inside leaves.
    axis: Vec<u8>,
}

fn coord(p: DVec3, axis: u8) -> f64 {
    match axis {
        0 => p.x,
        1 => p.y,
        _ => p.z,
    }
}

impl KdTree {
    /// Builds the tree over `points` (finite coordinates: the callers check).
    pub(crate) fn new(points: &[DVec3]) -> Self {
        let mut order: Vec<(DVec3, usize)> = points.iter().copied().zip(0..).collect();
        let mut axis = alloc::vec![0u8; points.len()];
        build(&mut order, &mut axis, 0);
        Self {
            points: order.iter().map(|(p, _)| *p).collect(),
            index: order.iter().map(|(_, i)| *i).collect(),
            axis,
        }
    }

    /// The point nearest to `query` with squared distance strictly below `bound_sq`, as
    /// `(caller's index, squared distance)`; ties go to the smaller index. `None` if no point
    /// is that close.
    pub(crate) fn nearest_within(&self, query: DVec3, bound_sq: f64) -> Option<(usize, f64)> {
        let mut best = Best {
            index: usize::MAX,
            dist_sq: bound_sq,
        };
        self.search(0, self.points.len(), query, &mut best);
        (best.index != usize::MAX).then_some((best.index, best.dist_sq))
    }

    fn search(&self, lo: usize, hi: usize, q: DVec3, best: &mut Best) {
        if hi - lo <= LEAF {
            for k in lo..hi {
                best.offer(self.index[k], (self.points[k] - q).length_squared());
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let p = self.points[mid];
        best.offer(self.index[mid], (p - q).length_squared());
        let diff = coord(q, self.axis[mid]) - coord(p, self.axis[mid]);
        let (near, far) = if diff < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(near.0, near.1, q, best);
        // The far side can only hold a closer point if the splitting plane is closer. `<=`
        // keeps equal-distance points of smaller index reachable.
        if diff * diff <= best.dist_sq {
            self.search(far.0, far.1, q, best);
        }
    }
}

struct Best {
    index: usize,
    dist_sq: f64,
}

impl Best {
    fn offer(&mut self, index: usize, dist_sq: f64) {
        let closer = dist_sq < self.dist_sq;
        let tie = dist_sq == self.dist_sq && self.index != usize::MAX && index < self.index;
        if closer || tie {
            (self.index, self.dist_sq) = (index, dist_sq);
        }
    }
}

fn build(items: &mut [(DVec3, usize)], axis: &mut [u8], offset: usize) {
    let n = items.len();
    if n <= LEAF {
        return;
    }
    // Split the widest extent: balanced depth whatever the cloud's shape.
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for (p, _) in items.iter() {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let extent = hi - lo;
    let a: u8 = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    let mid = n / 2;
    items.select_nth_unstable_by(mid, |u, v| coord(u.0, a).total_cmp(&coord(v.0, a)));
    axis[offset + mid] = a;
    let (left, rest) = items.split_at_mut(mid);
    build(left, axis, offset);
    build(&mut rest[1..], axis, offset + mid + 1);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    fn brute(points: &[DVec3], q: DVec3, bound_sq: f64) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for (i, p) in points.iter().enumerate() {
            let d = (*p - q).length_squared();
            if d < bound_sq && best.is_none_or(|(_, b)| d < b) {
                best = Some((i, d));
            }
        }
        best
    }

    #[test]
    fn agrees_with_brute_force() {
        let mut rng = SplitMix64::new(5);
        let mut r = || rng.next_f64() * 2.0 - 1.0;
        let points: Vec<DVec3> = (0..300).map(|_| DVec3::new(r(), r(), 0.3 * r())).collect();
        let tree = KdTree::new(&points);
        for _ in 0..500 {
            let q = DVec3::new(r(), r(), r());
            for bound in [0.01, 0.1, 0.5, f64::INFINITY] {
                assert_eq!(tree.nearest_within(q, bound), brute(&points, q, bound));
            }
        }
    }

    #[test]
    fn the_bound_is_strict_and_ties_go_to_the_smaller_index() {
        let points = [DVec3::X, DVec3::NEG_X, DVec3::new(0.0, 3.0, 0.0)];
        let tree = KdTree::new(&points);
        // Both ±x are at squared distance 1 from the origin.
        assert_eq!(tree.nearest_within(DVec3::ZERO, 1.0), None);
        assert_eq!(tree.nearest_within(DVec3::ZERO, 1.5), Some((0, 1.0)));
        assert_eq!(KdTree::new(&[]).nearest_within(DVec3::ZERO, 1.0), None);
    }
}
