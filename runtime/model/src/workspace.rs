//! The working memory of a forward, kept between forwards.

use unicorrn_decoder::fusion::FusionScratch;
use unicorrn_decoder::matching::DecoderScratch;
use unicorrn_decoder::upsample::PointUpsamplerScratch;
use unicorrn_ptv3::PtScratch;
use unicorrn_vit::VitScratch;

/// Every buffer a forward works in — the backbones' activations, the fusion blocks', the
/// upsamplers', the decoder's keys, values and packed attention memory — grown on first use
/// and reused by the next forward (as faer's `MemBuffer`): a server answering request after
/// request allocates them once. Outputs (features, matches) are still new per forward.
///
/// Pass one to [`UniCorrn::forward_in`](crate::UniCorrn::forward_in) to own it (one per
/// thread that runs forwards). The other forwards use the model's own, kept from its last
/// forward ([`UniCorrn::release_workspace`](crate::UniCorrn::release_workspace) frees it).
/// Reusing a workspace never changes a result: every buffer is written before it is read.
#[derive(Debug, Default)]
pub struct Workspace {
    /// Per side: the two sides may run at once, on half the threads each.
    pub(crate) sides: [SideScratch; 2],
    pub(crate) fusion: FusionScratch,
    pub(crate) decoder: DecoderScratch,
}

/// One side's working memory: its backbone's and its upsampler's.
#[derive(Debug, Default)]
pub(crate) struct SideScratch {
    pub(crate) vit: VitScratch,
    pub(crate) pt: PtScratch,
    pub(crate) point_upsampler: PointUpsamplerScratch,
    /// The image upsampler's hidden activations.
    pub(crate) image_upsampler: Vec<f32>,
}

impl Workspace {
    /// An empty workspace: nothing is allocated until the first forward.
    pub fn new() -> Self {
        Self::default()
    }
}
