//! 2D↔2D matching as the official inference helpers run it: coarse (`coarse_only`),
//! coarse-to-fine (`coarse_to_fine`, spec §8.3) and cycle-consistent
//! (`cycle_uniform_grid_inference` / `cycle_coarse_inference`, §8.4).

use unicorrn_model::{
    ForwardOptions, Input, PlanarImage, UniCorrn, corr_to_pixels, downscale_int_queries,
    downscale_queries, resize_bilinear, upscale_int_queries, upscale_predictions,
};
use unicorrn_nn::NoProbe;
use unicorrn_tensor::Mat;

use crate::encodings;
use crate::fine;
use crate::finite;
use crate::select::{
    KEYPOINT_TEMPERATURE, Refinement, Selection, keypoint_grid, sample_by_confidence,
    select_by_confidence,
};
use crate::{Coords, InputName, MatchSet, PipelineError, PreparedImage};

/// Query pixels of the source image in its own resolution.
///
/// The official helpers take int32 queries (the README's `init_query_points`); scaling them
/// to the network truncates toward zero. Sub-pixel queries are scaled without rounding.
#[derive(Clone, Debug, PartialEq)]
pub enum Queries2d {
    /// Integer pixels (as the official examples pass them).
    Integer(Vec<[i32; 2]>),
    /// Sub-pixel positions.
    Subpixel(Vec<[f64; 2]>),
}

impl Queries2d {
    /// Number of queries.
    pub fn len(&self) -> usize {
        match self {
            Self::Integer(q) => q.len(),
            Self::Subpixel(q) => q.len(),
        }
    }

    /// `true` when there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The queries as f64 pixels.
    pub fn to_f64(&self) -> Vec<[f64; 2]> {
        match self {
            Self::Integer(q) => q
                .iter()
                .map(|&[x, y]| [f64::from(x), f64::from(y)])
                .collect(),
            Self::Subpixel(q) => q.clone(),
        }
    }
}

/// The official query grid `init_query_points(h, w, g)` (§8.2): `(x, y) = (i·g, j·g)` for
/// `j < h/g`, `i < w/g`, row-major, top-left aligned.
///
/// # Errors
/// [`PipelineError::Input`] for `g = 0` or a grid with no point.
pub fn grid_queries(width: usize, height: usize, g: usize) -> Result<Vec<[i32; 2]>, PipelineError> {
    if g == 0 {
        return Err(PipelineError::input(
            InputName::Grid,
            "the grid step must be at least 1 pixel",
        ));
    }
    let (cols, rows) = (width / g, height / g);
    if cols == 0 || rows == 0 {
        return Err(PipelineError::input(
            InputName::Grid,
            format!("a {g}-pixel grid has no point in a {width}×{height} image"),
        ));
    }
    let to_i32 = |v: usize| {
        i32::try_from(v)
            .map_err(|_| PipelineError::input(InputName::Grid, "the image is too large"))
    };
    let mut out = Vec::with_capacity(rows * cols);
    for j in 0..rows {
        for i in 0..cols {
            out.push([to_i32(i * g)?, to_i32(j * g)?]);
        }
    }
    Ok(out)
}

/// User queries in network pixels, by the official dtype rules: integer queries are
/// truncated toward zero, sub-pixel ones are not. Both must lie on the image, edges
/// included: `[0, W] × [0, H]` (`unicorrn_protocol::rules`; x = W is the right edge of the
/// last pixel).
pub(crate) fn to_network(
    queries: &Queries2d,
    image: &PreparedImage,
) -> Result<Vec<[f32; 2]>, PipelineError> {
    if queries.is_empty() {
        return Err(PipelineError::input(
            InputName::Queries,
            "no query points were given",
        ));
    }
    let (w, h) = image.original_size();
    let net = image.network_size();
    match queries {
        Queries2d::Integer(q) => Ok(downscale_int_queries(q, (w, h), net)?
            .into_iter()
            .map(|[x, y]| [x as f32, y as f32])
            .collect()),
        Queries2d::Subpixel(q) => Ok(downscale_queries(q, (w, h), net)?),
    }
}

pub(crate) fn query_mat(q: &[[f32; 2]]) -> Result<Mat, PipelineError> {
    Mat::from_vec(q.iter().flatten().copied().collect(), q.len(), 2)
        .map_err(|e| PipelineError::input(InputName::Queries, e.to_string()))
}

/// Normalised image predictions `(x/W, y/H)` to pixels of an image of `size`, through the
/// network pixels first, in f32, as `coarse_matching` computes `corr·(W,H)·(W2/W, H2/H)`.
pub(crate) fn to_image_pixels(
    corr: &Mat,
    network: (usize, usize),
    size: (usize, usize),
) -> Vec<[f32; 2]> {
    let px = corr_to_pixels(corr, network.0, network.1);
    upscale_predictions(&pairs(&px), size, network)
}

/// The rows of an `(N, 2)` matrix.
fn pairs(m: &Mat) -> Vec<[f32; 2]> {
    m.as_ref().iter_rows().map(|r| [r[0], r[1]]).collect()
}

fn widen(p: &[[f32; 2]]) -> Vec<[f64; 2]> {
    p.iter()
        .map(|&[x, y]| [f64::from(x), f64::from(y)])
        .collect()
}

/// The coarse step (`coarse_only`): both images at the network size, one forward,
/// predictions in `b`'s own pixels, not rounded. Every query is kept.
///
/// # Errors
/// [`PipelineError::Preprocess`] for a query outside `a`; [`PipelineError::Model`].
pub fn match_coarse(
    model: &UniCorrn,
    a: &PreparedImage,
    b: &PreparedImage,
    queries: &Queries2d,
    options: &ForwardOptions,
) -> Result<MatchSet, PipelineError> {
    let net_queries = to_network(queries, a)?;
    let out = encodings::correspond(
        model,
        a.into(),
        b.into(),
        query_mat(&net_queries)?.as_ref(),
        options,
    )?;
    let out = finite::model_output(out, "the model (image A → image B)")?;
    let preds = to_image_pixels(&out.corr, b.network_size(), b.original_size());
    MatchSet {
        queries: Coords::Pixels(queries.to_f64()),
        matches: Coords::Pixels(widen(&preds)),
        confidence: out.info,
        index: (0..queries.len()).collect(),
    }
    .checked("scaling the matches to image B's pixels")
}

/// Coarse, then refined in crops of the full-resolution images (§8.3), as `refinement`
/// says: which coarse matches are refined ([`Selection`]: all, as `coarse_to_fine`, or the
/// confident ones, as `conf_coarse_to_fine`), the crop planner's knobs and the sub-pixel
/// scale. The coarse predictions are rounded half-to-even first, as the official code does.
/// Every returned match's `index` names its query in `queries`.
///
/// # Errors
/// As [`match_coarse`]; [`PipelineError::Input`] for a sub-pixel scale that does not divide
/// the network size; [`PipelineError::Fine`] when an image is smaller than a crop.
pub fn match_coarse_to_fine(
    model: &UniCorrn,
    a: &PreparedImage,
    b: &PreparedImage,
    queries: &Queries2d,
    refinement: &Refinement,
    options: &ForwardOptions,
) -> Result<MatchSet, PipelineError> {
    let window = crop_window(a.network_size(), refinement.subpixel_scale)?;
    let coarse = match_coarse(model, a, b, queries, options)?;
    let Coords::Pixels(coarse_px) = &coarse.matches else {
        return Err(PipelineError::input(
            InputName::Matches,
            "coarse matches are not pixels",
        ));
    };
    let chosen: Vec<usize> = match refinement.selection {
        Selection::All => (0..queries.len()).collect(),
        Selection::Confidence { threshold, top_k } => {
            select_by_confidence(&coarse.confidence, threshold, top_k)
        }
    };
    let all = queries.to_f64();
    let chosen_queries: Vec<[f64; 2]> = chosen.iter().map(|&i| all[i]).collect();
    let rounded: Vec<[f64; 2]> = chosen
        .iter()
        .map(|&i| coarse_px[i].map(|v| f64::from((v as f32).round_ties_even())))
        .collect();
    let scale = refinement.subpixel_scale;
    let network = a.network_size();
    let mut run = |crop1: &PlanarImage,
                   crop2: &PlanarImage,
                   local: &[[f64; 2]]|
     -> Result<(Vec<[f32; 2]>, Vec<f32>), PipelineError> {
        let img1 = network_crop(crop1, network)?;
        let img2 = network_crop(crop2, network)?;
        // The official `queries * subpixel_scale`, in the upsampled crop's pixels.
        let q: Vec<[f32; 2]> = local
            .iter()
            .map(|&[x, y]| [x as f32 * scale as f32, y as f32 * scale as f32])
            .collect();
        let out = model.forward(
            Input::Image(&img1),
            Input::Image(&img2),
            query_mat(&q)?.as_ref(),
            options,
            &mut NoProbe,
        )?;
        let out = finite::model_output(out, "the model (crop of A → crop of B)")?;
        let preds = (0..out.corr.rows())
            .map(|i| {
                let r = out.corr.row(i);
                [r[0], r[1]]
            })
            .collect();
        Ok((preds, out.info))
    };
    // The crops come from the normalised full-resolution images, as the reference crops
    // the normalised tensor: made here, for this mode only.
    let (full_a, full_b) = (
        unicorrn_model::normalize_imagenet(&a.full),
        unicorrn_model::normalize_imagenet(&b.full),
    );
    let fine = fine::coarse_to_fine(
        &full_a,
        &full_b,
        &chosen_queries,
        &rounded,
        window,
        &refinement.fine,
        &mut run,
    )
    .map_err(|e| match e {
        fine::CoarseToFineError::Fine(e) => PipelineError::Fine(e),
        fine::CoarseToFineError::Model { error, .. } => error,
    })?;
    MatchSet {
        queries: Coords::Pixels(fine.queries),
        matches: Coords::Pixels(fine.matches),
        confidence: fine.info,
        index: fine.query_index.iter().map(|&i| chosen[i]).collect(),
    }
    .checked("refining the matches in crops")
}

/// The crop size of sub-pixel scale `s`: the network size over `s` (the official
/// `get_HW_resolution(subpixel_scale=s)`), refused unless `s` divides both sides, so that
/// the upsampled crop is the network size exactly.
fn crop_window((w, h): (usize, usize), s: usize) -> Result<(usize, usize), PipelineError> {
    if s == 0 || w % s != 0 || h % s != 0 {
        return Err(PipelineError::input(
            InputName::Mode,
            format!("a sub-pixel scale of {s} does not divide the network size {w}×{h}"),
        ));
    }
    Ok((w / s, h / s))
}

/// A crop as the network takes it: upsampled to the network size first when it is smaller
/// (sub-pixel scale above 1; bilinear as `F.interpolate(scale_factor=s)`, whose ratio the
/// sizes give exactly since `s` divides them).
fn network_crop(
    crop: &PlanarImage,
    (w, h): (usize, usize),
) -> Result<unicorrn_model::ImageInput, PipelineError> {
    let crop_error = |e: String| PipelineError::input(InputName::Crop, e);
    let sized = resize_bilinear(crop, h, w).map_err(|e| crop_error(e.to_string()))?;
    sized.into_vit().map_err(|e| crop_error(e.to_string()))
}

/// The official keypoint selection's queries (`keypoint_selection_coarse_to_fine`): the
/// centres of `cell`-pixel cells of the network image ([`keypoint_grid`]) are matched once
/// at the network size, and `count` of them are sampled without replacement with
/// probabilities `softmax(info / 0.2)` ([`sample_by_confidence`], seeded), most probable
/// key first. They come back in `a`'s own pixels (`grid · (W1/W)` in f32), as sub-pixel
/// queries for a coarse or coarse-to-fine match. (The official function computes a
/// top-k selection by `conf_threshold` first, which the sampling then overwrites: it has
/// no effect, and is not reproduced.)
///
/// # Errors
/// [`PipelineError::Input`] when no cell fits the network image or `count` is 0;
/// [`PipelineError::Model`].
pub fn sample_keypoints(
    model: &UniCorrn,
    a: &PreparedImage,
    b: &PreparedImage,
    cell: usize,
    count: usize,
    seed: u64,
    options: &ForwardOptions,
) -> Result<Queries2d, PipelineError> {
    let grid = keypoint_grid(a.network_size(), cell);
    if grid.is_empty() || count == 0 {
        return Err(PipelineError::input(
            InputName::Queries,
            format!(
                "keypoint selection needs at least one {cell}-pixel cell of the {}×{} network image and a count of at least 1 (got {count})",
                a.network_size().0,
                a.network_size().1
            ),
        ));
    }
    let out = encodings::correspond(
        model,
        a.into(),
        b.into(),
        query_mat(&grid)?.as_ref(),
        options,
    )?;
    let out = finite::model_output(out, "the model (keypoint grid of A → image B)")?;
    let picked = sample_by_confidence(&out.info, count, KEYPOINT_TEMPERATURE, seed);
    let in_a = upscale_predictions(&grid, a.original_size(), a.network_size());
    Ok(Queries2d::Subpixel(
        picked.iter().map(|&i| in_a[i].map(f64::from)).collect(),
    ))
}

/// Cycle-consistent matching (§8.4): matches `a → b → a` over one encoding and keeps the
/// queries that come back within `radius_px` network pixels (strict).
///
/// `queries = None` is the official uniform grid (`init_query_points` at the network size
/// with step `grid`); user queries are scaled to the network and rounded, as
/// `cycle_coarse_inference` does. Kept grid queries are scaled back by truncation.
///
/// # Errors
/// As [`match_coarse`].
pub fn match_cycle(
    model: &UniCorrn,
    a: &PreparedImage,
    b: &PreparedImage,
    queries: Option<&Queries2d>,
    grid: usize,
    radius_px: f64,
    options: &ForwardOptions,
) -> Result<MatchSet, PipelineError> {
    let net_a = a.network_size();
    let (orig_a, orig_b) = (a.original_size(), b.original_size());
    let net_queries: Vec<[i32; 2]> = match queries {
        None => grid_queries(net_a.0, net_a.1, grid)?,
        Some(q) => {
            if q.is_empty() {
                return Err(PipelineError::input(
                    InputName::Queries,
                    "no query points were given",
                ));
            }
            downscale_queries(&q.to_f64(), orig_a, net_a)?
                .into_iter()
                .map(|p| p.map(|v| v.round_ties_even() as i32))
                .collect()
        }
    };
    let qf: Vec<[f32; 2]> = net_queries
        .iter()
        .map(|&[x, y]| [x as f32, y as f32])
        .collect();
    let [ea, eb] = encodings::pair(model, a.into(), b.into(), options)?;
    let (fwd, back) =
        model.correspond_bidirectional(&ea, &eb, query_mat(&qf)?.as_ref(), options)?;
    let fwd = finite::model_output(fwd, "the model (image A → image B)")?;
    // A NaN returned match would silently fail the radius test: refused as well.
    let back = finite::model_output(back, "the model (back from image B → image A)")?;
    let returned = pairs(&corr_to_pixels(&back.corr, net_a.0, net_a.1));
    let mut kept = Vec::new();
    for (i, (q, [bx, by])) in qf.iter().zip(returned).enumerate() {
        let d = f64::from(((bx - q[0]).powi(2) + (by - q[1]).powi(2)).sqrt());
        if d < radius_px {
            kept.push(i);
        }
    }
    let preds = to_image_pixels(&fwd.corr, b.network_size(), orig_b);
    let kept_queries: Vec<[f64; 2]> = match queries {
        None => {
            let ints: Vec<[i32; 2]> = kept.iter().map(|&i| net_queries[i]).collect();
            upscale_int_queries(&ints, orig_a, net_a)?
                .into_iter()
                .map(|[x, y]| [f64::from(x), f64::from(y)])
                .collect()
        }
        Some(q) => {
            let f = q.to_f64();
            kept.iter().map(|&i| f[i]).collect()
        }
    };
    MatchSet {
        queries: Coords::Pixels(kept_queries),
        matches: Coords::Pixels(kept.iter().map(|&i| preds[i].map(f64::from)).collect()),
        confidence: kept.iter().map(|&i| fwd.info[i]).collect(),
        index: kept,
    }
    .checked("scaling the matches to image B's pixels")
}
