//! Our image-decoding wrapper on arbitrary bytes: `decode_image` (PNG/JPEG only, the pixel
//! limit read from the header before decoding, truncated files refused), then the fused
//! normalise-and-resize to a small network size.
#![no_main]

use libfuzzer_sys::fuzz_target;
use unicorrn_model::{MAX_IMAGE_PIXELS, decode_image, normalize_resize_rgb8};

fuzz_target!(|data: &[u8]| {
    let Ok(image) = decode_image(data) else {
        return;
    };
    let pixels = image.width * image.height;
    assert!(pixels > 0 && pixels as u64 <= MAX_IMAGE_PIXELS);
    assert_eq!(image.data.len(), 3 * pixels);
    let planar = normalize_resize_rgb8(image.width, image.height, &image.data, 12, 16)
        .expect("a decoded image resizes");
    let _ = planar;
});
