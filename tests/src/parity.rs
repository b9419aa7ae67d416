//! The parity harness for tests: [`unicorrn_model::parity`] (the one `unicorrn parity` runs
//! too) with the fixture directory taken from the environment, and every read that cannot
//! succeed turned into a panic naming the fixture and the tensor.

use std::path::{Path, PathBuf};

use unicorrn_model::parity;
use unicorrn_model::{ForwardOptions, ModelConfig, SafetensorsFile};
use unicorrn_ptv3::{OrderSchedule, PointBatch};
use unicorrn_tensor::Mat;

pub use unicorrn_model::parity::{ParityTable, Recorded, Recorder, Row, Side, TOLERANCE};

/// Environment variable naming the fixture directory.
pub const FIXTURE_ENV: &str = "UNICORRN_FIXTURE_DIR";

/// The four directions, each with a fixture file of its own.
pub const DIRECTIONS: [&str; 4] = ["img2img", "img2pcd", "pcd2img", "pcd2pcd"];

/// Every fixture file: the four directions, then the three with a point cloud recorded again
/// without shuffling.
pub const FIXTURE_FILES: [&str; 7] = [
    "img2img",
    "img2pcd",
    "pcd2img",
    "pcd2pcd",
    "img2pcd_noshuffle",
    "pcd2img_noshuffle",
    "pcd2pcd_noshuffle",
];

/// A fixture directory: `config.json`, `weights.safetensors` and one file per direction.
pub struct FixtureDir {
    inner: parity::FixtureDir,
}

impl FixtureDir {
    /// The directory named by `UNICORRN_FIXTURE_DIR`, or `../shared/fixtures/tiny` relative to
    /// the repository root.
    ///
    /// # Panics
    /// When the directory or its `config.json` is absent: a parity test must never pass
    /// silently for want of fixtures. The message says where it looked.
    pub fn from_env() -> Self {
        let path = match std::env::var_os(FIXTURE_ENV) {
            Some(p) => PathBuf::from(p),
            None => crate::repo_root().join("../shared/fixtures/tiny"),
        };
        Self::at(path)
    }

    /// The set `name` beside [`from_env`](Self::from_env)'s (e.g. `tiny-stage1`).
    ///
    /// # Panics
    /// As [`from_env`](Self::from_env).
    pub fn sibling(name: &str) -> Self {
        let here = Self::from_env();
        let parent = here
            .path()
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        Self::at(parent.join(name))
    }

    /// The fixture directory at `path`.
    ///
    /// # Panics
    /// As [`from_env`](Self::from_env).
    pub fn at(path: PathBuf) -> Self {
        assert!(
            path.join("config.json").is_file() && path.join("weights.safetensors").is_file(),
            "parity fixtures not found: looked for config.json and weights.safetensors in `{}` \
             (set {FIXTURE_ENV} to a fixture directory)",
            path.display()
        );
        let inner = parity::FixtureDir::open(path).unwrap_or_else(|e| panic!("{e}"));
        Self { inner }
    }

    /// The harness's own view of it.
    pub fn inner(&self) -> &parity::FixtureDir {
        &self.inner
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        self.inner.path()
    }

    /// `config.json` as JSON, for tests that edit it.
    ///
    /// # Panics
    /// When it is not valid JSON.
    pub fn config(&self) -> serde_json::Value {
        let p = self.path().join("config.json");
        let text =
            std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("read {}: {e}", p.display()));
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("parse {}: {e}", p.display()))
    }

    /// The config file `name`, parsed.
    ///
    /// # Panics
    /// When it cannot be read or parsed.
    pub fn model_config(&self, name: &str) -> ModelConfig {
        self.inner.config(name).unwrap_or_else(|e| panic!("{e}"))
    }

    /// The weights file, mapped anew (so that it can outlive the directory value).
    ///
    /// # Panics
    /// When it cannot be opened.
    pub fn weights(&self) -> SafetensorsFile {
        let p = self.path().join("weights.safetensors");
        SafetensorsFile::open(&p).unwrap_or_else(|e| panic!("{e}"))
    }

    /// The fixture of one direction (`"img2img"`, `"pcd2pcd_noshuffle"`, …), if present.
    ///
    /// # Panics
    /// When it is present and malformed.
    pub fn direction(&self, name: &str) -> Option<Fixture> {
        let fixture = self.inner.direction(name).unwrap_or_else(|e| panic!("{e}"));
        fixture.map(Fixture)
    }

    /// The fixtures of the directions `names`, in that order.
    ///
    /// # Panics
    /// When one is missing or malformed.
    pub fn directions(&self, names: &[&str]) -> Vec<Fixture> {
        names
            .iter()
            .map(|d| {
                self.direction(d)
                    .unwrap_or_else(|| panic!("fixture `{d}` missing"))
            })
            .collect()
    }
}

/// One direction's recorded inputs, intermediates and outputs.
pub struct Fixture(parity::Fixture);

/// `result`'s value, or a panic with its error (which names the fixture and the tensor).
fn or_panic<T>(result: Result<T, parity::ParityError>) -> T {
    result.unwrap_or_else(|e| panic!("{e}"))
}

impl Fixture {
    /// The harness's own view of it.
    pub fn inner(&self) -> &parity::Fixture {
        &self.0
    }

    /// The direction's name.
    pub fn name(&self) -> &str {
        self.0.name()
    }

    /// Whether the fixture records `key`.
    pub fn has(&self, key: &str) -> bool {
        self.0.has(key)
    }

    /// Every recorded tensor's name, sorted.
    pub fn keys(&self) -> Vec<String> {
        self.0.keys()
    }

    /// The header's `__metadata__` entry `key`.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.0.meta(key)
    }

    /// A float tensor. Panics when absent or not F32.
    pub fn f32(&self, key: &str) -> Recorded<f32> {
        or_panic(self.0.f32(key))
    }

    /// An integer tensor, widened to i64. Panics when absent or not I64/I32.
    pub fn i64(&self, key: &str) -> Recorded<i64> {
        or_panic(self.0.i64(key))
    }

    /// A byte tensor. Panics when absent or not U8.
    pub fn u8(&self, key: &str) -> Recorded<u8> {
        or_panic(self.0.u8(key))
    }

    /// A float tensor as a matrix (last dimension as columns). Panics as [`Fixture::f32`].
    pub fn mat(&self, key: &str) -> Mat {
        or_panic(self.0.mat(key))
    }

    /// Side `"src"` or `"tgt"` as the model takes it. Panics when it is not recorded.
    pub fn side(&self, side: &str) -> Side {
        or_panic(self.0.side(side))
    }

    /// The cloud of side `side`. Panics when it is not recorded or invalid.
    pub fn cloud(&self, side: &str) -> PointBatch {
        or_panic(self.0.cloud(side))
    }

    /// The recorded serialization orders of cloud `prefix`. Panics when one is malformed.
    pub fn schedule(&self, prefix: &str, stages: usize) -> OrderSchedule {
        or_panic(self.0.schedule(prefix, stages))
    }

    /// Reference-mode options (see [`parity::Fixture::reference_options`]).
    pub fn reference_options(&self, stages: usize) -> ForwardOptions {
        or_panic(self.0.reference_options(stages))
    }
}

/// Prints the table and panics if any row failed (or if there is no row at all).
///
/// # Panics
/// As said.
pub fn assert_all_pass(table: &ParityTable) {
    println!("{}", table.render());
    assert!(
        !table.rows().is_empty(),
        "the parity table is empty: nothing was compared"
    );
    let failed = table.failed();
    assert!(
        failed.is_empty(),
        "{} tensor(s) outside tolerance: {failed:?}\n{}",
        failed.len(),
        table.render()
    );
}
