//! What can go wrong between a config, a checkpoint and a forward pass.

use std::fmt;

use unicorrn_nn::LoadError;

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
        problem: String,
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
}

impl ModelError {
    /// `module` refused its inputs with `error`.
    pub(crate) fn forward(module: &'static str, error: &dyn fmt::Display) -> Self {
        Self::Forward {
            module,
            problem: error.to_string(),
        }
    }
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config(e) => e.fmt(f),
            Self::Load(e) => e.fmt(f),
            Self::Bf16(e) => write!(f, "bf16: {e}"),
            Self::Forward { module, problem } => write!(f, "`{module}` forward: {problem}"),
            Self::Input { input, problem } => write!(f, "input `{input}`: {problem}"),
        }
    }
}

impl std::error::Error for ModelError {}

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
