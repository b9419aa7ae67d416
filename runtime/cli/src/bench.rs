//! `unicorrn bench`: the LARGE stage-2 model timed on this machine, with random weights of the
//! official shapes and the reference timing's inputs (two 512×384 images, 5000 queries,
//! clouds of 20 000 points on about 9 800 voxels), so no download is needed.
//!
//! Per direction it reports the median wall seconds over `--reps` forwards, the seconds of
//! each stage (of the median forward), the GFLOP/s the dense GEMMs reached (calls on all
//! threads, wall clock) and the attention tiles' per-thread GFLOP/s, and the peak RSS of
//! that direction. `--json` prints one document whose fields are listed in the README.

use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use serde_json::{Value, json};
use unicorrn_model::bench::{BenchInputs, Direction, random_large_model};
use unicorrn_model::{ForwardOptions, STAGE_NAMES, Stage, StageTimes};
use unicorrn_tensor::{Par, counters};

use crate::CliError;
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
    /// Arithmetic: `f32` (exact, the parity path).
    #[arg(long, value_enum, default_value_t = Precision::F32)]
    pub precision: Precision,
    /// Print one JSON document on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Seed of the random weights.
    #[arg(long, value_name = "N", default_value_t = 7)]
    pub seed: u64,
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

/// `--precision`.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// Exact f32, as the reference.
    F32,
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
    gemm: counters::GemmCounters,
    peak_rss_mib: Option<f64>,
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
            "peak_rss_mib": self.peak_rss_mib,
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
/// [`CliError`] for `--reps 0` (usage) or a failed forward.
pub fn run(ctx: &Context, args: &BenchArgs) -> Result<(), CliError> {
    if args.reps == 0 {
        return Err(CliError::usage("--reps must be at least 1"));
    }
    let Precision::F32 = args.precision;
    let t = Instant::now();
    ctx.say("building the LARGE stage-2 model with random weights (600 M parameters)…");
    let model = random_large_model(args.seed)
        .map_err(|e| CliError::new(format!("cannot build the LARGE model: {e}")))?;
    let inputs =
        BenchInputs::new().map_err(|e| CliError::new(format!("cannot build the inputs: {e}")))?;
    ctx.say(format!(
        "built in {:.1} s; {} thread(s), {} rep(s), f32; clouds of {} points on {:?} voxels",
        t.elapsed().as_secs_f64(),
        ctx.threads,
        args.reps,
        unicorrn_model::bench::CLOUD_POINTS,
        inputs.cloud_voxels(),
    ));
    let options = ForwardOptions {
        par: Par::threads(ctx.threads),
        ..ForwardOptions::default()
    };
    let mut reports = Vec::new();
    for direction in args.directions() {
        reset_peak_rss();
        let (src, tgt, queries) = inputs.direction(direction);
        let mut runs: Vec<(f64, StageTimes, counters::GemmCounters, f64)> = Vec::new();
        for rep in 0..args.reps {
            let name = direction.name();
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
            runs.push((seconds, stages, gemm, cpu));
        }
        let mut order: Vec<usize> = (0..runs.len()).collect();
        order.sort_by(|&a, &b| runs[a].0.total_cmp(&runs[b].0));
        let (_, stages, gemm, _) = runs[order[order.len() / 2]];
        reports.push(DirectionReport {
            direction,
            seconds: runs.iter().map(|r| r.0).collect(),
            cpu_seconds: runs.iter().map(|r| r.3).collect(),
            stages,
            gemm,
            peak_rss_mib: peak_rss_mib(),
        });
    }
    if args.json {
        let doc = json!({
            "threads": ctx.threads,
            "precision": "f32",
            "reps": args.reps,
            "seed": args.seed,
            "queries": unicorrn_model::bench::QUERIES,
            "image": [unicorrn_model::bench::IMAGE_WIDTH, unicorrn_model::bench::IMAGE_HEIGHT],
            "cloud_points": unicorrn_model::bench::CLOUD_POINTS,
            "cloud_voxels": inputs.cloud_voxels(),
            "directions": reports.iter().map(DirectionReport::json).collect::<Vec<_>>(),
        });
        let text = serde_json::to_string_pretty(&doc)
            .map_err(|e| CliError::new(format!("cannot write the JSON: {e}")))?;
        println!("{text}");
    } else {
        print_table(&reports, ctx.threads);
    }
    Ok(())
}

impl BenchArgs {
    fn directions(&self) -> Vec<Direction> {
        self.direction.directions()
    }
}

fn print_table(reports: &[DirectionReport], threads: usize) {
    println!("LARGE stage-2, f32, {threads} thread(s); seconds (median forward)");
    let header: Vec<String> = STAGE_NAMES.iter().map(|n| format!("{n:>16}")).collect();
    println!(
        "{:>9} {:>8} {:>8} {} {:>10} {:>12} {:>9}",
        "direction",
        "total",
        "CPU s",
        header.join(""),
        "GEMM GF/s",
        "tile GF/s/t",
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
            "{:>9} {:>8.2} {:>8.2} {} {:>10.0} {:>12.0} {:>9}",
            r.direction.name(),
            r.median(),
            median(&r.cpu_seconds),
            stages.join(""),
            r.gemm.parallel_gflops(),
            r.gemm.single_gflops(),
            r.peak_rss_mib.map_or("?".into(), |m| format!("{m:.0}")),
        );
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
