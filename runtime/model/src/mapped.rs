//! A checkpoint file memory-mapped as weight storage: the one place this crate maps files.

use std::path::Path;

use unicorrn_nn::Storage;

/// A read-only map of a whole file.
pub(crate) struct Mapped(memmap2::Mmap);

impl Storage for Mapped {
    fn bytes(&self) -> &[u8] {
        &self.0
    }

    /// Drops the pages of `range` from this process (`MADV_DONTNEED`); they stay in the page
    /// cache. A bf16 load calls it after packing each weight, so that its peak memory is the
    /// packed model plus about one tensor, not the packed model plus the whole file.
    fn release(&self, range: core::ops::Range<usize>) {
        #[cfg(unix)]
        {
            let len = range.end.saturating_sub(range.start);
            if range.end > self.0.len() || len == 0 {
                return;
            }
            #[allow(
                unsafe_code,
                reason = "MADV_DONTNEED is memmap2's unchecked advice; it keeps bf16 loads small"
            )]
            // SAFETY: the map is read-only and file-backed, and no page of it was ever written,
            // so MADV_DONTNEED only unmaps the pages from this process: the next read of any
            // byte (through any borrow of the map) faults the same bytes back in from the page
            // cache or the file. Nothing is zeroed or lost. (The range is widened to whole
            // pages, which at worst makes a neighbouring tensor fault back in.)
            let _ = unsafe {
                self.0
                    .unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, range.start, len)
            };
        }
        #[cfg(not(unix))]
        let _ = range;
    }
}

/// Opens and maps `path`.
///
/// # Errors
/// The I/O error of opening or mapping it; a directory or a file that is not a regular one
/// (a device, a pipe) is refused by name first, since mapping one fails with an error that
/// names neither ("No such device").
pub(crate) fn map_file(path: &Path) -> std::io::Result<Mapped> {
    let file = std::fs::File::open(path)?;
    let meta = file.metadata()?;
    if meta.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::IsADirectory,
            "is a directory, not a checkpoint file",
        ));
    }
    if !meta.is_file() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "is not a regular file (a device, pipe or socket); checkpoints are memory-mapped",
        ));
    }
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
