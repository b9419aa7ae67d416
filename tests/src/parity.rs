//! The parity harness: fixtures made with the official PyTorch code, read by tensor name and
//! compared with ours under one tolerance, `max |ours − ref| ≤ 1e-4 · max(1, max |ref|)`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use unicorrn_model::SafetensorsFile;

/// Relative tolerance of every parity comparison.
pub const TOLERANCE: f32 = 1e-4;

/// Environment variable naming the fixture directory.
pub const FIXTURE_ENV: &str = "UNICORRN_FIXTURE_DIR";

/// A fixture directory: `config.json`, `weights.safetensors` and one file per direction.
pub struct FixtureDir {
    path: PathBuf,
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
        assert!(
            path.join("config.json").is_file() && path.join("weights.safetensors").is_file(),
            "parity fixtures not found: looked for config.json and weights.safetensors in `{}` \
             (set {FIXTURE_ENV} to a fixture directory)",
            path.display()
        );
        Self { path }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `config.json`, parsed.
    ///
    /// # Panics
    /// When it is not valid JSON.
    pub fn config(&self) -> serde_json::Value {
        let p = self.path.join("config.json");
        let text =
            std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("read {}: {e}", p.display()));
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("parse {}: {e}", p.display()))
    }

    /// The weights file.
    ///
    /// # Panics
    /// When it cannot be opened.
    pub fn weights(&self) -> SafetensorsFile {
        open(&self.path.join("weights.safetensors"))
    }

    /// The fixture of one direction (`"img2img"`, `"pcd2pcd_noshuffle"`, …), if present.
    pub fn direction(&self, name: &str) -> Option<Fixture> {
        let p = self.path.join(format!("{name}.safetensors"));
        p.is_file().then(|| Fixture {
            name: name.to_owned(),
            file: open(&p),
        })
    }
}

fn open(p: &Path) -> SafetensorsFile {
    SafetensorsFile::open(p).unwrap_or_else(|e| panic!("{e}"))
}

/// One direction's recorded inputs, intermediates and outputs.
pub struct Fixture {
    name: String,
    file: SafetensorsFile,
}

/// A recorded tensor, converted to f32 / i64.
#[derive(Clone, Debug)]
pub struct Recorded<T> {
    /// Shape, outermost first.
    pub shape: Vec<usize>,
    /// Elements, row-major.
    pub data: Vec<T>,
}

impl Fixture {
    /// The direction's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether the fixture records `key`.
    pub fn has(&self, key: &str) -> bool {
        self.file.raw(key).is_some()
    }

    /// A float tensor.
    ///
    /// # Panics
    /// When absent or not F32.
    pub fn f32(&self, key: &str) -> Recorded<f32> {
        let raw = self
            .file
            .raw(key)
            .unwrap_or_else(|| panic!("{}: no tensor `{key}`", self.name));
        assert_eq!(raw.dtype, "F32", "{}: `{key}` is {}", self.name, raw.dtype);
        let data = raw
            .bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Recorded {
            shape: raw.shape.to_vec(),
            data,
        }
    }

    /// An integer tensor (I64 or I32), widened to i64.
    ///
    /// # Panics
    /// When absent or of another type.
    pub fn i64(&self, key: &str) -> Recorded<i64> {
        let raw = self
            .file
            .raw(key)
            .unwrap_or_else(|| panic!("{}: no tensor `{key}`", self.name));
        let data = match raw.dtype {
            "I64" => raw
                .bytes
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect(),
            "I32" => raw
                .bytes
                .chunks_exact(4)
                .map(|c| i64::from(i32::from_le_bytes(c.try_into().expect("4 bytes"))))
                .collect(),
            other => panic!(
                "{}: `{key}` is {other}, expected an integer type",
                self.name
            ),
        };
        Recorded {
            shape: raw.shape.to_vec(),
            data,
        }
    }

    /// A byte tensor (U8).
    ///
    /// # Panics
    /// When absent or of another type.
    pub fn u8(&self, key: &str) -> Recorded<u8> {
        let raw = self
            .file
            .raw(key)
            .unwrap_or_else(|| panic!("{}: no tensor `{key}`", self.name));
        assert_eq!(raw.dtype, "U8", "{}: `{key}` is {}", self.name, raw.dtype);
        Recorded {
            shape: raw.shape.to_vec(),
            data: raw.bytes.to_vec(),
        }
    }

    /// The header's `__metadata__` entry `key`.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.file.metadata().get(key).map(String::as_str)
    }
}

/// One line of the parity table.
#[derive(Clone, Debug)]
pub struct Row {
    /// `direction/tensor`.
    pub name: String,
    /// `max |ours − ref|`.
    pub max_abs: f32,
    /// `max_abs / max(1, max |ref|)`.
    pub max_rel: f32,
    /// Whether it is within [`TOLERANCE`] (and the shapes agree).
    pub pass: bool,
    /// What went wrong beyond the numbers (a shape mismatch, NaN).
    pub note: String,
}

/// The comparisons of one test, printed as a table.
#[derive(Default)]
pub struct ParityTable {
    rows: Vec<Row>,
}

impl ParityTable {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// Compares `ours` with the recorded `reference` (same element order).
    pub fn compare(&mut self, name: impl Into<String>, ours: &[f32], reference: &Recorded<f32>) {
        let name = name.into();
        if ours.len() != reference.data.len() {
            self.rows.push(Row {
                name,
                max_abs: f32::INFINITY,
                max_rel: f32::INFINITY,
                pass: false,
                note: format!(
                    "{} elements, reference has {} (shape {:?})",
                    ours.len(),
                    reference.data.len(),
                    reference.shape
                ),
            });
            return;
        }
        let scale = reference.data.iter().fold(1.0f32, |m, v| m.max(v.abs()));
        let mut max_abs = 0.0f32;
        let mut nan = false;
        for (a, b) in ours.iter().zip(&reference.data) {
            let d = (a - b).abs();
            nan |= d.is_nan();
            max_abs = max_abs.max(d);
        }
        let max_rel = max_abs / scale;
        let pass = !nan && max_rel <= TOLERANCE;
        self.rows.push(Row {
            name,
            max_abs,
            max_rel,
            pass,
            note: if nan { "NaN".into() } else { String::new() },
        });
    }

    /// Compares integer tensors exactly.
    pub fn compare_exact(
        &mut self,
        name: impl Into<String>,
        ours: &[i64],
        reference: &Recorded<i64>,
    ) {
        let name = name.into();
        let mismatches = ours
            .iter()
            .zip(&reference.data)
            .filter(|(a, b)| a != b)
            .count();
        let pass = ours.len() == reference.data.len() && mismatches == 0;
        let note = if ours.len() != reference.data.len() {
            format!(
                "{} elements, reference has {}",
                ours.len(),
                reference.data.len()
            )
        } else if mismatches > 0 {
            format!("{mismatches} elements differ")
        } else {
            String::new()
        };
        let err = if pass { 0.0 } else { f32::INFINITY };
        self.rows.push(Row {
            name,
            max_abs: err,
            max_rel: err,
            pass,
            note,
        });
    }

    /// The rows so far.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// The table as text.
    pub fn render(&self) -> String {
        let width = self
            .rows
            .iter()
            .map(|r| r.name.len())
            .max()
            .unwrap_or(6)
            .max(6);
        let mut s = format!(
            "{:width$}  {:>12}  {:>12}  pass\n",
            "tensor", "max abs err", "max rel err"
        );
        for r in &self.rows {
            let _ = writeln!(
                s,
                "{:width$}  {:>12.3e}  {:>12.3e}  {}{}",
                r.name,
                r.max_abs,
                r.max_rel,
                if r.pass { "yes" } else { "NO" },
                if r.note.is_empty() {
                    String::new()
                } else {
                    format!("  ({})", r.note)
                }
            );
        }
        s
    }

    /// Prints the table and panics if any row failed (or if there is no row at all).
    ///
    /// # Panics
    /// As said.
    pub fn assert_all_pass(&self) {
        println!("{}", self.render());
        assert!(
            !self.rows.is_empty(),
            "the parity table is empty: nothing was compared"
        );
        let failed: Vec<&str> = self
            .rows
            .iter()
            .filter(|r| !r.pass)
            .map(|r| r.name.as_str())
            .collect();
        assert!(
            failed.is_empty(),
            "{} tensor(s) outside tolerance: {failed:?}\n{}",
            failed.len(),
            self.render()
        );
    }
}
