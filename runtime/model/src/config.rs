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

/// Sane bounds of every config value, checked when the value is read, before any module
/// (and any buffer) is built from it. The official LARGE model is far inside each one
/// (EMBED_DIM 1024, DEPTH 24, IMG_SIZE 512 × 384, MLP_RATIO 4).
pub mod bounds {
    use core::ops::RangeInclusive;

    /// Channel widths (`EMBED_DIM`, `DEC_EMBED_DIM`, `ENC_CHANNELS`, …).
    pub const DIM: RangeInclusive<usize> = 1..=16_384;
    /// Block counts (`DEPTH`, `DEC_DEPTH`, `ENC_DEPTHS`, …); 0 is a stage without blocks.
    pub const DEPTH: RangeInclusive<usize> = 0..=256;
    /// Attention heads.
    pub const HEADS: RangeInclusive<usize> = 1..=1024;
    /// `MLP_RATIO`: a finite ratio in this range.
    pub const MLP_RATIO: RangeInclusive<f64> = 0.0625..=16.0;
    /// An MLP's hidden width (`dim · MLP_RATIO`).
    pub const MLP_HIDDEN: RangeInclusive<usize> = 1..=65_536;
    /// Each side of `IMG_SIZE` (pixels of the network image).
    pub const IMG_SIDE: RangeInclusive<usize> = 1..=4096;
    /// `PATCH_SIZE` (pixels).
    pub const PATCH: RangeInclusive<usize> = 1..=64;
    /// Point patch sizes (`ENC_PATCH_SIZE`, `POINT_CLOUD_PATCH_SIZE`, …).
    pub const POINT_PATCH: RangeInclusive<usize> = 1..=65_536;
    /// Pooling strides (`STRIDE`).
    pub const STRIDE: RangeInclusive<usize> = 1..=16;
    /// Input channels of a point (`IN_CHANNELS`).
    pub const IN_CHANNELS: RangeInclusive<usize> = 1..=64;
    /// The decoder's neighbour count `K`.
    pub const K: RangeInclusive<usize> = 1..=256;
    /// Entries of a per-stage list (`ENC_DEPTHS`, `DEC_DIMS`, …).
    pub const STAGES: RangeInclusive<usize> = 1..=16;
    /// The activations implemented (`ACTIVATION`).
    pub const ACTIVATIONS: &[&str] = &["gelu"];
    /// The serialization orders (`POINT_ORDER` entries): one to four of them.
    pub const POINT_ORDERS: &[&str] = &["z", "z-trans", "hilbert", "hilbert-trans"];
}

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

    fn out_of_range(path: &str, value: &dyn fmt::Display, range: &dyn fmt::Debug) -> ConfigError {
        ConfigError {
            field: path.into(),
            problem: format!("{value} is outside the accepted range {range:?}"),
        }
    }

    /// An integer in `range`.
    fn usize_in(
        &self,
        path: &str,
        range: core::ops::RangeInclusive<usize>,
    ) -> Result<usize, ConfigError> {
        let v = self.get(path)?;
        let n = v.as_u64().ok_or_else(|| ConfigError {
            field: path.into(),
            problem: format!("expected a non-negative integer, found {v}"),
        })?;
        match usize::try_from(n) {
            Ok(n) if range.contains(&n) => Ok(n),
            _ => Err(Self::out_of_range(path, &n, &range)),
        }
    }

    /// A list of `len` entries, each in `range`.
    fn usize_list_in(
        &self,
        path: &str,
        len: core::ops::RangeInclusive<usize>,
        range: core::ops::RangeInclusive<usize>,
    ) -> Result<Vec<usize>, ConfigError> {
        let list = self.usize_list(path)?;
        if !len.contains(&list.len()) {
            return Err(ConfigError {
                field: path.into(),
                problem: format!("a list of {} entries; expected {len:?} entries", list.len()),
            });
        }
        if let Some(bad) = list.iter().find(|n| !range.contains(n)) {
            return Err(Self::out_of_range(path, bad, &range));
        }
        Ok(list)
    }

    /// `MLP_RATIO` at `path`: finite, in [`bounds::MLP_RATIO`], and giving a hidden width
    /// `dim · ratio` in [`bounds::MLP_HIDDEN`].
    fn mlp_hidden(&self, path: &str, dim: usize) -> Result<usize, ConfigError> {
        let ratio = self.f64(path)?;
        if !(ratio.is_finite() && bounds::MLP_RATIO.contains(&ratio)) {
            // `1e300` as written, not as 301 digits.
            let shown = if ratio.abs() >= 1e6 {
                format!("{ratio:e}")
            } else {
                ratio.to_string()
            };
            return Err(Self::out_of_range(path, &shown, &bounds::MLP_RATIO));
        }
        // Both factors are bounded, so the product is finite and the cast exact enough.
        let hidden = (dim as f64 * ratio) as usize;
        if !bounds::MLP_HIDDEN.contains(&hidden) {
            return Err(ConfigError {
                field: path.into(),
                problem: format!(
                    "{dim} × {ratio} = {hidden} hidden channels, outside {:?}",
                    bounds::MLP_HIDDEN
                ),
            });
        }
        Ok(hidden)
    }

    /// An optional `ACTIVATION`: absent (the official default, GELU) or a name in
    /// [`bounds::ACTIVATIONS`].
    fn check_activation(&self, path: &str) -> Result<(), ConfigError> {
        let Ok(v) = self.get(path) else {
            return Ok(());
        };
        match v.as_str() {
            Some(name) if bounds::ACTIVATIONS.contains(&name) => Ok(()),
            _ => Err(ConfigError {
                field: path.into(),
                problem: format!(
                    "unknown activation {v}; accepted: {}",
                    bounds::ACTIVATIONS.join(", ")
                ),
            }),
        }
    }

    /// A `POINT_ORDER` list: one to four names from [`bounds::POINT_ORDERS`]; its length.
    fn point_orders(&self, path: &str) -> Result<usize, ConfigError> {
        let v = self.get(path)?;
        let accepted = bounds::POINT_ORDERS.join(", ");
        let list = v.as_array().ok_or_else(|| ConfigError {
            field: path.into(),
            problem: format!("expected a list of serialization orders ({accepted}), found {v}"),
        })?;
        if list.is_empty() || list.len() > bounds::POINT_ORDERS.len() {
            return Err(ConfigError {
                field: path.into(),
                problem: format!(
                    "{} orders; expected 1 to {} of: {accepted}",
                    list.len(),
                    bounds::POINT_ORDERS.len()
                ),
            });
        }
        for item in list {
            if !item
                .as_str()
                .is_some_and(|n| bounds::POINT_ORDERS.contains(&n))
            {
                return Err(ConfigError {
                    field: path.into(),
                    problem: format!("unknown serialization order {item}; accepted: {accepted}"),
                });
            }
        }
        Ok(list.len())
    }

    /// Every value the model reads, checked against [`bounds`] (what
    /// [`UniCorrn::load`](crate::UniCorrn::load) does before it builds anything).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first field out of bounds, unknown or malformed.
    pub fn check(&self) -> Result<(), ConfigError> {
        self.image_size()?;
        self.vit()?;
        self.ptv3()?;
        self.fusion()?;
        self.upsamplers()?;
        self.decoder()?;
        Ok(())
    }

    /// The config against a checkpoint's keys and the patch embedding's shape, before any
    /// module is built: the image encoder's `DEPTH`, `EMBED_DIM` and `PATCH_SIZE`, the
    /// fusion's and the decoder's `DEC_DEPTH`, and the point encoder's stage count and
    /// `ENC_DEPTHS`. (The strict load then checks every tensor's shape.)
    ///
    /// # Errors
    /// [`ConfigError`] naming the field and what the checkpoint holds instead.
    pub fn check_weights(&self, source: &dyn unicorrn_nn::WeightSource) -> Result<(), ConfigError> {
        let keys = source.keys();
        let vit = self.vit()?;
        let pt = self.ptv3()?;
        let mismatch =
            |field: &str, config: &dyn fmt::Display, weights: &dyn fmt::Display| ConfigError {
                field: field.into(),
                problem: format!("the config says {config}, the weights hold {weights}"),
            };
        let blocks = |prefix: &str| count_indexed(&keys, prefix);
        for (field, prefix, want) in [
            ("BACKBONE.IMAGE.DEPTH", "img_encoder.enc_blocks.", vit.depth),
            (
                "FEAT_ENCODER.DEC_DEPTH",
                "feat_encoder.dec_blocks.",
                self.usize_in("FEAT_ENCODER.DEC_DEPTH", bounds::DEPTH)?,
            ),
            (
                "DECODER.DEC_DEPTH",
                "decoder.query_decoder_blocks.",
                self.usize_in("DECODER.DEC_DEPTH", bounds::DEPTH)?,
            ),
        ] {
            let have = blocks(prefix);
            if have != want {
                return Err(mismatch(
                    field,
                    &format!("{want} blocks"),
                    &format!("{have}"),
                ));
            }
        }
        let stages = count_indexed_by(&keys, "pcd_encoder.enc.enc", '.');
        if stages != pt.depths.len() {
            return Err(mismatch(
                "BACKBONE.POINT_CLOUD.ENC_DEPTHS",
                &format!("{} stages", pt.depths.len()),
                &format!("{stages}"),
            ));
        }
        for (s, &want) in pt.depths.iter().enumerate() {
            let have = count_indexed_by(&keys, &format!("pcd_encoder.enc.enc{s}.block"), '.');
            if have != want {
                return Err(mismatch(
                    "BACKBONE.POINT_CLOUD.ENC_DEPTHS",
                    &format!("{want} blocks in stage {s}"),
                    &format!("{have}"),
                ));
            }
        }
        let key = "patch_embed.proj.weight";
        let shape = source.load(key).map(|l| l.param.shape().to_vec());
        let want = [vit.dim, 3, vit.patch_size, vit.patch_size];
        match shape {
            Ok(shape) if shape == want => Ok(()),
            Ok(shape) => Err(mismatch(
                "BACKBONE.IMAGE.EMBED_DIM / PATCH_SIZE",
                &format!("`{key}` of shape {want:?}"),
                &format!("{shape:?}"),
            )),
            Err(e) => Err(mismatch(
                "BACKBONE.IMAGE.EMBED_DIM / PATCH_SIZE",
                &format!("`{key}` of shape {want:?}"),
                &format!("no usable `{key}` ({e:?})"),
            )),
        }
    }

    /// The network image size `(width, height)` (`IMG_SIZE`, official order `[W, H]`):
    /// every image is resized to it before the encoder.
    ///
    /// # Errors
    /// [`ConfigError`] when `IMG_SIZE` is missing, not two positive integers.
    pub fn image_size(&self) -> Result<(usize, usize), ConfigError> {
        let size = match self.usize_list("IMG_SIZE")?.as_slice() {
            &[w, h] if bounds::IMG_SIDE.contains(&w) && bounds::IMG_SIDE.contains(&h) => (w, h),
            other => {
                return Err(ConfigError {
                    field: "IMG_SIZE".into(),
                    problem: format!(
                        "expected [width, height], each in {:?}, found {other:?}",
                        bounds::IMG_SIDE
                    ),
                });
            }
        };
        let patch = self.usize_in("PATCH_SIZE", bounds::PATCH)?;
        if !(size.0.is_multiple_of(patch) && size.1.is_multiple_of(patch)) {
            return Err(ConfigError {
                field: "IMG_SIZE".into(),
                problem: format!(
                    "[{}, {}] is not a multiple of PATCH_SIZE ({patch})",
                    size.0, size.1
                ),
            });
        }
        Ok(size)
    }

    /// The point encoder's hyper-parameters (`BACKBONE.POINT_CLOUD.*`). The list lengths
    /// and sizes are checked when the encoder is built (`PtConfig::check`).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first missing or malformed field.
    pub fn ptv3(&self) -> Result<PtConfig, ConfigError> {
        let p = |field: &str| format!("BACKBONE.POINT_CLOUD.{field}");
        let channels = self.usize_list_in(&p("ENC_CHANNELS"), bounds::STAGES, bounds::DIM)?;
        // The ratio is applied per stage: check it against the widest one.
        let widest = channels.iter().copied().max().unwrap_or(1);
        self.mlp_hidden(&p("MLP_RATIO"), widest)?;
        Ok(PtConfig {
            in_channels: self.usize_in(&p("IN_CHANNELS"), bounds::IN_CHANNELS)?,
            depths: self.usize_list_in(&p("ENC_DEPTHS"), bounds::STAGES, bounds::DEPTH)?,
            channels,
            heads: self.usize_list_in(&p("ENC_NUM_HEADS"), bounds::STAGES, bounds::HEADS)?,
            patch_sizes: self.usize_list_in(
                &p("ENC_PATCH_SIZE"),
                bounds::STAGES,
                bounds::POINT_PATCH,
            )?,
            mlp_ratio: self.f64(&p("MLP_RATIO"))?,
            qkv_bias: self.bool(&p("QKV_BIAS"))?,
            shuffle_orders: self.bool(&p("SHUFFLE_ORDERS"))?,
            strides: self.usize_list_in(&p("STRIDE"), 0..=16, bounds::STRIDE)?,
        })
    }

    /// The image encoder's hyper-parameters.
    ///
    /// # Errors
    /// [`ConfigError`] naming the first missing or malformed field.
    pub fn vit(&self) -> Result<VitConfig, ConfigError> {
        let dim = self.usize_in("BACKBONE.IMAGE.EMBED_DIM", bounds::DIM)?;
        let mlp_hidden = self.mlp_hidden("BACKBONE.IMAGE.MLP_RATIO", dim)?;
        self.check_activation("BACKBONE.IMAGE.ACTIVATION")?;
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
            patch_size: self.usize_in("PATCH_SIZE", bounds::PATCH)?,
            dim,
            depth: self.usize_in("BACKBONE.IMAGE.DEPTH", bounds::DEPTH)?,
            heads: self.usize_in("BACKBONE.IMAGE.NUM_HEADS", bounds::HEADS)?,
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
        let in_dim = self.usize_in("DECODER.DEC_EMBED_DIM", bounds::DIM)?;
        let upscale = self.usize_in("FEAT_ENCODER.IMG_UPSAMPLER.UPSCALE_FACTOR", bounds::PATCH)?;
        let patch = self.usize_in("PATCH_SIZE", bounds::PATCH)?;
        self.check_activation("DECODER.ACTIVATION")?;
        if self.get("DECODER.POINT_ORDER").is_ok() {
            self.point_orders("DECODER.POINT_ORDER")?;
        }
        self.mlp_hidden("DECODER.MLP_RATIO", in_dim)?;
        if upscale == 0 || !patch.is_multiple_of(upscale) {
            return Err(ConfigError {
                field: "FEAT_ENCODER.IMG_UPSAMPLER.UPSCALE_FACTOR".into(),
                problem: format!("must divide PATCH_SIZE ({patch}), found {upscale}"),
            });
        }
        Ok(unicorrn_decoder::matching::MatchingConfig {
            in_dim,
            query_dim: in_dim / 2,
            pos_dim: self.usize_in("DECODER.POS_EMBED_DIM", bounds::DIM)?,
            depth: self.usize_in("DECODER.DEC_DEPTH", bounds::DEPTH)?,
            heads: self.usize_in("DECODER.NUM_HEADS", bounds::HEADS)?,
            mlp_ratio: self.f64("DECODER.MLP_RATIO")?,
            k: self.usize_in("DECODER.K", bounds::K)?,
            cell_size: patch / upscale,
        })
    }
    // ---- feature fusion and upsamplers (`FEAT_ENCODER.*`) ----

    fn first_usize(
        &self,
        path: &str,
        range: core::ops::RangeInclusive<usize>,
    ) -> Result<usize, ConfigError> {
        let list = self.usize_list_in(path, bounds::STAGES, range)?;
        list.first().copied().ok_or_else(|| ConfigError {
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
        let dim = self.usize_in(&f("DEC_EMBED_DIM"), bounds::DIM)?;
        self.check_activation(&f("ACTIVATION"))?;
        Ok(unicorrn_decoder::fusion::FusionConfig {
            image_channels: self.usize_in(&f("IMG_ENC_EMBED_DIM"), bounds::DIM)?,
            point_channels: self.usize_in(&f("PCD_ENC_EMBED_DIM"), bounds::DIM)?,
            dim,
            depth: self.usize_in(&f("DEC_DEPTH"), bounds::DEPTH)?,
            heads: self.usize_in(&f("NUM_HEADS"), bounds::HEADS)?,
            mlp_hidden: self.mlp_hidden(&f("MLP_RATIO"), dim)?,
            qkv_bias: self.bool(&f("QKV_BIAS"))?,
            order_rows: self.point_orders(&f("POINT_ORDER"))?,
            patch_size: self.usize_in(&f("POINT_CLOUD_PATCH_SIZE"), bounds::POINT_PATCH)?,
            image_patch: self.usize_in("PATCH_SIZE", bounds::PATCH)?,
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
        let backbone = self.usize_in(&i("BBONE_CHANNEL"), bounds::DIM)?;
        let enc = self.usize_in(&i("ENC_CHANNEL"), bounds::DIM)?;
        let channels = self.first_usize(&p("DEC_DIMS"), bounds::DIM)?;
        Ok(UpsamplerConfigs {
            image: ImageUpsamplerConfig {
                backbone_channels: backbone,
                fused_channels: enc,
                factor: self.usize_in(&i("UPSCALE_FACTOR"), bounds::PATCH)?,
                out_channels: self.usize_in(&i("DEC_CHANNEL"), bounds::DIM)?,
                // Both widths are bounded: the sum cannot overflow.
                mlp_hidden: self.mlp_hidden(&i("MLP_RATIO"), backbone + enc)?,
            },
            points: PointUpsamplerConfig {
                backbone_channels: self.first_usize(&p("BBONE_DIMS"), bounds::DIM)?,
                fused_channels: self.usize_in(&p("ENC_EMBED_DIM"), bounds::DIM)?,
                channels,
                depth: self.first_usize(&p("DEC_DEPTHS"), bounds::DEPTH)?,
                heads: self.first_usize(&p("NUM_HEADS"), bounds::HEADS)?,
                mlp_hidden: self.mlp_hidden(&p("MLP_RATIO"), channels)?,
                qkv_bias: self.bool(&p("QKV_BIAS"))?,
                patch_size: self.first_usize(&p("PATCH_SIZE"), bounds::POINT_PATCH)?,
                order_rows: self.point_orders(&p("POINT_ORDER"))?,
            },
        })
    }
}

/// How many distinct `prefix<N>.` indices the keys hold (blocks `0..N` of a module).
fn count_indexed(keys: &[String], prefix: &str) -> usize {
    count_indexed_by(keys, prefix, '.')
}

/// How many distinct indices follow `prefix` up to `end` in the keys.
fn count_indexed_by(keys: &[String], prefix: &str, end: char) -> usize {
    let indices: std::collections::BTreeSet<usize> = keys
        .iter()
        .filter_map(|k| k.strip_prefix(prefix))
        .filter_map(|rest| rest.split(end).next()?.parse().ok())
        .collect();
    indices.len()
}
