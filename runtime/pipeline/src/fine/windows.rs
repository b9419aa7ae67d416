//! Step 1 (`_start_pos`, `_make_overlapping_grid`, `_norm_windows`): where the windows of
//! the network size go, on a grid over one image or centred on a cell of any size.

use super::check::check_overlap;
use super::numeric::{linspace, python_floor_div};
use super::{FineError, MAX_WINDOWS_PER_AXIS, Window};

/// Window starts along one axis (`_start_pos`): `n = 2 + int((last − 1) // spacing)` with
/// `last = total − window` and `spacing = window · (1 − overlap)`, then
/// `round(linspace(0, last, n))` half to even. The first window starts at 0, the last at
/// `last`, neighbours overlap by at least `overlap`.
///
/// When `total == window`, `(−1) // spacing` is −1, so `n = 1` and the only start is 0
/// (a spacing under one pixel would make `n ≤ 0`: 0 gives no window as in the reference,
/// a negative count is refused where the reference raises).
///
/// # Errors
/// [`FineError::AxisShorterThanWindow`], [`FineError::InvalidOption`] for an overlap
/// outside `[0, 1)`, [`FineError::WindowCount`].
pub fn start_positions(total: usize, window: usize, overlap: f64) -> Result<Vec<usize>, FineError> {
    check_overlap(overlap)?;
    if total < window {
        return Err(FineError::AxisShorterThanWindow { total, window });
    }
    let spacing = window as f64 * (1.0 - overlap);
    let last = total - window;
    let count = 2.0 + python_floor_div(last as f64 - 1.0, spacing);
    if !(0.0..=MAX_WINDOWS_PER_AXIS as f64).contains(&count) {
        return Err(FineError::WindowCount {
            total,
            window,
            count,
        });
    }
    // `count` is integral and in range (checked above).
    let n = count as usize;
    Ok(linspace(last as f64, n)
        .into_iter()
        .map(|v| v.round_ties_even() as usize)
        .collect())
}

/// Places a window of the network size on `cell` (`[x0, y0, x1, y1]`, any size) as
/// `_norm_windows` with a forced resolution does: centre it on the cell (floating
/// point, as the reference orders it), floor, restore the exact size from the far edge,
/// then shift it inside the `image` (`(width, height)`). Callers ensure the image is at
/// least the window's size on each axis; a smaller axis gives start 0.
#[must_use]
pub fn norm_window(cell: [f64; 4], image: (usize, usize), window: (usize, usize)) -> Window {
    Window {
        x0: place_axis(cell[0], cell[2], window.0, image.0),
        y0: place_axis(cell[1], cell[3], window.1, image.1),
    }
}

/// One axis of [`norm_window`].
fn place_axis(lo: f64, hi: f64, window: usize, total: usize) -> usize {
    let half = (window as f64 - (hi - lo)) / 2.0;
    // `floor(..).astype(int)`; casts saturate, and every in-domain value is far inside.
    let lo_i = i128::from((lo - half).floor() as i64);
    let hi_i = i128::from((hi + half).floor() as i64);
    let win = window as i128;
    // Spec §8.3 says "floors to int"; the code floors both edges, then keeps the far
    // one and moves the near one so the size is exact. The code is followed.
    let start = lo_i + ((hi_i - lo_i) - win);
    let max_start = total as i128 - win;
    // Shift right if it starts before 0, then left if it ends past the image.
    let start = start.max(0);
    let start = if start > max_start { max_start } else { start };
    usize::try_from(start).unwrap_or(0)
}

/// `_make_overlapping_grid` then `_norm_windows` (an identity on grid cells, kept for the
/// reference's order of steps): corners row-major over (y, x).
pub(super) fn window_grid(
    size: (usize, usize),
    window: (usize, usize),
    overlap: f64,
) -> Result<Vec<Window>, FineError> {
    let xs = start_positions(size.0, window.0, overlap)?;
    let ys = start_positions(size.1, window.1, overlap)?;
    let mut cells = Vec::with_capacity(xs.len() * ys.len());
    for &y in &ys {
        for &x in &xs {
            let cell = [
                x as f64,
                y as f64,
                (x + window.0) as f64,
                (y + window.1) as f64,
            ];
            cells.push(norm_window(cell, size, window));
        }
    }
    Ok(cells)
}
