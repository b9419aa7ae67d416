//! What the model takes and gives: the two sides, the run-time options, the answer, and the
//! per-side trace a parity test reads.

use unicorrn_decoder::matching::{Distance, PositionStream, RunOptions};
use unicorrn_nn::{Bf16Backend, Precision};
use unicorrn_ptv3::{EncodedCloud, OrderSchedule, PointBatch};
use unicorrn_tensor::{Mat, Par};
use unicorrn_vit::Image;

/// One image, already normalised and at the network size (`3 × H × W`, `H` and `W`
/// multiples of `PATCH_SIZE`).
pub type ImageInput = Image;

/// One point cloud in its normalised frame, with its grid coordinates (a batch of exactly
/// one cloud).
pub type CloudInput = PointBatch;

/// One side of a correspondence problem; the pair of sides picks the direction (img2img,
/// img2pcd, pcd2img, pcd2pcd).
#[derive(Clone, Copy, Debug)]
pub enum Input<'a> {
    /// An image side.
    Image(&'a ImageInput),
    /// A point-cloud side.
    Cloud(&'a CloudInput),
}

impl Input<'_> {
    /// `"img"` or `"pcd"`, as in the direction names.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Image(_) => "img",
            Self::Cloud(_) => "pcd",
        }
    }
}

/// Load-time choices: what the checkpoint's weights are turned into, once
/// ([`UniCorrn::load_with`](crate::UniCorrn::load_with)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoadOptions {
    /// Arithmetic of every Linear layer, sparse convolution and attention product: f32 (the
    /// default, the parity path) or bf16 (weights packed once at load, the f32 tensors
    /// dropped; the attention's `q·kᵀ` and `P·V` in bf16 with f32 accumulation; LayerNorm,
    /// the softmax, the coordinate streams, the position encodings and the kNN pooling stay
    /// f32).
    pub precision: Precision,
    /// The bf16 kernel for [`Precision::Bf16`]; `None`: the `UNICORRN_BF16_BACKEND`
    /// override if set, else the fastest this CPU has (AMX, AVX512-BF16, AVX2, portable f32).
    pub bf16_backend: Option<Bf16Backend>,
}

impl LoadOptions {
    /// The default options with `precision`.
    pub fn with_precision(precision: Precision) -> Self {
        Self {
            precision,
            ..Self::default()
        }
    }

    /// The backend a bf16 load runs on, checked on this CPU; `None` for f32.
    ///
    /// # Errors
    /// [`ModelError::Bf16`](crate::ModelError::Bf16) when the backend asked for (here or
    /// by `UNICORRN_BF16_BACKEND`) is unknown or cannot run on this CPU.
    pub fn resolved_backend(&self) -> Result<Option<Bf16Backend>, crate::ModelError> {
        if self.precision == Precision::F32 {
            return Ok(None);
        }
        let backend = match self.bf16_backend {
            Some(b) => b.check().map(|()| b),
            None => Bf16Backend::selected(),
        };
        backend
            .map(Some)
            .map_err(|e| crate::ModelError::Bf16(e.to_string()))
    }
}

/// Run-time choices that leave the model's maths unchanged (up to rounding and, for the
/// schedules, the serialization orders the reference draws at random).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ForwardOptions {
    /// Threads for every module.
    pub par: Par,
    /// Queries decoded at a time: bounds the per-query memory (5000+ queries fit).
    pub query_chunk: usize,
    /// Serialization-order permutations of the source cloud's encoder (ignored for an image).
    pub src_schedule: OrderSchedule,
    /// The same for the target cloud.
    pub tgt_schedule: OrderSchedule,
    /// Distance form of the 3D descriptor sampling.
    pub knn_distance: Distance,
    /// How the decoder's position stream is evaluated (default: from the pooled
    /// coordinates; [`PositionStream::Values`] is the reference's form).
    pub position_stream: PositionStream,
}

impl Default for ForwardOptions {
    /// One thread, the decoder's default chunk, distance and position stream (from the pooled
    /// coordinates), seeded schedules 0 (source) and 1 (target).
    fn default() -> Self {
        let run = RunOptions::default();
        Self {
            par: Par::Seq,
            query_chunk: run.query_chunk,
            src_schedule: OrderSchedule::Seeded(0),
            tgt_schedule: OrderSchedule::Seeded(1),
            knn_distance: run.knn_distance,
            position_stream: run.position_stream,
        }
    }
}

impl ForwardOptions {
    pub(crate) fn run_options(&self) -> RunOptions {
        RunOptions {
            query_chunk: self.query_chunk,
            knn_distance: self.knn_distance,
            position_stream: self.position_stream,
        }
    }
}

/// The model's answer for every query.
#[derive(Clone, Debug, PartialEq)]
pub struct Correspondences {
    /// `(Q, 2)` normalised `(x/W, y/H)` for an image target, `(Q, 3)` in the target cloud's
    /// normalised frame for a point target (`out.corr_predictions`; not clamped).
    pub corr: Mat,
    /// `(Q)` raw confidence logits (`out.info_predictions`).
    pub info: Vec<f32>,
}

/// What one side went through, for callers that check the structure (parity tests).
#[derive(Clone, Debug)]
pub enum SideTrace {
    /// An image side.
    Image {
        /// Backbone token grid `(rows, cols)`.
        tokens: (usize, usize),
        /// Upsampled grid `(rows, cols)` (`fenc.img_up.{side}.HW`).
        upsampled: (usize, usize),
    },
    /// A cloud side after encoder, fusion and upsampler: every level, its serialization,
    /// patches and position cache.
    Cloud(Box<EncodedCloud>),
}

/// Both sides' traces.
#[derive(Clone, Debug)]
pub struct Trace {
    /// The source side.
    pub src: SideTrace,
    /// The target side.
    pub tgt: SideTrace,
    /// Wall time per stage.
    pub times: crate::StageTimes,
}
