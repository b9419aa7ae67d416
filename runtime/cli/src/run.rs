//! The commands: each reads its inputs, runs the pipeline and writes its result.

use std::path::Path;

use serde_json::{Value, json};
use unicorrn_geometry::{Intrinsics, RansacOptions};
use unicorrn_model::{ForwardOptions, RgbImage};
use unicorrn_pipeline::{
    CloudRole, Coords, MatchSet, PreparedCloud, PreparedImage, Queries2d, camera_pose,
    grid_queries, locate, locate_reverse, match_coarse, match_coarse_to_fine, match_cycle,
    prepare_cloud, prepare_image, register, relative_pose, rigid_pose,
};
use unicorrn_ptv3::OrderSchedule;
use unicorrn_tensor::Par;

use crate::args::{
    Cli, Command, DownloadArgs, InfoArgs, LocateArgs, MatchArgs, MatchMode, RegisterArgs, RunArgs,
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

/// Forward options from the command line.
pub fn forward_options(ctx: &Context, run: &RunArgs) -> Result<ForwardOptions, CliError> {
    if run.query_chunk == 0 {
        return Err(CliError::usage("--query-chunk must be at least 1"));
    }
    Ok(ForwardOptions {
        par: Par::threads(ctx.threads),
        query_chunk: run.query_chunk,
        src_schedule: OrderSchedule::Seeded(run.seed),
        tgt_schedule: OrderSchedule::Seeded(run.seed.wrapping_add(1)),
        ..ForwardOptions::default()
    })
}

/// `fx,fy,cx,cy` as intrinsics.
///
/// # Errors
/// A usage error naming the flag's text.
pub fn parse_intrinsics(text: &str) -> Result<Intrinsics, CliError> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| CliError::usage(format!("--intrinsics `{text}`: expected fx,fy,cx,cy")))?;
    let &[fx, fy, cx, cy] = v.as_slice() else {
        return Err(CliError::usage(format!(
            "--intrinsics `{text}`: expected four numbers fx,fy,cx,cy, found {}",
            v.len()
        )));
    };
    Intrinsics::new(fx, fy, cx, cy)
        .map_err(|e| CliError::usage(format!("--intrinsics `{text}`: {e}")))
}

fn network_size(m: &LoadedModel) -> Result<(usize, usize), CliError> {
    m.config
        .image_size()
        .map_err(|e| CliError::new(format!("config {}: {e}", m.config_name)))
}

fn prepare(img: &RgbImage, m: &LoadedModel, what: &str) -> Result<PreparedImage, CliError> {
    prepare_image(img.width, img.height, &img.data, network_size(m)?)
        .map_err(|e| CliError::new(format!("{what}: {e}")))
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

pub(crate) fn cloud_json(path: &Path, cloud: &PreparedCloud) -> Value {
    json!({
        "file": path.display().to_string(),
        "points": cloud.len(),
        "centroid": cloud.meta.centroid,
        "length": cloud.meta.length,
    })
}

/// At most `max` of `points`, evenly spaced in order (all of them when there are fewer).
pub(crate) fn evenly(points: &[[f32; 3]], max: usize) -> Result<Vec<[f32; 3]>, CliError> {
    if max == 0 {
        return Err(CliError::usage("--max-queries must be at least 1"));
    }
    if points.len() <= max {
        return Ok(points.to_vec());
    }
    Ok((0..max).map(|i| points[i * points.len() / max]).collect())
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

pub(crate) fn point_queries(path: &Path) -> Result<Vec<[f32; 3]>, CliError> {
    match read_queries(path)? {
        QueryFile::Points(q) => Ok(q),
        QueryFile::Pixels(_) => Err(CliError::new(format!(
            "queries {}: rows of 2 values, but this side is a point cloud (expected x,y,z)",
            path.display()
        ))),
    }
}

fn pipeline_error(e: unicorrn_pipeline::PipelineError) -> CliError {
    CliError::new(e.to_string())
}

/// A pipeline error, naming the query file when a query was refused.
fn with_queries(
    queries: Option<&Path>,
) -> impl FnOnce(unicorrn_pipeline::PipelineError) -> CliError + '_ {
    move |e| {
        let about_queries = matches!(
            &e,
            unicorrn_pipeline::PipelineError::Preprocess(
                unicorrn_model::PreprocessError::QueryOutsideImage { .. }
            ) | unicorrn_pipeline::PipelineError::Input {
                input: "queries",
                ..
            }
        );
        match queries {
            Some(path) if about_queries => {
                CliError::new(format!("queries {}: {e}", path.display()))
            }
            _ => pipeline_error(e),
        }
    }
}

pub(crate) fn write_viz_png(
    path: &Path,
    image: Result<RgbImage, viz::VizError>,
) -> Result<(), CliError> {
    let image = image.map_err(|e| CliError::new(format!("--viz: {e}")))?;
    viz::write_png(path, &image).map_err(|e| CliError::new(format!("--viz: {e}")))
}

fn run_match(ctx: &Context, a: &MatchArgs) -> Result<(), CliError> {
    let options = forward_options(ctx, &a.run)?;
    // Checked before any work; the pose is estimated at the end.
    a.intrinsics.as_deref().map(parse_intrinsics).transpose()?;
    let (img_a, img_b) = (read_image(&a.image_a)?, read_image(&a.image_b)?);
    let m = load(&a.model, ctx.verbosity, false)?;
    let (pa, pb) = (
        prepare(&img_a, &m, "image A")?,
        prepare(&img_b, &m, "image B")?,
    );
    let user = a.queries.as_deref().map(pixel_queries).transpose()?;
    let queries = match &user {
        Some(q) => q.clone(),
        None => Queries2d::Integer(
            grid_queries(img_a.width, img_a.height, a.grid.unwrap_or(32))
                .map_err(pipeline_error)?,
        ),
    };
    let mode = match a.mode {
        MatchMode::Coarse => "coarse",
        MatchMode::CoarseToFine => "coarse-to-fine",
        MatchMode::Cycle => "cycle",
    };
    let label = format!(
        "matching ({mode}, {} queries)",
        match (a.mode, &user) {
            (MatchMode::Cycle, None) => "grid".to_owned(),
            _ => queries.len().to_string(),
        }
    );
    let (set, elapsed) = step(label, ctx.verbosity, || match a.mode {
        MatchMode::Coarse => match_coarse(&m.model, &pa, &pb, &queries, &options),
        MatchMode::CoarseToFine => match_coarse_to_fine(
            &m.model,
            &pa,
            &pb,
            &queries,
            &unicorrn_pipeline::fine::FineOptions::default(),
            &options,
        ),
        MatchMode::Cycle => match_cycle(
            &m.model,
            &pa,
            &pb,
            user.as_ref(),
            a.grid.unwrap_or(8),
            a.cycle_radius,
            &options,
        ),
    });
    let set = set
        .map_err(with_queries(a.queries.as_deref()))?
        .with_min_confidence(a.out.min_confidence);
    finish_match(
        ctx,
        a,
        mode,
        (&img_a, &img_b),
        (("model", model_json(&m, ctx)), elapsed.as_secs_f64()),
        &set,
    )
}

fn run_locate(ctx: &Context, a: &LocateArgs) -> Result<(), CliError> {
    let options = forward_options(ctx, &a.run)?;
    // Checked before any work; the pose is estimated at the end.
    a.intrinsics.as_deref().map(parse_intrinsics).transpose()?;
    let image = read_image(&a.image)?;
    let points = read_cloud(&a.cloud)?;
    let cloud = prepare_cloud("point cloud", &points, CloudRole::Localisation, a.grid_size)
        .map_err(|e| CliError::new(format!("{}: {e}", a.cloud.display())))?;
    let m = load(&a.model, ctx.verbosity, false)?;
    let prepared = prepare(&image, &m, "image")?;
    let (set, elapsed) = if a.reverse {
        let queries = match &a.queries {
            Some(p) => point_queries(p)?,
            None => evenly(&points, a.max_queries)?,
        };
        let (set, t) = step(
            format!("locating {} points", queries.len()),
            ctx.verbosity,
            || locate_reverse(&m.model, &cloud, &prepared, &queries, &options),
        );
        (set, t)
    } else {
        let queries = match &a.queries {
            Some(p) => pixel_queries(p)?,
            None => Queries2d::Integer(
                grid_queries(image.width, image.height, a.grid.unwrap_or(32))
                    .map_err(pipeline_error)?,
            ),
        };
        let (set, t) = step(
            format!("locating {} pixels", queries.len()),
            ctx.verbosity,
            || locate(&m.model, &prepared, &cloud, &queries, &options),
        );
        (set, t)
    };
    let set = set
        .map_err(with_queries(a.queries.as_deref()))?
        .with_min_confidence(a.out.min_confidence);
    finish_locate(
        ctx,
        a,
        (&image, &cloud),
        (("model", model_json(&m, ctx)), elapsed.as_secs_f64()),
        &set,
    )
}

fn run_register(ctx: &Context, a: &RegisterArgs) -> Result<(), CliError> {
    let options = forward_options(ctx, &a.run)?;
    let src_points = read_cloud(&a.source)?;
    let tgt_points = read_cloud(&a.target)?;
    let src = prepare_cloud(
        "source cloud",
        &src_points,
        CloudRole::Registration,
        a.grid_size,
    )
    .map_err(|e| CliError::new(format!("{}: {e}", a.source.display())))?;
    let tgt = prepare_cloud(
        "target cloud",
        &tgt_points,
        CloudRole::Registration,
        a.grid_size,
    )
    .map_err(|e| CliError::new(format!("{}: {e}", a.target.display())))?;
    let queries = match &a.queries {
        Some(p) => point_queries(p)?,
        None => evenly(&src_points, a.max_queries)?,
    };
    let m = load(&a.model, ctx.verbosity, false)?;
    let cycle = (!a.no_cycle).then_some(a.cycle_radius);
    let (set, elapsed) = step(
        format!(
            "registering ({} queries{})",
            queries.len(),
            if cycle.is_some() {
                ", cycle filter"
            } else {
                ""
            }
        ),
        ctx.verbosity,
        || register(&m.model, &src, &tgt, &queries, cycle, &options),
    );
    let set = set
        .map_err(with_queries(a.queries.as_deref()))?
        .with_min_confidence(a.out.min_confidence);
    finish_register(
        ctx,
        a,
        (&src_points, &tgt_points),
        (&src, &tgt),
        (("model", model_json(&m, ctx)), elapsed.as_secs_f64()),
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
    let (w, h) = network_size(&m)?;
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
fn pose_or_error<T>(
    estimate: Result<T, unicorrn_pipeline::PipelineError>,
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
    if let Some(text) = &a.intrinsics {
        let k = parse_intrinsics(text)?;
        let ransac = RansacOptions::new(a.threshold).with_seed(a.run.seed);
        header["pose"] = pose_or_error(
            relative_pose(set, &k, &ransac),
            |e| finite_transform(&e.model.pose) && e.model.essential.is_finite(),
            relative_pose_json,
        );
    }
    let doc = result_json(header, set)?;
    if let Some(path) = &a.out.viz {
        write_viz_png(path, viz::side_by_side(img_a, img_b, set, 1000))?;
    }
    ctx.say(format!("{} matches", set.len()));
    emit(&a.out, &doc, set)
}

/// The end of `locate`, local or served.
pub(crate) fn finish_locate(
    ctx: &Context,
    a: &LocateArgs,
    (image, cloud): (&RgbImage, &PreparedCloud),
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
    if let Some(text) = &a.intrinsics {
        let k = parse_intrinsics(text)?;
        let ransac = RansacOptions::new(a.threshold).with_seed(a.run.seed);
        header["pose"] = pose_or_error(
            camera_pose(set, &k, &ransac),
            |e| finite_transform(&e.model),
            |e| pose_json("camera from cloud: x_cam = R X + t", e),
        );
    }
    let doc = result_json(header, set)?;
    if let Some(path) = &a.out.viz {
        write_viz_png(path, viz::matches_on_image(image, set))?;
    }
    ctx.say(format!("{} matches", set.len()));
    emit(&a.out, &doc, set)
}

/// The end of `register`, local or served: the rigid transform, document, PLY, output.
pub(crate) fn finish_register(
    ctx: &Context,
    a: &RegisterArgs,
    (src_points, tgt_points): (&[[f32; 3]], &[[f32; 3]]),
    (src, tgt): (&PreparedCloud, &PreparedCloud),
    (origin, seconds): (Origin, f64),
    set: &MatchSet,
) -> Result<(), CliError> {
    let ransac = RansacOptions::new(a.threshold).with_seed(a.run.seed);
    check_finite(set, origin.0)?;
    let pose = pose_or_error(
        rigid_pose(set, &ransac),
        |e| finite_transform(&e.model),
        |e| pose_json("target from source: x_tgt = R x_src + t", e),
    );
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
        let wide =
            |p: &[[f32; 3]]| -> Vec<[f64; 3]> { p.iter().map(|q| q.map(f64::from)).collect() };
        let ply = viz::coloured_ply(&wide(src_points), &wide(tgt_points), set)
            .map_err(|e| CliError::new(format!("--viz: {e}")))?;
        std::fs::write(path, ply)
            .map_err(|e| CliError::new(format!("--viz: cannot write {}: {e}", path.display())))?;
    }
    emit(&a.out, &doc, set)
}
