//! The arithmetic of the dense layers, chosen when the model is loaded.

use core::fmt;
use core::str::FromStr;

/// Which arithmetic the [`Linear`](crate::Linear) layers (and the sparse convolutions) use.
/// Chosen at load time, because a bf16 weight is packed once from the f32 checkpoint
/// ([`Loader::bf16`](crate::Loader::bf16)).
///
/// Everything else stays f32 in both: LayerNorm, softmax and the attention products, the
/// coordinate streams, the position encodings (AbsPE encode and decode), the kNN pooling,
/// RoPE, and every accumulation (a bf16 product sums in f32).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Precision {
    /// f32 weights and arithmetic: the reference and parity path (the default).
    #[default]
    F32,
    /// bf16 weights, the layer's input rounded to bf16, f32 accumulation and output
    /// (`unicorrn-bf16-gemm`: AMX, AVX512-BF16, AVX2 or a portable f32 kernel).
    Bf16,
}

impl Precision {
    /// `f32` or `bf16`, as the command line spells it.
    pub const fn name(self) -> &'static str {
        match self {
            Self::F32 => "f32",
            Self::Bf16 => "bf16",
        }
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name [`Precision::from_str`] does not know.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownPrecision(pub alloc::string::String);

impl fmt::Display for UnknownPrecision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "unknown precision `{}` (expected `f32` or `bf16`)",
            self.0
        )
    }
}

impl core::error::Error for UnknownPrecision {}

impl FromStr for Precision {
    type Err = UnknownPrecision;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            v if v.eq_ignore_ascii_case("f32") => Ok(Self::F32),
            v if v.eq_ignore_ascii_case("bf16") => Ok(Self::Bf16),
            v => Err(UnknownPrecision(v.into())),
        }
    }
}
