//! Pictures of matches (`--viz`), drawn by hand on [`RgbImage`]s and written as PNG or PLY:
//!
//! * image ↔ image: [`side_by_side`], the two images next to each other with a line per
//!   match, coloured by confidence ([`colour_for_confidence`], a viridis ramp);
//! * image ↔ cloud: [`matches_on_image`], a dot on each matched pixel coloured by *where* in
//!   the cloud it matched ([`colour_for_xyz`]); [`points_on_image`] draws any dots;
//! * cloud ↔ cloud: [`coloured_ply`], both clouds and an edge per match;
//! * `unicorrn_model::write_png` saves a picture; the PLY's bytes come from
//!   `unicorrn_model::write_coloured_ply`.
//!
//! The lines and dots are drawn by the private `raster` module, which clips every one to
//! its canvas: coordinates outside it, huge or NaN, draw nothing there and never panic.

use core::fmt;

use unicorrn_model::{PreprocessError, RgbImage, write_coloured_ply};
use unicorrn_pipeline::{Coords, MatchSet};

use crate::output::{OutputError, check_lengths};
use crate::raster::{dot, dot_radius, line, paste};

/// A picture that could not be drawn or written.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum VizError {
    /// The match set's columns disagree in length.
    Set(OutputError),
    /// An image whose `data` is not `width · height · 3` bytes.
    Image {
        /// Which image.
        what: &'static str,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// Bytes it holds.
        bytes: usize,
    },
    /// A side that must be pixels holds points.
    NotPixels {
        /// `"query"` or `"match"`.
        side: &'static str,
    },
    /// A side that must be points holds pixels.
    NotPoints {
        /// `"query"` or `"match"`.
        side: &'static str,
    },
    /// [`matches_on_image`] needs one pixel side and one point side.
    NotImageAndCloud,
    /// Dots and colours disagree in number.
    ColourCount {
        /// Dots given.
        points: usize,
        /// Colours given.
        colours: usize,
    },
    /// A canvas or PLY too large to address.
    TooLarge {
        /// What overflowed.
        what: &'static str,
    },
    /// The picture's file format refused it (`unicorrn_model`'s writers).
    Format(PreprocessError),
}

impl fmt::Display for VizError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Set(e) => write!(f, "{e}"),
            Self::Image {
                what,
                width,
                height,
                bytes,
            } => write!(
                f,
                "{what}: {bytes} bytes where a {width}×{height} RGB image needs {}",
                width.saturating_mul(*height).saturating_mul(3)
            ),
            Self::NotPixels { side } => write!(f, "the {side} side holds points, not pixels"),
            Self::NotPoints { side } => write!(f, "the {side} side holds pixels, not points"),
            Self::NotImageAndCloud => {
                write!(
                    f,
                    "drawing matches on an image needs one image side and one cloud side"
                )
            }
            Self::ColourCount { points, colours } => {
                write!(f, "{points} dots but {colours} colours")
            }
            Self::TooLarge { what } => write!(f, "{what} is too large"),
            Self::Format(e) => write!(f, "{e}"),
        }
    }
}

impl core::error::Error for VizError {}

impl From<OutputError> for VizError {
    fn from(e: OutputError) -> Self {
        Self::Set(e)
    }
}

/// Grey for a confidence or position that is NaN.
const GREY: [u8; 3] = [128, 128, 128];

/// Viridis at nine even stops (matplotlib's): dark purple → teal → yellow. Perceptually
/// uniform and readable by colour-blind viewers.
const VIRIDIS: [[u8; 3]; 9] = [
    [0x44, 0x01, 0x54],
    [0x47, 0x2c, 0x7a],
    [0x3b, 0x51, 0x8b],
    [0x2c, 0x71, 0x8e],
    [0x21, 0x90, 0x8d],
    [0x27, 0xad, 0x81],
    [0x5c, 0xc8, 0x63],
    [0xaa, 0xdc, 0x32],
    [0xfd, 0xe7, 0x25],
];

/// Linear interpolation of the viridis stops at `t ∈ [0, 1]`.
fn viridis(t: f64) -> [u8; 3] {
    let s = t.clamp(0.0, 1.0) * (VIRIDIS.len() - 1) as f64;
    // `s` is in [0, 8]: the casts are exact.
    let i = (s.floor() as usize).min(VIRIDIS.len() - 2);
    let f = s - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    core::array::from_fn(|k| {
        (f64::from(a[k]) + f * (f64::from(b[k]) - f64::from(a[k]))).round() as u8
    })
}

/// Colour of confidence `c` on a viridis ramp over `[lo, hi]`: dark purple at `lo` and below,
/// yellow at `hi` and above. NaN is grey; when `hi ≤ lo` (one value, or no range) every
/// finite confidence is the top colour.
pub fn colour_for_confidence(c: f32, lo: f32, hi: f32) -> [u8; 3] {
    if c.is_nan() {
        return GREY;
    }
    // In f64, so `hi - lo` cannot overflow.
    let (c, lo, hi) = (f64::from(c), f64::from(lo), f64::from(hi));
    let t = if hi > lo { (c - lo) / (hi - lo) } else { 1.0 };
    viridis(if t.is_nan() { 1.0 } else { t })
}

/// The darkest channel value of [`colour_for_xyz`]: the box's low corner stays visible as a
/// dark grey on a dark image rather than vanishing into black.
const POSITION_FLOOR: f64 = 40.0;

/// Colour of position `p` in the box `[lo, hi]`: red grows with x, green with y, blue with
/// z (each from 40 to 255), so nearby points share a colour and a picture shows *which
/// part* of a cloud each pixel matched. Coordinates outside the box clamp to its faces; a
/// flat axis is half-way on that channel; any NaN coordinate is grey.
pub fn colour_for_xyz(p: [f64; 3], lo: [f64; 3], hi: [f64; 3]) -> [u8; 3] {
    if p.iter().any(|v| v.is_nan()) {
        return GREY;
    }
    core::array::from_fn(|k| {
        let t = if hi[k] > lo[k] {
            (p[k] - lo[k]) / (hi[k] - lo[k])
        } else {
            0.5
        };
        let t = if t.is_nan() { 0.5 } else { t.clamp(0.0, 1.0) };
        (POSITION_FLOOR + t * (255.0 - POSITION_FLOOR)).round() as u8
    })
}

/// Refuses an image whose buffer does not match its size.
fn check_image(what: &'static str, image: &RgbImage) -> Result<(), VizError> {
    let need = image
        .width
        .checked_mul(image.height)
        .and_then(|n| n.checked_mul(3));
    if need == Some(image.data.len()) {
        Ok(())
    } else {
        Err(VizError::Image {
            what,
            width: image.width,
            height: image.height,
            bytes: image.data.len(),
        })
    }
}

/// The smallest and largest finite confidence (`(0, 0)` when there is none).
fn confidence_range(confidence: &[f32]) -> (f32, f32) {
    let finite = confidence.iter().copied().filter(|c| c.is_finite());
    let lo = finite.clone().reduce(f32::min);
    let hi = finite.reduce(f32::max);
    (lo.unwrap_or(0.0), hi.unwrap_or(0.0))
}

/// Up to `max` indices of `0..n`, evenly spaced, in order of rising confidence (NaN
/// first), so the best matches are drawn last, on top.
fn drawing_order(confidence: &[f32], max: usize) -> Vec<usize> {
    let n = confidence.len();
    let mut picked: Vec<usize> = if n <= max {
        (0..n).collect()
    } else {
        // k · n / max < n for k < max; in u128 so the product cannot overflow.
        (0..max)
            .map(|k| (k as u128 * n as u128 / max as u128) as usize)
            .collect()
    };
    let key = |i: &usize| {
        let c = confidence[*i];
        if c.is_nan() { f32::NEG_INFINITY } else { c }
    };
    picked.sort_by(|a, b| key(a).total_cmp(&key(b)));
    picked
}

/// A blank (black) canvas, or [`VizError::TooLarge`].
fn canvas(width: usize, height: usize) -> Result<RgbImage, VizError> {
    let bytes = width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(3))
        .ok_or(VizError::TooLarge { what: "the canvas" })?;
    Ok(RgbImage {
        width,
        height,
        data: vec![0; bytes],
    })
}

/// Image ↔ image: `a` left of `b` on one canvas (the shorter padded black below), a line
/// from each query in `a` to its match in `b`, dots at both ends, coloured by confidence over
/// the set's range and drawn lowest-confidence first so the best are on top. More than
/// `max_lines` matches are subsampled evenly.
///
/// # Errors
/// [`VizError`] when an image's buffer does not match its size, a side is not pixels, or
/// the set's columns disagree.
pub fn side_by_side(
    a: &RgbImage,
    b: &RgbImage,
    set: &MatchSet,
    max_lines: usize,
) -> Result<RgbImage, VizError> {
    check_image("the left image", a)?;
    check_image("the right image", b)?;
    check_lengths(set)?;
    let Coords::Pixels(queries) = &set.queries else {
        return Err(VizError::NotPixels { side: "query" });
    };
    let Coords::Pixels(matches) = &set.matches else {
        return Err(VizError::NotPixels { side: "match" });
    };
    let width = a
        .width
        .checked_add(b.width)
        .ok_or(VizError::TooLarge { what: "the canvas" })?;
    let mut out = canvas(width, a.height.max(b.height))?;
    paste(&mut out, a, 0);
    paste(&mut out, b, a.width);
    let (lo, hi) = confidence_range(&set.confidence);
    let radius = dot_radius(&out);
    let offset = a.width as f64;
    for i in drawing_order(&set.confidence, max_lines) {
        let colour = colour_for_confidence(set.confidence[i], lo, hi);
        let p = queries[i];
        let q = [matches[i][0] + offset, matches[i][1]];
        line(&mut out, p, q, colour);
        dot(&mut out, p[0], p[1], colour, radius);
        dot(&mut out, q[0], q[1], colour, radius);
    }
    Ok(out)
}

/// `image` with a dot of `colours[i]` at each continuous pixel `pixels[i]`, in order (later
/// dots on top).
///
/// # Errors
/// [`VizError::Image`] for a bad buffer, [`VizError::ColourCount`] when the lists disagree.
pub fn points_on_image(
    image: &RgbImage,
    pixels: &[[f64; 2]],
    colours: &[[u8; 3]],
) -> Result<RgbImage, VizError> {
    check_image("the image", image)?;
    if pixels.len() != colours.len() {
        return Err(VizError::ColourCount {
            points: pixels.len(),
            colours: colours.len(),
        });
    }
    let mut out = image.clone();
    let radius = dot_radius(&out);
    for (p, &c) in pixels.iter().zip(colours) {
        dot(&mut out, p[0], p[1], c, radius);
    }
    Ok(out)
}

/// The per-axis bounds of the finite points (`None` when there are none).
fn bounds(points: &[[f64; 3]]) -> Option<([f64; 3], [f64; 3])> {
    points
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .fold(None, |acc, p| {
            let (lo, hi) = acc.unwrap_or((*p, *p));
            Some((
                core::array::from_fn(|k| lo[k].min(p[k])),
                core::array::from_fn(|k| hi[k].max(p[k])),
            ))
        })
}

/// Image ↔ cloud, either direction: each matched pixel of `image` gets a dot coloured by
/// [`colour_for_xyz`] of its 3D partner, over the box of the matched points; drawn
/// lowest-confidence first.
///
/// # Errors
/// [`VizError::NotImageAndCloud`] unless exactly one side is pixels, and as
/// [`points_on_image`].
pub fn matches_on_image(image: &RgbImage, set: &MatchSet) -> Result<RgbImage, VizError> {
    check_lengths(set)?;
    let (pixels, points) = match (&set.queries, &set.matches) {
        (Coords::Pixels(px), Coords::Points(pt)) | (Coords::Points(pt), Coords::Pixels(px)) => {
            (px, pt)
        }
        _ => return Err(VizError::NotImageAndCloud),
    };
    let (lo, hi) = bounds(points).unwrap_or(([0.0; 3], [0.0; 3]));
    let order = drawing_order(&set.confidence, usize::MAX);
    let dots: Vec<[f64; 2]> = order.iter().map(|&i| pixels[i]).collect();
    let colours: Vec<[u8; 3]> = order
        .iter()
        .map(|&i| colour_for_xyz(points[i], lo, hi))
        .collect();
    points_on_image(image, &dots, &colours)
}

/// Colour of the source cloud's points in [`coloured_ply`] (steel blue).
pub const SOURCE_COLOUR: [u8; 3] = [110, 150, 205];
/// Colour of the target cloud's points in [`coloured_ply`] (terracotta).
pub const TARGET_COLOUR: [u8; 3] = [205, 130, 100];

/// How far [`coloured_ply`] moves the target along +x: so that its box starts a tenth of
/// the larger cloud's extent past the end of the source's box (0 if either has no finite
/// point).
fn target_shift(src: &[[f64; 3]], tgt: &[[f64; 3]]) -> f64 {
    let (Some((slo, shi)), Some((tlo, thi))) = (bounds(src), bounds(tgt)) else {
        return 0.0;
    };
    let extent = (0..3)
        .map(|k| (shi[k] - slo[k]).max(thi[k] - tlo[k]))
        .fold(0.0, f64::max);
    shi[0] - tlo[0] + 0.1 * extent
}

/// Cloud ↔ cloud: a binary little-endian PLY that MeshLab and Open3D open, laid out as
///
/// * `element vertex S + T + 2M` (`float x y z`, `uchar red green blue`): the source
///   points in [`SOURCE_COLOUR`], then the target points in [`TARGET_COLOUR`] moved along
///   +x so the clouds sit side by side (the shift is in a header comment), then for each
///   match its query point and its (shifted) match point, both coloured by confidence;
/// * `element edge M` (`int vertex1 vertex2`, `uchar red green blue`): match i joins
///   vertices `S + T + 2i` and `S + T + 2i + 1`.
///
/// Coordinates are written as f32, what every viewer reads.
///
/// # Errors
/// [`VizError::NotPoints`] when a side is pixels, [`VizError::Set`] when the set's columns
/// disagree, [`VizError::TooLarge`] past `i32::MAX` vertices.
pub fn coloured_ply(
    src: &[[f64; 3]],
    tgt: &[[f64; 3]],
    set: &MatchSet,
) -> Result<Vec<u8>, VizError> {
    check_lengths(set)?;
    let Coords::Points(queries) = &set.queries else {
        return Err(VizError::NotPoints { side: "query" });
    };
    let Coords::Points(matches) = &set.matches else {
        return Err(VizError::NotPoints { side: "match" });
    };
    let first_pair = src.len() + tgt.len();
    let too_large = VizError::TooLarge {
        what: "the PLY vertex count",
    };
    let vertices = set
        .len()
        .checked_mul(2)
        .and_then(|n| n.checked_add(first_pair))
        .filter(|&n| i32::try_from(n).is_ok())
        .ok_or(too_large)?;
    let dx = target_shift(src, tgt);
    let shifted = |p: [f64; 3]| [p[0] + dx, p[1], p[2]];
    let (lo, hi) = confidence_range(&set.confidence);
    let colours: Vec<[u8; 3]> = set
        .confidence
        .iter()
        .map(|&c| colour_for_confidence(c, lo, hi))
        .collect();
    let mut points = Vec::with_capacity(vertices);
    points.extend(src.iter().map(|&p| (p, SOURCE_COLOUR)));
    points.extend(tgt.iter().map(|&p| (shifted(p), TARGET_COLOUR)));
    for ((&q, &m), &c) in queries.iter().zip(matches).zip(&colours) {
        points.extend([(q, c), (shifted(m), c)]);
    }
    let edges: Vec<([usize; 2], [u8; 3])> = (colours.iter().enumerate())
        .map(|(i, &c)| ([first_pair + 2 * i, first_pair + 2 * i + 1], c))
        .collect();
    let comment = format!(
        "unicorrn matches: vertices [0, {s}) source, [{s}, {first_pair}) target moved by \
         x += {dx}, then a (query, match) pair per match",
        s = src.len(),
    );
    write_coloured_ply(&comment, &points, &edges).map_err(VizError::Format)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(width: usize, height: usize, v: u8) -> RgbImage {
        RgbImage {
            width,
            height,
            data: vec![v; width * height * 3],
        }
    }

    fn pixel(image: &RgbImage, x: usize, y: usize) -> [u8; 3] {
        let at = 3 * (y * image.width + x);
        [image.data[at], image.data[at + 1], image.data[at + 2]]
    }

    fn pixels_set(q: Vec<[f64; 2]>, m: Vec<[f64; 2]>, c: Vec<f32>) -> MatchSet {
        let n = c.len();
        MatchSet {
            queries: Coords::Pixels(q),
            matches: Coords::Pixels(m),
            confidence: c,
            index: (0..n).collect(),
        }
    }

    #[test]
    fn confidence_ramp_ends_mid_and_nan() {
        assert_eq!(colour_for_confidence(1.0, 1.0, 5.0), VIRIDIS[0]);
        assert_eq!(colour_for_confidence(5.0, 1.0, 5.0), VIRIDIS[8]);
        assert_eq!(colour_for_confidence(3.0, 1.0, 5.0), VIRIDIS[4]);
        assert_eq!(colour_for_confidence(-9.0, 1.0, 5.0), VIRIDIS[0]);
        assert_eq!(colour_for_confidence(f32::INFINITY, 1.0, 5.0), VIRIDIS[8]);
        assert_eq!(colour_for_confidence(f32::NAN, 1.0, 5.0), GREY);
        assert_eq!(colour_for_confidence(2.0, 2.0, 2.0), VIRIDIS[8]);
        assert_eq!(colour_for_confidence(0.0, f32::MIN, f32::MAX), VIRIDIS[4]);
        // Brightness rises monotonically along the ramp.
        let luma = |c: [u8; 3]| 3 * u32::from(c[0]) + 6 * u32::from(c[1]) + u32::from(c[2]);
        let ramp: Vec<u32> = (0..=50)
            .map(|k| luma(colour_for_confidence(k as f32, 0.0, 50.0)))
            .collect();
        assert!(ramp.windows(2).all(|w| w[0] <= w[1]), "{ramp:?}");
    }

    #[test]
    fn position_colours_follow_the_axes() {
        let (lo, hi) = ([0.0; 3], [2.0, 4.0, 8.0]);
        assert_eq!(colour_for_xyz([0.0; 3], lo, hi), [40, 40, 40]);
        assert_eq!(colour_for_xyz(hi, lo, hi), [255, 255, 255]);
        assert_eq!(colour_for_xyz([2.0, 0.0, 100.0], lo, hi), [255, 40, 255]);
        // Mid-box and a flat axis are both half-way: 40 + 215 / 2.
        assert_eq!(colour_for_xyz([1.0, 2.0, 4.0], lo, hi), [148, 148, 148]);
        assert_eq!(
            colour_for_xyz([1.0, 7.0, 4.0], lo, [2.0, 0.0, 8.0]),
            [148, 148, 148]
        );
        assert_eq!(colour_for_xyz([f64::NAN, 0.0, 0.0], lo, hi), GREY);
    }

    #[test]
    fn side_by_side_pads_and_draws_line_ends_in_the_line_colour() {
        let a = flat(40, 30, 255);
        let b = flat(20, 50, 255);
        let set = pixels_set(
            vec![[5.5, 5.5], [30.2, 20.7]],
            vec![[10.5, 40.5], [1.0, 1.0]],
            vec![1.0, 2.0],
        );
        let out = side_by_side(&a, &b, &set, 10).unwrap();
        assert_eq!((out.width, out.height), (60, 50));
        assert_eq!(out.data.len(), 60 * 50 * 3);
        // Padding below the shorter left image is black, the images are copied.
        assert_eq!(pixel(&out, 39, 49), [0, 0, 0]);
        assert_eq!(pixel(&out, 0, 29), [255, 255, 255]);
        let (low, high) = (VIRIDIS[0], VIRIDIS[8]);
        assert_eq!(pixel(&out, 5, 5), low);
        assert_eq!(pixel(&out, 50, 40), low);
        assert_eq!(pixel(&out, 30, 20), high);
        assert_eq!(pixel(&out, 41, 1), high);
        // A pixel in the middle of the low line carries its colour.
        let mid = pixel(&out, 28, 23);
        assert_ne!(mid, [255, 255, 255], "line passes (28, 23)");
    }

    #[test]
    fn subsampling_keeps_max_lines_evenly_best_last() {
        let c = vec![5.0, 1.0, f32::NAN, 3.0, 2.0, 4.0];
        assert_eq!(drawing_order(&c, 6), vec![2, 1, 4, 3, 5, 0]);
        // Every other one of six, then by confidence.
        assert_eq!(drawing_order(&c, 3), vec![2, 4, 0]);
        assert!(drawing_order(&c, 0).is_empty());
    }

    #[test]
    fn wild_coordinates_never_panic() {
        let a = flat(7, 5, 100);
        let b = flat(3, 9, 100);
        let wild = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -1e300,
            1e300,
            -0.0,
            -1.0,
            7.0,
            9.0,
            f64::MAX,
            f64::MIN_POSITIVE,
        ];
        for &x in &wild {
            for &y in &wild {
                let set = pixels_set(
                    vec![[x, y], [y, 2.0]],
                    vec![[y, x], [x, 1.0]],
                    vec![x as f32, 1.0],
                );
                let out = side_by_side(&a, &b, &set, 5).unwrap();
                assert_eq!((out.width, out.height), (10, 9));
                let dots = points_on_image(&a, &[[x, y], [y, x]], &[[1, 2, 3]; 2]).unwrap();
                assert_eq!(dots.data.len(), a.data.len());
            }
        }
        // Empty canvases and empty sets are fine too.
        let none = pixels_set(vec![[1.0, 1.0]], vec![[0.0, 0.0]], vec![1.0]);
        let out = side_by_side(&flat(0, 0, 0), &flat(0, 0, 0), &none, 1).unwrap();
        assert_eq!((out.width, out.height, out.data.len()), (0, 0, 0));
        let empty = pixels_set(vec![], vec![], vec![]);
        assert_eq!(side_by_side(&a, &b, &empty, 3).unwrap().width, 10);
    }

    #[test]
    fn bad_inputs_are_refused_by_name() {
        let a = flat(4, 4, 0);
        let broken = RgbImage {
            width: 4,
            height: 4,
            data: vec![0; 5],
        };
        let set = pixels_set(vec![[1.0, 1.0]], vec![[1.0, 1.0]], vec![1.0]);
        assert!(matches!(
            side_by_side(&broken, &a, &set, 1),
            Err(VizError::Image { bytes: 5, .. })
        ));
        let mut uneven = set.clone();
        uneven.index.clear();
        assert!(matches!(
            side_by_side(&a, &a, &uneven, 1),
            Err(VizError::Set(_))
        ));
        let cloud = MatchSet {
            queries: Coords::Points(vec![[0.0; 3]]),
            ..set.clone()
        };
        assert_eq!(
            side_by_side(&a, &a, &cloud, 1),
            Err(VizError::NotPixels { side: "query" })
        );
        assert_eq!(
            coloured_ply(&[], &[], &set),
            Err(VizError::NotPoints { side: "query" })
        );
        assert_eq!(matches_on_image(&a, &set), Err(VizError::NotImageAndCloud));
        assert_eq!(
            points_on_image(&a, &[[0.0, 0.0]], &[]),
            Err(VizError::ColourCount {
                points: 1,
                colours: 0
            })
        );
    }

    #[test]
    fn matches_on_image_colours_pixels_by_their_3d_partner() {
        let image = flat(20, 20, 255);
        let set = MatchSet {
            queries: Coords::Pixels(vec![[3.5, 3.5], [15.5, 15.5]]),
            matches: Coords::Points(vec![[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]),
            confidence: vec![2.0, 1.0],
            index: vec![0, 1],
        };
        let out = matches_on_image(&image, &set).unwrap();
        assert_eq!(pixel(&out, 3, 3), [40, 40, 40]);
        assert_eq!(pixel(&out, 15, 15), [255, 255, 255]);
        assert_eq!(
            pixel(&out, 10, 10),
            [255, 255, 255],
            "untouched away from dots"
        );
        // The other direction draws the same.
        let back = MatchSet {
            queries: set.matches.clone(),
            matches: set.queries.clone(),
            ..set
        };
        assert_eq!(matches_on_image(&image, &back).unwrap(), out);
    }

    #[test]
    fn ply_header_counts_match_and_vertices_read_back() {
        let src = [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]];
        let tgt = [[10.0, 0.0, 0.0], [10.0, 1.0, 0.5], [11.0, 2.0, 3.0]];
        let set = MatchSet {
            queries: Coords::Points(vec![[1.0, 2.0, 3.0]]),
            matches: Coords::Points(vec![[11.0, 2.0, 3.0]]),
            confidence: vec![4.0],
            index: vec![1],
        };
        let ply = coloured_ply(&src, &tgt, &set).unwrap();
        let end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let header = core::str::from_utf8(&ply[..end]).unwrap();
        assert!(header.contains("element vertex 7\n"), "{header}");
        assert!(header.contains("element edge 1\n"), "{header}");
        assert_eq!(ply.len(), end + 7 * 15 + 11);
        // Source box ends at x = 1; target starts 0.3 (a tenth of extent 3) later.
        let dx = 1.0 - 10.0 + 0.3;
        let mut want: Vec<[f64; 3]> = src.to_vec();
        want.extend(tgt.iter().map(|p| [p[0] + dx, p[1], p[2]]));
        want.push([1.0, 2.0, 3.0]);
        want.push([11.0 + dx, 2.0, 3.0]);
        let got = unicorrn_model::read_ply(&ply).unwrap();
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            for k in 0..3 {
                assert!((g[k] - w[k]).abs() < 1e-5, "{got:?}");
            }
        }
        // Colours: the second target vertex, then the edge joining vertices 5 and 6.
        assert_eq!(ply[end + 3 * 15 + 12..end + 3 * 15 + 15], TARGET_COLOUR);
        let edge = &ply[end + 7 * 15..];
        assert_eq!(edge[..8], [5, 0, 0, 0, 6, 0, 0, 0]);
        assert_eq!(edge[8..], VIRIDIS[8]);
    }
}
