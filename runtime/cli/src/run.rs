//! The commands: each reads its inputs, runs the pipeline and writes its result.

use std::path::Path;

use serde_json::{Value, json};
use unicorrn_geometry::{
    Open3dRansacOptions, OpencvPnpOptions, RansacEstimate, RansacOptions, pnp_ransac_opencv,
    rigid_ransac_open3d,
};
use unicorrn_model::RgbImage;
use unicorrn_pipeline::{
    CYCLE_GRID_STEP, Coords, MatchSet, Mode, PIXEL_GRID_STEP, PipelineError, Prepared, Queries,
    Queries2d, Request, Response, Settings, Side, VOXEL_SIZE, Which, camera_pose, relative_pose,
    rigid_pose,
};

use crate::args::{
    Cli, Command, DownloadArgs, InfoArgs, LocateArgs, MatchArgs, MatchMode, OutputArgs, RansacKind,
    RegisterArgs, RunArgs,
};
use crate::inputs::{QueryFile, read_cloud, read_image, read_queries};
use crate::model::{LoadedModel, load};
use crate::progress::{Verbosity, step};
use crate::report::{emit, pose_json, relative_pose_json, result_json};
use crate::{CliError, download, parity, solve, viz};

/// Runs one parsed command line.
///
/// # Errors
/// [`CliError`] with the message to print and the exit code.
pub fn run(cli: Cli) -> Result<(), CliError> {
    let verbosity = if cli.quiet {
        Verbosity::Quiet
    } else {
        Verbosity::Normal
    };
    let threads = match cli.threads {
        Some(0) => return Err(CliError::usage("--threads must be at least 1")),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, usize::from),
    };
    let ctx = Context { verbosity, threads };
    match cli.command {
        Command::Match(a) => run_match(&ctx, &a),
        Command::MatchPairs(a) => crate::pairs::run(&ctx, &a),
        Command::Locate(a) => run_locate(&ctx, &a),
        Command::Register(a) => run_register(&ctx, &a),
        Command::Solve(a) => solve::run(&a),
        Command::Convert(a) => crate::convert::run(&ctx, &a),
        Command::Download(a) => run_download(&ctx, &a),
        Command::Info(a) => run_info(&ctx, &a),
        Command::Parity(a) => parity::run(&a.dir, verbosity),
        Command::Serve(a) => crate::serve::run_serve(&ctx, &a),
        Command::Request(a) => crate::serve::run_request(&ctx, &a),
        Command::Bench(a) => crate::bench::run(&ctx, &a),
    }
}

/// What every command shares.
pub struct Context {
    /// How much to say on stderr.
    pub verbosity: Verbosity,
    /// Worker threads.
    pub threads: usize,
}

impl Context {
    pub(crate) fn say(&self, line: impl AsRef<str>) {
        if self.verbosity == Verbosity::Normal {
            eprintln!("{}", line.as_ref());
        }
    }
}

fn model_json(m: &LoadedModel, ctx: &Context) -> Value {
    json!({
        "config": m.config_name,
        "weights": m.weights.display().to_string(),
        "threads": ctx.threads,
        "precision": m.model.precision().name(),
        "bf16_backend": m.model.bf16_backend().map(|b| b.name()),
    })
}

pub(crate) fn image_json(path: &Path, img: &RgbImage) -> Value {
    json!({ "file": path.display().to_string(), "width": img.width, "height": img.height })
}

/// A cloud side for the result document: its file, point count and normalisation.
pub(crate) fn cloud_json(path: &Path, cloud: Prepared) -> Value {
    let (points, meta) = match cloud {
        Prepared::Cloud { points, meta } => (points, Some(meta)),
        Prepared::Image { .. } => (0, None),
    };
    json!({
        "file": path.display().to_string(),
        "points": points,
        "centroid": meta.map(|m| m.centroid),
        "length": meta.map(|m| m.length),
    })
}

pub(crate) fn pixel_queries(path: &Path) -> Result<Queries2d, CliError> {
    match read_queries(path)? {
        QueryFile::Pixels(q) => Ok(q),
        QueryFile::Points(_) => Err(CliError::new(format!(
            "queries {}: rows of 3 values, but this side is an image (expected x,y)",
            path.display()
        ))),
    }
}

pub(crate) fn point_queries(path: &Path) -> Result<Vec<[f64; 3]>, CliError> {
    match read_queries(path)? {
        QueryFile::Points(q) => Ok(q),
        QueryFile::Pixels(_) => Err(CliError::new(format!(
            "queries {}: rows of 2 values, but this side is a point cloud (expected x,y,z)",
            path.display()
        ))),
    }
}

fn pipeline_error(e: PipelineError) -> CliError {
    CliError::new(e.to_string())
}

pub(crate) fn write_viz_png(
    path: &Path,
    image: Result<RgbImage, viz::VizError>,
) -> Result<(), CliError> {
    let image = image.map_err(|e| CliError::new(format!("--viz: {e}")))?;
    unicorrn_model::write_png(path, &image).map_err(|e| CliError::new(format!("--viz: {e}")))
}

/// The request's settings from the run options: the one seed rule and the threads.
pub fn settings(ctx: &Context, run: &RunArgs, voxel_size: f64) -> Result<Settings, CliError> {
    if run.query_chunk == 0 {
        return Err(CliError::usage("--query-chunk must be at least 1"));
    }
    Ok(Settings {
        seed: run.seed,
        threads: ctx.threads,
        query_chunk: run.query_chunk,
        voxel_size,
    })
}

/// Runs `request` with a progress line, naming the query file when a query was refused and
/// the input file when a side could not be prepared.
fn run_request(
    ctx: &Context,
    m: &LoadedModel,
    request: &Request<'_>,
    label: String,
    queries: Option<&Path>,
    (source, target): (&Path, &Path),
) -> Result<(Response, f64), CliError> {
    let (response, elapsed) = step(label, ctx.verbosity, || {
        unicorrn_pipeline::run(&m.model, request)
    });
    let response = response.map_err(|e| match (&e, queries) {
        (_, Some(path)) if e.is_about_queries() => {
            CliError::new(format!("queries {}: {e}", path.display()))
        }
        (PipelineError::Side { side, .. }, _) => {
            let path = if *side == Which::Source {
                source
            } else {
                target
            };
            CliError::new(format!("{}: {e}", path.display()))
        }
        _ => pipeline_error(e),
    })?;
    Ok((response, elapsed.as_secs_f64()))
}

fn image_side(img: &RgbImage) -> Side<'_> {
    Side::Image {
        width: img.width,
        height: img.height,
        rgb: &img.data,
    }
}

/// The name of a match mode in reports and JSON, as the flag spells it.
pub(crate) fn mode_name(mode: MatchMode) -> &'static str {
    match mode {
        MatchMode::Coarse => "coarse",
        MatchMode::CoarseToFine => "coarse-to-fine",
        MatchMode::ConfCoarseToFine => "conf-coarse-to-fine",
        MatchMode::Cycle => "cycle",
    }
}

fn run_match(ctx: &Context, a: &MatchArgs) -> Result<(), CliError> {
    let settings = settings(ctx, &a.run, VOXEL_SIZE)?;
    let (img_a, img_b) = (read_image(&a.image_a)?, read_image(&a.image_b)?);
    let m = load(&a.run.model, ctx.verbosity, false)?;
    let user = a.queries.as_deref().map(pixel_queries).transpose()?;
    let mode = a.refine.mode(a.mode, a.cycle_radius);
    let mode_name = mode_name(a.mode);
    let queries = match (user, a.mode) {
        (Some(q), _) => Queries::Pixels(q),
        (None, _) if a.refine.keypoints.is_some() => Queries::Keypoints {
            cell: a.refine.keypoint_cell,
            count: a
                .refine
                .keypoints
                .unwrap_or(unicorrn_pipeline::KEYPOINT_COUNT),
            seed: a.run.seed,
        },
        (None, MatchMode::Cycle) => Queries::NetworkGrid {
            step: a.grid_step.unwrap_or(CYCLE_GRID_STEP),
        },
        (None, _) => Queries::PixelGrid {
            step: a.grid_step.unwrap_or(PIXEL_GRID_STEP),
        },
    };
    let request = Request {
        source: image_side(&img_a),
        target: image_side(&img_b),
        queries,
        mode,
        settings,
    };
    let count = request.query_count().map_err(pipeline_error)?;
    let label = format!(
        "matching ({mode_name}, {} queries)",
        count.map_or_else(|| "grid".to_owned(), |n| n.to_string())
    );
    let paths = (a.image_a.as_path(), a.image_b.as_path());
    let (response, seconds) = run_request(ctx, &m, &request, label, a.queries.as_deref(), paths)?;
    let set = response.matches.with_min_confidence(a.out.min_confidence);
    finish_match(
        ctx,
        a,
        mode_name,
        (&img_a, &img_b),
        (("model", model_json(&m, ctx)), seconds),
        &set,
    )
}

fn run_locate(ctx: &Context, a: &LocateArgs) -> Result<(), CliError> {
    let settings = settings(ctx, &a.run, a.voxel_size)?;
    let image = read_image(&a.image)?;
    let points = read_cloud(&a.cloud)?;
    let m = load(&a.run.model, ctx.verbosity, false)?;
    let (request, label, paths) = if a.reverse {
        let queries = match &a.queries {
            Some(p) => Queries::Points(point_queries(p)?),
            None => Queries::SourcePoints { max: a.max_queries },
        };
        let request = Request {
            source: Side::CloudF64(&points),
            target: image_side(&image),
            queries,
            mode: Mode::Coarse,
            settings,
        };
        let n = request.query_count().map_err(pipeline_error)?.unwrap_or(0);
        let paths = (a.cloud.as_path(), a.image.as_path());
        (request, format!("locating {n} points"), paths)
    } else {
        let queries = match &a.queries {
            Some(p) => Queries::Pixels(pixel_queries(p)?),
            None => Queries::PixelGrid {
                step: a.grid_step.unwrap_or(PIXEL_GRID_STEP),
            },
        };
        let request = Request {
            source: image_side(&image),
            target: Side::CloudF64(&points),
            queries,
            mode: Mode::Coarse,
            settings,
        };
        let n = request.query_count().map_err(pipeline_error)?.unwrap_or(0);
        let paths = (a.image.as_path(), a.cloud.as_path());
        (request, format!("locating {n} pixels"), paths)
    };
    let (response, seconds) = run_request(ctx, &m, &request, label, a.queries.as_deref(), paths)?;
    let cloud = if a.reverse {
        response.source
    } else {
        response.target
    };
    let set = response.matches.with_min_confidence(a.out.min_confidence);
    finish_locate(
        ctx,
        a,
        (&image, cloud),
        (("model", model_json(&m, ctx)), seconds),
        &set,
    )
}

fn run_register(ctx: &Context, a: &RegisterArgs) -> Result<(), CliError> {
    let settings = settings(ctx, &a.run, a.voxel_size)?;
    let src_points = read_cloud(&a.source)?;
    let tgt_points = read_cloud(&a.target)?;
    let queries = match &a.queries {
        Some(p) => Queries::Points(point_queries(p)?),
        // Every source point unless capped: the official cycle filter queries them all.
        None => Queries::SourcePoints {
            max: a.max_queries.unwrap_or(usize::MAX),
        },
    };
    let m = load(&a.run.model, ctx.verbosity, false)?;
    let mode = if a.no_cycle {
        Mode::Coarse
    } else {
        Mode::Cycle {
            radius: Some(a.cycle_radius),
        }
    };
    let request = Request {
        source: Side::CloudF64(&src_points),
        target: Side::CloudF64(&tgt_points),
        queries,
        mode,
        settings,
    };
    let n = request.query_count().map_err(pipeline_error)?.unwrap_or(0);
    let label = format!(
        "registering ({n} queries{})",
        if a.no_cycle { "" } else { ", cycle filter" }
    );
    let paths = (a.source.as_path(), a.target.as_path());
    let (response, seconds) = run_request(ctx, &m, &request, label, a.queries.as_deref(), paths)?;
    let set = response.matches.with_min_confidence(a.out.min_confidence);
    finish_register(
        ctx,
        a,
        (&src_points, &tgt_points),
        (response.source, response.target),
        (("model", model_json(&m, ctx)), seconds),
        &set,
    )
}

fn run_download(ctx: &Context, a: &DownloadArgs) -> Result<(), CliError> {
    let cache_dir = match &a.cache_dir {
        Some(d) => d.clone(),
        None => download::default_cache_dir().map_err(|e| CliError::new(e.to_string()))?,
    };
    let mut opts = download::DownloadOptions::released(cache_dir);
    opts.url.clone_from(&a.url);
    opts.keep_pth = a.keep_pth;
    opts.progress = ctx.verbosity == Verbosity::Normal;
    let report = download::download(&opts).map_err(|e| CliError::new(e.to_string()))?;
    ctx.say(format!("weights ready: {}", report.weights.display()));
    ctx.say("the released weights are licensed CC BY-NC-SA 4.0 (non-commercial)");
    Ok(())
}

fn run_info(ctx: &Context, a: &InfoArgs) -> Result<(), CliError> {
    let m = load(&a.model, ctx.verbosity, true)?;
    let (w, h) = m.model.network_size();
    let doc = json!({
        "config": m.config_name,
        "network_image": { "width": w, "height": h },
        "parameters": m.parameters,
        "weights": m.weights.display().to_string(),
        "tensors": m.report.loaded(),
        "zero_copy_tensors": m.report.borrowed,
        "copied_tensors": m.report.copied.len(),
        "converted_tensors": m.report.converted.len(),
        "threads": ctx.threads,
        "precision": m.model.precision().name(),
        "bf16_backend": m.model.bf16_backend().map(|b| b.name()),
        "cache_dir": download::default_cache_dir().ok().map(|d| d.display().to_string()),
    });
    let text = serde_json::to_string_pretty(&doc)
        .map_err(|e| CliError::new(format!("cannot encode: {e}")))?;
    println!("{text}");
    Ok(())
}

/// The kept queries of `set` as pixels, for callers that need them (tests).
pub fn pixels(set: &MatchSet) -> Option<&[[f64; 2]]> {
    match &set.queries {
        Coords::Pixels(p) => Some(p),
        Coords::Points(_) => None,
    }
}

/// Where a result came from: `("model", …)` for a local run, `("served", …)` for a served one.
pub(crate) type Origin = (&'static str, Value);

/// The last check before anything is written: no NaN or infinity in the matches (the
/// pipelines refuse them by stage; a served result is checked here too), so a result file
/// never holds `null` where a number belongs.
fn check_finite(set: &MatchSet, origin: &str) -> Result<(), CliError> {
    match set.first_non_finite() {
        None => Ok(()),
        Some((what, row)) => Err(CliError::new(format!(
            "the {origin} result: {what} of query {} is NaN or infinite; nothing was written",
            set.index.get(row).copied().unwrap_or(row)
        ))),
    }
}

/// A pose estimate as JSON, or `{"error": …}` when it failed or is not finite.
fn pose_or_error<T, E: std::fmt::Display>(
    estimate: Result<T, E>,
    finite: impl Fn(&T) -> bool,
    json_of: impl Fn(&T) -> Value,
) -> Value {
    match estimate {
        Ok(e) if finite(&e) => json_of(&e),
        Ok(_) => json!({ "error": "the estimated pose is NaN or infinite" }),
        Err(e) => json!({ "error": e.to_string() }),
    }
}

/// Every entry of a rigid transform is finite.
pub(crate) fn finite_transform(t: &unicorrn_geometry::RigidTransform) -> bool {
    t.rotation.is_finite() && t.translation.is_finite()
}

/// The end of an image command: the document, the `--viz` picture (drawn only when asked),
/// the match count on stderr, the output.
fn finish_picture(
    ctx: &Context,
    out: &OutputArgs,
    header: Value,
    set: &MatchSet,
    picture: impl FnOnce() -> Result<RgbImage, viz::VizError>,
) -> Result<(), CliError> {
    let doc = result_json(header, set)?;
    if let Some(path) = &out.viz {
        write_viz_png(path, picture())?;
    }
    ctx.say(format!("{} matches", set.len()));
    emit(out, &doc, set)
}

/// The end of `match`, local or served: pose, document, picture, output.
pub(crate) fn finish_match(
    ctx: &Context,
    a: &MatchArgs,
    mode: &str,
    (img_a, img_b): (&RgbImage, &RgbImage),
    (origin, seconds): (Origin, f64),
    set: &MatchSet,
) -> Result<(), CliError> {
    check_finite(set, origin.0)?;
    let mut header = json!({
        "command": "match",
        "direction": "img2img",
        "mode": mode,
        "source": image_json(&a.image_a, img_a),
        "target": image_json(&a.image_b, img_b),
        "seconds": seconds,
    });
    header[origin.0] = origin.1;
    if let Some(k) = &a.intrinsics {
        let ransac = RansacOptions::new(a.threshold).with_seed(a.run.seed);
        header["pose"] = pose_or_error(
            relative_pose(set, k, &ransac),
            |e| finite_transform(&e.model.pose) && e.model.essential.is_finite(),
            relative_pose_json,
        );
    }
    finish_picture(ctx, &a.out, header, set, || {
        viz::side_by_side(img_a, img_b, set, 1000)
    })
}

/// The end of `locate`, local or served.
pub(crate) fn finish_locate(
    ctx: &Context,
    a: &LocateArgs,
    (image, cloud): (&RgbImage, Prepared),
    (origin, seconds): (Origin, f64),
    set: &MatchSet,
) -> Result<(), CliError> {
    check_finite(set, origin.0)?;
    let (image_side, cloud_side) = (image_json(&a.image, image), cloud_json(&a.cloud, cloud));
    let (direction, source, target) = if a.reverse {
        ("pcd2img", cloud_side, image_side)
    } else {
        ("img2pcd", image_side, cloud_side)
    };
    let mut header = json!({
        "command": "locate",
        "direction": direction,
        "source": source,
        "target": target,
        "seconds": seconds,
    });
    header[origin.0] = origin.1;
    if let Some(k) = &a.intrinsics {
        let meaning = "camera from cloud: x_cam = R X + t";
        header["pose"] = match a.ransac {
            RansacKind::Ours => {
                let ransac = RansacOptions::new(a.threshold).with_seed(a.run.seed);
                pose_or_error(
                    camera_pose(set, k, &ransac),
                    |e| finite_transform(&e.model),
                    |e| pose_json(meaning, e),
                )
            }
            RansacKind::Official => pose_or_error(
                official_camera_pose(set, k, (image.width, image.height), a),
                |e| finite_transform(&e.model),
                |e| official_json(pose_json(meaning, e), OFFICIAL_PNP),
            ),
        };
    }
    finish_picture(ctx, &a.out, header, set, || {
        viz::matches_on_image(image, set)
    })
}

/// What `--ransac official` ran, said in the pose's JSON.
const OFFICIAL_PNP: &str = "official: OpenCV solvePnPRansac as the 2D-3D benchmarks call it \
    (P3P samples, 8 px default, confidence 0.99, 50000 iterations at most, refit on the inliers)";
const OFFICIAL_RIGID: &str = "official: Open3D registration_ransac_based_on_correspondence as \
    the 3D-3D benchmarks call it (3 per sample, 50000 hypotheses, fitness then RMSE, no refit)";

/// A pose's JSON with the `ransac` it came from.
fn official_json(mut pose: Value, what: &str) -> Value {
    pose["ransac"] = what.into();
    pose
}

/// `locate --ransac official`: OpenCV's `solvePnPRansac` on the matches, pixels of a
/// cloud → image match clamped to the image first (`[0, W − 1] × [0, H − 1]`, the pcd2img
/// benchmark's clamp).
fn official_camera_pose(
    set: &MatchSet,
    k: &unicorrn_geometry::Intrinsics,
    (width, height): (usize, usize),
    a: &LocateArgs,
) -> Result<RansacEstimate<unicorrn_geometry::RigidTransform>, String> {
    let options = OpencvPnpOptions::OFFICIAL
        .with_reprojection_error(a.threshold)
        .with_seed(a.run.seed);
    let (pixels, world): (Vec<[f64; 2]>, &[[f64; 3]]) = match (&set.queries, &set.matches) {
        (Coords::Pixels(p), Coords::Points(w)) => (p.clone(), w),
        (Coords::Points(w), Coords::Pixels(p)) => {
            let (w_max, h_max) = (width as f64 - 1.0, height as f64 - 1.0);
            let clamped = p
                .iter()
                .map(|&[x, y]| [x.clamp(0.0, w_max), y.clamp(0.0, h_max)])
                .collect();
            (clamped, w)
        }
        _ => return Err("a camera pose needs pixels on one side and points on the other".into()),
    };
    let e = pnp_ransac_opencv(&pixels, world, k, &options).map_err(|e| e.to_string())?;
    Ok(RansacEstimate {
        model: e.pose,
        inliers: e.inliers,
        iterations: e.iterations,
    })
}

/// The end of `register`, local or served: the rigid transform, document, PLY, output.
pub(crate) fn finish_register(
    ctx: &Context,
    a: &RegisterArgs,
    (src_points, tgt_points): (&[[f64; 3]], &[[f64; 3]]),
    (src, tgt): (Prepared, Prepared),
    (origin, seconds): (Origin, f64),
    set: &MatchSet,
) -> Result<(), CliError> {
    check_finite(set, origin.0)?;
    let meaning = "target from source: x_tgt = R x_src + t";
    let pose = match a.ransac {
        RansacKind::Ours => {
            let ransac = RansacOptions::new(a.threshold).with_seed(a.run.seed);
            pose_or_error(
                rigid_pose(set, &ransac),
                |e| finite_transform(&e.model),
                |e| pose_json(meaning, e),
            )
        }
        RansacKind::Official => {
            let options = Open3dRansacOptions::new(a.threshold)
                .with_ransac_n(3)
                .with_max_iteration(50_000)
                .with_confidence(1.0)
                .with_seed(a.run.seed);
            let estimate = match (&set.queries, &set.matches) {
                (Coords::Points(src), Coords::Points(tgt)) => {
                    rigid_ransac_open3d(src, tgt, &options).map_err(|e| e.to_string())
                }
                _ => Err("register's matches are not points".to_owned()),
            };
            pose_or_error(
                estimate.map(|e| {
                    (
                        RansacEstimate {
                            model: e.transform,
                            inliers: e.inliers,
                            iterations: e.iterations,
                        },
                        e.score,
                    )
                }),
                |(e, _)| finite_transform(&e.model),
                |(e, score)| {
                    let mut v = official_json(pose_json(meaning, e), OFFICIAL_RIGID);
                    v["fitness"] = score.fitness.into();
                    v["inlier_rmse"] = score.inlier_rmse.into();
                    v
                },
            )
        }
    };
    if let Some(n) = pose.get("num_inliers") {
        ctx.say(format!(
            "transform with {n} inliers of {} matches",
            set.len()
        ));
    }
    let mut header = json!({
        "command": "register",
        "direction": "pcd2pcd",
        "cycle_radius": (!a.no_cycle).then_some(a.cycle_radius),
        "source": cloud_json(&a.source, src),
        "target": cloud_json(&a.target, tgt),
        "seconds": seconds,
        "pose": pose,
    });
    header[origin.0] = origin.1;
    let doc = result_json(header, set)?;
    if let Some(path) = &a.out.viz {
        let ply = viz::coloured_ply(src_points, tgt_points, set)
            .map_err(|e| CliError::new(format!("--viz: {e}")))?;
        std::fs::write(path, ply)
            .map_err(|e| CliError::new(format!("--viz: cannot write {}: {e}", path.display())))?;
    }
    emit(&a.out, &doc, set)
}
