//! Weights by their official state-dict names.
//!
//! A [`WeightSource`] is a checkpoint (safetensors, `.pth`, or tensors in memory). A
//! [`Loader`] hands out [`WeightPath`]s that mirror the official module tree —
//! `root.at("img_encoder").at("enc_blocks").at(3).at("attn")` — and every
//! `path.param("qkv.weight", &[3 * d, d])` checks the shape. Problems do not stop the load at
//! the first one: they are collected, and [`Loader::finish`] returns them all in a
//! [`LoadReport`], each naming its key. Missing keys, unused keys, shape mismatches and
//! non-float dtypes are errors; f16/bf16 tensors are converted and listed.

use alloc::collections::BTreeSet;
use alloc::format;
use alloc::string::{String, ToString};
use alloc::vec;
use alloc::vec::Vec;
use core::cell::RefCell;
use core::fmt;

use unicorrn_bf16_gemm::Backend;

use crate::{Param, Precision};

/// Element type of a stored tensor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DType {
    /// 32-bit float: loaded as is (zero-copy when aligned).
    F32,
    /// IEEE half: converted to f32 at load.
    F16,
    /// bfloat16: converted to f32 at load.
    BF16,
    /// Anything else (integers, f64, …), by the checkpoint's name for it: rejected.
    Other(String),
}

impl fmt::Display for DType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::F32 => f.write_str("F32"),
            Self::F16 => f.write_str("F16"),
            Self::BF16 => f.write_str("BF16"),
            Self::Other(name) => f.write_str(name),
        }
    }
}

/// How a tensor reached memory.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LoadKind {
    /// Borrowed from the checkpoint buffer, no copy.
    Borrowed,
    /// Copied, because the stored bytes were not aligned for f32 (or the source owns no buffer).
    Copied,
    /// Converted from a half-precision type.
    Converted(DType),
}

/// A tensor as a source delivers it.
#[derive(Clone, Debug)]
pub struct Loaded {
    /// The data as f32.
    pub param: Param,
    /// Whether it was borrowed, copied or converted.
    pub kind: LoadKind,
}

/// A checkpoint's failure to deliver one tensor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SourceError {
    /// No tensor under that key.
    Missing,
    /// Stored with a type the model cannot use.
    DType(DType),
    /// The stored bytes do not match the declared shape and type.
    Corrupt(String),
}

/// A checkpoint: tensors by key.
pub trait WeightSource {
    /// Every key, in any order.
    fn keys(&self) -> Vec<String>;
    /// Loads `key` as f32.
    ///
    /// # Errors
    /// [`SourceError`] when the key is absent, of a non-float type or malformed.
    fn load(&self, key: &str) -> Result<Loaded, SourceError>;
}

/// One thing wrong with a load, naming its key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Problem {
    /// The model needs this key and the checkpoint lacks it.
    Missing {
        /// Full key.
        key: String,
        /// The shape the model expected.
        expected: Vec<usize>,
    },
    /// The checkpoint's tensor has another shape.
    Shape {
        /// Full key.
        key: String,
        /// The shape the model expected.
        expected: Vec<usize>,
        /// The stored shape.
        actual: Vec<usize>,
    },
    /// The tensor is stored with a type the model cannot use.
    DType {
        /// Full key.
        key: String,
        /// The stored type.
        dtype: DType,
    },
    /// The tensor's bytes are malformed.
    Corrupt {
        /// Full key.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// The checkpoint holds this key and the model never asked for it.
    Unused {
        /// Full key.
        key: String,
    },
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Missing { key, expected } => {
                write!(f, "missing tensor `{key}` (expected shape {expected:?})")
            }
            Self::Shape {
                key,
                expected,
                actual,
            } => {
                write!(
                    f,
                    "tensor `{key}` has shape {actual:?}, the model expects {expected:?}"
                )
            }
            Self::DType { key, dtype } => write!(
                f,
                "tensor `{key}` is stored as {dtype}, expected a float type"
            ),
            Self::Corrupt { key, reason } => write!(f, "tensor `{key}` is malformed: {reason}"),
            Self::Unused { key } => write!(
                f,
                "tensor `{key}` is in the checkpoint but the model does not use it"
            ),
        }
    }
}

/// What a load did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LoadReport {
    /// Tensors loaded without a copy.
    pub borrowed: usize,
    /// Keys that had to be copied (misaligned in the file), in load order.
    pub copied: Vec<String>,
    /// Keys converted from half precision, with their stored type.
    pub converted: Vec<(String, DType)>,
    /// In a bf16 load, the keys of the weights packed to bf16 (every other tensor is used
    /// in f32), in load order; empty for an f32 load. `unicorrn convert --dtype bf16` stores
    /// exactly these in bf16.
    pub packed: Vec<String>,
    /// Everything wrong; empty for a successful load.
    pub problems: Vec<Problem>,
}

impl LoadReport {
    /// Number of tensors the model took from the checkpoint.
    pub fn loaded(&self) -> usize {
        self.borrowed + self.copied.len() + self.converted.len()
    }
}

impl fmt::Display for LoadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} tensors loaded ({} zero-copy, {} copied, {} converted)",
            self.loaded(),
            self.borrowed,
            self.copied.len(),
            self.converted.len()
        )?;
        for p in &self.problems {
            write!(f, "\n  {p}")?;
        }
        Ok(())
    }
}

/// A load that found problems. The report lists every one of them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LoadError {
    /// The full report.
    pub report: LoadReport,
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "the checkpoint does not fit the model: {} problem(s)",
            self.report.problems.len()
        )?;
        for p in &self.report.problems {
            write!(f, "\n  {p}")?;
        }
        Ok(())
    }
}

impl core::error::Error for LoadError {}

#[derive(Default)]
struct State {
    requested: BTreeSet<String>,
    report: LoadReport,
}

/// Hands out weight paths over one source and records what was taken.
pub struct Loader<'s> {
    source: &'s dyn WeightSource,
    /// The bf16 backend the Linear layers run on; `None` for an f32 load.
    bf16: Option<Backend>,
    state: RefCell<State>,
}

impl<'s> Loader<'s> {
    /// A loader over `source`; every layer is f32.
    pub fn new(source: &'s dyn WeightSource) -> Self {
        Self {
            source,
            bf16: None,
            state: RefCell::new(State::default()),
        }
    }

    /// A loader whose [`Linear`](crate::Linear) layers (and sparse convolutions) are bf16,
    /// computed on `backend` (the caller checks that it runs here:
    /// [`Backend::check`]).
    ///
    /// Each such weight is packed to bf16 as it is loaded and its f32 tensor dropped, and
    /// every other tensor (biases, norms, position encodings) is copied out of the
    /// checkpoint's buffer, so that once the load ends the model holds no reference to the
    /// checkpoint: a memory map is released with the source.
    pub fn bf16(source: &'s dyn WeightSource, backend: Backend) -> Self {
        Self {
            source,
            bf16: Some(backend),
            state: RefCell::new(State::default()),
        }
    }

    /// The precision the Linear layers loaded through this loader take.
    pub fn precision(&self) -> Precision {
        if self.bf16.is_some() {
            Precision::Bf16
        } else {
            Precision::F32
        }
    }

    /// The path of the model's root module (empty prefix).
    pub fn root(&self) -> WeightPath<'_> {
        WeightPath {
            loader: self,
            prefix: String::new(),
        }
    }

    /// `key`, detached from the checkpoint's buffer when the load is not f32 (see
    /// [`with_precision`](Self::with_precision)).
    fn take(&self, key: String, shape: &[usize]) -> Param {
        let param = self.take_attached(key, shape);
        if self.bf16.is_some() {
            param.detached()
        } else {
            param
        }
    }

    /// Records a problem found after a tensor was taken (a weight that could not be packed).
    fn report(&self, problem: Problem) {
        self.state.borrow_mut().report.problems.push(problem);
    }

    /// `key` as the source delivers it (possibly borrowing its buffer).
    fn take_attached(&self, key: String, shape: &[usize]) -> Param {
        let placeholder = || {
            let n = crate::param::element_count(shape)?;
            Param::owned(shape.to_vec(), vec![0.0; n])
        };
        let result = self.source.load(&key);
        let mut state = self.state.borrow_mut();
        state.requested.insert(key.clone());
        let problem = match result {
            Ok(loaded) if loaded.param.shape() == shape => {
                match loaded.kind {
                    LoadKind::Borrowed => state.report.borrowed += 1,
                    LoadKind::Copied => state.report.copied.push(key),
                    LoadKind::Converted(dtype) => state.report.converted.push((key, dtype)),
                }
                return loaded.param;
            }
            Ok(loaded) => Problem::Shape {
                key,
                expected: shape.to_vec(),
                actual: loaded.param.shape().to_vec(),
            },
            Err(SourceError::Missing) => Problem::Missing {
                key,
                expected: shape.to_vec(),
            },
            Err(SourceError::DType(dtype)) => Problem::DType { key, dtype },
            Err(SourceError::Corrupt(reason)) => Problem::Corrupt { key, reason },
        };
        state.report.problems.push(problem);
        // A zero tensor of the expected shape lets the build go on, so that one load reports
        // every problem; `finish` then refuses the model.
        placeholder().unwrap_or_else(|_| {
            Param::owned(Vec::new(), vec![0.0]).expect("a scalar has one element")
        })
    }

    /// Ends the load. Keys of the checkpoint that start with one of `scope` (all keys when
    /// `scope` is empty) and were never requested count as unused.
    ///
    /// # Errors
    /// [`LoadError`] with the full report when anything is missing, unused, mis-shaped,
    /// of the wrong type or malformed.
    pub fn finish(self, scope: &[&str]) -> Result<LoadReport, LoadError> {
        let mut state = self.state.into_inner();
        let mut unused: Vec<String> = self
            .source
            .keys()
            .into_iter()
            .filter(|k| !state.requested.contains(k))
            .filter(|k| scope.is_empty() || scope.iter().any(|s| in_scope(k, s)))
            .collect();
        unused.sort();
        state
            .report
            .problems
            .extend(unused.into_iter().map(|key| Problem::Unused { key }));
        if state.report.problems.is_empty() {
            Ok(state.report)
        } else {
            Err(LoadError {
                report: state.report,
            })
        }
    }
}

/// `key` lies in the module subtree `prefix` (`"img_encoder"` holds `"img_encoder.x"`, not
/// `"img_encoder2.x"`).
fn in_scope(key: &str, prefix: &str) -> bool {
    key == prefix
        || key
            .strip_prefix(prefix)
            .is_some_and(|rest| rest.starts_with('.'))
}

/// A position in the module tree; keys below it are `prefix.name`.
#[derive(Clone)]
pub struct WeightPath<'l> {
    loader: &'l Loader<'l>,
    prefix: String,
}

impl<'l> WeightPath<'l> {
    /// The child module `segment` (a name or an index).
    #[must_use]
    pub fn at(&self, segment: impl fmt::Display) -> Self {
        let prefix = if self.prefix.is_empty() {
            segment.to_string()
        } else {
            format!("{}.{segment}", self.prefix)
        };
        Self {
            loader: self.loader,
            prefix,
        }
    }

    /// The full key of `name` under this path.
    pub fn key(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }

    /// The prefix of this path (`""` at the root).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The tensor `name` with the given shape. A problem (missing, mis-shaped…) is recorded
    /// for [`Loader::finish`] and a zero tensor of the expected shape is returned meanwhile.
    pub fn param(&self, name: &str, shape: &[usize]) -> Param {
        self.loader.take(self.key(name), shape)
    }

    /// Marks the tensor `name` as seen without loading it, present or not: a buffer the
    /// forward does not read (BatchNorm's int64 `num_batches_tracked`), which would
    /// otherwise count as unused.
    pub fn skip(&self, name: &str) {
        self.loader
            .state
            .borrow_mut()
            .requested
            .insert(self.key(name));
    }

    /// As [`param`](Self::param), but possibly still borrowing the checkpoint's buffer
    /// whatever the precision: for a weight that is packed right away and then dropped (a
    /// bf16 load copies every other tensor out of the buffer).
    pub fn param_to_pack(&self, name: &str, shape: &[usize]) -> Param {
        let key = self.key(name);
        if self.loader.bf16.is_some() {
            self.loader
                .state
                .borrow_mut()
                .report
                .packed
                .push(key.clone());
        }
        self.loader.take_attached(key, shape)
    }

    /// The precision of the load (what [`Linear::load`](crate::Linear::load) builds).
    pub fn precision(&self) -> Precision {
        self.loader.precision()
    }

    /// The bf16 backend of a bf16 load, `None` for f32.
    pub fn bf16_backend(&self) -> Option<Backend> {
        self.loader.bf16
    }

    /// Records that the tensor `name` could not be used as loaded (for [`Loader::finish`]).
    pub fn report_corrupt(&self, name: &str, reason: impl Into<String>) {
        self.loader.report(Problem::Corrupt {
            key: self.key(name),
            reason: reason.into(),
        });
    }
}
