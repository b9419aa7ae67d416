//! The input checks shared by the public entry points, one [`FineError`] each.

use unicorrn_model::PlanarImage;

use super::{FineError, MAX_COORDINATE};

pub(super) fn check_coverage(coverage: f64) -> Result<(), FineError> {
    if coverage > 0.0 && coverage <= 1.0 {
        Ok(())
    } else {
        Err(FineError::InvalidOption {
            name: "coverage",
            value: coverage,
            expected: "0 < coverage ≤ 1",
        })
    }
}

pub(super) fn check_overlap(overlap: f64) -> Result<(), FineError> {
    if (0.0..1.0).contains(&overlap) {
        Ok(())
    } else {
        Err(FineError::InvalidOption {
            name: "overlap",
            value: overlap,
            expected: "0 ≤ overlap < 1",
        })
    }
}

pub(super) fn check_coordinates(what: &'static str, points: &[[f64; 2]]) -> Result<(), FineError> {
    match points
        .iter()
        .position(|p| p.iter().any(|v| !v.is_finite() || v.abs() > MAX_COORDINATE))
    {
        Some(index) => Err(FineError::BadCoordinate {
            what,
            index,
            value: points[index],
        }),
        None => Ok(()),
    }
}

pub(super) fn check_image(image: u8, img: &PlanarImage) -> Result<(), FineError> {
    let expected = img
        .width
        .checked_mul(img.height)
        .and_then(|n| n.checked_mul(3));
    if expected == Some(img.data.len()) {
        Ok(())
    } else {
        Err(FineError::ImageData {
            image,
            expected,
            actual: img.data.len(),
        })
    }
}
