//! Numerically safe softmax of one row.

use crate::math;

/// Replaces `row` by `softmax(row)`: subtracts the maximum before exponentiating, so any
/// finite input gives finite output summing to one. An empty row is left as is; a row whose
/// maximum is not finite (all `-inf`, or NaN present) becomes uniform, so no NaN escapes.
pub fn softmax_inplace(row: &mut [f32]) {
    if row.is_empty() {
        return;
    }
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if !max.is_finite() || row.iter().any(|v| v.is_nan()) {
        let u = 1.0 / row.len() as f32;
        row.fill(u);
        return;
    }
    for v in row.iter_mut() {
        *v -= max;
    }
    math::exp_inplace(row);
    let sum: f32 = row.iter().sum();
    let inv = 1.0 / sum;
    for v in row.iter_mut() {
        *v *= inv;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_to_one_and_survives_extremes() {
        let mut r = [1.0e30, -1.0e30, 0.0, 1.0e30];
        softmax_inplace(&mut r);
        assert_eq!(r, [0.5, 0.0, 0.0, 0.5]);
        let mut all_neg_inf = [f32::NEG_INFINITY; 3];
        softmax_inplace(&mut all_neg_inf);
        assert!(all_neg_inf.iter().all(|v| (v - 1.0 / 3.0).abs() < 1e-7));
    }
}
