//! Argument validation shared by every entry point: shapes first, then one cheap pass over
//! the inputs that rules out NaN/Inf and overflow before any logit is formed.

use unicorrn_tensor::{MatMut, MatRef, math};

use crate::logits::Logits;
use crate::rows::iter_rows;
use crate::{AttentionError, Operand};

/// Largest squared Euclidean norm a query or key row may have (over all its heads).
///
/// With `‖q‖², ‖k‖² ≤ f32::MAX / 4`, both `q·k` and `2q·k − ‖k‖²` (and the reference's
/// `‖q − k‖²`) stay finite, so a logit can only overflow through the scale or divisor, and
/// that case is clamped. Rows above the bound (elements beyond ~9e18) are refused.
pub const MAX_ROW_SQUARED_NORM: f32 = f32::MAX / 4.0;

/// The sizes of one validated call.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Plan {
    pub(crate) queries: usize,
    pub(crate) keys: usize,
    pub(crate) heads: usize,
    /// Columns of one head of `q` and `k`.
    pub(crate) head_dim: usize,
}

/// What [`GaussianParams`](crate::GaussianParams) and [`SdpaParams`](crate::SdpaParams)
/// come to once checked: the number of heads (checked with the shapes, by [`check`] or
/// [`check_memory`]), how logits are formed, and the bf16 backend, if any.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Params {
    pub(crate) heads: usize,
    pub(crate) logits: Logits,
    /// Checked to run here.
    pub(crate) bf16: Option<crate::Bf16Backend>,
}

impl Params {
    /// Checks that `bf16`, if any, runs here (for AMX: asking Linux for the tile permission
    /// on the first call).
    pub(crate) fn new(
        heads: usize,
        logits: Logits,
        bf16: Option<crate::Bf16Backend>,
    ) -> Result<Self, AttentionError> {
        if let Some(b) = bf16 {
            b.check()?;
        }
        Ok(Self {
            heads,
            logits,
            bf16,
        })
    }
}

/// Checks every shape and scans every input; see the crate docs for the rules.
pub(crate) fn check(
    q: MatRef<'_>,
    k: MatRef<'_>,
    values: &[MatRef<'_>],
    outputs: &[MatMut<'_>],
    heads: usize,
) -> Result<Plan, AttentionError> {
    // All shapes first (as one call reports them), then the scans of each part. The keys
    // are named first where they disagree with the queries.
    if heads == 0 {
        return Err(AttentionError::NoHeads);
    }
    dim(Operand::Key, "cols", q.cols(), k.cols())?;
    if q.cols() == 0 {
        return Err(AttentionError::ZeroHeadDim);
    }
    divisible(Operand::Query, q.cols(), heads)?;
    let plan = memory_shapes(k, values, heads)?;
    let plan = query_shapes(q, outputs, values, plan)?;
    scan_memory(k, values)?;
    check_rows(q, Operand::Query)?;
    Ok(plan)
}

/// The keys' and values' part of [`check`]: shapes, then one scan. The plan it returns has
/// no queries yet.
pub(crate) fn check_memory(
    k: MatRef<'_>,
    values: &[MatRef<'_>],
    heads: usize,
) -> Result<Plan, AttentionError> {
    let plan = memory_shapes(k, values, heads)?;
    scan_memory(k, values)?;
    Ok(plan)
}

/// The queries' and outputs' part of [`check`], against a checked memory `plan` of
/// `values`.
pub(crate) fn check_queries(
    q: MatRef<'_>,
    outputs: &[MatMut<'_>],
    values: &[MatRef<'_>],
    plan: Plan,
) -> Result<Plan, AttentionError> {
    let plan = query_shapes(q, outputs, values, plan)?;
    check_rows(q, Operand::Query)?;
    Ok(plan)
}

fn memory_shapes(
    k: MatRef<'_>,
    values: &[MatRef<'_>],
    heads: usize,
) -> Result<Plan, AttentionError> {
    if heads == 0 {
        return Err(AttentionError::NoHeads);
    }
    if k.cols() == 0 {
        return Err(AttentionError::ZeroHeadDim);
    }
    divisible(Operand::Key, k.cols(), heads)?;
    if k.rows() == 0 {
        return Err(AttentionError::NoKeys);
    }
    for (s, v) in values.iter().enumerate() {
        dim(Operand::Value(s), "rows", k.rows(), v.rows())?;
        divisible(Operand::Value(s), v.cols(), heads)?;
    }
    Ok(Plan {
        queries: 0,
        keys: k.rows(),
        heads,
        head_dim: k.cols() / heads,
    })
}

/// The keys and values are finite, and small enough for the logits and weighted sums.
fn scan_memory(k: MatRef<'_>, values: &[MatRef<'_>]) -> Result<(), AttentionError> {
    check_rows(k, Operand::Key)?;
    // Weighted sums of up to `keys` values, each weight ≤ 1, must not overflow.
    let limit = f32::MAX / (2.0 * k.rows() as f32);
    for (s, v) in values.iter().enumerate() {
        check_values(*v, Operand::Value(s), limit)?;
    }
    Ok(())
}

fn query_shapes(
    q: MatRef<'_>,
    outputs: &[MatMut<'_>],
    values: &[MatRef<'_>],
    plan: Plan,
) -> Result<Plan, AttentionError> {
    dim(Operand::Query, "cols", plan.heads * plan.head_dim, q.cols())?;
    if values.len() != outputs.len() {
        return Err(AttentionError::StreamCount {
            values: values.len(),
            outputs: outputs.len(),
        });
    }
    for (s, (v, out)) in values.iter().zip(outputs).enumerate() {
        dim(Operand::Output(s), "rows", q.rows(), out.rows())?;
        dim(Operand::Output(s), "cols", v.cols(), out.cols())?;
    }
    Ok(Plan {
        queries: q.rows(),
        ..plan
    })
}

fn dim(
    operand: Operand,
    dim: &'static str,
    expected: usize,
    actual: usize,
) -> Result<(), AttentionError> {
    if expected == actual {
        Ok(())
    } else {
        Err(AttentionError::Dim {
            operand,
            dim,
            expected,
            actual,
        })
    }
}

fn divisible(operand: Operand, cols: usize, heads: usize) -> Result<(), AttentionError> {
    if cols.is_multiple_of(heads) {
        Ok(())
    } else {
        Err(AttentionError::NotDivisible {
            operand,
            cols,
            heads,
        })
    }
}

/// Every row of `m` has a finite squared norm of at most [`MAX_ROW_SQUARED_NORM`].
fn check_rows(m: MatRef<'_>, operand: Operand) -> Result<(), AttentionError> {
    let Some(row) = math::vectorize(FirstBadRow {
        m,
        test: RowTest::SquaredNorm,
    }) else {
        return Ok(());
    };
    let x = m.row(row);
    Err(match x.iter().position(|v| !v.is_finite()) {
        Some(col) => AttentionError::NonFinite { operand, row, col },
        None => AttentionError::TooLarge {
            operand,
            row,
            what: "squared norm",
            limit: MAX_ROW_SQUARED_NORM,
        },
    })
}

/// Every element of `m` is finite with magnitude at most `limit`.
fn check_values(m: MatRef<'_>, operand: Operand, limit: f32) -> Result<(), AttentionError> {
    let Some(row) = math::vectorize(FirstBadRow {
        m,
        test: RowTest::Magnitude(limit),
    }) else {
        return Ok(());
    };
    let x = m.row(row);
    let col = x
        .iter()
        .position(|v| v.is_nan() || v.abs() > limit)
        .unwrap_or(0);
    Err(if x[col].is_finite() {
        AttentionError::TooLarge {
            operand,
            row,
            what: "element magnitude",
            limit,
        }
    } else {
        AttentionError::NonFinite { operand, row, col }
    })
}

/// What a row must pass.
#[derive(Clone, Copy)]
enum RowTest {
    /// A finite squared norm of at most [`MAX_ROW_SQUARED_NORM`].
    SquaredNorm,
    /// Every element finite and at most this in magnitude.
    Magnitude(f32),
}

/// The first row of `m` that fails `test`, scanned in 16 lanes per row (the scan decides
/// only pass or fail, so the order of its additions does not matter; the error is then
/// worked out on that row alone).
struct FirstBadRow<'a> {
    m: MatRef<'a>,
    test: RowTest,
}

const LANES: usize = 16;

impl math::SimdLoop for FirstBadRow<'_> {
    type Output = Option<usize>;

    #[inline(always)]
    fn run<const FMA: bool>(self) -> Option<usize> {
        for (i, x) in iter_rows(self.m).enumerate() {
            if row_fails(x, self.test) {
                return Some(i);
            }
        }
        None
    }
}

/// Whether one row fails `test` (see [`FirstBadRow`]).
#[inline(always)]
fn row_fails(x: &[f32], test: RowTest) -> bool {
    match test {
        RowTest::SquaredNorm => {
            let mut lanes = [0.0f32; LANES];
            let mut chunks = x.chunks_exact(LANES);
            for chunk in &mut chunks {
                for (s, v) in lanes.iter_mut().zip(chunk) {
                    *s += v * v;
                }
            }
            let mut squared: f32 = chunks.remainder().iter().map(|v| v * v).sum();
            for s in lanes {
                squared += s;
            }
            // NaN or Inf anywhere makes the sum NaN or Inf: one comparison covers both.
            squared.is_nan() || squared > MAX_ROW_SQUARED_NORM
        }
        RowTest::Magnitude(limit) => {
            let mut worst = [0.0f32; LANES];
            let mut chunks = x.chunks_exact(LANES);
            for chunk in &mut chunks {
                for (w, v) in worst.iter_mut().zip(chunk) {
                    // `max` would drop a NaN; `+ 0·v` carries it (and an infinity) along.
                    *w = w.max(v.abs()) + 0.0 * v;
                }
            }
            let mut largest = 0.0f32;
            for w in worst
                .into_iter()
                .chain(chunks.remainder().iter().map(|v| v.abs() + 0.0 * v))
            {
                largest = if largest.is_nan() || w.is_nan() {
                    f32::NAN
                } else {
                    largest.max(w)
                };
            }
            largest.is_nan() || largest > limit
        }
    }
}
