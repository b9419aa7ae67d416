//! RANSAC: options, result, the adaptive iteration count, and the one driver every estimator
//! plugs into.
//!
//! Inliers are the correspondences with squared residual ≤ threshold². Hypotheses are ranked
//! by the MSAC cost `Σ min(r², threshold²)` (Torr & Zisserman 2000) rather than by the bare
//! inlier count: among models with similar support it prefers the one that fits its inliers
//! best, which matters where the count cannot tell two basins of the cost apart (the
//! rotation–translation ambiguity of two narrow views, for instance).
//! Every new best hypothesis is refined on all its inliers, re-scored, and refined again while
//! the consensus grows (LO-RANSAC). The iteration count adapts to the best inlier ratio so
//! far, `k = ⌈ln(1 − confidence) / ln(1 − wˢ)⌉`, capped by `max_iterations`.
//!
//! Estimators sort the correspondences into a canonical order (by their coordinates) before
//! sampling, so a result depends on the *set* of correspondences and the seed, never on the
//! order they were given in.

use alloc::vec;
use alloc::vec::Vec;
use core::cmp::Ordering;

use glam::DVec2;

use crate::error::{GeometryError, Result};
use crate::math::{self, is_positive};
use crate::rng::SplitMix64;

/// How long to search and what counts as an inlier.
///
/// Start from [`RansacOptions::new`] (or a protocol's constants in [`crate::metrics`]) and
/// adjust with the `with_*` methods or by assigning the public fields. The struct is
/// `#[non_exhaustive]` so that options can be added; it cannot be written as a literal
/// outside this crate.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct RansacOptions {
    /// Inlier threshold on the residual, in the estimator's units (metres for rigid
    /// registration, pixels for PnP, homography and two-view geometry).
    pub threshold: f64,
    /// Probability of having drawn at least one all-inlier sample before stopping, in `[0, 1]`.
    /// `1.0` always runs `max_iterations` (what the official 3DMatch script's Open3D call does).
    pub confidence: f64,
    /// Upper bound on the number of hypotheses (samples) drawn, at least 1.
    pub max_iterations: usize,
    /// Seed of the sampler: the same inputs and seed give the same result.
    pub seed: u64,
}

impl RansacOptions {
    /// `threshold` with confidence 0.999, at most 10 000 iterations and seed 0.
    pub fn new(threshold: f64) -> Self {
        Self {
            threshold,
            confidence: 0.999,
            max_iterations: 10_000,
            seed: 0,
        }
    }

    /// The same options with another seed.
    pub fn with_seed(self, seed: u64) -> Self {
        Self { seed, ..self }
    }

    /// The same options with another confidence (`1.0` runs all `max_iterations`).
    pub fn with_confidence(self, confidence: f64) -> Self {
        Self { confidence, ..self }
    }

    /// The same options with another iteration cap.
    pub fn with_max_iterations(self, max_iterations: usize) -> Self {
        Self {
            max_iterations,
            ..self
        }
    }

    /// Checks the ranges documented on the fields.
    ///
    /// # Errors
    /// [`GeometryError::InvalidParameter`] naming the first field out of range.
    pub fn validate(&self) -> Result<()> {
        if !(self.threshold.is_finite() && is_positive(self.threshold)) {
            return Err(GeometryError::InvalidParameter {
                name: "threshold",
                value: self.threshold,
            });
        }
        if !(0.0..=1.0).contains(&self.confidence) {
            return Err(GeometryError::InvalidParameter {
                name: "confidence",
                value: self.confidence,
            });
        }
        if self.max_iterations == 0 {
            return Err(GeometryError::InvalidParameter {
                name: "max_iterations",
                value: 0.0,
            });
        }
        Ok(())
    }
}

/// A model with the correspondences that support it.
#[derive(Debug, Clone, PartialEq)]
pub struct RansacEstimate<M> {
    /// The refined model.
    pub model: M,
    /// Indices (into the caller's slices, ascending) of the correspondences whose residual
    /// under `model` is within the threshold.
    pub inliers: Vec<usize>,
    /// Hypotheses drawn.
    pub iterations: usize,
}

/// Number of samples of size `sample_size` needed to draw one outlier-free sample with
/// probability `confidence` when a fraction `inlier_ratio` of the data are inliers.
///
/// Returns `usize::MAX` when no finite number suffices (`confidence ≥ 1`, no inliers, or a
/// ratio so small that `1 − wˢ` rounds to 1), and 1 when every correspondence is an inlier.
pub fn required_iterations(confidence: f64, inlier_ratio: f64, sample_size: usize) -> usize {
    if !is_positive(confidence) {
        return 1;
    }
    if !is_positive(inlier_ratio) || confidence >= 1.0 {
        return usize::MAX;
    }
    if inlier_ratio >= 1.0 {
        return 1;
    }
    let all_inliers = libm::pow(inlier_ratio, sample_size as f64);
    let log_miss = math::ln(1.0 - all_inliers);
    if log_miss.is_nan() || log_miss >= 0.0 {
        return usize::MAX;
    }
    let k = math::ceil(math::ln(1.0 - confidence) / log_miss);
    if k.is_finite() && k < 1e18 {
        (k as usize).max(1)
    } else {
        usize::MAX
    }
}

/// What the driver needs from an estimator; the data live in the implementor, in canonical
/// order.
pub(crate) trait Problem {
    /// The hypothesis type.
    type Model: Clone;
    /// Size of a minimal sample.
    const SAMPLE_SIZE: usize;
    /// Number of correspondences.
    fn len(&self) -> usize;
    /// Pushes every model consistent with the sample (none if it is degenerate).
    fn fit_sample(&self, sample: &[usize], out: &mut Vec<Self::Model>);
    /// Pushes models fitted to all `inliers` (a least-squares polish). Defaults to the
    /// sample solver, for estimators whose solver accepts more than a minimal set.
    fn refine(&self, inliers: &[usize], current: &Self::Model, out: &mut Vec<Self::Model>) {
        let _ = current;
        self.fit_sample(inliers, out);
    }
    /// Squared residual of correspondence `i` (in threshold units squared); `+∞` if the
    /// model cannot explain it at all (e.g. a point behind the camera).
    fn residual_sq(&self, model: &Self::Model, i: usize) -> f64;
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Score {
    /// `Σ min(r², threshold²)`: lower is better.
    cost: f64,
    inliers: usize,
}

impl Score {
    fn better_than(&self, other: &Score) -> bool {
        self.cost < other.cost || (self.cost == other.cost && self.inliers > other.inliers)
    }
}

fn score<P: Problem>(problem: &P, model: &P::Model, threshold_sq: f64) -> Score {
    let mut s = Score {
        cost: 0.0,
        inliers: 0,
    };
    for i in 0..problem.len() {
        let r = problem.residual_sq(model, i);
        if r <= threshold_sq {
            s.inliers += 1;
            s.cost += r;
        } else {
            s.cost += threshold_sq;
        }
    }
    s
}

fn inliers_of<P: Problem>(problem: &P, model: &P::Model, threshold_sq: f64) -> Vec<usize> {
    (0..problem.len())
        .filter(|&i| problem.residual_sq(model, i) <= threshold_sq)
        .collect()
}

/// Polishing rounds per local optimisation; each one only helps when the consensus changed.
const MAX_REFINEMENTS: usize = 10;

/// Local optimisation (LO-RANSAC, Chum et al. 2003): refit on the inliers, re-score, and
/// repeat while the consensus improves. A model from an unlucky minimal sample (points close
/// together, extrapolating badly) is pulled onto the full inlier set this way.
fn polish<P: Problem>(
    problem: &P,
    mut model: P::Model,
    mut best: Score,
    threshold_sq: f64,
    candidates: &mut Vec<P::Model>,
) -> (P::Model, Score, Vec<usize>) {
    let mut inliers = inliers_of(problem, &model, threshold_sq);
    for _ in 0..MAX_REFINEMENTS {
        candidates.clear();
        problem.refine(&inliers, &model, candidates);
        let mut improved: Option<(P::Model, Score)> = None;
        for candidate in candidates.drain(..) {
            let sc = score(problem, &candidate, threshold_sq);
            let reference = improved.as_ref().map_or(best, |(_, b)| *b);
            if sc.better_than(&reference) {
                improved = Some((candidate, sc));
            }
        }
        let Some((candidate, sc)) = improved else {
            break;
        };
        let new_inliers = inliers_of(problem, &candidate, threshold_sq);
        let unchanged = new_inliers == inliers;
        (model, best, inliers) = (candidate, sc, new_inliers);
        if unchanged {
            break;
        }
    }
    (model, best, inliers)
}

/// Runs RANSAC; inlier indices refer to the problem's (canonical) order.
pub(crate) fn run<P: Problem>(
    problem: &P,
    options: &RansacOptions,
) -> Result<RansacEstimate<P::Model>> {
    options.validate()?;
    let n = problem.len();
    let s = P::SAMPLE_SIZE;
    if n < s {
        return Err(GeometryError::TooFewCorrespondences { needed: s, got: n });
    }
    let threshold_sq = options.threshold * options.threshold;
    let mut rng = SplitMix64::new(options.seed);
    let mut sample = vec![0usize; s];
    let mut hypotheses = Vec::new();
    let mut scratch = Vec::new();
    let mut best: Option<(P::Model, Score, Vec<usize>)> = None;
    let mut needed = options.max_iterations;
    let mut iterations = 0;
    while iterations < needed {
        iterations += 1;
        rng.distinct(n, &mut sample);
        hypotheses.clear();
        problem.fit_sample(&sample, &mut hypotheses);
        for model in hypotheses.drain(..) {
            let sc = score(problem, &model, threshold_sq);
            if sc.inliers < s || best.as_ref().is_some_and(|(_, b, _)| !sc.better_than(b)) {
                continue;
            }
            let polished = polish(problem, model, sc, threshold_sq, &mut scratch);
            if best
                .as_ref()
                .is_none_or(|(_, b, _)| polished.1.better_than(b))
            {
                let ratio = polished.1.inliers as f64 / n as f64;
                needed = needed.min(required_iterations(options.confidence, ratio, s));
                best = Some(polished);
            }
        }
    }
    match best {
        Some((model, _, inliers)) => Ok(RansacEstimate {
            model,
            inliers,
            iterations,
        }),
        None => Err(GeometryError::NoConsensus { iterations }),
    }
}

/// Lexicographic total order on coordinate keys (NaN-free by the callers' checks).
fn compare_keys(a: &[f64], b: &[f64]) -> Ordering {
    a.iter()
        .zip(b)
        .map(|(x, y)| x.total_cmp(y))
        .find(|o| o.is_ne())
        .unwrap_or(Ordering::Equal)
}

/// The permutation that sorts correspondences by their coordinates: `order[k]` is the
/// caller's index of the `k`-th correspondence in canonical order.
pub(crate) fn canonical_order<const K: usize>(
    n: usize,
    key: impl Fn(usize) -> [f64; K],
) -> Vec<usize> {
    let keys: Vec<[f64; K]> = (0..n).map(key).collect();
    let mut order: Vec<usize> = (0..n).collect();
    // Stable: exact duplicates keep their relative order (they are interchangeable anyway).
    order.sort_by(|&a, &b| compare_keys(&keys[a], &keys[b]));
    order
}

/// The key of the 2-D–2-D correspondence `i` for [`canonical_order`].
pub(crate) fn planar_key(p1: &[DVec2], p2: &[DVec2], i: usize) -> [f64; 4] {
    [p1[i].x, p1[i].y, p2[i].x, p2[i].y]
}

/// `items` in the order `order` gives (`order[k]` is the index of the `k`-th).
pub(crate) fn pick<T: Copy>(items: &[T], order: &[usize]) -> Vec<T> {
    order.iter().map(|&i| items[i]).collect()
}

/// [`run`] on the `n` correspondences in canonical order (by `key`), so that the estimate
/// does not depend on the order the caller listed them in: `build` makes the problem from
/// the permutation (see [`canonical_order`]), and the inliers come back as the caller's
/// indices, ascending.
pub(crate) fn run_canonical<P: Problem, const K: usize>(
    n: usize,
    key: impl Fn(usize) -> [f64; K],
    build: impl FnOnce(&[usize]) -> P,
    options: &RansacOptions,
) -> Result<RansacEstimate<P::Model>> {
    let order = canonical_order(n, key);
    let est = run(&build(&order), options)?;
    Ok(RansacEstimate {
        inliers: to_caller_indices(&order, &est.inliers),
        ..est
    })
}

/// Maps inlier indices from canonical order back to the caller's indices, ascending.
pub(crate) fn to_caller_indices(order: &[usize], canonical: &[usize]) -> Vec<usize> {
    let mut out: Vec<usize> = canonical.iter().map(|&k| order[k]).collect();
    out.sort_unstable();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iteration_count_matches_the_formula() {
        // 50 % inliers, 3-point samples, 99.9 %: ln(0.001)/ln(0.875) = 51.7 → 52.
        assert_eq!(required_iterations(0.999, 0.5, 3), 52);
        assert_eq!(required_iterations(0.99, 1.0, 3), 1);
        assert_eq!(required_iterations(1.0, 0.9, 3), usize::MAX);
        assert_eq!(required_iterations(0.99, 0.0, 3), usize::MAX);
        assert_eq!(required_iterations(0.99, 1e-300, 5), usize::MAX);
        assert_eq!(required_iterations(0.0, 0.5, 3), 1);
    }

    #[test]
    fn options_are_validated() {
        assert!(RansacOptions::new(0.1).validate().is_ok());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                RansacOptions::new(bad).validate(),
                Err(GeometryError::InvalidParameter {
                    name: "threshold",
                    ..
                })
            ));
        }
        let o = RansacOptions {
            confidence: 1.5,
            ..RansacOptions::new(1.0)
        };
        assert!(matches!(
            o.validate(),
            Err(GeometryError::InvalidParameter {
                name: "confidence",
                ..
            })
        ));
        let o = RansacOptions {
            max_iterations: 0,
            ..RansacOptions::new(1.0)
        };
        assert!(matches!(
            o.validate(),
            Err(GeometryError::InvalidParameter {
                name: "max_iterations",
                ..
            })
        ));
    }

    /// 1-D line fitting `y = a·x + b` as a toy problem for the driver.
    struct Line {
        pts: Vec<(f64, f64)>,
    }

    impl Problem for Line {
        type Model = (f64, f64);
        const SAMPLE_SIZE: usize = 2;
        fn len(&self) -> usize {
            self.pts.len()
        }
        fn fit_sample(&self, sample: &[usize], out: &mut Vec<(f64, f64)>) {
            // Least squares over the given indices.
            let m = sample.len() as f64;
            let (sx, sy) = sample.iter().fold((0.0, 0.0), |(a, b), &i| {
                (a + self.pts[i].0, b + self.pts[i].1)
            });
            let (mx, my) = (sx / m, sy / m);
            let (sxx, sxy) = sample.iter().fold((0.0, 0.0), |(a, b), &i| {
                let (dx, dy) = (self.pts[i].0 - mx, self.pts[i].1 - my);
                (a + dx * dx, b + dx * dy)
            });
            if sxx > 0.0 {
                let a = sxy / sxx;
                out.push((a, my - a * mx));
            }
        }
        fn residual_sq(&self, model: &(f64, f64), i: usize) -> f64 {
            let (x, y) = self.pts[i];
            let r = y - (model.0 * x + model.1);
            r * r
        }
    }

    #[test]
    fn driver_finds_the_line_among_outliers() {
        let mut pts = Vec::new();
        let mut rng = SplitMix64::new(11);
        for i in 0..60 {
            let x = i as f64 * 0.1;
            if i % 2 == 0 {
                pts.push((x, 2.0 * x - 1.0 + (rng.next_f64() - 0.5) * 0.01));
            } else {
                pts.push((x, rng.next_f64() * 20.0 - 10.0));
            }
        }
        let est = run(&Line { pts: pts.clone() }, &RansacOptions::new(0.05)).expect("consensus");
        assert!(
            (est.model.0 - 2.0).abs() < 0.01 && (est.model.1 + 1.0).abs() < 0.02,
            "{:?}",
            est.model
        );
        assert!(est.inliers.len() >= 30);
        assert!(
            est.inliers
                .iter()
                .all(|&i| i % 2 == 0 || (pts[i].1 - (2.0 * pts[i].0 - 1.0)).abs() < 0.06)
        );
        assert!(est.iterations < 10_000, "adaptive stop: {}", est.iterations);
    }

    #[test]
    fn too_few_and_no_consensus_are_named() {
        let one = Line {
            pts: alloc::vec![(0.0, 0.0)],
        };
        assert_eq!(
            run(&one, &RansacOptions::new(0.1)).err(),
            Some(GeometryError::TooFewCorrespondences { needed: 2, got: 1 })
        );
        // All x equal: no sample can be fitted.
        let vertical = Line {
            pts: alloc::vec![(1.0, 0.0), (1.0, 1.0), (1.0, 2.0)],
        };
        let opts = RansacOptions {
            max_iterations: 20,
            ..RansacOptions::new(0.1)
        };
        assert_eq!(
            run(&vertical, &opts).err(),
            Some(GeometryError::NoConsensus { iterations: 20 })
        );
    }

    #[test]
    fn canonical_order_sorts_by_coordinates() {
        let pts = [[2.0, 0.0], [1.0, 5.0], [1.0, -1.0]];
        let order = canonical_order(3, |i| pts[i]);
        assert_eq!(order, [2, 1, 0]);
        assert_eq!(to_caller_indices(&order, &[0, 2]), [0, 2]);
        assert_eq!(to_caller_indices(&order, &[1]), [1]);
    }
}
