//! The rasteriser of the `--viz` pictures: anti-aliased lines, dots with a rim and pixel
//! blending on an [`RgbImage`], drawn by hand. Every primitive clips to its canvas:
//! coordinates outside it, huge or NaN, draw nothing there and never panic.

use unicorrn_model::RgbImage;

/// Dot radius in pixels for a canvas: visible on large photos, small on thumbnails.
pub(crate) fn dot_radius(canvas: &RgbImage) -> f64 {
    (canvas.width.max(canvas.height) as f64 / 200.0).clamp(2.0, 6.0)
}

/// Blends `colour` with weight `alpha` into pixel `(x, y)`; outside the canvas does nothing.
fn blend(canvas: &mut RgbImage, x: i64, y: i64, colour: [u8; 3], alpha: f64) {
    let (Ok(x), Ok(y)) = (usize::try_from(x), usize::try_from(y)) else {
        return;
    };
    if x >= canvas.width || y >= canvas.height {
        return;
    }
    let at = 3 * (y * canvas.width + x);
    let alpha = alpha.clamp(0.0, 1.0);
    for (p, &c) in canvas.data[at..at + 3].iter_mut().zip(&colour) {
        *p = (f64::from(*p) + alpha * (f64::from(c) - f64::from(*p))).round() as u8;
    }
}

/// Clamps a continuous coordinate into `[lo, hi]` as an integer pixel index (NaN is `None`).
fn pixel_index(v: f64, lo: i64, hi: i64) -> Option<i64> {
    // Clamped into a small range first, so the cast is exact.
    (!v.is_nan()).then(|| (v.floor().clamp(lo as f64, hi as f64)) as i64)
}

/// A filled disc of `radius` around the continuous point `(cx, cy)` with a one-pixel dark
/// rim, so it reads on light and dark images alike.
pub(crate) fn dot(canvas: &mut RgbImage, cx: f64, cy: f64, colour: [u8; 3], radius: f64) {
    if !(cx.is_finite() && cy.is_finite()) {
        return;
    }
    let rim = radius + 1.0;
    let (w, h) = (canvas.width as i64, canvas.height as i64);
    let (Some(x0), Some(x1), Some(y0), Some(y1)) = (
        pixel_index(cx - rim, -1, w),
        pixel_index(cx + rim, -1, w),
        pixel_index(cy - rim, -1, h),
        pixel_index(cy + rim, -1, h),
    ) else {
        return;
    };
    for y in y0.max(0)..=y1.min(h - 1) {
        for x in x0.max(0)..=x1.min(w - 1) {
            // Distance from the pixel's centre.
            let d = (x as f64 + 0.5 - cx).hypot(y as f64 + 0.5 - cy);
            if d <= radius {
                blend(canvas, x, y, colour, 1.0);
            } else if d <= rim {
                blend(canvas, x, y, [0, 0, 0], 0.8);
            }
        }
    }
}

/// Clips the segment `p → q` to the box `[lo, hi]²`-style rectangle (Liang–Barsky);
/// `None` when no part of it is inside or a coordinate is not finite.
fn clip(p: [f64; 2], q: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> Option<([f64; 2], [f64; 2])> {
    if !p.iter().chain(&q).all(|v| v.is_finite()) {
        return None;
    }
    let d = [q[0] - p[0], q[1] - p[1]];
    if !(d[0].is_finite() && d[1].is_finite()) {
        return None;
    }
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for k in 0..2 {
        for (num, den) in [(p[k] - lo[k], -d[k]), (hi[k] - p[k], d[k])] {
            if den == 0.0 {
                if num < 0.0 {
                    return None;
                }
            } else {
                let t = num / den;
                if den < 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
            }
        }
    }
    (t0 <= t1).then(|| {
        let at = |t: f64| [p[0] + t * d[0], p[1] + t * d[1]];
        (at(t0), at(t1))
    })
}

/// An anti-aliased one-pixel line (Wu's method) between two continuous points, clipped to
/// the canvas first so its length is bounded by the canvas size.
pub(crate) fn line(canvas: &mut RgbImage, p: [f64; 2], q: [f64; 2], colour: [u8; 3]) {
    let (w, h) = (canvas.width as f64, canvas.height as f64);
    // Pixel centres at integers: pixel i covers [i - 0.5, i + 0.5) after the shift.
    let shift = |a: [f64; 2]| [a[0] - 0.5, a[1] - 0.5];
    let Some((a, b)) = clip(shift(p), shift(q), [-1.0, -1.0], [w, h]) else {
        return;
    };
    let steep = (b[1] - a[1]).abs() > (b[0] - a[0]).abs();
    // Walk along the major axis `u`; `v` is the minor one.
    let (mut a, mut b) = if steep {
        ([a[1], a[0]], [b[1], b[0]])
    } else {
        (a, b)
    };
    if a[0] > b[0] {
        core::mem::swap(&mut a, &mut b);
    }
    let du = b[0] - a[0];
    let gradient = if du == 0.0 { 0.0 } else { (b[1] - a[1]) / du };
    // Both ends lie within [-1, max(w, h)] after clipping: the casts are exact.
    for u in (a[0].round() as i64)..=(b[0].round() as i64) {
        let v = a[1] + gradient * (u as f64 - a[0]);
        let base = v.floor();
        let frac = v - base;
        let base = base as i64;
        for (v, alpha) in [(base, 1.0 - frac), (base + 1, frac)] {
            if steep {
                blend(canvas, v, u, colour, alpha);
            } else {
                blend(canvas, u, v, colour, alpha);
            }
        }
    }
}

/// Copies `image` into `canvas` with its top-left corner at column `x0`, row 0.
pub(crate) fn paste(canvas: &mut RgbImage, image: &RgbImage, x0: usize) {
    for (y, row) in image.data.chunks_exact(3 * image.width.max(1)).enumerate() {
        let at = 3 * (y * canvas.width + x0);
        canvas.data[at..at + row.len()].copy_from_slice(row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn black(width: usize, height: usize) -> RgbImage {
        RgbImage {
            width,
            height,
            data: vec![0; width * height * 3],
        }
    }

    #[test]
    fn segments_clip_to_the_box_and_vanish_outside_it() {
        let (lo, hi) = ([0.0, 0.0], [10.0, 10.0]);
        assert_eq!(
            clip([-5.0, 5.0], [15.0, 5.0], lo, hi),
            Some(([0.0, 5.0], [10.0, 5.0]))
        );
        assert_eq!(clip([-5.0, -5.0], [-1.0, 20.0], lo, hi), None);
        assert_eq!(clip([f64::NAN, 0.0], [1.0, 1.0], lo, hi), None);
        assert_eq!(clip([-f64::MAX, 0.0], [f64::MAX, 0.0], lo, hi), None);
    }

    #[test]
    fn a_horizontal_line_fills_its_row_and_blends_clamp() {
        let mut c = black(8, 4);
        line(&mut c, [0.5, 1.5], [7.5, 1.5], [200, 100, 50]);
        let row = &c.data[3 * 8..2 * 3 * 8];
        assert!(row.chunks_exact(3).all(|p| p == [200, 100, 50]), "{row:?}");
        assert!(c.data[..3 * 8].iter().all(|&v| v == 0));
        // Outside the canvas and beyond full weight: nothing, and the colour itself.
        blend(&mut c, -1, 0, [255; 3], 1.0);
        blend(&mut c, 8, 0, [255; 3], 1.0);
        blend(&mut c, 0, 0, [255; 3], 7.0);
        assert_eq!(&c.data[..6], &[255, 255, 255, 0, 0, 0]);
    }
}
