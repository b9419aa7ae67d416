//! Step 4, the driver: plan the crops, run the model on each pair, keep the most confident
//! refinement of every query.

use std::collections::HashMap;

use unicorrn_model::PlanarImage;

use super::check::check_image;
use super::crop::crop;
use super::plan::plan_crops;
use super::{CoarseToFineError, CropPrediction, FineError, FineMatches, FineOptions};

/// §8.3 step 5 end to end: [`plan_crops`], then per crop pair the queries inside the first
/// crop (`x0 ≤ x < x0 + w`, `y0 ≤ y < y0 + h`) in crop pixels go to `model` with both crops;
/// its normalised predictions `(x/w, y/h)` in the second crop come back as
/// `f32(x·w) + x0₂` (float32 like the reference's arrays). Rows whose restored query
/// equals an input query are kept; a query refined by several pairs keeps the highest
/// `info` (strict `>`, the first pair wins ties); the result is sorted by query y.
///
/// `img1`, `img2` are the ImageNet-normalised full-resolution images; `queries` and
/// `coarse` as for [`plan_crops`] (the caller rounds `coarse`). The reference batches 32
/// crop pairs and zero-pads their query lists; queries are independent in the decoder, so
/// one call per pair is the same, and a pair with no query inside its first crop is
/// skipped (the reference runs it on padding only, whose rows restore to the crop corner —
/// an input query only if it was inside the crop). Ties in y keep the pairs' order, where
/// NumPy's unstable `argsort` leaves it unspecified.
///
/// # Errors
/// [`CoarseToFineError::Fine`] for what [`plan_crops`] refuses, malformed images
/// ([`FineError::ImageData`]), [`FineError::NoCropPair`] when no pair exists,
/// [`FineError::PredictionCount`]; [`CoarseToFineError::Model`] for a failed model call.
pub fn coarse_to_fine<E, F>(
    img1: &PlanarImage,
    img2: &PlanarImage,
    queries: &[[f64; 2]],
    coarse: &[[f64; 2]],
    window: (usize, usize),
    options: &FineOptions,
    mut model: F,
) -> Result<FineMatches, CoarseToFineError<E>>
where
    F: FnMut(&PlanarImage, &PlanarImage, &[[f64; 2]]) -> Result<CropPrediction, E>,
{
    check_image(1, img1)?;
    check_image(2, img2)?;
    let pairs = plan_crops(
        queries,
        coarse,
        (img1.width, img1.height),
        (img2.width, img2.height),
        window,
        options,
    )?;
    if pairs.is_empty() {
        return Err(FineError::NoCropPair {
            queries: queries.len(),
        }
        .into());
    }

    // First input index of every distinct query value (the reference compares values).
    let mut known: HashMap<[u64; 2], usize> = HashMap::with_capacity(queries.len());
    for (i, q) in queries.iter().enumerate() {
        known.entry(key(*q)).or_insert(i);
    }
    // Kept rows in first-seen order, and where each query value sits among them.
    let mut kept: Vec<(usize, [f64; 2], [f64; 2], f32)> = Vec::new();
    let mut slot: HashMap<[u64; 2], usize> = HashMap::new();

    let (w, h) = window;
    for (p, pair) in pairs.iter().enumerate() {
        let (o1, o2) = (pair.img1, pair.img2);
        let (x0, y0) = (o1.x0 as f64, o1.y0 as f64);
        let (x1, y1) = ((o1.x0 + w) as f64, (o1.y0 + h) as f64);
        let local: Vec<[f64; 2]> = queries
            .iter()
            .filter(|q| x0 <= q[0] && q[0] < x1 && y0 <= q[1] && q[1] < y1)
            .map(|q| [q[0] - x0, q[1] - y0])
            .collect();
        if local.is_empty() {
            continue;
        }
        let c1 = crop(img1, o1, window)?;
        let c2 = crop(img2, o2, window)?;
        let (corr, info) =
            model(&c1, &c2, &local).map_err(|error| CoarseToFineError::Model { pair: p, error })?;
        if corr.len() != local.len() || info.len() != local.len() {
            return Err(FineError::PredictionCount {
                pair: p,
                queries: local.len(),
                corr: corr.len(),
                info: info.len(),
            }
            .into());
        }
        for ((q, c), &conf) in local.iter().zip(&corr).zip(&info) {
            // Back to full-image pixels as the reference adds the corner back.
            let query = [q[0] + x0, q[1] + y0];
            let k = key(query);
            let Some(&index) = known.get(&k) else {
                continue;
            };
            let matched = [
                f64::from(c[0] * w as f32) + o2.x0 as f64,
                f64::from(c[1] * h as f32) + o2.y0 as f64,
            ];
            match slot.get(&k) {
                None => {
                    slot.insert(k, kept.len());
                    kept.push((index, query, matched, conf));
                }
                Some(&s) => {
                    if conf > kept[s].3 {
                        kept[s] = (index, query, matched, conf);
                    }
                }
            }
        }
    }

    kept.sort_by(|a, b| a.1[1].total_cmp(&b.1[1]));
    let mut out = FineMatches::default();
    for (index, query, matched, conf) in kept {
        out.query_index.push(index);
        out.queries.push(query);
        out.matches.push(matched);
        out.info.push(conf);
    }
    Ok(out)
}

/// Hash key of a query value; `+ 0.0` folds −0 into 0 as value equality does.
fn key(q: [f64; 2]) -> [u64; 2] {
    q.map(|v| (v + 0.0).to_bits())
}
