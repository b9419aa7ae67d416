//! Built-in configs: the official LARGE stage-2 model and the tiny fixture model, plus the
//! LARGE state-dict's keys and shapes (for random weights without a download).

use crate::{ConfigError, ModelConfig};

/// A config shipped with the crate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// `configs/models/unicorrn_large_stage2.yml` of the official code (the released model).
    LargeStage2,
    /// The tiny config the parity fixtures were made with.
    Tiny,
}

const LARGE_STAGE2_JSON: &str = include_str!("../presets/large-stage2.json");
const TINY_JSON: &str = include_str!("../presets/tiny.json");
const LARGE_STAGE2_STATE_DICT: &str = include_str!("../presets/large-stage2-state-dict.txt");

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
        ModelConfig::from_json(match self {
            Self::LargeStage2 => LARGE_STAGE2_JSON,
            Self::Tiny => TINY_JSON,
        })
    }
}

/// Every key of the LARGE stage-2 state dict with its shape (1174 tensors, in registration
/// order; a 0-dimensional tensor has shape `[]`).
pub fn large_stage2_shapes() -> Vec<(String, Vec<usize>)> {
    LARGE_STAGE2_STATE_DICT
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .filter_map(|l| {
            let (key, shape) = l.split_once(' ')?;
            let shape = shape.trim();
            let dims = if shape == "scalar" {
                Vec::new()
            } else {
                shape
                    .split(',')
                    .map(|d| d.trim().parse().ok())
                    .collect::<Option<Vec<usize>>>()?
            };
            Some((key.to_owned(), dims))
        })
        .collect()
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
    }
}
