//! x86-64 detection and the three SIMD backends. Every kernel here is reached only through a
//! token ([`Avx2`], [`Avx512`], [`Amx`]) that exists only after its CPU features (and, for
//! AMX, the OS permission) were confirmed, so a CPU without AMX never executes an AMX
//! instruction, nor one without AVX2 an AVX2 one.

use core::arch::x86_64::{__cpuid, __cpuid_count, _xgetbv};
use std::sync::OnceLock;

use crate::backend::Features;

pub(crate) mod amx;
pub(crate) mod avx2;
pub(crate) mod avx512;

/// Proof that AVX2 and FMA are available (CPUID and the OS's ymm state). Only
/// [`Avx2::new`] makes one.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx2 {
    _private: (),
}

impl Avx2 {
    pub(crate) fn new() -> Option<Self> {
        avx2_status().ok().map(|()| Self { _private: () })
    }
}

/// Proof that AVX512F and AVX512-BF16 are available. Only [`Avx512::new`] makes one.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx512 {
    _private: (),
}

impl Avx512 {
    pub(crate) fn new() -> Option<Self> {
        avx512bf16_status().ok().map(|()| Self { _private: () })
    }
}

/// Proof that AMX-TILE and AMX-BF16 are usable (CPU, XCR0, Linux permission granted to
/// this process), and AVX-512 with them. Only [`Amx::new`] makes one.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Amx {
    avx512: Avx512,
}

impl Amx {
    pub(crate) fn new() -> Option<Self> {
        amx_status().ok()?;
        Some(Self {
            avx512: Avx512::new()?,
        })
    }

    pub(crate) fn avx512(self) -> Avx512 {
        self.avx512
    }
}

pub(crate) fn avx2_status() -> Result<(), &'static str> {
    features().avx2_missing().map_or(Ok(()), Err)
}

pub(crate) fn avx512bf16_status() -> Result<(), &'static str> {
    features().avx512bf16_missing().map_or(Ok(()), Err)
}

/// Whether AMX can run (asks Linux for the tile-data permission on the first call, and
/// only on a CPU whose CPUID and XCR0 say it has AMX).
pub(crate) fn amx_status() -> Result<(), &'static str> {
    features().amx_missing().map_or(Ok(()), Err)
}

/// CPUID leaf 7 EDX bits (Intel SDM vol. 2A, table 3-8).
const AMX_BF16: u32 = 1 << 22;
const AMX_TILE: u32 = 1 << 24;
/// CPUID leaf 1 ECX bit 27: the OS has enabled XSAVE and XGETBV.
const OSXSAVE: u32 = 1 << 27;
/// XCR0 bits 17 (XTILECFG) and 18 (XTILEDATA): the OS manages the tile state.
const XCR0_TILE: u64 = (1 << 17) | (1 << 18);

/// This machine's features, detected once per process.
pub(crate) fn features() -> Features {
    static FEATURES: OnceLock<Features> = OnceLock::new();
    *FEATURES.get_or_init(|| {
        let mut f = Features {
            avx2: std::is_x86_feature_detected!("avx2"),
            fma: std::is_x86_feature_detected!("fma"),
            avx512f: std::is_x86_feature_detected!("avx512f"),
            avx512bf16: std::is_x86_feature_detected!("avx512bf16"),
            ..Features::default()
        };
        if __cpuid(0).eax >= 7 {
            let leaf7 = __cpuid_count(7, 0);
            f.amx_tile = leaf7.edx & AMX_TILE != 0;
            f.amx_bf16 = leaf7.edx & AMX_BF16 != 0;
        }
        if f.amx_tile && __cpuid(1).ecx & OSXSAVE != 0 {
            // SAFETY: CPUID.1:ECX.OSXSAVE is set, so the OS has enabled XGETBV (the
            // `xsave` feature it is gated on); XCR0 is register 0, always readable.
            let xcr0 = unsafe { _xgetbv(0) };
            f.os_tile_state = xcr0 & XCR0_TILE == XCR0_TILE;
        }
        // Ask for the permission only where AMX could run at all.
        if f.amx_missing() == Some(crate::backend::NO_PERMISSION) {
            f.tile_permission = request_tile_permission();
        }
        f
    })
}

#[cfg(target_os = "linux")]
fn request_tile_permission() -> bool {
    const SYS_ARCH_PRCTL: usize = 158;
    const ARCH_REQ_XCOMP_PERM: usize = 0x1023;
    const XFEATURE_XTILEDATA: usize = 18;
    let ret: isize;
    // SAFETY: `arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)` only asks the kernel to
    // let this process use the tile-data state; it reads and writes no user memory. The
    // `syscall` instruction clobbers rcx and r11 (declared) and does not touch the stack.
    unsafe {
        core::arch::asm!(
            "syscall",
            inlateout("rax") SYS_ARCH_PRCTL as isize => ret,
            in("rdi") ARCH_REQ_XCOMP_PERM,
            in("rsi") XFEATURE_XTILEDATA,
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack),
        );
    }
    ret == 0
}

#[cfg(not(target_os = "linux"))]
fn request_tile_permission() -> bool {
    // The permission request is Linux's `arch_prctl`; elsewhere AMX stays off.
    false
}
