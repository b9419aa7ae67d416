//! Steps 1–3 together: from queries and their coarse matches to the selected crop pairs.

use super::check::{check_coordinates, check_coverage, check_overlap};
use super::greedy::greedy_selection;
use super::score::score_cells;
use super::windows::window_grid;
use super::{CropPair, FineError, FineOptions};

/// Steps 1–3 of §8.3: the two window grids, the scoring of every window with ≥ 10
/// correspondences against its partner image, and the greedy cover. Pairs come in
/// selection order over the rows "first-image windows, then second-image windows", each
/// group in row-major (y, then x) window order.
///
/// `queries` are first-image pixels; `coarse[i]` is the coarse match of `queries[i]` in
/// second-image pixels, **already rounded by the caller** as the reference does
/// (`torch.round`, half to even). `size1`, `size2` and `window` are `(width, height)`.
/// An empty list means no window holds enough correspondences. Like the reference it
/// holds a dense weight row per scored window: `8 · queries` bytes each.
///
/// # Errors
/// [`FineError::EmptyWindow`], [`FineError::ImageSmallerThanWindow`],
/// [`FineError::LengthMismatch`], [`FineError::BadCoordinate`], bad options and window counts
/// (see [`start_positions`](super::start_positions), [`greedy_selection`]).
pub fn plan_crops(
    queries: &[[f64; 2]],
    coarse: &[[f64; 2]],
    size1: (usize, usize),
    size2: (usize, usize),
    window: (usize, usize),
    options: &FineOptions,
) -> Result<Vec<CropPair>, FineError> {
    check_coverage(options.coverage)?;
    check_overlap(options.overlap)?;
    if window.0 == 0 || window.1 == 0 {
        return Err(FineError::EmptyWindow { window });
    }
    for (image, size) in [(1u8, size1), (2, size2)] {
        if size.0 < window.0 || size.1 < window.1 {
            return Err(FineError::ImageSmallerThanWindow {
                image,
                size,
                window,
            });
        }
    }
    if queries.len() != coarse.len() {
        return Err(FineError::LengthMismatch {
            queries: queries.len(),
            coarse: coarse.len(),
        });
    }
    check_coordinates("queries", queries)?;
    check_coordinates("coarse", coarse)?;

    let grid1 = window_grid(size1, window, options.overlap)?;
    let grid2 = window_grid(size2, window, options.overlap)?;
    let from1 = score_cells(&grid1, queries, coarse, size2, window);
    let from2 = score_cells(&grid2, coarse, queries, size1, window);

    let points = queries.len();
    let mut pairs = Vec::new();
    let mut weights = Vec::new();
    for cell in from1 {
        pairs.push(CropPair {
            img1: cell.own,
            img2: cell.partner,
        });
        weights.extend(cell.weights);
    }
    for cell in from2 {
        pairs.push(CropPair {
            img1: cell.partner,
            img2: cell.own,
        });
        weights.extend(cell.weights);
    }
    let order = greedy_selection(&weights, points, options.coverage)?;
    Ok(order.into_iter().map(|i| pairs[i]).collect())
}
