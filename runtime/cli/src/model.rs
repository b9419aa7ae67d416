//! Which model a command runs: a preset or a config file, and weights from a file or the
//! download cache.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use unicorrn_model::{
    DType, LoadOptions, LoadReport, ModelConfig, Precision, Preset, UniCorrn, load_checkpoint,
    parameter_count, read_config,
};

use crate::progress::{Verbosity, step};
use crate::{CliError, download};

/// Which network: a built-in config or a config file.
#[derive(Args, Clone, Debug, Default)]
pub struct ConfigArgs {
    /// Built-in config: `large-stage2` (the released model) or `tiny` (the fixture model).
    #[arg(
        long,
        value_name = "NAME",
        default_value = "large-stage2",
        conflicts_with = "config"
    )]
    pub preset: String,
    /// A `config.json` (or `.yaml`) with the official field names, instead of a preset.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// The model options every model command takes.
#[derive(Args, Clone, Debug, Default)]
pub struct ModelArgs {
    /// The network.
    #[command(flatten)]
    pub network: ConfigArgs,
    /// Checkpoint: `.safetensors` with the official names, or the official `.pth`. Default:
    /// the converted download in the cache (`unicorrn download`).
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Arithmetic of the Linear layers: `f32` (exact, the parity path) or `bf16` (weights
    /// packed to bf16 at load, f32 accumulation; AMX, AVX512-BF16 or AVX2 where the CPU has them,
    /// `UNICORRN_BF16_BACKEND=amx|avx512bf16|avx2|portable` to force one).
    #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
    pub precision: PrecisionArg,
}

/// `--precision`.
#[derive(ValueEnum, Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum PrecisionArg {
    /// Exact f32, as the reference.
    #[default]
    F32,
    /// bf16 weights and inputs of every Linear layer, f32 accumulation.
    Bf16,
}

impl PrecisionArg {
    /// The model's precision.
    pub fn precision(self) -> Precision {
        match self {
            Self::F32 => Precision::F32,
            Self::Bf16 => Precision::Bf16,
        }
    }
}

/// A loaded model and where it came from.
pub struct LoadedModel {
    /// The model.
    pub model: UniCorrn,
    /// Its config.
    pub config: ModelConfig,
    /// The preset name or the config file.
    pub config_name: String,
    /// The weights file.
    pub weights: PathBuf,
    /// Parameters (elements over every tensor), when asked for: counting reads every tensor
    /// again (a copy each for a `.pth`), so only `info` asks.
    pub parameters: Option<usize>,
    /// The strict load report.
    pub report: LoadReport,
}

/// The config the options name.
///
/// # Errors
/// [`CliError`] for an unknown preset or an unreadable / malformed config file.
pub fn resolve_config(args: &ConfigArgs) -> Result<(ModelConfig, String), CliError> {
    if let Some(path) = &args.config {
        let config = read_config(path).map_err(|e| CliError::new(e.to_string()))?;
        return Ok((config, path.display().to_string()));
    }
    let preset = Preset::from_name(&args.preset).ok_or_else(|| {
        CliError::usage(format!(
            "unknown preset `{}`: choose `large-stage2` or `tiny`, or pass --config FILE",
            args.preset
        ))
    })?;
    let config = preset
        .config()
        .map_err(|e| CliError::new(format!("preset {}: {e}", preset.name())))?;
    Ok((config, preset.name().to_owned()))
}

/// The weights file: `--weights`, else the cache's converted download.
///
/// # Errors
/// [`CliError`] saying exactly what to run when neither exists.
pub fn resolve_weights(args: &ModelArgs) -> Result<PathBuf, CliError> {
    if let Some(w) = &args.weights {
        return Ok(w.clone());
    }
    let dir = download::default_cache_dir().map_err(|e| CliError::new(e.to_string()))?;
    download::cached_weights(&dir)
        .ok_or_else(|| CliError::new(download::missing_weights_hint(&dir)))
}

/// Loads the model the options name (strict: every tensor used, none missing).
///
/// # Errors
/// [`CliError`] for an unreadable or malformed checkpoint, or one that does not fit the
/// config (the message lists the tensors).
pub fn load(
    args: &ModelArgs,
    verbosity: Verbosity,
    count_parameters: bool,
) -> Result<LoadedModel, CliError> {
    let (config, config_name) = resolve_config(&args.network)?;
    let weights = resolve_weights(args)?;
    let label = format!("loading {} with {}", config_name, weights.display());
    let (loaded, _) = step(label, verbosity, || -> Result<_, CliError> {
        let options = LoadOptions::with_precision(args.precision.precision());
        let loaded = load_checkpoint(&config, &config_name, &weights, &options)
            .map_err(|e| CliError::new(e.to_string()))?;
        let parameters = count_parameters.then(|| parameter_count(loaded.source.as_ref()));
        Ok((loaded.model, loaded.report, parameters))
    });
    let (model, report, parameters) = loaded?;
    let bf16_stored = report
        .converted
        .iter()
        .filter(|(_, dtype)| *dtype == DType::BF16)
        .count();
    if bf16_stored > 0 && args.precision == PrecisionArg::F32 && verbosity == Verbosity::Normal {
        // An f32 run of a `convert --dtype bf16` file computes with rounded weights.
        eprintln!(
            "note: {bf16_stored} tensors of {} are stored in bf16: the f32 model uses them as \
             stored, not the exact checkpoint (pass --precision bf16, or the f32 file)",
            weights.display()
        );
    }
    Ok(LoadedModel {
        model,
        config,
        config_name,
        weights,
        parameters,
        report,
    })
}
