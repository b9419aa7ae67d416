//! The parity harness, one for `unicorrn parity` and the workspace's tests: fixture files
//! made with the official PyTorch code, read by tensor name, run in reference mode and
//! compared with ours under one tolerance, `max |ours − ref| ≤ 1e-4 · max(1, max |ref|)`.
//!
//! * [`FixtureDir`]: `weights.safetensors`, the configs, and one [`Fixture`] file per
//!   direction (`img2img.safetensors`, `pcd2pcd_noshuffle.safetensors`, …).
//! * [`Fixture`]: one direction's recorded tensors ([`Recorded`]) and the model inputs they
//!   hold ([`Side`], the queries, [`Fixture::reference_options`]).
//! * [`ParityTable`]: the comparisons, printed as a table.
//! * [`Checker`]: every tensor a direction file records against the model's own.

use std::collections::BTreeMap;
use std::fmt::{self, Write as _};
use std::path::{Path, PathBuf};

use unicorrn_decoder::matching::{Distance, PositionStream, corr_to_pixels};
use unicorrn_geometry::{NormMeta, denormalize};
use unicorrn_nn::{Probe, WeightSource as _};
use unicorrn_ptv3::{IDENTITY, OrderSchedule, PointBatch};
use unicorrn_tensor::{Mat, MatRef};
use unicorrn_vit::Image;

use crate::{
    CheckpointError, ForwardOptions, Input, MAX_CONFIG_FILE_BYTES, ModelConfig, ModelError,
    SafetensorsFile, UniCorrn, read_text_bounded,
};

/// Largest error allowed, relative to the tensor's scale `max(1, max |reference|)`.
pub const TOLERANCE: f32 = 1e-4;

/// The weights every config of a fixture directory is built from.
const WEIGHTS_FILE: &str = "weights.safetensors";

/// What the harness could not read or run.
#[derive(Debug)]
pub enum ParityError {
    /// A fixture directory or one of its files cannot be read.
    Io {
        /// The directory or file.
        path: PathBuf,
        /// What failed.
        problem: String,
    },
    /// A safetensors file is malformed.
    Checkpoint(CheckpointError),
    /// A fixture directory holds no direction file.
    NoFixtures(PathBuf),
    /// A tensor the harness needs is not recorded.
    Missing {
        /// The direction file (`"img2img"`, …).
        fixture: String,
        /// The tensor.
        key: String,
    },
    /// A recorded tensor has the wrong type or shape for its use.
    Tensor {
        /// The direction file.
        fixture: String,
        /// The tensor.
        key: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The model refused a config, the weights, or a direction's inputs.
    Model {
        /// The config file or direction that was refused.
        what: String,
        /// The model's error (boxed: it is large, and rare).
        source: Box<ModelError>,
    },
}

impl fmt::Display for ParityError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { path, problem } => write!(f, "{}: {problem}", path.display()),
            Self::Checkpoint(e) => e.fmt(f),
            Self::NoFixtures(dir) => {
                write!(f, "{}: no fixture files (*.safetensors)", dir.display())
            }
            Self::Missing { fixture, key } => write!(f, "{fixture}: the fixture has no `{key}`"),
            Self::Tensor {
                fixture,
                key,
                problem,
            } => write!(f, "{fixture}: `{key}`: {problem}"),
            Self::Model { what, source } => write!(f, "{what}: {source}"),
        }
    }
}

impl std::error::Error for ParityError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Checkpoint(e) => Some(e),
            Self::Model { source, .. } => Some(source.as_ref()),
            _ => None,
        }
    }
}

impl From<CheckpointError> for ParityError {
    fn from(e: CheckpointError) -> Self {
        Self::Checkpoint(e)
    }
}

/// A fixture directory: `weights.safetensors`, `config.json` (and any other config a
/// direction file names in its `config` metadata), and one file per direction.
pub struct FixtureDir {
    path: PathBuf,
    weights: SafetensorsFile,
}

impl FixtureDir {
    /// Opens `path` and maps its weights.
    ///
    /// # Errors
    /// [`ParityError`] when `weights.safetensors` is absent or malformed.
    pub fn open(path: impl Into<PathBuf>) -> Result<Self, ParityError> {
        let path = path.into();
        let weights = SafetensorsFile::open(path.join(WEIGHTS_FILE))?;
        Ok(Self { path, weights })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The weights every config is built from.
    pub fn weights(&self) -> &SafetensorsFile {
        &self.weights
    }

    /// The config file `name` (`"config.json"`, …), parsed.
    ///
    /// # Errors
    /// [`ParityError`] when it cannot be read or parsed.
    pub fn config(&self, name: &str) -> Result<ModelConfig, ParityError> {
        let path = self.path.join(name);
        let model = |source: ModelError| ParityError::Model {
            what: path.display().to_string(),
            source: Box::new(source),
        };
        let text = read_text_bounded(&path, "config", MAX_CONFIG_FILE_BYTES).map_err(|e| {
            ParityError::Io {
                path: path.clone(),
                problem: e.to_string(),
            }
        })?;
        ModelConfig::from_json(&text).map_err(|e| model(e.into()))
    }

    /// The names of the direction files, sorted (every `*.safetensors` but the weights).
    ///
    /// # Errors
    /// [`ParityError`] when the directory cannot be listed or holds no direction file.
    pub fn directions(&self) -> Result<Vec<String>, ParityError> {
        let entries = std::fs::read_dir(&self.path).map_err(|e| ParityError::Io {
            path: self.path.clone(),
            problem: e.to_string(),
        })?;
        let mut names: Vec<String> = entries
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
            .filter(|p| p.file_name().is_some_and(|n| n != WEIGHTS_FILE))
            .filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
            .collect();
        names.sort();
        if names.is_empty() {
            return Err(ParityError::NoFixtures(self.path.clone()));
        }
        Ok(names)
    }

    /// The direction file `name` (`"img2img"`, `"pcd2pcd_noshuffle"`, …), if present.
    ///
    /// # Errors
    /// [`ParityError`] when it is present and malformed.
    pub fn direction(&self, name: &str) -> Result<Option<Fixture>, ParityError> {
        let path = self.path.join(format!("{name}.safetensors"));
        if !path.is_file() {
            return Ok(None);
        }
        Ok(Some(Fixture {
            name: name.to_owned(),
            file: SafetensorsFile::open(&path)?,
        }))
    }
}

/// One direction's recorded inputs, intermediates and outputs.
pub struct Fixture {
    name: String,
    file: SafetensorsFile,
}

/// A recorded tensor, converted to f32 / i64 / u8.
#[derive(Clone, Debug)]
pub struct Recorded<T> {
    /// Shape, outermost first.
    pub shape: Vec<usize>,
    /// Elements, row-major.
    pub data: Vec<T>,
}

/// One side's model input, from a fixture's `input.*` tensors.
pub enum Side {
    /// `input.{side}_img`, ImageNet-normalised, `1 × 3 × H × W`.
    Image(Image),
    /// `input.{side}_points`, `_grid_coord` and `_lengths`.
    Cloud(PointBatch),
}

impl Side {
    /// The model's view of it.
    pub fn input(&self) -> Input<'_> {
        match self {
            Self::Image(i) => Input::Image(i),
            Self::Cloud(c) => Input::Cloud(c),
        }
    }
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

    /// Every recorded tensor's name, sorted.
    pub fn keys(&self) -> Vec<String> {
        self.file.keys()
    }

    /// The header's `__metadata__` entry `key`.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.file.metadata().get(key).map(String::as_str)
    }

    fn missing(&self, key: &str) -> ParityError {
        ParityError::Missing {
            fixture: self.name.clone(),
            key: key.to_owned(),
        }
    }

    fn bad(&self, key: &str, problem: impl Into<String>) -> ParityError {
        ParityError::Tensor {
            fixture: self.name.clone(),
            key: key.to_owned(),
            problem: problem.into(),
        }
    }

    /// A float tensor (F32).
    ///
    /// # Errors
    /// [`ParityError`] when it is absent or of another type.
    pub fn f32(&self, key: &str) -> Result<Recorded<f32>, ParityError> {
        let raw = self.file.raw(key).ok_or_else(|| self.missing(key))?;
        if raw.dtype != "F32" {
            return Err(self.bad(key, format!("{}, expected F32", raw.dtype)));
        }
        let data = raw
            .bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Ok(Recorded {
            shape: raw.shape.to_vec(),
            data,
        })
    }

    /// An integer tensor (I64 or I32), widened to i64.
    ///
    /// # Errors
    /// [`ParityError`] when it is absent or of another type.
    pub fn i64(&self, key: &str) -> Result<Recorded<i64>, ParityError> {
        let raw = self.file.raw(key).ok_or_else(|| self.missing(key))?;
        let data = match raw.dtype {
            "I64" => raw
                .bytes
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect(),
            "I32" => raw
                .bytes
                .chunks_exact(4)
                .map(|c| i64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                .collect(),
            other => return Err(self.bad(key, format!("{other}, expected I64 or I32"))),
        };
        Ok(Recorded {
            shape: raw.shape.to_vec(),
            data,
        })
    }

    /// A byte tensor (U8).
    ///
    /// # Errors
    /// [`ParityError`] when it is absent or of another type.
    pub fn u8(&self, key: &str) -> Result<Recorded<u8>, ParityError> {
        let raw = self.file.raw(key).ok_or_else(|| self.missing(key))?;
        if raw.dtype != "U8" {
            return Err(self.bad(key, format!("{}, expected U8", raw.dtype)));
        }
        Ok(Recorded {
            shape: raw.shape.to_vec(),
            data: raw.bytes.to_vec(),
        })
    }

    /// A float tensor as a matrix whose columns are its last dimension.
    ///
    /// # Errors
    /// [`ParityError`] when it is absent, of another type, or has no dimension.
    pub fn mat(&self, key: &str) -> Result<Mat, ParityError> {
        let t = self.f32(key)?;
        let cols = *t
            .shape
            .last()
            .ok_or_else(|| self.bad(key, "a scalar, expected a matrix"))?;
        let rows = t.data.len() / cols.max(1);
        Mat::from_vec(t.data, rows, cols).map_err(|e| self.bad(key, e.to_string()))
    }

    /// Side `side` (`"src"` or `"tgt"`) as the model takes it: the image if one is
    /// recorded, else the cloud.
    ///
    /// # Errors
    /// [`ParityError`] when neither is recorded or the recorded one is invalid.
    pub fn side(&self, side: &str) -> Result<Side, ParityError> {
        let key = format!("input.{side}_img");
        if !self.has(&key) {
            return self.cloud(side).map(Side::Cloud);
        }
        let t = self.f32(&key)?;
        let &[1, 3, h, w] = t.shape.as_slice() else {
            return Err(self.bad(&key, format!("shape {:?}, expected [1, 3, H, W]", t.shape)));
        };
        Image::new(t.data, h, w)
            .map(Side::Image)
            .map_err(|e| self.bad(&key, e.to_string()))
    }

    /// The cloud of side `side` as a batch.
    ///
    /// # Errors
    /// [`ParityError`] when its tensors are absent or do not make a valid batch.
    pub fn cloud(&self, side: &str) -> Result<PointBatch, ParityError> {
        let key = format!("input.{side}_points");
        let points = self.f32(&key)?;
        let grid = self.i64(&format!("input.{side}_grid_coord"))?;
        let lengths = self.i64(&format!("input.{side}_lengths"))?;
        let coord = points
            .data
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        // Values past i32 saturate: the batch then refuses them by name.
        let grid = grid
            .data
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]].map(|v| i32::try_from(v).unwrap_or(i32::MAX)))
            .collect();
        let mut end = 0usize;
        let offsets = lengths
            .data
            .iter()
            .map(|&n| {
                end = end.saturating_add(usize::try_from(n).unwrap_or(usize::MAX));
                end
            })
            .collect();
        PointBatch::from_points(coord, grid, offsets).map_err(|e| self.bad(&key, e.to_string()))
    }

    /// The recorded `randperm` of every stage of cloud `prefix` (`"pcd_src"`, `"pcd_tgt"`),
    /// identity where none was drawn.
    ///
    /// # Errors
    /// [`ParityError`] when a recorded one is not a permutation of four.
    pub fn schedule(&self, prefix: &str, stages: usize) -> Result<OrderSchedule, ParityError> {
        let mut orders = Vec::with_capacity(stages);
        for s in 0..stages {
            let key = format!("{prefix}.stage{s}.randperm");
            if !self.has(&key) {
                orders.push(IDENTITY);
                continue;
            }
            let p = self.i64(&key)?.data;
            let order = match p.as_slice() {
                &[a, b, c, d] => [a, b, c, d].map(|v| usize::try_from(v).unwrap_or(usize::MAX)),
                _ => return Err(self.bad(&key, format!("{} values, expected 4", p.len()))),
            };
            orders.push(order);
        }
        Ok(OrderSchedule::Explicit(orders))
    }

    /// The target cloud's normalisation (`input.tgt_norm_centroid`, `input.tgt_norm_length`),
    /// when the fixture records one (a cloud target).
    pub fn target_norm(&self) -> Option<NormMeta> {
        let centroid = self.f32("input.tgt_norm_centroid").ok()?;
        let length = self.f32("input.tgt_norm_length").ok()?;
        match (centroid.data.as_slice(), length.data.as_slice()) {
            (&[x, y, z], &[length]) => Some(NormMeta {
                centroid: [x, y, z],
                length,
            }),
            _ => None,
        }
    }

    /// The official `derived.corr_denorm`: predictions `corr (Q, 3)` in the target cloud's
    /// own units, by the one de-normalisation ([`unicorrn_geometry::denormalize`]), when the
    /// fixture records the target's normalisation.
    pub fn corr_denorm(&self, corr: &Mat) -> Option<Vec<f32>> {
        let meta = self.target_norm()?;
        let points: Vec<[f32; 3]> = corr
            .as_ref()
            .iter_rows()
            .map(|r| [r[0], r[1], r[2]])
            .collect();
        Some(denormalize(&points, &meta).into_flattened())
    }

    /// Reference mode, as the fixtures were made: the recorded serialization orders, the
    /// matrix-product kNN distances, the position stream pooled as its own value stream.
    ///
    /// # Errors
    /// As [`Fixture::schedule`].
    pub fn reference_options(&self, stages: usize) -> Result<ForwardOptions, ParityError> {
        Ok(ForwardOptions {
            src_schedule: self.schedule("pcd_src", stages)?,
            tgt_schedule: self.schedule("pcd_tgt", stages)?,
            knn_distance: Distance::MatrixProduct,
            position_stream: PositionStream::Values,
            ..ForwardOptions::default()
        })
    }
}

/// A probe that keeps every intermediate under its fixture name.
#[derive(Default)]
pub struct Recorder(pub BTreeMap<String, Vec<f32>>);

impl Probe for Recorder {
    fn record(&mut self, name: &str, tensor: MatRef<'_>) {
        self.0.insert(name.to_owned(), tensor.to_mat().into_vec());
    }
}

/// One line of the parity table.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// `direction/tensor`.
    pub name: String,
    /// `max |ours − ref|`.
    pub max_abs: f32,
    /// `max_abs / max(1, max |ref|)`.
    pub max_rel: f32,
    /// Within [`TOLERANCE`], with the same element count and no NaN.
    pub pass: bool,
    /// What went wrong beyond the numbers (an element count, NaN).
    pub note: String,
}

/// The comparisons of one run, printed as a table.
#[derive(Clone, Debug, Default)]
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
            let note = format!(
                "{} elements, reference has {} (shape {:?})",
                ours.len(),
                reference.data.len(),
                reference.shape
            );
            self.push_failure(name, note);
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
        self.rows.push(Row {
            name,
            max_abs,
            max_rel,
            pass: !nan && max_rel <= TOLERANCE,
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
        if ours.len() != reference.data.len() {
            let note = format!(
                "{} elements, reference has {}",
                ours.len(),
                reference.data.len()
            );
            self.push_failure(name, note);
            return;
        }
        let differ = ours
            .iter()
            .zip(&reference.data)
            .filter(|(a, b)| a != b)
            .count();
        if differ > 0 {
            self.push_failure(name, format!("{differ} elements differ"));
            return;
        }
        self.rows.push(Row {
            name,
            max_abs: 0.0,
            max_rel: 0.0,
            pass: true,
            note: String::new(),
        });
    }

    fn push_failure(&mut self, name: String, note: String) {
        self.rows.push(Row {
            name,
            max_abs: f32::INFINITY,
            max_rel: f32::INFINITY,
            pass: false,
            note,
        });
    }

    /// Adds the rows of another table.
    pub fn extend(&mut self, other: ParityTable) {
        self.rows.extend(other.rows);
    }

    /// The rows so far.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// The names of the rows that failed.
    pub fn failed(&self) -> Vec<&str> {
        self.rows
            .iter()
            .filter(|r| !r.pass)
            .map(|r| r.name.as_str())
            .collect()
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
            let note = if r.note.is_empty() {
                String::new()
            } else {
                format!("  ({})", r.note)
            };
            let pass = if r.pass { "yes" } else { "NO" };
            let _ = writeln!(
                s,
                "{:width$}  {:>12.3e}  {:>12.3e}  {pass}{note}",
                r.name, r.max_abs, r.max_rel
            );
        }
        s
    }
}

/// Runs direction files against the models their configs describe, each model built once.
pub struct Checker<'d> {
    dir: &'d FixtureDir,
    /// Per config file: the model and its point encoder's stage count.
    models: BTreeMap<String, (UniCorrn, usize)>,
}

impl<'d> Checker<'d> {
    /// A checker of `dir`'s direction files.
    pub fn new(dir: &'d FixtureDir) -> Self {
        Self {
            dir,
            models: BTreeMap::new(),
        }
    }

    /// The model of the config a direction file names (`config.json` unless its
    /// `config` metadata says otherwise), with its point encoder's stage count.
    ///
    /// # Errors
    /// [`ParityError`] when the config cannot be read or the weights do not fit it.
    pub fn model(&mut self, fixture: &Fixture) -> Result<(&UniCorrn, usize), ParityError> {
        let name = fixture.meta("config").unwrap_or("config.json").to_owned();
        if !self.models.contains_key(&name) {
            let config = self.dir.config(&name)?;
            let refused = |source: ModelError| ParityError::Model {
                what: self.dir.path().join(&name).display().to_string(),
                source: Box::new(source),
            };
            let stages = config.ptv3().map_err(|e| refused(e.into()))?.stages();
            let (model, _) = UniCorrn::load(&config, self.dir.weights()).map_err(refused)?;
            self.models.insert(name.clone(), (model, stages));
        }
        let (model, stages) = &self.models[&name];
        Ok((model, *stages))
    }

    /// Every tensor `fixture` records that the model records too, in reference mode, plus
    /// the outputs in the user's units (`derived.corr_px` for image targets,
    /// `derived.corr_denorm` for clouds, `derived.confidence`).
    ///
    /// # Errors
    /// [`ParityError`] when its inputs cannot be read or the model refuses them.
    pub fn check(&mut self, fixture: &Fixture) -> Result<ParityTable, ParityError> {
        let name = fixture.name().to_owned();
        let (model, stages) = self.model(fixture)?;
        let (src, tgt) = (fixture.side("src")?, fixture.side("tgt")?);
        let queries = fixture.mat("input.query_pos")?;
        let options = fixture.reference_options(stages)?;
        let mut rec = Recorder::default();
        let out = model
            .forward(
                src.input(),
                tgt.input(),
                queries.as_ref(),
                &options,
                &mut rec,
            )
            .map_err(|source| ParityError::Model {
                what: name.clone(),
                source: Box::new(source),
            })?;
        if let Side::Image(img) = &tgt {
            let px = corr_to_pixels(&out.corr, img.width(), img.height());
            rec.0.insert("derived.corr_px".into(), px.into_vec());
        } else if let Some(d) = fixture.corr_denorm(&out.corr) {
            rec.0.insert("derived.corr_denorm".into(), d);
        }
        rec.0.insert("derived.confidence".into(), out.info);
        let mut table = ParityTable::new();
        for (key, ours) in &rec.0 {
            if let Ok(reference) = fixture.f32(key) {
                table.compare(format!("{name}/{key}"), ours, &reference);
            }
        }
        Ok(table)
    }
}
