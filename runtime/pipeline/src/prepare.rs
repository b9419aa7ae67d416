//! Turning user inputs into model inputs, as the official inference and datasets do
//! (spec §8.1, §8.6): images normalised then resized to the network size, clouds
//! normalised to the unit sphere and put on the 2 cm grid.

use std::sync::{Arc, OnceLock};

use unicorrn_geometry::{
    MAX_COORDINATE, NormMeta, first_too_large, normalize_coord, normalize_coord_f64, voxel_coords,
};
use unicorrn_model::{
    CloudInput, Encoding, ImageInput, OrderSchedule, Par, RgbImage, UniCorrn,
    normalize_resize_rgb8, prepare_2d3d_rgb8,
};

use crate::{InputName, PipelineError};

/// The official voxel size of the point grid (the config's `VOXEL_SIZE: 0.02`), in the
/// units the model sees: normalised for registration, the cloud's own for localisation.
pub const VOXEL_SIZE: f64 = 0.02;

/// One image ready for the model, with what the pipelines need to map results back.
#[derive(Clone, Debug)]
pub struct PreparedImage {
    /// The normalised image at the network size.
    pub network: ImageInput,
    /// The 8-bit image at its own size (coarse-to-fine crops come from it). Kept as RGB8,
    /// 3 bytes a pixel, not as normalised f32 (12 bytes a pixel).
    pub full: RgbImage,
    /// Its backbone output, once made: by [`PreparedImage::encode`], by the first pipeline
    /// that needs it, or handed over by [`PreparedImage::keep_encoding`]. Every later pair
    /// uses it instead of running the image encoder again.
    encoding: OnceLock<Arc<Encoding>>,
}

impl PreparedImage {
    /// `(width, height)` of the original image.
    pub fn original_size(&self) -> (usize, usize) {
        (self.full.width, self.full.height)
    }

    /// `(width, height)` of the network image.
    pub fn network_size(&self) -> (usize, usize) {
        (self.network.width(), self.network.height())
    }

    /// Runs the image encoder, unless it has run, and keeps its output for every pair the
    /// image is in.
    ///
    /// # Errors
    /// [`PipelineError::Model`] when the encoder refuses the image.
    pub fn encode(&self, model: &UniCorrn, par: Par) -> Result<Arc<Encoding>, PipelineError> {
        // An image's encoding does not depend on the schedule.
        crate::encodings::one(model, self.into(), &OrderSchedule::default(), par)
    }

    /// Its encoding, if made.
    pub fn encoding(&self) -> Option<&Arc<Encoding>> {
        self.encoding.get()
    }

    /// Keeps `encoding` (made before, of this same image) as its encoding, unless it has one
    /// already; returns whether it was kept. The caller vouches that it is this image's.
    pub fn keep_encoding(&self, encoding: Arc<Encoding>) -> bool {
        self.encoding.set(encoding).is_ok()
    }
}

/// Normalises borrowed RGB8 pixels (HWC) with the ImageNet statistics, then resizes the
/// normalised image to `network = (width, height)` with torch's bilinear (no antialias).
/// Both happen in one pass ([`normalize_resize_rgb8`]): no full-size f32 image is made.
///
/// # Errors
/// [`PipelineError::Preprocess`] for an empty image or a byte count that is not
/// `width · height · 3`.
pub fn prepare_image(
    width: usize,
    height: usize,
    rgb: &[u8],
    (net_w, net_h): (usize, usize),
) -> Result<PreparedImage, PipelineError> {
    let resized = normalize_resize_rgb8(width, height, rgb, net_h, net_w)?;
    let full = RgbImage::new(width, height, rgb.to_vec())?;
    let network = resized
        .into_vit()
        .map_err(|e| PipelineError::input(InputName::Image, e.to_string()))?;
    Ok(PreparedImage {
        network,
        full,
        encoding: OnceLock::new(),
    })
}

/// Prepares an image for 2D-3D (`locate`, `locate --reverse`) as the official 2D-3D datasets
/// do: the uint8 image resized to the network size with torchvision v2's antialiased
/// bilinear `Resize` ([`resize_antialias_rgb8`](unicorrn_model::resize_antialias_rgb8)),
/// then normalised. (2D-2D normalises first and resizes without antialiasing:
/// [`prepare_image`].)
///
/// # Errors
/// As [`prepare_image`].
pub fn prepare_image_2d3d(
    width: usize,
    height: usize,
    rgb: &[u8],
    (net_w, net_h): (usize, usize),
) -> Result<PreparedImage, PipelineError> {
    let full = RgbImage::new(width, height, rgb.to_vec())?;
    let network = prepare_2d3d_rgb8(&full, net_w, net_h)?
        .into_vit()
        .map_err(|e| PipelineError::input(InputName::Image, e.to_string()))?;
    Ok(PreparedImage {
        network,
        full,
        encoding: OnceLock::new(),
    })
}

/// Which side of which problem a cloud is on: the official pre-processing grids the
/// points before normalising them for 2D-3D, after for 3D-3D (spec §8.6).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CloudRole {
    /// 3D-3D registration: unit sphere first, then the grid of the normalised points.
    Registration,
    /// 2D-3D localisation: the grid of the raw metric points, then the unit sphere.
    Localisation,
}

/// One cloud ready for the model.
#[derive(Clone, Debug)]
pub struct PreparedCloud {
    /// Normalised points, their grid coordinates, one batch entry.
    pub batch: CloudInput,
    /// What normalisation removed (`p = p_n · length + centroid`).
    pub meta: NormMeta,
    /// Its point encoder's output, once made (as the image's): the pipelines use it when
    /// it was made with the serialization schedule they give the cloud's side, and run the
    /// encoder otherwise.
    encoding: OnceLock<Arc<Encoding>>,
    /// Prepared from f64 points with f64-only values: normalised and de-normalised in f64.
    wide: bool,
}

impl PreparedCloud {
    /// Points of the cloud's own frame into its normalised frame, as the official code
    /// normalises queries with the source cloud's statistics.
    pub fn normalize(&self, points: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let divisor = (f64::from(self.meta.length) + unicorrn_geometry::NORMALIZE_EPS) as f32;
        let c = self.meta.centroid;
        points
            .iter()
            .map(|p| {
                [
                    (p[0] - c[0]) / divisor,
                    (p[1] - c[1]) / divisor,
                    (p[2] - c[2]) / divisor,
                ]
            })
            .collect()
    }

    /// Points of the normalised frame back into the cloud's own frame
    /// (`denormalize_points_meta`: `p · length + centroid`, without the epsilon, in f32).
    pub fn denormalize(&self, points: &[[f32; 3]]) -> Vec<[f32; 3]> {
        unicorrn_geometry::denormalize(points, &self.meta)
    }

    /// Points given in the cloud's own frame, in f64, normalised as the cloud was: for a
    /// cloud prepared in f64 ([`prepare_cloud_f64`]) `(p − centroid) / divisor` in f64 and then
    /// rounded to f32 for the model, else [`normalize`](Self::normalize) of their f32 values.
    pub fn normalize_f64(&self, points: &[[f64; 3]]) -> Vec<[f32; 3]> {
        if !self.wide {
            let narrow: Vec<[f32; 3]> = points.iter().map(|p| p.map(|v| v as f32)).collect();
            return self.normalize(&narrow);
        }
        let divisor =
            f64::from((f64::from(self.meta.length) + unicorrn_geometry::NORMALIZE_EPS) as f32);
        let c = self.meta.centroid.map(f64::from);
        points
            .iter()
            .map(|p| core::array::from_fn(|a| ((p[a] - c[a]) / divisor) as f32))
            .collect()
    }

    /// [`denormalize`](Self::denormalize) into f64 coordinates: the f32 result widened, or
    /// for a cloud prepared in f64 the product and sum in f64, so that matches far from the
    /// origin are not rounded to the f32 spacing there.
    pub fn denormalize_f64(&self, points: &[[f32; 3]]) -> Vec<[f64; 3]> {
        if self.wide {
            unicorrn_geometry::denormalize_f64(points, &self.meta)
        } else {
            self.denormalize(points)
                .iter()
                .map(|p| p.map(f64::from))
                .collect()
        }
    }

    /// `true` when the cloud was normalised in f64 ([`prepare_cloud_f64`] of points not all
    /// f32 values).
    pub fn is_wide(&self) -> bool {
        self.wide
    }

    /// What it is, for reports: its point count and normalisation.
    pub fn summary(&self) -> crate::Prepared {
        crate::Prepared::Cloud {
            points: self.len(),
            meta: self.meta,
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.batch.len()
    }

    /// Runs the point encoder with `schedule`, unless its kept encoding was made with it,
    /// and keeps the output if it has none (a source side is serialized with its request's
    /// `seed`, a target with `seed + 1`: see
    /// [`Settings::forward_options`](crate::Settings::forward_options)).
    ///
    /// # Errors
    /// [`PipelineError::Model`] when the encoder refuses the cloud.
    pub fn encode(
        &self,
        model: &UniCorrn,
        schedule: &OrderSchedule,
        par: Par,
    ) -> Result<Arc<Encoding>, PipelineError> {
        crate::encodings::one(model, self.into(), schedule, par)
    }

    /// Its encoding, if made.
    pub fn encoding(&self) -> Option<&Arc<Encoding>> {
        self.encoding.get()
    }

    /// Keeps `encoding` (made before, of this same prepared cloud) as its encoding, unless
    /// it has one already; returns whether it was kept.
    pub fn keep_encoding(&self, encoding: Arc<Encoding>) -> bool {
        self.encoding.set(encoding).is_ok()
    }

    /// `true` for a cloud without points (never built by [`prepare_cloud`]).
    pub fn is_empty(&self) -> bool {
        self.batch.len() == 0
    }
}

/// Normalises and grids `points` (the cloud's own units, e.g. metres) for `role`.
///
/// # Errors
/// [`PipelineError::Input`] naming `what` for fewer than two points, a non-finite
/// coordinate (with its index), a coordinate beyond ±[`MAX_COORDINATE`] or points that all
/// coincide;
/// [`PipelineError::Geometry`] when a grid index does not fit an `i32`.
pub fn prepare_cloud(
    what: InputName,
    points: &[[f32; 3]],
    role: CloudRole,
    grid_size: f64,
) -> Result<PreparedCloud, PipelineError> {
    check_count(what, points.len())?;
    if let Some(index) = points.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(PipelineError::input(
            what,
            format!("point {index} is not finite: {:?}", points[index]),
        ));
    }
    if let Some((index, value)) = first_too_large(points) {
        return Err(PipelineError::input(
            what,
            format!(
                "point {index} has a coordinate {value:e}, beyond the bound ±{MAX_COORDINATE:e} \
                 (normalising the cloud would overflow)"
            ),
        ));
    }
    let (normalised, meta) =
        normalize_coord(points).map_err(PipelineError::geometry("normalising the cloud"))?;
    if meta.length.is_nan() || meta.length <= 0.0 {
        return Err(PipelineError::input(what, "all points coincide"));
    }
    let grid = match role {
        CloudRole::Registration => voxel_coords(&normalised, grid_size),
        CloudRole::Localisation => voxel_coords(points, grid_size),
    }
    .map_err(PipelineError::geometry("gridding the cloud"))?;
    let n = normalised.len();
    let batch = CloudInput::from_points(normalised, grid, vec![n])
        .map_err(|e| PipelineError::input(what, e.to_string()))?;
    Ok(PreparedCloud {
        batch,
        meta,
        encoding: OnceLock::new(),
        wide: false,
    })
}

/// [`prepare_cloud`] of f64 points, in the precision the official code would keep them in.
/// A cloud whose coordinates are all f32 values (every cloud read from an f32 file) is
/// prepared exactly as [`prepare_cloud`] prepares it, as the official code prepares the f32
/// arrays of its datasets. Any other is normalised in f64 ([`normalize_coord_f64`]: the f32
/// centroid and radius NumPy computes, the centred points and quotients in f64) and gridded
/// from the f64 coordinates, raw or normalised as the role says; only the model's input is
/// rounded to f32 (`astype(np.float32)`), so cells near a boundary and georeferenced
/// coordinates are as the official code has them.
///
/// # Errors
/// As [`prepare_cloud`].
pub fn prepare_cloud_f64(
    what: InputName,
    points: &[[f64; 3]],
    role: CloudRole,
    grid_size: f64,
) -> Result<PreparedCloud, PipelineError> {
    let narrow: Vec<[f32; 3]> = points.iter().map(|p| p.map(|v| v as f32)).collect();
    let exact = points
        .iter()
        .zip(&narrow)
        .all(|(p, q)| (0..3).all(|a| f64::from(q[a]) == p[a]));
    if exact {
        return prepare_cloud(what, &narrow, role, grid_size);
    }
    check_count(what, points.len())?;
    if let Some(index) = points.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(PipelineError::input(
            what,
            format!("point {index} is not finite: {:?}", points[index]),
        ));
    }
    if let Some((index, value)) = points
        .iter()
        .enumerate()
        .find_map(|(i, p)| p.iter().find(|v| v.abs() > MAX_COORDINATE).map(|&v| (i, v)))
    {
        return Err(PipelineError::input(
            what,
            format!(
                "point {index} has a coordinate {value:e}, beyond the bound ±{MAX_COORDINATE:e} \
                 (normalising the cloud would overflow)"
            ),
        ));
    }
    let (normalised, meta) =
        normalize_coord_f64(points).map_err(PipelineError::geometry("normalising the cloud"))?;
    if meta.length.is_nan() || meta.length <= 0.0 {
        return Err(PipelineError::input(what, "all points coincide"));
    }
    let grid = match role {
        CloudRole::Registration => voxel_coords(&normalised, grid_size),
        CloudRole::Localisation => voxel_coords(points, grid_size),
    }
    .map_err(PipelineError::geometry("gridding the cloud"))?;
    let n = normalised.len();
    let model_points = normalised.iter().map(|p| p.map(|v| v as f32)).collect();
    let batch = CloudInput::from_points(model_points, grid, vec![n])
        .map_err(|e| PipelineError::input(what, e.to_string()))?;
    Ok(PreparedCloud {
        batch,
        meta,
        encoding: OnceLock::new(),
        wide: true,
    })
}

/// Refuses a cloud of fewer than two points.
fn check_count(what: InputName, n: usize) -> Result<(), PipelineError> {
    match n {
        0 => Err(PipelineError::input(what, "the cloud has no points")),
        1 => Err(PipelineError::input(
            what,
            "the cloud has one point; matching needs at least two",
        )),
        _ => Ok(()),
    }
}
