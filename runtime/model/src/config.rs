//! The official model config (`config.json` as `CfgNode.to_dict()` writes it, or the same
//! fields from the YAML), read field by field with errors naming the field.

use std::fmt;

use serde_json::Value;
use unicorrn_ptv3::PtConfig;
use unicorrn_vit::VitConfig;

/// A config field is missing or has the wrong type or value.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConfigError {
    /// Dotted path of the field (`BACKBONE.IMAGE.DEPTH`).
    pub field: String,
    /// What is wrong.
    pub problem: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "config field `{}`: {}", self.field, self.problem)
    }
}

impl std::error::Error for ConfigError {}

/// The parsed config of the whole model.
#[derive(Clone, Debug)]
pub struct ModelConfig {
    root: Value,
}

impl ModelConfig {
    /// Parses `config.json` text.
    ///
    /// # Errors
    /// [`ConfigError`] (field `""`) when the text is not a JSON object.
    pub fn from_json(text: &str) -> Result<Self, ConfigError> {
        let root: Value = serde_json::from_str(text).map_err(|e| ConfigError {
            field: String::new(),
            problem: format!("not valid JSON: {e}"),
        })?;
        if !root.is_object() {
            return Err(ConfigError {
                field: String::new(),
                problem: "not a JSON object".into(),
            });
        }
        Ok(Self { root })
    }

    fn get(&self, path: &str) -> Result<&Value, ConfigError> {
        path.split('.').try_fold(&self.root, |v, key| {
            v.get(key).ok_or_else(|| ConfigError {
                field: path.into(),
                problem: "missing".into(),
            })
        })
    }

    fn usize(&self, path: &str) -> Result<usize, ConfigError> {
        let v = self.get(path)?;
        v.as_u64()
            .and_then(|n| usize::try_from(n).ok())
            .ok_or_else(|| ConfigError {
                field: path.into(),
                problem: format!("expected a non-negative integer, found {v}"),
            })
    }

    fn f64(&self, path: &str) -> Result<f64, ConfigError> {
        let v = self.get(path)?;
        v.as_f64().ok_or_else(|| ConfigError {
            field: path.into(),
            problem: format!("expected a number, found {v}"),
        })
    }

    fn bool(&self, path: &str) -> Result<bool, ConfigError> {
        let v = self.get(path)?;
        v.as_bool().ok_or_else(|| ConfigError {
            field: path.into(),
            problem: format!("expected true or false, found {v}"),
        })
    }

    fn str(&self, path: &str) -> Result<&str, ConfigError> {
        let v = self.get(path)?;
        v.as_str().ok_or_else(|| ConfigError {
            field: path.into(),
            problem: format!("expected a string, found {v}"),
        })
    }

    fn usize_list(&self, path: &str) -> Result<Vec<usize>, ConfigError> {
        let v = self.get(path)?;
        let bad = || ConfigError {
            field: path.into(),
            problem: format!("expected a list of non-negative integers, found {v}"),
        };
        v.as_array()
            .ok_or_else(bad)?
            .iter()
            .map(|n| {
                n.as_u64()
                    .and_then(|n| usize::try_from(n).ok())
                    .ok_or_else(bad)
            })
            .collect()
    }

    /// The point encoder's hyper-parameters (`BACKBONE.POINT_CLOUD.*`). The list lengths
    /// and sizes are checked when the encoder is built (`PtConfig::check`).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first missing or malformed field.
    pub fn ptv3(&self) -> Result<PtConfig, ConfigError> {
        let p = |field: &str| format!("BACKBONE.POINT_CLOUD.{field}");
        Ok(PtConfig {
            in_channels: self.usize(&p("IN_CHANNELS"))?,
            depths: self.usize_list(&p("ENC_DEPTHS"))?,
            channels: self.usize_list(&p("ENC_CHANNELS"))?,
            heads: self.usize_list(&p("ENC_NUM_HEADS"))?,
            patch_sizes: self.usize_list(&p("ENC_PATCH_SIZE"))?,
            mlp_ratio: self.f64(&p("MLP_RATIO"))?,
            qkv_bias: self.bool(&p("QKV_BIAS"))?,
            shuffle_orders: self.bool(&p("SHUFFLE_ORDERS"))?,
            strides: self.usize_list(&p("STRIDE"))?,
        })
    }

    /// The image encoder's hyper-parameters.
    ///
    /// # Errors
    /// [`ConfigError`] naming the first missing or malformed field.
    pub fn vit(&self) -> Result<VitConfig, ConfigError> {
        let dim = self.usize("BACKBONE.IMAGE.EMBED_DIM")?;
        let ratio = self.f64("BACKBONE.IMAGE.MLP_RATIO")?;
        let mlp_hidden = (dim as f64 * ratio) as usize;
        let pos = self.str("IMG_POS_EMBED")?;
        let rope_base = pos
            .strip_prefix("RoPE")
            .and_then(|b| b.parse::<f32>().ok())
            .filter(|b| b.is_finite() && *b > 0.0)
            .ok_or_else(|| ConfigError {
                field: "IMG_POS_EMBED".into(),
                problem: format!("expected `RoPE<base>` (e.g. RoPE100), found `{pos}`"),
            })?;
        Ok(VitConfig {
            patch_size: self.usize("PATCH_SIZE")?,
            dim,
            depth: self.usize("BACKBONE.IMAGE.DEPTH")?,
            heads: self.usize("BACKBONE.IMAGE.NUM_HEADS")?,
            mlp_hidden,
            qkv_bias: self.bool("BACKBONE.IMAGE.QKV_BIAS")?,
            rope_base,
        })
    }
}
