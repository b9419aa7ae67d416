use alloc::format;
use alloc::vec::Vec;

use unicorrn_nn::ForwardError;

/// A normalised RGB image, planar `3 × height × width` (PyTorch's `(3, H, W)`), ready for the
/// encoder: `(u8 / 255 − mean) / std` per channel, already resized to the network size.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    data: Vec<f32>,
    height: usize,
    width: usize,
}

impl Image {
    /// Takes a planar buffer. Every value must be finite.
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"image"`) when the length is not `3 · height · width`, the image
    /// is empty, or a value is NaN or infinite.
    pub fn new(data: Vec<f32>, height: usize, width: usize) -> Result<Self, ForwardError> {
        let bad = |problem| ForwardError::Input {
            input: "image",
            problem,
        };
        let expected = height.checked_mul(width).and_then(|n| n.checked_mul(3));
        if expected != Some(data.len()) || data.is_empty() {
            return Err(bad(format!(
                "{} values for a 3 x {height} x {width} image",
                data.len()
            )));
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            let plane = height * width;
            return Err(bad(format!(
                "value at channel {}, row {}, column {} is not finite",
                i / plane,
                (i % plane) / width,
                i % width
            )));
        }
        Ok(Self {
            data,
            height,
            width,
        })
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Channel `c` (0 = R, 1 = G, 2 = B), row-major.
    ///
    /// # Panics
    /// If `c > 2`.
    pub fn channel(&self, c: usize) -> &[f32] {
        let plane = self.height * self.width;
        &self.data[c * plane..(c + 1) * plane]
    }

    /// The planar buffer.
    pub fn data(&self) -> &[f32] {
        &self.data
    }
}
