//! The handler that runs the model: a validated request becomes the same pipeline call the
//! local `match` / `locate` / `register` commands make, reading the images and points straight
//! from the request's shared memory.
//!
//! Rows stay one per query: a query the pipeline drops (the cycle check) keeps its row with a
//! NaN match and confidence, so clients can tell which queries survived.
//!
//! Tagged inputs (protocol version 2) are looked up in the handler's [`FeatureCache`] by
//! frame id, checked against their content hash, and their encodings kept after the run:
//! a hit skips that side's backbone, and the answer is the same bit for bit.
//!
//! The protocol's value rules are checked here, in the passes that read the data anyway: a
//! cloud the pipeline's `prepare_cloud` refuses for a non-finite point is answered
//! `non_finite_point` with the float's index, and the queries are checked where they become
//! the pipeline's queries.

use std::sync::Arc;

use unicorrn_model::{Encoding, LoadOptions, LoadReport, UniCorrn, load_checkpoint, read_config};
use unicorrn_pipeline::{
    Coords, MatchSet, Mode, PipelineError, Queries, Queries2d, Refinement, Request, Settings, Side,
    SideEncodings, VOXEL_SIZE, Which, run_with,
};
use unicorrn_protocol::{
    CacheOutcome, ErrorCode, Field, FrameTag, Queries as ProtocolQueries, Side as ProtocolSide,
    ValidRequest, Violation, cloud_hash, first_non_finite, image_hash,
};

use crate::cache::{CacheKey, FeatureCache, Recipe};
use crate::server::{Answered, HandlerError};

/// The default `--cache-mib`: about 170 LARGE image encodings (3 MiB each), or a few
/// dense clouds.
pub const DEFAULT_CACHE_MIB: usize = 512;

/// The loaded model, how to run it, and the encodings of tagged inputs.
#[derive(Debug)]
pub struct ModelHandler {
    model: UniCorrn,
    /// The strict load report of [`load`](Self::load).
    report: Option<LoadReport>,
    threads: usize,
    query_chunk: usize,
    cache: FeatureCache,
}

impl ModelHandler {
    /// `threads` and `query_chunk` as `--threads` and `--query-chunk` locally; a feature
    /// cache of [`DEFAULT_CACHE_MIB`] (see [`with_cache_bytes`](Self::with_cache_bytes)).
    pub fn new(model: UniCorrn, threads: usize, query_chunk: usize) -> Self {
        Self {
            model,
            report: None,
            threads,
            query_chunk: query_chunk.max(1),
            cache: FeatureCache::new(DEFAULT_CACHE_MIB << 20),
        }
    }

    /// The same handler with a feature cache of `budget` bytes (0: none), emptied.
    pub fn with_cache_bytes(mut self, budget: usize) -> Self {
        self.cache = FeatureCache::new(budget);
        self
    }

    /// The feature cache (its budget, what it holds).
    pub fn cache(&self) -> &FeatureCache {
        &self.cache
    }

    /// Loads a config file and a checkpoint, as `unicorrn serve --config … --weights …`
    /// does (JSON or the official YAML; safetensors or the official `.pth`).
    ///
    /// # Errors
    /// A message naming the file that could not be read or does not fit.
    pub fn load(
        config: &std::path::Path,
        weights: &std::path::Path,
        threads: usize,
        query_chunk: usize,
    ) -> Result<Self, String> {
        Self::load_with(
            config,
            weights,
            threads,
            query_chunk,
            &LoadOptions::default(),
        )
    }

    /// [`load`](Self::load) with load options (`--precision bf16`).
    ///
    /// # Errors
    /// As [`load`](Self::load), and when the bf16 backend cannot run here.
    pub fn load_with(
        config: &std::path::Path,
        weights: &std::path::Path,
        threads: usize,
        query_chunk: usize,
        options: &LoadOptions,
    ) -> Result<Self, String> {
        let parsed = read_config(config).map_err(|e| e.to_string())?;
        let name = config.display().to_string();
        let loaded =
            load_checkpoint(&parsed, &name, weights, options).map_err(|e| e.to_string())?;
        let mut handler = Self::new(loaded.model, threads, query_chunk);
        handler.report = Some(loaded.report);
        Ok(handler)
    }

    /// The load report, when the handler loaded the model itself.
    pub fn report(&self) -> Option<&LoadReport> {
        self.report.as_ref()
    }

    /// The loaded model (to run the same pipelines locally, as the tests do).
    pub fn model(&self) -> &UniCorrn {
        &self.model
    }

    /// The network image size `(width, height)`, for [`ServerConfig::network_size`]
    /// (img2img cycle grids are laid on it).
    ///
    /// [`ServerConfig::network_size`]: crate::ServerConfig::network_size
    pub fn network_size(&self) -> (u32, u32) {
        let side = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
        let (width, height) = self.model.network_size();
        (side(width), side(height))
    }

    /// Runs the request's pipeline and fills the match and confidence columns of `rows`
    /// (the server wrote the query columns).
    ///
    /// # Errors
    /// [`HandlerError::Invalid`] for a value rule met while reading the request (a
    /// non-finite point or query, a query outside the image); [`HandlerError::Pipeline`] with
    /// the pipeline's error otherwise (a cloud of one point, a model refusal…).
    pub fn handle(
        &mut self,
        request: &ValidRequest<'_>,
        rows: &mut [f32],
    ) -> Result<Answered, HandlerError> {
        let (source, target) = (side(&request.source)?, side(&request.target)?);
        let options = request.options;
        // 0 on the wire: the official value.
        let official = |v: f32| (v > 0.0).then_some(f64::from(v));
        let mode = match (options.cycle, options.coarse_to_fine) {
            (Some(r), _) => Mode::Cycle {
                radius: official(r),
            },
            (None, true) => Mode::CoarseToFine(Refinement::default()),
            (None, false) => Mode::Coarse,
        };
        let pipeline_request = Request {
            source,
            target,
            queries: queries(request, mode)?,
            mode,
            settings: Settings {
                seed: options.seed,
                threads: self.threads,
                query_chunk: self.query_chunk,
                voxel_size: official(options.voxel_size).unwrap_or(VOXEL_SIZE),
            },
        };
        let settings = pipeline_request.settings;
        let looked_up = [
            self.look_up(request, Which::Source, &settings),
            self.look_up(request, Which::Target, &settings),
        ];
        let [source_hit, target_hit] = looked_up
            .each_ref()
            .map(|l| l.as_ref().and_then(|l| l.found.clone()));
        let offered = SideEncodings {
            source: source_hit,
            target: target_hit,
        };
        let (response, made) =
            run_with(&self.model, &pipeline_request, offered).map_err(|e| refused(request, e))?;
        write_rows(request, &response.matches, rows)?;
        let [source, target] = looked_up;
        Ok(Answered {
            source: self.keep(source, made.source),
            target: self.keep(target, made.target),
        })
    }

    /// A tagged side's cache entry: its key (when the tag's hash is the content's) and what
    /// the cache holds for it.
    fn look_up(
        &mut self,
        request: &ValidRequest<'_>,
        which: Which,
        settings: &Settings,
    ) -> Option<LookUp> {
        let (tag, side, other) = match which {
            Which::Source => (request.source_tag?, request.source, request.target),
            Which::Target => (request.target_tag?, request.target, request.source),
        };
        let FrameTag { frame_id, hash } = tag;
        let (actual, recipe) = match side {
            ProtocolSide::Image(view) => {
                let recipe = Recipe::Image {
                    beside_cloud: matches!(other, ProtocolSide::Cloud(_)),
                };
                (image_hash(view.width, view.height, view.rgb), recipe)
            }
            ProtocolSide::Cloud(points) => {
                let seed = match which {
                    Which::Source => settings.seed,
                    Which::Target => settings.seed.wrapping_add(1),
                };
                let recipe = Recipe::Cloud {
                    beside_image: matches!(other, ProtocolSide::Image(_)),
                    seed,
                    voxel_bits: settings.voxel_size.to_bits(),
                };
                (cloud_hash(bytemuck::cast_slice(points)), recipe)
            }
        };
        if actual != hash {
            return Some(LookUp {
                key: None,
                hash: actual,
                found: None,
            });
        }
        let key = CacheKey { frame_id, recipe };
        let found = self.cache.get(&key, hash);
        Some(LookUp {
            key: Some(key),
            hash,
            found,
        })
    }

    /// Keeps a side's new encoding after the run and says what the cache did.
    fn keep(&mut self, looked_up: Option<LookUp>, made: Option<Arc<Encoding>>) -> CacheOutcome {
        let Some(LookUp { key, hash, found }) = looked_up else {
            return CacheOutcome::Untagged;
        };
        let Some(key) = key else {
            return CacheOutcome::HashMismatch;
        };
        if found.is_some() {
            return CacheOutcome::Hit;
        }
        match made.map(|encoding| self.cache.insert(key, hash, encoding)) {
            Some(true) => CacheOutcome::Miss,
            _ => CacheOutcome::NotKept,
        }
    }
}

/// A tagged side looked up in the cache.
struct LookUp {
    /// `None` when the tag's hash is not the content's.
    key: Option<CacheKey>,
    /// The content's hash.
    hash: u64,
    /// What the cache holds for it.
    found: Option<Arc<Encoding>>,
}

/// A side of the wire request as the pipeline's.
fn side<'a>(side: &ProtocolSide<'a>) -> Result<Side<'a>, HandlerError> {
    Ok(match *side {
        ProtocolSide::Image(view) => Side::Image {
            width: view.width as usize,
            height: view.height as usize,
            rgb: view.rgb,
        },
        // Validation made the length a multiple of 3 (count · 12 bytes).
        ProtocolSide::Cloud(p) => {
            Side::Cloud(bytemuck::try_cast_slice(p).map_err(|e| e.to_string())?)
        }
    })
}

/// Maps a pipeline refusal: a side the pipeline could not prepare because a coordinate is
/// NaN or infinite breaks the protocol's finite-points rule (answered `non_finite_point`,
/// detail the float's index); anything else is the pipeline's message. The scan runs only
/// on this error path: preparing the cloud already read every point.
fn refused(request: &ValidRequest<'_>, e: PipelineError) -> HandlerError {
    if let PipelineError::Side { side, .. } = &e {
        let (cloud, field) = match side {
            Which::Source => (&request.source, Field::SourcePoints),
            Which::Target => (&request.target, Field::TargetPoints),
        };
        if let ProtocolSide::Cloud(points) = *cloud
            && let Some(i) = first_non_finite(points)
        {
            return Violation::new(ErrorCode::NonFinitePoint, field, i).into();
        }
    }
    HandlerError::Pipeline(e)
}

/// The request's queries as the pipeline's: pixel queries as the local commands build them
/// (the official integer grid; integer queries when every coordinate is a whole number, as
/// from an integer query file; sub-pixel otherwise), point queries explicit or every
/// `step`-th source point. Explicit queries are checked finite and inside the image first.
fn queries(request: &ValidRequest<'_>, mode: Mode) -> Result<Queries, HandlerError> {
    request.check_queries()?;
    let pixels = matches!(request.source, ProtocolSide::Image(_));
    Ok(match (request.queries, pixels) {
        (ProtocolQueries::NetworkGrid { step, .. }, true) if matches!(mode, Mode::Cycle { .. }) => {
            Queries::NetworkGrid {
                step: step as usize,
            }
        }
        (ProtocolQueries::Grid { step }, true) => Queries::PixelGrid {
            step: step as usize,
        },
        (ProtocolQueries::Explicit(q), true) => {
            let pairs = q.chunks_exact(2);
            Queries::Pixels(if q.iter().all(|v| v.fract() == 0.0) {
                // Validated inside the image, so within i32.
                Queries2d::Integer(pairs.map(|p| [p[0] as i32, p[1] as i32]).collect())
            } else {
                Queries2d::Subpixel(pairs.map(|p| [f64::from(p[0]), f64::from(p[1])]).collect())
            })
        }
        (ProtocolQueries::NetworkGrid { .. }, true) => {
            return Err(HandlerError::Failed(
                "a network grid outside cycle mode".into(),
            ));
        }
        (_, false) => {
            let mut q = [0f32; 3];
            Queries::Points(
                (0..request.row_count)
                    .filter_map(|i| {
                        request.query(i, &mut q)?;
                        Some(q.map(f64::from))
                    })
                    .collect(),
            )
        }
    })
}

/// Writes each kept match into its query's row; rows of dropped queries get NaN.
fn write_rows(request: &ValidRequest<'_>, set: &MatchSet, rows: &mut [f32]) -> Result<(), String> {
    let d = request.direction;
    let (s, t, f) = (d.source_dims(), d.target_dims(), d.row_floats());
    for row in rows.chunks_exact_mut(f) {
        row[s..].fill(f32::NAN);
    }
    for (k, &i) in set.index.iter().enumerate() {
        let matched = match &set.matches {
            Coords::Pixels(p) => p.get(k).map(|m| m.as_slice()),
            Coords::Points(p) => p.get(k).map(|m| m.as_slice()),
        };
        let (Some(matched), Some(&confidence)) = (matched, set.confidence.get(k)) else {
            return Err(format!(
                "the pipeline returned match {k} without coordinates or confidence"
            ));
        };
        let row = rows.get_mut(i * f..(i + 1) * f).ok_or_else(|| {
            format!(
                "the pipeline returned query index {i} of {}",
                request.row_count
            )
        })?;
        if matched.len() != t {
            return Err(format!(
                "match {k} has {} coordinates, expected {t}",
                matched.len()
            ));
        }
        for (out, &v) in row[s..s + t].iter_mut().zip(matched) {
            // The user's own units, from f64: f32 is what the wire carries.
            *out = v as f32;
        }
        row[s + t] = confidence;
    }
    Ok(())
}
