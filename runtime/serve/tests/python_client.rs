//! The Python client (`unicorrn.client`, `runtime/python/python/unicorrn/client.py`, on the
//! PyPI `iceoryx2` package) against a real server: `python/test_client.py` checks every row of its answers and the error codes
//! of hostile requests, and that a server killed mid-request is reported as gone.
//!
//! The interpreter is `$UNICORRN_PYTHON` (`.ci/run` points it at the virtual environment it
//! creates with `iceoryx2` installed), else `python3`. Without an interpreter that can import
//! `iceoryx2` the tests are skipped with a message, unless `UNICORRN_REQUIRE_PYTHON=1` (set by
//! CI) makes that a failure.

#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "tests"
)]

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{ServerProcess, scratch, unique_service, wait_for_file};

/// The interpreter to test with, or `None` (skip) when it cannot import `iceoryx2`.
fn python() -> Option<String> {
    let python = std::env::var("UNICORRN_PYTHON").unwrap_or_else(|_| "python3".to_owned());
    let required = std::env::var("UNICORRN_REQUIRE_PYTHON").is_ok_and(|v| v == "1");
    let importable = Command::new(&python)
        .args(["-c", "import iceoryx2"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !importable {
        assert!(
            !required,
            "{python} cannot import iceoryx2, and UNICORRN_REQUIRE_PYTHON=1"
        );
        eprintln!(
            "skipped: {python} cannot import iceoryx2 (set UNICORRN_PYTHON to a venv with it)"
        );
        return None;
    }
    Some(python)
}

fn script() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("python/test_client.py")
}

/// `python test_client.py`, importing `unicorrn.client` from the package's sources (the
/// `unicorrn` package imports its native module only when a model class is first used, so
/// the client imports without a built wheel).
fn client_script(python: &str) -> Command {
    let package = Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/python");
    let mut path = std::ffi::OsString::from(package);
    if let Some(outer) = std::env::var_os("PYTHONPATH").filter(|p| !p.is_empty()) {
        path.push(":");
        path.push(outer);
    }
    let mut command = Command::new(python);
    command.env("PYTHONPATH", path).arg(script());
    command
}

#[test]
fn the_python_client_gets_checked_answers_and_error_codes() {
    let Some(python) = python() else {
        return;
    };
    let service = unique_service("python");
    let dir = scratch(&service);
    let mut server = ServerProcess::start(&service, &dir, &[]);
    let out = client_script(&python)
        .args(["--service", &service])
        .output()
        .expect("python runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}\nserver log:\n{}",
        String::from_utf8_lossy(&out.stderr),
        server.log()
    );
    assert!(stdout.contains("checks passed"), "{stdout}");
    assert!(server.is_running());
}

/// The server holds the Python client's request (the gate) and is SIGKILLed: the client
/// reclaims the dead node itself and says `ServerGone` instead of waiting out its 60 s
/// timeout (no other process is there to clean up).
#[test]
fn the_python_client_reports_a_killed_server() {
    let Some(python) = python() else {
        return;
    };
    let service = unique_service("python-kill");
    let dir = scratch(&service);
    let gate = dir.join("gate");
    std::fs::create_dir_all(&gate).expect("gate dir");
    let gate_arg = gate.to_str().expect("a UTF-8 temp path");
    let mut server = ServerProcess::start(&service, &dir, &["--gate", gate_arg]);
    let client = client_script(&python)
        .args(["--service", &service, "--expect-server-gone"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python runs");
    wait_for_file(&gate.join("started-1"), Duration::from_secs(60));
    server.kill();
    let out = client.wait_with_output().expect("python ran");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("server gone reported"),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The Python client's frame tags against the tiny fixture model: a miss, then a hit with
/// the same rows, then a reused id missing again.
#[test]
fn the_python_client_tags_frames_for_the_feature_cache() {
    let Some(python) = python() else {
        return;
    };
    let fixtures = std::env::var_os("UNICORRN_FIXTURE_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures/tiny")
        });
    let service = unique_service("python-cache");
    let dir = scratch(&service);
    let log = dir.join("server.log");
    let mut server = Command::new(common::TESTKIT)
        .args(["model-server", &service])
        .arg(fixtures.join("config.json"))
        .arg(fixtures.join("weights.safetensors"))
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).expect("log"))
        .spawn()
        .expect("testkit runs");
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(server.stdout.take().expect("piped")),
        &mut line,
    )
    .expect("ready");
    assert_eq!(line.trim(), "ready", "{}", common::read(&log));
    let out = client_script(&python)
        .args(["--service", &service, "--model"])
        .output()
        .expect("python runs");
    let _ = server.kill();
    let _ = server.wait();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && stdout.contains("cache checks passed"),
        "{stdout}\n{}\nserver log:\n{}",
        String::from_utf8_lossy(&out.stderr),
        common::read(&log)
    );
}
