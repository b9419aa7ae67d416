//! What every pipeline returns: the kept queries, their matches and confidences, in the
//! user's own coordinates (pixels of the original image, or the cloud's own metric frame).

use crate::PipelineError;

/// Coordinates of one side, in that side's original units.
#[derive(Clone, Debug, PartialEq)]
pub enum Coords {
    /// `(x, y)` pixels of the original image (x = 0 the left edge, x = W the right edge).
    Pixels(Vec<[f64; 2]>),
    /// `(x, y, z)` in the cloud's own frame (de-normalised: the units of the input file).
    Points(Vec<[f64; 3]>),
}

impl Coords {
    /// Number of coordinates.
    pub fn len(&self) -> usize {
        match self {
            Self::Pixels(p) => p.len(),
            Self::Points(p) => p.len(),
        }
    }

    /// `true` when there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// 2 for pixels, 3 for points.
    pub fn dim(&self) -> usize {
        match self {
            Self::Pixels(_) => 2,
            Self::Points(_) => 3,
        }
    }

    /// `"pixels"` or `"points"`, as the outputs name the space.
    pub fn space(&self) -> &'static str {
        match self {
            Self::Pixels(_) => "pixels",
            Self::Points(_) => "points",
        }
    }

    /// Coordinate `i` as a slice of 2 or 3 values, `None` past the end.
    pub fn get(&self, i: usize) -> Option<&[f64]> {
        match self {
            Self::Pixels(p) => p.get(i).map(|c| c.as_slice()),
            Self::Points(p) => p.get(i).map(|c| c.as_slice()),
        }
    }
}

/// The kept correspondences of one run: `queries[i]` (source side) matches `matches[i]`
/// (target side) with raw confidence `confidence[i]` (the model's `info`; the official
/// examples keep ≥ 3.8), and `index[i]` is its query's position in the caller's query list.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchSet {
    /// Source-side coordinates of the kept queries.
    pub queries: Coords,
    /// Target-side coordinates of their matches.
    pub matches: Coords,
    /// Raw confidence per match.
    pub confidence: Vec<f32>,
    /// Index of each kept query in the caller's query list.
    pub index: Vec<usize>,
}

impl MatchSet {
    /// Number of matches.
    pub fn len(&self) -> usize {
        self.confidence.len()
    }

    /// `true` when nothing was kept.
    pub fn is_empty(&self) -> bool {
        self.confidence.is_empty()
    }

    /// The first NaN or infinite value, as `(column, row)` with the column `"query"`,
    /// `"match"` or `"confidence"`; `None` when every value is finite.
    pub fn first_non_finite(&self) -> Option<(&'static str, usize)> {
        let coords = |c: &Coords, name: &'static str| {
            (0..c.len())
                .find(|&i| c.get(i).is_some_and(|v| v.iter().any(|x| !x.is_finite())))
                .map(|i| (name, i))
        };
        coords(&self.queries, "query")
            .or_else(|| coords(&self.matches, "match"))
            .or_else(|| {
                self.confidence
                    .iter()
                    .position(|c| !c.is_finite())
                    .map(|i| ("confidence", i))
            })
    }

    /// `self` when every value is finite; else [`PipelineError::NonFinite`] naming `stage`
    /// and the first bad row (by its query's position in the caller's list).
    ///
    /// # Errors
    /// [`PipelineError::NonFinite`].
    pub fn checked(self, stage: &'static str) -> Result<Self, PipelineError> {
        match self.first_non_finite() {
            None => Ok(self),
            Some((what, row)) => Err(PipelineError::NonFinite {
                stage,
                what,
                index: self.index.get(row).copied().unwrap_or(row),
            }),
        }
    }

    /// Keeps the matches whose confidence is at least `min` (all when `min` is `None`).
    pub fn with_min_confidence(self, min: Option<f32>) -> Self {
        let Some(min) = min else { return self };
        let keep: Vec<bool> = self.confidence.iter().map(|&c| c >= min).collect();
        fn pick<T: Copy>(v: &[T], keep: &[bool]) -> Vec<T> {
            v.iter()
                .zip(keep)
                .filter_map(|(x, &k)| k.then_some(*x))
                .collect()
        }
        let coords = |c: &Coords| match c {
            Coords::Pixels(p) => Coords::Pixels(pick(p, &keep)),
            Coords::Points(p) => Coords::Points(pick(p, &keep)),
        };
        Self {
            queries: coords(&self.queries),
            matches: coords(&self.matches),
            confidence: pick(&self.confidence, &keep),
            index: pick(&self.index, &keep),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(matches: Vec<[f64; 3]>, confidence: Vec<f32>) -> MatchSet {
        let n = confidence.len();
        MatchSet {
            queries: Coords::Pixels(vec![[1.0, 2.0]; n]),
            matches: Coords::Points(matches),
            confidence,
            index: (10..10 + n).collect(),
        }
    }

    #[test]
    fn the_first_non_finite_value_is_named_by_column_and_query() {
        let good = set(vec![[0.0; 3], [1.0; 3]], vec![3.8, -1.0]);
        assert_eq!(good.first_non_finite(), None);
        assert!(good.clone().checked("stage").is_ok());
        let bad = set(vec![[0.0; 3], [1.0, f64::INFINITY, 0.0]], vec![3.8, -1.0]);
        assert_eq!(bad.first_non_finite(), Some(("match", 1)));
        // The error names the query by its position in the caller's list (index 11).
        assert_eq!(
            bad.checked("de-normalising").unwrap_err().to_string(),
            "de-normalising: match 11 is NaN or infinite"
        );
        let bad = set(vec![[0.0; 3]], vec![f32::NAN]);
        assert_eq!(bad.first_non_finite(), Some(("confidence", 0)));
    }
}
