//! One request, as the `unicorrn` commands and the server both make it: two sides, the
//! queries, the mode and the run settings, with the official defaults in one place. [`run`]
//! prepares both sides for the model and calls the pipeline of the direction the sides
//! make (image→image, image→cloud, cloud→image, cloud→cloud).

use std::fmt;
use std::sync::Arc;

use unicorrn_geometry::NormMeta;
use unicorrn_model::{Encoding, ForwardOptions, OrderSchedule, Par, UniCorrn};

use crate::encodings::Sided;
use crate::select::Refinement;
use crate::{
    CloudRole, InputName, MatchSet, PipelineError, PreparedCloud, PreparedImage, Queries2d,
    VOXEL_SIZE, grid_queries, locate, locate_reverse, match_coarse, match_coarse_to_fine,
    match_cycle, prepare_cloud, prepare_cloud_f64, prepare_image, prepare_image_2d3d, register,
    sample_keypoints,
};

/// The official grid step of pixel queries on the source image, in its own pixels.
pub const PIXEL_GRID_STEP: usize = 32;
/// The official grid step of img2img cycle matching, in network pixels.
pub const CYCLE_GRID_STEP: usize = 8;
/// The official cycle radius of image↔image matching, in network pixels (strict `<`).
pub const CYCLE_RADIUS_PX: f64 = 1.0;
/// The official cycle radius of cloud↔cloud registration, in source units (`≤`).
pub const CYCLE_RADIUS_3D: f64 = 0.02;
/// Source points queried when a cloud source gets no queries: at most this many, evenly
/// spaced in file order.
pub const MAX_POINT_QUERIES: usize = 2000;

/// Which side of a request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Which {
    /// The side the queries are on.
    Source,
    /// The side they are matched into.
    Target,
}

impl fmt::Display for Which {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Source => "source",
            Self::Target => "target",
        })
    }
}

/// One side of a request, borrowed from the caller (a decoded file, shared memory).
#[derive(Clone, Copy, Debug)]
pub enum Side<'a> {
    /// RGB8 pixels, row-major, 3 bytes a pixel.
    Image {
        /// Pixels per row.
        width: usize,
        /// Rows.
        height: usize,
        /// `width · height · 3` bytes.
        rgb: &'a [u8],
    },
    /// Points in the cloud's own units (e.g. metres).
    Cloud(&'a [[f32; 3]]),
    /// Points in the cloud's own units, in double precision (as a file stores them):
    /// prepared by [`prepare_cloud_f64`](crate::prepare_cloud_f64), in f64 unless every
    /// value is an f32 one.
    CloudF64(&'a [[f64; 3]]),
}

/// Where the queries are.
#[derive(Clone, Debug, PartialEq)]
pub enum Queries {
    /// Pixels of the source image, in its own resolution.
    Pixels(Queries2d),
    /// The official integer grid on the source image, every `step` pixels.
    PixelGrid {
        /// Pixels between grid points.
        step: usize,
    },
    /// img2img cycle mode: the official grid laid on the network image, every `step`
    /// network pixels (only kept queries are returned, scaled back to image A).
    NetworkGrid {
        /// Network pixels between grid points.
        step: usize,
    },
    /// Points in the source cloud's units.
    Points(Vec<[f64; 3]>),
    /// At most `max` source points, evenly spaced in file order.
    SourcePoints {
        /// The most points to query.
        max: usize,
    },
    /// image→image: `count` keypoints sampled by coarse confidence from the centres of
    /// `cell`-pixel cells of the network image (the official keypoint selection,
    /// [`sample_keypoints`]; defaults [`crate::KEYPOINT_CELL`], [`crate::KEYPOINT_COUNT`]); they are
    /// matched in the request's mode as sub-pixel queries of the source image.
    Keypoints {
        /// Network pixels per grid cell.
        cell: usize,
        /// Keypoints to sample.
        count: usize,
        /// Seeds the sampling.
        seed: u64,
    },
}

/// How the matches are made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mode {
    /// One forward, every query kept.
    Coarse,
    /// image→image only: coarse, then refined in full-resolution crops, as the
    /// [`Refinement`] says (`Refinement::default()`: the official `coarse_to_fine`;
    /// [`crate::Selection::Confidence`]: `conf_coarse_to_fine`).
    CoarseToFine(Refinement),
    /// image→image and cloud→cloud: matched there and back, a query kept when it returns
    /// within `radius` (network pixels for images, source units for clouds; `None`: the
    /// official [`CYCLE_RADIUS_PX`] / [`CYCLE_RADIUS_3D`]).
    Cycle {
        /// The radius, or `None` for the official one.
        radius: Option<f64>,
    },
}

/// How a request runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Seeds the serialization shuffle of the source cloud; the target's gets `seed + 1`.
    pub seed: u64,
    /// Worker threads (at least 1).
    pub threads: usize,
    /// Queries per decoder pass (at least 1).
    pub query_chunk: usize,
    /// Voxel size of the point grid, in the units the model sees (see [`VOXEL_SIZE`]).
    pub voxel_size: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            seed: 0,
            threads: 1,
            query_chunk: ForwardOptions::default().query_chunk,
            voxel_size: VOXEL_SIZE,
        }
    }
}

impl Settings {
    /// The model's forward options: the seed rule (`seed` for the source cloud, `seed + 1`
    /// for the target) and the threads and query chunk.
    pub fn forward_options(&self) -> ForwardOptions {
        ForwardOptions {
            par: Par::threads(self.threads.max(1)),
            query_chunk: self.query_chunk.max(1),
            src_schedule: OrderSchedule::Seeded(self.seed),
            tgt_schedule: OrderSchedule::Seeded(self.seed.wrapping_add(1)),
            ..ForwardOptions::default()
        }
    }
}

/// One correspondence request.
#[derive(Clone, Debug)]
pub struct Request<'a> {
    /// The side the queries are on.
    pub source: Side<'a>,
    /// The side they are matched into.
    pub target: Side<'a>,
    /// Where the queries are.
    pub queries: Queries,
    /// How the matches are made.
    pub mode: Mode,
    /// How it runs.
    pub settings: Settings,
}

/// What a side became for the model, for reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Prepared {
    /// An image, resized to the network size.
    Image {
        /// The image's own width.
        width: usize,
        /// The image's own height.
        height: usize,
    },
    /// A cloud, normalised to the unit sphere.
    Cloud {
        /// Its points.
        points: usize,
        /// What normalisation removed.
        meta: NormMeta,
    },
}

/// The result of a request.
#[derive(Clone, Debug)]
pub struct Response {
    /// The kept matches, in the user's units; `index` names each one's query.
    pub matches: MatchSet,
    /// What the source became.
    pub source: Prepared,
    /// What the target became.
    pub target: Prepared,
}

impl Request<'_> {
    /// The number of queries, when it is known before the run (not for a network grid,
    /// laid on the network image, nor for sampled keypoints).
    ///
    /// # Errors
    /// As [`grid_queries`] for a pixel grid that fits no point.
    pub fn query_count(&self) -> Result<Option<usize>, PipelineError> {
        Ok(match (&self.queries, self.source) {
            (Queries::Pixels(q), _) => Some(q.len()),
            (Queries::Points(q), _) => Some(q.len()),
            (Queries::PixelGrid { step }, Side::Image { width, height, .. }) => {
                Some(grid_queries(width, height, *step)?.len())
            }
            (Queries::SourcePoints { max }, Side::Cloud(points)) => Some(points.len().min(*max)),
            (Queries::SourcePoints { max }, Side::CloudF64(points)) => Some(points.len().min(*max)),
            _ => None,
        })
    }
}

/// A side as the model takes it.
enum Ready {
    Image(PreparedImage),
    Cloud(PreparedCloud),
}

impl Ready {
    fn sided(&self) -> Sided<'_> {
        match self {
            Self::Image(i) => i.into(),
            Self::Cloud(c) => c.into(),
        }
    }

    fn summary(&self) -> Prepared {
        match self {
            Self::Image(i) => {
                let (width, height) = i.original_size();
                Prepared::Image { width, height }
            }
            Self::Cloud(c) => c.summary(),
        }
    }
}

/// Prepares `side` as [`Which`] side, next to an `other` side that is an image or not
/// (the official pre-processing grids a cloud differently for 2D-3D and 3D-3D, and resizes
/// an image differently for 2D-2D and 2D-3D).
fn ready(
    model: &UniCorrn,
    which: Which,
    side: Side<'_>,
    other_is_image: bool,
    voxel_size: f64,
) -> Result<Ready, PipelineError> {
    let prepared = match side {
        // The official 2D-2D and 2D-3D code prepare an image differently (spec §8.1; the
        // 2D-3D datasets resize the uint8 image with antialiasing).
        Side::Image { width, height, rgb } => if other_is_image {
            prepare_image(width, height, rgb, model.network_size())
        } else {
            prepare_image_2d3d(width, height, rgb, model.network_size())
        }
        .map(Ready::Image)
        .map_err(|e| PipelineError::Image(Box::new(e))),
        Side::Cloud(points) => {
            // Named "cloud": the side is added in front ("source cloud: point 3 …").
            prepare_cloud(InputName::Cloud, points, role(other_is_image), voxel_size)
                .map(Ready::Cloud)
        }
        Side::CloudF64(points) => {
            prepare_cloud_f64(InputName::Cloud, points, role(other_is_image), voxel_size)
                .map(Ready::Cloud)
        }
    };
    prepared.map_err(|error| PipelineError::Side {
        side: which,
        error: Box::new(error),
    })
}

/// How the official pre-processing grids a cloud next to an image or not.
fn role(other_is_image: bool) -> CloudRole {
    if other_is_image {
        CloudRole::Localisation
    } else {
        CloudRole::Registration
    }
}

/// At most `max` of `points`, evenly spaced in order (all of them when there are fewer).
///
/// # Errors
/// [`PipelineError::Input`] for `max = 0`.
pub fn evenly_spaced<T: Copy>(points: &[T], max: usize) -> Result<Vec<T>, PipelineError> {
    if max == 0 {
        return Err(PipelineError::input(
            InputName::Queries,
            "at least one source point must be queried",
        ));
    }
    if points.len() <= max {
        return Ok(points.to_vec());
    }
    Ok((0..max).map(|i| points[i * points.len() / max]).collect())
}

/// The backbone outputs of a request's two sides: offered to [`run_with`] by a caller that
/// kept them from an earlier request on the same inputs, and handed back by it.
#[derive(Clone, Debug, Default)]
pub struct SideEncodings {
    /// The source side's.
    pub source: Option<Arc<Encoding>>,
    /// The target side's.
    pub target: Option<Arc<Encoding>>,
}

/// Runs `request` through the pipeline of its direction.
///
/// # Errors
/// [`PipelineError::Side`] when a side cannot be prepared (the inner error says why);
/// [`PipelineError::Input`] for queries or a mode the direction does not take; the
/// pipeline's own errors otherwise.
pub fn run(model: &UniCorrn, request: &Request<'_>) -> Result<Response, PipelineError> {
    run_with(model, request, SideEncodings::default()).map(|(response, _)| response)
}

/// [`run`], with the sides' encodings from an earlier request where the caller kept them:
/// a side with an offered encoding skips its backbone. The answer is the same, bit for bit.
/// Returns, with the response, each side's encoding under this request's settings (the
/// offered one or the one made), for the caller to keep. An offered encoding that does not
/// fit its side (an image's for a cloud, a cloud's made with another schedule) is not used.
///
/// The caller vouches that an offered encoding is of the same input, prepared the same
/// way: next to the same kind of other side (2D-2D and 2D-3D resize an image differently,
/// 2D-3D and 3D-3D grid a cloud differently), and for a cloud with the same voxel size.
///
/// # Errors
/// As [`run`].
pub fn run_with(
    model: &UniCorrn,
    request: &Request<'_>,
    offered: SideEncodings,
) -> Result<(Response, SideEncodings), PipelineError> {
    let Request {
        source,
        target,
        queries,
        mode,
        settings,
    } = request;
    let is_image = |s: &Side<'_>| matches!(s, Side::Image { .. });
    let src = ready(
        model,
        Which::Source,
        *source,
        is_image(target),
        settings.voxel_size,
    )?;
    let tgt = ready(
        model,
        Which::Target,
        *target,
        is_image(source),
        settings.voxel_size,
    )?;
    let forward = settings.forward_options();
    if let Some(e) = offered.source {
        src.sided().offer(e, &forward.src_schedule);
    }
    if let Some(e) = offered.target {
        tgt.sided().offer(e, &forward.tgt_schedule);
    }
    let matches = match (&src, &tgt) {
        (Ready::Image(a), Ready::Image(b)) => match_images(model, a, b, queries, *mode, &forward)?,
        (Ready::Image(a), Ready::Cloud(b)) => {
            only_coarse(*mode, "image → cloud")?;
            locate(model, a, b, &pixel_queries(queries, a)?, &forward)?
        }
        (Ready::Cloud(a), Ready::Image(b)) => {
            only_coarse(*mode, "cloud → image")?;
            locate_reverse(model, a, b, &point_queries(queries, source)?, &forward)?
        }
        (Ready::Cloud(a), Ready::Cloud(b)) => {
            let cycle = match mode {
                Mode::Coarse => None,
                Mode::Cycle { radius } => Some(radius.unwrap_or(CYCLE_RADIUS_3D)),
                Mode::CoarseToFine(_) => {
                    return Err(PipelineError::input(
                        InputName::Mode,
                        "coarse-to-fine refines image matches; cloud → cloud takes coarse or cycle",
                    ));
                }
            };
            register(
                model,
                a,
                b,
                &point_queries(queries, source)?,
                cycle,
                &forward,
            )?
        }
    };
    let encodings = SideEncodings {
        source: src.sided().fitting(&forward.src_schedule),
        target: tgt.sided().fitting(&forward.tgt_schedule),
    };
    let response = Response {
        matches,
        source: src.summary(),
        target: tgt.summary(),
    };
    Ok((response, encodings))
}

fn only_coarse(mode: Mode, direction: &str) -> Result<(), PipelineError> {
    match mode {
        Mode::Coarse => Ok(()),
        _ => Err(PipelineError::input(
            InputName::Mode,
            format!("{direction} takes only coarse matching"),
        )),
    }
}

/// The image → image pipeline of `mode` over `queries` of `a`.
pub(crate) fn match_images(
    model: &UniCorrn,
    a: &PreparedImage,
    b: &PreparedImage,
    queries: &Queries,
    mode: Mode,
    forward: &ForwardOptions,
) -> Result<MatchSet, PipelineError> {
    if let (Mode::Cycle { radius }, Queries::NetworkGrid { step }) = (mode, queries) {
        let radius = radius.unwrap_or(CYCLE_RADIUS_PX);
        return match_cycle(model, a, b, None, *step, radius, forward);
    }
    let queries = match queries {
        Queries::Keypoints { cell, count, seed } => {
            sample_keypoints(model, a, b, *cell, *count, *seed, forward)?
        }
        other => pixel_queries(other, a)?,
    };
    match mode {
        Mode::Coarse => match_coarse(model, a, b, &queries, forward),
        Mode::CoarseToFine(refinement) => {
            match_coarse_to_fine(model, a, b, &queries, &refinement, forward)
        }
        // Explicit queries: the network grid step is unused.
        Mode::Cycle { radius } => {
            let radius = radius.unwrap_or(CYCLE_RADIUS_PX);
            match_cycle(
                model,
                a,
                b,
                Some(&queries),
                CYCLE_GRID_STEP,
                radius,
                forward,
            )
        }
    }
}

/// The queries of an image source as pixels of it.
fn pixel_queries(queries: &Queries, image: &PreparedImage) -> Result<Queries2d, PipelineError> {
    match queries {
        Queries::Pixels(q) => Ok(q.clone()),
        Queries::PixelGrid { step } => {
            let (width, height) = image.original_size();
            Ok(Queries2d::Integer(grid_queries(width, height, *step)?))
        }
        Queries::NetworkGrid { .. } => Err(PipelineError::input(
            InputName::Queries,
            "a network grid is laid only in image → image cycle mode",
        )),
        Queries::Keypoints { .. } => Err(PipelineError::input(
            InputName::Queries,
            "keypoints are sampled only for an image → image pair",
        )),
        Queries::Points(_) | Queries::SourcePoints { .. } => Err(PipelineError::input(
            InputName::Queries,
            "points were given, but the source is an image (expected pixels)",
        )),
    }
}

/// The queries of a cloud source as points of it.
fn point_queries(queries: &Queries, source: &Side<'_>) -> Result<Vec<[f64; 3]>, PipelineError> {
    match (queries, source) {
        (Queries::Points(q), _) => Ok(q.clone()),
        (Queries::SourcePoints { max }, Side::Cloud(points)) => Ok(evenly_spaced(points, *max)?
            .iter()
            .map(|p| p.map(f64::from))
            .collect()),
        (Queries::SourcePoints { max }, Side::CloudF64(points)) => evenly_spaced(points, *max),
        _ => Err(PipelineError::input(
            InputName::Queries,
            "pixels were given, but the source is a cloud (expected points)",
        )),
    }
}
