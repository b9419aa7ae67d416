//! Faults and load with real processes: many clients at once, hostile headers, a full queue,
//! a client killed mid-request, a server killed and restarted.

#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "tests"
)]

mod common;

use std::time::Duration;

use common::{ServerProcess, scratch, spawn_client, unique_service, wait_for_file};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use unicorrn_serve::protocol::{
    ErrorCode, Field, QueryShape, RequestHeader, SideShape, Status, layout_request,
};
use unicorrn_serve::{Client, ClientError, Image, Input, QuerySpec, Refusal, echo};

const LONG: Duration = Duration::from_secs(60);

fn connect(service: &str) -> Client {
    Client::connect(service).unwrap_or_else(|e| panic!("connect to {service}: {e}"))
}

/// A small img2pcd request and the echo confidence its answer must carry.
struct Pair {
    rgb: Vec<u8>,
    cloud: Vec<[f32; 3]>,
    queries: Vec<f32>,
}

impl Pair {
    fn new(salt: u8) -> Self {
        Self {
            rgb: (0..16 * 8 * 3)
                .map(|i| (i as u8).wrapping_mul(7) ^ salt)
                .collect(),
            cloud: (0..20).map(|i| [i as f32, f32::from(salt), -1.0]).collect(),
            queries: vec![1.0, 2.0, 15.0, 7.5, 0.0, 8.0],
        }
    }

    fn image(&self) -> Image<'_> {
        Image {
            width: 16,
            height: 8,
            rgb: &self.rgb,
        }
    }

    fn confidence(&self) -> f32 {
        echo::confidence(
            echo::digest(&self.rgb),
            echo::digest(bytemuck::cast_slice(&self.cloud)),
        )
    }

    fn send(&self, client: &mut Client) -> Result<unicorrn_serve::Ticket, ClientError> {
        client.send(
            Input::Image(self.image()),
            Input::Cloud(&self.cloud),
            QuerySpec::Explicit(&self.queries),
            LONG,
        )
    }

    /// The request as raw header + payload, for hostile edits.
    fn raw(&self) -> (RequestHeader, Vec<u8>) {
        let layout = layout_request(
            900,
            SideShape::Image {
                width: 16,
                height: 8,
            },
            SideShape::Cloud { points: 20 },
            QueryShape::Explicit { count: 3 },
        )
        .expect("small");
        let h = layout.header;
        let mut payload = vec![0u8; layout.payload_len];
        let mut put = |offset: u64, bytes: &[u8]| {
            payload[offset as usize..offset as usize + bytes.len()].copy_from_slice(bytes);
        };
        put(h.source_image.offset, &self.rgb);
        put(h.target_points.offset, bytemuck::cast_slice(&self.cloud));
        put(h.queries.offset, bytemuck::cast_slice(&self.queries));
        (h, payload)
    }
}

fn assert_echo(pair: &Pair, reply: &unicorrn_serve::Reply) {
    assert_eq!(reply.len(), 3);
    for i in 0..3 {
        let (query, matched, confidence) = reply.row(i).expect("3 rows");
        assert_eq!(query, &pair.queries[i * 2..i * 2 + 2]);
        assert_eq!(matched, &[query[0] + 1.0, query[1] + 2.0, query[0] + 3.0]);
        assert_eq!(confidence, pair.confidence());
    }
}

fn refusal(result: Result<unicorrn_serve::Reply, ClientError>) -> Refusal {
    match result {
        Err(ClientError::Refused(r)) => r,
        other => panic!("expected a refusal, got {other:?}"),
    }
}

#[test]
fn sixteen_concurrent_clients_each_get_their_own_correct_answers() {
    let service = unique_service("load");
    let dir = scratch(&service);
    let mut server = ServerProcess::start(&service, &dir, &["--queue", "16"]);
    // Every client's inputs differ (seed), and each checks every row against the echo of
    // its own inputs: a response delivered to the wrong client fails that client.
    let clients: Vec<_> = (0..16)
        .map(|seed| spawn_client(&service, seed, 6))
        .collect();
    for (seed, client) in clients.into_iter().enumerate() {
        let out = client.wait_with_output().expect("client ran");
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "client {seed} failed: {}\n{stdout}\nserver log:\n{}",
            String::from_utf8_lossy(&out.stderr),
            server.log()
        );
        assert_eq!(
            stdout.lines().filter(|l| l.starts_with("ok ")).count(),
            6,
            "client {seed}"
        );
    }
    assert!(server.is_running());
    assert_eq!(
        server.log().matches(" ok compute=").count(),
        96,
        "{}",
        server.log()
    );
}

#[test]
fn hostile_headers_get_error_responses_and_the_server_keeps_serving() {
    let service = unique_service("hostile");
    let dir = scratch(&service);
    let mut server = ServerProcess::start(&service, &dir, &[]);
    let mut client = connect(&service);
    let pair = Pair::new(3);
    type Edit = fn(&mut RequestHeader, &mut Vec<u8>);
    // Structural rules come from validation, value rules (the last three kinds) from the echo
    // handler's pass over the data: the codes are the same either way.
    let cases: [(&str, Edit, ErrorCode, Field); 23] = [
        (
            "points past the payload",
            |h, _| {
                h.target_point_count = 1_000;
                h.target_points.len = 12_000
            },
            ErrorCode::SectionOutOfBounds,
            Field::TargetPoints,
        ),
        (
            "a section past the payload",
            |h, _| h.queries.offset = 1 << 40,
            ErrorCode::SectionOutOfBounds,
            Field::Queries,
        ),
        (
            "an overflowing offset",
            |h, _| h.source_image.offset = u64::MAX,
            ErrorCode::SectionOutOfBounds,
            Field::SourceImage,
        ),
        (
            "zero width",
            |h, _| h.source_width = 0,
            ErrorCode::ZeroImageSize,
            Field::SourceImage,
        ),
        (
            "a huge image",
            |h, _| {
                h.source_width = u32::MAX;
                h.source_height = u32::MAX
            },
            ErrorCode::ImageTooLarge,
            Field::SourceImage,
        ),
        (
            "a huge query count",
            |h, _| h.query_count = u32::MAX,
            ErrorCode::TooManyQueries,
            Field::Queries,
        ),
        (
            "the wrong version",
            |h, _| h.version = 7,
            ErrorCode::UnsupportedVersion,
            Field::Header,
        ),
        (
            "not our magic",
            |h, _| h.magic = 0,
            ErrorCode::BadMagic,
            Field::Header,
        ),
        (
            "a NaN point",
            |h, p| {
                let at = h.target_points.offset as usize + 5 * 4;
                p[at..at + 4].copy_from_slice(&f32::NAN.to_ne_bytes());
            },
            ErrorCode::NonFinitePoint,
            Field::TargetPoints,
        ),
        (
            "an infinite query",
            |h, p| {
                let at = h.queries.offset as usize + 3 * 4;
                p[at..at + 4].copy_from_slice(&f32::NEG_INFINITY.to_ne_bytes());
            },
            ErrorCode::NonFiniteQuery,
            Field::Queries,
        ),
        (
            "a query right of the image",
            |h, p| {
                let at = h.queries.offset as usize + 4 * 4;
                p[at..at + 4].copy_from_slice(&16.5f32.to_ne_bytes());
            },
            ErrorCode::QueryOutsideImage,
            Field::Queries,
        ),
        (
            "overlapping sections",
            |h, _| h.queries.offset = h.target_points.offset,
            ErrorCode::SectionsOverlap,
            Field::Queries,
        ),
        (
            "a query just past x = W (the image's right edge)",
            |h, p| {
                let at = h.queries.offset as usize + 2 * 4;
                let past = f32::from_bits(16f32.to_bits() + 1);
                p[at..at + 4].copy_from_slice(&past.to_ne_bytes());
            },
            ErrorCode::QueryOutsideImage,
            Field::Queries,
        ),
        (
            "a truncated payload",
            |_, p| {
                p.pop();
            },
            ErrorCode::SectionOutOfBounds,
            Field::Queries,
        ),
        (
            "an unknown direction",
            |h, _| h.direction = 9,
            ErrorCode::UnknownDirection,
            Field::Header,
        ),
        (
            "an unknown query mode",
            |h, _| h.query_mode = 7,
            ErrorCode::UnknownQueryMode,
            Field::Header,
        ),
        (
            "a reserved flag",
            |h, _| h.flags = 1 << 31,
            ErrorCode::ReservedFlags,
            Field::Header,
        ),
        (
            "a NaN cycle radius",
            |h, _| {
                h.flags = unicorrn_serve::protocol::FLAG_CYCLE;
                h.cycle_radius = f32::NAN
            },
            ErrorCode::BadOption,
            Field::Header,
        ),
        (
            "a huge declared point count",
            |h, _| h.target_point_count = u32::MAX,
            ErrorCode::TooManyPoints,
            Field::TargetPoints,
        ),
        (
            "a misaligned float section",
            |h, _| h.target_points.offset += 1,
            ErrorCode::SectionMisaligned,
            Field::TargetPoints,
        ),
        (
            "a point section of the wrong length",
            |h, _| h.target_points.len -= 12,
            ErrorCode::SectionLengthMismatch,
            Field::TargetPoints,
        ),
        (
            "an image section of the wrong length",
            |h, _| h.source_image.len -= 3,
            ErrorCode::SectionLengthMismatch,
            Field::SourceImage,
        ),
        (
            "a grid step with explicit queries",
            |h, _| h.grid_step = 4,
            ErrorCode::BadGridStep,
            Field::Queries,
        ),
    ];
    for (what, edit, code, field) in cases {
        let (mut header, mut payload) = pair.raw();
        edit(&mut header, &mut payload);
        let r = refusal(client.request_raw(&header, &payload, LONG));
        assert_eq!(
            (r.status, r.code, r.field),
            (Status::Invalid, Some(code), Some(field)),
            "{what}"
        );
        assert!(server.is_running(), "the server died on {what}");
        // After each hostile request, a good one is still answered, on the same client.
        let (header, payload) = pair.raw();
        let reply = client.request_raw(&header, &payload, LONG);
        assert_echo(
            &pair,
            &reply.unwrap_or_else(|e| panic!("a valid request after {what}: {e}")),
        );
    }
    // The same rule's other side: x = W itself, the largest f32 below it, and -0.0, are on
    // the image.
    for x in [16.0, f32::from_bits(16f32.to_bits() - 1), -0.0] {
        let (header, mut payload) = pair.raw();
        let at = header.queries.offset as usize + 2 * 4;
        payload[at..at + 4].copy_from_slice(&x.to_ne_bytes());
        let reply = client.request_raw(&header, &payload, LONG);
        let reply = reply.unwrap_or_else(|e| panic!("a query at x = {x}: {e}"));
        assert_eq!(reply.row(1).expect("3 rows").0, &[x, 7.5]);
    }
    // The value rules name the offending float (points, queries) or query, as before.
    let (h, _) = pair.raw();
    let value_cases = [
        (
            h.target_points.offset + 7 * 4,
            f32::NAN,
            ErrorCode::NonFinitePoint,
            7,
        ),
        (
            h.queries.offset + 5 * 4,
            f32::INFINITY,
            ErrorCode::NonFiniteQuery,
            5,
        ),
        (
            h.queries.offset + 3 * 4,
            -0.5,
            ErrorCode::QueryOutsideImage,
            1,
        ),
    ];
    for (at, value, code, detail) in value_cases {
        let (header, mut payload) = pair.raw();
        let at = at as usize;
        payload[at..at + 4].copy_from_slice(&value.to_ne_bytes());
        let r = refusal(client.request_raw(&header, &payload, LONG));
        assert_eq!(
            (r.code, r.detail),
            (Some(code), detail),
            "{value} at byte {at}"
        );
    }
    // An empty payload with a header that claims sections.
    let (header, _) = pair.raw();
    let r = refusal(client.request_raw(&header, &[], LONG));
    assert_eq!(r.code, Some(ErrorCode::SectionOutOfBounds));
    // And a good request still gets its answer.
    let (header, payload) = pair.raw();
    assert_echo(
        &pair,
        &client.request_raw(&header, &payload, LONG).expect("valid"),
    );
    let ticket = pair.send(&mut client).expect("send");
    assert_echo(&pair, &client.receive(ticket).expect("valid"));
    assert!(server.is_running());
}

#[test]
fn a_full_queue_answers_busy_and_loses_nothing() {
    let service = unique_service("busy");
    let dir = scratch(&service);
    let server = ServerProcess::start(
        &service,
        &dir,
        &["--queue", "2", "--gate", dir.to_str().expect("utf-8")],
    );
    let pair = Pair::new(9);
    let mut clients: Vec<Client> = (0..5).map(|_| connect(&service)).collect();
    // The first request is held inside the handler…
    let first = pair.send(&mut clients[0]).expect("send");
    wait_for_file(&dir.join("started-1"), LONG);
    // …while four more arrive (each `send` returns once the request is in the server's
    // buffer). Then the gate opens: the server takes two into its queue and answers the
    // other two `busy` at once.
    let tickets: Vec<_> = clients[1..]
        .iter_mut()
        .map(|c| pair.send(c).expect("send"))
        .collect();
    std::fs::write(dir.join("open"), b"").expect("open the gate");
    assert_echo(&pair, &clients[0].receive(first).expect("the held request"));
    let (mut ok, mut busy) = (0, 0);
    for (client, ticket) in clients[1..].iter().zip(tickets) {
        match client.receive(ticket) {
            Ok(reply) => {
                assert_echo(&pair, &reply);
                ok += 1;
            }
            Err(ClientError::Refused(r)) if r.status == Status::Busy => busy += 1,
            Err(e) => panic!("neither an answer nor busy: {e}\n{}", server.log()),
        }
    }
    assert_eq!((ok, busy), (2, 2), "queue of 2: {}", server.log());
    // Busy clients can send again and are served.
    for client in &mut clients[1..] {
        let ticket = pair.send(client).expect("send");
        assert_echo(&pair, &client.receive(ticket).expect("served after busy"));
    }
}

/// Dead nodes of this service's clients that nobody has cleaned up yet.
fn dead_clients(service: &str) -> usize {
    let name = format!("unicorrn-client:{service}");
    let mut dead = 0;
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state
            && view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == name)
        {
            dead += 1;
        }
        CallbackProgression::Continue
    });
    dead
}

#[test]
fn a_client_killed_mid_request_leaves_the_server_serving_and_is_reclaimed() {
    let service = unique_service("sigkill");
    let dir = scratch(&service);
    let mut server =
        ServerProcess::start(&service, &dir, &["--gate", dir.to_str().expect("utf-8")]);
    let mut victims: Vec<_> = (0..3)
        .map(|seed| spawn_client(&service, seed, 50))
        .collect();
    // One victim's request is inside the handler; SIGKILL all three mid-request.
    wait_for_file(&dir.join("started-1"), LONG);
    for victim in &mut victims {
        victim.kill().expect("SIGKILL");
        victim.wait().expect("reap");
    }
    std::fs::write(dir.join("open"), b"").expect("open the gate");
    // The server's housekeeping (or any new node) reclaims the dead clients' resources.
    let started = std::time::Instant::now();
    while dead_clients(&service) > 0 {
        assert!(
            started.elapsed() < LONG,
            "dead clients never reclaimed: {}",
            server.log()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(server.is_running(), "{}", server.log());
    // All 16 client slots are usable again.
    let clients: Vec<_> = (10..26)
        .map(|seed| spawn_client(&service, seed, 2))
        .collect();
    for client in clients {
        let out = client.wait_with_output().expect("client ran");
        assert!(
            out.status.success(),
            "{}\n{}",
            String::from_utf8_lossy(&out.stderr),
            server.log()
        );
    }
    assert!(server.is_running());
}

#[test]
fn a_killed_server_gives_a_clear_error_and_clients_reconnect_to_its_successor() {
    let service = unique_service("restart");
    let dir = scratch(&service);
    let mut first = ServerProcess::start(&service, &dir, &[]);
    let pair = Pair::new(1);
    let mut client = connect(&service);
    let ticket = pair.send(&mut client).expect("send");
    assert_echo(&pair, &client.receive(ticket).expect("first server"));
    first.kill();
    let err = pair.send(&mut client).and_then(|t| client.receive(t));
    assert!(
        matches!(err, Err(ClientError::ServerGone | ClientError::NoServer)),
        "expected a clear error, got {err:?}"
    );
    let _second = ServerProcess::start(&service, &dir, &[]);
    let mut client = connect(&service);
    let ticket = pair.send(&mut client).expect("send");
    assert_echo(
        &pair,
        &client.receive(ticket).expect("the restarted server"),
    );
}
