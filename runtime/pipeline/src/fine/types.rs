//! The refinement's options, its crop windows and what it returns.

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
