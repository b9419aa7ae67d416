//! Serialized patch attention with RoPE 3D (`SerializedAttentionRoPE`, non-flash path,
//! spec §3.4.2).

use alloc::vec::Vec;

use unicorrn_attention::{AttentionScratch, SdpaParams, sdpa};
use unicorrn_nn::{ForwardError, Linear, WeightPath, scratch_mat};
use unicorrn_rope::{Rope3d, RopeTable};
use unicorrn_tensor::{MatMut, MatRef, Par, TensorError};

use crate::{Patches, Positions};

/// One serialization row as the attention reads it: the point order along a curve and its
/// inverse.
#[derive(Clone, Copy, Debug)]
pub struct Serialized<'a> {
    /// `serialized_order[k]`: point indices along the curve.
    pub order: &'a [usize],
    /// `serialized_inverse[k]`: position of every point in `order`.
    pub inverse: &'a [usize],
}

/// `proj(SDPA_patches(R qkv(x)[seq]))[unpad[inverse]]`: the points sorted along one curve,
/// padded and cut into patches of `K` ([`Patches`]), softmax attention inside every patch and
/// head (scale `head_dim^-½`), RoPE 3D on q and k by the slots' positions, then back to point
/// order and the output projection.
#[derive(Clone, Debug)]
pub struct SerializedAttention {
    qkv: Linear,
    proj: Linear,
    heads: usize,
    rope: Rope3d,
}

/// Working memory of [`SerializedAttention::forward`] (the serialized patch attention; the
/// dense layers' own are `unicorrn_nn::AttentionBuffers`).
#[derive(Clone, Default)]
pub struct PatchAttentionBuffers {
    qkv: Vec<f32>,
    sequence: Vec<f32>,
    attended: Vec<f32>,
    unpadded: Vec<f32>,
    kernel: AttentionScratch,
}

impl core::fmt::Debug for PatchAttentionBuffers {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PatchAttentionBuffers")
            .finish_non_exhaustive()
    }
}

impl SerializedAttention {
    /// Loads `path.qkv (3C, C)` (bias if `qkv_bias`) and `path.proj (C, C)`.
    ///
    /// # Errors
    /// [`ForwardError::Input`] (`"config"`) when `channels` is not a multiple of `heads` or
    /// the head width is odd (RoPE 3D needs pairs).
    pub fn load(
        path: &WeightPath<'_>,
        channels: usize,
        heads: usize,
        qkv_bias: bool,
    ) -> Result<Self, ForwardError> {
        if heads == 0 || !channels.is_multiple_of(heads) {
            return Err(ForwardError::Input {
                input: "config",
                problem: alloc::format!("{channels} channels do not split into {heads} heads"),
            });
        }
        Ok(Self {
            qkv: Linear::load(&path.at("qkv"), channels, 3 * channels, qkv_bias),
            proj: Linear::load(&path.at("proj"), channels, channels, true),
            heads,
            rope: Rope3d::new(channels / heads)?,
        })
    }

    /// The same attention with other projections (the fusion encoder's point self-attention
    /// runs this procedure with its own `self_attn.{qkv, proj}`).
    ///
    /// # Errors
    /// As [`SerializedAttention::load`], and [`ForwardError::Input`] when `qkv` is not
    /// `(3C, C)` for `proj`'s `(C, C)`.
    pub fn from_layers(qkv: Linear, proj: Linear, heads: usize) -> Result<Self, ForwardError> {
        let c = proj.out_features();
        if proj.in_features() != c || qkv.in_features() != c || qkv.out_features() != 3 * c {
            return Err(ForwardError::Input {
                input: "attention layers",
                problem: alloc::format!(
                    "qkv is {}x{}, proj {}x{}: expected 3C x C and C x C",
                    qkv.out_features(),
                    qkv.in_features(),
                    c,
                    proj.in_features()
                ),
            });
        }
        if heads == 0 || !c.is_multiple_of(heads) {
            return Err(ForwardError::Input {
                input: "config",
                problem: alloc::format!("{c} channels do not split into {heads} heads"),
            });
        }
        Ok(Self {
            qkv,
            proj,
            heads,
            rope: Rope3d::new(c / heads)?,
        })
    }

    /// Width `C`.
    pub fn channels(&self) -> usize {
        self.proj.out_features()
    }

    /// Number of heads.
    pub fn heads(&self) -> usize {
        self.heads
    }

    /// The rotary table of cached positions (one row per padded slot).
    ///
    /// # Errors
    /// [`TensorError`] for non-finite float positions.
    pub fn rope_table(&self, positions: &Positions, par: Par) -> Result<RopeTable, TensorError> {
        match positions {
            Positions::Grid(g) => self.rope.table_from_grid(g, par),
            Positions::Coord(c) => self.rope.table(c, par),
        }
    }

    /// `out = attention(x)` for the normalised features `x (N, C)` in point order.
    ///
    /// # Errors
    /// [`ForwardError`] when `x`, `out`, the row, the patches and the table disagree in size
    /// or an index is out of range.
    #[allow(
        clippy::too_many_arguments,
        reason = "features, row, patches, table, output, buffers and threads are all distinct"
    )]
    pub fn forward(
        &self,
        x: MatRef<'_>,
        row: Serialized<'_>,
        patches: &Patches,
        rope: &RopeTable,
        out: MatMut<'_>,
        buffers: &mut PatchAttentionBuffers,
        par: Par,
    ) -> Result<(), ForwardError> {
        let (n, c) = (x.rows(), self.channels());
        TensorError::check_dim("serialized order", "len", n, row.order.len())?;
        TensorError::check_dim("serialized inverse", "len", n, row.inverse.len())?;
        TensorError::check_dim("unpad", "len", n, patches.unpad().len())?;
        let slots = patches.padded_len();
        TensorError::check_dim("rope table", "rows", slots, rope.rows())?;
        let out_of_range = |what: &'static str| ForwardError::Input {
            input: what,
            problem: "index out of range".into(),
        };

        let mut qkv = scratch_mat(&mut buffers.qkv, n, 3 * c)?;
        self.qkv.forward(x, qkv.reborrow(), par)?;
        let mut seq = scratch_mat(&mut buffers.sequence, slots, 3 * c)?;
        for (t, &s) in patches.pad().iter().enumerate() {
            let p = *row
                .order
                .get(s)
                .ok_or_else(|| out_of_range("serialized order"))?;
            if p >= n {
                return Err(out_of_range("serialized order"));
            }
            seq.row_mut(t).copy_from_slice(qkv.row(p));
        }
        rope.apply(seq.columns_mut(0, c)?, self.heads, par)?;
        rope.apply(seq.columns_mut(c, c)?, self.heads, par)?;

        let k = patches.size();
        let params =
            SdpaParams::for_head_dim(self.heads, c / self.heads).with_bf16(self.qkv.bf16_backend());
        let seq = seq.as_ref();
        let mut attended = scratch_mat(&mut buffers.attended, slots, c)?;
        for patch in 0..patches.count() {
            let rows = seq.row_block(patch * k, k)?;
            sdpa(
                rows.columns(0, c)?,
                rows.columns(c, c)?,
                rows.columns(2 * c, c)?,
                attended.row_block_mut(patch * k, k)?,
                params,
                &mut buffers.kernel,
                par,
            )?;
        }

        let mut unpadded = scratch_mat(&mut buffers.unpadded, n, c)?;
        for (p, &s) in row.inverse.iter().enumerate() {
            let slot = *patches
                .unpad()
                .get(s)
                .ok_or_else(|| out_of_range("serialized inverse"))?;
            unpadded.row_mut(p).copy_from_slice(attended.row(slot));
        }
        self.proj.forward(unpadded.as_ref(), out, par)?;
        Ok(())
    }
}

/// `grid[order[pad]]`: the integer positions of every padded slot (what `get_pos` caches).
///
/// # Errors
/// [`ForwardError::Input`] when an index is out of range.
pub fn slot_positions(
    grid: &[[i32; 3]],
    order: &[usize],
    patches: &Patches,
) -> Result<Vec<[i32; 3]>, ForwardError> {
    patches
        .pad()
        .iter()
        .map(|&s| order.get(s).and_then(|&p| grid.get(p)).copied())
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| ForwardError::Input {
            input: "serialized order",
            problem: "index out of range".into(),
        })
}
