use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use half::{bf16, f16};
use safetensors::{Dtype, SafeTensors};
use unicorrn_nn::{DType, LoadKind, Loaded, Param, SourceError, Storage, WeightSource};

/// Opening or parsing a checkpoint failed.
#[derive(Debug)]
pub enum CheckpointError {
    /// The file could not be opened or mapped.
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The safetensors header is missing, truncated or inconsistent with the data.
    Header {
        /// The file (empty for an in-memory buffer).
        path: PathBuf,
        /// What the parser found wrong.
        reason: String,
    },
}

impl fmt::Display for CheckpointError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { path, source } => write!(f, "cannot read `{}`: {source}", path.display()),
            Self::Header { path, reason } => {
                write!(
                    f,
                    "`{}` is not a valid safetensors file: {reason}",
                    path.display()
                )
            }
        }
    }
}

impl std::error::Error for CheckpointError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { source, .. } => Some(source),
            Self::Header { .. } => None,
        }
    }
}

#[derive(Clone, Debug)]
struct Entry {
    dtype: Dtype,
    shape: Vec<usize>,
    /// Absolute byte range in the file.
    start: usize,
    end: usize,
}

/// A tensor's stored form: type, shape and bytes (little-endian).
#[derive(Clone, Copy, Debug)]
pub struct RawTensor<'a> {
    /// Stored element type, by its safetensors name (`"F32"`, `"I64"`, …).
    pub dtype: &'a str,
    /// Shape, outermost first.
    pub shape: &'a [usize],
    /// The bytes.
    pub bytes: &'a [u8],
}

/// A `.safetensors` file, memory-mapped (or held in memory), with its header parsed and
/// validated once.
pub struct SafetensorsFile {
    storage: Arc<dyn Storage>,
    entries: BTreeMap<String, Entry>,
    metadata: BTreeMap<String, String>,
}

impl SafetensorsFile {
    /// Maps `path` and parses its header.
    ///
    /// # Errors
    /// [`CheckpointError::Io`] when the file cannot be opened or mapped,
    /// [`CheckpointError::Header`] when it is not a valid safetensors file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, CheckpointError> {
        let path = path.as_ref();
        let io = |source| CheckpointError::Io {
            path: path.to_path_buf(),
            source,
        };
        let map = crate::mapped::map_file(path).map_err(io)?;
        Self::from_storage(Arc::new(map), path)
    }

    /// Parses a checkpoint already in memory.
    ///
    /// # Errors
    /// [`CheckpointError::Header`] when the bytes are not a valid safetensors file.
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Self, CheckpointError> {
        Self::from_storage(Arc::new(bytes), Path::new(""))
    }

    fn from_storage(storage: Arc<dyn Storage>, path: &Path) -> Result<Self, CheckpointError> {
        let header_err = |e: safetensors::SafeTensorError| CheckpointError::Header {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        let (header_len, meta) = SafeTensors::read_metadata(storage.bytes()).map_err(header_err)?;
        let data_start = 8 + header_len;
        let entries = meta
            .tensors()
            .into_iter()
            .map(|(name, info)| {
                let entry = Entry {
                    dtype: info.dtype,
                    shape: info.shape.clone(),
                    start: data_start + info.data_offsets.0,
                    end: data_start + info.data_offsets.1,
                };
                (name, entry)
            })
            .collect();
        let metadata = meta
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default();
        Ok(Self {
            storage,
            entries,
            metadata,
        })
    }

    /// The `__metadata__` string map of the header.
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// Number of tensors.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the file holds no tensor.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The stored form of `key`, whatever its type.
    pub fn raw(&self, key: &str) -> Option<RawTensor<'_>> {
        let e = self.entries.get(key)?;
        let bytes = self.storage.bytes().get(e.start..e.end)?;
        Some(RawTensor {
            dtype: dtype_name(e.dtype),
            shape: &e.shape,
            bytes,
        })
    }
}

fn dtype_name(d: Dtype) -> &'static str {
    match d {
        Dtype::BOOL => "BOOL",
        Dtype::U8 => "U8",
        Dtype::I8 => "I8",
        Dtype::I16 => "I16",
        Dtype::U16 => "U16",
        Dtype::F16 => "F16",
        Dtype::BF16 => "BF16",
        Dtype::I32 => "I32",
        Dtype::U32 => "U32",
        Dtype::F32 => "F32",
        Dtype::F64 => "F64",
        Dtype::I64 => "I64",
        Dtype::U64 => "U64",
        _ => "an unsupported type",
    }
}

/// Refuses a tensor holding NaN or an infinity: a broken checkpoint is reported at load,
/// by tensor (the loader names the key), instead of surfacing later as a non-finite
/// activation or query.
pub(crate) fn finite(loaded: Loaded) -> Result<Loaded, SourceError> {
    match loaded.param.data().iter().position(|v| !v.is_finite()) {
        None => Ok(loaded),
        Some(i) => Err(SourceError::Corrupt(format!(
            "element {i} of shape {:?} is {}, not a finite number",
            loaded.param.shape(),
            loaded.param.data()[i]
        ))),
    }
}

impl WeightSource for SafetensorsFile {
    fn keys(&self) -> Vec<String> {
        self.entries.keys().cloned().collect()
    }

    fn load(&self, key: &str) -> Result<Loaded, SourceError> {
        self.load_unchecked(key).and_then(finite)
    }
}

impl SafetensorsFile {
    fn load_unchecked(&self, key: &str) -> Result<Loaded, SourceError> {
        let e = self.entries.get(key).ok_or(SourceError::Missing)?;
        let bytes = self
            .storage
            .bytes()
            .get(e.start..e.end)
            .ok_or_else(|| SourceError::Corrupt("data range outside the file".into()))?;
        let corrupt = |_| SourceError::Corrupt("element count disagrees with the shape".into());
        match e.dtype {
            Dtype::F32 => {
                if let Some(param) =
                    Param::borrowed(Arc::clone(&self.storage), e.start, e.shape.clone())
                {
                    return Ok(Loaded {
                        param,
                        kind: LoadKind::Borrowed,
                    });
                }
                let data: Vec<f32> = bytes
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect();
                Ok(Loaded {
                    param: Param::owned(e.shape.clone(), data).map_err(corrupt)?,
                    kind: LoadKind::Copied,
                })
            }
            Dtype::F16 | Dtype::BF16 => {
                let half_bits = bytes
                    .chunks_exact(2)
                    .map(|c| u16::from_le_bytes([c[0], c[1]]));
                let (data, dtype): (Vec<f32>, _) = if e.dtype == Dtype::F16 {
                    (
                        half_bits.map(|b| f16::from_bits(b).to_f32()).collect(),
                        DType::F16,
                    )
                } else {
                    (
                        half_bits.map(|b| bf16::from_bits(b).to_f32()).collect(),
                        DType::BF16,
                    )
                };
                Ok(Loaded {
                    param: Param::owned(e.shape.clone(), data).map_err(corrupt)?,
                    kind: LoadKind::Converted(dtype),
                })
            }
            other => Err(SourceError::DType(DType::Other(
                dtype_name(other).to_owned(),
            ))),
        }
    }
}
