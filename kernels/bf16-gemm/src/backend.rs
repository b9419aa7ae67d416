use alloc::string::ToString;
use core::fmt;
use core::str::FromStr;

use crate::Bf16Error;

/// The environment variable that overrides the backend [`Backend::selected`] returns:
/// `amx`, `avx512bf16`, `avx2`, `portable` (or `auto`, the same as unset).
pub const BACKEND_ENV: &str = "UNICORRN_BF16_BACKEND";

/// Which kernel computes the product. All four read the same [`PackedBf16`], round `x`
/// the same way and accumulate in f32, so their results differ only by the order of the
/// f32 additions.
///
/// [`PackedBf16`]: crate::PackedBf16
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Backend {
    /// Intel AMX tiles (`TDPBF16PS`): needs AMX-TILE, AMX-BF16, AVX512F and AVX512-BF16
    /// (CPUID), the OS's tile state (XCR0) and, on Linux, the tile-data permission
    /// (`arch_prctl(ARCH_REQ_XCOMP_PERM)`, asked once per process). Linux only.
    Amx,
    /// AVX-512 `VDPBF16PS` (AVX512F and AVX512-BF16).
    Avx512Bf16,
    /// AVX2 and FMA: bf16 widened to f32 (exactly) as the weight is used, f32 fused
    /// multiply-adds (for CPUs without AVX-512, such as AMD's Zen 3).
    Avx2,
    /// Portable Rust: bf16 inputs widened to f32, f32 multiply-adds. Runs everywhere,
    /// including without the `std` feature.
    Portable,
}

impl Backend {
    /// Every backend, fastest first.
    pub const ALL: [Self; 4] = [Self::Amx, Self::Avx512Bf16, Self::Avx2, Self::Portable];

    /// The name [`FromStr`] and [`BACKEND_ENV`] accept: `amx`, `avx512bf16`, `avx2`,
    /// `portable`.
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Amx => "amx",
            Self::Avx512Bf16 => "avx512bf16",
            Self::Avx2 => "avx2",
            Self::Portable => "portable",
        }
    }

    /// Whether this backend can run here.
    ///
    /// # Errors
    /// [`Bf16Error::Unsupported`] naming what is missing. For [`Backend::Amx`] the first
    /// call on a CPU with AMX asks Linux for the tile-data permission.
    pub fn check(self) -> Result<(), Bf16Error> {
        let status = match self {
            Self::Portable => Ok(()),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Self::Amx => crate::x86::amx_status(),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Self::Avx512Bf16 => crate::x86::avx512bf16_status(),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            Self::Avx2 => crate::x86::avx2_status(),
            #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
            Self::Amx | Self::Avx512Bf16 | Self::Avx2 => {
                Err("an x86-64 target with the `std` feature (run-time detection)")
            }
        };
        status.map_err(|missing| Bf16Error::Unsupported {
            backend: self,
            missing,
        })
    }

    /// `true` when [`check`](Self::check) passes.
    #[must_use]
    pub fn is_supported(self) -> bool {
        self.check().is_ok()
    }

    /// The fastest backend this machine supports (at worst [`Backend::Portable`]).
    #[must_use]
    pub fn detect() -> Self {
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        {
            crate::x86::features().best()
        }
        #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
        {
            Self::Portable
        }
    }

    /// The backend an override string asks for: `None`, empty or `auto` gives
    /// [`detect`](Self::detect); a name is parsed and checked.
    ///
    /// # Errors
    /// [`Bf16Error::UnknownBackend`] for a name that is not a backend,
    /// [`Bf16Error::Unsupported`] for a backend this machine cannot run.
    pub fn from_override(value: Option<&str>) -> Result<Self, Bf16Error> {
        match value.map(str::trim) {
            None | Some("") => Ok(Self::detect()),
            Some(v) if v.eq_ignore_ascii_case("auto") => Ok(Self::detect()),
            Some(v) => {
                let backend: Self = v.parse()?;
                backend.check()?;
                Ok(backend)
            }
        }
    }

    /// The backend to use by default: [`BACKEND_ENV`] if it is set, else the fastest
    /// supported. Read once per process (with `std`; without it, [`Backend::Portable`]).
    ///
    /// # Errors
    /// As [`from_override`](Self::from_override), when the variable names an unknown
    /// backend or one this machine cannot run: the caller should report it rather than
    /// silently run something else.
    pub fn selected() -> Result<Self, Bf16Error> {
        #[cfg(feature = "std")]
        {
            static SELECTED: std::sync::OnceLock<Result<Backend, Bf16Error>> =
                std::sync::OnceLock::new();
            SELECTED
                .get_or_init(|| {
                    let value = std::env::var(BACKEND_ENV).ok();
                    Self::from_override(value.as_deref())
                })
                .clone()
        }
        #[cfg(not(feature = "std"))]
        {
            Ok(Self::Portable)
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Backend {
    type Err = Bf16Error;

    /// `amx`, `avx512bf16` (also `avx512-bf16`, `avx512_bf16`), `avx2` or `portable`, any
    /// case.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        let is = |name: &str| t.eq_ignore_ascii_case(name);
        if is("amx") {
            Ok(Self::Amx)
        } else if is("avx512bf16") || is("avx512-bf16") || is("avx512_bf16") {
            Ok(Self::Avx512Bf16)
        } else if is("avx2") {
            Ok(Self::Avx2)
        } else if is("portable") {
            Ok(Self::Portable)
        } else {
            Err(Bf16Error::UnknownBackend {
                value: s.to_string(),
            })
        }
    }
}

/// What `Features::amx_missing` reports when only the OS permission is lacking.
pub(crate) const NO_PERMISSION: &str =
    "Linux's AMX tile-data permission (arch_prctl(ARCH_REQ_XCOMP_PERM) refused or not Linux)";

/// The CPU and OS facts the backends depend on. Detected once per process on x86-64
/// (`x86::features`); plain data here so that the selection logic is testable with any
/// combination.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(
    not(all(feature = "std", target_arch = "x86_64")),
    allow(
        dead_code,
        reason = "detection exists only on x86-64 with std; the logic is unit-tested"
    )
)]
pub(crate) struct Features {
    /// AVX2, with the OS's ymm state.
    pub(crate) avx2: bool,
    pub(crate) fma: bool,
    pub(crate) avx512f: bool,
    pub(crate) avx512bf16: bool,
    pub(crate) amx_tile: bool,
    pub(crate) amx_bf16: bool,
    /// XCR0 enables the tile configuration and data state.
    pub(crate) os_tile_state: bool,
    /// Linux granted this process the tile-data permission.
    pub(crate) tile_permission: bool,
}

#[cfg_attr(
    not(all(feature = "std", target_arch = "x86_64")),
    allow(
        dead_code,
        reason = "detection exists only on x86-64 with std; the logic is unit-tested"
    )
)]
impl Features {
    /// The first missing requirement of [`Backend::Avx2`], if any.
    pub(crate) fn avx2_missing(&self) -> Option<&'static str> {
        if !self.avx2 {
            Some("AVX2")
        } else if !self.fma {
            Some("FMA")
        } else {
            None
        }
    }

    /// The first missing requirement of [`Backend::Avx512Bf16`], if any.
    pub(crate) fn avx512bf16_missing(&self) -> Option<&'static str> {
        if !self.avx512f {
            Some("AVX512F")
        } else if !self.avx512bf16 {
            Some("AVX512-BF16")
        } else {
            None
        }
    }

    /// The first missing requirement of [`Backend::Amx`], if any. AMX also needs the
    /// AVX-512 features (its packer and epilogue use them).
    pub(crate) fn amx_missing(&self) -> Option<&'static str> {
        if !self.amx_tile {
            Some("AMX-TILE")
        } else if !self.amx_bf16 {
            Some("AMX-BF16")
        } else if let Some(missing) = self.avx512bf16_missing() {
            Some(missing)
        } else if !self.os_tile_state {
            Some("the OS's AMX tile state (XCR0 bits 17 and 18)")
        } else if !self.tile_permission {
            Some(NO_PERMISSION)
        } else {
            None
        }
    }

    /// The backend [`Backend::detect`] picks on a machine with these features.
    pub(crate) fn best(&self) -> Backend {
        if self.amx_missing().is_none() {
            Backend::Amx
        } else if self.avx512bf16_missing().is_none() {
            Backend::Avx512Bf16
        } else if self.avx2_missing().is_none() {
            Backend::Avx2
        } else {
            Backend::Portable
        }
    }
}

#[cfg(test)]
mod tests {
    use alloc::format;
    use alloc::string::ToString;

    use super::*;

    const ALL: Features = Features {
        avx2: true,
        fma: true,
        avx512f: true,
        avx512bf16: true,
        amx_tile: true,
        amx_bf16: true,
        os_tile_state: true,
        tile_permission: true,
    };

    #[test]
    fn fallback_follows_the_missing_feature() {
        assert_eq!(ALL.best(), Backend::Amx);
        let no_amx_bf16 = Features {
            amx_bf16: false,
            ..ALL
        };
        assert_eq!(no_amx_bf16.amx_missing(), Some("AMX-BF16"));
        assert_eq!(no_amx_bf16.best(), Backend::Avx512Bf16);
        for f in [
            Features {
                amx_tile: false,
                ..ALL
            },
            Features {
                os_tile_state: false,
                ..ALL
            },
            Features {
                tile_permission: false,
                ..ALL
            },
        ] {
            assert!(f.amx_missing().is_some());
            assert_eq!(f.best(), Backend::Avx512Bf16, "{f:?}");
        }
        // AVX512-BF16 missing: AMX (which needs it too) and AVX512-BF16 both fall back.
        let no_bf16 = Features {
            avx512bf16: false,
            ..ALL
        };
        assert_eq!(no_bf16.amx_missing(), Some("AVX512-BF16"));
        assert_eq!(no_bf16.best(), Backend::Avx2);
        // An AVX2-only CPU (the AMD EPYC kind).
        let avx2_only = Features {
            avx2: true,
            fma: true,
            ..Features::default()
        };
        assert_eq!(avx2_only.best(), Backend::Avx2);
        assert_eq!(avx2_only.amx_missing(), Some("AMX-TILE"));
        assert_eq!(avx2_only.avx512bf16_missing(), Some("AVX512F"));
        assert_eq!(avx2_only.avx2_missing(), None);
        // AVX2 without FMA, or nothing at all: the portable fallback.
        let no_fma = Features {
            fma: false,
            ..avx2_only
        };
        assert_eq!(no_fma.avx2_missing(), Some("FMA"));
        assert_eq!(no_fma.best(), Backend::Portable);
        assert_eq!(Features::default().avx2_missing(), Some("AVX2"));
        assert_eq!(Features::default().best(), Backend::Portable);
    }

    #[test]
    fn names_round_trip() {
        for b in Backend::ALL {
            assert_eq!(b.name().parse::<Backend>(), Ok(b));
            assert_eq!(b.name().to_uppercase().parse::<Backend>(), Ok(b));
        }
        assert_eq!(" AVX2 ".parse::<Backend>(), Ok(Backend::Avx2));
        let unknown = "avx3".parse::<Backend>();
        assert!(matches!(unknown, Err(Bf16Error::UnknownBackend { .. })));
        // The message lists every name that would have been accepted.
        let message = unknown.unwrap_err().to_string();
        for b in Backend::ALL {
            assert!(message.contains(&format!("`{}`", b.name())), "{message}");
        }
        assert_eq!(
            Backend::from_override(Some("portable")),
            Ok(Backend::Portable)
        );
        assert_eq!(
            Backend::from_override(Some(" auto ")),
            Ok(Backend::detect())
        );
        assert_eq!(Backend::from_override(None), Ok(Backend::detect()));
    }
}
