//! One keypoint set per image out of the per-pair positions of a detector-free matcher.

use std::collections::HashMap;

use crate::SfmError;

/// The default merge radius, in pixels: positions of one image closer than this to a
/// keypoint are that keypoint.
///
/// hloc's dense-matching configuration for LoFTR (`hloc/match_dense.py`, `confs["loftr"]`)
/// assigns a matched position to a keypoint within `max_error = 1` pixel and quantises on
/// `cell_size = 1` pixel cells; one pixel is also the precision a coarse-to-fine match
/// claims. A larger radius merges more tracks (fewer, longer tracks, coarser positions).
pub const DEFAULT_MERGE_RADIUS_PX: f64 = 1.0;

/// The keypoints of one image, grown one matched position at a time.
///
/// [`KeypointSet::insert`] returns the index of the nearest keypoint at most `radius`
/// pixels away (Euclidean), or appends the position as a new keypoint. Keypoints never
/// move, so every keypoint is the first position that was inserted for it, and a keypoint
/// is only created more than `radius` away from every keypoint before it: any two
/// keypoints of a set are more than `radius` apart. Indices are stable (only appended), so
/// matches written for an earlier pair stay valid as the set grows.
///
/// The neighbour search is a uniform hash grid of `radius`-sized cells: a keypoint within
/// `radius` of a position lies in the position's cell or one of its eight neighbours, and a
/// cell holds at most four keypoints (they are more than a cell side apart), so an insert is
/// O(1) amortised.
///
/// Positions are in whatever pixel frame the caller uses for the image; the writers
/// ([`crate::ColmapDatabase`], `HlocFeatures`) say which frame they expect.
#[derive(Clone, Debug)]
pub struct KeypointSet {
    radius: f64,
    points: Vec<[f64; 2]>,
    grid: HashMap<(i64, i64), Vec<u32>>,
}

impl KeypointSet {
    /// An empty set that merges positions at most `radius` pixels apart.
    ///
    /// # Errors
    /// [`SfmError::InvalidRadius`] unless `radius` is finite and positive.
    pub fn new(radius: f64) -> Result<Self, SfmError> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(SfmError::InvalidRadius { radius });
        }
        Ok(Self {
            radius,
            points: Vec::new(),
            grid: HashMap::new(),
        })
    }

    /// An empty set with [`DEFAULT_MERGE_RADIUS_PX`].
    pub fn with_default_radius() -> Self {
        Self {
            radius: DEFAULT_MERGE_RADIUS_PX,
            points: Vec::new(),
            grid: HashMap::new(),
        }
    }

    /// A set holding `points` as they are, in order (keypoints read back from an earlier
    /// run to resume it). They are not merged: the set's invariant is the one the file's
    /// writer kept (up to the f32 rounding of the file).
    ///
    /// # Errors
    /// [`SfmError::InvalidRadius`]; [`SfmError::NonFinitePosition`] for a NaN or infinite
    /// point; [`SfmError::TooManyKeypoints`] past `u32::MAX` points.
    pub fn from_points(radius: f64, points: &[[f64; 2]]) -> Result<Self, SfmError> {
        let mut set = Self::new(radius)?;
        for &xy in points {
            let cell = set.cell_of(xy)?;
            set.push(xy, cell)?;
        }
        Ok(set)
    }

    /// The merge radius in pixels.
    pub fn radius(&self) -> f64 {
        self.radius
    }

    /// The number of keypoints.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// `true` when the set has no keypoint.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The keypoints, by index.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// The index of the keypoint for the position `xy`: the nearest keypoint at most
    /// [`KeypointSet::radius`] away (the lowest index among equally near ones), else a new
    /// keypoint at `xy`.
    ///
    /// # Errors
    /// [`SfmError::NonFinitePosition`] for a NaN or infinite coordinate (or one so large
    /// that its grid cell overflows); [`SfmError::TooManyKeypoints`] when a new keypoint
    /// would need an index past `u32::MAX`.
    pub fn insert(&mut self, xy: [f64; 2]) -> Result<u32, SfmError> {
        let cell = self.cell_of(xy)?;
        match self.nearest_in(xy, cell) {
            Some(index) => Ok(index),
            None => self.push(xy, cell),
        }
    }

    /// The nearest keypoint at most [`KeypointSet::radius`] from `xy`, if any (the lowest
    /// index among equally near ones); `None` for a non-finite `xy`.
    pub fn nearest(&self, xy: [f64; 2]) -> Option<u32> {
        let cell = self.cell_of(xy).ok()?;
        self.nearest_in(xy, cell)
    }

    fn cell_of(&self, [x, y]: [f64; 2]) -> Result<(i64, i64), SfmError> {
        let (cx, cy) = ((x / self.radius).floor(), (y / self.radius).floor());
        // Keep one cell of headroom on both sides for the neighbour loop; the range check
        // also refuses NaN and the infinities.
        const LIMIT: f64 = 4.0e18;
        if !(cx.abs() < LIMIT && cy.abs() < LIMIT) {
            return Err(SfmError::NonFinitePosition { xy: [x, y] });
        }
        // In range: the casts are exact conversions of integral values.
        Ok((cx as i64, cy as i64))
    }

    fn nearest_in(&self, [x, y]: [f64; 2], (cx, cy): (i64, i64)) -> Option<u32> {
        let mut best: Option<(f64, u32)> = None;
        for gx in cx - 1..=cx + 1 {
            for gy in cy - 1..=cy + 1 {
                let Some(indices) = self.grid.get(&(gx, gy)) else {
                    continue;
                };
                for &index in indices {
                    let [px, py] = self.points[index as usize];
                    let d = (px - x).hypot(py - y);
                    let closer = match best {
                        None => true,
                        Some((bd, bi)) => d < bd || (d == bd && index < bi),
                    };
                    if d <= self.radius && closer {
                        best = Some((d, index));
                    }
                }
            }
        }
        best.map(|(_, index)| index)
    }

    fn push(&mut self, xy: [f64; 2], cell: (i64, i64)) -> Result<u32, SfmError> {
        let index = u32::try_from(self.points.len()).map_err(|_| SfmError::TooManyKeypoints)?;
        self.points.push(xy);
        self.grid.entry(cell).or_default().push(index);
        Ok(index)
    }
}

/// The matches of one pair to keep so that each keypoint is matched at most once: for
/// every keypoint of either image, its best-scoring match; a match is kept when it is the
/// best of both its keypoints (ties go to the earlier match). Returns the indices of the
/// kept matches, in input order.
///
/// This is what hloc's dense matching does after assigning keypoints
/// (`get_unique_matches` in `hloc/match_dense.py`): several positions of a pair can merge
/// into one keypoint, and COLMAP and hloc both expect one-to-one matches.
///
/// # Errors
/// [`SfmError::LengthMismatch`] when `scores` is not one per match.
pub fn one_to_one(matches: &[[u32; 2]], scores: &[f32]) -> Result<Vec<usize>, SfmError> {
    if matches.len() != scores.len() {
        return Err(SfmError::LengthMismatch {
            what: "match scores",
            expected: matches.len(),
            got: scores.len(),
        });
    }
    let best = |side: usize| {
        let mut best: HashMap<u32, usize> = HashMap::new();
        for (i, m) in matches.iter().enumerate() {
            best.entry(m[side])
                .and_modify(|b| {
                    if scores[i] > scores[*b] {
                        *b = i;
                    }
                })
                .or_insert(i);
        }
        best
    };
    let (best0, best1) = (best(0), best(1));
    Ok((0..matches.len())
        .filter(|&i| best0.get(&matches[i][0]) == Some(&i) && best1.get(&matches[i][1]) == Some(&i))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merges_within_the_radius_and_appends_beyond_it() {
        let mut set = KeypointSet::new(1.0).expect("a valid radius");
        assert_eq!(set.insert([10.0, 10.0]).ok(), Some(0));
        assert_eq!(set.insert([10.5, 10.5]).ok(), Some(0));
        assert_eq!(
            set.insert([11.0, 10.0]).ok(),
            Some(0),
            "the radius is inclusive"
        );
        assert_eq!(set.insert([11.5, 10.0]).ok(), Some(1));
        // Nearer to keypoint 1 than to keypoint 0, within reach of both.
        assert_eq!(set.insert([10.9, 10.0]).ok(), Some(1));
        assert_eq!(set.points(), &[[10.0, 10.0], [11.5, 10.0]]);
    }

    #[test]
    fn refuses_bad_radii_and_positions() {
        for r in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                KeypointSet::new(r),
                Err(SfmError::InvalidRadius { .. })
            ));
        }
        let mut set = KeypointSet::with_default_radius();
        for xy in [[f64::NAN, 0.0], [0.0, f64::INFINITY], [1e300, 0.0]] {
            assert!(matches!(
                set.insert(xy),
                Err(SfmError::NonFinitePosition { .. })
            ));
        }
        assert!(set.is_empty());
    }

    #[test]
    fn one_to_one_keeps_the_best_of_both_keypoints() {
        let matches = [[0, 0], [0, 1], [1, 1], [2, 2], [2, 2]];
        let scores = [0.5, 0.9, 0.8, 0.3, 0.3];
        // [0, 1] beats [0, 0] for keypoint 0 and [1, 1] for keypoint 1; the tie goes first.
        assert_eq!(one_to_one(&matches, &scores).ok(), Some(vec![1, 3]));
        assert!(one_to_one(&matches, &scores[..2]).is_err());
    }
}
