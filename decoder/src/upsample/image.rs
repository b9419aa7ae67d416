//! CatMLPUpsampler2D (spec §4.5): concatenate, Mlp, pixel shuffle.

use alloc::format;
use alloc::vec::Vec;

use unicorrn_nn::{ForwardError, Mlp, Probe, WeightPath};
use unicorrn_tensor::{Mat, MatRef, Par, TensorError};

/// `FEAT_ENCODER.IMG_UPSAMPLER.*`.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageUpsamplerConfig {
    /// Width of the backbone tokens (`BBONE_CHANNEL`, LARGE 1024).
    pub backbone_channels: usize,
    /// Width of the fused tokens (`ENC_CHANNEL`, LARGE 768).
    pub fused_channels: usize,
    /// Upscale factor `r` (`UPSCALE_FACTOR`, 4).
    pub factor: usize,
    /// Output width per fine cell (`DEC_CHANNEL`, LARGE 512).
    pub out_channels: usize,
    /// Mlp hidden width (`(BBONE_CHANNEL + ENC_CHANNEL) · MLP_RATIO`, LARGE 7168).
    pub mlp_hidden: usize,
}

impl ImageUpsamplerConfig {
    /// The released LARGE stage-2 image upsampler (×4 to 512 channels).
    pub const LARGE: Self = Self {
        backbone_channels: 1024,
        fused_channels: 768,
        factor: 4,
        out_channels: 512,
        mlp_hidden: 7168,
    };
}

/// The fine feature map of one image.
#[derive(Clone, Debug, PartialEq)]
pub struct UpsampledImage {
    /// `(height · width, out_channels)`, row-major over the fine grid (`feat_f`).
    pub feat: Mat,
    /// Fine rows (`H/4`).
    pub height: usize,
    /// Fine columns (`W/4`).
    pub width: usize,
}

/// What the upsampler reads of one image: the backbone's and the fusion's tokens over the
/// same `height × width` token grid.
#[derive(Clone, Copy, Debug)]
pub struct ImageTokens<'a> {
    /// `(h·w, BBONE_CHANNEL)`: the ViT output after `enc_norm`.
    pub backbone: MatRef<'a>,
    /// `(h·w, ENC_CHANNEL)`: the fused tokens after `dec_norm`.
    pub fused: MatRef<'a>,
    /// Token grid rows `h`.
    pub height: usize,
    /// Token grid columns `w`.
    pub width: usize,
}

/// `img_upsampler.head_local_features.{fc1, fc2}`.
#[derive(Clone, Debug)]
pub struct ImageUpsampler {
    config: ImageUpsamplerConfig,
    mlp: Mlp,
}

impl ImageUpsampler {
    /// Loads the upsampler under `path` (`feat_encoder.img_upsampler`).
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"config"`) for a zero size.
    pub fn load(
        path: &WeightPath<'_>,
        config: &ImageUpsamplerConfig,
    ) -> Result<Self, ForwardError> {
        let c = config;
        if [
            c.backbone_channels,
            c.fused_channels,
            c.factor,
            c.out_channels,
            c.mlp_hidden,
        ]
        .contains(&0)
        {
            return Err(ForwardError::Input {
                input: "config",
                problem: format!("image upsampler sizes must be positive: {c:?}"),
            });
        }
        let out = c.out_channels * c.factor * c.factor;
        Ok(Self {
            mlp: Mlp::load(
                &path.at("head_local_features"),
                c.backbone_channels + c.fused_channels,
                c.mlp_hidden,
                out,
            ),
            config: config.clone(),
        })
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &ImageUpsamplerConfig {
        &self.config
    }

    /// Upsamples one image's `tokens`. `probe` receives `{name}.feat_f`.
    ///
    /// # Errors
    /// [`ForwardError`] when the token counts or widths disagree with the grid and config.
    pub fn forward(
        &self,
        tokens: ImageTokens<'_>,
        par: Par,
        probe: &mut dyn Probe,
        name: &str,
    ) -> Result<UpsampledImage, ForwardError> {
        let mut hidden = Vec::new();
        self.forward_in(&mut hidden, tokens, par, probe, name)
    }

    /// [`forward`](Self::forward) with the MLP's hidden activations in `hidden`, kept by the
    /// caller and reused by the next call.
    ///
    /// # Errors
    /// As [`forward`](Self::forward).
    pub fn forward_in(
        &self,
        hidden: &mut Vec<f32>,
        tokens: ImageTokens<'_>,
        par: Par,
        probe: &mut dyn Probe,
        name: &str,
    ) -> Result<UpsampledImage, ForwardError> {
        let ImageTokens {
            backbone,
            fused,
            height,
            width,
        } = tokens;
        let c = &self.config;
        let n = height.checked_mul(width).ok_or(TensorError::Overflow {
            tensor: "image grid",
        })?;
        TensorError::check_dim("backbone tokens", "rows", n, backbone.rows())?;
        TensorError::check_dim("fused tokens", "rows", n, fused.rows())?;
        TensorError::check_dim(
            "backbone tokens",
            "cols",
            c.backbone_channels,
            backbone.cols(),
        )?;
        TensorError::check_dim("fused tokens", "cols", c.fused_channels, fused.cols())?;
        // Backbone first (pitfall 12).
        let width_in = c.backbone_channels + c.fused_channels;
        let mut cat = Vec::with_capacity(n * width_in);
        for i in 0..n {
            cat.extend_from_slice(backbone.row(i));
            cat.extend_from_slice(fused.row(i));
        }
        let cat = Mat::from_vec(cat, n, width_in)?;
        let mut local = Mat::zeros(n, c.out_channels * c.factor * c.factor);
        self.mlp
            .forward(cat.as_ref(), local.as_mut(), hidden, par)?;
        let feat = pixel_shuffle(local.as_ref(), height, width, c.factor)?;
        if probe.enabled() {
            probe.record(&format!("{name}.feat_f"), feat.as_ref());
        }
        Ok(UpsampledImage {
            feat,
            height: height * c.factor,
            width: width * c.factor,
        })
    }
}

/// `pixel_shuffle(r)` between token layouts: `x (h·w, C·r²)` row-major over an `h × w` grid
/// becomes `(h·r · w·r, C)` row-major over the fine grid, with
/// `out[(r·y + u)·(r·w) + r·x + v][c] = x[y·w + x][c·r² + u·r + v]` (u: row offset,
/// v: column offset), exactly `torch.nn.functional.pixel_shuffle` on the channel-first map.
///
/// # Errors
/// [`TensorError`] when `x` does not have `h·w` rows or its width is not a multiple of `r²`,
/// or `r == 0`.
pub fn pixel_shuffle(
    x: MatRef<'_>,
    height: usize,
    width: usize,
    factor: usize,
) -> Result<Mat, TensorError> {
    let r = factor;
    if r == 0 {
        return Err(TensorError::Invalid {
            param: "upscale factor",
            requirement: "at least 1",
        });
    }
    let rr = r * r;
    let n = height.checked_mul(width).ok_or(TensorError::Overflow {
        tensor: "image grid",
    })?;
    TensorError::check_dim("shuffle input", "rows", n, x.rows())?;
    if !x.cols().is_multiple_of(rr) {
        return Err(TensorError::NotMultiple {
            tensor: "shuffle input",
            dim: "cols",
            of: rr,
            actual: x.cols(),
        });
    }
    let c_out = x.cols() / rr;
    let fine_w = width * r;
    let mut out = Mat::zeros(n * rr, c_out);
    for y in 0..height {
        for xx in 0..width {
            let src = x.row(y * width + xx);
            for u in 0..r {
                for v in 0..r {
                    let row = out.row_mut((r * y + u) * fine_w + r * xx + v);
                    for (c, o) in row.iter_mut().enumerate() {
                        *o = src[c * rr + u * r + v];
                    }
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shuffle_matches_a_hand_made_example() {
        // One coarse cell, r = 2, two output channels: in = [c0: a b c d | c1: e f g h].
        // Fine cell (u, v) gets channel c's entry c·4 + 2u + v.
        let x = Mat::from_vec((0..8).map(|i| i as f32).collect(), 1, 8).unwrap();
        let out = pixel_shuffle(x.as_ref(), 1, 1, 2).unwrap();
        assert_eq!(out.data(), &[0.0, 4.0, 1.0, 5.0, 2.0, 6.0, 3.0, 7.0]);
        // Two coarse columns, r = 2, one channel: fine row 0 = [a0 a1 b0 b1].
        let x = Mat::from_vec(alloc::vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], 2, 4).unwrap();
        let out = pixel_shuffle(x.as_ref(), 1, 2, 2).unwrap();
        assert_eq!(out.data(), &[1.0, 2.0, 5.0, 6.0, 3.0, 4.0, 7.0, 8.0]);
        assert!(pixel_shuffle(x.as_ref(), 1, 2, 0).is_err());
        assert!(pixel_shuffle(x.as_ref(), 2, 2, 2).is_err());
        assert!(pixel_shuffle(x.as_ref(), 1, 2, 3).is_err());
    }
}
