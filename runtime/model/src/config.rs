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

    /// The network image size `(width, height)` (`IMG_SIZE`, official order `[W, H]`):
    /// every image is resized to it before the encoder.
    ///
    /// # Errors
    /// [`ConfigError`] when `IMG_SIZE` is missing, not two positive integers.
    pub fn image_size(&self) -> Result<(usize, usize), ConfigError> {
        match self.usize_list("IMG_SIZE")?.as_slice() {
            &[w, h] if w > 0 && h > 0 => Ok((w, h)),
            other => Err(ConfigError {
                field: "IMG_SIZE".into(),
                problem: format!("expected [width, height] of positive integers, found {other:?}"),
            }),
        }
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

    // ---- matching decoder (`DECODER.*`) ----

    /// The matching decoder's hyper-parameters (`DECODER.*`; the image cell size
    /// `PATCH_SIZE / FEAT_ENCODER.IMG_UPSAMPLER.UPSCALE_FACTOR`). Sizes are checked when the
    /// decoder is built (`MatchingConfig::check`).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first missing or malformed field.
    pub fn decoder(&self) -> Result<unicorrn_decoder::matching::MatchingConfig, ConfigError> {
        let in_dim = self.usize("DECODER.DEC_EMBED_DIM")?;
        let upscale = self.usize("FEAT_ENCODER.IMG_UPSAMPLER.UPSCALE_FACTOR")?;
        let patch = self.usize("PATCH_SIZE")?;
        if upscale == 0 || !patch.is_multiple_of(upscale) {
            return Err(ConfigError {
                field: "FEAT_ENCODER.IMG_UPSAMPLER.UPSCALE_FACTOR".into(),
                problem: format!("must divide PATCH_SIZE ({patch}), found {upscale}"),
            });
        }
        Ok(unicorrn_decoder::matching::MatchingConfig {
            in_dim,
            query_dim: in_dim / 2,
            pos_dim: self.usize("DECODER.POS_EMBED_DIM")?,
            depth: self.usize("DECODER.DEC_DEPTH")?,
            heads: self.usize("DECODER.NUM_HEADS")?,
            mlp_ratio: self.f64("DECODER.MLP_RATIO")?,
            k: self.usize("DECODER.K")?,
            cell_size: patch / upscale,
        })
    }
    // ---- feature fusion and upsamplers (`FEAT_ENCODER.*`) ----

    fn list_len(&self, path: &str) -> Result<usize, ConfigError> {
        let v = self.get(path)?;
        v.as_array().map(Vec::len).ok_or_else(|| ConfigError {
            field: path.into(),
            problem: format!("expected a list, found {v}"),
        })
    }

    fn first_usize(&self, path: &str) -> Result<usize, ConfigError> {
        self.usize_list(path)?
            .first()
            .copied()
            .ok_or_else(|| ConfigError {
                field: path.into(),
                problem: "expected a list with one entry per stage, found an empty list".into(),
            })
    }

    /// The fusion encoder's hyper-parameters (`FEAT_ENCODER.*`, `PATCH_SIZE`). Sizes are
    /// checked when the encoder is built (`FusionConfig::check`).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first missing or malformed field.
    pub fn fusion(&self) -> Result<unicorrn_decoder::fusion::FusionConfig, ConfigError> {
        let f = |field: &str| format!("FEAT_ENCODER.{field}");
        let dim = self.usize(&f("DEC_EMBED_DIM"))?;
        Ok(unicorrn_decoder::fusion::FusionConfig {
            image_channels: self.usize(&f("IMG_ENC_EMBED_DIM"))?,
            point_channels: self.usize(&f("PCD_ENC_EMBED_DIM"))?,
            dim,
            depth: self.usize(&f("DEC_DEPTH"))?,
            heads: self.usize(&f("NUM_HEADS"))?,
            mlp_hidden: (dim as f64 * self.f64(&f("MLP_RATIO"))?) as usize,
            qkv_bias: self.bool(&f("QKV_BIAS"))?,
            order_rows: self.list_len(&f("POINT_ORDER"))?,
            patch_size: self.usize(&f("POINT_CLOUD_PATCH_SIZE"))?,
            image_patch: self.usize("PATCH_SIZE")?,
        })
    }

    /// Both upsamplers' hyper-parameters (`FEAT_ENCODER.IMG_UPSAMPLER.*`,
    /// `FEAT_ENCODER.PCD_UPSAMPLER.*`; the point upsampler's first and only stage).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first missing or malformed field.
    pub fn upsamplers(&self) -> Result<unicorrn_decoder::upsample::UpsamplerConfigs, ConfigError> {
        use unicorrn_decoder::upsample::{
            ImageUpsamplerConfig, PointUpsamplerConfig, UpsamplerConfigs,
        };
        let i = |field: &str| format!("FEAT_ENCODER.IMG_UPSAMPLER.{field}");
        let p = |field: &str| format!("FEAT_ENCODER.PCD_UPSAMPLER.{field}");
        let backbone = self.usize(&i("BBONE_CHANNEL"))?;
        let enc = self.usize(&i("ENC_CHANNEL"))?;
        let channels = self.first_usize(&p("DEC_DIMS"))?;
        Ok(UpsamplerConfigs {
            image: ImageUpsamplerConfig {
                backbone_channels: backbone,
                fused_channels: enc,
                factor: self.usize(&i("UPSCALE_FACTOR"))?,
                out_channels: self.usize(&i("DEC_CHANNEL"))?,
                mlp_hidden: ((backbone + enc) as f64 * self.f64(&i("MLP_RATIO"))?) as usize,
            },
            points: PointUpsamplerConfig {
                backbone_channels: self.first_usize(&p("BBONE_DIMS"))?,
                fused_channels: self.usize(&p("ENC_EMBED_DIM"))?,
                channels,
                depth: self.first_usize(&p("DEC_DEPTHS"))?,
                heads: self.first_usize(&p("NUM_HEADS"))?,
                mlp_hidden: (channels as f64 * self.f64(&p("MLP_RATIO"))?) as usize,
                qkv_bias: self.bool(&p("QKV_BIAS"))?,
                patch_size: self.first_usize(&p("PATCH_SIZE"))?,
                order_rows: self.list_len(&p("POINT_ORDER"))?,
            },
        })
    }
}
