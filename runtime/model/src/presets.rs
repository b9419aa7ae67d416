//! Built-in configs: the official LARGE stage-2 model and the tiny fixture model, plus the
//! LARGE state-dict's keys and shapes (for random weights without a download).
//!
//! Each component knows its own released LARGE shape (`VitConfig::LARGE`,
//! `PtConfig::large()`, `FusionConfig::LARGE`, `UpsamplerConfigs::LARGE`,
//! `MatchingConfig::LARGE`) and its part of the LARGE state dict; the LARGE preset is
//! composed from them. `presets/large-stage2.json` is the official config verbatim: the tests
//! read it back as exactly this preset.

use serde_json::{Value, json};
use unicorrn_decoder::fusion::FusionConfig;
use unicorrn_decoder::matching::MatchingConfig;
use unicorrn_decoder::upsample::UpsamplerConfigs;
use unicorrn_ptv3::PtConfig;
use unicorrn_vit::VitConfig;

use crate::config::bounds;
use crate::{ConfigError, ModelConfig};

/// A config shipped with the crate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// `configs/models/unicorrn_large_stage2.yml` of the official code (the released model).
    LargeStage2,
    /// The tiny config the parity fixtures were made with.
    Tiny,
}

const TINY_JSON: &str = include_str!("../presets/tiny.json");

/// The network image size of the released model, `[width, height]`: the one LARGE number
/// that belongs to the model rather than to a component.
const LARGE_IMAGE_SIZE: [usize; 2] = [512, 384];

impl Preset {
    /// The preset's name on the command line (`large-stage2`, `tiny`).
    pub fn name(self) -> &'static str {
        match self {
            Self::LargeStage2 => "large-stage2",
            Self::Tiny => "tiny",
        }
    }

    /// Parses a preset name.
    pub fn from_name(name: &str) -> Option<Self> {
        [Self::LargeStage2, Self::Tiny]
            .into_iter()
            .find(|p| p.name() == name)
    }

    /// The config.
    ///
    /// # Errors
    /// Never for the shipped presets (they are parsed in tests); the signature matches
    /// [`ModelConfig::from_json`].
    pub fn config(self) -> Result<ModelConfig, ConfigError> {
        match self {
            Self::LargeStage2 => ModelConfig::from_json(&large_stage2_json().to_string()),
            Self::Tiny => ModelConfig::from_json(TINY_JSON),
        }
    }
}

/// The LARGE stage-2 config from the components' `LARGE` shapes, written with the official
/// field names so that it goes through the same reader (and bounds) as a user's
/// `config.json`. Only the fields the reader reads are written; what the reader derives
/// (the decoder's descriptor width and cell size, the fusion's image patch) is checked
/// against the components by the tests.
fn large_stage2_json() -> Value {
    let vit = VitConfig::LARGE;
    let pt = PtConfig::large();
    let fusion = FusionConfig::LARGE;
    let UpsamplerConfigs { image, points } = UpsamplerConfigs::LARGE;
    let decoder = MatchingConfig::LARGE;
    // The official config gives MLP widths as a ratio of the layer's input width.
    let ratio = |hidden: usize, dim: usize| hidden as f64 / dim as f64;
    let orders = |rows: usize| &bounds::POINT_ORDERS[..rows];
    json!({
        "IMG_SIZE": LARGE_IMAGE_SIZE,
        "PATCH_SIZE": vit.patch_size,
        "IMG_POS_EMBED": format!("RoPE{}", vit.rope_base),
        "BACKBONE": {
            "IMAGE": {
                "DEPTH": vit.depth,
                "NUM_HEADS": vit.heads,
                "EMBED_DIM": vit.dim,
                "MLP_RATIO": ratio(vit.mlp_hidden, vit.dim),
                "QKV_BIAS": vit.qkv_bias,
            },
            "POINT_CLOUD": {
                "IN_CHANNELS": pt.in_channels,
                "STRIDE": pt.strides,
                "ENC_DEPTHS": pt.depths,
                "ENC_CHANNELS": pt.channels,
                "ENC_NUM_HEADS": pt.heads,
                "ENC_PATCH_SIZE": pt.patch_sizes,
                "MLP_RATIO": pt.mlp_ratio,
                "QKV_BIAS": pt.qkv_bias,
                "SHUFFLE_ORDERS": pt.shuffle_orders,
            },
        },
        "FEAT_ENCODER": {
            "IMG_ENC_EMBED_DIM": fusion.image_channels,
            "PCD_ENC_EMBED_DIM": fusion.point_channels,
            "DEC_EMBED_DIM": fusion.dim,
            "DEC_DEPTH": fusion.depth,
            "NUM_HEADS": fusion.heads,
            "MLP_RATIO": ratio(fusion.mlp_hidden, fusion.dim),
            "QKV_BIAS": fusion.qkv_bias,
            "POINT_ORDER": orders(fusion.order_rows),
            "POINT_CLOUD_PATCH_SIZE": fusion.patch_size,
            "IMG_UPSAMPLER": {
                "BBONE_CHANNEL": image.backbone_channels,
                "ENC_CHANNEL": image.fused_channels,
                "UPSCALE_FACTOR": image.factor,
                "DEC_CHANNEL": image.out_channels,
                "MLP_RATIO": ratio(image.mlp_hidden, image.backbone_channels + image.fused_channels),
            },
            "PCD_UPSAMPLER": {
                "BBONE_DIMS": [points.backbone_channels],
                "ENC_EMBED_DIM": points.fused_channels,
                "DEC_DIMS": [points.channels],
                "DEC_DEPTHS": [points.depth],
                "NUM_HEADS": [points.heads],
                "PATCH_SIZE": [points.patch_size],
                "POINT_ORDER": orders(points.order_rows),
                "MLP_RATIO": ratio(points.mlp_hidden, points.channels),
                "QKV_BIAS": points.qkv_bias,
            },
        },
        "DECODER": {
            "DEC_EMBED_DIM": decoder.in_dim,
            "POS_EMBED_DIM": decoder.pos_dim,
            "DEC_DEPTH": decoder.depth,
            "NUM_HEADS": decoder.heads,
            "MLP_RATIO": decoder.mlp_ratio,
            "K": decoder.k,
        },
    })
}

/// Every key of the LARGE stage-2 state dict with its shape (1174 tensors, in registration
/// order; a 0-dimensional tensor has shape `[]`): the image encoder's, the point encoder's
/// and the decoder crate's parts, in that order.
pub fn large_stage2_shapes() -> Vec<(String, Vec<usize>)> {
    let mut shapes = unicorrn_vit::large_stage2_shapes();
    shapes.extend(unicorrn_ptv3::large_stage2_shapes());
    shapes.extend(unicorrn_decoder::large_stage2_shapes());
    shapes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_state_dict_has_every_tensor() {
        let shapes = large_stage2_shapes();
        assert_eq!(shapes.len(), 1174);
        let params: usize = shapes
            .iter()
            .map(|(_, s)| s.iter().product::<usize>())
            .sum();
        assert_eq!(params, 599_762_178);
        assert!(
            shapes
                .iter()
                .any(|(k, s)| k == "decoder.knn_sampler.sigma" && s.is_empty())
        );
        // Registration order: the parts start where the official model's modules do.
        let first = |prefix: &str| shapes.iter().position(|(k, _)| k.starts_with(prefix));
        assert_eq!(first("patch_embed."), Some(0));
        assert_eq!(first("pcd_encoder."), Some(292));
        assert_eq!(first("feat_encoder."), Some(573));
        assert_eq!(first("decoder."), Some(937));
    }

    #[test]
    fn the_large_preset_is_the_components_large_shapes() {
        let large = Preset::LargeStage2.config().unwrap();
        large.check().unwrap();
        assert_eq!(large.image_size().unwrap(), (512, 384));
        assert_eq!(large.vit().unwrap(), VitConfig::LARGE);
        assert_eq!(large.ptv3().unwrap(), PtConfig::large());
        assert_eq!(large.fusion().unwrap(), FusionConfig::LARGE);
        assert_eq!(large.upsamplers().unwrap(), UpsamplerConfigs::LARGE);
        assert_eq!(large.decoder().unwrap(), MatchingConfig::LARGE);
    }

    #[test]
    fn the_official_config_reads_as_the_large_preset() {
        let official =
            ModelConfig::from_json(include_str!("../presets/large-stage2.json")).unwrap();
        let preset = Preset::LargeStage2.config().unwrap();
        assert_eq!(official.image_size(), preset.image_size());
        assert_eq!(official.vit(), preset.vit());
        assert_eq!(official.ptv3(), preset.ptv3());
        assert_eq!(official.fusion(), preset.fusion());
        assert_eq!(official.upsamplers(), preset.upsamplers());
        assert_eq!(official.decoder(), preset.decoder());
    }

    #[test]
    fn presets_parse_and_agree_with_the_spec() {
        let large = Preset::LargeStage2.config().unwrap().vit().unwrap();
        assert_eq!(
            (large.depth, large.dim, large.heads, large.mlp_hidden),
            (24, 1024, 16, 4096)
        );
        assert_eq!(large.rope_base, 100.0);
        let tiny = Preset::Tiny.config().unwrap().vit().unwrap();
        assert_eq!((tiny.depth, tiny.dim, tiny.heads), (2, 64, 4));
        assert_eq!(Preset::from_name("large-stage2"), Some(Preset::LargeStage2));
        let pt = Preset::LargeStage2.config().unwrap().ptv3().unwrap();
        assert_eq!(pt.depths, [3, 6, 6]);
        assert_eq!(pt.channels, [32, 128, 512]);
        assert_eq!(pt.heads, [2, 8, 32]);
        assert_eq!(pt.patch_sizes, [1024; 3]);
        assert_eq!(
            (pt.in_channels, pt.mlp_hidden(2), pt.strides.len()),
            (3, 2048, 2)
        );
        assert!(pt.qkv_bias && pt.shuffle_orders);
        pt.check().unwrap();
        let tiny = Preset::Tiny.config().unwrap().ptv3().unwrap();
        assert_eq!(
            (tiny.depths.clone(), tiny.channels.clone()),
            (vec![1, 2, 1], vec![16, 16, 32])
        );
        let tiny = Preset::Tiny.config().unwrap().decoder().unwrap();
        assert_eq!(
            (
                tiny.in_dim,
                tiny.query_dim,
                tiny.pos_dim,
                tiny.depth,
                tiny.heads,
                tiny.k,
                tiny.cell_size
            ),
            (24, 12, 16, 2, 1, 4, 4)
        );
        assert!(tiny.check().is_ok());
    }
}
