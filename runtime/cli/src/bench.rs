//! `unicorrn bench`: the LARGE stage-2 model timed on this machine, with random weights of the
//! official shapes and the reference timing's inputs (two 512×384 images, 5000 queries,
//! clouds of 20 000 points on about 9 800 voxels), so no download is needed.
//!
//! Per direction it reports the median wall seconds over `--reps` forwards, the seconds of
//! each stage (of the median forward), the GFLOP/s the dense GEMMs reached (calls on all
//! threads, wall clock) and the attention tiles' per-thread GFLOP/s, and the peak RSS of
//! that direction. The reps of a direction share the model's workspace (the first grows
//! it, the others reuse it, as request after request of a server); each direction starts
//! from an empty one. `--json` prints one document whose fields are listed in the README.
//!
//! `--precision bf16` times the model with bf16 Linear layers and sparse convolutions
//! (packed once at load; the backend is the fastest the CPU has, or
//! `UNICORRN_BF16_BACKEND`). With `--compare-f32`, once the bf16 model is timed (its
//! outputs kept, the model dropped: two LARGE models at once would double the memory), the
//! f32 model is built on the same random weights and run once per direction on the same
//! inputs, and each direction reports the bf16 error against it: max and mean distance of
//! the matches (pixels of the 512×384 network image for an image target, normalised units
//! of the target cloud's frame for a cloud target) and max and mean |Δ info|. The f32 run
//! comes second so that the timed run's peak RSS is its own (freed memory is not always
//! returned to the system).
//!
//! JSON fields added by bf16 (besides `"precision": "bf16"`): `bf16_backend` (`amx`,
//! `avx512bf16`, `avx2`, `portable`), `build_seconds` and `build_peak_rss_mib` (the load's own
//! peak); per direction `bf16_gemm` (`gflops`, `seconds`, `gflop` of the bf16 products;
//! the `gemm` block then counts only the f32 products left, the attention) and, with
//! `--compare-f32`, `vs_f32`: `unit` (`"px"` or `"normalised"`), `corr_max`, `corr_mean`,
//! `info_abs_max`, `info_abs_mean`, `queries`.

use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use serde_json::{Value, json};
use unicorrn_model::Par;
use unicorrn_model::bench::counters;
use unicorrn_model::bench::{BenchInputs, Direction, random_large_model_with};
use unicorrn_model::{
    Correspondences, ForwardOptions, LoadOptions, Precision, STAGE_NAMES, Stage, StageTimes,
    UniCorrn,
};

use crate::CliError;
use crate::model::PrecisionArg;
use crate::run::Context;

/// `unicorrn bench`.
#[derive(Args, Debug, Clone)]
pub struct BenchArgs {
    /// Which direction to time.
    #[arg(long, value_enum, default_value_t = BenchDirection::All)]
    pub direction: BenchDirection,
    /// Timed forwards per direction (the median is reported).
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub reps: usize,
    /// Arithmetic of the Linear layers: `f32` (exact, the parity path) or `bf16`.
    #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
    pub precision: PrecisionArg,
    /// With `--precision bf16`: also run the f32 model on the same weights and inputs
    /// (after the timed runs, one forward per direction) and report the bf16 error
    /// against it.
    #[arg(long)]
    pub compare_f32: bool,
    /// Print one JSON document on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Seed of the random weights.
    #[arg(long, value_name = "N", default_value_t = 7)]
    pub seed: u64,
    /// Instead of the directions: what keeping encodings saves, a 10-frame sequence with
    /// each frame matched to the next 3, and ten keyframes against one map cloud over an
    /// in-process server, each with and without the cache.
    #[arg(long, conflicts_with_all = ["direction", "compare_f32"])]
    pub many_pairs: bool,
}

/// `--direction`.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum BenchDirection {
    /// Image to image.
    Img2img,
    /// Image to point cloud.
    Img2pcd,
    /// Point cloud to point cloud.
    Pcd2pcd,
    /// All three, in that order.
    All,
}

impl BenchDirection {
    fn directions(self) -> Vec<Direction> {
        match self {
            Self::Img2img => vec![Direction::Img2Img],
            Self::Img2pcd => vec![Direction::Img2Pcd],
            Self::Pcd2pcd => vec![Direction::Pcd2Pcd],
            Self::All => Direction::ALL.to_vec(),
        }
    }
}

/// One direction's figures.
struct DirectionReport {
    direction: Direction,
    seconds: Vec<f64>,
    /// CPU seconds of each forward, summed over threads.
    cpu_seconds: Vec<f64>,
    stages: StageTimes,
    /// Every dense product's counts: the f32 GEMMs and the bf16 Linear layers.
    gemm: counters::GemmCounters,
    peak_rss_mib: Option<f64>,
    /// With `--compare-f32`: the error against the f32 forward.
    vs_f32: Option<Deviation>,
}

/// The error of one forward against another on the same queries.
#[derive(Clone, Copy, Debug)]
struct Deviation {
    /// The matches are network-image pixels (`true`) or normalised cloud units.
    pixels: bool,
    corr_max: f64,
    corr_mean: f64,
    info_max: f64,
    info_mean: f64,
    queries: usize,
}

impl Deviation {
    /// `got` against `reference`; an image target's normalised `(x/W, y/H)` is measured in
    /// pixels of the `image` (width, height) network image. Non-finite values count as an
    /// infinite error (JSON `null`).
    fn between(
        got: &Correspondences,
        reference: &Correspondences,
        image: [usize; 2],
    ) -> Result<Self, CliError> {
        let (q, cols) = (reference.corr.rows(), reference.corr.cols());
        if got.corr.rows() != q || got.corr.cols() != cols || got.info.len() != reference.info.len()
        {
            return Err(CliError::new(format!(
                "the bf16 forward gave {}×{} matches, the f32 one {q}×{cols}",
                got.corr.rows(),
                got.corr.cols()
            )));
        }
        let pixels = cols == 2;
        let scale = if pixels {
            [image[0] as f64, image[1] as f64, 1.0]
        } else {
            [1.0; 3]
        };
        let distances: Vec<f64> = (0..q)
            .map(|i| {
                let (a, b) = (got.corr.row(i), reference.corr.row(i));
                let d2: f64 = a
                    .iter()
                    .zip(b)
                    .zip(scale)
                    .map(|((&x, &y), s)| ((f64::from(x) - f64::from(y)) * s).powi(2))
                    .sum();
                nan_to_inf(d2.sqrt())
            })
            .collect();
        let info: Vec<f64> = got
            .info
            .iter()
            .zip(&reference.info)
            .map(|(&a, &b)| nan_to_inf((f64::from(a) - f64::from(b)).abs()))
            .collect();
        let (corr_max, corr_mean) = max_mean(&distances);
        let (info_max, info_mean) = max_mean(&info);
        Ok(Self {
            pixels,
            corr_max,
            corr_mean,
            info_max,
            info_mean,
            queries: q,
        })
    }

    fn unit(&self) -> &'static str {
        if self.pixels { "px" } else { "normalised" }
    }

    fn json(&self) -> Value {
        json!({
            "unit": self.unit(),
            "corr_max": finite(self.corr_max),
            "corr_mean": finite(self.corr_mean),
            "info_abs_max": finite(self.info_max),
            "info_abs_mean": finite(self.info_mean),
            "queries": self.queries,
        })
    }
}

fn nan_to_inf(x: f64) -> f64 {
    if x.is_nan() { f64::INFINITY } else { x }
}

fn max_mean(values: &[f64]) -> (f64, f64) {
    let max = values.iter().copied().fold(0.0, f64::max);
    let mean = values.iter().sum::<f64>() / values.len().max(1) as f64;
    (max, mean)
}

impl DirectionReport {
    fn median(&self) -> f64 {
        median(&self.seconds)
    }

    fn json(&self) -> Value {
        let stages: serde_json::Map<String, Value> = STAGE_NAMES
            .iter()
            .zip(self.stages.as_array())
            .map(|(n, t)| ((*n).to_owned(), json!(t.as_secs_f64())))
            .collect();
        json!({
            "direction": self.direction.name(),
            "median_seconds": self.median(),
            "seconds": self.seconds,
            "median_cpu_seconds": median(&self.cpu_seconds),
            "cpu_seconds": self.cpu_seconds,
            "stage_seconds": stages,
            "gemm": {
                "gflops": finite(self.gemm.parallel_gflops()),
                "seconds": self.gemm.parallel_seconds,
                "gflop": self.gemm.parallel_flops / 1e9,
                "tile_gflops_per_thread": finite(self.gemm.single_gflops()),
                "tile_gflop": self.gemm.single_flops / 1e9,
            },
            "bf16_gemm": {
                "gflops": finite(self.gemm.bf16_gflops()),
                "seconds": self.gemm.bf16_seconds,
                "gflop": self.gemm.bf16_flops / 1e9,
            },
            "sparse_conv": {
                "gflops": finite(self.gemm.sparse_conv_gflops()),
                "seconds": self.gemm.sparse_conv_seconds,
                "gflop": self.gemm.sparse_conv_flops / 1e9,
            },
            "peak_rss_mib": self.peak_rss_mib,
            "vs_f32": self.vs_f32.map(|d| d.json()),
        })
    }
}

fn median(values: &[f64]) -> f64 {
    let mut s = values.to_vec();
    s.sort_by(f64::total_cmp);
    s.get(s.len() / 2).copied().unwrap_or(f64::NAN)
}

/// CPU seconds this process's threads have run, from `/proc/self/task/*/schedstat`
/// (nanoseconds; rayon's workers live as long as the process). On a shared machine this,
/// divided by the threads, is the better estimate of an idle machine's wall time. Zero off
/// Linux.
fn cpu_seconds() -> f64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0.0;
    };
    let nanos: u64 = tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum();
    nanos as f64 * 1e-9
}

fn finite(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// Runs `unicorrn bench`.
///
/// # Errors
/// [`CliError`] for `--reps 0` or `--compare-f32` without bf16 (usage), a bf16 backend
/// this CPU lacks, or a failed forward.
pub fn run(ctx: &Context, args: &BenchArgs) -> Result<(), CliError> {
    if args.reps == 0 {
        return Err(CliError::usage("--reps must be at least 1"));
    }
    let precision = args.precision.precision();
    if args.compare_f32 && precision != Precision::Bf16 {
        return Err(CliError::usage(
            "--compare-f32 compares a bf16 run with f32: add --precision bf16",
        ));
    }
    if args.many_pairs {
        let load = LoadOptions::with_precision(precision);
        return crate::bench_pairs::run(ctx, args.json, args.seed, &load);
    }
    let inputs =
        BenchInputs::new().map_err(|e| CliError::new(format!("cannot build the inputs: {e}")))?;
    let options = ForwardOptions {
        par: Par::threads(ctx.threads),
        ..ForwardOptions::default()
    };
    let directions = args.directions();
    reset_peak_rss();
    let t = Instant::now();
    ctx.say(format!(
        "building the LARGE stage-2 model with random weights (600 M parameters), {precision}…"
    ));
    let model = build(args.seed, precision)?;
    let build_seconds = t.elapsed().as_secs_f64();
    let build_peak = peak_rss_mib();
    let arithmetic = arithmetic(&model);
    ctx.say(format!(
        "built in {build_seconds:.1} s (peak {} MiB); {} thread(s), {} rep(s), {arithmetic}; \
         clouds of {} points on {:?} voxels",
        build_peak.map_or("?".into(), |m| format!("{m:.0}")),
        ctx.threads,
        args.reps,
        unicorrn_model::bench::CLOUD_POINTS,
        inputs.cloud_voxels(),
    ));
    let mut reports = Vec::new();
    // The first forward of each direction, for --compare-f32.
    let mut outputs = Vec::new();
    for &direction in &directions {
        // Each direction starts from an empty workspace, which its reps then reuse (as a
        // server does), so that its peak RSS is its own and not the union of the working
        // memory of every direction before it.
        model.release_workspace();
        reset_peak_rss();
        let (src, tgt, queries) = inputs.direction(direction);
        let name = direction.name();
        let mut runs: Vec<Run> = Vec::new();
        for rep in 0..args.reps {
            let mut progress = |stage: Stage, took: Duration| {
                ctx.say(format!(
                    "  {name} {}/{}: {} {:.2} s",
                    rep + 1,
                    args.reps,
                    stage.name(),
                    took.as_secs_f64()
                ));
            };
            counters::start();
            let cpu_start = cpu_seconds();
            let start = Instant::now();
            let (out, stages) = model
                .forward_timed(src, tgt, queries.as_ref(), &options, Some(&mut progress))
                .map_err(|e| CliError::new(format!("{name} forward failed: {e}")))?;
            let seconds = start.elapsed().as_secs_f64();
            let cpu = cpu_seconds() - cpu_start;
            let gemm = counters::take();
            if out.info.iter().any(|v| !v.is_finite()) {
                return Err(CliError::new(format!(
                    "{name}: the forward gave non-finite confidences"
                )));
            }
            ctx.say(format!(
                "  {name} {}/{}: {seconds:.2} s ({cpu:.2} CPU s)",
                rep + 1,
                args.reps
            ));
            if args.compare_f32 && rep == 0 {
                outputs.push(out);
            }
            runs.push(Run {
                seconds,
                stages,
                gemm,
                cpu,
            });
        }
        let mut order: Vec<usize> = (0..runs.len()).collect();
        order.sort_by(|&a, &b| runs[a].seconds.total_cmp(&runs[b].seconds));
        let middle = &runs[order[order.len() / 2]];
        reports.push(DirectionReport {
            direction,
            seconds: runs.iter().map(|r| r.seconds).collect(),
            cpu_seconds: runs.iter().map(|r| r.cpu).collect(),
            stages: middle.stages,
            gemm: middle.gemm,
            peak_rss_mib: peak_rss_mib(),
            vs_f32: None,
        });
    }
    let backend = model.bf16_backend();
    if args.compare_f32 {
        drop(model);
        let reference = f32_reference(ctx, args.seed, &inputs, &directions, &options)?;
        for ((report, got), want) in reports.iter_mut().zip(&outputs).zip(&reference) {
            report.vs_f32 = Some(Deviation::between(got, want, image_size())?);
        }
    }
    if args.json {
        let doc = json!({
            "threads": ctx.threads,
            "precision": precision.name(),
            "bf16_backend": backend.map(|b| b.name()),
            "reps": args.reps,
            "seed": args.seed,
            "queries": unicorrn_model::bench::QUERIES,
            "image": image_size(),
            "cloud_points": unicorrn_model::bench::CLOUD_POINTS,
            "cloud_voxels": inputs.cloud_voxels(),
            "build_seconds": build_seconds,
            "build_peak_rss_mib": build_peak,
            "directions": reports.iter().map(DirectionReport::json).collect::<Vec<_>>(),
        });
        let text = serde_json::to_string_pretty(&doc)
            .map_err(|e| CliError::new(format!("cannot write the JSON: {e}")))?;
        println!("{text}");
    } else {
        print_table(&reports, ctx.threads, &arithmetic);
    }
    Ok(())
}

/// One timed forward's figures.
struct Run {
    seconds: f64,
    stages: StageTimes,
    /// Every dense product's counts: the f32 GEMMs and the bf16 Linear layers.
    gemm: counters::GemmCounters,
    cpu: f64,
}

/// The network image size `[width, height]` of the timing inputs.
fn image_size() -> [usize; 2] {
    [
        unicorrn_model::bench::IMAGE_WIDTH,
        unicorrn_model::bench::IMAGE_HEIGHT,
    ]
}

fn build(seed: u64, precision: Precision) -> Result<UniCorrn, CliError> {
    random_large_model_with(seed, &LoadOptions::with_precision(precision))
        .map_err(|e| CliError::new(format!("cannot build the LARGE model: {e}")))
}

/// `f32` or `bf16 (amx)`.
fn arithmetic(model: &UniCorrn) -> String {
    match model.bf16_backend() {
        Some(b) => format!("bf16 ({b})"),
        None => "f32".to_owned(),
    }
}

/// The f32 model's output for each direction, computed on the same weights and inputs (the
/// model is dropped before this returns).
fn f32_reference(
    ctx: &Context,
    seed: u64,
    inputs: &BenchInputs,
    directions: &[Direction],
    options: &ForwardOptions,
) -> Result<Vec<Correspondences>, CliError> {
    let t = Instant::now();
    ctx.say("building the f32 model on the same weights and running it, for --compare-f32…");
    let model = build(seed, Precision::F32)?;
    let outputs = directions
        .iter()
        .map(|&direction| {
            let (src, tgt, queries) = inputs.direction(direction);
            let start = Instant::now();
            let (out, _) = model
                .forward_timed(src, tgt, queries.as_ref(), options, None)
                .map_err(|e| {
                    CliError::new(format!("{} f32 forward failed: {e}", direction.name()))
                })?;
            ctx.say(format!(
                "  {} f32: {:.2} s",
                direction.name(),
                start.elapsed().as_secs_f64()
            ));
            Ok(out)
        })
        .collect::<Result<Vec<_>, CliError>>()?;
    ctx.say(format!(
        "f32 reference done in {:.1} s",
        t.elapsed().as_secs_f64()
    ));
    Ok(outputs)
}

impl BenchArgs {
    fn directions(&self) -> Vec<Direction> {
        self.direction.directions()
    }
}

fn print_table(reports: &[DirectionReport], threads: usize, arithmetic: &str) {
    println!("LARGE stage-2, {arithmetic}, {threads} thread(s); seconds (median forward)");
    let header: Vec<String> = STAGE_NAMES.iter().map(|n| format!("{n:>16}")).collect();
    println!(
        "{:>9} {:>8} {:>8} {} {:>10} {:>12} {:>10} {:>12} {:>9}",
        "direction",
        "total",
        "CPU s",
        header.join(""),
        "GEMM GF/s",
        "tile GF/s/t",
        "bf16 GF/s",
        "spconv GF/s",
        "peak MiB"
    );
    for r in reports {
        let stages: Vec<String> = r
            .stages
            .as_array()
            .iter()
            .map(|t| format!("{:>16.2}", t.as_secs_f64()))
            .collect();
        println!(
            "{:>9} {:>8.2} {:>8.2} {} {:>10.0} {:>12.0} {:>10.0} {:>12.0} {:>9}",
            r.direction.name(),
            r.median(),
            median(&r.cpu_seconds),
            stages.join(""),
            r.gemm.parallel_gflops(),
            r.gemm.single_gflops(),
            r.gemm.bf16_gflops(),
            r.gemm.sparse_conv_gflops(),
            r.peak_rss_mib.map_or("?".into(), |m| format!("{m:.0}")),
        );
    }
    if reports.iter().any(|r| r.vs_f32.is_some()) {
        println!("error against the f32 forward (same weights and inputs)");
        println!(
            "{:>9} {:>11} {:>11} {:>11} {:>13} {:>14}",
            "direction", "unit", "max", "mean", "max |Δ info|", "mean |Δ info|"
        );
        for r in reports {
            if let Some(d) = &r.vs_f32 {
                println!(
                    "{:>9} {:>11} {:>11.4} {:>11.4} {:>13.4} {:>14.4}",
                    r.direction.name(),
                    d.unit(),
                    d.corr_max,
                    d.corr_mean,
                    d.info_max,
                    d.info_mean
                );
            }
        }
    }
}

/// Peak resident set size since the last reset (`VmHWM`), in MiB; `None` off Linux.
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(kb / 1024.0)
}

/// Resets `VmHWM` to the current RSS (Linux: `5` into `clear_refs`), so each direction
/// reports its own peak; where that is not allowed the peak is the process's so far.
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}
