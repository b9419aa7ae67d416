//! The Python client (`python/unicorrn_client.py`, on the PyPI `iceoryx2` package) against a
//! real server: `python/test_client.py` checks every row of its answers and the error codes
//! of hostile requests.
//!
//! The interpreter is `$UNICORRN_PYTHON` (`.ci/run` points it at the virtual environment it
//! creates with `iceoryx2` installed), else `python3`. Without an interpreter that can import
//! `iceoryx2` the test is skipped with a message, unless `UNICORRN_REQUIRE_PYTHON=1` (set by
//! CI) makes that a failure.

#![allow(
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "tests"
)]

mod common;

use std::path::Path;
use std::process::Command;

use common::{ServerProcess, scratch, unique_service};

#[test]
fn the_python_client_gets_checked_answers_and_error_codes() {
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
        return;
    }
    let service = unique_service("python");
    let dir = scratch(&service);
    let mut server = ServerProcess::start(&service, &dir, &[]);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/test_client.py");
    let out = Command::new(&python)
        .arg(&script)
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
