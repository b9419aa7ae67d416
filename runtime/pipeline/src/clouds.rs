//! The directions with a point cloud: 2D→3D localisation (img2pcd), 3D→2D (pcd2img) and
//! 3D↔3D registration (pcd2pcd) with the official cycle filter (spec §8.5, §8.6).

use unicorrn_model::{ForwardOptions, Input, UniCorrn};
use unicorrn_nn::NoProbe;
use unicorrn_ptv3::OrderSchedule;
use unicorrn_tensor::Mat;

use crate::encodings;
use crate::finite;
use crate::images::{query_mat, to_image_pixels, to_network};
use crate::{Coords, InputName, MatchSet, PipelineError, PreparedCloud, PreparedImage, Queries2d};

fn points_mat(p: &[[f32; 3]]) -> Result<Mat, PipelineError> {
    if p.is_empty() {
        return Err(PipelineError::input(
            InputName::Queries,
            "no query points were given",
        ));
    }
    // The one rule for point queries (`unicorrn_protocol::rules`): finite coordinates.
    if let Some(i) = p
        .iter()
        .position(|q| !unicorrn_protocol::point_query_valid(q))
    {
        return Err(PipelineError::input(
            InputName::Queries,
            format!("query {i} is not finite: {:?}", p[i]),
        ));
    }
    Mat::from_vec(p.iter().flatten().copied().collect(), p.len(), 3)
        .map_err(|e| PipelineError::input(InputName::Queries, e.to_string()))
}

/// Point queries (checked by [`points_mat`]) in `cloud`'s normalised
/// frame. A finite query far enough from a small cloud overflows there: refused by name.
fn normalise_queries(
    cloud: &PreparedCloud,
    queries: &[[f64; 3]],
) -> Result<Vec<[f32; 3]>, PipelineError> {
    check_point_queries(queries)?;
    let normalised = cloud.normalize_f64(queries);
    if let Some(i) = normalised
        .iter()
        .position(|q| q.iter().any(|v| !v.is_finite()))
    {
        return Err(PipelineError::input(
            InputName::Queries,
            format!(
                "query {i} {:?} is too far from the cloud (centroid {:?}, radius {}): \
                 normalised by its radius it overflows",
                queries[i], cloud.meta.centroid, cloud.meta.length
            ),
        ));
    }
    Ok(normalised)
}

/// The point queries' rule (`unicorrn_protocol::rules`: finite coordinates), on f64.
fn check_point_queries(p: &[[f64; 3]]) -> Result<(), PipelineError> {
    if p.is_empty() {
        return Err(PipelineError::input(
            InputName::Queries,
            "no query points were given",
        ));
    }
    match p.iter().position(|q| q.iter().any(|v| !v.is_finite())) {
        Some(i) => Err(PipelineError::input(
            InputName::Queries,
            format!("query {i} is not finite: {:?}", p[i]),
        )),
        None => Ok(()),
    }
}

fn rows3(m: &Mat) -> Vec<[f32; 3]> {
    (0..m.rows())
        .map(|i| {
            let r = m.row(i);
            [r[0], r[1], r[2]]
        })
        .collect()
}
/// Image pixels to cloud points (img2pcd): `queries` in the image's own pixels (scaled to
/// the network as in [`match_coarse`](crate::match_coarse)); matches in the cloud's own
/// frame (de-normalised).
///
/// # Errors
/// [`PipelineError::Preprocess`] for a query outside the image; [`PipelineError::Model`].
pub fn locate(
    model: &UniCorrn,
    image: &PreparedImage,
    cloud: &PreparedCloud,
    queries: &Queries2d,
    options: &ForwardOptions,
) -> Result<MatchSet, PipelineError> {
    let net = to_network(queries, image)?;
    let out = encodings::correspond(
        model,
        image.into(),
        cloud.into(),
        query_mat(&net)?.as_ref(),
        options,
    )?;
    let out = finite::model_output(out, "the model (image → cloud)")?;
    let matches = cloud.denormalize_f64(&rows3(&out.corr));
    MatchSet {
        queries: Coords::Pixels(queries.to_f64()),
        matches: Coords::Points(matches),
        confidence: out.info,
        index: (0..queries.len()).collect(),
    }
    .checked("de-normalising the matches into the cloud's frame")
}

/// Cloud points to image pixels (pcd2img): `queries` in the cloud's own frame; matches in
/// the image's own pixels (not clamped: a match may fall just outside the image).
///
/// # Errors
/// [`PipelineError::Input`] for no or non-finite queries; [`PipelineError::Model`].
pub fn locate_reverse(
    model: &UniCorrn,
    cloud: &PreparedCloud,
    image: &PreparedImage,
    queries: &[[f64; 3]],
    options: &ForwardOptions,
) -> Result<MatchSet, PipelineError> {
    let normalised = normalise_queries(cloud, queries)?;
    let out = encodings::correspond(
        model,
        cloud.into(),
        image.into(),
        points_mat(&normalised)?.as_ref(),
        options,
    )?;
    let out = finite::model_output(out, "the model (cloud → image)")?;
    let preds = to_image_pixels(&out.corr, image.network_size(), image.original_size());
    MatchSet {
        queries: Coords::Points(queries.to_vec()),
        matches: Coords::Pixels(preds.iter().map(|p| p.map(f64::from)).collect()),
        confidence: out.info,
        index: (0..queries.len()).collect(),
    }
    .checked("scaling the matches to the image's pixels")
}

/// Cloud to cloud (pcd2pcd): `queries` in the source's own frame, matches in the target's.
/// With `cycle_radius = Some(r)` the official cycle filter runs (§8.5): the predictions are
/// matched back into the source (a second full forward with the roles swapped and schedules
/// `seed + 2`, `seed + 3`) and only queries that return within `r` (source units,
/// non-strict; the official value is 0.02) are kept.
///
/// # Errors
/// [`PipelineError::Input`] for no or non-finite queries; [`PipelineError::Model`].
pub fn register(
    model: &UniCorrn,
    src: &PreparedCloud,
    tgt: &PreparedCloud,
    queries: &[[f64; 3]],
    cycle_radius: Option<f64>,
    options: &ForwardOptions,
) -> Result<MatchSet, PipelineError> {
    let normalised = normalise_queries(src, queries)?;
    let forward = encodings::correspond(
        model,
        src.into(),
        tgt.into(),
        points_mat(&normalised)?.as_ref(),
        options,
    )?;
    let forward = finite::model_output(forward, "the model (source cloud → target cloud)")?;
    let matches = tgt.denormalize_f64(&rows3(&forward.corr));
    let mut kept: Vec<usize> = (0..queries.len()).collect();
    if let Some(radius) = cycle_radius {
        let back_options = ForwardOptions {
            src_schedule: shifted(&options.src_schedule, 2),
            tgt_schedule: shifted(&options.tgt_schedule, 2),
            ..options.clone()
        };
        let back = model.forward(
            Input::Cloud(&tgt.batch),
            Input::Cloud(&src.batch),
            forward.corr.as_ref(),
            &back_options,
            &mut NoProbe,
        )?;
        // A NaN returned point would silently fail the radius test: refused as well.
        let back = finite::model_output(back, "the model (back from target → source)")?;
        let returned = src.denormalize_f64(&rows3(&back.corr));
        // The official filter compares against the de-normalised source points: in f32 for
        // an f32 cloud (its de-normalised points are f32 values), in f64 for an f64 one.
        let origin = src.denormalize_f64(&normalised);
        kept.retain(|&i| {
            let d = if src.is_wide() {
                (0..3)
                    .map(|a| (returned[i][a] - origin[i][a]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            } else {
                f64::from(
                    (0..3)
                        .map(|a| (returned[i][a] as f32 - origin[i][a] as f32).powi(2))
                        .sum::<f32>()
                        .sqrt(),
                )
            };
            d <= radius
        });
    }
    MatchSet {
        queries: Coords::Points(kept.iter().map(|&i| queries[i]).collect()),
        matches: Coords::Points(kept.iter().map(|&i| matches[i]).collect()),
        confidence: kept.iter().map(|&i| forward.info[i]).collect(),
        index: kept,
    }
    .checked("de-normalising the matches into the target cloud's frame")
}

/// A seeded schedule moved on by `by` (the backward pass draws new orders); explicit
/// orders are kept.
fn shifted(schedule: &OrderSchedule, by: u64) -> OrderSchedule {
    match schedule {
        OrderSchedule::Seeded(s) => OrderSchedule::Seeded(s.wrapping_add(by)),
        other => other.clone(),
    }
}
