//! The query descriptors that start the decoder (spec §6.2, §6.3).

use alloc::vec::Vec;

use unicorrn_knn::{GaussianKnn, KnnIndex};
use unicorrn_tensor::{FeatureMapRef, MatMut, MatRef, Par, grid_sample_bilinear_border};

use crate::matching::MatchingError;

/// Bilinear, border-clamped sampling of the projected grid `map (height·width, D)` at pixel
/// queries `(x, y)`: `g = 2·(q / (cell·[width, height])) − 1`, then `grid_sample`
/// (`align_corners=False`), so cell `i` is centred on pixel `cell·i + cell/2`.
pub(crate) fn sample_image(
    map: MatRef<'_>,
    height: usize,
    width: usize,
    cell: usize,
    queries: MatRef<'_>,
    out: MatMut<'_>,
) -> Result<(), MatchingError> {
    let map = FeatureMapRef::new(map, height, width)?;
    let extent = [cell as f32 * width as f32, cell as f32 * height as f32];
    let grid: Vec<[f32; 2]> = queries
        .iter_rows()
        .map(|q| {
            [
                2.0 * (q[0] / extent[0]) - 1.0,
                2.0 * (q[1] / extent[1]) - 1.0,
            ]
        })
        .collect();
    grid_sample_bilinear_border(map, &grid, out)?;
    Ok(())
}

/// Gaussian kNN pooling of the projected point features `feat (N, D)` at 3D queries; the
/// neighbour indices (`Q × min(k, N)`, nearest first) go to `indices` when given.
pub(crate) fn sample_points(
    feat: MatRef<'_>,
    coord: MatRef<'_>,
    knn: &GaussianKnn,
    queries: MatRef<'_>,
    out: MatMut<'_>,
    indices: Option<&mut [u32]>,
    par: Par,
) -> Result<(), MatchingError> {
    let index = KnnIndex::new(coord)?;
    knn.pool(&index, feat, queries, out, indices, par)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use alloc::vec;

    use unicorrn_tensor::Mat;

    use super::*;

    #[test]
    fn a_pixel_at_a_cell_centre_reads_that_cell() {
        // 2 × 3 grid, value = cell index; cell (row 1, col 2) is centred on pixel (10, 6)
        // with 4-pixel cells; (0, 0) clamps to cell 0 and the far corner to the last cell.
        let map = Mat::from_vec((0..6).map(|i| i as f32).collect(), 6, 1).unwrap();
        let queries = Mat::from_vec(vec![10.0, 6.0, 0.0, 0.0, 12.0, 8.0, 4.0, 2.0], 4, 2).unwrap();
        let mut out = Mat::zeros(4, 1);
        sample_image(map.as_ref(), 2, 3, 4, queries.as_ref(), out.as_mut()).unwrap();
        // (4, 2): halfway between cells 0 and 1 of row 0.
        assert_eq!(out.data(), &[5.0, 0.0, 5.0, 0.5]);
    }
}
