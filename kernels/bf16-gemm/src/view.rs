use crate::Bf16Error;

/// Elements a row-major `rows × cols` view with `row_stride` needs in its buffer.
fn check_shape(
    len: usize,
    rows: usize,
    cols: usize,
    row_stride: usize,
    exact: bool,
) -> Result<(), Bf16Error> {
    if rows > 1 && row_stride < cols {
        return Err(Bf16Error::Stride {
            tensor: "matrix",
            stride: row_stride,
            cols,
        });
    }
    let expected = if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1)
            .checked_mul(row_stride)
            .and_then(|n| n.checked_add(cols))
            .ok_or(Bf16Error::Overflow { tensor: "matrix" })?
    };
    if len < expected || (exact && len != expected) {
        return Err(Bf16Error::Length {
            tensor: "matrix",
            expected,
            actual: len,
        });
    }
    Ok(())
}

/// A borrowed row-major `rows × cols` matrix of `f32`, the `x` of [`linear_bf16`].
///
/// Row `i` starts at `i * row_stride`; `row_stride ≥ cols`, so a block of columns of a
/// wider matrix is a view too. The shape is checked when the view is made.
///
/// [`linear_bf16`]: crate::linear_bf16
#[derive(Clone, Copy, Debug)]
pub struct F32View<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
}

impl<'a> F32View<'a> {
    /// A contiguous view: `data.len()` must be exactly `rows * cols`.
    ///
    /// # Errors
    /// [`Bf16Error::Length`] or [`Bf16Error::Overflow`] (named `"matrix"`; rename it with
    /// [`Bf16Error::named`]).
    pub fn new(data: &'a [f32], rows: usize, cols: usize) -> Result<Self, Bf16Error> {
        let expected = rows
            .checked_mul(cols)
            .ok_or(Bf16Error::Overflow { tensor: "matrix" })?;
        if data.len() != expected {
            return Err(Bf16Error::Length {
                tensor: "matrix",
                expected,
                actual: data.len(),
            });
        }
        Ok(Self {
            data,
            rows,
            cols,
            row_stride: cols,
        })
    }

    /// A view whose rows are `row_stride` elements apart; `data` may be longer than the
    /// view needs.
    ///
    /// # Errors
    /// [`Bf16Error::Stride`] when `row_stride < cols` with more than one row,
    /// [`Bf16Error::Length`] when `data` is too short, [`Bf16Error::Overflow`].
    pub fn with_row_stride(
        data: &'a [f32],
        rows: usize,
        cols: usize,
        row_stride: usize,
    ) -> Result<Self, Bf16Error> {
        check_shape(data.len(), rows, cols, row_stride, false)?;
        Ok(Self {
            data,
            rows,
            cols,
            row_stride,
        })
    }

    /// Number of rows.
    #[must_use]
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    #[must_use]
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Distance between the starts of two consecutive rows.
    #[must_use]
    pub fn row_stride(&self) -> usize {
        self.row_stride
    }

    /// Row `i` (`cols` elements), or `None` past the last row.
    #[must_use]
    pub fn row(&self, i: usize) -> Option<&'a [f32]> {
        if i >= self.rows {
            return None;
        }
        self.data
            .get(i * self.row_stride..i * self.row_stride + self.cols)
    }

    /// Rows `start..start + len` (clamped to the view).
    #[cfg_attr(
        not(feature = "std"),
        allow(
            dead_code,
            reason = "used by the SIMD backends and the thread split (std only)"
        )
    )]
    pub(crate) fn sub_rows(&self, start: usize, len: usize) -> F32View<'a> {
        let start = start.min(self.rows);
        let len = len.min(self.rows - start);
        let data = if len == 0 {
            &self.data[..0]
        } else {
            &self.data[start * self.row_stride..]
        };
        F32View {
            data,
            rows: len,
            cols: self.cols,
            row_stride: self.row_stride,
        }
    }
}

/// A mutably borrowed row-major `rows × cols` matrix of `f32`, the `out` of
/// [`linear_bf16`]; rows are `row_stride` elements apart, as in [`F32View`].
///
/// [`linear_bf16`]: crate::linear_bf16
#[derive(Debug)]
pub struct F32ViewMut<'a> {
    data: &'a mut [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
}

impl<'a> F32ViewMut<'a> {
    /// A contiguous view: `data.len()` must be exactly `rows * cols`.
    ///
    /// # Errors
    /// As [`F32View::new`].
    pub fn new(data: &'a mut [f32], rows: usize, cols: usize) -> Result<Self, Bf16Error> {
        F32View::new(data, rows, cols)?;
        Ok(Self {
            data,
            rows,
            cols,
            row_stride: cols,
        })
    }

    /// A view whose rows are `row_stride` elements apart.
    ///
    /// # Errors
    /// As [`F32View::with_row_stride`].
    pub fn with_row_stride(
        data: &'a mut [f32],
        rows: usize,
        cols: usize,
        row_stride: usize,
    ) -> Result<Self, Bf16Error> {
        check_shape(data.len(), rows, cols, row_stride, false)?;
        Ok(Self {
            data,
            rows,
            cols,
            row_stride,
        })
    }

    /// Number of rows.
    #[must_use]
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    #[must_use]
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Distance between the starts of two consecutive rows.
    #[must_use]
    pub fn row_stride(&self) -> usize {
        self.row_stride
    }

    /// Row `i` (`cols` elements), or `None` past the last row.
    #[must_use]
    pub fn row(&self, i: usize) -> Option<&[f32]> {
        if i >= self.rows {
            return None;
        }
        self.data
            .get(i * self.row_stride..i * self.row_stride + self.cols)
    }

    /// Row `i`, mutably, or `None` past the last row.
    pub fn row_mut(&mut self, i: usize) -> Option<&mut [f32]> {
        if i >= self.rows {
            return None;
        }
        self.data
            .get_mut(i * self.row_stride..i * self.row_stride + self.cols)
    }

    /// A shorter-lived view of the same matrix.
    pub fn reborrow(&mut self) -> F32ViewMut<'_> {
        F32ViewMut {
            data: self.data,
            rows: self.rows,
            cols: self.cols,
            row_stride: self.row_stride,
        }
    }

    /// The buffer from the first element of the view on and its row stride, for kernels
    /// that address several rows at once (AMX tile stores).
    #[cfg_attr(
        not(all(feature = "std", target_arch = "x86_64")),
        allow(dead_code, reason = "used by the x86-64 SIMD backends only")
    )]
    pub(crate) fn raw(&mut self) -> (&mut [f32], usize) {
        (self.data, self.row_stride)
    }

    /// Splits the rows at `mid` (clamped): rows `..mid` and rows `mid..`.
    #[cfg_attr(
        not(feature = "std"),
        allow(
            dead_code,
            reason = "used by the SIMD backends and the thread split (std only)"
        )
    )]
    pub(crate) fn split_rows(self, mid: usize) -> (F32ViewMut<'a>, F32ViewMut<'a>) {
        let mid = mid.min(self.rows);
        let at = (mid * self.row_stride).min(self.data.len());
        let (top, bottom) = self.data.split_at_mut(at);
        (
            F32ViewMut {
                data: top,
                rows: mid,
                cols: self.cols,
                row_stride: self.row_stride,
            },
            F32ViewMut {
                data: bottom,
                rows: self.rows - mid,
                cols: self.cols,
                row_stride: self.row_stride,
            },
        )
    }
}
