//! Where queries may lie: one rule per kind of query, in the lowest crate that the wire
//! format's validation, the model's pre-processing and the pipelines all depend on (this
//! one is `no_std` without `alloc`, so every user can afford it).
//!
//! - A **pixel query** `(x, y)` of a `W × H` image is a position on the image:
//!   `0 ≤ x ≤ W` and `0 ≤ y ≤ H`, with x = 0 the left edge of the first pixel and x = W the
//!   right edge of the last (the closed rectangle: the official fixtures query the corner
//!   `(W, H)` of the network image). `-0.0` is `0`; NaN and the infinities are outside.
//!   Integer and sub-pixel queries follow the same rule, whatever form they come in.
//! - A **point query** of a cloud is a position in the cloud's own frame: every coordinate
//!   finite. How far from the cloud it may lie is the pipeline's business (it normalises the
//!   query with the cloud's statistics and refuses what overflows).
//! - A **point-index query** (the grid over a cloud's points) names point `i` of an
//!   `N`-point cloud: `i < N`.
//! - A pixel query **moves between an image and the network image** by one factor per
//!   axis, [`network_scale`]: network pixels are image pixels divided by it, image pixels
//!   network pixels times it, in f32 (the model's pre-processing uses it). The one
//!   exception is the official cycle mode's kept grid queries, mapped back to the image in
//!   f64 by NumPy: [`grid_to_image`] (the model's `upscale_int_queries` and the server's
//!   network grid both use it).

/// Whether the pixel query `(x, y)` lies on a `width × height` image, edges included:
/// `0 ≤ x ≤ width` and `0 ≤ y ≤ height` (NaN is outside, `-0.0` inside).
///
/// The comparison is made in f64, where every f32 and every image size up to 2⁵³ is exact,
/// so an f32 wire query and the same query read from a file get the same answer.
#[must_use]
pub fn pixel_query_inside(x: f64, y: f64, width: usize, height: usize) -> bool {
    // `as f64` is exact for any size an image can have (below 2⁵³).
    (0.0..=width as f64).contains(&x) && (0.0..=height as f64).contains(&y)
}

/// Whether a point query (a position in a cloud's own frame) is usable: every coordinate
/// finite.
#[must_use]
pub fn point_query_valid(p: &[f32]) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// Whether point index `index` names a point of a cloud of `points` points.
#[must_use]
pub fn point_index_inside(index: usize, points: usize) -> bool {
    index < points
}

/// A query of the integer grid on the network image, mapped back onto an `image`-pixel
/// axis as the official cycle mode does it (`cycle_uniform_grid_inference`): the int32
/// query array times the Python float `image / network` is a NumPy f64 product, truncated
/// toward zero when it is written back into the int32 array. (An f32 product is one pixel
/// off where `q · image / network` lands near an integer: 120 · 400/384 is 125, not 124.)
#[must_use]
pub fn grid_to_image(q: i32, image: usize, network: usize) -> i32 {
    // Both sizes are exact in f64; for 0 ≤ q ≤ network the product is at most `image`.
    (f64::from(q) * (image as f64 / network as f64)) as i32
}

/// The factor of one axis between an `image`-pixel side and the `network`-pixel side it is
/// resized to, `image / network`, as the official code computes it: a Python float (f64)
/// that torch casts to f32 before the f32 arithmetic.
#[must_use]
pub fn network_scale(image: usize, network: usize) -> f32 {
    // `as f64` is exact for any size an image can have (below 2⁵³).
    (image as f64 / network as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_boundaries() {
        let (w, h) = (640, 480);
        assert!(pixel_query_inside(0.0, 0.0, w, h));
        assert!(pixel_query_inside(-0.0, -0.0, w, h));
        let below = f64::from_bits(640f64.to_bits() - 1);
        assert!(pixel_query_inside(below, 479.5, w, h));
        // The right and bottom edges are on the image; the next value past them is not.
        assert!(pixel_query_inside(640.0, 480.0, w, h));
        let above = f64::from_bits(640f64.to_bits() + 1);
        assert!(!pixel_query_inside(above, 0.0, w, h));
        assert!(!pixel_query_inside(0.0, 480.5, w, h));
        assert!(!pixel_query_inside(-f64::MIN_POSITIVE, 0.0, w, h));
        assert!(!pixel_query_inside(f64::NAN, 0.0, w, h));
        assert!(!pixel_query_inside(0.0, f64::NAN, w, h));
        assert!(!pixel_query_inside(f64::INFINITY, 0.0, w, h));
        assert!(!pixel_query_inside(f64::NEG_INFINITY, 0.0, w, h));
        // The f32 just above W (as the wire carries it) is outside too.
        let above32 = f32::from_bits(640f32.to_bits() + 1);
        assert!(!pixel_query_inside(f64::from(above32), 0.0, w, h));
    }

    #[test]
    fn the_network_scale_is_the_f64_ratio_rounded_to_f32() {
        assert_eq!(network_scale(640, 512), 1.25);
        assert_eq!(network_scale(400, 512), 0.781_25);
        // 1/3 rounded once, from f64, not computed in f32.
        assert_eq!(network_scale(1, 3), (1.0f64 / 3.0) as f32);
        assert_eq!(network_scale(0, 512), 0.0);
    }

    #[test]
    fn grid_queries_map_back_in_f64_as_numpy_does() {
        // (image height, grid y, the official value, the f32 product's value) for a
        // 384-pixel-high network image, computed with Python floats (NumPy's f64): every
        // sixth of the 95 grid points (step 8) where the two disagree for heights up to
        // 4000, and the example of issue 17.
        let official = [
            (400, 120, 125, 124),
            (112, 216, 63, 62),
            (400, 216, 225, 224),
            (784, 216, 440, 441),
            (832, 216, 467, 468),
            (1552, 216, 873, 872),
            (1592, 240, 994, 995),
            (1616, 240, 1009, 1010),
            (1744, 216, 981, 980),
            (3088, 216, 1736, 1737),
            (3128, 240, 1955, 1954),
            (3152, 240, 1970, 1969),
            (3200, 120, 1000, 999),
            (3232, 216, 1817, 1818),
            (3272, 240, 2045, 2044),
            (3392, 216, 1908, 1907),
            (3536, 216, 1989, 1988),
        ];
        let in_f32 = |q: i32, h: usize| (q as f32 * network_scale(h, 384)) as i32;
        for (h, q, want, f32_value) in official {
            assert_eq!(grid_to_image(q, h, 384), want, "height {h}, y {q}");
            assert_eq!(in_f32(q, h), f32_value, "height {h}, y {q} in f32");
        }
        // The sweep: over every height up to 4000 the two rules part exactly 95 times.
        let parted = (1..=4000)
            .flat_map(|h| (0..384).step_by(8).map(move |q| (h, q)))
            .filter(|&(h, q)| grid_to_image(q, h, 384) != in_f32(q, h))
            .count();
        assert_eq!(parted, 95);
        assert_eq!(grid_to_image(384, 4000, 384), 4000);
        assert_eq!(grid_to_image(0, 7, 384), 0);
    }

    #[test]
    fn point_rules() {
        assert!(point_query_valid(&[0.0, -1e30, 3.0e38]));
        assert!(!point_query_valid(&[0.0, f32::NAN, 0.0]));
        assert!(!point_query_valid(&[f32::INFINITY, 0.0, 0.0]));
        assert!(point_index_inside(0, 1));
        assert!(!point_index_inside(1, 1));
        assert!(!point_index_inside(0, 0));
    }
}
