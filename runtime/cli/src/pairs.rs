//! `unicorrn match-pairs`: many pairs of a directory of images for structure from motion,
//! each image encoded once, written as a COLMAP database, hloc's `features.h5` and
//! `matches.h5`, and JSON lines.
//!
//! Keypoints: every matched position of an image, over all its pairs, is merged into one
//! keypoint list per image (a position within `--merge-radius` pixels of a keypoint is that
//! keypoint), then each pair's matches are made one-to-one ([`one_to_one`]), as hloc feeds
//! detector-free matchers to COLMAP. Positions keep the pipelines' pixel frame, COLMAP's
//! (the first pixel's centre at (0.5, 0.5)).
//!
//! Resuming: a pair already in every requested output is skipped; one missing from some is
//! matched again and written where it is missing.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::OpenOptions;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde_json::{Value, json};
use unicorrn_geometry::glam::DMat3;
use unicorrn_geometry::{Intrinsics, RansacOptions, fundamental_ransac};
use unicorrn_pipeline::{
    CYCLE_GRID_STEP, Coords, MatchSet, PIXEL_GRID_STEP, PairMatches, PairOptions, PairPlan,
    Queries, match_pairs, relative_pose,
};
use unicorrn_sfm::{
    Camera, ColmapDatabase, DEFAULT_MERGE_RADIUS_PX, HlocFeatures, HlocMatches, KeypointSet,
    RelativePose, TwoViewConfig, TwoViewGeometry, one_to_one,
};

use crate::CliError;
use crate::args::{
    MatchMode, RefineArgs, RunArgs, at_least_one, finite_f32, intrinsics, positive_f64,
};
use crate::inputs::read_image;
use crate::model::load;
use crate::output::matches_json;
use crate::progress::Verbosity;
use crate::run::{Context, pixel_queries, settings};

/// The image files `match-pairs` takes from a directory.
const IMAGE_EXTENSIONS: [&str; 3] = ["jpg", "jpeg", "png"];

/// Fewest matches a pair needs for its geometric verification (the eight-point minimum).
const MIN_VERIFY_MATCHES: usize = 8;

/// `unicorrn match-pairs`.
#[derive(Args, Debug)]
pub struct MatchPairsArgs {
    /// A directory of images (PNG, JPEG), taken in name order; each is named by its path
    /// relative to the directory, as COLMAP and hloc name them.
    pub images: PathBuf,
    /// The pairs, hloc's `pairs.txt`: `name0 name1` per line (`#` comments, blank lines).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["sequential", "exhaustive"])]
    pub pairs: Option<PathBuf>,
    /// Each image with the next K in name order.
    #[arg(long, value_name = "K", value_parser = at_least_one, allow_hyphen_values = true, conflicts_with = "exhaustive")]
    pub sequential: Option<usize>,
    /// Every image with every other (`n (n − 1) / 2` pairs).
    #[arg(long)]
    pub exhaustive: bool,
    /// Matching mode of every pair.
    #[arg(long, value_enum, default_value_t = MatchMode::Coarse)]
    pub mode: MatchMode,
    /// Coarse-to-fine and keypoint options.
    #[command(flatten)]
    pub refine: RefineArgs,
    /// Query pixels of each pair's first image (as `match --queries`). Default: a grid.
    #[arg(long, value_name = "FILE", conflicts_with = "grid_step")]
    pub queries: Option<PathBuf>,
    /// Grid step in pixels: of the first image for `coarse` / `coarse-to-fine` (default 32),
    /// of the network image for `cycle` (default 8).
    #[arg(long, value_name = "PX", value_parser = at_least_one, allow_hyphen_values = true)]
    pub grid_step: Option<usize>,
    /// Cycle mode's radius in network pixels (strict).
    #[arg(long, value_name = "PX", default_value_t = unicorrn_pipeline::CYCLE_RADIUS_PX, value_parser = positive_f64, allow_hyphen_values = true)]
    pub cycle_radius: f64,
    /// Keep only matches whose raw confidence is at least C (the official examples keep
    /// ≥ 3.8). Default: every match.
    #[arg(long, value_name = "C", value_parser = finite_f32, allow_hyphen_values = true)]
    pub min_confidence: Option<f32>,
    /// Geometric verification of each pair: `fundamental` (8-point RANSAC), `essential`
    /// (5-point RANSAC, needs `--camera`) or `none`. Default: `essential` with `--camera`,
    /// else `fundamental`.
    #[arg(long, value_enum)]
    pub verify: Option<Verify>,
    /// The verification's RANSAC inlier threshold in pixels (COLMAP's default is 4).
    #[arg(long, value_name = "PX", default_value_t = 4.0, value_parser = positive_f64, allow_hyphen_values = true)]
    pub threshold: f64,
    /// Intrinsics `fx,fy,cx,cy` shared by every image: a `PINHOLE` camera. Default: COLMAP's
    /// own guess for an unknown camera, `SIMPLE_RADIAL` with f = 1.2 · max(w, h), one per
    /// image size.
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = intrinsics, allow_hyphen_values = true)]
    pub camera: Option<Intrinsics>,
    /// Matched positions of one image closer than this (pixels) become one keypoint.
    #[arg(long, value_name = "PX", default_value_t = DEFAULT_MERGE_RADIUS_PX, value_parser = positive_f64, allow_hyphen_values = true)]
    pub merge_radius: f64,
    /// Write a COLMAP database (SQLite, COLMAP 3.8's schema): cameras, images, keypoints,
    /// matches and the verified two-view geometries, ready for `colmap mapper`.
    #[arg(long, value_name = "FILE.db")]
    pub database: Option<PathBuf>,
    /// Write hloc's `features.h5` and `matches.h5` into this directory.
    #[arg(long, value_name = "DIR")]
    pub hloc: Option<PathBuf>,
    /// Write one JSON line per pair (the image names, the matches as `match` prints them,
    /// the verified geometry). Default, when no output is given: standard output.
    #[arg(long, short, value_name = "FILE.jsonl")]
    pub output: Option<PathBuf>,
    /// MiB of prepared images and their encodings kept for later pairs (a LARGE image
    /// encoding is 3 MiB, its prepared image about 3.4 MiB at 640 × 480).
    #[arg(long, value_name = "MIB", default_value_t = 1024)]
    pub cache_mib: usize,
    /// Model and run options.
    #[command(flatten)]
    pub run: RunArgs,
}

/// `--verify`.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verify {
    /// No verification: every match is written, no two-view geometry.
    None,
    /// The fundamental matrix (uncalibrated).
    Fundamental,
    /// The essential matrix and relative pose (calibrated, `--camera`).
    Essential,
}

/// The image names of `dir` (relative paths, `/`-separated), sorted.
fn list_images(dir: &Path) -> Result<Vec<String>, CliError> {
    let mut names = Vec::new();
    let mut stack = vec![PathBuf::new()];
    while let Some(relative) = stack.pop() {
        let entries = std::fs::read_dir(dir.join(&relative))
            .map_err(|e| CliError::new(format!("images {}: {e}", dir.join(&relative).display())))?;
        for entry in entries {
            let entry =
                entry.map_err(|e| CliError::new(format!("images {}: {e}", dir.display())))?;
            let path = relative.join(entry.file_name());
            let kind = entry
                .file_type()
                .map_err(|e| CliError::new(format!("images {}: {e}", path.display())))?;
            if kind.is_dir() {
                stack.push(path);
                continue;
            }
            let image = path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
            if image {
                let name = path.to_str().ok_or_else(|| {
                    CliError::new(format!("images: the name {} is not UTF-8", path.display()))
                })?;
                names.push(name.replace(std::path::MAIN_SEPARATOR, "/"));
            }
        }
    }
    names.sort();
    if names.len() < 2 {
        return Err(CliError::new(format!(
            "images {}: {} PNG or JPEG file(s), a pair needs two",
            dir.display(),
            names.len()
        )));
    }
    Ok(names)
}

/// The pairs to match, by image index.
fn plan(args: &MatchPairsArgs, names: &[String]) -> Result<Vec<(usize, usize)>, CliError> {
    let plan = match (&args.pairs, args.sequential, args.exhaustive) {
        (Some(file), _, _) => PairPlan::Listed(read_pairs(file, names)?),
        (None, Some(k), _) => PairPlan::Sequential(k),
        (None, None, true) => PairPlan::Exhaustive,
        (None, None, false) => {
            return Err(CliError::usage(
                "match-pairs needs the pairs: --pairs FILE, --sequential K or --exhaustive",
            ));
        }
    };
    plan.pairs(names.len())
        .map_err(|e| CliError::new(e.to_string()))
}

/// hloc's `pairs.txt`: two image names per line.
fn read_pairs(file: &Path, names: &[String]) -> Result<Vec<(usize, usize)>, CliError> {
    let text =
        unicorrn_model::read_text_bounded(file, "pairs", unicorrn_model::MAX_TABLE_FILE_BYTES)
            .map_err(|e| CliError::new(format!("pairs {}: {e}", file.display())))?;
    let index: HashMap<&str, usize> = names
        .iter()
        .enumerate()
        .map(|(i, n)| (n.as_str(), i))
        .collect();
    let mut pairs = Vec::new();
    for (number, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = |what: String| {
            CliError::new(format!(
                "pairs {} line {}: {what}",
                file.display(),
                number + 1
            ))
        };
        let mut words = line.split_whitespace();
        let (Some(a), Some(b), None) = (words.next(), words.next(), words.next()) else {
            return Err(at(format!("expected two image names, found {line:?}")));
        };
        let find = |name: &str| {
            index
                .get(name)
                .copied()
                .ok_or_else(|| at(format!("no image {name:?} in the directory")))
        };
        let (i, j) = (find(a)?, find(b)?);
        if i == j {
            return Err(at(format!("{a:?} is paired with itself")));
        }
        pairs.push((i, j));
    }
    if pairs.is_empty() {
        return Err(CliError::new(format!("pairs {}: no pairs", file.display())));
    }
    Ok(pairs)
}

/// A matched and verified pair, as every output writes it.
struct PairRecord {
    pair: (usize, usize),
    set: MatchSet,
    /// Indices into `set` of the verified inliers, and the geometry (`None`: not
    /// verified, or the verification failed).
    geometry: Option<Verified>,
    /// Why there is no geometry, when verification was asked for.
    unverified: Option<String>,
    encoded: [bool; 2],
}

struct Verified {
    inliers: Vec<usize>,
    config: TwoViewConfig,
    f: DMat3,
    e: Option<DMat3>,
    pose: Option<RelativePose>,
}

fn rows(m: DMat3) -> [[f64; 3]; 3] {
    m.transpose().to_cols_array_2d()
}

fn pixels(c: &Coords) -> &[[f64; 2]] {
    match c {
        Coords::Pixels(p) => p,
        Coords::Points(_) => &[],
    }
}

/// Verifies one pair's matches (pixels of both images).
fn verify(
    set: &MatchSet,
    how: Verify,
    camera: Option<&Intrinsics>,
    options: &RansacOptions,
) -> Result<Option<Verified>, String> {
    if how == Verify::None {
        return Ok(None);
    }
    if set.len() < MIN_VERIFY_MATCHES {
        return Err(format!(
            "{} matches, verification needs {MIN_VERIFY_MATCHES}",
            set.len()
        ));
    }
    match (how, camera) {
        (Verify::Essential, Some(k)) => {
            let estimate = relative_pose(set, k, options).map_err(|e| e.to_string())?;
            let e = estimate.model.essential;
            let k_mat =
                DMat3::from_cols_array_2d(&[[k.fx, 0.0, 0.0], [0.0, k.fy, 0.0], [k.cx, k.cy, 1.0]]);
            let k_inv = k_mat.inverse();
            let f = k_inv.transpose() * e * k_inv;
            let pose = estimate.model.pose;
            let q = unicorrn_geometry::glam::DQuat::from_mat3(&pose.rotation);
            Ok(Some(Verified {
                inliers: estimate.inliers,
                config: TwoViewConfig::Calibrated,
                f,
                e: Some(e),
                pose: Some(RelativePose {
                    qvec: [q.w, q.x, q.y, q.z],
                    tvec: pose.translation.to_array(),
                }),
            }))
        }
        _ => {
            let estimate = fundamental_ransac(pixels(&set.queries), pixels(&set.matches), options)
                .map_err(|e| e.to_string())?;
            Ok(Some(Verified {
                inliers: estimate.inliers,
                config: TwoViewConfig::Uncalibrated,
                f: estimate.model,
                e: None,
                pose: None,
            }))
        }
    }
}

/// One JSON line of a pair.
fn record_json(r: &PairRecord, names: &[String]) -> Result<Value, CliError> {
    let geometry = r.geometry.as_ref().map(|g| {
        json!({
            "config": match g.config {
                TwoViewConfig::Calibrated => "calibrated",
                _ => "uncalibrated",
            },
            "inliers": g.inliers,
            "fundamental": rows(g.f),
            "essential": g.e.map(rows),
            "qvec": g.pose.map(|p| p.qvec),
            "tvec": g.pose.map(|p| p.tvec),
        })
    });
    Ok(json!({
        "image_a": names[r.pair.0],
        "image_b": names[r.pair.1],
        "num_matches": r.set.len(),
        "matches": matches_json(&r.set).map_err(|e| CliError::new(e.to_string()))?,
        "geometry": geometry,
        "unverified": r.unverified,
        "encoded": r.encoded,
    }))
}

/// The requested outputs and the pairs each already holds.
struct Outputs {
    jsonl: Option<PathBuf>,
    database: Option<PathBuf>,
    hloc: Option<PathBuf>,
    done_jsonl: HashSet<(String, String)>,
    done_database: HashSet<(String, String)>,
    done_hloc: Option<HlocMatches>,
}

impl Outputs {
    fn open(args: &MatchPairsArgs) -> Result<Self, CliError> {
        let mut outputs = Self {
            jsonl: args.output.clone(),
            database: args.database.clone(),
            hloc: args.hloc.clone(),
            done_jsonl: HashSet::new(),
            done_database: HashSet::new(),
            done_hloc: None,
        };
        if let Some(path) = outputs.jsonl.as_ref().filter(|p| p.exists()) {
            let text = std::fs::read_to_string(path)
                .map_err(|e| CliError::new(format!("--output {}: {e}", path.display())))?;
            for (number, line) in text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
            {
                let pair = serde_json::from_str::<Value>(line).ok().and_then(|v| {
                    Some((
                        v["image_a"].as_str()?.to_owned(),
                        v["image_b"].as_str()?.to_owned(),
                    ))
                });
                let Some(pair) = pair else {
                    return Err(CliError::new(format!(
                        "--output {} line {}: not a match-pairs line (resume needs the file it wrote)",
                        path.display(),
                        number + 1
                    )));
                };
                outputs.done_jsonl.insert(pair);
            }
        }
        if let Some(path) = outputs.database.as_ref().filter(|p| p.exists()) {
            let db = ColmapDatabase::open_existing(path).map_err(sfm)?;
            outputs.done_database = db.matched_pairs().map_err(sfm)?.into_iter().collect();
        }
        if let Some(dir) = outputs.hloc.as_ref() {
            let matches = dir.join("matches.h5");
            if matches.exists() {
                outputs.done_hloc = Some(HlocMatches::open_existing(&matches).map_err(sfm)?);
            }
        }
        Ok(outputs)
    }

    /// Whether the pair `(a, b)` (either order) is in the database / hloc / JSON lines.
    fn holds(&self, a: &str, b: &str) -> [bool; 3] {
        let either = |set: &HashSet<(String, String)>| {
            set.contains(&(a.to_owned(), b.to_owned()))
                || set.contains(&(b.to_owned(), a.to_owned()))
        };
        [
            self.database.is_none() || either(&self.done_database),
            self.hloc.is_none() || self.done_hloc.as_ref().is_some_and(|h| h.has_pair(a, b)),
            self.jsonl.is_none() && (self.database.is_some() || self.hloc.is_some())
                || either(&self.done_jsonl),
        ]
    }
}

fn sfm(e: unicorrn_sfm::SfmError) -> CliError {
    CliError::new(e.to_string())
}

/// Runs `match-pairs`.
///
/// # Errors
/// [`CliError`] for an unreadable directory or pairs file, an output that cannot be
/// opened or written, or a model that cannot be loaded; a pair that fails is reported
/// and skipped.
pub fn run(ctx: &Context, args: &MatchPairsArgs) -> Result<(), CliError> {
    if args.verify == Some(Verify::Essential) && args.camera.is_none() {
        return Err(CliError::usage(
            "--verify essential needs --camera fx,fy,cx,cy",
        ));
    }
    let how = args.verify.unwrap_or(if args.camera.is_some() {
        Verify::Essential
    } else {
        Verify::Fundamental
    });
    let names = list_images(&args.images)?;
    let pairs = plan(args, &names)?;
    let outputs = Outputs::open(args)?;
    let to_write: Vec<[bool; 3]> = pairs
        .iter()
        .map(|&(i, j)| outputs.holds(&names[i], &names[j]))
        .collect();
    let todo: Vec<(usize, usize)> = pairs
        .iter()
        .zip(&to_write)
        .filter(|(_, held)| held.contains(&false))
        .map(|(p, _)| *p)
        .collect();
    ctx.say(format!(
        "{} images, {} pairs: {} already written, {} to match",
        names.len(),
        pairs.len(),
        pairs.len() - todo.len(),
        todo.len()
    ));
    let settings = settings(ctx, &args.run, unicorrn_pipeline::VOXEL_SIZE)?;
    let user = args.queries.as_deref().map(pixel_queries).transpose()?;
    let mode = args.refine.mode(args.mode, args.cycle_radius);
    let queries = match (user, args.mode) {
        (Some(q), _) => Queries::Pixels(q),
        (None, _) if args.refine.keypoints.is_some() => Queries::Keypoints {
            cell: args.refine.keypoint_cell,
            count: args
                .refine
                .keypoints
                .unwrap_or(unicorrn_pipeline::KEYPOINT_COUNT),
            seed: args.run.seed,
        },
        (None, MatchMode::Cycle) => Queries::NetworkGrid {
            step: args.grid_step.unwrap_or(CYCLE_GRID_STEP),
        },
        (None, _) => Queries::PixelGrid {
            step: args.grid_step.unwrap_or(PIXEL_GRID_STEP),
        },
    };
    let mut jsonl_out: Box<dyn std::io::Write> = match &args.output {
        Some(path) => Box::new(
            OpenOptions::new()
                .create(true)
                .append(true)
                .open(path)
                .map_err(|e| CliError::new(format!("--output {}: {e}", path.display())))?,
        ),
        None if args.database.is_none() && args.hloc.is_none() => Box::new(std::io::stdout()),
        None => Box::new(std::io::sink()),
    };
    if todo.is_empty() {
        return Ok(());
    }
    let m = load(&args.run.model, ctx.verbosity, false)?;
    let ransac = RansacOptions::new(args.threshold).with_seed(args.run.seed);
    let mut sizes: BTreeMap<usize, (usize, usize)> = BTreeMap::new();
    let load_image = |i: usize| {
        let image = read_image(&args.images.join(&names[i])).map_err(|e| e.to_string())?;
        sizes.insert(i, (image.width, image.height));
        Ok(image)
    };
    let options = PairOptions {
        queries,
        mode,
        settings,
        budget_bytes: args.cache_mib.saturating_mul(1 << 20),
    };
    let bar = progress_bar(todo.len() as u64, ctx.verbosity);
    let started = Instant::now();
    let mut matcher = match_pairs(&m.model, load_image, todo.clone(), options);
    let mut records = Vec::new();
    let mut failed = 0usize;
    for result in matcher.by_ref() {
        bar.inc(1);
        let PairMatches {
            pair,
            matches,
            encoded,
        } = match result {
            Ok(p) => p,
            Err(e) => {
                failed += 1;
                bar.suspend(|| eprintln!("warning: {e}"));
                continue;
            }
        };
        let set = match args.min_confidence {
            Some(c) => matches.with_min_confidence(Some(c)),
            None => matches,
        };
        let (geometry, unverified) = match verify(&set, how, args.camera.as_ref(), &ransac) {
            Ok(g) => (g, None),
            Err(why) => (None, Some(why)),
        };
        let record = PairRecord {
            pair,
            set,
            geometry,
            unverified,
            encoded,
        };
        let held = outputs.holds(&names[pair.0], &names[pair.1]);
        if !held[2] {
            let line = serde_json::to_string(&record_json(&record, &names)?)
                .map_err(|e| CliError::new(e.to_string()))?;
            writeln!(jsonl_out, "{line}")
                .and_then(|()| jsonl_out.flush())
                .map_err(|e| CliError::new(format!("--output: {e}")))?;
        }
        records.push(record);
    }
    bar.finish_and_clear();
    let elapsed = started.elapsed();
    let stats = matcher.stats();
    drop(matcher);
    write_sfm(args, &names, &sizes, &records, &outputs)?;
    ctx.say(summary(records.len(), failed, elapsed, stats));
    if failed > 0 && records.is_empty() {
        return Err(CliError::new(format!("all {failed} pairs failed")));
    }
    Ok(())
}

fn summary(
    done: usize,
    failed: usize,
    elapsed: Duration,
    stats: unicorrn_pipeline::PairStats,
) -> String {
    let seconds = elapsed.as_secs_f64();
    format!(
        "matched {done} pairs in {seconds:.1} s ({:.2} pairs/s){}; {} image encodings, {} reused",
        done as f64 / seconds.max(1e-9),
        if failed > 0 {
            format!(", {failed} failed")
        } else {
            String::new()
        },
        stats.encodings,
        stats.reused,
    )
}

fn progress_bar(len: u64, verbosity: Verbosity) -> ProgressBar {
    let visible =
        verbosity == Verbosity::Normal && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let target = if visible {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    };
    let bar = ProgressBar::with_draw_target(Some(len), target);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} pairs {per_sec} ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// The keypoint set of every image, from what an earlier run wrote (the database first,
/// then `features.h5`).
fn keypoint_sets(
    names: &[String],
    radius: f64,
    db: Option<&ColmapDatabase>,
    features: Option<&HlocFeatures>,
) -> Result<Vec<KeypointSet>, CliError> {
    let in_features: HashSet<String> = match features {
        Some(f) => f.image_names().map_err(sfm)?.into_iter().collect(),
        None => HashSet::new(),
    };
    names
        .iter()
        .map(|name| {
            let earlier = match (
                db.and_then(|d| d.image_id(name).map(|id| (d, id))),
                features,
            ) {
                (Some((d, id)), _) => d.keypoints(id).map_err(sfm)?,
                (None, Some(f)) if in_features.contains(name) => f.keypoints(name).map_err(sfm)?,
                _ => Vec::new(),
            };
            KeypointSet::from_points(radius, &earlier).map_err(sfm)
        })
        .collect()
}

/// A pair's matches as keypoint indices, one-to-one, and its inliers among them.
struct KeypointMatches {
    matches: Vec<[u32; 2]>,
    scores: Vec<f32>,
    inliers: Vec<[u32; 2]>,
}

fn keypoint_matches(
    record: &PairRecord,
    sets: &mut [KeypointSet],
) -> Result<KeypointMatches, CliError> {
    let (i, j) = record.pair;
    let (q, m) = (pixels(&record.set.queries), pixels(&record.set.matches));
    let mut all = Vec::with_capacity(q.len());
    for (a, b) in q.iter().zip(m) {
        all.push([
            sets[i].insert(*a).map_err(sfm)?,
            sets[j].insert(*b).map_err(sfm)?,
        ]);
    }
    let kept = one_to_one(&all, &record.set.confidence).map_err(sfm)?;
    let inlier: HashSet<usize> = record
        .geometry
        .as_ref()
        .map(|g| g.inliers.iter().copied().collect())
        .unwrap_or_default();
    Ok(KeypointMatches {
        matches: kept.iter().map(|&k| all[k]).collect(),
        scores: kept.iter().map(|&k| record.set.confidence[k]).collect(),
        inliers: kept
            .iter()
            .filter(|k| inlier.contains(k))
            .map(|&k| all[k])
            .collect(),
    })
}

/// Writes the database and the hloc files: keypoints of every image, then each pair.
fn write_sfm(
    args: &MatchPairsArgs,
    names: &[String],
    sizes: &BTreeMap<usize, (usize, usize)>,
    records: &[PairRecord],
    outputs: &Outputs,
) -> Result<(), CliError> {
    if args.database.is_none() && args.hloc.is_none() {
        return Ok(());
    }
    let mut db = match &args.database {
        Some(path) if path.exists() => Some(ColmapDatabase::open_existing(path).map_err(sfm)?),
        Some(path) => Some(ColmapDatabase::create(path).map_err(sfm)?),
        None => None,
    };
    let (mut features, mut matches) = match &args.hloc {
        Some(dir) => {
            std::fs::create_dir_all(dir)
                .map_err(|e| CliError::new(format!("--hloc {}: {e}", dir.display())))?;
            let (f, m) = (dir.join("features.h5"), dir.join("matches.h5"));
            let features = if f.exists() {
                HlocFeatures::open_existing(&f)
            } else {
                HlocFeatures::create(&f)
            }
            .map_err(sfm)?;
            let matches = if m.exists() {
                HlocMatches::open_existing(&m)
            } else {
                HlocMatches::create(&m)
            }
            .map_err(sfm)?;
            (Some(features), Some(matches))
        }
        None => (None, None),
    };
    let mut sets = keypoint_sets(names, args.merge_radius, db.as_ref(), features.as_ref())?;
    let per_pair: Vec<KeypointMatches> = records
        .iter()
        .map(|r| keypoint_matches(r, &mut sets))
        .collect::<Result<_, _>>()?;
    let used: Vec<usize> = sizes.keys().copied().collect();
    if let Some(db) = db.as_mut() {
        let mut cameras: HashMap<(usize, usize), u32> = HashMap::new();
        for &i in &used {
            let id = match db.image_id(&names[i]) {
                Some(id) => id,
                None => {
                    let (w, h) = sizes[&i];
                    let camera = match cameras.get(&(w, h)) {
                        Some(&c) => c,
                        None => {
                            let camera = match &args.camera {
                                Some(k) => {
                                    Camera::pinhole(w as u64, h as u64, k.fx, k.fy, k.cx, k.cy)
                                }
                                None => Camera::simple_radial_default(w as u64, h as u64),
                            };
                            let c = db.add_camera(&camera).map_err(sfm)?;
                            cameras.insert((w, h), c);
                            c
                        }
                    };
                    db.add_image(&names[i], camera).map_err(sfm)?
                }
            };
            db.set_keypoints(id, sets[i].points()).map_err(sfm)?;
        }
        for (record, kp) in records.iter().zip(&per_pair) {
            let (a, b) = (&names[record.pair.0], &names[record.pair.1]);
            if outputs.holds(a, b)[0] {
                continue;
            }
            let ids = (db.image_id(a), db.image_id(b));
            let (Some(ia), Some(ib)) = ids else {
                return Err(CliError::new(format!(
                    "database: pair {a} ↔ {b} has no image row"
                )));
            };
            db.add_matches(ia, ib, &kp.matches).map_err(sfm)?;
            if let Some(g) = &record.geometry {
                let geometry = TwoViewGeometry {
                    config: g.config,
                    inlier_matches: kp.inliers.clone(),
                    f: Some(rows(g.f)),
                    e: g.e.map(rows),
                    h: None,
                    cam2_from_cam1: g.pose,
                };
                db.add_two_view_geometry(ia, ib, &geometry).map_err(sfm)?;
            }
        }
    }
    if let (Some(features), Some(matches)) = (features.as_mut(), matches.as_mut()) {
        for &i in &used {
            let (w, h) = sizes[&i];
            features
                .write_image(&names[i], sets[i].points(), (w as u64, h as u64))
                .map_err(sfm)?;
        }
        for (record, kp) in records.iter().zip(&per_pair) {
            let (a, b) = (&names[record.pair.0], &names[record.pair.1]);
            if outputs.holds(a, b)[1] {
                continue;
            }
            matches
                .write_pair(a, b, &kp.matches, &kp.scores, sets[record.pair.0].len())
                .map_err(sfm)?;
        }
    }
    if let Some(db) = db {
        db.finish().map_err(sfm)?;
    }
    if let Some(f) = features {
        f.finish().map_err(sfm)?;
    }
    if let Some(m) = matches {
        m.finish().map_err(sfm)?;
    }
    Ok(())
}
