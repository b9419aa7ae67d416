//! Reading outside files with a byte limit, checked before anything is allocated.
//!
//! Every reader of a user's file (images, clouds, query files, correspondence CSVs, configs)
//! goes through [`read_file_bounded`]: a regular file is measured from its metadata and
//! refused when larger than the limit; a device or a pipe (`/dev/zero`, `<(…)`) has no
//! length, so it is read through a `take(limit + 1)` and refused as soon as it passes the
//! limit. Directories are refused by name rather than with the operating system's
//! "Is a directory" from the first read (or "No such device" from a map).

use std::fmt;
use std::io::Read as _;
use std::path::{Path, PathBuf};

/// Largest image file read (bytes): a 100-megapixel PNG is well under it.
pub const MAX_IMAGE_FILE_BYTES: u64 = 512 << 20;
/// Largest point-cloud file read (bytes): about 80 million binary points or 40 million as
/// text.
pub const MAX_CLOUD_FILE_BYTES: u64 = 2 << 30;
/// Largest query file or correspondence CSV read (bytes): millions of rows.
pub const MAX_TABLE_FILE_BYTES: u64 = 256 << 20;
/// Largest config file read (bytes): the official configs are a few KiB.
pub const MAX_CONFIG_FILE_BYTES: u64 = 1 << 20;

/// A file that was not read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileError {
    /// The file.
    pub path: PathBuf,
    /// What kind of file it was meant to be (`"image"`, `"point cloud"`, `"config"`, …).
    pub what: &'static str,
    /// Why it was not read.
    pub problem: FileProblem,
}

/// Why a file was not read.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum FileProblem {
    /// The path names a directory.
    IsDirectory,
    /// The file holds more than the limit.
    TooLarge {
        /// Its length from the metadata; `None` for a device or pipe, read up to the limit.
        size: Option<u64>,
        /// The limit in bytes.
        limit: u64,
    },
    /// The operating system's error (missing, no permission, …).
    Io(String),
    /// The first bytes show it is not this kind of file (checked before the rest is read).
    Content(String),
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (what, path) = (self.what, self.path.display());
        match &self.problem {
            FileProblem::Io(reason) => write!(f, "cannot read the {what} {path}: {reason}"),
            FileProblem::Content(reason) => write!(f, "the {what} {path}: {reason}"),
            problem => write!(f, "the {what} {path} {problem}"),
        }
    }
}

impl std::error::Error for FileError {}

impl fmt::Display for FileProblem {
    /// The problem without the file's name, for errors that name the file themselves.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::IsDirectory => write!(f, "is a directory, not a file"),
            Self::TooLarge {
                size: Some(size),
                limit,
            } => write!(
                f,
                "holds {size} bytes, more than the limit of {limit} bytes"
            ),
            Self::TooLarge { size: None, limit } => write!(
                f,
                "is not a regular file and goes on past the limit of {limit} bytes"
            ),
            Self::Io(reason) | Self::Content(reason) => write!(f, "{reason}"),
        }
    }
}

/// Reads the whole of `path`, refusing directories and anything longer than `limit` bytes
/// before the buffer grows past it. `what` names the kind of file in the error.
///
/// # Errors
/// [`FileError`] naming the file: a directory, more than `limit` bytes, or the I/O error.
pub fn read_file_bounded(
    path: &Path,
    what: &'static str,
    limit: u64,
) -> Result<Vec<u8>, FileError> {
    read_file_sniffed(path, what, limit, &|_| Ok(()))
}

/// How many leading bytes [`read_file_sniffed`] shows its check.
pub const SNIFF_BYTES: usize = 16;

/// [`read_file_bounded`], with `check` run on the first [`SNIFF_BYTES`] bytes (fewer for a
/// shorter file) before the rest is read: `/dev/zero` given as an image is refused after
/// 16 bytes, not after the limit. `check` returns why the bytes are not this kind of file.
///
/// # Errors
/// As [`read_file_bounded`], and [`FileProblem::Content`] with `check`'s reason.
pub fn read_file_sniffed(
    path: &Path,
    what: &'static str,
    limit: u64,
    check: &dyn Fn(&[u8]) -> Result<(), String>,
) -> Result<Vec<u8>, FileError> {
    let fail = |problem| FileError {
        path: path.to_path_buf(),
        what,
        problem,
    };
    let io = |e: std::io::Error| fail(FileProblem::Io(e.to_string()));
    // Metadata first: a directory opens fine on Linux and only fails at the first read.
    let meta = std::fs::metadata(path).map_err(io)?;
    if meta.is_dir() {
        return Err(fail(FileProblem::IsDirectory));
    }
    if meta.is_file() && meta.len() > limit {
        return Err(fail(FileProblem::TooLarge {
            size: Some(meta.len()),
            limit,
        }));
    }
    let file = std::fs::File::open(path).map_err(io)?;
    // A regular file's length sizes the buffer once; a device or pipe grows it as it reads,
    // never past `limit + 1` bytes (the extra byte tells "exactly the limit" from "more").
    let capacity = if meta.is_file() { meta.len() } else { 0 };
    let mut bytes = Vec::with_capacity(usize::try_from(capacity).unwrap_or(0));
    let mut reader = file.take(limit.saturating_add(1));
    // The first bytes, as many as there are (a pipe may deliver them in pieces).
    (&mut reader)
        .take(SNIFF_BYTES as u64)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    check(&bytes).map_err(|reason| fail(FileProblem::Content(reason)))?;
    reader.read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > limit {
        let size = meta.is_file().then_some(bytes.len() as u64);
        return Err(fail(FileProblem::TooLarge { size, limit }));
    }
    Ok(bytes)
}

/// [`read_file_bounded`] of UTF-8 text.
///
/// # Errors
/// As [`read_file_bounded`], and [`FileProblem::Io`] naming the byte where the text stops
/// being UTF-8.
pub fn read_text_bounded(path: &Path, what: &'static str, limit: u64) -> Result<String, FileError> {
    let bytes = read_file_bounded(path, what, limit)?;
    String::from_utf8(bytes).map_err(|e| FileError {
        path: path.to_path_buf(),
        what,
        problem: FileProblem::Io(format!(
            "not UTF-8 text (byte {} is not part of a UTF-8 character)",
            e.utf8_error().valid_up_to()
        )),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str, bytes: &[u8]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("unicorrn-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    #[test]
    fn a_file_up_to_the_limit_is_read_and_one_byte_more_is_refused() {
        let path = temp("ten", &[7; 10]);
        assert_eq!(read_file_bounded(&path, "test", 10).unwrap(), vec![7; 10]);
        let e = read_file_bounded(&path, "test", 9).unwrap_err();
        assert_eq!(
            e.problem,
            FileProblem::TooLarge {
                size: Some(10),
                limit: 9
            }
        );
        assert!(e.to_string().contains("ten") && e.to_string().contains("9 bytes"));
    }

    #[test]
    fn directories_and_devices_are_refused_by_name() {
        let e = read_file_bounded(&std::env::temp_dir(), "config", 10).unwrap_err();
        assert_eq!(e.problem, FileProblem::IsDirectory);
        assert!(e.to_string().contains("is a directory"), "{e}");
        #[cfg(unix)]
        {
            let e = read_file_bounded(Path::new("/dev/zero"), "image", 4096).unwrap_err();
            assert_eq!(
                e.problem,
                FileProblem::TooLarge {
                    size: None,
                    limit: 4096
                }
            );
            assert!(e.to_string().contains("/dev/zero"), "{e}");
        }
    }

    #[test]
    fn the_check_sees_the_first_bytes_before_the_rest_is_read() {
        let check = |b: &[u8]| {
            if b.starts_with(b"ok") {
                Ok(())
            } else {
                Err(format!("starts with {b:02x?}"))
            }
        };
        let path = temp("sniffed", b"ok and the rest");
        assert_eq!(
            read_file_sniffed(&path, "test", 100, &check).unwrap(),
            b"ok and the rest"
        );
        #[cfg(unix)]
        {
            // The limit is far beyond what the test could hold: only the check stops it.
            let e = read_file_sniffed(Path::new("/dev/zero"), "image", u64::MAX / 2, &check)
                .unwrap_err();
            assert!(matches!(e.problem, FileProblem::Content(_)), "{e}");
            assert!(e.to_string().contains("/dev/zero"), "{e}");
        }
    }

    #[test]
    fn text_that_is_not_utf8_names_the_byte() {
        let path = temp("latin1", b"ab\xff");
        let e = read_text_bounded(&path, "query file", 10).unwrap_err();
        assert!(e.to_string().contains("byte 2"), "{e}");
    }
}
