//! The command line's grammar (clap derive): every command, flag and default.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use unicorrn_geometry::Intrinsics;

use crate::model::ModelArgs;

// Option values are checked here, at parse time, so that a bad one is a usage error
// (exit 2) naming the flag and the value before any file is read. clap prints
// "invalid value '<value>' for '<flag>': <reason>" around the reasons below. The numeric
// flags take hyphen values, so that `--cycle-radius -1` reaches the check (and its
// message) instead of reading as an unknown flag `-1`.

/// A float that must be finite and greater than zero (radii, thresholds, voxel sizes).
///
/// # Errors
/// The reason, for clap to print with the flag and the value.
pub fn positive_f64(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| "expected a number".to_owned())?;
    if !v.is_finite() {
        return Err("must be a finite number".into());
    }
    if v <= 0.0 {
        return Err("must be greater than 0".into());
    }
    Ok(v)
}

/// A float that must be finite (a confidence bound: any sign).
///
/// # Errors
/// The reason, for clap to print with the flag and the value.
pub fn finite_f32(text: &str) -> Result<f32, String> {
    let v: f32 = text
        .trim()
        .parse()
        .map_err(|_| "expected a number".to_owned())?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err("must be a finite number (within ±3.4e38)".into())
    }
}

/// Seconds to wait: finite, greater than zero and at most a year (a `Duration` holds it).
///
/// # Errors
/// The reason, for clap to print with the flag and the value.
pub fn timeout_seconds(text: &str) -> Result<f64, String> {
    const YEAR: f64 = 365.0 * 24.0 * 3600.0;
    let v = positive_f64(text)?;
    if v > YEAR {
        return Err(format!("must be at most {YEAR} seconds (a year)"));
    }
    Ok(v)
}

/// Camera intrinsics `fx,fy,cx,cy`, read by the geometry crate's one parser.
///
/// # Errors
/// The reason, for clap to print with the flag and the value.
pub fn intrinsics(text: &str) -> Result<Intrinsics, String> {
    text.parse()
        .map_err(|e: unicorrn_geometry::GeometryError| e.to_string())
}

/// A count that must be at least 1 (threads, grid steps, chunk sizes, limits).
///
/// # Errors
/// The reason, for clap to print with the flag and the value.
pub fn at_least_one(text: &str) -> Result<usize, String> {
    let v: usize = text
        .trim()
        .parse()
        .map_err(|_| format!("expected a whole number from 1 to {}", usize::MAX))?;
    if v == 0 {
        return Err("must be at least 1".into());
    }
    Ok(v)
}

/// Correspondences between images and point clouds with UniCorrn (CVPR 2026), on the CPU.
#[derive(Parser, Debug)]
#[command(name = "unicorrn", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// Worker threads (default: every core).
    #[arg(long, global = true, value_name = "N", value_parser = at_least_one, allow_hyphen_values = true)]
    pub threads: Option<usize>,
    /// Print nothing but the result and errors.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The commands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// 2D↔2D: match pixels of image A into image B.
    Match(MatchArgs),
    /// Many image pairs of a directory (a list, a sequence or all), each image encoded
    /// once: a COLMAP database, hloc's h5 files, JSON lines.
    MatchPairs(crate::pairs::MatchPairsArgs),
    /// 2D→3D: match pixels of an image into a point cloud (`--reverse`: 3D→2D).
    Locate(LocateArgs),
    /// 3D↔3D: match points of a source scan into a target scan and estimate the transform.
    Register(RegisterArgs),
    /// Estimate a pose from a correspondence CSV, without the model.
    Solve(SolveArgs),
    /// Convert the official `.pth` checkpoint to safetensors (model tensors only).
    Convert(ConvertArgs),
    /// Download the released stage-2 checkpoint into the cache and convert it.
    Download(DownloadArgs),
    /// Show the config, parameter count, weights and threads.
    Info(InfoArgs),
    /// Run a parity fixture directory in reference mode and print the error table.
    Parity(ParityArgs),
    /// Serve the model to local processes over iceoryx2 shared memory.
    Serve(crate::serve::ServeArgs),
    /// Send match/locate/register to a running `unicorrn serve`.
    Request(crate::serve::RequestArgs),
    /// Time the LARGE model on this machine (random weights, no download): seconds per
    /// direction and stage, GEMM GFLOP/s, peak memory.
    Bench(crate::bench::BenchArgs),
}

/// Where and how results are written.
#[derive(Args, Debug, Clone)]
pub struct OutputArgs {
    /// Result format: JSON (the default), CSV or NPY (columns: index, query, match,
    /// confidence).
    #[arg(long, value_enum, default_value_t = OutputFormat::Json)]
    pub format: OutputFormat,
    /// Write the result to FILE instead of standard output.
    #[arg(long, short, value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Draw the matches: a PNG for `match` and `locate`, a coloured PLY for `register`.
    #[arg(long, value_name = "FILE")]
    pub viz: Option<PathBuf>,
    /// Keep only matches whose raw confidence is at least C (the official examples keep
    /// ≥ 3.8).
    #[arg(long, value_name = "C", value_parser = finite_f32, allow_hyphen_values = true)]
    pub min_confidence: Option<f32>,
}

/// Result formats.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputFormat {
    /// One JSON document.
    Json,
    /// Comma-separated values with a header line.
    Csv,
    /// A NumPy `.npy` array of f64.
    Npy,
}

/// The model and how it runs: what the model commands share.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Model options.
    #[command(flatten)]
    pub model: ModelArgs,
    /// Seed of the point encoder's serialization-order schedule and of RANSAC.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Queries decoded at a time (bounds memory).
    #[arg(long, value_name = "N", default_value_t = 1024, value_parser = at_least_one, allow_hyphen_values = true)]
    pub query_chunk: usize,
}

/// 2D↔2D matching modes (spec §8.3–8.4).
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatchMode {
    /// One forward at the network size (`coarse_only`).
    Coarse,
    /// Coarse, then refined in network-size crops of the full images (`coarse_to_fine`).
    CoarseToFine,
    /// Coarse-to-fine of the confident coarse matches only (`conf_coarse_to_fine`; see
    /// `--conf-threshold`, `--conf-top-k`).
    ConfCoarseToFine,
    /// Both ways over one encoding; keeps queries that come back (`cycle_…_inference`).
    Cycle,
}

/// Which RANSAC turns the matches into a pose.
#[derive(ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RansacKind {
    /// Ours: LO-RANSAC with MSAC scoring and a least-squares refit on the inliers, seeded and
    /// independent of the matches' order.
    #[default]
    Ours,
    /// As the official benchmarks run it, to reproduce the paper's numbers: Open3D's
    /// correspondence RANSAC for `register` (3 per sample, all 50 000 hypotheses, ranked by
    /// fitness then RMSE, no refit), OpenCV's `solvePnPRansac` for `locate` (P3P samples,
    /// confidence 0.99, 50 000 iterations at most, a refit on the inliers; `--reverse` clamps
    /// the predicted pixels to the image first, as the pcd2img benchmark does).
    Official,
}

/// The official coarse-to-fine variants' knobs, and keypoint selection (shared by
/// `match` and `match-pairs`).
#[derive(Args, Debug, Clone)]
pub struct RefineArgs {
    /// `conf-coarse-to-fine`: a coarse match is confident when its raw confidence is above
    /// this (the official 1.0001).
    #[arg(long, value_name = "C", default_value_t = unicorrn_pipeline::CONF_THRESHOLD, value_parser = finite_f32, allow_hyphen_values = true)]
    pub conf_threshold: f32,
    /// `conf-coarse-to-fine`: refine at most this many confident matches, and at least half
    /// as many (the most confident; the official 3000).
    #[arg(long, value_name = "K", default_value_t = unicorrn_pipeline::CONF_TOP_K, value_parser = at_least_one, allow_hyphen_values = true)]
    pub conf_top_k: usize,
    /// Coarse-to-fine modes: crops of 1/S of the network size, upsampled S times, for
    /// sub-pixel matches (the official `subpixel_scale`; S must divide the network size).
    #[arg(long, value_name = "S", default_value_t = 1, value_parser = at_least_one, allow_hyphen_values = true)]
    pub subpixel_scale: usize,
    /// Sample N keypoints of the first image by coarse confidence and match them (the
    /// official keypoint selection; N defaults to 5000), instead of a grid or `--queries`.
    #[arg(long, value_name = "N", num_args = 0..=1, default_missing_value = "5000", value_parser = at_least_one, allow_hyphen_values = true, conflicts_with_all = ["queries", "grid_step"])]
    pub keypoints: Option<usize>,
    /// Keypoint selection's grid: cells of this many network pixels (the official 4).
    #[arg(long, value_name = "PX", default_value_t = unicorrn_pipeline::KEYPOINT_CELL, value_parser = at_least_one, allow_hyphen_values = true, requires = "keypoints")]
    pub keypoint_cell: usize,
}

impl RefineArgs {
    /// The pipeline mode of `mode`, with these knobs.
    pub fn mode(&self, mode: MatchMode, cycle_radius: f64) -> unicorrn_pipeline::Mode {
        use unicorrn_pipeline::{Mode, Refinement, Selection};
        let refinement = |selection| Refinement {
            selection,
            subpixel_scale: self.subpixel_scale,
            ..Refinement::default()
        };
        match mode {
            MatchMode::Coarse => Mode::Coarse,
            MatchMode::CoarseToFine => Mode::CoarseToFine(refinement(Selection::All)),
            MatchMode::ConfCoarseToFine => Mode::CoarseToFine(refinement(Selection::Confidence {
                threshold: self.conf_threshold,
                top_k: self.conf_top_k,
            })),
            MatchMode::Cycle => Mode::Cycle {
                radius: Some(cycle_radius),
            },
        }
    }

    /// `true` when every knob has its default and no keypoints are asked for (what the
    /// served protocol carries).
    pub fn is_default(&self) -> bool {
        self.conf_threshold.to_bits() == unicorrn_pipeline::CONF_THRESHOLD.to_bits()
            && self.conf_top_k == unicorrn_pipeline::CONF_TOP_K
            && self.subpixel_scale == 1
            && self.keypoints.is_none()
    }
}

/// `unicorrn match`.
#[derive(Args, Debug)]
pub struct MatchArgs {
    /// Image A (PNG or JPEG): the queries are its pixels.
    pub image_a: PathBuf,
    /// Image B (PNG or JPEG).
    pub image_b: PathBuf,
    /// Query pixels of A: text `x,y` per line or NPY `(N, 2)`; integers are treated as the
    /// official int32 queries. Default: a uniform grid.
    #[arg(long, value_name = "FILE", conflicts_with = "grid_step")]
    pub queries: Option<PathBuf>,
    /// Grid step in pixels: of image A for `coarse` / `coarse-to-fine` (default 32), of the
    /// network image for `cycle` (default 8).
    #[arg(long, alias = "grid", value_name = "PX", value_parser = at_least_one, allow_hyphen_values = true)]
    pub grid_step: Option<usize>,
    /// Matching mode.
    #[arg(long, value_enum, default_value_t = MatchMode::Coarse)]
    pub mode: MatchMode,
    /// Coarse-to-fine and keypoint options.
    #[command(flatten)]
    pub refine: RefineArgs,
    /// Cycle mode: keep a query when it comes back within this many network pixels
    /// (strict; the official example uses 1).
    #[arg(long, value_name = "PX", default_value_t = unicorrn_pipeline::CYCLE_RADIUS_PX, value_parser = positive_f64, allow_hyphen_values = true)]
    pub cycle_radius: f64,
    /// Camera intrinsics `fx,fy,cx,cy` of both images: estimate the relative pose.
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = intrinsics, allow_hyphen_values = true)]
    pub intrinsics: Option<Intrinsics>,
    /// RANSAC inlier threshold in pixels for the relative pose.
    #[arg(long, value_name = "PX", default_value_t = 1.0, value_parser = positive_f64, allow_hyphen_values = true)]
    pub threshold: f64,
    /// Model and run options.
    #[command(flatten)]
    pub run: RunArgs,
    /// Output options.
    #[command(flatten)]
    pub out: OutputArgs,
}

/// `unicorrn locate`.
#[derive(Args, Debug)]
pub struct LocateArgs {
    /// The image (PNG or JPEG).
    pub image: PathBuf,
    /// The point cloud (`.ply`, `.pcd`, `.npy`, `.xyz`), in metres.
    pub cloud: PathBuf,
    /// 3D→2D: match cloud points into the image instead.
    #[arg(long)]
    pub reverse: bool,
    /// Queries: pixels `x,y` of the image, or with `--reverse` points `x,y,z` of the cloud.
    /// Default: a pixel grid, or with `--reverse` cloud points (at most `--max-queries`).
    #[arg(long, value_name = "FILE", conflicts_with = "grid_step")]
    pub queries: Option<PathBuf>,
    /// Pixel grid step of the image (default 32).
    #[arg(long, alias = "grid", value_name = "PX", value_parser = at_least_one, allow_hyphen_values = true)]
    pub grid_step: Option<usize>,
    /// With `--reverse` and no `--queries`: use at most this many cloud points (evenly
    /// spaced in file order).
    #[arg(long, value_name = "N", default_value_t = unicorrn_pipeline::MAX_POINT_QUERIES, value_parser = at_least_one, allow_hyphen_values = true)]
    pub max_queries: usize,
    /// Voxel size of the point grid, in the cloud's units (the official 0.02 = 2 cm).
    #[arg(
        long,
        alias = "grid-size",
        value_name = "M",
        default_value_t = unicorrn_pipeline::VOXEL_SIZE,
        value_parser = positive_f64,
        allow_hyphen_values = true
    )]
    pub voxel_size: f64,
    /// Camera intrinsics `fx,fy,cx,cy` of the image: estimate the camera pose in the cloud.
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = intrinsics, allow_hyphen_values = true)]
    pub intrinsics: Option<Intrinsics>,
    /// RANSAC inlier threshold in pixels for the camera pose.
    #[arg(long, value_name = "PX", default_value_t = 8.0, value_parser = positive_f64, allow_hyphen_values = true)]
    pub threshold: f64,
    /// The camera pose's RANSAC: ours, or the official benchmarks' OpenCV one.
    #[arg(long, value_enum, default_value_t = RansacKind::Ours)]
    pub ransac: RansacKind,
    /// Model and run options.
    #[command(flatten)]
    pub run: RunArgs,
    /// Output options.
    #[command(flatten)]
    pub out: OutputArgs,
}

/// `unicorrn register`.
#[derive(Args, Debug)]
pub struct RegisterArgs {
    /// The source scan (`.ply`, `.pcd`, `.npy`, `.xyz`): the queries are its points.
    pub source: PathBuf,
    /// The target scan.
    pub target: PathBuf,
    /// Query points `x,y,z` of the source. Default: every source point, as the official
    /// cycle filter queries them (or at most `--max-queries`).
    #[arg(long, value_name = "FILE")]
    pub queries: Option<PathBuf>,
    /// Without `--queries`: use at most this many source points (evenly spaced in file
    /// order), for speed. Default: all of them, as the official code.
    #[arg(long, value_name = "N", value_parser = at_least_one, allow_hyphen_values = true)]
    pub max_queries: Option<usize>,
    /// Skip the cycle filter (§8.5), keeping every match.
    #[arg(long)]
    pub no_cycle: bool,
    /// Cycle filter: keep a query when it comes back within this distance (source units;
    /// the official 0.02).
    #[arg(long, value_name = "D", default_value_t = unicorrn_pipeline::CYCLE_RADIUS_3D, value_parser = positive_f64, allow_hyphen_values = true)]
    pub cycle_radius: f64,
    /// Voxel size of the grid of the normalised clouds (the official 0.02).
    #[arg(
        long,
        alias = "grid-size",
        value_name = "S",
        default_value_t = unicorrn_pipeline::VOXEL_SIZE,
        value_parser = positive_f64,
        allow_hyphen_values = true
    )]
    pub voxel_size: f64,
    /// RANSAC inlier threshold for the transform, in the clouds' units.
    #[arg(long, value_name = "D", default_value_t = 0.05, value_parser = positive_f64, allow_hyphen_values = true)]
    pub threshold: f64,
    /// The transform's RANSAC: ours, or the official benchmarks' Open3D one.
    #[arg(long, value_enum, default_value_t = RansacKind::Ours)]
    pub ransac: RansacKind,
    /// Model and run options.
    #[command(flatten)]
    pub run: RunArgs,
    /// Output options.
    #[command(flatten)]
    pub out: OutputArgs,
}

/// What `solve` estimates.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolveKind {
    /// Rows `x1,y1,z1,x2,y2,z2`: the rigid transform mapping point 1 onto point 2.
    Rigid,
    /// Rows `u,v,X,Y,Z`: the camera-from-world pose (needs `--intrinsics`).
    Pnp,
    /// Rows `u1,v1,u2,v2`: camera 2 from camera 1, unit translation (needs `--intrinsics`).
    Essential,
}

/// `unicorrn solve`.
#[derive(Args, Debug)]
pub struct SolveArgs {
    /// The estimator.
    #[arg(value_enum)]
    pub kind: SolveKind,
    /// Correspondence CSV (an optional header line; `#` comments).
    pub file: PathBuf,
    /// Camera intrinsics `fx,fy,cx,cy` (pnp, essential).
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = intrinsics, allow_hyphen_values = true)]
    pub intrinsics: Option<Intrinsics>,
    /// RANSAC inlier threshold: the CSV's units for rigid, pixels otherwise. Default: 0.05
    /// (rigid), 8 (pnp), 1 (essential).
    #[arg(long, value_name = "T", value_parser = positive_f64, allow_hyphen_values = true)]
    pub threshold: Option<f64>,
    /// RANSAC seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// `unicorrn convert`.
#[derive(Args, Debug)]
pub struct ConvertArgs {
    /// The official checkpoint (`.pth`).
    pub input: PathBuf,
    /// The safetensors file to write.
    pub output: PathBuf,
    /// Type of the weights a bf16 model packs: `f32` (every float tensor in f32, the exact
    /// checkpoint) or `bf16` (those weights rounded to bf16, everything else in f32: half
    /// the size, for `--precision bf16`, which then loads the same model as from the f32
    /// file).
    #[arg(long, value_enum, default_value_t = crate::model::PrecisionArg::F32)]
    pub dtype: crate::model::PrecisionArg,
    /// With `--dtype bf16`: the network whose bf16 weights are rounded.
    #[command(flatten)]
    pub network: crate::model::ConfigArgs,
}

/// `unicorrn download`.
#[derive(Args, Debug)]
pub struct DownloadArgs {
    /// Cache directory (default: `$UNICORRN_CACHE_DIR`, `$XDG_CACHE_HOME/unicorrn` or
    /// `~/.cache/unicorrn`).
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
    /// Where to download from.
    #[arg(long, value_name = "URL", default_value = crate::download::RELEASED_URL)]
    pub url: String,
    /// Keep the `.pth` after conversion.
    #[arg(long)]
    pub keep_pth: bool,
}

/// `unicorrn info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// Model options.
    #[command(flatten)]
    pub model: ModelArgs,
}

/// `unicorrn parity`.
#[derive(Args, Debug)]
pub struct ParityArgs {
    /// A fixture directory (its `config.json`, `weights.safetensors` and direction files).
    pub dir: PathBuf,
}
