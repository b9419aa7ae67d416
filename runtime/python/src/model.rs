//! `unicorrn.Model`: a loaded model and its three requests (match, locate, register), each
//! one `unicorrn_pipeline::Request` as the CLI makes it, with the CLI's defaults.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use pyo3::prelude::*;
use unicorrn_geometry::{Intrinsics, RansacOptions};
use unicorrn_model::{LoadOptions, ModelConfig, Precision, Preset, UniCorrn, cache};
use unicorrn_pipeline::{
    CYCLE_GRID_STEP, CYCLE_RADIUS_3D, CYCLE_RADIUS_PX, MAX_POINT_QUERIES, MatchSet, Mode,
    PIXEL_GRID_STEP, PipelineError, Queries, Refinement, Request, Response, Settings, Side,
    VOXEL_SIZE, camera_pose, relative_pose, rigid_pose,
};

use crate::arrays::{self, Cloud, Color, Image};
use crate::errors::{not_found, pipeline_error, runtime_error, value_error};
use crate::pose::{CAMERA_FROM_CLOUD, PoseOutcome, TARGET_FROM_SOURCE};
use crate::result::Matches;
use crate::wait::interruptible;

/// One side of a request, owned (it travels to the worker thread).
enum Owned {
    Image(Image),
    Cloud(Cloud),
}

impl Owned {
    fn side(&self) -> Side<'_> {
        match self {
            Self::Image(i) => Side::Image {
                width: i.width,
                height: i.height,
                rgb: &i.rgb,
            },
            Self::Cloud(Cloud::F32(p)) => Side::Cloud(p),
            Self::Cloud(Cloud::F64(p)) => Side::CloudF64(p),
        }
    }
}

/// Which pose a request asks for, estimated on the worker thread after the matches.
enum PoseAsk {
    None,
    Relative(Intrinsics, RansacOptions),
    Camera(Intrinsics, RansacOptions),
    Rigid(RansacOptions),
}

/// A request with everything it owns.
struct Job {
    source: Owned,
    target: Owned,
    queries: Queries,
    mode: Mode,
    settings: Settings,
    min_confidence: Option<f32>,
    pose: PoseAsk,
}

/// What a job gives back: the kept matches, the pose, and when it ran.
struct Done {
    set: MatchSet,
    pose: Option<PoseOutcome>,
    started_at: f64,
    seconds: f64,
}

impl Job {
    fn run(self, model: &UniCorrn) -> Result<Done, PipelineError> {
        let started_at = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        let clock = Instant::now();
        let request = Request {
            source: self.source.side(),
            target: self.target.side(),
            queries: self.queries,
            mode: self.mode,
            settings: self.settings,
        };
        let Response { matches, .. } = unicorrn_pipeline::run(model, &request)?;
        let seconds = clock.elapsed().as_secs_f64();
        let set = matches.with_min_confidence(self.min_confidence);
        let pose = match self.pose {
            PoseAsk::None => None,
            PoseAsk::Relative(k, ransac) => {
                Some(PoseOutcome::Relative(relative_pose(&set, &k, &ransac)))
            }
            PoseAsk::Camera(k, ransac) => Some(PoseOutcome::Rigid(
                CAMERA_FROM_CLOUD,
                camera_pose(&set, &k, &ransac),
            )),
            PoseAsk::Rigid(ransac) => Some(PoseOutcome::Rigid(
                TARGET_FROM_SOURCE,
                rigid_pose(&set, &ransac),
            )),
        };
        Ok(Done {
            set,
            pose,
            started_at,
            seconds,
        })
    }
}

/// A value that must be finite and greater than zero.
fn positive(name: &str, value: f64) -> PyResult<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(value_error(format!(
            "{name} must be finite and positive, not {value}"
        )))
    }
}

/// A count that must be at least 1.
fn at_least_one(name: &str, value: usize) -> PyResult<usize> {
    if value == 0 {
        Err(value_error(format!("{name} must be at least 1")))
    } else {
        Ok(value)
    }
}

fn checked_min_confidence(value: Option<f32>) -> PyResult<Option<f32>> {
    match value {
        Some(c) if !c.is_finite() => Err(value_error(format!(
            "min_confidence must be finite, not {c}"
        ))),
        other => Ok(other),
    }
}

/// RANSAC as the CLI runs it: `threshold`, its other defaults, seeded by the run's seed.
fn ransac(threshold: f64, seed: u64) -> PyResult<RansacOptions> {
    Ok(RansacOptions::new(positive("threshold", threshold)?).with_seed(seed))
}

/// The UniCorrn model, loaded once and shared by every request (and by threads: each call
/// releases the GIL while it runs, so two threads run two requests at once).
///
/// Load it with :meth:`Model.load`. Images are ``numpy`` arrays ``(H, W, 3)`` of ``uint8``
/// (``color="rgb"`` by default, as PIL gives them; pass ``color="bgr"`` for OpenCV's
/// ``cv2.imread``); clouds are ``(N, 3)`` float32 or float64 arrays in their own units.
/// Results are :class:`Matches` in the inputs' own pixels and units.
///
/// A request runs on a worker thread while the calling thread waits without the GIL;
/// Ctrl-C raises ``KeyboardInterrupt`` within 50 ms (the abandoned forward finishes in the
/// background and its answer is dropped).
#[pyclass(module = "unicorrn", name = "Model", frozen)]
pub(crate) struct Model {
    model: Arc<UniCorrn>,
    config_name: String,
    weights: PathBuf,
    threads: usize,
}

impl Model {
    fn settings(&self, seed: u64, voxel_size: f64) -> PyResult<Settings> {
        Ok(Settings {
            seed,
            threads: self.threads,
            voxel_size: positive("voxel_size", voxel_size)?,
            ..Settings::default()
        })
    }

    fn run(&self, py: Python<'_>, job: Job, direction: &'static str) -> PyResult<Matches> {
        let model = Arc::clone(&self.model);
        let done = interruptible(py, move || job.run(&model))?.map_err(|e| pipeline_error(&e))?;
        if let Some((what, row)) = done.set.first_non_finite() {
            return Err(runtime_error(format!(
                "the model result: {what} of query {} is NaN or infinite",
                done.set.index.get(row).copied().unwrap_or(row)
            )));
        }
        let pose = done.pose.map(|p| p.to_dict(py)).transpose()?;
        Matches::new(
            py,
            &done.set,
            pose,
            direction,
            (done.started_at, done.seconds),
        )
    }
}

/// The config a preset or a file names.
fn resolve_config(preset: &str, config: Option<PathBuf>) -> PyResult<(ModelConfig, String)> {
    if let Some(path) = config {
        if !path.exists() {
            return Err(not_found(format!(
                "config {}: no such file",
                path.display()
            )));
        }
        let config = unicorrn_model::read_config(&path).map_err(|e| value_error(e.to_string()))?;
        return Ok((config, path.display().to_string()));
    }
    let preset = Preset::from_name(preset).ok_or_else(|| {
        value_error(format!(
            "unknown preset `{preset}`: choose `large-stage2` or `tiny`, or pass config=FILE"
        ))
    })?;
    let config = preset
        .config()
        .map_err(|e| runtime_error(format!("preset {}: {e}", preset.name())))?;
    Ok((config, preset.name().to_owned()))
}

/// The weights file: `weights`, else the CLI's cache (the same message when it is empty).
fn resolve_weights(weights: Option<PathBuf>) -> PyResult<PathBuf> {
    if let Some(path) = weights {
        if !path.exists() {
            return Err(not_found(format!(
                "weights {}: no such file",
                path.display()
            )));
        }
        return Ok(path);
    }
    let dir = cache::default_cache_dir().map_err(|e| not_found(e.to_string()))?;
    cache::cached_weights(&dir).ok_or_else(|| not_found(cache::missing_weights_hint(&dir)))
}

#[pymethods]
impl Model {
    /// Loads a model (strict: every tensor of the checkpoint used, none missing).
    ///
    /// Args:
    ///     weights: a ``.safetensors`` checkpoint with the official names, or the official
    ///         ``.pth``. ``None``: the converted download in the cache the ``unicorrn`` CLI
    ///         uses (``$UNICORRN_CACHE_DIR``, else ``$XDG_CACHE_HOME/unicorrn``, else
    ///         ``~/.cache/unicorrn``; fill it with ``unicorrn download``). The released
    ///         weights are CC BY-NC-SA 4.0 (non-commercial).
    ///     preset: ``"large-stage2"`` (the released model) or ``"tiny"`` (the fixture model).
    ///     config: a ``config.json`` / YAML with the official field names, instead of a preset.
    ///     threads: worker threads per request (default: every core).
    ///     precision: ``"f32"`` (exact, the parity path) or ``"bf16"`` (bf16 weights, f32
    ///         accumulation).
    ///
    /// Raises:
    ///     FileNotFoundError: the weights or config file is missing, or nothing is cached.
    ///     ValueError: an unknown preset or precision, a malformed config, ``threads=0``.
    ///     RuntimeError: the checkpoint is unreadable or does not fit the config.
    #[staticmethod]
    #[pyo3(signature = (weights=None, preset="large-stage2", config=None, threads=None, precision="f32"))]
    fn load(
        py: Python<'_>,
        weights: Option<PathBuf>,
        preset: &str,
        config: Option<PathBuf>,
        threads: Option<usize>,
        precision: &str,
    ) -> PyResult<Self> {
        let threads = match threads {
            Some(n) => at_least_one("threads", n)?,
            None => std::thread::available_parallelism().map_or(1, usize::from),
        };
        let precision = match precision {
            "f32" => Precision::F32,
            "bf16" => Precision::Bf16,
            other => {
                return Err(value_error(format!(
                    "precision must be \"f32\" or \"bf16\", not {other:?}"
                )));
            }
        };
        let (config, config_name) = resolve_config(preset, config)?;
        let weights = resolve_weights(weights)?;
        let (name, path) = (config_name.clone(), weights.clone());
        let model = interruptible(py, move || {
            let options = LoadOptions::with_precision(precision);
            unicorrn_model::load_checkpoint(&config, &name, &path, &options).map(|l| l.model)
        })?
        .map_err(|e| runtime_error(e.to_string()))?;
        Ok(Self {
            model: Arc::new(model),
            config_name,
            weights,
            threads,
        })
    }

    /// The config's name: a preset or the config file.
    #[getter]
    fn config(&self) -> &str {
        &self.config_name
    }

    /// The weights file.
    #[getter]
    fn weights(&self) -> PathBuf {
        self.weights.clone()
    }

    /// Worker threads per request.
    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }

    /// ``"f32"`` or ``"bf16"``.
    #[getter]
    fn precision(&self) -> &'static str {
        self.model.precision().name()
    }

    /// The network image size ``(width, height)``.
    #[getter]
    fn network_size(&self) -> (usize, usize) {
        self.model.network_size()
    }

    fn __repr__(&self) -> String {
        format!(
            "Model(config={:?}, weights={:?}, precision={:?}, threads={})",
            self.config_name,
            self.weights.display().to_string(),
            self.model.precision().name(),
            self.threads
        )
    }

    /// Matches pixels of image A into image B (2D↔2D), as ``unicorrn match``.
    ///
    /// Args:
    ///     img_a, img_b: ``(H, W, 3)`` uint8 arrays (any sizes), in ``color`` order.
    ///     queries: ``(N, 2)`` pixels ``(x, y)`` of A: float (sub-pixel) or int (the
    ///         official int32 queries). Default: a grid of ``grid_step`` pixels.
    ///     grid_step: the grid's step, pixels of A for ``coarse`` / ``coarse-to-fine``
    ///         (default 32), network pixels for ``cycle`` (default 8).
    ///     mode: ``"coarse"`` (one forward), ``"coarse-to-fine"`` (refined in
    ///         full-resolution crops; images at least the network size) or ``"cycle"``
    ///         (both ways; keeps queries that come back within ``cycle_radius`` network px).
    ///     min_confidence: keep matches with at least this raw confidence (e.g. 3.8).
    ///     intrinsics: ``(fx, fy, cx, cy)`` or a 3×3 ``K`` of both cameras: adds the relative
    ///         pose (``x2 = R x1 + t``, ``|t| = 1``), 5-point RANSAC at ``threshold`` px.
    ///     threshold: the RANSAC inlier threshold in pixels (1.0, as the CLI).
    ///     cycle_radius: ``cycle`` mode's radius in network pixels (1.0, strict).
    ///     color: ``"rgb"`` (default; PIL, imageio) or ``"bgr"`` (OpenCV).
    ///     seed: seeds RANSAC (and the point encoder's orders, unused for images).
    ///
    /// Returns:
    ///     Matches: ``queries`` pixels of A, ``matches`` pixels of B.
    #[pyo3(
        name = "match",
        signature = (img_a, img_b, queries=None, grid_step=None, mode="coarse", min_confidence=None,
                     intrinsics=None, threshold=1.0, cycle_radius=CYCLE_RADIUS_PX, color="rgb", seed=0)
    )]
    #[expect(clippy::too_many_arguments, reason = "Python keyword arguments")]
    fn match_images(
        &self,
        py: Python<'_>,
        img_a: &Bound<'_, PyAny>,
        img_b: &Bound<'_, PyAny>,
        queries: Option<&Bound<'_, PyAny>>,
        grid_step: Option<usize>,
        mode: &str,
        min_confidence: Option<f32>,
        intrinsics: Option<&Bound<'_, PyAny>>,
        threshold: f64,
        cycle_radius: f64,
        color: &str,
        seed: u64,
    ) -> PyResult<Matches> {
        let color = Color::parse(color)?;
        let (mode, cycle) = match mode {
            "coarse" => (Mode::Coarse, false),
            "coarse-to-fine" => (Mode::CoarseToFine(Refinement::default()), false),
            "cycle" => (
                Mode::Cycle {
                    radius: Some(positive("cycle_radius", cycle_radius)?),
                },
                true,
            ),
            other => {
                return Err(value_error(format!(
                    "mode must be \"coarse\", \"coarse-to-fine\" or \"cycle\", not {other:?}"
                )));
            }
        };
        let source = Owned::Image(arrays::image("img_a", img_a, color)?);
        let target = Owned::Image(arrays::image("img_b", img_b, color)?);
        let queries = match (queries, grid_step) {
            (Some(_), Some(_)) => return Err(value_error("give queries or grid_step, not both")),
            (Some(q), None) => Queries::Pixels(arrays::pixel_queries(q)?),
            (None, step) if cycle => Queries::NetworkGrid {
                step: at_least_one("grid_step", step.unwrap_or(CYCLE_GRID_STEP))?,
            },
            (None, step) => Queries::PixelGrid {
                step: at_least_one("grid_step", step.unwrap_or(PIXEL_GRID_STEP))?,
            },
        };
        let pose = match intrinsics {
            Some(k) => PoseAsk::Relative(
                arrays::intrinsics("intrinsics", k)?,
                ransac(threshold, seed)?,
            ),
            None => PoseAsk::None,
        };
        let job = Job {
            source,
            target,
            queries,
            mode,
            settings: self.settings(seed, VOXEL_SIZE)?,
            min_confidence: checked_min_confidence(min_confidence)?,
            pose,
        };
        self.run(py, job, "img2img")
    }

    /// Matches pixels of an image into a point cloud (2D→3D), or with ``reverse=True`` the
    /// cloud's points into the image (3D→2D), as ``unicorrn locate``.
    ///
    /// Args:
    ///     image: an ``(H, W, 3)`` uint8 array in ``color`` order.
    ///     points: the ``(N, 3)`` cloud, float32 or float64, in metres (its own units).
    ///     reverse: query cloud points instead of pixels.
    ///     queries: ``(N, 2)`` pixels of the image, or with ``reverse`` ``(N, 3)`` points.
    ///         Default: a pixel grid of ``grid_step`` (32), or with ``reverse`` at most
    ///         ``max_queries`` cloud points, evenly spaced in order.
    ///     grid_step: the pixel grid's step.
    ///     max_queries: with ``reverse`` and no ``queries``: at most this many points (2000).
    ///     voxel_size: the point grid's voxel, in the cloud's units (0.02, the official 2 cm).
    ///     intrinsics: ``(fx, fy, cx, cy)`` or a 3×3 ``K`` of the image: adds the camera pose
    ///         in the cloud (``x_cam = R X + t``), PnP RANSAC at ``threshold`` px.
    ///     threshold: the RANSAC inlier threshold in pixels (8.0, as the CLI).
    ///     min_confidence: keep matches with at least this raw confidence.
    ///     color: ``"rgb"`` (default) or ``"bgr"`` (OpenCV).
    ///     seed: seeds the point encoder's serialization orders and RANSAC.
    ///
    /// Returns:
    ///     Matches: pixels → points (``img2pcd``), or points → pixels (``pcd2img``).
    #[pyo3(
        signature = (image, points, reverse=false, queries=None, grid_step=None,
                     max_queries=MAX_POINT_QUERIES, voxel_size=VOXEL_SIZE, intrinsics=None,
                     threshold=8.0, min_confidence=None, color="rgb", seed=0)
    )]
    #[expect(clippy::too_many_arguments, reason = "Python keyword arguments")]
    fn locate(
        &self,
        py: Python<'_>,
        image: &Bound<'_, PyAny>,
        points: &Bound<'_, PyAny>,
        reverse: bool,
        queries: Option<&Bound<'_, PyAny>>,
        grid_step: Option<usize>,
        max_queries: usize,
        voxel_size: f64,
        intrinsics: Option<&Bound<'_, PyAny>>,
        threshold: f64,
        min_confidence: Option<f32>,
        color: &str,
        seed: u64,
    ) -> PyResult<Matches> {
        let image = Owned::Image(arrays::image("image", image, Color::parse(color)?)?);
        let cloud = Owned::Cloud(arrays::cloud("points", points)?);
        if queries.is_some() && grid_step.is_some() {
            return Err(value_error("give queries or grid_step, not both"));
        }
        let queries = match (reverse, queries) {
            (true, Some(q)) => Queries::Points(arrays::float_rows::<3>("queries", "row", q)?),
            (true, None) => Queries::SourcePoints {
                max: at_least_one("max_queries", max_queries)?,
            },
            (false, Some(q)) => Queries::Pixels(arrays::pixel_queries(q)?),
            (false, None) => Queries::PixelGrid {
                step: at_least_one("grid_step", grid_step.unwrap_or(PIXEL_GRID_STEP))?,
            },
        };
        let pose = match intrinsics {
            Some(k) => PoseAsk::Camera(
                arrays::intrinsics("intrinsics", k)?,
                ransac(threshold, seed)?,
            ),
            None => PoseAsk::None,
        };
        let (source, target, direction) = if reverse {
            (cloud, image, "pcd2img")
        } else {
            (image, cloud, "img2pcd")
        };
        let job = Job {
            source,
            target,
            queries,
            mode: Mode::Coarse,
            settings: self.settings(seed, voxel_size)?,
            min_confidence: checked_min_confidence(min_confidence)?,
            pose,
        };
        self.run(py, job, direction)
    }

    /// Registers a source scan to a target scan (3D↔3D), as ``unicorrn register``: matches
    /// with the official cycle filter, then the rigid RANSAC transform.
    ///
    /// Args:
    ///     src, tgt: ``(N, 3)`` clouds, float32 or float64, in their own units. float64
    ///         clouds are normalised and gridded in float64 (a georeferenced scan keeps its
    ///         millimetres), float32 ones in float32 arithmetic.
    ///     cycle: keep only queries that come back within ``cycle_radius`` (the official
    ///         filter); ``False`` keeps every match.
    ///     max_queries: query at most this many source points, evenly spaced (default:
    ///         every point, as the official filter).
    ///     queries: ``(N, 3)`` source points to query instead.
    ///     cycle_radius: in source units (0.02).
    ///     voxel_size: the grid of the normalised clouds (0.02).
    ///     threshold: the RANSAC inlier threshold in the clouds' units (0.05, as the CLI).
    ///     min_confidence: keep matches with at least this raw confidence.
    ///     seed: seeds the point encoder's orders (``seed`` for the source, ``seed + 1`` for
    ///         the target) and RANSAC.
    ///
    /// Returns:
    ///     Matches: with ``pose`` the target-from-source transform (``x_tgt = R x_src + t``);
    ///     ``pose["matrix"]`` is Open3D's ``transformation``.
    #[pyo3(
        signature = (src, tgt, cycle=true, max_queries=None, queries=None,
                     cycle_radius=CYCLE_RADIUS_3D, voxel_size=VOXEL_SIZE, threshold=0.05,
                     min_confidence=None, seed=0)
    )]
    #[expect(clippy::too_many_arguments, reason = "Python keyword arguments")]
    fn register(
        &self,
        py: Python<'_>,
        src: &Bound<'_, PyAny>,
        tgt: &Bound<'_, PyAny>,
        cycle: bool,
        max_queries: Option<usize>,
        queries: Option<&Bound<'_, PyAny>>,
        cycle_radius: f64,
        voxel_size: f64,
        threshold: f64,
        min_confidence: Option<f32>,
        seed: u64,
    ) -> PyResult<Matches> {
        let source = Owned::Cloud(arrays::cloud("src", src)?);
        let target = Owned::Cloud(arrays::cloud("tgt", tgt)?);
        let queries = match (queries, max_queries) {
            (Some(_), Some(_)) => return Err(value_error("give queries or max_queries, not both")),
            (Some(q), None) => Queries::Points(arrays::float_rows::<3>("queries", "row", q)?),
            (None, max) => Queries::SourcePoints {
                max: at_least_one("max_queries", max.unwrap_or(usize::MAX))?,
            },
        };
        let mode = if cycle {
            Mode::Cycle {
                radius: Some(positive("cycle_radius", cycle_radius)?),
            }
        } else {
            Mode::Coarse
        };
        let job = Job {
            source,
            target,
            queries,
            mode,
            settings: self.settings(seed, voxel_size)?,
            min_confidence: checked_min_confidence(min_confidence)?,
            pose: PoseAsk::Rigid(ransac(threshold, seed)?),
        };
        self.run(py, job, "pcd2pcd")
    }
}
