//! The model served over shared memory answers exactly what the same pipeline answers locally,
//! in every direction (tiny fixture model: `UNICORRN_FIXTURE_DIR`, else `shared/fixtures/tiny`
//! next to the repository), and refuses hostile values with their protocol codes while it
//! keeps serving.

#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "tests"
)]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::{TESTKIT, scratch, unique_service};
use unicorrn_model::OrderSchedule;
use unicorrn_model::Par;
use unicorrn_model::{ForwardOptions, LoadOptions, Precision, UniCorrn};
use unicorrn_pipeline::{
    CloudRole, Coords, InputName, MatchSet, PreparedCloud, PreparedImage, Queries2d, VOXEL_SIZE,
    grid_queries, locate, locate_reverse, match_coarse, match_cycle, prepare_cloud, prepare_image,
    prepare_image_2d3d, register,
};
use unicorrn_serve::protocol::{
    CacheOutcome, ErrorCode, Field, FrameTag, QueryShape, RequestHeader, SideShape, Status,
    TAGS_BYTES, image_hash, layout_tagged_request,
};
use unicorrn_serve::{
    Client, ClientError, FrameIds, Image, Input, ModelHandler, PipelineOptions, QuerySpec, Reply,
};

fn fixture_dir() -> PathBuf {
    std::env::var_os("UNICORRN_FIXTURE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures/tiny")
        })
}

/// The testkit's model server on `service` (`more` after the config and weights, the
/// server's log in the service's scratch directory), once it has said that it is ready.
fn model_server(service: &str, config: &Path, weights: &Path, more: &[&str]) -> Child {
    let log = scratch(service).join("server.log");
    let mut child = Command::new(TESTKIT)
        .args(["model-server", service])
        .arg(config)
        .arg(weights)
        .args(more)
        .env("UNICORRN_SERVE_THREADS", THREADS.to_string())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).expect("log"))
        .spawn()
        .expect("testkit runs");
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().expect("piped")),
        &mut line,
    )
    .expect("ready");
    assert_eq!(line.trim(), "ready", "{}", common::read(&log));
    child
}

/// Two cores on the test machine: the server and the local run use the same thread count,
/// so their reductions run in the same order.
const THREADS: usize = 2;

fn local_options(seed: u64) -> ForwardOptions {
    ForwardOptions {
        par: Par::threads(THREADS),
        query_chunk: 1024,
        src_schedule: OrderSchedule::Seeded(seed),
        tgt_schedule: OrderSchedule::Seeded(seed.wrapping_add(1)),
        ..ForwardOptions::default()
    }
}

/// A client of `service` asking with `seed`, and the local options of that seed.
fn connect(service: &str, seed: u64) -> (Client, ForwardOptions) {
    let mut client = Client::connect(service).expect("connect");
    client.set_options(PipelineOptions {
        seed,
        ..PipelineOptions::default()
    });
    (client, local_options(seed))
}

/// img2img on the official grid (every 32 pixels), served and then locally: the reply and
/// `match_coarse`'s match set.
fn img2img_grid(
    client: &mut Client,
    [image_a, image_b]: [Image<'_>; 2],
    timeout: Duration,
    model: &UniCorrn,
    [pa, pb]: [&PreparedImage; 2],
    o: &ForwardOptions,
) -> (Reply, MatchSet) {
    let reply = client
        .match_images(image_a, image_b, QuerySpec::Grid(32), timeout)
        .expect("img2img");
    let (w, h) = (image_a.width as usize, image_a.height as usize);
    let grid = Queries2d::Integer(grid_queries(w, h, 32).expect("grid"));
    let local = match_coarse(model, pa, pb, &grid, o).expect("local");
    (reply, local)
}

/// Row `k` of `coords` as the wire's `f32`s.
fn row_f32(coords: &Coords, k: usize) -> Vec<f32> {
    match coords {
        Coords::Pixels(p) => p[k].iter().map(|&v| v as f32).collect(),
        Coords::Points(p) => p[k].iter().map(|&v| v as f32).collect(),
    }
}

/// What both tests send: two 160 × 120 images and two 300-point clouds, the second a
/// shifted and stretched copy of the first.
struct Inputs {
    w: u32,
    h: u32,
    rgb_a: Vec<u8>,
    rgb_b: Vec<u8>,
    cloud_a: Vec<[f32; 3]>,
    cloud_b: Vec<[f32; 3]>,
}

impl Inputs {
    fn new() -> Self {
        let (w, h) = (160u32, 120u32);
        let rgb_a: Vec<u8> = (0..w * h * 3).map(|i| ((i * 37) % 251) as u8).collect();
        let rgb_b: Vec<u8> = (0..w * h * 3).map(|i| ((i * 11 + 5) % 253) as u8).collect();
        let cloud_a: Vec<[f32; 3]> = (0..300)
            .map(|i| {
                let t = i as f32 * 0.05;
                [t.sin(), t.cos(), 0.01 * i as f32]
            })
            .collect();
        let cloud_b: Vec<[f32; 3]> = cloud_a
            .iter()
            .map(|p| [p[0] + 0.1, p[1] - 0.05, p[2] * 1.1])
            .collect();
        Self {
            w,
            h,
            rgb_a,
            rgb_b,
            cloud_a,
            cloud_b,
        }
    }
}

/// [`Inputs`] as the local pipelines take them: both images at the network size `net`, both
/// clouds for localisation (`ca`, `cb`) and for registration (`ra`, `rb`).
struct Prepared {
    pa: PreparedImage,
    pb: PreparedImage,
    /// The images as 2D-3D prepares them (antialiased uint8 resize).
    la: PreparedImage,
    lb: PreparedImage,
    ca: PreparedCloud,
    cb: PreparedCloud,
    ra: PreparedCloud,
    rb: PreparedCloud,
}

impl Inputs {
    fn prepared(&self, net: (usize, usize)) -> Prepared {
        let (w, h) = (self.w as usize, self.h as usize);
        let cloud = |name, points: &[[f32; 3]], role| {
            prepare_cloud(name, points, role, VOXEL_SIZE).expect("the test clouds prepare")
        };
        Prepared {
            pa: prepare_image(w, h, &self.rgb_a, net).expect("image a"),
            pb: prepare_image(w, h, &self.rgb_b, net).expect("image b"),
            la: prepare_image_2d3d(w, h, &self.rgb_a, net).expect("image a"),
            lb: prepare_image_2d3d(w, h, &self.rgb_b, net).expect("image b"),
            ca: cloud(
                InputName::SourceCloud,
                &self.cloud_a,
                CloudRole::Localisation,
            ),
            cb: cloud(
                InputName::TargetCloud,
                &self.cloud_b,
                CloudRole::Localisation,
            ),
            ra: cloud(
                InputName::SourceCloud,
                &self.cloud_a,
                CloudRole::Registration,
            ),
            rb: cloud(
                InputName::TargetCloud,
                &self.cloud_b,
                CloudRole::Registration,
            ),
        }
    }
}

impl Inputs {
    /// Both images, as the client sends them.
    fn images(&self) -> [Image<'_>; 2] {
        [
            image(self.w, self.h, &self.rgb_a),
            image(self.w, self.h, &self.rgb_b),
        ]
    }
}

/// A `w × h` image of `rgb`, as the client sends it.
fn image(w: u32, h: u32, rgb: &[u8]) -> Image<'_> {
    Image {
        width: w,
        height: h,
        rgb,
    }
}

/// Every kept row of the reply equals the local match set (dropped rows are NaN).
fn assert_same(reply: &Reply, local: &MatchSet, what: &str) {
    let matched = |k: usize| row_f32(&local.matches, k);
    let query = |k: usize| row_f32(&local.queries, k);
    let kept: Vec<usize> = (0..reply.len())
        .filter(|&i| reply.row(i).is_some_and(|(_, _, c)| !c.is_nan()))
        .collect();
    assert_eq!(kept, local.index, "{what}: kept queries");
    for (k, &i) in local.index.iter().enumerate() {
        let (q, m, c) = reply.row(i).expect("kept row");
        assert_eq!(q, query(k).as_slice(), "{what}: query {i}");
        assert_eq!(m, matched(k).as_slice(), "{what}: match of query {i}");
        assert_eq!(c, local.confidence[k], "{what}: confidence of query {i}");
    }
}

/// The seed every client asks with, and how long a request may take.
const SEED: u64 = 5;
const TIMEOUT: Duration = Duration::from_secs(120);

/// The tiny config's network size (`IMG_SIZE`).
const NET: (usize, usize) = (128, 96);

/// A `unicorrn serve` child on the fixture model (with `server_args`), the same model loaded
/// here with `load`, and a client asking with [`SEED`]: where both tests start. The child is
/// stopped when this is dropped.
struct Served {
    child: Child,
    local: ModelHandler,
    client: Client,
    /// The local forward options of the client's seed.
    options: ForwardOptions,
    /// What the tests send, and the same prepared at the network size for the local runs.
    inputs: Inputs,
    prepared: Prepared,
}

impl Served {
    fn start(name: &str, server_args: &[&str], load: &LoadOptions) -> Self {
        let dir = fixture_dir();
        let (config, weights) = (dir.join("config.json"), dir.join("weights.safetensors"));
        let service = unique_service(name);
        let child = model_server(&service, &config, &weights, server_args);
        let local = ModelHandler::load_with(&config, &weights, THREADS, 1024, load)
            .expect("the fixture model loads");
        let (client, options) = connect(&service, SEED);
        let inputs = Inputs::new();
        let prepared = inputs.prepared(NET);
        Self {
            child,
            local,
            client,
            options,
            inputs,
            prepared,
        }
    }

    /// img2img on the official grid, served and local: the same answer.
    fn check_img2img_grid(&mut self, what: &str) {
        let (reply, local_set) = img2img_grid(
            &mut self.client,
            self.inputs.images(),
            TIMEOUT,
            self.local.model(),
            [&self.prepared.pa, &self.prepared.pb],
            &self.options,
        );
        assert_same(&reply, &local_set, what);
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn served_answers_equal_local_pipelines_in_every_direction() {
    let mut served = Served::start("model", &[], &LoadOptions::default());
    served.check_img2img_grid("img2img");
    let Served {
        child,
        local,
        client,
        options: o,
        inputs,
        prepared:
            Prepared {
                pa,
                pb,
                la,
                lb,
                ca,
                cb,
                ra,
                rb,
            },
    } = &mut served;
    let (model, timeout, seed) = (local.model(), TIMEOUT, SEED);
    let [image_a, image_b] = inputs.images();
    let (w, h, cloud_a, cloud_b) = (inputs.w, inputs.h, &inputs.cloud_a, &inputs.cloud_b);
    let pixel_q = vec![3.0f32, 4.0, 80.0, 60.0, 159.0, 119.0];
    let pixel_local = Queries2d::Integer(vec![[3, 4], [80, 60], [159, 119]]);
    let point_q: Vec<[f32; 3]> = cloud_a.iter().step_by(25).copied().collect();

    // img2pcd with explicit pixels.
    let reply = client
        .locate(image_a, cloud_b, QuerySpec::Explicit(&pixel_q), timeout)
        .expect("img2pcd");
    assert_same(
        &reply,
        &locate(model, la, cb, &pixel_local, o).expect("local"),
        "img2pcd",
    );

    // pcd2img with explicit points.
    let flat: Vec<f32> = point_q.iter().flatten().copied().collect();
    let reply = client
        .request(
            Input::Cloud(cloud_a),
            Input::Image(image_b),
            QuerySpec::Explicit(&flat),
            timeout,
        )
        .expect("pcd2img");
    let local_set = locate_reverse(model, ca, lb, &wide3(&point_q), o).expect("local");
    assert_same(&reply, &local_set, "pcd2img");

    // pcd2pcd with the cycle filter, queries every 25th source point.
    client.set_options(PipelineOptions {
        seed,
        cycle: Some(0.5),
        ..PipelineOptions::default()
    });
    let reply = client
        .register(cloud_a, cloud_b, QuerySpec::Grid(25), timeout)
        .expect("pcd2pcd");
    let local_set = register(model, ra, rb, &wide3(&point_q), Some(0.5), o).expect("local");
    assert_same(&reply, &local_set, "pcd2pcd cycle");

    // img2img cycle mode with explicit queries.
    client.set_options(PipelineOptions {
        seed,
        cycle: Some(0.0),
        ..PipelineOptions::default()
    });
    let reply = client
        .match_images(image_a, image_b, QuerySpec::Explicit(&pixel_q), timeout)
        .expect("img2img cycle");
    let local_set = match_cycle(model, pa, pb, Some(&pixel_local), 8, 1.0, o).expect("local");
    assert_same(&reply, &local_set, "img2img cycle");

    // img2img cycle mode on a grid: the official grid on the network image, as locally. The
    // tiny model's round trips are far off: a radius of 160 network pixels keeps some of them.
    client.set_options(PipelineOptions {
        seed,
        cycle: Some(160.0),
        ..PipelineOptions::default()
    });
    let reply = client
        .match_images(image_a, image_b, QuerySpec::Grid(8), timeout)
        .expect("img2img cycle grid");
    assert_eq!(
        reply.len(),
        (128 / 8) * (96 / 8),
        "one row per network grid point"
    );
    let local_set = match_cycle(model, pa, pb, None, 8, 160.0, o).expect("local");
    let kept = local_set.index.len();
    assert!(
        0 < kept && kept < reply.len(),
        "{kept} kept: the test needs both kinds"
    );
    assert_same(&reply, &local_set, "img2img cycle grid");

    // Hostile values: the handler's pass over the data refuses them with the codes and
    // details validation used to give, and the server keeps serving.
    client.set_options(PipelineOptions {
        seed,
        ..PipelineOptions::default()
    });
    let refused = |result: Result<Reply, ClientError>| match result {
        Err(ClientError::Refused(r)) => (r.status, r.code, r.field, r.detail),
        other => panic!("expected a refusal, got {other:?}"),
    };
    let mut nan_cloud = cloud_b.clone();
    nan_cloud[10][1] = f32::NAN;
    let got = refused(client.locate(image_a, &nan_cloud, QuerySpec::Grid(32), timeout));
    let want = (
        Status::Invalid,
        Some(ErrorCode::NonFinitePoint),
        Some(Field::TargetPoints),
        31,
    );
    assert_eq!(got, want, "img2pcd NaN point");
    let mut inf_cloud = cloud_a.clone();
    inf_cloud[3][2] = f32::INFINITY;
    let got = refused(client.register(&inf_cloud, cloud_b, QuerySpec::Grid(25), timeout));
    let want = (
        Status::Invalid,
        Some(ErrorCode::NonFinitePoint),
        Some(Field::SourcePoints),
        11,
    );
    assert_eq!(got, want, "pcd2pcd infinite point");
    let mut nan_queries = flat.clone();
    nan_queries[4] = f32::NAN;
    let got = refused(client.request(
        Input::Cloud(cloud_a),
        Input::Image(image_b),
        QuerySpec::Explicit(&nan_queries),
        timeout,
    ));
    let want = (
        Status::Invalid,
        Some(ErrorCode::NonFiniteQuery),
        Some(Field::Queries),
        4,
    );
    assert_eq!(got, want, "pcd2img NaN query");
    let outside = [3.0, 4.0, 160.5, 60.0];
    let got = refused(client.locate(image_a, cloud_b, QuerySpec::Explicit(&outside), timeout));
    let want = (
        Status::Invalid,
        Some(ErrorCode::QueryOutsideImage),
        Some(Field::Queries),
        1,
    );
    assert_eq!(got, want, "img2pcd query outside the image");
    let got =
        refused(client.match_images(image_a, image_b, QuerySpec::Explicit(&outside), timeout));
    assert_eq!(got, want, "img2img query outside the image");
    // Just past x = W: refused by the protocol's check, the same rule as the model's.
    let past_width = [3.0, 4.0, f32::from_bits((w as f32).to_bits() + 1), 60.0];
    let got = refused(client.locate(image_a, cloud_b, QuerySpec::Explicit(&past_width), timeout));
    assert_eq!(got, want, "img2pcd query just past x = W");
    // A finite cloud too far out to normalise: the model is not run, the answer names it.
    let far: Vec<[f32; 3]> = cloud_b.iter().map(|p| p.map(|v| v * 1e20 + 1e20)).collect();
    let got = refused(client.locate(image_a, &far, QuerySpec::Explicit(&pixel_q), timeout));
    assert_eq!(
        (got.0, got.1),
        (Status::Failed, Some(ErrorCode::ModelFailed)),
        "img2pcd cloud at 1e20"
    );
    assert!(matches!(child.try_wait(), Ok(None)), "the server died");
    // x = W, y = H exactly (whole numbers, so integer queries): on the image by the one
    // rule. It used to pass the protocol's check and fail in the model as `model_failed`.
    let corner = [w as f32, h as f32, 0.0, 0.0];
    let corner_local = Queries2d::Integer(vec![[w as i32, h as i32], [0, 0]]);
    let reply = client
        .locate(image_a, cloud_b, QuerySpec::Explicit(&corner), timeout)
        .expect("img2pcd at the corner (W, H)");
    assert_same(
        &reply,
        &locate(model, la, cb, &corner_local, o).expect("local"),
        "img2pcd at the corner (W, H)",
    );
    // And a good request still gets the local answer.
    let reply = client
        .locate(image_a, cloud_b, QuerySpec::Explicit(&pixel_q), timeout)
        .expect("img2pcd after the refusals");
    assert_same(
        &reply,
        &locate(model, la, cb, &pixel_local, o).expect("local"),
        "img2pcd after the refusals",
    );
}

/// `unicorrn serve --precision bf16`: the served bf16 model answers exactly what the same
/// bf16 model answers locally (same backend: the fastest here, or `UNICORRN_BF16_BACKEND`
/// in both processes; the bf16 products do not depend on the thread count).
#[test]
fn a_served_bf16_model_equals_the_local_bf16_model() {
    let bf16 = LoadOptions::with_precision(Precision::Bf16);
    let mut served = Served::start("model-bf16", &["--bf16"], &bf16);
    assert_eq!(served.local.model().precision(), Precision::Bf16);
    served.check_img2img_grid("bf16 img2img");
    let Served {
        local,
        client,
        options: o,
        inputs,
        prepared: Prepared { la, cb, ra, rb, .. },
        ..
    } = &mut served;
    let (model, timeout) = (local.model(), TIMEOUT);
    let [image_a, _] = inputs.images();
    let (w, h, cloud_a, cloud_b) = (inputs.w, inputs.h, &inputs.cloud_a, &inputs.cloud_b);
    let grid = Queries2d::Integer(grid_queries(w as usize, h as usize, 32).expect("grid"));
    let reply = client
        .locate(image_a, cloud_b, QuerySpec::Grid(32), timeout)
        .expect("img2pcd");
    assert_same(
        &reply,
        &locate(model, la, cb, &grid, o).expect("local"),
        "bf16 img2pcd",
    );
    let point_q: Vec<[f32; 3]> = cloud_a.iter().step_by(25).copied().collect();
    let reply = client
        .register(cloud_a, cloud_b, QuerySpec::Grid(25), timeout)
        .expect("pcd2pcd");
    assert_same(
        &reply,
        &register(model, ra, rb, &wide3(&point_q), None, o).expect("local"),
        "bf16 pcd2pcd",
    );
}

/// The rows of a reply, bit for bit.
fn bits(reply: &Reply) -> Vec<u32> {
    reply.rows.iter().map(|v| v.to_bits()).collect()
}

/// An img2img request on the official grid laid out by hand: `version`, and the tags of
/// `(source, target)` (each side's hash as given, right or wrong).
fn raw_img2img(
    version: u32,
    tags: Option<(FrameTag, FrameTag)>,
    [a, b]: [Image<'_>; 2],
) -> (RequestHeader, Vec<u8>) {
    let shape = |i: Image<'_>| SideShape::Image {
        width: i.width,
        height: i.height,
    };
    let layout = layout_tagged_request(
        77,
        shape(a),
        shape(b),
        QueryShape::Grid { step: 32 },
        [tags.is_some(), tags.is_some()],
    )
    .expect("small shapes");
    let mut header = layout.header;
    header.version = version;
    header.seed = SEED;
    let mut payload = vec![0u8; layout.payload_len];
    if let Some((s, t)) = tags {
        payload[..TAGS_BYTES].copy_from_slice(&FrameTag::write_block(Some(s), Some(t)));
    }
    for (section, rgb) in [(header.source_image, a.rgb), (header.target_image, b.rgb)] {
        let start = section.offset as usize;
        payload[start..start + rgb.len()].copy_from_slice(rgb);
    }
    (header, payload)
}

#[test]
fn tagged_requests_are_answered_from_the_feature_cache_bit_for_bit() {
    let mut served = Served::start("cache", &[], &LoadOptions::default());
    let Served { client, inputs, .. } = &mut served;
    let [image_a, image_b] = inputs.images();
    let (cloud_a, cloud_b) = (&inputs.cloud_a, &inputs.cloud_b);
    let both = |s, t| FrameIds {
        source: Some(s),
        target: Some(t),
    };
    let (miss, hit) = (
        (CacheOutcome::Miss, CacheOutcome::Miss),
        (CacheOutcome::Hit, CacheOutcome::Hit),
    );
    let pixel_q = vec![3.0f32, 4.0, 80.0, 60.0, 159.0, 119.0];
    let flat: Vec<f32> = cloud_a.iter().step_by(25).flatten().copied().collect();
    type Case<'a> = (
        &'static str,
        Input<'a>,
        Input<'a>,
        QuerySpec<'a>,
        Option<f32>,
    );
    let cases: [Case<'_>; 5] = [
        (
            "img2img",
            Input::Image(image_a),
            Input::Image(image_b),
            QuerySpec::Grid(32),
            None,
        ),
        (
            "img2pcd",
            Input::Image(image_a),
            Input::Cloud(cloud_b),
            QuerySpec::Explicit(&pixel_q),
            None,
        ),
        (
            "pcd2img",
            Input::Cloud(cloud_a),
            Input::Image(image_b),
            QuerySpec::Explicit(&flat),
            None,
        ),
        (
            "pcd2pcd",
            Input::Cloud(cloud_a),
            Input::Cloud(cloud_b),
            QuerySpec::Grid(25),
            None,
        ),
        (
            "pcd2pcd cycle",
            Input::Cloud(cloud_a),
            Input::Cloud(cloud_b),
            QuerySpec::Grid(25),
            Some(0.5),
        ),
    ];
    for (k, (name, source, target, queries, cycle)) in cases.into_iter().enumerate() {
        client.set_options(PipelineOptions {
            seed: SEED,
            cycle,
            ..PipelineOptions::default()
        });
        let plain = client
            .request(source, target, queries, TIMEOUT)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            plain.cache(),
            (CacheOutcome::Untagged, CacheOutcome::Untagged)
        );
        // Fresh ids per case: an image's encoding would be a hit in any later case.
        let ids = both(100 + 2 * k as u64, 101 + 2 * k as u64);
        let first = client
            .request_tagged(source, target, queries, ids, TIMEOUT)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(first.cache(), miss, "{name}: first tagged request");
        assert_eq!(bits(&first), bits(&plain), "{name}: computed");
        let again = client
            .request_tagged(source, target, queries, ids, TIMEOUT)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(again.cache(), hit, "{name}: the same frames again");
        assert_eq!(bits(&again), bits(&plain), "{name}: from the cache");
    }

    // An image's encoding serves either role: image B's frame (id 101) as a source.
    client.set_options(PipelineOptions {
        seed: SEED,
        ..PipelineOptions::default()
    });
    let plain = client
        .match_images(image_b, image_a, QuerySpec::Grid(32), TIMEOUT)
        .expect("b to a");
    let swapped = client
        .request_tagged(
            Input::Image(image_b),
            Input::Image(image_a),
            QuerySpec::Grid(32),
            both(101, 100),
            TIMEOUT,
        )
        .expect("b to a tagged");
    assert_eq!(swapped.cache(), hit);
    assert_eq!(bits(&swapped), bits(&plain));
    // Next to a cloud an image is prepared otherwise (the 2D-3D resize): its 2D-2D encoding
    // (frame 100) is not used; the cloud's (frame 103, from the img2pcd case) is.
    let beside_cloud = client
        .request_tagged(
            Input::Image(image_a),
            Input::Cloud(cloud_b),
            QuerySpec::Explicit(&pixel_q),
            both(100, 103),
            TIMEOUT,
        )
        .expect("img2pcd over a 2D-2D frame id");
    assert_eq!(
        beside_cloud.cache(),
        (CacheOutcome::Miss, CacheOutcome::Hit)
    );

    // A cloud's encoding depends on its side's seed: another seed misses.
    client.set_options(PipelineOptions {
        seed: SEED + 10,
        ..PipelineOptions::default()
    });
    let reseeded = client
        .request_tagged(
            Input::Cloud(cloud_a),
            Input::Cloud(cloud_b),
            QuerySpec::Grid(25),
            both(106, 107),
            TIMEOUT,
        )
        .expect("pcd2pcd, another seed");
    assert_eq!(reseeded.cache(), miss);
    client.set_options(PipelineOptions {
        seed: SEED,
        ..PipelineOptions::default()
    });

    // A frame id reused for other content: computed (the answer is B's), and kept in place.
    let reused = client
        .request_tagged(
            Input::Image(image_b),
            Input::Image(image_b),
            QuerySpec::Grid(32),
            both(100, 101),
            TIMEOUT,
        )
        .expect("reused id");
    assert_eq!(reused.cache(), (CacheOutcome::Miss, CacheOutcome::Hit));
    let b_to_b = client
        .match_images(image_b, image_b, QuerySpec::Grid(32), TIMEOUT)
        .expect("b to b");
    assert_eq!(bits(&reused), bits(&b_to_b));

    // A tag whose hash is not the content's: computed, never answered from the cache.
    let right = FrameTag {
        frame_id: 101,
        hash: image_hash(image_b.width, image_b.height, image_b.rgb),
    };
    let wrong = FrameTag {
        frame_id: 100,
        hash: image_hash(image_b.width, image_b.height, image_b.rgb),
    };
    let (header, payload) = raw_img2img(2, Some((wrong, right)), [image_a, image_b]);
    let lied = client
        .request_raw(&header, &payload, TIMEOUT)
        .expect("wrong hash");
    assert_eq!(
        lied.cache(),
        (CacheOutcome::HashMismatch, CacheOutcome::Hit)
    );
    let a_to_b = client
        .match_images(image_a, image_b, QuerySpec::Grid(32), TIMEOUT)
        .expect("a to b");
    assert_eq!(
        bits(&lied),
        bits(&a_to_b),
        "the mismatched side was computed"
    );

    // A version-1 client: the same answer, in version 1, with no cache report.
    let (header, payload) = raw_img2img(1, None, [image_a, image_b]);
    let old = client.request_raw(&header, &payload, TIMEOUT).expect("v1");
    assert_eq!(old.header.version, 1);
    assert_eq!(old.header.error_detail, 0);
    assert_eq!(bits(&old), bits(&a_to_b));
    // And a version-1 header may not carry tags: their bits are reserved there.
    let (mut header, payload) = raw_img2img(2, Some((right, right)), [image_a, image_b]);
    header.version = 1;
    let refused = client.request_raw(&header, &payload, TIMEOUT);
    match refused {
        Err(ClientError::Refused(r)) => {
            assert_eq!(
                (r.code, r.field),
                (Some(ErrorCode::ReservedFlags), Some(Field::Header))
            );
        }
        other => panic!("tags in version 1: {other:?}"),
    }
}

#[test]
fn the_feature_cache_drops_the_least_recently_used_within_its_budget() {
    // The budget of two of the test's image encodings (at the tiny model's network size).
    let dir = fixture_dir();
    let (config, weights) = (dir.join("config.json"), dir.join("weights.safetensors"));
    let local = ModelHandler::load(&config, &weights, THREADS, 1024).expect("load");
    let inputs = Inputs::new();
    let prepared = inputs.prepared(NET);
    let one = prepared
        .pa
        .encode(local.model(), Par::Seq)
        .expect("encode")
        .bytes();
    let budget = (2 * one + one / 2).to_string();
    let mut served = Served::start(
        "cache-lru",
        &["--cache-bytes", &budget],
        &LoadOptions::default(),
    );
    let Served { client, inputs, .. } = &mut served;
    let [a, b] = inputs.images();
    // A third image of the same size.
    let rgb_c: Vec<u8> = inputs.rgb_a.iter().map(|v| v.wrapping_add(77)).collect();
    let c = image(inputs.w, inputs.h, &rgb_c);
    let mut ask = |s: Image<'_>, sid: u64, t: Image<'_>, tid: u64| {
        let ids = FrameIds {
            source: Some(sid),
            target: Some(tid),
        };
        client
            .request_tagged(
                Input::Image(s),
                Input::Image(t),
                QuerySpec::Grid(32),
                ids,
                TIMEOUT,
            )
            .expect("img2img")
            .cache()
    };
    use CacheOutcome::{Hit, Miss};
    assert_eq!(ask(a, 1, b, 2), (Miss, Miss));
    // A is used after B: B is the least recently used when C comes.
    assert_eq!(ask(a, 1, a, 1), (Hit, Hit));
    assert_eq!(ask(c, 3, a, 1), (Miss, Hit));
    // B was dropped for C; A and C are kept.
    assert_eq!(ask(c, 3, a, 1), (Hit, Hit));
    assert_eq!(ask(b, 2, c, 3), (Miss, Hit));
    // B took A's place (A was the least recently used of A and C).
    assert_eq!(ask(b, 2, a, 1).1, Miss);
}

/// Point queries as the local pipeline takes them (f64), from the f32 the wire carries.
fn wide3(p: &[[f32; 3]]) -> Vec<[f64; 3]> {
    p.iter().map(|q| q.map(f64::from)).collect()
}
