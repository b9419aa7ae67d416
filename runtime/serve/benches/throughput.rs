//! End-to-end requests per second with the tiny fixture model (`UNICORRN_FIXTURE_DIR`, else
//! `shared/fixtures/tiny` next to the repository) from 1, 4 and 16 clients, each a thread with
//! its own connection, sending img2pcd requests (a 160x120 frame against 2000 map points,
//! 64 pixel queries) back to back.
//!
//! `cargo bench -p unicorrn-serve --bench throughput`.
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "a benchmark"
)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use unicorrn_serve::{Client, Image, QuerySpec};

const TESTKIT: &str = env!("CARGO_BIN_EXE_unicorrn-serve-testkit");
/// Requests per measurement, split over the clients.
const TOTAL: usize = 96;

fn fixture_dir() -> PathBuf {
    std::env::var_os("UNICORRN_FIXTURE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures/tiny")
        })
}

fn one_client(service: &str, requests: usize, salt: u8) -> Duration {
    let mut client = Client::connect(service).expect("connect");
    let (w, h) = (160u32, 120u32);
    let rgb: Vec<u8> = (0..w * h * 3)
        .map(|i| (i as u8).wrapping_mul(13) ^ salt)
        .collect();
    let cloud: Vec<[f32; 3]> = (0..2000)
        .map(|i| {
            let t = i as f32 * 0.01;
            [t.sin(), t.cos(), t * 0.1]
        })
        .collect();
    let queries: Vec<f32> = (0..64)
        .flat_map(|i| [(i * 2) as f32, (i % 100) as f32])
        .collect();
    let image = Image {
        width: w,
        height: h,
        rgb: &rgb,
    };
    let started = Instant::now();
    for _ in 0..requests {
        let reply = client
            .locate(
                image,
                &cloud,
                QuerySpec::Explicit(&queries),
                Duration::from_secs(300),
            )
            .expect("served");
        assert_eq!(reply.len(), 64);
    }
    started.elapsed()
}

fn main() {
    unicorrn_serve::quiet_iceoryx2_logs();
    let dir = fixture_dir();
    let service = format!("unicorrn-throughput-{}", std::process::id());
    let mut server = Command::new(TESTKIT)
        .args(["model-server", &service])
        .arg(dir.join("config.json"))
        .arg(dir.join("weights.safetensors"))
        .arg("--quiet")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("testkit runs");
    let mut line = String::new();
    BufReader::new(server.stdout.take().expect("piped"))
        .read_line(&mut line)
        .expect("ready");
    assert_eq!(line.trim(), "ready");
    // Warm up: page in the weights, grow the client segment.
    one_client(&service, 3, 0);
    println!("tiny model, img2pcd 160x120 + 2000 points, 64 queries, {TOTAL} requests per row");
    for clients in [1usize, 4, 16] {
        let per_client = TOTAL / clients;
        let started = Instant::now();
        let threads: Vec<_> = (0..clients)
            .map(|c| {
                let service = service.clone();
                std::thread::spawn(move || one_client(&service, per_client, c as u8))
            })
            .collect();
        let mut slowest = Duration::ZERO;
        for t in threads {
            slowest = slowest.max(t.join().expect("client thread"));
        }
        let wall = started.elapsed();
        let n = per_client * clients;
        println!(
            "{clients:>2} clients: {n} requests in {:.2} s = {:.1} requests/s (mean latency {:.1} ms per client request)",
            wall.as_secs_f64(),
            n as f64 / wall.as_secs_f64(),
            slowest.as_secs_f64() * 1e3 / per_client as f64,
        );
    }
    let _ = server.kill();
    let _ = server.wait();
}
