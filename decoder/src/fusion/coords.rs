//! The normalised cell-centre map of an image token grid (`cartesian_img_coord(h, w,
//! patch_size = s, norm = True)`, spec §4.2).

use alloc::vec::Vec;

/// Entry `j · width + i` is `((i·s + s/2) / (width·s), (j·s + s/2) / (height·s))`: the
/// `(x, y)` centre of cell `(row j, column i)` normalised to `(0, 1)`, computed in f32 in the
/// reference's order. `s = 16` gives the fusion's image positions, `s = 4` the decoder's
/// memory positions on the upsampled grid.
pub fn cell_centres(height: usize, width: usize, cell: usize) -> Vec<[f32; 2]> {
    let s = cell as f32;
    let axis = |n: usize| -> Vec<f32> {
        let norm = (n * cell) as f32;
        (0..n).map(|i| (i as f32 * s + s / 2.0) / norm).collect()
    };
    let (xs, ys) = (axis(width), axis(height));
    ys.iter()
        .flat_map(|&y| xs.iter().map(move |&x| [x, y]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centres_are_x_first_and_row_major() {
        // 2 rows × 3 columns of 16-pixel cells: x = (8, 24, 40) / 48, y = (8, 24) / 32.
        let m = cell_centres(2, 3, 16);
        assert_eq!(m.len(), 6);
        assert_eq!(m[0], [8.0 / 48.0, 0.25]);
        assert_eq!(m[2], [40.0 / 48.0, 0.25]);
        assert_eq!(m[3], [8.0 / 48.0, 0.75]);
        assert!(cell_centres(0, 3, 16).is_empty());
    }
}
