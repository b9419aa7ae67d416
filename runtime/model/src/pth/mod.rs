//! The official PyTorch `.pth` checkpoint, read directly: a zip of stored entries
//! ([`zip`]), a protocol-2 pickle ([`pickle`]) describing `{"model": state_dict, …}`, and one
//! raw little-endian storage per `data/<key>` entry.
//!
//! Only `ckpt["model"]` is kept; everything else (optimizer state, scaler, step counters,
//! numpy scalars) is parsed as inert data and dropped, by name, in the report. A `module.`
//! prefix (DataParallel) is stripped from every key that has one; a key present with and
//! without it is an error. Tensors honour their storage offset and strides (strided views
//! are gathered into a row-major copy; overlapping views larger than their storage are
//! refused).
//! Element types: f32 is read as is; f16 and bf16 are converted to f32; any other type (f64,
//! integers, bool) is refused by [`WeightSource::load`] with [`SourceError::DType`] and
//! written unchanged (its own type) by [`convert_pth_to_safetensors`].

mod pickle;
mod zip;

pub use zip::crc32;

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use half::{bf16, f16};
use safetensors::Dtype;
use safetensors::tensor::TensorView;
use unicorrn_nn::{DType, LoadKind, Loaded, Param, SourceError, Storage, WeightSource};

use pickle::{TensorRef, Value};

/// Reading or converting a `.pth` checkpoint failed.
#[derive(Debug)]
pub enum PthError {
    /// The file could not be read or the output written.
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The zip container is truncated, compressed or otherwise not what `torch.save` writes.
    Zip {
        /// What is wrong.
        problem: String,
    },
    /// The pickle is malformed, truncated or uses something outside the supported subset.
    Pickle {
        /// Byte offset of the opcode in `data.pkl`.
        offset: usize,
        /// The opcode byte (0 when the pickle ended before one).
        opcode: u8,
        /// What is wrong.
        problem: String,
    },
    /// The checkpoint has no `"model"` entry.
    MissingModel {
        /// The top-level keys it does have.
        keys: Vec<String>,
    },
    /// The checkpoint's structure is not `{"model": {name: tensor}}` or is in big-endian order.
    Layout {
        /// What is wrong.
        problem: String,
    },
    /// One tensor of the state dict is inconsistent with its storage.
    Tensor {
        /// The state-dict key.
        key: String,
        /// What is wrong.
        problem: String,
    },
    /// The safetensors output could not be serialised.
    Write {
        /// The output file.
        path: PathBuf,
        /// The serialiser's message.
        problem: String,
    },
}

impl fmt::Display for PthError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { path, source } => write!(f, "cannot access `{}`: {source}", path.display()),
            Self::Zip { problem } => write!(f, "not a torch.save zip archive: {problem}"),
            Self::Pickle {
                offset,
                opcode,
                problem,
            } => write!(
                f,
                "bad pickle at byte {offset} (opcode 0x{opcode:02x}): {problem}"
            ),
            Self::MissingModel { keys } => {
                write!(f, "checkpoint has no \"model\" entry (keys: {keys:?})")
            }
            Self::Layout { problem } => write!(f, "unexpected checkpoint layout: {problem}"),
            Self::Tensor { key, problem } => write!(f, "tensor `{key}`: {problem}"),
            Self::Write { path, problem } => {
                write!(f, "cannot write `{}`: {problem}", path.display())
            }
        }
    }
}

impl std::error::Error for PthError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// A stored element type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Elem {
    F32,
    F16,
    BF16,
    /// Kept as bytes, never converted.
    Other(Dtype),
}

impl Elem {
    fn from_storage(class: &str) -> Option<Self> {
        Some(match class {
            "FloatStorage" => Self::F32,
            "HalfStorage" => Self::F16,
            "BFloat16Storage" => Self::BF16,
            "DoubleStorage" => Self::Other(Dtype::F64),
            "LongStorage" => Self::Other(Dtype::I64),
            "IntStorage" => Self::Other(Dtype::I32),
            "ShortStorage" => Self::Other(Dtype::I16),
            "CharStorage" => Self::Other(Dtype::I8),
            "ByteStorage" => Self::Other(Dtype::U8),
            "BoolStorage" => Self::Other(Dtype::BOOL),
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::F32 => 4,
            Self::F16 | Self::BF16 => 2,
            Self::Other(d) => d.bitsize() / 8,
        }
    }

    fn name(self) -> DType {
        match self {
            Self::F32 => DType::F32,
            Self::F16 => DType::F16,
            Self::BF16 => DType::BF16,
            Self::Other(d) => DType::Other(format!("{d:?}")),
        }
    }
}

/// One state-dict tensor, validated against its storage.
#[derive(Clone, Debug)]
struct Entry {
    elem: Elem,
    shape: Vec<usize>,
    /// Element strides.
    stride: Vec<usize>,
    /// Absolute byte offset in the file of element `[0, …, 0]`.
    start: usize,
    contiguous: bool,
}

impl Entry {
    fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// The tensor's bytes in row-major order (a copy, gathered through the strides).
    fn gather(&self, file: &[u8]) -> Vec<u8> {
        let es = self.elem.size();
        let n = self.numel();
        if self.contiguous {
            return file[self.start..self.start + n * es].to_vec();
        }
        let mut out = Vec::with_capacity(n * es);
        let mut index = vec![0usize; self.shape.len()];
        for _ in 0..n {
            let at: usize = index.iter().zip(&self.stride).map(|(i, s)| i * s).sum();
            let b = self.start + at * es;
            out.extend_from_slice(&file[b..b + es]);
            // Odometer increment, last dimension fastest.
            for d in (0..index.len()).rev() {
                index[d] += 1;
                if index[d] < self.shape[d] {
                    break;
                }
                index[d] = 0;
            }
        }
        out
    }
}

/// What a conversion wrote and what it dropped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConvertReport {
    /// Tensors written.
    pub tensors: usize,
    /// Elements written, over all tensors.
    pub parameters: usize,
    /// Whether the keys carried a `module.` prefix, now stripped.
    pub stripped_module_prefix: bool,
    /// Top-level checkpoint entries other than `"model"` (optimizer, step, …), not written.
    pub dropped: Vec<String>,
    /// Tensors stored as f16/bf16 and written as f32, with their stored type.
    pub converted: Vec<(String, DType)>,
    /// Tensors of a non-float type, written in their own type.
    pub kept_type: Vec<(String, DType)>,
    /// Tensors written in bf16 (rounded to nearest, ties to even, as the bf16 kernels round
    /// their weights), by request of [`convert_pth_to_safetensors_with`].
    pub bf16: Vec<String>,
}

/// A `.pth` checkpoint's model state dict, memory-mapped (or in memory) and validated once: every tensor's
/// view lies inside its storage. Keys have any `module.` prefix stripped.
pub struct PthCheckpoint {
    file: Arc<dyn Storage>,
    entries: BTreeMap<String, Entry>,
    dropped: Vec<String>,
    stripped_module_prefix: bool,
}

impl fmt::Debug for PthCheckpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PthCheckpoint")
            .field("tensors", &self.entries.len())
            .field("dropped", &self.dropped)
            .finish_non_exhaustive()
    }
}

impl PthCheckpoint {
    /// Maps `path` and parses its model state dict.
    ///
    /// # Errors
    /// [`PthError::Io`] when the file cannot be opened or mapped; the other variants name what is
    /// malformed.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, PthError> {
        let path = path.as_ref();
        let io = |source| PthError::Io {
            path: path.to_path_buf(),
            source,
        };
        let map = crate::mapped::map_file(path).map_err(io)?;
        Self::from_storage(Arc::new(map))
    }

    /// Parses a checkpoint already in memory.
    ///
    /// # Errors
    /// The variant of [`PthError`] naming what is malformed.
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Self, PthError> {
        Self::from_storage(Arc::new(bytes))
    }

    fn from_storage(file: Arc<dyn Storage>) -> Result<Self, PthError> {
        let bytes = file.bytes();
        let listed = zip::entries(bytes)?;
        let entries: BTreeMap<String, std::ops::Range<usize>> = listed
            .iter()
            .map(|(name, e)| (name.clone(), e.data.clone()))
            .collect();
        let pkl_name = entries
            .keys()
            .find(|n| n.ends_with("/data.pkl") || *n == "data.pkl")
            .ok_or_else(|| PthError::Zip {
                problem: "no data.pkl entry".into(),
            })?
            .clone();
        let prefix = &pkl_name[..pkl_name.len() - "data.pkl".len()];
        let byteorder = entries.get(&format!("{prefix}byteorder"));
        if byteorder.is_some_and(|r| bytes.get(r.clone()) != Some(b"little".as_slice())) {
            return Err(PthError::Layout {
                problem: "only little-endian checkpoints are supported".into(),
            });
        }
        let pkl = bytes
            .get(entries[&pkl_name].clone())
            .ok_or_else(|| PthError::Zip {
                problem: "data.pkl outside the file".into(),
            })?;
        zip::verify(bytes, &pkl_name, &listed[&pkl_name])?;
        let root = pickle::load(pkl)?;
        let Value::Dict(top) = root else {
            return Err(PthError::Layout {
                problem: "the checkpoint is not a dict".into(),
            });
        };
        let mut model = None;
        let mut dropped = Vec::new();
        for (k, v) in top {
            match k {
                Value::Str(k) if k == "model" => model = Some(v),
                Value::Str(k) => dropped.push(k),
                other => dropped.push(format!("{other:?}")),
            }
        }
        let Some(model) = model else {
            return Err(PthError::MissingModel { keys: dropped });
        };
        let Value::Dict(state) = model else {
            return Err(PthError::Layout {
                problem: "ckpt[\"model\"] is not a dict".into(),
            });
        };
        let mut stripped_module_prefix = false;
        let mut out = BTreeMap::new();
        let mut storages = std::collections::BTreeSet::new();
        for (k, v) in state {
            let Value::Str(key) = k else {
                return Err(PthError::Layout {
                    problem: format!("state-dict key {k:?} is not a string"),
                });
            };
            let key = match key.strip_prefix("module.") {
                Some(bare) => {
                    stripped_module_prefix = true;
                    bare.to_owned()
                }
                None => key,
            };
            let Value::Tensor(t) = v else {
                return Err(PthError::Tensor {
                    key,
                    problem: "not a tensor".into(),
                });
            };
            let entry = validate(&key, &t, &entries, prefix)?;
            storages.insert(format!("{prefix}data/{}", t.key));
            if out.insert(key.clone(), entry).is_some() {
                return Err(PthError::Tensor {
                    key,
                    problem: "appears twice (with and without `module.`?)".into(),
                });
            }
        }
        // Only the storages the model uses are read (never the optimizer state's).
        for name in &storages {
            if let Some(e) = listed.get(name) {
                zip::verify(bytes, name, e)?;
            }
        }
        Ok(Self {
            file: Arc::clone(&file),
            entries: out,
            dropped,
            stripped_module_prefix,
        })
    }

    /// Number of model tensors.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the state dict is empty.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Top-level entries other than `"model"`, ignored.
    pub fn dropped(&self) -> &[String] {
        &self.dropped
    }

    /// Whether the keys carried a `module.` prefix (now stripped).
    pub fn stripped_module_prefix(&self) -> bool {
        self.stripped_module_prefix
    }

    /// Writes the model tensors to `out` as safetensors.
    fn write(&self, out: &Path, bf16_keys: &BTreeSet<String>) -> Result<ConvertReport, PthError> {
        let mut report = ConvertReport {
            tensors: self.entries.len(),
            parameters: 0,
            stripped_module_prefix: self.stripped_module_prefix,
            dropped: self.dropped.clone(),
            converted: Vec::new(),
            kept_type: Vec::new(),
            bf16: Vec::new(),
        };
        let mut blobs = Vec::with_capacity(self.entries.len());
        for (key, e) in &self.entries {
            report.parameters += e.numel();
            let raw = e.gather(self.file.bytes());
            let is_float = matches!(e.elem, Elem::F32 | Elem::F16 | Elem::BF16);
            if is_float && bf16_keys.contains(key) {
                report.bf16.push(key.clone());
                let bytes = to_f32(e.elem, &raw)
                    .iter()
                    .flat_map(|&x| unicorrn_nn::round_to_bf16(x).to_bits().to_le_bytes())
                    .collect();
                blobs.push((key, Dtype::BF16, &e.shape, bytes));
                continue;
            }
            let (dtype, bytes) = match e.elem {
                Elem::F32 => (Dtype::F32, raw),
                Elem::F16 | Elem::BF16 => {
                    report.converted.push((key.clone(), e.elem.name()));
                    (
                        Dtype::F32,
                        to_f32(e.elem, &raw)
                            .iter()
                            .flat_map(|x| x.to_le_bytes())
                            .collect(),
                    )
                }
                Elem::Other(d) => {
                    report.kept_type.push((key.clone(), e.elem.name()));
                    (d, raw)
                }
            };
            blobs.push((key, dtype, &e.shape, bytes));
        }
        let write_err = |problem: String| PthError::Write {
            path: out.to_path_buf(),
            problem,
        };
        let views = blobs
            .iter()
            .map(|(key, dtype, shape, bytes)| {
                TensorView::new(*dtype, (*shape).clone(), bytes)
                    .map(|v| ((*key).clone(), v))
                    .map_err(|e| write_err(e.to_string()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        safetensors::serialize_to_file(views, None, out).map_err(|e| write_err(e.to_string()))?;
        Ok(report)
    }
}

/// Reads the `.pth` at `input` and writes its `ckpt["model"]` tensors (keys without a
/// `module.` prefix, row-major, f32 for every float type) to `output` as safetensors.
///
/// # Errors
/// [`PthError`] naming what is malformed in the input, or [`PthError::Write`] /
/// [`PthError::Io`] when the output cannot be written.
pub fn convert_pth_to_safetensors(input: &Path, output: &Path) -> Result<ConvertReport, PthError> {
    convert_pth_to_safetensors_with(input, output, &BTreeSet::new())
}

/// [`convert_pth_to_safetensors`], writing the float tensors named in `bf16_keys` in bf16
/// (the rest as there): for a checkpoint that a bf16 model loads at half the size. The keys
/// a bf16 model packs are its [`LoadReport::packed`](unicorrn_nn::LoadReport::packed); loaded
/// in bf16, the file gives the same model as the f32 file, bit for bit.
///
/// # Errors
/// As [`convert_pth_to_safetensors`].
pub fn convert_pth_to_safetensors_with(
    input: &Path,
    output: &Path,
    bf16_keys: &BTreeSet<String>,
) -> Result<ConvertReport, PthError> {
    PthCheckpoint::open(input)?.write(output, bf16_keys)
}

/// Checks a tensor view against its storage entry and locates it in the file.
fn validate(
    key: &str,
    t: &TensorRef,
    entries: &BTreeMap<String, std::ops::Range<usize>>,
    prefix: &str,
) -> Result<Entry, PthError> {
    let bad = |problem: String| PthError::Tensor {
        key: key.to_owned(),
        problem,
    };
    let elem = Elem::from_storage(&t.class)
        .ok_or_else(|| bad(format!("unknown storage type `{}`", t.class)))?;
    let range = entries
        .get(&format!("{prefix}data/{}", t.key))
        .ok_or_else(|| bad(format!("storage `{}` is not in the archive", t.key)))?;
    let too_big = || bad("sizes overflow".into());
    let numel = usize::try_from(t.numel).map_err(|_| too_big())?;
    let storage_bytes = numel.checked_mul(elem.size()).ok_or_else(too_big)?;
    if storage_bytes > range.len() {
        return Err(bad(format!(
            "storage `{}` declares {numel} elements ({storage_bytes} bytes) but holds {} bytes",
            t.key,
            range.len()
        )));
    }
    let to_usize = |v: &u64| usize::try_from(*v).map_err(|_| too_big());
    let shape = t.size.iter().map(to_usize).collect::<Result<Vec<_>, _>>()?;
    let stride = t
        .stride
        .iter()
        .map(to_usize)
        .collect::<Result<Vec<_>, _>>()?;
    let offset = to_usize(&t.offset)?;
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(too_big)?;
    // One past the furthest element the view reads.
    let mut end = offset;
    if count > 0 {
        end = end.checked_add(1).ok_or_else(too_big)?;
        for (&d, &s) in shape.iter().zip(&stride) {
            end = (d - 1)
                .checked_mul(s)
                .and_then(|x| end.checked_add(x))
                .ok_or_else(too_big)?;
        }
    }
    if end > numel {
        return Err(bad(format!(
            "view (offset {offset}, size {shape:?}, stride {stride:?}) reads element {} of a \
             {numel}-element storage",
            end - 1
        )));
    }
    // Overlapping views (a zero stride) could claim far more elements than are stored; a
    // state dict never holds one, and refusing them bounds every copy by the file's size.
    if count > numel {
        return Err(bad(format!(
            "view of {count} elements is larger than its {numel}-element storage"
        )));
    }
    let start = range.start + offset * elem.size();
    // Row-major strides: the product of the later dimensions (size-1 dimensions are free).
    let mut expected = 1usize;
    let mut contiguous = true;
    for (&d, &s) in shape.iter().zip(&stride).rev() {
        if d != 1 && s != expected {
            contiguous = false;
        }
        expected *= d;
    }
    Ok(Entry {
        elem,
        shape,
        stride,
        start,
        contiguous,
    })
}

fn to_f32(elem: Elem, raw: &[u8]) -> Vec<f32> {
    let bits = raw
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]));
    match elem {
        Elem::F16 => bits.map(|b| f16::from_bits(b).to_f32()).collect(),
        Elem::BF16 => bits.map(|b| bf16::from_bits(b).to_f32()).collect(),
        _ => raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
    }
}

impl WeightSource for PthCheckpoint {
    fn keys(&self) -> Vec<String> {
        self.entries.keys().cloned().collect()
    }

    fn load(&self, key: &str) -> Result<Loaded, SourceError> {
        self.load_unchecked(key)
            .and_then(crate::safetensors_file::finite)
    }
}

impl PthCheckpoint {
    fn load_unchecked(&self, key: &str) -> Result<Loaded, SourceError> {
        let e = self.entries.get(key).ok_or(SourceError::Missing)?;
        let corrupt = |_| SourceError::Corrupt("element count disagrees with the shape".into());
        match e.elem {
            Elem::F32 => {
                let borrowed = e
                    .contiguous
                    .then(|| Param::borrowed(Arc::clone(&self.file), e.start, e.shape.clone()))
                    .flatten();
                if let Some(param) = borrowed {
                    return Ok(Loaded {
                        param,
                        kind: LoadKind::Borrowed,
                    });
                }
                let data = to_f32(e.elem, &e.gather(self.file.bytes()));
                Ok(Loaded {
                    param: Param::owned(e.shape.clone(), data).map_err(corrupt)?,
                    kind: LoadKind::Copied,
                })
            }
            Elem::F16 | Elem::BF16 => {
                let data = to_f32(e.elem, &e.gather(self.file.bytes()));
                Ok(Loaded {
                    param: Param::owned(e.shape.clone(), data).map_err(corrupt)?,
                    kind: LoadKind::Converted(e.elem.name()),
                })
            }
            Elem::Other(_) => Err(SourceError::DType(e.elem.name())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A permuted 3-D view gathers in row-major order of its own shape.
    #[test]
    fn strided_views_gather_row_major() {
        // Storage: 0..24 as u8 after a 3-byte header; a (2, 3, 4) array with its axes permuted
        // to shape (4, 2, 3), strides (1, 12, 4).
        let file: Vec<u8> = [9, 9, 9].into_iter().chain(0..24).collect();
        let e = Entry {
            elem: Elem::Other(Dtype::U8),
            shape: vec![4, 2, 3],
            stride: vec![1, 12, 4],
            start: 3,
            contiguous: false,
        };
        let got = e.gather(&file);
        let mut want = Vec::new();
        for k in 0..4u8 {
            for i in 0..2u8 {
                for j in 0..3u8 {
                    want.push(i * 12 + j * 4 + k);
                }
            }
        }
        assert_eq!(got, want);
    }
}
