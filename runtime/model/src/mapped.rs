//! A checkpoint file memory-mapped as weight storage: the one place this crate maps files.

use std::path::Path;

use unicorrn_nn::Storage;

/// A read-only map of a whole file.
pub(crate) struct Mapped(memmap2::Mmap);

impl Storage for Mapped {
    fn bytes(&self) -> &[u8] {
        &self.0
    }
}

/// Opens and maps `path`.
///
/// # Errors
/// The I/O error of opening or mapping it.
pub(crate) fn map_file(path: &Path) -> std::io::Result<Mapped> {
    let file = std::fs::File::open(path)?;
    #[allow(
        unsafe_code,
        reason = "memory-mapping a checkpoint is what makes loading zero-copy"
    )]
    // SAFETY: the map is read-only and private to this process. Another process truncating or
    // rewriting the file while it is mapped would be undefined behaviour; like every loader
    // that maps model files (safetensors' own docs, candle), we accept that risk for
    // zero-copy loading and document it.
    let map = unsafe { memmap2::Mmap::map(&file) }?;
    Ok(Mapped(map))
}
