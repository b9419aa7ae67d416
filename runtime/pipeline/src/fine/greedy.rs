//! Step 3 (`greedy_selection`): the fewest weight rows that cover the requested share.

use super::FineError;
use super::check::check_coverage;
use super::numeric::{argmax, clip_at_zero, column_max, pairwise_sum};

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
