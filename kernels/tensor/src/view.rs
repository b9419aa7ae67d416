use alloc::vec;
use alloc::vec::Vec;
use core::ops::Range;

use crate::TensorError;

/// Where the rows of a row-major `rows × cols` view lie in its buffer: row `i` is the
/// elements `i · row_stride .. i · row_stride + cols`. The part [`MatRef`] and [`MatMut`]
/// share; every layout a view holds has been checked against its buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Layout {
    rows: usize,
    cols: usize,
    row_stride: usize,
}

impl Layout {
    /// A `rows × cols` layout without gaps, for a buffer of exactly `len` elements.
    fn contiguous(len: usize, rows: usize, cols: usize) -> Result<Self, TensorError> {
        let expected = rows
            .checked_mul(cols)
            .ok_or(TensorError::Overflow { tensor: "matrix" })?;
        if len != expected {
            return Err(TensorError::Length {
                tensor: "matrix",
                expected,
                actual: len,
            });
        }
        Ok(Self::dense(rows, cols))
    }

    /// A layout whose rows are `row_stride` apart, for a buffer of at least the elements
    /// it reaches.
    fn strided(
        len: usize,
        rows: usize,
        cols: usize,
        row_stride: usize,
    ) -> Result<Self, TensorError> {
        if rows > 1 && row_stride < cols {
            return Err(TensorError::Invalid {
                param: "row_stride",
                requirement: "at least the number of columns",
            });
        }
        let layout = Self {
            rows,
            cols,
            row_stride,
        };
        let expected = layout.needed_len()?;
        if len < expected {
            return Err(TensorError::Length {
                tensor: "matrix",
                expected,
                actual: len,
            });
        }
        Ok(layout)
    }

    /// The layout of an owned matrix (its length is `rows · cols` by construction).
    fn dense(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            row_stride: cols,
        }
    }

    /// Elements the buffer must hold: up to the end of the last row.
    fn needed_len(&self) -> Result<usize, TensorError> {
        if self.rows == 0 || self.cols == 0 {
            return Ok(0);
        }
        (self.rows - 1)
            .checked_mul(self.row_stride)
            .and_then(|n| n.checked_add(self.cols))
            .ok_or(TensorError::Overflow { tensor: "matrix" })
    }

    /// The buffer range of row `i`.
    #[track_caller]
    fn row(&self, i: usize) -> Range<usize> {
        assert!(i < self.rows, "row {i} of a matrix with {} rows", self.rows);
        if self.cols == 0 {
            return 0..0;
        }
        let start = i * self.row_stride;
        start..start + self.cols
    }

    /// The columns `start .. start + width`: their layout, and the buffer offset they start
    /// at (`None` when the block has no element).
    fn columns(&self, start: usize, width: usize) -> Result<(Self, Option<usize>), TensorError> {
        let end = start
            .checked_add(width)
            .ok_or(TensorError::Overflow { tensor: "matrix" })?;
        fits("cols", end, self.cols)?;
        let layout = Self {
            cols: width,
            ..*self
        };
        let offset = (self.rows > 0 && width > 0).then_some(start);
        Ok((layout, offset))
    }

    /// The rows `start .. start + count`, as [`Layout::columns`].
    fn row_block(&self, start: usize, count: usize) -> Result<(Self, Option<usize>), TensorError> {
        let end = start
            .checked_add(count)
            .ok_or(TensorError::Overflow { tensor: "matrix" })?;
        fits("rows", end, self.rows)?;
        let layout = Self {
            rows: count,
            ..*self
        };
        let offset = (count > 0 && self.cols > 0).then_some(start * self.row_stride);
        Ok((layout, offset))
    }
}

/// A block ending at `end` fits in a dimension of `size`.
fn fits(dim: &'static str, end: usize, size: usize) -> Result<(), TensorError> {
    if end > size {
        return Err(TensorError::Dim {
            tensor: "matrix",
            dim,
            expected: end,
            actual: size,
        });
    }
    Ok(())
}

/// The part of `data` a sub-view starting at `offset` uses (nothing when `None`).
fn from_offset(data: &[f32], offset: Option<usize>) -> &[f32] {
    offset.map_or(&data[..0], |at| &data[at..])
}

/// [`from_offset`], mutably.
fn from_offset_mut(data: &mut [f32], offset: Option<usize>) -> &mut [f32] {
    match offset {
        Some(at) => &mut data[at..],
        None => &mut data[..0],
    }
}

/// What both views have: the two constructors, which check the shape against the buffer,
/// and the shape accessors.
macro_rules! view_basics {
    ($data:ty) => {
        /// A contiguous view: `data.len()` must be exactly `rows * cols`.
        ///
        /// # Errors
        /// [`TensorError::Length`] (named `"matrix"`; rename it with [`TensorError::named`]).
        pub fn new(data: $data, rows: usize, cols: usize) -> Result<Self, TensorError> {
            let layout = Layout::contiguous(data.len(), rows, cols)?;
            Ok(Self { data, layout })
        }

        /// A view whose rows are `row_stride` elements apart.
        ///
        /// # Errors
        /// [`TensorError::Length`] when `data` is too short, [`TensorError::Invalid`] when
        /// `row_stride < cols` with more than one row.
        pub fn with_row_stride(
            data: $data,
            rows: usize,
            cols: usize,
            row_stride: usize,
        ) -> Result<Self, TensorError> {
            let layout = Layout::strided(data.len(), rows, cols, row_stride)?;
            Ok(Self { data, layout })
        }

        /// Number of rows.
        pub fn rows(&self) -> usize {
            self.layout.rows
        }

        /// Number of columns.
        pub fn cols(&self) -> usize {
            self.layout.cols
        }

        /// Distance between the starts of two consecutive rows.
        pub fn row_stride(&self) -> usize {
            self.layout.row_stride
        }
    };
}

/// A borrowed row-major `rows × cols` matrix of `f32`.
///
/// Row `i` starts at `i * row_stride`; `row_stride ≥ cols`, so a block of columns of a wider
/// matrix (one head of a fused projection) is a view too. The shape is checked when the view
/// is made; afterwards every row access is in bounds.
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a> {
    data: &'a [f32],
    layout: Layout,
}

impl<'a> MatRef<'a> {
    view_basics!(&'a [f32]);

    /// Row `i`.
    ///
    /// # Panics
    /// If `i >= self.rows()`.
    #[track_caller]
    pub fn row(&self, i: usize) -> &'a [f32] {
        &self.data[self.layout.row(i)]
    }

    /// All rows, in order.
    pub fn iter_rows(&self) -> impl ExactSizeIterator<Item = &'a [f32]> + 'a {
        let this = *self;
        (0..this.rows()).map(move |i| this.row(i))
    }

    /// The columns `start .. start + width` of every row.
    ///
    /// # Errors
    /// [`TensorError::Dim`] when the block does not fit.
    pub fn columns(&self, start: usize, width: usize) -> Result<MatRef<'a>, TensorError> {
        let (layout, offset) = self.layout.columns(start, width)?;
        Ok(MatRef {
            data: from_offset(self.data, offset),
            layout,
        })
    }

    /// The rows `start .. start + count`.
    ///
    /// # Errors
    /// [`TensorError::Dim`] when the block does not fit.
    pub fn row_block(&self, start: usize, count: usize) -> Result<MatRef<'a>, TensorError> {
        let (layout, offset) = self.layout.row_block(start, count)?;
        Ok(MatRef {
            data: from_offset(self.data, offset),
            layout,
        })
    }

    /// The elements as one slice, when the rows are packed without gaps.
    pub fn as_contiguous(&self) -> Option<&'a [f32]> {
        let Layout {
            rows,
            cols,
            row_stride,
        } = self.layout;
        (row_stride == cols || rows <= 1).then(|| &self.data[..rows * cols])
    }

    /// The underlying buffer, trimmed to the last element the view can reach (for handing
    /// the view to a matmul that takes a slice and a stride).
    pub fn raw_parts(&self) -> (&'a [f32], usize) {
        let len = self.layout.needed_len().unwrap_or(0);
        (&self.data[..len], self.layout.row_stride)
    }

    /// An owned, contiguous copy.
    pub fn to_mat(&self) -> Mat {
        let mut data = Vec::with_capacity(self.rows() * self.cols());
        for row in self.iter_rows() {
            data.extend_from_slice(row);
        }
        Mat {
            data,
            rows: self.rows(),
            cols: self.cols(),
        }
    }
}

/// A mutably borrowed row-major `rows × cols` matrix of `f32`; see [`MatRef`].
#[derive(Debug)]
pub struct MatMut<'a> {
    data: &'a mut [f32],
    layout: Layout,
}

impl<'a> MatMut<'a> {
    view_basics!(&'a mut [f32]);

    /// A shorter-lived mutable view of the same matrix.
    pub fn reborrow(&mut self) -> MatMut<'_> {
        MatMut {
            data: self.data,
            layout: self.layout,
        }
    }

    /// A read-only view of the same matrix.
    pub fn as_ref(&self) -> MatRef<'_> {
        MatRef {
            data: self.data,
            layout: self.layout,
        }
    }

    /// Row `i`.
    ///
    /// # Panics
    /// If `i >= self.rows()`.
    #[track_caller]
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[self.layout.row(i)]
    }

    /// Row `i`, mutably.
    ///
    /// # Panics
    /// If `i >= self.rows()`.
    #[track_caller]
    pub fn row_mut(&mut self, i: usize) -> &mut [f32] {
        &mut self.data[self.layout.row(i)]
    }

    /// The columns `start .. start + width` of every row, mutably.
    ///
    /// # Errors
    /// [`TensorError::Dim`] when the block does not fit.
    pub fn columns_mut(&mut self, start: usize, width: usize) -> Result<MatMut<'_>, TensorError> {
        let (layout, offset) = self.layout.columns(start, width)?;
        Ok(MatMut {
            data: from_offset_mut(self.data, offset),
            layout,
        })
    }

    /// The rows `start .. start + count`, mutably.
    ///
    /// # Errors
    /// [`TensorError::Dim`] when the block does not fit.
    pub fn row_block_mut(&mut self, start: usize, count: usize) -> Result<MatMut<'_>, TensorError> {
        let (layout, offset) = self.layout.row_block(start, count)?;
        Ok(MatMut {
            data: from_offset_mut(self.data, offset),
            layout,
        })
    }

    /// Splits the rows into `[0, mid)` and `[mid, rows)`, for handing to two threads.
    ///
    /// # Panics
    /// If `mid > self.rows()`.
    #[track_caller]
    pub fn split_rows_at(self, mid: usize) -> (MatMut<'a>, MatMut<'a>) {
        let Layout {
            rows, row_stride, ..
        } = self.layout;
        assert!(
            mid <= rows,
            "split at row {mid} of a matrix with {rows} rows"
        );
        let cut = (mid * row_stride).min(self.data.len());
        let (top, bottom) = self.data.split_at_mut(cut);
        let top = MatMut {
            data: top,
            layout: Layout {
                rows: mid,
                ..self.layout
            },
        };
        let bottom = MatMut {
            data: bottom,
            layout: Layout {
                rows: rows - mid,
                ..self.layout
            },
        };
        (top, bottom)
    }

    /// Sets every element of the view to `value`.
    pub fn fill(&mut self, value: f32) {
        for i in 0..self.rows() {
            self.row_mut(i).fill(value);
        }
    }

    /// Copies `src` (same shape) into the view.
    ///
    /// # Errors
    /// [`TensorError::Dim`] when the shapes differ.
    pub fn copy_from(&mut self, src: MatRef<'_>) -> Result<(), TensorError> {
        TensorError::check_dim("source", "rows", self.rows(), src.rows())?;
        TensorError::check_dim("source", "cols", self.cols(), src.cols())?;
        for i in 0..self.rows() {
            self.row_mut(i).copy_from_slice(src.row(i));
        }
        Ok(())
    }

    /// The underlying buffer trimmed to what the view can reach, and the row stride.
    pub fn raw_parts_mut(&mut self) -> (&mut [f32], usize) {
        let len = self.layout.needed_len().unwrap_or(0);
        (&mut self.data[..len], self.layout.row_stride)
    }
}

/// An owned, contiguous row-major matrix.
#[derive(Clone, Debug, PartialEq)]
pub struct Mat {
    data: Vec<f32>,
    rows: usize,
    cols: usize,
}

impl Mat {
    /// A `rows × cols` matrix of zeros.
    ///
    /// # Panics
    /// If `rows * cols` overflows `usize`.
    #[track_caller]
    pub fn zeros(rows: usize, cols: usize) -> Self {
        let len = rows
            .checked_mul(cols)
            .expect("matrix element count overflows usize");
        Self {
            data: vec![0.0; len],
            rows,
            cols,
        }
    }

    /// A `rows × cols` matrix of deterministic values in `[−0.5, 0.5)`, row-major, from a
    /// 32-bit linear congruential generator (Numerical Recipes' constants) started at `seed`:
    /// the same matrix on every machine, for tests, examples and benchmarks.
    ///
    /// # Panics
    /// If `rows * cols` overflows `usize`.
    #[track_caller]
    pub fn pseudo_random(rows: usize, cols: usize, seed: u32) -> Self {
        let mut m = Self::zeros(rows, cols);
        let mut state = seed;
        for v in &mut m.data {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            *v = (state >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
        }
        m
    }

    /// Takes ownership of a row-major buffer.
    ///
    /// # Errors
    /// [`TensorError::Length`] when `data.len() != rows * cols`.
    pub fn from_vec(data: Vec<f32>, rows: usize, cols: usize) -> Result<Self, TensorError> {
        Layout::contiguous(data.len(), rows, cols)?;
        Ok(Self { data, rows, cols })
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The elements, row-major.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// The elements, row-major, mutably.
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// The buffer.
    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }

    /// Row `i`.
    ///
    /// # Panics
    /// If `i >= self.rows()`.
    #[track_caller]
    pub fn row(&self, i: usize) -> &[f32] {
        self.as_ref().row(i)
    }

    /// Row `i`, mutably.
    ///
    /// # Panics
    /// If `i >= self.rows()`.
    #[track_caller]
    pub fn row_mut(&mut self, i: usize) -> &mut [f32] {
        let range = Layout::dense(self.rows, self.cols).row(i);
        &mut self.data[range]
    }

    /// A read-only view.
    pub fn as_ref(&self) -> MatRef<'_> {
        MatRef {
            data: &self.data,
            layout: Layout::dense(self.rows, self.cols),
        }
    }

    /// A mutable view.
    pub fn as_mut(&mut self) -> MatMut<'_> {
        MatMut {
            data: &mut self.data,
            layout: Layout::dense(self.rows, self.cols),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_block_views_the_right_elements() {
        let data: Vec<f32> = (0..12).map(|i| i as f32).collect();
        let m = MatRef::new(&data, 3, 4).unwrap();
        let c = m.columns(1, 2).unwrap();
        assert_eq!(c.row(0), &[1.0, 2.0]);
        assert_eq!(c.row(2), &[9.0, 10.0]);
        assert!(c.as_contiguous().is_none());
        assert!(m.columns(3, 2).is_err());
        assert_eq!(m.row_block(1, 2).unwrap().row(1), &[8.0, 9.0, 10.0, 11.0]);
    }

    #[test]
    fn shapes_are_checked_at_construction() {
        let data = [0.0f32; 5];
        assert_eq!(
            MatRef::new(&data, 2, 3).unwrap_err(),
            TensorError::Length {
                tensor: "matrix",
                expected: 6,
                actual: 5
            }
        );
        assert!(MatRef::with_row_stride(&data, 2, 2, 3).is_ok());
        assert!(MatRef::with_row_stride(&data, 2, 3, 2).is_err());
        assert!(MatRef::new(&data, usize::MAX, 2).is_err());
    }

    #[test]
    fn zero_width_blocks_have_empty_rows() {
        let mut data = [1.0f32; 6];
        let m = MatRef::new(&data, 3, 2).unwrap();
        let empty = m.columns(2, 0).unwrap();
        assert!(empty.iter_rows().all(<[f32]>::is_empty));
        let mut mm = MatMut::new(&mut data, 3, 2).unwrap();
        let mut e = mm.columns_mut(1, 0).unwrap();
        e.fill(5.0);
        assert!(e.row_mut(2).is_empty());
        assert_eq!(data, [1.0; 6]);
    }
}
