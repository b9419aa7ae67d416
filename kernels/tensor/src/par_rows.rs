//! Row-block parallelism for element-wise work on a matrix.

use crate::{MatMut, Par};

/// Calls `f` on disjoint row blocks that together cover `mat`, on up to `par.degree()`
/// threads (rayon's pool, split by `rayon::join` like `linear`). Without `std`, or for
/// `Par::Seq`, `f` sees the whole matrix once. Blocks are never empty unless `mat` is.
pub fn par_rows(par: Par, mat: MatMut<'_>, f: impl Fn(MatMut<'_>) + Sync) {
    split(par.degree(), mat, &f);
}

fn split(parts: usize, mat: MatMut<'_>, f: &(impl Fn(MatMut<'_>) + Sync)) {
    #[cfg(feature = "std")]
    if parts > 1 && mat.rows() > 1 {
        let first = parts / 2;
        let cut = (mat.rows() * first / parts).max(1);
        let (top, bottom) = mat.split_rows_at(cut);
        rayon::join(|| split(first, top, f), || split(parts - first, bottom, f));
        return;
    }
    let _ = parts;
    f(mat);
}
