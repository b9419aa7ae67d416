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
enum Encoded {
    Image(EncodedImage),
    Cloud(Box<EncodedCloud>),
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
        let query_width = pick_width(src);
        if queries.cols() != query_width {
            return Err(ModelError::Input {
                input: "queries",
                problem: format!(
                    "a{} source takes queries of {query_width} columns, found {}",
                    if query_width == 2 {
                        "n image"
                    } else {
                        " cloud"
                    },
                    queries.cols()
                ),
            });
        }
        let mut clock = StageClock::new(observer);
        let (enc_src, enc_tgt, up_src, up_tgt) =
            self.encode_fuse_upsample(ws, src, tgt, options, probe, &mut clock)?;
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
        if queries.cols() != 2 {
            return Err(ModelError::Input {
                input: "queries",
                problem: format!(
                    "an image source takes queries of 2 columns, found {}",
                    queries.cols()
                ),
            });
        }
        self.in_kept_workspace(|ws| {
            let probe: &mut dyn Probe = &mut NoProbe;
            let mut clock = StageClock::new(None);
            let (_, _, up_src, up_tgt) = self.encode_fuse_upsample(
                ws,
                Input::Image(src),
                Input::Image(tgt),
                options,
                probe,
                &mut clock,
            )?;
            let forward =
                self.decode(&mut ws.decoder, &up_src, &up_tgt, queries, options, probe)?;
            let back_queries = corr_to_pixels(&forward.corr, tgt.width(), tgt.height());
            let backward = self.decode(
                &mut ws.decoder,
                &up_tgt,
                &up_src,
                back_queries.as_ref(),
                options,
                probe,
            )?;
            Ok((forward, backward))
        })
    }

    /// Both sides through their backbones, the fusion encoder and their upsamplers.
    fn encode_fuse_upsample(
        &self,
        ws: &mut Workspace,
        src: Input<'_>,
        tgt: Input<'_>,
        options: &ForwardOptions,
        probe: &mut dyn Probe,
        clock: &mut StageClock<'_>,
    ) -> Result<(Encoded, Encoded, Upsampled, Upsampled), ModelError> {
        let par = options.par;
        let names = [
            SideName {
                side: "src",
                prefix: pick(src, "img_src.", "pcd_src."),
            },
            SideName {
                side: "tgt",
                prefix: pick(tgt, "img_tgt.", "pcd_tgt."),
            },
        ];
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
            return self.fuse_upsample(
                ws,
                [Encoded::Image(enc_src), Encoded::Image(enc_tgt)],
                (src, tgt),
                names,
                par,
                probe,
                clock,
            );
        }
        // Two clouds of about one size: each through the point encoder on half the threads.
        if let (Input::Cloud(a), Input::Cloud(b), Some((pa, pb)), false) =
            (src, tgt, par.halves(), probe.enabled())
            && about_equal(a.len(), b.len())
        {
            let (enc_src, enc_tgt) = clock.run(Stage::PointEncoder, || {
                let schedules = (&options.src_schedule, &options.tgt_schedule);
                rayon::join(
                    || self.encode(src, names[0], schedules.0, side_a, pa, &mut NoProbe),
                    || self.encode(tgt, names[1], schedules.1, side_b, pb, &mut NoProbe),
                )
            });
            return self.fuse_upsample(
                ws,
                [enc_src?, enc_tgt?],
                (src, tgt),
                names,
                par,
                probe,
                clock,
            );
        }
        // One after the other, both in the first side's memory.
        let enc_src = clock.run(backbone_stage(src), || {
            self.encode(src, names[0], &options.src_schedule, side_a, par, probe)
        })?;
        let enc_tgt = clock.run(backbone_stage(tgt), || {
            self.encode(tgt, names[1], &options.tgt_schedule, side_a, par, probe)
        })?;
        self.fuse_upsample(ws, [enc_src, enc_tgt], (src, tgt), names, par, probe, clock)
    }

    /// The encoded sides through the fusion encoder and their upsamplers.
    #[allow(
        clippy::too_many_arguments,
        reason = "the working memory, both sides, their inputs and names, threads, probe and clock"
    )]
    fn fuse_upsample(
        &self,
        ws: &mut Workspace,
        [mut enc_src, mut enc_tgt]: [Encoded; 2],
        (src, tgt): (Input<'_>, Input<'_>),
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
            let (up_src, up_tgt) = clock.run(upsampler_stage(src), || {
                rayon::join(
                    || self.upsample(&mut enc_src, &fused.src, src_name, side_a, pa, &mut NoProbe),
                    || self.upsample(&mut enc_tgt, &fused.tgt, tgt_name, side_b, pb, &mut NoProbe),
                )
            });
            return Ok((enc_src, enc_tgt, up_src?, up_tgt?));
        }
        // One after the other, both in the first side's memory.
        let up_src = clock.run(upsampler_stage(src), || {
            self.upsample(&mut enc_src, &fused.src, src_name, side_a, par, probe)
        })?;
        let up_tgt = clock.run(upsampler_stage(tgt), || {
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
    fn encode(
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

fn upsampler_stage(input: Input<'_>) -> Stage {
    match input {
        Input::Image(_) => Stage::ImageUpsampler,
        Input::Cloud(_) => Stage::PointUpsampler,
    }
}

fn pick(input: Input<'_>, image: &'static str, cloud: &'static str) -> &'static str {
    match input {
        Input::Image(_) => image,
        Input::Cloud(_) => cloud,
    }
}

/// Query columns for a source: pixels `(x, y)` or points `(x, y, z)`.
fn pick_width(src: Input<'_>) -> usize {
    match src {
        Input::Image(_) => 2,
        Input::Cloud(_) => 3,
    }
}

fn one_cloud(cloud: &PointBatch, side: &'static str) -> Result<(), ModelError> {
    match cloud.offsets().len() {
        1 => Ok(()),
        n => Err(ModelError::Input {
            input: side,
            problem: format!("expected one point cloud, found a batch of {n}"),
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
