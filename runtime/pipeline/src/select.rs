//! Which queries coarse-to-fine refines, as the official variants pick them
//! (`inference_engine.py`): every query (`coarse_to_fine`), the most confident ones
//! (`conf_coarse_to_fine`), or keypoints sampled by confidence from a grid of the network
//! image (`keypoint_selection_coarse_to_fine`).

use unicorrn_geometry::SplitMix64;

use crate::fine::FineOptions;

/// The official `conf_threshold` of both confidence-driven variants.
pub const CONF_THRESHOLD: f32 = 1.0001;
/// The official `conf_topk` of `conf_coarse_to_fine`.
pub const CONF_TOP_K: usize = 3000;
/// The official `grid_size` of keypoint selection: cells of 4 network pixels.
pub const KEYPOINT_CELL: usize = 4;
/// The official `conf_topk` of keypoint selection: the keypoints sampled.
pub const KEYPOINT_COUNT: usize = 5000;
/// The temperature of the softmax keypoints are sampled from (the official `/ 0.2`).
pub const KEYPOINT_TEMPERATURE: f64 = 0.2;

/// Which of the coarse matches coarse-to-fine refines.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Selection {
    /// Every query (official `coarse_to_fine`).
    All,
    /// The confident ones (official `conf_coarse_to_fine`), by [`select_by_confidence`].
    Confidence {
        /// A coarse match is confident when its raw `info` is above this.
        threshold: f32,
        /// How many to keep at most; at least half of it are kept.
        top_k: usize,
    },
}

/// How coarse-to-fine runs: which queries it refines, the crop planner's knobs, and the
/// sub-pixel scale of the crops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Refinement {
    /// Which coarse matches are refined.
    pub selection: Selection,
    /// The crop planner's coverage and overlap.
    pub fine: FineOptions,
    /// The official `subpixel_scale`: crops of `1/s` of the network size, upsampled `s`
    /// times (bilinear) before the model sees them, so that a network pixel is `1/s` of an
    /// image pixel. `s` must divide both sides of the network size; 1 is the official
    /// default and plain crops.
    pub subpixel_scale: usize,
}

impl Default for Refinement {
    /// The official `coarse_to_fine`: every query, coverage 0.9, overlap 0.5, scale 1.
    fn default() -> Self {
        Self {
            selection: Selection::All,
            fine: FineOptions::default(),
            subpixel_scale: 1,
        }
    }
}

impl Selection {
    /// The official `conf_coarse_to_fine` defaults ([`CONF_THRESHOLD`], [`CONF_TOP_K`]).
    pub fn confidence() -> Self {
        Self::Confidence {
            threshold: CONF_THRESHOLD,
            top_k: CONF_TOP_K,
        }
    }
}

/// The indices of the coarse matches `conf_coarse_to_fine` refines, in the order it takes
/// them. With `n` matches whose `info` is above `threshold`:
/// * `n > top_k`: the `top_k` most confident, most confident first (`torch.topk`);
/// * `n < top_k / 2` (integer division): the `top_k / 2` most confident, likewise;
/// * otherwise: those `n`, in query order (the boolean mask).
///
/// Two differences from `torch.topk`, where it leaves things open or fails: equal
/// confidences are taken in query order, and asking for more matches than there are
/// takes all of them (torch raises).
pub fn select_by_confidence(info: &[f32], threshold: f32, top_k: usize) -> Vec<usize> {
    let above: Vec<usize> = (0..info.len()).filter(|&i| info[i] > threshold).collect();
    if above.len() > top_k {
        most_confident(info, top_k)
    } else if above.len() < top_k / 2 {
        most_confident(info, top_k / 2)
    } else {
        above
    }
}

/// The `k` largest of `info` (all of them if there are fewer), largest first, equal values
/// in index order.
fn most_confident(info: &[f32], k: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..info.len()).collect();
    order.sort_by(|&a, &b| info[b].total_cmp(&info[a]).then(a.cmp(&b)));
    order.truncate(k);
    order
}

/// The official keypoint grid (`cartesian_img_coord(H/c, W/c, patch_size=c)`): the centres
/// `(i·c + c/2, j·c + c/2)` of the `c`-pixel cells of a `width × height` network image,
/// row by row. Empty when `c = 0` or no cell fits.
pub fn keypoint_grid((width, height): (usize, usize), cell: usize) -> Vec<[f32; 2]> {
    if cell == 0 {
        return Vec::new();
    }
    let half = cell as f32 / 2.0;
    let (cols, rows) = (width / cell, height / cell);
    let mut grid = Vec::with_capacity(cols * rows);
    for j in 0..rows {
        for i in 0..cols {
            grid.push([(i * cell) as f32 + half, (j * cell) as f32 + half]);
        }
    }
    grid
}

/// `count` distinct indices sampled without replacement with probabilities
/// `softmax(info / temperature)`, as `torch.multinomial(…, replacement=False)` samples
/// them: each index gets the key `p / q` with `q ~ Exp(1)`, and the `count` largest keys
/// win, largest first. The draws come from [`SplitMix64`] seeded with `seed` (torch's
/// generator is not reproduced); asking for more than there are returns a permutation of
/// all (torch raises).
pub fn sample_by_confidence(info: &[f32], count: usize, temperature: f64, seed: u64) -> Vec<usize> {
    let max = info
        .iter()
        .map(|&v| f64::from(v))
        .fold(f64::NEG_INFINITY, f64::max);
    let weights: Vec<f64> = info
        .iter()
        .map(|&v| ((f64::from(v) - max) / temperature).exp())
        .collect();
    let total: f64 = weights.iter().sum();
    let mut rng = SplitMix64::new(seed);
    let keys: Vec<f64> = weights
        .iter()
        .map(|w| {
            // u in (0, 1]: −ln u is an Exp(1) draw, never infinite.
            let u = 1.0 - rng.next_f64();
            (w / total) / -u.ln()
        })
        .collect();
    let mut order: Vec<usize> = (0..info.len()).collect();
    order.sort_by(|&a, &b| keys[b].total_cmp(&keys[a]).then(a.cmp(&b)));
    order.truncate(count);
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn above_top_k_takes_the_top_k_most_confident_first() {
        let info = [1.5, 3.0, 0.2, 2.0, 2.0, 5.0];
        // Five above 1.0001 > top_k 4: the four largest, largest first, ties by index.
        assert_eq!(select_by_confidence(&info, CONF_THRESHOLD, 4), [5, 1, 3, 4]);
    }

    #[test]
    fn between_half_and_top_k_keeps_the_mask_in_query_order() {
        let info = [1.5, 3.0, 0.2, 2.0, 0.5, 5.0];
        // Four above; top_k 6: 4 ≥ 6/2 and ≤ 6, the mask.
        assert_eq!(select_by_confidence(&info, CONF_THRESHOLD, 6), [0, 1, 3, 5]);
        // top_k 8: 4 ≥ 8/2 still.
        assert_eq!(select_by_confidence(&info, CONF_THRESHOLD, 8), [0, 1, 3, 5]);
    }

    #[test]
    fn below_half_of_top_k_takes_half_of_it_by_confidence() {
        let info = [1.5, 3.0, 0.2, 2.0, 0.5, 5.0];
        // Four above; top_k 10: 4 < 5, so the 5 most confident, even those below.
        assert_eq!(
            select_by_confidence(&info, CONF_THRESHOLD, 10),
            [5, 1, 3, 0, 4]
        );
        // top_k 9: 9/2 = 4 and 4 is not < 4, the mask.
        assert_eq!(select_by_confidence(&info, CONF_THRESHOLD, 9), [0, 1, 3, 5]);
        // More than there are: all of them.
        assert_eq!(select_by_confidence(&info, 10.0, 100).len(), 6);
    }

    #[test]
    fn the_keypoint_grid_is_the_cell_centres_row_by_row() {
        let g = keypoint_grid((10, 9), 4);
        assert_eq!(g, [[2.0, 2.0], [6.0, 2.0], [2.0, 6.0], [6.0, 6.0]]);
        assert_eq!(keypoint_grid((512, 384), KEYPOINT_CELL).len(), 128 * 96);
        assert!(keypoint_grid((3, 3), 4).is_empty());
        assert!(keypoint_grid((3, 3), 0).is_empty());
    }

    #[test]
    fn sampling_is_without_replacement_and_seeded() {
        let info: Vec<f32> = (0..50).map(|i| (i % 7) as f32 * 0.1).collect();
        let a = sample_by_confidence(&info, 20, KEYPOINT_TEMPERATURE, 7);
        assert_eq!(a.len(), 20);
        let mut distinct = a.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), 20);
        assert_eq!(a, sample_by_confidence(&info, 20, KEYPOINT_TEMPERATURE, 7));
        assert_ne!(a, sample_by_confidence(&info, 20, KEYPOINT_TEMPERATURE, 8));
        assert_eq!(sample_by_confidence(&info, 80, 0.2, 1).len(), 50);
    }

    #[test]
    fn sampling_follows_the_softmax() {
        // Index 0 has e^(5/0.2) ≈ 7e10 times the weight of the others: drawn first always.
        let mut info = vec![0.0_f32; 100];
        info[0] = 5.0;
        for seed in 0..20 {
            assert_eq!(sample_by_confidence(&info, 3, 0.2, seed)[0], 0);
        }
        // Two weights 1 : e^1 at temperature 1: the heavier is drawn first ≈ 73 % of the
        // time (e / (1 + e)).
        let first_heavy = (0..4000)
            .filter(|&s| sample_by_confidence(&[0.0, 1.0], 1, 1.0, s)[0] == 1)
            .count();
        assert!((2800..3050).contains(&first_heavy), "{first_heavy}");
    }
}
