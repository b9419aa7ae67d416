//! A model parameter: an immutable f32 tensor that either owns its data or borrows it,
//! zero-copy, from a shared checkpoint buffer (a memory map).

use alloc::sync::Arc;
use alloc::vec::Vec;
use core::fmt;

use unicorrn_tensor::{MatRef, TensorError};

/// Bytes a checkpoint lives in: a memory-mapped file, or a buffer read into memory.
///
/// Contract: `bytes()` returns the same slice (same address, same contents) every time it is
/// called. Parameters borrowed from a storage check their alignment once, at load, and rely on
/// this to view the bytes as `f32` afterwards.
pub trait Storage: Send + Sync {
    /// The whole buffer.
    fn bytes(&self) -> &[u8];

    /// A hint that the bytes `range` will not be read again soon (a bf16 load has packed
    /// the tensor stored there): a memory map may drop those pages from the process's
    /// resident memory, so that converting a checkpoint does not hold all of it at once.
    /// Reading the range later must still return the same bytes. The default does nothing.
    fn release(&self, range: core::ops::Range<usize>) {
        let _ = range;
    }
}

impl Storage for Vec<u8> {
    fn bytes(&self) -> &[u8] {
        self
    }
}

#[derive(Clone)]
enum Data {
    Owned(Arc<[f32]>),
    Borrowed {
        storage: Arc<dyn Storage>,
        offset: usize,
        len: usize,
    },
}

/// An immutable f32 tensor with its shape. Cloning is cheap (reference counted).
#[derive(Clone)]
pub struct Param {
    shape: Vec<usize>,
    data: Data,
}

impl Param {
    /// A parameter owning `data`.
    ///
    /// # Errors
    /// [`TensorError::Length`] when `data.len()` is not the product of `shape`.
    pub fn owned(shape: Vec<usize>, data: Vec<f32>) -> Result<Self, TensorError> {
        let expected = element_count(&shape)?;
        if expected != data.len() {
            return Err(TensorError::Length {
                tensor: "parameter",
                expected,
                actual: data.len(),
            });
        }
        Ok(Self {
            shape,
            data: Data::Owned(data.into()),
        })
    }

    /// A parameter borrowing `len` little-endian f32 values at byte `offset` of `storage`,
    /// without copying. Returns `None` when the bytes are out of range, misaligned for `f32`,
    /// or the platform is big-endian: the caller then copies.
    pub fn borrowed(storage: Arc<dyn Storage>, offset: usize, shape: Vec<usize>) -> Option<Self> {
        let len = element_count(&shape).ok()?;
        let end = offset.checked_add(len.checked_mul(4)?)?;
        let bytes = storage.bytes().get(offset..end)?;
        if cfg!(target_endian = "big") || bytemuck::try_cast_slice::<u8, f32>(bytes).is_err() {
            return None;
        }
        Some(Self {
            shape,
            data: Data::Borrowed {
                storage,
                offset,
                len,
            },
        })
    }

    /// The same tensor, owning its data: a borrowed one is copied out of the checkpoint's
    /// buffer (so that it no longer keeps the buffer alive), an owned one is returned as is.
    #[must_use]
    pub fn detached(self) -> Self {
        match self.data {
            Data::Owned(_) => self,
            Data::Borrowed { .. } => Self {
                data: Data::Owned(self.data().into()),
                shape: self.shape,
            },
        }
    }

    /// Drops the parameter; a borrowed one first tells its storage that its bytes are no
    /// longer needed ([`Storage::release`]: a memory map lets the pages go). For a weight
    /// that was just packed into another form.
    pub fn release(self) {
        if let Data::Borrowed {
            storage,
            offset,
            len,
        } = &self.data
        {
            storage.release(*offset..*offset + *len * 4);
        }
    }

    /// The shape, outermost dimension first.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Whether the data is borrowed from a checkpoint buffer (no copy was made).
    pub fn is_borrowed(&self) -> bool {
        matches!(self.data, Data::Borrowed { .. })
    }

    /// The elements, row-major.
    pub fn data(&self) -> &[f32] {
        match &self.data {
            Data::Owned(v) => v,
            Data::Borrowed {
                storage,
                offset,
                len,
            } => {
                let bytes = &storage.bytes()[*offset..*offset + *len * 4];
                // Alignment and length were checked in `borrowed`, and a `Storage` returns the
                // same bytes on every call.
                bytemuck::try_cast_slice(bytes).expect("checked when the parameter was made")
            }
        }
    }

    /// The tensor as a matrix: rows = first dimension, columns = the product of the others
    /// (a 1-D tensor is one row; a scalar is 1 × 1).
    pub fn mat(&self) -> MatRef<'_> {
        let data = self.data();
        let rows = match self.shape.len() {
            0 | 1 => 1,
            _ => self.shape[0],
        };
        let cols = data.len().checked_div(rows).unwrap_or(0);
        MatRef::new(data, rows, cols).expect("element count is the product of the shape")
    }
}

impl fmt::Debug for Param {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Param")
            .field("shape", &self.shape)
            .field("borrowed", &self.is_borrowed())
            .finish()
    }
}

/// Product of a shape's dimensions (1 for a scalar).
pub(crate) fn element_count(shape: &[usize]) -> Result<usize, TensorError> {
    shape
        .iter()
        .try_fold(1usize, |n, &d| n.checked_mul(d))
        .ok_or(TensorError::Overflow {
            tensor: "parameter",
        })
}
