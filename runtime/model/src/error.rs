//! What can go wrong between a config, a checkpoint and a forward pass.

use std::fmt;

use unicorrn_decoder::matching::MatchingError;
use unicorrn_nn::{ForwardError, LoadError};

use crate::ConfigError;

/// The model refused its config, its weights or its inputs.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelError {
    /// A config field is missing, malformed, or inconsistent with another (the module that
    /// refused it checks the sizes).
    Config(ConfigError),
    /// The checkpoint does not fit the config: missing, unused, mis-shaped or mistyped
    /// tensors (the report lists every one).
    Load(LoadError),
    /// A module refused its inputs during the forward pass.
    Forward {
        /// The module (`"img_encoder"`, `"pcd_encoder"`, `"feat_encoder"`, `"decoder"`, …).
        module: &'static str,
        /// Its error.
        error: ModuleError,
    },
    /// bf16 was asked for and its kernel cannot run: the backend named (by the load options
    /// or `UNICORRN_BF16_BACKEND`) is unknown or this CPU lacks it.
    Bf16(String),
    /// An input the model cannot take (wrong cloud count, missing query columns, …).
    Input {
        /// Which input (`"src"`, `"tgt"`, `"queries"`).
        input: &'static str,
        /// What is wrong with it.
        problem: String,
    },
    /// One pair of a batch failed ([`UniCorrn::forward_batch`](crate::UniCorrn::forward_batch)).
    Pair {
        /// The pair's index in the batch.
        pair: usize,
        /// Its error.
        error: Box<ModelError>,
    },
}

/// The error of a module that refused its inputs, as the module returned it.
#[derive(Clone, Debug, PartialEq)]
pub enum ModuleError {
    /// The encoders, the fusion encoder and the upsamplers (their layers' and attention's
    /// errors).
    Layers(ForwardError),
    /// The matching decoder.
    Matching(MatchingError),
}

impl fmt::Display for ModuleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Layers(e) => e.fmt(f),
            Self::Matching(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for ModuleError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Layers(e) => Some(e),
            Self::Matching(e) => Some(e),
        }
    }
}

impl From<ForwardError> for ModuleError {
    fn from(e: ForwardError) -> Self {
        Self::Layers(e)
    }
}

impl From<unicorrn_tensor::TensorError> for ModuleError {
    fn from(e: unicorrn_tensor::TensorError) -> Self {
        Self::Layers(ForwardError::Tensor(e))
    }
}

impl From<MatchingError> for ModuleError {
    fn from(e: MatchingError) -> Self {
        Self::Matching(e)
    }
}

impl ModelError {
    /// `module` refused its inputs with `error`.
    pub(crate) fn forward(module: &'static str, error: impl Into<ModuleError>) -> Self {
        Self::Forward {
            module,
            error: error.into(),
        }
    }
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config(e) => e.fmt(f),
            Self::Load(e) => e.fmt(f),
            Self::Bf16(e) => write!(f, "bf16: {e}"),
            Self::Forward { module, error } => write!(f, "`{module}` forward: {error}"),
            Self::Input { input, problem } => write!(f, "input `{input}`: {problem}"),
            Self::Pair { pair, error } => write!(f, "pair {pair} of the batch: {error}"),
        }
    }
}

impl std::error::Error for ModelError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Config(e) => Some(e),
            Self::Load(e) => Some(e),
            Self::Forward { error, .. } => Some(error),
            Self::Pair { error, .. } => Some(error.as_ref()),
            Self::Bf16(_) | Self::Input { .. } => None,
        }
    }
}

impl From<ConfigError> for ModelError {
    fn from(e: ConfigError) -> Self {
        Self::Config(e)
    }
}

impl From<LoadError> for ModelError {
    fn from(e: LoadError) -> Self {
        Self::Load(e)
    }
}
