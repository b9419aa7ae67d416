//! What the crop refinement refuses ([`FineError`]) and what [`coarse_to_fine`] returns when
//! the refinement or the model fails ([`CoarseToFineError`]).
//!
//! [`coarse_to_fine`]: super::coarse_to_fine

use std::fmt;

use super::{MAX_COORDINATE, MAX_WINDOWS_PER_AXIS, MIN_CORRESPONDENCES, Window};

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
    /// A single axis shorter than its window ([`start_positions`](super::start_positions) on
    /// its own).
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
        /// 1 or 2 (0 for [`crop`](super::crop) on its own).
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

/// [`coarse_to_fine`](super::coarse_to_fine)'s error: the refinement's own, or the model's
/// for one crop pair.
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
