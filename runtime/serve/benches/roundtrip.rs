//! Round trip of a request the server only validates (structurally: nothing of the payload is
//! read) and answers (no forward), against a bare iceoryx2 ping-pong of the same payload and
//! response sizes, both across processes on this machine. Requests to the two servers
//! alternate, so both see the same machine load.
//!
//! Both sides do the same work outside the protocol: the client copies its inputs into the
//! loaned request once, the server loans a response of the same number of floats, both wake
//! the other through an event service, and the client copies the response out.
//!
//! `cargo bench -p unicorrn-serve --bench roundtrip` prints the medians per size.
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a benchmark"
)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use unicorrn_serve::{Client, Image, Input, QuerySpec};

const TESTKIT: &str = env!("CARGO_BIN_EXE_unicorrn-serve-testkit");
const QUERIES: usize = 1024;

struct Case {
    name: &'static str,
    width: u32,
    height: u32,
    /// A second image of the same size instead of a cloud.
    two_images: bool,
    points: usize,
    iterations: usize,
}

const CASES: [Case; 3] = [
    // A VGA keyframe against a local map of 25 k points: 1.23 MB.
    Case {
        name: "1.2 MB img2pcd (640x480 + 25k points)",
        width: 640,
        height: 480,
        two_images: false,
        points: 25_000,
        iterations: 400,
    },
    // Two 1632x816 frames: 7.99 MB.
    Case {
        name: "8 MB img2img (2 x 1632x816)",
        width: 1632,
        height: 816,
        two_images: true,
        points: 0,
        iterations: 150,
    },
    // A 1280x960 frame against 360 k map points: 8.01 MB. Validation is structural, so none
    // of the points is read (the handler checks them finite where it reads them).
    Case {
        name: "8 MB img2pcd (1280x960 + 360k points)",
        width: 1280,
        height: 960,
        two_images: false,
        points: 360_000,
        iterations: 150,
    },
];

fn spawn(args: &[&str]) -> Child {
    let mut child = Command::new(TESTKIT)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the testkit binary runs");
    let mut line = String::new();
    let stdout = child.stdout.take().expect("piped");
    BufReader::new(stdout)
        .read_line(&mut line)
        .expect("ready line");
    assert_eq!(line.trim(), "ready");
    child
}

/// The bare client: `[u8]` requests, `[f32]` responses, no headers.
struct Bare {
    _node: Node<ipc::Service>,
    port: iceoryx2::port::client::Client<ipc::Service, [u8], (), [f32], ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
}

impl Bare {
    fn connect(service: &str) -> Self {
        let node = NodeBuilder::new().create::<ipc::Service>().expect("node");
        let name = |s: String| ServiceName::new(&s).expect("name");
        let rr = node
            .service_builder(&name(service.to_owned()))
            .request_response::<[u8], [f32]>()
            .open()
            .expect("the bare server created it");
        let port = rr
            .client_builder()
            .initial_max_slice_len(1 << 12)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .expect("client");
        let event = |suffix: &str| {
            node.service_builder(&name(format!("{service}/{suffix}")))
                .event()
                .open()
                .expect("event")
        };
        let notifier = event("wake-server")
            .notifier_builder()
            .create()
            .expect("notifier");
        let listener = event("wake-client")
            .listener_builder()
            .create()
            .expect("listener");
        Self {
            _node: node,
            port,
            notifier,
            listener,
        }
    }

    fn round_trip(&self, payload: &[u8]) -> Vec<f32> {
        let request = self.port.loan_slice_uninit(payload.len()).expect("loan");
        let pending = request.write_from_slice(payload).send().expect("send");
        self.notifier.notify().expect("notify");
        loop {
            if let Some(response) = pending.receive().expect("receive") {
                return response.payload().to_vec();
            }
            self.listener
                .timed_wait(|_| {}, Duration::from_secs(5))
                .expect("wait");
        }
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    set_log_level_from_env_or(LogLevel::Error);
    let pid = std::process::id();
    println!(
        "round trip, client and server in separate processes, medians over alternating requests"
    );
    for (c, case) in CASES.iter().enumerate() {
        let (w, h) = (case.width, case.height);
        let rgb: Vec<u8> = (0..(w * h * 3) as usize)
            .map(|i| (i * 31 % 251) as u8)
            .collect();
        let cloud: Vec<[f32; 3]> = (0..case.points).map(|i| [i as f32, 1.0, 2.0]).collect();
        let queries: Vec<f32> = (0..QUERIES)
            .flat_map(|i| [(i % w as usize) as f32, (i / w as usize) as f32])
            .collect();
        let image = Image {
            width: w,
            height: h,
            rgb: &rgb,
        };
        let target = if case.two_images {
            Input::Image(image)
        } else {
            Input::Cloud(&cloud)
        };
        let row_floats = if case.two_images { 5 } else { 6 };
        // The bare request carries the same bytes in one block.
        let mut bare_payload = rgb.clone();
        if case.two_images {
            bare_payload.extend_from_slice(&rgb);
        } else {
            bare_payload.extend_from_slice(bytemuck::cast_slice(&cloud));
        }
        bare_payload.extend_from_slice(bytemuck::cast_slice(&queries));

        let ours_name = format!("unicorrn-bench-{pid}-{c}");
        let bare_name = format!("unicorrn-bench-bare-{pid}-{c}");
        let mut ours_server = spawn(&["server", &ours_name, "--validate-only", "--quiet"]);
        let floats = (QUERIES * row_floats).to_string();
        let mut bare_server = spawn(&["bare-server", &bare_name, &floats]);
        let mut client = Client::connect(&ours_name).expect("connect");
        let bare = Bare::connect(&bare_name);

        let (mut ours, mut plain) = (Vec::new(), Vec::new());
        let warm_up = 20;
        for i in 0..case.iterations + warm_up {
            let t = Instant::now();
            let reply = client
                .request(
                    Input::Image(image),
                    target,
                    QuerySpec::Explicit(&queries),
                    Duration::from_secs(10),
                )
                .expect("validate-only request");
            let ours_us = t.elapsed().as_secs_f64() * 1e6;
            assert_eq!(reply.rows.len(), QUERIES * row_floats);
            let t = Instant::now();
            let rows = bare.round_trip(&bare_payload);
            let bare_us = t.elapsed().as_secs_f64() * 1e6;
            assert_eq!(rows.len(), QUERIES * row_floats);
            if i >= warm_up {
                ours.push(ours_us);
                plain.push(bare_us);
            }
        }
        for v in [&mut ours, &mut plain] {
            v.sort_by(f64::total_cmp);
        }
        let (m_ours, m_bare) = (percentile(&ours, 0.5), percentile(&plain, 0.5));
        println!(
            "{:<40} bytes={:>9}  bare: median {:>8.1} us (p10 {:>8.1}, p90 {:>8.1})  ours: median {:>8.1} us (p10 {:>8.1}, p90 {:>8.1})  overhead {:>+7.1} us  [{} requests each]",
            case.name,
            bare_payload.len(),
            m_bare,
            percentile(&plain, 0.1),
            percentile(&plain, 0.9),
            m_ours,
            percentile(&ours, 0.1),
            percentile(&ours, 0.9),
            m_ours - m_bare,
            case.iterations,
        );
        drop(client);
        drop(bare);
        for server in [&mut ours_server, &mut bare_server] {
            let _ = server.kill();
            let _ = server.wait();
        }
    }
}
