use alloc::format;
use alloc::vec::Vec;

use unicorrn_nn::{ForwardError, Linear, WeightPath, scratch_mat};
use unicorrn_tensor::{MatMut, Par};

use crate::Image;

/// `Conv2d(3, dim, kernel p, stride p)` as one matmul: each `p × p` patch is gathered into a
/// row in the weight's `(in, ky, kx)` order, and the `(dim, 3, p, p)` weight is read as a
/// `(dim, 3·p·p)` matrix. Tokens are row-major (`t = row · cols + col`).
#[derive(Clone, Debug)]
pub struct PatchEmbed {
    proj: Linear,
    patch: usize,
}

impl PatchEmbed {
    /// Loads `path.proj.weight (dim, 3, p, p)` and `path.proj.bias (dim)`, in the load's
    /// precision.
    pub fn load(path: &WeightPath<'_>, patch: usize, dim: usize) -> Self {
        let proj = path.at("proj");
        // Packed right away by a bf16 load (the same tensor as `param` for f32).
        let weight = proj.param_to_pack("weight", &[dim, 3, patch, patch]);
        let bias = proj.param("bias", &[dim]);
        Self {
            proj: Linear::from_params_at(&proj, weight, Some(bias)),
            patch,
        }
    }

    /// Patch side.
    pub fn patch(&self) -> usize {
        self.patch
    }

    /// Token grid `(rows, cols)` of an image, after checking it tiles into patches and is
    /// landscape (`W ≥ H`), as the official patch embedding requires.
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"image"`) otherwise.
    pub fn grid(&self, image: &Image) -> Result<(usize, usize), ForwardError> {
        let (h, w, p) = (image.height(), image.width(), self.patch);
        if !h.is_multiple_of(p) || !w.is_multiple_of(p) {
            return Err(ForwardError::Input {
                input: "image",
                problem: format!("{h} x {w} is not a multiple of the {p}-pixel patch"),
            });
        }
        if w < h {
            return Err(ForwardError::Input {
                input: "image",
                problem: format!(
                    "{h} x {w} is portrait; the encoder takes landscape images (W >= H)"
                ),
            });
        }
        Ok((h / p, w / p))
    }

    /// Writes the tokens `(rows · cols, dim)` of `image` into `out`; `patches` is scratch.
    ///
    /// # Errors
    /// [`ForwardError`] on a bad image or an `out` of the wrong shape.
    pub fn forward(
        &self,
        image: &Image,
        out: MatMut<'_>,
        patches: &mut Vec<f32>,
        par: Par,
    ) -> Result<(), ForwardError> {
        let (rows, cols) = self.grid(image)?;
        let p = self.patch;
        let width = image.width();
        let mut gathered = scratch_mat(patches, rows * cols, 3 * p * p)?;
        for r in 0..rows {
            for c in 0..cols {
                let dst = gathered.row_mut(r * cols + c);
                for ch in 0..3 {
                    let plane = image.channel(ch);
                    for ky in 0..p {
                        let src = (r * p + ky) * width + c * p;
                        let at = (ch * p + ky) * p;
                        dst[at..at + p].copy_from_slice(&plane[src..src + p]);
                    }
                }
            }
        }
        self.proj.forward(gathered.as_ref(), out, par)?;
        Ok(())
    }

    /// The `(row, col)` position of every token, y first, as the ViT RoPE takes them.
    pub fn positions(rows: usize, cols: usize) -> Vec<[u32; 2]> {
        (0..rows)
            .flat_map(|r| (0..cols).map(move |c| [r as u32, c as u32]))
            .collect()
    }
}
