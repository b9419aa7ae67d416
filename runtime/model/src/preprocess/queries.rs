//! Query scaling between an image's own pixels and the network resolution, with the
//! official code's dtype rules (spec §8.3 step 1, §8.4 step 3).
//!
//! The reference divides an int32 query tensor by a Python float and writes the f32
//! result back into the int32 tensor, so scaled integer queries are truncated toward zero.
//! The Python scale `W1/W` is an f64 that torch casts to f32 before the f32 arithmetic.
//! The one exception: the official cycle mode maps its kept grid queries back with NumPy,
//! an f64 product truncated into int32 ([`upscale_int_queries`]).

use std::vec::Vec;

// The one scale between an image and the network image (`image / network`, f64 rounded to
// f32), shared with the wire format's grid.
use unicorrn_protocol::network_scale as scale;

use super::PreprocessError;

/// Checks every `(x, y)` query lies on the image, edges included: `0 ≤ x ≤ width`,
/// `0 ≤ y ≤ height`, the one rule for pixel queries ([`unicorrn_protocol::pixel_query_inside`],
/// shared with the wire format and the pipelines).
///
/// # Errors
/// [`PreprocessError::QueryOutsideImage`] for the first that does not (NaN included);
/// [`PreprocessError::EmptyImage`] for a zero-sized image.
pub fn check_queries(
    queries: &[[f64; 2]],
    width: usize,
    height: usize,
) -> Result<(), PreprocessError> {
    if width == 0 || height == 0 {
        return Err(PreprocessError::EmptyImage);
    }
    for (index, &[x, y]) in queries.iter().enumerate() {
        if !unicorrn_protocol::pixel_query_inside(x, y, width, height) {
            return Err(PreprocessError::QueryOutsideImage {
                index,
                x,
                y,
                width,
                height,
            });
        }
    }
    Ok(())
}

fn check_int(queries: &[[i32; 2]], width: usize, height: usize) -> Result<(), PreprocessError> {
    let as_f64: Vec<[f64; 2]> = queries
        .iter()
        .map(|&[x, y]| [f64::from(x), f64::from(y)])
        .collect();
    check_queries(&as_f64, width, height)
}

/// Integer queries of a `width × height` image scaled to the `net_w × net_h` network image:
/// `trunc(q / (W1/W))` per axis (§8.3 step 1).
///
/// # Errors
/// [`PreprocessError::QueryOutsideImage`] for a query outside the source image;
/// [`PreprocessError::EmptyImage`] for a zero size.
pub fn downscale_int_queries(
    queries: &[[i32; 2]],
    (width, height): (usize, usize),
    (net_w, net_h): (usize, usize),
) -> Result<Vec<[i32; 2]>, PreprocessError> {
    check_int(queries, width, height)?;
    if net_w == 0 || net_h == 0 {
        return Err(PreprocessError::EmptyImage);
    }
    let (sx, sy) = (scale(width, net_w), scale(height, net_h));
    // Inside the image and divided by a positive scale: the results fit i32, and `as`
    // truncates toward zero exactly as torch's float → int32 copy does.
    Ok(queries
        .iter()
        .map(|&[x, y]| [(x as f32 / sx) as i32, (y as f32 / sy) as i32])
        .collect())
}

/// Integer network-resolution queries scaled back to a `width × height` image:
/// `trunc(q · (W1/W))` per axis, in f64 as the official cycle mode's NumPy computes it
/// ([`unicorrn_protocol::grid_to_image`]; §8.4 step 3).
///
/// # Errors
/// [`PreprocessError::QueryOutsideImage`] for a query outside the network image;
/// [`PreprocessError::EmptyImage`] for a zero size.
pub fn upscale_int_queries(
    queries: &[[i32; 2]],
    (width, height): (usize, usize),
    (net_w, net_h): (usize, usize),
) -> Result<Vec<[i32; 2]>, PreprocessError> {
    check_int(queries, net_w, net_h)?;
    if width == 0 || height == 0 {
        return Err(PreprocessError::EmptyImage);
    }
    let back = unicorrn_protocol::grid_to_image;
    Ok(queries
        .iter()
        .map(|&[x, y]| [back(x, width, net_w), back(y, height, net_h)])
        .collect())
}

/// Sub-pixel queries of a `width × height` image in network pixels: `q / (W1/W)` per axis,
/// in f32 and not rounded (the official code keeps float queries float).
///
/// # Errors
/// [`PreprocessError::QueryOutsideImage`] for a query outside the source image;
/// [`PreprocessError::EmptyImage`] for a zero size.
pub fn downscale_queries(
    queries: &[[f64; 2]],
    (width, height): (usize, usize),
    (net_w, net_h): (usize, usize),
) -> Result<Vec<[f32; 2]>, PreprocessError> {
    check_queries(queries, width, height)?;
    if net_w == 0 || net_h == 0 {
        return Err(PreprocessError::EmptyImage);
    }
    let (sx, sy) = (scale(width, net_w), scale(height, net_h));
    Ok(queries
        .iter()
        .map(|&[x, y]| [x as f32 / sx, y as f32 / sy])
        .collect())
}

/// Float predictions in network pixels scaled to a `width × height` image: `p · (W2/W)`
/// per axis, in f32 (§8.3 step 1 before rounding, §8.4 step 3). Predictions may lie
/// outside the image; they are not checked.
#[must_use]
pub fn upscale_predictions(
    preds: &[[f32; 2]],
    (width, height): (usize, usize),
    (net_w, net_h): (usize, usize),
) -> Vec<[f32; 2]> {
    let (sx, sy) = (scale(width, net_w), scale(height, net_h));
    preds.iter().map(|&[x, y]| [x * sx, y * sy]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downscaling_truncates_toward_zero() {
        // 640×480 → 512×384: scale 1.25 on both axes.
        let q = downscale_int_queries(&[[0, 0], [4, 9], [639, 479]], (640, 480), (512, 384));
        // 4/1.25 = 3.2 → 3, 9/1.25 = 7.2 → 7, 639/1.25 = 511.2 → 511, 479/1.25 = 383.2 → 383.
        assert_eq!(q.unwrap(), vec![[0, 0], [3, 7], [511, 383]]);
    }

    #[test]
    fn upscaling_truncates_and_predictions_do_not() {
        // 400×300 from 512×384: scale 0.78125 on both axes (exact in binary).
        let q = upscale_int_queries(&[[3, 5], [511, 383]], (400, 300), (512, 384)).unwrap();
        // 3·0.78125 = 2.34 → 2, 5·0.78125 = 3.9 → 3, 511·… = 399.2 → 399, 383·… = 299.2 → 299.
        assert_eq!(q, vec![[2, 3], [399, 299]]);
        // The official cycle mode's f64 product: 120 · 400/384 is 125 (124 in f32).
        let q = upscale_int_queries(&[[0, 120], [512, 240]], (640, 400), (512, 384)).unwrap();
        assert_eq!(q, vec![[0, 125], [640, 250]]);
        let p = upscale_predictions(&[[3.0, 5.0]], (400, 300), (512, 384));
        assert_eq!(p, vec![[2.34375, 3.90625]]);
    }

    #[test]
    fn sub_pixel_queries_scale_without_rounding() {
        let q = downscale_queries(&[[0.5, 9.0], [640.0, 480.0]], (640, 480), (512, 384));
        assert_eq!(q.unwrap(), vec![[0.4, 7.2], [512.0, 384.0]]);
        assert!(matches!(
            downscale_queries(&[[0.0, 0.0], [640.5, 0.0]], (640, 480), (512, 384)),
            Err(PreprocessError::QueryOutsideImage { index: 1, .. })
        ));
    }

    #[test]
    fn queries_outside_the_image_are_named() {
        // The right and bottom edges (x = W, y = H) are on the image; one past is not.
        assert!(downscale_int_queries(&[[640, 480]], (640, 480), (512, 384)).is_ok());
        for bad in [[-1, 0], [0, -1], [641, 0], [0, 481]] {
            assert!(matches!(
                downscale_int_queries(&[[1, 1], bad], (640, 480), (512, 384)),
                Err(PreprocessError::QueryOutsideImage { index: 1, .. })
            ));
        }
        assert!(matches!(
            check_queries(&[[f64::NAN, 0.0]], 4, 4),
            Err(PreprocessError::QueryOutsideImage { index: 0, .. })
        ));
        assert_eq!(
            downscale_int_queries(&[], (640, 480), (0, 384)),
            Err(PreprocessError::EmptyImage)
        );
    }
}
