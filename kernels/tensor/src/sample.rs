//! `torch.nn.functional.grid_sample(mode="bilinear", padding_mode="border",
//! align_corners=False)` of a feature map at a set of points.

use crate::{MatMut, MatRef, TensorError, math};

/// A `height × width` feature map with `channels` per cell, stored token-major: cell
/// `(row, col)` is row `row · width + col` of a `(height·width, channels)` matrix — the
/// layout of the model's upsampled token grids.
#[derive(Clone, Copy, Debug)]
pub struct FeatureMapRef<'a> {
    tokens: MatRef<'a>,
    height: usize,
    width: usize,
}

impl<'a> FeatureMapRef<'a> {
    /// Views `tokens` as a `height × width` grid.
    ///
    /// # Errors
    /// [`TensorError::Dim`] (`"feature map"`) when `tokens.rows() != height · width`;
    /// [`TensorError::Empty`] when the grid has no cell.
    pub fn new(tokens: MatRef<'a>, height: usize, width: usize) -> Result<Self, TensorError> {
        let cells = height.checked_mul(width).ok_or(TensorError::Overflow {
            tensor: "feature map",
        })?;
        if cells == 0 {
            return Err(TensorError::Empty {
                tensor: "feature map",
            });
        }
        TensorError::check_dim("feature map", "rows (height·width)", cells, tokens.rows())?;
        Ok(Self {
            tokens,
            height,
            width,
        })
    }

    /// Grid height (rows).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Grid width (columns).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Channels per cell.
    pub fn channels(&self) -> usize {
        self.tokens.cols()
    }
}

/// `align_corners=False` un-normalisation followed by border clamping:
/// `((g + 1) · size − 1) / 2`, clamped to `[0, size − 1]`.
fn source_index(g: f32, size: usize) -> f32 {
    let s = size as f32;
    (((g + 1.0) * s - 1.0) / 2.0).clamp(0.0, s - 1.0)
}

/// Samples `map` at normalised grid positions `grid[i] = (gx, gy) ∈ [-1, 1]²` (x along the
/// width, as PyTorch), writing one row of `out` per position.
///
/// Cell `i` has its centre at `gx = (2i + 1)/width − 1`; positions outside the map take
/// the border value. The four-neighbour weights are formed exactly as PyTorch's CPU kernel
/// forms them, so results agree to the last few ulps.
///
/// # Errors
/// [`TensorError::Dim`] when `out` is not `(grid.len(), channels)`;
/// [`TensorError::NonFinite`] (`"grid"`) for a NaN or infinite position.
pub fn grid_sample_bilinear_border(
    map: FeatureMapRef<'_>,
    grid: &[[f32; 2]],
    mut out: MatMut<'_>,
) -> Result<(), TensorError> {
    TensorError::check_dim("output", "rows", grid.len(), out.rows())?;
    TensorError::check_dim("output", "cols", map.channels(), out.cols())?;
    if let Some(i) = grid
        .iter()
        .position(|g| !(g[0].is_finite() && g[1].is_finite()))
    {
        return Err(TensorError::NonFinite {
            tensor: "grid",
            index: 2 * i,
        });
    }
    let (h, w) = (map.height, map.width);
    for (i, g) in grid.iter().enumerate() {
        let ix = source_index(g[0], w);
        let iy = source_index(g[1], h);
        let (x0, y0) = (math::floor(ix), math::floor(iy));
        let (x1, y1) = (x0 + 1.0, y0 + 1.0);
        let corners = [
            (x0, y0, (x1 - ix) * (y1 - iy)),
            (x1, y0, (ix - x0) * (y1 - iy)),
            (x0, y1, (x1 - ix) * (iy - y0)),
            (x1, y1, (ix - x0) * (iy - y0)),
        ];
        let row = out.row_mut(i);
        row.fill(0.0);
        for (cx, cy, weight) in corners {
            // After clamping, only the +1 neighbour can fall outside, and then with weight 0.
            let (cx, cy) = (cx as usize, cy as usize);
            if cx < w && cy < h {
                for (o, v) in row.iter_mut().zip(map.tokens.row(cy * w + cx)) {
                    *o += weight * v;
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Mat;

    fn ramp_map(h: usize, w: usize) -> Mat {
        // channel 0 = column index, channel 1 = row index
        let mut m = Mat::zeros(h * w, 2);
        for r in 0..h {
            for c in 0..w {
                m.row_mut(r * w + c).copy_from_slice(&[c as f32, r as f32]);
            }
        }
        m
    }

    #[test]
    fn cell_centres_and_borders() {
        let m = ramp_map(3, 4);
        let map = FeatureMapRef::new(m.as_ref(), 3, 4).unwrap();
        // centre of cell (row 1, col 2), halfway between cols 0 and 1, and far outside.
        let grid = [
            [2.0 * 2.5 / 4.0 - 1.0, 2.0 * 1.5 / 3.0 - 1.0],
            [-0.5, -1.0],
            [5.0, 5.0],
        ];
        let mut out = Mat::zeros(3, 2);
        grid_sample_bilinear_border(map, &grid, out.as_mut()).unwrap();
        assert_eq!(out.row(0), &[2.0, 1.0]);
        assert_eq!(out.row(1), &[0.5, 0.0]);
        assert_eq!(out.row(2), &[3.0, 2.0]);
        assert!(
            grid_sample_bilinear_border(map, &[[f32::NAN, 0.0]], Mat::zeros(1, 2).as_mut())
                .is_err()
        );
    }
}
