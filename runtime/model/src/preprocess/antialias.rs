//! The official 2D-3D datasets' image resize: torchvision v2 `Resize(size, BILINEAR)` on the
//! **uint8** image, which antialiases by default and rounds back to uint8
//! (`rgbdscenes.py`, `sevenscenes_hard.py`); the normalisation comes after it.
//!
//! PyTorch computes it in fixed point (`_upsample_bilinear2d_aa` on uint8, the same
//! arithmetic in its AVX2 and generic CPU paths, after Pillow-SIMD): per output pixel a
//! triangle filter stretched by the scale when shrinking, its weights normalised in f64 and
//! then rounded to integers with as many fraction bits as keep the largest weight within
//! 15 bits; one pass along the rows (horizontal) into uint8, then one along the columns,
//! each sum rounded half up and clamped to 0–255. A dimension that keeps its size is not
//! resampled.

use crate::PreprocessError;
use crate::preprocess::image::{PlanarImage, RgbImage, normalize_imagenet_rgb8};

/// One dimension's taps: for every output index its first input index and its integer
/// weights, and the weights' fraction bits.
struct Taps {
    first: Vec<usize>,
    weights: Vec<Vec<i32>>,
    precision: u32,
}

/// The antialiased bilinear taps from `input` to `output` samples (`align_corners` false).
fn taps(input: usize, output: usize) -> Taps {
    let scale = input as f64 / output as f64;
    // The triangle's half-width: 1 input sample, or `scale` of them when shrinking.
    let support = if scale >= 1.0 { scale } else { 1.0 };
    let inv_scale = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
    let mut first = Vec::with_capacity(output);
    let mut float_weights = Vec::with_capacity(output);
    let mut max_weight = 0.0f64;
    for i in 0..output {
        let center = scale * (i as f64 + 0.5);
        // Truncation toward zero, as the reference's int64 casts.
        let lo = ((center - support + 0.5) as i64).max(0);
        let hi = ((center + support + 0.5) as i64).min(input as i64);
        let mut w: Vec<f64> = (lo..hi)
            .map(|j| {
                let x = (j as f64 - center + 0.5) * inv_scale;
                (1.0 - x.abs()).max(0.0)
            })
            .collect();
        let total: f64 = w.iter().sum();
        if total != 0.0 {
            for v in &mut w {
                *v /= total;
                max_weight = max_weight.max(*v);
            }
        }
        first.push(usize::try_from(lo).unwrap_or(0));
        float_weights.push(w);
    }
    // The most fraction bits (up to 22) with the largest weight still within an i16.
    let mut precision = 0u32;
    while precision < 22 {
        let next = (0.5 + max_weight * f64::from(1u32 << (precision + 1))) as i64;
        if next >= 1 << 15 {
            break;
        }
        precision += 1;
    }
    let unit = f64::from(1u32 << precision);
    let weights = float_weights
        .into_iter()
        .map(|w| {
            w.into_iter()
                .map(|v| {
                    // Rounded half away from zero, as the reference rounds them.
                    if v < 0.0 {
                        (-0.5 + v * unit) as i32
                    } else {
                        (0.5 + v * unit) as i32
                    }
                })
                .collect()
        })
        .collect();
    Taps {
        first,
        weights,
        precision,
    }
}

/// One sample: the weighted sum of `values`, rounded half up at `precision` bits and
/// clamped to a byte.
fn sample(values: impl Iterator<Item = u8>, weights: &[i32], precision: u32) -> u8 {
    let rounding = if precision == 0 {
        0
    } else {
        1i64 << (precision - 1)
    };
    let sum: i64 = values
        .zip(weights)
        .map(|(v, &w)| i64::from(v) * i64::from(w))
        .sum::<i64>()
        + rounding;
    // Clamped to 0..=255 first: the cast cannot truncate.
    (sum >> precision).clamp(0, 255) as u8
}

/// `image` (RGB8) resized to `width × height` as torchvision v2's antialiased bilinear
/// `Resize` resizes a uint8 tensor, bit for bit.
///
/// # Errors
/// [`PreprocessError::EmptyImage`] for an image or output size with no pixels;
/// [`PreprocessError::Shape`] when the bytes are not `width · height · 3`.
pub fn resize_antialias_rgb8(
    image: &RgbImage,
    width: usize,
    height: usize,
) -> Result<RgbImage, PreprocessError> {
    if width == 0 || height == 0 || image.width == 0 || image.height == 0 {
        return Err(PreprocessError::EmptyImage);
    }
    let (w0, h0) = (image.width, image.height);
    if image.data.len() != w0 * h0 * 3 {
        return Err(PreprocessError::Shape {
            what: "rgb image",
            expected: Some(w0 * h0 * 3),
            actual: image.data.len(),
        });
    }
    let mut rows = image.data.clone();
    // Along the rows first, as the reference does.
    if width != w0 {
        let t = taps(w0, width);
        let mut out = vec![0u8; h0 * width * 3];
        for y in 0..h0 {
            let row = &rows[y * w0 * 3..(y + 1) * w0 * 3];
            for x in 0..width {
                let (start, w) = (t.first[x], &t.weights[x]);
                for c in 0..3 {
                    let values = (0..w.len()).map(|k| row[(start + k) * 3 + c]);
                    out[(y * width + x) * 3 + c] = sample(values, w, t.precision);
                }
            }
        }
        rows = out;
    }
    if height != h0 {
        let t = taps(h0, height);
        let mut out = vec![0u8; height * width * 3];
        for y in 0..height {
            let (start, w) = (t.first[y], &t.weights[y]);
            for x in 0..width {
                for c in 0..3 {
                    let values = (0..w.len()).map(|k| rows[((start + k) * width + x) * 3 + c]);
                    out[(y * width + x) * 3 + c] = sample(values, w, t.precision);
                }
            }
        }
        rows = out;
    }
    RgbImage::new(width, height, rows)
}

/// The official 2D-3D image pre-processing: [`resize_antialias_rgb8`] to the network size,
/// then `ToDtype(float32, scale=True)` and the ImageNet normalisation.
///
/// # Errors
/// As [`resize_antialias_rgb8`].
pub fn prepare_2d3d_rgb8(
    image: &RgbImage,
    width: usize,
    height: usize,
) -> Result<PlanarImage, PreprocessError> {
    let resized = resize_antialias_rgb8(image, width, height)?;
    normalize_imagenet_rgb8(resized.width, resized.height, &resized.data)
}
