//! What the test binaries of the `unicorrn` command share: where the repository's inputs
//! are, a temporary directory removed on drop, and paths as the `&str` arguments of a run.
//! Each test file takes it in with `mod support;` and uses the part it needs.

#![allow(
    dead_code,
    reason = "each test binary uses its own part of this module"
)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The repository's root.
pub(crate) fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `tests/hostile/<name>`, which must exist.
pub(crate) fn hostile(name: &str) -> PathBuf {
    let p = repo().join("tests/hostile").join(name);
    assert!(p.is_file(), "{} is missing", p.display());
    p
}

/// `tests/assets/<name>`, which must exist.
pub(crate) fn asset(name: &str) -> PathBuf {
    let p = repo().join("tests/assets").join(name);
    assert!(p.is_file(), "{} is missing", p.display());
    p
}

/// `<name>` in the tiny fixture directory (`UNICORRN_FIXTURE_DIR`, default
/// `shared/fixtures/tiny` next to the repository), which must exist.
pub(crate) fn fixture(name: &str) -> PathBuf {
    let dir = std::env::var_os("UNICORRN_FIXTURE_DIR")
        .map_or_else(|| repo().join("../shared/fixtures/tiny"), PathBuf::from);
    let p = dir.join(name);
    assert!(
        p.is_file(),
        "{} is missing (set UNICORRN_FIXTURE_DIR)",
        p.display()
    );
    p
}

/// A directory under the system temp dir, unique per test binary, process and call, removed
/// on drop.
pub(crate) struct TempDir(pub(crate) PathBuf);

impl TempDir {
    pub(crate) fn new(label: &str) -> Self {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!(
            "unicorrn-{}-{}-{n}-{label}",
            env!("CARGO_CRATE_NAME"),
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    pub(crate) fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }

    /// Writes `bytes` to `<dir>/<name>`; returns that path.
    pub(crate) fn write(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let p = self.path(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A test path as a command-line argument.
pub(crate) fn s(p: &Path) -> &str {
    p.to_str().expect("test paths are UTF-8")
}
