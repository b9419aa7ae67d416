//! Real processes for the fault tests: the testkit server and clients, one unique service name
//! per test so tests run in parallel and leftovers of a crashed run never collide.

#![allow(dead_code, reason = "each test file uses a different part")]
#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "tests"
)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

pub(crate) const TESTKIT: &str = env!("CARGO_BIN_EXE_unicorrn-serve-testkit");

/// `unicorrn-test-<tag>-<pid>-<n>`.
pub(crate) fn unique_service(tag: &str) -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!("unicorrn-test-{tag}-{}-{n}", std::process::id())
}

/// A scratch directory for one test (gate files, logs).
pub(crate) fn scratch(service: &str) -> PathBuf {
    let dir = std::env::temp_dir()
        .join("unicorrn-serve-tests")
        .join(service);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("the temp dir is writable");
    dir
}

/// A testkit server process, killed when dropped.
pub(crate) struct ServerProcess {
    pub(crate) child: Child,
    pub(crate) log: PathBuf,
}

impl ServerProcess {
    /// Starts `testkit server SERVICE extra…` and waits for its `ready` line.
    pub(crate) fn start(service: &str, dir: &std::path::Path, extra: &[&str]) -> Self {
        let log = unique_file(dir.join("server.log"));
        let stderr = std::fs::File::create(&log).expect("log file");
        let mut child = Command::new(TESTKIT)
            .arg("server")
            .arg(service)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("the testkit binary runs");
        let stdout = child.stdout.take().expect("piped");
        let mut line = String::new();
        BufReader::new(stdout)
            .read_line(&mut line)
            .expect("read ready");
        assert_eq!(
            line.trim(),
            "ready",
            "server did not start; log: {}",
            read(&log)
        );
        Self { child, log }
    }

    /// `true` while the process runs.
    pub(crate) fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// SIGKILL and reap (a zombie would still hold its iceoryx2 resources).
    pub(crate) fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    pub(crate) fn log(&self) -> String {
        read(&self.log)
    }
}

impl Drop for ServerProcess {
    /// SIGTERM first, so the server removes its services; SIGKILL if it does not exit.
    fn drop(&mut self) {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let started = Instant::now();
        while started.elapsed() < Duration::from_secs(5) {
            if !matches!(self.child.try_wait(), Ok(None)) {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        self.kill();
    }
}

fn unique_file(path: PathBuf) -> PathBuf {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!("server-{n}.log"))
}

pub(crate) fn read(path: &std::path::Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// Spawns `testkit client SERVICE SEED REQUESTS` with its output captured.
pub(crate) fn spawn_client(service: &str, seed: u64, requests: u64) -> Child {
    Command::new(TESTKIT)
        .args(["client", service, &seed.to_string(), &requests.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the testkit binary runs")
}

/// Waits until `path` exists; panics after `limit` (a hung server, not a slow one).
pub(crate) fn wait_for_file(path: &std::path::Path, limit: Duration) {
    let started = Instant::now();
    while !path.exists() {
        assert!(
            started.elapsed() < limit,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}
