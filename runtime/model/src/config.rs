//! The official model config (`config.json` as `CfgNode.to_dict()` writes it, or the same
//! fields from the YAML) as typed sections with the official field names.
//!
//! **Unknown fields are an error**, naming the field's path (`DECODER.NUM_HEAD`) and the
//! names accepted there. The config decides every shape the model allocates, so a
//! misspelt optional field (`ACTIVATON`, a `POINT_ORDER` in the wrong section) must not
//! fall back to a default and build a different model without a word; and a warning
//! would be lost by every caller that does not print it (the server, the library). Every
//! field of the official model configs is modelled, including those the model does not
//! read (dropouts, flash-attention switches, …), so official configs load unchanged; a
//! config written for a newer official version fails with the new field's name, and
//! removing that field is the fix.
//!
//! Types are checked when the config is parsed ([`ModelConfig::from_json`]); ranges and
//! the consistency between fields when a section is read ([`ModelConfig::check`] and the
//! section accessors), so that an out-of-range value still parses and is refused by name
//! before anything is built from it.

use std::fmt;

use serde::Deserialize;
use serde_json::Value;
use unicorrn_ptv3::{DownNorm, PtConfig};
use unicorrn_vit::VitConfig;

/// A config field is missing or has the wrong type or value.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConfigError {
    /// Dotted path of the field (`BACKBONE.IMAGE.DEPTH`; a list entry as
    /// `BACKBONE.POINT_CLOUD.ENC_CHANNELS[2]`).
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

/// The whole config: the official top-level fields and the three sections.
///
/// **A field that is not an official one is an error**, naming its path
/// (`DECODER.NUM_HEAD`) and the names accepted there, never a warning: the config decides
/// every shape the model allocates, so a misspelt optional field (`ACTIVATON`) must not
/// fall back to a default and build another model without a word, and a warning would be
/// lost by every caller that does not print it (the server, the library). Every field of
/// the official model configs is modelled, so they load unchanged.
///
/// Field `foo_bar` is the official `FOO_BAR`. Fields documented as *not read* are official
/// fields the model does not use: training-only values (dropouts, drop path), kernel
/// choices with the same result (flash attention), and switches this implementation builds
/// one way only (that of the released stage-2 model: `NORM_MEM`, `PRE_NORM`, …; a
/// checkpoint built the other way fails the strict load by tensor name). `MODAL_NORM` is
/// read (the stage-1 configs turn it off), and so is `REPLACE_BN_NORM` (the stage-1 release
/// config turns it off: BatchNorm in the point encoder's stem and poolings). Their types are the official ones; `check` refuses the values
/// this implementation cannot build (a module `NAME` other than the implemented one, a
/// numeric `QK_SCALE`, a `PROJECT_DIM`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "SCREAMING_SNAKE_CASE")]
#[non_exhaustive]
pub struct ModelConfig {
    /// Registered model name (`UniCorrn`); checked when given.
    pub name: Option<String>,
    /// `[width, height]` of the network image.
    pub img_size: Vec<usize>,
    /// The image encoder's patch size (pixels).
    pub patch_size: usize,
    /// Not read (both matching directions in training).
    pub bidirectional: Option<bool>,
    /// The image tokens' position encoding, `RoPE<base>`.
    pub img_pos_embed: String,
    /// The two encoders.
    pub backbone: Backbone,
    /// The fusion encoder and its upsamplers.
    pub feat_encoder: FeatEncoder,
    /// The matching decoder.
    pub decoder: Decoder,
}

/// `BACKBONE`: the image and point encoders.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "SCREAMING_SNAKE_CASE")]
#[non_exhaustive]
pub struct Backbone {
    /// The image encoder.
    pub image: ImageEncoder,
    /// The point encoder.
    pub point_cloud: PointEncoder,
}

/// `BACKBONE.IMAGE`: the CroCo v2 ViT encoder.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "SCREAMING_SNAKE_CASE")]
#[non_exhaustive]
pub struct ImageEncoder {
    /// Registered module (`CrocoV2_Encoder`); checked when given.
    pub name: Option<String>,
    /// Transformer blocks.
    pub depth: usize,
    /// Attention heads.
    pub num_heads: usize,
    /// Token width.
    pub embed_dim: usize,
    /// MLP hidden width over `EMBED_DIM`.
    pub mlp_ratio: f64,
    /// Bias of the qkv projection.
    pub qkv_bias: bool,
    /// `gelu` (the official default when absent).
    pub activation: Option<String>,
    /// Not read (training).
    pub attn_drop: Option<f64>,
    /// Not read (training).
    pub proj_drop: Option<f64>,
    /// Not read (training).
    pub drop_path: Option<f64>,
    /// Not read (the official training returns intermediate layers).
    pub return_intermediate: Option<bool>,
    /// Not read (a kernel choice, same result).
    pub use_flash_attn: Option<bool>,
}

/// `BACKBONE.POINT_CLOUD`: the Point Transformer v3 encoder.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "SCREAMING_SNAKE_CASE")]
#[non_exhaustive]
pub struct PointEncoder {
    /// Registered module (`PTv3_Encoder`); checked when given.
    pub name: Option<String>,
    /// Input channels of a point.
    pub in_channels: usize,
    /// Pooling stride between stages.
    pub stride: Vec<usize>,
    /// Blocks per stage.
    pub enc_depths: Vec<usize>,
    /// Channels per stage.
    pub enc_channels: Vec<usize>,
    /// Heads per stage.
    pub enc_num_heads: Vec<usize>,
    /// Serialized patch size per stage.
    pub enc_patch_size: Vec<usize>,
    /// An output projection width: off (`False`, `None`, `-1`) is the only one built.
    #[serde(default, deserialize_with = "de::projection")]
    pub project_dim: Option<usize>,
    /// MLP hidden width over the stage's width.
    pub mlp_ratio: f64,
    /// Bias of the qkv projection.
    pub qkv_bias: bool,
    /// An attention scale other than `head_dim^-0.5`: `None` is the only one built.
    #[serde(default, deserialize_with = "de::none_or_number")]
    pub qk_scale: Option<f64>,
    /// Not read (training).
    pub attn_drop: Option<f64>,
    /// Not read (training).
    pub proj_drop: Option<f64>,
    /// Not read (training).
    pub drop_path: Option<f64>,
    /// Not read (built pre-norm, as released).
    pub pre_norm: Option<bool>,
    /// Whether the serialization orders are shuffled per forward.
    pub shuffle_orders: bool,
    /// Not read (built without relative position encoding, as released).
    pub enable_rpe: Option<bool>,
    /// Not read (a kernel choice, same result).
    pub enable_flash: Option<bool>,
    /// `false`: the stem's and poolings' norms are `BatchNorm1d` (eps 1e-3, running
    /// statistics), as `unicorrn_large_stage1_release.yml` builds them; `true`, or absent:
    /// LayerNorm, as the released stage-2 model.
    pub replace_bn_norm: Option<bool>,
}

/// `FEAT_ENCODER`: the fusion encoder.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "SCREAMING_SNAKE_CASE")]
#[non_exhaustive]
pub struct FeatEncoder {
    /// Registered module (`UnifiedFeatureEncoder`); checked when given.
    pub name: Option<String>,
    /// Width of the image encoder's tokens.
    pub img_enc_embed_dim: usize,
    /// Width of the point encoder's last stage.
    pub pcd_enc_embed_dim: usize,
    /// Fused token width.
    pub dec_embed_dim: usize,
    /// Fusion blocks.
    pub dec_depth: usize,
    /// Attention heads.
    pub num_heads: usize,
    /// MLP hidden width over `DEC_EMBED_DIM`.
    pub mlp_ratio: f64,
    /// Bias of the qkv projections.
    pub qkv_bias: bool,
    /// `gelu` (the official default when absent).
    pub activation: Option<String>,
    /// The serialization orders the blocks cycle through.
    pub point_order: Vec<String>,
    /// A LayerNorm after each modality's embedding (stage 2, and when absent); `false` in
    /// the official stage-1 configs, whose checkpoints have no such norms.
    pub modal_norm: Option<bool>,
    /// Not read (built with the memory norm, as released).
    pub norm_mem: Option<bool>,
    /// Not read (training).
    pub fusion_attn_drop: Option<f64>,
    /// Not read (training).
    pub proj_drop: Option<f64>,
    /// Not read (training).
    pub drop_path: Option<f64>,
    /// Serialized patch size of the point tokens.
    pub point_cloud_patch_size: usize,
    /// The image upsampler.
    pub img_upsampler: ImageUpsampler,
    /// The point upsampler.
    pub pcd_upsampler: PointUpsampler,
}

/// `FEAT_ENCODER.IMG_UPSAMPLER`: the concatenating MLP upsampler.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "SCREAMING_SNAKE_CASE")]
#[non_exhaustive]
pub struct ImageUpsampler {
    /// Registered module (`CatMLPUpsampler2D`); checked when given.
    pub name: Option<String>,
    /// Width of the backbone tokens.
    pub bbone_channel: usize,
    /// Width of the fused tokens.
    pub enc_channel: usize,
    /// Upscale factor; divides `PATCH_SIZE`.
    pub upscale_factor: usize,
    /// Output width.
    pub dec_channel: usize,
    /// MLP hidden width over `BBONE_CHANNEL + ENC_CHANNEL`.
    pub mlp_ratio: f64,
}

/// `FEAT_ENCODER.PCD_UPSAMPLER`: the PTv3 point upsampler (its one stage).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "SCREAMING_SNAKE_CASE")]
#[non_exhaustive]
pub struct PointUpsampler {
    /// Registered module (`PTv3Upsampler3D`); checked when given.
    pub name: Option<String>,
    /// Width of the backbone stage it upsamples to, per stage.
    pub bbone_dims: Vec<usize>,
    /// Width of the fused tokens.
    pub enc_embed_dim: usize,
    /// Output width, per stage.
    pub dec_dims: Vec<usize>,
    /// Blocks per stage.
    pub dec_depths: Vec<usize>,
    /// Heads per stage.
    pub num_heads: Vec<usize>,
    /// Serialized patch size per stage.
    pub patch_size: Vec<usize>,
    /// The serialization orders the blocks cycle through.
    pub point_order: Vec<String>,
    /// MLP hidden width over the stage's width.
    pub mlp_ratio: f64,
    /// Bias of the qkv projection.
    pub qkv_bias: bool,
    /// As [`PointEncoder::qk_scale`].
    #[serde(default, deserialize_with = "de::none_or_number")]
    pub qk_scale: Option<f64>,
    /// Not read (training).
    pub attn_drop: Option<f64>,
    /// Not read (training).
    pub proj_drop: Option<f64>,
    /// Not read (training).
    pub drop_path: Option<f64>,
    /// Not read (built pre-norm, as released).
    pub pre_norm: Option<bool>,
    /// Not read (built without relative position encoding, as released).
    pub enable_rpe: Option<bool>,
}

/// `DECODER`: the query matching decoder.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "SCREAMING_SNAKE_CASE")]
#[non_exhaustive]
pub struct Decoder {
    /// Registered module (`QueryMatchingDecoder`); checked when given.
    pub name: Option<String>,
    /// Width of the memory tokens (the query descriptor is half of it).
    pub dec_embed_dim: usize,
    /// Width of the position encodings.
    pub pos_embed_dim: usize,
    /// Decoder blocks.
    pub dec_depth: usize,
    /// Attention heads.
    pub num_heads: usize,
    /// MLP hidden width over `DEC_EMBED_DIM`.
    pub mlp_ratio: f64,
    /// Not read (the official decoder does not read it either).
    pub qkv_bias: Option<bool>,
    /// `gelu` (the official default when absent).
    pub activation: Option<String>,
    /// Checked when given; not read (the official decoder does not read it either).
    pub point_order: Option<Vec<String>>,
    /// Not read (built with the memory norm, as released).
    pub norm_mem: Option<bool>,
    /// Neighbours of the kNN sampler.
    pub k: usize,
    /// Not read (training).
    pub fusion_attn_drop: Option<f64>,
    /// Not read (training).
    pub query_cross_attn_drop: Option<f64>,
    /// Not read (training).
    pub proj_drop: Option<f64>,
    /// Not read (training).
    pub drop_path: Option<f64>,
    /// Not read (built with every layer's residual, as released).
    pub last_layer_res_only: Option<bool>,
}

/// Deserializers of the official fields whose "off" is spelt several ways.
mod de {
    use core::fmt;

    use serde::Deserializer;
    use serde::de::{Error, Visitor};

    /// `QK_SCALE`: `None` as YAML writes it (null) or as `to_dict` JSON does (`"None"`),
    /// else a number.
    pub(super) fn none_or_number<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Option<f64>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number or None")
            }
            fn visit_unit<E: Error>(self) -> Result<Self::Value, E> {
                Ok(None)
            }
            fn visit_none<E: Error>(self) -> Result<Self::Value, E> {
                Ok(None)
            }
            fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
                d.deserialize_any(self)
            }
            fn visit_str<E: Error>(self, s: &str) -> Result<Self::Value, E> {
                match s {
                    "None" => Ok(None),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(s), &self)),
                }
            }
            fn visit_f64<E: Error>(self, x: f64) -> Result<Self::Value, E> {
                Ok(Some(x))
            }
            fn visit_u64<E: Error>(self, x: u64) -> Result<Self::Value, E> {
                Ok(Some(x as f64))
            }
            fn visit_i64<E: Error>(self, x: i64) -> Result<Self::Value, E> {
                Ok(Some(x as f64))
            }
        }
        d.deserialize_any(V)
    }

    /// `PROJECT_DIM`: no projection as `False`, `None`, `"None"`, `-1` or `0` (the official
    /// code projects only for a truthy value other than -1), else a width.
    pub(super) fn projection<'de, D: Deserializer<'de>>(d: D) -> Result<Option<usize>, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Option<usize>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("False, None, -1 or a width")
            }
            fn visit_unit<E: Error>(self) -> Result<Self::Value, E> {
                Ok(None)
            }
            fn visit_none<E: Error>(self) -> Result<Self::Value, E> {
                Ok(None)
            }
            fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
                d.deserialize_any(self)
            }
            fn visit_bool<E: Error>(self, b: bool) -> Result<Self::Value, E> {
                if b {
                    Err(E::invalid_value(serde::de::Unexpected::Bool(b), &self))
                } else {
                    Ok(None)
                }
            }
            fn visit_str<E: Error>(self, s: &str) -> Result<Self::Value, E> {
                match s {
                    "None" => Ok(None),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(s), &self)),
                }
            }
            fn visit_u64<E: Error>(self, x: u64) -> Result<Self::Value, E> {
                match usize::try_from(x) {
                    Ok(0) => Ok(None),
                    Ok(n) => Ok(Some(n)),
                    Err(_) => Err(E::invalid_value(serde::de::Unexpected::Unsigned(x), &self)),
                }
            }
            fn visit_i64<E: Error>(self, x: i64) -> Result<Self::Value, E> {
                match x {
                    -1 => Ok(None),
                    // Non-negative integers arrive as u64.
                    _ => Err(E::invalid_value(serde::de::Unexpected::Signed(x), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// A serde error (with the path where it happened) as a [`ConfigError`] naming the field.
fn from_serde(e: &serde_path_to_error::Error<serde_json::Error>) -> ConfigError {
    let path = e.path().to_string();
    // The root's path prints as `.`.
    let path = if path == "." { String::new() } else { path };
    let message = e.inner().to_string();
    // serde names a missing or unknown field in backquotes; the path of a missing one is
    // its parent's (an unknown one's path ends with its own name already).
    let named = |prefix: &str, at_parent: bool| {
        let rest = message.strip_prefix(prefix)?;
        let (name, rest) = rest.split_once('`')?;
        let field = if path.is_empty() {
            name.to_owned()
        } else if !at_parent {
            path.clone()
        } else {
            format!("{path}.{name}")
        };
        Some((field, rest.trim_start_matches(", ").to_owned()))
    };
    if let Some((field, _)) = named("missing field `", true) {
        return ConfigError {
            field,
            problem: "missing".into(),
        };
    }
    if let Some((field, accepted)) = named("unknown field `", false) {
        return ConfigError {
            field,
            problem: format!("not an official config field here ({accepted})"),
        };
    }
    ConfigError {
        field: path,
        problem: message,
    }
}

fn out_of_range(path: &str, value: &dyn fmt::Display, range: &dyn fmt::Debug) -> ConfigError {
    ConfigError {
        field: path.into(),
        problem: format!("{value} is outside the accepted range {range:?}"),
    }
}

/// `n` (the value of `path`) in `range`.
fn in_range(
    path: &str,
    n: usize,
    range: core::ops::RangeInclusive<usize>,
) -> Result<usize, ConfigError> {
    if range.contains(&n) {
        Ok(n)
    } else {
        Err(out_of_range(path, &n, &range))
    }
}

/// A list of `len` entries, each in `range`.
fn list_in(
    path: &str,
    list: &[usize],
    len: core::ops::RangeInclusive<usize>,
    range: core::ops::RangeInclusive<usize>,
) -> Result<Vec<usize>, ConfigError> {
    if !len.contains(&list.len()) {
        return Err(ConfigError {
            field: path.into(),
            problem: format!("a list of {} entries; expected {len:?} entries", list.len()),
        });
    }
    if let Some(bad) = list.iter().find(|n| !range.contains(n)) {
        return Err(out_of_range(path, bad, &range));
    }
    Ok(list.to_vec())
}

/// The first entry of a per-stage list (the point upsampler's one stage).
fn first_in(
    path: &str,
    list: &[usize],
    range: core::ops::RangeInclusive<usize>,
) -> Result<usize, ConfigError> {
    // `list_in` refuses an empty list.
    Ok(list_in(path, list, bounds::STAGES, range)?[0])
}

/// `MLP_RATIO` at `path`: finite, in [`bounds::MLP_RATIO`], and giving a hidden width
/// `dim · ratio` in [`bounds::MLP_HIDDEN`].
fn mlp_hidden(path: &str, ratio: f64, dim: usize) -> Result<usize, ConfigError> {
    if !(ratio.is_finite() && bounds::MLP_RATIO.contains(&ratio)) {
        // `1e300` as written, not as 301 digits.
        let shown = if ratio.abs() >= 1e6 {
            format!("{ratio:e}")
        } else {
            ratio.to_string()
        };
        return Err(out_of_range(path, &shown, &bounds::MLP_RATIO));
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
fn check_activation(path: &str, name: Option<&str>) -> Result<(), ConfigError> {
    match name {
        None => Ok(()),
        Some(name) if bounds::ACTIVATIONS.contains(&name) => Ok(()),
        Some(name) => Err(ConfigError {
            field: path.into(),
            problem: format!(
                "unknown activation \"{name}\"; accepted: {}",
                bounds::ACTIVATIONS.join(", ")
            ),
        }),
    }
}

/// A `POINT_ORDER` list: one to four names from [`bounds::POINT_ORDERS`]; its length.
fn point_orders(path: &str, list: &[String]) -> Result<usize, ConfigError> {
    let accepted = bounds::POINT_ORDERS.join(", ");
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
    match list
        .iter()
        .find(|n| !bounds::POINT_ORDERS.contains(&n.as_str()))
    {
        Some(item) => Err(ConfigError {
            field: path.into(),
            problem: format!("unknown serialization order \"{item}\"; accepted: {accepted}"),
        }),
        None => Ok(list.len()),
    }
}

/// An optional module `NAME`: absent, or the one module this implementation builds.
fn check_name(path: &str, name: Option<&str>, built: &str) -> Result<(), ConfigError> {
    match name {
        Some(name) if name != built => Err(ConfigError {
            field: path.into(),
            problem: format!("\"{name}\" is not implemented; the only module built is {built}"),
        }),
        _ => Ok(()),
    }
}

impl ModelConfig {
    /// Parses `config.json` text.
    ///
    /// # Errors
    /// [`ConfigError`] (field `""`) when the text is not a JSON object; else as
    /// [`from_value`](Self::from_value).
    pub fn from_json(text: &str) -> Result<Self, ConfigError> {
        let root: Value = serde_json::from_str(text).map_err(|e| ConfigError {
            field: String::new(),
            problem: format!("not valid JSON: {e}"),
        })?;
        Self::from_value(root)
    }

    /// Reads the config from a JSON value (a parsed `config.json`, or the YAML's
    /// [`yaml::to_json`](crate::yaml::to_json)).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first field that is missing, of the wrong type, or not an
    /// official field (an unknown field is an error, see [`ModelConfig`]); field `""`
    /// when the value is not an object.
    pub fn from_value(root: Value) -> Result<Self, ConfigError> {
        if !root.is_object() {
            return Err(ConfigError {
                field: String::new(),
                problem: "not a JSON object".into(),
            });
        }
        serde_path_to_error::deserialize(root).map_err(|e| from_serde(&e))
    }

    /// Every value the model reads, checked against [`bounds`] (what
    /// [`UniCorrn::load`](crate::UniCorrn::load) does before it builds anything), and the
    /// official switches this implementation cannot build (`NAME`s, `QK_SCALE`,
    /// `PROJECT_DIM`) refused by name.
    ///
    /// # Errors
    /// [`ConfigError`] naming the first field out of bounds, unknown or malformed.
    pub fn check(&self) -> Result<(), ConfigError> {
        self.check_built()?;
        self.image_size()?;
        self.vit()?;
        self.ptv3()?;
        self.fusion()?;
        self.upsamplers()?;
        self.decoder()?;
        Ok(())
    }

    /// The official fields that select a module or a variant, against what is built.
    fn check_built(&self) -> Result<(), ConfigError> {
        let (b, f) = (&self.backbone, &self.feat_encoder);
        for (path, name, built) in [
            ("NAME", &self.name, "UniCorrn"),
            ("BACKBONE.IMAGE.NAME", &b.image.name, "CrocoV2_Encoder"),
            (
                "BACKBONE.POINT_CLOUD.NAME",
                &b.point_cloud.name,
                "PTv3_Encoder",
            ),
            ("FEAT_ENCODER.NAME", &f.name, "UnifiedFeatureEncoder"),
            (
                "FEAT_ENCODER.IMG_UPSAMPLER.NAME",
                &f.img_upsampler.name,
                "CatMLPUpsampler2D",
            ),
            (
                "FEAT_ENCODER.PCD_UPSAMPLER.NAME",
                &f.pcd_upsampler.name,
                "PTv3Upsampler3D",
            ),
            ("DECODER.NAME", &self.decoder.name, "QueryMatchingDecoder"),
        ] {
            check_name(path, name.as_deref(), built)?;
        }
        for (path, scale) in [
            ("BACKBONE.POINT_CLOUD.QK_SCALE", b.point_cloud.qk_scale),
            (
                "FEAT_ENCODER.PCD_UPSAMPLER.QK_SCALE",
                f.pcd_upsampler.qk_scale,
            ),
        ] {
            if let Some(scale) = scale {
                return Err(ConfigError {
                    field: path.into(),
                    problem: format!(
                        "{scale} is not implemented; only None (head_dim^-0.5) is built"
                    ),
                });
            }
        }
        if let Some(dim) = b.point_cloud.project_dim {
            return Err(ConfigError {
                field: "BACKBONE.POINT_CLOUD.PROJECT_DIM".into(),
                problem: format!("{dim} is not implemented; only False (no projection) is built"),
            });
        }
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
                in_range(
                    "FEAT_ENCODER.DEC_DEPTH",
                    self.feat_encoder.dec_depth,
                    bounds::DEPTH,
                )?,
            ),
            (
                "DECODER.DEC_DEPTH",
                "decoder.query_decoder_blocks.",
                in_range("DECODER.DEC_DEPTH", self.decoder.dec_depth, bounds::DEPTH)?,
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
    /// [`ConfigError`] when `IMG_SIZE` is not two integers in [`bounds::IMG_SIDE`], each a
    /// multiple of `PATCH_SIZE`.
    pub fn image_size(&self) -> Result<(usize, usize), ConfigError> {
        let size = match *self.img_size.as_slice() {
            [w, h] if bounds::IMG_SIDE.contains(&w) && bounds::IMG_SIDE.contains(&h) => (w, h),
            ref other => {
                return Err(ConfigError {
                    field: "IMG_SIZE".into(),
                    problem: format!(
                        "expected [width, height], each in {:?}, found {other:?}",
                        bounds::IMG_SIDE
                    ),
                });
            }
        };
        let patch = in_range("PATCH_SIZE", self.patch_size, bounds::PATCH)?;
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
    /// [`ConfigError`] naming the first field out of bounds.
    pub fn ptv3(&self) -> Result<PtConfig, ConfigError> {
        let s = &self.backbone.point_cloud;
        let p = |field: &str| format!("BACKBONE.POINT_CLOUD.{field}");
        let channels = list_in(
            &p("ENC_CHANNELS"),
            &s.enc_channels,
            bounds::STAGES,
            bounds::DIM,
        )?;
        // The ratio is applied per stage: check it against the widest one.
        let widest = channels.iter().copied().max().unwrap_or(1);
        mlp_hidden(&p("MLP_RATIO"), s.mlp_ratio, widest)?;
        Ok(PtConfig {
            in_channels: in_range(&p("IN_CHANNELS"), s.in_channels, bounds::IN_CHANNELS)?,
            depths: list_in(
                &p("ENC_DEPTHS"),
                &s.enc_depths,
                bounds::STAGES,
                bounds::DEPTH,
            )?,
            channels,
            heads: list_in(
                &p("ENC_NUM_HEADS"),
                &s.enc_num_heads,
                bounds::STAGES,
                bounds::HEADS,
            )?,
            patch_sizes: list_in(
                &p("ENC_PATCH_SIZE"),
                &s.enc_patch_size,
                bounds::STAGES,
                bounds::POINT_PATCH,
            )?,
            mlp_ratio: s.mlp_ratio,
            qkv_bias: s.qkv_bias,
            shuffle_orders: s.shuffle_orders,
            strides: list_in(&p("STRIDE"), &s.stride, 0..=16, bounds::STRIDE)?,
            down_norm: if s.replace_bn_norm == Some(false) {
                DownNorm::Batch
            } else {
                DownNorm::Layer
            },
        })
    }

    /// The image encoder's hyper-parameters (`BACKBONE.IMAGE.*`, `PATCH_SIZE`,
    /// `IMG_POS_EMBED`).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first field out of bounds or unknown.
    pub fn vit(&self) -> Result<VitConfig, ConfigError> {
        let s = &self.backbone.image;
        let dim = in_range("BACKBONE.IMAGE.EMBED_DIM", s.embed_dim, bounds::DIM)?;
        let mlp_hidden = mlp_hidden("BACKBONE.IMAGE.MLP_RATIO", s.mlp_ratio, dim)?;
        check_activation("BACKBONE.IMAGE.ACTIVATION", s.activation.as_deref())?;
        let pos = &self.img_pos_embed;
        let rope_base = pos
            .strip_prefix("RoPE")
            .and_then(|b| b.parse::<f32>().ok())
            .filter(|b| b.is_finite() && *b > 0.0)
            .ok_or_else(|| ConfigError {
                field: "IMG_POS_EMBED".into(),
                problem: format!("expected `RoPE<base>` (e.g. RoPE100), found `{pos}`"),
            })?;
        Ok(VitConfig {
            patch_size: in_range("PATCH_SIZE", self.patch_size, bounds::PATCH)?,
            dim,
            depth: in_range("BACKBONE.IMAGE.DEPTH", s.depth, bounds::DEPTH)?,
            heads: in_range("BACKBONE.IMAGE.NUM_HEADS", s.num_heads, bounds::HEADS)?,
            mlp_hidden,
            qkv_bias: s.qkv_bias,
            rope_base,
        })
    }

    /// The matching decoder's hyper-parameters (`DECODER.*`; the image cell size
    /// `PATCH_SIZE / FEAT_ENCODER.IMG_UPSAMPLER.UPSCALE_FACTOR`). Sizes are checked when the
    /// decoder is built (`MatchingConfig::check`).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first field out of bounds or unknown.
    pub fn decoder(&self) -> Result<unicorrn_decoder::matching::MatchingConfig, ConfigError> {
        let d = &self.decoder;
        let in_dim = in_range("DECODER.DEC_EMBED_DIM", d.dec_embed_dim, bounds::DIM)?;
        let upscale = in_range(
            "FEAT_ENCODER.IMG_UPSAMPLER.UPSCALE_FACTOR",
            self.feat_encoder.img_upsampler.upscale_factor,
            bounds::PATCH,
        )?;
        let patch = in_range("PATCH_SIZE", self.patch_size, bounds::PATCH)?;
        check_activation("DECODER.ACTIVATION", d.activation.as_deref())?;
        if let Some(orders) = &d.point_order {
            point_orders("DECODER.POINT_ORDER", orders)?;
        }
        mlp_hidden("DECODER.MLP_RATIO", d.mlp_ratio, in_dim)?;
        // `bounds::PATCH` starts at 1: `upscale` is not 0.
        if !patch.is_multiple_of(upscale) {
            return Err(ConfigError {
                field: "FEAT_ENCODER.IMG_UPSAMPLER.UPSCALE_FACTOR".into(),
                problem: format!("must divide PATCH_SIZE ({patch}), found {upscale}"),
            });
        }
        Ok(unicorrn_decoder::matching::MatchingConfig {
            in_dim,
            query_dim: in_dim / 2,
            pos_dim: in_range("DECODER.POS_EMBED_DIM", d.pos_embed_dim, bounds::DIM)?,
            depth: in_range("DECODER.DEC_DEPTH", d.dec_depth, bounds::DEPTH)?,
            heads: in_range("DECODER.NUM_HEADS", d.num_heads, bounds::HEADS)?,
            mlp_ratio: d.mlp_ratio,
            k: in_range("DECODER.K", d.k, bounds::K)?,
            cell_size: patch / upscale,
        })
    }

    /// The fusion encoder's hyper-parameters (`FEAT_ENCODER.*`, `PATCH_SIZE`). Sizes are
    /// checked when the encoder is built (`FusionConfig::check`).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first field out of bounds or unknown.
    pub fn fusion(&self) -> Result<unicorrn_decoder::fusion::FusionConfig, ConfigError> {
        let s = &self.feat_encoder;
        let f = |field: &str| format!("FEAT_ENCODER.{field}");
        let dim = in_range(&f("DEC_EMBED_DIM"), s.dec_embed_dim, bounds::DIM)?;
        check_activation(&f("ACTIVATION"), s.activation.as_deref())?;
        Ok(unicorrn_decoder::fusion::FusionConfig {
            image_channels: in_range(&f("IMG_ENC_EMBED_DIM"), s.img_enc_embed_dim, bounds::DIM)?,
            point_channels: in_range(&f("PCD_ENC_EMBED_DIM"), s.pcd_enc_embed_dim, bounds::DIM)?,
            dim,
            depth: in_range(&f("DEC_DEPTH"), s.dec_depth, bounds::DEPTH)?,
            heads: in_range(&f("NUM_HEADS"), s.num_heads, bounds::HEADS)?,
            mlp_hidden: mlp_hidden(&f("MLP_RATIO"), s.mlp_ratio, dim)?,
            qkv_bias: s.qkv_bias,
            order_rows: point_orders(&f("POINT_ORDER"), &s.point_order)?,
            patch_size: in_range(
                &f("POINT_CLOUD_PATCH_SIZE"),
                s.point_cloud_patch_size,
                bounds::POINT_PATCH,
            )?,
            image_patch: in_range("PATCH_SIZE", self.patch_size, bounds::PATCH)?,
            // Absent in the short configs: the released stage-2 model's, with the norms.
            modal_norm: s.modal_norm.unwrap_or(true),
        })
    }

    /// Both upsamplers' hyper-parameters (`FEAT_ENCODER.IMG_UPSAMPLER.*`,
    /// `FEAT_ENCODER.PCD_UPSAMPLER.*`; the point upsampler's first and only stage).
    ///
    /// # Errors
    /// [`ConfigError`] naming the first field out of bounds or unknown.
    pub fn upsamplers(&self) -> Result<unicorrn_decoder::upsample::UpsamplerConfigs, ConfigError> {
        use unicorrn_decoder::upsample::{
            ImageUpsamplerConfig, PointUpsamplerConfig, UpsamplerConfigs,
        };
        let (si, sp) = (
            &self.feat_encoder.img_upsampler,
            &self.feat_encoder.pcd_upsampler,
        );
        let i = |field: &str| format!("FEAT_ENCODER.IMG_UPSAMPLER.{field}");
        let p = |field: &str| format!("FEAT_ENCODER.PCD_UPSAMPLER.{field}");
        let backbone = in_range(&i("BBONE_CHANNEL"), si.bbone_channel, bounds::DIM)?;
        let enc = in_range(&i("ENC_CHANNEL"), si.enc_channel, bounds::DIM)?;
        let channels = first_in(&p("DEC_DIMS"), &sp.dec_dims, bounds::DIM)?;
        Ok(UpsamplerConfigs {
            image: ImageUpsamplerConfig {
                backbone_channels: backbone,
                fused_channels: enc,
                factor: in_range(&i("UPSCALE_FACTOR"), si.upscale_factor, bounds::PATCH)?,
                out_channels: in_range(&i("DEC_CHANNEL"), si.dec_channel, bounds::DIM)?,
                // Both widths are bounded: the sum cannot overflow.
                mlp_hidden: mlp_hidden(&i("MLP_RATIO"), si.mlp_ratio, backbone + enc)?,
            },
            points: PointUpsamplerConfig {
                backbone_channels: first_in(&p("BBONE_DIMS"), &sp.bbone_dims, bounds::DIM)?,
                fused_channels: in_range(&p("ENC_EMBED_DIM"), sp.enc_embed_dim, bounds::DIM)?,
                channels,
                depth: first_in(&p("DEC_DEPTHS"), &sp.dec_depths, bounds::DEPTH)?,
                heads: first_in(&p("NUM_HEADS"), &sp.num_heads, bounds::HEADS)?,
                mlp_hidden: mlp_hidden(&p("MLP_RATIO"), sp.mlp_ratio, channels)?,
                qkv_bias: sp.qkv_bias,
                patch_size: first_in(&p("PATCH_SIZE"), &sp.patch_size, bounds::POINT_PATCH)?,
                order_rows: point_orders(&p("POINT_ORDER"), &sp.point_order)?,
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

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "test helpers: a panic is a failed test")]
mod tests {
    use super::*;
    use serde_json::json;

    fn tiny() -> Value {
        serde_json::from_str(include_str!("../presets/tiny.json")).unwrap()
    }

    /// The official LARGE stage-2 config (every official field).
    fn large() -> Value {
        serde_json::from_str(include_str!("../presets/large-stage2.json")).unwrap()
    }

    /// `root` with the dotted `path` set to `value` (added when absent).
    fn with(mut root: Value, path: &str, value: Value) -> Value {
        let (parents, last) = path.rsplit_once('.').unwrap_or(("", path));
        let mut at = &mut root;
        for key in parents.split('.').filter(|k| !k.is_empty()) {
            at = &mut at[key];
        }
        at[last] = value;
        root
    }

    /// `root` without the dotted `path`.
    fn without(mut root: Value, path: &str) -> Value {
        let (parents, last) = path.rsplit_once('.').unwrap_or(("", path));
        let mut at = &mut root;
        for key in parents.split('.').filter(|k| !k.is_empty()) {
            at = &mut at[key];
        }
        assert!(at.as_object_mut().unwrap().remove(last).is_some(), "{path}");
        root
    }

    fn parse_error(root: Value) -> ConfigError {
        ModelConfig::from_value(root).unwrap_err()
    }

    #[test]
    fn a_field_that_is_not_official_is_an_error_naming_its_path() {
        for field in [
            "IMG_SIZES",
            "BACKBONE.POINTCLOUD",
            "BACKBONE.IMAGE.DEPHT",
            "BACKBONE.POINT_CLOUD.ENC_CHANNEL",
            "FEAT_ENCODER.ACTIVATON",
            "FEAT_ENCODER.IMG_UPSAMPLER.POINT_ORDER",
            "FEAT_ENCODER.PCD_UPSAMPLER.DEC_DIM",
            "DECODER.NUM_HEAD",
        ] {
            let e = parse_error(with(tiny(), field, json!(1)));
            assert_eq!(e.field, field, "{e}");
            assert!(e.problem.contains("not an official config field"), "{e}");
        }
        // The names accepted there come with it, for the typo's fix.
        let e = parse_error(with(large(), "DECODER.NUM_HEAD", json!(1)));
        assert!(e.problem.contains("`NUM_HEADS`"), "{e}");
        assert!(
            e.to_string().starts_with("config field `DECODER.NUM_HEAD`"),
            "{e}"
        );
    }

    #[test]
    fn replace_bn_norm_false_builds_batch_norms_and_absent_or_true_layer_norms() {
        let down = |v| {
            ModelConfig::from_value(with(large(), "BACKBONE.POINT_CLOUD.REPLACE_BN_NORM", v))
                .unwrap()
                .ptv3()
                .unwrap()
                .down_norm
        };
        assert_eq!(down(json!(false)), DownNorm::Batch);
        assert_eq!(down(json!(true)), DownNorm::Layer);
        let absent = without(large(), "BACKBONE.POINT_CLOUD.REPLACE_BN_NORM");
        let absent = ModelConfig::from_value(absent).unwrap().ptv3().unwrap();
        assert_eq!(absent.down_norm, DownNorm::Layer);
    }

    #[test]
    fn the_official_fields_the_model_does_not_read_are_accepted_and_typed() {
        let large = ModelConfig::from_value(large()).unwrap();
        large.check().unwrap();
        assert_eq!(large.name.as_deref(), Some("UniCorrn"));
        assert_eq!(large.bidirectional, Some(true));
        assert_eq!(large.backbone.point_cloud.drop_path, Some(0.3));
        assert_eq!(large.backbone.point_cloud.qk_scale, None);
        assert_eq!(large.backbone.point_cloud.project_dim, None);
        assert_eq!(large.backbone.image.use_flash_attn, Some(false));
        assert_eq!(large.feat_encoder.modal_norm, Some(true));
        assert_eq!(large.decoder.last_layer_res_only, Some(false));
        // None as `to_dict` JSON writes it.
        let small = ModelConfig::from_value(tiny()).unwrap();
        assert_eq!(small.feat_encoder.pcd_upsampler.qk_scale, None);
        // Absent, they are None too: the shortest config is the fields the model reads.
        let mut short = tiny();
        for path in [
            "NAME",
            "BIDIRECTIONAL",
            "BACKBONE.IMAGE.DROP_PATH",
            "BACKBONE.IMAGE.ACTIVATION",
            "BACKBONE.POINT_CLOUD.QK_SCALE",
            "BACKBONE.POINT_CLOUD.PROJECT_DIM",
            "FEAT_ENCODER.MODAL_NORM",
            "DECODER.POINT_ORDER",
        ] {
            short = without(short, path);
        }
        let short = ModelConfig::from_value(short).unwrap();
        assert_eq!(short.vit(), small.vit());
        assert_eq!(short.ptv3(), small.ptv3());
        assert_eq!(short.fusion(), small.fusion());
        assert_eq!(short.decoder(), small.decoder());
        assert_eq!((short.name, short.feat_encoder.modal_norm), (None, None));
    }

    #[test]
    fn a_missing_field_is_named() {
        for field in [
            "PATCH_SIZE",
            "BACKBONE.IMAGE",
            "BACKBONE.IMAGE.DEPTH",
            "FEAT_ENCODER.PCD_UPSAMPLER.DEC_DIMS",
            "DECODER.K",
        ] {
            let e = parse_error(without(tiny(), field));
            assert_eq!((e.field.as_str(), e.problem.as_str()), (field, "missing"));
        }
    }

    #[test]
    fn a_value_of_the_wrong_type_is_named_with_its_path() {
        for (field, value, at) in [
            ("BACKBONE.IMAGE.DEPTH", json!("two"), "BACKBONE.IMAGE.DEPTH"),
            ("BACKBONE.IMAGE.DEPTH", json!(-1), "BACKBONE.IMAGE.DEPTH"),
            ("BACKBONE.IMAGE.DEPTH", json!(2.5), "BACKBONE.IMAGE.DEPTH"),
            (
                "BACKBONE.POINT_CLOUD.ENC_CHANNELS",
                json!([16, -16, 32]),
                "BACKBONE.POINT_CLOUD.ENC_CHANNELS[1]",
            ),
            (
                "FEAT_ENCODER.QKV_BIAS",
                json!("yes"),
                "FEAT_ENCODER.QKV_BIAS",
            ),
            (
                "FEAT_ENCODER.POINT_ORDER",
                json!("z"),
                "FEAT_ENCODER.POINT_ORDER",
            ),
            ("DECODER.MLP_RATIO", json!(null), "DECODER.MLP_RATIO"),
            ("DECODER", json!(3), "DECODER"),
            (
                "BACKBONE.IMAGE.DROP_PATH",
                json!("0.1"),
                "BACKBONE.IMAGE.DROP_PATH",
            ),
            (
                "BACKBONE.POINT_CLOUD.QK_SCALE",
                json!("auto"),
                "BACKBONE.POINT_CLOUD.QK_SCALE",
            ),
            (
                "BACKBONE.POINT_CLOUD.PROJECT_DIM",
                json!(true),
                "BACKBONE.POINT_CLOUD.PROJECT_DIM",
            ),
        ] {
            let e = parse_error(with(tiny(), field, value.clone()));
            assert_eq!(e.field, at, "{value}: {e}");
        }
        let e = ModelConfig::from_json("[1, 2]").unwrap_err();
        assert_eq!(
            (e.field.as_str(), e.problem.as_str()),
            ("", "not a JSON object")
        );
        let e = ModelConfig::from_json("{").unwrap_err();
        assert!(e.problem.starts_with("not valid JSON"), "{e}");
    }

    #[test]
    fn variants_that_are_not_built_are_refused_by_check() {
        for (field, value) in [
            ("BACKBONE.POINT_CLOUD.NAME", json!("PTv3_EncoderV2")),
            ("DECODER.NAME", json!("QueryMatchingDecoderFA")),
            ("NAME", json!("Other")),
            ("BACKBONE.POINT_CLOUD.QK_SCALE", json!(0.125)),
            ("FEAT_ENCODER.PCD_UPSAMPLER.QK_SCALE", json!(1)),
            ("BACKBONE.POINT_CLOUD.PROJECT_DIM", json!(256)),
        ] {
            let config = ModelConfig::from_value(with(tiny(), field, value.clone())).unwrap();
            let e = config.check().unwrap_err();
            assert_eq!(e.field, field, "{value}: {e}");
            assert!(e.problem.contains("not implemented"), "{e}");
        }
        // Every official spelling of "no projection", and None as YAML writes it.
        for (field, value) in [
            ("BACKBONE.POINT_CLOUD.PROJECT_DIM", json!(false)),
            ("BACKBONE.POINT_CLOUD.PROJECT_DIM", json!(null)),
            ("BACKBONE.POINT_CLOUD.PROJECT_DIM", json!(-1)),
            ("BACKBONE.POINT_CLOUD.PROJECT_DIM", json!("None")),
            ("BACKBONE.POINT_CLOUD.QK_SCALE", json!(null)),
        ] {
            let config = ModelConfig::from_value(with(tiny(), field, value.clone())).unwrap();
            config.check().unwrap_or_else(|e| panic!("{value}: {e}"));
        }
    }

    #[test]
    fn bounds_are_checked_after_parsing_and_name_the_field() {
        let config = ModelConfig::from_value(with(tiny(), "DECODER.K", json!(1_000_000))).unwrap();
        let e = config.check().unwrap_err();
        assert_eq!(e.field, "DECODER.K");
        assert!(
            e.problem.contains("1000000") && e.problem.contains("1..=256"),
            "{e}"
        );
        let config = ModelConfig::from_value(with(
            tiny(),
            "FEAT_ENCODER.PCD_UPSAMPLER.NUM_HEADS",
            json!([]),
        ))
        .unwrap();
        let e = config.upsamplers().unwrap_err();
        assert_eq!(e.field, "FEAT_ENCODER.PCD_UPSAMPLER.NUM_HEADS");
        assert!(e.problem.contains("0 entries"), "{e}");
    }
}
