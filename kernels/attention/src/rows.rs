//! Row access that tolerates zero-width views.
//!
//! `unicorrn-tensor` trims the buffer of a zero-width column block (`columns(start, 0)`) to
//! nothing but keeps its row stride, so `row(i)` panics for `i ≥ 1` there. A zero-width
//! value stream is legal input here, so rows of a caller's value and output views are read
//! through these.

use unicorrn_tensor::{MatMut, MatRef};

/// Row `i` of `m` (`i < m.rows()`), empty when `m` has no columns.
pub(crate) fn row<'a>(m: &MatRef<'a>, i: usize) -> &'a [f32] {
    if m.cols() == 0 { &[] } else { m.row(i) }
}

/// Row `i` of `m` (`i < m.rows()`), mutably; empty when `m` has no columns.
pub(crate) fn row_mut<'m>(m: &'m mut MatMut<'_>, i: usize) -> &'m mut [f32] {
    if m.cols() == 0 { &mut [] } else { m.row_mut(i) }
}

/// All rows of `m`, in order.
pub(crate) fn iter_rows<'a>(m: MatRef<'a>) -> impl Iterator<Item = &'a [f32]> {
    (0..m.rows()).map(move |i| row(&m, i))
}
