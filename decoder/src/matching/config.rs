//! The decoder's hyper-parameters (`DECODER.*` of the official config) and the run-time
//! knobs that do not change the maths.

use unicorrn_knn::Distance;

use crate::matching::MatchingError;

/// The shape of the matching decoder, from the official `DECODER.*` fields.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchingConfig {
    /// `DEC_EMBED_DIM`: width of the upsampled features fed in (512 LARGE, 24 tiny).
    pub in_dim: usize,
    /// Descriptor (query stream) width `D` = `DEC_EMBED_DIM / 2` (256 LARGE, 12 tiny).
    pub query_dim: usize,
    /// `POS_EMBED_DIM`: width `R` of the position stream and of the learnable position
    /// embeddings (256 LARGE, 16 tiny).
    pub pos_dim: usize,
    /// `DEC_DEPTH`: number of dual-stream blocks (8 LARGE).
    pub depth: usize,
    /// `NUM_HEADS` (1 in every released config).
    pub heads: usize,
    /// `MLP_RATIO`: both block Mlps widen their own input by this factor.
    pub mlp_ratio: f64,
    /// `K`: neighbours of the 3D descriptor sampling (4).
    pub k: usize,
    /// Pixels per upsampled image cell, `PATCH_SIZE / UPSCALE_FACTOR` (16 / 4 = 4): turns a
    /// pixel query into a grid position.
    pub cell_size: usize,
}

impl MatchingConfig {
    /// The released LARGE stage-2 decoder (8 blocks, descriptor 256, position code 256); the
    /// model's LARGE preset is built from it.
    pub const LARGE: Self = Self {
        in_dim: 512,
        query_dim: 256,
        pos_dim: 256,
        depth: 8,
        heads: 1,
        mlp_ratio: 4.0,
        k: 4,
        cell_size: 4,
    };

    /// Head width `D / heads` (the RoPE dim and the Gaussian divisor).
    pub fn head_dim(&self) -> usize {
        self.query_dim / self.heads.max(1)
    }

    /// Hidden width of `mlp_tgt`.
    pub fn mlp_tgt_hidden(&self) -> usize {
        (self.query_dim as f64 * self.mlp_ratio) as usize
    }

    /// Hidden width of `mlp_hidden`.
    pub fn mlp_hidden_hidden(&self) -> usize {
        (self.pos_dim as f64 * self.mlp_ratio) as usize
    }

    /// Checks the sizes the decoder relies on.
    ///
    /// # Errors
    /// [`MatchingError::Config`] naming the first offending field.
    pub fn check(&self) -> Result<(), MatchingError> {
        let bad = |field, problem| Err(MatchingError::Config { field, problem });
        if self.in_dim == 0 || self.query_dim == 0 || self.pos_dim == 0 {
            return bad("DEC_EMBED_DIM / POS_EMBED_DIM", "must be positive");
        }
        if self.depth == 0 {
            return bad("DEC_DEPTH", "must be positive");
        }
        if self.heads == 0
            || !self.query_dim.is_multiple_of(self.heads)
            || !self.pos_dim.is_multiple_of(self.heads)
            || !GM_WIDTH.is_multiple_of(self.heads)
        {
            return bad(
                "NUM_HEADS",
                "must divide the descriptor width, POS_EMBED_DIM and 4",
            );
        }
        if !self.head_dim().is_multiple_of(4) {
            return bad(
                "DEC_EMBED_DIM",
                "head dim (DEC_EMBED_DIM / 2 / NUM_HEADS) must be a multiple of 4",
            );
        }
        if !(self.mlp_ratio.is_finite() && self.mlp_ratio > 0.0 && self.mlp_ratio <= 64.0)
            || self.mlp_tgt_hidden() == 0
            || self.mlp_hidden_hidden() == 0
        {
            return bad(
                "MLP_RATIO",
                "must be in (0, 64] and give non-empty hidden layers",
            );
        }
        if self.k == 0 {
            return bad("K", "must be positive");
        }
        if self.cell_size == 0 {
            return bad("PATCH_SIZE / UPSCALE_FACTOR", "must be positive");
        }
        Ok(())
    }
}

/// Width of the raw-coordinate value stream `gm = [pos, 0-padding]`.
pub(crate) const GM_WIDTH: usize = 4;

/// How the position stream `A·res` is evaluated.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PositionStream {
    /// As the reference: `res = E(memory positions)` is a value stream of its own.
    Values,
    /// From the pooled coordinates: softmax rows sum to one, so `A·(x Wᵀ + b) = (A·x) Wᵀ + b`
    /// and the `R`-wide stream is replaced by encoding the pooled coordinates. With `H`
    /// heads, head `h` pools its own copy of the coordinates and encodes it with its rows
    /// `h·R/H ..` of `W` and `b`. Any head count; equal to [`Values`](Self::Values) up to
    /// rounding, at a fraction of the cost (`2` or `3` value columns per head instead of
    /// `R / H`).
    #[default]
    FromCoordinates,
}

/// Run-time choices that leave the model's maths unchanged.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RunOptions {
    /// Queries per chunk: bounds the per-query buffers; memory-side work is shared by all
    /// chunks of a layer.
    pub query_chunk: usize,
    /// Distance form of the 3D descriptor sampling ([`Distance::Direct`] = the official GPU
    /// install; [`Distance::MatrixProduct`] = the CPU run that made the fixtures).
    pub knn_distance: Distance,
    /// How the position stream is evaluated.
    pub position_stream: PositionStream,
}

impl RunOptions {
    /// Default query chunk.
    pub const DEFAULT_QUERY_CHUNK: usize = 1024;
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            query_chunk: Self::DEFAULT_QUERY_CHUNK,
            knn_distance: Distance::Direct,
            position_stream: PositionStream::FromCoordinates,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_sizes() {
        let c = MatchingConfig::LARGE;
        assert!(c.check().is_ok());
        assert_eq!(
            (c.head_dim(), c.mlp_tgt_hidden(), c.mlp_hidden_hidden()),
            (256, 1024, 1024)
        );
    }

    #[test]
    fn pooled_coordinates_are_the_default() {
        assert_eq!(PositionStream::default(), PositionStream::FromCoordinates);
        assert_eq!(
            RunOptions::default().position_stream,
            PositionStream::FromCoordinates
        );
    }

    #[test]
    fn bad_fields_are_named() {
        let field = |c: MatchingConfig| match c.check() {
            Err(MatchingError::Config { field, .. }) => field,
            other => panic!("expected a config error, got {other:?}"),
        };
        assert_eq!(
            field(MatchingConfig {
                heads: 3,
                ..MatchingConfig::LARGE
            }),
            "NUM_HEADS"
        );
        assert_eq!(
            field(MatchingConfig {
                heads: 0,
                ..MatchingConfig::LARGE
            }),
            "NUM_HEADS"
        );
        assert_eq!(
            field(MatchingConfig {
                query_dim: 10,
                heads: 1,
                ..MatchingConfig::LARGE
            }),
            "DEC_EMBED_DIM"
        );
        assert_eq!(
            field(MatchingConfig {
                mlp_ratio: f64::NAN,
                ..MatchingConfig::LARGE
            }),
            "MLP_RATIO"
        );
        assert_eq!(
            field(MatchingConfig {
                depth: 0,
                ..MatchingConfig::LARGE
            }),
            "DEC_DEPTH"
        );
        assert_eq!(
            field(MatchingConfig {
                k: 0,
                ..MatchingConfig::LARGE
            }),
            "K"
        );
        assert_eq!(
            field(MatchingConfig {
                cell_size: 0,
                ..MatchingConfig::LARGE
            }),
            "PATCH_SIZE / UPSCALE_FACTOR"
        );
    }
}
