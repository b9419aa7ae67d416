//! What went wrong with a download, phrased so that the user knows what to do next.

use std::fmt;
use std::io;
use std::path::PathBuf;

use unicorrn_model::PthError;

use unicorrn_model::cache::NoCacheDir;

/// What went wrong with a download, phrased so that the user knows what to do next.
#[derive(Debug)]
pub enum DownloadError {
    /// None of `$UNICORRN_CACHE_DIR`, `$XDG_CACHE_HOME` and `$HOME` is set.
    NoCacheDir,
    /// The file name is empty or not a plain name (it has a directory part).
    BadFileName {
        /// The name given.
        name: String,
    },
    /// The server answered with a status other than 200, 206 or (when resuming) 416.
    Http {
        /// The URL requested.
        url: String,
        /// The HTTP status code.
        status: u16,
    },
    /// The request could not be made or its response headers not received.
    Network {
        /// The URL requested.
        url: String,
        /// What the HTTP client reported.
        error: ureq::Error,
    },
    /// The body stopped before its end; what arrived is kept in `part`.
    Interrupted {
        /// The URL requested.
        url: String,
        /// The partial file, resumed by the next run.
        part: PathBuf,
        /// Bytes in `part` now.
        have: u64,
        /// The full size, when the server said.
        total: Option<u64>,
        /// Why reading stopped.
        error: io::Error,
    },
    /// The server broke the HTTP range protocol (e.g. a 206 to a request without `Range`).
    BadResponse {
        /// The URL requested.
        url: String,
        /// What was wrong.
        problem: String,
    },
    /// The checkpoint's size is not the one expected (`expected_size`, or the server's total).
    SizeMismatch {
        /// The file concerned (a complete but wrong `.part` is removed).
        path: PathBuf,
        /// The size expected, in bytes.
        expected: u64,
        /// The size found, in bytes.
        actual: u64,
    },
    /// A cache file could not be created, written, renamed or removed.
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's error.
        error: io::Error,
    },
    /// The downloaded `.pth` could not be converted to safetensors.
    Convert {
        /// The downloaded checkpoint (kept).
        pth: PathBuf,
        /// What the converter refused.
        error: PthError,
    },
}

impl fmt::Display for DownloadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoCacheDir => fmt::Display::fmt(&NoCacheDir, f),
            Self::BadFileName { name } => write!(
                f,
                "`{name}` is not a plain file name (the cache file must have no directory part)"
            ),
            Self::Http { url, status } => {
                write!(f, "GET {url} answered HTTP {status}")?;
                if *status == 404 {
                    write!(f, " (not found: check the URL)")?;
                }
                Ok(())
            }
            Self::Network { url, error } => write!(
                f,
                "cannot fetch {url}: {error}; check the network and run the command again"
            ),
            Self::Interrupted {
                url,
                part,
                have,
                total,
                error,
            } => {
                write!(f, "download of {url} stopped after {have}")?;
                if let Some(total) = total {
                    write!(f, " of {total}")?;
                }
                write!(
                    f,
                    " bytes ({error}); the partial file `{}` is kept: run the command again to resume",
                    part.display()
                )
            }
            Self::BadResponse { url, problem } => write!(f, "bad response from {url}: {problem}"),
            Self::SizeMismatch {
                path,
                expected,
                actual,
            } => write!(
                f,
                "size mismatch for `{}`: {actual} bytes, expected {expected} (the file on the \
                 server is not the one expected: check the URL and the expected size)",
                path.display()
            ),
            Self::Io { path, error } => write!(f, "cannot write `{}`: {error}", path.display()),
            Self::Convert { pth, error } => write!(
                f,
                "cannot convert `{}` to safetensors: {error}; delete it and run the command again",
                pth.display()
            ),
        }
    }
}

impl std::error::Error for DownloadError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Network { error, .. } => Some(error),
            Self::Interrupted { error, .. } | Self::Io { error, .. } => Some(error),
            Self::Convert { error, .. } => Some(error),
            _ => None,
        }
    }
}
