//! The handler that runs the model: a validated request becomes the same pipeline call the
//! local `match` / `locate` / `register` commands make, reading the images and points straight
//! from the request's shared memory.
//!
//! Rows stay one per query: a query the pipeline drops (the cycle check) keeps its row with a
//! NaN match and confidence, so clients can tell which queries survived.
//!
//! The protocol's value rules are checked here, in the passes that read the data anyway: a
//! cloud the pipeline's `prepare_cloud` refuses for a non-finite point is answered
//! `non_finite_point` with the float's index, and the queries are checked where they become
//! the pipeline's queries.

use unicorrn_model::{ForwardOptions, LoadOptions, UniCorrn};
use unicorrn_pipeline::{
    CloudRole, Coords, GRID_SIZE, MatchSet, Queries2d, fine::FineOptions, grid_queries, locate,
    locate_reverse, match_coarse, match_coarse_to_fine, match_cycle, prepare_cloud, prepare_image,
    register,
};
use unicorrn_protocol::{
    Direction, ErrorCode, Field, Queries, Side, ValidRequest, Violation, first_non_finite,
};
use unicorrn_ptv3::OrderSchedule;
use unicorrn_tensor::Par;

use crate::server::HandlerError;

/// The official cycle radius of 2D↔2D matching, in network pixels (the CLI's default).
const CYCLE_RADIUS_PX: f64 = 1.0;
/// The official cycle radius of 3D↔3D registration, in source units.
const CYCLE_RADIUS_3D: f64 = 0.02;

/// The loaded model and how to run it.
#[derive(Debug)]
pub struct ModelHandler {
    model: UniCorrn,
    network: (usize, usize),
    threads: usize,
    query_chunk: usize,
}

impl ModelHandler {
    /// `network` is the config's image size `(width, height)`; `threads` and `query_chunk`
    /// as `--threads` and `--query-chunk` locally.
    pub fn new(
        model: UniCorrn,
        network: (usize, usize),
        threads: usize,
        query_chunk: usize,
    ) -> Self {
        Self {
            model,
            network,
            threads,
            query_chunk: query_chunk.max(1),
        }
    }

    /// Loads a `config.json` and a `.safetensors` checkpoint (what `unicorrn serve --config …
    /// --weights …` does through the CLI's model options).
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
        let text = unicorrn_model::read_text_bounded(
            config,
            "config",
            unicorrn_model::MAX_CONFIG_FILE_BYTES,
        )
        .map_err(|e| e.to_string())?;
        let config_value = unicorrn_model::ModelConfig::from_json(&text)
            .map_err(|e| format!("{}: {e}", config.display()))?;
        let file = unicorrn_model::SafetensorsFile::open(weights)
            .map_err(|e| format!("{}: {e}", weights.display()))?;
        let (model, _) = UniCorrn::load_with(&config_value, &file, options).map_err(|e| {
            format!(
                "{} does not fit {}: {e}",
                weights.display(),
                config.display()
            )
        })?;
        let network = config_value
            .image_size()
            .map_err(|e| format!("{}: {e}", config.display()))?;
        Ok(Self::new(model, network, threads, query_chunk))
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
        (side(self.network.0), side(self.network.1))
    }

    /// Runs the request's pipeline and fills the match and confidence columns of `rows`
    /// (the server wrote the query columns).
    ///
    /// # Errors
    /// [`HandlerError::Invalid`] for a value rule met while reading the request (a
    /// non-finite point or query, a query outside the image); [`HandlerError::Failed`] with
    /// the pipeline's message otherwise (a cloud of one point, a model refusal…).
    pub fn handle(&self, request: &ValidRequest<'_>, rows: &mut [f32]) -> Result<(), HandlerError> {
        let seed = request.options.seed;
        let forward = ForwardOptions {
            par: Par::threads(self.threads),
            query_chunk: self.query_chunk,
            src_schedule: OrderSchedule::Seeded(seed),
            tgt_schedule: OrderSchedule::Seeded(seed.wrapping_add(1)),
            ..ForwardOptions::default()
        };
        let voxel = match request.options.voxel_size {
            v if v > 0.0 => f64::from(v),
            _ => GRID_SIZE,
        };
        let set = self.run(request, &forward, voxel)?;
        Ok(write_rows(request, &set, rows)?)
    }

    fn run(
        &self,
        request: &ValidRequest<'_>,
        forward: &ForwardOptions,
        voxel: f64,
    ) -> Result<MatchSet, HandlerError> {
        let image = |side: &Side<'_>, what: &str| match side {
            Side::Image(view) => prepare_image(
                view.width as usize,
                view.height as usize,
                view.rgb,
                self.network,
            )
            .map_err(|e| format!("{what} image: {e}")),
            Side::Cloud(_) => Err(format!("the {what} is not an image")),
        };
        fn points<'a>(side: &Side<'a>, what: &str) -> Result<&'a [[f32; 3]], String> {
            match *side {
                // Validation made the length a multiple of 3 (count · 12 bytes).
                Side::Cloud(p) => bytemuck::try_cast_slice(p).map_err(|e| format!("{what}: {e}")),
                Side::Image(_) => Err(format!("the {what} is not a cloud")),
            }
        }
        let m = &self.model;
        let pipeline = |e: unicorrn_pipeline::PipelineError| HandlerError::Failed(e.to_string());
        match request.direction {
            Direction::Img2Img => {
                let a = image(&request.source, "source")?;
                let b = image(&request.target, "target")?;
                let options = request.options;
                if let (Some(r), Queries::NetworkGrid { step, .. }) =
                    (options.cycle, request.queries)
                {
                    // The official grid on the network image, laid by the pipeline itself.
                    let radius = if r > 0.0 {
                        f64::from(r)
                    } else {
                        CYCLE_RADIUS_PX
                    };
                    return match_cycle(m, &a, &b, None, step as usize, radius, forward)
                        .map_err(pipeline);
                }
                let queries = pixel_queries(request)?;
                match (options.cycle, options.coarse_to_fine) {
                    (Some(r), _) => {
                        let radius = if r > 0.0 {
                            f64::from(r)
                        } else {
                            CYCLE_RADIUS_PX
                        };
                        // Explicit queries (or a grid on image A at a server without a network
                        // size), so the network grid step is unused.
                        match_cycle(m, &a, &b, Some(&queries), 8, radius, forward)
                    }
                    (None, true) => {
                        match_coarse_to_fine(m, &a, &b, &queries, &FineOptions::default(), forward)
                    }
                    (None, false) => match_coarse(m, &a, &b, &queries, forward),
                }
                .map_err(pipeline)
            }
            Direction::Img2Pcd => {
                let a = image(&request.source, "source")?;
                let cloud = points(&request.target, "target")?;
                let b = prepare_cloud("target cloud", cloud, CloudRole::Localisation, voxel)
                    .map_err(refused(cloud, Field::TargetPoints))?;
                locate(m, &a, &b, &pixel_queries(request)?, forward).map_err(pipeline)
            }
            Direction::Pcd2Img => {
                let cloud = points(&request.source, "source")?;
                let a = prepare_cloud("source cloud", cloud, CloudRole::Localisation, voxel)
                    .map_err(refused(cloud, Field::SourcePoints))?;
                let b = image(&request.target, "target")?;
                locate_reverse(m, &a, &b, &point_queries(request)?, forward).map_err(pipeline)
            }
            Direction::Pcd2Pcd => {
                let src = points(&request.source, "source")?;
                let tgt = points(&request.target, "target")?;
                let a = prepare_cloud("source cloud", src, CloudRole::Registration, voxel)
                    .map_err(refused(src, Field::SourcePoints))?;
                let b = prepare_cloud("target cloud", tgt, CloudRole::Registration, voxel)
                    .map_err(refused(tgt, Field::TargetPoints))?;
                let cycle = request.options.cycle.map(|r| {
                    if r > 0.0 {
                        f64::from(r)
                    } else {
                        CYCLE_RADIUS_3D
                    }
                });
                register(m, &a, &b, &point_queries(request)?, cycle, forward).map_err(pipeline)
            }
        }
    }
}

/// Maps a `prepare_cloud` refusal: a cloud with a NaN or infinite coordinate breaks the
/// protocol's finite-points rule (answered `non_finite_point`, detail the float's index, as
/// validation used to); anything else is the pipeline's message. The scan runs only on this
/// error path: `prepare_cloud` already read every point.
fn refused(
    points: &[[f32; 3]],
    field: Field,
) -> impl FnOnce(unicorrn_pipeline::PipelineError) -> HandlerError + '_ {
    move |e| match first_non_finite(points.as_flattened()) {
        Some(i) => Violation::new(ErrorCode::NonFinitePoint, field, i).into(),
        None => HandlerError::Failed(e.to_string()),
    }
}

/// Pixel queries as the local commands build them: the official integer grid, integer
/// queries when every coordinate is a whole number (as an integer query file), sub-pixel
/// otherwise. Explicit queries are checked finite and inside the image first.
fn pixel_queries(request: &ValidRequest<'_>) -> Result<Queries2d, HandlerError> {
    request.check_queries()?;
    match (request.queries, request.source) {
        (Queries::Grid { step }, Side::Image(view)) => {
            let (w, h) = (view.width as usize, view.height as usize);
            let grid = grid_queries(w, h, step as usize).map_err(|e| e.to_string())?;
            Ok(Queries2d::Integer(grid))
        }
        (Queries::Explicit(q), _) => {
            let pairs = q.chunks_exact(2);
            if q.iter().all(|v| v.fract() == 0.0) {
                // Validated inside the image, so within i32.
                Ok(Queries2d::Integer(
                    pairs.map(|p| [p[0] as i32, p[1] as i32]).collect(),
                ))
            } else {
                Ok(Queries2d::Subpixel(
                    pairs.map(|p| [f64::from(p[0]), f64::from(p[1])]).collect(),
                ))
            }
        }
        (Queries::NetworkGrid { .. }, _) | (Queries::Grid { .. }, Side::Cloud(_)) => {
            Err(HandlerError::Failed(
                "pixel queries asked of a cloud source, or a network grid outside cycle mode"
                    .into(),
            ))
        }
    }
}

/// Point queries: explicit (checked finite first), or every `step`-th source point.
fn point_queries(request: &ValidRequest<'_>) -> Result<Vec<[f32; 3]>, HandlerError> {
    request.check_queries()?;
    let mut q = [0f32; 3];
    Ok((0..request.row_count)
        .filter_map(|i| {
            request.query(i, &mut q)?;
            Some(q)
        })
        .collect())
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
