//! The encoder's hyper-parameters.

use alloc::string::String;
use alloc::vec::Vec;
use alloc::{format, vec};

use unicorrn_nn::ForwardError;

/// The PTv3 encoder's hyper-parameters (official config `BACKBONE.POINT_CLOUD.{IN_CHANNELS,
/// ENC_DEPTHS, ENC_CHANNELS, ENC_NUM_HEADS, ENC_PATCH_SIZE, MLP_RATIO, QKV_BIAS,
/// SHUFFLE_ORDERS, STRIDE}`). One entry per stage in the per-stage lists.
#[derive(Clone, Debug, PartialEq)]
pub struct PtConfig {
    /// Input feature width (3: the coordinates).
    pub in_channels: usize,
    /// Blocks per stage (LARGE `[3, 6, 6]`).
    pub depths: Vec<usize>,
    /// Width per stage (LARGE `[32, 128, 512]`).
    pub channels: Vec<usize>,
    /// Attention heads per stage (LARGE `[2, 8, 32]`, head width 16).
    pub heads: Vec<usize>,
    /// Maximum patch size per stage (LARGE `[1024; 3]`).
    pub patch_sizes: Vec<usize>,
    /// MLP hidden width = channels · `mlp_ratio`.
    pub mlp_ratio: f64,
    /// Whether the fused qkv projection has a bias.
    pub qkv_bias: bool,
    /// Whether level 0's serialization rows are shuffled (pooled levels always are).
    pub shuffle_orders: bool,
    /// Pooling stride between consecutive stages (only 2 is supported, as in the model).
    pub strides: Vec<usize>,
    /// The norm of the stem and of every pooling (official `REPLACE_BN_NORM`).
    pub down_norm: DownNorm,
}

/// The norm after the stem's convolution and after every pooling's projection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DownNorm {
    /// `LayerNorm` (eps 1e-5): `REPLACE_BN_NORM: True`, the released stage-2 model and the
    /// stage-1 training config.
    Layer,
    /// `BatchNorm1d` in eval mode (eps 1e-3, running statistics): `REPLACE_BN_NORM: False`,
    /// the `unicorrn_large_stage1_release.yml` config and PTv3's own default.
    Batch,
}

/// The eps of the PTv3 `BatchNorm1d` (`partial(nn.BatchNorm1d, eps=1e-3, momentum=0.01)`).
pub const BATCH_NORM_EPS: f32 = 1e-3;

impl PtConfig {
    /// The released LARGE stage-2 point encoder (3 stages of 32, 128 and 512 channels); the
    /// model's LARGE preset is built from it.
    pub fn large() -> Self {
        Self {
            in_channels: 3,
            depths: vec![3, 6, 6],
            channels: vec![32, 128, 512],
            heads: vec![2, 8, 32],
            patch_sizes: vec![1024; 3],
            mlp_ratio: 4.0,
            qkv_bias: true,
            shuffle_orders: true,
            strides: vec![2, 2],
            down_norm: DownNorm::Layer,
        }
    }

    /// Number of stages (levels).
    pub fn stages(&self) -> usize {
        self.channels.len()
    }

    /// MLP hidden width of stage `s`.
    pub fn mlp_hidden(&self, s: usize) -> usize {
        (self.channels.get(s).copied().unwrap_or(0) as f64 * self.mlp_ratio) as usize
    }

    /// Checks that the lists agree and the sizes are usable.
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"config"`) naming the first inconsistency.
    pub fn check(&self) -> Result<(), ForwardError> {
        let bad = |problem| {
            Err(ForwardError::Input {
                input: "config",
                problem,
            })
        };
        let s = self.stages();
        if s == 0 {
            return bad("ENC_CHANNELS is empty".into());
        }
        for (name, len) in [
            ("ENC_DEPTHS", self.depths.len()),
            ("ENC_NUM_HEADS", self.heads.len()),
            ("ENC_PATCH_SIZE", self.patch_sizes.len()),
        ] {
            if len != s {
                return bad(format!("{name} has {len} entries, ENC_CHANNELS has {s}"));
            }
        }
        if self.strides.len() + 1 != s {
            return bad(format!(
                "STRIDE has {} entries, expected {}",
                self.strides.len(),
                s - 1
            ));
        }
        if let Some(st) = self.strides.iter().find(|&&st| st != 2) {
            return bad(format!("stride {st} is not supported (only 2)"));
        }
        if self.in_channels == 0 {
            return bad("IN_CHANNELS is 0".into());
        }
        for i in 0..s {
            let (c, h, p) = (self.channels[i], self.heads[i], self.patch_sizes[i]);
            if c == 0 || h == 0 || p == 0 || c % h != 0 || (c / h) % 2 != 0 {
                return bad(format!(
                    "stage {i}: {c} channels, {h} heads, patch {p}: need positive sizes and an \
                     even head width"
                ));
            }
            if self.mlp_hidden(i) == 0 {
                return bad(format!(
                    "stage {i}: MLP_RATIO {} gives no hidden width",
                    self.mlp_ratio
                ));
            }
        }
        Ok(())
    }
}

/// The keys and shapes of the LARGE stage-2 state dict this crate loads (`pcd_encoder.*`;
/// 281 tensors, in registration order), for random weights of the released shapes without a
/// download.
pub fn large_stage2_shapes() -> Vec<(String, Vec<usize>)> {
    unicorrn_nn::parse_shapes(include_str!("../presets/large-stage2-state-dict.txt"))
}
