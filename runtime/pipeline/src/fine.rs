//! Coarse-to-fine crop refinement (spec §8.3; official `coarse_to_fine`, its crop planner
//! `unicorrn/utils/coarse_to_fine.py` and `inference_engine.py:109-348`), independent of the
//! model: the network is a closure run once per crop pair.
//!
//! The official pipeline matches at 384×512 first (the caller does that and rounds), then
//! refines at full resolution:
//! 1. [`start_positions`]: overlapping window starts along one axis of each image.
//! 2. Each image's windows are scored with the correspondences they hold (≥ 10): the
//!    partner window is centred on the partners' mean ([`norm_window`] forces the network
//!    size and keeps it inside the image, [`quantile_linear`] gives the robust spreads the
//!    reference computes), each correspondence weighted by how central it is in both.
//! 3. [`greedy_selection`] keeps the fewest pairs covering 90 % of the weight;
//!    [`plan_crops`] runs 1–3 and returns the [`CropPair`]s in the reference's order.
//! 4. [`coarse_to_fine`] cuts the crops ([`crop`]), runs the model on the queries inside
//!    each first crop, maps the predictions back and keeps the most confident per query
//!    ([`FineMatches`]).
//!
//! Numerics follow the reference where they can change a window: NumPy's half-to-even
//! `round`, Python's float floor division, the float32 point copies and means of
//! `_score_cell`, NumPy's linear `nanquantile` and its pairwise summation in the greedy loop.
//! The one libm call, `exp`, may differ from NumPy's in the last bit.

use std::collections::HashMap;
use std::fmt;

use unicorrn_model::PlanarImage;

/// The reference's minimum number of correspondences in a window (`min_corres`).
pub const MIN_CORRESPONDENCES: usize = 10;

/// Smallest robust spread, in pixels, of a window's points (`clip(20.)` in `_score_cell`).
pub const MIN_SPREAD: f64 = 20.0;

/// Largest number of windows along one axis. The reference has no limit; this one only
/// refuses overlaps so close to 1 that the cell × point weight matrix could not be held.
pub const MAX_WINDOWS_PER_AXIS: usize = 1024;

/// Largest coordinate magnitude accepted (2²⁴): the reference scores cells on float32
/// copies of the points, which stop holding integer pixels beyond it.
pub const MAX_COORDINATE: f64 = 16_777_216.0;

/// The knobs of the official `coarse_to_fine`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FineOptions {
    /// Share of the total correspondence weight the selected crop pairs must cover
    /// (`coarse_coverage`, in `(0, 1]`).
    pub coverage: f64,
    /// Overlap of neighbouring windows (`overlap`, in `[0, 1)`).
    pub overlap: f64,
}

impl Default for FineOptions {
    /// The official defaults: coverage 0.9, overlap 0.5.
    fn default() -> Self {
        Self {
            coverage: 0.9,
            overlap: 0.5,
        }
    }
}

/// Top-left corner, in pixels of the full-resolution image, of a crop of the network size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Window {
    /// Left column.
    pub x0: usize,
    /// Top row.
    pub y0: usize,
}

/// One selected pair of crops: `img1` in the first image, `img2` in the second.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct CropPair {
    /// Crop of the first (query) image.
    pub img1: Window,
    /// Crop of the second image.
    pub img2: Window,
}

/// What the model returns for one crop pair: per query, the match normalised `(x/w, y/h)`
/// in the second crop (float32, as the network computes it) and the raw `info`.
pub type CropPrediction = (Vec<[f32; 2]>, Vec<f32>);

/// The refined matches, one per distinct query that some crop refined, sorted by query y.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FineMatches {
    /// Index in the caller's query list of the first query with this value.
    pub query_index: Vec<usize>,
    /// The query, in first-image pixels.
    pub queries: Vec<[f64; 2]>,
    /// Its refined match, in second-image pixels (not rounded, not clamped).
    pub matches: Vec<[f64; 2]>,
    /// The raw confidence (`info`) of the crop pair that won.
    pub info: Vec<f32>,
}

impl FineMatches {
    /// Number of refined matches.
    pub fn len(&self) -> usize {
        self.info.len()
    }

    /// `true` when nothing was refined.
    pub fn is_empty(&self) -> bool {
        self.info.is_empty()
    }
}

/// What the crop refinement refuses.
#[derive(Clone, Debug, PartialEq)]
pub enum FineError {
    /// The network window has a zero side.
    EmptyWindow {
        /// `(width, height)` given.
        window: (usize, usize),
    },
    /// An image is smaller than the window on some axis (the reference asserts).
    ImageSmallerThanWindow {
        /// 1 or 2.
        image: u8,
        /// The image's `(width, height)`.
        size: (usize, usize),
        /// The window's `(width, height)`.
        window: (usize, usize),
    },
    /// A single axis shorter than its window ([`start_positions`] on its own).
    AxisShorterThanWindow {
        /// Axis length.
        total: usize,
        /// Window length.
        window: usize,
    },
    /// The overlap gives a window count outside `0..=MAX_WINDOWS_PER_AXIS`.
    WindowCount {
        /// Axis length.
        total: usize,
        /// Window length.
        window: usize,
        /// The reference's count `2 + int((total − window − 1) // spacing)`.
        count: f64,
    },
    /// An option outside its range.
    InvalidOption {
        /// `"coverage"` or `"overlap"`.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The accepted range.
        expected: &'static str,
    },
    /// Queries and coarse predictions of different lengths.
    LengthMismatch {
        /// Number of queries.
        queries: usize,
        /// Number of coarse predictions.
        coarse: usize,
    },
    /// A coordinate that is not finite or beyond [`MAX_COORDINATE`].
    BadCoordinate {
        /// `"queries"` or `"coarse"`.
        what: &'static str,
        /// Its index.
        index: usize,
        /// Its value.
        value: [f64; 2],
    },
    /// An image whose data is not `3 · width · height` values.
    ImageData {
        /// 1 or 2 (0 for [`crop`] on its own).
        image: u8,
        /// `3 · width · height` (`None` when that overflows).
        expected: Option<usize>,
        /// Values given.
        actual: usize,
    },
    /// A crop that does not lie inside its image.
    CropOutside {
        /// Its corner.
        at: Window,
        /// The window's `(width, height)`.
        window: (usize, usize),
        /// The image's `(width, height)`.
        size: (usize, usize),
    },
    /// A weight matrix whose length is not a multiple of its row length.
    WeightShape {
        /// Values given.
        len: usize,
        /// Row length (points).
        points: usize,
    },
    /// No window of either image holds enough correspondences, so no crop pair exists
    /// (the reference fails here too, on `max()` of an empty list).
    NoCropPair {
        /// Number of queries given.
        queries: usize,
    },
    /// The model returned a different number of predictions than queries.
    PredictionCount {
        /// Crop pair (selection order).
        pair: usize,
        /// Queries sent.
        queries: usize,
        /// Coordinates returned.
        corr: usize,
        /// Confidences returned.
        info: usize,
    },
}

impl fmt::Display for FineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::EmptyWindow { window } => {
                write!(f, "crop window {}×{} has a zero side", window.0, window.1)
            }
            Self::ImageSmallerThanWindow {
                image,
                size,
                window,
            } => write!(
                f,
                "image {image} is {}×{}, smaller than the {}×{} crop window",
                size.0, size.1, window.0, window.1
            ),
            Self::AxisShorterThanWindow { total, window } => {
                write!(
                    f,
                    "axis of {total} pixels is shorter than its window of {window}"
                )
            }
            Self::WindowCount {
                total,
                window,
                count,
            } => write!(
                f,
                "{count} windows of {window} along {total} pixels (need 0..={MAX_WINDOWS_PER_AXIS}): lower the overlap"
            ),
            Self::InvalidOption {
                name,
                value,
                expected,
            } => write!(f, "{name} = {value}, expected {expected}"),
            Self::LengthMismatch { queries, coarse } => {
                write!(f, "{queries} queries but {coarse} coarse predictions")
            }
            Self::BadCoordinate { what, index, value } => write!(
                f,
                "{what}[{index}] = ({}, {}) is not finite or beyond ±{MAX_COORDINATE}",
                value[0], value[1]
            ),
            Self::ImageData {
                image,
                expected: Some(e),
                actual,
            } => write!(
                f,
                "image {image}: {actual} values where 3·width·height = {e}"
            ),
            Self::ImageData { image, actual, .. } => {
                write!(
                    f,
                    "image {image}: 3·width·height overflows ({actual} values)"
                )
            }
            Self::CropOutside { at, window, size } => write!(
                f,
                "crop {}×{} at ({}, {}) leaves the {}×{} image",
                window.0, window.1, at.x0, at.y0, size.0, size.1
            ),
            Self::WeightShape { len, points } => write!(
                f,
                "weight matrix of {len} values is not rows of {points} points"
            ),
            Self::NoCropPair { queries } => write!(
                f,
                "no crop pair: no window of either image holds {MIN_CORRESPONDENCES} of the {queries} correspondences"
            ),
            Self::PredictionCount {
                pair,
                queries,
                corr,
                info,
            } => write!(
                f,
                "crop pair {pair}: the model returned {corr} matches and {info} confidences for {queries} queries"
            ),
        }
    }
}

impl std::error::Error for FineError {}

/// [`coarse_to_fine`]'s error: the refinement's own, or the model's for one crop pair.
#[derive(Clone, Debug, PartialEq)]
pub enum CoarseToFineError<E> {
    /// The refinement refused its inputs.
    Fine(FineError),
    /// The model failed on crop pair `pair` (selection order).
    Model {
        /// Crop pair index.
        pair: usize,
        /// The model's error.
        error: E,
    },
}

impl<E> From<FineError> for CoarseToFineError<E> {
    fn from(e: FineError) -> Self {
        Self::Fine(e)
    }
}

impl<E: fmt::Display> fmt::Display for CoarseToFineError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Fine(e) => e.fmt(f),
            Self::Model { pair, error } => write!(f, "crop pair {pair}: {error}"),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> std::error::Error for CoarseToFineError<E> {}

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

/// NumPy's default (`"linear"`) quantile of `values` at `q ∈ [0, 1]` as `np.nanquantile`
/// computes it on float32 samples: virtual index `(n − 1)·q`, the difference of the two
/// neighbours in float32, the interpolation in float64 (from the upper neighbour when the
/// fraction is ≥ 0.5). `None` for no values. NaNs are skipped, as `nanquantile` does.
#[must_use]
pub fn quantile_linear(values: &[f32], q: f64) -> Option<f64> {
    let mut sorted: Vec<f32> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    sorted.sort_by(f32::total_cmp);
    quantile_sorted(&sorted, q)
}

/// [`quantile_linear`] on non-NaN values already sorted ascending.
fn quantile_sorted(sorted: &[f32], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    let virtual_index = last as f64 * q;
    if virtual_index.is_nan() || virtual_index >= last as f64 {
        return sorted.get(last).map(|&v| f64::from(v));
    }
    if virtual_index < 0.0 {
        return sorted.first().map(|&v| f64::from(v));
    }
    let below = virtual_index.floor();
    // In range: 0 ≤ below < last.
    let i = below as usize;
    let (a, b) = (sorted[i], sorted[i + 1]);
    let gamma = virtual_index - below;
    let diff = f64::from(b - a);
    Some(if gamma >= 0.5 {
        f64::from(b) - diff * (1.0 - gamma)
    } else {
        f64::from(a) + diff * gamma
    })
}

/// The reference's greedy cover (`greedy_selection`) of a `rows × points` weight matrix
/// (row-major): until the selection holds `coverage · Σ_p max_r w[r, p]`, take the row with
/// the largest sum (first on ties), **append it, then stop if its sum is 0**, else add it
/// to the selection and subtract it from every row, clipping at 0. Sums are NumPy's
/// pairwise sums, so ties and the stopping test fall as in the reference. Rows may repeat
/// only through that final zero-sum append.
///
/// Terminates: after the first step every weight is ≥ 0 and the chosen row becomes zero,
/// so within `rows + 1` steps a zero-sum row is chosen (a NaN stops it sooner).
///
/// # Errors
/// [`FineError::InvalidOption`] for a coverage outside `(0, 1]`,
/// [`FineError::WeightShape`] when `weights.len()` is not a multiple of `points`.
pub fn greedy_selection(
    weights: &[f64],
    points: usize,
    coverage: f64,
) -> Result<Vec<usize>, FineError> {
    check_coverage(coverage)?;
    if points == 0 {
        // Zero columns: the total is 0 and the loop never starts.
        return Ok(Vec::new());
    }
    if !weights.len().is_multiple_of(points) {
        return Err(FineError::WeightShape {
            len: weights.len(),
            points,
        });
    }
    if weights.is_empty() {
        return Ok(Vec::new());
    }
    let mut w = weights.to_vec();
    let target = coverage * pairwise_sum(&column_max(&w, points));
    // Row sums are cached and a row is re-summed only when the subtraction changed it;
    // once all weights are ≥ 0, only the chosen row's non-zero columns change anything.
    let mut sums: Vec<f64> = w.chunks_exact(points).map(pairwise_sum).collect();
    let mut covered = vec![0.0f64; points];
    let mut order = Vec::new();
    while pairwise_sum(&covered) < target {
        let best = argmax(&sums);
        order.push(best);
        if sums[best] == 0.0 {
            break;
        }
        // The first step also clips negative inputs, so it visits every column.
        let first = order.len() == 1;
        let chosen: Vec<(usize, f64)> = w[best * points..(best + 1) * points]
            .iter()
            .copied()
            .enumerate()
            .filter(|&(_, v)| first || v != 0.0)
            .collect();
        for &(p, v) in &chosen {
            covered[p] += v;
        }
        for (row, sum) in w.chunks_exact_mut(points).zip(sums.iter_mut()) {
            let mut changed = false;
            for &(p, v) in &chosen {
                let x = clip_at_zero(row[p] - v);
                // Bit comparison, so a NaN that stays NaN is not a change.
                changed |= x.to_bits() != row[p].to_bits();
                row[p] = x;
            }
            if changed {
                *sum = pairwise_sum(row);
            }
        }
    }
    Ok(order)
}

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
/// (see [`start_positions`], [`greedy_selection`]).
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

/// Cuts the `window` (`(width, height)`) at `at` out of a normalised full-resolution image,
/// all three planes, without resizing (the reference crops the normalised tensor).
///
/// # Errors
/// [`FineError::ImageData`] (with image 0) for a malformed image, [`FineError::EmptyWindow`],
/// [`FineError::CropOutside`].
pub fn crop(
    image: &PlanarImage,
    at: Window,
    window: (usize, usize),
) -> Result<PlanarImage, FineError> {
    check_image(0, image)?;
    if window.0 == 0 || window.1 == 0 {
        return Err(FineError::EmptyWindow { window });
    }
    let outside = || FineError::CropOutside {
        at,
        window,
        size: (image.width, image.height),
    };
    let x1 = at.x0.checked_add(window.0).ok_or_else(outside)?;
    let y1 = at.y0.checked_add(window.1).ok_or_else(outside)?;
    if x1 > image.width || y1 > image.height {
        return Err(outside());
    }
    let plane = image.width * image.height;
    let mut data = Vec::with_capacity(3 * window.0 * window.1);
    for c in 0..3 {
        for y in at.y0..y1 {
            let row = c * plane + y * image.width;
            data.extend_from_slice(&image.data[row + at.x0..row + x1]);
        }
    }
    Ok(PlanarImage {
        width: window.0,
        height: window.1,
        data,
    })
}

/// §8.3 step 5 end to end: [`plan_crops`], then per crop pair the queries inside the first
/// crop (`x0 ≤ x < x0 + w`, `y0 ≤ y < y0 + h`) in crop pixels go to `model` with both crops;
/// its normalised predictions `(x/w, y/h)` in the second crop come back as
/// `f32(x·w) + x0₂` (float32 like the reference's arrays). Rows whose restored query
/// equals an input query are kept; a query refined by several pairs keeps the highest
/// `info` (strict `>`, the first pair wins ties); the result is sorted by query y.
///
/// `img1`, `img2` are the ImageNet-normalised full-resolution images; `queries` and
/// `coarse` as for [`plan_crops`] (the caller rounds `coarse`). The reference batches 32
/// crop pairs and zero-pads their query lists; queries are independent in the decoder, so
/// one call per pair is the same, and a pair with no query inside its first crop is
/// skipped (the reference runs it on padding only, whose rows restore to the crop corner —
/// an input query only if it was inside the crop). Ties in y keep the pairs' order, where
/// NumPy's unstable `argsort` leaves it unspecified.
///
/// # Errors
/// [`CoarseToFineError::Fine`] for what [`plan_crops`] refuses, malformed images
/// ([`FineError::ImageData`]), [`FineError::NoCropPair`] when no pair exists,
/// [`FineError::PredictionCount`]; [`CoarseToFineError::Model`] for a failed model call.
pub fn coarse_to_fine<E, F>(
    img1: &PlanarImage,
    img2: &PlanarImage,
    queries: &[[f64; 2]],
    coarse: &[[f64; 2]],
    window: (usize, usize),
    options: &FineOptions,
    mut model: F,
) -> Result<FineMatches, CoarseToFineError<E>>
where
    F: FnMut(&PlanarImage, &PlanarImage, &[[f64; 2]]) -> Result<CropPrediction, E>,
{
    check_image(1, img1)?;
    check_image(2, img2)?;
    let pairs = plan_crops(
        queries,
        coarse,
        (img1.width, img1.height),
        (img2.width, img2.height),
        window,
        options,
    )?;
    if pairs.is_empty() {
        return Err(FineError::NoCropPair {
            queries: queries.len(),
        }
        .into());
    }

    // First input index of every distinct query value (the reference compares values).
    let mut known: HashMap<[u64; 2], usize> = HashMap::with_capacity(queries.len());
    for (i, q) in queries.iter().enumerate() {
        known.entry(key(*q)).or_insert(i);
    }
    // Kept rows in first-seen order, and where each query value sits among them.
    let mut kept: Vec<(usize, [f64; 2], [f64; 2], f32)> = Vec::new();
    let mut slot: HashMap<[u64; 2], usize> = HashMap::new();

    let (w, h) = window;
    for (p, pair) in pairs.iter().enumerate() {
        let (o1, o2) = (pair.img1, pair.img2);
        let (x0, y0) = (o1.x0 as f64, o1.y0 as f64);
        let (x1, y1) = ((o1.x0 + w) as f64, (o1.y0 + h) as f64);
        let local: Vec<[f64; 2]> = queries
            .iter()
            .filter(|q| x0 <= q[0] && q[0] < x1 && y0 <= q[1] && q[1] < y1)
            .map(|q| [q[0] - x0, q[1] - y0])
            .collect();
        if local.is_empty() {
            continue;
        }
        let c1 = crop(img1, o1, window)?;
        let c2 = crop(img2, o2, window)?;
        let (corr, info) =
            model(&c1, &c2, &local).map_err(|error| CoarseToFineError::Model { pair: p, error })?;
        if corr.len() != local.len() || info.len() != local.len() {
            return Err(FineError::PredictionCount {
                pair: p,
                queries: local.len(),
                corr: corr.len(),
                info: info.len(),
            }
            .into());
        }
        for ((q, c), &conf) in local.iter().zip(&corr).zip(&info) {
            // Back to full-image pixels as the reference adds the corner back.
            let query = [q[0] + x0, q[1] + y0];
            let k = key(query);
            let Some(&index) = known.get(&k) else {
                continue;
            };
            let matched = [
                f64::from(c[0] * w as f32) + o2.x0 as f64,
                f64::from(c[1] * h as f32) + o2.y0 as f64,
            ];
            match slot.get(&k) {
                None => {
                    slot.insert(k, kept.len());
                    kept.push((index, query, matched, conf));
                }
                Some(&s) => {
                    if conf > kept[s].3 {
                        kept[s] = (index, query, matched, conf);
                    }
                }
            }
        }
    }

    kept.sort_by(|a, b| a.1[1].total_cmp(&b.1[1]));
    let mut out = FineMatches::default();
    for (index, query, matched, conf) in kept {
        out.query_index.push(index);
        out.queries.push(query);
        out.matches.push(matched);
        out.info.push(conf);
    }
    Ok(out)
}

/// A window that scored: its own corner, its partner's, and a weight per correspondence.
struct ScoredCell {
    own: Window,
    partner: Window,
    weights: Vec<f64>,
}

/// `_make_overlapping_grid` then `_norm_windows` (an identity on grid cells, kept for the
/// reference's order of steps): corners row-major over (y, x).
fn window_grid(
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

/// `_score_cell`: for each window of one image holding ≥ 10 of the `own` points, the
/// partner window (network size, in the partner image of `partner_size`) centred on the
/// float32 mean of their partners, and the weights `exp(−2|Δown|²)·exp(−2|Δpartner|²)`
/// of the points inside the own window (0 elsewhere), `Δ` in window units.
fn score_cells(
    cells: &[Window],
    own: &[[f64; 2]],
    partner: &[[f64; 2]],
    partner_size: (usize, usize),
    window: (usize, usize),
) -> Vec<ScoredCell> {
    let (w, h) = (window.0 as f64, window.1 as f64);
    let mut scored = Vec::new();
    for &cell in cells {
        let (l, t) = (cell.x0 as f64, cell.y0 as f64);
        let (r, b) = ((cell.x0 + window.0) as f64, (cell.y0 + window.1) as f64);
        let inside: Vec<usize> = (0..own.len())
            .filter(|&i| {
                let [x, y] = own[i];
                l <= x && x < r && t <= y && y < b
            })
            .collect();
        if inside.len() < MIN_CORRESPONDENCES {
            continue;
        }
        let own32 = as_f32(own, &inside);
        let partner32 = as_f32(partner, &inside);
        // `np.nanmean` in float32: a float32 running sum, divided in float64, stored in float32.
        let count = inside.len() as f64;
        let centre = [0, 1].map(|a| {
            let sum = partner32.iter().fold(0.0f32, |s, p| s + p[a]);
            f64::from((f64::from(sum) / count) as f32)
        });
        let spread_own = robust_spread(&own32);
        let spread_partner = robust_spread(&partner32);
        // Partner cell size `cell_size · spread₂ / spread₁`; with the size forced only its
        // rounding reaches the window, through `norm_window`'s arithmetic.
        let size = [
            (w * spread_partner[0]) / spread_own[0],
            (h * spread_partner[1]) / spread_own[1],
        ];
        let partner_cell = [
            centre[0] - size[0] / 2.0,
            centre[1] - size[1] / 2.0,
            centre[0] + size[0] / 2.0,
            centre[1] + size[1] / 2.0,
        ];
        let partner_window = norm_window(partner_cell, partner_size, window);
        let mut weights = vec![0.0f64; own.len()];
        for &i in &inside {
            weights[i] =
                centrality(cell, window, own[i]) * centrality(partner_window, window, partner[i]);
        }
        scored.push(ScoredCell {
            own: cell,
            partner: partner_window,
            weights,
        });
    }
    scored
}

/// `_weight_pixels` for one point: `exp(−2·|(centre − p)/(w, h)|²)`.
fn centrality(cell: Window, window: (usize, usize), p: [f64; 2]) -> f64 {
    let cx = (cell.x0 as f64 + (cell.x0 + window.0) as f64) / 2.0;
    let cy = (cell.y0 as f64 + (cell.y0 + window.1) as f64) / 2.0;
    let dx = (cx - p[0]) / window.0 as f64;
    let dy = (cy - p[1]) / window.1 as f64;
    (-2.0 * (dx * dx + dy * dy)).exp()
}

/// `clip(q90 − q10, 20)` per axis, on float32 samples.
fn robust_spread(points: &[[f32; 2]]) -> [f64; 2] {
    [0, 1].map(|a| {
        let mut v: Vec<f32> = points.iter().map(|p| p[a]).collect();
        v.sort_by(f32::total_cmp);
        let lo = quantile_sorted(&v, 0.1).unwrap_or(0.0);
        let hi = quantile_sorted(&v, 0.9).unwrap_or(0.0);
        (hi - lo).max(MIN_SPREAD)
    })
}

/// The float32 copies `_score_cell` makes of the selected points.
fn as_f32(points: &[[f64; 2]], selected: &[usize]) -> Vec<[f32; 2]> {
    selected
        .iter()
        .map(|&i| points[i].map(|v| v as f32))
        .collect()
}

/// NumPy's `linspace(0, stop, n)`: `i · (stop / (n − 1))`, the last value exactly `stop`.
fn linspace(stop: f64, n: usize) -> Vec<f64> {
    if n <= 1 {
        return vec![0.0; n];
    }
    let step = stop / (n - 1) as f64;
    let mut v: Vec<f64> = (0..n).map(|i| i as f64 * step).collect();
    v[n - 1] = stop;
    v
}

/// CPython's float `//`: from `fmod`, with its sign fix and snap to the nearest integer.
fn python_floor_div(a: f64, b: f64) -> f64 {
    let m = a % b;
    let mut div = (a - m) / b;
    // Python's remainder takes the divisor's sign; fmod's takes the dividend's.
    if m != 0.0 && ((b < 0.0) != (m < 0.0)) {
        div -= 1.0;
    }
    if div != 0.0 {
        let mut floor = div.floor();
        if div - floor > 0.5 {
            floor += 1.0;
        }
        floor
    } else {
        0.0f64.copysign(a / b)
    }
}

/// NumPy's pairwise summation of a contiguous float64 run (`DOUBLE_pairwise_sum`): plain
/// below 8 values, eight interleaved accumulators up to 128, halves (multiple of 8) above.
fn pairwise_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut s = 0.0;
        for &v in a {
            s += v;
        }
        s
    } else if n <= 128 {
        let mut r = [0.0f64; 8];
        r.copy_from_slice(&a[..8]);
        let full = n - n % 8;
        let mut i = 8;
        while i < full {
            for (j, acc) in r.iter_mut().enumerate() {
                *acc += a[i + j];
            }
            i += 8;
        }
        let mut s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &v in &a[full..] {
            s += v;
        }
        s
    } else {
        let mut half = n / 2;
        half -= half % 8;
        pairwise_sum(&a[..half]) + pairwise_sum(&a[half..])
    }
}

/// `max(axis=0)` of a row-major matrix, NaN-propagating like `np.max`.
fn column_max(w: &[f64], points: usize) -> Vec<f64> {
    let mut m = w[..points].to_vec();
    for row in w.chunks_exact(points).skip(1) {
        for (acc, &v) in m.iter_mut().zip(row) {
            if !acc.is_nan() && (v.is_nan() || v > *acc) {
                *acc = v;
            }
        }
    }
    m
}

/// `np.argmax`: the first maximum, or the first NaN.
fn argmax(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x.is_nan() {
            return i;
        }
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// `clip(min=0)`, which keeps NaN.
fn clip_at_zero(x: f64) -> f64 {
    if x < 0.0 { 0.0 } else { x }
}

/// Hash key of a query value; `+ 0.0` folds −0 into 0 as value equality does.
fn key(q: [f64; 2]) -> [u64; 2] {
    q.map(|v| (v + 0.0).to_bits())
}

fn check_coverage(coverage: f64) -> Result<(), FineError> {
    if coverage > 0.0 && coverage <= 1.0 {
        Ok(())
    } else {
        Err(FineError::InvalidOption {
            name: "coverage",
            value: coverage,
            expected: "0 < coverage ≤ 1",
        })
    }
}

fn check_overlap(overlap: f64) -> Result<(), FineError> {
    if (0.0..1.0).contains(&overlap) {
        Ok(())
    } else {
        Err(FineError::InvalidOption {
            name: "overlap",
            value: overlap,
            expected: "0 ≤ overlap < 1",
        })
    }
}

fn check_coordinates(what: &'static str, points: &[[f64; 2]]) -> Result<(), FineError> {
    match points
        .iter()
        .position(|p| p.iter().any(|v| !v.is_finite() || v.abs() > MAX_COORDINATE))
    {
        Some(index) => Err(FineError::BadCoordinate {
            what,
            index,
            value: points[index],
        }),
        None => Ok(()),
    }
}

fn check_image(image: u8, img: &PlanarImage) -> Result<(), FineError> {
    let expected = img
        .width
        .checked_mul(img.height)
        .and_then(|n| n.checked_mul(3));
    if expected == Some(img.data.len()) {
        Ok(())
    } else {
        Err(FineError::ImageData {
            image,
            expected,
            actual: img.data.len(),
        })
    }
}
