//! The decoder driver (spec §6.6): descriptors, the block stack over query chunks, and the
//! output heads.

use alloc::format;
use alloc::vec;
use alloc::vec::Vec;

use unicorrn_abspe::BijectivePosEncoding;
use unicorrn_knn::GaussianKnn;
use unicorrn_nn::{Linear, Mlp, Probe, WeightPath};
use unicorrn_rope::{Rope3d, RopeContinuous2d, RopeTable};
use unicorrn_tensor::{Mat, MatRef, Par, TensorError};

use crate::matching::block::{ChunkScratch, ChunkState, DecoderBlock, MemorySide, PositionValues};
use crate::matching::sample::{sample_image, sample_points};
use crate::matching::{
    DecoderInputs, GM_WIDTH, MatchingConfig, MatchingError, Memory, Modality, PositionStream,
    RunOptions, Source,
};

/// The decoder's answer for every query.
#[derive(Clone, Debug)]
pub struct Matches {
    /// `(Q, 2)` normalised `(x/W, y/H)` for an image target, `(Q, 3)` in the target cloud's
    /// normalised frame for a point target. Not clamped.
    pub corr: Mat,
    /// `(Q)` raw `info_embed` output (the confidence the official inference thresholds).
    pub info: Vec<f32>,
}

/// `QueryMatchingDecoder`: loaded from the `decoder.*` keys.
#[derive(Clone, Debug)]
pub struct QueryDecoder {
    config: MatchingConfig,
    descriptor_2d: Linear,
    descriptor_3d: Linear,
    sigma: f32,
    encoding_2d: BijectivePosEncoding,
    encoding_3d: BijectivePosEncoding,
    rope_2d: RopeContinuous2d,
    rope_3d: Rope3d,
    blocks: Vec<DecoderBlock>,
    info_embed: Mlp,
}

/// The working memory of [`QueryDecoder::forward_in`]: grows on first use, then reused.
#[derive(Default)]
pub struct DecoderScratch {
    side: MemorySide,
    chunk: ChunkScratch,
    hidden: Vec<f32>,
}

impl core::fmt::Debug for DecoderScratch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DecoderScratch").finish_non_exhaustive()
    }
}

impl QueryDecoder {
    /// Loads the decoder below `path` (the `decoder` module). The position embeddings'
    /// pseudo-inverses are computed here, once.
    ///
    /// Missing or mis-shaped tensors are reported by the loader's `finish`.
    ///
    /// # Errors
    /// [`MatchingError::Config`] for an unusable config; [`MatchingError::PosEncoding`]
    /// if a position embedding has non-finite values or its SVD fails.
    pub fn load(path: &WeightPath<'_>, config: &MatchingConfig) -> Result<Self, MatchingError> {
        config.check()?;
        let (c, d, r) = (config.in_dim, config.query_dim, config.pos_dim);
        let encoding = |name: &str, dim: usize| -> Result<BijectivePosEncoding, MatchingError> {
            // f32 in every precision: its pseudo-inverse decodes the predicted positions.
            let layer = Linear::load_f32(&path.at(name).at("position_encoder"), dim, r, true);
            let bias = layer.bias().unwrap_or(&[]);
            let weight = layer
                .weight()
                .ok_or(MatchingError::Tensor(TensorError::Invalid {
                    param: "position encoder",
                    requirement: "an f32 weight",
                }))?;
            Ok(BijectivePosEncoding::new(weight, bias)?)
        };
        // A 0-dim tensor; a missing one (zero placeholder) is reported by `finish`, and a
        // zero σ is refused by the 3D sampling.
        let sigma = path.at("knn_sampler").param("sigma", &[]);
        let sigma = sigma.data().first().copied().unwrap_or(0.0);
        Ok(Self {
            descriptor_2d: Linear::load(&path.at("descriptor_2d"), c, d, true),
            descriptor_3d: Linear::load(&path.at("descriptor_3d"), c, d, true),
            sigma,
            encoding_2d: encoding("learnable_pos_encoder_2d", 2)?,
            encoding_3d: encoding("learnable_pos_encoder_3d", 3)?,
            rope_2d: RopeContinuous2d::new(config.head_dim())?,
            rope_3d: Rope3d::new(config.head_dim())?,
            blocks: (0..config.depth)
                .map(|i| DecoderBlock::load(&path.at("query_decoder_blocks").at(i), config))
                .collect(),
            info_embed: Mlp::load(&path.at("info_embed"), d, d, 1),
            config: config.clone(),
        })
    }

    /// The config the decoder was built with.
    pub fn config(&self) -> &MatchingConfig {
        &self.config
    }

    /// The learned kNN scale `σ` (`decoder.knn_sampler.sigma`).
    pub fn sigma(&self) -> f32 {
        self.sigma
    }

    /// The invertible position embedding of a modality (`learnable_pos_encoder_{2d,3d}`).
    pub fn encoding(&self, modality: Modality) -> &BijectivePosEncoding {
        match modality {
            Modality::Image => &self.encoding_2d,
            Modality::Points => &self.encoding_3d,
        }
    }

    fn descriptor(&self, modality: Modality) -> &Linear {
        match modality {
            Modality::Image => &self.descriptor_2d,
            Modality::Points => &self.descriptor_3d,
        }
    }

    fn rope_table(
        &self,
        modality: Modality,
        positions: MatRef<'_>,
        par: Par,
    ) -> Result<RopeTable, MatchingError> {
        Ok(match modality {
            Modality::Image => {
                let p: Vec<[f32; 2]> = positions.iter_rows().map(|r| [r[0], r[1]]).collect();
                self.rope_2d.table(&p, par)?
            }
            Modality::Points => {
                let p: Vec<[f32; 3]> = positions.iter_rows().map(|r| [r[0], r[1], r[2]]).collect();
                self.rope_3d.table(&p, par)?
            }
        })
    }

    /// Decodes `inputs.queries` against `inputs.memory`: `queries (Q, 2)` pixels `(x, y)` of
    /// the network image for an image source, `(Q, 3)` points in the source cloud's frame
    /// for a point source.
    ///
    /// `probe` receives the fixture's intermediates (`dec.desc_proj.{src,tgt}`,
    /// `dec.mem_pos_embed`, `dec.src_desc_knn_idx` (indices as f32), `out.desc_src`,
    /// `dec.layer{l}.{q,hidden_state,gm_raw,qpos}`, `out.gm_intermediates.{l}`,
    /// `out.corr_predictions`, `out.info_predictions`, `out.qfeat_src`, `derived.confidence`,
    /// and `derived.corr_px` for an image target).
    ///
    /// # Errors
    /// [`MatchingError::Input`] naming the input whose shape does not fit; the kernels'
    /// errors for non-finite values, an empty memory or source, or `σ = 0`.
    pub fn forward(
        &self,
        inputs: DecoderInputs<'_>,
        options: &RunOptions,
        probe: &mut dyn Probe,
        par: Par,
    ) -> Result<Matches, MatchingError> {
        let mut scratch = DecoderScratch::default();
        self.forward_in(&mut scratch, inputs, options, probe, par)
    }

    /// [`forward`](Self::forward) with the layers' working memory in `scratch` (the memory
    /// side's keys and values, the packed attention memory, the query chunks' buffers),
    /// kept by the caller and reused by the next call: same results, bit for bit.
    ///
    /// # Errors
    /// As [`forward`](Self::forward).
    pub fn forward_in(
        &self,
        scratch: &mut DecoderScratch,
        inputs: DecoderInputs<'_>,
        options: &RunOptions,
        probe: &mut dyn Probe,
        par: Par,
    ) -> Result<Matches, MatchingError> {
        let DecoderScratch {
            side,
            chunk: scratch,
            hidden,
        } = scratch;
        self.check_inputs(&inputs, options)?;
        let DecoderInputs {
            source,
            memory,
            queries,
        } = inputs;
        let cfg = &self.config;
        let (nq, r) = (queries.rows(), cfg.pos_dim);
        let (src, tgt) = (source.modality(), memory.modality());
        let mut q = self.sample_queries(&source, queries, options, probe, par)?;
        let mem = self.descriptor(tgt).apply(memory.feat(), par)?;
        if probe.enabled() {
            probe.record("dec.desc_proj.tgt", mem.as_ref());
        }
        let positions = MemoryPositions::new(
            memory.coord(),
            self.encoding(tgt),
            r,
            cfg.heads,
            options.position_stream,
            probe,
        )?;
        let key_rope = self.rope_table(tgt, memory.coord(), par)?;
        if probe.enabled() {
            probe.record("out.desc_src", q.as_ref());
        }

        // The block stack: memory work once per layer, query work chunk by chunk.
        let src_encoding = self.encoding(src);
        let pooled = positions.values(self.encoding(tgt), options.position_stream);
        let mut h = Mat::zeros(nq, r);
        let mut gm = Mat::zeros(nq, GM_WIDTH);
        let mut qpos = Mat::zeros(nq, src.coord_dim());
        let chunk = options.query_chunk;
        for (l, block) in self.blocks.iter().enumerate() {
            let appearance_only = l == 0;
            let rope = (!appearance_only).then_some(&key_rope);
            block.prepare_memory(mem.as_ref(), rope, cfg.heads, side, par)?;
            // Keys and values validated and packed once per layer, for every chunk.
            let prepared = side.prepare(
                &pooled,
                positions.gm_values.as_ref(),
                &mut scratch.attention,
                par,
            )?;
            if !appearance_only {
                // The query position is decoded with the *source* modality's embedding,
                // whatever space the hidden state lives in (spec §10.3).
                src_encoding.decode(h.as_ref(), qpos.as_mut())?;
            }
            for start in (0..nq).step_by(chunk) {
                let c = chunk.min(nq - start);
                let table = if appearance_only {
                    None
                } else {
                    Some(self.rope_table(src, qpos.as_ref().row_block(start, c)?, par)?)
                };
                let (mut q_all, mut h_all, mut gm_all) = (q.as_mut(), h.as_mut(), gm.as_mut());
                let state = ChunkState {
                    q: q_all.row_block_mut(start, c)?,
                    h: h_all.row_block_mut(start, c)?,
                    gm: gm_all.row_block_mut(start, c)?,
                    rope: table.as_ref(),
                };
                block.forward_chunk(state, &prepared, cfg.heads, &pooled, scratch, par)?;
            }
            if probe.enabled() {
                probe.record(&format!("dec.layer{l}.q"), q.as_ref());
                probe.record(&format!("dec.layer{l}.hidden_state"), h.as_ref());
                probe.record(&format!("dec.layer{l}.gm_raw"), gm.as_ref());
                if !appearance_only {
                    probe.record(&format!("dec.layer{l}.qpos"), qpos.as_ref());
                }
                let pooled = gm.as_ref().columns(0, tgt.coord_dim())?;
                probe.record(&format!("out.gm_intermediates.{l}"), pooled);
            }
        }
        self.heads(&memory, &q, &h, hidden, probe, par)
    }

    /// The query stream's start: the source's descriptors (projected before they are
    /// sampled), sampled at the queries: bilinearly on an image, by Gaussian kNN pooling in
    /// a cloud.
    fn sample_queries(
        &self,
        source: &Source<'_>,
        queries: MatRef<'_>,
        options: &RunOptions,
        probe: &mut dyn Probe,
        par: Par,
    ) -> Result<Mat, MatchingError> {
        let cfg = &self.config;
        let nq = queries.rows();
        let projected = self
            .descriptor(source.modality())
            .apply(source.feat(), par)?;
        if probe.enabled() {
            probe.record("dec.desc_proj.src", projected.as_ref());
        }
        let mut q = Mat::zeros(nq, cfg.query_dim);
        match *source {
            Source::Image { height, width, .. } => sample_image(
                projected.as_ref(),
                height,
                width,
                cfg.cell_size,
                queries,
                q.as_mut(),
            )?,
            Source::Points { coord, .. } => {
                let knn = GaussianKnn::new(cfg.k, self.sigma)?.with_distance(options.knn_distance);
                let k = knn.neighbours(coord.rows());
                let mut indices = vec![0u32; nq * k];
                sample_points(
                    projected.as_ref(),
                    coord,
                    &knn,
                    queries,
                    q.as_mut(),
                    Some(&mut indices),
                    par,
                )?;
                if probe.enabled() {
                    let as_f32: Vec<f32> = indices.iter().map(|&i| i as f32).collect();
                    probe.record("dec.src_desc_knn_idx", MatRef::new(&as_f32, nq, k)?);
                }
            }
        }
        Ok(q)
    }

    /// The output heads: the final position decoded with the *target* modality's
    /// embedding, the confidence from the query stream.
    fn heads(
        &self,
        memory: &Memory<'_>,
        q: &Mat,
        h: &Mat,
        hidden: &mut Vec<f32>,
        probe: &mut dyn Probe,
        par: Par,
    ) -> Result<Matches, MatchingError> {
        let cfg = &self.config;
        let tgt = memory.modality();
        let nq = q.rows();
        let mut corr = Mat::zeros(nq, tgt.coord_dim());
        self.encoding(tgt).decode(h.as_ref(), corr.as_mut())?;
        let mut info = Mat::zeros(nq, 1);
        self.info_embed
            .forward(q.as_ref(), info.as_mut(), hidden, par)?;
        if probe.enabled() {
            probe.record("out.corr_predictions", corr.as_ref());
            probe.record("out.info_predictions", info.as_ref());
            probe.record("out.qfeat_src", q.as_ref());
            probe.record("derived.confidence", info.as_ref());
            if let Memory::Image { height, width, .. } = *memory {
                let (w, h) = (
                    cfg.cell_size.saturating_mul(width),
                    cfg.cell_size.saturating_mul(height),
                );
                let px = corr_to_pixels(&corr, w, h);
                probe.record("derived.corr_px", px.as_ref());
            }
        }
        Ok(Matches {
            corr,
            info: info.into_vec(),
        })
    }

    fn check_inputs(
        &self,
        inputs: &DecoderInputs<'_>,
        options: &RunOptions,
    ) -> Result<(), MatchingError> {
        let DecoderInputs {
            source,
            memory,
            queries,
        } = inputs;
        let input = |input, problem| Err(MatchingError::Input { input, problem });
        let c = self.config.in_dim;
        if options.query_chunk == 0 {
            return input("query chunk", "must be positive".into());
        }
        let src = source.modality();
        if queries.cols() != src.coord_dim() {
            return input(
                "queries",
                format!(
                    "{} columns, the source needs {}",
                    queries.cols(),
                    src.coord_dim()
                ),
            );
        }
        if source.feat().cols() != c {
            return input(
                "source features",
                format!("{} channels, the decoder takes {c}", source.feat().cols()),
            );
        }
        match source {
            Source::Image {
                feat,
                height,
                width,
            } => {
                if height.checked_mul(*width) != Some(feat.rows()) {
                    return input(
                        "source features",
                        format!("{} rows for a {height}×{width} grid", feat.rows()),
                    );
                }
            }
            Source::Points { feat, coord } => {
                if coord.cols() != 3 || coord.rows() != feat.rows() {
                    return input(
                        "source coordinates",
                        format!(
                            "{}×{} for {} points (need N×3)",
                            coord.rows(),
                            coord.cols(),
                            feat.rows()
                        ),
                    );
                }
            }
        }
        let (feat, coord) = (memory.feat(), memory.coord());
        if feat.cols() != c {
            return input(
                "memory features",
                format!("{} channels, the decoder takes {c}", feat.cols()),
            );
        }
        if feat.rows() == 0 {
            return input("memory features", "no memory token".into());
        }
        let cd = memory.modality().coord_dim();
        if coord.rows() != feat.rows() || coord.cols() != cd {
            return input(
                "memory positions",
                format!(
                    "{}×{} for {} tokens (need N×{cd})",
                    coord.rows(),
                    coord.cols(),
                    feat.rows()
                ),
            );
        }
        if let Memory::Image { height, width, .. } = memory
            && height.checked_mul(*width) != Some(feat.rows())
        {
            return input(
                "memory features",
                format!("{} rows for a {height}×{width} grid", feat.rows()),
            );
        }
        Ok(())
    }
}

/// The memory side's positions, built once per call for every layer and chunk: the raw
/// coordinates `gm = [pos, 0…]` pooled by every layer, and what the position stream pools
/// (the embedded `res` in reference mode, else the coordinates, repeated per head when
/// there are several).
struct MemoryPositions {
    /// `res = E(memory positions)`: built in reference mode, or for a probe.
    res: Option<Mat>,
    /// `(N, H·c)`: every head's own copy of the coordinates (`H > 1`, pooled mode).
    head_coords: Option<Mat>,
    /// `(N, 4)`: the coordinates, zero-padded.
    gm_values: Mat,
}

impl MemoryPositions {
    fn new(
        coord: MatRef<'_>,
        encoding: &BijectivePosEncoding,
        pos_dim: usize,
        heads: usize,
        stream: PositionStream,
        probe: &mut dyn Probe,
    ) -> Result<Self, MatchingError> {
        let n = coord.rows();
        let res = if probe.enabled() || stream == PositionStream::Values {
            let mut res = Mat::zeros(n, pos_dim);
            encoding.encode(coord, res.as_mut())?;
            if probe.enabled() {
                probe.record("dec.mem_pos_embed", res.as_ref());
            }
            Some(res)
        } else {
            None
        };
        let mut gm_values = Mat::zeros(n, GM_WIDTH);
        for (row, p) in coord.iter_rows().enumerate() {
            gm_values.row_mut(row)[..p.len()].copy_from_slice(p);
        }
        // Each head pools only its share of `gm`'s columns: with several heads, every head
        // needs its own copy of the coordinates.
        let head_coords = (stream == PositionStream::FromCoordinates && heads > 1).then(|| {
            let mut m = Mat::zeros(n, heads * coord.cols());
            for (row, p) in coord.iter_rows().enumerate() {
                for block in m.row_mut(row).chunks_exact_mut(coord.cols()) {
                    block.copy_from_slice(p);
                }
            }
            m
        });
        Ok(Self {
            res,
            head_coords,
            gm_values,
        })
    }

    /// What the position stream pools.
    fn values<'a>(
        &'a self,
        encoding: &'a BijectivePosEncoding,
        stream: PositionStream,
    ) -> PositionValues<'a> {
        match (&self.res, &self.head_coords, stream) {
            (Some(res), _, PositionStream::Values) => PositionValues::Codes(res.as_ref()),
            (_, Some(coords), _) => PositionValues::PooledPerHead {
                encoding,
                coords: coords.as_ref(),
            },
            _ => PositionValues::Pooled(encoding),
        }
    }
}

/// Normalised image predictions `(x/W, y/H)` to pixels of the `width × height` network image
/// (the official `coarse_matching` de-normalisation).
pub fn corr_to_pixels(corr: &Mat, width: usize, height: usize) -> Mat {
    let mut px = corr.clone();
    let scale = [width as f32, height as f32];
    for i in 0..px.rows() {
        for (v, s) in px.row_mut(i).iter_mut().zip(scale) {
            *v *= s;
        }
    }
    px
}
