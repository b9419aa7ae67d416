//! `unicorrn bench --many-pairs`: what keeping encodings saves on the LARGE model (random
//! weights), in the two workloads of the many-pairs issue:
//!
//! 1. **A sequence**: ten 640 × 480 frames, each matched with the next three
//!    (`match-pairs --sequential 3`: 24 pairs, the official 32 px grid, coarse) through
//!    [`match_pairs`], once keeping every encoding and once keeping none.
//! 2. **A map against keyframes, served**: an in-process server (the model handler, its
//!    feature cache) and a client sending ten keyframes against one map cloud (img2pcd,
//!    32 px grid), once untagged and once with frame ids, so that the map is encoded once.
//!
//! Both report wall seconds with and without the cache, in one run, and check that the
//! answers are the same.

use std::time::{Duration, Instant};

use serde_json::{Value, json};
use unicorrn_model::bench::random_large_model_with;
use unicorrn_model::{LoadOptions, RgbImage, UniCorrn};
use unicorrn_pipeline::{
    MatchSet, Mode, PIXEL_GRID_STEP, PairOptions, PairPlan, Queries, Settings, match_pairs,
};
use unicorrn_serve::{
    Client, FrameIds, Image, Input, ModelHandler, QuerySpec, Server, ServerConfig,
};

use crate::CliError;
use crate::run::Context;

const FRAMES: usize = 10;
const NEXT: usize = 3;
const WIDTH: usize = 640;
const HEIGHT: usize = 480;
const MAP_POINTS: usize = 20_000;

/// Frame `k`: deterministic noise (the model's cost does not depend on the content).
fn frame(k: usize) -> RgbImage {
    let data = (0..WIDTH * HEIGHT * 3)
        .map(|i| {
            ((i as u32)
                .wrapping_mul(2_654_435_761)
                .wrapping_add(k as u32 * 977)
                >> 24) as u8
        })
        .collect();
    RgbImage {
        width: WIDTH,
        height: HEIGHT,
        data,
    }
}

/// A map: points on a unit sphere's surface, in metres.
fn map_cloud() -> Vec<[f32; 3]> {
    (0..MAP_POINTS)
        .map(|i| {
            let t = i as f64 + 0.5;
            let z = 1.0 - 2.0 * t / MAP_POINTS as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = t * core::f64::consts::PI * (3.0 - 5f64.sqrt());
            [(r * phi.cos()) as f32, (r * phi.sin()) as f32, z as f32]
        })
        .collect()
}

fn bits(set: &MatchSet) -> String {
    format!("{set:?}")
}

/// Runs both workloads and prints the figures.
///
/// # Errors
/// [`CliError`] when the model cannot be built, a pair or request fails, or the cached
/// answers differ from the uncached ones.
pub(crate) fn run(
    ctx: &Context,
    json_out: bool,
    seed: u64,
    load: &LoadOptions,
) -> Result<(), CliError> {
    ctx.say("building the LARGE stage-2 model with random weights…");
    let model = random_large_model_with(seed, load).map_err(|e| CliError::new(e.to_string()))?;
    let frames: Vec<RgbImage> = (0..FRAMES).map(frame).collect();
    let sequence = sequence(ctx, &model, &frames)?;
    let served = served(ctx, model, &frames)?;
    let doc = json!({
        "threads": ctx.threads,
        "sequence": sequence,
        "served": served,
    });
    if json_out {
        println!("{doc:#}");
    }
    // The server thread waits for requests until the process ends.
    std::process::exit(0);
}

fn sequence(ctx: &Context, model: &UniCorrn, frames: &[RgbImage]) -> Result<Value, CliError> {
    let pairs = PairPlan::Sequential(NEXT)
        .pairs(frames.len())
        .map_err(|e| CliError::new(e.to_string()))?;
    let settings = Settings {
        threads: ctx.threads,
        ..Settings::default()
    };
    let options = |budget_bytes| PairOptions {
        queries: Queries::PixelGrid {
            step: PIXEL_GRID_STEP,
        },
        mode: Mode::Coarse,
        settings,
        budget_bytes,
    };
    let mut results = Vec::new();
    for (name, budget) in [("kept", usize::MAX), ("none kept", 0)] {
        let load = |i: usize| Ok::<_, String>(frames[i].clone());
        let started = Instant::now();
        let mut matcher = match_pairs(model, load, pairs.clone(), options(budget));
        let mut sets = Vec::new();
        for (k, result) in matcher.by_ref().enumerate() {
            let pair = result.map_err(|e| CliError::new(e.to_string()))?;
            ctx.say(format!(
                "  sequence ({name}): pair {}/{} {:?} at {:.1} s",
                k + 1,
                pairs.len(),
                pair.pair,
                started.elapsed().as_secs_f64()
            ));
            sets.push(pair.matches);
        }
        let seconds = started.elapsed().as_secs_f64();
        let stats = matcher.stats();
        results.push((name, seconds, stats, sets));
    }
    let (kept, none) = (&results[0], &results[1]);
    let same = kept.3.iter().zip(&none.3).all(|(a, b)| bits(a) == bits(b));
    if !same {
        return Err(CliError::new(
            "kept and fresh encodings gave different matches",
        ));
    }
    ctx.say(format!(
        "sequence: {} frames, each with the next {NEXT}: {} pairs; encodings kept {:.1} s ({} encodings), none kept {:.1} s ({} encodings): {:.2}× faster, same matches",
        frames.len(),
        pairs.len(),
        kept.1,
        kept.2.encodings,
        none.1,
        none.2.encodings,
        none.1 / kept.1
    ));
    Ok(json!({
        "pairs": pairs.len(),
        "kept_seconds": kept.1,
        "kept_encodings": kept.2.encodings,
        "none_kept_seconds": none.1,
        "none_kept_encodings": none.2.encodings,
        "speedup": none.1 / kept.1,
    }))
}

fn served(ctx: &Context, model: UniCorrn, frames: &[RgbImage]) -> Result<Value, CliError> {
    let service = format!("unicorrn-bench-{}", std::process::id());
    let mut config = ServerConfig::new(&service);
    config.log = false;
    let threads = ctx.threads;
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let name = service.clone();
    std::thread::spawn(move || {
        let mut handler = ModelHandler::new(model, threads, 1024);
        config.network_size = Some(handler.network_size());
        match Server::start(config) {
            Ok(server) => {
                let _ = ready_tx.send(Ok(()));
                let _ = server.run(|request, rows| handler.handle(request, rows));
            }
            Err(e) => {
                let _ = ready_tx.send(Err(format!("server {name}: {e}")));
            }
        }
    });
    ready_rx
        .recv()
        .map_err(|e| CliError::new(e.to_string()))?
        .map_err(CliError::new)?;
    let mut client = Client::connect(&service).map_err(|e| CliError::new(e.to_string()))?;
    let map = map_cloud();
    let timeout = Duration::from_secs(3600);
    let mut results = Vec::new();
    for tagged in [false, true] {
        let started = Instant::now();
        let mut rows = Vec::new();
        let mut hits = 0;
        for (k, f) in frames.iter().enumerate() {
            let image = Image {
                width: f.width as u32,
                height: f.height as u32,
                rgb: &f.data,
            };
            let ids = FrameIds {
                source: tagged.then_some(k as u64),
                target: tagged.then_some(1_000_000),
            };
            let reply = client
                .request_tagged(
                    Input::Image(image),
                    Input::Cloud(&map),
                    QuerySpec::Grid(32),
                    ids,
                    timeout,
                )
                .map_err(|e| CliError::new(e.to_string()))?;
            if reply.cache().1 == unicorrn_serve::protocol::CacheOutcome::Hit {
                hits += 1;
            }
            ctx.say(format!(
                "  served ({}): keyframe {}/{} at {:.1} s (map {})",
                if tagged { "tagged" } else { "untagged" },
                k + 1,
                frames.len(),
                started.elapsed().as_secs_f64(),
                reply.cache().1.name()
            ));
            rows.push(reply.rows.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
        }
        results.push((started.elapsed().as_secs_f64(), hits, rows));
    }
    let (plain, cached) = (&results[0], &results[1]);
    if plain.2 != cached.2 {
        return Err(CliError::new(
            "cached served answers differ from uncached ones",
        ));
    }
    ctx.say(format!(
        "served: {} keyframes against one map of {MAP_POINTS} points: untagged {:.1} s, tagged {:.1} s (map from the cache {} times): {:.2}× faster, same rows",
        frames.len(),
        plain.0,
        cached.0,
        cached.1,
        plain.0 / cached.0
    ));
    Ok(json!({
        "keyframes": frames.len(),
        "map_points": MAP_POINTS,
        "untagged_seconds": plain.0,
        "tagged_seconds": cached.0,
        "map_hits": cached.1,
        "speedup": plain.0 / cached.0,
    }))
}
