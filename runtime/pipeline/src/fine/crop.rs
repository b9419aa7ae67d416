//! Cutting a crop of the network size out of a full-resolution image.

use unicorrn_model::PlanarImage;

use super::check::check_image;
use super::{FineError, Window};

/// Cuts the `window` (`(width, height)`) at `at` out of a normalised full-resolution image,
/// all three planes, without resizing (the reference crops the normalised tensor).
///
/// # Errors
/// [`FineError::ImageData`] (with image 0) for a malformed image, [`FineError::EmptyWindow`],
/// [`FineError::CropOutside`].
pub fn crop(
    image: &PlanarImage,
    at: Window,
    window: (usize, usize),
) -> Result<PlanarImage, FineError> {
    check_image(0, image)?;
    if window.0 == 0 || window.1 == 0 {
        return Err(FineError::EmptyWindow { window });
    }
    let outside = || FineError::CropOutside {
        at,
        window,
        size: (image.width, image.height),
    };
    let x1 = at.x0.checked_add(window.0).ok_or_else(outside)?;
    let y1 = at.y0.checked_add(window.1).ok_or_else(outside)?;
    if x1 > image.width || y1 > image.height {
        return Err(outside());
    }
    let plane = image.width * image.height;
    let mut data = Vec::with_capacity(3 * window.0 * window.1);
    for c in 0..3 {
        for y in at.y0..y1 {
            let row = c * plane + y * image.width;
            data.extend_from_slice(&image.data[row + at.x0..row + x1]);
        }
    }
    Ok(PlanarImage {
        width: window.0,
        height: window.1,
        data,
    })
}
