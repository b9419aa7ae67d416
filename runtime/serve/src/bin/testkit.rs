//! Separate processes for the fault tests, the Python test and the benchmarks (a SIGKILL needs
//! a real process; `CARGO_BIN_EXE_unicorrn-serve-testkit` finds this binary). Not installed
//! for users.
//!
//! ```text
//! unicorrn-serve-testkit server SERVICE [--queue N] [--gate DIR] [--validate-only] [--quiet]
//! unicorrn-serve-testkit client SERVICE SEED REQUESTS
//! unicorrn-serve-testkit bare-server SERVICE RESPONSE_FLOATS
//! unicorrn-serve-testkit model-server SERVICE CONFIG WEIGHTS [--quiet] [--bf16]
//! ```
//! `server` runs the echo handler (or none with `--validate-only`) and prints `ready`. With
//! `--gate DIR` every request first creates `DIR/started-<n>` (n counts from 1) and waits for
//! `DIR/open`. `client` sends REQUESTS checked requests of every direction built from SEED and
//! prints `ok <k>` per answer. `bare-server` is the plain iceoryx2 ping-pong the benchmark
//! compares against: no headers, no validation, same services and QoS. `model-server` runs
//! the model handler (`--bf16`: the model loaded with bf16 Linear layers).
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a test binary"
)]

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use iceoryx2::prelude::*;
use unicorrn_serve::{Answered, Client, Image, Input, QuerySpec, Server, ServerConfig, echo};

fn main() -> ExitCode {
    unicorrn_serve::quiet_iceoryx2_logs();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("server") => server(&args[1..]),
        Some("client") => client(&args[1..]),
        Some("bare-server") => bare_server(&args[1..]),
        Some("model-server") => model_server(&args[1..]),
        _ => Err("usage: unicorrn-serve-testkit server|client|bare-server …".to_owned()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("testkit: {e}");
            ExitCode::FAILURE
        }
    }
}

fn arg<'a>(args: &'a [String], i: usize, what: &str) -> Result<&'a str, String> {
    args.get(i)
        .map(String::as_str)
        .ok_or(format!("missing {what}"))
}

fn option(args: &[String], name: &str) -> Option<String> {
    let i = args.iter().position(|a| a == name)?;
    args.get(i + 1).cloned()
}

fn ready() {
    println!("ready");
    let _ = std::io::stdout().flush();
}

fn server(args: &[String]) -> Result<(), String> {
    let mut config = ServerConfig::new(arg(args, 0, "SERVICE")?);
    if let Some(q) = option(args, "--queue") {
        config.queue_capacity = q.parse().map_err(|_| format!("bad --queue {q}"))?;
    }
    config.log = !args.iter().any(|a| a == "--quiet");
    let gate = option(args, "--gate").map(PathBuf::from);
    let validate_only = args.iter().any(|a| a == "--validate-only");
    let server = Server::start(config)?;
    eprintln!("[unicorrn serve] {}", server.budget());
    ready();
    let mut handled = 0u64;
    server.run(|request, rows| {
        handled += 1;
        if let Some(gate) = &gate {
            std::fs::write(gate.join(format!("started-{handled}")), b"")
                .map_err(|e| format!("gate: {e}"))?;
            while !gate.join("open").exists() {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        if !validate_only {
            echo::handle(request, rows)?;
        }
        // Structural validation only (`--validate-only`): nothing of the payload is read.
        Ok(Answered::default())
    })?;
    Ok(())
}

/// The inputs of request `k` of client `seed`: every direction in turn, sizes and bytes that
/// differ per client, explicit queries or a grid.
pub struct Inputs {
    rgb_a: Vec<u8>,
    rgb_b: Vec<u8>,
    cloud_a: Vec<[f32; 3]>,
    cloud_b: Vec<[f32; 3]>,
    queries: Vec<f32>,
    direction: usize,
    grid: bool,
}

const W: u32 = 32;
const H: u32 = 24;

impl Inputs {
    fn new(seed: u64, k: u64) -> Self {
        let mix = |i: u64| (i.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ seed.wrapping_mul(31) ^ k) >> 7;
        let rgb = |salt: u64| -> Vec<u8> {
            (0..u64::from(W * H * 3))
                .map(|i| mix(i + salt) as u8)
                .collect()
        };
        let cloud = |n: u64, salt: u64| -> Vec<[f32; 3]> {
            (0..n)
                .map(|i| {
                    let c = |d: u64| (mix(i * 3 + d + salt) % 2000) as f32 / 100.0 - 10.0;
                    [c(0), c(1), c(2)]
                })
                .collect()
        };
        let direction = ((seed + k) % 4) as usize;
        let source_is_image = direction < 2;
        let queries = (0..12u64)
            .flat_map(|i| {
                if source_is_image {
                    vec![
                        (mix(i) % u64::from(W)) as f32,
                        (mix(i + 99) % u64::from(H)) as f32,
                    ]
                } else {
                    vec![(mix(i) % 100) as f32 / 10.0, 1.5, -(i as f32)]
                }
            })
            .collect();
        Self {
            rgb_a: rgb(1),
            rgb_b: rgb(2),
            cloud_a: cloud(40 + seed % 13, 3),
            cloud_b: cloud(30 + k % 7, 4),
            queries,
            direction,
            grid: k % 3 == 2,
        }
    }

    fn sides(&self) -> (Input<'_>, Input<'_>) {
        fn image(rgb: &[u8]) -> Image<'_> {
            Image {
                width: W,
                height: H,
                rgb,
            }
        }
        let a_image = Input::Image(image(&self.rgb_a));
        let b_image = Input::Image(image(&self.rgb_b));
        let a_cloud = Input::Cloud(&self.cloud_a);
        let b_cloud = Input::Cloud(&self.cloud_b);
        match self.direction {
            0 => (a_image, b_image),
            1 => (a_image, b_cloud),
            2 => (a_cloud, b_image),
            _ => (a_cloud, b_cloud),
        }
    }

    fn query_spec(&self) -> QuerySpec<'_> {
        if self.grid {
            QuerySpec::Grid(5)
        } else {
            QuerySpec::Explicit(&self.queries)
        }
    }
}

fn bytes_of(input: Input<'_>) -> &[u8] {
    match input {
        Input::Image(image) => image.rgb,
        Input::Cloud(points) => bytemuck::cast_slice(points),
    }
}

fn client(args: &[String]) -> Result<(), String> {
    let service = arg(args, 0, "SERVICE")?;
    let seed: u64 = arg(args, 1, "SEED")?.parse().map_err(|_| "bad SEED")?;
    let requests: u64 = arg(args, 2, "REQUESTS")?
        .parse()
        .map_err(|_| "bad REQUESTS")?;
    let mut client = Client::connect(service).map_err(|e| e.to_string())?;
    for k in 0..requests {
        let inputs = Inputs::new(seed, k);
        let (source, target) = inputs.sides();
        let reply = client
            .request(
                source,
                target,
                inputs.query_spec(),
                Duration::from_secs(120),
            )
            .map_err(|e| format!("request {k}: {e}"))?;
        let conf = echo::confidence(
            echo::digest(bytes_of(source)),
            echo::digest(bytes_of(target)),
        );
        let source_dims = if inputs.direction < 2 { 2 } else { 3 };
        let expected_rows = match inputs.query_spec() {
            QuerySpec::Explicit(q) => q.len() / source_dims,
            QuerySpec::Grid(step) => match source {
                Input::Image(_) => ((W / step) * (H / step)) as usize,
                Input::Cloud(points) => points.len().div_ceil(step as usize),
            },
        };
        if reply.len() != expected_rows {
            return Err(format!(
                "request {k}: {} rows, expected {expected_rows}",
                reply.len()
            ));
        }
        let mut expected = vec![0f32; reply.row_floats() - source_dims];
        for i in 0..reply.len() {
            let (query, matched, confidence) = reply.row(i).ok_or("row out of range")?;
            let want_query: Vec<f32> = match (inputs.query_spec(), source) {
                (QuerySpec::Explicit(q), _) => q[i * source_dims..(i + 1) * source_dims].to_vec(),
                (QuerySpec::Grid(step), Input::Image(_)) => {
                    let columns = (W / step) as usize;
                    vec![
                        ((i % columns) * step as usize) as f32,
                        ((i / columns) * step as usize) as f32,
                    ]
                }
                (QuerySpec::Grid(step), Input::Cloud(points)) => points[i * step as usize].to_vec(),
            };
            echo::answer_row(&want_query, conf, &mut expected);
            if query != want_query.as_slice()
                || matched != &expected[..matched.len()]
                || confidence != conf
            {
                return Err(format!(
                    "request {k} row {i}: got {query:?} {matched:?} {confidence}, expected {want_query:?} {expected:?}"
                ));
            }
        }
        println!("ok {k}");
    }
    let _ = std::io::stdout().flush();
    Ok(())
}

/// The model handler with a config and weights (the tiny fixture model in tests).
fn model_server(args: &[String]) -> Result<(), String> {
    let service = arg(args, 0, "SERVICE")?;
    let config = PathBuf::from(arg(args, 1, "CONFIG")?);
    let weights = PathBuf::from(arg(args, 2, "WEIGHTS")?);
    let threads = std::env::var("UNICORRN_SERVE_THREADS")
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    // `--bf16`: the model with bf16 Linear layers, as `unicorrn serve --precision bf16`.
    let options = if args.iter().any(|a| a == "--bf16") {
        unicorrn_model::LoadOptions::with_precision(unicorrn_model::Precision::Bf16)
    } else {
        unicorrn_model::LoadOptions::default()
    };
    let mut handler =
        unicorrn_serve::ModelHandler::load_with(&config, &weights, threads, 1024, &options)?;
    // `--cache-bytes N`: the feature cache's budget in bytes (the tests size it in
    // encodings of the tiny model, far below a MiB).
    if let Some(bytes) = option(args, "--cache-bytes") {
        let bytes: usize = bytes
            .parse()
            .map_err(|e| format!("--cache-bytes {bytes}: {e}"))?;
        handler = handler.with_cache_bytes(bytes);
    }
    let mut server_config = ServerConfig::new(service);
    server_config.log = !args.iter().any(|a| a == "--quiet");
    server_config.network_size = Some(handler.network_size());
    let server = Server::start(server_config)?;
    ready();
    server.run(|request, rows| handler.handle(request, rows))?;
    Ok(())
}

/// The plain iceoryx2 ping-pong: `[u8]` in, `RESPONSE_FLOATS` zeros out, the same event
/// wake-ups (a broadcast: the benchmark has one client), no headers, no validation.
fn bare_server(args: &[String]) -> Result<(), String> {
    let service = arg(args, 0, "SERVICE")?;
    let floats: usize = arg(args, 1, "RESPONSE_FLOATS")?
        .parse()
        .map_err(|_| "bad RESPONSE_FLOATS")?;
    fn fail(what: &'static str) -> impl Fn(&dyn core::fmt::Debug) -> String {
        move |e| format!("{what}: {e:?}")
    }
    let node = NodeBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| fail("node")(&e))?;
    let name = |s: &str| ServiceName::new(s).map_err(|e| fail("name")(&e));
    let rr = node
        .service_builder(&name(service)?)
        .request_response::<[u8], [f32]>()
        .request_payload_alignment(Alignment::new(64).ok_or("alignment")?)
        .max_clients(16)
        .max_servers(1)
        .max_nodes(18)
        .max_active_requests_per_client(1)
        .max_loaned_requests(1)
        .max_response_buffer_size(1)
        .max_borrowed_responses_per_pending_response(1)
        .enable_fire_and_forget_requests(false)
        .open_or_create()
        .map_err(|e| fail("service")(&e))?;
    let port = rr
        .server_builder()
        .initial_max_slice_len(floats.max(1))
        .create()
        .map_err(|e| fail("server")(&e))?;
    let event = |suffix: &str| {
        node.service_builder(&name(&format!("{service}/{suffix}"))?)
            .event()
            .max_listeners(18)
            .max_notifiers(18)
            .max_nodes(18)
            .open_or_create()
            .map_err(|e| fail("event")(&e))
    };
    let listener = event("wake-server")?
        .listener_builder()
        .create()
        .map_err(|e| fail("listener")(&e))?;
    let notifier = event("wake-client")?
        .notifier_builder()
        .create()
        .map_err(|e| fail("notifier")(&e))?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(|e| fail("waitset")(&e))?;
    let _guard = waitset
        .attach_notification(&listener)
        .map_err(|e| fail("attach")(&e))?;
    ready();
    waitset
        .wait_and_process(|_| {
            let _ = listener.try_wait(|_| {});
            while let Ok(Some(request)) = port.receive() {
                // Touch the request as a handler would see it: its length.
                let _ = request.payload().len();
                if let Ok(response) = request.loan_slice_uninit(floats) {
                    let _ = response.write_from_fn(|_| 0.0).send();
                }
                let _ = notifier.notify();
            }
            CallbackProgression::Continue
        })
        .map_err(|e| fail("wait")(&e))?;
    Ok(())
}
