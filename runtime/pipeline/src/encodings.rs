//! Backbone outputs reused across pairs: a prepared side's kept encoding when it fits the
//! pair, the backbones otherwise (both sides side by side when neither has one, as a plain
//! forward runs them).

use std::sync::Arc;

use unicorrn_model::{
    Correspondences, Encoding, ForwardOptions, Input, OrderSchedule, Par, UniCorrn,
};
use unicorrn_tensor::MatRef;

use crate::{PipelineError, PreparedCloud, PreparedImage};

/// One side of a pair: a prepared image or cloud, with the encoding it may carry.
#[derive(Clone, Copy)]
pub(crate) enum Sided<'a> {
    Image(&'a PreparedImage),
    Cloud(&'a PreparedCloud),
}

impl<'a> From<&'a PreparedImage> for Sided<'a> {
    fn from(image: &'a PreparedImage) -> Self {
        Self::Image(image)
    }
}

impl<'a> From<&'a PreparedCloud> for Sided<'a> {
    fn from(cloud: &'a PreparedCloud) -> Self {
        Self::Cloud(cloud)
    }
}

impl Sided<'_> {
    fn input(&self) -> Input<'_> {
        match self {
            Self::Image(image) => Input::Image(&image.network),
            Self::Cloud(cloud) => Input::Cloud(&cloud.batch),
        }
    }

    /// The kept encoding, if it is what encoding this side with `schedule` would give: an
    /// image's for an image, a cloud's made with `schedule` for a cloud.
    pub(crate) fn fitting(&self, schedule: &OrderSchedule) -> Option<Arc<Encoding>> {
        let kept = match self {
            Self::Image(image) => image.encoding().filter(|e| e.image_grid().is_some()),
            Self::Cloud(cloud) => cloud.encoding().filter(|e| e.schedule() == Some(schedule)),
        };
        kept.map(Arc::clone)
    }

    /// Keeps `encoding` (of this side's input, the caller vouches) if it is what encoding
    /// the side with `schedule` would give and the side has none yet.
    pub(crate) fn offer(&self, encoding: Arc<Encoding>, schedule: &OrderSchedule) {
        let fits = match self {
            Self::Image(_) => encoding.image_grid().is_some(),
            Self::Cloud(_) => encoding.schedule() == Some(schedule),
        };
        if fits {
            self.keep(&encoding);
        }
    }

    /// Keeps a new encoding on the side, if it has none yet.
    fn keep(&self, encoding: &Arc<Encoding>) {
        let _kept = match self {
            Self::Image(image) => image.keep_encoding(Arc::clone(encoding)),
            Self::Cloud(cloud) => cloud.keep_encoding(Arc::clone(encoding)),
        };
    }
}

/// One side's encoding under `schedule`: the kept one where it fits, else a new one, kept
/// if the side has none.
pub(crate) fn one(
    model: &UniCorrn,
    side: Sided<'_>,
    schedule: &OrderSchedule,
    par: Par,
) -> Result<Arc<Encoding>, PipelineError> {
    if let Some(kept) = side.fitting(schedule) {
        return Ok(kept);
    }
    let encoding = Arc::new(model.encode(side.input(), schedule, par)?);
    side.keep(&encoding);
    Ok(encoding)
}

/// Both sides' encodings under `options` (the source's schedule, the target's): kept ones
/// where they fit, new ones for the rest.
pub(crate) fn pair(
    model: &UniCorrn,
    src: Sided<'_>,
    tgt: Sided<'_>,
    options: &ForwardOptions,
) -> Result<[Arc<Encoding>; 2], PipelineError> {
    let encode = |side: Sided<'_>, schedule| one(model, side, schedule, options.par);
    let kept = (
        src.fitting(&options.src_schedule),
        tgt.fitting(&options.tgt_schedule),
    );
    Ok(match kept {
        (Some(a), Some(b)) => [a, b],
        (Some(a), None) => [a, encode(tgt, &options.tgt_schedule)?],
        (None, Some(b)) => [encode(src, &options.src_schedule)?, b],
        (None, None) => {
            let [a, b] = model
                .encode_pair(src.input(), tgt.input(), options)?
                .map(Arc::new);
            src.keep(&a);
            tgt.keep(&b);
            [a, b]
        }
    })
}

/// `queries` of `src` matched into `tgt`, over kept encodings where they fit.
pub(crate) fn correspond(
    model: &UniCorrn,
    src: Sided<'_>,
    tgt: Sided<'_>,
    queries: MatRef<'_>,
    options: &ForwardOptions,
) -> Result<Correspondences, PipelineError> {
    let [a, b] = pair(model, src, tgt, options)?;
    Ok(model.correspond(&a, &b, queries, options)?)
}
