use crate::Bf16Error;

/// The shape of a row-major view: row `i` is the elements `i · row_stride .. i · row_stride +
/// cols` of its buffer. Checked against the buffer when the view is made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Shape {
    rows: usize,
    cols: usize,
    row_stride: usize,
}

impl Shape {
    /// Checks the shape against a buffer of `len` elements: it must hold every row, exactly
    /// when `exact` (a contiguous view).
    fn checked(len: usize, shape: Self, exact: bool) -> Result<Self, Bf16Error> {
        let Self {
            rows,
            cols,
            row_stride,
        } = shape;
        if rows > 1 && row_stride < cols {
            return Err(Bf16Error::Stride {
                tensor: "matrix",
                stride: row_stride,
                cols,
            });
        }
        let overflow = Bf16Error::Overflow { tensor: "matrix" };
        let expected = if exact {
            rows.checked_mul(cols).ok_or(overflow)?
        } else if rows == 0 || cols == 0 {
            0
        } else {
            (rows - 1)
                .checked_mul(row_stride)
                .and_then(|n| n.checked_add(cols))
                .ok_or(overflow)?
        };
        if len < expected || (exact && len != expected) {
            return Err(Bf16Error::Length {
                tensor: "matrix",
                expected,
                actual: len,
            });
        }
        Ok(shape)
    }

    /// The buffer range of row `i`, or `None` past the last row.
    fn row(&self, i: usize) -> Option<core::ops::Range<usize>> {
        (i < self.rows).then(|| i * self.row_stride..i * self.row_stride + self.cols)
    }

    /// Rows `..mid` and rows `mid..` (`mid` clamped), and the buffer offset of the second.
    fn split(&self, mid: usize) -> (Self, Self, usize) {
        let mid = mid.min(self.rows);
        let top = Self { rows: mid, ..*self };
        let bottom = Self {
            rows: self.rows - mid,
            ..*self
        };
        (top, bottom, mid * self.row_stride)
    }
}

/// What both views have: the two constructors and the read accessors.
macro_rules! view_basics {
    ($data:ty) => {
        /// A contiguous view: `data.len()` must be exactly `rows * cols`.
        ///
        /// # Errors
        /// [`Bf16Error::Length`] or [`Bf16Error::Overflow`] (named `"matrix"`; rename it with
        /// [`Bf16Error::named`]).
        pub fn new(data: $data, rows: usize, cols: usize) -> Result<Self, Bf16Error> {
            let shape = Shape {
                rows,
                cols,
                row_stride: cols,
            };
            let shape = Shape::checked(data.len(), shape, true)?;
            Ok(Self { data, shape })
        }

        /// A view whose rows are `row_stride` elements apart; `data` may be longer than the
        /// view needs.
        ///
        /// # Errors
        /// [`Bf16Error::Stride`] when `row_stride < cols` with more than one row,
        /// [`Bf16Error::Length`] when `data` is too short, [`Bf16Error::Overflow`].
        pub fn with_row_stride(
            data: $data,
            rows: usize,
            cols: usize,
            row_stride: usize,
        ) -> Result<Self, Bf16Error> {
            let shape = Shape {
                rows,
                cols,
                row_stride,
            };
            let shape = Shape::checked(data.len(), shape, false)?;
            Ok(Self { data, shape })
        }

        /// Number of rows.
        #[must_use]
        pub fn rows(&self) -> usize {
            self.shape.rows
        }

        /// Number of columns.
        #[must_use]
        pub fn cols(&self) -> usize {
            self.shape.cols
        }

        /// Distance between the starts of two consecutive rows.
        #[must_use]
        pub fn row_stride(&self) -> usize {
            self.shape.row_stride
        }

        /// Row `i` (`cols` elements), or `None` past the last row.
        #[must_use]
        pub fn row(&self, i: usize) -> Option<&[f32]> {
            self.data.get(self.shape.row(i)?)
        }
    };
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
    shape: Shape,
}

impl<'a> F32View<'a> {
    view_basics!(&'a [f32]);

    /// Rows `start..start + len` (clamped to the view).
    #[cfg_attr(
        not(feature = "std"),
        allow(
            dead_code,
            reason = "used by the SIMD backends and the thread split (std only)"
        )
    )]
    pub(crate) fn sub_rows(&self, start: usize, len: usize) -> F32View<'a> {
        let (_, from_start, offset) = self.shape.split(start);
        let (rows, _, _) = from_start.split(len);
        let data = if rows.rows == 0 {
            &self.data[..0]
        } else {
            &self.data[offset..]
        };
        F32View { data, shape: rows }
    }
}

/// A mutably borrowed row-major `rows × cols` matrix of `f32`, the `out` of
/// [`linear_bf16`]; rows are `row_stride` elements apart, as in [`F32View`].
///
/// [`linear_bf16`]: crate::linear_bf16
#[derive(Debug)]
pub struct F32ViewMut<'a> {
    data: &'a mut [f32],
    shape: Shape,
}

impl<'a> F32ViewMut<'a> {
    view_basics!(&'a mut [f32]);

    /// Row `i`, mutably, or `None` past the last row.
    pub fn row_mut(&mut self, i: usize) -> Option<&mut [f32]> {
        self.data.get_mut(self.shape.row(i)?)
    }

    /// A shorter-lived view of the same matrix.
    pub fn reborrow(&mut self) -> F32ViewMut<'_> {
        F32ViewMut {
            data: self.data,
            shape: self.shape,
        }
    }

    /// The buffer from the first element of the view on and its row stride, for kernels
    /// that address several rows at once (AMX tile stores).
    #[cfg_attr(
        not(all(feature = "std", target_arch = "x86_64")),
        allow(dead_code, reason = "used by the x86-64 SIMD backends only")
    )]
    pub(crate) fn raw(&mut self) -> (&mut [f32], usize) {
        (self.data, self.shape.row_stride)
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
        let (top, bottom, offset) = self.shape.split(mid);
        let (upper, lower) = self.data.split_at_mut(offset.min(self.data.len()));
        (
            F32ViewMut {
                data: upper,
                shape: top,
            },
            F32ViewMut {
                data: lower,
                shape: bottom,
            },
        )
    }
}
