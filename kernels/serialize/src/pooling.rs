//! The index part of PTv3's `SerializedPooling` (stride 2, spec §3.6): which parent points
//! merge into which coarse point, and the coarse level's serialization.

use alloc::vec;
use alloc::vec::Vec;

use crate::error::SerializeError;
use crate::serialization::{Row, Serialization};

/// How a level pools into the next: the clusters (coarse points) and the coarse
/// serialization. Features and coordinates are reduced by the caller over
/// [`Pooling::members`] (the official `segment_csr` over `indices` / `idx_ptr`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pooling {
    pooling_depth: u32,
    cluster: Vec<usize>,
    idx_ptr: Vec<usize>,
    indices: Vec<usize>,
    heads: Vec<usize>,
    coarse: Serialization,
}

impl Serialization {
    /// Pools by stride 2: shifts every code right by 3 (batch bits move down with it) and
    /// merges the points whose row-0 codes then agree, i.e. the points sharing
    /// `(batch, grid >> 1)`. Clusters are numbered by ascending shifted row-0 code (row 0
    /// *after* any row shuffle); the coarse rows keep this level's row order, have depth
    /// `depth − 1`, and their row 0 has the identity order.
    ///
    /// At depth 0 the official code pools by 0 levels instead: codes stay, and only points
    /// with equal codes (duplicate voxels) merge.
    ///
    /// Members of a cluster are listed by ascending point index, and the head of a cluster
    /// is its first member. (The official code visits members in the order of an unstable
    /// `torch.sort(cluster)`, which only changes float summation order in a mean.)
    #[must_use]
    pub fn pool(&self) -> Pooling {
        let pooling_depth = u32::from(self.depth >= 1);
        let shift = 3 * pooling_depth;
        let n = self.len();

        // Cluster ranks: walk row 0 in sorted order; a shifted code differing from the
        // previous one starts a new cluster (shifting keeps the sort).
        let mut cluster = vec![0; n];
        let mut clusters = 0;
        if let Some(row0) = self.rows.first() {
            let mut previous = None;
            for &p in &row0.order {
                let key = row0.code[p] >> shift;
                if previous != Some(key) {
                    clusters += 1;
                    previous = Some(key);
                }
                cluster[p] = clusters - 1;
            }
        }

        // Members in CSR form by a counting sort on the cluster id (stable: ascending index).
        let mut idx_ptr = vec![0; clusters + 1];
        for &c in &cluster {
            idx_ptr[c + 1] += 1;
        }
        for c in 0..clusters {
            idx_ptr[c + 1] += idx_ptr[c];
        }
        let mut next = idx_ptr.clone();
        let mut indices = vec![0; n];
        for (p, &c) in cluster.iter().enumerate() {
            indices[next[c]] = p;
            next[c] += 1;
        }
        let heads: Vec<usize> = idx_ptr[..clusters].iter().map(|&s| indices[s]).collect();

        let depth = self.depth - pooling_depth;
        let rows: Vec<Row> = self
            .rows
            .iter()
            .map(|row| {
                let code = heads.iter().map(|&h| row.code[h] >> shift).collect();
                Row::from_code(row.curve, code)
            })
            .collect();

        // Clusters are sorted by a code whose high bits are the batch id, so each cloud's
        // clusters are contiguous and in cloud order.
        let mut offsets = vec![0; self.offsets.len()];
        if let Some(row0) = rows.first() {
            for &c in &row0.code {
                let batch = usize::try_from(c >> (3 * depth)).unwrap_or(usize::MAX);
                if let Some(count) = offsets.get_mut(batch) {
                    *count += 1;
                }
            }
        }
        let mut end = 0;
        for o in &mut offsets {
            end += *o;
            *o = end;
        }

        Pooling {
            pooling_depth,
            cluster,
            idx_ptr,
            indices,
            heads,
            coarse: Serialization {
                depth,
                offsets,
                rows,
            },
        }
    }
}

impl Pooling {
    /// `pooling_depth`: grid levels merged, 1 (stride 2), or 0 when the parent had depth 0.
    #[must_use]
    pub fn pooling_depth(&self) -> u32 {
        self.pooling_depth
    }

    /// Number of clusters, i.e. of points at the coarse level.
    #[must_use]
    pub fn clusters(&self) -> usize {
        self.heads.len()
    }

    /// `pooling_inverse`: the cluster (coarse point) of every parent point.
    #[must_use]
    pub fn cluster(&self) -> &[usize] {
        &self.cluster
    }

    /// `idx_ptr`: cluster `c`'s members are `indices()[idx_ptr()[c]..idx_ptr()[c + 1]]`.
    #[must_use]
    pub fn idx_ptr(&self) -> &[usize] {
        &self.idx_ptr
    }

    /// `indices`: parent points grouped by cluster, ascending index within a cluster.
    #[must_use]
    pub fn indices(&self) -> &[usize] {
        &self.indices
    }

    /// The parent points of cluster `c`, or `None` if there is no such cluster.
    #[must_use]
    pub fn members(&self, c: usize) -> Option<&[usize]> {
        let start = *self.idx_ptr.get(c)?;
        let end = *self.idx_ptr.get(c + 1)?;
        self.indices.get(start..end)
    }

    /// `head_indices`: one parent point per cluster (its first member). Batch ids, grid
    /// coordinates (shifted) and codes are read from it.
    #[must_use]
    pub fn heads(&self) -> &[usize] {
        &self.heads
    }

    /// The coarse level's serialization (`code'[:, head]`, its orders, `depth − pooling_depth`).
    /// Shuffle its rows with [`Serialization::permute_rows`] as the official pooling does.
    #[must_use]
    pub fn coarse(&self) -> &Serialization {
        &self.coarse
    }

    /// Like [`Pooling::coarse`], by value.
    #[must_use]
    pub fn into_coarse(self) -> Serialization {
        self.coarse
    }

    /// The coarse grid, `grid[head] >> pooling_depth`, from the parent level's grid.
    ///
    /// # Errors
    /// [`SerializeError::GridLength`] if `grid` does not have one entry per parent point.
    pub fn coarse_grid(&self, grid: &[[i32; 3]]) -> Result<Vec<[i32; 3]>, SerializeError> {
        if grid.len() != self.cluster.len() {
            return Err(SerializeError::GridLength {
                expected: self.cluster.len(),
                actual: grid.len(),
            });
        }
        Ok(self
            .heads
            .iter()
            .map(|&h| grid[h].map(|v| v >> self.pooling_depth))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use crate::{CURVES, serialize};

    #[test]
    fn siblings_merge_and_cousins_do_not() {
        // Points 0, 2 share the parent voxel (0, 1, 0); point 1 is alone; point 3 is in
        // the same voxel as 0 but in the next cloud.
        let grid = [[1, 2, 0], [2, 2, 0], [0, 3, 1], [1, 2, 1]];
        let s = serialize(&grid, &[3, 4], &CURVES).expect("valid");
        assert_eq!(s.depth(), 2);
        let p = s.pool();
        assert_eq!(p.pooling_depth(), 1);
        assert_eq!(p.clusters(), 3);
        let c = p.cluster();
        assert_eq!(c[0], c[2]);
        assert_ne!(c[0], c[1]);
        assert_eq!(c[3], 2, "the second cloud comes last");
        assert_eq!(p.members(c[0]), Some(&[0, 2][..]));
        assert_eq!(p.members(3), None);
        assert_eq!(p.coarse().depth(), 1);
        assert_eq!(p.coarse().offsets(), &[2, 3]);
        assert_eq!(p.coarse().rows()[0].order(), &[0, 1, 2]);
        let coarse = p.coarse_grid(&grid).expect("parent grid");
        assert_eq!(coarse[c[0]], [0, 1, 0]);
        assert_eq!(coarse[c[1]], [1, 1, 0]);
        assert_eq!(coarse[2], [0, 1, 0]);
        assert!(p.coarse_grid(&grid[..3]).is_err());
    }

    #[test]
    fn depth_zero_pools_duplicates_only() {
        let s = serialize(&[[0, 0, 0]; 3], &[2, 3], &CURVES).expect("valid");
        let p = s.pool();
        assert_eq!(p.pooling_depth(), 0);
        assert_eq!(p.cluster(), &[0, 0, 1]);
        assert_eq!(p.coarse().depth(), 0);
        assert_eq!(p.coarse().rows()[3].code(), &[0, 1]);
        assert_eq!(p.coarse().offsets(), &[1, 2]);
    }
}
