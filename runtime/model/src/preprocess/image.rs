//! Images: decode (PNG/JPEG), ImageNet normalisation, and the bilinear resize of the
//! *normalised* image to the network size (spec §8.1).

use std::string::ToString;
use std::vec::Vec;

use super::PreprocessError;

/// ImageNet channel means (R, G, B), as torchvision's `normalize` is called with.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (R, G, B).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// An 8-bit RGB image, rows top to bottom, interleaved (HWC).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height · width · 3` bytes, HWC.
    pub data: Vec<u8>,
}

/// A planar f32 image (CHW, three channels), the layout the network reads.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanarImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `3 · height · width` values, channel-major.
    pub data: Vec<f32>,
}

impl RgbImage {
    /// Checks that `data` holds `height · width · 3` bytes of a non-empty image.
    ///
    /// # Errors
    /// [`PreprocessError::EmptyImage`] or [`PreprocessError::Shape`].
    pub fn new(width: usize, height: usize, data: Vec<u8>) -> Result<Self, PreprocessError> {
        check_shape("rgb image", width, height, data.len())?;
        Ok(Self {
            width,
            height,
            data,
        })
    }
}

impl PlanarImage {
    /// The network's image type (`unicorrn_vit::Image`), which re-checks finiteness.
    ///
    /// # Errors
    /// The ViT's own error when a value is not finite.
    pub fn into_vit(self) -> Result<unicorrn_vit::Image, unicorrn_nn::ForwardError> {
        unicorrn_vit::Image::new(self.data, self.height, self.width)
    }
}

/// Writes `image` to `path` as PNG (whatever the extension says).
///
/// # Errors
/// [`PreprocessError::Shape`] when the buffer does not hold `3 · width · height` bytes or a
/// side is past `u32::MAX` (PNG's limit); [`PreprocessError::Io`] naming the path when the
/// file cannot be created or encoded.
pub fn write_png(path: &std::path::Path, image: &RgbImage) -> Result<(), PreprocessError> {
    let need = image
        .width
        .checked_mul(image.height)
        .and_then(|n| n.checked_mul(3));
    let sides = (u32::try_from(image.width), u32::try_from(image.height));
    let (Some(need), (Ok(width), Ok(height))) = (need, sides) else {
        return Err(PreprocessError::Shape {
            what: "rgb image (PNG sides are at most u32::MAX)",
            expected: None,
            actual: image.data.len(),
        });
    };
    if need != image.data.len() {
        return Err(PreprocessError::Shape {
            what: "rgb image",
            expected: Some(need),
            actual: image.data.len(),
        });
    }
    image::save_buffer_with_format(
        path,
        &image.data,
        width,
        height,
        image::ExtendedColorType::Rgb8,
        image::ImageFormat::Png,
    )
    .map_err(|e| PreprocessError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

fn check_shape(
    what: &'static str,
    width: usize,
    height: usize,
    len: usize,
) -> Result<(), PreprocessError> {
    if width == 0 || height == 0 {
        return Err(PreprocessError::EmptyImage);
    }
    let expected = width.checked_mul(height).and_then(|n| n.checked_mul(3));
    if expected != Some(len) {
        return Err(PreprocessError::Shape {
            what,
            expected,
            actual: len,
        });
    }
    Ok(())
}

/// Largest image decoded, in pixels (100 megapixels, e.g. 12 000 × 8 333). The size is
/// read from the header and a larger image is refused before any pixel buffer exists: the
/// decoded RGB8 image alone takes `3 · W · H` bytes (300 MB at the limit).
pub const MAX_IMAGE_PIXELS: u64 = 100_000_000;

/// The decoder's allocation ceiling: the largest output it may produce (16-bit RGBA, 8 bytes
/// a pixel, at [`MAX_IMAGE_PIXELS`]) plus room for its own tables.
const MAX_DECODER_ALLOC: u64 = MAX_IMAGE_PIXELS * 8 + (64 << 20);

/// Decodes PNG or JPEG bytes to 8-bit RGB (grey, alpha and 16-bit inputs are converted
/// as PIL's `convert("RGB")` would: alpha dropped, 16-bit scaled to 8).
///
/// The width and height are read from the header first: an image of more than
/// [`MAX_IMAGE_PIXELS`] is refused before it is decoded, so a small file that claims a huge
/// image (a decompression bomb) costs nothing. Peak memory is the decoder's output (at most
/// 8 bytes a pixel, for 16-bit RGBA) plus the RGB8 result.
///
/// # Errors
/// [`PreprocessError::ImageTooLarge`] for more than [`MAX_IMAGE_PIXELS`];
/// [`PreprocessError::ImageDecode`] for missing, truncated (a JPEG without its end marker,
/// a PNG cut inside its pixel data) or unsupported data;
/// [`PreprocessError::EmptyImage`] for a zero-sized image.
pub fn decode_image(bytes: &[u8]) -> Result<RgbImage, PreprocessError> {
    let decode_err = |e: image::ImageError| PreprocessError::ImageDecode {
        reason: e.to_string(),
    };
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| PreprocessError::ImageDecode {
            reason: e.to_string(),
        })?;
    let format = reader.format();
    if !matches!(
        format,
        Some(image::ImageFormat::Png | image::ImageFormat::Jpeg)
    ) {
        return Err(PreprocessError::ImageDecode {
            reason: "not a PNG or JPEG file (the first bytes are neither signature)".into(),
        });
    }
    let mut decoder = reader.into_decoder().map_err(decode_err)?;
    let (width, height) = image::ImageDecoder::dimensions(&decoder);
    if u64::from(width) * u64::from(height) > MAX_IMAGE_PIXELS {
        return Err(PreprocessError::ImageTooLarge {
            width: width as usize,
            height: height as usize,
            limit: MAX_IMAGE_PIXELS,
        });
    }
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(MAX_DECODER_ALLOC);
    image::ImageDecoder::set_limits(&mut decoder, limits).map_err(decode_err)?;
    // The JPEG decoder fills a truncated scan with grey and says nothing; refuse it here.
    if format == Some(image::ImageFormat::Jpeg) && !jpeg_has_end_marker(bytes) {
        return Err(PreprocessError::ImageDecode {
            reason: format!(
                "truncated JPEG: no end-of-image marker (FF D9) after the last scan \
                 ({} bytes read)",
                bytes.len()
            ),
        });
    }
    let decoded = image::DynamicImage::from_decoder(decoder).map_err(decode_err)?;
    // 8-bit RGB already: no copy. Grey, alpha or 16-bit: one conversion, after which the
    // decoder's buffer is dropped.
    let rgb = match decoded {
        image::DynamicImage::ImageRgb8(rgb) => rgb,
        other => other.into_rgb8(),
    };
    let (width, height) = (rgb.width() as usize, rgb.height() as usize);
    RgbImage::new(width, height, rgb.into_raw())
}

/// Whether a JPEG stream ends properly: an end-of-image marker `FF D9` after the start of
/// its last scan (`FF DA`). Inside entropy-coded data every `FF` byte is followed by `00`
/// or a restart marker, so neither marker can appear by accident there; a file cut inside
/// (or right after) its last scan has no `FF D9` after it.
fn jpeg_has_end_marker(bytes: &[u8]) -> bool {
    let last_scan = bytes.windows(2).rposition(|w| w == [0xFF, 0xDA]);
    let tail = last_scan.map_or(bytes, |at| &bytes[at..]);
    tail.windows(2).any(|w| w == [0xFF, 0xD9])
}

/// `to_tensor` then `normalize`: `(v/255 − mean)/std` per channel, in f32 like torch.
#[must_use]
pub fn normalize_imagenet(img: &RgbImage) -> PlanarImage {
    normalize_plane(img.width, img.height, &img.data)
}

/// [`normalize_imagenet`] of borrowed RGB8 bytes (HWC, rows top to bottom), e.g. a camera
/// frame in shared memory: nothing is copied before the normalised planes are written.
///
/// # Errors
/// [`PreprocessError::EmptyImage`] or [`PreprocessError::Shape`] when `data` is not
/// `height · width · 3` bytes.
pub fn normalize_imagenet_rgb8(
    width: usize,
    height: usize,
    data: &[u8],
) -> Result<PlanarImage, PreprocessError> {
    check_shape("rgb image", width, height, data.len())?;
    Ok(normalize_plane(width, height, data))
}

/// One channel value of `to_tensor` then `normalize`.
fn normalized(channel: usize, v: u8) -> f32 {
    (f32::from(v) / 255.0 - IMAGENET_MEAN[channel]) / IMAGENET_STD[channel]
}

fn normalize_plane(width: usize, height: usize, rgb: &[u8]) -> PlanarImage {
    let plane = width * height;
    let mut data = vec![0.0f32; 3 * plane];
    for (p, px) in rgb.chunks_exact(3).enumerate() {
        for c in 0..3 {
            data[c * plane + p] = normalized(c, px[c]);
        }
    }
    PlanarImage {
        width,
        height,
        data,
    }
}

/// One output coordinate's two source taps and the weight of the second, as PyTorch's CPU
/// `upsample_bilinear2d` (align_corners = False, no antialias) computes them.
fn taps(input: usize, output: usize) -> Vec<(usize, usize, f32)> {
    // `scale = in/out` in f32 (the size was given, not a scale factor).
    let scale = input as f32 / output as f32;
    (0..output)
        .map(|dst| {
            let src = (scale * (dst as f32 + 0.5) - 0.5).max(0.0);
            // src ≥ 0, so the cast floors; clamp guards the last row against rounding up.
            let i0 = (src as usize).min(input - 1);
            let lambda = (src - i0 as f32).clamp(0.0, 1.0);
            let i1 = if i0 + 1 < input { i0 + 1 } else { i0 };
            (i0, i1, lambda)
        })
        .collect()
}

/// `F.interpolate(mode="bilinear", align_corners=False)` of a planar image to
/// `out_h × out_w` (spec §8.1). The same size returns the image unchanged, as the
/// official `interpolate_image` skips the call.
///
/// # Errors
/// [`PreprocessError::EmptyImage`] for a zero input or output size.
pub fn resize_bilinear(
    img: &PlanarImage,
    out_h: usize,
    out_w: usize,
) -> Result<PlanarImage, PreprocessError> {
    check_shape("planar image", img.width, img.height, img.data.len())?;
    if out_h == 0 || out_w == 0 {
        return Err(PreprocessError::EmptyImage);
    }
    if out_h == img.height && out_w == img.width {
        return Ok(img.clone());
    }
    let (in_h, in_w) = (img.height, img.width);
    let rows = taps(in_h, out_h);
    let cols = taps(in_w, out_w);
    let mut data = Vec::with_capacity(3 * out_h * out_w);
    for channel in img.data.chunks_exact(in_h * in_w) {
        for &(y0, y1, ly) in &rows {
            let (r0, r1) = (&channel[y0 * in_w..][..in_w], &channel[y1 * in_w..][..in_w]);
            for &(x0, x1, lx) in &cols {
                // Torch's order: interpolate along W within each row, then blend the rows.
                let top = r0[x0] * (1.0 - lx) + r0[x1] * lx;
                let bottom = r1[x0] * (1.0 - lx) + r1[x1] * lx;
                data.push(top * (1.0 - ly) + bottom * ly);
            }
        }
    }
    Ok(PlanarImage {
        width: out_w,
        height: out_h,
        data,
    })
}

/// [`resize_bilinear`] of [`normalize_imagenet_rgb8`], without the full-size f32 image in
/// between: each output value is interpolated from the normalised values of its four
/// source pixels, looked up from the 8-bit pixel (a 256-entry table per channel holds
/// exactly the value [`normalize_imagenet`] would have stored). The result is bit for bit
/// the same as normalising and then resizing, but memory is the 8-bit input plus the
/// network-size output.
///
/// # Errors
/// [`PreprocessError::EmptyImage`] for a zero input or output size,
/// [`PreprocessError::Shape`] when `rgb` is not `height · width · 3` bytes.
pub fn normalize_resize_rgb8(
    width: usize,
    height: usize,
    rgb: &[u8],
    out_h: usize,
    out_w: usize,
) -> Result<PlanarImage, PreprocessError> {
    check_shape("rgb image", width, height, rgb.len())?;
    if out_h == 0 || out_w == 0 {
        return Err(PreprocessError::EmptyImage);
    }
    if out_h == height && out_w == width {
        return Ok(normalize_plane(width, height, rgb));
    }
    let table: [[f32; 256]; 3] =
        core::array::from_fn(|c| core::array::from_fn(|v| normalized(c, v as u8)));
    let rows = taps(height, out_h);
    let cols = taps(width, out_w);
    let mut data = Vec::with_capacity(3 * out_h * out_w);
    for (c, lut) in table.iter().enumerate() {
        let value = |y: usize, x: usize| lut[usize::from(rgb[(y * width + x) * 3 + c])];
        for &(y0, y1, ly) in &rows {
            for &(x0, x1, lx) in &cols {
                // The same expression, in the same order, as `resize_bilinear`.
                let top = value(y0, x0) * (1.0 - lx) + value(y0, x1) * lx;
                let bottom = value(y1, x0) * (1.0 - lx) + value(y1, x1) * lx;
                data.push(top * (1.0 - ly) + bottom * ly);
            }
        }
    }
    Ok(PlanarImage {
        width: out_w,
        height: out_h,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_writes_and_names_the_path_on_failure() {
        let dir = std::env::temp_dir().join(format!("unicorrn-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out.png");
        let mut data = vec![10u8; 3 * 2 * 3];
        data[3..6].copy_from_slice(&[200, 100, 50]);
        let image = RgbImage::new(3, 2, data).unwrap();
        write_png(&path, &image).unwrap();
        let back = image::open(&path).unwrap().to_rgb8();
        assert_eq!((back.width(), back.height()), (3, 2));
        assert_eq!(back.as_raw(), &image.data);
        let missing = dir.join("no/such/dir/out.png");
        let err = write_png(&missing, &image).unwrap_err();
        assert!(err.to_string().contains("no/such/dir"), "{err}");
        let short = RgbImage {
            data: vec![0; 5],
            ..image
        };
        assert!(matches!(
            write_png(&path, &short),
            Err(PreprocessError::Shape {
                expected: Some(18),
                actual: 5,
                ..
            })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn planar(h: usize, w: usize, f: impl Fn(usize, usize, usize) -> f32) -> PlanarImage {
        let mut data = Vec::new();
        for c in 0..3 {
            for y in 0..h {
                for x in 0..w {
                    data.push(f(c, y, x));
                }
            }
        }
        PlanarImage {
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn normalisation_maps_the_channel_mean_to_zero() {
        let img = RgbImage::new(1, 1, vec![0, 255, 124]).unwrap();
        let p = normalize_imagenet(&img);
        assert!((p.data[0] - (-0.485 / 0.229)).abs() < 1e-6);
        assert!((p.data[1] - (1.0 - 0.456) / 0.224).abs() < 1e-6);
        assert!((p.data[2] - (124.0 / 255.0 - 0.406) / 0.225).abs() < 1e-6);
    }

    #[test]
    fn downscale_by_two_averages_pixel_pairs() {
        // in/out = 2: src = 2·dst + 0.5, so each output is the mean of a 2×2 block.
        let img = planar(4, 4, |c, y, x| (c * 100 + y * 10 + x) as f32);
        let out = resize_bilinear(&img, 2, 2).unwrap();
        let want = |c: usize, y: usize, x: usize| (c * 100 + (2 * y) * 10 + 2 * x) as f32 + 5.5;
        for c in 0..3 {
            for y in 0..2 {
                for x in 0..2 {
                    assert_eq!(out.data[c * 4 + y * 2 + x], want(c, y, x));
                }
            }
        }
    }

    #[test]
    fn upscale_clamps_at_the_borders() {
        // 1×2 → 1×4: src = (dst+0.5)/2 − 0.5 = −0.25, 0.25, 0.75, 1.25 → 0, 0.25, 0.75, 1 (clamped tap).
        let img = planar(1, 2, |_, _, x| x as f32 * 4.0);
        let out = resize_bilinear(&img, 1, 4).unwrap();
        assert_eq!(&out.data[..4], &[0.0, 1.0, 3.0, 4.0]);
    }

    #[test]
    fn a_png_round_trips() {
        let pixels: Vec<u8> = (0..5 * 3 * 3).map(|i| (i * 37 % 256) as u8).collect();
        let buf = image::RgbImage::from_raw(5, 3, pixels.clone()).unwrap();
        let mut png = std::io::Cursor::new(Vec::new());
        buf.write_to(&mut png, image::ImageFormat::Png).unwrap();
        let back = decode_image(png.get_ref()).unwrap();
        assert_eq!(back, RgbImage::new(5, 3, pixels).unwrap());
    }

    #[test]
    fn bad_shapes_and_bytes_are_named() {
        assert_eq!(
            RgbImage::new(0, 3, vec![]),
            Err(PreprocessError::EmptyImage)
        );
        assert!(matches!(
            RgbImage::new(2, 2, vec![0; 11]),
            Err(PreprocessError::Shape { actual: 11, .. })
        ));
        assert!(matches!(
            decode_image(b"not an image"),
            Err(PreprocessError::ImageDecode { .. })
        ));
        assert!(matches!(
            decode_image(&[]),
            Err(PreprocessError::ImageDecode { .. })
        ));
        let img = planar(2, 2, |_, _, _| 0.0);
        assert_eq!(
            resize_bilinear(&img, 0, 5),
            Err(PreprocessError::EmptyImage)
        );
    }
}
