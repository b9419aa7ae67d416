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

// The files, in the order of the steps above. Everything public is re-exported below, so
// every public path is `unicorrn_pipeline::fine::…`.

// `FineOptions`, `Window`, `CropPair`, `CropPrediction`, `FineMatches`.
mod types;
// `FineError`, `CoarseToFineError`, and the input checks that raise them.
mod check;
mod error;
// Step 1: `start_positions`, `norm_window`, the window grid of an image.
mod windows;
// Step 2: scoring a window against its partner image.
mod score;
// Step 3: `greedy_selection`.
mod greedy;
// Steps 1–3 together: `plan_crops`.
mod plan;
// Step 4: the driver `coarse_to_fine`, and `crop`, which cuts one crop out of an image.
mod coarse_to_fine;
mod crop;
// NumPy's and CPython's arithmetic: quantiles, `linspace`, floor division, pairwise sums.
mod numeric;

pub use coarse_to_fine::coarse_to_fine;
pub use crop::crop;
pub use error::{CoarseToFineError, FineError};
pub use greedy::greedy_selection;
pub use numeric::quantile_linear;
pub use plan::plan_crops;
pub use types::{CropPair, CropPrediction, FineMatches, FineOptions, Window};
pub use windows::{norm_window, start_positions};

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
