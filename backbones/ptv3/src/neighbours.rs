//! The neighbour map of a submanifold convolution: for every kernel tap, which input point
//! feeds which output point. Built once per level and kernel size, shared by every
//! convolution of that level (spconv's `indice_key`).
//!
//! # Duplicate voxels
//! Several points may share a voxel (the official pre-processing keeps them). spconv 2.x's
//! CPU build (its `Native` algorithm, one thread) then behaves deterministically, and we
//! reproduce it (spec §3.3, fixtures README § PTv3 features). Let `rep(v)` be the lowest point
//! index in voxel `v`, and split the kernel taps by flat index `a·K² + b·K + c` into the
//! centre, the first half (below it) and the second half (above it):
//!
//! * centre: every point reads itself;
//! * second-half tap `d`: point `i` reads `rep(g_i + d)` only;
//! * first-half tap `d`: only `rep(g_i)` receives, and it reads *every* point of `g_i + d`.
//!
//! With unique voxels this is the plain submanifold convolution.

use alloc::vec::Vec;

use unicorrn_nn::ForwardError;

/// Pairs `(input point, output point)` of one kernel tap, sorted by output.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Tap {
    /// Input point of every pair.
    pub input: Vec<usize>,
    /// Output point of every pair.
    pub output: Vec<usize>,
}

/// The neighbour map of one level for a cubic kernel of odd side `K`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NeighbourMap {
    kernel: usize,
    points: usize,
    /// `K³` taps in flat `(a, b, c)` order; the centre tap is empty (it is the identity).
    taps: Vec<Tap>,
}

/// Largest kernel side accepted (the model uses 3 and 5).
pub const MAX_KERNEL: usize = 9;

impl NeighbourMap {
    /// Bytes of its `(input, output)` pairs.
    pub fn heap_bytes(&self) -> usize {
        self.taps
            .iter()
            .map(|t| size_of_val(&*t.input) + size_of_val(&*t.output))
            .sum()
    }

    /// Builds the map of the points `grid` (batched by `offsets`) for kernel side `kernel`.
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"kernel"`) for an even kernel, zero or above
    /// [`MAX_KERNEL`]; (`"grid"`) for a coordinate outside `0..=65535`, offsets that do not
    /// describe the grid, or more than `2^15 − 1` clouds.
    pub fn build(
        grid: &[[i32; 3]],
        offsets: &[usize],
        kernel: usize,
    ) -> Result<Self, ForwardError> {
        if kernel.is_multiple_of(2) || kernel > MAX_KERNEL {
            return Err(input(
                "kernel",
                alloc::format!("kernel side {kernel} must be odd and at most {MAX_KERNEL}"),
            ));
        }
        let voxels = VoxelIndex::new(grid, offsets)?;
        let r = (kernel / 2) as i32;
        let volume = kernel * kernel * kernel;
        let centre = volume / 2;
        let mut taps = Vec::with_capacity(volume);
        for t in 0..volume {
            let d = [
                (t / (kernel * kernel)) as i32 - r,
                ((t / kernel) % kernel) as i32 - r,
                (t % kernel) as i32 - r,
            ];
            let mut tap = Tap::default();
            if t > centre {
                for (i, &g) in grid.iter().enumerate() {
                    if let Some(v) = voxels.find(voxels.batch[i], g, d) {
                        tap.input.push(voxels.members(v)[0]);
                        tap.output.push(i);
                    }
                }
            } else if t < centre {
                for (i, &g) in grid.iter().enumerate() {
                    if !voxels.is_rep(i) {
                        continue;
                    }
                    if let Some(v) = voxels.find(voxels.batch[i], g, d) {
                        for &j in voxels.members(v) {
                            tap.input.push(j);
                            tap.output.push(i);
                        }
                    }
                }
            }
            taps.push(tap);
        }
        Ok(Self {
            kernel,
            points: grid.len(),
            taps,
        })
    }

    /// Kernel side `K`.
    pub fn kernel(&self) -> usize {
        self.kernel
    }

    /// Number of points (input sites = output sites).
    pub fn points(&self) -> usize {
        self.points
    }

    /// Flat index of the centre tap, `(K³ − 1) / 2`.
    pub fn centre(&self) -> usize {
        self.taps.len() / 2
    }

    /// The pairs of every tap, flat `(a, b, c)` order (`a` ↔ x). The centre tap is empty:
    /// it pairs every point with itself.
    pub fn taps(&self) -> &[Tap] {
        &self.taps
    }
}

fn input(input: &'static str, problem: alloc::string::String) -> ForwardError {
    ForwardError::Input { input, problem }
}

/// Voxels of a batch, sorted by `(batch, x, y, z)`, each with its points in ascending order.
struct VoxelIndex {
    batch: Vec<u64>,
    /// Sorted unique keys.
    keys: Vec<u64>,
    /// `starts[v]..starts[v + 1]` are voxel `v`'s points in `points`.
    starts: Vec<usize>,
    points: Vec<usize>,
    /// Whether point `i` is the lowest index of its voxel.
    rep: Vec<bool>,
}

const AXIS_BITS: u32 = 16;

fn pack(batch: u64, g: [i32; 3]) -> Option<u64> {
    let mut key = batch;
    for v in g {
        let v = u64::try_from(v).ok().filter(|&v| v < 1 << AXIS_BITS)?;
        key = (key << AXIS_BITS) | v;
    }
    Some(key)
}

impl VoxelIndex {
    fn new(grid: &[[i32; 3]], offsets: &[usize]) -> Result<Self, ForwardError> {
        unicorrn_serialize::check_offsets(offsets, grid.len())
            .map_err(|e| input("offsets", alloc::format!("{e}")))?;
        if offsets.len() >= 1 << 15 {
            return Err(input(
                "offsets",
                alloc::format!("{} clouds are too many", offsets.len()),
            ));
        }
        let mut batch = Vec::with_capacity(grid.len());
        let mut start = 0;
        for (b, &end) in offsets.iter().enumerate() {
            batch.extend((start..end).map(|_| b as u64));
            start = end;
        }
        let mut keyed = Vec::with_capacity(grid.len());
        for (i, (&b, &g)) in batch.iter().zip(grid).enumerate() {
            let key = pack(b, g).ok_or_else(|| {
                input(
                    "grid",
                    alloc::format!("grid coordinate {g:?} of point {i} is outside 0..=65535"),
                )
            })?;
            keyed.push((key, i));
        }
        // (key, index) pairs are distinct, so the unstable sort is deterministic and puts a
        // voxel's points in ascending index order.
        keyed.sort_unstable();
        let mut keys = Vec::new();
        let mut starts = Vec::new();
        let mut rep = alloc::vec![false; grid.len()];
        for (pos, &(key, i)) in keyed.iter().enumerate() {
            if keys.last() != Some(&key) {
                keys.push(key);
                starts.push(pos);
                rep[i] = true;
            }
        }
        starts.push(keyed.len());
        Ok(Self {
            batch,
            keys,
            starts,
            points: keyed.into_iter().map(|(_, i)| i).collect(),
            rep,
        })
    }

    fn is_rep(&self, i: usize) -> bool {
        self.rep[i]
    }

    fn members(&self, v: usize) -> &[usize] {
        &self.points[self.starts[v]..self.starts[v + 1]]
    }

    /// The voxel at `g + d` in cloud `batch`, if occupied.
    fn find(&self, batch: u64, g: [i32; 3], d: [i32; 3]) -> Option<usize> {
        let key = pack(batch, [g[0] + d[0], g[1] + d[1], g[2] + d[2]])?;
        self.keys.binary_search(&key).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    /// The spec's minimal example (§3.3): points 0, 1 at v, 2 at v + x, 3 at v − x.
    #[test]
    fn duplicates_follow_the_spconv_cpu_rule() {
        let grid = [[1, 1, 1], [1, 1, 1], [2, 1, 1], [0, 1, 1]];
        let map = NeighbourMap::build(&grid, &[4], 3).unwrap();
        let plus_x = 2 * 9 + 4; // (a, b, c) = (2, 1, 1)
        let minus_x = 4; // (0, 1, 1)
        let pairs = |t: usize| -> Vec<(usize, usize)> {
            let tap = &map.taps()[t];
            tap.input
                .iter()
                .copied()
                .zip(tap.output.iter().copied())
                .collect()
        };
        // +x is in the second half: every point reads the lowest point of voxel g + x.
        assert_eq!(pairs(plus_x), vec![(2, 0), (2, 1), (0, 3)]);
        // −x is in the first half: only the lowest point of a voxel receives, from every
        // point of voxel g − x.
        assert_eq!(pairs(minus_x), vec![(3, 0), (0, 2), (1, 2)]);
        assert!(map.taps()[map.centre()].input.is_empty());
    }

    #[test]
    fn bad_kernels_and_grids_are_named() {
        assert!(NeighbourMap::build(&[[0, 0, 0]], &[1], 4).is_err());
        assert!(NeighbourMap::build(&[[0, 0, 0]], &[1], 11).is_err());
        assert!(NeighbourMap::build(&[[0, -1, 0]], &[1], 3).is_err());
        assert!(NeighbourMap::build(&[[0, 0, 0]], &[2], 3).is_err());
        // Neighbours across clouds do not count.
        let map = NeighbourMap::build(&[[0, 0, 0], [1, 0, 0]], &[1, 2], 3).unwrap();
        assert!(map.taps().iter().all(|t| t.input.is_empty()));
    }
}
