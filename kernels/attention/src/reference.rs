//! The reference twin: every logit from its definition, a full softmax per query, then the
//! weighted sum. Slow and obviously correct; the property tests hold the streaming kernel
//! to it.

use alloc::vec;

use unicorrn_tensor::{MatMut, softmax_inplace};

use crate::rows::{iter_rows, row, row_mut};
use crate::stream::Problem;

/// Runs `problem` into `outputs` one (head, query) at a time, materialising all `keys`
/// weights of that query.
pub(crate) fn attend(problem: &Problem<'_>, outputs: &mut [MatMut<'_>]) {
    let plan = problem.plan;
    let (heads, dh) = (plan.heads, plan.head_dim);
    let mut weights = vec![0.0f32; plan.keys];
    for i in 0..plan.queries {
        let q = row(&problem.q, i);
        for h in 0..heads {
            let qh = &q[h * dh..(h + 1) * dh];
            for (w, k) in weights.iter_mut().zip(iter_rows(problem.k)) {
                *w = problem.logits.pair(qh, &k[h * dh..(h + 1) * dh]);
            }
            softmax_inplace(&mut weights);
            for (v, out) in problem.values.iter().zip(outputs.iter_mut()) {
                let width = v.cols() / heads;
                let dst = &mut row_mut(out, i)[h * width..(h + 1) * width];
                dst.fill(0.0);
                for (w, vj) in weights.iter().zip(iter_rows(*v)) {
                    for (d, x) in dst.iter_mut().zip(&vj[h * width..(h + 1) * width]) {
                        *d += w * x;
                    }
                }
            }
        }
    }
}
