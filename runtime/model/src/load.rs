//! One loader for every caller (the commands, the server, the tests): a config file (the
//! official JSON, or the official YAML) and a checkpoint file (safetensors with the official
//! names, or the official `.pth`, told apart by the file's first bytes), into a model and
//! its strict load report.

use std::fmt;
use std::path::{Path, PathBuf};

use unicorrn_nn::{LoadReport, WeightSource};

use crate::{
    FileError, LoadOptions, MAX_CONFIG_FILE_BYTES, ModelConfig, ModelError, PthCheckpoint,
    SafetensorsFile, UniCorrn, read_text_bounded, yaml,
};

/// A config or checkpoint file could not be read, or the weights do not fit the config.
#[derive(Debug)]
pub enum LoadFileError {
    /// A file could not be read (absent, too large, not UTF-8…; the error names it).
    File(FileError),
    /// The config file is malformed.
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The checkpoint file is unreadable or malformed.
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The checkpoint does not fit the config (the load report lists every tensor).
    Fit {
        /// The checkpoint.
        weights: PathBuf,
        /// The config's name (a preset or a file).
        config: String,
        /// The model's error.
        source: Box<ModelError>,
    },
}

impl fmt::Display for LoadFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::File(e) => e.fmt(f),
            Self::Config { path, problem } => write!(f, "config {}: {problem}", path.display()),
            Self::Checkpoint { path, problem } => {
                write!(f, "checkpoint {}: {problem}", path.display())
            }
            Self::Fit {
                weights,
                config,
                source,
            } => write!(
                f,
                "the weights {} do not fit the config {config}: {source}",
                weights.display()
            ),
        }
    }
}

impl std::error::Error for LoadFileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::File(e) => Some(e),
            Self::Fit { source, .. } => Some(source.as_ref()),
            Self::Config { .. } | Self::Checkpoint { .. } => None,
        }
    }
}

/// Reads a config file: YAML for a `.yaml` / `.yml` name, JSON otherwise.
///
/// # Errors
/// [`LoadFileError::File`] for an unreadable or oversized file, [`LoadFileError::Config`]
/// for a malformed one.
pub fn read_config(path: &Path) -> Result<ModelConfig, LoadFileError> {
    let bad = |problem: String| LoadFileError::Config {
        path: path.to_path_buf(),
        problem,
    };
    let text =
        read_text_bounded(path, "config", MAX_CONFIG_FILE_BYTES).map_err(LoadFileError::File)?;
    let is_yaml = path
        .extension()
        .is_some_and(|x| x.eq_ignore_ascii_case("yaml") || x.eq_ignore_ascii_case("yml"));
    if is_yaml {
        let json = yaml::to_json(&text).map_err(bad)?;
        ModelConfig::from_value(json)
    } else {
        ModelConfig::from_json(&text)
    }
    .map_err(|e| bad(e.to_string()))
}

/// Whether `path` starts like a zip archive (the official `.pth` is one).
fn is_zip(path: &Path) -> bool {
    use std::io::Read;
    let mut magic = [0u8; 4];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut magic))
        .is_ok_and(|()| &magic == b"PK\x03\x04")
}

/// Opens a checkpoint: the official `.pth` (a zip) or a safetensors file.
///
/// # Errors
/// [`LoadFileError::Checkpoint`] for an unreadable or malformed file.
pub fn open_checkpoint(path: &Path) -> Result<Box<dyn WeightSource>, LoadFileError> {
    let bad = |problem: String| LoadFileError::Checkpoint {
        path: path.to_path_buf(),
        problem,
    };
    Ok(if is_zip(path) {
        Box::new(PthCheckpoint::open(path).map_err(|e| bad(e.to_string()))?)
    } else {
        Box::new(SafetensorsFile::open(path).map_err(|e| bad(e.to_string()))?)
    })
}

/// A model loaded from files.
pub struct Loaded {
    /// The model.
    pub model: UniCorrn,
    /// The strict load report (every tensor used, none missing; which were borrowed,
    /// copied, converted or packed).
    pub report: LoadReport,
    /// The checkpoint, still open (to count its parameters, say).
    pub source: Box<dyn WeightSource>,
}

/// Loads `weights` for `config` (named `config_name` in errors) with `options`.
///
/// # Errors
/// [`LoadFileError::Checkpoint`] for an unreadable checkpoint; [`LoadFileError::Fit`] when
/// it does not fit the config.
pub fn load_checkpoint(
    config: &ModelConfig,
    config_name: &str,
    weights: &Path,
    options: &LoadOptions,
) -> Result<Loaded, LoadFileError> {
    let source = open_checkpoint(weights)?;
    let (model, report) =
        UniCorrn::load_with(config, source.as_ref(), options).map_err(|e| LoadFileError::Fit {
            weights: weights.to_path_buf(),
            config: config_name.to_owned(),
            source: Box::new(e),
        })?;
    Ok(Loaded {
        model,
        report,
        source,
    })
}

/// Elements over every tensor of `source` (reads each tensor again: a copy each for a
/// `.pth`).
pub fn parameter_count(source: &dyn WeightSource) -> usize {
    source
        .keys()
        .iter()
        .filter_map(|k| source.load(k).ok())
        .map(|t| t.param.shape().iter().product::<usize>())
        .sum()
}
