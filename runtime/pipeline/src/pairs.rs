//! Many image pairs over one set of images, each image encoded once: which pairs
//! ([`PairPlan`], as structure-from-motion tools pick them), and an iterator of their
//! matches ([`match_pairs`]) that keeps the prepared images and their encodings within a
//! byte budget, the least recently used dropped first.

use std::collections::HashMap;
use std::sync::Arc;

use unicorrn_model::{RgbImage, UniCorrn};

use crate::request::match_images;
use crate::{
    InputName, MatchSet, Mode, PipelineError, PreparedImage, Queries, Settings, prepare_image,
};

/// Which pairs of `n` images to match, each pair `(i, j)` with `i < j` unless listed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PairPlan {
    /// Every image with every later one: `n (n − 1) / 2` pairs.
    Exhaustive,
    /// Each image with the next `k` (a video or a capture sequence).
    Sequential(usize),
    /// Exactly these pairs, in this order (hloc's `pairs.txt`, by index).
    Listed(Vec<(usize, usize)>),
}

impl PairPlan {
    /// The pairs of `n` images, in matching order (row by row: `(0, 1), (0, 2), …`).
    ///
    /// # Errors
    /// [`PipelineError::Input`] for a listed pair that names an image past `n` or pairs an
    /// image with itself.
    pub fn pairs(&self, n: usize) -> Result<Vec<(usize, usize)>, PipelineError> {
        match self {
            Self::Exhaustive => Ok((0..n)
                .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
                .collect()),
            Self::Sequential(k) => Ok((0..n)
                .flat_map(|i| (i + 1..n.min(i.saturating_add(k + 1))).map(move |j| (i, j)))
                .collect()),
            Self::Listed(pairs) => {
                for (p, &(i, j)) in pairs.iter().enumerate() {
                    if i >= n || j >= n {
                        return Err(PipelineError::input(
                            InputName::Queries,
                            format!("pair {p} names image {} of {n}", i.max(j)),
                        ));
                    }
                    if i == j {
                        return Err(PipelineError::input(
                            InputName::Queries,
                            format!("pair {p} matches image {i} with itself"),
                        ));
                    }
                }
                Ok(pairs.clone())
            }
        }
    }
}

/// How every pair is matched.
#[derive(Clone, Debug, PartialEq)]
pub struct PairOptions {
    /// Where the queries are on each pair's first image (pixels, a pixel grid, or the
    /// network grid of cycle mode).
    pub queries: Queries,
    /// Coarse, coarse-to-fine or cycle.
    pub mode: Mode,
    /// Seed, threads, query chunk.
    pub settings: Settings,
    /// Bytes of prepared images and their encodings kept for later pairs.
    pub budget_bytes: usize,
}

/// Why one pair was not matched.
#[derive(Clone, Debug, PartialEq)]
pub enum PairError {
    /// An image could not be loaded (the loader's reason).
    Load {
        /// The image's index.
        image: usize,
        /// The loader's words.
        reason: String,
    },
    /// The pipeline refused the pair.
    Pipeline {
        /// The pair.
        pair: (usize, usize),
        /// Why.
        error: PipelineError,
    },
}

impl std::fmt::Display for PairError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Load { image, reason } => write!(f, "image {image}: {reason}"),
            Self::Pipeline { pair, error } => write!(f, "pair ({}, {}): {error}", pair.0, pair.1),
        }
    }
}

impl std::error::Error for PairError {}

/// One matched pair.
#[derive(Clone, Debug)]
pub struct PairMatches {
    /// The images' indices: queries on the first, matches on the second.
    pub pair: (usize, usize),
    /// The matches, in each image's own pixels.
    pub matches: MatchSet,
    /// Whether each image's encoder ran for this pair (`false`: kept from an earlier pair).
    pub encoded: [bool; 2],
}

/// Counts of a run, for reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PairStats {
    /// Pairs matched so far.
    pub pairs: usize,
    /// Image encodings made (each image once, unless the budget dropped it).
    pub encodings: usize,
    /// Image encodings reused from an earlier pair.
    pub reused: usize,
}

/// The iterator of [`match_pairs`].
pub struct PairMatcher<'m, L> {
    model: &'m UniCorrn,
    load: L,
    pairs: std::vec::IntoIter<(usize, usize)>,
    options: PairOptions,
    kept: HashMap<usize, Kept>,
    clock: u64,
    stats: PairStats,
}

struct Kept {
    image: Arc<PreparedImage>,
    used_at: u64,
}

/// What keeping a prepared image costs: its pixels, its network image and its encoding.
fn kept_bytes(image: &PreparedImage) -> usize {
    let network = image.network_size();
    image.full.data.len()
        + network.0 * network.1 * 3 * size_of::<f32>()
        + image.encoding().map_or(0, |e| e.bytes())
}

/// Matches `pairs` of images `0..`, loading image `i` with `load(i)` (RGB8, or the reason it
/// cannot be read) when a pair needs it and it is not kept. Yields one result per pair, in
/// order; an image that cannot be loaded or a pair the pipeline refuses is that pair's
/// [`PairError`], and the next pair goes on.
///
/// Each image is prepared and encoded once and kept, with its encoding, while the kept
/// images fit `options.budget_bytes` (the least recently used dropped first): with
/// [`PairPlan::Sequential`] a budget of `k + 1` images encodes each image once. The matches
/// are those of [`run`](crate::run) on each pair, bit for bit.
pub fn match_pairs<L>(
    model: &UniCorrn,
    load: L,
    pairs: Vec<(usize, usize)>,
    options: PairOptions,
) -> PairMatcher<'_, L>
where
    L: FnMut(usize) -> Result<RgbImage, String>,
{
    PairMatcher {
        model,
        load,
        pairs: pairs.into_iter(),
        options,
        kept: HashMap::new(),
        clock: 0,
        stats: PairStats::default(),
    }
}

impl<L> PairMatcher<'_, L>
where
    L: FnMut(usize) -> Result<RgbImage, String>,
{
    /// What the run did so far.
    pub fn stats(&self) -> PairStats {
        self.stats
    }

    /// Image `i`, prepared (and encoded if it was kept with its encoding); whether it had
    /// to be prepared now.
    fn image(&mut self, i: usize) -> Result<(Arc<PreparedImage>, bool), PairError> {
        self.clock += 1;
        if let Some(kept) = self.kept.get_mut(&i) {
            kept.used_at = self.clock;
            return Ok((Arc::clone(&kept.image), false));
        }
        let rgb = (self.load)(i).map_err(|reason| PairError::Load { image: i, reason })?;
        let network = self.model.network_size();
        let image = prepare_image(rgb.width, rgb.height, &rgb.data, network).map_err(|e| {
            PairError::Load {
                image: i,
                reason: e.to_string(),
            }
        })?;
        Ok((Arc::new(image), true))
    }

    /// Keeps `image` for later pairs, dropping the least recently used until it fits.
    fn keep(&mut self, i: usize, image: Arc<PreparedImage>) {
        let bytes = kept_bytes(&image);
        let budget = self.options.budget_bytes;
        if bytes > budget {
            return;
        }
        let mut used: usize = self.kept.values().map(|k| kept_bytes(&k.image)).sum();
        while used + bytes > budget {
            let Some(oldest) = self
                .kept
                .iter()
                .min_by_key(|(_, k)| k.used_at)
                .map(|(index, _)| *index)
            else {
                break;
            };
            if let Some(dropped) = self.kept.remove(&oldest) {
                used -= kept_bytes(&dropped.image);
            }
        }
        self.kept.insert(
            i,
            Kept {
                image,
                used_at: self.clock,
            },
        );
    }

    fn match_pair(&mut self, (i, j): (usize, usize)) -> Result<PairMatches, PairError> {
        let (a, fresh_a) = self.image(i)?;
        let (b, fresh_b) = self.image(j)?;
        let had = [a.encoding().is_some(), b.encoding().is_some()];
        let forward = self.options.settings.forward_options();
        let matches = match_images(
            self.model,
            &a,
            &b,
            &self.options.queries,
            self.options.mode,
            &forward,
        )
        .map_err(|error| PairError::Pipeline {
            pair: (i, j),
            error,
        })?;
        let encoded = [!had[0], !had[1]];
        self.stats.pairs += 1;
        let made = encoded.iter().filter(|&&e| e).count();
        self.stats.encodings += made;
        self.stats.reused += 2 - made;
        if fresh_a {
            self.keep(i, a);
        }
        if fresh_b {
            self.keep(j, b);
        }
        Ok(PairMatches {
            pair: (i, j),
            matches,
            encoded,
        })
    }
}

impl<L> Iterator for PairMatcher<'_, L>
where
    L: FnMut(usize) -> Result<RgbImage, String>,
{
    type Item = Result<PairMatches, PairError>;

    fn next(&mut self) -> Option<Self::Item> {
        let pair = self.pairs.next()?;
        Some(self.match_pair(pair))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        self.pairs.size_hint()
    }
}
