//! NumPy's and CPython's arithmetic where the windows depend on it: linear quantiles,
//! `linspace`, float floor division, pairwise summation, `max(axis=0)`, `argmax`, `clip`.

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
pub(super) fn quantile_sorted(sorted: &[f32], q: f64) -> Option<f64> {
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

/// NumPy's `linspace(0, stop, n)`: `i · (stop / (n − 1))`, the last value exactly `stop`.
pub(super) fn linspace(stop: f64, n: usize) -> Vec<f64> {
    if n <= 1 {
        return vec![0.0; n];
    }
    let step = stop / (n - 1) as f64;
    let mut v: Vec<f64> = (0..n).map(|i| i as f64 * step).collect();
    v[n - 1] = stop;
    v
}

/// CPython's float `//`: from `fmod`, with its sign fix and snap to the nearest integer.
pub(super) fn python_floor_div(a: f64, b: f64) -> f64 {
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
pub(super) fn pairwise_sum(a: &[f64]) -> f64 {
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
pub(super) fn column_max(w: &[f64], points: usize) -> Vec<f64> {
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
pub(super) fn argmax(v: &[f64]) -> usize {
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
pub(super) fn clip_at_zero(x: f64) -> f64 {
    if x < 0.0 { 0.0 } else { x }
}
