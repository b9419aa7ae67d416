//! `unicorrn serve` (the model behind an iceoryx2 shared-memory service) and
//! `unicorrn request match|locate|register` (the same commands answered by a running server,
//! printing the same document, so a served result can be compared with a local one).

use std::time::{Duration, Instant};

use clap::{Args, Subcommand};
use serde_json::{Value, json};
use unicorrn_pipeline::{
    CYCLE_GRID_STEP, CloudRole, Coords, InputName, MatchSet, PIXEL_GRID_STEP, evenly_spaced,
    prepare_cloud,
};
use unicorrn_serve::protocol::Limits;
use unicorrn_serve::{
    Capacity, Client, DEFAULT_CACHE_MIB, DEFAULT_SERVICE, Image, Input, ModelHandler,
    PipelineOptions, QuerySpec, Reply, Server, ServerConfig,
};

use crate::CliError;
use crate::args::{LocateArgs, MatchArgs, MatchMode, RegisterArgs, at_least_one, timeout_seconds};
use crate::inputs::{narrow, read_cloud, read_image, widen};
use crate::model::{ModelArgs, load};
use crate::progress::Verbosity;
use crate::run::{
    Context, finish_locate, finish_match, finish_register, pixel_queries, point_queries,
};

/// `unicorrn serve`.
#[derive(Args, Debug)]
pub struct ServeArgs {
    /// The service name clients connect to (`unicorrn request --service NAME`).
    #[arg(long, value_name = "NAME", default_value = DEFAULT_SERVICE)]
    pub service: String,
    /// Clients connected at once (fixes the shared memory; printed at start).
    #[arg(long, value_name = "N", default_value_t = 16, value_parser = at_least_one, allow_hyphen_values = true)]
    pub max_clients: usize,
    /// Requests accepted and not yet answered; more are answered `busy`.
    #[arg(long, value_name = "N", default_value_t = 16, value_parser = at_least_one, allow_hyphen_values = true)]
    pub queue: usize,
    /// How long a request may wait in the queue when it names no deadline, in milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 10_000)]
    pub deadline_ms: u64,
    /// Largest request payload in MiB.
    #[arg(
        long,
        value_name = "MIB",
        default_value_t = 64,
        value_parser = clap::value_parser!(u64).range(1..=1 << 20),
        allow_hyphen_values = true
    )]
    pub max_request_mib: u64,
    /// The feature cache, in MiB: encodings of the inputs clients tag with a frame id
    /// (protocol version 2), the least recently used dropped first; 0 turns it off.
    #[arg(
        long,
        value_name = "MIB",
        default_value_t = DEFAULT_CACHE_MIB as u64,
        value_parser = clap::value_parser!(u64).range(0..=1 << 30),
        allow_hyphen_values = true
    )]
    pub cache_mib: u64,
    /// Most queries per request.
    #[arg(
        long,
        value_name = "N",
        default_value_t = 65_536,
        value_parser = clap::value_parser!(u32).range(1..),
        allow_hyphen_values = true
    )]
    pub max_queries: u32,
    /// Queries decoded at a time (bounds memory).
    #[arg(long, value_name = "N", default_value_t = 1024, value_parser = at_least_one, allow_hyphen_values = true)]
    pub query_chunk: usize,
    /// Model options.
    #[command(flatten)]
    pub model: ModelArgs,
}

/// `unicorrn request`.
#[derive(Args, Debug)]
pub struct RequestArgs {
    /// The service name of the server (`unicorrn serve --service NAME`).
    #[arg(long, value_name = "NAME", default_value = DEFAULT_SERVICE, global = true)]
    pub service: String,
    /// Seconds to wait for the answer (also the request's deadline in the server's queue).
    #[arg(
        long,
        value_name = "S",
        default_value_t = 60.0,
        global = true,
        value_parser = timeout_seconds,
        allow_hyphen_values = true
    )]
    pub timeout: f64,
    /// The command to run on the server.
    #[command(subcommand)]
    pub command: RequestCommand,
}

/// The commands a server answers, with the local commands' inputs and options (the model
/// options are the server's and are ignored here).
#[derive(Subcommand, Debug)]
pub enum RequestCommand {
    /// 2D↔2D, as `unicorrn match`.
    Match(MatchArgs),
    /// 2D→3D (or 3D→2D with `--reverse`), as `unicorrn locate`.
    Locate(LocateArgs),
    /// 3D↔3D, as `unicorrn register`.
    Register(RegisterArgs),
}

/// Loads the model once and serves until SIGINT or SIGTERM.
///
/// # Errors
/// [`CliError`] when the model cannot be loaded or the services cannot be created (another
/// server already serves the name).
pub fn run_serve(ctx: &Context, args: &ServeArgs) -> Result<(), CliError> {
    unicorrn_serve::quiet_iceoryx2_logs();
    let m = load(&args.model, ctx.verbosity, false)?;
    let precision = match m.model.bf16_backend() {
        Some(b) => format!("bf16 on {b}"),
        None => "f32".to_owned(),
    };
    let cache_bytes = usize::try_from(args.cache_mib.saturating_mul(1 << 20)).unwrap_or(usize::MAX);
    let mut handler =
        ModelHandler::new(m.model, ctx.threads, args.query_chunk).with_cache_bytes(cache_bytes);
    let mut limits = Limits::default();
    limits.max_payload_bytes = args.max_request_mib.saturating_mul(1 << 20);
    limits.max_queries = args.max_queries;
    let config = ServerConfig {
        service: args.service.clone(),
        capacity: Capacity {
            max_clients: args.max_clients,
            limits,
        },
        queue_capacity: args.queue,
        default_deadline: Duration::from_millis(args.deadline_ms),
        log: ctx.verbosity == Verbosity::Normal,
        network_size: Some(handler.network_size()),
    };
    let server = Server::start(config).map_err(CliError::new)?;
    let network = handler.network_size();
    eprintln!(
        "serving {} ({precision}) on {:?} (network image {}x{}, {} clients, queue {}, {} threads)",
        m.config_name,
        args.service,
        network.0,
        network.1,
        args.max_clients,
        args.queue,
        ctx.threads
    );
    // The feature cache is part of the budget line: both are what the server may hold.
    eprintln!(
        "{}; feature cache ≤ {} MiB (--cache-mib: encodings of tagged inputs, least recently used dropped first)",
        server.budget(),
        args.cache_mib
    );
    let stats = server
        .run(|request, rows| handler.handle(request, rows))
        .map_err(CliError::new)?;
    eprintln!("served {} requests", stats.ok);
    Ok(())
}

/// Sends one `match`, `locate` or `register` to a running server and writes the result as
/// the local command would.
///
/// # Errors
/// [`CliError`] for unreadable inputs, no server, a refusal (naming the broken rule) or a
/// timeout.
pub fn run_request(ctx: &Context, args: &RequestArgs) -> Result<(), CliError> {
    unicorrn_serve::quiet_iceoryx2_logs();
    if !(args.timeout.is_finite() && args.timeout > 0.0) {
        return Err(CliError::usage(
            "--timeout must be a positive number of seconds",
        ));
    }
    // `timeout_seconds` bounded it at parse time; a struct built in code is checked here.
    let timeout = Duration::try_from_secs_f64(args.timeout).map_err(|_| {
        CliError::usage(format!(
            "--timeout {}: not a number of seconds",
            args.timeout
        ))
    })?;
    let mut client = Client::connect(&args.service).map_err(|e| CliError::new(e.to_string()))?;
    match &args.command {
        RequestCommand::Match(a) => request_match(ctx, &mut client, a, timeout),
        RequestCommand::Locate(a) => request_locate(ctx, &mut client, a, timeout),
        RequestCommand::Register(a) => request_register(ctx, &mut client, a, timeout),
    }
}

fn served_json(client: &Client, reply: &Reply) -> Value {
    json!({
        "service": client.service(),
        "queue_us": reply.header.queue_us,
        "compute_us": reply.header.compute_us,
    })
}

/// Query pixels of a query file, flattened as the protocol carries them.
fn flat_pixel_queries(path: &std::path::Path) -> Result<Vec<f32>, CliError> {
    Ok(pixel_queries(path)?
        .to_f64()
        .iter()
        .flatten()
        .map(|&v| v as f32)
        .collect())
}

/// The served rows as the match set the local pipeline returns: rows with a NaN
/// confidence are the queries the pipeline dropped.
fn match_set(reply: &Reply) -> MatchSet {
    let kept: Vec<usize> = (0..reply.len())
        .filter(|&i| reply.row(i).is_some_and(|(_, _, c)| !c.is_nan()))
        .collect();
    let rows: Vec<(&[f32], &[f32], f32)> = kept.iter().filter_map(|&i| reply.row(i)).collect();
    MatchSet {
        queries: coords(reply.header.source_dims, rows.iter().map(|r| r.0)),
        matches: coords(reply.header.target_dims, rows.iter().map(|r| r.1)),
        confidence: rows.iter().map(|r| r.2).collect(),
        index: kept,
    }
}

/// Rows of `dims` floats: pixels (2) or points (3), as the response header says.
fn coords<'a>(dims: u32, rows: impl Iterator<Item = &'a [f32]>) -> Coords {
    let wide = |r: &[f32], i: usize| r.get(i).map_or(f64::NAN, |&v| f64::from(v));
    if dims == 2 {
        Coords::Pixels(rows.map(|r| [wide(r, 0), wide(r, 1)]).collect())
    } else {
        Coords::Points(rows.map(|r| [wide(r, 0), wide(r, 1), wide(r, 2)]).collect())
    }
}

fn refused(e: unicorrn_serve::ClientError) -> CliError {
    CliError::new(e.to_string())
}

/// An image as the client sends it (its pixels borrowed, not copied).
fn view(img: &unicorrn_model::RgbImage) -> Result<Image<'_>, CliError> {
    let size = |v: usize| u32::try_from(v).map_err(|_| CliError::new(format!("image side {v}")));
    Ok(Image {
        width: size(img.width)?,
        height: size(img.height)?,
        rgb: &img.data,
    })
}

fn request_match(
    ctx: &Context,
    client: &mut Client,
    a: &MatchArgs,
    timeout: Duration,
) -> Result<(), CliError> {
    let local_only = || {
        CliError::new(
            "the served protocol carries coarse, coarse-to-fine (official defaults) and cycle \
             matching; run `unicorrn match` for conf-coarse-to-fine, --subpixel-scale, \
             --conf-threshold, --conf-top-k and --keypoints",
        )
    };
    if !a.refine.is_default() {
        return Err(local_only());
    }
    let (img_a, img_b) = (read_image(&a.image_a)?, read_image(&a.image_b)?);
    let queries = a.queries.as_deref().map(flat_pixel_queries).transpose()?;
    let (mode, options) = match a.mode {
        MatchMode::ConfCoarseToFine => return Err(local_only()),
        MatchMode::Coarse => ("coarse", PipelineOptions::default()),
        MatchMode::CoarseToFine => (
            "coarse-to-fine",
            PipelineOptions {
                coarse_to_fine: true,
                ..PipelineOptions::default()
            },
        ),
        // Served cycle mode lays a grid on the server's network image, as the local one does.
        MatchMode::Cycle => (
            "cycle",
            PipelineOptions {
                cycle: Some(a.cycle_radius as f32),
                ..PipelineOptions::default()
            },
        ),
    };
    client.set_options(PipelineOptions {
        seed: a.run.seed,
        ..options
    });
    let default_grid = if a.mode == MatchMode::Cycle {
        CYCLE_GRID_STEP
    } else {
        PIXEL_GRID_STEP
    };
    let spec = match &queries {
        Some(q) => QuerySpec::Explicit(q),
        None => QuerySpec::Grid(a.grid_step.unwrap_or(default_grid) as u32),
    };
    let started = Instant::now();
    let reply = client
        .match_images(view(&img_a)?, view(&img_b)?, spec, timeout)
        .map_err(refused)?;
    let elapsed = started.elapsed();
    let set = match_set(&reply).with_min_confidence(a.out.min_confidence);
    finish_match(
        ctx,
        a,
        mode,
        (&img_a, &img_b),
        (
            ("served", served_json(client, &reply)),
            elapsed.as_secs_f64(),
        ),
        &set,
    )
}

fn request_locate(
    ctx: &Context,
    client: &mut Client,
    a: &LocateArgs,
    timeout: Duration,
) -> Result<(), CliError> {
    let image = read_image(&a.image)?;
    let points = narrow(&read_cloud(&a.cloud)?);
    // Only for the document's cloud fields; the server prepares its own copy.
    let what = if a.reverse {
        InputName::SourceCloud
    } else {
        InputName::TargetCloud
    };
    let cloud = prepare_cloud(what, &points, CloudRole::Localisation, a.voxel_size)
        .map_err(|e| CliError::new(format!("{}: {e}", a.cloud.display())))?;
    client.set_options(PipelineOptions {
        seed: a.run.seed,
        voxel_size: a.voxel_size as f32,
        ..PipelineOptions::default()
    });
    let view = view(&image)?;
    let started = Instant::now();
    let reply = if a.reverse {
        let queries = match &a.queries {
            Some(p) => narrow(&point_queries(p)?),
            None => {
                evenly_spaced(&points, a.max_queries).map_err(|e| CliError::new(e.to_string()))?
            }
        };
        let flat: Vec<f32> = queries.iter().flatten().copied().collect();
        client
            .request(
                Input::Cloud(&points),
                Input::Image(view),
                QuerySpec::Explicit(&flat),
                timeout,
            )
            .map_err(refused)?
    } else {
        let queries = a.queries.as_deref().map(flat_pixel_queries).transpose()?;
        let spec = match &queries {
            Some(q) => QuerySpec::Explicit(q),
            None => QuerySpec::Grid(a.grid_step.unwrap_or(PIXEL_GRID_STEP) as u32),
        };
        client
            .locate(view, &points, spec, timeout)
            .map_err(refused)?
    };
    let elapsed = started.elapsed();
    let set = match_set(&reply).with_min_confidence(a.out.min_confidence);
    finish_locate(
        ctx,
        a,
        (&image, cloud.summary()),
        (
            ("served", served_json(client, &reply)),
            elapsed.as_secs_f64(),
        ),
        &set,
    )
}

fn request_register(
    ctx: &Context,
    client: &mut Client,
    a: &RegisterArgs,
    timeout: Duration,
) -> Result<(), CliError> {
    let src_points = narrow(&read_cloud(&a.source)?);
    let tgt_points = narrow(&read_cloud(&a.target)?);
    let prepared = |what: InputName, p: &[[f32; 3]], path: &std::path::Path| {
        prepare_cloud(what, p, CloudRole::Registration, a.voxel_size)
            .map_err(|e| CliError::new(format!("{}: {e}", path.display())))
    };
    let src = prepared(InputName::SourceCloud, &src_points, &a.source)?;
    let tgt = prepared(InputName::TargetCloud, &tgt_points, &a.target)?;
    let queries = match &a.queries {
        Some(p) => narrow(&point_queries(p)?),
        None => {
            let max = a.max_queries.unwrap_or(usize::MAX);
            evenly_spaced(&src_points, max).map_err(|e| CliError::new(e.to_string()))?
        }
    };
    let cycle = (!a.no_cycle).then_some(a.cycle_radius);
    client.set_options(PipelineOptions {
        seed: a.run.seed,
        voxel_size: a.voxel_size as f32,
        cycle: cycle.map(|r| r as f32),
        ..PipelineOptions::default()
    });
    let flat: Vec<f32> = queries.iter().flatten().copied().collect();
    let started = Instant::now();
    let reply = client
        .register(
            &src_points,
            &tgt_points,
            QuerySpec::Explicit(&flat),
            timeout,
        )
        .map_err(refused)?;
    let elapsed = started.elapsed();
    let set = match_set(&reply).with_min_confidence(a.out.min_confidence);
    finish_register(
        ctx,
        a,
        (&widen(&src_points), &widen(&tgt_points)),
        (src.summary(), tgt.summary()),
        (
            ("served", served_json(client, &reply)),
            elapsed.as_secs_f64(),
        ),
        &set,
    )
}
