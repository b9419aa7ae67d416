//! The assembled model: backbones, feature fusion, upsamplers and the matching decoder,
//! wired for the four directions (spec §1.2).

use core::time::Duration;

use std::sync::{Arc, Mutex};

use unicorrn_decoder::fusion::{FusionEncoder, FusionSide, cell_centres};
use unicorrn_decoder::matching::{
    DecoderInputs, DecoderScratch, Memory, QueryDecoder, Source, corr_to_pixels,
};
use unicorrn_decoder::upsample::{ImageTokens, ImageUpsampler, PointUpsampler};
use unicorrn_nn::{Bf16Backend, LoadReport, Loader, NoProbe, Precision, Probe, WeightSource};
use unicorrn_ptv3::{EncodedCloud, OrderSchedule, PointBatch, PtEncoder};
use unicorrn_tensor::{Mat, MatRef, Par, about_equal};
use unicorrn_vit::{EncodedImage, ImageEncoder};

use crate::io::{
    Correspondences, ForwardOptions, ImageInput, Input, LoadOptions, SideTrace, Trace,
};
use crate::timing::{Stage, StageClock, StageTimes};
use crate::workspace::SideScratch;
use crate::{ConfigError, ModelConfig, ModelError, Workspace};

/// One pair of [`UniCorrn::forward_batch`]: the two sides and the source's queries, as
/// [`UniCorrn::forward`] takes them.
#[derive(Clone, Copy, Debug)]
pub struct BatchPair<'a> {
    /// The side the queries are on.
    pub src: Input<'a>,
    /// The side they are matched into.
    pub tgt: Input<'a>,
    /// `(Q, 2)` network pixels or `(Q, 3)` normalised points of `src`.
    pub queries: MatRef<'a>,
}

/// UniCorrn: one set of weights for img2img, img2pcd, pcd2img and pcd2pcd.
///
/// Immutable after loading and `Sync`: one model serves many requests at once.
#[derive(Clone, Debug)]
pub struct UniCorrn {
    image_encoder: ImageEncoder,
    point_encoder: PtEncoder,
    fusion: FusionEncoder,
    image_upsampler: ImageUpsampler,
    point_upsampler: PointUpsampler,
    decoder: QueryDecoder,
    /// The network image size `(width, height)` (`IMG_SIZE`): images are resized to it.
    network_size: (usize, usize),
    /// The backend of a bf16 load; `None` for f32.
    bf16: Option<Bf16Backend>,
    /// The working memory of the last forward, for the next one (shared by clones; a
    /// forward that finds it taken by another makes its own).
    workspace: Arc<Mutex<Option<Workspace>>>,
}

/// A module refused its config at build time: the config's section names it.
fn refused(section: &str, problem: &dyn core::fmt::Display) -> ModelError {
    ModelError::Config(ConfigError {
        field: section.into(),
        problem: problem.to_string(),
    })
}

/// Hands the probe's names on with a prefix (`img_src.`, `pcd_tgt.`).
struct Prefixed<'p> {
    prefix: &'static str,
    inner: &'p mut dyn Probe,
}

impl Probe for Prefixed<'_> {
    fn enabled(&self) -> bool {
        self.inner.enabled()
    }

    fn record(&mut self, name: &str, tensor: MatRef<'_>) {
        if self.inner.enabled() {
            self.inner.record(&format!("{}{name}", self.prefix), tensor);
        }
    }
}

/// One side after its backbone.
#[derive(Clone, Debug)]
enum Encoded {
    Image(EncodedImage),
    Cloud(Box<EncodedCloud>),
}

impl Encoded {
    fn is_image(&self) -> bool {
        matches!(self, Self::Image(_))
    }
}

impl Encoding {
    /// `side` as encoded with `schedule` (kept for a cloud only).
    fn new(side: Encoded, schedule: &OrderSchedule) -> Self {
        let schedule = (!side.is_image()).then(|| schedule.clone());
        Self { side, schedule }
    }
}

/// One image or cloud after its backbone ([`UniCorrn::encode`]): everything the fusion
/// encoder and the upsamplers need of it, so that one side can be paired with many others
/// ([`UniCorrn::correspond`]) without running its backbone again.
///
/// Its backbone depends on this one input only; a cloud's also on the serialization
/// schedule it was encoded with ([`schedule`](Self::schedule)), which `correspond` checks.
/// `Send + Sync`: one encoding serves pairs on many threads.
#[derive(Clone, Debug)]
pub struct Encoding {
    side: Encoded,
    /// A cloud's serialization schedule; `None` for an image.
    schedule: Option<OrderSchedule>,
}

impl Encoding {
    /// `"img"` or `"pcd"`, as [`Input::kind`].
    pub fn kind(&self) -> &'static str {
        if self.side.is_image() { "img" } else { "pcd" }
    }

    /// Bytes of the features, coordinates and index tables it holds: what keeping it in a
    /// cache costs (the few words of its own struct aside).
    pub fn bytes(&self) -> usize {
        match &self.side {
            Encoded::Image(image) => size_of_val(image.tokens.data()),
            Encoded::Cloud(cloud) => cloud.heap_bytes(),
        }
    }

    /// The serialization schedule a cloud was encoded with; `None` for an image.
    pub fn schedule(&self) -> Option<&OrderSchedule> {
        self.schedule.as_ref()
    }

    /// The backbone token grid `(rows, cols)` of an image; `None` for a cloud.
    pub fn image_grid(&self) -> Option<(usize, usize)> {
        match &self.side {
            Encoded::Image(image) => Some((image.rows, image.cols)),
            Encoded::Cloud(_) => None,
        }
    }

    /// The points of a cloud at its input resolution; `None` for an image.
    pub fn points(&self) -> Option<usize> {
        match &self.side {
            Encoded::Cloud(cloud) => Some(cloud.levels.first().map_or(0, |l| l.coord.len())),
            Encoded::Image(_) => None,
        }
    }
}

/// One side after its upsampler: the decoder's features and, for a cloud, their
/// coordinates (level 1).
struct Upsampled {
    feat: Mat,
    coord: Option<Mat>,
    grid: (usize, usize),
}

impl UniCorrn {
    /// Builds every module from `config` and takes its weights from `source` by the official
    /// names (`patch_embed`, `img_encoder`, `pcd_encoder`, `feat_encoder`, `decoder`).
    /// Every tensor of `source` must be used and none may be missing.
    ///
    /// # Errors
    /// [`ModelError::Config`] for a missing or inconsistent config field;
    /// [`ModelError::Load`] listing every missing, unused, mis-shaped or mistyped tensor.
    pub fn load(
        config: &ModelConfig,
        source: &dyn WeightSource,
    ) -> Result<(Self, LoadReport), ModelError> {
        Self::load_with(config, source, &LoadOptions::default())
    }

    /// [`load`](Self::load) with load-time options: with [`Precision::Bf16`] every Linear
    /// layer and sparse convolution (but the position encodings and the point stem) is
    /// packed to bf16 once, and the model keeps no f32 copy of those weights nor any
    /// reference to `source`'s buffer.
    ///
    /// # Errors
    /// As [`load`](Self::load); [`ModelError::Bf16`] when the bf16 backend cannot run here.
    pub fn load_with(
        config: &ModelConfig,
        source: &dyn WeightSource,
        options: &LoadOptions,
    ) -> Result<(Self, LoadReport), ModelError> {
        let bf16 = options.resolved_backend()?;
        // Every config value within its bounds and the block counts and patch embedding
        // as the checkpoint has them, before any module allocates from them.
        config.check()?;
        config.check_weights(source)?;
        let vit = config.vit()?;
        let pt = config.ptv3()?;
        let fusion = config.fusion()?;
        let up = config.upsamplers()?;
        let dec = config.decoder()?;
        let network_size = config.image_size()?;
        let loader = match bf16 {
            Some(backend) => Loader::bf16(source, backend),
            None => Loader::new(source),
        };
        let root = loader.root();
        let fe = root.at("feat_encoder");
        let model = Self {
            image_encoder: ImageEncoder::load(
                &root.at("patch_embed"),
                &root.at("img_encoder"),
                &vit,
            )
            .map_err(|e| refused("BACKBONE.IMAGE", &e))?,
            point_encoder: PtEncoder::load(&root.at("pcd_encoder"), &pt)
                .map_err(|e| refused("BACKBONE.POINT_CLOUD", &e))?,
            fusion: FusionEncoder::load(&fe, &fusion).map_err(|e| refused("FEAT_ENCODER", &e))?,
            image_upsampler: ImageUpsampler::load(&fe.at("img_upsampler"), &up.image)
                .map_err(|e| refused("FEAT_ENCODER.IMG_UPSAMPLER", &e))?,
            point_upsampler: PointUpsampler::load(&fe.at("pcd_upsampler"), &up.points)
                .map_err(|e| refused("FEAT_ENCODER.PCD_UPSAMPLER", &e))?,
            decoder: QueryDecoder::load(&root.at("decoder"), &dec)
                .map_err(|e| refused("DECODER", &e))?,
            network_size,
            bf16,
            workspace: Arc::default(),
        };
        let report = loader.finish(&[])?;
        Ok((model, report))
    }

    /// The network image size `(width, height)` of the config (`IMG_SIZE`): the size
    /// every image is resized to before the image encoder.
    pub fn network_size(&self) -> (usize, usize) {
        self.network_size
    }

    /// The arithmetic of the Linear layers, chosen at load.
    pub fn precision(&self) -> Precision {
        match self.bf16 {
            Some(_) => Precision::Bf16,
            None => Precision::F32,
        }
    }

    /// The bf16 kernel the model runs on; `None` for an f32 model.
    pub fn bf16_backend(&self) -> Option<Bf16Backend> {
        self.bf16
    }

    /// Pixels of one upsampled image cell (`PATCH_SIZE / UPSCALE_FACTOR`).
    fn cell(&self) -> usize {
        self.decoder.config().cell_size
    }

    /// Matches `queries` of `src` into `tgt`: `queries (Q, 2)` pixels `(x, y)` of the
    /// network image for an image source, `(Q, 3)` points in the source cloud's normalised
    /// frame for a cloud source.
    ///
    /// `probe` receives every intermediate under the fixtures' names (`img_src.*`,
    /// `pcd_tgt.*`, `fenc.*`, `dec.*`, `out.*`, `derived.*`); pass `NoProbe` otherwise.
    ///
    /// # Errors
    /// [`ModelError::Input`] for a cloud input with other than one cloud, or queries whose
    /// width does not fit the source;
    /// [`ModelError::Forward`] naming the module that refused its inputs.
    pub fn forward(
        &self,
        src: Input<'_>,
        tgt: Input<'_>,
        queries: MatRef<'_>,
        options: &ForwardOptions,
        probe: &mut dyn Probe,
    ) -> Result<Correspondences, ModelError> {
        self.in_kept_workspace(|ws| self.forward_in(ws, src, tgt, queries, options, probe))
            .map(|(c, _)| c)
    }

    /// [`forward`](Self::forward) in the caller's working memory: `workspace` grows on its
    /// first forward and is reused by the next ones (keep one per thread that runs
    /// forwards). Same results as [`forward`](Self::forward), bit for bit, and also what each
    /// side went through (the cloud levels with their serialization, patches and position
    /// cache; the image grids).
    ///
    /// # Errors
    /// As [`forward`](Self::forward).
    pub fn forward_in(
        &self,
        workspace: &mut Workspace,
        src: Input<'_>,
        tgt: Input<'_>,
        queries: MatRef<'_>,
        options: &ForwardOptions,
        probe: &mut dyn Probe,
    ) -> Result<(Correspondences, Trace), ModelError> {
        self.forward_observed(workspace, src, tgt, queries, options, probe, None)
    }

    /// `B` pairs in one call, the official model's batch dimension: pair `b` matches
    /// `pairs[b].queries` of `pairs[b].src` into `pairs[b].tgt`. Each answer equals a
    /// [`forward`](Self::forward) of its pair alone, bit for bit (queries are decoded
    /// independently, and so are the clouds of an official offset batch, which
    /// [`PointBatch::clouds`] takes apart). The pairs run one after another on all of
    /// `options`' threads, in the model's kept workspace; a side met again in a later pair
    /// of the same input is encoded again (use [`encode`](Self::encode) and
    /// [`correspond`](Self::correspond) to keep it).
    ///
    /// # Errors
    /// [`ModelError::Pair`] naming the first pair that failed, with its error; no answer is
    /// returned then.
    pub fn forward_batch(
        &self,
        pairs: &[BatchPair<'_>],
        options: &ForwardOptions,
    ) -> Result<Vec<Correspondences>, ModelError> {
        self.in_kept_workspace(|ws| {
            pairs
                .iter()
                .enumerate()
                .map(|(pair, p)| {
                    self.forward_in(ws, p.src, p.tgt, p.queries, options, &mut NoProbe)
                        .map(|(c, _)| c)
                        .map_err(|error| ModelError::Pair {
                            pair,
                            error: Box::new(error),
                        })
                })
                .collect()
        })
    }

    /// Frees the working memory the model keeps from its last forward (see [`Workspace`]);
    /// the next forward allocates it again.
    pub fn release_workspace(&self) {
        if let Ok(mut kept) = self.workspace.lock() {
            *kept = None;
        }
    }

    /// `f` in the model's kept workspace, or a new one when another forward holds it.
    fn in_kept_workspace<T>(&self, f: impl FnOnce(&mut Workspace) -> T) -> T {
        let kept = self.workspace.lock().ok().and_then(|mut w| w.take());
        let mut workspace = kept.unwrap_or_default();
        let out = f(&mut workspace);
        if let Ok(mut slot) = self.workspace.lock() {
            *slot = Some(workspace);
        }
        out
    }

    /// [`forward`](Self::forward) with the wall time of each stage: `observer`, when given,
    /// hears each stage as it ends (for progress lines), and the times come back summed.
    ///
    /// # Errors
    /// As [`forward`](Self::forward).
    pub fn forward_timed(
        &self,
        src: Input<'_>,
        tgt: Input<'_>,
        queries: MatRef<'_>,
        options: &ForwardOptions,
        observer: Option<&mut dyn FnMut(Stage, Duration)>,
    ) -> Result<(Correspondences, StageTimes), ModelError> {
        self.in_kept_workspace(|ws| {
            self.forward_observed(ws, src, tgt, queries, options, &mut NoProbe, observer)
        })
        .map(|(c, trace)| (c, trace.times))
    }

    /// One side through its backbone: what [`correspond`](Self::correspond) pairs with
    /// any other encoding. A cloud is serialized by `schedule` (the source of a
    /// [`forward`](Self::forward) uses `options.src_schedule`, the target
    /// `options.tgt_schedule`); an image ignores it. Runs in the model's kept workspace.
    ///
    /// # Errors
    /// [`ModelError::Input`] for a cloud input with other than one cloud;
    /// [`ModelError::Forward`] naming the backbone that refused the input.
    pub fn encode(
        &self,
        input: Input<'_>,
        schedule: &OrderSchedule,
        par: Par,
    ) -> Result<Encoding, ModelError> {
        let name = SideName {
            side: "input",
            prefix: pick(input, "img_src.", "pcd_src."),
        };
        self.in_kept_workspace(|ws| {
            self.encode_side(input, name, schedule, &mut ws.sides[0], par, &mut NoProbe)
        })
        .map(|side| Encoding::new(side, schedule))
    }

    /// Both sides of a pair through their backbones, as [`forward`](Self::forward) runs
    /// them: two images of one size share the work (each on half the threads, or batched
    /// on one thread), two clouds of about one size run side by side. Each result equals
    /// [`encode`](Self::encode)'s bit for bit; this is only faster for a pair seen once.
    ///
    /// # Errors
    /// As [`encode`](Self::encode), naming the side (`src`, `tgt`).
    pub fn encode_pair(
        &self,
        src: Input<'_>,
        tgt: Input<'_>,
        options: &ForwardOptions,
    ) -> Result<[Encoding; 2], ModelError> {
        let names = side_names(src, tgt);
        let mut clock = StageClock::new(None);
        let [a, b] = self.in_kept_workspace(|ws| {
            self.encode_sides(ws, (src, tgt), names, options, &mut NoProbe, &mut clock)
        })?;
        Ok([
            Encoding::new(a, &options.src_schedule),
            Encoding::new(b, &options.tgt_schedule),
        ])
    }

    /// Matches `queries` of the `src` encoding into `tgt` (fusion encoder, upsamplers,
    /// decoder): `encode(src)`, `encode(tgt)` and then `correspond` give what
    /// [`forward`](Self::forward) gives, bit for bit. The encodings are not changed (the
    /// fusion works on copies), so one encoding serves any number of pairs, in either role.
    /// The schedules of `options` are unused: each encoding carries its own.
    ///
    /// # Errors
    /// [`ModelError::Input`] for queries whose width does not fit the source;
    /// [`ModelError::Forward`] naming the module that refused the encodings (an encoding
    /// made by a model of another width, say).
    pub fn correspond(
        &self,
        src: &Encoding,
        tgt: &Encoding,
        queries: MatRef<'_>,
        options: &ForwardOptions,
    ) -> Result<Correspondences, ModelError> {
        check_query_width(src.side.is_image(), queries)?;
        let names = encoded_names(&src.side, &tgt.side);
        self.in_kept_workspace(|ws| {
            self.correspond_encoded(
                ws,
                [src.side.clone(), tgt.side.clone()],
                names,
                queries,
                options,
                &mut NoProbe,
                StageClock::new(None),
            )
        })
        .map(|(c, _)| c)
    }

    /// [`forward_bidirectional`](Self::forward_bidirectional) over two image encodings:
    /// `queries` of `src` into `tgt`, and their predictions back into `src`.
    ///
    /// # Errors
    /// As [`correspond`](Self::correspond), and [`ModelError::Input`] when either
    /// encoding is a cloud's.
    pub fn correspond_bidirectional(
        &self,
        src: &Encoding,
        tgt: &Encoding,
        queries: MatRef<'_>,
        options: &ForwardOptions,
    ) -> Result<(Correspondences, Correspondences), ModelError> {
        let Some((rows, cols)) = tgt.image_grid() else {
            return Err(both_images());
        };
        if src.image_grid().is_none() {
            return Err(both_images());
        }
        check_query_width(true, queries)?;
        let patch = self.image_encoder.config().patch_size;
        self.in_kept_workspace(|ws| {
            self.bidirectional(
                ws,
                [src.side.clone(), tgt.side.clone()],
                queries,
                (cols * patch, rows * patch),
                options,
            )
        })
    }

    #[allow(
        clippy::too_many_arguments,
        reason = "forward's arguments, the working memory and the stage observer"
    )]
    fn forward_observed(
        &self,
        ws: &mut Workspace,
        src: Input<'_>,
        tgt: Input<'_>,
        queries: MatRef<'_>,
        options: &ForwardOptions,
        probe: &mut dyn Probe,
        observer: Option<&mut dyn FnMut(Stage, Duration)>,
    ) -> Result<(Correspondences, Trace), ModelError> {
        // Checked before the backbones run: the decoder would refuse them only at the end.
        check_query_width(matches!(src, Input::Image(_)), queries)?;
        let mut clock = StageClock::new(observer);
        let names = side_names(src, tgt);
        let encoded = self.encode_sides(ws, (src, tgt), names, options, probe, &mut clock)?;
        self.correspond_encoded(ws, encoded, names, queries, options, probe, clock)
    }

    /// Two encoded sides through fusion, upsamplers and decoder, with the trace of both.
    #[allow(
        clippy::too_many_arguments,
        reason = "the working memory, both sides and their names, the queries, options, probe and clock"
    )]
    fn correspond_encoded(
        &self,
        ws: &mut Workspace,
        encoded: [Encoded; 2],
        names: [SideName; 2],
        queries: MatRef<'_>,
        options: &ForwardOptions,
        probe: &mut dyn Probe,
        mut clock: StageClock<'_>,
    ) -> Result<(Correspondences, Trace), ModelError> {
        let (enc_src, enc_tgt, up_src, up_tgt) =
            self.fuse_upsample(ws, encoded, names, options.par, probe, &mut clock)?;
        if probe.enabled() {
            // The fixtures record the upsampled cell centres once (of the first image side).
            if let Some(up) = [&up_src, &up_tgt].into_iter().find(|u| u.coord.is_none()) {
                probe.record(
                    "fenc.upscale_patch_coord_map",
                    self.cell_map(up.grid)?.as_ref(),
                );
            }
        }

        let matches = clock.run(Stage::Decoder, || {
            self.decode(&mut ws.decoder, &up_src, &up_tgt, queries, options, probe)
        })?;
        let trace = Trace {
            src: trace(enc_src, up_src.grid),
            tgt: trace(enc_tgt, up_tgt.grid),
            times: clock.times,
        };
        Ok((matches, trace))
    }

    /// Image-to-image matching both ways over one encoding (the official
    /// `forward_img_to_img_bidirectional`): `queries` of `src` are decoded into `tgt`, and
    /// their predictions, as `tgt` network pixels `(x·W, y·H)`, are decoded back into `src`
    /// with the fused features' roles swapped. Returns (src→tgt, tgt→src).
    ///
    /// # Errors
    /// As [`forward`](Self::forward), and [`ModelError::Input`] when either side is a cloud.
    pub fn forward_bidirectional(
        &self,
        src: &ImageInput,
        tgt: &ImageInput,
        queries: MatRef<'_>,
        options: &ForwardOptions,
    ) -> Result<(Correspondences, Correspondences), ModelError> {
        check_query_width(true, queries)?;
        let (src, tgt_size) = (Input::Image(src), (tgt.width(), tgt.height()));
        let tgt = Input::Image(tgt);
        self.in_kept_workspace(|ws| {
            let mut clock = StageClock::new(None);
            let names = side_names(src, tgt);
            let encoded =
                self.encode_sides(ws, (src, tgt), names, options, &mut NoProbe, &mut clock)?;
            self.bidirectional(ws, encoded, queries, tgt_size, options)
        })
    }

    /// Fusion and upsamplers once, then the decoder both ways; `tgt_size` is the target's
    /// network image `(width, height)` in pixels.
    fn bidirectional(
        &self,
        ws: &mut Workspace,
        encoded: [Encoded; 2],
        queries: MatRef<'_>,
        (width, height): (usize, usize),
        options: &ForwardOptions,
    ) -> Result<(Correspondences, Correspondences), ModelError> {
        let probe: &mut dyn Probe = &mut NoProbe;
        let mut clock = StageClock::new(None);
        let names = encoded_names(&encoded[0], &encoded[1]);
        let (_, _, up_src, up_tgt) =
            self.fuse_upsample(ws, encoded, names, options.par, probe, &mut clock)?;
        let forward = self.decode(&mut ws.decoder, &up_src, &up_tgt, queries, options, probe)?;
        let back_queries = corr_to_pixels(&forward.corr, width, height);
        let backward = self.decode(
            &mut ws.decoder,
            &up_tgt,
            &up_src,
            back_queries.as_ref(),
            options,
            probe,
        )?;
        Ok((forward, backward))
    }

    /// Both sides through their backbones, side by side where that is faster.
    fn encode_sides(
        &self,
        ws: &mut Workspace,
        (src, tgt): (Input<'_>, Input<'_>),
        names: [SideName; 2],
        options: &ForwardOptions,
        probe: &mut dyn Probe,
        clock: &mut StageClock<'_>,
    ) -> Result<[Encoded; 2], ModelError> {
        let par = options.par;
        let [side_a, side_b] = &mut ws.sides;
        // Two images of one size: on several threads each image goes through the ViT on its
        // own half of them, so that no thread waits at the end of an op for the other
        // (LayerNorm, GELU and the attention's row blocks split unevenly); on one thread
        // they share each GEMM (1536 rows, not two of 768). The per-block probes are per
        // image, so a recording run encodes them one by one.
        if let (Input::Image(a), Input::Image(b)) = (src, tgt)
            && !probe.enabled()
            && (a.height(), a.width()) == (b.height(), b.width())
        {
            let [enc_src, enc_tgt] = clock
                .run(Stage::ImageEncoder, || match par.halves() {
                    Some((pa, pb)) => {
                        let (ea, eb) = rayon::join(
                            || {
                                self.image_encoder
                                    .forward(a, &mut side_a.vit, pa, &mut NoProbe)
                            },
                            || {
                                self.image_encoder
                                    .forward(b, &mut side_b.vit, pb, &mut NoProbe)
                            },
                        );
                        Ok([ea?, eb?])
                    }
                    None => self
                        .image_encoder
                        .forward_pair([a, b], &mut side_a.vit, par),
                })
                .map_err(|e| ModelError::forward("img_encoder", e))?;
            return Ok([Encoded::Image(enc_src), Encoded::Image(enc_tgt)]);
        }
        // Two clouds of about one size: each through the point encoder on half the threads.
        if let (Input::Cloud(a), Input::Cloud(b), Some((pa, pb)), false) =
            (src, tgt, par.halves(), probe.enabled())
            && about_equal(a.len(), b.len())
        {
            let (enc_src, enc_tgt) = clock.run(Stage::PointEncoder, || {
                let schedules = (&options.src_schedule, &options.tgt_schedule);
                rayon::join(
                    || self.encode_side(src, names[0], schedules.0, side_a, pa, &mut NoProbe),
                    || self.encode_side(tgt, names[1], schedules.1, side_b, pb, &mut NoProbe),
                )
            });
            return Ok([enc_src?, enc_tgt?]);
        }
        // One after the other, both in the first side's memory.
        let enc_src = clock.run(backbone_stage(src), || {
            self.encode_side(src, names[0], &options.src_schedule, side_a, par, probe)
        })?;
        let enc_tgt = clock.run(backbone_stage(tgt), || {
            self.encode_side(tgt, names[1], &options.tgt_schedule, side_a, par, probe)
        })?;
        Ok([enc_src, enc_tgt])
    }

    /// The encoded sides through the fusion encoder and their upsamplers.
    fn fuse_upsample(
        &self,
        ws: &mut Workspace,
        [mut enc_src, mut enc_tgt]: [Encoded; 2],
        [src_name, tgt_name]: [SideName; 2],
        par: Par,
        probe: &mut dyn Probe,
        clock: &mut StageClock<'_>,
    ) -> Result<(Encoded, Encoded, Upsampled, Upsampled), ModelError> {
        let Workspace {
            fusion,
            sides: [side_a, side_b],
            ..
        } = ws;
        let fused = clock
            .run(Stage::Fusion, || {
                self.fusion.forward(
                    fusion_side(&mut enc_src),
                    fusion_side(&mut enc_tgt),
                    fusion,
                    par,
                    probe,
                )
            })
            .map_err(|e| ModelError::forward("feat_encoder", e))?;

        // Two images, or two clouds of about one size: one upsampler each on half the
        // threads, as in the backbones.
        let same_kind = match (&enc_src, &enc_tgt) {
            (Encoded::Image(_), Encoded::Image(_)) => true,
            (Encoded::Cloud(a), Encoded::Cloud(b)) => {
                let points = |c: &EncodedCloud| c.levels.first().map_or(0, |l| l.coord.len());
                about_equal(points(a), points(b))
            }
            _ => false,
        };
        if let (true, Some((pa, pb)), false) = (same_kind, par.halves(), probe.enabled()) {
            let (up_src, up_tgt) = clock.run(upsampler_stage(&enc_src), || {
                rayon::join(
                    || self.upsample(&mut enc_src, &fused.src, src_name, side_a, pa, &mut NoProbe),
                    || self.upsample(&mut enc_tgt, &fused.tgt, tgt_name, side_b, pb, &mut NoProbe),
                )
            });
            return Ok((enc_src, enc_tgt, up_src?, up_tgt?));
        }
        // One after the other, both in the first side's memory.
        let up_src = clock.run(upsampler_stage(&enc_src), || {
            self.upsample(&mut enc_src, &fused.src, src_name, side_a, par, probe)
        })?;
        let up_tgt = clock.run(upsampler_stage(&enc_tgt), || {
            self.upsample(&mut enc_tgt, &fused.tgt, tgt_name, side_a, par, probe)
        })?;
        Ok((enc_src, enc_tgt, up_src, up_tgt))
    }

    /// The decoder over two upsampled sides: `src` supplies the query descriptors, `tgt` the
    /// memory.
    fn decode(
        &self,
        scratch: &mut DecoderScratch,
        up_src: &Upsampled,
        up_tgt: &Upsampled,
        queries: MatRef<'_>,
        options: &ForwardOptions,
        probe: &mut dyn Probe,
    ) -> Result<Correspondences, ModelError> {
        let par = options.par;
        let source = match &up_src.coord {
            None => Source::Image {
                feat: up_src.feat.as_ref(),
                height: up_src.grid.0,
                width: up_src.grid.1,
            },
            Some(coord) => Source::Points {
                feat: up_src.feat.as_ref(),
                coord: coord.as_ref(),
            },
        };
        let cell_map;
        let memory = match &up_tgt.coord {
            None => {
                cell_map = self.cell_map(up_tgt.grid)?;
                Memory::Image {
                    feat: up_tgt.feat.as_ref(),
                    coord: cell_map.as_ref(),
                    height: up_tgt.grid.0,
                    width: up_tgt.grid.1,
                }
            }
            Some(coord) => Memory::Points {
                feat: up_tgt.feat.as_ref(),
                coord: coord.as_ref(),
            },
        };
        let matches = self
            .decoder
            .forward_in(
                scratch,
                DecoderInputs {
                    source,
                    memory,
                    queries,
                },
                &options.run_options(),
                probe,
                par,
            )
            .map_err(|e| ModelError::forward("decoder", e))?;
        Ok(Correspondences {
            corr: matches.corr,
            info: matches.info,
        })
    }

    /// One side through its backbone, in that side's memory.
    fn encode_side(
        &self,
        input: Input<'_>,
        name: SideName,
        schedule: &OrderSchedule,
        scratch: &mut SideScratch,
        par: Par,
        probe: &mut dyn Probe,
    ) -> Result<Encoded, ModelError> {
        let mut probe = Prefixed {
            prefix: name.prefix,
            inner: probe,
        };
        match input {
            Input::Image(image) => self
                .image_encoder
                .forward(image, &mut scratch.vit, par, &mut probe)
                .map(Encoded::Image)
                .map_err(|e| ModelError::forward("img_encoder", e)),
            Input::Cloud(cloud) => {
                one_cloud(cloud, name.side)?;
                self.point_encoder
                    .forward(cloud, schedule, &mut scratch.pt, par, &mut probe)
                    .map(|c| Encoded::Cloud(Box::new(c)))
                    .map_err(|e| ModelError::forward("pcd_encoder", e))
            }
        }
    }

    /// One side's fused tokens onto the decoder's resolution (`H/4 × W/4`, or level 1), in
    /// `scratch` (the image upsampler's hidden activations, the point upsampler's buffers).
    fn upsample(
        &self,
        encoded: &mut Encoded,
        fused: &Mat,
        name: SideName,
        scratch: &mut SideScratch,
        par: Par,
        probe: &mut dyn Probe,
    ) -> Result<Upsampled, ModelError> {
        match encoded {
            Encoded::Image(image) => {
                let up = self
                    .image_upsampler
                    .forward_in(
                        &mut scratch.image_upsampler,
                        ImageTokens {
                            backbone: image.tokens.as_ref(),
                            fused: fused.as_ref(),
                            height: image.rows,
                            width: image.cols,
                        },
                        par,
                        probe,
                        &format!("fenc.img_up.{}", name.side),
                    )
                    .map_err(|e| ModelError::forward("feat_encoder.img_upsampler", e))?;
                Ok(Upsampled {
                    feat: up.feat,
                    coord: None,
                    grid: (up.height, up.width),
                })
            }
            Encoded::Cloud(cloud) => {
                let mut probe = Prefixed {
                    prefix: name.prefix,
                    inner: probe,
                };
                let feat = self
                    .point_upsampler
                    .forward(
                        fused.as_ref(),
                        cloud,
                        &mut scratch.point_upsampler,
                        par,
                        &mut probe,
                    )
                    .map_err(|e| ModelError::forward("feat_encoder.pcd_upsampler", e))?;
                // The upsampler wrote the parent level (level 1 of the official model).
                let parent = cloud.levels.len().saturating_sub(2);
                let coords: Vec<f32> = cloud
                    .levels
                    .get(parent)
                    .map(|l| l.coord.iter().flatten().copied().collect())
                    .unwrap_or_default();
                let coord = Mat::from_vec(coords, feat.rows(), 3)
                    .map_err(|e| ModelError::forward("feat_encoder.pcd_upsampler", e))?;
                Ok(Upsampled {
                    feat,
                    coord: Some(coord),
                    grid: (0, 0),
                })
            }
        }
    }

    /// The upsampled image grid's cell centres `(x, y)` normalised by the grid extent.
    fn cell_map(&self, (height, width): (usize, usize)) -> Result<Mat, ModelError> {
        let data: Vec<f32> = cell_centres(height, width, self.cell())
            .into_iter()
            .flatten()
            .collect();
        Mat::from_vec(data, height * width, 2)
            .map_err(|e| ModelError::forward("feat_encoder.img_upsampler", e))
    }
}

/// The stage a side's backbone belongs to.
fn backbone_stage(input: Input<'_>) -> Stage {
    match input {
        Input::Image(_) => Stage::ImageEncoder,
        Input::Cloud(_) => Stage::PointEncoder,
    }
}

/// The stage a side's upsampler belongs to.
/// One side's names: `src` or `tgt`, and the fixtures' key prefix of its backbone
/// (`img_src.`, `pcd_tgt.`, …).
#[derive(Clone, Copy, Debug)]
struct SideName {
    side: &'static str,
    prefix: &'static str,
}

fn upsampler_stage(encoded: &Encoded) -> Stage {
    if encoded.is_image() {
        Stage::ImageUpsampler
    } else {
        Stage::PointUpsampler
    }
}

/// The names of a pair's sides: `src` and `tgt`, with the fixtures' prefixes of their kind.
fn side_names(src: Input<'_>, tgt: Input<'_>) -> [SideName; 2] {
    names_of(
        matches!(src, Input::Image(_)),
        matches!(tgt, Input::Image(_)),
    )
}

fn encoded_names(src: &Encoded, tgt: &Encoded) -> [SideName; 2] {
    names_of(src.is_image(), tgt.is_image())
}

fn names_of(src_is_image: bool, tgt_is_image: bool) -> [SideName; 2] {
    let prefix = |image, img, pcd| if image { img } else { pcd };
    [
        SideName {
            side: "src",
            prefix: prefix(src_is_image, "img_src.", "pcd_src."),
        },
        SideName {
            side: "tgt",
            prefix: prefix(tgt_is_image, "img_tgt.", "pcd_tgt."),
        },
    ]
}

/// Queries of an image source are pixels `(x, y)`, of a cloud source points `(x, y, z)`.
fn check_query_width(src_is_image: bool, queries: MatRef<'_>) -> Result<(), ModelError> {
    let width = if src_is_image { 2 } else { 3 };
    if queries.cols() == width {
        return Ok(());
    }
    Err(ModelError::Input {
        input: "queries",
        problem: format!(
            "a{} source takes queries of {width} columns, found {}",
            if src_is_image { "n image" } else { " cloud" },
            queries.cols()
        ),
    })
}

fn both_images() -> ModelError {
    ModelError::Input {
        input: "encodings",
        problem: "matching both ways takes two image encodings".into(),
    }
}

fn pick(input: Input<'_>, image: &'static str, cloud: &'static str) -> &'static str {
    match input {
        Input::Image(_) => image,
        Input::Cloud(_) => cloud,
    }
}

fn one_cloud(cloud: &PointBatch, side: &'static str) -> Result<(), ModelError> {
    match cloud.offsets().len() {
        1 => Ok(()),
        n => Err(ModelError::Input {
            input: side,
            problem: format!(
                "expected one point cloud, found a batch of {n} (take it apart with \
                 `PointBatch::clouds` and pass the pairs to `UniCorrn::forward_batch`)"
            ),
        }),
    }
}

fn fusion_side(encoded: &mut Encoded) -> FusionSide<'_> {
    match encoded {
        Encoded::Image(image) => FusionSide::Image {
            tokens: image.tokens.as_ref(),
            height: image.rows,
            width: image.cols,
        },
        Encoded::Cloud(cloud) => FusionSide::Points(cloud),
    }
}

fn trace(encoded: Encoded, upsampled: (usize, usize)) -> SideTrace {
    match encoded {
        Encoded::Image(image) => SideTrace::Image {
            tokens: (image.rows, image.cols),
            upsampled,
        },
        Encoded::Cloud(cloud) => SideTrace::Cloud(cloud),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_model_serves_many_threads() {
        fn shareable<T: Send + Sync>() {}
        shareable::<UniCorrn>();
    }

    #[test]
    fn a_batch_of_two_clouds_is_refused_by_name() {
        let batch =
            PointBatch::from_points(vec![[0.0; 3]; 4], vec![[0; 3]; 4], vec![2, 4]).unwrap();
        let err = one_cloud(&batch, "tgt").unwrap_err();
        assert!(matches!(err, ModelError::Input { input: "tgt", .. }));
        assert!(err.to_string().contains("batch of 2"), "{err}");
        let single = PointBatch::from_points(vec![[0.0; 3]; 4], vec![[0; 3]; 4], vec![4]).unwrap();
        assert!(one_cloud(&single, "src").is_ok());
    }
}
