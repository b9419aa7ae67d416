//! Wall time per stage of one forward, for `unicorrn bench` and anyone profiling a run.

use std::time::{Duration, Instant};

/// Seconds spent in each stage of one forward (zero for a stage the direction skips).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// The CroCo-v2 ViT, both image sides together.
    pub image_encoder: Duration,
    /// Point Transformer v3, both cloud sides together.
    pub point_encoder: Duration,
    /// The feature-fusion encoder (the first step that sees both sides).
    pub fusion: Duration,
    /// The 2D upsampler, both image sides together.
    pub image_upsampler: Duration,
    /// The 3D upsampler, both cloud sides together.
    pub point_upsampler: Duration,
    /// The matching decoder (every query chunk, both ways for a bidirectional forward).
    pub decoder: Duration,
}

/// The stages in pipeline order, as `unicorrn bench` names them.
pub const STAGE_NAMES: [&str; 6] = [
    "image_encoder",
    "point_encoder",
    "fusion",
    "image_upsampler",
    "point_upsampler",
    "decoder",
];

impl StageTimes {
    /// The stages' times in the order of [`STAGE_NAMES`].
    pub fn as_array(&self) -> [Duration; 6] {
        [
            self.image_encoder,
            self.point_encoder,
            self.fusion,
            self.image_upsampler,
            self.point_upsampler,
            self.decoder,
        ]
    }

    /// The sum of all stages.
    pub fn total(&self) -> Duration {
        self.as_array().iter().sum()
    }
}

/// One stage of a forward, in pipeline order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// [`StageTimes::image_encoder`].
    ImageEncoder,
    /// [`StageTimes::point_encoder`].
    PointEncoder,
    /// [`StageTimes::fusion`].
    Fusion,
    /// [`StageTimes::image_upsampler`].
    ImageUpsampler,
    /// [`StageTimes::point_upsampler`].
    PointUpsampler,
    /// [`StageTimes::decoder`].
    Decoder,
}

impl Stage {
    /// The stage's name in [`STAGE_NAMES`] (and in `unicorrn bench --json`).
    pub fn name(self) -> &'static str {
        STAGE_NAMES[self as usize]
    }
}

/// Collects [`StageTimes`] and tells an optional observer as each stage ends.
pub(crate) struct StageClock<'o> {
    pub(crate) times: StageTimes,
    observer: Option<&'o mut dyn FnMut(Stage, Duration)>,
}

impl<'o> StageClock<'o> {
    pub(crate) fn new(observer: Option<&'o mut dyn FnMut(Stage, Duration)>) -> Self {
        Self {
            times: StageTimes::default(),
            observer,
        }
    }

    /// Runs `f` as (part of) `stage`: adds its wall time and reports it.
    pub(crate) fn run<R>(&mut self, stage: Stage, f: impl FnOnce() -> R) -> R {
        let start = Instant::now();
        let r = f();
        let elapsed = start.elapsed();
        let slot = match stage {
            Stage::ImageEncoder => &mut self.times.image_encoder,
            Stage::PointEncoder => &mut self.times.point_encoder,
            Stage::Fusion => &mut self.times.fusion,
            Stage::ImageUpsampler => &mut self.times.image_upsampler,
            Stage::PointUpsampler => &mut self.times.point_upsampler,
            Stage::Decoder => &mut self.times.decoder,
        };
        *slot += elapsed;
        if let Some(observer) = self.observer.as_mut() {
            observer(stage, elapsed);
        }
        r
    }
}
