//! Keeping the `k` best neighbours in the one order every path uses.

/// A candidate neighbour: its distance and its row in the point set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Neighbour {
    pub(crate) distance: f32,
    pub(crate) index: u32,
}

impl Neighbour {
    /// Ascending distance, ties broken by the lower index. Distances are never NaN
    /// (coordinates are validated), so `<` on f32 is a total order here.
    #[inline]
    fn before(&self, other: &Self) -> bool {
        self.distance < other.distance
            || (self.distance == other.distance && self.index < other.index)
    }
}

/// The `k` best candidates seen so far, sorted, whatever order they arrive in.
pub(crate) struct KBest<'a> {
    best: &'a mut [Neighbour],
    len: usize,
}

impl<'a> KBest<'a> {
    /// Collects into `buffer`, whose length is `k`.
    pub(crate) fn new(buffer: &'a mut [Neighbour]) -> Self {
        Self {
            best: buffer,
            len: 0,
        }
    }

    /// Offers a candidate (insertion sort: `k` is small, 4 in the model).
    #[inline]
    pub(crate) fn offer(&mut self, candidate: Neighbour) {
        let k = self.best.len();
        if self.len == k {
            match self.best.last() {
                Some(worst) if candidate.before(worst) => self.len -= 1,
                _ => return,
            }
        }
        let mut pos = self.len;
        while pos > 0 && candidate.before(&self.best[pos - 1]) {
            self.best[pos] = self.best[pos - 1];
            pos -= 1;
        }
        self.best[pos] = candidate;
        self.len += 1;
    }

    /// The neighbours found, best first (fewer than `k` only if fewer were offered).
    #[cfg_attr(
        not(any(feature = "std", test)),
        expect(dead_code, reason = "only the k-d tree path reads the result back")
    )]
    pub(crate) fn finish(self) -> &'a [Neighbour] {
        &self.best[..self.len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec::Vec;

    #[test]
    fn keeps_the_k_best_with_ties_by_index() {
        let mut buf = [Neighbour {
            distance: 0.0,
            index: 0,
        }; 3];
        let mut best = KBest::new(&mut buf);
        for (distance, index) in [(2.0, 7), (1.0, 9), (1.0, 3), (5.0, 1), (1.0, 4), (0.5, 8)] {
            best.offer(Neighbour { distance, index });
        }
        let got: Vec<(f32, u32)> = best
            .finish()
            .iter()
            .map(|n| (n.distance, n.index))
            .collect();
        assert_eq!(got, [(0.5, 8), (1.0, 3), (1.0, 4)]);
    }
}
